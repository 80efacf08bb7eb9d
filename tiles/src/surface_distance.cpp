#include "tessera/surface_distance.hpp"
#include "tessera/edge_buckets.hpp"
#include "tessera/large_buffer.hpp"

#include <algorithm>
#include <array>
#include <atomic>
#include <cfloat>
#include <cmath>
#include <stdexcept>

#include <Eigen/Geometry>
#include <embree3/rtcore.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

namespace tessera {

namespace {

// Closest point of triangle abc to p, by the Voronoi regions of its vertices, edges and face.
// `edges`, when given, is set to the edges (bit k: from corner k to corner k + 1) of the region
// the closest point lies on: the way out of the triangle towards p (none for the face).
[[gnu::always_inline]] inline Eigen::Vector3d closest_point_on_triangle(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                          const Eigen::Vector3d& c, int* edges = nullptr) {
    int ignored;
    int& out = edges ? *edges : ignored;
    const Eigen::Vector3d ab = b - a, ac = c - a, ap = p - a;
    const double d1 = ab.dot(ap), d2 = ac.dot(ap);
    if (d1 <= 0 && d2 <= 0) return out = 0b101, a;
    const Eigen::Vector3d bp = p - b;
    const double d3 = ab.dot(bp), d4 = ac.dot(bp);
    if (d3 >= 0 && d4 <= d3) return out = 0b011, b;
    const double vc = d1 * d4 - d3 * d2;
    if (vc <= 0 && d1 >= 0 && d3 <= 0) return out = 0b001, a + ab * (d1 / (d1 - d3));
    const Eigen::Vector3d cp = p - c;
    const double d5 = ab.dot(cp), d6 = ac.dot(cp);
    if (d6 >= 0 && d5 <= d6) return out = 0b110, c;
    const double vb = d5 * d2 - d1 * d6;
    if (vb <= 0 && d2 >= 0 && d6 <= 0) return out = 0b100, a + ac * (d2 / (d2 - d6));
    const double va = d3 * d6 - d5 * d4;
    if (va <= 0 && d4 - d3 >= 0 && d5 - d6 >= 0) return out = 0b010, b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    const double denom = 1.0 / (va + vb + vc);
    return out = 0, a + ab * (vb * denom) + ac * (vc * denom);
}

// Squared distance from p to triangle `t` of an Embree geometry's buffers (`edges`: as above).
[[gnu::always_inline]] inline double squared_distance(const float* vertices, const std::uint32_t* triangles, std::uint32_t t, const Eigen::Vector3d& p,
                        int* edges = nullptr) {
    auto at = [&](std::uint32_t i) {
        const float* v = vertices + 3 * std::size_t(i);
        return Eigen::Vector3d(v[0], v[1], v[2]);
    };
    const std::uint32_t* tri = triangles + 3 * std::size_t(t);
    return (closest_point_on_triangle(p, at(tri[0]), at(tri[1]), at(tri[2]), edges) - p).squaredNorm();
}

// Per primitive and edge k (corner k to k + 1), the primitive across it: the other of exactly two
// sharing its two vertices, UINT32_MAX for a border or a non-manifold edge.
std::vector<std::uint32_t> edge_neighbours(std::span<const std::uint32_t> triangles, std::size_t vertices) {
    const EdgeBuckets edges(vertices, triangles, true);
    std::vector<std::uint32_t> across;
    reserve_huge(across, triangles.size());
    across.assign(triangles.size(), UINT32_MAX);
    edges.for_each_edge([&](std::uint32_t, std::size_t i, std::size_t j, std::size_t count) {
        if (count != 2) return;
        across[edges.corner[i]] = edges.corner[j] / 3;
        across[edges.corner[j]] = edges.corner[i] / 3;
    });
    return across;
}

// One Embree device for the process: creating one per query structure costs milliseconds.
RTCDevice device() {
    static RTCDevice d = [] {
        RTCDevice created = rtcNewDevice(nullptr);
        if (!created) throw std::runtime_error("Embree device creation failed");
        return created;
    }();
    return d;
}

// The input triangles a scene keeps, in order: those `keep(t)` accepts, found in parallel blocks
// (counted, then written where their block's count puts them), as the 10 M-triangle reference of
// a build took 0.7 s on one core to filter.
template <class Keep>
std::vector<std::uint32_t> kept_triangles(std::size_t triangles, Keep keep) {
    constexpr std::size_t block = 1 << 16;
    const std::size_t blocks = (triangles + block - 1) / block;
    std::vector<std::size_t> start(blocks + 1, 0);
    tbb::parallel_for(std::size_t(0), blocks, [&](std::size_t b) {
        for (std::size_t t = b * block; t < std::min(triangles, (b + 1) * block); ++t) start[b + 1] += keep(t);
    });
    for (std::size_t b = 0; b < blocks; ++b) start[b + 1] += start[b];
    std::vector<std::uint32_t> kept;
    reserve_huge(kept, start[blocks]);
    kept.resize(start[blocks]);
    tbb::parallel_for(std::size_t(0), blocks, [&](std::size_t b) {
        std::size_t at = start[b];
        for (std::size_t t = b * block; t < std::min(triangles, (b + 1) * block); ++t)
            if (keep(t)) kept[at++] = std::uint32_t(t);
    });
    return kept;
}

// What a scene is queried with. Point queries (SurfaceDistance) mostly end at a hinted triangle
// before Embree is asked: their scene is built fast and small (the two-level structure with a
// Morton-built geometry, and compact nodes), which took the 10 M-triangle reference of a build
// from 4.4 s to 1.2 s. Rays (RayCaster, the bake's many casts) keep Embree's default SAH build.
enum class SceneUse { points, rays };

// A scene of one triangle geometry over `positions` and the input triangles `kept` (not empty) of
// `indices`. Embree-allocated buffers are padded for its 16-byte loads; the positions are copied
// once. The buffers live as long as the scene.
struct TriangleScene {
    RTCScene scene;
    const float* vertices;
    const std::uint32_t* triangles;
};

TriangleScene triangle_scene(std::span<const float> positions, std::span<const std::uint32_t> indices,
                             std::span<const std::uint32_t> kept, SceneUse use) {
    RTCScene scene = rtcNewScene(device());
    const bool points = use == SceneUse::points;
    // The context filter is for casts within a TriangleRange.
    rtcSetSceneFlags(scene, points ? RTCSceneFlags(RTC_SCENE_FLAG_CONTEXT_FILTER_FUNCTION | RTC_SCENE_FLAG_COMPACT)
                                   : RTC_SCENE_FLAG_CONTEXT_FILTER_FUNCTION);
    rtcSetSceneBuildQuality(scene, points ? RTC_BUILD_QUALITY_LOW : RTC_BUILD_QUALITY_MEDIUM);
    RTCGeometry geometry = rtcNewGeometry(device(), RTC_GEOMETRY_TYPE_TRIANGLE);
    if (points) rtcSetGeometryBuildQuality(geometry, RTC_BUILD_QUALITY_LOW);
    const std::size_t nv = positions.size() / 3;
    auto* v = static_cast<float*>(rtcSetNewGeometryBuffer(geometry, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 12, nv));
    auto* t = static_cast<std::uint32_t*>(rtcSetNewGeometryBuffer(geometry, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 12, kept.size()));
    if (!v || !t) {
        rtcReleaseGeometry(geometry);
        rtcReleaseScene(scene);
        throw std::runtime_error("Embree could not allocate geometry buffers");
    }
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, kept.size(), 1 << 16), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t i = r.begin(); i != r.end(); ++i) std::copy_n(&indices[3 * std::size_t(kept[i])], 3, &t[3 * i]);
    });
    std::copy(positions.begin(), positions.begin() + std::ptrdiff_t(3 * nv), v);
    rtcCommitGeometry(geometry);
    rtcAttachGeometry(scene, geometry);
    rtcReleaseGeometry(geometry);
    rtcCommitScene(scene);
    return {scene, v, t};
}

struct Query {
    const float* vertices;
    const std::uint32_t* triangles;
    const std::uint32_t* input_triangle;
    TriangleRange range;
    double best_squared;
    std::uint32_t best_primitive = 0;
    Eigen::Vector3d best_point = Eigen::Vector3d::Zero();
    bool found = false;
};

}  // namespace

struct SurfaceDistance::Impl {
    RTCScene scene = nullptr;
    const float* vertices = nullptr;          // Embree-owned buffers of the geometry
    const std::uint32_t* triangles = nullptr;
    std::size_t count = 0;
    std::vector<std::uint32_t> input_triangle;  // Embree primitive → input triangle (degenerate ones are dropped)
    std::vector<std::uint32_t> across;          // per primitive and edge, its neighbour (edge_neighbours)
    ~Impl() {
        if (scene) rtcReleaseScene(scene);
    }
};

SurfaceDistance::SurfaceDistance(std::span<const float> positions, std::span<const std::uint32_t> indices)
    : impl_(std::make_unique<Impl>()) {
    auto vertex = [&](std::uint32_t v) {
        return Eigen::Vector3d(positions[3 * std::size_t(v)], positions[3 * std::size_t(v) + 1], positions[3 * std::size_t(v) + 2]);
    };
    impl_->input_triangle = kept_triangles(indices.size() / 3, [&](std::size_t t) {
        const Eigen::Vector3d a = vertex(indices[3 * t]), b = vertex(indices[3 * t + 1]), c = vertex(indices[3 * t + 2]);
        return (b - a).cross(c - a).squaredNorm() > 0;
    });
    impl_->count = impl_->input_triangle.size();
    if (impl_->count == 0) return;
    const TriangleScene built = triangle_scene(positions, indices, impl_->input_triangle, SceneUse::points);
    impl_->scene = built.scene;
    impl_->vertices = built.vertices;
    impl_->triangles = built.triangles;
    impl_->across = edge_neighbours(std::span(built.triangles, 3 * impl_->count), positions.size() / 3);
}

SurfaceDistance::~SurfaceDistance() = default;

bool SurfaceDistance::empty() const { return impl_->count == 0; }

double SurfaceDistance::distance(const Eigen::Vector3d& point, TriangleRange range) const {
    return closest(point, range).distance;
}

bool SurfaceDistance::within(const Eigen::Vector3d& point, double radius, TriangleRange range) const {
    return near_bound(point, radius, range) <= radius;
}

double SurfaceDistance::near_bound(const Eigen::Vector3d& point, double radius, TriangleRange range,
                                   std::span<const Hint> hints, Hint* found) const {
    if (empty() || !(radius >= 0)) return INFINITY;
    const double radius_squared = radius * radius;
    std::uint32_t walk = UINT32_MAX;
    double walk_squared = INFINITY;
    int walk_edges = 0;
    for (std::size_t k = 0; k < hints.size(); ++k) {
        const Hint& h = hints[k];
        // Each once (neighbouring points' hints are often the same), and only those of the range.
        if (h.primitive >= impl_->count || !range.contains(impl_->input_triangle[h.primitive]) ||
            std::find(hints.begin(), hints.begin() + k, h) != hints.begin() + k)
            continue;
        int edges;
        const double d2 = squared_distance(impl_->vertices, impl_->triangles, h.primitive, point, &edges);
        if (d2 <= radius_squared) {
            if (found) *found = h;
            return std::sqrt(d2);
        }
        if (d2 < walk_squared) walk = h.primitive, walk_squared = d2, walk_edges = edges;
    }
    // A walk from the nearest hint across the edges towards the point, while it gets nearer: a
    // lattice point that left its neighbours' triangles is most often on the next one, one check
    // where Embree's search from its root costs about six.
    for (int step = 0; step < 4 && walk_edges != 0; ++step) {
        std::uint32_t next = UINT32_MAX;
        double next_squared = walk_squared;
        int next_edges = 0;
        for (int k = 0; k < 3; ++k) {
            if (!(walk_edges & (1 << k))) continue;
            const std::uint32_t t = impl_->across[3 * std::size_t(walk) + std::size_t(k)];
            if (t == UINT32_MAX || !range.contains(impl_->input_triangle[t])) continue;
            int edges;
            const double d2 = squared_distance(impl_->vertices, impl_->triangles, t, point, &edges);
            if (d2 <= radius_squared) {
                if (found) *found = {t};
                return std::sqrt(d2);
            }
            if (d2 < next_squared) next = t, next_squared = d2, next_edges = edges;
        }
        if (next == UINT32_MAX) break;
        walk = next, walk_squared = next_squared, walk_edges = next_edges;
    }
    struct Within {
        const Impl* impl;
        const Eigen::Vector3d* point;
        TriangleRange range;
        double radius_squared;
        double found_squared = INFINITY;
        std::uint32_t primitive = 0;
    } state{impl_.get(), &point, range, radius_squared};
    auto callback = [](RTCPointQueryFunctionArguments* args) -> bool {
        auto& s = *static_cast<Within*>(args->userPtr);
        if (s.found_squared < INFINITY || !s.range.contains(s.impl->input_triangle[args->primID])) return false;
        const double d2 = squared_distance(s.impl->vertices, s.impl->triangles, args->primID, *s.point);
        if (d2 > s.radius_squared) return false;
        s.found_squared = d2;
        s.primitive = args->primID;
        args->query->radius = 0.0f;  // nothing more to visit
        return true;
    };
    RTCPointQuery query;
    query.x = float(point.x()), query.y = float(point.y()), query.z = float(point.z());
    query.time = 0.0f;
    // The float sphere only prunes: a margin of a few float roundings keeps every candidate.
    query.radius = float(radius + 4 * double(FLT_EPSILON) * (point.cwiseAbs().maxCoeff() + radius));
    RTCPointQueryContext context;
    rtcInitPointQueryContext(&context);
    rtcPointQuery(impl_->scene, &query, &context, callback, &state);
    if (state.found_squared == INFINITY) return INFINITY;
    if (found) *found = {state.primitive};
    return std::sqrt(state.found_squared);
}

SurfaceDistance::Closest SurfaceDistance::closest(const Eigen::Vector3d& point, TriangleRange range) const {
    if (empty()) return {};
    // Distances are computed in double; Embree's float query point and bounds only prune the
    // search, so the radius handed back carries a margin of a few float roundings.
    auto callback = [](RTCPointQueryFunctionArguments* args) -> bool {
        auto* q = static_cast<std::pair<Query*, const Eigen::Vector3d*>*>(args->userPtr);
        Query& s = *q->first;
        if (!s.range.contains(s.input_triangle[args->primID])) return false;
        const std::uint32_t* tri = s.triangles + 3 * std::size_t(args->primID);
        auto at = [&](std::uint32_t i) {
            return Eigen::Vector3d(s.vertices[3 * std::size_t(i)], s.vertices[3 * std::size_t(i) + 1], s.vertices[3 * std::size_t(i) + 2]);
        };
        const Eigen::Vector3d& p = *q->second;
        const Eigen::Vector3d c = closest_point_on_triangle(p, at(tri[0]), at(tri[1]), at(tri[2]));
        const double d2 = (c - p).squaredNorm();
        if (d2 >= s.best_squared) return false;
        s.best_squared = d2;
        s.found = true;
        s.best_primitive = args->primID;
        s.best_point = c;
        const double margin = 4 * double(FLT_EPSILON) * (p.cwiseAbs().maxCoeff() + std::sqrt(d2));
        args->query->radius = float(std::sqrt(d2) + margin);
        return true;
    };
    auto search = [&](TriangleRange within, float radius) {
        RTCPointQuery query;
        query.x = float(point.x()), query.y = float(point.y()), query.z = float(point.z());
        query.time = 0.0f;
        query.radius = radius;
        RTCPointQueryContext context;
        rtcInitPointQueryContext(&context);
        // Nothing beyond the radius is taken: Embree hands over every triangle whose box meets it.
        Query state{impl_->vertices, impl_->triangles, impl_->input_triangle.data(), within, double(radius) * double(radius)};
        std::pair<Query*, const Eigen::Vector3d*> user{&state, &point};
        rtcPointQuery(impl_->scene, &query, &context, callback, &user);
        return state;
    };
    Query state = search(TriangleRange{}, INFINITY);
    const bool nearest_in_range = state.found && range.contains(impl_->input_triangle[state.best_primitive]);
    if (!nearest_in_range) {
        // Rejected triangles do not shrink the search radius, so an unbounded search within a
        // range would visit most of the scene: grow a bounded one from the nearest distance overall.
        const double nearest = std::sqrt(state.best_squared);
        double radius = 2 * nearest + 1e-6 + 8 * double(FLT_EPSILON) * point.cwiseAbs().maxCoeff();
        for (int round = 0;; ++round, radius *= 4) {
            state = search(range, round < 12 ? float(radius) : INFINITY);
            if (state.found || round >= 12) break;
        }
    }
    Closest result;
    if (!state.found) return result;
    result.distance = std::sqrt(state.best_squared);
    result.triangle = impl_->input_triangle[state.best_primitive];
    // Barycentrics of the closest point (least squares in the triangle's plane).
    const std::uint32_t* tri = impl_->triangles + 3 * std::size_t(state.best_primitive);
    auto at = [&](std::uint32_t i) {
        const float* v = impl_->vertices + 3 * std::size_t(i);
        return Eigen::Vector3d(v[0], v[1], v[2]);
    };
    const Eigen::Vector3d a = at(tri[0]), e1 = at(tri[1]) - a, e2 = at(tri[2]) - a, d = state.best_point - a;
    const double d11 = e1.dot(e1), d12 = e1.dot(e2), d22 = e2.dot(e2), denom = d11 * d22 - d12 * d12;
    if (denom > 0) {
        result.u = std::clamp((d22 * e1.dot(d) - d12 * e2.dot(d)) / denom, 0.0, 1.0);
        result.v = std::clamp((d11 * e2.dot(d) - d12 * e1.dot(d)) / denom, 0.0, 1.0 - result.u);
    }
    return result;
}

struct RayCaster::Impl {
    RTCScene scene = nullptr;
    std::vector<std::uint32_t> triangle;  // Embree primitive → input triangle (degenerate ones are dropped)
    ~Impl() {
        if (scene) rtcReleaseScene(scene);
    }
};

RayCaster::RayCaster(std::span<const float> positions, std::span<const std::uint32_t> indices)
    : impl_(std::make_unique<Impl>()) {
    const std::size_t nv = positions.size() / 3;
    impl_->triangle = kept_triangles(indices.size() / 3, [&](std::size_t t) {
        const std::uint32_t a = indices[3 * t], b = indices[3 * t + 1], c = indices[3 * t + 2];
        if (a >= nv || b >= nv || c >= nv) throw std::invalid_argument("RayCaster: index out of range");
        return a != b && b != c && c != a;
    });
    if (impl_->triangle.empty()) return;
    impl_->scene = triangle_scene(positions, indices, impl_->triangle, SceneUse::rays).scene;
}

RayCaster::~RayCaster() = default;

namespace {

// Embree hands the filter the context it was given: this one carries the range.
struct RangeContext {
    RTCIntersectContext context;
    const std::uint32_t* input_triangle;
    TriangleRange range;
};

void reject_outside_range(const RTCFilterFunctionNArguments* args) {
    const auto* c = reinterpret_cast<const RangeContext*>(args->context);
    for (unsigned i = 0; i < args->N; ++i)
        if (args->valid[i] == -1 && !c->range.contains(c->input_triangle[RTCHitN_primID(args->hit, args->N, i)]))
            args->valid[i] = 0;
}

}  // namespace

RayCaster::Hit RayCaster::cast(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction, double t_min,
                               double t_max, TriangleRange range) const {
    Hit hit;
    if (!impl_->scene) return hit;
    RangeContext ranged;
    rtcInitIntersectContext(&ranged.context);
    ranged.input_triangle = impl_->triangle.data();
    ranged.range = range;
    if (range.first > 0 || range.last < UINT32_MAX) ranged.context.filter = reject_outside_range;
    RTCIntersectContext& context = ranged.context;
    RTCRayHit rh{};
    rh.ray.org_x = float(origin.x()), rh.ray.org_y = float(origin.y()), rh.ray.org_z = float(origin.z());
    rh.ray.dir_x = float(direction.x()), rh.ray.dir_y = float(direction.y()), rh.ray.dir_z = float(direction.z());
    rh.ray.tnear = float(t_min);
    rh.ray.tfar = std::isfinite(t_max) ? float(t_max) : INFINITY;
    rh.ray.mask = 0xFFFFFFFFu;
    rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
    rtcIntersect1(impl_->scene, &context, &rh);
    if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) return hit;
    hit.distance = rh.ray.tfar * direction.norm();
    hit.triangle = impl_->triangle[rh.hit.primID];
    hit.u = rh.hit.u, hit.v = rh.hit.v;
    return hit;
}

std::vector<Eigen::Vector3d> sample_surface(std::span<const float> positions, std::span<const std::uint32_t> indices,
                                            std::size_t max_samples, Sampling sampling) {
    const std::size_t triangles = indices.size() / 3;
    const bool dense = sampling == Sampling::dense;
    const bool corners = sampling == Sampling::all || sampling == Sampling::vertices;
    const bool interior = sampling == Sampling::all || sampling == Sampling::interior;
    const std::size_t per_triangle = dense ? 12 : (corners ? 3 : 0) + (interior ? 4 : 0);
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
        if (dense)
            for (int i = 0; i <= 4; ++i)
                for (int j = 0; i + j <= 4; ++j)
                    if (i < 4 && j < 4 && i + j > 0) samples.push_back((a * (4 - i - j) + b * i + c * j) / 4.0);
    }
    if (samples.size() > max_samples) samples.resize(max_samples);
    return samples;
}

double max_distance(std::span<const Eigen::Vector3d> samples, const SurfaceDistance& to, TriangleRange range,
                    double at_least, std::span<const double> bounds) {
    if (samples.empty()) return at_least;
    if (to.empty()) return INFINITY;
    if (!bounds.empty() && bounds.size() != samples.size()) throw std::invalid_argument("max_distance: one bound per sample");
    std::atomic<double> worst{at_least};
    auto raise = [&](double d) {
        double known = worst.load(std::memory_order_relaxed);
        while (d > known && !worst.compare_exchange_weak(known, d, std::memory_order_relaxed)) {
        }
    };
    auto bounded = [&](std::size_t i, double known) { return !bounds.empty() && bounds[i] <= known; };
    // Every 64th sample exactly: the largest of them bounds the rest from below, and a sample with
    // a triangle within the running maximum cannot raise it, so it needs no distance.
    constexpr std::size_t stride = 64;
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, (samples.size() + stride - 1) / stride, 64), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t i = r.begin(); i != r.end(); ++i)
            if (!bounded(i * stride, worst.load(std::memory_order_relaxed))) raise(to.distance(samples[i * stride], range));
    });
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, samples.size(), 1024), [&](const tbb::blocked_range<std::size_t>& r) {
        // The distance is 1-Lipschitz: a sample is no farther than the last queried sample's bound
        // (the distance to the triangle its query found) plus the way to it, so a sample close to
        // it needs no query (on the 1 M cave 1.7 % of the samples, since the bound is loose).
        Eigen::Vector3d anchor = Eigen::Vector3d::Zero();
        double anchor_bound = INFINITY;
        // The triangles that answered the last queries, the latest first, are tried first.
        std::array<SurfaceDistance::Hint, 4> recent{};
        for (std::size_t i = r.begin(); i != r.end(); ++i) {
            if (i % stride == 0) continue;
            const double known = worst.load(std::memory_order_relaxed);
            if (bounded(i, known)) continue;
            const double slack = known - anchor_bound;
            const double way = (samples[i] - anchor).squaredNorm();
            if (slack >= 0 && way <= slack * slack) continue;
            SurfaceDistance::Hint found;
            double bound = to.near_bound(samples[i], known, range, recent, &found);
            if (found.primitive != UINT32_MAX) {  // to the front, the last one out if it was not there
                const auto was = std::find(recent.begin(), recent.end() - 1, found);
                std::copy_backward(recent.begin(), was, was + 1);
                recent[0] = found;
            }
            if (bound > known) {
                bound = to.distance(samples[i], range);
                raise(bound);
            }
            anchor = samples[i];  // the tighter here: the last one's bound was above `known`
            anchor_bound = bound;
        }
    });
    return worst.load();
}

namespace {

// Steps of each triangle's lattice (lattice_max_distance): by the longest edge, so that slivers are
// sampled along their length too, coarsened until at most `limit` points in all.
std::vector<int> lattice_orders(std::span<const float> positions, std::span<const std::uint32_t> indices,
                                double reference_triangle_area, std::size_t limit) {
    auto at = [&](std::uint32_t v) { return Eigen::Vector3d(positions[3 * v], positions[3 * v + 1], positions[3 * v + 2]); };
    std::vector<int> order(indices.size() / 3);
    for (double scale = 2.0;; scale *= 0.7) {
        std::size_t total = 0;
        for (std::size_t t = 0; t < order.size(); ++t) {
            const Eigen::Vector3d a = at(indices[3 * t]), b = at(indices[3 * t + 1]), c = at(indices[3 * t + 2]);
            const double longest = std::max({(b - a).norm(), (c - b).norm(), (a - c).norm()});
            order[t] = std::clamp(int(std::ceil(scale * longest / std::sqrt(2 * std::max(reference_triangle_area, 1e-30)))), 2, 64);
            total += std::size_t(order[t] + 1) * (order[t] + 2) / 2;
        }
        if (total <= limit || scale < 0.1) break;
    }
    return order;
}

// Lattice point (i, j) of triangle abc with n steps.
Eigen::Vector3d lattice_point(const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c, int n, int i, int j) {
    return a + (b - a) * (double(i) / n) + (c - a) * (double(j) / n);
}

}  // namespace

std::vector<Eigen::Vector3d> lattice_points(std::span<const float> positions, std::span<const std::uint32_t> indices,
                                            double reference_triangle_area, std::size_t limit) {
    auto at = [&](std::uint32_t v) { return Eigen::Vector3d(positions[3 * v], positions[3 * v + 1], positions[3 * v + 2]); };
    const std::vector<int> order = lattice_orders(positions, indices, reference_triangle_area, limit);
    std::vector<Eigen::Vector3d> points;
    for (std::size_t t = 0; t < order.size(); ++t) {
        const Eigen::Vector3d a = at(indices[3 * t]), b = at(indices[3 * t + 1]), c = at(indices[3 * t + 2]);
        for (int i = 0; i <= order[t]; ++i)
            for (int j = 0; i + j <= order[t]; ++j) points.push_back(lattice_point(a, b, c, order[t], i, j));
    }
    return points;
}

double lattice_max_distance(std::span<const float> positions, std::span<const std::uint32_t> indices,
                            double reference_triangle_area, std::size_t limit, const SurfaceDistance& to, TriangleRange range,
                            double at_least, Corners corners) {
    auto at = [&](std::uint32_t v) { return Eigen::Vector3d(positions[3 * v], positions[3 * v + 1], positions[3 * v + 2]); };
    double corners_off = 0;  // on the surface: a query each (exact, mostly Embree's) for a known 0
    if (corners == Corners::measure) {
        std::vector<char> used(positions.size() / 3, 0);
        std::vector<Eigen::Vector3d> points;
        for (std::uint32_t v : indices)
            if (!used[v]) used[v] = 1, points.emplace_back(positions[3 * v], positions[3 * v + 1], positions[3 * v + 2]);
        corners_off = max_distance(points, to, range);
    } else if (to.empty() && !indices.empty()) {
        corners_off = INFINITY;
    }
    if (indices.size() < 3 || !std::isfinite(corners_off)) return std::max(corners_off, at_least);
    const std::vector<int> order = lattice_orders(positions, indices, reference_triangle_area, limit);
    std::atomic<double> worst{std::max(corners_off, at_least)};
    auto raise = [&](double d) {
        double known = worst.load(std::memory_order_relaxed);
        while (d > known && !worst.compare_exchange_weak(known, d, std::memory_order_relaxed)) {
        }
    };
    // The result is the largest distance of any lattice point (a point within the largest so far of
    // some triangle cannot raise it, so it needs no distance): a strided few first, exactly, so
    // that the rest mostly need none. The points are made as they are measured: at up to 800,000
    // a tile, holding them cost more in fresh pages than their queries.
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, (order.size() + 15) / 16), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t k = r.begin(); k != r.end(); ++k) {
            const std::size_t t = 16 * k;
            const int n = order[t];
            raise(to.distance(lattice_point(at(indices[3 * t]), at(indices[3 * t + 1]), at(indices[3 * t + 2]), n, n / 3, n / 3), range));
        }
    });
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, order.size(), 16), [&](const tbb::blocked_range<std::size_t>& r) {
        // The distance is 1-Lipschitz: a point is no farther than the way to a corner plus the
        // corners' largest, nor than the last queried point's bound (the distance to the triangle
        // its query found) plus the way to it.
        Eigen::Vector3d anchor = Eigen::Vector3d::Zero();
        double anchor_bound = INFINITY;
        // Point (i, j)'s neighbours (i, j − 1), (i − 1, j) and (i − 1, j + 1) were measured before
        // it: the triangles that answered them are tried first.
        std::array<std::vector<SurfaceDistance::Hint>, 2> rows;
        SurfaceDistance::Hint last;
        for (std::size_t t = r.begin(); t != r.end(); ++t) {
            const Eigen::Vector3d a = at(indices[3 * t]), b = at(indices[3 * t + 1]), c = at(indices[3 * t + 2]);
            const int n = order[t];
            for (auto& row : rows) row.assign(std::size_t(n) + 2, SurfaceDistance::Hint{});
            for (int i = 0; i <= n; ++i)
                for (int j = 0; i + j <= n; ++j) {
                    std::vector<SurfaceDistance::Hint>& above = rows[(i + 1) % 2];
                    SurfaceDistance::Hint& here = rows[i % 2][std::size_t(j)];
                    here = last;  // for a point that needs no query, its neighbour's
                    const Eigen::Vector3d p = lattice_point(a, b, c, n, i, j);
                    const double known = worst.load(std::memory_order_relaxed);
                    const double reach = known - corners_off;  // squared below: no roots for the points it settles
                    if (reach >= 0 && std::min({(p - a).squaredNorm(), (p - b).squaredNorm(), (p - c).squaredNorm()}) <= reach * reach)
                        continue;
                    const double slack = known - anchor_bound;
                    if (slack >= 0 && (p - anchor).squaredNorm() <= slack * slack) continue;
                    const SurfaceDistance::Hint hints[3] = {last, above[std::size_t(j)], above[std::size_t(j) + 1]};
                    double bound = to.near_bound(p, known, range, hints, &here);
                    last = here;
                    if (bound > known) {
                        bound = to.distance(p, range);
                        raise(bound);
                    }
                    anchor = p;
                    anchor_bound = bound;
                }
        }
    });
    return worst.load();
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
