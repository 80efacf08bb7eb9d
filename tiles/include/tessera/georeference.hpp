// Georeferencing: the metadata reconstructions ship with (ContextCapture's metadata.xml), the
// coordinate systems users name (--srs, --origin), control points tying a local frame to a surveyed
// one, and the stage that moves every vertex into a local east-north-up frame for the root transform.
#pragma once

#include <array>
#include <cstdio>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

namespace tessera {

struct Mesh;

struct SrsMetadata {
    std::filesystem::path file;
    std::string srs;                        // as written: "EPSG:n", "ENU:lat,lon" or WKT
    std::array<double, 3> origin{0, 0, 0};  // SRSOrigin: added to every model coordinate
};

// Reads <SRS> and <SRSOrigin> of a metadata.xml; throws InputError naming the file when malformed.
SrsMetadata read_metadata_xml(const std::filesystem::path& file);

// The metadata.xml that belongs to an input file: in its folder or up to two folders above
// (ContextCapture writes Production/metadata.xml beside Data/Tile_*/Tile_*.obj).
std::optional<std::filesystem::path> find_metadata_xml(const std::filesystem::path& input);

// "ENU:lat,lon" (optionally ",height") → lat, lon, height; nullopt for other SRS forms.
// Throws InputError when it starts with ENU: but the numbers are malformed or out of range.
std::optional<std::array<double, 3>> parse_enu_srs(const std::string& srs);

// "x,y[,z]" → three numbers (z = 0 when absent); throws InputError naming `what` when malformed.
std::array<double, 3> parse_xyz(const std::string& text, const std::string& what);

// p' = scale · rotation · p + translation.
struct Similarity {
    double scale = 1.0;
    Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
    Eigen::Vector3d translation = Eigen::Vector3d::Zero();
    Eigen::Vector3d apply(const Eigen::Vector3d& p) const { return scale * (rotation * p) + translation; }
};

// One surveyed point: where it is in the model and where the survey puts it in the target CRS.
struct ControlPoint {
    std::string name;
    Eigen::Vector3d model = Eigen::Vector3d::Zero();
    Eigen::Vector3d surveyed = Eigen::Vector3d::Zero();
    int line = 0;  // in the CSV, for messages
};

// CSV with a header row and the columns name,x,y,z,X,Y,Z (model, then surveyed coordinates);
// blank lines and lines starting with '#' are skipped. Throws InputError naming the file and line.
std::vector<ControlPoint> read_control_points(const std::filesystem::path& file);

struct SimilarityFit {
    Similarity transform;                  // model → surveyed
    std::vector<Eigen::Vector3d> residuals;  // surveyed − transform(model), per point
    double rmse = 0, max = 0;              // of the residual lengths, metres
    // Per point, its distance from the similarity fitted to the others (≥ 4 points): a
    // mis-identified target stands out here even when the joint fit spreads its error.
    std::vector<double> leave_one_out;
};

// Closed-form least-squares 7-parameter similarity (Umeyama). Needs ≥ 3 points not on one line;
// throws InputError otherwise.
SimilarityFit fit_similarity(const std::vector<ControlPoint>& points);

// Per-point residuals, RMSE, maximum and the points beyond `threshold` metres, as JSON for
// build-report.json; also printed as a table to `log` when it is not null.
nlohmann::json report_control_points(const std::vector<ControlPoint>& points, const SimilarityFit& fit,
                                     double threshold, std::FILE* log);

// How the input coordinates relate to the Earth.
struct Georeference {
    // "EPSG:n" (or any CRS PROJ understands: "EPSG:n+m", WKT, PROJJSON), "ENU:lat,lon[,h]", or
    // "LOCAL" / empty for a frame tied to nothing.
    std::string srs;
    std::array<double, 3> offset{0, 0, 0};  // added to every input coordinate (SRSOrigin, --origin)
    std::optional<Similarity> similarity;   // model (input + offset) → srs coordinates, from control points
    // The model's centre in source coordinates (after offset and similarity) when the mesh given
    // to georeference_mesh is one part of a larger model; empty: the centre of the mesh's bounds.
    std::optional<std::array<double, 3>> centre;
    // The file `srs` was read from (metadata.xml), named in the errors about it; empty when given.
    std::string srs_from;
};

// Bounds {min x,y,z, max x,y,z} of the mesh's vertices in source coordinates (after offset and
// similarity): the ingest of a model read in parts merges them to find the model's centre.
std::array<double, 6> source_bounds(const Mesh& mesh, const Georeference& georeference);

struct GeoreferenceResult {
    bool on_earth = false;                 // false for LOCAL: the tileset stays in the model's frame
    std::string crs_name;                  // PROJ's name of the source CRS, or "ENU" / "LOCAL"
    std::array<double, 3> centre_lla{0, 0, 0};  // WGS84 lat, lon (degrees), ellipsoidal height (m) of the frame origin
    std::array<double, 16> root_transform{};    // column-major: mesh frame → ECEF (or → model frame for LOCAL)
    std::string operation;                 // PROJ's description of the source → ECEF operation
    double operation_accuracy_m = -1;      // PROJ's stated accuracy of it, -1 when unknown
    bool ballpark = false;                 // a datum step PROJ has no parameters for was taken as null
    std::string input_heights = "ellipsoidal";  // or the vertical CRS of a compound SRS
    double vertices_per_second = 0;
};

// Stage: moves every vertex, in double precision, from its input coordinates (mesh.origin +
// float offset) through offset, similarity and CRS into the frame the tileset is written in:
// for a projected/geographic/compound CRS, east-north-up at the model's centre (mesh.origin becomes
// 0,0,0; source → EPSG:4978 with PROJ, then the fixed ENU rotation); for ENU and LOCAL the frame
// given. Throws InputError for an unknown CRS, a missing geoid grid, or vertices PROJ cannot place.
GeoreferenceResult georeference_mesh(Mesh& mesh, const Georeference& georeference);

}  // namespace tessera
