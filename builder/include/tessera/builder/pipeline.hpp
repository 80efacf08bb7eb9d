// The build: input files → partition → LOD (simplify, measure, texture, write) → tileset.json.
#pragma once

#include <array>
#include <filesystem>
#include <functional>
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
    GlbOptions glb{.draco = true, .position_step = 0};  // position_step 0: chosen from the input (position_step.hpp)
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
    bool out_of_core = false;                        // build in buckets even when the input would fit memory (the stages do)
};

// Input files of the build: files as given; a folder as ContextCapture writes a tiled
// reconstruction, FOLDER/Data/Tile_*/Tile_*.obj|ply (or FOLDER/Tile_*/…), in name order. Throws
// InputError for a missing path or a folder without tiles.
std::vector<std::filesystem::path> expand_inputs(const std::vector<std::filesystem::path>& inputs);

// Triangles one bucket may hold so that its LOD work stays within `memory_limit`.
std::uint64_t bucket_capacity(std::uint64_t memory_limit);
// Bytes one decoded source texture may take within `memory_limit`: a quarter (its mip levels add
// a third; the rest holds the mesh, the other textures and the tiles in flight).
std::uint64_t texture_budget(std::uint64_t memory_limit);

// Runs the whole build and returns the report also written to OUTPUT/build-report.json.
// The tileset is built under a temporary name and renamed into place only when complete.
// Throws InputError for bad input, std::runtime_error for other failures.
nlohmann::json build_tileset(const BuildOptions& options);

// The same build as explicit stages over a shared work folder (README "Running on a cluster"):
// `partition` (ingest, colour balance, buckets on disk, WORK/partition.json: the manifest of
// subtrees and the options they are built with), `subtrees` (any share of the subtrees, by any
// number of processes; each subtree's tiles and result file are written atomically, result last,
// so a finished one is skipped when a stage is rerun), `merge` (the top levels, tileset.json last,
// WORK/tiles moved to `output`). build_tileset runs the same code in one process, so the tilesets
// are equal.
struct BuildStage {
    enum Kind { all, partition, subtrees, merge } kind = all;
    std::filesystem::path work;            // required for the three stages
    std::vector<std::size_t> share;        // subtrees: the ones to build (empty: every subtree)
    // subtrees: when set, hands out the next subtree to build (nullopt: none left) instead of
    // `share`; called from several threads at once.
    std::function<std::optional<std::size_t>()> next;
};
nlohmann::json run_build_stage(const BuildOptions& options, const BuildStage& stage);

// The manifest the partition stage wrote in `work` (throws, naming the folder, when it is missing).
nlohmann::json read_manifest(const std::filesystem::path& work);
// Subtree ids of a manifest, largest first (ties by id).
std::vector<std::size_t> subtrees_largest_first(const nlohmann::json& manifest);
// A fixed, balanced share of the subtrees for shard `index` of `count`: largest first, each to
// the shard with the fewest triangles so far (ties to the lowest index); deterministic.
std::vector<std::size_t> shard_subtrees(const nlohmann::json& manifest, int index, int count);
// The work folder build_tileset uses for `options` (under --temp-dir, named after the output).
std::filesystem::path default_work_folder(const BuildOptions& options);

}  // namespace tessera
