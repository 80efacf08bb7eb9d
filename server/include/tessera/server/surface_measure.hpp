#pragma once
// Measurements on the full-resolution surface: the leaf tiles under an annotation are read and the
// polygon's area is taken on the mesh it drapes (clip every triangle to the polygon's prism along
// the polygon's plane normal, sum the clipped 3D areas) and a polyline's length along the mesh
// (dense samples of each segment moved to their closest surface point, then summed).
#include "tessera/server/geometry.hpp"

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

namespace tessera::server {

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
// annotations live in the tileset's local metric frame. Throws std::runtime_error on unreadable tiles.
SurfacePatch load_leaf_surface(const std::filesystem::path& tileset_json, const Box3& box, double margin);

// nullopt when the surface has no triangle under the geometry (nothing to drape on).
std::optional<SurfaceMeasurement> measure_on_surface(const Geometry& geometry, const SurfacePatch& surface);

}  // namespace tessera::server
