// The Draco position step of the leaves, from the input: a fixed step collapses the triangles of a
// small, finely scanned object (coins, inscriptions) into zero area, where it costs a large scan
// bytes it needs no more than the default's.
#pragma once

#include <cstddef>
#include <vector>

#include "tessera/mesh.hpp"

namespace tessera {

// Up to `limit` triangles of the input, taken every stride-th over all the parts added.
class PositionStepSample {
public:
    explicit PositionStepSample(std::size_t limit = 1 << 18) : limit_(limit) {}
    // `total_triangles`: of the whole input, so that the stride spans all its parts.
    void add(const Mesh& part, std::uint64_t total_triangles);
    std::size_t triangles() const { return corners_.size() / 9; }
    const std::vector<double>& corners() const { return corners_; }  // 9 per triangle, in the build frame

private:
    std::size_t limit_;
    std::uint64_t seen_ = 0;
    std::vector<double> corners_;
};

// Share of the sampled triangles with an area that lose it when their corners are rounded to a grid
// of `step` (their corners then coincide or lie on a line).
double collapsed_share(const PositionStepSample& sample, double step);

// Median edge length of the sampled triangles.
double median_edge(const PositionStepSample& sample);

struct PositionStepChoice {
    double step = 1e-4;
    double median_edge = 0;
    double collapsed_share = 0;  // of the sample, at `step`
};

// The default step: 0.1 mm, halved while it exceeds an eighth of the median edge or collapses
// more than `max_collapsed` of the triangles, down to a thousandth of the median edge.
PositionStepChoice choose_position_step(const PositionStepSample& sample, double max_collapsed = 1e-4);

}  // namespace tessera
