#include "tessera/builder/position_step.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>

namespace tessera {

void PositionStepSample::add(const Mesh& part, std::uint64_t total_triangles) {
    const std::uint64_t stride = std::max<std::uint64_t>(1, total_triangles / std::max<std::size_t>(limit_, 1));
    const std::size_t n = part.triangle_count();
    for (std::uint64_t t = (stride - seen_ % stride) % stride; t < n && triangles() < limit_; t += stride)
        for (int c = 0; c < 3; ++c)
            for (int k = 0; k < 3; ++k)
                corners_.push_back(part.origin[std::size_t(k)] + double(part.positions[3 * std::size_t(part.indices[3 * t + std::size_t(c)]) + std::size_t(k)]));
    seen_ += n;
}

double collapsed_share(const PositionStepSample& sample, double step) {
    const std::vector<double>& p = sample.corners();
    std::size_t collapsed = 0, counted = 0;
    for (std::size_t t = 0; t < sample.triangles(); ++t) {
        const double* c = &p[9 * t];
        const double u[3] = {c[3] - c[0], c[4] - c[1], c[5] - c[2]}, v[3] = {c[6] - c[0], c[7] - c[1], c[8] - c[2]};
        const double area = std::abs(u[1] * v[2] - u[2] * v[1]) + std::abs(u[2] * v[0] - u[0] * v[2]) + std::abs(u[0] * v[1] - u[1] * v[0]);
        if (area == 0) continue;  // the source's own
        ++counted;
        // On the grid the corners are integers: the cross product is exact.
        std::int64_t q[9];
        for (int i = 0; i < 9; ++i) q[i] = std::llround(c[i] / step);
        const std::int64_t a[3] = {q[3] - q[0], q[4] - q[1], q[5] - q[2]}, b[3] = {q[6] - q[0], q[7] - q[1], q[8] - q[2]};
        collapsed += a[1] * b[2] == a[2] * b[1] && a[2] * b[0] == a[0] * b[2] && a[0] * b[1] == a[1] * b[0];
    }
    return counted > 0 ? double(collapsed) / double(counted) : 0.0;
}

double median_edge(const PositionStepSample& sample) {
    const std::vector<double>& p = sample.corners();
    std::vector<double> edges;
    edges.reserve(3 * sample.triangles());
    for (std::size_t t = 0; t < sample.triangles(); ++t)
        for (int e = 0; e < 3; ++e) {
            const double* a = &p[9 * t + 3 * std::size_t(e)];
            const double* b = &p[9 * t + 3 * std::size_t((e + 1) % 3)];
            edges.push_back(std::hypot(b[0] - a[0], b[1] - a[1], b[2] - a[2]));
        }
    if (edges.empty()) return 0;
    std::nth_element(edges.begin(), edges.begin() + std::ptrdiff_t(edges.size() / 2), edges.end());
    return edges[edges.size() / 2];
}

PositionStepChoice choose_position_step(const PositionStepSample& sample, double max_collapsed) {
    PositionStepChoice choice;
    choice.median_edge = median_edge(sample);
    if (!(choice.median_edge > 0)) return choice;  // nothing to measure: the 0.1 mm default
    const double finest = choice.median_edge / 1024;
    while (choice.step > choice.median_edge / 8 && choice.step / 2 >= finest) choice.step /= 2;
    choice.collapsed_share = collapsed_share(sample, choice.step);
    while (choice.collapsed_share > max_collapsed && choice.step / 2 >= finest) {
        choice.step /= 2;
        choice.collapsed_share = collapsed_share(sample, choice.step);
    }
    return choice;
}

}  // namespace tessera
