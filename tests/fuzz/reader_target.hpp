#pragma once
// The three reader targets: the input as a file, read whole and streamed in small chunks. A
// reader may refuse the input with InputError (its documented error); whatever it returns must
// keep mesh.hpp's invariants, and the streamed read must agree with the whole one.
#include "fuzz_support.hpp"

#include "tessera/mesh.hpp"
#include "tessera/readers.hpp"

#include <optional>

namespace tessera::fuzz {

inline void expect_mesh_invariants(const Mesh& mesh) {
    const auto vertices = mesh.vertex_count();
    expect(mesh.positions.size() % 3 == 0, "3 floats per position");
    expect(mesh.uvs.empty() || mesh.uvs.size() == 2 * vertices, "uvs empty or 2 per vertex");
    expect(mesh.colors.empty() || mesh.colors.size() == 4 * vertices, "colors empty or 4 per vertex");
    expect(mesh.indices.size() % 3 == 0, "3 indices per triangle");
    expect(mesh.triangle_material.size() == mesh.triangle_count(), "a material per triangle");
    expect(mesh.triangle_count() == 0 || !mesh.materials.empty(), "a material when there are triangles");
    std::vector<std::uint32_t> material_of(vertices, UINT32_MAX);
    for (std::size_t t = 0; t < mesh.triangle_count(); ++t) {
        const auto m = mesh.triangle_material[t];
        expect(m < mesh.materials.size(), "material index in range");
        for (int c = 0; c < 3; ++c) {
            const auto v = mesh.indices[3 * t + c];
            expect(v < vertices, "vertex index in range");
            expect(material_of[v] == UINT32_MAX || material_of[v] == m, "a vertex belongs to one material");
            material_of[v] = m;
        }
    }
}

using WholeReader = Mesh (*)(const std::filesystem::path&);
using ChunkReader = void (*)(const std::filesystem::path&, std::size_t, const std::function<void(Mesh&)>&);

// `faces_split`: whether the reader cuts a polygon's triangles across chunks. OBJ and PLY keep a
// face whole, so their chunks may pass max_triangles by one face's triangles less one.
inline int read_input(const std::uint8_t* data, std::size_t size, const char* name, WholeReader whole,
                      ChunkReader chunks, bool faces_split) {
    const auto file = input_file(data, size, name);
    std::optional<std::size_t> triangles;
    try {
        const Mesh mesh = whole(file);
        expect_mesh_invariants(mesh);
        triangles = mesh.triangle_count();
    } catch (const InputError&) {
    }
    constexpr std::size_t kChunk = 2;  // small, so that inputs of a few faces already span chunks
    std::size_t streamed = 0;
    bool refused = false;
    try {
        chunks(file, kChunk, [&](Mesh& chunk) {
            expect_mesh_invariants(chunk);
            if (faces_split) expect(chunk.triangle_count() <= kChunk, "a chunk holds at most max_triangles");
            streamed += chunk.triangle_count();
        });
    } catch (const InputError&) {
        refused = true;
    }
    expect(refused == !triangles.has_value(), "the streamed read refuses the input exactly when the whole read does");
    if (triangles) expect(streamed == *triangles, "the chunks hold the whole read's triangles");
    return 0;
}

}  // namespace tessera::fuzz
