// A generated tiled production (test and benchmark input at any scale, no download): see
// production_generator.cpp for its shape.
#pragma once

#include <cstdint>
#include <filesystem>

namespace tessera {

struct ProductionOptions {
    std::uint64_t triangles = 20'000'000;  // approximate
    int tiles_around = 8, tiles_up = 8;
    int texture_size = 1024;               // one texture a tile
    double brightness_jitter = 0.08;       // each tile's texture scaled by a gain in 1 ± this
    std::uint32_t seed = 1;
};

struct ProductionInfo {
    std::uint64_t triangles = 0, vertices = 0;
    int tiles = 0;
    double extent[2][3];  // axis-aligned bounds (min, max), metres
};

// Writes DIR/metadata.xml (an ENU origin) and DIR/Data/Tile_+iii_+jjj/Tile_+iii_+jjj.{ply,jpg}:
// binary little-endian PLY, per-vertex texture coordinates, one tile at a time.
ProductionInfo generate_production(const ProductionOptions& options, const std::filesystem::path& dir);

}  // namespace tessera
