#include "tessera/builder/tile_builder.hpp"

#include <algorithm>
#include <bit>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <stdexcept>

#include "tessera/builder/bake.hpp"
#include "tessera/builder/simplify.hpp"
#include "tessera/builder/skirt.hpp"

namespace tessera {

namespace {

// A baked texel no longer than this times the tile's measured error (half of it is declared).
constexpr double kTexelErrorCap = 3.75;

bool textured(const TileSource& source, const LocalMesh& local) {
    if (!source.mesh.has_uvs()) return false;
    for (std::uint32_t v : local.source_vertex)
        if (source.mesh.materials[source.vertex_material[v]].has_texture()) return true;
    return false;
}

double seconds_since(std::chrono::steady_clock::time_point& start) {
    const auto now = std::chrono::steady_clock::now();
    const double s = std::chrono::duration<double>(now - start).count();
    start = now;
    return s;
}

}  // namespace

void check_error_growth(double measured, const InnerTileInput& input, std::span<const float> positions) {
    if (!(input.child_error > 0) || positions.empty()) return;
    Eigen::Vector3d lo = Eigen::Vector3d::Constant(INFINITY), hi = -lo;
    for (std::size_t v = 0; v + 2 < positions.size(); v += 3) {
        const Eigen::Vector3d p(positions[v], positions[v + 1], positions[v + 2]);
        lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
    }
    const double diagonal = (hi - lo).norm();
    if (measured > kMaxErrorGrowth * input.child_error && measured > kMaxErrorShare * diagonal) {
        char text[320];
        std::snprintf(text, sizeof text,
                      "a tile at height %d measures %.4g m from the surface it replaces, %.0f x its children's %.4g m and %.0f %% "
                      "of its own %.4g m extent: its simplification lost part of the surface (a builder fault; the tileset "
                      "would be wrong, so the build stops)",
                      input.height, measured, measured / input.child_error, input.child_error, 100 * measured / diagonal, diagonal);
        throw std::runtime_error(text);
    }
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

int atlas_uv_bits(int max_bits, int atlas_side, double steps_per_texel) {
    return atlas_side > 0 ? std::min(max_bits, int(std::ceil(std::log2(steps_per_texel * atlas_side + 1)))) : max_bits;
}

namespace {

int atlas_side(const AtlasStats& atlas) { return std::max(atlas.width, atlas.height); }

// Bounds of everything the tile draws (skirt included) and of its children, as a client decodes
// it: Draco moves each coordinate by up to half a step (and float rounding when it dequantises),
// so each half axis grows by that offset's largest projection on it.
OrientedBox fit_box(const TileContent& content, std::vector<double> box_points, const GlbOptions& glb) {
    box_points.insert(box_points.end(), content.positions.begin(), content.positions.end());
    OrientedBox box = OrientedBox::fit(box_points);
    if (!glb.draco) return box;
    double largest = 0;
    for (float p : content.positions) largest = std::max(largest, double(std::abs(p)));
    const double offset = 0.5 * glb.position_step + std::ldexp(largest, -21);
    for (int k = 0; k < 3; ++k) {
        const double length = box.half_axes.col(k).norm();
        if (length == 0) continue;
        const Eigen::Vector3d unit = box.half_axes.col(k) / length;
        box.half_axes.col(k) = unit * (length + offset * unit.cwiseAbs().sum());
    }
    return box;
}

}  // namespace

ReferenceSurface::ReferenceSurface(const TileSource& source, std::vector<std::uint32_t> triangles)
    : indices(std::move(triangles)), distance(source.mesh.positions, indices),
      rays(source.mesh.has_uvs() && std::any_of(source.mesh.materials.begin(), source.mesh.materials.end(),
                                                [](const Material& m) { return m.has_texture(); })
               ? std::make_unique<const RayCaster>(source.mesh.positions, indices)
               : nullptr),
      mesh_(source.mesh), cache_(source.textures) {
    const Mesh& mesh = source.mesh;
    triangle_texture_.resize(indices.size() / 3);
    textures_.assign(mesh.materials.size(), nullptr);
    solid_.resize(mesh.materials.size());
    for (std::size_t m = 0; m < mesh.materials.size(); ++m)
        for (int k = 0; k < 3; ++k)
            solid_[m][std::size_t(k)] =
                std::uint8_t(std::clamp(std::pow(mesh.materials[m].color[std::size_t(k)], 1 / 2.2f), 0.0f, 1.0f) * 255 + 0.5f);
    for (std::size_t t = 0; t < triangle_texture_.size(); ++t) triangle_texture_[t] = source.vertex_material[indices[3 * t]];
    // Only the textures these triangles use: a subtree of a large input holds a few of its many.
    for (std::uint32_t m : used_textures(mesh, triangle_texture_)) textures_[m] = &source.textures.get(m, 0);
}

SourceSurface ReferenceSurface::bake_source(TriangleRange range) const {
    SourceSurface s;
    s.positions = mesh_.positions;
    s.uvs = mesh_.uvs;
    s.indices = indices;
    s.triangle_texture = triangle_texture_;
    s.textures = textures_;
    s.solid = solid_;
    s.texture_level = [&cache = cache_](std::uint32_t texture, int shift) -> const RgbImage& { return cache.get(texture, shift); };
    s.rays = rays.get();
    s.nearest = &distance;
    s.range = range;
    return s;
}

TileResult build_leaf_tile(const TileSource& source, std::vector<std::uint32_t> triangles, const TileOptions& options) {
    TileResult r;
    auto clock = std::chrono::steady_clock::now();
    r.indices = std::move(triangles);
    const LocalMesh local = make_local(source.mesh, r.indices);
    r.texels = texel_area(source.mesh, source.vertex_material, local, source.textures);
    r.surface_area = surface_area(local.positions, local.indices);
    AtlasOptions atlas_options;
    atlas_options.max_size = options.max_texture_size;
    atlas_options.jpeg_quality = options.jpeg_quality;
    const TileContent content = make_tile_content(source.mesh, source.vertex_material, local, source.textures, atlas_options, &r.atlas);
    r.box = fit_box(content, {}, options.glb);
    r.triangles = content.indices.size() / 3;
    r.times.texture_s = seconds_since(clock);
    GlbOptions glb = options.glb;
    glb.uv_bits = atlas_uv_bits(glb.uv_bits, atlas_side(r.atlas), kLeafUvSteps);
    r.glb = write_glb(content, glb);
    r.times.glb_s = seconds_since(clock);
    return r;
}

TileResult build_inner_tile(const TileSource& source, const InnerTileInput& input, const TileOptions& options) {
    const Mesh& mesh = source.mesh;
    const ReferenceSurface& reference = *input.reference;
    TileResult r;
    auto clock = std::chrono::steady_clock::now();
    // From the children's lod_input, which kept their full-resolution borders: siblings weld where
    // they meet, so the merged surface is whole and its border is the tile's own at full
    // resolution. Each level thus simplifies about four tiles' worth of triangles, whatever the
    // depth (simplifying every level from the full resolution costs the whole input per level).
    const LocalMesh merged = simplification_input(mesh, input.merged, Seams::ignore);
    // The LOD input first, its border locked (about a triangle per border edge: the interior keeps
    // the tile's density); then the tile from it, its border free, a quarter of the work of a second
    // call on the merged children. With meshoptimizer 0.22 the tiles' measured errors are no worse
    // for it (height 1 of the 10 M cave, mean: 0.88× 0.22's direct call's, 0.82× 0.18's); with 0.18
    // this order made them 1.7× (one tile 6.5×): its simplified borders strayed from the surface.
    const std::size_t border = border_edges_welded(position_weld(merged), merged.indices).size();
    r.lod_input = simplify_tile(merged, input.target_triangles + border, Borders::lock);
    // Its vertices are some of the merged surface's, already one per position: no second weld.
    LocalMesh coarse = make_local(mesh, r.lod_input);
    coarse.one_per_position = true;
    r.indices = simplify_within_budget(coarse, input.target_triangles, options.tile_triangles);
    const LocalMesh local = make_local(mesh, r.indices);
    r.times.simplify_s = seconds_since(clock);

    // Two-sided, against the full resolution it replaces only (its run of the reference): the
    // tile's surface sampled between its vertices (they lie on the reference), and every one of the
    // reference's vertices (its deviation from the tile peaks there; each once, though about six
    // triangles share one) against the tile: a strided subset missed the peak of large tiles (the
    // 10 M cave's root declared 15.7 mm where verify found 17.3). The lattice follows what the tile
    // replaces, up to a bound, and a sample that lies within the largest distance so far costs one
    // early-out query (max_distance).
    const SurfaceDistance tile_surface(local.positions, local.indices);
    const std::size_t first = input.range.first, count = std::min<std::size_t>(input.range.last, reference.indices.size() / 3) - first;
    // Each reference vertex once, in index order, through a bitmap over the mesh's vertices
    // (cleared again as it is read): linear in the run, where sorting its corners cost k log k.
    // Thread-local is safe here: nothing between setting and clearing it lets TBB run another task.
    thread_local std::vector<std::uint64_t> seen;
    seen.resize(std::max(seen.size(), (mesh.positions.size() / 3 + 63) / 64));
    std::size_t low = seen.size(), high = 0, unique = 0;
    for (std::size_t i = 3 * first; i < 3 * (first + count); ++i) {
        const std::uint32_t v = reference.indices[i];
        std::uint64_t& word = seen[v >> 6];
        const std::uint64_t bit = std::uint64_t(1) << (v & 63);
        unique += (word & bit) == 0;
        word |= bit;
        low = std::min<std::size_t>(low, v >> 6), high = std::max<std::size_t>(high, v >> 6);
    }
    std::vector<Eigen::Vector3d> reference_vertices;
    reference_vertices.reserve(unique);
    for (std::size_t w = low; w <= high && w < seen.size(); ++w) {
        for (std::uint64_t bits = seen[w]; bits; bits &= bits - 1) {
            const float* p = &mesh.positions[3 * (64 * w + std::size_t(std::countr_zero(bits)))];
            reference_vertices.emplace_back(p[0], p[1], p[2]);
        }
        seen[w] = 0;
    }
    // The reference's vertices first: their maximum, often the larger, lets most lattice points go
    // with a hinted triangle's check. The tile's own vertices are the reference's, in its run
    // (simplification only removes vertices), so they need no query (−12 % of the measure).
    const double measured = lattice_max_distance(local.positions, local.indices, input.reference_triangle_area,
                                                 4 * options.error_samples, reference.distance, input.range,
                                                 max_distance(reference_vertices, tile_surface), Corners::on_surface);
    r.measured_error = measured;
    r.times.measure_s = seconds_since(clock);

    // Positions on a grid of an eighth of the tile's measured error (no finer than the option's):
    // a vertex moves up to half a step per axis. The declared error takes that in, and the same
    // for the leaves the tile stands for (on the option's grid): a viewer compares what it draws,
    // the tile's decoded surface against the leaves' (up to 0.087 mm each for the 0.1 mm default).
    GlbOptions glb = options.glb;
    glb.draco_speed = 0;  // the slowest, valence-coded connectivity: −12 % of inner geometry on the demo cave
    glb.position_step = std::max(glb.position_step, measured / 8);
    const auto half_diagonal = [&](double step) { return glb.draco ? 0.5 * std::sqrt(3.0) * step : 0.0; };
    const double quantisation = half_diagonal(glb.position_step) + half_diagonal(options.glb.position_step);
    r.geometric_error = std::max(measured + input.reference_error + quantisation, input.child_error);
    check_error_growth(measured, input, local.positions);

    TileContent content;
    std::vector<std::uint32_t> content_source;  // content vertex → source mesh vertex
    if (textured(source, local)) {
        // Texel size follows the declared error: half a texel stays within it, and no finer than the source.
        const double source_texel = input.texels.texel_size();
        BakeOptions bake;
        bake.texel_size = std::max({r.geometric_error, source_texel, 1e-4});
        // Charts use about three quarters of a leaf's atlas; baked atlases pack tighter (small
        // charts merged, rectangles of least area), so above baked children 0.9 of the budget keeps
        // the parents' texels as they were (or finer). Within the budget (a quarter of the
        // children's texels) textures stay a bounded share of the tileset and of a viewer's GPU
        // memory; but half a texel is declared as error, so it may not outgrow the geometry's
        // error by more than kTexelErrorCap times.
        const double packing = input.height > 1 ? 0.9 : 0.75;
        if (input.texel_budget > 0)
            bake.texel_size = std::max(bake.texel_size, std::min(std::sqrt(surface_area(local.positions, local.indices) / (packing * input.texel_budget)),
                                                                 kTexelErrorCap * measured));
        bake.max_distance = 2 * measured + 2 * source_texel + 1e-3;
        bake.max_size = options.max_texture_size;
        bake.source_texel = source_texel;
        BakeStats stats;
        BakedTile baked = bake_tile(local.positions, local.indices, reference.bake_source(input.range), bake, &stats);
        content = std::move(baked.content);
        r.times.texture_s = seconds_since(clock);
        content.image = encode_jpeg(baked.atlas, options.jpeg_quality);
        content.image_mime = "image/jpeg";
        r.times.jpeg_s = seconds_since(clock);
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
        r.times.texture_s = seconds_since(clock);
    }
    r.skirt_triangles = add_skirts(content, content_source, source.open_boundary, measured);
    r.box = fit_box(content, {input.child_box_points.begin(), input.child_box_points.end()}, glb);
    r.triangles = content.indices.size() / 3;
    // A baked atlas's uvs on a whole texel (half a texel at most off; 1–2 steps per texel as the
    // bits round up). A quarter texel cost 10 % more of the inner Draco bytes for 0.07 less mean
    // ΔE on the 1 M cave, half a texel 5 % for 0.06.
    glb.uv_bits = atlas_uv_bits(glb.uv_bits, atlas_side(r.atlas), kBakedUvSteps);
    r.glb = write_glb(content, glb);
    r.times.glb_s = seconds_since(clock);
    return r;
}

}  // namespace tessera
