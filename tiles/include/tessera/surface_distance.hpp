// Distances between triangle surfaces: the basis of measured geometric error.
#pragma once

#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include <Eigen/Core>

namespace tessera {

// Closest-point distance queries against a triangle soup (Embree BVH point queries, distances in
// double). Queries are const and safe to run from several threads once constructed.
class SurfaceDistance {
public:
    SurfaceDistance(std::span<const float> positions, std::span<const std::uint32_t> indices);
    ~SurfaceDistance();
    SurfaceDistance(const SurfaceDistance&) = delete;
    SurfaceDistance& operator=(const SurfaceDistance&) = delete;

    double distance(const Eigen::Vector3d& point) const;
    bool empty() const;

private:
    struct Impl;
    std::unique_ptr<Impl> impl_;
};

// Where to sample a surface: `all` takes each triangle's corners, centroid and edge midpoints;
// `vertices` only the corners (for a surface whose deviation peaks at its vertices: the finer one);
// `interior` only centroids and midpoints (for a surface whose vertices lie on the other one).
enum class Sampling { all, vertices, interior };

// Points on the surface, thinned to at most `max_samples` by a fixed stride (deterministic).
std::vector<Eigen::Vector3d> sample_surface(std::span<const float> positions, std::span<const std::uint32_t> indices,
                                            std::size_t max_samples, Sampling sampling = Sampling::all);

// Largest distance from the samples to the surface (parallel).
double max_distance(std::span<const Eigen::Vector3d> samples, const SurfaceDistance& to);

// Sampled two-sided Hausdorff distance between surfaces A and B (max of both one-sided maxima).
double hausdorff_distance(std::span<const float> positions_a, std::span<const std::uint32_t> indices_a,
                          std::span<const float> positions_b, std::span<const std::uint32_t> indices_b,
                          std::size_t max_samples = 200000);

}  // namespace tessera
