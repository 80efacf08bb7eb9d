#include "tessera/server/geometry.hpp"

#include <boost/geometry.hpp>
#include <boost/geometry/geometries/point_xy.hpp>
#include <boost/geometry/geometries/polygon.hpp>

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdio>

namespace tessera::server {
namespace {

class WktReader {
public:
    WktReader(std::string_view text, std::size_t max_points) : s_(text), max_points_(max_points) {}

    Geometry parse() {
        Geometry g;
        const auto tag = word();
        if (tag == "POINT") g.kind = Geometry::Kind::point;
        else if (tag == "LINESTRING") g.kind = Geometry::Kind::line;
        else if (tag == "POLYGON") g.kind = Geometry::Kind::polygon;
        else fail("expected POINT Z, LINESTRING Z or POLYGON Z");
        if (word() != "Z") fail("expected Z after " + tag + " (coordinates are 3D: x y z)");
        if (g.kind == Geometry::Kind::polygon) {
            expect('(');
            do g.parts.push_back(ring(g.parts.size())); while (accept(','));
            expect(')');
        } else {
            g.parts.push_back(points());
            if (g.kind == Geometry::Kind::point && g.parts[0].size() != 1) fail("POINT Z takes exactly one point");
            if (g.kind == Geometry::Kind::line && g.parts[0].size() < 2) fail("LINESTRING Z needs at least 2 points");
        }
        skip_space();
        if (pos_ != s_.size()) fail("unexpected text after the geometry");
        return g;
    }

private:
    std::vector<Point3> ring(std::size_t index) {
        auto r = points();
        const std::string name = index == 0 ? "outer ring" : "ring " + std::to_string(index + 1);
        if (r.size() < 4) fail("POLYGON Z " + name + " needs at least 4 points (closed: first = last)");
        if (r.front() != r.back()) fail("POLYGON Z " + name + " is not closed (first point must equal last)");
        return r;
    }

    std::vector<Point3> points() {
        expect('(');
        std::vector<Point3> out;
        do {
            Point3 p{number(), number(), number()};
            if (++total_ > max_points_) fail("more than " + std::to_string(max_points_) + " points");
            out.push_back(p);
        } while (accept(','));
        expect(')');
        return out;
    }

    double number() {
        skip_space();
        const char* begin = s_.data() + pos_;
        const char* end = s_.data() + s_.size();
        double v = 0;
        auto [ptr, ec] = std::from_chars(begin, end, v);
        if (ec != std::errc{} || ptr == begin) fail("expected a number");
        if (!std::isfinite(v)) fail("coordinates must be finite numbers");
        if (std::abs(v) > kMaxCoordinate) fail("coordinates must lie within +-1e9 (metres in the tileset's frame)");
        if (ptr < end && (std::isalpha(static_cast<unsigned char>(*ptr)))) fail("expected a number");
        pos_ += static_cast<std::size_t>(ptr - begin);
        return v;
    }

    std::string word() {
        skip_space();
        std::string w;
        while (pos_ < s_.size() && std::isalpha(static_cast<unsigned char>(s_[pos_])))
            w += static_cast<char>(std::toupper(static_cast<unsigned char>(s_[pos_++])));
        return w;
    }

    bool accept(char c) {
        skip_space();
        if (pos_ < s_.size() && s_[pos_] == c) {
            ++pos_;
            return true;
        }
        return false;
    }

    void expect(char c) {
        if (!accept(c)) fail(std::string("expected '") + c + "'");
    }

    void skip_space() {
        while (pos_ < s_.size() && std::isspace(static_cast<unsigned char>(s_[pos_]))) ++pos_;
    }

    [[noreturn]] void fail(const std::string& what) const {
        throw GeometryError(what + " at character " + std::to_string(pos_ + 1));
    }

    std::string_view s_;
    std::size_t pos_ = 0;
    std::size_t max_points_;
    std::size_t total_ = 0;
};

double distance(const Point3& a, const Point3& b) {
    return std::hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);
}

double ring_area(const std::vector<Point3>& r) {
    double nx = 0, ny = 0, nz = 0;
    for (std::size_t i = 0; i + 1 < r.size(); ++i) {
        const auto& a = r[i];
        const auto& b = r[i + 1];
        nx += (a[1] - b[1]) * (a[2] + b[2]);
        ny += (a[2] - b[2]) * (a[0] + b[0]);
        nz += (a[0] - b[0]) * (a[1] + b[1]);
    }
    return 0.5 * std::sqrt(nx * nx + ny * ny + nz * nz);
}

// The shortest text that reads back as the same double (8.3356, not 8.3355999999999995).
std::string format(double v) {
    char buf[32];
    const auto end = std::to_chars(buf, buf + sizeof buf, v).ptr;
    return std::string(buf, end);
}

}  // namespace

const char* Geometry::kind_name() const {
    switch (kind) {
        case Kind::point: return "Point";
        case Kind::line: return "LineString";
        case Kind::polygon: return "Polygon";
    }
    return "";
}

Geometry parse_wkt(std::string_view text, std::size_t max_points) { return WktReader(text, max_points).parse(); }



std::string to_wkt(const Geometry& g) {
    auto list = [](const std::vector<Point3>& pts) {
        std::string s = "(";
        for (std::size_t i = 0; i < pts.size(); ++i) {
            if (i) s += ", ";
            s += format(pts[i][0]) + " " + format(pts[i][1]) + " " + format(pts[i][2]);
        }
        return s + ")";
    };
    switch (g.kind) {
        case Geometry::Kind::point: return "POINT Z " + list(g.parts.at(0));
        case Geometry::Kind::line: return "LINESTRING Z " + list(g.parts.at(0));
        case Geometry::Kind::polygon: {
            std::string s = "POLYGON Z (";
            for (std::size_t i = 0; i < g.parts.size(); ++i) s += (i ? ", " : "") + list(g.parts[i]);
            return s + ")";
        }
    }
    return {};
}

Box3 bounding_box(const Geometry& g) {
    Box3 b{{HUGE_VAL, HUGE_VAL, HUGE_VAL}, {-HUGE_VAL, -HUGE_VAL, -HUGE_VAL}};
    for (const auto& part : g.parts)
        for (const auto& p : part)
            for (int k = 0; k < 3; ++k) {
                b.min[k] = std::min(b.min[k], p[k]);
                b.max[k] = std::max(b.max[k], p[k]);
            }
    return b;
}

double vertex_length(const Geometry& g) {
    if (g.kind == Geometry::Kind::point) return 0;
    const auto& r = g.parts.at(0);
    double sum = 0;
    for (std::size_t i = 0; i + 1 < r.size(); ++i) sum += distance(r[i], r[i + 1]);
    return sum;
}

double vertex_area(const Geometry& g) {
    if (g.kind != Geometry::Kind::polygon) return 0;
    double area = ring_area(g.parts.at(0));
    for (std::size_t i = 1; i < g.parts.size(); ++i) area -= ring_area(g.parts[i]);
    return std::max(0.0, area);
}

namespace {

using Vec = Point3;
Vec sub(const Vec& a, const Vec& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
Vec add_scaled(const Vec& a, const Vec& d, double t) { return {a[0] + d[0] * t, a[1] + d[1] * t, a[2] + d[2] * t}; }
double dot(const Vec& a, const Vec& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
Vec cross(const Vec& a, const Vec& b) { return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]}; }
double norm(const Vec& a) { return std::sqrt(dot(a, a)); }

using P2 = std::array<double, 2>;

double orient(const P2& a, const P2& b, const P2& c) { return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]); }

bool on_segment(const P2& a, const P2& b, const P2& p) {
    return std::min(a[0], b[0]) <= p[0] && p[0] <= std::max(a[0], b[0]) && std::min(a[1], b[1]) <= p[1] &&
           p[1] <= std::max(a[1], b[1]);
}

// Closed segments ab and cd share a point.
bool segments_meet(const P2& a, const P2& b, const P2& c, const P2& d) {
    const double d1 = orient(c, d, a), d2 = orient(c, d, b), d3 = orient(a, b, c), d4 = orient(a, b, d);
    if (((d1 > 0 && d2 < 0) || (d1 < 0 && d2 > 0)) && ((d3 > 0 && d4 < 0) || (d3 < 0 && d4 > 0))) return true;
    return (d1 == 0 && on_segment(c, d, a)) || (d2 == 0 && on_segment(c, d, b)) || (d3 == 0 && on_segment(a, b, c)) ||
           (d4 == 0 && on_segment(a, b, d));
}

// Even-odd rule over every ring, so holes count as outside.
template <class Rings, class Get>
bool inside_rings(const Rings& rings, const P2& p, Get get) {
    bool in = false;
    for (const auto& ring : rings) {
        const std::size_t n = ring.size();
        for (std::size_t i = 0, j = n - 1; i < n; j = i++) {
            const P2 a = get(ring[i]), b = get(ring[j]);
            if ((a[1] > p[1]) != (b[1] > p[1]) && p[0] < (b[0] - a[0]) * (p[1] - a[1]) / (b[1] - a[1]) + a[0]) in = !in;
        }
    }
    return in;
}

bool inside_footprint(const Region& r, const P2& p) {
    const std::vector<std::vector<P2>> rings{r.footprint};
    return inside_rings(rings, p, [](const P2& q) { return q; });
}

// The part [t0, t1] of a + t (b - a) inside the box, by slabs in the box's own coordinates.
bool clip_to_box(const Region& r, const Vec& a, const Vec& b, double& t0, double& t1) {
    const Vec d = sub(b, a), o = sub(a, r.center);
    for (const auto& h : r.half_axes) {
        const double hh = dot(h, h);
        const double lo = -hh * (1 + 1e-12) - 1e-15, hi = hh * (1 + 1e-12) + 1e-15;  // rounding must not drop a touching point
        const double s = dot(o, h), v = dot(d, h);
        if (v == 0) {
            if (s < lo || s > hi) return false;
            continue;
        }
        double ta = (lo - s) / v, tb = (hi - s) / v;
        if (ta > tb) std::swap(ta, tb);
        t0 = std::max(t0, ta);
        t1 = std::min(t1, tb);
        if (t0 > t1) return false;
    }
    return true;
}

bool segment_meets(const Region& r, const Vec& a, const Vec& b) {
    double t0 = 0, t1 = 1;
    if (r.kind == Region::Kind::box) return clip_to_box(r, a, b, t0, t1);
    const double dz = b[2] - a[2];
    if (dz == 0) {
        if (a[2] < r.zmin || a[2] > r.zmax) return false;
    } else {
        double ta = (r.zmin - a[2]) / dz, tb = (r.zmax - a[2]) / dz;
        if (ta > tb) std::swap(ta, tb);
        t0 = std::max(t0, ta);
        t1 = std::min(t1, tb);
        if (t0 > t1) return false;
    }
    const Vec p = add_scaled(a, sub(b, a), t0), q = add_scaled(a, sub(b, a), t1);
    const P2 p2{p[0], p[1]}, q2{q[0], q[1]};
    if (inside_footprint(r, p2)) return true;
    const auto& f = r.footprint;
    for (std::size_t i = 0, j = f.size() - 1; i < f.size(); j = i++)
        if (segments_meet(p2, q2, f[j], f[i])) return true;
    return false;
}

bool contains(const Region& r, const Vec& p) { return segment_meets(r, p, p); }

std::vector<std::pair<Vec, Vec>> region_edges(const Region& r) {
    std::vector<std::pair<Vec, Vec>> out;
    if (r.kind == Region::Kind::box) {
        const auto& h = r.half_axes;
        for (int axis = 0; axis < 3; ++axis) {
            const auto& u = h[(axis + 1) % 3];
            const auto& v = h[(axis + 2) % 3];
            for (double su : {-1.0, 1.0})
                for (double sv : {-1.0, 1.0}) {
                    const Vec mid = add_scaled(add_scaled(r.center, u, su), v, sv);
                    out.emplace_back(add_scaled(mid, h[axis], -1), add_scaled(mid, h[axis], 1));
                }
        }
        return out;
    }
    const auto& f = r.footprint;
    for (std::size_t i = 0, j = f.size() - 1; i < f.size(); j = i++) {
        out.push_back({{f[i][0], f[i][1], r.zmin}, {f[i][0], f[i][1], r.zmax}});
        for (double z : {r.zmin, r.zmax}) out.push_back({{f[j][0], f[j][1], z}, {f[i][0], f[i][1], z}});
    }
    return out;
}

}  // namespace

Region box_region(const Point3& center, const std::array<Point3, 3>& half_axes) {
    Region r;
    r.center = center;
    r.half_axes = half_axes;
    double scale = 0;
    for (const auto& h : half_axes) scale = std::max(scale, norm(h));
    const double thin = std::max(scale, 1.0) * 1e-9;
    for (int k = 0; k < 3; ++k) {
        if (norm(r.half_axes[k]) > thin) continue;
        Vec n = cross(r.half_axes[(k + 1) % 3], r.half_axes[(k + 2) % 3]);
        if (norm(n) == 0) {  // two or three degenerate axes: fall back on a coordinate axis
            n = {0, 0, 0};
            n[static_cast<std::size_t>(k)] = 1;
        }
        const double len = norm(n);
        for (auto& c : n) c *= thin / len;
        r.half_axes[k] = n;
    }
    return r;
}

Region box_region(const Box3& b) {
    const Point3 c{(b.min[0] + b.max[0]) / 2, (b.min[1] + b.max[1]) / 2, (b.min[2] + b.max[2]) / 2};
    return box_region(c, {Point3{(b.max[0] - b.min[0]) / 2, 0, 0}, Point3{0, (b.max[1] - b.min[1]) / 2, 0},
                          Point3{0, 0, (b.max[2] - b.min[2]) / 2}});
}

Region prism_region(std::vector<std::array<double, 2>> footprint, double zmin, double zmax) {
    if (footprint.size() >= 2 && footprint.front() == footprint.back()) footprint.pop_back();
    if (footprint.size() < 3) throw GeometryError("a prism's footprint needs at least 3 points");
    for (const auto& p : footprint)
        if (!std::isfinite(p[0]) || !std::isfinite(p[1])) throw GeometryError("a prism's footprint has a non-finite coordinate");
    if (!std::isfinite(zmin) || !std::isfinite(zmax) || zmin > zmax) throw GeometryError("a prism's z range must be finite, min <= max");
    Region r;
    r.kind = Region::Kind::prism;
    r.footprint = std::move(footprint);
    r.zmin = zmin;
    r.zmax = zmax;
    return r;
}

Box3 bounds(const Region& r) {
    Box3 b;
    if (r.kind == Region::Kind::box) {
        for (int k = 0; k < 3; ++k) {
            double e = 0;
            for (const auto& h : r.half_axes) e += std::abs(h[static_cast<std::size_t>(k)]);
            b.min[k] = r.center[k] - e;
            b.max[k] = r.center[k] + e;
        }
        return b;
    }
    b.min = {HUGE_VAL, HUGE_VAL, r.zmin};
    b.max = {-HUGE_VAL, -HUGE_VAL, r.zmax};
    for (const auto& p : r.footprint)
        for (int k = 0; k < 2; ++k) {
            b.min[k] = std::min(b.min[k], p[static_cast<std::size_t>(k)]);
            b.max[k] = std::max(b.max[k], p[static_cast<std::size_t>(k)]);
        }
    return b;
}

bool overlaps(const Box3& a, const Box3& b) {
    for (int k = 0; k < 3; ++k)
        if (a.max[k] < b.min[k] || b.max[k] < a.min[k]) return false;
    return true;
}

bool intersects(const Region& r, const Geometry& g) {
    if (g.parts.empty() || g.parts[0].empty()) return false;
    if (!overlaps(bounds(r), bounding_box(g))) return false;
    if (g.kind == Geometry::Kind::point) return contains(r, g.parts[0][0]);
    for (const auto& part : g.parts)
        for (std::size_t i = 0; i + 1 < part.size(); ++i)
            if (segment_meets(r, part[i], part[i + 1])) return true;
    if (g.kind == Geometry::Kind::line) return false;
    // No ring edge meets the solid: the polygon meets it only if the solid crosses its inside, and
    // then some edge of the solid pierces the polygon's plane inside the polygon.
    const auto& outer = g.parts[0];
    Vec n{0, 0, 0}, c{0, 0, 0};
    for (std::size_t i = 0; i + 1 < outer.size(); ++i) {
        const Vec x = cross(outer[i], outer[i + 1]);
        for (int k = 0; k < 3; ++k) n[k] += x[k];
        for (int k = 0; k < 3; ++k) c[k] += outer[i][k] / static_cast<double>(outer.size() - 1);
    }
    if (norm(n) == 0) return false;
    // Project along the normal's largest component.
    int drop = 0;
    for (int k = 1; k < 3; ++k)
        if (std::abs(n[k]) > std::abs(n[drop])) drop = k;
    const int i0 = drop == 0 ? 1 : 0, i1 = drop == 2 ? 1 : 2;
    auto flat = [&](const Vec& p) { return P2{p[i0], p[i1]}; };
    for (const auto& [a, b] : region_edges(r)) {
        const double da = dot(sub(a, c), n), db = dot(sub(b, c), n);
        if ((da > 0 && db > 0) || (da < 0 && db < 0) || (da == 0 && db == 0)) continue;
        const Vec p = add_scaled(a, sub(b, a), da / (da - db));
        if (inside_rings(g.parts, flat(p), flat)) return true;
    }
    return false;
}

void check_polygon(const Geometry& g) {
    namespace bg = boost::geometry;
    using P = bg::model::d2::point_xy<double>;
    if (g.kind != Geometry::Kind::polygon) return;
    // The plane of the outer ring (Newell normal), in which its rings must make a simple polygon.
    const auto& outer = g.parts.at(0);
    Vec n{0, 0, 0};
    for (std::size_t i = 0; i + 1 < outer.size(); ++i) {
        const auto c = cross(outer[i], outer[i + 1]);
        for (int k = 0; k < 3; ++k) n[k] += c[k];
    }
    const Box3 box = bounding_box(g);
    const double extent = norm(sub(box.max, box.min));
    if (!(0.5 * norm(n) > 1e-12 * extent * extent)) throw GeometryError("POLYGON Z outer ring encloses no area");
    n = add_scaled({0, 0, 0}, n, 1 / norm(n));
    const Vec u0 = std::abs(n[0]) < 0.9 ? Vec{1, 0, 0} : Vec{0, 1, 0};
    Vec u = cross(u0, n);
    u = add_scaled({0, 0, 0}, u, 1 / norm(u));
    const Vec v = cross(n, u);
    bg::model::polygon<P> polygon;
    for (std::size_t r = 0; r < g.parts.size(); ++r) {
        auto& ring = r == 0 ? polygon.outer() : (polygon.inners().emplace_back(), polygon.inners().back());
        for (const auto& p : g.parts[r]) {
            const auto d = sub(p, outer[0]);
            ring.push_back(P(dot(d, u), dot(d, v)));
        }
    }
    bg::correct(polygon);
    bg::validity_failure_type failure;
    if (bg::is_valid(polygon, failure)) return;
    switch (failure) {
        case bg::failure_self_intersections: throw GeometryError("POLYGON Z rings cross themselves or each other");
        case bg::failure_interior_rings_outside: throw GeometryError("POLYGON Z has a hole outside its outer ring");
        case bg::failure_nested_interior_rings: throw GeometryError("POLYGON Z has a hole inside another hole");
        case bg::failure_disconnected_interior: throw GeometryError("POLYGON Z holes cut it into separate parts");
        default: throw GeometryError("POLYGON Z is not a valid polygon in the plane of its outer ring");
    }
}

}  // namespace tessera::server
