// The generated tiled production: binary PLY tiles over a wall and dome's around/up parameters,
// meeting at the apex, with an open front; and the tileset built from it in memory and out of core.
#include <gtest/gtest.h>

#include <cmath>
#include <set>

#include "tessera/builder/production_generator.hpp"
#include "tessera/readers.hpp"
#include "test_files.hpp"

namespace tessera {
namespace {

TEST(ProductionGenerator, TilesMeetAtTheApexAndLeaveTheFrontOpen) {
    const auto dir = test::fresh_dir("production", "small");
    ProductionOptions o;
    o.triangles = 200'000;
    o.tiles_around = 8;
    o.tiles_up = 4;
    o.texture_size = 64;
    const ProductionInfo info = generate_production(o, dir);
    EXPECT_EQ(info.tiles, 32);
    EXPECT_NEAR(double(info.triangles), 200'000.0, 4'000.0);
    ASSERT_TRUE(std::filesystem::exists(dir / "metadata.xml"));

    std::uint64_t triangles = 0;
    std::set<std::array<double, 3>> apexes;
    for (int ti = 0; ti < 8; ++ti)
        for (int tj = 0; tj < 4; ++tj) {
            char name[32];
            std::snprintf(name, sizeof name, "Tile_+%03d_+%03d", ti, tj);
            const Mesh m = read_ply(dir / "Data" / name / (std::string(name) + ".ply"));
            ASSERT_TRUE(m.has_uvs()) << name;
            ASSERT_EQ(m.materials.size(), 1u) << name;
            EXPECT_TRUE(m.materials[0].has_texture()) << name;
            triangles += m.triangle_count();
            if (tj != 3) continue;
            // The top row's tiles each hold the apex (0, 0, 13.5 m), one vertex shared by a fan of
            // thin triangles.
            std::size_t pole = 0;
            double nearest = INFINITY;
            for (std::size_t v = 0; v < m.vertex_count(); ++v) {
                const double p[3] = {m.origin[0] + m.positions[3 * v], m.origin[1] + m.positions[3 * v + 1],
                                     m.origin[2] + m.positions[3 * v + 2]};
                const double d = std::hypot(p[0], p[1], p[2] - 13.5);
                if (d < nearest) nearest = d, pole = v;
                EXPECT_LE(p[2], 13.5 + 1e-4) << name << ": the apex is the top";
            }
            EXPECT_LT(nearest, 1e-4) << name;
            apexes.insert({std::round((m.origin[0] + m.positions[3 * pole]) * 1e3), std::round((m.origin[1] + m.positions[3 * pole + 1]) * 1e3),
                           std::round((m.origin[2] + m.positions[3 * pole + 2]) * 1e3)});
            int fan = 0;
            for (std::uint32_t v : m.indices) fan += v == pole;
            EXPECT_GE(fan, 8) << name;
        }
    EXPECT_EQ(triangles, info.triangles);
    ASSERT_EQ(apexes.size(), 1u) << "all top tiles end at one apex";
    EXPECT_NEAR((*apexes.begin())[0], 0.0, 1.0);
    EXPECT_NEAR((*apexes.begin())[2], 1e3 * info.extent[1][2], 1.0);
    // The front opening is on the −x side: no surface there at mid height.
    EXPECT_GT(info.extent[0][0], -5.5);
    EXPECT_LT(info.extent[1][0], 5.6);
}

}  // namespace
}  // namespace tessera
