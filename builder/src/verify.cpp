#include "tessera/builder/verify.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <functional>
#include <map>
#include <random>
#include <set>

#include <Eigen/Geometry>
#include <tbb/parallel_for.h>

#include "tessera/builder/bake.hpp"
#include "tessera/builder/colour_balance.hpp"
#include "tessera/builder/pipeline.hpp"
#include "tessera/builder/tile_builder.hpp"
#include "tessera/georeference.hpp"
#include "tessera/glb_writer.hpp"
#include "tessera/readers.hpp"
#include "tessera/surface_distance.hpp"

namespace tessera {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

// Every vertex, and `per_triangle` random points inside each triangle (deterministic), thinned to
// every k-th triangle when the total would exceed `max_samples`: a finer surface's deviation from
// a coarser one peaks at its vertices, which are therefore all taken.
std::vector<Eigen::Vector3d> vertex_samples(std::span<const float> positions, std::span<const std::uint32_t> indices,
                                            int per_triangle, std::size_t max_samples, std::uint32_t seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> unit(0, 1);
    auto at = [&](std::uint32_t v) { return Eigen::Vector3d(positions[3 * v], positions[3 * v + 1], positions[3 * v + 2]); };
    std::vector<Eigen::Vector3d> out;
    const std::size_t vertices = positions.size() / 3, triangles = indices.size() / 3;
    for (std::uint32_t v = 0; v < vertices; ++v) out.push_back(at(v));
    const std::size_t room = max_samples > vertices ? max_samples - vertices : 0;
    const std::size_t wanted = triangles * std::size_t(per_triangle);
    const std::size_t stride = wanted <= room ? 1 : (room == 0 ? triangles + 1 : (wanted + room - 1) / room);
    for (std::size_t t = 0; t < triangles; t += stride) {
        const Eigen::Vector3d a = at(indices[3 * t]), b = at(indices[3 * t + 1]), c = at(indices[3 * t + 2]);
        for (int k = 0; k < per_triangle; ++k) {
            double u = unit(rng), v = unit(rng);
            if (u + v > 1) u = 1 - u, v = 1 - v;
            out.push_back(a + u * (b - a) + v * (c - a));
        }
    }
    return out;
}

// A set of tiles a REPLACE client can show at once: every subtree is either shown as its tile or
// replaced by its children's cuts.
void random_cut(const std::vector<VerifiedTile>& tiles, int id, std::mt19937& rng, double show, std::vector<int>& cut) {
    const VerifiedTile& t = tiles[std::size_t(id)];
    if (t.children.empty() || std::uniform_real_distribution<double>(0, 1)(rng) < show) {
        cut.push_back(id);
        return;
    }
    for (int c : t.children) random_cut(tiles, c, rng, show, cut);
}

void leaves_under(const std::vector<VerifiedTile>& tiles, int id, std::vector<int>& out) {
    if (tiles[std::size_t(id)].children.empty()) out.push_back(id);
    for (int c : tiles[std::size_t(id)].children) leaves_under(tiles, c, out);
}

// Triangles of the tiles in `ids` as one soup.
void concatenate(const std::vector<VerifiedTile>& tiles, std::span<const int> ids, std::vector<float>& positions,
                 std::vector<std::uint32_t>& indices) {
    for (int id : ids) {
        const VerifiedTile& t = tiles[std::size_t(id)];
        const auto base = std::uint32_t(positions.size() / 3);
        positions.insert(positions.end(), t.positions.begin(), t.positions.end());
        for (std::uint32_t v : t.indices) indices.push_back(base + v);
    }
}

// Eye points: inside the model (every axis ray meets the surface farther than `margin`), else in
// front of random surface points.
std::vector<Eigen::Vector3d> find_viewpoints(const Mesh& source, const RayCaster& surface, int count, std::mt19937& rng) {
    Eigen::Vector3d lo = Eigen::Vector3d::Constant(INFINITY), hi = -lo;
    for (std::size_t v = 0; v < source.vertex_count(); ++v)
        for (int k = 0; k < 3; ++k) {
            lo[k] = std::min(lo[k], double(source.positions[3 * v + std::size_t(k)]));
            hi[k] = std::max(hi[k], double(source.positions[3 * v + std::size_t(k)]));
        }
    const double margin = 0.02 * (hi - lo).norm();
    std::uniform_real_distribution<double> unit(0, 1);
    std::vector<Eigen::Vector3d> out;
    for (int attempt = 0; attempt < 20000 && int(out.size()) < count; ++attempt) {
        Eigen::Vector3d p;
        for (int k = 0; k < 3; ++k) p[k] = lo[k] + (hi[k] - lo[k]) * (0.15 + 0.7 * unit(rng));
        bool inside = true;
        for (int axis = 0; axis < 6 && inside; ++axis) {
            Eigen::Vector3d d = Eigen::Vector3d::Zero();
            d[axis / 2] = axis % 2 ? -1 : 1;
            const auto hit = surface.cast(p, d);
            inside = hit.found() && hit.distance > margin;
        }
        if (inside) out.push_back(p);
    }
    std::uniform_int_distribution<std::size_t> pick(0, std::max<std::size_t>(source.triangle_count(), 1) - 1);
    while (int(out.size()) < count && source.triangle_count() > 0) {
        const std::uint32_t* f = &source.indices[3 * pick(rng)];
        Eigen::Vector3d c[3];
        for (int k = 0; k < 3; ++k) c[k] = Eigen::Vector3d(source.positions[3 * f[k]], source.positions[3 * f[k] + 1], source.positions[3 * f[k] + 2]);
        const Eigen::Vector3d n = (c[1] - c[0]).cross(c[2] - c[0]);
        if (n.norm() > 0) out.push_back((c[0] + c[1] + c[2]) / 3 + margin * n.normalized());
    }
    return out;
}

// The builder bakes from the colour-balanced textures: the source's textures get the same gain and
// offset per input file (build-report.json → colour_balance), so that the ΔE measures the bake, not
// the balance. The sets are matched to the source files by position and name.
void apply_build_colour_balance(const json& entry, const std::vector<fs::path>& inputs, const std::vector<int>& material_input,
                                std::vector<Material>& materials, VerifyResult& result) {
    if (!entry.is_object() || !entry.contains("sets")) return;
    ColourBalance balance;
    balance.sets.resize(inputs.size());
    for (const auto& set : entry["sets"]) {
        const auto f = set.value("input", std::size_t(0));
        const fs::path file = set.value("file", std::string());
        if (f >= inputs.size() || file.filename() != inputs[f].filename())
            throw InputError("verify: the build report's colour balance names input " + std::to_string(f) + " '" + file.string() +
                             "', which is not the source's file " + (f < inputs.size() ? "'" + inputs[f].string() + "'" : "(too few files)") +
                             ": give the same --source as the build");
        for (int k = 0; k < 3; ++k) {
            balance.sets[f].gain[std::size_t(k)] = set.at("gain")[std::size_t(k)].get<double>();
            balance.sets[f].offset[std::size_t(k)] = set.at("offset")[std::size_t(k)].get<double>();
        }
    }
    apply_colour_balance(balance, material_input, materials);
    result.colour_balanced = true;
}

json optional_number(double v) { return std::isfinite(v) ? json(v) : json(); }

}  // namespace

VerifyResult verify_tileset(const fs::path& tileset_file, const std::vector<fs::path>& source_files, const VerifyOptions& options) {
    VerifyResult result;
    std::ifstream in(tileset_file);
    if (!in) throw InputError(tileset_file.string() + ": cannot read");
    const json tileset = json::parse(in, nullptr, false);
    if (tileset.is_discarded() || !tileset.contains("root")) throw InputError(tileset_file.string() + ": not a tileset JSON");
    const fs::path folder = tileset_file.parent_path();
    if (auto extras = tileset["asset"].value("extras", json()); extras.contains("tessera"))
        result.tile_triangles = extras["tessera"].value("tileTriangles", std::size_t(0));
    json build_report = json::object();
    if (std::ifstream r(folder / "build-report.json"); r) {
        build_report = json::parse(r, nullptr, false);
        if (!build_report.is_object()) build_report = json::object();
    }
    double position_step = 1e-4;
    if (build_report.contains("options")) position_step = build_report["options"].value("position_step", position_step);

    // One frame for both: the source's floats after the builder's own georeference (ENU at the
    // model's centre, or the model's frame for LOCAL), `source_frame` mapping them to the frame of
    // the root transform (ECEF, or the model's); tile positions go through the root transform and back.
    Eigen::Matrix4d tile_frame = Eigen::Matrix4d::Identity(), source_frame = Eigen::Matrix4d::Identity();
    if (tileset["root"].contains("transform")) {
        const auto m = tileset["root"]["transform"].get<std::vector<double>>();
        if (m.size() != 16) throw InputError(tileset_file.string() + ": the root transform does not have 16 numbers");
        tile_frame = Eigen::Map<const Eigen::Matrix4d>(m.data());
    }
    const json geo = build_report.value("georeference", json());
    const bool georeferenced = geo.is_object() && geo.contains("srs");
    if (!georeferenced && !tile_frame.topLeftCorner<3, 3>().isIdentity(1e-9))
        throw InputError(tileset_file.string() + ": the root transform is not a translation and " + (folder / "build-report.json").string() +
                         " names no georeference that would bring the source into the tileset's frame");

    Mesh source;
    std::vector<int> material_input;  // the input file of each source material (its colour set)
    const std::vector<fs::path> inputs = expand_inputs(source_files);
    for (std::size_t f = 0; f < inputs.size(); ++f) {
        append_mesh(source, read_mesh(inputs[f]));
        material_input.resize(source.materials.size(), int(f));
    }
    if (source.triangle_count() == 0) throw InputError("verify: the source has no triangles");
    result.source_triangles = source.triangle_count();

    if (georeferenced) {
        Georeference georeference;
        georeference.srs = geo["srs"].get<std::string>();
        georeference.offset = geo.value("offset", std::array<double, 3>{0, 0, 0});
        if (geo.contains("control_points"))
            georeference.similarity = fit_similarity(read_control_points(geo["control_points"].at("file").get<std::string>())).transform;
        const GeoreferenceResult placed = georeference_mesh(source, georeference);
        source_frame = Eigen::Map<const Eigen::Matrix4d>(placed.root_transform.data());
        result.frame = placed.on_earth ? "ENU at the model's centre (" + georeference.srs + ")" : "LOCAL";
    } else {
        source_frame.topRightCorner<3, 1>() = Eigen::Vector3d(source.origin[0], source.origin[1], source.origin[2]);
        result.frame = "LOCAL";
    }
    const Eigen::Matrix4d tile_to_source = source_frame.inverse() * tile_frame;
    if (options.colour_balanced_source)
        apply_build_colour_balance(build_report.value("colour_balance", json()), inputs, material_input, source.materials, result);

    // The tiles, depth-first, in the source's frame.
    std::function<int(const json&, int)> walk = [&](const json& t, int depth) {
        const int id = int(result.tiles.size());
        result.tiles.emplace_back();
        {
            VerifiedTile& tile = result.tiles.back();
            tile.uri = t.at("content").at("uri").get<std::string>();
            tile.depth = depth;
            tile.geometric_error = t.at("geometricError").get<double>();
        }
        for (const auto& c : t.value("children", json::array())) {
            const int child = walk(c, depth + 1);
            result.tiles[std::size_t(id)].children.push_back(child);
        }
        return id;
    };
    walk(tileset["root"], 0);
    tbb::parallel_for(std::size_t(0), result.tiles.size(), [&](std::size_t i) {
        VerifiedTile& tile = result.tiles[i];
        const Mesh m = read_mesh(folder / tile.uri);
        tile.positions.resize(m.positions.size());
        for (std::size_t v = 0; v < m.vertex_count(); ++v) {
            const Eigen::Vector4d p(double(m.positions[3 * v]) + m.origin[0], double(m.positions[3 * v + 1]) + m.origin[1],
                                    double(m.positions[3 * v + 2]) + m.origin[2], 1.0);
            const Eigen::Vector4d q = tile_to_source * p;
            for (int k = 0; k < 3; ++k) tile.positions[3 * v + std::size_t(k)] = float(q[k]);
        }
        tile.indices = m.indices;
        tile.uvs = m.uvs;
        if (!tile.children.empty() && m.has_uvs() && !m.materials.empty() && m.materials[0].has_texture())
            tile.atlas = decode_texture(m.materials[0]);
    });
    std::vector<VerifiedTile>& tiles = result.tiles;
    if (!options.quiet) std::fprintf(stderr, "verify: %zu tiles read, %zu source triangles\n", tiles.size(), source.triangle_count());

    // Leaks: rays from the viewpoints that meet the full resolution but nothing of a mixed-level cut.
    const RayCaster full_rays(source.positions, source.indices);
    std::mt19937 rng(options.seed);
    const std::vector<Eigen::Vector3d> viewpoints = find_viewpoints(source, full_rays, options.viewpoints, rng);
    result.viewpoints = viewpoints.size();
    int max_depth = 0;
    for (const auto& t : tiles) max_depth = std::max(max_depth, t.depth);
    result.shown_per_depth.assign(std::size_t(max_depth) + 1, 0);
    for (int k = 0; k < options.cuts; ++k) {
        std::vector<int> cut;
        random_cut(tiles, 0, rng, 0.3 + 0.48 * k / std::max(options.cuts, 1), cut);
        std::set<int> depths;
        for (int id : cut) depths.insert(tiles[std::size_t(id)].depth);
        if (depths.size() < 2) continue;
        ++result.mixed_cuts;
        for (int id : cut) ++result.shown_per_depth[std::size_t(tiles[std::size_t(id)].depth)];
        std::vector<float> positions;
        std::vector<std::uint32_t> indices;
        concatenate(tiles, cut, positions, indices);
        const RayCaster cut_rays(positions, indices);
        std::vector<std::array<std::size_t, 3>> counts(viewpoints.size(), {0, 0, 0});
        const std::uint32_t cut_seed = rng();
        tbb::parallel_for(std::size_t(0), viewpoints.size(), [&](std::size_t v) {
            std::mt19937 local(cut_seed + std::uint32_t(v));
            std::normal_distribution<double> gauss;
            for (int r = 0; r < options.rays_per_viewpoint; ++r) {
                const Eigen::Vector3d d = Eigen::Vector3d(gauss(local), gauss(local), gauss(local)).normalized();
                ++counts[v][0];
                if (!full_rays.cast(viewpoints[v], d).found()) continue;
                ++counts[v][1];
                if (!cut_rays.cast(viewpoints[v], d).found()) ++counts[v][2];
            }
        });
        for (const auto& c : counts) result.rays += c[0], result.full_hits += c[1], result.leaks += c[2];
    }
    if (!options.quiet) std::fprintf(stderr, "verify: %zu leaks in %zu rays\n", result.leaks, result.rays);

    // Leaves against the input.
    const SurfaceDistance full_surface(source.positions, source.indices);
    std::vector<int> all_leaves;
    leaves_under(tiles, 0, all_leaves);
    std::vector<double> leaf_distance(all_leaves.size(), 0);
    tbb::parallel_for(std::size_t(0), all_leaves.size(), [&](std::size_t i) {
        const VerifiedTile& t = tiles[std::size_t(all_leaves[i])];
        std::vector<Eigen::Vector3d> vertices;
        for (std::size_t v = 0; v < t.positions.size() / 3; ++v) vertices.emplace_back(t.positions[3 * v], t.positions[3 * v + 1], t.positions[3 * v + 2]);
        leaf_distance[i] = max_distance(vertices, full_surface);
    });
    for (std::size_t i = 0; i < all_leaves.size(); ++i) {
        result.leaf_max_distance = std::max(result.leaf_max_distance, leaf_distance[i]);
        result.leaf_triangles += tiles[std::size_t(all_leaves[i])].triangles();
    }

    // Inner tiles: two-sided distance between the tile's surface (its skirt hangs behind the
    // surface by design and is left out) and the leaves it replaces; baked colour vs the source
    // texture at the tile's texel size (between the two mip levels around it), so that the figure is the
    // bake's mismatch, not the detail a coarser texel cannot hold.
    TextureCache source_textures(source);
    const auto texel_size = [](std::span<const float> positions, std::span<const float> uvs, std::span<const std::uint32_t> indices,
                               const std::function<bool(std::size_t)>& use, double width, double height) {
        double area = 0, uv_area = 0;
        for (std::size_t k = 0; k + 2 < indices.size(); k += 3) {
            if (!use(k / 3)) continue;
            Eigen::Vector3d p[3];
            for (int c = 0; c < 3; ++c)
                p[c] = Eigen::Vector3d(positions[3 * indices[k + std::size_t(c)]], positions[3 * indices[k + std::size_t(c)] + 1],
                                       positions[3 * indices[k + std::size_t(c)] + 2]);
            const float* a = &uvs[2 * indices[k]];
            const float* b = &uvs[2 * indices[k + 1]];
            const float* c = &uvs[2 * indices[k + 2]];
            area += 0.5 * (p[1] - p[0]).cross(p[2] - p[0]).norm();
            uv_area += 0.5 * std::abs(double(b[0] - a[0]) * (c[1] - a[1]) - double(c[0] - a[0]) * (b[1] - a[1])) * width * height;
        }
        return uv_area > 0 ? std::sqrt(area / uv_area) : 0.0;
    };
    std::vector<double> source_texel(source.materials.size(), 0);
    if (source.has_uvs())
        for (std::uint32_t m = 0; m < source.materials.size(); ++m) {
            if (!source.materials[m].has_texture()) continue;
            const RgbImage& image = source_textures.get(m, 0);
            source_texel[m] = texel_size(source.positions, source.uvs, source.indices,
                                         [&](std::size_t t) { return t < source.triangle_material.size() && source.triangle_material[t] == m; },
                                         image.width, image.height);
        }
    std::vector<int> inner;
    for (std::size_t i = 0; i < tiles.size(); ++i)
        if (!tiles[i].children.empty()) inner.push_back(int(i));
    tbb::parallel_for(std::size_t(0), inner.size(), [&](std::size_t n) {
        VerifiedTile& t = tiles[std::size_t(inner[n])];
        std::vector<int> leaves;
        leaves_under(tiles, inner[n], leaves);
        std::vector<float> replaced_positions;
        std::vector<std::uint32_t> replaced;
        concatenate(tiles, leaves, replaced_positions, replaced);
        const SurfaceDistance replaced_surface(replaced_positions, replaced);
        std::vector<std::uint32_t> surface;
        // A surface vertex is a source vertex moved by the tile's own Draco step (recorded in the
        // glb; inner tiles are quantised after their error), a skirt's lies off the surface.
        const double step = std::max(position_step, glb_position_step(folder / t.uri));
        for (std::size_t k = 0; k + 2 < t.indices.size(); k += 3) {
            bool on = true;
            for (int c = 0; c < 3 && on; ++c) {
                const std::uint32_t v = t.indices[k + std::size_t(c)];
                on = replaced_surface.distance({t.positions[3 * v], t.positions[3 * v + 1], t.positions[3 * v + 2]}) <= 1.5 * step;
            }
            if (on) surface.insert(surface.end(), t.indices.begin() + std::ptrdiff_t(k), t.indices.begin() + std::ptrdiff_t(k + 3));
        }
        if (surface.empty()) return;
        const SurfaceDistance tile_surface(t.positions, surface);
        const std::uint32_t seed = options.seed + std::uint32_t(inner[n]);
        // The tile's surface on a lattice as fine as the leaves' triangles (a coarse triangle's
        // deviation can peak anywhere inside it; a few random points per triangle found half of
        // it on the 10 M cave's level-2 tiles), with the bound the Lipschitz distance allows
        // near its corners; and every vertex of the leaves against the tile.
        const double tile_off = lattice_max_distance(t.positions, surface, surface_area(replaced_positions, replaced) / double(replaced.size() / 3),
                                                     2 * options.hausdorff_samples, replaced_surface);
        t.measured_error =
            max_distance(vertex_samples(replaced_positions, replaced, 2, options.hausdorff_samples, seed + 1), tile_surface, {}, tile_off);
        if (t.atlas.pixels.empty() || !source.has_uvs()) return;
        const double tile_texel = texel_size(t.positions, t.uvs, surface, [](std::size_t) { return true; }, t.atlas.width, t.atlas.height);
        std::mt19937 local(seed);
        std::uniform_real_distribution<double> unit(0, 1);
        // Points uniform over the surface (a triangle by its area): the mean is the surface's. A
        // triangle picked uniformly weighted the small ones along the simplified borders 8 × their
        // share of the area (11.5 % of level 1's samples on 1.4 % of a 400 k cave's surface).
        std::vector<double> areas(surface.size() / 3);
        for (std::size_t k = 0; k < areas.size(); ++k) {
            const std::uint32_t* f = &surface[3 * k];
            auto at = [&](int c) { return Eigen::Vector3d(t.positions[3 * f[c]], t.positions[3 * f[c] + 1], t.positions[3 * f[c] + 2]); };
            areas[k] = 0.5 * (at(1) - at(0)).cross(at(2) - at(0)).norm();
        }
        std::discrete_distribution<std::size_t> pick(areas.begin(), areas.end());
        double sum = 0;
        std::size_t count = 0;
        for (std::size_t s = 0; s < options.colour_samples; ++s) {
            const std::uint32_t* f = &surface[3 * pick(local)];
            double u = unit(local), v = unit(local);
            if (u + v > 1) u = 1 - u, v = 1 - v;
            const double w[3] = {1 - u - v, u, v};
            Eigen::Vector3d p = Eigen::Vector3d::Zero();
            double tu = 0, tv = 0;
            for (int k = 0; k < 3; ++k) {
                p += w[k] * Eigen::Vector3d(t.positions[3 * f[k]], t.positions[3 * f[k] + 1], t.positions[3 * f[k] + 2]);
                tu += w[k] * t.uvs[2 * f[k]], tv += w[k] * t.uvs[2 * f[k] + 1];
            }
            const auto hit = full_surface.closest(p);
            const std::uint32_t* sf = &source.indices[3 * std::size_t(hit.triangle)];
            const std::uint32_t material = hit.triangle < source.triangle_material.size() ? source.triangle_material[hit.triangle] : 0;
            if (!source.materials[material].has_texture()) continue;
            const double sw[3] = {1 - hit.u - hit.v, hit.u, hit.v};
            double su = 0, sv = 0;
            for (int k = 0; k < 3; ++k) su += sw[k] * source.uvs[2 * sf[k]], sv += sw[k] * source.uvs[2 * sf[k] + 1];
            // Filtered to the tile's texel size: between the two mip levels around it (in log2), as
            // a GPU's trilinear filter does; the nearer level alone is up to √2 finer or coarser.
            const double level = source_texel[material] > 0 && tile_texel > source_texel[material]
                                     ? std::clamp(std::log2(tile_texel / source_texel[material]), 0.0, 16.0)
                                     : 0.0;
            const int shift = int(level);
            std::array<double, 3> reference = sample_bilinear(source_textures.get(material, shift), su, sv);
            if (const double blend = level - shift; blend > 0) {
                const auto coarser = sample_bilinear(source_textures.get(material, shift + 1), su, sv);
                for (std::size_t k = 0; k < 3; ++k) reference[k] += blend * (coarser[k] - reference[k]);
            }
            sum += delta_e76(sample_bilinear(t.atlas, tu, tv), reference);
            ++count;
        }
        if (count) t.delta_e = sum / double(count);
    });

    // Figures per level.
    json levels = json::array();
    for (int depth = 0; depth <= max_depth; ++depth) {
        std::size_t count = 0, triangles = 0, largest = 0, over = 0, coloured = 0;
        double error_min = INFINITY, error_max = 0, measured_max = 0, ratio_min = INFINITY, ratio_max = 0, de_sum = 0, de_max = 0;
        for (const auto& t : tiles) {
            if (t.depth != depth) continue;
            ++count;
            triangles += t.triangles();
            largest = std::max(largest, t.triangles());
            if (result.tile_triangles && double(t.triangles()) > 1.1 * double(result.tile_triangles)) ++over;
            error_min = std::min(error_min, t.geometric_error), error_max = std::max(error_max, t.geometric_error);
            if (t.measured_error > 0) {
                measured_max = std::max(measured_max, t.measured_error);
                ratio_min = std::min(ratio_min, t.geometric_error / t.measured_error);
                ratio_max = std::max(ratio_max, t.geometric_error / t.measured_error);
            }
            if (t.delta_e >= 0) de_sum += t.delta_e, de_max = std::max(de_max, t.delta_e), ++coloured;
        }
        json level = {{"depth", depth}, {"tiles", count}, {"triangles", triangles}, {"triangles_max", largest},
                      {"tiles_over_budget", over}, {"geometric_error_min", error_min}, {"geometric_error_max", error_max},
                      {"measured_error_max", measured_max}, {"declared_over_measured_min", optional_number(ratio_min)},
                      {"declared_over_measured_max", ratio_max > 0 ? json(ratio_max) : json()},
                      {"delta_e_mean", coloured ? json(de_sum / double(coloured)) : json()},
                      {"delta_e_max", coloured ? json(de_max) : json()}};
        if (result.tile_triangles)
            level["budget_overrun"] = std::max(0.0, double(largest) / double(result.tile_triangles) - 1);
        levels.push_back(level);
    }
    result.report = {{"tileset", tileset_file.string()}, {"frame", result.frame}, {"colour_balanced_source", result.colour_balanced}, {"tile_triangles", result.tile_triangles}, {"tiles", tiles.size()},
                     {"source_triangles", result.source_triangles}, {"leaf_triangles", result.leaf_triangles},
                     {"leaf_max_distance", result.leaf_max_distance}, {"position_step", position_step},
                     {"leaks", {{"rays", result.rays}, {"full_resolution_hits", result.full_hits}, {"leaks", result.leaks},
                                {"leak_fraction", result.rays ? double(result.leaks) / double(result.rays) : 0.0},
                                {"mixed_cuts", result.mixed_cuts}, {"viewpoints", result.viewpoints},
                                {"tiles_shown_per_depth", result.shown_per_depth}}},
                     {"levels", levels}};
    json per_tile = json::array();
    for (const auto& t : tiles)
        if (!t.children.empty())
            per_tile.push_back({{"uri", t.uri}, {"depth", t.depth}, {"geometric_error", t.geometric_error},
                                {"measured_error", t.measured_error}, {"delta_e", t.delta_e >= 0 ? json(t.delta_e) : json()}});
    result.report["tiles"] = per_tile;
    return result;
}

std::string verify_table(const VerifyResult& result) {
    std::string out;
    char line[256];
    std::snprintf(line, sizeof line, "%zu tiles; leaves: %zu of %zu source triangles, farthest vertex %.4f mm from the source\n",
                  result.tiles.size(), result.leaf_triangles, result.source_triangles, result.leaf_max_distance * 1e3);
    out += line;
    out += "frame: " + result.frame + (result.colour_balanced ? "; source textures with the build's colour balance\n" : "\n");
    std::snprintf(line, sizeof line, "leaks: %zu of %zu rays (%zu hit the source) over %zu mixed-level cuts from %zu viewpoints\n",
                  result.leaks, result.rays, result.full_hits, result.mixed_cuts, result.viewpoints);
    out += line;
    out += "depth  tiles  triangles  largest/budget  declared error mm  measured max mm  declared/measured  mean ΔE (worst tile)\n";
    for (const auto& l : result.report["levels"]) {
        const auto num = [&](const char* key) { return l[key].is_null() ? NAN : l[key].get<double>(); };
        std::snprintf(line, sizeof line, "%5d  %5zu  %9zu  %14.2f  %7.2f – %7.2f  %15.2f  %7.2f – %7.2f  %7.2f (%.2f)\n",
                      l["depth"].get<int>(), l["tiles"].get<std::size_t>(), l["triangles"].get<std::size_t>(),
                      result.tile_triangles ? double(l["triangles_max"].get<std::size_t>()) / double(result.tile_triangles) : NAN,
                      num("geometric_error_min") * 1e3, num("geometric_error_max") * 1e3, num("measured_error_max") * 1e3,
                      num("declared_over_measured_min"), num("declared_over_measured_max"), num("delta_e_mean"), num("delta_e_max"));
        out += line;
    }
    return out;
}

}  // namespace tessera
