// partition_kdtree: every triangle in exactly one leaf, budgets, tree shape, balance.
#include "tessera/builder/partition.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <set>
#include <tuple>

namespace {

using tessera::Mesh;
using tessera::TileNode;

// n×n quads in the z = 0 plane, two triangles each.
Mesh grid(int n, float size = 1.0f) {
    Mesh m;
    for (int y = 0; y <= n; ++y)
        for (int x = 0; x <= n; ++x) m.positions.insert(m.positions.end(), {size * x / n, size * y / n, 0.0f});
    auto id = [n](int x, int y) { return std::uint32_t(y * (n + 1) + x); };
    for (int y = 0; y < n; ++y)
        for (int x = 0; x < n; ++x) {
            m.indices.insert(m.indices.end(), {id(x, y), id(x + 1, y), id(x + 1, y + 1)});
            m.indices.insert(m.indices.end(), {id(x, y), id(x + 1, y + 1), id(x, y + 1)});
        }
    m.triangle_material.assign(m.triangle_count(), 0);
    m.materials.push_back({});
    return m;
}

using Triangle = std::tuple<std::uint32_t, std::uint32_t, std::uint32_t>;

std::multiset<Triangle> triangles_of(const std::vector<std::uint32_t>& indices) {
    std::multiset<Triangle> s;
    for (std::size_t t = 0; t + 2 < indices.size(); t += 3) s.insert({indices[t], indices[t + 1], indices[t + 2]});
    return s;
}

// Checks the structural contract and returns the leaves' triangle counts.
std::vector<std::size_t> check_tree(const Mesh& mesh, const std::vector<TileNode>& nodes, std::size_t budget) {
    std::vector<std::size_t> leaf_sizes;
    EXPECT_FALSE(nodes.empty());
    if (nodes.empty()) return leaf_sizes;
    EXPECT_EQ(nodes[0].path, "");
    EXPECT_EQ(nodes[0].depth, 0);
    std::vector<int> parents(nodes.size(), 0);
    std::multiset<Triangle> in_leaves;
    std::set<std::string> paths;
    for (std::size_t i = 0; i < nodes.size(); ++i) {
        const TileNode& n = nodes[i];
        EXPECT_TRUE(paths.insert(n.path).second) << "duplicate path " << n.path;
        EXPECT_EQ(n.depth, int(n.path.size())) << n.path;
        EXPECT_EQ(n.indices.size() % 3, 0u);
        if (n.children.empty()) {
            EXPECT_LE(n.indices.size() / 3, budget) << "leaf " << n.path;
            EXPECT_FALSE(n.indices.empty()) << "empty leaf " << n.path;
            leaf_sizes.push_back(n.indices.size() / 3);
            auto s = triangles_of(n.indices);
            in_leaves.insert(s.begin(), s.end());
        } else {
            EXPECT_LE(n.children.size(), std::size_t(tessera::kFanOut)) << n.path;
            EXPECT_TRUE(n.indices.empty()) << "inner node " << n.path << " holds triangles";
        }
        for (std::size_t k = 0; k < n.children.size(); ++k) {
            const int c = n.children[k];
            EXPECT_GT(c, int(i)) << "children come after their parent (root first)";
            if (c <= 0 || std::size_t(c) >= nodes.size()) {
                ADD_FAILURE() << "child index " << c << " out of range";
                return leaf_sizes;
            }
            ++parents[std::size_t(c)];
            EXPECT_EQ(nodes[std::size_t(c)].depth, n.depth + 1);
            EXPECT_EQ(nodes[std::size_t(c)].path, n.path + char('0' + k));
        }
    }
    for (std::size_t i = 1; i < nodes.size(); ++i) EXPECT_EQ(parents[i], 1) << "node " << nodes[i].path;
    EXPECT_EQ(parents[0], 0);
    EXPECT_EQ(in_leaves, triangles_of(mesh.indices)) << "every input triangle lands in exactly one leaf";
    return leaf_sizes;
}

TEST(Partition, EveryTriangleInExactlyOneLeafWithinBudget) {
    const Mesh mesh = grid(64);  // 8192 triangles
    for (std::size_t budget : {100u, 500u, 1000u, 3000u}) {
        SCOPED_TRACE(budget);
        auto nodes = tessera::partition_kdtree(mesh, budget);
        auto sizes = check_tree(mesh, nodes, budget);
        EXPECT_GT(sizes.size(), 1u);
    }
}

TEST(Partition, LeavesAreBalancedOnUniformGrid) {
    const Mesh mesh = grid(80);  // 12800 triangles
    auto nodes = tessera::partition_kdtree(mesh, 1000);
    auto sizes = check_tree(mesh, nodes, 1000);
    ASSERT_FALSE(sizes.empty());
    const auto [lo, hi] = std::minmax_element(sizes.begin(), sizes.end());
    EXPECT_LE(double(*hi), 2.0 * double(*lo)) << "leaf sizes " << *lo << ".." << *hi;
    // Median splits: every inner node has kFanOut children here, all leaves at the same depth.
    std::set<int> leaf_depths;
    for (const auto& n : nodes) {
        if (n.children.empty()) leaf_depths.insert(n.depth);
        else EXPECT_EQ(n.children.size(), std::size_t(tessera::kFanOut));
    }
    EXPECT_EQ(leaf_depths.size(), 1u);
}

TEST(Partition, BalancedWhateverTheDensity) {
    // Left column of the grid is 16x denser than the rest: counts, not space, are split.
    Mesh mesh = grid(64);
    for (std::size_t v = 0; v < mesh.vertex_count(); ++v) {
        float& x = mesh.positions[3 * v];
        x = x < 0.5f ? x * 0.0625f : 0.03125f + (x - 0.5f) * 1.9375f;
    }
    auto nodes = tessera::partition_kdtree(mesh, 600);
    auto sizes = check_tree(mesh, nodes, 600);
    const auto [lo, hi] = std::minmax_element(sizes.begin(), sizes.end());
    EXPECT_LE(double(*hi), 2.0 * double(*lo));
}

TEST(Partition, LeavesAreSpatiallyCoherent) {
    // A leaf of a 64x64 grid split into 16 holds a compact block, not scattered triangles.
    const Mesh mesh = grid(64);
    auto nodes = tessera::partition_kdtree(mesh, 512);
    for (const auto& n : nodes) {
        if (!n.children.empty()) continue;
        float lo[2] = {1e9f, 1e9f}, hi[2] = {-1e9f, -1e9f};
        for (auto v : n.indices)
            for (int k = 0; k < 2; ++k) {
                lo[k] = std::min(lo[k], mesh.positions[3 * v + k]);
                hi[k] = std::max(hi[k], mesh.positions[3 * v + k]);
            }
        const float area = (hi[0] - lo[0]) * (hi[1] - lo[1]);
        EXPECT_LT(area, 4.0f / 16.0f) << n.path;  // bounding area within 4x a sixteenth of the grid
    }
}

TEST(Partition, BelowBudgetGivesSingleRootLeaf) {
    const Mesh mesh = grid(10);  // 200 triangles
    auto nodes = tessera::partition_kdtree(mesh, 200);
    ASSERT_EQ(nodes.size(), 1u);
    EXPECT_TRUE(nodes[0].children.empty());
    EXPECT_EQ(nodes[0].path, "");
    EXPECT_EQ(triangles_of(nodes[0].indices), triangles_of(mesh.indices));
}

TEST(Partition, DegenerateCoincidentCentroidsTerminate) {
    // All triangles at the same place: the median split cannot separate them spatially, but the
    // tree still terminates with leaves within budget.
    Mesh mesh;
    mesh.positions = {0, 0, 0, 1, 0, 0, 0, 1, 0};
    for (int t = 0; t < 1000; ++t) mesh.indices.insert(mesh.indices.end(), {0, 1, 2});
    mesh.triangle_material.assign(1000, 0);
    mesh.materials.push_back({});
    auto nodes = tessera::partition_kdtree(mesh, 100);
    check_tree(mesh, nodes, 100);
}

TEST(Partition, SmallMeshes) {
    Mesh mesh = grid(1);  // 2 triangles
    auto nodes = tessera::partition_kdtree(mesh, 1);
    check_tree(mesh, nodes, 1);
    EXPECT_EQ(nodes.size(), 3u);  // root with two leaves (empty quarters are dropped)
}

}  // namespace
