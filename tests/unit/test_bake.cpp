// bake_tile on a simplified generated cave: its own atlas, well used, every texel filled, and
// colours that match the full-resolution texture at the same surface points (CIE76 ΔE).
#include "tessera/builder/bake.hpp"
#include "tessera/builder/cave_generator.hpp"
#include "tessera/builder/pipeline.hpp"
#include "tessera/builder/simplify.hpp"
#include "tessera/builder/texture_atlas.hpp"
#include "tessera/builder/verify.hpp"
#include "tessera/readers.hpp"
#include "tessera/surface_distance.hpp"
#include "test_files.hpp"

#include <gtest/gtest.h>

#include <cstdio>
#include <random>

#include <unistd.h>

namespace {

namespace fs = std::filesystem;

struct Bake : ::testing::Test {
    static inline fs::path dir;
    static inline tessera::Mesh mesh;

    static void SetUpTestSuite() {
        dir = fs::path(TESSERA_BINARY_DIR) / ("bake-tests-" + std::to_string(::getpid()));
        fs::remove_all(dir);
        tessera::CaveOptions o;
        o.triangles = 30000;
        o.atlases = 2;
        o.texture_size = 512;
        tessera::generate_cave(o, dir);
        mesh = tessera::read_mesh(dir / "cave.obj");
    }
    static void TearDownTestSuite() { fs::remove_all(dir); }
};

// Mean ΔE between the baked atlas and the source texture at random points of the coarse surface
// (the source colour taken at the nearest full-resolution point, from `reference` when given: the
// source's textures filtered to the atlas's texel size).
double mean_delta_e(const tessera::BakedTile& baked, const tessera::SourceSurface& source, std::size_t samples,
                    const std::vector<const tessera::RgbImage*>& reference = {}) {
    const tessera::SurfaceDistance nearest(source.positions, source.indices);
    const auto& c = baked.content;
    std::mt19937 rng(3);
    std::uniform_real_distribution<double> unit(0, 1);
    std::uniform_int_distribution<std::size_t> pick(0, c.indices.size() / 3 - 1);
    double sum = 0;
    for (std::size_t s = 0; s < samples; ++s) {
        const std::size_t f = pick(rng);
        double u = unit(rng), v = unit(rng);
        if (u + v > 1) u = 1 - u, v = 1 - v;
        const std::uint32_t* t = &c.indices[3 * f];
        Eigen::Vector3d p = Eigen::Vector3d::Zero();
        double tu = 0, tv = 0;
        const double w[3] = {1 - u - v, u, v};
        for (int k = 0; k < 3; ++k) {
            p += w[k] * Eigen::Vector3d(c.positions[3 * t[k]], c.positions[3 * t[k] + 1], c.positions[3 * t[k] + 2]);
            tu += w[k] * c.uvs[2 * t[k]], tv += w[k] * c.uvs[2 * t[k] + 1];
        }
        const auto hit = nearest.closest(p);
        const std::uint32_t* st = &source.indices[3 * std::size_t(hit.triangle)];
        const double sw[3] = {1 - hit.u - hit.v, hit.u, hit.v};
        double su = 0, sv = 0;
        for (int k = 0; k < 3; ++k) su += sw[k] * source.uvs[2 * st[k]], sv += sw[k] * source.uvs[2 * st[k] + 1];
        const std::uint32_t texture = source.triangle_texture[hit.triangle];
        const auto& image = reference.empty() ? *source.textures[texture] : *reference[texture];
        sum += tessera::delta_e76(tessera::sample_bilinear(baked.atlas, tu, tv), tessera::sample_bilinear(image, su, sv));
    }
    return sum / double(samples);
}

TEST_F(Bake, CoarseSurfaceGetsItsOwnAtlasMatchingTheSourceColours) {
    tessera::TextureCache cache(mesh);
    tessera::SourceSurface source{mesh.positions, mesh.uvs, mesh.indices, mesh.triangle_material, {}, {}};
    for (std::uint32_t m = 0; m < mesh.materials.size(); ++m) source.textures.push_back(&cache.get(m, 0));

    const std::vector<std::uint32_t> coarse = tessera::simplify_tile(mesh, mesh.indices, mesh.triangle_count() / 8);
    const tessera::LocalMesh local = tessera::make_local(mesh, coarse);
    const double error = tessera::hausdorff_distance(mesh.positions, mesh.indices, local.positions, local.indices);
    const double source_texel = tessera::source_texel_size(mesh, tessera::vertex_materials(mesh), tessera::make_local(mesh, mesh.indices), cache);
    ASSERT_GT(source_texel, 0);

    tessera::BakeOptions options;
    options.texel_size = source_texel;
    options.max_distance = 2 * error;
    tessera::BakeStats stats;
    const tessera::BakedTile baked = tessera::bake_tile(local.positions, local.indices, source, options, &stats);
    ASSERT_EQ(baked.content.indices.size(), local.indices.size());
    ASSERT_EQ(baked.content.uvs.size() / 2, baked.content.positions.size() / 3);
    for (float uv : baked.content.uvs) ASSERT_TRUE(uv >= 0 && uv <= 1) << uv;

    const double de = mean_delta_e(baked, source, 20000);
    std::printf("[ bake     ] %zu triangles (Hausdorff %.1f mm), %dx%d atlas, %zu charts, %.0f %% used, texel %.1f mm, "
                "%zu texels, %zu nearest-point fallbacks, mean ΔE %.2f\n",
                local.indices.size() / 3, error * 1e3, stats.width, stats.height, stats.charts, 100 * stats.used_fraction,
                stats.texel_size * 1e3, stats.texels, stats.misses, de);
    EXPECT_GE(stats.used_fraction, 0.7);
    EXPECT_LE(double(stats.misses), 0.01 * double(stats.texels)) << "nearly every texel finds the source along the normal";
    EXPECT_LE(de, 3.0);

    // No texel is left at the background colour, whatever the mip level.
    std::size_t black = 0;
    for (std::size_t i = 0; i < baked.atlas.pixels.size(); i += 3)
        black += baked.atlas.pixels[i] == 0 && baked.atlas.pixels[i + 1] == 0 && baked.atlas.pixels[i + 2] == 0;
    EXPECT_EQ(black, 0u);
}

// Texels four times the source's: each is the source filtered to its size (the two mip levels
// around it, blended), compared with the source filtered to the texel size (its mip level 2);
// point-sampled (no mip levels given) the same atlas aliases and is far off: 8.8 against 2.6 (2 × 2
// rays on the mip level of half the texel, the bake before: 4.3).
// This cave's 512² textures are coarse for it (38.6 mm texels, 15 cm once four times coarser,
// about the width of the texture's features, so no texel grid of that size holds them): the
// ΔE of every level is asserted on caves with the demo's texel sizes (BakedColour, below).
TEST_F(Bake, CoarseTexelsAreTheSourceFilteredToTheirSize) {
    tessera::TextureCache cache(mesh);
    tessera::SourceSurface source{mesh.positions, mesh.uvs, mesh.indices, mesh.triangle_material, {}, {}};
    std::vector<const tessera::RgbImage*> level2;
    for (std::uint32_t m = 0; m < mesh.materials.size(); ++m) source.textures.push_back(&cache.get(m, 0));
    for (std::uint32_t m = 0; m < mesh.materials.size(); ++m) level2.push_back(&cache.get(m, 2));

    const std::vector<std::uint32_t> coarse = tessera::simplify_tile(mesh, mesh.indices, mesh.triangle_count() / 8);
    const tessera::LocalMesh local = tessera::make_local(mesh, coarse);
    const double error = tessera::hausdorff_distance(mesh.positions, mesh.indices, local.positions, local.indices);
    const double source_texel = tessera::source_texel_size(mesh, tessera::vertex_materials(mesh), tessera::make_local(mesh, mesh.indices), cache);
    tessera::BakeOptions options;
    options.texel_size = 4 * source_texel;
    options.max_distance = 2 * error + 2 * source_texel;

    tessera::BakeStats point_stats, filtered_stats;
    const tessera::BakedTile point = tessera::bake_tile(local.positions, local.indices, source, options, &point_stats);
    options.source_texel = source_texel;
    source.texture_level = [&](std::uint32_t texture, int shift) -> const tessera::RgbImage& { return cache.get(texture, shift); };
    const tessera::BakedTile filtered = tessera::bake_tile(local.positions, local.indices, source, options, &filtered_stats);
    ASSERT_EQ(point_stats.texel_size, filtered_stats.texel_size);
    const double de_point = mean_delta_e(point, source, 20000, level2), de_filtered = mean_delta_e(filtered, source, 20000, level2);
    std::printf("[ bake     ] texel %.1f mm (source %.1f mm): mean ΔE against the source's mip level 2: point-sampled %.2f, "
                "filtered %.2f; fallbacks %zu of %zu texels\n",
                filtered_stats.texel_size * 1e3, source_texel * 1e3, de_point, de_filtered, filtered_stats.misses, filtered_stats.texels);
    EXPECT_LT(de_filtered, 0.4 * de_point);
    EXPECT_LE(double(filtered_stats.misses), 0.01 * double(filtered_stats.texels));
}

// A generated cave (2048² textures) built into tiles and measured by verify from the written
// files: its levels' figures, with the table printed.
nlohmann::json baked_levels(const std::string& name, std::size_t triangles, int atlases, std::size_t tile_triangles,
                            std::size_t error_samples) {
    const fs::path d = fs::path(TESSERA_BINARY_DIR) / (name + "-" + std::to_string(::getpid()));
    fs::remove_all(d);
    tessera::build_tileset(tessera::test::generated_cave(d, triangles, atlases, tile_triangles, error_samples, 2048));
    tessera::VerifyOptions options;
    options.cuts = 0;
    options.hausdorff_samples = 20000;
    const tessera::VerifyResult r = tessera::verify_tileset(d / "tiles" / "tileset.json", {d / "cave" / "cave.obj"}, options);
    std::printf("%s", tessera::verify_table(r).c_str());
    fs::remove_all(d);
    nlohmann::json levels = nlohmann::json::array();
    for (const auto& l : r.report["levels"])
        if (!l["delta_e_mean"].is_null()) levels.push_back(l);
    return levels;
}

// Every inner level's atlases against the source, on a cave with the demo's texel sizes (200,000
// triangles in 4,000-triangle tiles: 64 leaves, 8 level-1 tiles, the root; texels of 19–43 mm):
// 2.61 · 2.21. When a coarse texel averaged 2 × 2 rays on the mip level
// of half the texel it was 2.91 · 2.75; point-sampled, the root was at 3.87.
TEST(BakedColour, MeanDeltaEAtMostThreeOnEveryLevel) {
    const nlohmann::json levels = baked_levels("baked-colour", 200000, 2, 4000, 50000);
    for (const auto& l : levels) EXPECT_LE(l["delta_e_mean"].get<double>(), 2.7) << "depth " << l["depth"];
    EXPECT_EQ(levels.size(), 2u);
}

// A 400 k cave in 8,000-triangle tiles (64 leaves, 8 level-1 tiles, the root). Its coarse tiles'
// borders fall on whole metres, along the texture's dark mortar lines, and verify draws as many
// samples from every tile triangle whatever its size, so the small triangles along the borders
// weigh in: 11 % of the level-1 samples lie within a texel of a border (1.4 % of the area). The
// 2 × 2 rays on the mip level of half the texel kept a line through the texel centres of a border's
// first row at about 1.4 × the contrast of the source filtered to the texel: 2.63 · 3.11 (worst
// tile 3.33); the texel filtered to its size: 2.31 · 2.47 (2.61).
TEST(BakedColour, CoarseLevelsOfA400kCaveInSmallTiles) {
    const nlohmann::json levels = baked_levels("baked-colour-400k", 400000, 4, 8000, 200000);
    for (const auto& l : levels) {
        EXPECT_LE(l["delta_e_mean"].get<double>(), 2.7) << "depth " << l["depth"];
        EXPECT_LE(l["delta_e_max"].get<double>(), 3.0) << "worst tile of depth " << l["depth"];
    }
    EXPECT_EQ(levels.size(), 2u);
}

// A flat 1 m square of n × n quads (texels of 1 cm), its texture a smooth gradient with a dark
// grid line every 0.1 m; `lift` raises grid vertices (i, j) by dz, `bend_columns` folds the last
// columns of quads down by `bend_degrees` about the line x = 1 − their width.
struct TestSheet {
    std::vector<float> positions, uvs;
    std::vector<std::uint32_t> indices, triangle_texture;
    tessera::RgbImage texture;
};
TestSheet make_sheet(int n, const std::vector<std::array<double, 3>>& lift, int bend_columns, double bend_degrees) {
    TestSheet s;
    const double step = 1.0 / n, hinge = 1.0 - bend_columns * step, a = bend_degrees * M_PI / 180;
    for (int j = 0; j <= n; ++j)
        for (int i = 0; i <= n; ++i) {
            double x = i * step, y = j * step, z = 0;
            if (x > hinge + 1e-9) z = -(x - hinge) * std::sin(a), x = hinge + (x - hinge) * std::cos(a);
            for (const auto& l : lift)
                if (int(l[0]) == i && int(l[1]) == j) z += l[2];
            s.positions.insert(s.positions.end(), {float(x), float(y), float(z)});
            s.uvs.insert(s.uvs.end(), {float(i * step), float(j * step)});
        }
    for (int j = 0; j < n; ++j)
        for (int i = 0; i < n; ++i) {
            const std::uint32_t v = std::uint32_t(j * (n + 1) + i);
            s.indices.insert(s.indices.end(), {v, v + 1, v + std::uint32_t(n) + 2, v, v + std::uint32_t(n) + 2, v + std::uint32_t(n) + 1});
        }
    s.triangle_texture.assign(s.indices.size() / 3, 0);
    const int size = 256;
    s.texture = {size, size, std::vector<std::uint8_t>(std::size_t(size) * size * 3)};
    for (int y = 0; y < size; ++y)
        for (int x = 0; x < size; ++x) {
            const bool line = x % 26 == 0 || y % 26 == 0;
            std::uint8_t* p = &s.texture.pixels[(std::size_t(y) * size + x) * 3];
            p[0] = line ? 40 : std::uint8_t(120 + x / 4), p[1] = line ? 40 : std::uint8_t(90 + y / 4), p[2] = line ? 40 : 110;
        }
    return s;
}

struct SheetBake {
    tessera::BakeStats stats;
    double delta_e;
    std::size_t vertices;
};
SheetBake bake_sheet(const TestSheet& s, const tessera::BakeOptions& options) {
    tessera::SourceSurface source{s.positions, s.uvs, s.indices, s.triangle_texture, {&s.texture}, {}};
    SheetBake out;
    const tessera::BakedTile baked = tessera::bake_tile(s.positions, s.indices, source, options, &out.stats);
    out.delta_e = mean_delta_e(baked, source, 20000);
    out.vertices = baked.content.positions.size() / 3;
    return out;
}

// Small charts join their neighbours: the faces around a spike (63–70° off the sheet, a few
// texels each) are tiny charts, a strip of quads folded down 65° along an edge (2 texels wide) is
// a thin one; both end in the sheet's chart, with fewer split vertices, in an atlas of about the
// sheet's texels, and the colours match the source as well (this texture's 1-texel lines under 1 cm texels: ΔE 2.9–3.5 either way). A fold as wide as 10 texels stays a
// chart of its own, and nothing merges at merge_degrees 0.
TEST(BakeCharts, TinyAndThinChartsJoinTheirNeighbours) {
    tessera::BakeOptions options;
    options.texel_size = 0.01;
    options.max_distance = 0.02;
    options.gutter = 2;
    const TestSheet spikes = make_sheet(40, {{{10, 10, 0.05}}, {{28, 12, -0.05}}, {{16, 30, 0.05}}}, 0, 0);
    const TestSheet strip = make_sheet(50, {}, 1, 65);
    const TestSheet flap = make_sheet(20, {}, 2, 65);
    tessera::BakeOptions separate = options;
    separate.merge_degrees = 0;
    for (const auto* sheet : {&spikes, &strip}) {
        const SheetBake merged = bake_sheet(*sheet, options), apart = bake_sheet(*sheet, separate);
        std::printf("[ charts   ] %zu faces: %zu charts, %dx%d atlas, %zu vertices, mean ΔE %.2f (unmerged: %zu charts, %dx%d, %zu vertices, ΔE %.2f)\n",
                    sheet->indices.size() / 3, merged.stats.charts, merged.stats.width, merged.stats.height, merged.vertices,
                    merged.delta_e, apart.stats.charts, apart.stats.width, apart.stats.height, apart.vertices, apart.delta_e);
        EXPECT_EQ(merged.stats.charts, 1u);
        EXPECT_GE(apart.stats.charts, sheet == &spikes ? 4u : 2u);
        EXPECT_LT(merged.vertices, apart.vertices);
        // A 1 m square chart in 1 cm texels lies along its rectangle of least area, not turned
        // on its principal axes (arbitrary on a square: 147² before).
        EXPECT_LE(merged.stats.width * merged.stats.height, 110 * 110);
        EXPECT_LE(merged.delta_e, 4.0);
        EXPECT_LE(merged.delta_e, apart.delta_e + 0.3);
    }
    const SheetBake wide = bake_sheet(flap, options);
    EXPECT_EQ(wide.stats.charts, 2u) << "a fold 10 texels wide is not thin";
}

TEST_F(Bake, DeltaEOfKnownColours) {
    EXPECT_NEAR(tessera::delta_e76({255, 255, 255}, {0, 0, 0}), 100.0, 0.05);
    EXPECT_NEAR(tessera::delta_e76({120, 80, 40}, {120, 80, 40}), 0.0, 1e-12);
    EXPECT_GT(tessera::delta_e76({128, 128, 128}, {131, 128, 128}), 0.5);
}

}  // namespace
