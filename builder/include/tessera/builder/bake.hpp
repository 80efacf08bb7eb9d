// Bake: a coarse tile gets its own texture atlas, cast from its simplified surface onto a finer
// textured surface with Embree.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <span>
#include <vector>

#include "tessera/builder/texture_atlas.hpp"
#include "tessera/glb_writer.hpp"
#include "tessera/surface_distance.hpp"

namespace tessera {

// The textured surface to bake from: the full-resolution triangles under the tile (or, above an
// out-of-core bucket, the level below). `indices` index `positions` and `uvs`.
struct SourceSurface {
    std::span<const float> positions;                // 3 per vertex
    std::span<const float> uvs;                      // 2 per vertex (glTF convention), or empty
    std::span<const std::uint32_t> indices;          // 3 per triangle
    std::span<const std::uint32_t> triangle_texture; // 1 per triangle: index into `textures`
    std::vector<const RgbImage*> textures;           // nullptr: untextured, drawn in `solid`
    std::vector<std::array<std::uint8_t, 3>> solid;  // sRGB colour per texture index
    // The texture downsampled by 2^shift (a box-filtered mip level, e.g. TextureCache::get); when
    // empty, only `textures` (level 0) is sampled.
    std::function<const RgbImage&(std::uint32_t texture, int shift)> texture_level;
    // Structures over all of `indices` built once and shared by many bakes, each within its
    // `range` of triangles; when null, bake_tile builds its own over the whole source.
    const RayCaster* rays = nullptr;
    const SurfaceDistance* nearest = nullptr;
    TriangleRange range;
};

struct BakeOptions {
    double texel_size = 0.01;   // metres per atlas texel on the tile's surface
    double source_texel = 0;    // metres per source texel (0: unknown); a coarser atlas texel is
                                // baked from the source filtered to its size (mip levels)
    double max_distance = 0.1;  // farthest source hit along the normal; beyond it, the nearest point
    int max_size = 4096;        // largest atlas side; texels grow until the charts fit
    int gutter = 2;             // baked texels around every chart (no bleeding under bilinear filtering)
    double cone_degrees = 55;   // charts grow while faces stay within this angle of the chart's normal
    // Then small charts join the neighbour they share the most border with: a tiny one (under
    // merge_area texels) whatever its normal, a thin one (a strip narrower than merge_width texels:
    // twice its area over its perimeter) if all its faces lie within merge_degrees of that
    // neighbour's normal. merge_degrees 0: no merging.
    double merge_degrees = 75;
    double merge_width = 4;
    double merge_area = 64;
};

struct BakeStats {
    int width = 0, height = 0;
    std::size_t charts = 0;
    double used_fraction = 0;   // chart rectangles / atlas
    double texel_size = 0;      // the texel size finally used
    std::size_t texels = 0;     // texels baked (charts and gutters)
    std::size_t misses = 0;     // of those, texels none of whose normal rays found anything near: nearest point used
};

// Bakes a texture for the tile (positions + indices, e.g. a LocalMesh): segments it into charts
// by region growing under a normal cone (small charts merged into neighbours), projects each chart onto its plane, packs the charts
// (stb_rect_pack), and gives every texel the source colour found from its surface point along
// ± the interpolated normal (the nearer hit within max_distance; the first hit is never occluded),
// else at the nearest source point, so that no texel is left unfilled. A texel coarser than the
// source's (options.source_texel) takes the source filtered to its size on the surface: the two
// mip levels (source.texture_level) around it, blended as a trilinear filter. Texels outside the charts
// and gutters are filled from coarser averages (push-pull), so no mip level shows a background.
// Returns the content with its own vertices (split where charts meet), uvs and the atlas image
// (not yet encoded); `source_vertex` of the returned mesh maps each vertex to its tile vertex.
struct BakedTile {
    TileContent content;               // positions, uvs, indices; image left empty
    RgbImage atlas;
    std::vector<std::uint32_t> tile_vertex;  // content vertex → input vertex
};
BakedTile bake_tile(std::span<const float> positions, std::span<const std::uint32_t> indices,
                    const SourceSurface& source, const BakeOptions& options, BakeStats* stats = nullptr);

// Bilinear sample of an sRGB image at uv (glTF convention, repeat addressing).
std::array<double, 3> sample_bilinear(const RgbImage& image, double u, double v);

// CIE76 colour difference between two sRGB colours (D65).
double delta_e76(const std::array<double, 3>& srgb_a, const std::array<double, 3>& srgb_b);

}  // namespace tessera
