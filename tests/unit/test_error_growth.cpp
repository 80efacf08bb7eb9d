// An inner tile that lost its surface is refused: measured error many times its children's and a
// large share of its own extent stops the build, where ordinary simplification passes.
#include <gtest/gtest.h>

#include <cmath>

#include "tessera/builder/texture_atlas.hpp"
#include "tessera/builder/tile_builder.hpp"

namespace tessera {
namespace {

// A 10 m square with a 3 m dome in its middle, n × n quads.
Mesh domed_square(int n) {
    Mesh m;
    for (int y = 0; y <= n; ++y)
        for (int x = 0; x <= n; ++x) {
            const double px = -5 + 10.0 * x / n, py = -5 + 10.0 * y / n;
            m.positions.insert(m.positions.end(), {float(px), float(py), float(3 * std::exp(-(px * px + py * py) / 4))});
        }
    for (int y = 0; y < n; ++y)
        for (int x = 0; x < n; ++x) {
            const auto id = [n](int i, int j) { return std::uint32_t(j * (n + 1) + i); };
            m.indices.insert(m.indices.end(), {id(x, y), id(x + 1, y), id(x + 1, y + 1), id(x, y), id(x + 1, y + 1), id(x, y + 1)});
        }
    m.triangle_material.assign(m.indices.size() / 3, 0);
    m.materials.push_back(Material{});
    return m;
}

TileResult inner_tile(std::size_t target, std::size_t budget) {
    static const Mesh mesh = domed_square(64);
    static const std::vector<std::uint32_t> vertex_material = vertex_materials(mesh);
    static TextureCache textures(mesh);
    const TileSource source{mesh, vertex_material, textures};
    const ReferenceSurface reference(source, mesh.indices);
    InnerTileInput input;
    input.merged = mesh.indices;
    input.target_triangles = target;
    input.reference = &reference;
    input.range = {0, std::uint32_t(mesh.indices.size() / 3)};
    input.reference_triangle_area = 100.0 / double(mesh.indices.size() / 3);
    input.child_error = 1e-3;
    input.height = 2;
    TileOptions options;
    options.tile_triangles = budget;
    options.error_samples = 2000;
    return build_inner_tile(source, input, options);
}

TEST(ErrorGrowth, OrdinarySimplificationPasses) {
    const TileResult tile = inner_tile(1024, 32768);
    EXPECT_GT(tile.measured_error, 1e-3);  // many times the children's, yet small against the tile
    EXPECT_LT(tile.measured_error, 0.125 * 14.0);
}

TEST(ErrorGrowth, ATileThatLostItsSurfaceStopsTheBuild) {
    try {
        inner_tile(1, 2);
        FAIL() << "a two-triangle tile over a 3 m dome was accepted";
    } catch (const std::runtime_error& e) {
        EXPECT_NE(std::string(e.what()).find("lost part of the surface"), std::string::npos) << e.what();
        EXPECT_NE(std::string(e.what()).find("height 2"), std::string::npos) << e.what();
    }
}

TEST(ErrorGrowth, NeedsBothConditions) {
    InnerTileInput input;
    input.child_error = 0.01;
    const std::vector<float> ten_metres{0, 0, 0, 10, 0, 0};
    EXPECT_NO_THROW(check_error_growth(1.0, input, ten_metres));   // 100 × the children's, 10 % of the tile
    EXPECT_NO_THROW(check_error_growth(0.15, input, std::vector<float>{0, 0, 0, 1, 0, 0}));  // 15 % of the tile, 15 ×
    EXPECT_THROW(check_error_growth(2.0, input, ten_metres), std::runtime_error);
    input.child_error = 0;  // above leaves: nothing to compare with
    EXPECT_NO_THROW(check_error_growth(2.0, input, ten_metres));
}

}  // namespace
}  // namespace tessera
