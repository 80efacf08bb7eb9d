// A triangle list's undirected edges, grouped by their lower end: borders (skirts), the model's
// open boundary, and the edge neighbours that distance queries walk across.
#pragma once

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <span>
#include <stdexcept>
#include <utility>
#include <vector>

#include "tessera/large_buffer.hpp"

namespace tessera {

// The undirected edges of `indices` over `vertices` vertices (through `weld`, when given: vertex
// → its welded representative), grouped by their lower end: a counting sort, linear where
// sorting 64-bit edge keys cost n log n. Entry i of the bucket of vertex u is a half-edge
// (u, other[i]) or (other[i], u), `corner[i]` the corner it leaves (3 t + k: triangle t, from
// corner k to corner k + 1). Half-edges between equal (welded-equal) ends are left out.
struct EdgeBuckets {
    std::vector<std::uint32_t> first;  // per vertex, and one past the last: where its bucket starts
    std::vector<std::uint32_t> other;  // the edge's higher end
    std::vector<std::uint32_t> corner;

    EdgeBuckets(std::size_t vertices, std::span<const std::uint32_t> indices, bool corners,
                std::span<const std::uint32_t> weld = {}) {
        if (indices.size() > std::numeric_limits<std::uint32_t>::max())
            throw std::length_error("edge buckets: more than 4 billion corners");
        const std::size_t triangles = indices.size() / 3;
        const auto vertex = [&](std::uint32_t v) { return weld.empty() ? v : weld[v]; };
        const auto ends = [&](std::size_t t, int k) {
            const std::uint32_t a = vertex(indices[3 * t + k]), b = vertex(indices[3 * t + (k + 1) % 3]);
            return std::pair(std::min(a, b), std::max(a, b));
        };
        // Counts, summed into where each bucket ends; then filled from its end back to its start.
        reserve_huge(first, vertices + 1);
        first.assign(vertices + 1, 0);
        for (std::size_t t = 0; t < triangles; ++t)
            for (int k = 0; k < 3; ++k)
                if (const auto [lo, hi] = ends(t, k); lo != hi) ++first[lo];
        for (std::size_t v = 1; v < first.size(); ++v) first[v] += first[v - 1];
        reserve_huge(other, first.back());
        other.resize(first.back());
        if (corners) {
            reserve_huge(corner, first.back());
            corner.resize(first.back());
        }
        for (std::size_t t = 0; t < triangles; ++t)
            for (int k = 0; k < 3; ++k)
                if (const auto [lo, hi] = ends(t, k); lo != hi) {
                    const std::uint32_t at = --first[lo];
                    other[at] = hi;
                    if (corners) corner[at] = std::uint32_t(3 * t + std::size_t(k));
                }
    }

    // Calls fn(lower end, entry, second entry, count) once for every undirected edge: its first
    // entry, another one when `count` (the half-edges using it) is at least 2, else `entry`.
    template <class Fn>
    void for_each_edge(Fn&& fn) const {
        std::vector<std::pair<std::uint32_t, std::size_t>> large;  // a bucket too long to compare pairwise
        for (std::size_t u = 0; u + 1 < first.size(); ++u) {
            const std::size_t b = first[u], e = first[u + 1];
            if (e - b <= 16) {
                for (std::size_t i = b; i < e; ++i) {
                    std::size_t count = 1, second = i;
                    bool earlier = false;
                    for (std::size_t j = b; j < e && !earlier; ++j) {
                        if (j == i || other[j] != other[i]) continue;
                        earlier = j < i;
                        if (count++ == 1) second = j;
                    }
                    if (!earlier) fn(std::uint32_t(u), i, second, count);
                }
                continue;
            }
            large.clear();
            for (std::size_t i = b; i < e; ++i) large.emplace_back(other[i], i);
            std::sort(large.begin(), large.end());
            for (std::size_t i = 0; i < large.size();) {
                std::size_t j = i + 1;
                while (j < large.size() && large[j].first == large[i].first) ++j;
                fn(std::uint32_t(u), large[i].second, large[j - i > 1 ? i + 1 : i].second, j - i);
                i = j;
            }
        }
    }

    // Calls fn(lower end, entry) for every edge used by one half-edge only.
    template <class Fn>
    void for_each_single(Fn&& fn) const {
        for_each_edge([&](std::uint32_t u, std::size_t i, std::size_t, std::size_t count) {
            if (count == 1) fn(u, i);
        });
    }
};

}  // namespace tessera
