// Colour homogenisation on a generated ContextCapture cave whose tiles' textures differ in
// brightness: the colour step across the tile seams, read back from the built leaves' textures,
// with and without the balance; a cave without jitter is left as it is.
#include "tessera/builder/bake.hpp"
#include "tessera/builder/cave_generator.hpp"
#include "tessera/builder/colour_balance.hpp"
#include "tessera/builder/pipeline.hpp"
#include "tessera/builder/texture_atlas.hpp"
#include "tessera/builder/verify.hpp"
#include "tessera/readers.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <functional>
#include <map>
#include <unordered_map>

#include <unistd.h>

namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr int kTiles = 3;

std::uint64_t cell(double x, double y, double z) {
    const auto q = [](double v) { return std::uint64_t(std::llround(v * 1e3)) & 0x1fffff; };  // 1 mm cells
    return q(x) | (q(y) << 21) | (q(z) << 42);
}

struct SeamMeasure {
    double mean_delta_e = 0;
    std::size_t points = 0;
};

// Mean CIE76 ΔE across the seams of the cave's slabs: at every source vertex shared by triangles
// of two slabs, the leaves' textures are sampled (3×3 texels) at the corners of that vertex in
// the triangles of either slab, and the two sides' mean colours compared.
SeamMeasure seam_delta_e(const fs::path& cave_dir, const fs::path& tiles_dir) {
    const tessera::Mesh cave = tessera::read_mesh(cave_dir / "cave.obj");
    double lo = INFINITY, hi = -INFINITY;
    for (std::size_t v = 0; v < cave.vertex_count(); ++v)
        lo = std::min(lo, double(cave.positions[3 * v])), hi = std::max(hi, double(cave.positions[3 * v]));
    const auto slab_of = [&](const float* a, const float* b, const float* c) {
        return std::clamp(int(((double(a[0]) + b[0] + c[0]) / 3 - lo) / (hi - lo) * kTiles), 0, kTiles - 1);
    };
    // Seam points: positions used by triangles of two slabs (in the cave's frame), each showing one
    // texture point (a position on a texture chart's border shows two: left out).
    struct SeamPoint {
        int slabs = 0;  // bit set
        float uv[2] = {0, 0};
        bool one_uv = true;
    };
    std::unordered_map<std::uint64_t, SeamPoint> slabs_at;
    for (std::size_t t = 0; t < cave.triangle_count(); ++t) {
        const float* p[3];
        for (int c = 0; c < 3; ++c) p[c] = &cave.positions[3 * std::size_t(cave.indices[3 * t + std::size_t(c)])];
        const int s = slab_of(p[0], p[1], p[2]);
        for (int c = 0; c < 3; ++c) {
            const float* uv = &cave.uvs[2 * std::size_t(cave.indices[3 * t + std::size_t(c)])];
            auto [it, fresh] = slabs_at.try_emplace(cell(p[c][0], p[c][1], p[c][2]));
            if (fresh) it->second.uv[0] = uv[0], it->second.uv[1] = uv[1];
            it->second.one_uv &= it->second.uv[0] == uv[0] && it->second.uv[1] == uv[1];
            it->second.slabs |= 1 << s;
        }
    }
    std::ifstream in(tiles_dir / "tileset.json");
    const json tileset = json::parse(in);
    std::array<double, 3> offset{0, 0, 0};
    if (tileset["root"].contains("transform"))
        for (int k = 0; k < 3; ++k) offset[std::size_t(k)] = tileset["root"]["transform"][12 + k].get<double>();
    // cell → per slab: colour sum, count
    std::unordered_map<std::uint64_t, std::array<std::array<double, 4>, kTiles>> sides;
    std::function<void(const json&)> walk = [&](const json& t) {
        if (t.contains("children")) {
            for (const auto& c : t["children"]) walk(c);
            return;
        }
        const tessera::Mesh leaf = tessera::read_mesh(tiles_dir / t["content"]["uri"].get<std::string>());
        ASSERT_TRUE(leaf.has_uvs());
        const tessera::RgbImage atlas = tessera::decode_texture(leaf.materials.at(0));
        std::vector<double> p(leaf.positions.size());
        for (std::size_t i = 0; i < p.size(); ++i) p[i] = double(leaf.positions[i]) + leaf.origin[i % 3] + offset[i % 3] - cave.origin[i % 3];
        for (std::size_t tri = 0; tri < leaf.triangle_count(); ++tri) {
            const std::uint32_t* f = &leaf.indices[3 * tri];
            float c[3][3];
            for (int k = 0; k < 3; ++k)
                for (int a = 0; a < 3; ++a) c[k][a] = float(p[3 * f[k] + std::size_t(a)]);
            const int s = slab_of(c[0], c[1], c[2]);
            for (int k = 0; k < 3; ++k) {
                const auto it = slabs_at.find(cell(c[k][0], c[k][1], c[k][2]));
                if (it == slabs_at.end() || !it->second.one_uv || (it->second.slabs & (it->second.slabs - 1)) == 0) continue;
                auto& side = sides[it->first][std::size_t(s)];
                for (int dy = -1; dy <= 1; ++dy)
                    for (int dx = -1; dx <= 1; ++dx) {
                        const auto rgb = tessera::sample_bilinear(atlas, leaf.uvs[2 * f[k]] + double(dx) / atlas.width,
                                                                  leaf.uvs[2 * f[k] + 1] + double(dy) / atlas.height);
                        for (int a = 0; a < 3; ++a) side[std::size_t(a)] += rgb[std::size_t(a)];
                        side[3] += 1;
                    }
            }
        }
    };
    walk(tileset["root"]);
    SeamMeasure m;
    for (const auto& [key, per_slab] : sides) {
        std::vector<std::array<double, 3>> means;
        for (const auto& s : per_slab)
            if (s[3] > 0) means.push_back({s[0] / s[3], s[1] / s[3], s[2] / s[3]});
        if (means.size() < 2) continue;
        m.mean_delta_e += tessera::delta_e76(means[0], means[1]);
        ++m.points;
    }
    if (m.points) m.mean_delta_e /= double(m.points);
    return m;
}

struct ColourBalanceTest : ::testing::Test {
    static inline fs::path dir;

    static void SetUpTestSuite() {
        dir = fs::path(TESSERA_BINARY_DIR) / ("colour-balance-" + std::to_string(::getpid()));
        fs::remove_all(dir);
        for (const char* name : {"jitter", "plain"}) {
            tessera::CaveOptions o;
            o.triangles = 30000;
            o.atlases = 2;
            o.texture_size = 256;
            o.context_capture_tiles = kTiles;
            o.brightness_jitter = std::string(name) == "jitter" ? 0.08 : 0.0;
            tessera::generate_cave(o, dir / name);
        }
    }
    static void TearDownTestSuite() { fs::remove_all(dir); }

    // The jittered cave built without the balance: its seams as measured, built once.
    static const SeamMeasure& unbalanced() {
        static const SeamMeasure m = [] {
            const json off = build("jitter", "off", false);
            EXPECT_FALSE(off.contains("colour_balance"));
            return seam_delta_e(dir / "jitter", dir / "off");
        }();
        return m;
    }

    // The jittered cave built with the balance, built once.
    static const json& balanced() {
        static const json on = build("jitter", "on", true);
        return on;
    }

    static json build(const std::string& cave, const std::string& out, bool balance, std::uint64_t memory_limit = 4ull << 30) {
        tessera::BuildOptions b;
        b.inputs = {dir / cave};
        b.output = dir / out;
        b.srs = "LOCAL";  // the tileset frame is the cave's (plus a translation)
        b.tile_triangles = 4000;
        b.quiet = true;
        b.jobs = 2;
        b.error_samples = 20000;
        b.colour_balance = balance;
        b.memory_limit = memory_limit;
        b.jpeg_quality = 100;  // leaves keep the texels as cropped: JPEG ringing at chart borders would hide the seams
        return tessera::build_tileset(b);
    }
};

TEST_F(ColourBalanceTest, GeneratorScalesEachTilesTextures) {
    // Tile 0 and tile 1 have their own, differently scaled copies of atlas 0.
    const auto mean = [](const fs::path& file) {
        tessera::Material m;
        m.texture_file = file;
        const tessera::RgbImage image = tessera::decode_texture(m);
        double sum = 0;
        for (auto v : image.pixels) sum += v;
        return sum / double(image.pixels.size());
    };
    const double a = mean(dir / "jitter" / "Data" / "Tile_+000_+000" / "Tile_+000_+000_atlas_0.png");
    const double b = mean(dir / "jitter" / "Data" / "Tile_+001_+000" / "Tile_+001_+000_atlas_0.png");
    const double original = mean(dir / "jitter" / "atlas_0.jpg");
    std::printf("[ jitter   ] mean sRGB value: atlas %.2f, tile 0 %.2f (%.3f), tile 1 %.2f (%.3f)\n", original, a, a / original, b,
                b / original);
    EXPECT_NE(a, b);
    EXPECT_LE(std::abs(a / original - 1), 0.085);
    EXPECT_LE(std::abs(b / original - 1), 0.085);
    EXPECT_FALSE(fs::exists(dir / "plain" / "Data" / "Tile_+000_+000" / "Tile_+000_+000_atlas_0.png"))
        << "without jitter the tiles share the atlases";
}

TEST_F(ColourBalanceTest, BalancingRemovesTheBrightnessStepsAtTileSeams) {
    const json& on = balanced();
    const SeamMeasure& before = unbalanced();
    const SeamMeasure after = seam_delta_e(dir / "jitter", dir / "on");
    const json& report = on["colour_balance"];
    std::printf("[ seams    ] leaves: mean ΔE %.2f without, %.2f with the balance (%.0f %% less) over %zu seam points; "
                "report: %zu pairs, source ΔE %.2f → %.2f\n",
                before.mean_delta_e, after.mean_delta_e, 100 * (1 - after.mean_delta_e / before.mean_delta_e), after.points,
                report["pairs"].get<std::size_t>(), report["seam_delta_e_before"].get<double>(),
                report["seam_delta_e_after"].get<double>());
    for (const auto& s : report["sets"])
        std::printf("[ sets     ] input %d gain %.4f %.4f %.4f offset %.5f %.5f %.5f\n", s["input"].get<int>(), s["gain"][0].get<double>(),
                    s["gain"][1].get<double>(), s["gain"][2].get<double>(), s["offset"][0].get<double>(),
                    s["offset"][1].get<double>(), s["offset"][2].get<double>());
    ASSERT_GT(before.points, 100u);
    EXPECT_EQ(before.points, after.points);
    EXPECT_GT(before.mean_delta_e, 1.0) << "the jitter shows at the seams";
    EXPECT_LE(after.mean_delta_e, 0.3 * before.mean_delta_e);
    EXPECT_GT(report["pairs"].get<std::size_t>(), 100u);
    EXPECT_EQ(report["sets"].size(), std::size_t(kTiles));
    EXPECT_LE(report["seam_delta_e_after"].get<double>(), 0.3 * report["seam_delta_e_before"].get<double>());
}

// verify measures a baked tile against the source as the build saw it: with the build's colour
// balance applied to the source textures (from build-report.json), the ΔE leaves out the balance's
// change of brightness; against the raw source the same tiles are farther off.
TEST_F(ColourBalanceTest, VerifyComparesBakedTilesWithTheBalancedSource) {
    balanced();
    tessera::VerifyOptions options;
    options.cuts = 0;
    options.hausdorff_samples = 20000;
    const tessera::VerifyResult with = tessera::verify_tileset(dir / "on" / "tileset.json", {dir / "jitter"}, options);
    options.colour_balanced_source = false;
    const tessera::VerifyResult without = tessera::verify_tileset(dir / "on" / "tileset.json", {dir / "jitter"}, options);
    EXPECT_TRUE(with.colour_balanced);
    EXPECT_FALSE(without.colour_balanced);
    double sum_with = 0, sum_without = 0;
    std::size_t tiles = 0;
    for (std::size_t i = 0; i < with.tiles.size(); ++i) {
        if (with.tiles[i].delta_e < 0) continue;
        ++tiles;
        sum_with += with.tiles[i].delta_e, sum_without += without.tiles[i].delta_e;
    }
    std::printf("[ verify   ] %zu baked tiles: mean ΔE %.2f against the balanced source, %.2f against the raw source\n", tiles,
                sum_with / double(tiles), sum_without / double(tiles));
    ASSERT_GT(tiles, 0u);
    EXPECT_LT(sum_with, sum_without);
}

TEST_F(ColourBalanceTest, OutOfCoreBuildBalancesTheSame) {
    // 30,000 triangles in buckets of 4,096: the balanced textures go to the bucket folder.
    const json on = build("jitter", "on-buckets", true, 1 << 20);
    ASSERT_TRUE(on["out_of_core"].get<bool>());
    const SeamMeasure after = seam_delta_e(dir / "jitter", dir / "on-buckets");
    std::printf("[ buckets  ] leaves: mean ΔE %.2f with the balance over %zu seam points (%.2f without)\n", after.mean_delta_e,
                after.points, unbalanced().mean_delta_e);
    ASSERT_GT(after.points, 100u);
    EXPECT_LE(after.mean_delta_e, 0.3 * unbalanced().mean_delta_e);
    const json& report = on["colour_balance"];
    EXPECT_LE(report["seam_delta_e_after"].get<double>(), 0.3 * report["seam_delta_e_before"].get<double>());
}

// The report times the balance as a stage of its own, between georeference and partition, in
// memory and out of core.
TEST_F(ColourBalanceTest, ColourBalanceIsAStageOfItsOwn) {
    for (const json& report : {balanced(), build("jitter", "on-buckets-stages", true, 1 << 20)}) {
        std::vector<std::string> names;
        for (const auto& stage : report["stages"]) names.push_back(stage["name"]);
        ASSERT_GE(names.size(), 3u);
        EXPECT_EQ(names[0], "read");
        EXPECT_EQ(names[1], "georeference");
        EXPECT_EQ(names[2], "colour balance");
        EXPECT_EQ(std::count(names.begin(), names.end(), "colour balance"), 1);
        EXPECT_GT(report["stages"][2]["cpu_s"].get<double>(), 0.0);
    }
    const json off = build("jitter", "off-stages", false);
    for (const auto& stage : off["stages"]) EXPECT_NE(stage["name"], "colour balance");
}

TEST_F(ColourBalanceTest, CaveWithoutJitterIsLeftUnchanged) {
    const json on = build("plain", "plain-on", true);
    const json& report = on["colour_balance"];
    ASSERT_GT(report["pairs"].get<std::size_t>(), 100u);
    for (const auto& s : report["sets"])
        for (int k = 0; k < 3; ++k) {
            EXPECT_NEAR(s["gain"][k].get<double>(), 1.0, 1e-3);
            EXPECT_NEAR(s["offset"][k].get<double>(), 0.0, 1e-3);
        }
    EXPECT_LE(report["seam_delta_e_before"].get<double>(), 0.2);
    const SeamMeasure plain = seam_delta_e(dir / "plain", dir / "plain-on");
    std::printf("[ plain    ] leaves: mean ΔE %.2f across the seams over %zu points (JPEG of the leaf atlases)\n",
                plain.mean_delta_e, plain.points);
    EXPECT_LE(plain.mean_delta_e, 1.0);
}

TEST(ColourAdjustment, AppliesGainAndOffsetInLinearLight) {
    tessera::ColourAdjustment a;
    EXPECT_TRUE(a.identity());
    EXPECT_NEAR(a.apply({10, 128, 250})[1], 128, 1e-9);
    a.gain = {2, 2, 2};
    EXPECT_FALSE(a.identity());
    // sRGB 128 is 0.2158 linear; twice that is sRGB 175.6.
    EXPECT_NEAR(a.apply({128, 128, 128})[0], 175.6, 0.5);
    a.gain = {1, 1, 1};
    a.offset = {0.5, 0.5, 0.5};
    EXPECT_NEAR(a.apply({0, 0, 0})[2], 187.5, 0.5);
}

}  // namespace
