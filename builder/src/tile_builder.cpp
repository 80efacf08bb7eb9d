#include "tessera/builder/tile_builder.hpp"

#include <algorithm>

#include "tessera/builder/simplify.hpp"

namespace tessera {

namespace {

// Box, atlas and glb of a tile whose triangles are decided; `box_points` may hold extra points
// the box must contain (the children's boxes).
void finish_tile(const TileSource& source, TileResult& r, std::vector<double> box_points, int shift,
                 const TileOptions& options) {
    LocalMesh local = make_local(source.mesh, r.indices);
    box_points.insert(box_points.end(), local.positions.begin(), local.positions.end());
    r.box = OrientedBox::fit(box_points);
    AtlasOptions atlas_options;
    atlas_options.shift = shift;
    atlas_options.max_size = options.max_texture_size;
    atlas_options.jpeg_quality = options.jpeg_quality;
    TileContent content = make_tile_content(source.mesh, source.vertex_material, local, source.textures, atlas_options, &r.atlas);
    r.glb = write_glb(content, options.glb);
}

}  // namespace

TileResult build_leaf_tile(const TileSource& source, std::vector<std::uint32_t> triangles, const TileOptions& options) {
    TileResult r;
    r.indices = std::move(triangles);
    finish_tile(source, r, {}, 0, options);
    return r;
}

TileResult build_inner_tile(const TileSource& source, const InnerTileInput& input, const TileOptions& options) {
    const Mesh& mesh = source.mesh;
    TileResult r;
    r.indices = simplify_tile(mesh, input.merged, input.target_triangles);
    // Two-sided: the tile's surface against the reference (its vertices lie on it, so sample
    // between them), and the reference against the tile.
    const SurfaceDistance tile_surface(mesh.positions, r.indices);
    const double measured = std::max(
        max_distance(sample_surface(mesh.positions, r.indices, options.error_samples, Sampling::interior),
                     *input.reference_surface),
        max_distance(sample_surface(mesh.positions, input.reference, options.error_samples, Sampling::all), tile_surface));
    r.measured_error = measured;
    r.geometric_error = std::max(measured + input.reference_error, input.child_error);
    finish_tile(source, r, {input.child_box_points.begin(), input.child_box_points.end()}, input.height, options);
    // A downsampled texture is an error too: half a texel of the tile's atlas on the surface, so
    // that a flat mural (exact geometry) still refines to its full texture.
    if (r.atlas.shift > 0) r.geometric_error = std::max(r.geometric_error, 0.5 * r.atlas.texel_size);
    return r;
}

}  // namespace tessera
