// glb writer: one tile's content → binary glTF 2.0 in memory. The JSON is built with nlohmann_json
// and Draco is driven directly, because Debian's tinygltf has no Draco support.
#include "tessera/glb_writer.hpp"

#include <draco/compression/encode.h>
#include <draco/mesh/mesh.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <stdexcept>
#include <string>

namespace tessera {
namespace {

using nlohmann::json;

constexpr int kFloat = 5126;
constexpr int kUnsignedByte = 5121;
constexpr int kUnsignedShort = 5123;
constexpr int kUnsignedInt = 5125;
constexpr int kArrayBuffer = 34962;
constexpr int kElementArrayBuffer = 34963;

void validate(const TileContent& c) {
    if (c.positions.size() % 3 != 0)
        throw std::invalid_argument("write_glb: positions size " + std::to_string(c.positions.size()) +
                                    " is not a multiple of 3");
    const std::size_t n = c.positions.size() / 3;
    if (n == 0) throw std::invalid_argument("write_glb: no vertices");
    if (c.indices.empty() || c.indices.size() % 3 != 0)
        throw std::invalid_argument("write_glb: indices size " + std::to_string(c.indices.size()) +
                                    " is not a positive multiple of 3");
    if (!c.uvs.empty() && c.uvs.size() != 2 * n)
        throw std::invalid_argument("write_glb: uvs size " + std::to_string(c.uvs.size()) +
                                    " is not 2 x vertex count " + std::to_string(n));
    if (!c.colors.empty() && c.colors.size() != 4 * n)
        throw std::invalid_argument("write_glb: colors size " + std::to_string(c.colors.size()) +
                                    " is not 4 x vertex count " + std::to_string(n));
    if (!c.image.empty() && c.uvs.empty())
        throw std::invalid_argument("write_glb: an image is given but no uvs");
    if (!c.image.empty() && c.image_mime != "image/jpeg" && c.image_mime != "image/png" &&
        c.image_mime != "image/webp")
        throw std::invalid_argument("write_glb: unsupported image mime type '" + c.image_mime + "'");
    if (n > std::numeric_limits<std::uint32_t>::max())
        throw std::invalid_argument("write_glb: too many vertices");
    for (std::size_t i = 0; i < c.indices.size(); ++i)
        if (c.indices[i] >= n)
            throw std::invalid_argument("write_glb: index " + std::to_string(i) + " = " +
                                        std::to_string(c.indices[i]) + " is out of range (" +
                                        std::to_string(n) + " vertices)");
    for (std::size_t i = 0; i < c.positions.size(); ++i)
        if (!std::isfinite(c.positions[i]))
            throw std::invalid_argument("write_glb: position of vertex " + std::to_string(i / 3) +
                                        " is not finite");
    for (std::size_t i = 0; i < c.uvs.size(); ++i)
        if (!std::isfinite(c.uvs[i]))
            throw std::invalid_argument("write_glb: uv of vertex " + std::to_string(i / 2) +
                                        " is not finite");
}

// Appends bytes to the BIN chunk as a new bufferView, 4-byte aligned as glTF requires for floats.
class BinBuilder {
public:
    int add_view(const void* data, std::size_t size, int target, json& views) {
        while (bin_.size() % 4 != 0) bin_.push_back(0);
        json view = {{"buffer", 0}, {"byteOffset", bin_.size()}, {"byteLength", size}};
        if (target != 0) view["target"] = target;
        const auto* p = static_cast<const std::uint8_t*>(data);
        bin_.insert(bin_.end(), p, p + size);
        views.push_back(std::move(view));
        return static_cast<int>(views.size()) - 1;
    }
    std::vector<std::uint8_t>& bytes() { return bin_; }

private:
    std::vector<std::uint8_t> bin_;
};

json accessor(int component_type, std::size_t count, const char* type) {
    return {{"componentType", component_type}, {"count", count}, {"type", type}};
}

// Number of quantisation bits so that `range` (the largest axis range) over 2^bits − 1 steps is ≤ step.
int position_bits(double range, double step) {
    if (!(step > 0.0)) return 30;
    const double levels = range / step + 1.0;
    const int bits = static_cast<int>(std::ceil(std::log2(levels)));
    return std::clamp(bits, 1, 30);
}

struct DracoResult {
    draco::EncoderBuffer buffer;
    std::size_t points = 0, faces = 0;
    int position_id = -1, uv_id = -1, color_id = -1, normal_id = -1;
};

// Unit vertex normals (y-up, as the positions given), each the area-weighted mean of the normals
// of the triangles at its position: the copies of a vertex that a texture seam splits get the same
// normal (no shading step at the seam, one value for Draco); a vertex of zero-area triangles only
// gets +y.
std::vector<float> vertex_normals(const std::vector<float>& pos, const std::vector<std::uint32_t>& indices) {
    const std::size_t n = pos.size() / 3;
    std::vector<std::uint32_t> order(n), first(n);
    for (std::uint32_t v = 0; v < n; ++v) order[v] = v;
    const auto less = [&](std::uint32_t a, std::uint32_t b) {
        return std::lexicographical_compare(&pos[3 * std::size_t(a)], &pos[3 * std::size_t(a)] + 3, &pos[3 * std::size_t(b)], &pos[3 * std::size_t(b)] + 3);
    };
    std::sort(order.begin(), order.end(), less);
    for (std::size_t i = 0; i < n; ++i)
        first[order[i]] = i > 0 && !less(order[i - 1], order[i]) ? first[order[i - 1]] : order[i];
    std::vector<double> sum(pos.size(), 0.0);
    for (std::size_t t = 0; t + 2 < indices.size(); t += 3) {
        const float* a = &pos[3 * std::size_t(indices[t])];
        const float* b = &pos[3 * std::size_t(indices[t + 1])];
        const float* c = &pos[3 * std::size_t(indices[t + 2])];
        const double u[3] = {double(b[0]) - a[0], double(b[1]) - a[1], double(b[2]) - a[2]};
        const double v[3] = {double(c[0]) - a[0], double(c[1]) - a[1], double(c[2]) - a[2]};
        const double normal[3] = {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
        for (int k = 0; k < 3; ++k)
            for (int i = 0; i < 3; ++i) sum[3 * std::size_t(first[indices[t + std::size_t(k)]]) + std::size_t(i)] += normal[i];
    }
    std::vector<float> normals(pos.size());
    for (std::size_t v = 0; v < n; ++v) {
        for (std::size_t i = 0; i < 3; ++i) sum[3 * v + i] = sum[3 * std::size_t(first[v]) + i];
        const double length = std::sqrt(sum[3 * v] * sum[3 * v] + sum[3 * v + 1] * sum[3 * v + 1] + sum[3 * v + 2] * sum[3 * v + 2]);
        for (std::size_t i = 0; i < 3; ++i) normals[3 * v + i] = length > 0 ? float(sum[3 * v + i] / length) : (i == 1 ? 1.0f : 0.0f);
    }
    return normals;
}

// Draco's position grid: `bits` per axis from `origin`, spanning `range` (the same on every axis).
struct PositionGrid {
    int bits = 30;
    float origin[3] = {0, 0, 0};
    float range = 0;  // 0: Draco's own, the largest axis range
};

DracoResult encode_draco(const std::vector<float>& pos_yup, const TileContent& c, bool with_uvs,
                         bool with_colors, const std::vector<float>& normals, const PositionGrid& grid, const GlbOptions& o) {
    const std::size_t n = pos_yup.size() / 3;
    const std::size_t t = c.indices.size() / 3;
    draco::Mesh mesh;
    mesh.set_num_points(static_cast<std::uint32_t>(n));
    mesh.SetNumFaces(t);
    for (std::size_t f = 0; f < t; ++f)
        mesh.SetFace(draco::FaceIndex(static_cast<std::uint32_t>(f)),
                     {draco::PointIndex(c.indices[3 * f]), draco::PointIndex(c.indices[3 * f + 1]),
                      draco::PointIndex(c.indices[3 * f + 2])});

    auto add = [&](draco::GeometryAttribute::Type type, const void* data, int comps,
                   draco::DataType dt, bool normalized, int elem_size) {
        draco::GeometryAttribute ga;
        ga.Init(type, nullptr, static_cast<std::uint8_t>(comps), dt, normalized,
                static_cast<std::int64_t>(comps * elem_size), 0);
        const int id = mesh.AddAttribute(ga, true, static_cast<std::uint32_t>(n));
        auto* att = mesh.attribute(id);
        const auto* p = static_cast<const std::uint8_t*>(data);
        for (std::size_t i = 0; i < n; ++i)
            att->SetAttributeValue(draco::AttributeValueIndex(static_cast<std::uint32_t>(i)),
                                   p + i * comps * elem_size);
        return id;
    };
    DracoResult r;
    const int pid = add(draco::GeometryAttribute::POSITION, pos_yup.data(), 3, draco::DT_FLOAT32,
                        false, 4);
    const int tid = with_uvs ? add(draco::GeometryAttribute::TEX_COORD, c.uvs.data(), 2,
                                   draco::DT_FLOAT32, false, 4)
                             : -1;
    const int cid = with_colors ? add(draco::GeometryAttribute::COLOR, c.colors.data(), 4,
                                      draco::DT_UINT8, true, 1)
                                : -1;
    const int nid = normals.empty() ? -1 : add(draco::GeometryAttribute::NORMAL, normals.data(), 3, draco::DT_FLOAT32, false, 4);

    // One value per distinct position (and uv): a vertex that a texture seam splits in two is then
    // one corner of the connectivity with two uvs, so edgebreaker keeps the surface whole across
    // the seam and codes each seam vertex's position once (−11 % of the baked tiles' geometry,
    // whose small charts split a fifth of the vertices). The decoded vertices are the same.
    mesh.DeduplicateAttributeValues();
    mesh.DeduplicatePointIds();
    draco::Encoder enc;
    enc.SetTrackEncodedProperties(true);  // the accessor counts are those of the decoded mesh
    if (grid.range > 0)
        enc.SetAttributeExplicitQuantization(draco::GeometryAttribute::POSITION, grid.bits, 3, grid.origin, grid.range);
    else
        enc.SetAttributeQuantization(draco::GeometryAttribute::POSITION, grid.bits);
    enc.SetAttributeQuantization(draco::GeometryAttribute::TEX_COORD, std::clamp(o.uv_bits, 1, 30));
    if (nid >= 0) enc.SetAttributeQuantization(draco::GeometryAttribute::NORMAL, std::clamp(o.normal_bits, 1, 30));
    const int speed = std::clamp(o.draco_speed, 0, 10);
    enc.SetSpeedOptions(speed, speed);
    // Edgebreaker compresses connectivity far better; the sequential method is only faster.
    enc.SetEncodingMethod(speed >= 10 ? draco::MESH_SEQUENTIAL_ENCODING
                                      : draco::MESH_EDGEBREAKER_ENCODING);
    const draco::Status status = enc.EncodeMeshToBuffer(mesh, &r.buffer);
    if (!status.ok())
        throw std::runtime_error(std::string("write_glb: draco encoding failed: ") +
                                 status.error_msg());
    r.points = enc.num_encoded_points();
    r.faces = enc.num_encoded_faces();
    r.position_id = static_cast<int>(mesh.attribute(pid)->unique_id());
    if (tid >= 0) r.uv_id = static_cast<int>(mesh.attribute(tid)->unique_id());
    if (cid >= 0) r.color_id = static_cast<int>(mesh.attribute(cid)->unique_id());
    if (nid >= 0) r.normal_id = static_cast<int>(mesh.attribute(nid)->unique_id());
    return r;
}

void append_u32(std::vector<std::uint8_t>& out, std::uint32_t v) {
    for (int i = 0; i < 4; ++i) out.push_back(static_cast<std::uint8_t>(v >> (8 * i)));
}

}  // namespace

std::vector<std::uint8_t> write_glb(const TileContent& c, const GlbOptions& o) {
    validate(c);
    const std::size_t n = c.positions.size() / 3;
    const bool with_image = !c.image.empty();
    const bool with_uvs = !c.uvs.empty();
    // A photo texture already carries the colour; vertex colours would multiply it a second time.
    const bool with_colors = !c.colors.empty() && !with_image;

    // z-up → y-up: (x, y, z) → (x, z, -y).
    std::vector<float> pos(3 * n);
    float mn[3] = {std::numeric_limits<float>::max(), std::numeric_limits<float>::max(),
                   std::numeric_limits<float>::max()};
    float mx[3] = {std::numeric_limits<float>::lowest(), std::numeric_limits<float>::lowest(),
                   std::numeric_limits<float>::lowest()};
    for (std::size_t i = 0; i < n; ++i) {
        pos[3 * i] = c.positions[3 * i];
        pos[3 * i + 1] = c.positions[3 * i + 2];
        pos[3 * i + 2] = -c.positions[3 * i + 1];
        for (int a = 0; a < 3; ++a) {
            mn[a] = std::min(mn[a], pos[3 * i + a]);
            mx[a] = std::max(mx[a], pos[3 * i + a]);
        }
    }

    json gltf;
    gltf["asset"] = {{"version", "2.0"}, {"generator", "Tessera"}};
    gltf["scene"] = 0;
    gltf["scenes"] = json::array({{{"nodes", {0}}}});
    gltf["nodes"] = json::array({{{"mesh", 0}}});
    json views = json::array();
    json accessors = json::array();
    json attributes = json::object();
    json primitive = {{"mode", 4}, {"material", 0}};
    // A photo texture holds the site's light: drawn unlit. Without one, the surface is lit by the
    // client's lights through its normals, or a scan would show as a flat silhouette.
    std::vector<std::string> used;
    if (with_image) used.push_back("KHR_materials_unlit");
    const std::vector<float> normals = with_image ? std::vector<float>() : vertex_normals(pos, c.indices);
    BinBuilder bin;

    json pos_acc = accessor(kFloat, n, "VEC3");
    pos_acc["min"] = {mn[0], mn[1], mn[2]};
    pos_acc["max"] = {mx[0], mx[1], mx[2]};

    if (o.draco) {
        // The grid is the step asked for, not Draco's own (the largest axis range over 2^bits − 1
        // intervals, up to 2× finer as the bits round up): the finer steps cost bytes that the
        // declared error, which counts the step asked for, does not need.
        double range = 0.0;
        for (int a = 0; a < 3; ++a) range = std::max(range, double(mx[a]) - double(mn[a]));
        PositionGrid grid;
        grid.bits = position_bits(range, o.position_step);
        if (o.position_step > 0 && n > 0) {
            std::copy_n(mn, 3, grid.origin);
            // In float, as Draco keeps it: not above the step asked for, and all of the extent.
            const double want = o.position_step * (std::ldexp(1.0, grid.bits) - 1.0);
            float r = float(want), extent = float(range);
            if (double(r) > want) r = std::nextafter(r, 0.0f);
            if (double(extent) < range) extent = std::nextafter(extent, INFINITY);
            grid.range = std::max(r, extent);
            range = grid.range;
        }
        // Readers of the tile learn from it how far a vertex moved: up to half a step per axis.
        // `tessera-build verify` tells a tile's surface from its skirt by it.
        gltf["asset"]["extras"] = {{"tessera", {{"positionStep", range / (std::ldexp(1.0, grid.bits) - 1.0)}}}};
        DracoResult d = encode_draco(pos, c, with_uvs, with_colors, normals, grid, o);
        const int view = bin.add_view(d.buffer.data(), d.buffer.size(), 0, views);
        json draco_attrs = {{"POSITION", d.position_id}};
        // Accessors of a Draco primitive describe the decoded data and have no bufferView.
        accessors.push_back(accessor(d.points <= 65535 ? kUnsignedShort : kUnsignedInt,
                                     d.faces * 3, "SCALAR"));
        primitive["indices"] = 0;
        pos_acc["count"] = d.points;
        accessors.push_back(pos_acc);
        attributes["POSITION"] = 1;
        if (with_uvs) {
            accessors.push_back(accessor(kFloat, d.points, "VEC2"));
            attributes["TEXCOORD_0"] = accessors.size() - 1;
            draco_attrs["TEXCOORD_0"] = d.uv_id;
        }
        if (with_colors) {
            json a = accessor(kUnsignedByte, d.points, "VEC4");
            a["normalized"] = true;
            accessors.push_back(a);
            attributes["COLOR_0"] = accessors.size() - 1;
            draco_attrs["COLOR_0"] = d.color_id;
        }
        if (!normals.empty()) {
            accessors.push_back(accessor(kFloat, d.points, "VEC3"));
            attributes["NORMAL"] = accessors.size() - 1;
            draco_attrs["NORMAL"] = d.normal_id;
        }
        primitive["extensions"]["KHR_draco_mesh_compression"] = {{"bufferView", view},
                                                                 {"attributes", draco_attrs}};
        used.push_back("KHR_draco_mesh_compression");
        gltf["extensionsRequired"] = {"KHR_draco_mesh_compression"};
    } else {
        json idx;
        if (n <= 65535) {
            std::vector<std::uint16_t> small(c.indices.begin(), c.indices.end());
            idx = accessor(kUnsignedShort, small.size(), "SCALAR");
            idx["bufferView"] =
                bin.add_view(small.data(), small.size() * 2, kElementArrayBuffer, views);
        } else {
            idx = accessor(kUnsignedInt, c.indices.size(), "SCALAR");
            idx["bufferView"] =
                bin.add_view(c.indices.data(), c.indices.size() * 4, kElementArrayBuffer, views);
        }
        accessors.push_back(idx);
        primitive["indices"] = 0;
        pos_acc["bufferView"] = bin.add_view(pos.data(), pos.size() * 4, kArrayBuffer, views);
        accessors.push_back(pos_acc);
        attributes["POSITION"] = 1;
        if (with_uvs) {
            json a = accessor(kFloat, n, "VEC2");
            a["bufferView"] = bin.add_view(c.uvs.data(), c.uvs.size() * 4, kArrayBuffer, views);
            accessors.push_back(a);
            attributes["TEXCOORD_0"] = accessors.size() - 1;
        }
        if (with_colors) {
            json a = accessor(kUnsignedByte, n, "VEC4");
            a["normalized"] = true;
            a["bufferView"] =
                bin.add_view(c.colors.data(), c.colors.size(), kArrayBuffer, views);
            accessors.push_back(a);
            attributes["COLOR_0"] = accessors.size() - 1;
        }
        if (!normals.empty()) {
            json a = accessor(kFloat, n, "VEC3");
            a["bufferView"] = bin.add_view(normals.data(), normals.size() * 4, kArrayBuffer, views);
            accessors.push_back(a);
            attributes["NORMAL"] = accessors.size() - 1;
        }
    }
    primitive["attributes"] = attributes;
    gltf["meshes"] = json::array({{{"primitives", json::array({primitive})}}});

    json pbr = {{"baseColorFactor", {1.0, 1.0, 1.0, 1.0}},
                {"metallicFactor", 0.0},
                {"roughnessFactor", 1.0}};
    if (with_image) {
        const int view = bin.add_view(c.image.data(), c.image.size(), 0, views);
        gltf["images"] = json::array({{{"bufferView", view}, {"mimeType", c.image_mime}}});
        gltf["samplers"] = json::array({{{"magFilter", 9729},
                                         {"minFilter", 9987},
                                         {"wrapS", 33071},
                                         {"wrapT", 33071}}});
        gltf["textures"] = json::array({{{"sampler", 0}, {"source", 0}}});
        pbr["baseColorTexture"] = {{"index", 0}};
    }
    json material = {{"pbrMetallicRoughness", pbr}, {"doubleSided", false}};
    if (with_image) material["extensions"] = {{"KHR_materials_unlit", json::object()}};
    gltf["materials"] = json::array({material});
    if (!used.empty()) gltf["extensionsUsed"] = used;
    gltf["accessors"] = accessors;
    gltf["bufferViews"] = views;

    std::vector<std::uint8_t>& body = bin.bytes();
    while (body.size() % 4 != 0) body.push_back(0);
    gltf["buffers"] = json::array({{{"byteLength", body.size()}}});

    std::string text = gltf.dump();
    while (text.size() % 4 != 0) text.push_back(' ');

    const std::size_t total = 12 + 8 + text.size() + 8 + body.size();
    if (total > std::numeric_limits<std::uint32_t>::max())
        throw std::invalid_argument("write_glb: content exceeds the 4 GiB glb limit");
    std::vector<std::uint8_t> out;
    out.reserve(total);
    append_u32(out, 0x46546C67);  // "glTF"
    append_u32(out, 2);
    append_u32(out, static_cast<std::uint32_t>(total));
    append_u32(out, static_cast<std::uint32_t>(text.size()));
    append_u32(out, 0x4E4F534A);  // "JSON"
    out.insert(out.end(), text.begin(), text.end());
    append_u32(out, static_cast<std::uint32_t>(body.size()));
    append_u32(out, 0x004E4942);  // "BIN\0"
    out.insert(out.end(), body.begin(), body.end());
    return out;
}

double glb_position_step(const std::filesystem::path& file) {
    std::ifstream in(file, std::ios::binary);
    std::uint8_t header[20];
    if (!in.read(reinterpret_cast<char*>(header), sizeof header)) return 0;
    const auto u32 = [&](int at) {
        return std::uint32_t(header[at]) | std::uint32_t(header[at + 1]) << 8 | std::uint32_t(header[at + 2]) << 16 |
               std::uint32_t(header[at + 3]) << 24;
    };
    if (u32(0) != 0x46546C67 || u32(16) != 0x4E4F534A || u32(12) > u32(8)) return 0;
    std::string text(u32(12), '\0');
    if (!in.read(text.data(), std::streamsize(text.size()))) return 0;
    const json gltf = json::parse(text, nullptr, false);
    if (gltf.is_discarded()) return 0;
    const json step = gltf.value("asset", json::object()).value("extras", json::object()).value("tessera", json::object()).value("positionStep", json());
    return step.is_number() ? step.get<double>() : 0;
}

}  // namespace tessera
