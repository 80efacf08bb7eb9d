#pragma once
// The tiles of a tileset as the atlas sees them: each tile's path and content URI, its bounding
// volume in the tileset's local frame (below the root transform, where annotations live), and a
// version of the tileset that changes whenever tileset.json or any tile's content file changes.
#include "tessera/server/geometry.hpp"

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

namespace tessera::server {

struct TileInfo {
    std::string path;  // child indices from the root: "root", "root/0", "root/0/3"
    std::string uri;   // content URI as written in tileset.json ("" for a tile without content)
    std::optional<Region> volume;  // nullopt for a "region" (lat/lon) volume
    int depth = 0;     // root 0
    bool leaf = false;
};

struct TileIndex {
    std::vector<TileInfo> tiles;  // depth first, the root first
    std::string version;          // hex digest of tileset.json and every content file's size and mtime
};

// The column-major "transform" of a tile (identity without one).
Eigen::Matrix4d node_transform(const nlohmann::json& node);
// A "box" or "sphere" bounding volume under `m` as an oriented box; nullopt for other forms.
std::optional<Region> bounding_region(const nlohmann::json& volume, const Eigen::Matrix4d& m);

// Reads tileset.json (external tilesets are not followed). Throws std::runtime_error naming the
// file when it cannot be read or is not JSON.
TileIndex read_tile_index(const std::filesystem::path& tileset_json);

// The tile `ref` names: its path ("root/0/3") or its content URI, given as in tileset.json, as
// /tilesets/<name>/<uri> or as an absolute http(s) URL of that; nullptr if none.
const TileInfo* find_tile(const TileIndex& index, const std::string& tileset, std::string ref);

}  // namespace tessera::server
