// Verify: a built tileset measured against its source, from the written files alone — gaps in
// mixed-level cuts (Embree ray casts), declared vs measured two-sided Hausdorff distance per
// tile, baked colour vs the source texture, triangle budgets and leaves vs the input.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "tessera/builder/texture_atlas.hpp"
#include "tessera/mesh.hpp"

namespace tessera {

struct VerifyOptions {
    int cuts = 24;                      // random REPLACE cuts; only those mixing levels are cast
    int viewpoints = 12;                // eye points inside the model (or in front of its surface)
    int rays_per_viewpoint = 4000;      // per cut and viewpoint
    std::size_t hausdorff_samples = 400000;  // per tile: its lattice up to 2 ×; every leaf vertex plus random points up to this
    std::size_t colour_samples = 4000;  // surface points per baked tile for the ΔE
    std::uint32_t seed = 7;
    bool colour_balanced_source = true;  // give the source the build's colour balance before the ΔE
    bool quiet = true;                  // no progress on stderr
};

// One tile as written, in the source's frame.
struct VerifiedTile {
    std::string uri;
    int depth = 0;
    double geometric_error = 0;        // declared in tileset.json
    std::vector<int> children;
    std::vector<float> positions;
    std::vector<std::uint32_t> indices;
    std::vector<float> uvs;
    RgbImage atlas;                    // empty when untextured
    std::size_t triangles() const { return indices.size() / 3; }
    // Measured by verify_tileset (inner tiles): the two-sided distance between the tile's surface
    // (skirt left out) and the leaves it replaces, and the mean ΔE of its texture vs the source.
    double measured_error = 0;
    double delta_e = -1;               // -1: not measured (leaf or untextured)
};

struct VerifyResult {
    std::vector<VerifiedTile> tiles;   // root first, depth-first
    std::size_t tile_triangles = 0;    // the budget the tileset was built for (0: unknown)
    std::size_t rays = 0, full_hits = 0, leaks = 0, mixed_cuts = 0, viewpoints = 0;
    std::vector<std::size_t> shown_per_depth;  // tiles shown over the cast cuts
    double leaf_max_distance = 0;      // farthest leaf vertex from the source surface
    std::size_t leaf_triangles = 0, source_triangles = 0;
    std::string frame;                 // the frame both are compared in: "LOCAL" or the ENU frame of the build
    bool colour_balanced = false;      // the source's textures got the build's colour balance first
    nlohmann::json report;             // per level and overall figures (what `verify` prints and writes)
};

// Reads TILESET.json and every tile, reads the source files (as the builder would: a
// ContextCapture folder is its tile files) and measures. The source is moved into the tileset's frame
// as the build moved it (the georeference and colour balance recorded in build-report.json beside
// the tileset); without a report the tileset must be in the source's frame up to a translation,
// otherwise throws InputError naming the transform.
VerifyResult verify_tileset(const std::filesystem::path& tileset, const std::vector<std::filesystem::path>& source,
                            const VerifyOptions& options = {});

// The report as a table, one row per level.
std::string verify_table(const VerifyResult& result);

}  // namespace tessera
