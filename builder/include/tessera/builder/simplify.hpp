// Simplify: a parent tile is its children merged and simplified.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "tessera/mesh.hpp"

namespace tessera {

// Simplifies the triangles `indices` (indices into mesh's vertices; children concatenated, so
// shared vertices weld by index) towards `target_triangles` with quadric error
// (meshopt_simplify). The tile's border is locked: it is the border its neighbours see, kept at
// the resolution they have. Returns indices into mesh's vertices (a subset of the input's).
std::vector<std::uint32_t> simplify_tile(const Mesh& mesh, std::span<const std::uint32_t> indices,
                                         std::size_t target_triangles);

// A tile's geometry as a compact mesh: the vertices it uses, in first-use order.
struct LocalMesh {
    std::vector<std::uint32_t> source_vertex;  // local vertex → source vertex
    std::vector<std::uint32_t> indices;        // local indices
    std::vector<float> positions;              // 3 per local vertex
};
LocalMesh make_local(const Mesh& mesh, std::span<const std::uint32_t> indices);

}  // namespace tessera
