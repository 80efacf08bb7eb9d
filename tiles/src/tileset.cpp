#include "tessera/tileset.hpp"

#include <fcntl.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <sstream>
#include <unistd.h>

#include <proj.h>

namespace tessera {

OrientedBox OrientedBox::fit(std::span<const double> xyz, double min_half_extent) {
    OrientedBox box;
    const std::size_t n = xyz.size() / 3;
    if (n == 0) {
        box.half_axes = Eigen::Matrix3d::Identity() * min_half_extent;
        return box;
    }
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    for (std::size_t i = 0; i < n; ++i) mean += Eigen::Vector3d(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]);
    mean /= double(n);
    Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
    for (std::size_t i = 0; i < n; ++i) {
        Eigen::Vector3d d = Eigen::Vector3d(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]) - mean;
        cov += d * d.transpose();
    }
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> solver(cov);
    Eigen::Matrix3d pca = solver.eigenvectors();
    if (!pca.allFinite()) pca = Eigen::Matrix3d::Identity();
    // Right-handed, so the box maps to a proper rotation.
    if (pca.determinant() < 0) pca.col(2) = -pca.col(2);
    // The principal axes, or the frame's where they give the smaller box (a corner piece of a
    // box-shaped cave: its principal axes run diagonally and leave the box's corners far out).
    double best_volume = INFINITY;
    for (const Eigen::Matrix3d& axes : {pca, Eigen::Matrix3d(Eigen::Matrix3d::Identity())}) {
        Eigen::Vector3d lo = Eigen::Vector3d::Constant(INFINITY), hi = Eigen::Vector3d::Constant(-INFINITY);
        for (std::size_t i = 0; i < n; ++i) {
            Eigen::Vector3d local = axes.transpose() * Eigen::Vector3d(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]);
            lo = lo.cwiseMin(local);
            hi = hi.cwiseMax(local);
        }
        const Eigen::Vector3d half = ((hi - lo) * 0.5).cwiseMax(min_half_extent);
        if (half.prod() >= best_volume) continue;
        best_volume = half.prod();
        box.center = axes * ((hi + lo) * 0.5);
        box.half_axes = axes * half.asDiagonal();
    }
    return box;
}

std::array<Eigen::Vector3d, 8> OrientedBox::corners() const {
    std::array<Eigen::Vector3d, 8> c;
    for (int i = 0; i < 8; ++i) {
        Eigen::Vector3d s((i & 1) ? 1 : -1, (i & 2) ? 1 : -1, (i & 4) ? 1 : -1);
        c[i] = center + half_axes * s;
    }
    return c;
}

bool OrientedBox::contains(const Eigen::Vector3d& p, double tolerance) const {
    // Project onto each half axis: |d·a| ≤ |a|² + tolerance·|a| means inside along that axis.
    Eigen::Vector3d d = p - center;
    for (int k = 0; k < 3; ++k) {
        Eigen::Vector3d a = half_axes.col(k);
        double len = a.norm();
        if (len == 0) return false;
        if (std::abs(d.dot(a)) / len > len + tolerance) return false;
    }
    return true;
}

bool OrientedBox::contains(const OrientedBox& other, double tolerance) const {
    for (const auto& c : other.corners())
        if (!contains(c, tolerance)) return false;
    return true;
}

std::array<double, 12> OrientedBox::to_array() const {
    std::array<double, 12> a;
    for (int i = 0; i < 3; ++i) a[i] = center[i];
    for (int k = 0; k < 3; ++k)
        for (int i = 0; i < 3; ++i) a[3 + 3 * k + i] = half_axes(i, k);
    return a;
}

static nlohmann::json tile_json(const Tile& tile, bool is_root) {
    nlohmann::json j;
    j["boundingVolume"] = {{"box", tile.box.to_array()}};
    j["geometricError"] = tile.geometric_error;
    if (is_root) j["refine"] = "REPLACE";
    if (tile.transform) j["transform"] = *tile.transform;
    if (!tile.content_uri.empty()) j["content"] = {{"uri", tile.content_uri}};
    if (!tile.children.empty()) {
        j["children"] = nlohmann::json::array();
        for (const Tile& c : tile.children) j["children"].push_back(tile_json(c, false));
    }
    return j;
}

nlohmann::json to_json(const Tileset& tileset) {
    nlohmann::json j;
    j["asset"] = {{"version", "1.1"}, {"generator", "Tessera"}};
    if (!tileset.asset_extras.empty()) j["asset"]["extras"] = tileset.asset_extras;
    j["geometricError"] = tileset.geometric_error;
    j["root"] = tile_json(tileset.root, true);
    return j;
}

namespace {

struct Checker {
    std::filesystem::path folder;
    TilesetCheckOptions options;
    std::vector<std::string> problems;

    void fail(const std::string& where, const std::string& what) { problems.push_back(where + ": " + what); }

    static bool number(const nlohmann::json& j) { return j.is_number() && std::isfinite(j.get<double>()); }

    std::optional<OrientedBox> box_of(const nlohmann::json& tile, const std::string& where) {
        if (!tile.contains("boundingVolume") || !tile["boundingVolume"].is_object()) {
            fail(where, "missing boundingVolume");
            return std::nullopt;
        }
        const auto& bv = tile["boundingVolume"];
        if (bv.contains("box")) {
            const auto& b = bv["box"];
            if (!b.is_array() || b.size() != 12) {
                fail(where, "boundingVolume.box must have 12 numbers");
                return std::nullopt;
            }
            OrientedBox box;
            for (int i = 0; i < 12; ++i)
                if (!number(b[i])) {
                    fail(where, "boundingVolume.box has a non-finite value");
                    return std::nullopt;
                }
            for (int i = 0; i < 3; ++i) box.center[i] = b[i].get<double>();
            for (int k = 0; k < 3; ++k)
                for (int i = 0; i < 3; ++i) box.half_axes(i, k) = b[3 + 3 * k + i].get<double>();
            return box;
        }
        if (!bv.contains("region") && !bv.contains("sphere")) fail(where, "boundingVolume has no box, region or sphere");
        return std::nullopt;  // region/sphere: valid but not checked for containment here
    }

    // A URI inside the folder, or "" after saying why not.
    bool inside(const std::string& uri, const std::string& where, const std::string& what) {
        if (uri.find("..") != std::string::npos || uri.starts_with("/") || uri.find("://") != std::string::npos) {
            fail(where, what + " '" + uri + "' leaves the tileset folder");
            return false;
        }
        return true;
    }

    void check_file(const std::string& uri, const std::string& where, const std::string& what) {
        std::error_code ec;
        auto size = std::filesystem::file_size(folder / uri, ec);
        if (ec) fail(where, what + " '" + uri + "' does not resolve to a file");
        else if (size == 0) fail(where, "content '" + uri + "' is empty");
        else if (uri.ends_with(".glb")) {
            if (const std::string problem = glb_file_problem(folder / uri); !problem.empty()) fail(where, "content '" + uri + "': " + problem);
        } else if (uri.ends_with(".b3dm")) {
            if (const std::string problem = b3dm_file_problem(folder / uri); !problem.empty()) fail(where, "content '" + uri + "': " + problem);
        }
    }

    // Implicit tiling: content and subtree URIs are templates of {level}, {x}, {y} (and {z} for an
    // octree); the root subtree, {level} = {x} = {y} = {z} = 0, always exists.
    void check_implicit(const nlohmann::json& tile, const std::string& where) {
        const auto& implicit = tile["implicitTiling"];
        if (!implicit.is_object()) return fail(where, "implicitTiling is not an object");
        const std::string scheme = implicit.value("subdivisionScheme", "");
        if (scheme != "QUADTREE" && scheme != "OCTREE") return fail(where, "implicitTiling.subdivisionScheme must be QUADTREE or OCTREE");
        for (const char* key : {"subtreeLevels", "availableLevels"})
            if (!implicit.contains(key) || !implicit[key].is_number_integer() || implicit[key].get<long long>() < 1)
                fail(where, std::string("implicitTiling.") + key + " must be an integer of at least 1");
        const auto template_problem = [&](const std::string& uri) -> std::string {
            for (std::size_t at = uri.find('{'); at != std::string::npos; at = uri.find('{', at + 1)) {
                const std::size_t end = uri.find('}', at);
                if (end == std::string::npos) return "an unclosed '{'";
                const std::string name = uri.substr(at + 1, end - at - 1);
                if (name != "level" && name != "x" && name != "y" && !(name == "z" && scheme == "OCTREE"))
                    return "the unknown template variable {" + name + "}";
            }
            return {};
        };
        const auto substituted = [](const std::string& uri) {
            std::string out;
            for (std::size_t at = 0; at < uri.size(); ++at) {
                const std::size_t end = uri[at] == '{' ? uri.find('}', at) : std::string::npos;
                if (end == std::string::npos) {
                    out += uri[at];
                    continue;
                }
                out += '0';
                at = end;
            }
            return out;
        };
        if (!implicit.contains("subtrees") || !implicit["subtrees"].is_object() || !implicit["subtrees"].contains("uri") ||
            !implicit["subtrees"]["uri"].is_string())
            return fail(where, "implicitTiling.subtrees.uri missing or not a string");
        const std::string subtrees = implicit["subtrees"]["uri"].get<std::string>();
        if (const std::string problem = template_problem(subtrees); !problem.empty())
            return fail(where, "implicitTiling.subtrees.uri '" + subtrees + "' has " + problem);
        if (inside(subtrees, where, "implicitTiling.subtrees.uri")) {
            const std::string root = substituted(subtrees);
            std::error_code ec;
            if (!std::filesystem::is_regular_file(folder / root, ec)) fail(where, "root subtree '" + root + "' does not resolve to a file");
        }
        if (tile.contains("content") && tile["content"].is_object() && tile["content"].contains("uri") && tile["content"]["uri"].is_string()) {
            const std::string uri = tile["content"]["uri"].get<std::string>();
            if (const std::string problem = template_problem(uri); !problem.empty()) fail(where, "content.uri template '" + uri + "' has " + problem);
            else inside(uri, where, "content.uri");
        }
    }

    void check_uri(const nlohmann::json& tile, const std::string& where) {
        if (!tile.contains("content")) return;
        const auto& content = tile["content"];
        if (!content.is_object() || !content.contains("uri") || !content["uri"].is_string()) {
            fail(where, "content.uri missing or not a string");
            return;
        }
        if (tile.contains("implicitTiling")) return;  // templates, checked with the implicit tiling
        const std::string uri = content["uri"].get<std::string>();
        if (inside(uri, where, "content.uri")) check_file(uri, where, "content.uri");
    }

    void check_transform(const nlohmann::json& tile, const std::string& where) {
        if (!tile.contains("transform")) return;
        const auto& t = tile["transform"];
        if (!t.is_array() || t.size() != 16) return fail(where, "transform must have 16 numbers");
        for (const auto& v : t)
            if (!number(v)) return fail(where, "transform has a non-finite value");
        // Column-major affine: the last row must be 0 0 0 1.
        if (t[3].get<double>() != 0 || t[7].get<double>() != 0 || t[11].get<double>() != 0 || t[15].get<double>() != 1)
            fail(where, "transform is not affine (last row must be 0 0 0 1)");
    }

    void visit(const nlohmann::json& tile, const std::string& where, const std::optional<OrientedBox>& parent_box,
               double parent_error, int depth) {
        if (depth > 64) return fail(where, "tree deeper than 64 levels");
        if (!tile.is_object()) return fail(where, "tile is not an object");
        if (!tile.contains("geometricError") || !number(tile["geometricError"]) || tile["geometricError"].get<double>() < 0)
            return fail(where, "geometricError missing, negative or not finite");
        double error = tile["geometricError"].get<double>();
        if (options.tessera_conventions && error > parent_error * (1 + 1e-9) + 1e-12)
            fail(where, "geometricError " + std::to_string(error) + " exceeds its parent's " + std::to_string(parent_error));
        if (tile.contains("refine") && tile["refine"] != "REPLACE" && tile["refine"] != "ADD")
            fail(where, "refine must be REPLACE or ADD");
        check_transform(tile, where);
        if (tile.contains("implicitTiling")) check_implicit(tile, where);
        check_uri(tile, where);
        auto box = box_of(tile, where);
        // A tile's transform applies to its own box and to its children's: they share a frame.
        // Only a child with a transform of its own is in another frame than its parent.
        if (options.tessera_conventions && box && parent_box && !tile.contains("transform")) {
            double tol = 1e-6 * (1.0 + parent_box->half_axes.norm());
            if (!parent_box->contains(*box, tol)) fail(where, "bounding box is not inside its parent's");
        }
        // An implicit tiling's root has the children its subtrees say.
        bool has_children = (tile.contains("children") && tile["children"].is_array() && !tile["children"].empty()) ||
                            tile.contains("implicitTiling");
        if (options.tessera_conventions && !has_children && error != 0) fail(where, "leaf tile has geometricError " + std::to_string(error) + " (must be 0)");
        if (!has_children || !tile.contains("children") || !tile["children"].is_array()) return;
        const auto& children = tile["children"];
        for (std::size_t i = 0; i < children.size(); ++i)
            visit(children[i], where + ".children[" + std::to_string(i) + "]", box, error, depth + 1);
    }
};

}  // namespace

std::vector<std::string> check_tileset(const std::filesystem::path& tileset_json, const TilesetCheckOptions& options) {
    Checker checker{tileset_json.parent_path(), options, {}};
    std::ifstream in(tileset_json, std::ios::binary);
    if (!in) return {tileset_json.string() + ": cannot be opened"};
    nlohmann::json j;
    try {
        j = nlohmann::json::parse(in);
    } catch (const std::exception& e) {
        return {tileset_json.string() + ": not valid JSON: " + e.what()};
    }
    if (!j.is_object()) return {"tileset.json is not a JSON object"};
    if (!j.contains("asset") || !j["asset"].is_object() || !j["asset"].contains("version") ||
        !j["asset"]["version"].is_string())
        checker.fail("asset", "asset.version missing");
    else if (j["asset"]["version"] != "1.1" && j["asset"]["version"] != "1.0")
        checker.fail("asset", "asset.version must be 1.0 or 1.1");
    if (!j.contains("geometricError") || !Checker::number(j["geometricError"]))
        checker.fail("tileset", "geometricError missing");
    if (!j.contains("root") || !j["root"].is_object()) {
        checker.fail("tileset", "root missing");
        return checker.problems;
    }
    if (!j["root"].contains("refine")) checker.fail("root", "refine must be set at the root");
    double top = Checker::number(j["geometricError"]) ? j["geometricError"].get<double>() : INFINITY;
    checker.visit(j["root"], "root", std::nullopt, top, 0);
    return checker.problems;
}

namespace {

// A glb's framing, the `size` bytes of `in` from `start` (a glb file, or the one inside a b3dm).
std::string glb_problem(std::istream& in, std::uint64_t start, std::uint64_t size) {
    std::uint32_t header[3] = {};
    in.seekg(std::streamoff(start));
    if (!in.read(reinterpret_cast<char*>(header), sizeof header)) return "truncated (no 12-byte glb header)";
    if (header[0] != 0x46546C67u) return "not a glb (no 'glTF' magic)";
    if (header[1] != 2) return "glb version " + std::to_string(header[1]) + ", expected 2";
    if (header[2] != size) return "its header declares " + std::to_string(header[2]) + " bytes, the file has " + std::to_string(size) + " (truncated?)";
    // The chunks (JSON first) must tile the file exactly.
    for (std::uint64_t at = 12, chunk = 0; at < size; ++chunk) {
        std::uint32_t chunk_header[2] = {};
        in.seekg(std::streamoff(start + at));
        if (size - at < 8 || !in.read(reinterpret_cast<char*>(chunk_header), sizeof chunk_header))
            return "chunk " + std::to_string(chunk) + " header cut at byte " + std::to_string(at);
        if (chunk == 0 && chunk_header[1] != 0x4E4F534Au) return "first chunk is not JSON";
        if (chunk_header[0] > size - at - 8)
            return "chunk " + std::to_string(chunk) + " declares " + std::to_string(chunk_header[0]) + " bytes, " + std::to_string(size - at - 8) + " remain";
        at += 8 + std::uint64_t(chunk_header[0]);
    }
    return {};
}

}  // namespace

std::string glb_file_problem(const std::filesystem::path& file) {
    std::ifstream in(file, std::ios::binary);
    if (!in) return "cannot be opened";
    std::error_code ec;
    const std::uint64_t size = std::filesystem::file_size(file, ec);
    if (ec) return "truncated (no 12-byte glb header)";
    return glb_problem(in, 0, size);
}

std::string b3dm_file_problem(const std::filesystem::path& file) {
    std::ifstream in(file, std::ios::binary);
    if (!in) return "cannot be opened";
    std::error_code ec;
    const std::uint64_t size = std::filesystem::file_size(file, ec);
    std::uint32_t header[7] = {};
    if (ec || !in.read(reinterpret_cast<char*>(header), sizeof header)) return "truncated (no 28-byte b3dm header)";
    if (header[0] != 0x6D643362u) return "not a b3dm (no 'b3dm' magic)";
    if (header[1] != 1) return "b3dm version " + std::to_string(header[1]) + ", expected 1";
    if (header[2] != size) return "its header declares " + std::to_string(header[2]) + " bytes, the file has " + std::to_string(size) + " (truncated?)";
    if (size % 8 != 0) return "byteLength " + std::to_string(size) + " is not a multiple of 8";
    const char* parts[4] = {"feature table JSON", "feature table binary", "batch table JSON", "batch table binary"};
    std::uint64_t at = 28;
    for (int k = 0; k < 4; ++k) {
        at += header[3 + k];
        if (at > size) return std::string("the ") + parts[k] + " runs past the end of the file";
        if (header[3 + k] > 0 && at % 8 != 0)
            return std::string("the ") + parts[k] + " ends at byte " + std::to_string(at) + ", not on an 8-byte boundary";
    }
    if (at % 8 != 0) return "the glb starts at byte " + std::to_string(at) + ", not on an 8-byte boundary";
    const std::string problem = glb_problem(in, at, size - at);
    return problem.empty() ? problem : "its glb: " + problem;
}

void write_file_atomic(const std::filesystem::path& path, std::span<const std::uint8_t> bytes) {
    auto tmp = path;
    tmp += ".tmp-" + std::to_string(::getpid());
    const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd < 0) throw std::runtime_error("cannot write " + tmp.string() + ": " + std::strerror(errno));
    const auto fail = [&](const char* what) {
        const int error = errno;
        ::close(fd);
        std::filesystem::remove(tmp);
        throw std::runtime_error(std::string(what) + " " + tmp.string() + ": " + std::strerror(error));
    };
    for (std::size_t done = 0; done < bytes.size();) {
        const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) fail("write failed for");
        done += std::size_t(n);
    }
    // On disk before the name says finished, so that a crash leaves no finished-looking torn file.
    if (::fsync(fd) != 0) fail("cannot sync");
    ::close(fd);
    std::filesystem::rename(tmp, path);
    sync_folder(path.parent_path());
}

void sync_folder(const std::filesystem::path& folder) {
    const int fd = ::open(folder.empty() ? "." : folder.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (fd < 0) throw std::runtime_error("cannot open " + folder.string() + " to sync it: " + std::strerror(errno));
    const int rc = ::fsync(fd);
    const int error = errno;
    ::close(fd);
    // EINVAL: a filesystem that cannot sync folders (some FUSE ones); its renames are as durable as it makes them.
    if (rc != 0 && error != EINVAL) throw std::runtime_error("cannot sync " + folder.string() + ": " + std::strerror(error));
}

void write_file_atomic(const std::filesystem::path& path, const std::string& text) {
    write_file_atomic(path, std::span(reinterpret_cast<const std::uint8_t*>(text.data()), text.size()));
}

std::array<double, 16> enu_to_ecef(double lat_deg, double lon_deg, double height_m) {
    PJ_CONTEXT* ctx = proj_context_create();
    PJ* pj = proj_create_crs_to_crs(ctx, "EPSG:4979", "EPSG:4978", nullptr);
    if (!pj) {
        proj_context_destroy(ctx);
        throw std::runtime_error("PROJ cannot create the EPSG:4979 → EPSG:4978 transformation");
    }
    // EPSG:4979 axis order is latitude, longitude, height.
    PJ_COORD c = proj_trans(pj, PJ_FWD, proj_coord(lat_deg, lon_deg, height_m, 0));
    proj_destroy(pj);
    proj_context_destroy(ctx);
    if (!std::isfinite(c.xyz.x)) throw std::runtime_error("PROJ could not transform the origin to ECEF");
    const double lat = lat_deg * M_PI / 180.0, lon = lon_deg * M_PI / 180.0;
    const Eigen::Vector3d east(-std::sin(lon), std::cos(lon), 0.0);
    const Eigen::Vector3d north(-std::sin(lat) * std::cos(lon), -std::sin(lat) * std::sin(lon), std::cos(lat));
    const Eigen::Vector3d up(std::cos(lat) * std::cos(lon), std::cos(lat) * std::sin(lon), std::sin(lat));
    return {east.x(),  east.y(),  east.z(),  0.0, north.x(), north.y(), north.z(), 0.0,
            up.x(),    up.y(),    up.z(),    0.0, c.xyz.x,   c.xyz.y,   c.xyz.z,   1.0};
}

}  // namespace tessera
