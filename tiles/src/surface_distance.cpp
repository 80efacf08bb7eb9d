#include "tessera/surface_distance.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <CGAL/AABB_traits.h>
#include <CGAL/AABB_tree.h>
#include <CGAL/AABB_triangle_primitive.h>
#include <CGAL/Simple_cartesian.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_reduce.h>

namespace tessera {

namespace {
using Kernel = CGAL::Simple_cartesian<double>;
using Triangle = Kernel::Triangle_3;
using Primitive = CGAL::AABB_triangle_primitive<Kernel, std::vector<Triangle>::const_iterator>;
using Tree = CGAL::AABB_tree<CGAL::AABB_traits<Kernel, Primitive>>;

Kernel::Point_3 point(std::span<const float> p, std::uint32_t v) {
    return {p[3 * std::size_t(v)], p[3 * std::size_t(v) + 1], p[3 * std::size_t(v) + 2]};
}
}  // namespace

struct SurfaceDistance::Impl {
    std::vector<Triangle> triangles;
    Tree tree;
};

SurfaceDistance::SurfaceDistance(std::span<const float> positions, std::span<const std::uint32_t> indices)
    : impl_(std::make_unique<Impl>()) {
    impl_->triangles.reserve(indices.size() / 3);
    for (std::size_t t = 0; t + 2 < indices.size(); t += 3) {
        Triangle tri(point(positions, indices[t]), point(positions, indices[t + 1]), point(positions, indices[t + 2]));
        if (!tri.is_degenerate()) impl_->triangles.push_back(tri);
    }
    if (impl_->triangles.empty()) return;
    impl_->tree.insert(impl_->triangles.cbegin(), impl_->triangles.cend());
    // Build eagerly: lazy construction inside a const query would race between threads.
    impl_->tree.build();
    impl_->tree.accelerate_distance_queries();
}

SurfaceDistance::~SurfaceDistance() = default;

bool SurfaceDistance::empty() const { return impl_->triangles.empty(); }

double SurfaceDistance::distance(const Eigen::Vector3d& p) const {
    if (empty()) return INFINITY;
    return std::sqrt(impl_->tree.squared_distance(Kernel::Point_3(p.x(), p.y(), p.z())));
}

std::vector<Eigen::Vector3d> sample_surface(std::span<const float> positions, std::span<const std::uint32_t> indices,
                                            std::size_t max_samples, Sampling sampling) {
    const std::size_t triangles = indices.size() / 3;
    const bool corners = sampling != Sampling::interior, interior = sampling != Sampling::vertices;
    const std::size_t per_triangle = (corners ? 3 : 0) + (interior ? 4 : 0);
    // Thin by whole triangles, so that every kind of point survives whatever the stride.
    const std::size_t wanted = std::max<std::size_t>(max_samples, 1);
    const std::size_t stride = std::max<std::size_t>(1, (triangles * per_triangle + wanted - 1) / wanted);
    std::vector<Eigen::Vector3d> samples;
    samples.reserve(std::min(triangles * per_triangle, max_samples + per_triangle));
    auto vertex = [&](std::uint32_t v) {
        return Eigen::Vector3d(positions[3 * std::size_t(v)], positions[3 * std::size_t(v) + 1], positions[3 * std::size_t(v) + 2]);
    };
    for (std::size_t t = 0; t < triangles; t += stride) {
        const Eigen::Vector3d a = vertex(indices[3 * t]), b = vertex(indices[3 * t + 1]), c = vertex(indices[3 * t + 2]);
        if (corners) samples.insert(samples.end(), {a, b, c});
        if (interior) samples.insert(samples.end(), {(a + b + c) / 3.0, (a + b) * 0.5, (b + c) * 0.5, (c + a) * 0.5});
    }
    if (samples.size() > max_samples) samples.resize(max_samples);
    return samples;
}

double max_distance(std::span<const Eigen::Vector3d> samples, const SurfaceDistance& to) {
    if (samples.empty()) return 0.0;
    return tbb::parallel_reduce(
        tbb::blocked_range<std::size_t>(0, samples.size(), 1024), 0.0,
        [&](const tbb::blocked_range<std::size_t>& range, double worst) {
            for (std::size_t i = range.begin(); i != range.end(); ++i) worst = std::max(worst, to.distance(samples[i]));
            return worst;
        },
        [](double a, double b) { return std::max(a, b); });
}

double hausdorff_distance(std::span<const float> positions_a, std::span<const std::uint32_t> indices_a,
                          std::span<const float> positions_b, std::span<const std::uint32_t> indices_b,
                          std::size_t max_samples) {
    SurfaceDistance a(positions_a, indices_a), b(positions_b, indices_b);
    if (a.empty() || b.empty()) return a.empty() && b.empty() ? 0.0 : INFINITY;
    return std::max(max_distance(sample_surface(positions_a, indices_a, max_samples), b),
                    max_distance(sample_surface(positions_b, indices_b, max_samples), a));
}

}  // namespace tessera
