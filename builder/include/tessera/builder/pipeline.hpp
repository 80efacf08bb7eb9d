// The build: input files → partition → LOD (simplify, measure, texture, write) → tileset.json.
#pragma once

#include <array>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "tessera/glb_writer.hpp"

namespace tessera {

struct BuildOptions {
    std::vector<std::filesystem::path> inputs;
    std::filesystem::path output;                    // the tileset folder, e.g. tilesets/<name>
    std::size_t tile_triangles = 32768;              // leaf budget
    std::optional<std::array<double, 3>> origin_lla; // input frame is ENU at this lat, lon, height
    std::string srs;                                 // EPSG:n, ENU:lat,lon[,h], WKT or LOCAL; empty: metadata.xml
    std::optional<std::array<double, 3>> origin;     // added to every input coordinate (wins over SRSOrigin)
    std::filesystem::path control_points;            // CSV name,x,y,z,X,Y,Z: model → srs similarity
    double control_threshold = 0.05;                 // metres: residuals beyond are flagged
    GlbOptions glb;
    int jpeg_quality = 90;
    int max_texture_size = 4096;
    std::size_t error_samples = 200000;              // per tile and direction
    int jobs = 0;                                    // 0 = all cores
    bool quiet = false;
    // Out of core: an input whose LOD work would not fit `memory_limit` (bytes) is split into
    // buckets on disk under `temp_dir`, each built as an independent subtree.
    std::uint64_t memory_limit = 4ull << 30;
    std::filesystem::path temp_dir;                  // empty: the system's temporary folder
    bool resume = false;                             // reuse finished buckets of an interrupted build
    double weld_tolerance = 0.0001;                  // metres: border vertices of different input files closer than this are made one
    bool colour_balance = true;                      // homogenise the colours of the input files' texture sets (colour_balance.hpp)
};

// Input files of the build: files as given; a folder as ContextCapture writes a tiled
// reconstruction, FOLDER/Data/Tile_*/Tile_*.obj|ply (or FOLDER/Tile_*/…), in name order. Throws
// InputError for a missing path or a folder without tiles.
std::vector<std::filesystem::path> expand_inputs(const std::vector<std::filesystem::path>& inputs);

// Triangles one bucket may hold so that its LOD work stays within `memory_limit`.
std::uint64_t bucket_capacity(std::uint64_t memory_limit);

// Runs the whole build and returns the report also written to OUTPUT/build-report.json.
// The tileset is built under a temporary name and renamed into place only when complete.
// Throws InputError for bad input, std::runtime_error for other failures.
nlohmann::json build_tileset(const BuildOptions& options);

}  // namespace tessera
