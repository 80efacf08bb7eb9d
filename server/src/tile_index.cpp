#include "tessera/server/tile_index.hpp"

#include "tessera/server/sha256.hpp"
#include "tessera/server/static_files.hpp"

#include <sys/stat.h>

#include <Eigen/Dense>

#include <fstream>
#include <sstream>
#include <stdexcept>

namespace tessera::server {
namespace {

using nlohmann::json;

void walk(const json& node, const Eigen::Matrix4d& parent, const std::string& path, int depth, TileIndex& out) {
    // The root transform places the tileset (in ECEF, or at its input origin); annotations are below it.
    const Eigen::Matrix4d m = depth == 0 ? parent : Eigen::Matrix4d(parent * node_transform(node));
    TileInfo tile;
    tile.path = path;
    tile.depth = depth;
    if (node.contains("content") && node["content"].is_object() && node["content"].contains("uri") && node["content"]["uri"].is_string())
        tile.uri = node["content"]["uri"].get<std::string>();
    if (node.contains("boundingVolume")) tile.volume = bounding_region(node["boundingVolume"], m);
    const bool has_children = node.contains("children") && node["children"].is_array() && !node["children"].empty();
    tile.leaf = !has_children;
    out.tiles.push_back(std::move(tile));
    if (!has_children) return;
    for (std::size_t i = 0; i < node["children"].size(); ++i)
        if (node["children"][i].is_object()) walk(node["children"][i], m, path + "/" + std::to_string(i), depth + 1, out);
}

}  // namespace

Eigen::Matrix4d node_transform(const json& node) {
    Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
    if (node.contains("transform") && node["transform"].is_array() && node["transform"].size() == 16)
        for (int i = 0; i < 16; ++i)
            if (node["transform"][static_cast<std::size_t>(i)].is_number())
                m(i % 4, i / 4) = node["transform"][static_cast<std::size_t>(i)].get<double>();  // column-major
    return m;
}

std::optional<Region> bounding_region(const json& bv, const Eigen::Matrix4d& m) {
    auto numbers = [](const json& a, std::size_t n) {
        if (!a.is_array() || a.size() != n) return false;
        for (const auto& v : a)
            if (!v.is_number()) return false;
        return true;
    };
    Eigen::Vector3d center, half[3];
    if (bv.contains("box") && numbers(bv["box"], 12)) {
        const auto& b = bv["box"];
        center = {b[0].get<double>(), b[1].get<double>(), b[2].get<double>()};
        for (std::size_t k = 0; k < 3; ++k)
            half[k] = {b[3 + 3 * k].get<double>(), b[4 + 3 * k].get<double>(), b[5 + 3 * k].get<double>()};
    } else if (bv.contains("sphere") && numbers(bv["sphere"], 4)) {
        const auto& s = bv["sphere"];
        center = {s[0].get<double>(), s[1].get<double>(), s[2].get<double>()};
        const double r = s[3].get<double>();
        half[0] = {r, 0, 0};
        half[1] = {0, r, 0};
        half[2] = {0, 0, r};
    } else {
        return std::nullopt;
    }
    const Eigen::Matrix3d r = m.topLeftCorner<3, 3>();
    const Eigen::Vector3d c = r * center + m.topRightCorner<3, 1>();
    std::array<Point3, 3> axes;
    for (int k = 0; k < 3; ++k) {
        const Eigen::Vector3d h = r * half[k];
        axes[static_cast<std::size_t>(k)] = {h.x(), h.y(), h.z()};
    }
    return box_region({c.x(), c.y(), c.z()}, axes);
}

TileIndex read_tile_index(const std::filesystem::path& tileset_json) {
    std::ifstream in(tileset_json, std::ios::binary);
    if (!in) throw std::runtime_error("cannot read " + tileset_json.string());
    std::ostringstream text;
    text << in.rdbuf();
    json tileset;
    try {
        tileset = json::parse(text.str());
    } catch (const json::parse_error& e) {
        throw std::runtime_error(tileset_json.string() + " is not valid JSON: " + e.what());
    }
    TileIndex out;
    if (tileset.is_object() && tileset.contains("root") && tileset["root"].is_object())
        walk(tileset["root"], Eigen::Matrix4d::Identity(), "root", 0, out);
    // The version covers the content files too: a tile rewritten in place changes the geometry.
    std::string fingerprint = text.str();
    for (const auto& t : out.tiles) {
        if (t.uri.empty()) continue;
        struct stat st {};
        const auto file = tileset_json.parent_path() / t.uri;
        fingerprint += "\n" + t.uri + " " +
                       (::stat(file.c_str(), &st) == 0
                            ? make_etag(static_cast<std::uint64_t>(st.st_size),
                                        static_cast<std::int64_t>(st.st_mtim.tv_sec) * 1'000'000'000 + st.st_mtim.tv_nsec)
                            : std::string("missing"));
    }
    out.version = sha256_hex(fingerprint).substr(0, 20);
    return out;
}

const TileInfo* find_tile(const TileIndex& index, const std::string& tileset, std::string ref) {
    for (const auto& t : index.tiles)
        if (t.path == ref) return &t;
    for (const char* scheme : {"http://", "https://"})
        if (ref.starts_with(scheme)) {
            const auto slash = ref.find('/', std::string(scheme).size());
            ref = slash == std::string::npos ? "" : ref.substr(slash);
        }
    if (const auto q = ref.find_first_of("?#"); q != std::string::npos) ref.resize(q);
    const std::string prefix = "/tilesets/" + tileset + "/";
    if (ref.starts_with(prefix)) ref = ref.substr(prefix.size());
    auto plain = [](std::string u) { return u.starts_with("./") ? u.substr(2) : u; };
    ref = plain(ref);
    if (ref.empty()) return nullptr;
    for (const auto& t : index.tiles)
        if (!t.uri.empty() && plain(t.uri) == ref) return &t;
    return nullptr;
}

}  // namespace tessera::server
