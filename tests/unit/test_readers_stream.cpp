// Streaming OBJ: the chunks together are the file read whole.
#include "tessera/builder/cave_generator.hpp"
#include "tessera/readers.hpp"

#include <gtest/gtest.h>

#include <unistd.h>

#include <fstream>

namespace {

namespace fs = std::filesystem;

TEST(ReadObjChunks, ChunksTogetherAreTheWholeFile) {
    const fs::path dir = fs::path(TESSERA_BINARY_DIR) / ("readers-stream-" + std::to_string(::getpid()));
    fs::remove_all(dir);
    tessera::CaveOptions o;
    o.triangles = 20000;
    o.atlases = 3;
    o.texture_size = 64;
    tessera::generate_cave(o, dir);
    const tessera::Mesh whole = tessera::read_obj(dir / "cave.obj");

    std::size_t chunks = 0, triangles = 0;
    std::vector<tessera::Material> materials;
    tessera::read_obj_chunks(dir / "cave.obj", 3000, [&](tessera::Mesh& chunk) {
        ++chunks;
        EXPECT_LE(chunk.triangle_count(), 3000u + 1) << "cut after the face line that reaches the limit";
        EXPECT_GT(chunk.triangle_count(), 0u);
        EXPECT_TRUE(chunk.has_uvs());
        EXPECT_EQ(chunk.origin, whole.origin);
        EXPECT_EQ(chunk.uvs.size(), 2 * chunk.vertex_count());
        EXPECT_GE(chunk.materials.size(), materials.size()) << "materials are only added";
        materials = chunk.materials;
        for (std::size_t t = 0; t < chunk.triangle_count(); ++t, ++triangles) {
            ASSERT_LT(triangles, whole.triangle_count());
            EXPECT_EQ(chunk.triangle_material[t], whole.triangle_material[triangles]);
            for (int c = 0; c < 3; ++c) {
                const std::uint32_t a = chunk.indices[3 * t + std::size_t(c)], b = whole.indices[3 * triangles + std::size_t(c)];
                ASSERT_LT(a, chunk.vertex_count());
                for (int k = 0; k < 3; ++k)
                    ASSERT_EQ(chunk.positions[3 * std::size_t(a) + std::size_t(k)], whole.positions[3 * std::size_t(b) + std::size_t(k)]);
                for (int k = 0; k < 2; ++k)
                    ASSERT_EQ(chunk.uvs[2 * std::size_t(a) + std::size_t(k)], whole.uvs[2 * std::size_t(b) + std::size_t(k)]);
            }
        }
    });
    EXPECT_EQ(triangles, whole.triangle_count());
    EXPECT_GE(chunks, 6u);
    ASSERT_EQ(materials.size(), whole.materials.size());
    for (std::size_t m = 0; m < materials.size(); ++m) EXPECT_EQ(materials[m].texture_file, whole.materials[m].texture_file);

    // Errors are the reader's: file and line.
    std::ofstream(dir / "bad.obj") << "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 9\n";
    try {
        tessera::read_obj_chunks(dir / "bad.obj", 1, [](tessera::Mesh&) {});
        ADD_FAILURE() << "expected an InputError";
    } catch (const tessera::InputError& e) {
        EXPECT_NE(std::string(e.what()).find("bad.obj:5"), std::string::npos) << e.what();
    }
    fs::remove_all(dir);
}

}  // namespace
