#include "tessera/builder/partition.hpp"

#include <algorithm>
#include <array>
#include <cassert>
#include <cmath>
#include <numeric>
#include <span>

namespace tessera {

namespace {

struct Partitioner {
    const std::vector<float>& centroids;  // 3 per triangle
    std::size_t max_triangles;
    std::vector<TileNode> nodes;

    // Median split of `tris` along the longest axis of their centroid bounds.
    std::array<std::span<std::uint32_t>, 2> split(std::span<std::uint32_t> tris) const {
        float lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
        for (std::uint32_t t : tris)
            for (int k = 0; k < 3; ++k) {
                lo[k] = std::min(lo[k], centroids[3 * std::size_t(t) + k]);
                hi[k] = std::max(hi[k], centroids[3 * std::size_t(t) + k]);
            }
        int axis = 0;
        for (int k = 1; k < 3; ++k)
            if (hi[k] - lo[k] > hi[axis] - lo[axis]) axis = k;
        const std::size_t mid = tris.size() / 2;
        std::nth_element(tris.begin(), tris.begin() + std::ptrdiff_t(mid), tris.end(), [&](std::uint32_t a, std::uint32_t b) {
            return centroids[3 * std::size_t(a) + axis] < centroids[3 * std::size_t(b) + axis];
        });
        return {tris.subspan(0, mid), tris.subspan(mid)};
    }

    int build(std::span<std::uint32_t> tris, const std::string& path, int depth, const std::vector<std::uint32_t>& indices) {
        const int id = int(nodes.size());
        nodes.push_back(TileNode{path, depth, {}, {}});
        if (tris.size() <= max_triangles || depth >= 30) {
            auto& leaf = nodes[std::size_t(id)].indices;
            leaf.reserve(tris.size() * 3);
            std::sort(tris.begin(), tris.end());  // keeps the source order: better vertex locality
            for (std::uint32_t t : tris)
                for (int c = 0; c < 3; ++c) leaf.push_back(indices[3 * std::size_t(t) + c]);
            return id;
        }
        std::vector<std::span<std::uint32_t>> parts;
        for (auto half : split(tris))
            for (auto quarter : split(half))
                if (!quarter.empty()) parts.push_back(quarter);
        for (std::size_t i = 0; i < parts.size(); ++i) {
            int child = build(parts[i], path + char('0' + i), depth + 1, indices);
            nodes[std::size_t(id)].children.push_back(child);
        }
        return id;
    }
};

}  // namespace

std::vector<TileNode> partition_kdtree(const Mesh& mesh, std::size_t max_triangles) {
    assert(max_triangles > 0);
    const std::size_t n = mesh.triangle_count();
    std::vector<float> centroids(3 * n);
    for (std::size_t t = 0; t < n; ++t)
        for (int k = 0; k < 3; ++k) {
            float s = 0;
            for (int c = 0; c < 3; ++c) s += mesh.positions[3 * std::size_t(mesh.indices[3 * t + c]) + k];
            centroids[3 * t + k] = s / 3.0f;
        }
    std::vector<std::uint32_t> order(n);
    std::iota(order.begin(), order.end(), 0u);
    Partitioner p{centroids, max_triangles, {}};
    p.build(order, "", 0, mesh.indices);
    return std::move(p.nodes);
}

}  // namespace tessera
