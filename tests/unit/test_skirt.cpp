// border_edges and open_boundary_vertices against a plain count of edge uses in a std::map, on
// meshes with texture seams (vertices split at one position), holes, degenerate and non-manifold
// triangles and a vertex shared by many triangles.
#include "tessera/builder/skirt.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <map>
#include <random>
#include <tuple>

namespace {

using tessera::BorderEdge;
using tessera::Mesh;

// An n×n grid of quads with a hole of `hole` quads in its middle; every vertex of the right half
// is split in two (a texture seam), its triangles using the copy.
Mesh seamed_grid(int n, int hole) {
    Mesh m;
    const auto id = [n](int x, int y, bool copy) { return std::uint32_t((copy ? (n + 1) * (n + 1) : 0) + y * (n + 1) + x); };
    for (int copy = 0; copy < 2; ++copy)
        for (int y = 0; y <= n; ++y)
            for (int x = 0; x <= n; ++x) m.positions.insert(m.positions.end(), {float(x), float(y), 0.0f});
    for (int y = 0; y < n; ++y)
        for (int x = 0; x < n; ++x) {
            if (std::abs(2 * x + 1 - n) < hole && std::abs(2 * y + 1 - n) < hole) continue;
            const bool copy = 2 * x >= n;
            m.indices.insert(m.indices.end(), {id(x, y, copy), id(x + 1, y, copy), id(x + 1, y + 1, copy)});
            m.indices.insert(m.indices.end(), {id(x, y, copy), id(x + 1, y + 1, copy), id(x, y + 1, copy)});
        }
    return m;
}

// The first vertex at each position.
std::vector<std::uint32_t> reference_weld(const std::vector<float>& positions) {
    std::map<std::array<std::uint32_t, 3>, std::uint32_t> first;
    std::vector<std::uint32_t> weld(positions.size() / 3);
    for (std::size_t v = 0; v < weld.size(); ++v) {
        std::array<std::uint32_t, 3> key;
        std::memcpy(key.data(), &positions[3 * v], 12);
        weld[v] = first.try_emplace(key, std::uint32_t(v)).first->second;
    }
    return weld;
}

// Edges used once, as (a, b, c) of the triangle using them, sorted.
std::vector<std::tuple<std::uint32_t, std::uint32_t, std::uint32_t>> reference_border(const Mesh& m) {
    const auto weld = reference_weld(m.positions);
    std::map<std::pair<std::uint32_t, std::uint32_t>, std::pair<int, std::tuple<std::uint32_t, std::uint32_t, std::uint32_t>>> uses;
    for (std::size_t t = 0; t + 2 < m.indices.size(); t += 3)
        for (int k = 0; k < 3; ++k) {
            const std::uint32_t a = m.indices[t + k], b = m.indices[t + (k + 1) % 3], c = m.indices[t + (k + 2) % 3];
            if (weld[a] == weld[b]) continue;
            auto& u = uses[std::minmax(weld[a], weld[b])];
            if (u.first++ == 0) u.second = {a, b, c};
        }
    std::vector<std::tuple<std::uint32_t, std::uint32_t, std::uint32_t>> out;
    for (const auto& [edge, use] : uses)
        if (use.first == 1) out.push_back(use.second);
    std::sort(out.begin(), out.end());
    return out;
}

std::vector<std::uint8_t> reference_open(const Mesh& m) {
    const auto weld = reference_weld(m.positions);
    std::vector<std::uint8_t> open_welded(m.vertex_count(), 0), open(m.vertex_count(), 0);
    for (const auto& [a, b, c] : reference_border(m)) open_welded[weld[a]] = open_welded[weld[b]] = 1;
    for (std::size_t v = 0; v < open.size(); ++v) open[v] = open_welded[weld[v]];
    return open;
}

void expect_like_reference(const Mesh& m) {
    const auto border = tessera::border_edges(m.positions, m.indices);
    std::vector<std::tuple<std::uint32_t, std::uint32_t, std::uint32_t>> got;
    for (const BorderEdge& e : border) got.emplace_back(e.a, e.b, e.c);
    EXPECT_EQ(got, reference_border(m));
    EXPECT_EQ(tessera::open_boundary_vertices(m), reference_open(m));
}

TEST(Skirt, BorderOfASeamedGridWithAHole) {
    const Mesh m = seamed_grid(12, 4);
    const auto border = tessera::border_edges(m.positions, m.indices);
    EXPECT_EQ(border.size(), std::size_t(4 * 12 + 4 * 4)) << "outer border and the hole's, not the seam";
    expect_like_reference(m);
}

TEST(Skirt, DegenerateNonManifoldAndManyTrianglesAtOneVertex) {
    Mesh m = seamed_grid(6, 0);
    const auto centre = std::uint32_t(m.vertex_count());
    m.positions.insert(m.positions.end(), {3.0f, 3.0f, 5.0f});
    // A fan of 40 triangles around one vertex: its edge bucket is longer than the pairwise scan's.
    for (std::uint32_t i = 0; i < 40; ++i) {
        const auto a = std::uint32_t(m.vertex_count());
        m.positions.insert(m.positions.end(), {3.0f + std::cos(0.157f * float(i)), 3.0f + std::sin(0.157f * float(i)), 5.0f});
        m.indices.insert(m.indices.end(), {centre, a, i + 1 < 40 ? a + 1 : a - 39});
    }
    m.positions.insert(m.positions.end(), {3.0f + std::cos(6.28f), 3.0f, 5.0f});
    // A fin on an inner edge of the grid (three triangles on one edge), a triangle with two
    // corners at one position (welded: one real edge, used twice) and a triangle repeated.
    m.indices.insert(m.indices.end(), {8, 9, centre});
    m.indices.insert(m.indices.end(), {8, 8 + 49, 20});
    m.indices.insert(m.indices.end(), {centre + 1, centre + 2, centre});
    m.indices.insert(m.indices.end(), {0, 1});  // a partial triangle at the end is not read
    expect_like_reference(m);
}

TEST(Skirt, RandomSoups) {
    std::mt19937 rng(7);
    for (int round = 0; round < 20; ++round) {
        Mesh m;
        const int nv = 5 + int(rng() % 60);
        for (int v = 0; v < nv; ++v)  // few distinct positions: many vertices share one
            m.positions.insert(m.positions.end(), {float(rng() % 6), float(rng() % 3), 0.0f});
        const int nt = 1 + int(rng() % 200);
        for (int i = 0; i < 3 * nt; ++i) m.indices.push_back(std::uint32_t(rng() % std::uint32_t(nv)));
        expect_like_reference(m);
    }
}

TEST(Skirt, EmptyMesh) {
    EXPECT_TRUE(tessera::border_edges({}, {}).empty());
    EXPECT_TRUE(tessera::open_boundary_vertices(Mesh{}).empty());
}

}  // namespace

// A flange is 3 × the tile's error long, but never longer than a share of the tile itself: a
// runaway error must not make the flange (and so the tile's box) many times the tile's size.
TEST(Skirt, FlangesStayWithinAShareOfTheTile) {
    const Mesh grid = seamed_grid(64, 0);  // 1 m edges
    const auto flange_reach = [&](double error) {
        tessera::TileContent content;
        content.positions = grid.positions;
        content.indices = grid.indices;
        std::vector<std::uint32_t> source(content.positions.size() / 3);
        for (std::size_t i = 0; i < source.size(); ++i) source[i] = std::uint32_t(i);
        EXPECT_GT(tessera::add_skirts(content, source, {}, error), 0u);
        double reach = 0;  // farthest any vertex lies outside the 64 × 64 square
        for (std::size_t v = 0; v < content.positions.size() / 3; ++v)
            for (int k = 0; k < 3; ++k) {
                const double p = content.positions[3 * v + std::size_t(k)], lo = 0, hi = k < 2 ? 64 : 0;
                reach = std::max({reach, lo - p, p - hi});
            }
        return reach;
    };
    const double diagonal = std::sqrt(2.0 * 64 * 64);
    const double short_reach = flange_reach(1.0);  // 3 × the error, dipping at 30°: within the share
    EXPECT_GT(short_reach, 2.5);
    EXPECT_LE(short_reach, 3.0 + 1e-6);
    EXPECT_LE(flange_reach(100.0), tessera::kSkirtMaxShare * diagonal + 1e-6);
    EXPECT_GT(flange_reach(100.0), 0.5 * tessera::kSkirtMaxShare * diagonal);
}
