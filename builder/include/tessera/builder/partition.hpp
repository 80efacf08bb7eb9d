// Partition: split the mesh spatially into the tile tree.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <span>
#include <string>
#include <unordered_map>
#include <vector>

#include <nlohmann/json.hpp>

#include "tessera/mesh.hpp"

namespace tessera {

struct TileNode {
    std::string path;                    // position in the tree: "" for the root, then one digit per level
    int depth = 0;                       // 0 = root
    std::vector<int> children;           // indices into the node array
    std::vector<std::uint32_t> indices;  // the tile's triangles, as indices into the source mesh's vertices
};

// The centroid of triangle `t` of `mesh` (float sums, as the partition and the buckets use it).
void triangle_centroid(const Mesh& mesh, std::size_t t, float c[3]);

// Median cuts per tree level: 3 gives up to 8 children (an adaptive octree). Each level of the LOD
// tree keeps about an eighth of the triangles of the one below (pipeline.cpp), so the inner levels
// add about 1/7 to the leaves' triangles, against 1/3 with four children.
constexpr int kSplitsPerLevel = 3;
constexpr int kFanOut = 1 << kSplitsPerLevel;

// Adaptive k-d partition by triangle centroid. A node with more than `max_triangles` triangles is
// cut at the median of its longest axis, each part again along its own, kSplitsPerLevel times,
// giving up to kFanOut children with equal triangle counts, so the tree is balanced whatever the
// density. Leaves keep their triangles at full resolution; inner nodes are left empty for the LOD
// stage. Root first.
std::vector<TileNode> partition_kdtree(const Mesh& mesh, std::size_t max_triangles);

}  // namespace tessera

namespace tessera {

// The top of the tile tree of an input too large to build in memory: the same k-d split,
// computed from a sample of triangle centroids, down to cells (buckets) whose estimated triangle
// count fits the memory budget. Each bucket becomes an independent subtree of the tileset.
struct BucketTree {
    struct Node {
        std::string path;            // as TileNode::path
        int depth = 0;
        // A node cuts along axis[0] at value[0]; the part below plane p is cut by plane 2p + 1 and
        // the part above it by plane 2p + 2, kSplitsPerLevel cuts deep; children in that order.
        std::array<int, kFanOut - 1> axis{};
        std::array<float, kFanOut - 1> value{};
        std::vector<int> children;   // kFanOut node indices, or none for a bucket
        int bucket = -1;             // bucket index for a leaf
    };
    std::vector<Node> nodes;         // root first
    std::vector<int> bucket_nodes;   // node of each bucket

    // The bucket a triangle with this centroid falls in.
    int bucket_of(const float centroid[3]) const;
    nlohmann::json to_json() const;
    static BucketTree from_json(const nlohmann::json& j);
};

// Splits like partition_kdtree until a cell holds at most `max_samples` of the sample (xyz
// triples); a tree of a single bucket when the sample fits.
BucketTree make_bucket_tree(std::vector<float> sample_centroids, std::size_t max_samples);

// A border vertex of a later part welded onto one of an earlier part: the texture points of the
// same surface point on both sides of their seam (material and uv; colour_balance.hpp compares them).
struct WeldMatch {
    std::uint32_t material[2];
    float uv[2][2];
};

// Vertices on the open border of one input part moved exactly onto the border vertices of earlier
// parts within `tolerance` (metres), so that parts written as separate files (ContextCapture's
// Tile_* folders) join into one surface: the same positions on both sides of their seam.
class BorderWelder {
public:
    explicit BorderWelder(double tolerance) : tolerance_(tolerance) {}
    // Welds the vertices used by triangles [first_triangle, end_triangle) of `mesh` (one part) to
    // the parts seen before, then registers this part's border. Returns the vertices moved.
    std::size_t weld(Mesh& mesh, std::size_t first_triangle, std::size_t end_triangle);
    std::size_t registered() const { return count_; }
    // Every weld made, with the texture points of both sides (uv 0,0 for an input without uvs).
    const std::vector<WeldMatch>& matches() const { return matches_; }

private:
    struct Point {
        float p[3];
        int part;
        std::uint32_t material;
        float uv[2];
    };
    std::vector<WeldMatch> matches_;
    double tolerance_;
    int parts_ = 0;
    std::size_t count_ = 0;
    std::unordered_map<std::uint64_t, std::vector<Point>> cells_;
    std::uint64_t cell_key(long long x, long long y, long long z) const;
};

// Open border edges of the triangles when vertices at the same position count as one: the
// seams a viewer would see as cracks. Used by tests and the report.
std::size_t count_border_edges(std::span<const float> positions, std::span<const std::uint32_t> indices);

// A bucket file holds blocks of triangles appended as the input is streamed: each block a small
// indexed mesh (its own vertices with uvs, colours, and each triangle's material). `corners` are
// 3 vertex indices of `mesh` per triangle, `material` one per triangle; missing uvs are written
// as 0 and missing colours as opaque white when the block asks for them.
void append_bucket_block(const std::filesystem::path& file, const Mesh& mesh, std::span<const std::uint32_t> corners,
                         std::span<const std::uint32_t> material, bool uvs, bool colors);
// Reads a bucket file into one mesh; identical vertices (position, uv, colour, material: bit for bit)
// of different blocks become one, so triangles split over blocks stay connected (`weld` false: the
// vertices as written, for a file of one block).
Mesh read_bucket(const std::filesystem::path& file, const std::vector<Material>& materials, bool weld = true);

}  // namespace tessera
