#pragma once
// Measurements on the full-resolution surface: the leaf tiles under an annotation are read and the
// polygon's area is taken on the mesh it drapes (clip every triangle to the polygon's prism along
// the polygon's plane normal, sum the clipped 3D areas) and a polyline's length along the mesh
// (dense samples of each segment moved to their closest surface point, then summed).
#include "tessera/server/geometry.hpp"

#include <cstdint>
#include <filesystem>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace tessera::server {

// The work one measurement may do, so that no geometry can hold a worker for long: triangles of
// full-resolution surface loaded under it, closest-point tests for a line's samples, and
// triangle-by-ring-vertex tests for a polygon. Past one, MeasureTooLarge.
inline constexpr std::size_t kMaxSurfaceTriangles = 2'000'000;
inline constexpr std::size_t kMaxLineTests = 50'000'000;
inline constexpr std::size_t kMaxPolygonTests = 200'000'000;

// How far a drawn vertex may lie from the full-resolution surface and still be measured on it.
// The viewer picks on the tiles it shows, which at working distance lie within a few centimetres
// of the leaves; a wrong frame (source coordinates, a missing origin) is off by metres.
inline constexpr double kOnSurfaceTolerance = 0.05;

// Says which limit the geometry passes; the API answers 413.
struct MeasureTooLarge : std::runtime_error {
    using std::runtime_error::runtime_error;
};

// Triangles in the tileset's frame (below the root transform), in double.
struct SurfacePatch {
    std::vector<double> positions;  // 3 per vertex
    std::vector<std::uint32_t> indices;
    std::size_t tiles = 0;
};

struct SurfaceMeasurement {
    double area = 0;     // m², polygons
    double length = 0;   // m, polylines
    std::size_t triangles = 0;  // triangles that contributed
};

// Leaf tiles (glb content, nodes without children) of a tileset whose bounding volume meets `box`
// grown by `margin`. Child transforms are applied; the root's own transform (to ECEF) is not, since
// annotations live in the tileset's local metric frame. Throws std::runtime_error on unreadable tiles,
// MeasureTooLarge past kMaxSurfaceTriangles.
SurfacePatch load_leaf_surface(const std::filesystem::path& tileset_json, const Box3& box, double margin);

// nullopt when the surface has no triangle under the geometry (nothing to drape on). Throws
// MeasureTooLarge past the limits above, WorkTimeout past the thread's WorkDeadline.
std::optional<SurfaceMeasurement> measure_on_surface(const Geometry& geometry, const SurfacePatch& surface);

// The vertex of `geometry` farthest from the surface (index over all its rings' vertices in
// order, from 0) and its distance; HUGE_VAL when the patch has no triangle. Throws WorkTimeout.
struct FarthestVertex {
    std::size_t index = 0;
    Point3 point{};
    double distance = 0;
};
FarthestVertex farthest_vertex(const Geometry& geometry, const SurfacePatch& surface);

}  // namespace tessera::server
