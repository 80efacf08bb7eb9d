// make_tile_content, TextureCache and encode_jpeg: atlas colours match the source at the remapped
// uvs, texel density, solid patches, vertex colours, bad textures.
#include "tessera/builder/image_codec.hpp"
#include "tessera/builder/simplify.hpp"
#include "tessera/builder/texture_atlas.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iostream>

namespace {

namespace fs = std::filesystem;
using tessera::Mesh;
using tessera::RgbImage;

fs::path work_dir(const std::string& name) {
    const fs::path dir = fs::path(TESSERA_BINARY_DIR) / "atlas-tests" / name;
    fs::remove_all(dir);
    fs::create_directories(dir);
    return dir;
}

void write_image(const fs::path& file, const RgbImage& img) {
    tessera::write_image_file(file.string(), img.width, img.height, img.pixels.data(), "jpeg:100");
}

RgbImage decode(const std::vector<std::uint8_t>& bytes) {
    tessera::DecodedImage raw;
    std::string error;
    EXPECT_EQ(tessera::image_codec().decode("", bytes, "atlas.jpg", 65536, UINT64_MAX, raw, error), tessera::ImageCodec::Status::ok) << error;
    EXPECT_EQ(raw.channels, 3);
    if (raw.channels != 3) return {};
    return RgbImage{raw.width, raw.height, std::move(raw.pixels)};
}

std::array<int, 3> sample(const RgbImage& img, double u, double v) {
    const int x = std::clamp(int(std::floor(u * img.width)), 0, img.width - 1);
    const int y = std::clamp(int(std::floor(v * img.height)), 0, img.height - 1);
    const std::uint8_t* p = &img.pixels[(std::size_t(y) * img.width + x) * 3];
    return {p[0], p[1], p[2]};
}

// 128² texture of 16-texel cells, a distinct colour per cell.
RgbImage cells() {
    RgbImage img{128, 128, std::vector<std::uint8_t>(128 * 128 * 3)};
    for (int y = 0; y < 128; ++y)
        for (int x = 0; x < 128; ++x) {
            const int cx = x / 16, cy = y / 16;
            std::uint8_t* p = &img.pixels[(std::size_t(y) * 128 + x) * 3];
            p[0] = std::uint8_t(cx * 32 + 16), p[1] = std::uint8_t(cy * 32 + 16), p[2] = std::uint8_t(((cx + cy) % 4) * 70);
        }
    return img;
}

RgbImage halves() {  // 32², left half orange, right half teal
    RgbImage img{32, 32, std::vector<std::uint8_t>(32 * 32 * 3)};
    for (int i = 0; i < 32 * 32; ++i) {
        const bool left = i % 32 < 16;
        img.pixels[3 * i] = left ? 240 : 20, img.pixels[3 * i + 1] = left ? 140 : 160, img.pixels[3 * i + 2] = left ? 30 : 150;
    }
    return img;
}

// Adds a patch of nx×ny quads whose uvs span [u0,u1]×[v0,v1], with its own vertices.
void add_patch(Mesh& m, std::uint32_t material, int nx, int ny, double u0, double v0, double u1, double v1, float z) {
    const auto base = std::uint32_t(m.vertex_count());
    for (int j = 0; j <= ny; ++j)
        for (int i = 0; i <= nx; ++i) {
            const double u = u0 + (u1 - u0) * i / nx, v = v0 + (v1 - v0) * j / ny;
            m.positions.insert(m.positions.end(), {float(u), float(v), z});
            m.uvs.insert(m.uvs.end(), {float(u), float(v)});
        }
    auto id = [&](int i, int j) { return base + std::uint32_t(j * (nx + 1) + i); };
    for (int j = 0; j < ny; ++j)
        for (int i = 0; i < nx; ++i) {
            m.indices.insert(m.indices.end(), {id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j), id(i + 1, j + 1), id(i, j + 1)});
            m.triangle_material.insert(m.triangle_material.end(), {material, material});
        }
}

struct AtlasFixture : ::testing::Test {
    fs::path dir;
    RgbImage cells_image = cells(), halves_image = halves();
    Mesh mesh;

    void SetUp() override {
        dir = work_dir(::testing::UnitTest::GetInstance()->current_test_info()->name());
        write_image(dir / "cells.png", cells_image);
        write_image(dir / "halves.jpg", halves_image);
        mesh.materials.resize(3);
        mesh.materials[0].name = "cells";
        mesh.materials[0].texture_file = dir / "cells.png";
        mesh.materials[1].name = "halves";
        mesh.materials[1].texture_file = dir / "halves.jpg";
        mesh.materials[2].name = "plain";
        mesh.materials[2].color = {0.2f, 0.5f, 0.8f, 1.0f};
        // Material 0: a 2×2-cell chart (cells 1..2) and a one-cell chart (cell 6,5).
        add_patch(mesh, 0, 2, 2, 16 / 128.0, 16 / 128.0, 48 / 128.0, 48 / 128.0, 0);
        add_patch(mesh, 0, 1, 1, 96 / 128.0, 80 / 128.0, 112 / 128.0, 96 / 128.0, 1);
        // Material 1: one quad over both halves' centres.
        add_patch(mesh, 1, 2, 1, 0.1, 0.2, 0.9, 0.8, 2);
        // Material 2: untextured.
        add_patch(mesh, 2, 1, 1, 0, 0, 1, 1, 3);
    }

    const RgbImage& source(std::uint32_t material) { return material == 0 ? cells_image : halves_image; }

    tessera::TileContent build(const std::vector<std::uint32_t>& indices, int shift, tessera::AtlasStats* stats,
                               tessera::LocalMesh* local_out = nullptr) {
        const auto vm = tessera::vertex_materials(mesh);
        tessera::LocalMesh local = tessera::make_local(mesh, indices);
        tessera::TextureCache cache(mesh);
        tessera::AtlasOptions options;
        options.shift = shift;
        auto content = tessera::make_tile_content(mesh, vm, local, cache, options, stats);
        if (local_out) *local_out = local;
        return content;
    }
};

TEST_F(AtlasFixture, AtlasColoursMatchSourceAtTriangleCentroids) {
    tessera::AtlasStats stats;
    tessera::LocalMesh local;
    auto content = build(mesh.indices, 0, &stats, &local);
    EXPECT_EQ(content.positions, local.positions);
    EXPECT_EQ(content.indices, local.indices);
    ASSERT_EQ(content.uvs.size(), 2 * local.source_vertex.size());
    EXPECT_TRUE(content.colors.empty());
    EXPECT_EQ(content.image_mime, "image/jpeg");
    const RgbImage atlas = decode(content.image);
    ASSERT_GT(atlas.width, 0);
    EXPECT_EQ(atlas.width, stats.width);
    EXPECT_EQ(atlas.height, stats.height);
    EXPECT_EQ(stats.charts, 4u);
    EXPECT_GT(stats.used_fraction, 0.3);
    EXPECT_LE(stats.used_fraction, 1.0);
    EXPECT_LT(atlas.width * atlas.height, 128 * 128) << "the atlas holds only the used texels";
    for (auto u : content.uvs) {
        EXPECT_GE(u, 0.0f);
        EXPECT_LE(u, 1.0f);
    }

    for (std::size_t t = 0; t < mesh.triangle_count(); ++t) {
        SCOPED_TRACE(testing::Message() << "triangle " << t);
        double su = 0, sv = 0, nu = 0, nv = 0;
        for (int c = 0; c < 3; ++c) {
            const std::uint32_t lv = local.indices[3 * t + c], sv_ = local.source_vertex[lv];
            su += mesh.uvs[2 * sv_] / 3.0, sv += mesh.uvs[2 * sv_ + 1] / 3.0;
            nu += content.uvs[2 * lv] / 3.0, nv += content.uvs[2 * lv + 1] / 3.0;
        }
        const std::uint32_t material = mesh.triangle_material[t];
        std::array<int, 3> expected;
        if (material == 2) {
            for (int k = 0; k < 3; ++k) expected[k] = int(std::lround(std::pow(mesh.materials[2].color[k], 1 / 2.2) * 255));
        } else {
            expected = sample(source(material), su, sv);
        }
        const auto got = sample(atlas, nu, nv);
        for (int k = 0; k < 3; ++k) EXPECT_NEAR(got[k], expected[k], 16) << "channel " << k;
    }
}

TEST_F(AtlasFixture, SolidPatchForUntexturedMaterialIsUniform) {
    // All corners of the untextured quad point at the same texel, inside the atlas.
    tessera::LocalMesh local;
    auto content = build(mesh.indices, 0, nullptr, &local);
    const std::uint32_t first_plain = std::uint32_t(mesh.vertex_count() - 4);
    std::vector<std::array<float, 2>> plain_uvs;
    for (std::size_t lv = 0; lv < local.source_vertex.size(); ++lv)
        if (local.source_vertex[lv] >= first_plain) plain_uvs.push_back({content.uvs[2 * lv], content.uvs[2 * lv + 1]});
    ASSERT_EQ(plain_uvs.size(), 4u);
    for (const auto& uv : plain_uvs) EXPECT_EQ(uv, plain_uvs[0]);
}

TEST_F(AtlasFixture, SmallPartGivesSmallAtlas) {
    // Only the one-cell chart: the atlas is that cell plus gutter, not the 128² source.
    std::vector<std::uint32_t> one_cell(mesh.indices.begin() + 8 * 3, mesh.indices.begin() + 10 * 3);
    tessera::AtlasStats stats;
    auto content = build(one_cell, 0, &stats);
    EXPECT_EQ(stats.charts, 1u);
    EXPECT_LE(stats.width, 16 + 2 * 2 + 1);
    EXPECT_LE(stats.height, 16 + 2 * 2 + 1);
    EXPECT_GE(stats.width, 16);
    const RgbImage atlas = decode(content.image);
    EXPECT_EQ(atlas.width, stats.width);
}

TEST_F(AtlasFixture, ShiftHalvesTexelDensity) {
    // Edge length of the first triangle in atlas texels, at shift 0 and 1.
    auto texels = [&](int shift) {
        tessera::AtlasStats stats;
        auto content = build(mesh.indices, shift, &stats);
        EXPECT_EQ(stats.shift, shift);
        return std::hypot((content.uvs[2] - content.uvs[0]) * stats.width, (content.uvs[3] - content.uvs[1]) * stats.height);
    };
    const double t0 = texels(0), t1 = texels(1);
    EXPECT_NEAR(t0, 16.0, 1e-3);  // the first quad's edge spans one 16-texel cell
    EXPECT_NEAR(t1, t0 / 2, 1e-3);
}

TEST_F(AtlasFixture, ShiftedAtlasStillSamplesTheRightColours) {
    tessera::LocalMesh local;
    auto content = build(mesh.indices, 1, nullptr, &local);
    const RgbImage atlas = decode(content.image);
    // The 2×2-cell chart's triangles (first 8): cells are 8 texels wide now, colours unchanged.
    for (std::size_t t = 0; t < 8; ++t) {
        double su = 0, sv = 0, nu = 0, nv = 0;
        for (int c = 0; c < 3; ++c) {
            const std::uint32_t lv = local.indices[3 * t + c];
            su += mesh.uvs[2 * local.source_vertex[lv]] / 3.0, sv += mesh.uvs[2 * local.source_vertex[lv] + 1] / 3.0;
            nu += content.uvs[2 * lv] / 3.0, nv += content.uvs[2 * lv + 1] / 3.0;
        }
        const auto expected = sample(cells_image, su, sv), got = sample(atlas, nu, nv);
        for (int k = 0; k < 3; ++k) EXPECT_NEAR(got[k], expected[k], 24) << "triangle " << t << " channel " << k;
    }
}

TEST_F(AtlasFixture, MaxSizeForcesDownsampling) {
    // Whole 128² texture in one chart, 64 atlas limit: needs shift ≥ 2 (128 + gutter > 64 at shift 1).
    Mesh big = mesh;
    big.indices.clear();
    big.triangle_material.clear();
    add_patch(big, 0, 1, 1, 0, 0, 1, 1, 5);
    const std::vector<std::uint32_t> tris(big.indices.begin(), big.indices.end());
    tessera::LocalMesh local = tessera::make_local(big, tris);
    tessera::TextureCache cache(big);
    tessera::AtlasOptions options;
    options.max_size = 64;
    tessera::AtlasStats stats;
    auto content = tessera::make_tile_content(big, tessera::vertex_materials(big), local, cache, options, &stats);
    EXPECT_LE(stats.width, 64);
    EXPECT_LE(stats.height, 64);
    EXPECT_EQ(stats.shift, 2);
    EXPECT_EQ(decode(content.image).width, stats.width);
}

TEST_F(AtlasFixture, ChartThatFitsMaxSizeExactlyIsNotDownsampled) {
    // The whole 128² texture plus a 2-texel gutter on each side is 132² texels: a 132 atlas
    // holds it at full resolution.
    Mesh big = mesh;
    big.indices.clear();
    big.triangle_material.clear();
    add_patch(big, 0, 1, 1, 0, 0, 1, 1, 5);
    tessera::LocalMesh local = tessera::make_local(big, big.indices);
    tessera::TextureCache cache(big);
    tessera::AtlasOptions options;
    options.max_size = 132;
    tessera::AtlasStats stats;
    tessera::make_tile_content(big, tessera::vertex_materials(big), local, cache, options, &stats);
    EXPECT_EQ(stats.shift, 0);
    EXPECT_EQ(stats.width, 132);
    EXPECT_EQ(stats.height, 132);
}

TEST_F(AtlasFixture, TextureCacheLevels) {
    tessera::TextureCache cache(mesh);
    EXPECT_EQ(cache.bytes_decoded(), 0u);
    const RgbImage& l0 = cache.get(0, 0);
    EXPECT_EQ(l0.width, 128);
    EXPECT_EQ(l0.pixels, cells_image.pixels) << "PNG decodes losslessly";
    const RgbImage& l2 = cache.get(0, 2);
    EXPECT_EQ(l2.width, 32);
    EXPECT_EQ(l2.height, 32);
    // A cell of 16 texels becomes 4: its centre keeps the cell's colour.
    const auto c = sample(l2, (16 * 3 + 8) / 128.0, (16 * 5 + 8) / 128.0);
    const auto e = sample(cells_image, (16 * 3 + 8) / 128.0, (16 * 5 + 8) / 128.0);
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(c[k], e[k], 2);
    EXPECT_EQ(cache.bytes_decoded(), std::size_t(128 * 128 + 64 * 64 + 32 * 32) * 3);
    EXPECT_EQ(&cache.get(0, 0), &l0) << "cached";
}

TEST(TextureAtlas, VertexColoursWithoutTexturesKeepColoursAndNoImage) {
    Mesh m;
    m.positions = {0, 0, 0, 1, 0, 0, 0, 1, 0, 1, 1, 0};
    m.colors = {255, 0, 0, 255, 0, 255, 0, 255, 0, 0, 255, 255, 9, 8, 7, 255};
    m.indices = {3, 1, 2};  // vertex 0 unused: local colours must follow the local order
    m.triangle_material = {0};
    m.materials.resize(1);
    tessera::TextureCache cache(m);
    tessera::AtlasStats stats;
    stats.width = 99;
    auto local = tessera::make_local(m, m.indices);
    auto content = tessera::make_tile_content(m, tessera::vertex_materials(m), local, cache, {}, &stats);
    EXPECT_TRUE(content.image.empty());
    EXPECT_TRUE(content.uvs.empty());
    EXPECT_EQ(content.colors, (std::vector<std::uint8_t>{9, 8, 7, 255, 0, 255, 0, 255, 0, 0, 255, 255}));
    EXPECT_EQ(stats.width, 0);
}

TEST_F(AtlasFixture, MissingTextureThrowsInputErrorNamingFile) {
    fs::remove(dir / "halves.jpg");
    try {
        build(mesh.indices, 0, nullptr);
        FAIL() << "no InputError";
    } catch (const tessera::InputError& e) {
        EXPECT_NE(std::string(e.what()).find("halves.jpg"), std::string::npos) << e.what();
    }
}

TEST_F(AtlasFixture, CorruptTextureThrowsInputErrorNamingFile) {
    // A JPEG cut in the middle, then a file that is no image at all.
    std::ifstream in(dir / "halves.jpg", std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    in.close();
    std::ofstream(dir / "halves.jpg", std::ios::binary | std::ios::trunc) << bytes.substr(0, bytes.size() / 3);
    for (int round = 0; round < 2; ++round) {
        SCOPED_TRACE(round);
        try {
            build(mesh.indices, 0, nullptr);
            FAIL() << "no InputError";
        } catch (const tessera::InputError& e) {
            EXPECT_NE(std::string(e.what()).find("halves.jpg"), std::string::npos) << e.what();
        }
        std::ofstream(dir / "halves.jpg", std::ios::binary | std::ios::trunc) << "this is not a jpeg";
    }
}

TEST_F(AtlasFixture, EmbeddedTextureBytes) {
    std::ifstream in(dir / "cells.png", std::ios::binary);
    mesh.materials[0].texture_bytes.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
    mesh.materials[0].texture_file.clear();
    tessera::TextureCache cache(mesh);
    EXPECT_EQ(cache.get(0, 0).pixels, cells_image.pixels);
    mesh.materials[0].texture_bytes.resize(10);
    tessera::TextureCache bad(mesh);
    try {
        bad.get(0, 0);
        FAIL() << "no InputError";
    } catch (const tessera::InputError& e) {
        EXPECT_NE(std::string(e.what()).find("cells"), std::string::npos) << e.what();
    }
}

TEST(TextureAtlas, EncodeJpegRoundTrip) {
    RgbImage img{40, 24, std::vector<std::uint8_t>(40 * 24 * 3)};
    for (std::size_t i = 0; i < img.pixels.size(); i += 3) img.pixels[i] = 200, img.pixels[i + 1] = 50, img.pixels[i + 2] = 100;
    const auto bytes = tessera::encode_jpeg(img, 90);
    ASSERT_GT(bytes.size(), 2u);
    EXPECT_EQ(bytes[0], 0xFF);
    EXPECT_EQ(bytes[1], 0xD8);
    const RgbImage back = decode(bytes);
    EXPECT_EQ(back.width, 40);
    EXPECT_EQ(back.height, 24);
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(back.pixels[3 * 100 + k], img.pixels[3 * 100 + k], 4);
}

// The start-of-frame marker of a JPEG: 0xC0 baseline, 0xC2 progressive (0 if none is found).
int jpeg_frame(const std::vector<std::uint8_t>& jpeg) {
    for (std::size_t i = 2; i + 3 < jpeg.size() && jpeg[i] == 0xFF;) {
        if (jpeg[i + 1] >= 0xC0 && jpeg[i + 1] <= 0xC3) return jpeg[i + 1];
        i += 2 + (std::size_t(jpeg[i + 2]) << 8 | jpeg[i + 3]);
    }
    return 0;
}

TEST(TextureAtlas, JpegIsProgressiveSamePixelsFewerBytes) {
    // A photo-like atlas: smooth gradients, a stone pattern and noise.
    RgbImage img{320, 200, std::vector<std::uint8_t>(320 * 200 * 3)};
    std::uint32_t seed = 7;
    for (int y = 0; y < img.height; ++y)
        for (int x = 0; x < img.width; ++x) {
            seed = seed * 1664525u + 1013904223u;
            const int noise = int(seed >> 28) - 8, mortar = (x % 40 < 3 || y % 25 < 2) ? -60 : 0;
            for (int k = 0; k < 3; ++k)
                img.pixels[(std::size_t(y) * img.width + x) * 3 + std::size_t(k)] =
                    std::uint8_t(std::clamp(90 + 40 * k + x / 8 - y / 5 + mortar + noise, 0, 255));
        }
    const auto progressive = tessera::encode_jpeg(img, 90);
    const auto baseline = tessera::encode_jpeg(img, 90, false);
    EXPECT_EQ(jpeg_frame(progressive), 0xC2);
    EXPECT_EQ(jpeg_frame(baseline), 0xC0);
    // The same quantised coefficients, coded with tables made for the image: same pixels.
    EXPECT_EQ(decode(progressive).pixels, decode(baseline).pixels);
    std::cout << "progressive / baseline bytes: " << double(progressive.size()) / double(baseline.size()) << "\n";
    EXPECT_LT(progressive.size(), 0.97 * double(baseline.size()));
}

}  // namespace

TEST(TextureAtlas, DecodeTextureRefusesPastItsBudgetAndWarnsOfDamage) {
    RgbImage noise{256, 192, std::vector<std::uint8_t>(256 * 192 * 3)};
    for (std::size_t i = 0; i < noise.pixels.size(); ++i) noise.pixels[i] = std::uint8_t((i * 2654435761u) >> 13);
    tessera::Material m{"wall"};
    m.texture_bytes = tessera::encode_jpeg(noise, 90, false);
    try {
        tessera::decode_texture(m, 256 * 192 * 3 - 1);
        FAIL() << "no InputError";
    } catch (const tessera::InputError& e) {
        EXPECT_NE(std::string(e.what()).find("embedded texture of material 'wall': texture too large: 256x192"), std::string::npos) << e.what();
    }
    m.texture_bytes.resize(m.texture_bytes.size() / 2);
    std::vector<std::string> warnings;
    const auto previous = tessera::set_warning_sink([&](const std::string& w) { warnings.push_back(w); });
    const RgbImage half = tessera::decode_texture(m, 256 * 192 * 3);
    tessera::set_warning_sink(previous);
    EXPECT_EQ(half.width, 256);
    ASSERT_EQ(warnings.size(), 1u);
    EXPECT_NE(warnings[0].find("material 'wall': texture damaged, read as far as it goes"), std::string::npos) << warnings[0];
}
