// Partition: split the mesh spatially into the tile tree.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "tessera/mesh.hpp"

namespace tessera {

struct TileNode {
    std::string path;                    // position in the tree: "" for the root, then one digit per level
    int depth = 0;                       // 0 = root
    std::vector<int> children;           // indices into the node array
    std::vector<std::uint32_t> indices;  // the tile's triangles, as indices into the source mesh's vertices
};

// Adaptive k-d partition by triangle centroid. A node with more than `max_triangles` triangles is
// cut at the median of its longest axis, and each half again, giving up to four children with
// equal triangle counts, so the tree is balanced whatever the density. Leaves keep their
// triangles at full resolution; inner nodes are left empty for the LOD stage. Root first.
std::vector<TileNode> partition_kdtree(const Mesh& mesh, std::size_t max_triangles);

}  // namespace tessera
