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
// Coordinates beyond this magnitude are refused: no site is that large, and lengths and areas of
// such numbers overflow.
inline constexpr double kMaxCoordinate = 1e9;
Geometry parse_wkt(std::string_view text, std::size_t max_points = 100000);
// Throws GeometryError when a polygon's rings, seen in the plane of its outer ring, enclose no area,
// cross themselves or each other, or put a hole outside the outer ring. Lines and points pass.
void check_polygon(const Geometry& g);
std::string to_wkt(const Geometry& g);

Box3 bounding_box(const Geometry& g);
// Sum of segment lengths through the vertices (lines); ring perimeter for polygons; 0 for points.
double vertex_length(const Geometry& g);
// Area of the outer ring minus holes, each ring's vector area (Newell) — exact for planar rings.
double vertex_area(const Geometry& g);

// A solid of the tileset frame that annotations are filtered and counted by: an oriented box (a
// tile's bounding volume, a box zone) or a vertical prism over a polygon footprint (a zone).
struct Region {
    enum class Kind { box, prism };
    Kind kind = Kind::box;
    Point3 center{};                     // box: centre and three orthogonal half axes
    std::array<Point3, 3> half_axes{};
    std::vector<std::array<double, 2>> footprint;  // prism: polygon in x, y (not closed)
    double zmin = 0, zmax = 0;           // prism: height range
};

// An oriented box; zero half axes (a flat tile) get a tiny thickness so the box stays a solid.
Region box_region(const Point3& center, const std::array<Point3, 3>& half_axes);
Region box_region(const Box3& box);
// Throws GeometryError for fewer than 3 points, non-finite values or zmin > zmax.
Region prism_region(std::vector<std::array<double, 2>> footprint, double zmin, double zmax);
Box3 bounds(const Region& r);
// Whether the geometry (point, polyline, or polygon as a surface with its holes) meets the solid.
bool intersects(const Region& r, const Geometry& g);
// Whether two axis-aligned boxes meet (touching counts).
bool overlaps(const Box3& a, const Box3& b);

}  // namespace tessera::server
