// write_glb: container layout, JSON, Draco round trip, validation, and the Khronos validator.
#include "tessera/builder/image_codec.hpp"
#include "tessera/glb_writer.hpp"

#include <draco/compression/decode.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <limits>
#include <map>

namespace {

using nlohmann::json;
using tessera::GlbOptions;
using tessera::TileContent;
using tessera::write_glb;

std::vector<std::uint8_t> make_jpeg(int w, int h) {
    std::vector<unsigned char> pixels(std::size_t(w) * h * 3);
    for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x) {
            unsigned char* p = &pixels[(std::size_t(y) * w + x) * 3];
            p[0] = static_cast<unsigned char>(x * 255 / w);
            p[1] = static_cast<unsigned char>(y * 255 / h);
            p[2] = ((x / 8 + y / 8) % 2) ? 200 : 40;
        }
    std::vector<std::uint8_t> bytes;
    std::string error;
    EXPECT_TRUE(tessera::image_codec().encode("tile.jpg", w, h, pixels.data(), "jpeg:90", false, bytes, error)) << error;
    return bytes;
}

// A wavy z-up grid patch of nx × ny quads over a size_x × size_y metre rectangle, with uvs.
TileContent make_patch(int nx, int ny, double size_x, double size_y) {
    TileContent c;
    for (int j = 0; j <= ny; ++j)
        for (int i = 0; i <= nx; ++i) {
            const double x = size_x * i / nx, y = size_y * j / ny;
            c.positions.push_back(static_cast<float>(10.0 + x));
            c.positions.push_back(static_cast<float>(-5.0 + y));
            c.positions.push_back(static_cast<float>(2.0 + 0.3 * std::sin(x * 3.1) * std::cos(y * 2.3)));
            c.uvs.push_back(static_cast<float>(double(i) / nx));
            c.uvs.push_back(static_cast<float>(double(j) / ny));
        }
    for (int j = 0; j < ny; ++j)
        for (int i = 0; i < nx; ++i) {
            const std::uint32_t a = j * (nx + 1) + i, b = a + 1, d = a + (nx + 1), e = d + 1;
            c.indices.insert(c.indices.end(), {a, b, e, a, e, d});
        }
    return c;
}

std::uint32_t u32(const std::uint8_t* p) {
    return p[0] | (p[1] << 8) | (p[2] << 16) | (std::uint32_t(p[3]) << 24);
}

struct Glb {
    json gltf;
    std::vector<std::uint8_t> bin;
};

// Parses the container strictly (spec §4.4): header, JSON chunk padded with spaces, BIN chunk.
Glb parse_glb(const std::vector<std::uint8_t>& b) {
    Glb g;
    EXPECT_GE(b.size(), 28u);
    EXPECT_EQ(u32(&b[0]), 0x46546C67u);
    EXPECT_EQ(u32(&b[4]), 2u);
    EXPECT_EQ(u32(&b[8]), b.size());
    const std::uint32_t json_len = u32(&b[12]);
    EXPECT_EQ(u32(&b[16]), 0x4E4F534Au);
    EXPECT_EQ(json_len % 4, 0u);
    std::string text(reinterpret_cast<const char*>(&b[20]), json_len);
    g.gltf = json::parse(text);
    const std::size_t bin_at = 20 + json_len;
    EXPECT_LE(bin_at + 8, b.size());
    const std::uint32_t bin_len = u32(&b[bin_at]);
    EXPECT_EQ(u32(&b[bin_at + 4]), 0x004E4942u);
    EXPECT_EQ(bin_len % 4, 0u);
    EXPECT_EQ(bin_at + 8 + bin_len, b.size());
    g.bin.assign(b.begin() + bin_at + 8, b.end());
    EXPECT_EQ(g.gltf["buffers"][0]["byteLength"].get<std::size_t>(), g.bin.size());
    for (const auto& v : g.gltf["bufferViews"]) {
        EXPECT_EQ(v["byteOffset"].get<std::size_t>() % 4, 0u);
        EXPECT_LE(v["byteOffset"].get<std::size_t>() + v["byteLength"].get<std::size_t>(), g.bin.size());
    }
    return g;
}

const std::uint8_t* view_data(const Glb& g, int view) {
    return g.bin.data() + g.gltf["bufferViews"][view]["byteOffset"].get<std::size_t>();
}

// The primitive's Draco mesh, or null if it does not decode.
std::unique_ptr<draco::Mesh> decode_draco(const Glb& g) {
    const int view = g.gltf["meshes"][0]["primitives"][0]["extensions"]["KHR_draco_mesh_compression"]["bufferView"];
    draco::DecoderBuffer buffer;
    buffer.Init(reinterpret_cast<const char*>(view_data(g, view)), g.gltf["bufferViews"][view]["byteLength"].get<std::size_t>());
    draco::Decoder decoder;
    auto decoded = decoder.DecodeMeshFromBuffer(&buffer);
    if (!decoded.ok()) return nullptr;
    return std::move(decoded).value();
}

void check_common(const Glb& g, bool textured) {
    const json& j = g.gltf;
    EXPECT_EQ(j["asset"]["version"], "2.0");
    EXPECT_EQ(j["asset"]["generator"], "Tessera");
    ASSERT_EQ(j["meshes"].size(), 1u);
    ASSERT_EQ(j["meshes"][0]["primitives"].size(), 1u);
    EXPECT_EQ(j["meshes"][0]["primitives"][0]["mode"], 4);
    const json& m = j["materials"][0];
    // A photo texture is drawn unlit; an untextured surface is lit through its normals.
    const json used = j.value("extensionsUsed", json::array());
    EXPECT_EQ(m.contains("extensions") && m["extensions"].contains("KHR_materials_unlit"), textured);
    EXPECT_EQ(std::find(used.begin(), used.end(), "KHR_materials_unlit") != used.end(), textured);
    EXPECT_EQ(j["meshes"][0]["primitives"][0]["attributes"].contains("NORMAL"), !textured);
    EXPECT_EQ(m["pbrMetallicRoughness"]["baseColorFactor"], json({1.0, 1.0, 1.0, 1.0}));
    if (textured) {
        EXPECT_EQ(m["pbrMetallicRoughness"]["baseColorTexture"]["index"], 0);
        EXPECT_EQ(j["samplers"][0]["minFilter"], 9987);
        EXPECT_EQ(j["samplers"][0]["magFilter"], 9729);
        EXPECT_EQ(j["samplers"][0]["wrapS"], 33071);
        EXPECT_EQ(j["samplers"][0]["wrapT"], 33071);
        EXPECT_EQ(j["images"][0]["mimeType"], "image/jpeg");
    }
}

// min/max of the input positions after the z-up → y-up conversion (x, y, z) → (x, z, -y).
void expected_bounds(const TileContent& c, float mn[3], float mx[3]) {
    for (int a = 0; a < 3; ++a) mn[a] = std::numeric_limits<float>::max(), mx[a] = -mn[a];
    for (std::size_t i = 0; i < c.positions.size() / 3; ++i) {
        const float p[3] = {c.positions[3 * i], c.positions[3 * i + 2], -c.positions[3 * i + 1]};
        for (int a = 0; a < 3; ++a) mn[a] = std::min(mn[a], p[a]), mx[a] = std::max(mx[a], p[a]);
    }
}

std::filesystem::path samples_dir() {
    auto dir = std::filesystem::path(TESSERA_BINARY_DIR) / "glb-samples";
    std::filesystem::create_directories(dir);
    return dir;
}

void save_sample(const std::string& name, const std::vector<std::uint8_t>& glb) {
    std::ofstream(samples_dir() / name, std::ios::binary)
        .write(reinterpret_cast<const char*>(glb.data()), std::streamsize(glb.size()));
}

TEST(GlbWriter, PlainTexturedRoundTrip) {
    TileContent c = make_patch(8, 6, 4.0, 3.0);
    c.image = make_jpeg(64, 64);
    GlbOptions o;
    o.draco = false;
    const auto bytes = write_glb(c, o);
    save_sample("plain_textured.glb", bytes);
    const Glb g = parse_glb(bytes);
    check_common(g, true);
    const json& j = g.gltf;
    EXPECT_FALSE(j.contains("extensionsRequired"));
    const json& prim = j["meshes"][0]["primitives"][0];
    const json& idx = j["accessors"][prim["indices"].get<int>()];
    EXPECT_EQ(idx["componentType"], 5123);
    ASSERT_EQ(idx["count"], c.indices.size());
    const auto* ip = reinterpret_cast<const std::uint16_t*>(view_data(g, idx["bufferView"]));
    for (std::size_t i = 0; i < c.indices.size(); ++i) EXPECT_EQ(ip[i], c.indices[i]);

    const json& pa = j["accessors"][prim["attributes"]["POSITION"].get<int>()];
    EXPECT_EQ(pa["componentType"], 5126);
    EXPECT_EQ(pa["type"], "VEC3");
    const std::size_t n = c.positions.size() / 3;
    ASSERT_EQ(pa["count"], n);
    const auto* pp = reinterpret_cast<const float*>(view_data(g, pa["bufferView"]));
    for (std::size_t i = 0; i < n; ++i) {
        EXPECT_EQ(pp[3 * i], c.positions[3 * i]);
        EXPECT_EQ(pp[3 * i + 1], c.positions[3 * i + 2]);
        EXPECT_EQ(pp[3 * i + 2], -c.positions[3 * i + 1]);
    }
    float mn[3], mx[3];
    expected_bounds(c, mn, mx);
    for (int a = 0; a < 3; ++a) {
        EXPECT_EQ(pa["min"][a].get<float>(), mn[a]);
        EXPECT_EQ(pa["max"][a].get<float>(), mx[a]);
    }
    const json& ta = j["accessors"][prim["attributes"]["TEXCOORD_0"].get<int>()];
    const auto* tp = reinterpret_cast<const float*>(view_data(g, ta["bufferView"]));
    for (std::size_t i = 0; i < c.uvs.size(); ++i) EXPECT_EQ(tp[i], c.uvs[i]);

    const json& img = j["images"][0];
    const auto& iv = j["bufferViews"][img["bufferView"].get<int>()];
    ASSERT_EQ(iv["byteLength"], c.image.size());
    EXPECT_EQ(0, std::memcmp(view_data(g, img["bufferView"]), c.image.data(), c.image.size()));
}

TEST(GlbWriter, DracoRoundTripWithinQuantisation) {
    TileContent c = make_patch(30, 20, 12.0, 9.0);
    c.image = make_jpeg(64, 32);
    GlbOptions o;  // draco on by default
    o.position_step = 1e-3;
    const auto bytes = write_glb(c, o);
    save_sample("draco_textured.glb", bytes);
    const Glb g = parse_glb(bytes);
    check_common(g, true);
    const json& j = g.gltf;
    EXPECT_EQ(j["extensionsRequired"], json({"KHR_draco_mesh_compression"}));
    const json& prim = j["meshes"][0]["primitives"][0];
    const json& ext = prim["extensions"]["KHR_draco_mesh_compression"];
    for (const auto& a : j["accessors"]) EXPECT_FALSE(a.contains("bufferView"));
    const json& pa = j["accessors"][prim["attributes"]["POSITION"].get<int>()];
    float mn[3], mx[3];
    expected_bounds(c, mn, mx);
    for (int a = 0; a < 3; ++a) {
        EXPECT_EQ(pa["min"][a].get<float>(), mn[a]);
        EXPECT_EQ(pa["max"][a].get<float>(), mx[a]);
    }

    const json& dv = j["bufferViews"][ext["bufferView"].get<int>()];
    draco::DecoderBuffer buffer;
    buffer.Init(reinterpret_cast<const char*>(view_data(g, ext["bufferView"])),
                dv["byteLength"].get<std::size_t>());
    draco::Decoder decoder;
    auto decoded = decoder.DecodeMeshFromBuffer(&buffer);
    ASSERT_TRUE(decoded.ok()) << decoded.status().error_msg();
    std::unique_ptr<draco::Mesh> mesh = std::move(decoded).value();
    EXPECT_EQ(mesh->num_faces() * 3, j["accessors"][prim["indices"].get<int>()]["count"]);
    EXPECT_EQ(mesh->num_points(), pa["count"]);
    EXPECT_EQ(mesh->num_faces(), c.indices.size() / 3);
    const auto* pos = mesh->GetAttributeByUniqueId(ext["attributes"]["POSITION"].get<int>());
    const auto* uv = mesh->GetAttributeByUniqueId(ext["attributes"]["TEXCOORD_0"].get<int>());
    ASSERT_TRUE(pos && uv);
    EXPECT_EQ(pos->attribute_type(), draco::GeometryAttribute::POSITION);
    EXPECT_EQ(uv->attribute_type(), draco::GeometryAttribute::TEX_COORD);

    // Each decoded point must sit within half a quantisation step of one input vertex (the grid
    // is far coarser than the step, so the nearest input vertex is the one it came from).
    const std::size_t n = c.positions.size() / 3;
    const double uv_step = 1.0 / ((1 << o.uv_bits) - 1);
    for (draco::PointIndex p(0); p < mesh->num_points(); ++p) {
        float q[3], t[2];
        ASSERT_TRUE(pos->ConvertValue<float>(pos->mapped_index(p), 3, q));
        ASSERT_TRUE(uv->ConvertValue<float>(uv->mapped_index(p), 2, t));
        std::size_t best = 0;
        double best_d = 1e30;
        for (std::size_t i = 0; i < n; ++i) {
            const double dx = q[0] - c.positions[3 * i], dy = q[1] - c.positions[3 * i + 2],
                         dz = q[2] + c.positions[3 * i + 1];
            const double d = dx * dx + dy * dy + dz * dz;
            if (d < best_d) best_d = d, best = i;
        }
        EXPECT_NEAR(q[0], c.positions[3 * best], o.position_step / 2 + 1e-6);
        EXPECT_NEAR(q[1], c.positions[3 * best + 2], o.position_step / 2 + 1e-6);
        EXPECT_NEAR(q[2], -c.positions[3 * best + 1], o.position_step / 2 + 1e-6);
        EXPECT_NEAR(t[0], c.uvs[2 * best], uv_step / 2 + 1e-6);
        EXPECT_NEAR(t[1], c.uvs[2 * best + 1], uv_step / 2 + 1e-6);
    }
}

TEST(GlbWriter, DracoFinePositionStepOnLargeExtent) {
    // 200 m extent at 0.1 mm needs 21 bits; a coarser encoding would break the tolerance below.
    TileContent c = make_patch(10, 10, 200.0, 150.0);
    const auto bytes = write_glb(c, {});
    save_sample("draco_untextured.glb", bytes);
    const Glb g = parse_glb(bytes);
    const json& ext = g.gltf["meshes"][0]["primitives"][0]["extensions"]["KHR_draco_mesh_compression"];
    const auto mesh = decode_draco(g);
    ASSERT_TRUE(mesh);
    const auto* pos = mesh->GetAttributeByUniqueId(ext["attributes"]["POSITION"].get<int>());
    double worst = 0;
    for (draco::PointIndex p(0); p < mesh->num_points(); ++p) {
        float q[3];
        pos->ConvertValue<float>(pos->mapped_index(p), 3, q);
        double best = 1e30;
        for (std::size_t i = 0; i < c.positions.size() / 3; ++i)
            best = std::min(best, double(std::max({std::abs(q[0] - c.positions[3 * i]),
                                                   std::abs(q[1] - c.positions[3 * i + 2]),
                                                   std::abs(q[2] + c.positions[3 * i + 1])})));
        worst = std::max(worst, best);
    }
    // Float32 positions near 200 m carry ~15 µm of rounding on top of the quantisation.
    EXPECT_LE(worst, 0.5e-4 + 3e-5);
}

// The patch cut into charts of k × k quads, as a baked atlas cuts a tile: every chart has its own
// copies of its corner vertices (same position, the chart's own uv), so a vertex on a chart
// border is two to four vertices.
TileContent cut_into_charts(const TileContent& patch, int nx, int k) {
    TileContent c;
    std::map<std::pair<std::uint32_t, int>, std::uint32_t> copy;  // (vertex, chart) → new vertex
    for (std::size_t t = 0; t < patch.indices.size(); t += 3) {
        const int quad = int(t / 6), chart = (quad % nx) / k + 1000 * ((quad / nx) / k);
        for (int c3 = 0; c3 < 3; ++c3) {
            const std::uint32_t v = patch.indices[t + c3];
            const auto [it, added] = copy.try_emplace({v, chart}, std::uint32_t(c.positions.size() / 3));
            if (added) {
                c.positions.insert(c.positions.end(), patch.positions.begin() + 3 * v, patch.positions.begin() + 3 * v + 3);
                c.uvs.push_back(float((patch.uvs[2 * v] + 0.25 * (chart % 2)) / 1.25));
                c.uvs.push_back(float((patch.uvs[2 * v + 1] + 0.25 * (chart / 1000 % 2)) / 1.25));
            }
            c.indices.push_back(it->second);
        }
    }
    return c;
}

std::size_t draco_bytes(const std::vector<std::uint8_t>& glb) {
    const Glb g = parse_glb(glb);
    const int view = g.gltf["meshes"][0]["primitives"][0]["extensions"]["KHR_draco_mesh_compression"]["bufferView"];
    return g.gltf["bufferViews"][view]["byteLength"].get<std::size_t>();
}

TEST(GlbWriter, TextureSeamsDoNotCutTheConnectivity) {
    // A seam vertex's copies share one position: Draco codes it once and keeps the surface whole
    // across the seam (two uvs at one corner). Coded as separate vertices, the 100 charts of
    // 4 × 4 quads took 1.54× the bytes of the uncut patch; with the positions shared, 1.19×.
    const TileContent patch = make_patch(40, 40, 8.0, 8.0);
    const TileContent cut = cut_into_charts(patch, 40, 4);
    ASSERT_EQ(cut.positions.size() / 3, 100u * 25);
    GlbOptions o;
    o.position_step = 1e-3;
    const auto bytes = write_glb(cut, o);
    const double ratio = double(draco_bytes(bytes)) / double(draco_bytes(write_glb(patch, o)));
    std::cout << "cut into charts / whole: " << ratio << "\n";
    EXPECT_LT(ratio, 1.35);

    // Decoded, every corner of every triangle is the input's (position and uv within half a step):
    // no seam vertex took another chart's uv.
    const Glb g = parse_glb(bytes);
    const json& ext = g.gltf["meshes"][0]["primitives"][0]["extensions"]["KHR_draco_mesh_compression"];
    const auto mesh = decode_draco(g);
    ASSERT_TRUE(mesh);
    EXPECT_EQ(mesh->num_points(), cut.positions.size() / 3);
    ASSERT_EQ(mesh->num_faces(), cut.indices.size() / 3);
    const auto* pos = mesh->GetAttributeByUniqueId(ext["attributes"]["POSITION"].get<int>());
    const auto* uv = mesh->GetAttributeByUniqueId(ext["attributes"]["TEXCOORD_0"].get<int>());
    // Each triangle by its corners as a multiset: x and y on the patch's 0.2 m grid, uvs on
    // multiples of 0.02 (a corner decoded within half a step of its own lands on its own key).
    auto key = [](const float p[3], const float t[2]) {
        return std::array<long, 4>{std::lround(p[0] / 0.01), std::lround(-p[2] / 0.01), std::lround(t[0] / 0.005),
                                   std::lround(t[1] / 0.005)};
    };
    std::map<std::array<std::array<long, 4>, 3>, int> triangles;
    for (std::size_t t = 0; t < cut.indices.size(); t += 3) {
        std::array<std::array<long, 4>, 3> corners;
        for (int k = 0; k < 3; ++k) {
            const std::uint32_t v = cut.indices[t + k];
            const float p[3] = {cut.positions[3 * v], cut.positions[3 * v + 2], -cut.positions[3 * v + 1]};
            corners[std::size_t(k)] = key(p, &cut.uvs[2 * v]);
        }
        std::sort(corners.begin(), corners.end());
        ++triangles[corners];
    }
    for (draco::FaceIndex f(0); f < mesh->num_faces(); ++f) {
        std::array<std::array<long, 4>, 3> corners;
        for (int k = 0; k < 3; ++k) {
            float p[3], t[2];
            pos->ConvertValue<float>(pos->mapped_index(mesh->face(f)[k]), 3, p);
            uv->ConvertValue<float>(uv->mapped_index(mesh->face(f)[k]), 2, t);
            corners[std::size_t(k)] = key(p, t);
        }
        std::sort(corners.begin(), corners.end());
        EXPECT_GT(triangles[corners]--, 0) << "decoded triangle " << f.value() << " is none of the input's";
    }
}

TEST(GlbWriter, RecordsItsDracoPositionStep) {
    // The grid Draco used is the option's step (not Draco's own, range / (2^bits - 1), up to 2×
    // finer), written in asset.extras, and glb_position_step reads it back from the file; plain
    // buffers record none.
    TileContent c = make_patch(30, 20, 12.0, 9.0);
    for (double step : {1e-4, 2.5e-3}) {
        GlbOptions o;
        o.position_step = step;
        const auto bytes = write_glb(c, o);
        const double recorded = parse_glb(bytes).gltf["asset"]["extras"]["tessera"]["positionStep"].get<double>();
        EXPECT_LE(recorded, step);
        EXPECT_NEAR(recorded, step, 1e-6 * step);
        save_sample("draco_step.glb", bytes);
        EXPECT_DOUBLE_EQ(tessera::glb_position_step(samples_dir() / "draco_step.glb"), recorded);
    }
    GlbOptions plain;
    plain.draco = false;
    save_sample("plain_step.glb", write_glb(c, plain));
    EXPECT_EQ(tessera::glb_position_step(samples_dir() / "plain_step.glb"), 0);
    EXPECT_EQ(tessera::glb_position_step(samples_dir() / "no-such.glb"), 0);
}

TEST(GlbWriter, VertexColoursWithoutImage) {
    for (bool draco : {false, true}) {
        TileContent c = make_patch(5, 5, 1.0, 1.0);
        c.uvs.clear();
        for (std::size_t i = 0; i < c.positions.size() / 3; ++i)
            c.colors.insert(c.colors.end(), {std::uint8_t(i * 7), 128, 30, 255});
        GlbOptions o;
        o.draco = draco;
        const auto bytes = write_glb(c, o);
        save_sample(draco ? "draco_colors.glb" : "plain_colors.glb", bytes);
        const Glb g = parse_glb(bytes);
        check_common(g, false);
        const json& prim = g.gltf["meshes"][0]["primitives"][0];
        ASSERT_TRUE(prim["attributes"].contains("COLOR_0"));
        const json& ca = g.gltf["accessors"][prim["attributes"]["COLOR_0"].get<int>()];
        EXPECT_EQ(ca["componentType"], 5121);
        EXPECT_EQ(ca["normalized"], true);
        EXPECT_EQ(ca["type"], "VEC4");
        EXPECT_FALSE(g.gltf.contains("images"));
        EXPECT_FALSE(g.gltf["materials"][0]["pbrMetallicRoughness"].contains("baseColorTexture"));
        if (!draco) {
            const auto* cp = view_data(g, ca["bufferView"]);
            EXPECT_EQ(0, std::memcmp(cp, c.colors.data(), c.colors.size()));
        }
    }
}

// An untextured scan carries unit normals that follow its relief (the wavy patch's, y-up), plain
// or through Draco's normal attribute, so that any client lights it.
TEST(GlbWriter, UntexturedTilesCarryNormals) {
    for (bool draco : {false, true}) {
        TileContent c = make_patch(12, 10, 1.0, 1.0);
        c.uvs.clear();
        GlbOptions o;
        o.draco = draco;
        const auto bytes = write_glb(c, o);
        save_sample(draco ? "draco_normals.glb" : "plain_normals.glb", bytes);
        const Glb g = parse_glb(bytes);
        check_common(g, false);
        const json& prim = g.gltf["meshes"][0]["primitives"][0];
        ASSERT_TRUE(prim["attributes"].contains("NORMAL"));
        const json& na = g.gltf["accessors"][prim["attributes"]["NORMAL"].get<int>()];
        EXPECT_EQ(na["componentType"], 5126);
        EXPECT_EQ(na["type"], "VEC3");
        std::vector<float> normals, positions;
        if (draco) {
            const auto mesh = decode_draco(g);
            ASSERT_TRUE(mesh);
            const int id = prim["extensions"]["KHR_draco_mesh_compression"]["attributes"]["NORMAL"];
            const draco::PointAttribute* n = mesh->GetAttributeByUniqueId(std::uint32_t(id));
            const draco::PointAttribute* p = mesh->GetNamedAttribute(draco::GeometryAttribute::POSITION);
            ASSERT_TRUE(n && p);
            for (std::uint32_t i = 0; i < mesh->num_points(); ++i) {
                float v[3];
                n->GetMappedValue(draco::PointIndex(i), v);
                normals.insert(normals.end(), v, v + 3);
                p->GetMappedValue(draco::PointIndex(i), v);
                positions.insert(positions.end(), v, v + 3);
            }
        } else {
            const auto* np = reinterpret_cast<const float*>(view_data(g, na["bufferView"]));
            normals.assign(np, np + 3 * na["count"].get<std::size_t>());
            for (std::size_t i = 0; i < c.positions.size() / 3; ++i)
                positions.insert(positions.end(), {c.positions[3 * i], c.positions[3 * i + 2], -c.positions[3 * i + 1]});
        }
        ASSERT_EQ(normals.size(), positions.size());
        ASSERT_EQ(normals.size(), 3 * na["count"].get<std::size_t>());
        for (std::size_t i = 0; i < normals.size() / 3; ++i) {
            const float* n = &normals[3 * i];
            EXPECT_NEAR(std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]), 1.0, 0.01) << i;
            // The relief y = 2 + 0.3 sin(3.1 x) cos(2.3 (−z)): its normal is (−∂y/∂x, 1, −∂y/∂z), normalised.
            const double x = positions[3 * i] - 10.0, yz = -positions[3 * i + 2] + 5.0;
            const double gx = 0.3 * 3.1 * std::cos(x * 3.1) * std::cos(yz * 2.3), gz = 0.3 * 2.3 * std::sin(x * 3.1) * std::sin(yz * 2.3);
            const double length = std::sqrt(gx * gx + 1 + gz * gz);
            EXPECT_GT((-gx * n[0] + n[1] - gz * n[2]) / length, 0.97) << "vertex " << i << (draco ? " (draco)" : " (plain)");
        }
    }
}

TEST(GlbWriter, LargeTileUsesUint32IndicesAndReportsSizes) {
    // ~50k triangles: the figures the README quotes (bytes per triangle with and without Draco).
    TileContent c = make_patch(250, 100, 25.0, 10.0);
    c.image = make_jpeg(16, 16);
    const std::size_t image = c.image.size();
    GlbOptions plain;
    plain.draco = false;
    const auto a = write_glb(c, plain);
    const auto b = write_glb(c, {});
    const double tris = double(c.indices.size() / 3);
    std::cout << "[ glb size ] " << tris << " triangles: plain " << (a.size() - image) / tris
              << " B/triangle, draco " << (b.size() - image) / tris << " B/triangle (image excluded)\n";
    EXPECT_LT(b.size() - image, (a.size() - image) / 4);

    // More than 65535 vertices switches the plain indices to UNSIGNED_INT.
    TileContent big = make_patch(300, 220, 30.0, 22.0);
    const Glb g = parse_glb(write_glb(big, plain));
    const json& prim = g.gltf["meshes"][0]["primitives"][0];
    EXPECT_EQ(g.gltf["accessors"][prim["indices"].get<int>()]["componentType"], 5125);
    save_sample("plain_uint32.glb", write_glb(big, plain));
}

TEST(GlbWriter, InvalidInputThrows) {
    const TileContent good = make_patch(2, 2, 1.0, 1.0);
    EXPECT_NO_THROW(write_glb(good));
    auto expect_throw = [](TileContent c, const char* what) {
        try {
            write_glb(c);
            ADD_FAILURE() << "no exception for " << what;
        } catch (const std::invalid_argument& e) {
            EXPECT_NE(std::string(e.what()).find("write_glb"), std::string::npos) << e.what();
        }
    };
    TileContent c = good;
    c.positions.pop_back();
    expect_throw(c, "positions not multiple of 3");
    c = good;
    c.uvs.pop_back();
    expect_throw(c, "uvs size");
    c = good;
    c.colors.assign(5, 0);
    expect_throw(c, "colors size");
    c = good;
    c.indices.pop_back();
    expect_throw(c, "indices not multiple of 3");
    c = good;
    c.indices[4] = 9;
    expect_throw(c, "index out of range");
    c = good;
    c.positions[7] = std::numeric_limits<float>::quiet_NaN();
    expect_throw(c, "NaN position");
    c = good;
    c.positions[1] = std::numeric_limits<float>::infinity();
    expect_throw(c, "infinite position");
    c = good;
    c.indices.clear();
    expect_throw(c, "no triangles");
    c = good;
    c.uvs.clear();
    c.image = {1, 2, 3};
    expect_throw(c, "image without uvs");
}

// Runs the Khronos glTF validator (tests/e2e/glb_validator.test.mjs) over every sample the tests
// above wrote, so an invalid glb fails the unit tests too, whatever order ctest runs them in.
TEST(GlbWriter, KhronosValidatorAcceptsSamples) {
    // Make sure every sample exists even when this test runs alone.
    TileContent c = make_patch(8, 6, 4.0, 3.0);
    c.image = make_jpeg(64, 64);
    save_sample("validator_draco.glb", write_glb(c));
    GlbOptions plain;
    plain.draco = false;
    save_sample("validator_plain.glb", write_glb(c, plain));

    if (std::system("node --version > /dev/null 2>&1") != 0) GTEST_SKIP() << "node not found";
    const std::string cmd = "cd '" TESSERA_SOURCE_DIR "/tests' && GLB_DIR='" +
                            samples_dir().string() +
                            "' node --test --test-reporter=spec e2e/glb_validator.test.mjs 2>&1";
    const int rc = std::system(cmd.c_str());
    EXPECT_EQ(rc, 0) << "the Khronos glTF validator reported errors (see the output above)";
}

}  // namespace
