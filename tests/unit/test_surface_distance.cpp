// SurfaceDistance, sample_surface and hausdorff_distance against closed-form answers.
#include "tessera/surface_distance.hpp"

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <random>
#include <set>
#include <stdexcept>

namespace {

struct Soup {
    std::vector<float> positions;
    std::vector<std::uint32_t> indices;
};

// (n+1)² vertices from `point(i/n, j/n)`, two triangles per quad.
Soup grid(int n, const std::function<std::array<double, 3>(double, double)>& point) {
    Soup s;
    for (int j = 0; j <= n; ++j)
        for (int i = 0; i <= n; ++i) {
            auto p = point(double(i) / n, double(j) / n);
            s.positions.insert(s.positions.end(), {float(p[0]), float(p[1]), float(p[2])});
        }
    auto id = [n](int i, int j) { return std::uint32_t(j * (n + 1) + i); };
    for (int j = 0; j < n; ++j)
        for (int i = 0; i < n; ++i) {
            s.indices.insert(s.indices.end(), {id(i, j), id(i + 1, j), id(i + 1, j + 1)});
            s.indices.insert(s.indices.end(), {id(i, j), id(i + 1, j + 1), id(i, j + 1)});
        }
    return s;
}

Soup plane(int n, float z) {
    return grid(n, [z](double u, double v) { return std::array<double, 3>{2 * u, 3 * v, z}; });
}

double plane_distance(const Soup& s, const Eigen::Vector3d& p) {
    return tessera::SurfaceDistance(s.positions, s.indices).distance(p);
}

TEST(SurfaceDistance, PointToPlane) {
    const Soup p = plane(4, 0.0f);
    tessera::SurfaceDistance d(p.positions, p.indices);
    EXPECT_FALSE(d.empty());
    EXPECT_NEAR(d.distance({1.0, 1.0, 0.7}), 0.7, 1e-12);
    EXPECT_NEAR(d.distance({0.3, 2.9, -0.25}), 0.25, 1e-12);
    EXPECT_NEAR(d.distance({5.0, 1.0, 0.0}), 3.0, 1e-12);  // beyond the edge x = 2
    EXPECT_NEAR(d.distance({-3.0, -4.0, 0.0}), 5.0, 1e-12);  // nearest is the corner
}

// Two parallel planes in one structure: a query within the far plane's triangles sees only them,
// even where the near plane is closer (one structure serves every tile of a tree this way).
TEST(SurfaceDistance, QueriesWithinATriangleRangeSeeOnlyThoseTriangles) {
    Soup both = plane(8, 0.0f);
    const Soup far = plane(8, 0.5f);
    const auto near_triangles = std::uint32_t(both.indices.size() / 3);
    const auto base = std::uint32_t(both.positions.size() / 3);
    both.positions.insert(both.positions.end(), far.positions.begin(), far.positions.end());
    for (std::uint32_t v : far.indices) both.indices.push_back(base + v);
    const auto all = std::uint32_t(both.indices.size() / 3);
    const tessera::SurfaceDistance d(both.positions, both.indices);
    const tessera::RayCaster rays(both.positions, both.indices);
    for (const Eigen::Vector3d p : {Eigen::Vector3d(1.0, 1.0, 0.01), Eigen::Vector3d(0.3, 2.9, -0.2), Eigen::Vector3d(4.0, 1.0, 0.1)}) {
        EXPECT_NEAR(d.distance(p), d.distance(p, {0, near_triangles}), 1e-12);
        EXPECT_NEAR(d.distance(p, {near_triangles, all}), plane_distance(far, p), 1e-9);
        EXPECT_GE(d.closest(p, {near_triangles, all}).triangle, near_triangles);
    }
    const Eigen::Vector3d up(0, 0, 1);
    EXPECT_NEAR(rays.cast({1.0, 1.0, -1.0}, up).distance, 1.0, 1e-6);
    EXPECT_NEAR(rays.cast({1.0, 1.0, -1.0}, up, 0, INFINITY, {near_triangles, all}).distance, 1.5, 1e-6);
    EXPECT_FALSE(rays.cast({1.0, 1.0, -1.0}, up, 0, 1.2, {near_triangles, all}).found());
    // within(): whether a triangle of the range lies within the radius.
    const Eigen::Vector3d p(1.0, 1.0, 0.125);
    EXPECT_TRUE(d.within(p, 0.126));
    EXPECT_FALSE(d.within(p, 0.124));
    EXPECT_FALSE(d.within(p, 0.37, {near_triangles, all})) << "the near plane is outside the range";
    EXPECT_TRUE(d.within(p, 0.38, {near_triangles, all}));
    EXPECT_TRUE(d.within({5.0, 1.0, 0.0}, 3.0 + 1e-9));  // beyond the edge x = 2
    EXPECT_FALSE(d.within({5.0, 1.0, 0.0}, 3.0 - 1e-9));
    EXPECT_FALSE(d.within(p, -1.0));
    // near_bound(): the distance to a triangle of the range within the radius, else infinity.
    EXPECT_NEAR(d.near_bound(p, 0.126), 0.125, 1e-9);
    EXPECT_EQ(d.near_bound(p, 0.124), INFINITY);
    EXPECT_EQ(d.near_bound(p, 0.37, {near_triangles, all}), INFINITY) << "the near plane is outside the range";
    EXPECT_NEAR(d.near_bound(p, 0.38, {near_triangles, all}), 0.375, 1e-9);
    EXPECT_EQ(d.near_bound(p, -1.0), INFINITY);
}

// What near_bound's answer means against the exact distance: within the radius, a triangle's
// distance (at least the distance, at most the radius) and a triangle found; beyond, infinity.
// Returns -1, 0 or 1: the point was within, too close to the radius to tell, or beyond.
int expect_bound_meaning(double exact, double bound, double r, const tessera::SurfaceDistance::Hint& found, int i, double tolerance) {
    if (exact <= r - tolerance) {
        EXPECT_GE(bound, exact - tolerance) << "point " << i;
        EXPECT_LE(bound, r) << "point " << i;
        EXPECT_NE(found.primitive, UINT32_MAX) << "point " << i;
        return -1;
    }
    if (exact > r + tolerance) {
        EXPECT_EQ(bound, INFINITY) << "point " << i;
        return 1;
    }
    return 0;
}

// near_bound agrees with distance, whatever triangles it is given to try first (those earlier
// queries found, inside a range or not, and hints of no triangle): within the radius it is a
// triangle's distance, so at least the distance and at most the radius; beyond, infinity.
TEST(SurfaceDistance, NearBoundBoundsTheDistance) {
    const Soup wavy = grid(30, [](double u, double v) { return std::array<double, 3>{u, v, 0.05 * std::sin(9 * u) * std::cos(7 * v)}; });
    const tessera::SurfaceDistance d(wavy.positions, wavy.indices);
    const auto triangles = std::uint32_t(wavy.indices.size() / 3);
    std::mt19937 random(5);
    std::uniform_real_distribution<double> coordinate(-0.2, 1.2), radius(0.0, 0.3);
    int within = 0, beyond = 0;
    std::array<tessera::SurfaceDistance::Hint, 3> hints{};
    for (int i = 0; i < 3000; ++i) {
        const Eigen::Vector3d p(coordinate(random), coordinate(random), 0.5 * coordinate(random) - 0.25);
        const double r = radius(random);
        const tessera::TriangleRange range = i % 3 == 0 ? tessera::TriangleRange{triangles / 4, triangles / 2} : tessera::TriangleRange{};
        tessera::SurfaceDistance::Hint found;
        const double exact = d.distance(p, range), bound = d.near_bound(p, r, range, hints, &found);
        if (i % 7 == 0) hints[2] = {std::uint32_t(10 * triangles)};  // no such triangle
        if (found.primitive != UINT32_MAX) hints[i % 2] = found;
        const int side = expect_bound_meaning(exact, bound, r, found, i, 1e-12);
        within += side < 0, beyond += side > 0;
    }
    EXPECT_GT(within, 300);
    EXPECT_GT(beyond, 300);
}

// From a hint far from the point, near_bound walks across edges towards it (before it searches):
// on a grid with a fin on one of its edges (three triangles there, so no neighbour across it), a
// degenerate triangle and a range that cuts the grid in two, the bound keeps its meaning whatever
// the hint.
TEST(SurfaceDistance, NearBoundWalksTowardsThePoint) {
    Soup s = plane(20, 0.0f);
    const auto nv = std::uint32_t(s.positions.size() / 3);
    s.positions.insert(s.positions.end(), {1.0f, 1.5f, 0.4f, 1.0f, 1.5f, 0.0f});  // a fin on the grid's edge (10,10)-(11,10)
    const std::uint32_t a = 10 * 21 + 10, b = 10 * 21 + 11;
    s.indices.insert(s.indices.end(), {a, b, nv});
    s.indices.insert(s.indices.end(), {a, a, nv + 1});  // degenerate: dropped
    const tessera::SurfaceDistance d(s.positions, s.indices);
    const auto triangles = std::uint32_t(s.indices.size() / 3);
    std::mt19937 random(11);
    std::uniform_real_distribution<double> x(-0.1, 2.1), y(-0.1, 3.1), z(-0.3, 0.5), radius(0.0, 0.4);
    std::uniform_int_distribution<std::uint32_t> any(0, triangles - 1);
    int within = 0;
    for (int i = 0; i < 4000; ++i) {
        const Eigen::Vector3d p(x(random), y(random), z(random));
        const double r = radius(random);
        const tessera::TriangleRange range = i % 2 ? tessera::TriangleRange{0, triangles / 2} : tessera::TriangleRange{};
        const std::array<tessera::SurfaceDistance::Hint, 1> hint{{{any(random)}}};
        tessera::SurfaceDistance::Hint found;
        const double exact = d.distance(p, range), bound = d.near_bound(p, r, range, hint, &found);
        within += expect_bound_meaning(exact, bound, r, found, i, 1e-9) < 0;
    }
    EXPECT_GT(within, 1000);
    // A point just above the grid, from a hint at its other end.
    tessera::SurfaceDistance::Hint found;
    const std::array<tessera::SurfaceDistance::Hint, 1> far{{{2 * (2 * 20 + 3)}}};
    EXPECT_NEAR(d.near_bound(Eigen::Vector3d(0.55, 0.76, 0.01), 0.02, {}, far, &found), 0.01, 1e-6);
    EXPECT_NE(found.primitive, UINT32_MAX);
}

// max_distance skips samples by early-out queries and by their bounds, and still returns the
// largest distance of all, whatever the order the samples come in.
TEST(SurfaceDistance, MaxDistanceIsTheLargestOfAllSamples) {
    const Soup wavy = grid(40, [](double u, double v) { return std::array<double, 3>{u, v, 0.05 * std::sin(9 * u) * std::cos(7 * v)}; });
    const Soup z0 = plane(3, 0.0f);
    const tessera::SurfaceDistance flat(z0.positions, z0.indices);
    std::vector<Eigen::Vector3d> samples;
    double expected = 0;
    for (std::size_t v = 0; v < wavy.positions.size() / 3; ++v) {
        samples.emplace_back(wavy.positions[3 * v], wavy.positions[3 * v + 1], wavy.positions[3 * v + 2]);
        expected = std::max(expected, flat.distance(samples.back()));
    }
    EXPECT_NEAR(tessera::max_distance(samples, flat), expected, 1e-12);
    std::reverse(samples.begin(), samples.end());
    EXPECT_NEAR(tessera::max_distance(samples, flat), expected, 1e-12);
    EXPECT_NEAR(tessera::max_distance(samples, flat, {}, 1.0), 1.0, 1e-12) << "at least at_least";
    // Bounds that are true upper bounds change nothing; a bound within the maximum skips a sample.
    std::vector<double> bounds(samples.size());
    for (std::size_t i = 0; i < samples.size(); ++i) bounds[i] = std::abs(samples[i].z()) + 0.01;
    EXPECT_NEAR(tessera::max_distance(samples, flat, {}, 0, bounds), expected, 1e-12);
    std::vector<double> zero(samples.size(), 0.0);
    EXPECT_NEAR(tessera::max_distance(samples, flat, {}, 0.001, zero), 0.001, 1e-12) << "every sample bounded by 0";
    EXPECT_THROW(tessera::max_distance(samples, flat, {}, 0, std::span<const double>(bounds).first(3)), std::invalid_argument);
    EXPECT_EQ(tessera::max_distance({}, flat, {}, 0.5), 0.5);
}

// A coarse surface over a fine wavy one, both ways round and within a range: the lattice's
// maximum is the largest distance of every one of its points, however few are queried.
TEST(SurfaceDistance, LatticeMaxDistanceIsTheLargestOfItsPoints) {
    const Soup wavy = grid(48, [](double u, double v) { return std::array<double, 3>{u, v, 0.04 * std::sin(11 * u) * std::cos(8 * v)}; });
    const Soup coarse = grid(5, [](double u, double v) { return std::array<double, 3>{u, v, 0.01 * u}; });
    const double fine_area = 1.0 / (2 * 48 * 48);
    const tessera::SurfaceDistance to_wavy(wavy.positions, wavy.indices), to_coarse(coarse.positions, coarse.indices);
    auto brute = [](const std::vector<Eigen::Vector3d>& points, const tessera::SurfaceDistance& to, tessera::TriangleRange range) {
        double worst = 0;
        for (const auto& p : points) worst = std::max(worst, to.distance(p, range));
        return worst;
    };
    const auto coarse_points = tessera::lattice_points(coarse.positions, coarse.indices, fine_area, 800000);
    ASSERT_GT(coarse_points.size(), 50u * coarse.indices.size() / 3) << "as fine as the wavy surface's triangles";
    EXPECT_EQ(tessera::lattice_max_distance(coarse.positions, coarse.indices, fine_area, 800000, to_wavy),
              brute(coarse_points, to_wavy, {}));
    // Against half of the wavy surface only: points over the other half are far from it.
    const tessera::TriangleRange half{0, std::uint32_t(wavy.indices.size() / 6)};
    const double far = tessera::lattice_max_distance(coarse.positions, coarse.indices, fine_area, 800000, to_wavy, half);
    EXPECT_EQ(far, brute(coarse_points, to_wavy, half));
    EXPECT_GT(far, 0.4);
    // A limit coarsens the lattice, and the answer is still that of its points.
    const auto few = tessera::lattice_points(coarse.positions, coarse.indices, fine_area, 2000);
    EXPECT_LE(few.size(), 2000u);
    EXPECT_EQ(tessera::lattice_max_distance(coarse.positions, coarse.indices, fine_area, 2000, to_wavy), brute(few, to_wavy, {}));
    // The fine surface against the coarse one: its lattice is its vertices and a few more.
    const auto wavy_points = tessera::lattice_points(wavy.positions, wavy.indices, fine_area, 800000);
    EXPECT_EQ(tessera::lattice_max_distance(wavy.positions, wavy.indices, fine_area, 800000, to_coarse),
              brute(wavy_points, to_coarse, {}));
}

// A coarse grid whose vertices are the fine wavy grid's (every sixth): with Corners::on_surface
// their known 0 stands for their queries, and the answer is still the largest of the lattice's
// points; a surface whose corners are off the reference still needs them measured.
TEST(SurfaceDistance, LatticeCornersOnTheSurfaceNeedNoQuery) {
    auto wave = [](double u, double v) { return std::array<double, 3>{u, v, 0.04 * std::sin(11 * u) * std::cos(8 * v)}; };
    const Soup wavy = grid(48, wave), coarse = grid(8, wave);
    const double fine_area = 1.0 / (2 * 48 * 48);
    const tessera::SurfaceDistance to_wavy(wavy.positions, wavy.indices);
    double worst = 0;
    for (std::size_t v = 0; v < coarse.positions.size() / 3; ++v)
        EXPECT_EQ(to_wavy.distance({coarse.positions[3 * v], coarse.positions[3 * v + 1], coarse.positions[3 * v + 2]}), 0.0);
    for (const auto& p : tessera::lattice_points(coarse.positions, coarse.indices, fine_area, 800000))
        worst = std::max(worst, to_wavy.distance(p));
    ASSERT_GT(worst, 1e-3);
    EXPECT_EQ(tessera::lattice_max_distance(coarse.positions, coarse.indices, fine_area, 800000, to_wavy, {}, 0,
                                            tessera::Corners::on_surface), worst);
    EXPECT_EQ(tessera::lattice_max_distance(coarse.positions, coarse.indices, fine_area, 800000, to_wavy), worst);
    // Lifted off the surface by 0.5, the corners are the farthest points: measured, they count.
    Soup lifted = coarse;
    for (std::size_t v = 0; v < lifted.positions.size() / 3; ++v) lifted.positions[3 * v + 2] += 0.5f;
    EXPECT_GT(tessera::lattice_max_distance(lifted.positions, lifted.indices, fine_area, 800000, to_wavy), 0.45);
}

// The triangles tried first are those that answered neighbouring points: a wrong one would skip a
// point that raises the maximum. Two sheets 0.3 apart, each wavy (the reference) over flat (the
// measured surface), their triangles interleaved so that consecutive triangles lie on different
// sheets; ranges that take all of one sheet and part of the other, so that a triangle that
// answered one point lies outside the range of a later call. Points in random order for
// max_distance. Every answer is the brute-force one, exactly.
TEST(SurfaceDistance, TrianglesTriedFirstChangeNoMaximum) {
    auto sheet = [](double z, double phase) {
        return grid(40, [=](double u, double v) { return std::array<double, 3>{u, v, z + 0.03 * std::sin(13 * u + phase) * std::cos(9 * v)}; });
    };
    auto interleave = [](const Soup& a, const Soup& b) {
        Soup s = a;
        const auto base = std::uint32_t(a.positions.size() / 3);
        s.positions.insert(s.positions.end(), b.positions.begin(), b.positions.end());
        s.indices.clear();
        for (std::size_t t = 0; t < std::max(a.indices.size(), b.indices.size()); t += 3) {
            if (t < a.indices.size()) s.indices.insert(s.indices.end(), a.indices.begin() + std::ptrdiff_t(t), a.indices.begin() + std::ptrdiff_t(t + 3));
            if (t < b.indices.size())
                for (int k = 0; k < 3; ++k) s.indices.push_back(base + b.indices[t + std::size_t(k)]);
        }
        return s;
    };
    const Soup wavy = interleave(sheet(0, 0), sheet(0.3, 1));  // triangles 2k on z ≈ 0, 2k + 1 on z ≈ 0.3
    const Soup flat = interleave(grid(6, [](double u, double v) { return std::array<double, 3>{u, v, 0.0}; }),
                                 grid(6, [](double u, double v) { return std::array<double, 3>{u, v, 0.31}; }));
    const tessera::SurfaceDistance to_wavy(wavy.positions, wavy.indices), to_flat(flat.positions, flat.indices);
    const auto triangles = std::uint32_t(wavy.indices.size() / 3);
    const double fine_area = 1.0 / (2 * 40 * 40);
    auto brute = [](const std::vector<Eigen::Vector3d>& points, const tessera::SurfaceDistance& to, tessera::TriangleRange range) {
        double worst = 0;
        for (const auto& p : points) worst = std::max(worst, to.distance(p, range));
        return worst;
    };
    const auto points = tessera::lattice_points(flat.positions, flat.indices, fine_area, 800000);
    for (const tessera::TriangleRange range : {tessera::TriangleRange{}, tessera::TriangleRange{0, triangles / 3},
                                               tessera::TriangleRange{triangles / 3, triangles}, tessera::TriangleRange{triangles / 2, triangles / 2 + 400}}) {
        SCOPED_TRACE(testing::Message() << "range " << range.first << "–" << range.last);
        const double expected = brute(points, to_wavy, range);
        EXPECT_EQ(tessera::lattice_max_distance(flat.positions, flat.indices, fine_area, 800000, to_wavy, range), expected);
        EXPECT_EQ(tessera::max_distance(points, to_wavy, range), expected) << "lattice order";
        std::vector<Eigen::Vector3d> shuffled = points;
        std::shuffle(shuffled.begin(), shuffled.end(), std::mt19937(7));
        EXPECT_EQ(tessera::max_distance(shuffled, to_wavy, range), expected) << "random order";
    }
    // The other way round: the wavy sheets' vertices in index order (alternating sheets) and shuffled.
    std::vector<Eigen::Vector3d> vertices;
    for (std::uint32_t v : wavy.indices) vertices.emplace_back(wavy.positions[3 * v], wavy.positions[3 * v + 1], wavy.positions[3 * v + 2]);
    const auto flat_triangles = std::uint32_t(flat.indices.size() / 3);
    for (const tessera::TriangleRange range : {tessera::TriangleRange{}, tessera::TriangleRange{0, flat_triangles / 2 + 1}}) {
        const double expected = brute(vertices, to_flat, range);
        EXPECT_EQ(tessera::max_distance(vertices, to_flat, range), expected);
        std::shuffle(vertices.begin(), vertices.end(), std::mt19937(8));
        EXPECT_EQ(tessera::max_distance(vertices, to_flat, range), expected) << "random order";
    }
}

TEST(SurfaceDistance, PlaneToShiftedPlaneIsTheShift) {
    const Soup a = plane(10, 0.0f), b = plane(7, 0.375f);
    EXPECT_NEAR(tessera::hausdorff_distance(a.positions, a.indices, b.positions, b.indices), 0.375, 1e-9);
    EXPECT_NEAR(tessera::hausdorff_distance(b.positions, b.indices, a.positions, a.indices), 0.375, 1e-9);
    EXPECT_NEAR(tessera::hausdorff_distance(a.positions, a.indices, a.positions, a.indices), 0.0, 1e-12);
}

TEST(SurfaceDistance, HausdorffIsTwoSided) {
    // A is a small patch inside the big plane B: A→B is 0, but B→A is far (B's far corner).
    const Soup a = grid(2, [](double u, double v) { return std::array<double, 3>{u, v, 0}; });
    const Soup b = grid(4, [](double u, double v) { return std::array<double, 3>{4 * u, 4 * v, 0}; });
    const double expected = std::hypot(3.0, 3.0);
    EXPECT_NEAR(tessera::hausdorff_distance(a.positions, a.indices, b.positions, b.indices), expected, 1e-6);
    EXPECT_NEAR(tessera::hausdorff_distance(b.positions, b.indices, a.positions, a.indices), expected, 1e-6);
}

TEST(SurfaceDistance, SpherePatchAgainstInscribedCoarseMeshIsNearSagitta) {
    const double r = 10.0;
    auto sphere = [r](double u, double v) {
        const double theta = M_PI / 4 + u * M_PI / 2, phi = v * M_PI / 2;
        return std::array<double, 3>{r * std::sin(theta) * std::cos(phi), r * std::sin(theta) * std::sin(phi), r * std::cos(theta)};
    };
    const Soup fine = grid(64, sphere), coarse = grid(4, sphere);
    // Bound: a triangle inscribed in the sphere lies at sqrt(r² - ρ²) from the centre (ρ its
    // circumradius), so no point of the sphere above it is further than the sagitta r - sqrt(r² - ρ²).
    double bound = 0;
    for (std::size_t t = 0; t < coarse.indices.size(); t += 3) {
        Eigen::Vector3d p[3];
        for (int c = 0; c < 3; ++c)
            for (int k = 0; k < 3; ++k) p[c][k] = coarse.positions[3 * coarse.indices[t + c] + k];
        const double a = (p[1] - p[2]).norm(), b = (p[0] - p[2]).norm(), c = (p[0] - p[1]).norm();
        const double area2 = (p[1] - p[0]).cross(p[2] - p[0]).norm();
        const double rho = a * b * c / (2 * area2);
        bound = std::max(bound, r - std::sqrt(r * r - rho * rho));
    }
    const double h = tessera::hausdorff_distance(fine.positions, fine.indices, coarse.positions, coarse.indices);
    EXPECT_LE(h, bound * 1.001 + 1e-5);
    EXPECT_GE(h, bound * 0.8) << "bound " << bound;
}

TEST(SurfaceDistance, EmptyMeshes) {
    const Soup p = plane(2, 0.0f);
    const std::vector<float> no_positions;
    const std::vector<std::uint32_t> no_indices;
    tessera::SurfaceDistance empty(no_positions, no_indices);
    EXPECT_TRUE(empty.empty());
    EXPECT_TRUE(std::isinf(empty.distance({0, 0, 0})));
    EXPECT_EQ(tessera::hausdorff_distance(no_positions, no_indices, no_positions, no_indices), 0.0);
    EXPECT_TRUE(std::isinf(tessera::hausdorff_distance(p.positions, p.indices, no_positions, no_indices)));
    EXPECT_TRUE(std::isinf(tessera::hausdorff_distance(no_positions, no_indices, p.positions, p.indices)));
    EXPECT_TRUE(tessera::sample_surface(no_positions, no_indices, 100).empty());
    // Degenerate triangles only: no surface.
    const std::vector<float> line = {0, 0, 0, 1, 0, 0, 2, 0, 0};
    const std::vector<std::uint32_t> flat = {0, 1, 2, 0, 0, 1};
    EXPECT_TRUE(tessera::SurfaceDistance(line, flat).empty());
}

TEST(SurfaceDistance, SampleSurfaceRespectsMaxSamples) {
    const Soup p = plane(20, 0.0f);  // 800 triangles → 5600 candidates (3 corners, centroid, 3 midpoints)
    EXPECT_EQ(tessera::sample_surface(p.positions, p.indices, 1'000'000).size(), 5600u);
    EXPECT_EQ(tessera::sample_surface(p.positions, p.indices, 5600).size(), 5600u);
    for (std::size_t max : {1u, 7u, 100u, 999u, 1001u, 3999u}) {
        const auto s = tessera::sample_surface(p.positions, p.indices, max);
        EXPECT_LE(s.size(), max) << max;
        EXPECT_GE(s.size(), max / 2) << max;
    }
    // Deterministic.
    EXPECT_EQ(tessera::sample_surface(p.positions, p.indices, 333), tessera::sample_surface(p.positions, p.indices, 333));
}

TEST(SurfaceDistance, SamplesIncludeVerticesCentroidsAndMidpoints) {
    const std::vector<float> tri = {0, 0, 0, 3, 0, 0, 0, 3, 0};
    const std::vector<std::uint32_t> idx = {0, 1, 2};
    const auto s = tessera::sample_surface(tri, idx, 100);
    std::set<std::array<double, 3>> got;
    for (const auto& p : s) got.insert({p.x(), p.y(), p.z()});
    const std::set<std::array<double, 3>> expected = {{0, 0, 0}, {3, 0, 0}, {0, 3, 0}, {1, 1, 0},
                                                      {1.5, 0, 0}, {1.5, 1.5, 0}, {0, 1.5, 0}};
    EXPECT_EQ(got, expected);
}

TEST(SurfaceDistance, ThinnedSamplesAreNotOnlyVertices) {
    // Thinning to a fifth (stride 5) must still sample inside triangles: a simplified tile's
    // vertices all lie on the full-resolution surface, so vertex-only samples measure nothing.
    const Soup p = plane(20, 0.0f);
    std::set<std::array<float, 3>> vertices;
    for (std::size_t v = 0; v < p.positions.size(); v += 3) vertices.insert({p.positions[v], p.positions[v + 1], p.positions[v + 2]});
    for (std::size_t max : {800u, 400u, 160u}) {
        std::size_t interior = 0;
        const auto s = tessera::sample_surface(p.positions, p.indices, max);
        for (const auto& q : s)
            if (!vertices.count({float(q.x()), float(q.y()), float(q.z())})) ++interior;
        EXPECT_GT(interior, s.size() / 4) << "max_samples " << max << ": " << interior << " of " << s.size();
    }
}

}  // namespace
