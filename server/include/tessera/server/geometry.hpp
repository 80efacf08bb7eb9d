#pragma once
// Annotation geometry in the tileset's metric frame: a point, a polyline (LINESTRING Z) or a
// polygon with holes (POLYGON Z), parsed strictly from WKT or from a PointSelector.
#include <array>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace tessera::server {

using Point3 = std::array<double, 3>;

struct Geometry {
    enum class Kind { point, line, polygon };
    Kind kind = Kind::point;
    std::vector<std::vector<Point3>> parts;  // point: one part of one point; line: one part; polygon: rings

    const char* kind_name() const;
};

struct Box3 {
    Point3 min{}, max{};
};

// Thrown with a message that says what was expected and where in the text.
struct GeometryError : std::runtime_error {
    using std::runtime_error::runtime_error;
};

// "POINT Z (x y z)", "LINESTRING Z (x y z, ...)" with >= 2 points, "POLYGON Z ((x y z, ...), ...)"
// with closed rings of >= 4 points. Coordinates must be finite; at most max_points in total.
Geometry parse_wkt(std::string_view text, std::size_t max_points = 100000);
std::string to_wkt(const Geometry& g);

Box3 bounding_box(const Geometry& g);
// Sum of segment lengths through the vertices (lines); ring perimeter for polygons; 0 for points.
double vertex_length(const Geometry& g);
// Area of the outer ring minus holes, each ring's vector area (Newell) — exact for planar rings.
double vertex_area(const Geometry& g);

}  // namespace tessera::server
