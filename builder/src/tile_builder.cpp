#include "tessera/builder/tile_builder.hpp"

#include <algorithm>
#include <cmath>

#include "tessera/builder/bake.hpp"
#include "tessera/builder/simplify.hpp"
#include "tessera/builder/skirt.hpp"

namespace tessera {

namespace {

bool textured(const TileSource& source, const LocalMesh& local) {
    if (!source.mesh.has_uvs()) return false;
    for (std::uint32_t v : local.source_vertex)
        if (source.mesh.materials[source.vertex_material[v]].has_texture()) return true;
    return false;
}

// The reference as a bake source: its own compact arrays, the source textures at full resolution.
struct BakeSource {
    LocalMesh mesh;
    std::vector<float> uvs;
    std::vector<std::uint32_t> triangle_texture;
    SourceSurface surface;
};

void make_bake_source(const TileSource& source, BakeSource& b) {
    const Mesh& mesh = source.mesh;
    b.uvs.resize(b.mesh.source_vertex.size() * 2);
    for (std::size_t i = 0; i < b.mesh.source_vertex.size(); ++i)
        std::copy_n(&mesh.uvs[2 * std::size_t(b.mesh.source_vertex[i])], 2, &b.uvs[2 * i]);
    b.triangle_texture.resize(b.mesh.indices.size() / 3);
    b.surface.textures.assign(mesh.materials.size(), nullptr);
    b.surface.solid.resize(mesh.materials.size());
    for (std::size_t m = 0; m < mesh.materials.size(); ++m)
        for (int k = 0; k < 3; ++k)
            b.surface.solid[m][std::size_t(k)] =
                std::uint8_t(std::clamp(std::pow(mesh.materials[m].color[std::size_t(k)], 1 / 2.2f), 0.0f, 1.0f) * 255 + 0.5f);
    for (std::size_t t = 0; t < b.triangle_texture.size(); ++t) {
        const std::uint32_t m = source.vertex_material[b.mesh.source_vertex[b.mesh.indices[3 * t]]];
        b.triangle_texture[t] = m;
        if (!b.surface.textures[m] && mesh.materials[m].has_texture()) b.surface.textures[m] = &source.textures.get(m, 0);
    }
    b.surface.positions = b.mesh.positions;
    b.surface.uvs = b.uvs;
    b.surface.indices = b.mesh.indices;
    b.surface.triangle_texture = b.triangle_texture;
}

// Points inside the tile's triangles, on a barycentric lattice as fine as the reference's
// triangles (its detail can peak anywhere under a large coarse triangle), at most `limit` in all.
std::vector<Eigen::Vector3d> lattice_samples(std::span<const float> positions, std::span<const std::uint32_t> indices,
                                             double reference_triangle_area, std::size_t limit) {
    auto at = [&](std::uint32_t v) { return Eigen::Vector3d(positions[3 * v], positions[3 * v + 1], positions[3 * v + 2]); };
    std::vector<int> order(indices.size() / 3);
    std::size_t total = 0;
    for (double scale = 2.0;; scale *= 0.7) {
        total = 0;
        for (std::size_t t = 0; t < order.size(); ++t) {
            // By the longest edge, so that slivers are sampled along their length too.
            const Eigen::Vector3d a = at(indices[3 * t]), b = at(indices[3 * t + 1]), c = at(indices[3 * t + 2]);
            const double longest = std::max({(b - a).norm(), (c - b).norm(), (a - c).norm()});
            order[t] = std::clamp(int(std::ceil(scale * longest / std::sqrt(2 * std::max(reference_triangle_area, 1e-30)))), 2, 64);
            total += std::size_t(order[t] + 1) * (order[t] + 2) / 2;
        }
        if (total <= limit || scale < 0.1) break;
    }
    std::vector<Eigen::Vector3d> samples;
    samples.reserve(total);
    for (std::size_t t = 0; t < order.size(); ++t) {
        const Eigen::Vector3d a = at(indices[3 * t]), b = at(indices[3 * t + 1]), c = at(indices[3 * t + 2]);
        const int n = order[t];
        for (int i = 0; i <= n; ++i)
            for (int j = 0; i + j <= n; ++j) samples.push_back(a + (b - a) * (double(i) / n) + (c - a) * (double(j) / n));
    }
    return samples;
}

double surface_area(std::span<const float> positions, std::span<const std::uint32_t> indices) {
    double area = 0;
    for (std::size_t t = 0; t + 2 < indices.size(); t += 3) {
        const float* a = &positions[3 * std::size_t(indices[t])];
        const float* b = &positions[3 * std::size_t(indices[t + 1])];
        const float* c = &positions[3 * std::size_t(indices[t + 2])];
        const Eigen::Vector3d ab(b[0] - a[0], b[1] - a[1], b[2] - a[2]), ac(c[0] - a[0], c[1] - a[1], c[2] - a[2]);
        area += 0.5 * ab.cross(ac).norm();
    }
    return area;
}

// Bounds of everything the tile draws (skirt included) and of its children.
OrientedBox fit_box(const TileContent& content, std::vector<double> box_points) {
    box_points.insert(box_points.end(), content.positions.begin(), content.positions.end());
    return OrientedBox::fit(box_points);
}

}  // namespace

TileResult build_leaf_tile(const TileSource& source, std::vector<std::uint32_t> triangles, const TileOptions& options) {
    TileResult r;
    r.indices = std::move(triangles);
    const LocalMesh local = make_local(source.mesh, r.indices);
    AtlasOptions atlas_options;
    atlas_options.max_size = options.max_texture_size;
    atlas_options.jpeg_quality = options.jpeg_quality;
    const TileContent content = make_tile_content(source.mesh, source.vertex_material, local, source.textures, atlas_options, &r.atlas);
    r.box = fit_box(content, {});
    r.triangles = content.indices.size() / 3;
    r.glb = write_glb(content, options.glb);
    return r;
}

TileResult build_inner_tile(const TileSource& source, const InnerTileInput& input, const TileOptions& options) {
    const Mesh& mesh = source.mesh;
    TileResult r;
    // From the full resolution, not from the children: their borders were simplified on each side
    // on its own, so siblings no longer weld, and gaps and error would pile up level by level.
    r.indices = simplify_within_budget(mesh, input.reference, input.target_triangles, options.tile_triangles, Seams::ignore);
    const LocalMesh local = make_local(mesh, r.indices);

    // Two-sided, against what the tile replaces only: the tile's surface against the reference
    // (its vertices lie on it, so sample between them), and the reference against the tile.
    BakeSource reference;
    reference.mesh = make_local(mesh, input.reference);
    const SurfaceDistance reference_surface(reference.mesh.positions, reference.mesh.indices);
    const SurfaceDistance tile_surface(local.positions, local.indices);
    // The reference's deviation from the tile peaks at its vertices (each taken once); the tile's
    // can peak anywhere under its large triangles.
    std::vector<Eigen::Vector3d> reference_vertices;
    const std::size_t nv = reference.mesh.positions.size() / 3;
    const std::size_t stride = std::max<std::size_t>(1, (nv + options.error_samples - 1) / std::max<std::size_t>(1, options.error_samples));
    for (std::size_t v = 0; v < nv; v += stride)
        reference_vertices.emplace_back(reference.mesh.positions[3 * v], reference.mesh.positions[3 * v + 1], reference.mesh.positions[3 * v + 2]);
    const double measured = std::max(
        max_distance(lattice_samples(local.positions, local.indices,
                                     surface_area(reference.mesh.positions, reference.mesh.indices) /
                                         double(std::max<std::size_t>(1, reference.mesh.indices.size() / 3)),
                                     4 * options.error_samples),
                     reference_surface),
        max_distance(reference_vertices, tile_surface));
    r.measured_error = measured;
    r.geometric_error = std::max(measured + input.reference_error, input.child_error);

    TileContent content;
    std::vector<std::uint32_t> content_source;  // content vertex → source mesh vertex
    if (textured(source, local)) {
        make_bake_source(source, reference);
        // Texel size follows the error: half a texel stays within it, and no finer than the source.
        const double source_texel = source_texel_size(mesh, source.vertex_material, reference.mesh, source.textures);
        BakeOptions bake;
        bake.texel_size = std::max({r.geometric_error, source_texel, 1e-4});
        bake.max_distance = 2 * measured + 2 * source_texel + 1e-3;
        bake.max_size = options.max_texture_size;
        BakeStats stats;
        BakedTile baked = bake_tile(local.positions, local.indices, reference.surface, bake, &stats);
        content = std::move(baked.content);
        content.image = encode_jpeg(baked.atlas, options.jpeg_quality);
        content.image_mime = "image/jpeg";
        content_source.resize(baked.tile_vertex.size());
        for (std::size_t i = 0; i < baked.tile_vertex.size(); ++i) content_source[i] = local.source_vertex[baked.tile_vertex[i]];
        r.atlas = AtlasStats{stats.width, stats.height, 0, stats.used_fraction, stats.charts, stats.texel_size,
                             true, stats.texels, stats.misses};
        // Texels coarser than the source's lose detail: half a texel is then an error too, so that
        // a flat mural (exact geometry) still refines to its full texture.
        if (stats.texel_size > 1.01 * source_texel) r.geometric_error = std::max(r.geometric_error, 0.5 * stats.texel_size);
    } else {
        AtlasOptions atlas_options;
        atlas_options.max_size = options.max_texture_size;
        atlas_options.jpeg_quality = options.jpeg_quality;
        content = make_tile_content(mesh, source.vertex_material, local, source.textures, atlas_options, &r.atlas);
        content_source = local.source_vertex;
    }
    r.skirt_triangles = add_skirts(content, content_source, source.open_boundary, measured);
    r.box = fit_box(content, {input.child_box_points.begin(), input.child_box_points.end()});
    r.triangles = content.indices.size() / 3;
    r.glb = write_glb(content, options.glb);
    return r;
}

}  // namespace tessera
