// Skirts: how a tree of tiles stays crack-free when neighbours are shown at different levels.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "tessera/glb_writer.hpp"
#include "tessera/mesh.hpp"

namespace tessera {

// An edge of a tile's border (an edge used by one triangle of the tile, vertices welded by
// position so that texture seams are not borders): content vertices a → b as the triangle
// winds them, and the triangle's third vertex c.
struct BorderEdge {
    std::uint32_t a, b, c;
};
std::vector<BorderEdge> border_edges(std::span<const float> positions, std::span<const std::uint32_t> indices);
// The same from the vertices' weld (weld_by_position of the positions), for a caller that has it.
std::vector<BorderEdge> border_edges_welded(std::span<const std::uint32_t> weld, std::span<const std::uint32_t> indices);

// Per source vertex: 1 when it lies on the open boundary of the whole model (an edge used by one
// triangle of the input, vertices welded by position). Skirts are not hung there: no neighbour
// tile lies beyond, and a flange would show past the model's edge.
std::vector<std::uint8_t> open_boundary_vertices(const Mesh& mesh);

// Appends a skirt to the tile: along every border edge not on the model's open boundary, a
// flange that leaves the border outwards (away from the tile, in its tangent plane) and dips
// behind the surface (against the front-face normal) at 30°, with the
// border's texture coordinates and colours. A coarse tile's border is a chord polyline of the
// finer border next to it; the flanges of both sides hang under the sliver between them, so a
// ray through the sliver meets a flange instead of passing through. The sliver is at most as wide
// as the coarser tile's error, so flanges are 3 × `tile_error` long, and at least the mean border
// edge (a tile of exact geometry still meets coarser neighbours), but no longer than
// kSkirtMaxShare of the tile's bounding-box diagonal. `source_vertex` maps content
// vertices to source vertices (for `open_boundary`, which may be empty: skirts everywhere).
// Returns the number of skirt triangles added.
inline constexpr double kSkirtMaxShare = 1.0 / 16;
std::size_t add_skirts(TileContent& content, std::span<const std::uint32_t> source_vertex,
                       std::span<const std::uint8_t> open_boundary, double tile_error);

}  // namespace tessera
