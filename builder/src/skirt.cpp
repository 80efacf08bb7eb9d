#include "tessera/builder/skirt.hpp"
#include "tessera/builder/simplify.hpp"
#include "tessera/edge_buckets.hpp"
#include "tessera/large_buffer.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <stdexcept>
#include <unordered_map>
#include <utility>

#include <Eigen/Geometry>

namespace tessera {

std::vector<BorderEdge> border_edges(std::span<const float> positions, std::span<const std::uint32_t> indices) {
    return border_edges_welded(weld_by_position(positions), indices);
}

std::vector<BorderEdge> border_edges_welded(std::span<const std::uint32_t> weld, std::span<const std::uint32_t> indices) {
    const EdgeBuckets edges(weld.size(), indices.first(indices.size() / 3 * 3), true, weld);
    std::vector<BorderEdge> out;
    edges.for_each_single([&](std::uint32_t, std::size_t i) {
        const std::size_t t = edges.corner[i] / 3, k = edges.corner[i] % 3;
        out.push_back({indices[3 * t + k], indices[3 * t + (k + 1) % 3], indices[3 * t + (k + 2) % 3]});
    });
    // Deterministic output, whatever the grouping.
    std::sort(out.begin(), out.end(), [](const BorderEdge& x, const BorderEdge& y) {
        return std::tie(x.a, x.b, x.c) < std::tie(y.a, y.b, y.c);
    });
    return out;
}

std::vector<std::uint8_t> open_boundary_vertices(const Mesh& mesh) {
    const std::vector<std::uint32_t> weld = weld_by_position(mesh.positions);
    const EdgeBuckets edges(weld.size(), std::span(mesh.indices).first(mesh.indices.size() / 3 * 3), false, weld);
    std::vector<std::uint8_t> open_welded;
    reserve_huge(open_welded, mesh.vertex_count());
    open_welded.assign(mesh.vertex_count(), 0);
    edges.for_each_single([&](std::uint32_t u, std::size_t i) { open_welded[u] = open_welded[edges.other[i]] = 1; });
    std::vector<std::uint8_t> open;
    reserve_huge(open, mesh.vertex_count());
    for (std::uint32_t w : weld) open.push_back(open_welded[w]);
    return open;
}

std::size_t add_skirts(TileContent& content, std::span<const std::uint32_t> source_vertex,
                       std::span<const std::uint8_t> open_boundary, double tile_error) {
    const std::size_t nv = content.positions.size() / 3;
    if (source_vertex.size() != nv) throw std::invalid_argument("add_skirts: source_vertex does not match the content");
    if (content.indices.empty()) return 0;
    const std::vector<std::uint32_t> weld = weld_by_position(content.positions);
    std::vector<BorderEdge> border = border_edges_welded(weld, content.indices);
    if (!open_boundary.empty())
        std::erase_if(border, [&](const BorderEdge& e) {
            return open_boundary[source_vertex[e.a]] && open_boundary[source_vertex[e.b]];
        });
    if (border.empty()) return 0;

    auto at = [&](std::uint32_t v) {
        return Eigen::Vector3d(content.positions[3 * v], content.positions[3 * v + 1], content.positions[3 * v + 2]);
    };
    double border_length = 0;
    for (const BorderEdge& e : border) border_length += (at(e.b) - at(e.a)).norm();
    // Never longer than a fixed share of the tile's own extent: a flange hides cracks of a few
    // times the error, and one as long as the tile would only grow its bounding volume.
    Eigen::Vector3d lo = at(0), hi = at(0);
    for (std::size_t v = 1; v < nv; ++v) lo = lo.cwiseMin(at(std::uint32_t(v))), hi = hi.cwiseMax(at(std::uint32_t(v)));
    const double length = std::min(std::max(3 * tile_error, border_length / double(border.size())), kSkirtMaxShare * (hi - lo).norm());
    // Front-face normals (area-weighted) and outward directions, accumulated on welded vertices.
    std::unordered_map<std::uint32_t, std::pair<Eigen::Vector3d, Eigen::Vector3d>> frame;  // welded → (normal, outward)
    for (const BorderEdge& e : border) {
        frame.try_emplace(weld[e.a], Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero());
        frame.try_emplace(weld[e.b], Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero());
    }
    for (std::size_t t = 0; t + 2 < content.indices.size(); t += 3) {
        const std::uint32_t i0 = content.indices[t], i1 = content.indices[t + 1], i2 = content.indices[t + 2];
        const Eigen::Vector3d n = (at(i1) - at(i0)).cross(at(i2) - at(i0));
        for (std::uint32_t i : {i0, i1, i2})
            if (auto it = frame.find(weld[i]); it != frame.end()) it->second.first += n;
    }
    for (const BorderEdge& e : border) {
        const Eigen::Vector3d a = at(e.a), b = at(e.b), c = at(e.c);
        const Eigen::Vector3d along = (b - a).normalized();
        Eigen::Vector3d out = (a - c) - along * along.dot(a - c);  // away from the triangle, across the edge
        if (out.squaredNorm() == 0) continue;
        out.normalize();
        frame[weld[e.a]].second += out;
        frame[weld[e.b]].second += out;
    }
    const double cos_dip = std::cos(M_PI / 6), sin_dip = std::sin(M_PI / 6);
    std::unordered_map<std::uint32_t, std::uint32_t> skirt_vertex;  // content vertex → its flange vertex
    auto flange = [&](std::uint32_t v) {
        auto [it, inserted] = skirt_vertex.try_emplace(v, std::uint32_t(content.positions.size() / 3));
        if (!inserted) return it->second;
        const auto& [normal_sum, outward_sum] = frame[weld[v]];
        const Eigen::Vector3d n = normal_sum.squaredNorm() > 0 ? normal_sum.normalized() : Eigen::Vector3d::Zero();
        Eigen::Vector3d o = outward_sum - n * n.dot(outward_sum);
        o = o.squaredNorm() > 0 ? o.normalized() : Eigen::Vector3d::Zero();
        const Eigen::Vector3d p = at(v) + length * (o * cos_dip - n * sin_dip);
        for (int k = 0; k < 3; ++k) content.positions.push_back(float(p[k]));
        if (!content.uvs.empty()) content.uvs.insert(content.uvs.end(), {content.uvs[2 * v], content.uvs[2 * v + 1]});
        if (!content.colors.empty())
            for (int k = 0; k < 4; ++k) content.colors.push_back(content.colors[4 * v + k]);
        return it->second;
    };
    for (const BorderEdge& e : border) {
        // The flange continues the surface across the edge, so its front faces up and outwards:
        // the edge is walked b → a, as the neighbour's triangle would.
        const std::uint32_t fa = flange(e.a), fb = flange(e.b);
        content.indices.insert(content.indices.end(), {e.b, e.a, fa, e.b, fa, fb});
    }
    return 2 * border.size();
}

}  // namespace tessera
