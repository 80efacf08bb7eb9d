// read_gltf: glTF 2.0 (.gltf + .bin, or .glb) through tinygltf, Draco primitives through draco.
//
// The tinygltf implementation of the whole library is compiled HERE, and only here: other files
// include <tiny_gltf.h> without TINYGLTF_IMPLEMENTATION. Debian's libtinygltf.so exists, but
// libdraco.so exports its own, older and differently laid out copy of the same tinygltf symbols, so
// which one a call reaches would depend on link order (it did: LoadASCIIFromFile saw null FS
// callbacks). Definitions inside our static library bind first, whatever the order.
// Images are never decoded (no stb): the image loader below keeps embedded images as encoded
// bytes, and external images stay uris (TINYGLTF_NO_EXTERNAL_IMAGE: not even read).
#define TINYGLTF_IMPLEMENTATION
#define TINYGLTF_NO_STB_IMAGE
#define TINYGLTF_NO_STB_IMAGE_WRITE
#define TINYGLTF_NO_EXTERNAL_IMAGE
#include <tiny_gltf.h>

#include <draco/compression/decode.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <fstream>
#include <iterator>
#include <nlohmann/json.hpp>
#include <string_view>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "tessera/readers.hpp"
#include "reader_detail.hpp"


namespace tessera {
namespace {

constexpr std::uint32_t kNone = std::numeric_limits<std::uint32_t>::max();

// tinygltf image callback: keep embedded images (bufferView, data URI) as encoded bytes in
// Image::image and leave external ones as their uri; nothing is decoded.
bool keep_encoded_image(tinygltf::Image* image, const int, std::string*, std::string*, int, int,
                        const unsigned char* bytes, int size, void*) {
    if (image->uri.empty() && bytes && size > 0) image->image.assign(bytes, bytes + size);
    return true;
}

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

// A typed, bounds-checked view of an accessor's elements.
struct AccessorView {
    const std::uint8_t* data = nullptr;  // null: all zeros (accessor without bufferView)
    std::size_t stride = 0, count = 0;
    int component_type = 0, components = 0;
    bool normalized = false;

    double get(std::size_t i, int c) const {
        if (!data) return 0.0;
        const std::uint8_t* p = data + i * stride;
        double v = 0.0, scale = 1.0;
        switch (component_type) {
            case TINYGLTF_COMPONENT_TYPE_BYTE: { std::int8_t x; std::memcpy(&x, p + c, 1); v = x; scale = 127.0; break; }
            case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE: v = p[c]; scale = 255.0; break;
            case TINYGLTF_COMPONENT_TYPE_SHORT: { std::int16_t x; std::memcpy(&x, p + 2 * c, 2); v = x; scale = 32767.0; break; }
            case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: { std::uint16_t x; std::memcpy(&x, p + 2 * c, 2); v = x; scale = 65535.0; break; }
            case TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT: { std::uint32_t x; std::memcpy(&x, p + 4 * c, 4); v = x; break; }
            case TINYGLTF_COMPONENT_TYPE_FLOAT: { float x; std::memcpy(&x, p + 4 * c, 4); v = x; break; }
            default: break;
        }
        return normalized ? std::max(v / scale, -1.0) : v;
    }
};

// The vertex attributes of one primitive, whether read from accessors or decoded by Draco.
struct PrimitiveData {
    std::size_t vertex_count = 0;
    std::vector<std::uint32_t> triangles;
    // Accessor path
    AccessorView position, uv, color;
    // Draco path (decoded to flat arrays)
    std::vector<double> draco_position;
    std::vector<float> draco_uv, draco_color;
    int draco_color_components = 0;
    bool draco = false, has_uv = false, has_color = false;
};

class GltfReader {
public:
    explicit GltfReader(std::filesystem::path file) : file_(std::move(file)) {}

    Mesh read() {
        load();
        std::vector<int> roots;
        if (!model_.scenes.empty()) {
            const int s = model_.defaultScene >= 0 ? model_.defaultScene : 0;
            if (std::size_t(s) >= model_.scenes.size()) fail("default scene " + std::to_string(s) + " does not exist");
            roots = model_.scenes[std::size_t(s)].nodes;
        } else {  // no scene: every node that is nobody's child
            std::vector<bool> child(model_.nodes.size(), false);
            for (const auto& n : model_.nodes)
                for (int c : n.children)
                    if (c >= 0 && std::size_t(c) < child.size()) child[std::size_t(c)] = true;
            for (std::size_t i = 0; i < child.size(); ++i)
                if (!child[i]) roots.push_back(int(i));
        }
        for (int r : roots) visit(r, Eigen::Matrix4d::Identity(), 0);
        if (mesh_.triangle_count() == 0) fail("no triangles in the default scene");
        if (!any_uv_) mesh_.uvs.clear();
        if (!any_color_) mesh_.colors.clear();
        mesh_.origin = origin_;
        return std::move(mesh_);
    }

private:
    [[noreturn]] void fail(const std::string& what) const { throw InputError(file_.string() + ": " + what); }

    void load() {
        std::vector<unsigned char> bytes;
        {
            std::ifstream in(file_, std::ios::binary);
            if (!in) fail("cannot open");
            bytes.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
        }
        const bool binary = bytes.size() >= 4 && std::memcmp(bytes.data(), "glTF", 4) == 0;
        strip_draco_indices(bytes, binary);

        tinygltf::TinyGLTF loader;
        loader.SetImageLoader(keep_encoded_image, nullptr);
        std::string err, warn;
        const std::string base_dir = file_.parent_path().string();
        bool ok = false;
        try {
            ok = binary ? loader.LoadBinaryFromMemory(&model_, &err, &warn, bytes.data(), unsigned(bytes.size()), base_dir)
                        : loader.LoadASCIIFromString(&model_, &err, &warn, reinterpret_cast<const char*>(bytes.data()),
                                                     unsigned(bytes.size()), base_dir);
        } catch (const std::exception& e) {
            fail(std::string("cannot parse: ") + e.what());
        }
        if (!ok) {
            while (!err.empty() && (err.back() == '\n' || err.back() == ' ')) err.pop_back();
            fail("cannot parse: " + (err.empty() ? std::string("unknown error") : err));
        }
    }

    // tinygltf without Draco support rejects a Draco primitive's `indices` accessor, which has no
    // bufferView; the faces come from the Draco data anyway, so the reference is dropped first.
    void strip_draco_indices(std::vector<unsigned char>& bytes, bool binary) const {
        std::size_t json_begin = 0, json_size = bytes.size();
        if (binary) {
            if (bytes.size() < 20) fail("truncated glb (" + std::to_string(bytes.size()) + " bytes)");
            std::uint32_t chunk_size, chunk_type;
            std::memcpy(&chunk_size, &bytes[12], 4);
            std::memcpy(&chunk_type, &bytes[16], 4);
            if (chunk_type != 0x4E4F534Au || 20 + std::uint64_t(chunk_size) > bytes.size())
                fail("truncated or malformed glb (JSON chunk)");
            json_begin = 20;
            json_size = chunk_size;
        }
        const std::string_view json_text(reinterpret_cast<const char*>(bytes.data()) + json_begin, json_size);
        if (json_text.find("KHR_draco_mesh_compression") == std::string_view::npos) return;
        nlohmann::json j = nlohmann::json::parse(json_text, nullptr, false);
        if (j.is_discarded() || !j.contains("meshes") || !j["meshes"].is_array()) return;  // tinygltf reports it
        bool changed = false;
        for (auto& mesh : j["meshes"]) {
            if (!mesh.is_object() || !mesh.contains("primitives") || !mesh["primitives"].is_array()) continue;
            for (auto& prim : mesh["primitives"])
                if (prim.is_object() && prim.contains("indices") && prim.contains("extensions") && prim["extensions"].is_object() &&
                    prim["extensions"].contains("KHR_draco_mesh_compression"))
                    prim.erase("indices"), changed = true;
        }
        if (!changed) return;
        std::string text = j.dump();
        if (!binary) {
            bytes.assign(text.begin(), text.end());
            return;
        }
        while (text.size() % 4) text.push_back(' ');
        std::vector<unsigned char> glb(bytes.begin(), bytes.begin() + 12);
        const auto put32 = [&](std::uint32_t v) { glb.insert(glb.end(), reinterpret_cast<unsigned char*>(&v), reinterpret_cast<unsigned char*>(&v) + 4); };
        put32(static_cast<std::uint32_t>(text.size()));
        put32(0x4E4F534Au);
        glb.insert(glb.end(), text.begin(), text.end());
        glb.insert(glb.end(), bytes.begin() + std::ptrdiff_t(json_begin + json_size), bytes.end());
        const auto total = static_cast<std::uint32_t>(glb.size());
        std::memcpy(&glb[8], &total, 4);
        bytes.swap(glb);
    }

    static Eigen::Matrix4d local_matrix(const tinygltf::Node& n) {
        Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
        if (n.matrix.size() == 16) {
            for (int i = 0; i < 16; ++i) m(i % 4, i / 4) = n.matrix[std::size_t(i)];  // column-major
            return m;
        }
        Eigen::Affine3d a = Eigen::Affine3d::Identity();
        if (n.translation.size() == 3) a.translate(Eigen::Vector3d(n.translation[0], n.translation[1], n.translation[2]));
        if (n.rotation.size() == 4)
            a.rotate(Eigen::Quaterniond(n.rotation[3], n.rotation[0], n.rotation[1], n.rotation[2]).normalized());
        if (n.scale.size() == 3) a.scale(Eigen::Vector3d(n.scale[0], n.scale[1], n.scale[2]));
        return a.matrix();
    }

    void visit(int index, const Eigen::Matrix4d& parent, int depth) {
        if (index < 0 || std::size_t(index) >= model_.nodes.size()) fail("node " + std::to_string(index) + " does not exist");
        if (depth > 256) fail("node hierarchy deeper than 256 (a cycle?)");
        const tinygltf::Node& node = model_.nodes[std::size_t(index)];
        const Eigen::Matrix4d world = parent * local_matrix(node);
        if (node.mesh >= 0) {
            if (std::size_t(node.mesh) >= model_.meshes.size()) fail("node " + std::to_string(index) + ": mesh " + std::to_string(node.mesh) + " does not exist");
            const auto& m = model_.meshes[std::size_t(node.mesh)];
            for (std::size_t p = 0; p < m.primitives.size(); ++p) add_primitive(node.mesh, p, m.primitives[p], world);
        }
        for (int c : node.children) visit(c, world, depth + 1);
    }

    AccessorView accessor(int index, const std::string& where) const {
        if (index < 0 || std::size_t(index) >= model_.accessors.size())
            fail(where + ": accessor " + std::to_string(index) + " does not exist");
        const tinygltf::Accessor& a = model_.accessors[std::size_t(index)];
        const std::string name = where + ": accessor " + std::to_string(index);
        if (a.sparse.isSparse) fail(name + " is sparse (not supported)");
        AccessorView v;
        v.count = a.count;
        v.component_type = a.componentType;
        v.components = tinygltf::GetNumComponentsInType(static_cast<std::uint32_t>(a.type));
        v.normalized = a.normalized;
        const int csize = tinygltf::GetComponentSizeInBytes(static_cast<std::uint32_t>(a.componentType));
        if (v.components <= 0 || csize <= 0) fail(name + " has an invalid type");
        if (a.bufferView < 0) return v;
        if (std::size_t(a.bufferView) >= model_.bufferViews.size()) fail(name + ": bufferView does not exist");
        const tinygltf::BufferView& bv = model_.bufferViews[std::size_t(a.bufferView)];
        if (bv.buffer < 0 || std::size_t(bv.buffer) >= model_.buffers.size()) fail(name + ": buffer does not exist");
        const auto& buffer = model_.buffers[std::size_t(bv.buffer)].data;
        const int stride = a.ByteStride(bv);
        if (stride <= 0) fail(name + " has an invalid byteStride");
        v.stride = std::size_t(stride);
        const std::size_t elem = std::size_t(csize) * std::size_t(v.components);
        const std::size_t need = a.count == 0 ? 0 : a.byteOffset + (a.count - 1) * v.stride + elem;
        if (bv.byteOffset + bv.byteLength > buffer.size() || need > bv.byteLength)
            fail(name + " reaches past the end of its buffer (truncated file?)");
        v.data = buffer.data() + bv.byteOffset + a.byteOffset;
        return v;
    }

    std::uint32_t material_for(int gltf_material) {
        if (gltf_material < 0) {
            if (default_material_ == kNone) {
                default_material_ = static_cast<std::uint32_t>(mesh_.materials.size());
                mesh_.materials.push_back(Material{"default"});
            }
            return default_material_;
        }
        if (std::size_t(gltf_material) >= model_.materials.size()) fail("material " + std::to_string(gltf_material) + " does not exist");
        if (material_map_.empty()) material_map_.assign(model_.materials.size(), kNone);
        std::uint32_t& slot = material_map_[std::size_t(gltf_material)];
        if (slot != kNone) return slot;
        const tinygltf::Material& gm = model_.materials[std::size_t(gltf_material)];
        Material m{gm.name.empty() ? "material" + std::to_string(gltf_material) : gm.name};
        const auto& factor = gm.pbrMetallicRoughness.baseColorFactor;
        for (std::size_t i = 0; i < 4 && i < factor.size(); ++i) m.color[i] = static_cast<float>(factor[i]);
        const int tex = gm.pbrMetallicRoughness.baseColorTexture.index;
        if (tex >= 0) {
            if (std::size_t(tex) >= model_.textures.size()) fail("material " + std::to_string(gltf_material) + ": texture " + std::to_string(tex) + " does not exist");
            const tinygltf::Texture& t = model_.textures[std::size_t(tex)];
            int source = t.source;
            if (auto it = t.extensions.find("EXT_texture_webp"); source < 0 && it != t.extensions.end() && it->second.Has("source"))
                source = it->second.Get("source").GetNumberAsInt();
            if (source < 0 || std::size_t(source) >= model_.images.size()) fail("texture " + std::to_string(tex) + ": image does not exist");
            const tinygltf::Image& image = model_.images[std::size_t(source)];
            if (!image.uri.empty()) {
                m.texture_file = std::filesystem::absolute(file_.parent_path() / percent_decode(image.uri)).lexically_normal();
                if (!std::filesystem::exists(m.texture_file))
                    fail("image " + std::to_string(source) + ": texture '" + image.uri + "' not found (" + m.texture_file.string() + ")");
            } else if (!image.image.empty()) {
                m.texture_bytes.assign(image.image.begin(), image.image.end());
            } else {
                fail("image " + std::to_string(source) + " has no data");
            }
        }
        slot = static_cast<std::uint32_t>(mesh_.materials.size());
        mesh_.materials.push_back(std::move(m));
        return slot;
    }

    void triangulate(int mode, const std::vector<std::uint32_t>& idx, std::vector<std::uint32_t>& out, const std::string& where) const {
        const std::size_t n = idx.size();
        switch (mode) {
            case TINYGLTF_MODE_TRIANGLES:
                if (n % 3 != 0) fail(where + ": " + std::to_string(n) + " indices is not a multiple of 3");
                out = idx;
                break;
            case TINYGLTF_MODE_TRIANGLE_STRIP:
                for (std::size_t i = 0; i + 2 < n; ++i) {
                    const std::size_t odd = i % 2;
                    out.insert(out.end(), {idx[i], idx[i + 1 + odd], idx[i + 2 - odd]});
                }
                break;
            case TINYGLTF_MODE_TRIANGLE_FAN:
                for (std::size_t i = 1; i + 1 < n; ++i) out.insert(out.end(), {idx[0], idx[i], idx[i + 1]});
                break;
            default:
                fail(where + ": primitive mode " + std::to_string(mode) + " (points or lines) is not a surface");
        }
    }

    void decode_draco(const tinygltf::Value& ext, PrimitiveData& d, const std::string& where) const {
        if (!ext.Has("bufferView") || !ext.Has("attributes")) fail(where + ": KHR_draco_mesh_compression lacks bufferView or attributes");
        const int bvi = ext.Get("bufferView").GetNumberAsInt();
        if (bvi < 0 || std::size_t(bvi) >= model_.bufferViews.size()) fail(where + ": Draco bufferView does not exist");
        const auto& bv = model_.bufferViews[std::size_t(bvi)];
        if (bv.buffer < 0 || std::size_t(bv.buffer) >= model_.buffers.size()) fail(where + ": Draco buffer does not exist");
        const auto& buffer = model_.buffers[std::size_t(bv.buffer)].data;
        if (bv.byteOffset + bv.byteLength > buffer.size()) fail(where + ": Draco data reaches past the end of its buffer (truncated file?)");
        draco::DecoderBuffer in;
        in.Init(reinterpret_cast<const char*>(buffer.data() + bv.byteOffset), bv.byteLength);
        draco::Decoder decoder;
        auto decoded = decoder.DecodeMeshFromBuffer(&in);
        if (!decoded.ok()) fail(where + ": Draco decoding failed: " + decoded.status().error_msg_string());
        const std::unique_ptr<draco::Mesh> dm = std::move(decoded).value();
        const tinygltf::Value& attrs = ext.Get("attributes");
        auto attribute = [&](const char* name) -> const draco::PointAttribute* {
            if (!attrs.Has(name)) return nullptr;
            const auto* a = dm->GetAttributeByUniqueId(static_cast<std::uint32_t>(attrs.Get(name).GetNumberAsInt()));
            if (!a) fail(where + ": Draco attribute " + name + " missing from the compressed data");
            return a;
        };
        const draco::PointAttribute* pos = attribute("POSITION");
        if (!pos) fail(where + ": Draco primitive without POSITION");
        const draco::PointAttribute* uv = attribute("TEXCOORD_0");
        const draco::PointAttribute* col = attribute("COLOR_0");
        d.draco = true;
        d.vertex_count = dm->num_points();
        d.draco_position.resize(3 * d.vertex_count);
        if (uv) d.draco_uv.resize(2 * d.vertex_count), d.has_uv = true;
        if (col) {
            d.draco_color_components = std::clamp<int>(col->num_components(), 3, 4);
            d.draco_color.assign(4 * d.vertex_count, 1.0f);
            d.has_color = true;
        }
        for (draco::PointIndex p(0); p < dm->num_points(); ++p) {
            const std::size_t i = p.value();
            if (!pos->ConvertValue<double>(pos->mapped_index(p), 3, &d.draco_position[3 * i]))
                fail(where + ": Draco POSITION cannot be read");
            if (uv && !uv->ConvertValue<float>(uv->mapped_index(p), 2, &d.draco_uv[2 * i]))
                fail(where + ": Draco TEXCOORD_0 cannot be read");
            if (col && !col->ConvertValue<float>(col->mapped_index(p), static_cast<std::int8_t>(d.draco_color_components), &d.draco_color[4 * i]))
                fail(where + ": Draco COLOR_0 cannot be read");
        }
        d.triangles.reserve(3 * dm->num_faces());
        for (draco::FaceIndex f(0); f < dm->num_faces(); ++f)
            for (int c = 0; c < 3; ++c) d.triangles.push_back(dm->face(f)[c].value());
    }

    void add_primitive(int mesh_index, std::size_t prim_index, const tinygltf::Primitive& prim, const Eigen::Matrix4d& world) {
        const std::string where = "mesh " + std::to_string(mesh_index) + " primitive " + std::to_string(prim_index);
        const int mode = prim.mode < 0 ? TINYGLTF_MODE_TRIANGLES : prim.mode;
        PrimitiveData d;
        if (auto ext = prim.extensions.find("KHR_draco_mesh_compression"); ext != prim.extensions.end()) {
            if (mode != TINYGLTF_MODE_TRIANGLES && mode != TINYGLTF_MODE_TRIANGLE_STRIP)
                fail(where + ": Draco primitive mode " + std::to_string(mode) + " is not a surface");
            decode_draco(ext->second, d, where);
        } else {
            auto pos = prim.attributes.find("POSITION");
            if (pos == prim.attributes.end()) fail(where + " has no POSITION");
            d.position = accessor(pos->second, where + " POSITION");
            if (d.position.components != 3) fail(where + ": POSITION must be VEC3");  // integer ones: KHR_mesh_quantization
            d.vertex_count = d.position.count;
            if (auto uv = prim.attributes.find("TEXCOORD_0"); uv != prim.attributes.end()) {
                d.uv = accessor(uv->second, where + " TEXCOORD_0");
                if (d.uv.components != 2 || d.uv.count != d.vertex_count) fail(where + ": TEXCOORD_0 must be VEC2 with one per vertex");
                d.has_uv = true;
            }
            if (auto col = prim.attributes.find("COLOR_0"); col != prim.attributes.end()) {
                d.color = accessor(col->second, where + " COLOR_0");
                if (d.color.components < 3 || d.color.count != d.vertex_count) fail(where + ": COLOR_0 must be VEC3/VEC4 with one per vertex");
                if (d.color.component_type != TINYGLTF_COMPONENT_TYPE_FLOAT) d.color.normalized = true;
                d.has_color = true;
            }
            std::vector<std::uint32_t> idx;
            if (prim.indices >= 0) {
                const AccessorView iv = accessor(prim.indices, where + " indices");
                if (iv.components != 1 || iv.component_type == TINYGLTF_COMPONENT_TYPE_FLOAT) fail(where + ": indices must be unsigned integer scalars");
                idx.resize(iv.count);
                for (std::size_t i = 0; i < iv.count; ++i) idx[i] = static_cast<std::uint32_t>(iv.get(i, 0));
            } else {
                idx.resize(d.vertex_count);
                for (std::size_t i = 0; i < idx.size(); ++i) idx[i] = static_cast<std::uint32_t>(i);
            }
            triangulate(mode, idx, d.triangles, where);
        }
        emit(d, material_for(prim.material), world, where);
    }

    void emit(const PrimitiveData& d, std::uint32_t material, const Eigen::Matrix4d& world, const std::string& where) {
        const bool mirrored = world.topLeftCorner<3, 3>().determinant() < 0.0;
        remap_.assign(d.vertex_count, kNone);  // only the vertices this primitive references
        for (std::size_t t = 0; t < d.triangles.size(); t += 3) {
            std::uint32_t tri[3];
            for (int c = 0; c < 3; ++c) {
                const std::uint32_t i = d.triangles[t + std::size_t(c)];
                if (i >= d.vertex_count)
                    fail(where + ": index " + std::to_string(i) + " out of range (" + std::to_string(d.vertex_count) + " vertices)");
                if (remap_[i] == kNone) remap_[i] = new_vertex(d, i, world, where);
                tri[c] = remap_[i];
            }
            if (mirrored) std::swap(tri[1], tri[2]);
            mesh_.indices.insert(mesh_.indices.end(), tri, tri + 3);
            mesh_.triangle_material.push_back(material);
        }
    }

    std::uint32_t new_vertex(const PrimitiveData& d, std::size_t i, const Eigen::Matrix4d& world, const std::string& where) {
        Eigen::Vector4d p;
        if (d.draco) p << d.draco_position[3 * i], d.draco_position[3 * i + 1], d.draco_position[3 * i + 2], 1.0;
        else p << d.position.get(i, 0), d.position.get(i, 1), d.position.get(i, 2), 1.0;
        if (!p.allFinite()) fail(where + ": vertex " + std::to_string(i) + " has a non-finite coordinate");
        const Eigen::Vector4d w = world * p;
        const double z_up[3] = {w.x(), -w.z(), w.y()};  // glTF is y-up, Tessera z-up
        if (mesh_.positions.empty()) origin_ = detail::choose_origin(z_up[0], z_up[1], z_up[2]);
        for (int k = 0; k < 3; ++k) mesh_.positions.push_back(static_cast<float>(z_up[k] - origin_[std::size_t(k)]));

        float uv[2] = {0.0f, 0.0f};
        if (d.has_uv) {
            if (d.draco) uv[0] = d.draco_uv[2 * i], uv[1] = d.draco_uv[2 * i + 1];
            else uv[0] = static_cast<float>(d.uv.get(i, 0)), uv[1] = static_cast<float>(d.uv.get(i, 1));
            if (!std::isfinite(uv[0]) || !std::isfinite(uv[1])) fail(where + ": vertex " + std::to_string(i) + " has a non-finite texture coordinate");
            any_uv_ = true;
        }
        mesh_.uvs.insert(mesh_.uvs.end(), uv, uv + 2);

        std::uint8_t rgba[4] = {255, 255, 255, 255};
        if (d.has_color) {
            double c[4] = {1, 1, 1, 1};
            const int n = d.draco ? 4 : std::min(d.color.components, 4);
            for (int k = 0; k < n; ++k) c[k] = d.draco ? d.draco_color[4 * i + std::size_t(k)] : d.color.get(i, k);
            for (int k = 0; k < 3; ++k) rgba[k] = linear_to_srgb8(c[k]);  // glTF colours are linear
            rgba[3] = static_cast<std::uint8_t>(std::lround(std::clamp(c[3], 0.0, 1.0) * 255.0));
            any_color_ = true;
        }
        mesh_.colors.insert(mesh_.colors.end(), rgba, rgba + 4);
        if (mesh_.vertex_count() >= kNone) fail("more than 4 billion vertices");
        return static_cast<std::uint32_t>(mesh_.vertex_count() - 1);
    }

    std::filesystem::path file_;
    tinygltf::Model model_;
    Mesh mesh_;
    std::array<double, 3> origin_{0, 0, 0};
    std::vector<std::uint32_t> material_map_, remap_;
    std::uint32_t default_material_ = kNone;
    bool any_uv_ = false, any_color_ = false;
};

}  // namespace

Mesh read_gltf(const std::filesystem::path& file) { return GltfReader(file).read(); }

}  // namespace tessera
