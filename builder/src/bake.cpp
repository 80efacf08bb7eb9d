#include "tessera/builder/bake.hpp"

#include <algorithm>
#include <cmath>
#include <memory>
#include <numeric>
#include <stdexcept>
#include <unordered_map>

#include <Eigen/Geometry>
#include <tbb/parallel_for.h>

#include "tessera/builder/simplify.hpp"
#include "tessera/surface_distance.hpp"

namespace tessera {

namespace {

using Vec3 = Eigen::Vector3d;

struct ChartLayout {
    Vec3 normal = Vec3::UnitZ(), t1 = Vec3::UnitX(), t2 = Vec3::UnitY();
    double min1 = INFINITY, min2 = INFINITY, max1 = -INFINITY, max2 = -INFINITY;
    int w = 0, h = 0, ax = 0, ay = 0;
    std::vector<std::uint32_t> faces;
};

// Convex hull of 2D points (Andrew's monotone chain), counter-clockwise, no repeated point.
void convex_hull(std::vector<Eigen::Vector2d>& points, std::vector<Eigen::Vector2d>& hull) {
    std::sort(points.begin(), points.end(), [](const auto& a, const auto& b) { return a.x() < b.x() || (a.x() == b.x() && a.y() < b.y()); });
    points.erase(std::unique(points.begin(), points.end()), points.end());
    hull.clear();
    if (points.size() < 3) {
        hull = points;
        return;
    }
    auto cross = [](const Eigen::Vector2d& o, const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
        return (a.x() - o.x()) * (b.y() - o.y()) - (a.y() - o.y()) * (b.x() - o.x());
    };
    hull.resize(2 * points.size());
    std::size_t k = 0;
    for (std::size_t i = 0; i < points.size(); ++i) {
        while (k >= 2 && cross(hull[k - 2], hull[k - 1], points[i]) <= 0) --k;
        hull[k++] = points[i];
    }
    for (std::size_t i = points.size() - 1, lower = k + 1; i-- > 0;) {
        while (k >= lower && cross(hull[k - 2], hull[k - 1], points[i]) <= 0) --k;
        hull[k++] = points[i];
    }
    hull.resize(k - 1);
}

// Region growing leaves two kinds of charts that cost more atlas than they hold: tiny ones (a
// fold of the simplified surface, a face or two turned away from everything around them) and
// thin ones (strips a few texels wide along a crease), each with its own gutter and seams; an
// inner atlas was a mosaic of them (on the 1 M demo cave 450–780 charts per level-1 tile, 90 %
// of them single faces, 75–180° off every neighbour). Smallest first, each joins the neighbour
// it shares the most border with: a tiny chart (under `tiny` m²: a few texels) whatever its
// normal (folded back, it takes the texels of the surface beside it, a texel or two away), a
// thin one (twice its area over its perimeter, a strip's width, under `thin` m) if every face
// of it lies within `merge_degrees` of that neighbour's normal. The neighbour's normal stays
// the projection's, so its own faces keep their cone. A chart that took others in moves with them.
template <class EdgeFaces, class Key>
void merge_small_charts(std::span<const float> positions, std::span<const std::uint32_t> indices,
                        const std::vector<Vec3>& normal, const std::vector<double>& area, const EdgeFaces& edge_faces,
                        const Key& key, double merge_degrees, double thin, double tiny, std::vector<ChartLayout>& charts,
                        std::vector<std::uint32_t>& face_chart) {
    constexpr std::uint32_t none = ~0u;
    const std::size_t nc = charts.size();
    auto at = [&](std::uint32_t v) { return Vec3(positions[3 * v], positions[3 * v + 1], positions[3 * v + 2]); };
    std::vector<double> chart_area(nc, 0), perimeter(nc, 0);
    for (std::size_t c = 0; c < nc; ++c)
        for (std::uint32_t f : charts[c].faces) chart_area[c] += area[f];
    // Shared border length per pair of charts, and each chart's perimeter (open edges included).
    std::vector<std::vector<std::pair<std::uint32_t, double>>> shared(nc);
    for (const auto& [k, pair] : edge_faces) {
        const std::uint32_t f = pair[0], g = pair[1];
        const std::uint32_t cf = face_chart[f], cg = g == none ? none : face_chart[g];
        if (cf == cg) continue;
        // The edge's length: find its corners in face f.
        double length = 0;
        for (int e = 0; e < 3; ++e) {
            const std::uint32_t a = indices[3 * f + e], b = indices[3 * f + (e + 1) % 3];
            if (key(a, b) == k) { length = (at(a) - at(b)).norm(); break; }
        }
        perimeter[cf] += length;
        if (cg == none) continue;
        perimeter[cg] += length;
        shared[cf].push_back({cg, length});
        shared[cg].push_back({cf, length});
    }
    std::vector<std::uint32_t> parent(nc);
    std::iota(parent.begin(), parent.end(), 0u);
    auto find = [&](std::uint32_t c) {
        while (parent[c] != c) c = parent[c] = parent[parent[c]];
        return c;
    };
    std::vector<std::vector<std::uint32_t>> members(nc);
    for (std::uint32_t c = 0; c < nc; ++c) members[c].assign(1, c);
    std::vector<std::uint32_t> order(nc);
    std::iota(order.begin(), order.end(), 0u);
    std::stable_sort(order.begin(), order.end(), [&](std::uint32_t a, std::uint32_t b) { return chart_area[a] < chart_area[b]; });
    const double min_dot = std::cos(merge_degrees * M_PI / 180);
    std::unordered_map<std::uint32_t, double> border;
    std::vector<std::pair<double, std::uint32_t>> candidates;
    for (std::uint32_t s : order) {
        if (find(s) != s) continue;
        const bool is_tiny = chart_area[s] < tiny;
        if (!is_tiny && !(2 * chart_area[s] < thin * perimeter[s])) continue;
        border.clear();
        for (std::uint32_t m : members[s])
            for (const auto& [n, length] : shared[m]) {
                const std::uint32_t r = find(n);
                if (r != s) border[r] += length;
            }
        candidates.clear();
        for (const auto& [r, length] : border) candidates.push_back({length, r});
        std::sort(candidates.begin(), candidates.end(), [](const auto& a, const auto& b) { return a.first > b.first || (a.first == b.first && a.second < b.second); });
        for (const auto& [length, t] : candidates) {
            const Vec3& axis = charts[t].normal;
            bool fits = true;
            for (std::uint32_t m : members[s]) {
                if (is_tiny) break;
                for (std::uint32_t f : charts[m].faces)
                    if (area[f] > 0 && normal[f].dot(axis) < min_dot) { fits = false; break; }
                if (!fits) break;
            }
            if (!fits) continue;
            parent[s] = t;
            members[t].insert(members[t].end(), members[s].begin(), members[s].end());
            members[s].clear();
            chart_area[t] += chart_area[s];
            perimeter[t] += perimeter[s] - 2 * length;
            break;
        }
    }
    std::vector<ChartLayout> merged;
    for (std::uint32_t c = 0; c < nc; ++c) {
        if (find(c) != c) continue;
        ChartLayout out;
        out.normal = charts[c].normal;
        for (std::uint32_t m : members[c]) out.faces.insert(out.faces.end(), charts[m].faces.begin(), charts[m].faces.end());
        for (std::uint32_t f : out.faces) face_chart[f] = std::uint32_t(merged.size());
        merged.push_back(std::move(out));
    }
    charts = std::move(merged);
}

// Region growing over edge-adjacent faces (positions welded): a face joins the chart when its
// normal is within the cone of the chart's area-weighted normal so far; then tiny and thin
// charts are merged into their neighbours (merge_small_charts; merge_degrees 0: not).
std::vector<ChartLayout> grow_charts(std::span<const float> positions, std::span<const std::uint32_t> indices,
                                     std::span<const std::uint32_t> weld, double cone_degrees, double merge_degrees,
                                     double thin, double tiny, std::vector<std::uint32_t>& face_chart) {
    const std::size_t nf = indices.size() / 3;
    auto at = [&](std::uint32_t v) { return Vec3(positions[3 * v], positions[3 * v + 1], positions[3 * v + 2]); };
    std::vector<Vec3> normal(nf);
    std::vector<double> area(nf);
    for (std::size_t f = 0; f < nf; ++f) {
        const Vec3 n = (at(indices[3 * f + 1]) - at(indices[3 * f])).cross(at(indices[3 * f + 2]) - at(indices[3 * f]));
        area[f] = 0.5 * n.norm();
        normal[f] = area[f] > 0 ? Vec3(n.normalized()) : Vec3::Zero();
    }
    std::unordered_map<std::uint64_t, std::array<std::uint32_t, 2>> edge_faces;
    edge_faces.reserve(indices.size());
    auto key = [&](std::uint32_t a, std::uint32_t b) {
        a = weld[a], b = weld[b];
        return a < b ? (std::uint64_t(a) << 32 | b) : (std::uint64_t(b) << 32 | a);
    };
    constexpr std::uint32_t none = ~0u;
    for (std::size_t f = 0; f < nf; ++f)
        for (int k = 0; k < 3; ++k) {
            auto [it, inserted] = edge_faces.try_emplace(key(indices[3 * f + k], indices[3 * f + (k + 1) % 3]),
                                                         std::array<std::uint32_t, 2>{std::uint32_t(f), none});
            if (!inserted && it->second[1] == none) it->second[1] = std::uint32_t(f);
        }
    std::vector<std::uint32_t> order(nf);
    std::iota(order.begin(), order.end(), 0u);
    std::stable_sort(order.begin(), order.end(), [&](std::uint32_t a, std::uint32_t b) { return area[a] > area[b]; });
    const double min_dot = std::cos(cone_degrees * M_PI / 180);
    face_chart.assign(nf, none);
    std::vector<ChartLayout> charts;
    std::vector<std::uint32_t> queue;
    for (std::uint32_t seed : order) {
        if (face_chart[seed] != none) continue;
        const auto id = std::uint32_t(charts.size());
        charts.emplace_back();
        Vec3 sum = normal[seed] * area[seed];
        face_chart[seed] = id;
        queue.assign(1, seed);
        for (std::size_t q = 0; q < queue.size(); ++q) {
            const std::uint32_t f = queue[q];
            charts[id].faces.push_back(f);
            const Vec3 axis = sum.squaredNorm() > 0 ? Vec3(sum.normalized()) : normal[seed];
            for (int k = 0; k < 3; ++k) {
                const auto& pair = edge_faces[key(indices[3 * f + k], indices[3 * f + (k + 1) % 3])];
                const std::uint32_t g = pair[0] == f ? pair[1] : pair[0];
                if (g == none || face_chart[g] != none || normal[g].dot(axis) < min_dot) continue;
                face_chart[g] = id;
                sum += normal[g] * area[g];
                queue.push_back(g);
            }
        }
        ChartLayout& c = charts[id];
        c.normal = sum.squaredNorm() > 0 ? Vec3(sum.normalized()) : Vec3::UnitZ();
    }
    if (merge_degrees > 0) merge_small_charts(positions, indices, normal, area, edge_faces, key, merge_degrees, thin, tiny, charts, face_chart);
    for (auto& c : charts) {
        c.t1 = c.normal.unitOrthogonal();
        c.t2 = c.normal.cross(c.t1);
    }
    return charts;
}

struct Lab {
    double l, a, b;
};

double srgb_to_linear(double c) {
    c /= 255.0;
    return c <= 0.04045 ? c / 12.92 : std::pow((c + 0.055) / 1.055, 2.4);
}

Lab to_lab(const std::array<double, 3>& srgb) {
    const double r = srgb_to_linear(srgb[0]), g = srgb_to_linear(srgb[1]), b = srgb_to_linear(srgb[2]);
    const double x = (0.4124 * r + 0.3576 * g + 0.1805 * b) / 0.95047;
    const double y = 0.2126 * r + 0.7152 * g + 0.0722 * b;
    const double z = (0.0193 * r + 0.1192 * g + 0.9505 * b) / 1.08883;
    auto f = [](double t) { return t > 216.0 / 24389 ? std::cbrt(t) : (24389.0 / 27 * t + 16) / 116; };
    return {116 * f(y) - 16, 500 * (f(x) - f(y)), 200 * (f(y) - f(z))};
}

// Fills every texel not in `filled` from the average of the filled ones around it, coarse to
// fine (push-pull), so that downsampling the atlas never mixes in a background colour.
void push_pull(RgbImage& image, std::vector<std::uint8_t>& filled) {
    const int w = image.width, h = image.height;
    if (w <= 1 && h <= 1) return;
    const int cw = (w + 1) / 2, ch = (h + 1) / 2;
    RgbImage coarse{cw, ch, std::vector<std::uint8_t>(std::size_t(cw) * ch * 3, 0)};
    std::vector<std::uint8_t> coarse_filled(std::size_t(cw) * ch, 0);
    bool any_empty = false;
    for (int y = 0; y < ch; ++y)
        for (int x = 0; x < cw; ++x) {
            double sum[3] = {0, 0, 0};
            int n = 0;
            for (int dy = 0; dy < 2; ++dy)
                for (int dx = 0; dx < 2; ++dx) {
                    const int fx = 2 * x + dx, fy = 2 * y + dy;
                    if (fx >= w || fy >= h || !filled[std::size_t(fy) * w + fx]) continue;
                    for (int k = 0; k < 3; ++k) sum[k] += image.pixels[(std::size_t(fy) * w + fx) * 3 + k];
                    ++n;
                }
            if (n == 0) continue;
            coarse_filled[std::size_t(y) * cw + x] = 1;
            for (int k = 0; k < 3; ++k) coarse.pixels[(std::size_t(y) * cw + x) * 3 + k] = std::uint8_t(sum[k] / n + 0.5);
        }
    for (auto f : filled) any_empty |= !f;
    if (!any_empty) return;
    push_pull(coarse, coarse_filled);
    for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x)
            if (!filled[std::size_t(y) * w + x]) {
                std::copy_n(&coarse.pixels[(std::size_t(y / 2) * cw + x / 2) * 3], 3, &image.pixels[(std::size_t(y) * w + x) * 3]);
                filled[std::size_t(y) * w + x] = 1;
            }
}

}  // namespace

std::array<double, 3> sample_bilinear(const RgbImage& image, double u, double v) {
    const double x = u * image.width - 0.5, y = v * image.height - 0.5;
    const double fx = std::floor(x), fy = std::floor(y);
    const double ax = x - fx, ay = y - fy;
    auto texel = [&](long tx, long ty, int k) {
        tx = ((tx % image.width) + image.width) % image.width;
        ty = ((ty % image.height) + image.height) % image.height;
        return double(image.pixels[(std::size_t(ty) * image.width + std::size_t(tx)) * 3 + k]);
    };
    std::array<double, 3> out;
    const long x0 = long(fx), y0 = long(fy);
    for (int k = 0; k < 3; ++k)
        out[std::size_t(k)] = (1 - ay) * ((1 - ax) * texel(x0, y0, k) + ax * texel(x0 + 1, y0, k)) +
                              ay * ((1 - ax) * texel(x0, y0 + 1, k) + ax * texel(x0 + 1, y0 + 1, k));
    return out;
}

double delta_e76(const std::array<double, 3>& srgb_a, const std::array<double, 3>& srgb_b) {
    const Lab a = to_lab(srgb_a), b = to_lab(srgb_b);
    return std::sqrt((a.l - b.l) * (a.l - b.l) + (a.a - b.a) * (a.a - b.a) + (a.b - b.b) * (a.b - b.b));
}

BakedTile bake_tile(std::span<const float> positions, std::span<const std::uint32_t> indices,
                    const SourceSurface& source, const BakeOptions& options, BakeStats* stats) {
    if (!(options.texel_size > 0)) throw std::invalid_argument("bake_tile: texel size must be positive");
    if (source.triangle_texture.size() * 3 != source.indices.size())
        throw std::invalid_argument("bake_tile: one texture index per source triangle expected");
    const std::size_t nv = positions.size() / 3, nf = indices.size() / 3;
    auto at = [&](std::uint32_t v) { return Vec3(positions[3 * v], positions[3 * v + 1], positions[3 * v + 2]); };

    const std::vector<std::uint32_t> weld = weld_by_position(positions);
    std::vector<std::uint32_t> face_chart;
    std::vector<ChartLayout> charts = grow_charts(positions, indices, weld, options.cone_degrees, options.merge_degrees,
                                                    options.merge_width * options.texel_size,
                                                    options.merge_area * options.texel_size * options.texel_size, face_chart);

    // Interpolated normals: area-weighted over welded vertices.
    std::vector<Vec3> vertex_normal(nv, Vec3::Zero());
    for (std::size_t f = 0; f < nf; ++f) {
        const Vec3 n = (at(indices[3 * f + 1]) - at(indices[3 * f])).cross(at(indices[3 * f + 2]) - at(indices[3 * f]));
        for (int k = 0; k < 3; ++k) vertex_normal[weld[indices[3 * f + k]]] += n;
    }
    for (auto& n : vertex_normal) n = n.squaredNorm() > 0 ? Vec3(n.normalized()) : Vec3::Zero();

    // Each chart's axes along the side of its smallest bounding rectangle (with the gutter and
    // the texel it adds), which lies along an edge of its convex hull on the chart's plane; then
    // its extents on its plane and texel rectangles; the texel grows until the atlas fits.
    // (Principal axes were arbitrary on round charts: a merged 1 m square took a 147² atlas.)
    std::vector<Eigen::Vector2d> points, hull;
    for (auto& c : charts) {
        points.clear();
        for (std::uint32_t f : c.faces)
            for (int k = 0; k < 3; ++k) points.emplace_back(at(indices[3 * f + k]).dot(c.t1), at(indices[3 * f + k]).dot(c.t2));
        convex_hull(points, hull);
        const double pad = (1 + 2 * options.gutter) * options.texel_size;
        double best = INFINITY, angle = 0;
        for (std::size_t i = 0; i < hull.size(); ++i) {
            const Eigen::Vector2d e = hull[(i + 1) % hull.size()] - hull[i];
            if (e.squaredNorm() == 0) continue;
            const Eigen::Vector2d d = e.normalized(), o(-d.y(), d.x());
            double lo1 = INFINITY, hi1 = -INFINITY, lo2 = INFINITY, hi2 = -INFINITY;
            for (const auto& q : hull)
                lo1 = std::min(lo1, q.dot(d)), hi1 = std::max(hi1, q.dot(d)), lo2 = std::min(lo2, q.dot(o)), hi2 = std::max(hi2, q.dot(o));
            const double rect = (hi1 - lo1 + pad) * (hi2 - lo2 + pad);
            if (rect < best * (1 - 1e-9)) best = rect, angle = std::atan2(d.y(), d.x());
        }
        const Vec3 t1 = std::cos(angle) * c.t1 + std::sin(angle) * c.t2;
        c.t2 = c.normal.cross(t1);
        c.t1 = t1;
    }
    for (auto& c : charts)
        for (std::uint32_t f : c.faces)
            for (int k = 0; k < 3; ++k) {
                const Vec3 p = at(indices[3 * f + k]);
                c.min1 = std::min(c.min1, p.dot(c.t1)), c.max1 = std::max(c.max1, p.dot(c.t1));
                c.min2 = std::min(c.min2, p.dot(c.t2)), c.max2 = std::max(c.max2, p.dot(c.t2));
            }
    double texel = options.texel_size;
    int width = 0, height = 0;
    for (int attempt = 0;; ++attempt) {
        std::vector<std::array<int, 2>> sizes;
        for (auto& c : charts) {
            c.w = int(std::ceil((c.max1 - c.min1) / texel)) + 1 + 2 * options.gutter;
            c.h = int(std::ceil((c.max2 - c.min2) / texel)) + 1 + 2 * options.gutter;
            sizes.push_back({c.w, c.h});
        }
        std::vector<std::array<int, 2>> corner;
        if (pack_rectangles(sizes, options.max_size, corner, width, height)) {
            for (std::size_t i = 0; i < charts.size(); ++i) charts[i].ax = corner[i][0], charts[i].ay = corner[i][1];
            break;
        }
        if (attempt > 40) throw std::runtime_error("bake_tile: the charts do not fit a " + std::to_string(options.max_size) + " atlas");
        texel *= 1.2;
    }

    // Output vertices: one per (chart, tile vertex), uv = its texel position on the chart's plane.
    BakedTile out;
    TileContent& content = out.content;
    std::unordered_map<std::uint64_t, std::uint32_t> split;
    std::vector<std::array<double, 2>> texel_xy;  // per output vertex, in atlas texels
    content.indices.resize(indices.size());
    for (std::size_t f = 0; f < nf; ++f) {
        const ChartLayout& c = charts[face_chart[f]];
        for (int k = 0; k < 3; ++k) {
            const std::uint32_t v = indices[3 * f + k];
            auto [it, inserted] = split.try_emplace(std::uint64_t(face_chart[f]) << 32 | v, std::uint32_t(out.tile_vertex.size()));
            if (inserted) {
                out.tile_vertex.push_back(v);
                const Vec3 p = at(v);
                const double x = c.ax + options.gutter + 0.5 + (p.dot(c.t1) - c.min1) / texel;
                const double y = c.ay + options.gutter + 0.5 + (p.dot(c.t2) - c.min2) / texel;
                texel_xy.push_back({x, y});
                content.positions.insert(content.positions.end(), {positions[3 * v], positions[3 * v + 1], positions[3 * v + 2]});
                content.uvs.insert(content.uvs.end(), {float(x / width), float(y / height)});
            }
            content.indices[3 * f + k] = it->second;
        }
    }

    // Every texel of a chart's rectangle is baked from the nearest point of the chart's triangles
    // (inside them, or their edge within the gutter).
    struct Target {
        float distance = INFINITY;  // texels from the triangle (0 inside)
        std::uint32_t face = 0;
        float b1 = 0, b2 = 0;       // barycentrics of corners 1 and 2
    };
    std::vector<Target> target(std::size_t(width) * height);
    for (std::size_t f = 0; f < nf; ++f) {
        const ChartLayout& c = charts[face_chart[f]];
        Eigen::Vector2d q[3];
        for (int k = 0; k < 3; ++k) q[k] = {texel_xy[content.indices[3 * f + k]][0], texel_xy[content.indices[3 * f + k]][1]};
        const double g = options.gutter;
        const int x0 = std::max(c.ax, int(std::floor(std::min({q[0].x(), q[1].x(), q[2].x()}) - g)));
        const int x1 = std::min(c.ax + c.w - 1, int(std::ceil(std::max({q[0].x(), q[1].x(), q[2].x()}) + g)));
        const int y0 = std::max(c.ay, int(std::floor(std::min({q[0].y(), q[1].y(), q[2].y()}) - g)));
        const int y1 = std::min(c.ay + c.h - 1, int(std::ceil(std::max({q[0].y(), q[1].y(), q[2].y()}) + g)));
        const Eigen::Vector2d e1 = q[1] - q[0], e2 = q[2] - q[0];
        const double det = e1.x() * e2.y() - e1.y() * e2.x();
        if (std::abs(det) < 1e-12) continue;
        for (int y = y0; y <= y1; ++y)
            for (int x = x0; x <= x1; ++x) {
                const Eigen::Vector2d p(x + 0.5, y + 0.5), d = p - q[0];
                double b1 = (d.x() * e2.y() - d.y() * e2.x()) / det, b2 = (e1.x() * d.y() - e1.y() * d.x()) / det;
                double dist = 0;
                if (b1 < 0 || b2 < 0 || b1 + b2 > 1) {
                    // Clamp to the triangle; distance in texels from there.
                    b1 = std::clamp(b1, 0.0, 1.0), b2 = std::clamp(b2, 0.0, 1.0);
                    if (b1 + b2 > 1) b1 /= (b1 + b2), b2 = 1 - b1;
                    dist = (q[0] + b1 * e1 + b2 * e2 - p).norm();
                    if (dist > g + 0.5) continue;
                }
                Target& t = target[std::size_t(y) * width + x];
                if (dist < t.distance) t = Target{float(dist), std::uint32_t(f), float(b1), float(b2)};
            }
    }

    std::unique_ptr<RayCaster> own_rays;
    std::unique_ptr<SurfaceDistance> own_nearest;
    if (!source.rays) own_rays = std::make_unique<RayCaster>(source.positions, source.indices);
    if (!source.nearest) own_nearest = std::make_unique<SurfaceDistance>(source.positions, source.indices);
    const RayCaster& rays = source.rays ? *source.rays : *own_rays;
    const SurfaceDistance& nearest = source.nearest ? *source.nearest : *own_nearest;
    const TriangleRange range = source.range;
    // A texel coarser than the source's is the source filtered to the texel's size, not a point
    // sample of it (which aliases: a thin dark line of the source comes out dashed, an edge
    // stepped): the source's mip levels (box-filtered, as TextureCache::get) around log2(texel ÷
    // source texel), blended as a GPU's trilinear filter blends them. The texel's size is the one
    // it has on the surface: faces tilted against their chart's plane hold fewer texels per metre².
    double surface = 0, texel_area = 0;
    for (std::size_t f = 0; f < nf; ++f) {
        const auto& a = texel_xy[content.indices[3 * f]];
        const auto& b = texel_xy[content.indices[3 * f + 1]];
        const auto& c = texel_xy[content.indices[3 * f + 2]];
        surface += 0.5 * (at(indices[3 * f + 1]) - at(indices[3 * f])).cross(at(indices[3 * f + 2]) - at(indices[3 * f])).norm();
        texel_area += 0.5 * std::abs((b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1]));
    }
    const double texel_on_surface = texel_area > 0 ? std::sqrt(surface / texel_area) : texel;
    const double level = source.texture_level && options.source_texel > 0
                             ? std::clamp(std::log2(texel_on_surface / options.source_texel), 0.0, 16.0)
                             : 0.0;
    const int shift = int(level);
    const double blend = level - shift;
    // The two levels of every texture the tile's run uses, fetched once (others on demand).
    std::vector<std::array<const RgbImage*, 2>> level_image(source.textures.size(), {nullptr, nullptr});
    auto levels_of = [&](std::uint32_t t) -> std::array<const RgbImage*, 2> {
        return {shift > 0 ? &source.texture_level(t, shift) : source.textures[t], blend > 0 ? &source.texture_level(t, shift + 1) : nullptr};
    };
    if (level > 0) {
        std::vector<std::uint8_t> used(source.textures.size(), 0);
        const std::size_t last = std::min<std::size_t>(range.last, source.triangle_texture.size());
        for (std::size_t f = range.first; f < last; ++f)
            if (source.triangle_texture[f] < used.size()) used[source.triangle_texture[f]] = 1;
        for (std::size_t t = 0; t < used.size(); ++t)
            if (used[t] && source.textures[t]) level_image[t] = levels_of(std::uint32_t(t));
    }
    auto source_colour = [&](std::uint32_t triangle, double u, double v) -> std::array<double, 3> {
        const std::uint32_t t = source.triangle_texture[triangle];
        const RgbImage* image = t < source.textures.size() ? source.textures[t] : nullptr;
        if (!image || source.uvs.empty()) {
            const auto s = t < source.solid.size() ? source.solid[t] : std::array<std::uint8_t, 3>{128, 128, 128};
            return {double(s[0]), double(s[1]), double(s[2])};
        }
        const std::uint32_t* tri = &source.indices[3 * std::size_t(triangle)];
        const double w0 = 1 - u - v;
        const double su = w0 * source.uvs[2 * tri[0]] + u * source.uvs[2 * tri[1]] + v * source.uvs[2 * tri[2]];
        const double sv = w0 * source.uvs[2 * tri[0] + 1] + u * source.uvs[2 * tri[1] + 1] + v * source.uvs[2 * tri[2] + 1];
        if (level == 0) return sample_bilinear(*image, su, sv);
        const auto images = level_image[t][0] ? level_image[t] : levels_of(t);
        std::array<double, 3> colour = sample_bilinear(*images[0], su, sv);
        if (images[1]) {
            const auto coarser = sample_bilinear(*images[1], su, sv);
            for (std::size_t k = 0; k < 3; ++k) colour[k] += blend * (coarser[k] - colour[k]);
        }
        return colour;
    };
    out.atlas = RgbImage{width, height, std::vector<std::uint8_t>(std::size_t(width) * height * 3, 0)};
    std::vector<std::uint8_t> filled(std::size_t(width) * height, 0);
    std::vector<std::uint8_t> missed(std::size_t(width) * height, 0);
    // Both rays start a little behind the point: a texel on a tile edge (all gutter texels are)
    // lies on the source surface itself, where a ray from t = 0 slips through.
    const double lead = std::max(1e-5, 1e-3 * options.max_distance);
    tbb::parallel_for(0, height, [&](int y) {
        for (int x = 0; x < width; ++x) {
            const std::size_t i = std::size_t(y) * width + x;
            const Target& t = target[i];
            if (!std::isfinite(t.distance)) continue;
            const std::uint32_t* tri = &indices[3 * std::size_t(t.face)];
            // The texel's point on the face (a gutter texel's: the nearest point of the face's edge).
            const double b1 = t.b1, b2 = t.b2, c1 = std::clamp(b1, 0.0, 1.0), c2 = std::clamp(b2, 0.0, 1.0 - c1);
            Vec3 n = (1 - c1 - c2) * vertex_normal[weld[tri[0]]] + c1 * vertex_normal[weld[tri[1]]] + c2 * vertex_normal[weld[tri[2]]];
            n = n.squaredNorm() > 0 ? Vec3(n.normalized()) : Vec3::UnitZ();
            const Vec3 p = (1 - b1 - b2) * at(tri[0]) + b1 * at(tri[1]) + b2 * at(tri[2]);
            auto nearer = [&](TriangleRange within) {
                RayCaster::Hit front = rays.cast(p - lead * n, n, 0, options.max_distance + lead, within);
                RayCaster::Hit back = rays.cast(p + lead * n, -n, 0, options.max_distance + lead, within);
                return front.distance <= back.distance ? front : back;
            };
            RayCaster::Hit hit = nearer(range);
            // Along the tile's border its simplified edge leaves the run of triangles it replaces
            // (a chord across their jagged full-resolution border): there the neighbours' full
            // resolution is the surface under the texel.
            if (!hit.found() && (range.first > 0 || range.last < UINT32_MAX)) hit = nearer(TriangleRange{});
            std::array<double, 3> colour;
            if (hit.found()) {
                colour = source_colour(hit.triangle, hit.u, hit.v);
            } else {
                const SurfaceDistance::Closest c = nearest.closest(p, range);
                colour = source_colour(c.triangle, c.u, c.v);
                missed[i] = 1;
            }
            for (int k = 0; k < 3; ++k) out.atlas.pixels[3 * i + k] = std::uint8_t(std::clamp(colour[std::size_t(k)] + 0.5, 0.0, 255.0));
            filled[i] = 1;
        }
    });
    std::size_t baked = 0, misses = 0;
    for (std::size_t i = 0; i < filled.size(); ++i) baked += filled[i], misses += missed[i];
    if (baked > 0) push_pull(out.atlas, filled);

    if (stats) {
        double used = 0;
        for (const auto& c : charts) used += double(c.w) * c.h;
        *stats = BakeStats{width, height, charts.size(), width * height > 0 ? used / (double(width) * height) : 0.0,
                           texel, baked, misses};
    }
    return out;
}

}  // namespace tessera
