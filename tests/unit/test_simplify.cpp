// simplify_tile and make_local: triangle target, borders simplified only along themselves (so
// skirts can cover the slivers), subset of the input's vertices, UV seams kept or welded.
#include "tessera/builder/simplify.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <set>
#include <utility>

namespace {

using tessera::Mesh;

// n×n quads over [0,1]², gently curved (z = bump) so the simplifier has something to weigh.
// With `seam_at` > 0 the vertices of column `seam_at` are duplicated: the triangles right of the
// seam use their own copies (same position, different uv), as a reader produces at a UV seam.
Mesh grid(int n, int seam_at = -1) {
    Mesh m;
    auto add = [&](int x, int y, float u_offset) {
        const float fx = float(x) / n, fy = float(y) / n;
        m.positions.insert(m.positions.end(), {fx, fy, 0.05f * std::sin(3.0f * fx) * std::cos(2.0f * fy)});
        m.uvs.insert(m.uvs.end(), {fx * 0.5f + u_offset, fy});
    };
    std::map<std::pair<int, int>, std::uint32_t> left, right;
    for (int y = 0; y <= n; ++y)
        for (int x = 0; x <= n; ++x) {
            left[{x, y}] = std::uint32_t(m.vertex_count());
            add(x, y, 0.0f);
            if (x == seam_at) {
                right[{x, y}] = std::uint32_t(m.vertex_count());
                add(x, y, 0.5f);
            }
        }
    auto id = [&](int x, int y, int quad_x) {
        if (x == seam_at && quad_x >= seam_at) return right[{x, y}];
        return left[{x, y}];
    };
    for (int y = 0; y < n; ++y)
        for (int x = 0; x < n; ++x) {
            m.indices.insert(m.indices.end(), {id(x, y, x), id(x + 1, y, x), id(x + 1, y + 1, x)});
            m.indices.insert(m.indices.end(), {id(x, y, x), id(x + 1, y + 1, x), id(x, y + 1, x)});
        }
    m.triangle_material.assign(m.triangle_count(), 0);
    m.materials.push_back({});
    return m;
}

// Boundary edges (used by one triangle), undirected, keyed by vertex positions so that seam
// duplicates count as the same edge.
using Point = std::array<float, 3>;
using Edge = std::pair<Point, Point>;
std::set<Edge> boundary_edges(const Mesh& mesh, const std::vector<std::uint32_t>& indices) {
    std::map<Edge, int> uses;
    auto p = [&](std::uint32_t v) { return Point{mesh.positions[3 * v], mesh.positions[3 * v + 1], mesh.positions[3 * v + 2]}; };
    for (std::size_t t = 0; t + 2 < indices.size(); t += 3)
        for (int k = 0; k < 3; ++k) {
            Point a = p(indices[t + k]), b = p(indices[t + (k + 1) % 3]);
            if (b < a) std::swap(a, b);
            ++uses[{a, b}];
        }
    std::set<Edge> out;
    for (const auto& [e, n] : uses)
        if (n == 1) out.insert(e);
    return out;
}

TEST(Simplify, ReachesTargetOnOpenGrid) {
    const Mesh mesh = grid(48);  // 4608 triangles, 192 boundary edges
    const std::size_t target = mesh.triangle_count() / 4;
    auto out = tessera::simplify_tile(mesh, mesh.indices, target);
    ASSERT_EQ(out.size() % 3, 0u);
    const std::size_t got = out.size() / 3;
    EXPECT_LE(got, target * 5 / 4);
    EXPECT_GE(got, target / 2);
}

// Points of the boundary edges' end points.
std::set<Point> boundary_points(const std::set<Edge>& edges) {
    std::set<Point> out;
    for (const auto& [a, b] : edges) out.insert({a, b});
    return out;
}

TEST(Simplify, BorderMovesOnlyAlongItself) {
    const Mesh mesh = grid(40);
    const auto before = boundary_edges(mesh, mesh.indices);
    ASSERT_EQ(before.size(), 160u);
    const auto border = boundary_points(before);
    for (std::size_t target : {mesh.triangle_count() / 4, mesh.triangle_count() / 20}) {
        SCOPED_TRACE(target);
        auto out = tessera::simplify_tile(mesh, mesh.indices, target);
        const auto after = boundary_edges(mesh, out);
        EXPECT_LT(after.size(), before.size()) << "the border is simplified too";
        for (const auto& p : boundary_points(after)) EXPECT_TRUE(border.count(p)) << "border vertices stay on the border";
        // The four corners are where two border lines meet: they stay.
        for (float x : {0.0f, 1.0f})
            for (float y : {0.0f, 1.0f}) {
                bool found = false;
                for (const auto& p : boundary_points(after)) found |= p[0] == x && p[1] == y;
                EXPECT_TRUE(found) << x << "," << y;
            }
    }
}

TEST(Simplify, WithinBudgetCountsTheSkirt) {
    const Mesh mesh = grid(48);
    for (std::size_t budget : {std::size_t(1000), std::size_t(300)}) {
        auto out = tessera::simplify_within_budget(mesh, mesh.indices, budget, budget, tessera::Seams::keep);
        const std::size_t border = boundary_edges(mesh, out).size();
        EXPECT_LE(out.size() / 3 + 2 * border, budget) << budget;
        EXPECT_GE(out.size() / 3, budget / 3) << budget;
    }
}

TEST(Simplify, KeepsBoundaryOfMergedChildren) {
    // Two children concatenated (left and right half): the seam between them is interior and may
    // go, the outer boundary stays on the outer boundary.
    const Mesh mesh = grid(32);
    std::vector<std::uint32_t> left, right;
    for (std::size_t t = 0; t < mesh.triangle_count(); ++t) {
        float cx = 0;
        for (int c = 0; c < 3; ++c) cx += mesh.positions[3 * mesh.indices[3 * t + c]];
        auto& dst = cx / 3 < 0.5f ? left : right;
        dst.insert(dst.end(), &mesh.indices[3 * t], &mesh.indices[3 * t] + 3);
    }
    std::vector<std::uint32_t> merged = left;
    merged.insert(merged.end(), right.begin(), right.end());
    auto out = tessera::simplify_tile(mesh, merged, mesh.triangle_count() / 8);
    const auto border = boundary_points(boundary_edges(mesh, mesh.indices));
    for (const auto& p : boundary_points(boundary_edges(mesh, out))) EXPECT_TRUE(border.count(p));
    EXPECT_LT(out.size(), merged.size() / 4);
}

// What a tile hands its parent: simplified inside, every border edge kept as it was, so that
// siblings built on their own still weld along the border they share.
TEST(Simplify, LockedBordersKeepEveryBorderEdge) {
    const Mesh m = grid(32);
    const auto border = boundary_edges(m, m.indices);
    const auto out = tessera::simplify_tile(m, m.indices, 200, tessera::Seams::ignore, tessera::Borders::lock);
    EXPECT_LT(out.size() / 3, m.triangle_count() / 4);
    EXPECT_EQ(boundary_edges(m, out), border);
    const auto free = tessera::simplify_tile(m, m.indices, 200, tessera::Seams::ignore);
    EXPECT_LT(boundary_edges(m, free).size(), border.size());
}

TEST(Simplify, OutputIsSubsetOfInputVertices) {
    const Mesh mesh = grid(30);
    // Only the lower half of the triangles: vertices of the upper half must not appear.
    std::vector<std::uint32_t> half(mesh.indices.begin(), mesh.indices.begin() + std::ptrdiff_t(mesh.indices.size() / 2));
    const std::set<std::uint32_t> allowed(half.begin(), half.end());
    auto out = tessera::simplify_tile(mesh, half, 100);
    ASSERT_FALSE(out.empty());
    for (auto v : out) EXPECT_TRUE(allowed.count(v)) << v;
    for (std::size_t t = 0; t + 2 < out.size(); t += 3) {
        EXPECT_NE(out[t], out[t + 1]);
        EXPECT_NE(out[t + 1], out[t + 2]);
        EXPECT_NE(out[t], out[t + 2]);
    }
}

TEST(Simplify, WorksAcrossUvSeam) {
    const Mesh mesh = grid(40, 20);
    ASSERT_EQ(mesh.vertex_count(), 41u * 42u);
    const auto before = boundary_edges(mesh, mesh.indices);  // by position: the seam is not a boundary
    ASSERT_EQ(before.size(), 160u);
    auto out = tessera::simplify_tile(mesh, mesh.indices, mesh.triangle_count() / 4);
    EXPECT_LE(out.size() / 3, mesh.triangle_count() / 2) << "a UV seam must not block simplification";
    const auto border = boundary_points(before);
    for (const auto& p : boundary_points(boundary_edges(mesh, out))) EXPECT_TRUE(border.count(p)) << "no hole opened along the seam";
    // Each triangle keeps vertices of one side of the seam (uvs stay consistent per triangle).
    for (std::size_t t = 0; t + 2 < out.size(); t += 3) {
        bool any_right = false, any_left_of_seam = false;
        for (int c = 0; c < 3; ++c) {
            const float u = mesh.uvs[2 * out[t + c]], x = mesh.positions[3 * out[t + c]];
            if (u > 0.6f) any_right = true;  // right-hand copies have u ≥ 0.75
            if (x < 0.5f - 1e-6f) any_left_of_seam = true;
        }
        EXPECT_FALSE(any_right && any_left_of_seam) << "triangle " << t / 3 << " mixes both sides of the seam";
    }
}

TEST(Simplify, IgnoringSeamsWeldsThem) {
    const Mesh mesh = grid(40, 20);
    auto kept = tessera::simplify_tile(mesh, mesh.indices, 4, tessera::Seams::keep);
    auto welded = tessera::simplify_tile(mesh, mesh.indices, 4, tessera::Seams::ignore);
    EXPECT_LT(welded.size(), kept.size()) << "the seam no longer holds vertices";
    const auto border = boundary_points(boundary_edges(mesh, mesh.indices));
    for (const auto& p : boundary_points(boundary_edges(mesh, welded))) EXPECT_TRUE(border.count(p)) << "no hole at the seam";
}

TEST(Simplify, MakeLocalIsCompactInFirstUseOrder) {
    const Mesh mesh = grid(4);
    const std::vector<std::uint32_t> tris = {7, 3, 9, 9, 3, 12, 7, 12, 3};
    auto local = tessera::make_local(mesh, tris);
    EXPECT_EQ(local.source_vertex, (std::vector<std::uint32_t>{7, 3, 9, 12}));
    EXPECT_EQ(local.indices, (std::vector<std::uint32_t>{0, 1, 2, 2, 1, 3, 0, 3, 1}));
    ASSERT_EQ(local.positions.size(), 12u);
    for (std::size_t i = 0; i < 4; ++i)
        for (int k = 0; k < 3; ++k) EXPECT_EQ(local.positions[3 * i + k], mesh.positions[3 * local.source_vertex[i] + k]);
}

TEST(Simplify, EmptyInput) {
    const Mesh mesh = grid(2);
    EXPECT_TRUE(tessera::simplify_tile(mesh, {}, 10).empty());
    auto local = tessera::make_local(mesh, {});
    EXPECT_TRUE(local.indices.empty());
    EXPECT_TRUE(local.positions.empty());
}

}  // namespace
