// The texture cache out of core: textures a subtree pins stay decoded; those no subtree pins are
// freed past the cache's budget, least recently unpinned first.
#include <gtest/gtest.h>

#include "tessera/builder/image_codec.hpp"
#include "tessera/builder/texture_atlas.hpp"
#include "test_files.hpp"

namespace tessera {
namespace {

Mesh textured_materials(const std::filesystem::path& dir, int count, int side) {
    Mesh mesh;
    mesh.uvs = {0, 0, 1, 0, 0, 1};
    mesh.positions = {0, 0, 0, 1, 0, 0, 0, 1, 0};
    mesh.indices = {0, 1, 2};
    mesh.triangle_material = {0};
    std::vector<std::uint8_t> rgb(std::size_t(side) * side * 3, 128);
    for (int m = 0; m < count; ++m) {
        const auto file = dir / ("t" + std::to_string(m) + ".png");
        write_image_file(file.string(), side, side, rgb.data(), "zip:1");
        Material mat;
        mat.name = "m" + std::to_string(m);
        mat.texture_file = file;
        mesh.materials.push_back(mat);
    }
    return mesh;
}

TEST(TextureCache, UnpinnedTexturesAreFreedPastTheBudgetOldestFirst) {
    const auto dir = test::fresh_dir("texture-cache", "budget");
    const Mesh mesh = textured_materials(dir, 4, 64);
    const std::uint64_t one = 64 * 64 * 3;
    TextureCache cache(mesh, ~std::uint64_t(0), 2 * one);  // keeps two unpinned textures
    const std::vector<std::uint32_t> a{0}, b{1}, c{2, 3};
    cache.pin(a);
    cache.get(0, 0);
    cache.pin(b);
    cache.get(1, 0);
    cache.pin(c);
    cache.get(2, 0);
    cache.get(3, 0);
    EXPECT_EQ(cache.bytes_decoded(), 4 * one);
    cache.unpin(a);  // 0 idle; four held: 0 is freed
    EXPECT_EQ(cache.bytes_decoded(), 3 * one);
    cache.unpin(b);  // 1 idle; three held: 1 is freed
    EXPECT_EQ(cache.bytes_decoded(), 2 * one);
    cache.unpin(c);  // 2 and 3 idle, within the budget: kept
    EXPECT_EQ(cache.bytes_decoded(), 2 * one);
    // A freed texture decodes again on its next use.
    cache.pin(a);
    EXPECT_EQ(cache.get(0, 1).width, 32);
    EXPECT_EQ(cache.bytes_decoded(), 2 * one + one + one / 4);
    cache.unpin(a);  // 2 and 3, unpinned before 0, go first; 0 alone is within the budget
    EXPECT_EQ(cache.bytes_decoded(), one + one / 4);
    // Without unpinning nothing is ever freed (the in-memory build).
    TextureCache unbounded(mesh);
    for (std::uint32_t m = 0; m < 4; ++m) unbounded.get(m, 0);
    EXPECT_EQ(unbounded.bytes_decoded(), 4 * one);
}

TEST(TextureCache, CoarsenedTexturesFitTheirBudgetAndServeCoarserLevels) {
    const auto dir = test::fresh_dir("texture-cache", "coarsen");
    const Mesh mesh = textured_materials(dir, 4, 64);
    const std::uint64_t one = 64 * 64 * 3;
    TextureCache cache(mesh);
    const std::vector<std::uint32_t> all{0, 1, 2, 3};
    for (std::uint32_t m : all) cache.get(m, 0);
    // Four textures and their mip levels take 4 × 4/3 of one; a budget of one leaves level 1 and coarser.
    EXPECT_EQ(cache.coarsen_to_fit(all, one), 2);
    EXPECT_LE(cache.bytes_decoded(), one);
    EXPECT_EQ(cache.get(0, 0).width, 16);  // asked for level 0: served level 2
    EXPECT_EQ(cache.get(1, 3).width, 8);
    EXPECT_LE(cache.bytes_decoded(), one);
    EXPECT_EQ(cache.coarsen_to_fit(all, 100 * one), 0);
    EXPECT_EQ(cache.get(0, 0).width, 64);  // decoded again
}

TEST(TextureCache, UsedTexturesListsEachTexturedMaterialOnce) {
    const auto dir = test::fresh_dir("texture-cache", "used");
    Mesh mesh = textured_materials(dir, 3, 16);
    mesh.materials.push_back(Material{});  // untextured
    const std::vector<std::uint32_t> triangles{2, 0, 2, 3, 2};
    EXPECT_EQ(used_textures(mesh, triangles), (std::vector<std::uint32_t>{0, 2}));
    mesh.uvs.clear();
    EXPECT_TRUE(used_textures(mesh, triangles).empty());
}

}  // namespace
}  // namespace tessera
