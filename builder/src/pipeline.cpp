#include "tessera/builder/pipeline.hpp"
#include "tessera/large_buffer.hpp"

#include <algorithm>
#include <cerrno>
#include <csignal>
#include <cmath>
#include <cstdio>
#include <cctype>
#include <cstdlib>
#include <fstream>
#include <functional>
#include <iterator>
#include <atomic>
#include <condition_variable>
#include <map>
#include <mutex>
#include <thread>
#include <span>
#include <unistd.h>
#include <zlib.h>

#include <tbb/blocked_range.h>
#include <tbb/global_control.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_for_each.h>
#include <tbb/parallel_invoke.h>
#include <tbb/task_group.h>

#include "tessera/builder/colour_balance.hpp"
#include "tessera/builder/position_step.hpp"
#include "tessera/builder/partition.hpp"
#include "tessera/builder/progress.hpp"
#include "tessera/builder/skirt.hpp"
#include "tessera/builder/tile_report.hpp"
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
    std::vector<std::uint32_t> lod_input;  // what the parent is built from (TileResult::lod_input), until it is
    TexelArea texels;                      // of the full resolution under the node
    double surface_area = 0;
    std::size_t full_triangles = 0;
    double geometric_error = 0;  // declared: never below the children's, nor the texture's error
    double measured_error = 0;   // sampled two-sided distance to the surface it was measured against
    OrientedBox box;
    std::string uri;
    std::size_t triangles = 0, bytes = 0;  // written: skirts included
    std::uint32_t crc = 0;                 // of the glb written, for --resume to verify it
    std::size_t skirt_triangles = 0;
    AtlasStats atlas;
    int height = 0;  // 0 for leaves
};

std::string tile_name(const std::string& path, int depth) {
    // OSGB-like: one folder per top-level block, files named by level and path.
    const std::string block = path.empty() ? std::string("root") : path.substr(0, 1);
    std::string name = "Data/Tile_";
    name.append(block).append("/Tile_").append(block).append("_L").append(std::to_string(depth));
    if (path.size() > 1) name.append("_").append(path, 1);
    return name.append(".glb");
}

std::uint32_t file_crc(std::span<const std::uint8_t> bytes) {
    uLong crc = crc32(0, nullptr, 0);
    for (std::size_t at = 0; at < bytes.size(); at += 1u << 30)  // zlib's length is 32-bit
        crc = crc32(crc, bytes.data() + at, uInt(std::min<std::size_t>(bytes.size() - at, 1u << 30)));
    return std::uint32_t(crc);
}

std::vector<std::uint8_t> file_bytes(const fs::path& file) {
    std::ifstream in(file, std::ios::binary);
    std::vector<std::uint8_t> bytes;
    if (in) bytes.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
    return bytes;
}

// A file a bucket finished, as its result records it: its size and CRC-32.
nlohmann::json finished_file(const std::string& uri, std::size_t bytes, std::uint32_t crc) {
    return {{"uri", uri}, {"bytes", bytes}, {"crc32", crc}};
}

// Why a finished file (under `folder`) is not the one recorded, "" when it is; with `crc` false
// only its size is compared (a stat, not a read).
std::string finished_file_problem(const fs::path& folder, const nlohmann::json& record, bool crc) {
    const fs::path file = folder / record.at("uri").get<std::string>();
    const std::uint64_t expected = record.at("bytes").get<std::uint64_t>();
    std::error_code ec;
    const std::uint64_t size = fs::file_size(file, ec);
    if (ec) return file.string() + " is missing";
    if (size != expected) return file.string() + " has " + std::to_string(size) + " bytes, " + std::to_string(expected) + " were written";
    if (crc && file_crc(file_bytes(file)) != record.at("crc32").get<std::uint32_t>())
        return file.string() + " is not what was written (CRC-32 differs)";
    return {};
}

// Folders beside `out` that a killed build left (OUT.partial-PID, OUT.old-PID, OUT.copy-PID,
// OUT.partial-PID.copy-PID) whose process is gone: removed, so that they do not pile up where the
// tileset is served. OUT.partial (an out-of-core build's, for --resume) is kept.
void remove_stale_folders(const fs::path& out) {
    const fs::path parent = out.parent_path();
    std::error_code ec;
    if (!fs::is_directory(parent, ec)) return;
    const std::string name = out.filename().string();
    for (const auto& entry : fs::directory_iterator(parent, ec)) {
        const std::string entry_name = entry.path().filename().string();
        if (entry_name.rfind(name + ".", 0) != 0) continue;
        const std::size_t dash = entry_name.rfind('-');
        if (dash == std::string::npos || dash <= name.size()) continue;
        const std::string kind = entry_name.substr(name.size() + 1, dash - name.size() - 1);
        if (kind != "partial" && kind != "old" && kind != "copy" && kind.rfind("partial-", 0) != 0) continue;
        const std::string pid = entry_name.substr(dash + 1);
        if (pid.empty() || pid.size() > 9 || pid.find_first_not_of("0123456789") != std::string::npos) continue;
        if (::kill(pid_t(std::stol(pid)), 0) == 0 || errno != ESRCH) continue;  // alive (or not ours to ask)
        fs::remove_all(entry.path(), ec);
        if (!ec) warn("removed " + entry.path().string() + ", left by build process " + pid + " that no longer runs");
    }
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
        sync_folder(out.parent_path());
        fs::remove_all(old);
    } else {
        if (out.has_parent_path()) fs::create_directories(out.parent_path());
        fs::rename(partial, out);
        sync_folder(out.parent_path());
    }
}

// Moves the folder `from` to `to` (which must not exist), copying when they are on different
// filesystems (a shared work folder and the output's disk).
void move_folder(const fs::path& from, const fs::path& to) {
    std::error_code ec;
    fs::rename(from, to, ec);
    if (!ec) return;
    if (ec != std::errc::cross_device_link) throw fs::filesystem_error("cannot move the tiles", from, to, ec);
    const fs::path copy = to.string() + ".copy-" + std::to_string(::getpid());
    fs::remove_all(copy);
    fs::copy(from, copy, fs::copy_options::recursive);
    fs::rename(copy, to);
    fs::remove_all(from);
}

nlohmann::json tile_record(const std::string& uri, int depth, bool leaf, const NodeResult& r) {
    return {{"uri", uri}, {"depth", depth}, {"triangles", r.triangles}, {"geometric_error", leaf ? 0.0 : r.geometric_error},
            {"bytes", r.bytes}, {"measured_error", r.measured_error}, {"texel_size", r.atlas.texel_size},
            {"atlas", {r.atlas.width, r.atlas.height}}, {"atlas_used", r.atlas.used_fraction},
            {"texture_shift", r.atlas.shift}, {"skirt_triangles", r.skirt_triangles}, {"baked", r.atlas.baked},
            {"baked_texels", r.atlas.baked_texels}, {"bake_misses", r.atlas.bake_misses}};
}

nlohmann::json tile_to_json(const Tile& t) {
    nlohmann::json j = {{"box", t.box.to_array()}, {"error", t.geometric_error}, {"uri", t.content_uri},
                        {"children", nlohmann::json::array()}};
    for (const Tile& c : t.children) j["children"].push_back(tile_to_json(c));
    return j;
}

OrientedBox box_from_array(const std::array<double, 12>& a) {
    OrientedBox b;
    b.center = Eigen::Vector3d(a[0], a[1], a[2]);
    for (int c = 0; c < 3; ++c) b.half_axes.col(c) = Eigen::Vector3d(a[std::size_t(3 + 3 * c)], a[std::size_t(4 + 3 * c)], a[std::size_t(5 + 3 * c)]);
    return b;
}

Tile tile_from_json(const nlohmann::json& j) {
    Tile t;
    t.box = box_from_array(j.at("box").get<std::array<double, 12>>());
    t.geometric_error = j.at("error").get<double>();
    t.content_uri = j.at("uri").get<std::string>();
    for (const auto& c : j.at("children")) t.children.push_back(tile_from_json(c));
    return t;
}

TileOptions tile_options_of(const BuildOptions& options) {
    TileOptions t;
    t.glb = options.glb;
    t.jpeg_quality = options.jpeg_quality;
    t.max_texture_size = options.max_texture_size;
    t.error_samples = options.error_samples;
    t.tile_triangles = options.tile_triangles;
    return t;
}

// Progress units of the LOD, about half a microsecond of one core each, so that the ETA holds from
// the leaves to the root: a leaf costs about two per triangle (atlas, Draco), an inner tile its
// error samples (the lattice and the reference vertices) and, textured, as many again to bake.
std::uint64_t leaf_tile_work(std::uint64_t triangles) { return 2 * triangles; }
std::uint64_t inner_tile_work(const TileOptions& tile_options, bool textured) {
    return 5 * std::uint64_t(tile_options.error_samples) * (textured ? 2 : 1);
}
bool textured(const Mesh& mesh) {
    if (!mesh.has_uvs()) return false;
    return std::any_of(mesh.materials.begin(), mesh.materials.end(), [](const Material& m) { return m.has_texture(); });
}

// The LOD of one tree held in memory (the whole input, or one bucket): bottom-up by height, all
// nodes of one height in parallel; every tile's glb is written under `partial`. Inner tiles are
// measured against the tree's full-resolution triangles under them. Leaves' indices are consumed;
// on return nodes[i].indices holds tile i's triangles.
std::vector<NodeResult> build_tree(const TileSource& source, std::vector<TileNode>& nodes, const TileOptions& tile_options,
                                   const fs::path& partial, Progress& progress, nlohmann::json* lod_timings) {
    std::vector<NodeResult> results(nodes.size());
    for (std::size_t i = nodes.size(); i-- > 0;) {
        for (int c : nodes[i].children) results[i].height = std::max(results[i].height, results[std::size_t(c)].height + 1);
    }
    const int max_height = results.empty() ? 0 : results[0].height;
    std::vector<std::vector<int>> by_height(std::size_t(max_height) + 1);
    for (std::size_t i = 0; i < nodes.size(); ++i) by_height[std::size_t(results[i].height)].push_back(int(i));
    for (const TileNode& node : nodes) fs::create_directories((partial / tile_name(node.path, node.depth)).parent_path());

    // The full resolution with the leaves in depth-first order, so that every node's is one run of
    // it; its Embree scenes are built once, beside the leaves (which do not need them): the
    // build's serial parts then leave no core idle. Embree's own parallel build runs in the same
    // TBB arena, so the leaves' threads join it as they finish.
    std::vector<TriangleRange> range(nodes.size());
    std::unique_ptr<ReferenceSurface> reference;
    std::vector<std::uint32_t> ordered;
    tbb::task_group building;
    if (nodes.size() > 1) {
        reserve_huge(ordered, source.mesh.indices.size());
        std::function<void(int)> order = [&](int id) {
            TileNode& n = nodes[std::size_t(id)];
            range[std::size_t(id)].first = std::uint32_t(ordered.size() / 3);
            ordered.insert(ordered.end(), n.indices.begin(), n.indices.end());
            for (int c : n.children) order(c);
            range[std::size_t(id)].last = std::uint32_t(ordered.size() / 3);
        };
        order(0);
        building.run([&reference, &source, &ordered] { reference = std::make_unique<ReferenceSurface>(source, std::move(ordered)); });
    }
    const std::uint64_t inner_weight = inner_tile_work(tile_options, textured(source.mesh));
    for (const auto& level : by_height) {
        if (&level - by_height.data() == 1) building.wait();  // before the inner tiles
        StageTimer level_timer("level");
        std::vector<TileTimes> times(level.size());
        tbb::parallel_for(std::size_t(0), level.size(), [&](std::size_t k) {
            const int id = level[k];
            TileNode& node = nodes[std::size_t(id)];
            NodeResult& r = results[std::size_t(id)];
            TileResult tile;
            if (!node.children.empty()) {
                std::vector<std::uint32_t> merged;
                std::vector<double> box_points;
                InnerTileInput input;
                std::size_t children_triangles = 0;
                for (int c : node.children) {
                    const NodeResult& child = results[std::size_t(c)];
                    merged.insert(merged.end(), child.lod_input.begin(), child.lod_input.end());
                    children_triangles += nodes[std::size_t(c)].indices.size() / 3;
                    input.texel_budget += 0.25 * double(child.atlas.width) * double(child.atlas.height);
                    input.child_error = std::max(input.child_error, child.geometric_error);
                    r.texels += child.texels;
                    r.surface_area += child.surface_area;
                    r.full_triangles += child.full_triangles;
                    for (const auto& corner : child.box.corners())
                        box_points.insert(box_points.end(), {corner.x(), corner.y(), corner.z()});
                }
                input.merged = merged;
                input.target_triangles = std::max<std::size_t>(1, children_triangles / kFanOut);
                input.reference = reference.get();
                input.range = range[std::size_t(id)];
                input.reference_triangle_area = r.surface_area / double(std::max<std::size_t>(1, r.full_triangles));
                input.texels = r.texels;
                input.child_box_points = box_points;
                input.height = r.height;
                tile = build_inner_tile(source, input, tile_options);
                // Children keep only what their parent still needs.
                for (int c : node.children) std::vector<std::uint32_t>().swap(results[std::size_t(c)].lod_input);
            } else {
                tile = build_leaf_tile(source, node.indices, tile_options);
                r.texels = tile.texels;
                r.surface_area = tile.surface_area;
                r.full_triangles = node.indices.size() / 3;
                tile.lod_input = tile.indices;
            }
            node.indices = std::move(tile.indices);
            r.lod_input = std::move(tile.lod_input);
            r.geometric_error = tile.geometric_error;
            r.measured_error = tile.measured_error;
            r.box = tile.box;
            r.atlas = tile.atlas;
            r.uri = tile_name(node.path, node.depth);
            write_file_atomic(partial / r.uri, tile.glb);
            r.triangles = tile.triangles;
            r.skirt_triangles = tile.skirt_triangles;
            r.bytes = tile.glb.size();
            r.crc = file_crc(tile.glb);
            times[k] = tile.times;
            progress.advance(node.children.empty() ? leaf_tile_work(r.full_triangles) : inner_weight);
        });
        nlohmann::json timing = level_timer.finish();
        timing["name"] = "lod height " + std::to_string(&level - by_height.data());
        timing["tiles"] = level.size();
        TileTimes sum;
        for (const TileTimes& t : times) sum += t;
        timing["tile_seconds"] = {{"simplify", sum.simplify_s}, {"measure", sum.measure_s}, {"texture", sum.texture_s},
                                  {"jpeg", sum.jpeg_s}, {"glb", sum.glb_s}};
        if (lod_timings) lod_timings->push_back(timing);
    }
    return results;
}

// Work units of build_tree's progress for a partition.
std::uint64_t tree_work(const std::vector<TileNode>& nodes, const TileOptions& tile_options, bool textured) {
    std::uint64_t work = 0;
    for (const TileNode& n : nodes) work += n.children.empty() ? leaf_tile_work(n.indices.size() / 3) : inner_tile_work(tile_options, textured);
    return work;
}

// The same, estimated from a triangle count alone (a bucket not yet partitioned): leaves are
// filled to about three quarters of the budget, and there is one inner tile per kFanOut − 1 leaves.
std::uint64_t estimated_tree_work(std::uint64_t triangles, const TileOptions& tile_options, bool textured) {
    const std::uint64_t leaves = std::max<std::uint64_t>(1, triangles * 4 / (3 * tile_options.tile_triangles));
    return leaf_tile_work(triangles) + (leaves > 1 ? (leaves - 1) / (kFanOut - 1) + 1 : 0) * inner_tile_work(tile_options, textured);
}

Tile make_tile(const std::vector<TileNode>& nodes, const std::vector<NodeResult>& results, int id) {
    Tile t;
    const NodeResult& r = results[std::size_t(id)];
    t.box = r.box;
    t.geometric_error = nodes[std::size_t(id)].children.empty() ? 0.0 : r.geometric_error;
    t.content_uri = r.uri;
    for (int c : nodes[std::size_t(id)].children) t.children.push_back(make_tile(nodes, results, c));
    return t;
}

// Where the georeference comes from: --srs, --origin-lla, else the reconstruction's metadata.xml;
// --origin and control points on top.
Georeference decide_georeference(const BuildOptions& options, nlohmann::json& geo) {
    Georeference georeference;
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
        georeference.srs_from = file->string();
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
    return georeference;
}

void describe_placement(nlohmann::json& geo, const Georeference& georeference, const GeoreferenceResult& placed) {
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
}

// Materials of an out-of-core build, kept beside its buckets so that --resume needs no input.
void write_materials(const fs::path& file, const std::vector<Material>& materials) {
    nlohmann::json j = nlohmann::json::array();
    std::string blob;
    for (const Material& m : materials) {
        j.push_back({{"name", m.name}, {"color", m.color}, {"texture_file", m.texture_file.string()},
                     {"bytes_offset", blob.size()}, {"bytes", m.texture_bytes.size()}, {"colour_table", m.colour_table}});
        blob.append(reinterpret_cast<const char*>(m.texture_bytes.data()), m.texture_bytes.size());
    }
    write_file_atomic(fs::path(file.string() + ".bin"), blob);
    write_file_atomic(file, j.dump());
}

std::vector<Material> read_materials(const fs::path& file) {
    std::ifstream in(file), bin(file.string() + ".bin", std::ios::binary);
    const nlohmann::json j = nlohmann::json::parse(in);
    const std::string blob((std::istreambuf_iterator<char>(bin)), std::istreambuf_iterator<char>());
    std::vector<Material> materials;
    for (const auto& e : j) {
        Material m;
        m.name = e.at("name").get<std::string>();
        m.color = e.at("color").get<std::array<float, 4>>();
        m.texture_file = e.at("texture_file").get<std::string>();
        m.colour_table = e.value("colour_table", std::vector<std::uint8_t>());
        const std::size_t offset = e.at("bytes_offset").get<std::size_t>(), n = e.at("bytes").get<std::size_t>();
        if (offset + n > blob.size()) throw std::runtime_error(file.string() + ".bin: truncated");
        m.texture_bytes.assign(blob.begin() + std::ptrdiff_t(offset), blob.begin() + std::ptrdiff_t(offset + n));
        materials.push_back(std::move(m));
    }
    return materials;
}

std::uint64_t folder_bytes(const fs::path& dir) {
    std::uint64_t bytes = 0;
    std::error_code ec;
    for (auto it = fs::recursive_directory_iterator(dir, ec); !ec && it != fs::recursive_directory_iterator(); it.increment(ec))
        if (it->is_regular_file(ec)) bytes += it->file_size(ec);
    return bytes;
}

// What identifies the input and the options a bucket partition was made for: --resume reuses it
// only when all of these are unchanged.
// The leaves' Draco step: the one given, else chosen from the input (position_step.hpp). A step
// that rounds away the area of many triangles is warned about, given or not.
nlohmann::json decide_position_step(BuildOptions& options, const PositionStepSample& sample) {
    const bool given = options.glb.position_step > 0;
    double median = 0, share = 0;
    if (given) {
        median = median_edge(sample);
        share = collapsed_share(sample, options.glb.position_step);
    } else {
        const PositionStepChoice choice = choose_position_step(sample);
        options.glb.position_step = choice.step;
        median = choice.median_edge;
        share = choice.collapsed_share;
    }
    if (options.glb.draco && share > 1e-3) {
        char message[300];
        std::snprintf(message, sizeof message,
                      "--position-step %g m rounds %.1f %% of the triangles to zero area (median edge %g m); a step of %g m or finer keeps them",
                      options.glb.position_step, 100 * share, median, choose_position_step(sample).step);
        warn(message);
    }
    return {{"step", options.glb.position_step}, {"from", given ? "--position-step" : "input"}, {"median_edge", median},
            {"collapsed_share", share}, {"sampled_triangles", sample.triangles()}};
}

nlohmann::json build_signature(const BuildOptions& options) {
    nlohmann::json inputs = nlohmann::json::array();
    for (const auto& f : options.inputs) {
        std::error_code ec;
        const auto size = fs::file_size(f, ec);
        const auto time = fs::last_write_time(f, ec).time_since_epoch().count();
        inputs.push_back({{"file", fs::absolute(f).string()}, {"size", ec ? 0 : size}, {"mtime", ec ? 0 : time}});
    }
    return {{"inputs", inputs}, {"tile_triangles", options.tile_triangles}, {"memory_limit", options.memory_limit},
            {"srs", options.srs}, {"origin", options.origin ? nlohmann::json(*options.origin) : nlohmann::json()},
            {"origin_lla", options.origin_lla ? nlohmann::json(*options.origin_lla) : nlohmann::json()},
            {"control_points", options.control_points.string()}, {"weld_tolerance", options.weld_tolerance},
            {"draco", options.glb.draco}, {"position_step", options.glb.position_step},
            {"jpeg_quality", options.jpeg_quality}, {"max_texture_size", options.max_texture_size},
            {"error_samples", options.error_samples}, {"colour_balance", options.colour_balance}};
}

// The options a partition's subtrees and top levels are built with, from its signature: every
// stage builds with the partition's options, whatever it is given.
void apply_signature(BuildOptions& options, const nlohmann::json& signature) {
    options.tile_triangles = signature.at("tile_triangles").get<std::size_t>();
    options.glb.draco = signature.at("draco").get<bool>();
    options.glb.position_step = signature.at("position_step").get<double>();
    options.jpeg_quality = signature.at("jpeg_quality").get<int>();
    options.max_texture_size = signature.at("max_texture_size").get<int>();
    options.error_samples = signature.at("error_samples").get<std::size_t>();
    options.colour_balance = signature.at("colour_balance").get<bool>();
}

// The input's accepted oddities while it lives: printed as they come, listed for the report; the
// earlier sink is put back after.
class WarningList {
public:
    WarningList()
        : previous_(set_warning_sink([this](const std::string& message) {
              std::fprintf(stderr, "warning: %s\n", message.c_str());
              list_.push_back(message);
          })) {}
    ~WarningList() { set_warning_sink(std::move(previous_)); }
    WarningList(const WarningList&) = delete;
    WarningList& operator=(const WarningList&) = delete;
    const std::vector<std::string>& list() const { return list_; }

private:
    std::vector<std::string> list_;
    std::function<void(const std::string&)> previous_;
};

// Parts of the input as read; kept in memory while they fit one bucket, else spilled to disk.
struct Ingest {
    std::vector<Mesh> held;
    std::vector<fs::path> staged;
    std::vector<std::array<double, 3>> staged_origin;
    std::vector<Material> materials;  // of all parts, in input order (as append_mesh numbers them)
    std::uint64_t triangles = 0, vertices = 0;
    bool uvs = false, colors = false;
    std::array<double, 6> bounds{INFINITY, INFINITY, INFINITY, -INFINITY, -INFINITY, -INFINITY};

    // Writes `part` to a staging file. Its materials are added to the list, unless it is a chunk of
    // a file whose materials start at `file_base` (added by the caller once the file is read).
    void stage(Mesh& part, const fs::path& work, std::optional<std::uint32_t> file_base = std::nullopt) {
        const auto base = file_base ? *file_base : std::uint32_t(materials.size());
        if (!file_base) materials.insert(materials.end(), part.materials.begin(), part.materials.end());
        std::vector<std::uint32_t> material(part.triangle_count(), 0);
        for (std::size_t t = 0; t < material.size() && t < part.triangle_material.size(); ++t) material[t] = part.triangle_material[t] + base;
        const fs::path file = work / ("stage-" + std::to_string(staged.size()) + ".bin");
        fs::remove(file);
        append_bucket_block(file, part, part.indices, material, part.has_uvs(), part.has_colors());
        staged.push_back(file);
        staged_origin.push_back(part.origin);
        part = Mesh();
    }
};

}  // namespace

std::vector<fs::path> expand_inputs(const std::vector<fs::path>& inputs) {
    std::vector<fs::path> files;
    for (const fs::path& input : inputs) {
        if (!fs::is_directory(input)) {
            files.push_back(input);
            continue;
        }
        const fs::path data = fs::is_directory(input / "Data") ? input / "Data" : input;
        std::vector<fs::path> tiles;
        for (const auto& entry : fs::directory_iterator(data)) {
            if (!entry.is_directory() || entry.path().filename().string().rfind("Tile_", 0) != 0) continue;
            // The tile's own file (Tile_X/Tile_X.obj); other files in the folder are LODs or parts
            // (an .osgb tile's finer PagedLOD levels are read through it).
            for (const char* ext : {".obj", ".ply", ".osgb", ".OBJ", ".PLY", ".OSGB"}) {
                const fs::path file = entry.path() / (entry.path().filename().string() + ext);
                if (fs::is_regular_file(file)) {
                    tiles.push_back(file);
                    break;
                }
            }
        }
        if (tiles.empty())
            throw InputError(input.string() + ": a folder, but no Data/Tile_*/Tile_*.obj, .ply or .osgb in it (ContextCapture layout)");
        std::sort(tiles.begin(), tiles.end());
        files.insert(files.end(), tiles.begin(), tiles.end());
    }
    return files;
}

std::uint64_t bucket_capacity(std::uint64_t memory_limit) {
    // The in-memory build peaks at about 310 bytes per input triangle (mesh, partition, the
    // full-resolution BVHs and edge neighbours, decoded textures, tiles in flight: 3.09 GB for the
    // textured 10 M bench cave, 1.9 GB untextured): 350 leaves a margin, and the 10 M cave's OBJ
    // (estimated from its size at 11.9 M triangles) still goes in memory, as 400 did not.
    return std::max<std::uint64_t>(memory_limit / 350, 4096);
}

// decode_texture's error says "a quarter".
std::uint64_t texture_budget(std::uint64_t memory_limit) { return memory_limit / 4; }

// A subtree's textures, pinned in the cache while it is built (freed past its budget after).
struct PinnedTextures {
    TextureCache& cache;
    std::vector<std::uint32_t> materials;
    PinnedTextures(TextureCache& c, std::vector<std::uint32_t> m) : cache(c), materials(std::move(m)) { cache.pin(materials); }
    ~PinnedTextures() { cache.unpin(materials); }
    PinnedTextures(const PinnedTextures&) = delete;
    PinnedTextures& operator=(const PinnedTextures&) = delete;
};

fs::path default_work_folder(const BuildOptions& options) {
    const fs::path out = fs::absolute(options.output).lexically_normal();
    const fs::path temp_root = options.temp_dir.empty() ? fs::temp_directory_path() : fs::absolute(options.temp_dir);
    char hash[32];
    std::snprintf(hash, sizeof hash, "%016zx", std::hash<std::string>{}(out.string()));
    return temp_root / ("tessera-build-" + std::string(hash));
}

nlohmann::json read_manifest(const fs::path& work) {
    const fs::path file = work / "partition.json";
    std::ifstream in(file);
    if (!in)
        throw InputError(work.string() + " holds no partition (partition.json): run `tessera-build partition INPUT... --work " +
                         work.string() + "` first");
    nlohmann::json manifest = nlohmann::json::parse(in, nullptr, false);
    if (manifest.is_discarded() || !manifest.contains("bucket_triangles") || !manifest.contains("signature"))
        throw InputError(file.string() + ": not a partition manifest of tessera-build");
    return manifest;
}

std::vector<std::size_t> subtrees_largest_first(const nlohmann::json& manifest) {
    const auto triangles = manifest.at("bucket_triangles").get<std::vector<std::uint64_t>>();
    std::vector<std::size_t> ids;
    for (std::size_t b = 0; b < triangles.size(); ++b)
        if (triangles[b] > 0) ids.push_back(b);
    std::stable_sort(ids.begin(), ids.end(), [&](std::size_t a, std::size_t b) { return triangles[a] > triangles[b]; });
    return ids;
}

std::vector<std::size_t> shard_subtrees(const nlohmann::json& manifest, int index, int count) {
    if (count < 1 || index < 0 || index >= count)
        throw InputError("shard " + std::to_string(index) + "/" + std::to_string(count) + ": expected i/N with 0 <= i < N");
    const auto triangles = manifest.at("bucket_triangles").get<std::vector<std::uint64_t>>();
    std::vector<std::uint64_t> load(std::size_t(count), 0);
    std::vector<std::size_t> share;
    for (std::size_t b : subtrees_largest_first(manifest)) {
        const auto k = std::size_t(std::min_element(load.begin(), load.end()) - load.begin());
        load[k] += triangles[b];
        if (k == std::size_t(index)) share.push_back(b);
    }
    return share;
}

nlohmann::json build_tileset(const BuildOptions& options) { return run_build_stage(options, BuildStage{}); }

nlohmann::json run_build_stage(const BuildOptions& given, const BuildStage& stage) {
    const bool staged = stage.kind != BuildStage::all;
    const bool reads_input = stage.kind == BuildStage::all || stage.kind == BuildStage::partition;
    const bool writes_output = stage.kind == BuildStage::all || stage.kind == BuildStage::merge;
    if (staged && stage.work.empty()) throw InputError("no work folder given (--work DIR)");
    BuildOptions options = given;
    nlohmann::json partition;  // the manifest: null while the input is built in memory
    if (reads_input) {
        if (given.inputs.empty()) throw InputError("no input files given");
        options.inputs = expand_inputs(given.inputs);
        if (stage.kind == BuildStage::partition) options.out_of_core = true;
    } else {
        partition = read_manifest(stage.work);
        apply_signature(options, partition["signature"]);
    }
    if (writes_output && options.output.empty()) throw std::runtime_error("no output folder given (-o)");
    if (options.tile_triangles < 64) throw std::runtime_error("--tile-triangles must be at least 64");
    const fs::path out = writes_output ? fs::absolute(options.output).lexically_normal() : fs::path();
    if (writes_output) check_output_folder(out);
    std::optional<tbb::global_control> limit;
    if (options.jobs > 0) limit.emplace(tbb::global_control::max_allowed_parallelism, std::size_t(options.jobs));

    const auto wall_start = std::chrono::steady_clock::now();
    const WarningList warnings;
    if (writes_output) remove_stale_folders(out);
    nlohmann::json report;
    report["generator"] = "tessera-build 0.1.0";
    report["stages"] = nlohmann::json::array();
    const std::uint64_t capacity = bucket_capacity(options.memory_limit);
    const fs::path work = staged ? fs::absolute(stage.work).lexically_normal() : default_work_folder(options);
    const fs::path partition_file = work / "partition.json";
    const nlohmann::json signature = reads_input ? build_signature(options) : partition["signature"];
    std::uint64_t temp_peak = 0;
    std::mutex temp_mutex;
    const auto note_temp = [&] {
        const std::uint64_t bytes = folder_bytes(work);
        std::lock_guard lock(temp_mutex);
        temp_peak = std::max(temp_peak, bytes);
    };

    bool resumed = !reads_input;
    if (reads_input && options.resume && fs::exists(partition_file)) {
        std::ifstream in(partition_file);
        partition = nlohmann::json::parse(in, nullptr, false);
        resumed = !partition.is_discarded() && partition.value("signature", nlohmann::json()) == signature;
        if (!resumed && !options.quiet)
            std::fprintf(stderr, "--resume: %s was made for other inputs or options; building from the start\n",
                         partition_file.c_str());
        if (!resumed) partition = nlohmann::json();
    }
    if (!resumed) {
        if (stage.kind == BuildStage::partition && fs::exists(work) &&
            (!fs::is_directory(work) || (!fs::is_empty(work) && !fs::exists(partition_file))))
            throw InputError(work.string() + " exists, is not empty and holds no partition; refusing to overwrite it");
        std::error_code ec;
        fs::remove_all(work, ec);
        if (!staged) fs::remove_all(fs::path(out.string() + ".partial"), ec);
    }

    Mesh mesh;  // the whole input when it fits one bucket
    GeoreferenceResult placed;
    nlohmann::json geo;
    if (!resumed) try {
        // Stage: read. Parts stay in memory while the input fits one bucket; past that, every part
        // is written to a staging file as it is read, so memory holds one input file at a time.
        StageTimer read_timer("read");
        Georeference georeference = decide_georeference(options, geo);
        Ingest ingest;
        std::vector<std::size_t> part_triangles;
        report["inputs"] = nlohmann::json::array();
        {
            Progress progress("read", options.inputs.size(), options.quiet);
            const auto account = [&](const Mesh& part) {
                ingest.triangles += part.triangle_count();
                ingest.vertices += part.vertex_count();
                ingest.uvs |= part.has_uvs();
                ingest.colors |= part.has_colors();
                if (part.vertex_count() > 0) {
                    const auto b = source_bounds(part, georeference);
                    for (int k = 0; k < 3; ++k) {
                        ingest.bounds[std::size_t(k)] = std::min(ingest.bounds[std::size_t(k)], b[std::size_t(k)]);
                        ingest.bounds[std::size_t(k) + 3] = std::max(ingest.bounds[std::size_t(k) + 3], b[std::size_t(k) + 3]);
                    }
                }
            };
            const auto note_degenerate = [](const fs::path& file, std::size_t degenerate, std::size_t triangles) {
                if (degenerate == triangles)
                    throw InputError(file.string() + ": all " + std::to_string(triangles) +
                                     " faces are degenerate (two corners at one position): no surface to build");
                if (degenerate > 0)
                    warn(file.string() + ": " + std::to_string(degenerate) + " of " + std::to_string(triangles) +
                         " faces are degenerate (two corners at one position) and were dropped");
            };
            for (const auto& file : options.inputs) {
                std::string ext = file.extension().string();
                for (char& c : ext) c = char(std::tolower(static_cast<unsigned char>(c)));
                std::error_code ec;
                const std::uint64_t bytes = fs::file_size(file, ec);
                // An OBJ, PLY or glTF that may not fit (OBJ text takes ~60 bytes or more per
                // triangle, a binary PLY ~24; a glTF declares its count) is read in chunks straight
                // into staging files: memory holds its vertex lists (glTF: one primitive's remap)
                // and one chunk.
                const bool obj = ext == ".obj", ply = ext == ".ply", gltf = ext == ".glb" || ext == ".gltf";
                if ((obj || ply || gltf) && !ec &&
                    (options.out_of_core || !ingest.staged.empty() ||
                     ingest.triangles + (gltf ? gltf_triangle_count(file) : bytes / (obj ? 60 : 24)) > capacity)) {
                    fs::create_directories(work);
                    for (Mesh& held : ingest.held) ingest.stage(held, work);
                    ingest.held.clear();
                    const auto base = std::uint32_t(ingest.materials.size());
                    std::vector<Material> file_materials;
                    const std::uint64_t triangles_before = ingest.triangles, vertices_before = ingest.vertices;
                    std::size_t degenerate = 0, file_triangles = 0;
                    const auto stage_chunk = [&](Mesh& chunk) {
                        file_triangles += chunk.triangle_count();
                        degenerate += drop_degenerate_triangles(chunk);
                        account(chunk);
                        file_materials = chunk.materials;
                        ingest.stage(chunk, work, base);
                    };
                    const auto chunk_triangles = std::size_t(std::min<std::uint64_t>(capacity, 4'000'000));
                    if (obj)
                        read_obj_chunks(file, chunk_triangles, stage_chunk);
                    else if (ply)
                        read_ply_chunks(file, chunk_triangles, stage_chunk);
                    else
                        read_gltf_chunks(file, chunk_triangles, stage_chunk);
                    note_degenerate(file, degenerate, file_triangles);
                    ingest.materials.insert(ingest.materials.end(), file_materials.begin(), file_materials.end());
                    report["inputs"].push_back({{"file", file.string()}, {"triangles", ingest.triangles - triangles_before},
                                                {"vertices", ingest.vertices - vertices_before},
                                                {"materials", file_materials.size()}, {"streamed", true}});
                    note_temp();
                    progress.advance();
                    continue;
                }
                Mesh part = read_mesh(file);
                const std::size_t file_triangles = part.triangle_count();
                note_degenerate(file, drop_degenerate_triangles(part), file_triangles);
                report["inputs"].push_back({{"file", file.string()}, {"triangles", part.triangle_count()},
                                            {"vertices", part.vertex_count()}, {"materials", part.materials.size()}});
                account(part);
                if (!options.out_of_core && ingest.staged.empty() && ingest.triangles <= capacity) {
                    ingest.held.push_back(std::move(part));
                } else {
                    fs::create_directories(work);
                    for (Mesh& held : ingest.held) ingest.stage(held, work);
                    ingest.held.clear();
                    ingest.stage(part, work);
                    note_temp();
                }
                progress.advance();
            }
        }
        if (ingest.triangles == 0) throw InputError("the input has no triangles");
        for (Mesh& part : ingest.held) {
            part_triangles.push_back(part.triangle_count());
            append_mesh(mesh, std::move(part));
            part = Mesh();
        }
        const std::vector<Material>& materials = ingest.staged.empty() ? mesh.materials : ingest.materials;
        std::size_t textures = 0;
        for (const auto& m : materials) textures += m.has_texture();
        report["input"] = {{"triangles", ingest.triangles}, {"vertices", ingest.vertices},
                           {"materials", materials.size()}, {"textures", textures},
                           {"uvs", ingest.uvs}, {"colors", ingest.colors}};
        if (ingest.staged.empty()) report["input"]["origin"] = mesh.origin;
        report["stages"].push_back(read_timer.finish());

        // Stage: georeference — every vertex moves into the tileset's frame before partitioning.
        std::optional<StageTimer> stage_timer(std::in_place, "georeference");
        BorderWelder welder(options.inputs.size() > 1 ? options.weld_tolerance : 0.0);
        std::size_t welded = 0;
        PositionStepSample step_sample;
        // Colour balance is a stage of its own in the report: the georeference stage ends where it starts.
        const auto balance = [&](std::vector<Material>& materials) {
            report["stages"].push_back(stage_timer->finish());
            stage_timer.emplace("colour balance");
            report["colour_balance"] = balance_colours(welder, materials, report["inputs"]);
        };
        if (ingest.staged.empty()) {
            placed = georeference_mesh(mesh, georeference);
            step_sample.add(mesh, mesh.triangle_count());
            report["position_step"] = decide_position_step(options, step_sample);
            std::size_t first = 0;
            for (std::size_t n : part_triangles) {
                welded += welder.weld(mesh, first, first + n);
                first += n;
            }
            if (options.colour_balance) balance(mesh.materials);
        } else {
            // Out of core: one frame for all parts, centred on the whole model's bounds; then a
            // sample of centroids for the bucket tree, and the triangles spilled into buckets.
            georeference.centre = {0.5 * (ingest.bounds[0] + ingest.bounds[3]), 0.5 * (ingest.bounds[1] + ingest.bounds[4]),
                                   0.5 * (ingest.bounds[2] + ingest.bounds[5])};
            std::array<double, 3> origin{0, 0, 0};
            std::vector<float> sample;
            const std::uint64_t sample_target = 1 << 20;
            const std::uint64_t stride = std::max<std::uint64_t>(1, ingest.triangles / sample_target);
            std::uint64_t triangle_counter = 0;
            double vertex_seconds = 0;
            Progress progress("georeference", ingest.staged.size(), options.quiet);
            // The staged parts in order, each read while the one before it is handled.
            const auto for_each_staged = [&](const std::function<void(std::size_t, Mesh&)>& handle) {
                Mesh next = read_bucket(ingest.staged[0], ingest.materials, false);
                for (std::size_t i = 0; i < ingest.staged.size(); ++i) {
                    Mesh part = std::move(next);
                    tbb::parallel_invoke([&] { handle(i, part); },
                                         [&] {
                                             if (i + 1 < ingest.staged.size()) next = read_bucket(ingest.staged[i + 1], ingest.materials, false);
                                         });
                }
            };
            for_each_staged([&](std::size_t i, Mesh& part) {
                part.origin = ingest.staged_origin[i];
                GeoreferenceResult r = georeference_mesh(part, georeference);
                if (r.vertices_per_second > 0) vertex_seconds += double(part.vertex_count()) / r.vertices_per_second;
                if (i == 0) {
                    placed = r;
                    origin = part.origin;
                } else if (part.origin != origin) {
                    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, part.vertex_count(), 1 << 16), [&](const auto& r) {
                        for (std::size_t v = r.begin(); v < r.end(); ++v)
                            for (std::size_t k = 0; k < 3; ++k)
                                part.positions[3 * v + k] = float((part.origin[k] - origin[k]) + double(part.positions[3 * v + k]));
                    });
                    part.origin = origin;
                }
                welded += welder.weld(part, 0, part.triangle_count());
                step_sample.add(part, ingest.triangles);
                // Every stride-th triangle of the whole input (counted over all parts).
                const std::uint64_t first = (stride - triangle_counter % stride) % stride;
                const std::size_t taken = first < part.triangle_count() ? std::size_t((part.triangle_count() - first + stride - 1) / stride) : 0;
                const std::size_t before = sample.size();
                sample.resize(before + 3 * taken);
                tbb::parallel_for(tbb::blocked_range<std::size_t>(0, taken, 1 << 14), [&](const auto& r) {
                    for (std::size_t j = r.begin(); j < r.end(); ++j)
                        triangle_centroid(part, std::size_t(first + j * stride), &sample[before + 3 * j]);
                });
                triangle_counter += part.triangle_count();
                fs::remove(ingest.staged[i]);
                append_bucket_block(ingest.staged[i], part, part.indices, part.triangle_material, part.has_uvs(), part.has_colors());
                progress.advance();
            });
            placed.vertices_per_second = vertex_seconds > 0 ? double(ingest.vertices) / vertex_seconds : 0;
            mesh.origin = origin;
            // Buckets: cells of the sample's k-d tree holding at most half of `capacity` triangles,
            // so that two subtrees can always be built at once within --memory-limit.
            const std::size_t samples = sample.size() / 3;
            const BucketTree tree = make_bucket_tree(std::move(sample),
                                                     std::size_t(0.5 * double(capacity) * double(samples) / double(ingest.triangles)));
            std::vector<std::uint64_t> bucket_triangles(tree.bucket_nodes.size(), 0);
            for_each_staged([&](std::size_t i, Mesh& part) {
                // Each triangle's bucket (on TBB's threads), the triangles gathered per bucket in
                // their order, and every bucket's block built and appended on a thread of its own.
                std::vector<std::uint32_t> bucket_of(part.triangle_count());
                tbb::parallel_for(tbb::blocked_range<std::size_t>(0, part.triangle_count(), 1 << 14), [&](const auto& r) {
                    for (std::size_t t = r.begin(); t < r.end(); ++t) {
                        float c[3];
                        triangle_centroid(part, t, c);
                        bucket_of[t] = std::uint32_t(tree.bucket_of(c));
                    }
                });
                std::vector<std::vector<std::uint32_t>> corners(tree.bucket_nodes.size()), material(tree.bucket_nodes.size());
                for (std::size_t t = 0; t < part.triangle_count(); ++t) {
                    const std::size_t b = bucket_of[t];
                    corners[b].insert(corners[b].end(), &part.indices[3 * t], &part.indices[3 * t] + 3);
                    material[b].push_back(part.triangle_material[t]);
                }
                tbb::parallel_for(std::size_t(0), corners.size(), [&](std::size_t b) {
                    if (material[b].empty()) return;
                    append_bucket_block(work / ("bucket-" + std::to_string(b) + ".bin"), part, corners[b], material[b], ingest.uvs,
                                        ingest.colors);
                    bucket_triangles[b] += material[b].size();
                }, tbb::simple_partitioner());
                note_temp();
                fs::remove(ingest.staged[i]);
            });
            describe_placement(geo, georeference, placed);
            geo["welded_border_vertices"] = welded;
            report["georeference"] = geo;
            report["position_step"] = decide_position_step(options, step_sample);
            if (options.colour_balance) balance(ingest.materials);
            write_materials(work / "materials.json", ingest.materials);
            nlohmann::json subtrees = nlohmann::json::array();
            for (std::size_t b = 0; b < tree.bucket_nodes.size(); ++b)
                subtrees.push_back({{"id", b}, {"triangles", bucket_triangles[b]},
                                    {"path", tree.nodes[std::size_t(tree.bucket_nodes[b])].path}});
            partition = {{"signature", signature}, {"tree", tree.to_json()}, {"bucket_triangles", bucket_triangles},
                         {"subtrees", subtrees},
                         {"origin", origin}, {"georeference", geo}, {"inputs", report["inputs"]}, {"input", report["input"]},
                         {"colour_balance", report.value("colour_balance", nlohmann::json())},
                         {"position_step", report["position_step"]}};
            write_file_atomic(partition_file, partition.dump());
        }
        if (ingest.staged.empty()) {
            describe_placement(geo, georeference, placed);
            geo["welded_border_vertices"] = welded;
            report["georeference"] = geo;
        }
        report["stages"].push_back(stage_timer->finish());
    } catch (...) {
        std::error_code ec;
        fs::remove_all(work, ec);  // an unfinished partition cannot be resumed
        throw;
    }
    if (!resumed && !partition.is_null()) {
        partition["stages"] = report["stages"];  // read and georeference, for the merge's report
        partition["warnings"] = warnings.list();
        write_file_atomic(partition_file, partition.dump());
    }
    if (stage.kind == BuildStage::partition) return partition;
    if (!partition.is_null()) {
        if (stage.kind == BuildStage::merge) report["stages"] = partition.value("stages", nlohmann::json::array());
        report["georeference"] = partition["georeference"];
        report["inputs"] = partition["inputs"];
        report["input"] = partition["input"];
        if (!partition["colour_balance"].is_null()) report["colour_balance"] = partition["colour_balance"];
        if (partition.contains("position_step")) {
            report["position_step"] = partition["position_step"];
            options.glb.position_step = partition["position_step"]["step"].get<double>();
        }
        placed.root_transform = partition["georeference"]["root_transform"].get<std::array<double, 16>>();
        mesh.origin = partition["origin"].get<std::array<double, 3>>();
    }
    const TileOptions tile_options = tile_options_of(options);
    const bool out_of_core = !partition.is_null();
    // Where the tiles are written: beside the output, or (stages) in the shared work folder.
    const fs::path partial = staged        ? work / "tiles"
                             : out_of_core ? fs::path(out.string() + ".partial")
                                           : fs::path(out.string() + ".partial-" + std::to_string(::getpid()));
    if (!out_of_core) fs::remove_all(partial);
    fs::create_directories(partial / "Data");
    nlohmann::json tiles = nlohmann::json::array();
    Tileset tileset;
    std::size_t tile_count = 0;
    try {
        if (!out_of_core) {
            // Stage: partition.
            StageTimer partition_timer("partition");
            std::vector<TileNode> nodes = partition_kdtree(mesh, options.tile_triangles);
            report["stages"].push_back(partition_timer.finish());

            // Stage: lod.
            StageTimer lod_timer("lod");
            TextureCache texture_cache(mesh, texture_budget(options.memory_limit));
            std::vector<std::uint32_t> vertex_material;
            std::vector<std::uint8_t> open_boundary;
            // Side by side on TBB's threads: the open border, the vertex materials, and the source
            // textures decoded (one task each; the full-resolution surface needs them all).
            tbb::parallel_invoke([&] { open_boundary = open_boundary_vertices(mesh); },
                                 [&] { vertex_material = vertex_materials(mesh); },
                                 [&] {
                                     tbb::parallel_for(std::size_t(0), mesh.materials.size(), [&](std::size_t m) {
                                         if (mesh.has_uvs() && mesh.materials[m].has_texture()) texture_cache.get(std::uint32_t(m), 0);
                                     });
                                 });
            const TileSource source{mesh, vertex_material, texture_cache, open_boundary};
            nlohmann::json lod_timings = nlohmann::json::array();
            std::vector<NodeResult> results;
            {
                Progress progress("lod", tree_work(nodes, tile_options, textured(mesh)), options.quiet, nodes.size(), "tiles");
                results = build_tree(source, nodes, tile_options, partial, progress, &lod_timings);
            }
            report["stages"].push_back(lod_timer.finish());
            report["stages"].back()["heights"] = lod_timings;  // leaves first
            tileset.root = make_tile(nodes, results, 0);
            for (std::size_t i = 0; i < nodes.size(); ++i)
                tiles.push_back(tile_record(results[i].uri, nodes[i].depth, nodes[i].children.empty(), results[i]));
            tile_count = nodes.size();
        } else {
            // Stage: buckets — each an independent subtree built in memory; its result (the
            // subtree, its tiles' records, the root tile's triangles) is written last, atomically,
            // so that --resume skips it.
            StageTimer bucket_timer("buckets");
            const BucketTree tree = BucketTree::from_json(partition["tree"]);
            const auto bucket_triangles = partition["bucket_triangles"].get<std::vector<std::uint64_t>>();
            const std::vector<Material> materials = read_materials(work / "materials.json");
            Mesh materials_only;
            materials_only.materials = materials;
            TextureCache texture_cache(materials_only, texture_budget(options.memory_limit), texture_budget(options.memory_limit));
            const bool textured_input = report["input"].value("uvs", false) &&
                                        std::any_of(materials.begin(), materials.end(), [](const Material& m) { return m.has_texture(); });
            const auto result_file = [&](std::size_t b) { return work / ("bucket-" + std::to_string(b) + ".json"); };
            // Subtree b's result, or why it cannot be used: unreadable, or a file it finished is not
            // as written (`crc`: read and checksummed, else its size alone).
            const auto read_result = [&](std::size_t b, bool crc, std::string& problem) {
                std::ifstream in(result_file(b));
                nlohmann::json result = nlohmann::json::parse(in, nullptr, false);
                if (result.is_discarded() || !result.is_object() || !result.contains("files") || !result.contains("root_file")) {
                    problem = result_file(b).string() + " is not a subtree result of this tessera-build (damaged?)";
                    return result;
                }
                try {
                    problem = finished_file_problem(work, result["root_file"], crc);
                    for (const auto& f : result["files"])
                        if (problem.empty()) problem = finished_file_problem(partial, f, crc);
                } catch (const nlohmann::json::exception& e) {
                    problem = result_file(b).string() + ": " + e.what();
                }
                return result;
            };
            std::atomic<std::size_t> skipped{0}, built{0};
            int concurrent_max = 0;  // subtrees built at once, at most
            // One subtree: built in memory like a small input; what the top levels need of it is
            // its root's locked-border LOD input (as an inner tile's parent gets it), in
            // bucket-B.root, and its result file, written last.
            const auto build_bucket = [&](std::size_t b, Progress& progress) {
                const auto bucket_start = std::chrono::steady_clock::now();
                const BucketTree::Node& bn = tree.nodes[std::size_t(tree.bucket_nodes[b])];
                Mesh bucket = read_bucket(work / ("bucket-" + std::to_string(b) + ".bin"), materials);
                bucket.origin = mesh.origin;
                std::vector<TileNode> nodes = partition_kdtree(bucket, options.tile_triangles);
                for (TileNode& n : nodes) {
                    n.path = bn.path + n.path;
                    n.depth += bn.depth;
                }
                const std::vector<std::uint32_t> vertex_material = vertex_materials(bucket);
                const TileSource source{bucket, vertex_material, texture_cache};
                const PinnedTextures pinned(texture_cache, used_textures(bucket, bucket.triangle_material));
                std::vector<NodeResult> results = build_tree(source, nodes, tile_options, partial, progress, nullptr);
                nlohmann::json records = nlohmann::json::array();
                for (std::size_t i = 0; i < nodes.size(); ++i)
                    records.push_back(tile_record(results[i].uri, nodes[i].depth, nodes[i].children.empty(), results[i]));
                const std::vector<std::uint32_t>& lod_input = results[0].lod_input;
                std::vector<std::uint32_t> root_material;
                for (std::size_t i = 0; i < lod_input.size(); i += 3) root_material.push_back(vertex_material[lod_input[i]]);
                const fs::path root_file = work / ("bucket-" + std::to_string(b) + ".root");
                fs::remove(root_file);
                append_bucket_block(root_file, bucket, lod_input, root_material, bucket.has_uvs(), bucket.has_colors());
                // What --resume verifies before it reuses the subtree: every file it finished.
                nlohmann::json files = nlohmann::json::array();
                for (const NodeResult& r : results) files.push_back(finished_file(r.uri, r.bytes, r.crc));
                const std::vector<std::uint8_t> root_bytes = file_bytes(root_file);
                const nlohmann::json root_record = finished_file(root_file.filename().string(), root_bytes.size(), file_crc(root_bytes));
                const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - bucket_start).count();
                const nlohmann::json result = {{"tile", tile_to_json(make_tile(nodes, results, 0))}, {"tiles", records},
                                               {"height", results[0].height}, {"error", results[0].geometric_error},
                                               {"leaf", nodes[0].children.empty()}, {"box", results[0].box.to_array()},
                                               {"root_triangles", root_material.size()},
                                               {"tile_triangles", nodes[0].indices.size() / 3}, {"wall_s", seconds},
                                               {"files", files}, {"root_file", root_record}};
                note_temp();
                write_file_atomic(result_file(b), result.dump());
                const std::size_t done = ++built;
                if (const char* stop = std::getenv("TESSERA_TEST_EXIT_AFTER_BUCKETS"); stop && std::size_t(std::atoll(stop)) == done)
                    std::_Exit(75);  // test hook: an interrupted build, as if killed
            };
            if (stage.kind != BuildStage::merge) {
                // Which subtrees: the given share, or all, largest first; or what `next` hands out.
                const std::vector<std::size_t> share = stage.share.empty() ? subtrees_largest_first(partition) : stage.share;
                std::uint64_t total = 0;
                for (std::size_t b : stage.next ? subtrees_largest_first(partition) : share)
                    total += estimated_tree_work(bucket_triangles.at(b), tile_options, textured_input);
                std::atomic<std::size_t> position{0};
                const std::function<std::optional<std::size_t>()> next =
                    stage.next ? stage.next : std::function<std::optional<std::size_t>()>([&]() -> std::optional<std::size_t> {
                        const std::size_t k = position++;
                        if (k < share.size()) return share[k];
                        return std::nullopt;
                    });
                // Up to --jobs subtrees at once (TBB's threads shared among them), while their
                // triangles together fit the --memory-limit budget; one always runs.
                const std::uint64_t budget = capacity;
                std::mutex mutex;
                std::condition_variable released;
                std::uint64_t in_use = 0;
                int running = 0;
                std::exception_ptr failure;
                Progress progress("lod", total, options.quiet);
                const auto worker = [&] {
                    try {
                        for (;;) {
                            {
                                std::lock_guard lock(mutex);
                                if (failure) return;
                            }
                            const std::optional<std::size_t> id = next();
                            if (!id) return;
                            const std::size_t b = *id;
                            if (b >= bucket_triangles.size() || bucket_triangles[b] == 0)
                                throw std::runtime_error("subtree " + std::to_string(b) + " is not in the partition");
                            const std::uint64_t n = bucket_triangles[b];
                            if (fs::exists(result_file(b))) {
                                std::string problem;
                                read_result(b, true, problem);
                                if (problem.empty()) {
                                    ++skipped;
                                    progress.advance(estimated_tree_work(n, tile_options, textured_input));
                                    continue;
                                }
                                warn("--resume: subtree " + std::to_string(b) + " is built again: " + problem);
                                fs::remove(result_file(b));
                            }
                            {
                                std::unique_lock lock(mutex);
                                released.wait(lock, [&] { return running == 0 || in_use + n <= budget || failure; });
                                if (failure) return;
                                in_use += n;
                                concurrent_max = std::max(concurrent_max, ++running);
                            }
                            const auto release = [&] {
                                std::lock_guard lock(mutex);
                                in_use -= n;
                                --running;
                                released.notify_all();
                            };
                            try {
                                build_bucket(b, progress);
                            } catch (...) {
                                release();
                                throw;
                            }
                            release();
                        }
                    } catch (...) {
                        std::lock_guard lock(mutex);
                        if (!failure) failure = std::current_exception();
                        released.notify_all();
                    }
                };
                const unsigned cores = std::max(1u, std::thread::hardware_concurrency());
                const std::size_t concurrency =
                    std::min<std::size_t>(options.jobs > 0 ? std::size_t(options.jobs) : cores, std::max<std::size_t>(1, stage.next ? cores : share.size()));
                std::vector<std::thread> threads;
                for (std::size_t k = 1; k < concurrency; ++k) threads.emplace_back(worker);
                worker();
                for (std::thread& t : threads) t.join();
                if (failure) std::rethrow_exception(failure);
            }
            report["stages"].push_back(bucket_timer.finish());
            report["stages"].back()["buckets"] = {{"count", tree.bucket_nodes.size()}, {"built", built.load()}, {"resumed", skipped.load()},
                                                  {"capacity_triangles", capacity}, {"concurrent_max", concurrent_max}};
            if (stage.kind == BuildStage::subtrees) {
                report["wall_s"] = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
                report["peak_rss_mb"] = peak_rss_mb();
                return report;
            }
            std::vector<std::size_t> missing;
            for (std::size_t b = 0; b < bucket_triangles.size(); ++b)
                if (bucket_triangles[b] > 0 && !fs::exists(result_file(b))) missing.push_back(b);
            if (!missing.empty()) {
                std::string list;
                for (std::size_t k = 0; k < missing.size() && k < 10; ++k) list += (k ? ", " : "") + std::to_string(missing[k]);
                throw std::runtime_error(std::to_string(missing.size()) + " of the subtrees are not built yet (" + list +
                                         (missing.size() > 10 ? ", …" : "") + "): run `tessera-build subtrees --work " +
                                         work.string() + "` for them first");
            }

            // Stage: top — the levels above the buckets, built like inner tiles from the buckets'
            // roots' LOD inputs (their borders kept, so that neighbouring buckets weld). Their
            // error is measured against those surfaces and adds the roots' own declared error: an
            // upper bound of the distance to the full resolution (triangle inequality).
            StageTimer top_timer("top");
            std::vector<nlohmann::json> bucket_result(tree.bucket_nodes.size());
            const fs::path roots_file = work / "roots.bin";
            fs::remove(roots_file);
            {
                std::ofstream roots(roots_file, std::ios::binary);
                for (std::size_t b = 0; b < tree.bucket_nodes.size(); ++b) {
                    if (bucket_triangles[b] == 0) continue;
                    std::string problem;
                    bucket_result[b] = read_result(b, false, problem);
                    if (!problem.empty())
                        throw std::runtime_error("subtree " + std::to_string(b) + ": " + problem + ": build it again (--resume, or `tessera-build subtrees --work " +
                                                 work.string() + "`)");
                    std::ifstream root(work / ("bucket-" + std::to_string(b) + ".root"), std::ios::binary);
                    roots << root.rdbuf();
                }
            }
            Mesh top = read_bucket(roots_file, materials);
            top.origin = mesh.origin;
            const std::vector<std::uint32_t> vertex_material = vertex_materials(top);
            const TileSource source{top, vertex_material, texture_cache};
            const PinnedTextures pinned(texture_cache, used_textures(top, top.triangle_material));
            const int top_texture_level = texture_cache.coarsen_to_fit(pinned.materials, texture_budget(options.memory_limit));
            // Per tree node: its LOD input's triangles in `top`, its tile's triangle count, declared
            // error, box, height.
            struct TopNode {
                std::vector<std::uint32_t> indices;
                std::size_t tile_triangles = 0;
                NodeResult r;
                bool present = false;
            };
            std::vector<TopNode> top_nodes(tree.nodes.size());
            std::size_t first = 0;
            double subtree_seconds = 0;
            for (std::size_t b = 0; b < tree.bucket_nodes.size(); ++b) {
                if (bucket_triangles[b] == 0) continue;
                TopNode& t = top_nodes[std::size_t(tree.bucket_nodes[b])];
                const std::size_t n = bucket_result[b]["root_triangles"].get<std::size_t>();
                t.indices.assign(top.indices.begin() + std::ptrdiff_t(3 * first), top.indices.begin() + std::ptrdiff_t(3 * (first + n)));
                first += n;
                t.tile_triangles = bucket_result[b]["tile_triangles"].get<std::size_t>();
                subtree_seconds += bucket_result[b].value("wall_s", 0.0);
                t.r.geometric_error = bucket_result[b]["error"].get<double>();
                t.r.box = box_from_array(bucket_result[b]["box"].get<std::array<double, 12>>());
                t.r.height = bucket_result[b]["height"].get<int>();
                t.present = true;
                for (const auto& rec : bucket_result[b]["tiles"]) tiles.push_back(rec);
                tile_count += bucket_result[b]["tiles"].size();
            }
            // The subtrees' own wall seconds, summed (built by other processes when merging).
            for (auto& st : report["stages"])
                if (st.contains("buckets")) st["buckets"]["subtree_wall_s"] = subtree_seconds;
            // Levels above the buckets, lowest first: a node is built once all its children are.
            std::vector<std::vector<int>> by_height;
            std::function<int(int)> place = [&](int id) {  // returns the node's level, -1 for a bucket or an empty node
                const auto& n = tree.nodes[std::size_t(id)];
                if (n.children.empty()) return -1;
                TopNode& t = top_nodes[std::size_t(id)];
                int level = 0;
                for (int c : n.children) {
                    const int child_level = place(c);
                    if (!top_nodes[std::size_t(c)].present) continue;
                    t.present = true;
                    t.r.height = std::max(t.r.height, top_nodes[std::size_t(c)].r.height + 1);
                    level = std::max(level, child_level + 1);
                }
                if (!t.present) return -1;
                if (by_height.size() <= std::size_t(level)) by_height.resize(std::size_t(level) + 1);
                by_height[std::size_t(level)].push_back(id);
                return level;
            };
            place(0);
            for (const auto& level : by_height) {
                tbb::parallel_for_each(level.begin(), level.end(), [&](int id) {
                    const auto& n = tree.nodes[std::size_t(id)];
                    TopNode& t = top_nodes[std::size_t(id)];
                    std::vector<std::uint32_t> merged;
                    std::vector<double> box_points;
                    InnerTileInput input;
                    std::size_t children_triangles = 0;
                    for (int c : n.children) {
                        const TopNode& child = top_nodes[std::size_t(c)];
                        if (!child.present) continue;
                        merged.insert(merged.end(), child.indices.begin(), child.indices.end());
                        children_triangles += child.tile_triangles;
                        input.child_error = std::max(input.child_error, child.r.geometric_error);
                        for (const auto& corner : child.r.box.corners())
                            box_points.insert(box_points.end(), {corner.x(), corner.y(), corner.z()});
                    }
                    // The children's tiles are the reference here (the full resolution is in the buckets).
                    const ReferenceSurface reference(source, merged);
                    const LocalMesh local = make_local(top, merged);
                    input.merged = merged;
                    input.target_triangles = std::max<std::size_t>(1, children_triangles / kFanOut);
                    input.reference = &reference;
                    input.range = {0, std::uint32_t(merged.size() / 3)};
                    input.reference_triangle_area = surface_area(local.positions, local.indices) / double(std::max<std::size_t>(1, merged.size() / 3));
                    input.texels = texel_area(top, vertex_material, local, texture_cache);
                    input.reference_error = input.child_error;
                    input.child_box_points = box_points;
                    input.height = t.r.height;
                    TileResult tile = build_inner_tile(source, input, tile_options);
                    t.tile_triangles = tile.indices.size() / 3;
                    t.indices = std::move(tile.lod_input);
                    for (int c : n.children) std::vector<std::uint32_t>().swap(top_nodes[std::size_t(c)].indices);
                    t.r.geometric_error = tile.geometric_error;
                    t.r.measured_error = tile.measured_error;
                    t.r.box = tile.box;
                    t.r.atlas = tile.atlas;
                    t.r.uri = tile_name(n.path, n.depth);
                    fs::create_directories((partial / t.r.uri).parent_path());
                    write_file_atomic(partial / t.r.uri, tile.glb);
                    t.r.triangles = tile.triangles;
                    t.r.skirt_triangles = tile.skirt_triangles;
                    t.r.bytes = tile.glb.size();
                });
                for (int id : level) {
                    tiles.push_back(tile_record(top_nodes[std::size_t(id)].r.uri, tree.nodes[std::size_t(id)].depth, false,
                                                top_nodes[std::size_t(id)].r));
                    ++tile_count;
                }
            }
            std::function<Tile(int)> top_tile = [&](int id) {
                const auto& n = tree.nodes[std::size_t(id)];
                if (n.children.empty()) return tile_from_json(bucket_result[std::size_t(n.bucket)]["tile"]);
                const TopNode& t = top_nodes[std::size_t(id)];
                Tile tile;
                tile.box = t.r.box;
                tile.geometric_error = t.r.geometric_error;
                tile.content_uri = t.r.uri;
                for (int c : n.children)
                    if (top_nodes[std::size_t(c)].present) tile.children.push_back(top_tile(c));
                return tile;
            };
            tileset.root = top_tile(0);
            report["stages"].push_back(top_timer.finish());
            report["stages"].back()["source_texture_level"] = top_texture_level;  // 2^level: the finest texels baked from
        }

        // Stage: tileset.json and report.
        StageTimer write_timer("write");
        // The root transform maps the mesh's frame (floats relative to mesh.origin) to ECEF, or
        // back to the model's frame when it is LOCAL; georeference_mesh decided it.
        const Eigen::Matrix4d frame = Eigen::Map<const Eigen::Matrix4d>(placed.root_transform.data());
        std::array<double, 16> transform;
        Eigen::Map<Eigen::Matrix4d>(transform.data()) = frame;
        if (frame != Eigen::Matrix4d::Identity()) tileset.root.transform = transform;
        const double diagonal = 2.0 * tileset.root.box.half_axes.rowwise().norm().norm();
        tileset.geometric_error = std::max(diagonal, tileset.root.geometric_error * 2.0);
        tileset.asset_extras = {{"tessera", {{"origin", mesh.origin}, {"tileTriangles", options.tile_triangles}}}};

        if (out_of_core) std::sort(tiles.begin(), tiles.end(), [](const nlohmann::json& a, const nlohmann::json& b) {
            return std::pair(a["depth"].get<int>(), a["uri"].get<std::string>()) < std::pair(b["depth"].get<int>(), b["uri"].get<std::string>());
        });
        nlohmann::json levels = nlohmann::json::array();
        std::size_t total_bytes = 0, total_triangles = 0;
        std::map<int, nlohmann::json> per_depth;
        for (const auto& t : tiles) {
            const int depth = t["depth"].get<int>();
            const double error = t["geometric_error"].get<double>();
            auto& l = per_depth[depth];
            if (l.is_null())
                l = {{"depth", depth}, {"tiles", 0}, {"triangles", 0}, {"bytes", 0},
                     {"geometric_error_min", error}, {"geometric_error_max", error}, {"texture_shift_max", 0}};
            l["tiles"] = l["tiles"].get<std::size_t>() + 1;
            l["triangles"] = l["triangles"].get<std::size_t>() + t["triangles"].get<std::size_t>();
            l["bytes"] = l["bytes"].get<std::size_t>() + t["bytes"].get<std::size_t>();
            l["geometric_error_min"] = std::min(l["geometric_error_min"].get<double>(), error);
            l["geometric_error_max"] = std::max(l["geometric_error_max"].get<double>(), error);
            l["texture_shift_max"] = std::max(l["texture_shift_max"].get<int>(), t["texture_shift"].get<int>());
            add_fidelity_figures(l, t);
            total_bytes += t["bytes"].get<std::size_t>();
            total_triangles += t["triangles"].get<std::size_t>();
        }
        for (auto& [depth, l] : per_depth) levels.push_back(finish_fidelity_figures(l));
        report["levels"] = levels;
        report["tile_count"] = tile_count;
        report["triangles_output"] = total_triangles;
        report["bytes_output"] = total_bytes;
        report["tiles"] = tiles;
        report["options"] = {{"tile_triangles", options.tile_triangles}, {"draco", options.glb.draco},
                             {"position_step", options.glb.position_step}, {"jpeg_quality", options.jpeg_quality},
                             {"max_texture_size", options.max_texture_size}, {"jobs", options.jobs},
                             {"memory_limit", options.memory_limit}, {"colour_balance", options.colour_balance}};
        // A resumed partition's warnings were given by the process that read the input.
        report["warnings"] = resumed ? partition.value("warnings", nlohmann::json::array()) : nlohmann::json::array();
        for (const std::string& w : warnings.list()) report["warnings"].push_back(w);
        report["out_of_core"] = out_of_core;
        report["resumed"] = resumed && reads_input;
        report["stages"].push_back(write_timer.finish());
        const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
        report["wall_s"] = wall;
        report["cpu_s"] = process_cpu_seconds();
        report["peak_rss_mb"] = peak_rss_mb();
        report["temp_disk_peak_mb"] = double(temp_peak) / (1024.0 * 1024.0);
        const double input_triangles = double(report["input"]["triangles"].get<std::uint64_t>());
        report["triangles_per_second"] = input_triangles / wall;
        for (auto& stage : report["stages"])
            if (stage["wall_s"].get<double>() > 0) stage["triangles_per_second"] = input_triangles / stage["wall_s"].get<double>();
        if (out_of_core) {
            // Temporary files of a killed process (write_file_atomic's NAME.tmp-PID) are no tiles.
            std::vector<fs::path> stray;
            for (const auto& e : fs::recursive_directory_iterator(partial))
                if (e.is_regular_file() && e.path().filename().string().find(".tmp-") != std::string::npos) stray.push_back(e.path());
            for (const fs::path& f : stray) fs::remove(f);
        }
        write_file_atomic(partial / "build-report.json", report.dump(2));
        write_file_atomic(partial / "tileset.json", to_json(tileset).dump(1));  // last: its presence means complete
        if (staged) {
            // The tiles are in the work folder, perhaps on another filesystem: moved beside the
            // output first, then put in place of it.
            const fs::path beside = fs::path(out.string() + ".partial-" + std::to_string(::getpid()));
            fs::remove_all(beside);
            if (out.has_parent_path()) fs::create_directories(out.parent_path());
            move_folder(partial, beside);
            commit_output(beside, out);
        } else {
            commit_output(partial, out);
        }
        std::error_code ec;
        fs::remove_all(work, ec);
    } catch (...) {
        // An out-of-core build keeps its finished buckets for --resume; a small one leaves nothing.
        std::error_code ec;
        if (!out_of_core) fs::remove_all(partial, ec);
        throw;
    }
    return report;
}

}  // namespace tessera
