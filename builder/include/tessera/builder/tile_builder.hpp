// One tile of the LOD tree: its triangles in, its content (glb), bounds and declared error out.
// The orchestration (pipeline.cpp) decides which triangles a tile gets and what it is measured
// against; these functions decide what the tile looks like.
#pragma once

#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include "tessera/builder/bake.hpp"
#include "tessera/builder/texture_atlas.hpp"
#include "tessera/glb_writer.hpp"
#include "tessera/mesh.hpp"
#include "tessera/surface_distance.hpp"
#include "tessera/tileset.hpp"

namespace tessera {

// The mesh a tile's indices refer to and what its tiles share.
struct TileSource {
    const Mesh& mesh;
    std::span<const std::uint32_t> vertex_material;  // vertex_materials(mesh)
    TextureCache& textures;
    std::span<const std::uint8_t> open_boundary = {};  // open_boundary_vertices(mesh): no skirts there
};

struct TileOptions {
    GlbOptions glb;
    int jpeg_quality = 90;
    int max_texture_size = 4096;
    std::size_t error_samples = 200000;  // per tile (its surface lattice up to 4 ×; the reference vertices all)
    std::size_t tile_triangles = 32768;  // budget of every tile, skirts included
};

// Texture coordinates on a step of 1/`steps_per_texel` of a texel of an atlas of `atlas_side`
// pixels, in as few bits as that takes (a small atlas needs fewer than a 4096² one), no more than
// `max_bits`; `max_bits` when there is no atlas. A leaf keeps its source texels as they were
// (an eighth of a texel); a baked atlas is the tile's own, a whole texel is about what its bilinear
// filter blurs anyway.
inline constexpr double kLeafUvSteps = 8, kBakedUvSteps = 1;
int atlas_uv_bits(int max_bits, int atlas_side, double steps_per_texel);

// Where a tile's build time goes (seconds on the thread that built it).
struct TileTimes {
    double simplify_s = 0, measure_s = 0, texture_s = 0, jpeg_s = 0, glb_s = 0;
    TileTimes& operator+=(const TileTimes& o) {
        simplify_s += o.simplify_s, measure_s += o.measure_s, texture_s += o.texture_s, jpeg_s += o.jpeg_s, glb_s += o.glb_s;
        return *this;
    }
};

struct TileResult {
    std::vector<std::uint32_t> indices;  // the tile's triangles (indices into the source mesh)
    // What the parent is built from: for a leaf its triangles, for an inner tile its children's
    // simplified with every border vertex kept, so that siblings weld where they meet.
    std::vector<std::uint32_t> lod_input;
    double geometric_error = 0;          // declared: 0 for a leaf
    double measured_error = 0;           // sampled two-sided distance to the reference surface
    OrientedBox box;
    AtlasStats atlas;
    std::size_t triangles = 0;           // written: the surface plus its skirt
    std::size_t skirt_triangles = 0;
    TexelArea texels;                    // a leaf's source texels (sums up the tree)
    double surface_area = 0;             // a leaf's area in square metres
    TileTimes times;
    std::vector<std::uint8_t> glb;
};

// The full-resolution surface inner tiles are measured and baked against, built once per tree:
// every tile's reference is a contiguous run of `indices` (the leaves in depth-first order), so one
// pair of Embree scenes serves every tile through TriangleRange queries, and no tile pays for a
// structure over all it replaces.
class ReferenceSurface {
public:
    ReferenceSurface(const TileSource& source, std::vector<std::uint32_t> indices);
    const std::vector<std::uint32_t> indices;  // triangles of the source mesh
    const SurfaceDistance distance;
    const std::unique_ptr<const RayCaster> rays;  // for the bake: only when a material has a texture
    // The source to bake a tile from: these triangles with their textures, within `range`.
    SourceSurface bake_source(TriangleRange range) const;

private:
    const Mesh& mesh_;
    TextureCache& cache_;
    std::vector<std::uint32_t> triangle_texture_;
    std::vector<const RgbImage*> textures_;
    std::vector<std::array<std::uint8_t, 3>> solid_;
};

// Area of the triangles in square metres.
double surface_area(std::span<const float> positions, std::span<const std::uint32_t> indices);

// A leaf: the full-resolution triangles as they are.
TileResult build_leaf_tile(const TileSource& source, std::vector<std::uint32_t> triangles, const TileOptions& options);

// What an inner tile stands for.
struct InnerTileInput {
    std::span<const std::uint32_t> merged;      // its children's lod_input, concatenated (shared vertices weld by position)
    std::size_t target_triangles = 1;            // simplification target (kept within TileOptions::tile_triangles)
    // The surface it replaces: the reference's triangles in `range` (the tile is measured against
    // them alone, both ways, and its texture is baked from them). When the reference is not the
    // full resolution itself (e.g. the children's tiles), `reference_error` bounds its own
    // distance to the full resolution, and the declared error adds it (triangle inequality).
    const ReferenceSurface* reference = nullptr;
    TriangleRange range;
    double reference_triangle_area = 0;          // mean area of the reference's triangles (the lattice's step)
    TexelArea texels;                            // of the reference: the source texel size
    double texel_budget = 0;                     // most chart texels (0: no bound), e.g. a quarter of the children's
    double reference_error = 0;
    double child_error = 0;                      // largest declared error of the children
    std::span<const double> child_box_points;    // corners of the children's boxes (xyz triples)
    int height = 1;                              // above the leaves
};

// An inner tile: the merged children simplified (texture seams welded; the border simplified along
// itself) to a quarter and within the budget (and, as its lod_input, the same with its border kept), measured two-sided against the reference, given its
// own atlas baked from the reference with texels as long as the declared error (never finer than
// the source's), and a skirt along its border (see skirt.hpp). Its declared error is at least the
// children's, the measured one (+ reference_error) and half a texel of the atlas. Untextured
// inputs keep their vertex colours.
TileResult build_inner_tile(const TileSource& source, const InnerTileInput& input, const TileOptions& options);

// Throws std::runtime_error when an inner tile's measured error is both kMaxErrorGrowth times its
// children's declared error and kMaxErrorShare of its own extent (`positions`: its vertices):
// simplifying eight children to an eighth grows the error a few times, never to the tile's size.
inline constexpr double kMaxErrorGrowth = 16, kMaxErrorShare = 0.125;
void check_error_growth(double measured, const InnerTileInput& input, std::span<const float> positions);

}  // namespace tessera
