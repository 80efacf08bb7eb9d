// Distances between triangle surfaces: the basis of measured geometric error.
#pragma once

#include <cmath>
#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include <Eigen/Core>

namespace tessera {

// A contiguous run [first, last) of the constructor's triangles: queries restricted to it see only
// those (one structure over a whole mesh serves every tile whose triangles are a run of it).
struct TriangleRange {
    std::uint32_t first = 0, last = UINT32_MAX;
    bool contains(std::uint32_t t) const { return t >= first && t < last; }
};

// Closest-point distance queries against a triangle soup (Embree BVH point queries, distances in
// double). Queries are const and safe to run from several threads once constructed.
class SurfaceDistance {
public:
    SurfaceDistance(std::span<const float> positions, std::span<const std::uint32_t> indices);
    ~SurfaceDistance();
    SurfaceDistance(const SurfaceDistance&) = delete;
    SurfaceDistance& operator=(const SurfaceDistance&) = delete;

    double distance(const Eigen::Vector3d& point, TriangleRange range = {}) const;
    bool empty() const;

    // Whether some triangle (of `range`) lies within `radius` of the point: the search stops at the
    // first one found, so it costs far less than the distance when the answer is yes.
    bool within(const Eigen::Vector3d& point, double radius, TriangleRange range = {}) const;
    // A triangle near_bound() found, to be tried first for a neighbouring point (consecutive points
    // of a lattice, or a mesh's vertices in index order, are neighbours on the surface, so the
    // triangle that answered one very often answers the next).
    struct Hint {
        std::uint32_t primitive = UINT32_MAX;  // the structure's own numbering; UINT32_MAX: none
        bool operator==(const Hint&) const = default;
    };
    // The same search, handing back the distance to the triangle it found (an upper bound of the
    // point's distance, at most `radius`), or INFINITY when none lies within `radius`. The
    // `hints` (those of `range`) are tried first, with the same exact distance; `found`, when
    // given, is set to the triangle that answered (left as it is when none did).
    double near_bound(const Eigen::Vector3d& point, double radius, TriangleRange range = {},
                      std::span<const Hint> hints = {}, Hint* found = nullptr) const;

    // The closest point itself: its triangle (index into the constructor's triangles) and the
    // barycentrics of corners 1 and 2; distance INFINITY when the surface is empty.
    struct Closest {
        double distance = INFINITY;
        std::uint32_t triangle = 0;
        double u = 0, v = 0;
    };
    Closest closest(const Eigen::Vector3d& point, TriangleRange range = {}) const;

private:
    struct Impl;
    std::unique_ptr<Impl> impl_;
};

// First-hit ray casts against a triangle soup (Embree). Queries are const and thread-safe.
class RayCaster {
public:
    RayCaster(std::span<const float> positions, std::span<const std::uint32_t> indices);
    ~RayCaster();
    RayCaster(const RayCaster&) = delete;
    RayCaster& operator=(const RayCaster&) = delete;

    struct Hit {
        double distance = INFINITY;  // along the (unit) direction; INFINITY when nothing is hit
        std::uint32_t triangle = 0;  // index into the constructor's triangles
        double u = 0, v = 0;         // barycentrics of corners 1 and 2
        bool found() const { return distance < INFINITY; }
    };
    // Nearest hit along origin + t·direction for t in [t_min, t_max], among `range` only.
    Hit cast(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction, double t_min = 0,
             double t_max = INFINITY, TriangleRange range = {}) const;

private:
    struct Impl;
    std::unique_ptr<Impl> impl_;
};

// Where to sample a surface: `all` takes each triangle's corners, centroid and edge midpoints;
// `vertices` only the corners (for a surface whose deviation peaks at its vertices: the finer one);
// `interior` only centroids and midpoints (for a surface whose vertices lie on the other one);
// `dense` the 12 points of a barycentric lattice of step 1/4 other than the corners (the same, for
// large triangles whose deviation can peak anywhere inside).
enum class Sampling { all, vertices, interior, dense };

// Points on the surface, thinned to at most `max_samples` by a fixed stride (deterministic).
std::vector<Eigen::Vector3d> sample_surface(std::span<const float> positions, std::span<const std::uint32_t> indices,
                                            std::size_t max_samples, Sampling sampling = Sampling::all);

// Largest distance from the samples to the surface (or its triangles in `range`; parallel), and at
// least `at_least`. Exact (the same as the largest of every sample's distance): a strided subset is
// measured first, and any other sample only has its distance computed if no triangle lies within
// the largest so far, nor its bound (`bounds`, when given: an upper bound of each sample's
// distance) is within it.
double max_distance(std::span<const Eigen::Vector3d> samples, const SurfaceDistance& to, TriangleRange range = {},
                    double at_least = 0, std::span<const double> bounds = {});

// Largest distance from a surface (`indices` into `positions`) to `to` (or its triangles in
// `range`), exact at its vertices and, between them, on a barycentric lattice as fine as a finer
// surface's triangles of mean area `reference_triangle_area` (that surface's detail can peak
// anywhere under a large triangle): 2–64 steps per triangle along its longest edge (so slivers are
// sampled along their length too), coarsened until at most `limit` points in all. The result is
// the largest distance of any point of lattice_points(); most points need no distance, only a
// triangle of `to` within the largest so far (the distance is 1-Lipschitz: a point near a corner
// or near the last point queried needs not even that). A known lower bound `at_least` of the
// result (another direction's maximum, measured first) lets more points go without a distance:
// the result is then the larger of the two. `Corners::on_surface` says that every vertex of the
// surface is a vertex of `to`'s triangles in `range` (a simplification of them, as the builder's
// tiles are), so their distance, 0, is known without a query.
enum class Corners { measure, on_surface };
double lattice_max_distance(std::span<const float> positions, std::span<const std::uint32_t> indices,
                            double reference_triangle_area, std::size_t limit, const SurfaceDistance& to,
                            TriangleRange range = {}, double at_least = 0, Corners corners = Corners::measure);

// The points lattice_max_distance() measures, corners included (shared corners once per triangle).
std::vector<Eigen::Vector3d> lattice_points(std::span<const float> positions, std::span<const std::uint32_t> indices,
                                            double reference_triangle_area, std::size_t limit);

// Sampled two-sided Hausdorff distance between surfaces A and B (max of both one-sided maxima).
double hausdorff_distance(std::span<const float> positions_a, std::span<const std::uint32_t> indices_a,
                          std::span<const float> positions_b, std::span<const std::uint32_t> indices_b,
                          std::size_t max_samples = 200000);

}  // namespace tessera
