#include "tessera/server/geometry.hpp"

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

std::string format(double v) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.17g", v);
    return buf;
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

}  // namespace tessera::server
