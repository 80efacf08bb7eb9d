#include "tessera/server/surface_measure.hpp"

#include "tessera/readers.hpp"
#include "tessera/server/tile_index.hpp"
#include "tessera/server/work_deadline.hpp"

#include <Eigen/Dense>
#include <boost/geometry.hpp>
#include <boost/geometry/geometries/point_xy.hpp>
#include <boost/geometry/geometries/polygon.hpp>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <stdexcept>

namespace tessera::server {
namespace {

namespace bg = boost::geometry;
using P2 = bg::model::d2::point_xy<double>;
using Polygon2 = bg::model::polygon<P2>;
using MultiPolygon2 = bg::model::multi_polygon<Polygon2>;
using Eigen::Vector3d;
using nlohmann::json;

void collect(const json& node, const Eigen::Matrix4d& parent, const std::filesystem::path& dir, const Box3& query,
             SurfacePatch& out, bool root) {
    // The root transform places the tileset in ECEF; the annotation frame is below it.
    const Eigen::Matrix4d m = root ? parent : Eigen::Matrix4d(parent * node_transform(node));
    if (node.contains("boundingVolume"))
        if (auto volume = bounding_region(node["boundingVolume"], m); volume && !overlaps(bounds(*volume), query)) return;
    const bool leaf = !node.contains("children") || node["children"].empty();
    if (!leaf) {
        for (const auto& child : node["children"]) collect(child, m, dir, query, out, false);
        return;
    }
    if (!node.contains("content") || !node["content"].contains("uri")) return;
    const auto uri = node["content"]["uri"].get<std::string>();
    const auto ext = std::filesystem::path(uri).extension();
    if (ext != ".glb" && ext != ".gltf") return;  // external tilesets are not followed
    check_work_deadline();
    const auto mesh = tessera::read_gltf(dir / uri);
    const auto base = static_cast<std::uint32_t>(out.positions.size() / 3);
    for (std::size_t v = 0; v < mesh.vertex_count(); ++v) {
        const Eigen::Vector4d p{mesh.positions[3 * v] + mesh.origin[0], mesh.positions[3 * v + 1] + mesh.origin[1],
                                mesh.positions[3 * v + 2] + mesh.origin[2], 1.0};
        const Eigen::Vector4d q = m * p;
        out.positions.insert(out.positions.end(), {q.x(), q.y(), q.z()});
    }
    for (auto i : mesh.indices) out.indices.push_back(base + i);
    ++out.tiles;
    if (out.indices.size() / 3 > kMaxSurfaceTriangles)
        throw MeasureTooLarge("the geometry spans more than " + std::to_string(kMaxSurfaceTriangles) +
                              " triangles of full-resolution surface; draw it in smaller parts");
}

Vector3d vec(const Point3& p) { return {p[0], p[1], p[2]}; }

Vector3d vertex(const SurfacePatch& s, std::uint32_t i) {
    return {s.positions[3 * i], s.positions[3 * i + 1], s.positions[3 * i + 2]};
}

// Closest point on triangle abc to p (Ericson, Real-Time Collision Detection 5.1.5).
Vector3d closest_on_triangle(const Vector3d& p, const Vector3d& a, const Vector3d& b, const Vector3d& c) {
    const Vector3d ab = b - a, ac = c - a, ap = p - a;
    const double d1 = ab.dot(ap), d2 = ac.dot(ap);
    if (d1 <= 0 && d2 <= 0) return a;
    const Vector3d bp = p - b;
    const double d3 = ab.dot(bp), d4 = ac.dot(bp);
    if (d3 >= 0 && d4 <= d3) return b;
    const double vc = d1 * d4 - d3 * d2;
    if (vc <= 0 && d1 >= 0 && d3 <= 0) return a + ab * (d1 / (d1 - d3));
    const Vector3d cp = p - c;
    const double d5 = ab.dot(cp), d6 = ac.dot(cp);
    if (d6 >= 0 && d5 <= d6) return c;
    const double vb = d5 * d2 - d1 * d6;
    if (vb <= 0 && d2 >= 0 && d6 <= 0) return a + ac * (d2 / (d2 - d6));
    const double va = d3 * d6 - d5 * d4;
    if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    const double denom = 1.0 / (va + vb + vc);
    return a + ab * (vb * denom) + ac * (vc * denom);
}

// Closest surface points among some triangles of a patch: a bounding volume hierarchy (median
// splits on the longest axis, leaves of up to 8 triangles) searched nearest box first.
class TriangleTree {
public:
    // `triangles`: offsets into s.indices of the triangles' first index.
    TriangleTree(const SurfacePatch& s, std::vector<std::uint32_t> triangles) : s_(s), triangles_(std::move(triangles)) {
        centroids_.reserve(triangles_.size());
        for (auto t : triangles_) centroids_.push_back((corner(t, 0) + corner(t, 1) + corner(t, 2)) / 3);
        order_.resize(triangles_.size());
        for (std::uint32_t i = 0; i < order_.size(); ++i) order_[i] = i;
        if (!order_.empty()) build(0, static_cast<std::uint32_t>(order_.size()));
    }

    // The closest point to p on the triangles within `radius` of it, else p itself; `tests`
    // counts the triangles looked at.
    Vector3d closest(const Vector3d& p, double radius, std::size_t& tests) const {
        Vector3d best = p;
        double best_d2 = radius * radius;
        std::vector<std::uint32_t> stack{0};
        while (!stack.empty() && !nodes_.empty()) {
            const Node& n = nodes_[stack.back()];
            stack.pop_back();
            if (box_distance2(n, p) >= best_d2) continue;
            if (n.left == 0) {
                for (auto i = n.begin; i < n.end; ++i) {
                    const auto t = triangles_[order_[i]];
                    const Vector3d q = closest_on_triangle(p, corner(t, 0), corner(t, 1), corner(t, 2));
                    if (const double d2 = (q - p).squaredNorm(); d2 < best_d2) {
                        best_d2 = d2;
                        best = q;
                    }
                }
                tests += n.end - n.begin;
                continue;
            }
            const bool left_first = box_distance2(nodes_[n.left], p) <= box_distance2(nodes_[n.right], p);
            stack.push_back(left_first ? n.right : n.left);
            stack.push_back(left_first ? n.left : n.right);
        }
        return best;
    }

private:
    struct Node {
        Vector3d lo, hi;
        std::uint32_t begin = 0, end = 0, left = 0, right = 0;  // a leaf when left == 0 (the root is no child)
    };

    Vector3d corner(std::uint32_t t, int k) const { return vertex(s_, s_.indices[t + k]); }

    static double box_distance2(const Node& n, const Vector3d& p) {
        return (p.cwiseMax(n.lo).cwiseMin(n.hi) - p).squaredNorm();
    }

    std::uint32_t build(std::uint32_t begin, std::uint32_t end) {
        Node node;
        node.lo = Vector3d::Constant(HUGE_VAL);
        node.hi = Vector3d::Constant(-HUGE_VAL);
        Vector3d clo = node.lo, chi = node.hi;
        for (auto i = begin; i < end; ++i) {
            const auto t = triangles_[order_[i]];
            for (int k = 0; k < 3; ++k) {
                node.lo = node.lo.cwiseMin(corner(t, k));
                node.hi = node.hi.cwiseMax(corner(t, k));
            }
            clo = clo.cwiseMin(centroids_[order_[i]]);
            chi = chi.cwiseMax(centroids_[order_[i]]);
        }
        node.begin = begin;
        node.end = end;
        const auto index = static_cast<std::uint32_t>(nodes_.size());
        nodes_.push_back(node);
        if (end - begin <= 8) return index;
        int axis = 0;
        (chi - clo).maxCoeff(&axis);
        const auto mid = begin + (end - begin) / 2;
        std::nth_element(order_.begin() + begin, order_.begin() + mid, order_.begin() + end,
                         [&](std::uint32_t a, std::uint32_t b) { return centroids_[a][axis] < centroids_[b][axis]; });
        const auto left = build(begin, mid);
        const auto right = build(mid, end);
        nodes_[index].left = left;
        nodes_[index].right = right;
        return index;
    }

    const SurfacePatch& s_;
    std::vector<std::uint32_t> triangles_, order_;
    std::vector<Vector3d> centroids_;
    std::vector<Node> nodes_;
};

std::optional<SurfaceMeasurement> drape_polygon(const Geometry& g, const SurfacePatch& s) {
    // The polygon's plane: Newell normal and centroid of the outer ring.
    const auto& outer = g.parts[0];
    Vector3d n = Vector3d::Zero(), centroid = Vector3d::Zero();
    for (std::size_t i = 0; i + 1 < outer.size(); ++i) {
        const Vector3d a = vec(outer[i]), b = vec(outer[i + 1]);
        n += a.cross(b);
        centroid += a;
    }
    centroid /= static_cast<double>(outer.size() - 1);
    if (n.norm() == 0) return std::nullopt;
    n.normalize();
    const Vector3d u = (std::abs(n.x()) < 0.9 ? Vector3d::UnitX() : Vector3d::UnitY()).cross(n).normalized();
    const Vector3d v = n.cross(u);
    auto to2d = [&](const Vector3d& p) { return P2((p - centroid).dot(u), (p - centroid).dot(v)); };

    Polygon2 region;
    double deviation = 0, extent = 0;
    for (std::size_t r = 0; r < g.parts.size(); ++r) {
        auto& ring = r == 0 ? region.outer() : (region.inners().emplace_back(), region.inners().back());
        for (const auto& p : g.parts[r]) {
            const Vector3d q = vec(p);
            ring.push_back(to2d(q));
            deviation = std::max(deviation, std::abs((q - centroid).dot(n)));
            extent = std::max(extent, (q - centroid).norm());
        }
    }
    bg::correct(region);
    // Surface within a slab around the plane: twice the polygon's own relief plus half its radius
    // (enough for a 40° spherical cap; a wall thinner than that would be counted on both faces).
    const double slab = 2 * deviation + 0.5 * extent;
    bg::model::box<P2> region_box;
    bg::envelope(region, region_box);

    std::size_t ring_points = 0, tests = 0;
    for (const auto& ring : g.parts) ring_points += ring.size();
    SurfaceMeasurement m;
    for (std::size_t t = 0; t + 2 < s.indices.size(); t += 3) {
        if (t % 3072 == 0) check_work_deadline();
        const Vector3d a = vertex(s, s.indices[t]), b = vertex(s, s.indices[t + 1]), c = vertex(s, s.indices[t + 2]);
        const double da = (a - centroid).dot(n), db = (b - centroid).dot(n), dc = (c - centroid).dot(n);
        if (std::min({std::abs(da), std::abs(db), std::abs(dc)}) > slab) continue;
        const Vector3d cross = (b - a).cross(c - a);
        const double area3 = 0.5 * cross.norm();
        if (area3 == 0) continue;
        const double cosine = std::abs(cross.normalized().dot(n));
        if (cosine < 1e-3) continue;  // edge-on to the plane: no extent inside the prism
        Polygon2 tri;
        tri.outer() = {to2d(a), to2d(b), to2d(c), to2d(a)};
        bg::correct(tri);
        bg::model::box<P2> tri_box;
        bg::envelope(tri, tri_box);
        if (bg::disjoint(tri_box, region_box)) continue;
        // Clipping a triangle to the region walks the region's rings.
        if ((tests += ring_points) > kMaxPolygonTests)
            throw MeasureTooLarge("draping this polygon would take more than " + std::to_string(kMaxPolygonTests) +
                                  " triangle-by-vertex tests: draw it with fewer points or in smaller parts");
        double inside = 0;
        if (bg::within(tri, region)) {
            inside = bg::area(tri);
        } else {
            MultiPolygon2 clipped;
            bg::intersection(tri, region, clipped);
            inside = bg::area(clipped);
        }
        if (inside <= 0) continue;
        m.area += inside / cosine;  // a planar piece's area scales by 1/cos under projection
        ++m.triangles;
    }
    if (m.triangles == 0) return std::nullopt;
    return m;
}

std::optional<SurfaceMeasurement> drape_line(const Geometry& g, const SurfacePatch& s) {
    const auto& pts = g.parts[0];
    const Box3 box = bounding_box(g);
    double diag = std::hypot(box.max[0] - box.min[0], box.max[1] - box.min[1], box.max[2] - box.min[2]);
    // Candidate triangles near the line; samples every half mean edge length.
    const double margin = 0.1 * diag + 1e-6;
    std::vector<std::uint32_t> near;
    double edges = 0;
    for (std::size_t t = 0; t + 2 < s.indices.size(); t += 3) {
        bool in = true;
        for (int k = 0; k < 3 && in; ++k) {
            double lo = HUGE_VAL, hi = -HUGE_VAL;
            for (int j = 0; j < 3; ++j) {
                const double x = s.positions[3 * s.indices[t + j] + k];
                lo = std::min(lo, x);
                hi = std::max(hi, x);
            }
            in = hi >= box.min[k] - margin && lo <= box.max[k] + margin;
        }
        if (!in) continue;
        near.push_back(static_cast<std::uint32_t>(t));
        edges += (vertex(s, s.indices[t]) - vertex(s, s.indices[t + 1])).norm();
    }
    if (near.empty()) return std::nullopt;
    const double mean_edge = edges / static_cast<double>(near.size());
    const double step = std::max(0.5 * mean_edge, vertex_length(g) / 20000.0);
    const TriangleTree tree(s, near);
    // A sample snaps to the surface within the candidates' margin (and a few triangles more);
    // one farther off, over a hollow, stays where it is.
    const double radius = margin + 4 * mean_edge;
    std::size_t tests = 0;
    auto snap = [&](const Vector3d& p) {
        check_work_deadline();
        const Vector3d q = tree.closest(p, radius, tests);
        if (tests > kMaxLineTests)
            throw MeasureTooLarge("draping this line would take more than " + std::to_string(kMaxLineTests) +
                                  " closest-point tests: draw it with fewer points or in smaller parts");
        return q;
    };
    SurfaceMeasurement m;
    m.triangles = near.size();
    Vector3d previous = snap(vec(pts[0]));
    for (std::size_t i = 0; i + 1 < pts.size(); ++i) {
        const Vector3d a = vec(pts[i]), b = vec(pts[i + 1]);
        const auto steps = std::max<std::size_t>(1, static_cast<std::size_t>(std::ceil((b - a).norm() / step)));
        for (std::size_t k = 1; k <= steps; ++k) {
            const Vector3d on = snap(a + (b - a) * (static_cast<double>(k) / static_cast<double>(steps)));
            m.length += (on - previous).norm();
            previous = on;
        }
    }
    return m;
}

}  // namespace

SurfacePatch load_leaf_surface(const std::filesystem::path& tileset_json, const Box3& box, double margin) {
    std::ifstream in(tileset_json);
    if (!in) throw std::runtime_error("cannot read " + tileset_json.string());
    json tileset;
    try {
        in >> tileset;
    } catch (const json::parse_error& e) {
        throw std::runtime_error(tileset_json.string() + " is not valid JSON: " + e.what());
    }
    SurfacePatch out;
    if (!tileset.contains("root") || !tileset["root"].is_object()) return out;
    Box3 query = box;
    for (int k = 0; k < 3; ++k) {
        query.min[k] -= margin;
        query.max[k] += margin;
    }
    collect(tileset["root"], Eigen::Matrix4d::Identity(), tileset_json.parent_path(), query, out, true);
    return out;
}

FarthestVertex farthest_vertex(const Geometry& geometry, const SurfacePatch& surface) {
    FarthestVertex out;
    out.distance = -1;
    std::vector<std::uint32_t> all;
    all.reserve(surface.indices.size() / 3);
    for (std::size_t t = 0; t + 2 < surface.indices.size(); t += 3) all.push_back(static_cast<std::uint32_t>(t));
    const TriangleTree tree(surface, std::move(all));
    std::size_t index = 0, tests = 0;
    for (const auto& ring : geometry.parts)
        for (const auto& p : ring) {
            if (index % 1024 == 0) check_work_deadline();
            const Vector3d v = vec(p);
            const double d = surface.indices.empty() ? HUGE_VAL : (tree.closest(v, HUGE_VAL, tests) - v).norm();
            if (d > out.distance) out = {index, p, d};
            ++index;
        }
    return out;
}

std::optional<SurfaceMeasurement> measure_on_surface(const Geometry& geometry, const SurfacePatch& surface) {
    if (surface.indices.empty()) return std::nullopt;
    switch (geometry.kind) {
        case Geometry::Kind::polygon: return drape_polygon(geometry, surface);
        case Geometry::Kind::line: return drape_line(geometry, surface);
        case Geometry::Kind::point: return std::nullopt;
    }
    return std::nullopt;
}

}  // namespace tessera::server
