// Stage: every vertex from its input CRS into the tileset's east-north-up frame (PROJ, double precision).
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <limits>
#include <mutex>

#include <proj.h>
#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>

#include "tessera/georeference.hpp"
#include "tessera/mesh.hpp"
#include "tessera/tileset.hpp"

namespace tessera {

namespace {

struct ProjContext {
    PJ_CONTEXT* ctx = proj_context_create();
    ProjContext() = default;
    ProjContext(const ProjContext&) = delete;
    ProjContext& operator=(const ProjContext&) = delete;
    ~ProjContext() { proj_context_destroy(ctx); }
};

struct ProjObject {
    PJ* pj = nullptr;
    explicit ProjObject(PJ* p = nullptr) : pj(p) {}
    ProjObject(const ProjObject&) = delete;
    ProjObject& operator=(const ProjObject&) = delete;
    ProjObject(ProjObject&& o) noexcept : pj(o.pj) { o.pj = nullptr; }
    ~ProjObject() {
        if (pj) proj_destroy(pj);
    }
};

bool is_local(const std::string& srs) {
    std::string s = srs;
    for (auto& c : s) c = char(std::toupper(static_cast<unsigned char>(c)));
    return s.empty() || s == "LOCAL";
}

std::array<double, 16> to_array(const Eigen::Matrix4d& m) {
    std::array<double, 16> a;
    Eigen::Map<Eigen::Matrix4d>(a.data()) = m;
    return a;
}

// A compound CRS whose vertical datum needs a geoid grid that is not installed makes PROJ fall back
// to a "ballpark" vertical step (orthometric height taken as ellipsoidal): refuse that.
void require_vertical_grids(PJ_CONTEXT* ctx, PJ* source, PJ* target, const std::string& srs) {
    const PJ_TYPE type = proj_get_type(source);
    if (type != PJ_TYPE_COMPOUND_CRS && type != PJ_TYPE_VERTICAL_CRS) return;
    PJ_OPERATION_FACTORY_CONTEXT* factory = proj_create_operation_factory_context(ctx, nullptr);
    proj_operation_factory_context_set_grid_availability_use(ctx, factory, PROJ_GRID_AVAILABILITY_IGNORED);
    proj_operation_factory_context_set_spatial_criterion(ctx, factory, PROJ_SPATIAL_CRITERION_PARTIAL_INTERSECTION);
    PJ_OBJ_LIST* ops = proj_create_operations(ctx, source, target, factory);
    std::vector<std::string> missing;
    bool needs_grid = false, has_grid = false;
    for (int i = 0; ops && i < proj_list_get_count(ops); ++i) {
        ProjObject op(proj_list_get(ctx, ops, i));
        const int grids = proj_coordoperation_get_grid_used_count(ctx, op.pj);
        if (grids == 0) continue;
        needs_grid = true;
        bool all = true;
        for (int g = 0; g < grids; ++g) {
            const char *name = nullptr, *full = nullptr, *package = nullptr, *url = nullptr;
            int direct = 0, open = 0, available = 0;
            proj_coordoperation_get_grid_used(ctx, op.pj, g, &name, &full, &package, &url, &direct, &open, &available);
            if (!available) {
                all = false;
                if (name && std::find(missing.begin(), missing.end(), name) == missing.end()) missing.emplace_back(name);
            }
        }
        has_grid = has_grid || all;
    }
    if (ops) proj_list_destroy(ops);
    proj_operation_factory_context_destroy(factory);
    if (!needs_grid || has_grid) return;
    std::string names;
    for (const auto& m : missing) names += (names.empty() ? "" : " or ") + m;
    throw InputError("SRS '" + srs + "': its vertical datum needs the geoid grid " + names +
                     ", which is not installed (PROJ searches " + std::string(proj_info().searchpath) +
                     "); install it (e.g. projsync --file NAME, or copy it there) or give the ellipsoidal-height CRS; "
                     "heights are not silently taken as ellipsoidal");
}

// Vertex i in double, through offset and similarity: its coordinates in the source CRS. Computed
// on the fly (never stored for the whole mesh) so memory stays that of the float mesh.
Eigen::Vector3d source_point(const Mesh& mesh, const Georeference& g, std::size_t i) {
    Eigen::Vector3d v;
    for (std::size_t k = 0; k < 3; ++k) v[Eigen::Index(k)] = mesh.origin[k] + double(mesh.positions[3 * i + k]) + g.offset[k];
    return g.similarity ? g.similarity->apply(v) : v;
}

struct Box {
    Eigen::Vector3d lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
    Eigen::Vector3d hi = -lo;
    Eigen::Vector3d centre() const { return 0.5 * (lo + hi); }
};

Box source_box(const Mesh& mesh, const Georeference& g) {
    return tbb::parallel_reduce(
        tbb::blocked_range<std::size_t>(0, mesh.vertex_count(), 1 << 15), Box{},
        [&](const auto& range, Box box) {
            for (std::size_t i = range.begin(); i < range.end(); ++i) {
                const Eigen::Vector3d v = source_point(mesh, g, i);
                box.lo = box.lo.cwiseMin(v);
                box.hi = box.hi.cwiseMax(v);
            }
            return box;
        },
        [](Box a, const Box& b) {
            a.lo = a.lo.cwiseMin(b.lo);
            a.hi = a.hi.cwiseMax(b.hi);
            return a;
        });
}

// Keeps the frame the coordinates are in (LOCAL or a given ENU): floats relative to a new origin.
void store_relative(Mesh& mesh, const Georeference& g) {
    const Eigen::Vector3d c = (g.centre ? Eigen::Vector3d((*g.centre)[0], (*g.centre)[1], (*g.centre)[2])
                                        : source_box(mesh, g).centre()).array().round();
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, mesh.vertex_count(), 1 << 15), [&](const auto& range) {
        for (std::size_t i = range.begin(); i < range.end(); ++i) {
            const Eigen::Vector3d v = source_point(mesh, g, i) - c;  // reads vertex i before overwriting it
            for (std::size_t k = 0; k < 3; ++k) mesh.positions[3 * i + k] = float(v[Eigen::Index(k)]);
        }
    });
    mesh.origin = {c[0], c[1], c[2]};
}

}  // namespace

std::array<double, 6> source_bounds(const Mesh& mesh, const Georeference& g) {
    const Box box = source_box(mesh, g);
    return {box.lo[0], box.lo[1], box.lo[2], box.hi[0], box.hi[1], box.hi[2]};
}

namespace {

GeoreferenceResult place_mesh(Mesh& mesh, const Georeference& g) {
    const auto start = std::chrono::steady_clock::now();
    GeoreferenceResult result;
    const auto finish = [&] {
        const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
        result.vertices_per_second = s > 0 ? double(mesh.vertex_count()) / s : 0;
        return result;
    };
    const auto enu = parse_enu_srs(g.srs);
    if (enu || is_local(g.srs)) {
        if (g.similarity && mesh.vertex_count() > 0) {
            store_relative(mesh, g);
        } else {
            for (int k = 0; k < 3; ++k) mesh.origin[std::size_t(k)] += g.offset[std::size_t(k)];  // exact: no float touched
        }
        Eigen::Matrix4d frame = Eigen::Matrix4d::Identity();
        frame.block<3, 1>(0, 3) = Eigen::Vector3d(mesh.origin[0], mesh.origin[1], mesh.origin[2]);
        if (enu) {
            const auto m = enu_to_ecef((*enu)[0], (*enu)[1], (*enu)[2]);
            frame = Eigen::Map<const Eigen::Matrix4d>(m.data()) * frame;
            result.on_earth = true;
            result.centre_lla = *enu;
            result.crs_name = "ENU";
        } else {
            result.crs_name = "LOCAL";
        }
        result.root_transform = to_array(frame);
        return finish();
    }

    ProjContext context;
    PJ_CONTEXT* ctx = context.ctx;
    proj_log_level(ctx, PJ_LOG_NONE);
    ProjObject source(proj_create(ctx, g.srs.c_str()));
    if (!source.pj || !proj_is_crs(source.pj))
        throw InputError("SRS '" + g.srs + "': PROJ does not know this coordinate reference system (expected EPSG:n, "
                         "ENU:lat,lon[,h], WKT or LOCAL)");
    const PJ_TYPE type = proj_get_type(source.pj);
    if (g.similarity && (type == PJ_TYPE_GEOGRAPHIC_2D_CRS || type == PJ_TYPE_GEOGRAPHIC_3D_CRS))
        throw InputError("SRS '" + g.srs + "' is geographic (degrees): control points need surveyed coordinates in metres "
                         "(a projected CRS, ECEF or ENU:lat,lon)");
    ProjObject ecef(proj_create(ctx, "EPSG:4978"));
    require_vertical_grids(ctx, source.pj, ecef.pj, g.srs);
    ProjObject raw(proj_create_crs_to_crs_from_pj(ctx, source.pj, ecef.pj, nullptr, nullptr));
    if (!raw.pj) throw InputError("SRS '" + g.srs + "': PROJ finds no transformation to ECEF (EPSG:4978)");
    // x = easting / longitude, y = northing / latitude, whatever the CRS's declared axis order.
    ProjObject op(proj_normalize_for_visualization(ctx, raw.pj));
    if (!op.pj) throw InputError("SRS '" + g.srs + "': PROJ cannot normalise the axis order of the transformation");
    result.crs_name = proj_get_name(source.pj) ? proj_get_name(source.pj) : g.srs;
    result.operation = proj_get_name(op.pj) ? proj_get_name(op.pj) : "";
    result.on_earth = true;
    result.operation_accuracy_m = proj_coordoperation_get_accuracy(ctx, raw.pj);
    result.ballpark = proj_coordoperation_has_ballpark_transformation(ctx, raw.pj) != 0;
    if (type == PJ_TYPE_COMPOUND_CRS) {
        ProjObject vertical(proj_crs_get_sub_crs(ctx, source.pj, 1));
        if (vertical.pj && proj_get_name(vertical.pj)) result.input_heights = proj_get_name(vertical.pj);
    } else if (type == PJ_TYPE_GEOCENTRIC_CRS) {
        result.input_heights = "geocentric";
    }

    const Box box = source_box(mesh, g);
    const Eigen::Vector3d c = g.centre ? Eigen::Vector3d((*g.centre)[0], (*g.centre)[1], (*g.centre)[2]) : box.centre();
    if (type == PJ_TYPE_GEOGRAPHIC_2D_CRS || type == PJ_TYPE_GEOGRAPHIC_3D_CRS) {
        // Metres read as degrees would span continents: catch the wrong SRS before building it.
        const double span = std::max(box.hi[0] - box.lo[0], box.hi[1] - box.lo[1]);
        if (span > 1.0)
            throw InputError("SRS '" + g.srs + "' is geographic (x = longitude, y = latitude in degrees) but the model spans " +
                             std::to_string(span) + "°: are the coordinates metres in a projected CRS?");
    }
    PJ_COORD centre = proj_trans(op.pj, PJ_FWD, proj_coord(c[0], c[1], c[2], 0));
    if (!std::isfinite(centre.xyz.x) || std::abs(centre.xyz.x) == HUGE_VAL)
        throw InputError("SRS '" + g.srs + "': the model's centre (" + std::to_string(c[0]) + ", " + std::to_string(c[1]) +
                         ", " + std::to_string(c[2]) + ") cannot be transformed to ECEF — outside the CRS's area, "
                         "or a missing --origin / SRSOrigin offset?");
    ProjObject geodetic_raw(proj_create_crs_to_crs(ctx, "EPSG:4978", "EPSG:4979", nullptr));
    ProjObject geodetic(proj_normalize_for_visualization(ctx, geodetic_raw.pj));
    PJ_COORD lla = proj_trans(geodetic.pj, PJ_FWD, centre);
    result.centre_lla = {lla.lpz.phi, lla.lpz.lam, lla.lpz.z};
    result.root_transform = enu_to_ecef(result.centre_lla[0], result.centre_lla[1], result.centre_lla[2]);
    const Eigen::Map<const Eigen::Matrix4d> frame(result.root_transform.data());
    const Eigen::Matrix3d to_enu = frame.topLeftCorner<3, 3>().transpose();
    const Eigen::Vector3d ecef_origin = frame.block<3, 1>(0, 3);

    // PJ objects are not thread-safe: one clone (and context) per worker thread.
    struct Worker {
        ProjContext context;
        ProjObject op;
        std::vector<double> x, y, z;
    };
    tbb::enumerable_thread_specific<Worker> workers;
    std::mutex clone_mutex;
    std::atomic<std::size_t> failed{std::numeric_limits<std::size_t>::max()};
    const std::size_t n = mesh.vertex_count();
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 1 << 14), [&](const auto& range) {
        Worker& w = workers.local();
        if (!w.op.pj) {
            proj_log_level(w.context.ctx, PJ_LOG_NONE);
            std::lock_guard lock(clone_mutex);
            w.op.pj = proj_clone(w.context.ctx, op.pj);
        }
        const std::size_t count = range.size();
        w.x.resize(count);
        w.y.resize(count);
        w.z.resize(count);
        for (std::size_t i = 0; i < count; ++i) {
            const Eigen::Vector3d v = source_point(mesh, g, range.begin() + i);
            w.x[i] = v[0];
            w.y[i] = v[1];
            w.z[i] = v[2];
        }
        proj_trans_generic(w.op.pj, PJ_FWD, w.x.data(), sizeof(double), count, w.y.data(), sizeof(double), count,
                           w.z.data(), sizeof(double), count, nullptr, 0, 0);
        for (std::size_t i = 0; i < count; ++i) {
            const std::size_t v = range.begin() + i;
            if (!std::isfinite(w.x[i]) || !std::isfinite(w.y[i]) || !std::isfinite(w.z[i]) ||
                std::abs(w.x[i]) == HUGE_VAL) {
                std::size_t expected = failed.load();
                while (v < expected && !failed.compare_exchange_weak(expected, v)) {}
                continue;
            }
            const Eigen::Vector3d local = to_enu * (Eigen::Vector3d(w.x[i], w.y[i], w.z[i]) - ecef_origin);
            for (int k = 0; k < 3; ++k) mesh.positions[3 * v + std::size_t(k)] = float(local[k]);
        }
    });
    if (failed.load() != std::numeric_limits<std::size_t>::max()) {
        const std::size_t v = failed.load();
        const Eigen::Vector3d p = source_point(mesh, g, v);  // its floats were left untouched
        throw InputError("SRS '" + g.srs + "': vertex " + std::to_string(v) + " at (" + std::to_string(p[0]) + ", " +
                         std::to_string(p[1]) + ", " + std::to_string(p[2]) +
                         ") cannot be transformed to ECEF (outside the CRS's area, or a grid it needs is missing)");
    }
    mesh.origin = {0, 0, 0};
    return finish();
}

}  // namespace

GeoreferenceResult georeference_mesh(Mesh& mesh, const Georeference& g) {
    if (g.srs_from.empty()) return place_mesh(mesh, g);
    try {
        return place_mesh(mesh, g);
    } catch (const InputError& e) {
        throw InputError(g.srs_from + ": <SRS>: " + e.what());
    }
}

}  // namespace tessera
