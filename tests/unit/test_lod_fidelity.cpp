// The LOD tree as a viewer sees it, read back from the written glb files of a generated cave by
// verify_tileset (what `tessera-build verify` runs): no gaps in mixed-level cuts (Embree ray
// casts from inside the cave), triangle budgets, declared geometric errors that bound the
// measured distance to the full resolution tightly, and baked colours that match the source.
#include "tessera/builder/cave_generator.hpp"
#include "tessera/builder/pipeline.hpp"
#include "tessera/builder/verify.hpp"
#include "tessera/tileset.hpp"
#include "test_files.hpp"

#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>
#include <map>

#include <unistd.h>

namespace {

namespace fs = std::filesystem;

using tessera::test::generated_cave;

struct LodFidelity : ::testing::Test {
    static inline fs::path dir;
    static inline tessera::VerifyResult verified;
    static constexpr std::size_t budget = 600;

    static void SetUpTestSuite() {
        dir = fs::path(TESSERA_BINARY_DIR) / ("lod-fidelity-" + std::to_string(::getpid()));
        fs::remove_all(dir);
        fs::create_directories(dir);
        tessera::build_tileset(generated_cave(dir, 40000, 2, budget, 50000));  // a deep tree: 5 levels
        verified = tessera::verify_tileset(dir / "tiles" / "tileset.json", {dir / "cave" / "cave.obj"});
        std::printf("%s", tessera::verify_table(verified).c_str());
    }
    static void TearDownTestSuite() { fs::remove_all(dir); }
};

TEST_F(LodFidelity, TreeIsDeep) {
    int depth = 0;
    for (const auto& t : verified.tiles) depth = std::max(depth, t.depth);
    EXPECT_GE(depth, 3) << "the leak and budget checks need several levels";
    EXPECT_EQ(verified.tile_triangles, budget) << "the budget is read from tileset.json";
}

// Rays from viewpoints inside the cave: one that hits the full-resolution surface but nothing of
// the cut has found a gap between tiles.
TEST_F(LodFidelity, MixedLevelCutsHaveNoGaps) {
    std::printf("[ leaks    ] %zu of %zu rays (%zu hit the full resolution) over %zu mixed-level cuts\n", verified.leaks,
                verified.rays, verified.full_hits, verified.mixed_cuts);
    EXPECT_EQ(verified.viewpoints, 12u);
    EXPECT_GE(verified.mixed_cuts, 10u);
    EXPECT_GT(verified.full_hits, verified.rays * 9 / 10) << "viewpoints are inside the closed cave";
    EXPECT_LE(double(verified.leaks), 1e-4 * double(verified.rays)) << verified.leaks << " rays went through gaps between tiles";
}

TEST_F(LodFidelity, NoTileExceedsItsTriangleBudget) {
    for (const auto& t : verified.tiles) EXPECT_LE(double(t.triangles()), 1.1 * budget) << t.uri << " (depth " << t.depth << ")";
    for (const auto& l : verified.report["levels"]) EXPECT_EQ(l["tiles_over_budget"].get<std::size_t>(), 0u);
}

// Leaves are the input itself, moved by at most the Draco position step (0.1 mm).
TEST_F(LodFidelity, LeavesReproduceTheInputWithinTheQuantisationStep) {
    std::printf("[ leaves   ] worst vertex %.4f mm from the input surface\n", verified.leaf_max_distance * 1e3);
    EXPECT_EQ(verified.leaf_triangles, verified.source_triangles) << "leaves carry every input triangle, nothing else";
    EXPECT_LE(verified.leaf_max_distance, 1e-4);
}

// geometricError ≥ the two-sided Hausdorff distance between a tile's surface (its skirt left out:
// it hangs behind the surface by design) and the full resolution it replaces, and ≤ 2× it: every
// inner tile's declared ÷ measured within [1, 2].
TEST_F(LodFidelity, DeclaredErrorBoundsTheMeasuredDistanceTightly) {
    std::size_t measured = 0;
    for (const auto& t : verified.tiles) {
        if (t.children.empty()) continue;
        ASSERT_GT(t.measured_error, 0) << t.uri;
        ++measured;
        EXPECT_GE(t.geometric_error, t.measured_error) << t.uri << " (depth " << t.depth << ")";
        EXPECT_LE(t.geometric_error, 2 * t.measured_error) << t.uri << " (depth " << t.depth << ")";
    }
    EXPECT_GT(measured, 10u);
}

// Inner tiles' baked atlases against the source texture (at the tile's texel size) at the same
// surface points. The ΔE ≤ 3 of the bake itself is checked in test_bake.cpp at the source's texel
// size; here, with 600-triangle tiles, the coarse levels are centimetres to decimetres off the
// surface and their texels as long, so the sharp mortar lines of the generated texture blur and
// shift: the finest inner level is held to ΔE 7, the others are only measured (printed above).
// Texels whose normal rays find no source (nearest-point fallbacks), per level of the build report:
// at most 1 %. Gutter texels lie on the tiles' edges, on the source itself, and the tiles' simplified
// borders leave the run of triangles they replace; both once missed up to 10 % at coarse levels.
TEST_F(LodFidelity, BakeRaysFindTheSourceForNearlyEveryTexel) {
    std::ifstream in(dir / "tiles" / "build-report.json");
    const nlohmann::json report = nlohmann::json::parse(in);
    std::size_t baked = 0;
    for (const auto& l : report["levels"]) {
        if (l.value("baked_texels", std::size_t(0)) == 0) continue;
        baked += l["baked_texels"].get<std::size_t>();
        std::printf("[ misses   ] depth %d: %zu of %zu baked texels (%.2f %%)\n", l["depth"].get<int>(), l["bake_misses"].get<std::size_t>(),
                    l["baked_texels"].get<std::size_t>(), 100 * l["bake_miss_fraction"].get<double>());
        EXPECT_LE(l["bake_miss_fraction"].get<double>(), 0.01) << "depth " << l["depth"];
    }
    EXPECT_GT(baked, 10000u);
}

TEST_F(LodFidelity, BakedTexturesMatchTheSource) {
    for (const auto& t : verified.tiles) {
        if (t.children.empty()) continue;
        EXPECT_GE(t.delta_e, 0) << t.uri << " was not colour-checked";
    }
    const auto& levels = verified.report["levels"];
    const auto& finest_inner = levels[levels.size() - 2];
    ASSERT_FALSE(finest_inner["delta_e_mean"].is_null());
    EXPECT_LE(finest_inner["delta_e_mean"].get<double>(), 7.0);
}

// A tileset georeferenced through PROJ (UTM zone 50N, 1.2° east of its central meridian: the ENU
// frame is rotated and scaled against the grid coordinates) is measured in its own frame: verify
// moves the source as the build did (build-report.json → georeference) and brings the tiles back
// through the root transform. Leaves then lie on the source within the position step again, and
// the errors and leaks read as on a LOCAL build.
TEST(Verify, MeasuresAGeoreferencedTilesetInTheBuildsFrame) {
    const fs::path d = fs::path(TESSERA_BINARY_DIR) / ("verify-utm-" + std::to_string(::getpid()));
    fs::remove_all(d);
    tessera::BuildOptions b = generated_cave(d, 12000, 1, 400, 20000);  // three levels: mixed cuts
    b.srs = "EPSG:32650";
    b.origin = std::array<double, 3>{600000, 4400000, 50};
    tessera::build_tileset(b);
    tessera::VerifyOptions options;
    options.cuts = 8;
    options.rays_per_viewpoint = 2000;
    options.hausdorff_samples = 50000;
    const tessera::VerifyResult r = tessera::verify_tileset(d / "tiles" / "tileset.json", {d / "cave" / "cave.obj"}, options);
    std::printf("%s", tessera::verify_table(r).c_str());
    EXPECT_NE(r.frame.find("ENU"), std::string::npos) << r.frame;
    EXPECT_LE(r.leaf_max_distance, 1e-4) << "leaves back on the source in the build's frame";
    EXPECT_EQ(r.leaf_triangles, r.source_triangles);
    EXPECT_GT(r.full_hits, r.rays * 9 / 10) << "viewpoints are inside the cave";
    EXPECT_LE(double(r.leaks), 1e-4 * double(r.rays));
    std::size_t inner = 0;
    for (const auto& t : r.tiles) {
        if (t.children.empty()) continue;
        ++inner;
        EXPECT_GE(t.geometric_error, t.measured_error) << t.uri;
        EXPECT_LE(t.geometric_error, 2 * t.measured_error) << t.uri;
        EXPECT_GE(t.delta_e, 0) << t.uri;
    }
    EXPECT_GT(inner, 2u);
    fs::remove_all(d);
}

TEST(Verify, RefusesARotatedTilesetWithoutItsBuildReport) {
    const fs::path d = fs::path(TESSERA_BINARY_DIR) / ("verify-geo-" + std::to_string(::getpid()));
    fs::create_directories(d);
    tessera::write_file_atomic(d / "tileset.json",
                               std::string(R"({"asset":{"version":"1.1"},"geometricError":1,"root":{"geometricError":0,
                               "boundingVolume":{"box":[0,0,0,1,0,0,0,1,0,0,0,1]},"content":{"uri":"a.glb"},
                               "transform":[0,1,0,0,-1,0,0,0,0,0,1,0,5,6,7,1]}})"));
    try {
        tessera::verify_tileset(d / "tileset.json", {d / "missing.obj"});
        ADD_FAILURE() << "no error";
    } catch (const tessera::InputError& e) {
        EXPECT_NE(std::string(e.what()).find("not a translation"), std::string::npos) << e.what();
    }
    fs::remove_all(d);
}

}  // namespace
