#include "tessera/builder/pipeline.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <functional>
#include <map>
#include <unistd.h>

#include <tbb/global_control.h>
#include <tbb/parallel_for_each.h>

#include "tessera/builder/partition.hpp"
#include "tessera/builder/progress.hpp"
#include "tessera/builder/simplify.hpp"
#include "tessera/builder/texture_atlas.hpp"
#include "tessera/builder/tile_builder.hpp"
#include "tessera/georeference.hpp"
#include "tessera/readers.hpp"
#include "tessera/surface_distance.hpp"
#include "tessera/tileset.hpp"

namespace tessera {

namespace fs = std::filesystem;

namespace {

struct NodeResult {
    std::vector<std::uint32_t> full_resolution;  // leaf triangles under the node (leaves only keep theirs)
    double geometric_error = 0;  // declared: never below the children's, nor the texture's error
    double measured_error = 0;   // sampled two-sided Hausdorff distance to the full resolution
    OrientedBox box;
    std::string uri;
    std::size_t triangles = 0, bytes = 0;
    AtlasStats atlas;
    int height = 0;  // 0 for leaves
};

std::string tile_name(const TileNode& node) {
    // OSGB-like: one folder per top-level block, files named by level and path.
    const std::string block = node.path.empty() ? std::string("root") : node.path.substr(0, 1);
    std::string name = "Data/Tile_";
    name.append(block).append("/Tile_").append(block).append("_L").append(std::to_string(node.depth));
    if (node.path.size() > 1) name.append("_").append(node.path, 1);
    return name.append(".glb");
}

void check_output_folder(const fs::path& out) {
    if (!fs::exists(out)) return;
    if (!fs::is_directory(out)) throw std::runtime_error(out.string() + " exists and is not a folder");
    if (!fs::is_empty(out) && !fs::exists(out / "tileset.json"))
        throw std::runtime_error(out.string() + " exists, is not empty and holds no tileset; refusing to overwrite it");
}

// Puts the finished folder in place of `out`, replacing an earlier tileset only now.
void commit_output(const fs::path& partial, const fs::path& out) {
    if (fs::exists(out)) {
        fs::path old = out;
        old += ".old-" + std::to_string(::getpid());
        fs::rename(out, old);
        fs::rename(partial, out);
        fs::remove_all(old);
    } else {
        if (out.has_parent_path()) fs::create_directories(out.parent_path());
        fs::rename(partial, out);
    }
}

}  // namespace

nlohmann::json build_tileset(const BuildOptions& options) {
    if (options.inputs.empty()) throw InputError("no input files given");
    if (options.output.empty()) throw std::runtime_error("no output folder given (-o)");
    if (options.tile_triangles < 64) throw std::runtime_error("--tile-triangles must be at least 64");
    const fs::path out = fs::absolute(options.output).lexically_normal();
    check_output_folder(out);
    std::optional<tbb::global_control> limit;
    if (options.jobs > 0) limit.emplace(tbb::global_control::max_allowed_parallelism, std::size_t(options.jobs));

    const auto wall_start = std::chrono::steady_clock::now();
    nlohmann::json report;
    report["generator"] = "tessera-build 0.1.0";
    report["stages"] = nlohmann::json::array();

    // Stage: read.
    StageTimer read_timer("read");
    Mesh mesh;
    report["inputs"] = nlohmann::json::array();
    {
        Progress progress("read", options.inputs.size(), options.quiet);
        for (const auto& file : options.inputs) {
            Mesh part = read_mesh(file);
            report["inputs"].push_back({{"file", file.string()}, {"triangles", part.triangle_count()},
                                        {"vertices", part.vertex_count()}, {"materials", part.materials.size()}});
            append_mesh(mesh, part);
            progress.advance();
        }
    }
    if (mesh.triangle_count() == 0) throw InputError("the input has no triangles");
    std::size_t textures = 0;
    for (const auto& m : mesh.materials) textures += m.has_texture();
    report["input"] = {{"triangles", mesh.triangle_count()}, {"vertices", mesh.vertex_count()},
                       {"materials", mesh.materials.size()}, {"textures", textures},
                       {"uvs", mesh.has_uvs()}, {"colors", mesh.has_colors()},
                       {"origin", mesh.origin}};
    report["stages"].push_back(read_timer.finish());

    // Stage: georeference — --srs (or --origin-lla), else the reconstruction's metadata.xml; --origin
    // and control points on top. Every vertex moves into the tileset's frame before partitioning.
    StageTimer georeference_timer("georeference");
    Georeference georeference;
    nlohmann::json geo;
    if (!options.srs.empty()) {
        georeference.srs = options.srs;
    } else if (options.origin_lla) {
        char enu[128];
        std::snprintf(enu, sizeof enu, "ENU:%.17g,%.17g,%.17g", (*options.origin_lla)[0], (*options.origin_lla)[1],
                      (*options.origin_lla)[2]);
        georeference.srs = enu;
    } else if (auto file = find_metadata_xml(options.inputs.front())) {
        SrsMetadata meta = read_metadata_xml(*file);
        georeference.srs = meta.srs;
        georeference.offset = meta.origin;
        geo["metadata"] = file->string();
        geo["srs_origin"] = meta.origin;
    }
    if (options.origin) georeference.offset = *options.origin;
    if (!options.control_points.empty()) {
        auto points = read_control_points(options.control_points);
        SimilarityFit fit = fit_similarity(points);
        georeference.similarity = fit.transform;
        geo["control_points"] = report_control_points(points, fit, options.control_threshold, options.quiet ? nullptr : stderr);
        geo["control_points"]["file"] = options.control_points.string();
    }
    const GeoreferenceResult placed = georeference_mesh(mesh, georeference);
    geo["srs"] = georeference.srs.empty() ? "LOCAL" : georeference.srs;
    geo["crs_name"] = placed.crs_name;
    geo["offset"] = georeference.offset;
    geo["frame"] = placed.on_earth ? "ENU" : "LOCAL";
    if (placed.on_earth)
        geo["centre"] = {{"lat", placed.centre_lla[0]}, {"lon", placed.centre_lla[1]}, {"height", placed.centre_lla[2]},
                         {"height_reference", "WGS84 ellipsoid"}};
    if (!placed.operation.empty())
        geo["operation"] = {{"name", placed.operation}, {"accuracy_m", placed.operation_accuracy_m},
                            {"ballpark", placed.ballpark}, {"input_heights", placed.input_heights}};
    geo["root_transform"] = placed.root_transform;
    geo["vertices_per_second"] = placed.vertices_per_second;
    report["georeference"] = geo;
    report["stages"].push_back(georeference_timer.finish());

    // Stage: partition.
    StageTimer partition_timer("partition");
    std::vector<TileNode> nodes = partition_kdtree(mesh, options.tile_triangles);
    report["stages"].push_back(partition_timer.finish());

    const fs::path partial = fs::path(out.string() + ".partial-" + std::to_string(::getpid()));
    fs::remove_all(partial);
    fs::create_directories(partial / "Data");
    try {
        // Stage: lod — bottom-up by height, all nodes of one height in parallel.
        StageTimer lod_timer("lod");
        std::vector<NodeResult> results(nodes.size());
        for (std::size_t i = nodes.size(); i-- > 0;) {
            for (int c : nodes[i].children) results[i].height = std::max(results[i].height, results[std::size_t(c)].height + 1);
        }
        int max_height = results.empty() ? 0 : results[0].height;
        std::vector<std::vector<int>> by_height(std::size_t(max_height) + 1);
        for (std::size_t i = 0; i < nodes.size(); ++i) by_height[std::size_t(results[i].height)].push_back(int(i));
        for (const TileNode& node : nodes) fs::create_directories((partial / tile_name(node)).parent_path());

        // One distance structure over the whole full-resolution surface, built before the parallel
        // loop so that Embree's build has every thread (none is left waiting inside a task).
        std::unique_ptr<SurfaceDistance> full_surface;
        if (nodes.size() > 1) full_surface = std::make_unique<SurfaceDistance>(mesh.positions, mesh.indices);
        TextureCache texture_cache(mesh);
        const std::vector<std::uint32_t> vertex_material = vertex_materials(mesh);
        const TileSource source{mesh, vertex_material, texture_cache};
        TileOptions tile_options;
        tile_options.glb = options.glb;
        tile_options.jpeg_quality = options.jpeg_quality;
        tile_options.max_texture_size = options.max_texture_size;
        tile_options.error_samples = options.error_samples;
        Progress progress("lod", nodes.size(), options.quiet);
        nlohmann::json lod_timings = nlohmann::json::array();
        for (const auto& level : by_height) {
            StageTimer level_timer("level");
            tbb::parallel_for_each(level.begin(), level.end(), [&](int id) {
                TileNode& node = nodes[std::size_t(id)];
                NodeResult& r = results[std::size_t(id)];
                TileResult tile;
                if (!node.children.empty()) {
                    std::vector<std::uint32_t> merged;
                    std::vector<double> box_points;
                    InnerTileInput input;
                    for (int c : node.children) {
                        const TileNode& child = nodes[std::size_t(c)];
                        merged.insert(merged.end(), child.indices.begin(), child.indices.end());
                        auto& full = results[std::size_t(c)].full_resolution;
                        r.full_resolution.insert(r.full_resolution.end(), full.begin(), full.end());
                        input.child_error = std::max(input.child_error, results[std::size_t(c)].geometric_error);
                        for (const auto& corner : results[std::size_t(c)].box.corners())
                            box_points.insert(box_points.end(), {corner.x(), corner.y(), corner.z()});
                    }
                    input.merged = merged;
                    input.target_triangles = std::max<std::size_t>(1, merged.size() / 12);
                    input.reference = r.full_resolution;
                    input.reference_surface = full_surface.get();
                    input.child_box_points = box_points;
                    input.height = r.height;
                    tile = build_inner_tile(source, input, tile_options);
                    // Children keep only what their parent still needs.
                    for (int c : node.children)
                        if (!nodes[std::size_t(c)].children.empty()) std::vector<std::uint32_t>().swap(results[std::size_t(c)].full_resolution);
                } else {
                    r.full_resolution = node.indices;
                    tile = build_leaf_tile(source, node.indices, tile_options);
                }
                node.indices = std::move(tile.indices);
                r.geometric_error = tile.geometric_error;
                r.measured_error = tile.measured_error;
                r.box = tile.box;
                r.atlas = tile.atlas;
                r.uri = tile_name(node);
                write_file_atomic(partial / r.uri, tile.glb);
                r.triangles = node.indices.size() / 3;
                r.bytes = tile.glb.size();
                progress.advance();
            });
            nlohmann::json timing = level_timer.finish();
            timing["name"] = "lod height " + std::to_string(&level - by_height.data());
            timing["tiles"] = level.size();
            lod_timings.push_back(timing);
        }
        report["stages"].push_back(lod_timer.finish());
        report["stages"].back()["heights"] = lod_timings;  // leaves first

        // Stage: tileset.json and report.
        StageTimer write_timer("write");
        std::function<Tile(int)> make_tile = [&](int id) {
            Tile t;
            const NodeResult& r = results[std::size_t(id)];
            t.box = r.box;
            t.geometric_error = nodes[std::size_t(id)].children.empty() ? 0.0 : r.geometric_error;
            t.content_uri = r.uri;
            for (int c : nodes[std::size_t(id)].children) t.children.push_back(make_tile(c));
            return t;
        };
        Tileset tileset;
        tileset.root = make_tile(0);
        // The root transform maps the mesh's frame (floats relative to mesh.origin) to ECEF, or
        // back to the model's frame when it is LOCAL; georeference_mesh decided it.
        const Eigen::Matrix4d frame = Eigen::Map<const Eigen::Matrix4d>(placed.root_transform.data());
        std::array<double, 16> transform;
        Eigen::Map<Eigen::Matrix4d>(transform.data()) = frame;
        if (frame != Eigen::Matrix4d::Identity()) tileset.root.transform = transform;
        const double diagonal = 2.0 * tileset.root.box.half_axes.rowwise().norm().norm();
        tileset.geometric_error = std::max(diagonal, tileset.root.geometric_error * 2.0);
        tileset.asset_extras = {{"tessera", {{"origin", mesh.origin}, {"tileTriangles", options.tile_triangles}}}};

        nlohmann::json levels = nlohmann::json::array();
        nlohmann::json tiles = nlohmann::json::array();
        std::size_t total_bytes = 0, total_triangles = 0;
        std::map<int, nlohmann::json> per_depth;
        for (std::size_t i = 0; i < nodes.size(); ++i) {
            const auto& r = results[i];
            const double error = nodes[i].children.empty() ? 0.0 : r.geometric_error;
            auto& l = per_depth[nodes[i].depth];
            if (l.is_null())
                l = {{"depth", nodes[i].depth}, {"tiles", 0}, {"triangles", 0}, {"bytes", 0},
                     {"geometric_error_min", error}, {"geometric_error_max", error}, {"texture_shift_max", 0}};
            l["tiles"] = l["tiles"].get<std::size_t>() + 1;
            l["triangles"] = l["triangles"].get<std::size_t>() + r.triangles;
            l["bytes"] = l["bytes"].get<std::size_t>() + r.bytes;
            l["geometric_error_min"] = std::min(l["geometric_error_min"].get<double>(), error);
            l["geometric_error_max"] = std::max(l["geometric_error_max"].get<double>(), error);
            l["texture_shift_max"] = std::max(l["texture_shift_max"].get<int>(), r.atlas.shift);
            tiles.push_back({{"uri", r.uri}, {"depth", nodes[i].depth}, {"triangles", r.triangles},
                             {"geometric_error", error}, {"bytes", r.bytes},
                             {"measured_error", r.measured_error}, {"texel_size", r.atlas.texel_size},
                             {"atlas", {r.atlas.width, r.atlas.height}}, {"atlas_used", r.atlas.used_fraction},
                             {"texture_shift", r.atlas.shift}});
            total_bytes += r.bytes;
            total_triangles += r.triangles;
        }
        for (auto& [depth, l] : per_depth) levels.push_back(l);
        report["levels"] = levels;
        report["tile_count"] = nodes.size();
        report["triangles_output"] = total_triangles;
        report["bytes_output"] = total_bytes;
        report["tiles"] = tiles;
        report["options"] = {{"tile_triangles", options.tile_triangles}, {"draco", options.glb.draco},
                             {"position_step", options.glb.position_step}, {"jpeg_quality", options.jpeg_quality},
                             {"max_texture_size", options.max_texture_size}, {"jobs", options.jobs}};
        report["stages"].push_back(write_timer.finish());
        const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
        report["wall_s"] = wall;
        report["peak_rss_mb"] = peak_rss_mb();
        report["triangles_per_second"] = double(mesh.triangle_count()) / wall;
        write_file_atomic(partial / "build-report.json", report.dump(2));
        write_file_atomic(partial / "tileset.json", to_json(tileset).dump(1));  // last: its presence means complete
        commit_output(partial, out);
    } catch (...) {
        std::error_code ec;
        fs::remove_all(partial, ec);
        throw;
    }
    return report;
}

}  // namespace tessera
