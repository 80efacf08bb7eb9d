// read_gltf: glTF 2.0 (.gltf + .bin, or .glb), whole or streamed in chunks, Draco primitives
// through draco.
//
// The JSON is parsed with nlohmann_json; the glb's BIN chunk and external .bin files are
// memory-mapped and the accessors read in place, so the file is never copied into memory. The
// whole-file read and the chunked one are the same pass: a chunk is cut whenever the faces made so
// far reach the limit.
//
// The tinygltf implementation of the whole library is compiled HERE, and only here (its data-URI
// decoder is used below): Debian's libtinygltf.so exists, but libdraco.so exports its own, older
// and differently laid out copy of the same tinygltf symbols, so which one a call reaches would
// depend on link order (it did: LoadASCIIFromFile saw null FS callbacks). Definitions inside our
// static library bind first, whatever the order.
#define TINYGLTF_IMPLEMENTATION
#define TINYGLTF_NO_STB_IMAGE
#define TINYGLTF_NO_STB_IMAGE_WRITE
#define TINYGLTF_NO_EXTERNAL_IMAGE
#include <tiny_gltf.h>

#include <draco/compression/decode.h>
#include <sys/mman.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <functional>
#include <limits>
#include <memory>
#include <nlohmann/json.hpp>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "tessera/readers.hpp"
#include "reader_detail.hpp"

namespace tessera {
namespace {

using json = nlohmann::json;
constexpr std::uint32_t kNone = std::numeric_limits<std::uint32_t>::max();
constexpr int kTriangles = 4, kStrip = 5, kFan = 6;

std::string percent_decode(const std::string& s) {
    std::string out;
    for (std::size_t i = 0; i < s.size(); ++i) {
        if (s[i] == '%' && i + 2 < s.size() && std::isxdigit(static_cast<unsigned char>(s[i + 1])) &&
            std::isxdigit(static_cast<unsigned char>(s[i + 2]))) {
            out.push_back(static_cast<char>(std::stoi(s.substr(i + 1, 2), nullptr, 16)));
            i += 2;
        } else {
            out.push_back(s[i]);
        }
    }
    return out;
}

std::uint8_t linear_to_srgb8(double c) {
    c = std::clamp(c, 0.0, 1.0);
    const double s = c <= 0.0031308 ? 12.92 * c : 1.055 * std::pow(c, 1.0 / 2.4) - 0.055;
    return static_cast<std::uint8_t>(std::lround(s * 255.0));
}

int component_size(int type) {
    switch (type) {
        case 5120: case 5121: return 1;  // BYTE, UNSIGNED_BYTE
        case 5122: case 5123: return 2;  // SHORT, UNSIGNED_SHORT
        case 5125: case 5126: return 4;  // UNSIGNED_INT, FLOAT
        default: return 0;
    }
}

int components_of(const std::string& type) {
    if (type == "SCALAR") return 1;
    if (type == "VEC2") return 2;
    if (type == "VEC3") return 3;
    if (type == "VEC4" || type == "MAT2") return 4;
    if (type == "MAT3") return 9;
    if (type == "MAT4") return 16;
    return 0;
}

// A typed view of an accessor's elements, in place in a (mapped) buffer, bounds checked when made.
struct AccessorView {
    const std::uint8_t* data = nullptr;  // null: all zeros (accessor without bufferView)
    std::uint64_t stride = 0, count = 0;
    int component_type = 0, components = 0;
    bool normalized = false;

    double get(std::uint64_t i, int c) const {
        if (!data) return 0.0;
        const std::uint8_t* p = data + i * stride;
        double v = 0.0, scale = 1.0;
        switch (component_type) {
            case 5120: { std::int8_t x; std::memcpy(&x, p + c, 1); v = x; scale = 127.0; break; }
            case 5121: v = p[c]; scale = 255.0; break;
            case 5122: { std::int16_t x; std::memcpy(&x, p + 2 * c, 2); v = x; scale = 32767.0; break; }
            case 5123: { std::uint16_t x; std::memcpy(&x, p + 2 * c, 2); v = x; scale = 65535.0; break; }
            case 5125: { std::uint32_t x; std::memcpy(&x, p + 4 * c, 4); v = x; break; }
            case 5126: { float x; std::memcpy(&x, p + 4 * c, 4); v = x; break; }
            default: break;
        }
        return normalized ? std::max(v / scale, -1.0) : v;
    }
    std::uint32_t index(std::uint64_t i) const {  // an unsigned integer scalar
        if (!data) return 0;
        const std::uint8_t* p = data + i * stride;
        switch (component_type) {
            case 5121: return p[0];
            case 5123: { std::uint16_t x; std::memcpy(&x, p, 2); return x; }
            default: { std::uint32_t x; std::memcpy(&x, p, 4); return x; }
        }
    }
};

// One primitive's vertices and faces: accessors read in place, or arrays decoded by Draco.
struct Primitive {
    std::string where;
    std::uint64_t vertex_count = 0;
    int mode = kTriangles;
    AccessorView position, uv, color, indices;
    bool indexed = false, has_uv = false, has_color = false;
    bool draco = false;  // read from the decoded Draco mesh in place
    std::unique_ptr<draco::Mesh> draco_mesh;
    const draco::PointAttribute *draco_position = nullptr, *draco_uv = nullptr, *draco_color = nullptr;
    int draco_color_components = 0;

    std::uint64_t corner_count() const {
        return draco ? 3 * std::uint64_t(draco_mesh->num_faces()) : indexed ? indices.count : vertex_count;
    }
    std::uint64_t triangle_count() const {
        const std::uint64_t n = corner_count();
        return mode == kTriangles ? n / 3 : n >= 3 ? n - 2 : 0;
    }
    std::uint32_t corner(std::uint64_t i) const {
        if (draco) return draco_mesh->face(draco::FaceIndex(static_cast<std::uint32_t>(i / 3)))[i % 3].value();
        return indexed ? indices.index(i) : static_cast<std::uint32_t>(i);
    }
    // The corners of triangle t, in the primitive's vertex numbering.
    std::array<std::uint64_t, 3> triangle(std::uint64_t t) const {
        if (!draco && !indexed && mode == kTriangles) return {3 * t, 3 * t + 1, 3 * t + 2};
        if (mode == kTriangles) return {corner(3 * t), corner(3 * t + 1), corner(3 * t + 2)};
        if (mode == kFan) return {corner(0), corner(t + 1), corner(t + 2)};
        const std::uint64_t odd = t % 2;  // strip
        return {corner(t), corner(t + 1 + odd), corner(t + 2 - odd)};
    }
};

class GltfReader {
public:
    explicit GltfReader(std::filesystem::path file) : file_(std::move(file)) {}

    Mesh read() {
        parse(nullptr, 0);
        return finish(mesh_);
    }

    // The faces in scene order, in chunks of at most `max_triangles`, each a mesh with its own
    // vertices. Memory holds one chunk and the current primitive's vertex remap (4 bytes per
    // vertex of the primitive; a Draco primitive also its decoded Draco mesh); the pages of the
    // mapped buffers are given back at every chunk.
    void read_chunks(std::size_t max_triangles, const std::function<void(Mesh&)>& chunk) {
        parse(&chunk, max_triangles);
        if (mesh_.triangle_count() > 0) flush();
    }

    // The triangles the default scene's primitives declare (their index or vertex counts; a Draco
    // primitive's indices accessor), read from the JSON without decoding any buffer.
    std::uint64_t declared_triangles() {
        load();
        return scene_triangles();
    }

private:
    // Instances multiply a small file's triangles (a mesh under many nodes): past 2^32 the scene
    // is refused before any is emitted.
    static constexpr std::uint64_t kMaxSceneTriangles = std::uint64_t(1) << 32;

    std::uint64_t scene_triangles() const {
        std::uint64_t n = 0;
        for (int r : roots())
            visit(r, Eigen::Matrix4d::Identity(), 0, [&](int m, std::size_t p, const json& prim, const Eigen::Matrix4d&) {
                const std::string where = "mesh " + std::to_string(m) + " primitive " + std::to_string(p);
                const json* attributes = member(prim, "attributes");
                int counted = ref_of(prim, "indices", where);
                if (counted < 0 && attributes) counted = ref_of(*attributes, "POSITION", where);
                if (counted < 0) return;
                const std::uint64_t corners = uint_of(item("accessors", counted, where + ": accessor"), "count", 0, where);
                n += uint_of(prim, "mode", kTriangles, where) == kTriangles ? corners / 3 : corners >= 3 ? corners - 2 : 0;
                if (n > kMaxSceneTriangles)
                    fail("the default scene instances more than 2^32 triangles (its nodes repeat meshes); refused");
            });
        return n;
    }

    [[noreturn]] void fail(const std::string& what) const { throw InputError(file_.string() + ": " + what); }

    // ---- JSON access -----------------------------------------------------------------------
    static const json* member(const json& o, const char* key) {
        if (!o.is_object()) return nullptr;
        const auto it = o.find(key);
        return it == o.end() || it->is_null() ? nullptr : &*it;
    }
    std::uint64_t uint_of(const json& o, const char* key, std::uint64_t fallback, const std::string& where) const {
        const json* v = member(o, key);
        if (!v) return fallback;
        if (v->is_number_unsigned()) return v->get<std::uint64_t>();
        if (v->is_number_float() && v->get<double>() >= 0 && v->get<double>() == std::floor(v->get<double>()) && v->get<double>() < 1.8e19)
            return static_cast<std::uint64_t>(v->get<double>());
        fail(where + ": '" + key + "' must be a non-negative integer");
    }
    int ref_of(const json& o, const char* key, const std::string& where) const {  // -1 when absent
        const json* v = member(o, key);
        if (!v) return -1;
        const std::uint64_t i = uint_of(o, key, 0, where);
        if (i > std::uint64_t(std::numeric_limits<int>::max())) fail(where + ": '" + key + "' " + std::to_string(i) + " is out of range");
        return static_cast<int>(i);
    }
    std::vector<double> numbers_of(const json& o, const char* key, std::size_t size, const std::string& where) const {
        const json* v = member(o, key);
        if (!v) return {};
        if (!v->is_array() || v->size() != size) fail(where + ": '" + key + "' must be an array of " + std::to_string(size) + " numbers");
        std::vector<double> out;
        for (const json& x : *v) {
            if (!x.is_number()) fail(where + ": '" + key + "' must be an array of " + std::to_string(size) + " numbers");
            out.push_back(x.get<double>());
        }
        return out;
    }
    // Element `i` of the top-level array `array`, named `what` in errors.
    const json& item(const char* array, int i, const std::string& what) const {
        const json* a = member(doc_, array);
        if (i < 0 || !a || !a->is_array() || std::size_t(i) >= a->size()) fail(what + " " + std::to_string(i) + " does not exist");
        const json& e = (*a)[std::size_t(i)];
        if (!e.is_object()) fail(what + " " + std::to_string(i) + " is not a JSON object");
        return e;
    }
    std::size_t array_size(const char* array) const {
        const json* a = member(doc_, array);
        return a && a->is_array() ? a->size() : 0;
    }

    // ---- file, buffers ---------------------------------------------------------------------
    void load() {
        file_map_ = detail::map_file(file_);
        const auto* bytes = reinterpret_cast<const std::uint8_t*>(file_map_->data());
        const std::uint64_t size = file_map_->size();
        std::string_view json_text = *file_map_;
        glb_ = size >= 4 && std::memcmp(bytes, "glTF", 4) == 0;
        if (glb_) {
            if (size < 20) fail("truncated glb (" + std::to_string(size) + " bytes)");
            std::uint32_t version, length, json_length, json_type;
            std::memcpy(&version, bytes + 4, 4);
            std::memcpy(&length, bytes + 8, 4);
            std::memcpy(&json_length, bytes + 12, 4);
            std::memcpy(&json_type, bytes + 16, 4);
            if (version != 2) fail("glb version " + std::to_string(version) + " (only glTF 2.0 is read)");
            if (length > size) fail("truncated glb: its header declares " + std::to_string(length) + " bytes, the file has " + std::to_string(size));
            if (json_type != 0x4E4F534Au || 20 + std::uint64_t(json_length) > length) fail("truncated or malformed glb (JSON chunk)");
            json_text = std::string_view(file_map_->data() + 20, json_length);
            std::uint64_t at = (20 + std::uint64_t(json_length) + 3) / 4 * 4;
            if (at + 8 <= length) {
                std::uint32_t bin_length, bin_type;
                std::memcpy(&bin_length, bytes + at, 4);
                std::memcpy(&bin_type, bytes + at + 4, 4);
                if (bin_type == 0x004E4942u) {
                    if (at + 8 + bin_length > length)
                        fail("truncated BIN chunk: " + std::to_string(bin_length) + " bytes declared, " + std::to_string(length - at - 8) + " in the file");
                    bin_ = {bytes + at + 8, bin_length};
                }
            } else if (at < length) {
                fail("truncated or malformed glb (BIN chunk header)");
            }
        }
        try {
            doc_ = json::parse(json_text);
        } catch (const json::exception& e) {
            fail(std::string("cannot parse the JSON: ") + e.what());
        }
        if (!doc_.is_object()) fail("cannot parse: the JSON is not an object");
        const json* asset = member(doc_, "asset");
        const json* version = asset ? member(*asset, "version") : nullptr;
        if (!version || !version->is_string() || version->get<std::string>().rfind("2.", 0) != 0)
            fail("cannot parse: not glTF 2.0 (asset.version)");
        for (std::size_t b = 0; b < array_size("buffers"); ++b) load_buffer(int(b));
        load_node_parents();
    }

    // glTF's nodes form disjoint trees (a node has one parent at most), so that the scene's walk
    // visits each node once: a node listed twice, by two parents or by itself is refused, not
    // walked exponentially; a cycle then needs a root with a parent, which roots() refuses.
    void load_node_parents() {
        const std::size_t n = array_size("nodes");
        parent_.assign(n, -1);
        for (std::size_t i = 0; i < n; ++i) {
            const std::string where = "node " + std::to_string(i);
            const json* children = member(item("nodes", int(i), "node"), "children");
            if (!children) continue;
            if (!children->is_array()) fail(where + ": 'children' must be an array");
            for (std::size_t c = 0; c < children->size(); ++c) {
                const auto child = std::size_t(child_of(*children, c, where));
                if (child >= n) fail(where + ": child node " + std::to_string(child) + " does not exist");
                if (parent_[child] >= 0 || child == i)
                    fail("node " + std::to_string(child) + " is a child of node " + std::to_string(parent_[child] >= 0 ? parent_[child] : int(i)) +
                         " and again of node " + std::to_string(i) + " (glTF nodes form trees: one parent each, no cycles)");
                parent_[child] = int(i);
            }
        }
    }

    void load_buffer(int b) {
        const json& buffer = item("buffers", b, "buffer");
        const std::string name = "buffer " + std::to_string(b);
        const std::uint64_t length = uint_of(buffer, "byteLength", 0, name);
        std::span<const std::uint8_t> data;
        if (const json* uri = member(buffer, "uri")) {
            if (!uri->is_string()) fail(name + ": 'uri' must be a string");
            const std::string u = uri->get<std::string>();
            if (u.rfind("data:", 0) == 0) {
                auto& decoded = decoded_.emplace_back();
                std::string mime;
                if (!tinygltf::IsDataURI(u) || !tinygltf::DecodeDataURI(&decoded, mime, u, 0, false))
                    fail(name + ": cannot decode its data URI");
                data = {decoded.data(), decoded.size()};
            } else {
                const std::filesystem::path path = file_.parent_path() / percent_decode(u);
                if (!std::filesystem::exists(path)) fail(name + ": '" + u + "' not found (" + path.string() + ")");
                auto map = detail::map_file(path);
                data = {reinterpret_cast<const std::uint8_t*>(map->data()), map->size()};
                maps_.push_back(std::move(map));
            }
        } else if (glb_ && b == 0 && bin_.data()) {
            data = bin_;
        } else {
            fail(name + " has no data (no uri, and no BIN chunk)");
        }
        if (data.size() < length)
            fail(name + ": " + std::to_string(data.size()) + " bytes, its byteLength says " + std::to_string(length) + " (truncated file?)");
        buffers_.push_back(data.first(length));
    }

    // The bytes of bufferView `index`, bounds checked.
    std::span<const std::uint8_t> buffer_view(int index, const std::string& where, std::uint64_t* stride = nullptr) const {
        const json& bv = item("bufferViews", index, where + ": bufferView");
        const std::string name = where + ": bufferView " + std::to_string(index);
        const int b = ref_of(bv, "buffer", name);
        if (b < 0 || std::size_t(b) >= buffers_.size()) fail(name + ": buffer " + std::to_string(b) + " does not exist");
        const std::uint64_t offset = uint_of(bv, "byteOffset", 0, name), length = uint_of(bv, "byteLength", 0, name);
        const auto& buffer = buffers_[std::size_t(b)];
        if (length > buffer.size() || offset > buffer.size() - length)
            fail(name + " reaches past the end of buffer " + std::to_string(b) + " (truncated file?)");
        if (stride) *stride = uint_of(bv, "byteStride", 0, name);
        return buffer.subspan(offset, length);
    }

    AccessorView accessor(int index, const std::string& where) const {
        const std::string name = where + ": accessor " + std::to_string(index);
        const json& a = item("accessors", index, where + ": accessor");
        if (member(a, "sparse")) fail(name + " is sparse (not supported)");
        AccessorView v;
        v.count = uint_of(a, "count", 0, name);
        v.component_type = ref_of(a, "componentType", name);
        const json* type = member(a, "type");
        v.components = type && type->is_string() ? components_of(type->get<std::string>()) : 0;
        if (const json* n = member(a, "normalized")) v.normalized = n->is_boolean() && n->get<bool>();
        const int csize = component_size(v.component_type);
        if (v.components <= 0 || csize <= 0) fail(name + " has an invalid type");
        const int view = ref_of(a, "bufferView", name);
        if (view < 0) return v;
        std::uint64_t stride = 0;
        const auto bytes = buffer_view(view, name, &stride);
        const std::uint64_t elem = std::uint64_t(csize) * std::uint64_t(v.components);
        if (stride == 0) stride = elem;
        if (stride < elem || stride % std::uint64_t(csize) != 0) fail(name + " has an invalid byteStride " + std::to_string(stride));
        v.stride = stride;
        const std::uint64_t offset = uint_of(a, "byteOffset", 0, name);
        if (v.count > 0 && (offset > bytes.size() || elem > bytes.size() - offset || (v.count - 1) > (bytes.size() - offset - elem) / stride))
            fail(name + " (" + std::to_string(v.count) + " elements) reaches past the end of its bufferView (truncated file?)");
        v.data = bytes.data() + offset;
        return v;
    }

    // ---- scene ---------------------------------------------------------------------------------
    std::vector<int> roots() const {
        std::vector<int> out;
        if (array_size("scenes") > 0) {
            const int s = std::max(ref_of(doc_, "scene", "scene"), 0);
            const json& scene = item("scenes", s, "default scene");
            if (const json* nodes = member(scene, "nodes")) {
                if (!nodes->is_array()) fail("scene " + std::to_string(s) + ": 'nodes' must be an array");
                for (const json& n : *nodes) out.push_back(n.is_number_unsigned() ? int(std::min<std::uint64_t>(n.get<std::uint64_t>(), 1u << 30)) : -1);
            }
            std::vector<bool> listed(parent_.size(), false);
            for (int r : out) {
                if (r < 0 || std::size_t(r) >= parent_.size()) continue;  // visit names it
                if (parent_[std::size_t(r)] >= 0)
                    fail("scene " + std::to_string(s) + ": node " + std::to_string(r) + " is not a root (a child of node " +
                         std::to_string(parent_[std::size_t(r)]) + ")");
                if (listed[std::size_t(r)]) fail("scene " + std::to_string(s) + " lists node " + std::to_string(r) + " twice");
                listed[std::size_t(r)] = true;
            }
            return out;
        }
        for (std::size_t i = 0; i < parent_.size(); ++i)  // no scene: every node that is nobody's child
            if (parent_[i] < 0) out.push_back(int(i));
        return out;
    }

    Eigen::Matrix4d local_matrix(const json& n, const std::string& where) const {
        Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
        if (const auto matrix = numbers_of(n, "matrix", 16, where); !matrix.empty()) {
            for (int i = 0; i < 16; ++i) m(i % 4, i / 4) = matrix[std::size_t(i)];  // column-major
            return m;
        }
        Eigen::Affine3d a = Eigen::Affine3d::Identity();
        if (const auto t = numbers_of(n, "translation", 3, where); !t.empty()) a.translate(Eigen::Vector3d(t[0], t[1], t[2]));
        if (const auto r = numbers_of(n, "rotation", 4, where); !r.empty()) a.rotate(Eigen::Quaterniond(r[3], r[0], r[1], r[2]).normalized());
        if (const auto s = numbers_of(n, "scale", 3, where); !s.empty()) a.scale(Eigen::Vector3d(s[0], s[1], s[2]));
        return a.matrix();
    }

    // Calls f(mesh index, primitive index, primitive JSON, world matrix) for every primitive of
    // the default scene, in node order.
    template <class F>
    void visit(int index, const Eigen::Matrix4d& parent, int depth, const F& f) const {
        if (depth > 256) fail("node hierarchy deeper than 256 (a cycle?)");
        const json& node = item("nodes", index, "node");
        const std::string where = "node " + std::to_string(index);
        const Eigen::Matrix4d world = parent * local_matrix(node, where);
        if (const int m = ref_of(node, "mesh", where); m >= 0) {
            const json& mesh = item("meshes", m, where + ": mesh");
            const json* prims = member(mesh, "primitives");
            if (!prims || !prims->is_array()) fail("mesh " + std::to_string(m) + ": 'primitives' must be an array");
            for (std::size_t p = 0; p < prims->size(); ++p) f(m, p, (*prims)[p], world);
        }
        if (const json* children = member(node, "children")) {
            if (!children->is_array()) fail(where + ": 'children' must be an array");
            for (std::size_t c = 0; c < children->size(); ++c) visit(child_of(*children, c, where), world, depth + 1, f);
        }
    }
    int child_of(const json& children, std::size_t i, const std::string& where) const {
        const json& v = children[i];
        if (!v.is_number_unsigned() || v.get<std::uint64_t>() > std::uint64_t(std::numeric_limits<int>::max()))
            fail(where + ": 'children' must hold node indices");
        return v.get<int>();
    }

    // ---- materials ---------------------------------------------------------------------------
    std::uint32_t material_for(int gltf_material) {
        if (gltf_material < 0) {
            if (default_material_ == kNone) {
                default_material_ = static_cast<std::uint32_t>(mesh_.materials.size());
                mesh_.materials.push_back(Material{"default"});
            }
            return default_material_;
        }
        const json& gm = item("materials", gltf_material, "material");
        if (material_map_.empty()) material_map_.assign(array_size("materials"), kNone);
        std::uint32_t& slot = material_map_[std::size_t(gltf_material)];
        if (slot != kNone) return slot;
        const std::string where = "material " + std::to_string(gltf_material);
        const json* name = member(gm, "name");
        Material m{name && name->is_string() && !name->get<std::string>().empty() ? name->get<std::string>() : "material" + std::to_string(gltf_material)};
        const json* pbr = member(gm, "pbrMetallicRoughness");
        if (pbr) {
            const auto factor = numbers_of(*pbr, "baseColorFactor", 4, where);
            for (std::size_t i = 0; i < factor.size(); ++i) m.color[i] = static_cast<float>(factor[i]);
        }
        const json* color_texture = pbr ? member(*pbr, "baseColorTexture") : nullptr;
        if (const int tex = color_texture ? ref_of(*color_texture, "index", where) : -1; tex >= 0) {
            const json& t = item("textures", tex, where + ": texture");
            int source = ref_of(t, "source", "texture " + std::to_string(tex));
            const json* ext = member(t, "extensions");
            if (const json* webp = ext ? member(*ext, "EXT_texture_webp") : nullptr; source < 0 && webp)
                source = ref_of(*webp, "source", "texture " + std::to_string(tex));
            if (source < 0 || std::size_t(source) >= array_size("images")) fail("texture " + std::to_string(tex) + ": image does not exist");
            read_image(source, m);
        }
        slot = static_cast<std::uint32_t>(mesh_.materials.size());
        mesh_.materials.push_back(std::move(m));
        return slot;
    }

    void read_image(int source, Material& m) const {
        const json& image = item("images", source, "image");
        const std::string where = "image " + std::to_string(source);
        const json* uri = member(image, "uri");
        if (uri && uri->is_string() && !uri->get<std::string>().empty()) {
            const std::string u = uri->get<std::string>();
            if (u.rfind("data:", 0) == 0) {
                std::vector<unsigned char> bytes;
                std::string mime;
                if (!tinygltf::IsDataURI(u) || !tinygltf::DecodeDataURI(&bytes, mime, u, 0, false)) fail(where + ": cannot decode its data URI");
                m.texture_bytes.assign(bytes.begin(), bytes.end());
                return;
            }
            m.texture_file = std::filesystem::absolute(file_.parent_path() / percent_decode(u)).lexically_normal();
            if (const std::string problem = detail::texture_problem(m.texture_file); !problem.empty())
                fail(where + ": texture '" + u + "' " + problem + " (" + m.texture_file.string() + ")");
            return;
        }
        const int view = ref_of(image, "bufferView", where);
        if (view < 0) fail(where + " has no data");
        const auto bytes = buffer_view(view, where);
        if (bytes.empty()) fail(where + " has no data");
        m.texture_bytes.assign(bytes.begin(), bytes.end());
    }

    // ---- primitives ----------------------------------------------------------------------------
    void decode_draco(const json& ext, Primitive& d) const {
        const std::string& where = d.where;
        const json* attrs = member(ext, "attributes");
        const int view = ref_of(ext, "bufferView", where);
        if (view < 0 || !attrs || !attrs->is_object()) fail(where + ": KHR_draco_mesh_compression lacks bufferView or attributes");
        const auto bytes = buffer_view(view, where + ": Draco");
        draco::DecoderBuffer in;
        in.Init(reinterpret_cast<const char*>(bytes.data()), bytes.size());
        draco::Decoder decoder;
        auto decoded = decoder.DecodeMeshFromBuffer(&in);
        if (!decoded.ok()) fail(where + ": Draco decoding failed: " + decoded.status().error_msg_string());
        std::unique_ptr<draco::Mesh> dm = std::move(decoded).value();
        auto attribute = [&](const char* name) -> const draco::PointAttribute* {
            const int id = ref_of(*attrs, name, where + ": Draco attributes");
            if (id < 0) return nullptr;
            const auto* a = dm->GetAttributeByUniqueId(static_cast<std::uint32_t>(id));
            if (!a) fail(where + ": Draco attribute " + name + " missing from the compressed data");
            return a;
        };
        const draco::PointAttribute* pos = attribute("POSITION");
        if (!pos) fail(where + ": Draco primitive without POSITION");
        const draco::PointAttribute* uv = attribute("TEXCOORD_0");
        const draco::PointAttribute* col = attribute("COLOR_0");
        d.draco = true;
        d.vertex_count = dm->num_points();
        d.draco_position = pos, d.draco_uv = uv, d.draco_color = col;
        d.has_uv = uv, d.has_color = col;
        d.draco_color_components = col ? std::clamp<int>(col->num_components(), 3, 4) : 0;
        d.draco_mesh = std::move(dm);
        if (d.mode == kStrip) d.mode = kTriangles;  // Draco decodes a strip as triangles
    }

    // The primitive's accessors (or decoded Draco data), checked.
    Primitive primitive(int mesh_index, std::size_t prim_index, const json& prim) const {
        Primitive d;
        d.where = "mesh " + std::to_string(mesh_index) + " primitive " + std::to_string(prim_index);
        const std::string& where = d.where;
        if (!prim.is_object()) fail(where + " is not a JSON object");
        d.mode = static_cast<int>(uint_of(prim, "mode", kTriangles, where));
        const json* ext = member(prim, "extensions");
        if (const json* draco = ext ? member(*ext, "KHR_draco_mesh_compression") : nullptr) {
            if (d.mode != kTriangles && d.mode != kStrip) fail(where + ": Draco primitive mode " + std::to_string(d.mode) + " is not a surface");
            decode_draco(*draco, d);
            return d;
        }
        if (d.mode != kTriangles && d.mode != kStrip && d.mode != kFan)
            fail(where + ": primitive mode " + std::to_string(d.mode) + " (points or lines) is not a surface");
        const json* attributes = member(prim, "attributes");
        const int pos = attributes ? ref_of(*attributes, "POSITION", where) : -1;
        if (pos < 0) fail(where + " has no POSITION");
        d.position = accessor(pos, where + " POSITION");
        if (d.position.components != 3) fail(where + ": POSITION must be VEC3");  // integer ones: KHR_mesh_quantization
        d.vertex_count = d.position.count;
        if (const int uv = ref_of(*attributes, "TEXCOORD_0", where); uv >= 0) {
            d.uv = accessor(uv, where + " TEXCOORD_0");
            if (d.uv.components != 2 || d.uv.count != d.vertex_count) fail(where + ": TEXCOORD_0 must be VEC2 with one per vertex");
            d.has_uv = true;
        }
        if (const int col = ref_of(*attributes, "COLOR_0", where); col >= 0) {
            d.color = accessor(col, where + " COLOR_0");
            if (d.color.components < 3 || d.color.count != d.vertex_count) fail(where + ": COLOR_0 must be VEC3/VEC4 with one per vertex");
            if (d.color.component_type != 5126) d.color.normalized = true;
            d.has_color = true;
        }
        if (const int idx = ref_of(prim, "indices", where); idx >= 0) {
            d.indices = accessor(idx, where + " indices");
            if (d.indices.components != 1 || (d.indices.component_type != 5121 && d.indices.component_type != 5123 && d.indices.component_type != 5125))
                fail(where + ": indices must be unsigned integer scalars");
            d.indexed = true;
        } else if (d.vertex_count > kNone) {
            fail(where + ": " + std::to_string(d.vertex_count) + " vertices without indices (at most 2^32 are read)");
        }
        if (d.mode == kTriangles && d.corner_count() % 3 != 0)
            fail(where + ": " + std::to_string(d.corner_count()) + " indices is not a multiple of 3");
        return d;
    }

    // Whether any primitive of the scene has texture coordinates / colours (from the JSON alone,
    // so that every chunk knows it from the start).
    void scan_attributes() {
        for (int r : roots())
            visit(r, Eigen::Matrix4d::Identity(), 0, [&](int, std::size_t, const json& prim, const Eigen::Matrix4d&) {
                const json* ext = member(prim, "extensions");
                const json* draco = ext ? member(*ext, "KHR_draco_mesh_compression") : nullptr;
                const json* attrs = draco ? member(*draco, "attributes") : member(prim, "attributes");
                any_uv_ |= attrs && member(*attrs, "TEXCOORD_0");
                any_color_ |= attrs && member(*attrs, "COLOR_0");
            });
    }

    void parse(const std::function<void(Mesh&)>* chunk, std::size_t max_triangles) {
        chunk_ = chunk;
        max_triangles_ = max_triangles;
        load();
        scene_triangles();
        scan_attributes();
        for (int r : roots())
            visit(r, Eigen::Matrix4d::Identity(), 0, [&](int m, std::size_t p, const json& prim, const Eigen::Matrix4d& world) {
                const Primitive d = primitive(m, p, prim);
                const int material = ref_of(prim, "material", d.where);
                emit(d, material_for(material), world);
            });
        if (mesh_.triangle_count() == 0 && chunks_ == 0) fail("no triangles in the default scene");
    }

    void emit(const Primitive& d, std::uint32_t material, const Eigen::Matrix4d& world) {
        const bool mirrored = world.topLeftCorner<3, 3>().determinant() < 0.0;
        const bool remapped = d.draco || d.indexed || d.mode != kTriangles;  // else every corner is a vertex of its own
        if (remapped) remap_.assign(d.vertex_count, kNone);  // only the vertices this primitive references
        made_.clear();
        const std::uint64_t triangles = d.triangle_count();
        for (std::uint64_t t = 0; t < triangles; ++t) {
            const auto corners = d.triangle(t);
            std::uint32_t tri[3];
            for (int c = 0; c < 3; ++c) {
                const std::uint64_t i = corners[std::size_t(c)];
                if (i >= d.vertex_count)
                    fail(d.where + ": index " + std::to_string(i) + " out of range (" + std::to_string(d.vertex_count) + " vertices)");
                if (!remapped) {
                    tri[c] = new_vertex(d, i, world);
                    continue;
                }
                if (remap_[i] == kNone) remap_[i] = new_vertex(d, i, world), made_.push_back(std::uint32_t(i));
                tri[c] = remap_[i];
            }
            if (mirrored) std::swap(tri[1], tri[2]);
            mesh_.indices.insert(mesh_.indices.end(), tri, tri + 3);
            mesh_.triangle_material.push_back(material);
            if (chunk_ && mesh_.triangle_count() >= max_triangles_) {
                flush();
                for (std::uint32_t i : made_) remap_[i] = kNone;  // the next chunk makes its own vertices
                made_.clear();
            }
        }
        remap_.clear();
        remap_.shrink_to_fit();
    }

    std::uint32_t new_vertex(const Primitive& d, std::uint64_t i, const Eigen::Matrix4d& world) {
        Eigen::Vector4d p;
        const draco::PointIndex point(static_cast<std::uint32_t>(i));
        if (d.draco) {
            double xyz[3];
            if (!d.draco_position->ConvertValue<double>(d.draco_position->mapped_index(point), 3, xyz)) fail(d.where + ": Draco POSITION cannot be read");
            p << xyz[0], xyz[1], xyz[2], 1.0;
        } else {
            p << d.position.get(i, 0), d.position.get(i, 1), d.position.get(i, 2), 1.0;
        }
        if (!p.allFinite()) fail(d.where + ": vertex " + std::to_string(i) + " has a non-finite coordinate");
        const Eigen::Vector4d w = world * p;
        const double z_up[3] = {w.x(), -w.z(), w.y()};  // glTF is y-up, Tessera z-up
        for (double x : z_up)
            if (!detail::sane_coordinate(x)) fail(d.where + ": vertex " + std::to_string(i) + " (node transforms applied): " + detail::coordinate_problem(x));
        if (!have_origin_) origin_ = detail::choose_origin(z_up[0], z_up[1], z_up[2]), have_origin_ = true;
        for (int k = 0; k < 3; ++k) mesh_.positions.push_back(static_cast<float>(z_up[k] - origin_[std::size_t(k)]));

        float uv[2] = {0.0f, 0.0f};
        if (d.has_uv) {
            if (d.draco && !d.draco_uv->ConvertValue<float>(d.draco_uv->mapped_index(point), 2, uv)) fail(d.where + ": Draco TEXCOORD_0 cannot be read");
            if (!d.draco) uv[0] = static_cast<float>(d.uv.get(i, 0)), uv[1] = static_cast<float>(d.uv.get(i, 1));
            if (!std::isfinite(uv[0]) || !std::isfinite(uv[1])) fail(d.where + ": vertex " + std::to_string(i) + " has a non-finite texture coordinate");
        }
        if (any_uv_) mesh_.uvs.insert(mesh_.uvs.end(), uv, uv + 2);

        std::uint8_t rgba[4] = {255, 255, 255, 255};
        if (d.has_color) {
            double c[4] = {1, 1, 1, 1};
            float decoded[4] = {1, 1, 1, 1};
            if (d.draco && !d.draco_color->ConvertValue<float>(d.draco_color->mapped_index(point), static_cast<std::int8_t>(d.draco_color_components), decoded))
                fail(d.where + ": Draco COLOR_0 cannot be read");
            const int n = d.draco ? 4 : std::min(d.color.components, 4);
            for (int k = 0; k < n; ++k) c[k] = d.draco ? decoded[k] : d.color.get(i, k);
            for (int k = 0; k < 3; ++k) rgba[k] = linear_to_srgb8(c[k]);  // glTF colours are linear
            rgba[3] = static_cast<std::uint8_t>(std::lround(std::clamp(c[3], 0.0, 1.0) * 255.0));
        }
        if (any_color_) mesh_.colors.insert(mesh_.colors.end(), rgba, rgba + 4);
        if (mesh_.vertex_count() >= kNone) fail("more than 4 billion vertices");
        return static_cast<std::uint32_t>(mesh_.vertex_count() - 1);
    }

    Mesh finish(Mesh& part) const {
        part.origin = origin_;
        return std::move(part);
    }

    // Hands the faces so far on as a mesh of their own; gives the mapped pages back to the kernel
    // (they stay in the page cache).
    void flush() {
        Mesh part = detail::take_chunk(mesh_);
        std::swap(part.colors, mesh_.colors);
        Mesh done = finish(part);
        ++chunks_;
        (*chunk_)(done);
        for (const auto& map : maps_)
            if (!map->empty()) ::madvise(const_cast<char*>(map->data()), map->size(), MADV_DONTNEED);
        if (!file_map_->empty()) ::madvise(const_cast<char*>(file_map_->data()), file_map_->size(), MADV_DONTNEED);
    }

    std::filesystem::path file_;
    std::shared_ptr<const std::string_view> file_map_;
    std::vector<int> parent_;  // per node: its parent, -1 for a root
    std::vector<std::shared_ptr<const std::string_view>> maps_;  // external buffers
    std::vector<std::vector<unsigned char>> decoded_;             // data-URI buffers
    std::vector<std::span<const std::uint8_t>> buffers_;
    std::span<const std::uint8_t> bin_;
    bool glb_ = false;
    json doc_;

    Mesh mesh_;
    std::array<double, 3> origin_{0, 0, 0};
    bool have_origin_ = false;
    std::vector<std::uint32_t> material_map_, remap_, made_;
    std::uint32_t default_material_ = kNone;
    bool any_uv_ = false, any_color_ = false;
    const std::function<void(Mesh&)>* chunk_ = nullptr;
    std::size_t max_triangles_ = 0, chunks_ = 0;
};

}  // namespace

Mesh read_gltf(const std::filesystem::path& file) { return GltfReader(file).read(); }

void read_gltf_chunks(const std::filesystem::path& file, std::size_t max_triangles, const std::function<void(Mesh&)>& chunk) {
    GltfReader(file).read_chunks(std::max<std::size_t>(1, max_triangles), chunk);
}

std::uint64_t gltf_triangle_count(const std::filesystem::path& file) { return GltfReader(file).declared_triangles(); }

}  // namespace tessera
