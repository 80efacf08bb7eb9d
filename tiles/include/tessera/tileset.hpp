// 3D Tiles 1.1 tileset model: oriented boxes, the tile tree, tileset.json writing and checking.
#pragma once

#include <array>
#include <filesystem>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Dense>
#include <nlohmann/json.hpp>

namespace tessera {

// An oriented box: centre plus three half-axis vectors (columns), as 3D Tiles `boundingVolume.box`.
struct OrientedBox {
    Eigen::Vector3d center = Eigen::Vector3d::Zero();
    Eigen::Matrix3d half_axes = Eigen::Matrix3d::Identity();

    // Tight box along the principal axes of the points (xyz triples); half extents are at least
    // `min_half_extent` so that flat tiles keep an invertible box.
    static OrientedBox fit(std::span<const double> xyz, double min_half_extent = 1e-3);
    std::array<Eigen::Vector3d, 8> corners() const;
    // True when every point lies inside the box enlarged by `tolerance` (metres).
    bool contains(const Eigen::Vector3d& p, double tolerance) const;
    bool contains(const OrientedBox& other, double tolerance) const;
    std::array<double, 12> to_array() const;
};

struct Tile {
    OrientedBox box;
    double geometric_error = 0.0;
    std::string content_uri;  // relative to tileset.json; empty for a tile without content
    std::optional<std::array<double, 16>> transform;  // column-major, as 3D Tiles
    std::vector<Tile> children;
};

struct Tileset {
    Tile root;
    double geometric_error = 0.0;  // error when the root itself is not rendered
    nlohmann::json asset_extras = nlohmann::json::object();
};

nlohmann::json to_json(const Tileset& tileset);

struct TilesetCheckOptions {
    // Also Tessera's own conventions, which the specification does not require: children's boxes
    // inside their parent's, geometricError never growing from parent to child, leaves at 0.
    bool tessera_conventions = false;
};

// Structure checks of a tileset.json against the 3D Tiles 1.1 specification, no stricter:
// asset.version, geometricError, bounding volumes, refine at the root, transforms well-formed,
// every content URI resolves to a file inside the folder (implicit tiling: its scheme, and the
// root subtree's file; content URIs there are templates), glb framing, and b3dm framing with its
// 8-byte alignment. Returns one message per problem (empty when the tileset passes).
std::vector<std::string> check_tileset(const std::filesystem::path& tileset_json, const TilesetCheckOptions& options = {});

// What is wrong with a glb's framing (header magic and version, declared length against the
// file's, chunks covering the file), or "" when it holds; reads the headers only.
std::string glb_file_problem(const std::filesystem::path& file);
// The same for a b3dm: header, byteLength against the file's, the feature and batch tables' JSON
// and binary parts ending, and the glb inside starting and ending, on 8-byte boundaries, and the
// glb's own framing.
std::string b3dm_file_problem(const std::filesystem::path& file);

// Write `bytes` to `path` atomically: a temporary file in the same folder, synced to disk, then
// renamed, and the folder synced: once it returns, the file survives a crash whole.
void write_file_atomic(const std::filesystem::path& path, std::span<const std::uint8_t> bytes);
void write_file_atomic(const std::filesystem::path& path, const std::string& text);
// fsync of a folder: the renames and creations in it reach the disk.
void sync_folder(const std::filesystem::path& folder);

// ENU (east-north-up) frame at a geodetic position (WGS84, degrees and metres above the
// ellipsoid) to ECEF (EPSG:4978), column-major 4x4. Uses PROJ for the geodetic → ECEF step.
std::array<double, 16> enu_to_ecef(double lat_deg, double lon_deg, double height_m);

}  // namespace tessera
