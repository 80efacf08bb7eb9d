// Simplify: a parent tile is its children merged and simplified.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "tessera/mesh.hpp"

namespace tessera {

// Simplifies the triangles `indices` (indices into mesh's vertices; children concatenated, so
// shared vertices weld by index) towards `target_triangles` with quadric error
// (meshopt_simplify). The tile's border is simplified too, but only along itself: border vertices
// collapse onto their neighbours on the border, so the simplified border is a chord polyline
// through a subset of the original border vertices (the gaps this leaves against finer
// neighbours are covered by skirts, see skirt.hpp). With Seams::keep, texture seams (vertices
// split at equal positions) stay where they are, so the source uvs remain valid; Seams::ignore
// welds them first (for a tile whose texture is baked anew), so they cost no triangles. Returns
// indices into mesh's vertices (a subset of the input's).
// Borders::lock keeps every border vertex (meshopt_SimplifyLockBorder): the LOD input a tile
// hands to its parent, whose merged children then weld along their shared borders.
enum class Seams { keep, ignore };
enum class Borders { simplify, lock };
std::vector<std::uint32_t> simplify_tile(const Mesh& mesh, std::span<const std::uint32_t> indices,
                                         std::size_t target_triangles, Seams seams = Seams::keep,
                                         Borders borders = Borders::simplify);

// A parent tile: `indices` simplified towards `target_triangles`, and further if needed so that
// the surface plus its skirt (2 triangles per border edge) stays within `budget` triangles.
std::vector<std::uint32_t> simplify_within_budget(const Mesh& mesh, std::span<const std::uint32_t> indices,
                                                  std::size_t target_triangles, std::size_t budget, Seams seams);

// A tile's geometry as a compact mesh: the vertices it uses, in first-use order.
struct LocalMesh {
    std::vector<std::uint32_t> source_vertex;  // local vertex → source vertex
    std::vector<std::uint32_t> indices;        // local indices
    std::vector<float> positions;              // 3 per local vertex
    bool one_per_position = false;             // no two vertices share a position (simplification_input, Seams::ignore)
};
LocalMesh make_local(const Mesh& mesh, std::span<const std::uint32_t> indices);

// Vertex → the first vertex with the same position (texture seams split vertices, not the surface).
std::vector<std::uint32_t> weld_by_position(std::span<const float> positions);

// What meshopt_simplify takes: the triangles as a compact mesh, with Seams::ignore one vertex per
// position. One input serves several simplifications of the same surface (the tile and its LOD
// input), each then as above.
LocalMesh simplification_input(const Mesh& mesh, std::span<const std::uint32_t> indices, Seams seams);
std::vector<std::uint32_t> simplify_tile(const LocalMesh& input, std::size_t target_triangles, Borders borders);
std::vector<std::uint32_t> simplify_within_budget(const LocalMesh& input, std::size_t target_triangles, std::size_t budget);

// Vertex → its welded representative: weld_by_position, or the identity where no two share one.
std::vector<std::uint32_t> position_weld(const LocalMesh& mesh);

}  // namespace tessera
