// Procedural cave interior: test and demo input that needs no download.
#pragma once

#include <cstdint>
#include <filesystem>
#include <vector>

namespace tessera {

struct CaveOptions {
    std::uint64_t triangles = 1'000'000;  // approximate target (within a few percent)
    int atlases = 4;                      // number of texture files / materials
    int texture_size = 2048;              // pixels per side of each atlas
    std::uint32_t seed = 1;
    // ≥ 2: also write the cave as ContextCapture does a tiled reconstruction, DIR/metadata.xml and
    // DIR/Data/Tile_+00i_+000/Tile_+00i_+000.obj (+ .mtl), `context_capture_tiles` slabs along x.
    // Each tile has its own copy of the vertices on its borders, and the tiles after the first
    // carry a deterministic jitter of up to 0.03 mm per axis, as independently computed tiles do
    // (their shared vertices agree only to about that).
    int context_capture_tiles = 0;
    // With context_capture_tiles: > 0 cuts the cave into context_capture_tiles × this tiles over
    // the angle around the plan's centre and the height instead of slabs along x, as productions
    // tiled over a wall's surface are: all angular tiles meet at the floor's and dome's centres.
    int context_capture_rows = 0;
    // With context_capture_tiles: each tile gets its own copy of the atlases, its sRGB values
    // scaled by a fixed random gain in 1 ± brightness_jitter (as tiles textured from different
    // photos differ in exposure); 0 keeps one shared set of atlases.
    double brightness_jitter = 0;
};

// A niche carved into the wall: its centre on the wall surface, the unit inward normal of the
// wall there, and its measured size (metres). Tests use these as ground truth.
struct Niche {
    double center[3];
    double normal[3];
    double width, height, depth;
};

struct CaveInfo {
    std::uint64_t triangles = 0;
    std::uint64_t vertices = 0;
    double extent[2][3];  // axis-aligned bounds (min, max)
    std::vector<Niche> niches;
};

// Writes DIR/cave.obj, DIR/cave.mtl, DIR/atlas_<i>.jpg and DIR/cave.json (the CaveInfo), and the
// ContextCapture layout when asked.
CaveInfo generate_cave(const CaveOptions& options, const std::filesystem::path& dir);

}  // namespace tessera
