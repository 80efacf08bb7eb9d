// georeference_mesh: every vertex through PROJ into ENU at the model's centre; root transform ×
// vertex must land where PROJ's direct source → EPSG:4978 transformation puts the same point.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>

#include <Eigen/Geometry>
#include <nlohmann/json.hpp>
#include <proj.h>

#include "tessera/builder/cave_generator.hpp"
#include "tessera/builder/pipeline.hpp"
#include "tessera/georeference.hpp"
#include "tessera/mesh.hpp"
#include "tessera/readers.hpp"
#include "tessera/tileset.hpp"

namespace fs = std::filesystem;
using namespace tessera;

namespace {

// Direct PROJ, independent of the code under test: `crs` (x = easting/longitude) → `target`.
struct Direct {
    PJ_CONTEXT* ctx = proj_context_create();
    PJ* pj = nullptr;
    Direct(const std::string& crs, const std::string& target = "EPSG:4978") {
        PJ* raw = proj_create_crs_to_crs(ctx, crs.c_str(), target.c_str(), nullptr);
        pj = proj_normalize_for_visualization(ctx, raw);
        proj_destroy(raw);
    }
    ~Direct() {
        proj_destroy(pj);
        proj_context_destroy(ctx);
    }
    Eigen::Vector3d operator()(const Eigen::Vector3d& p, PJ_DIRECTION dir = PJ_FWD) const {
        PJ_COORD c = proj_trans(pj, dir, proj_coord(p[0], p[1], p[2], 0));
        return {c.xyz.x, c.xyz.y, c.xyz.z};
    }
};

// A wavy 100 m × 100 m patch of `side`² vertices at (lat, lon) in `crs`, stored like a reader does
// (float offsets from a rounded double origin); `absolute` gets each vertex as the reader holds it.
Mesh patch_at(const std::string& crs, double lat, double lon, int side, std::vector<Eigen::Vector3d>& absolute) {
    Direct to_crs("EPSG:4326", crs);
    const Eigen::Vector3d corner = to_crs(Eigen::Vector3d(lon, lat, 0));
    Mesh mesh;
    mesh.origin = {std::round(corner[0]), std::round(corner[1]), 50.0};
    absolute.clear();
    for (int j = 0; j < side; ++j)
        for (int i = 0; i < side; ++i) {
            const double dx = 100.0 * i / (side - 1), dy = 100.0 * j / (side - 1);
            const double dz = 20.0 * std::sin(dx / 13.0) * std::cos(dy / 17.0) + 0.1 * i;
            const float f[3] = {float(corner[0] - mesh.origin[0] + dx), float(corner[1] - mesh.origin[1] + dy), float(dz)};
            for (float v : f) mesh.positions.push_back(v);
            absolute.emplace_back(mesh.origin[0] + double(f[0]), mesh.origin[1] + double(f[1]), mesh.origin[2] + double(f[2]));
        }
    for (int j = 0; j + 1 < side; ++j)
        for (int i = 0; i + 1 < side; ++i) {
            const auto a = std::uint32_t(j * side + i);
            for (std::uint32_t v : {a, a + 1, a + std::uint32_t(side) + 1, a, a + std::uint32_t(side) + 1, a + std::uint32_t(side)})
                mesh.indices.push_back(v);
            mesh.triangle_material.push_back(0);
            mesh.triangle_material.push_back(0);
        }
    mesh.materials.emplace_back();
    return mesh;
}

// The root transform takes the float positions (it already holds mesh.origin).
Eigen::Vector3d placed(const GeoreferenceResult& r, const Mesh& mesh, std::size_t v) {
    const Eigen::Map<const Eigen::Matrix4d> root(r.root_transform.data());
    const Eigen::Vector4d p(mesh.positions[3 * v], mesh.positions[3 * v + 1], mesh.positions[3 * v + 2], 1.0);
    return (root * p).head<3>();
}

double max_error_mm(const std::string& crs, const GeoreferenceResult& r, const Mesh& mesh,
                    const std::vector<Eigen::Vector3d>& absolute, const Eigen::Vector3d& offset = Eigen::Vector3d::Zero()) {
    Direct direct(crs);
    double worst = 0;
    for (std::size_t v = 0; v < absolute.size(); ++v)
        worst = std::max(worst, (placed(r, mesh, v) - direct(absolute[v] + offset)).norm());
    return 1000.0 * worst;
}

fs::path temp_dir(const std::string& name) {
    fs::path dir = fs::temp_directory_path() / ("tessera-georef-mesh-" + name + "-" + std::to_string(::getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    return dir;
}

}  // namespace

struct FarFromCentralMeridian : ::testing::TestWithParam<std::tuple<const char*, double, double>> {};

// 3° off the central meridian the grid scale and convergence are largest: an origin-only
// reprojection is decimetres off at the patch's far corner; every-vertex reprojection is not.
TEST_P(FarFromCentralMeridian, EveryVertexWithinOneMillimetreOfDirectProj) {
    const auto [crs, lat, lon] = GetParam();
    std::vector<Eigen::Vector3d> absolute;
    Mesh mesh = patch_at(crs, lat, lon, 60, absolute);
    ASSERT_GT(std::abs(mesh.origin[0] - 500000.0), 200000.0);  // ~3° from the central meridian
    Georeference g;
    g.srs = crs;
    const GeoreferenceResult r = georeference_mesh(mesh, g);
    EXPECT_TRUE(r.on_earth);
    EXPECT_EQ(mesh.origin, (std::array<double, 3>{0, 0, 0}));
    EXPECT_NEAR(r.centre_lla[0], lat, 0.01);
    EXPECT_NEAR(r.centre_lla[1], lon, 0.01);
    const double err = max_error_mm(crs, r, mesh, absolute);
    // What reprojecting only the origin would give: grid metres taken as ENU metres at the centre.
    Direct direct(crs);
    const Eigen::Vector3d centre = 0.5 * (absolute.front() + absolute.back());
    const Eigen::Map<const Eigen::Matrix4d> root(r.root_transform.data());
    double origin_only = 0;
    for (const auto& a : absolute) {
        const Eigen::Vector3d naive = root.topLeftCorner<3, 3>() * (a - centre) + direct(centre);
        origin_only = std::max(origin_only, (naive - direct(a)).norm());
    }
    std::printf("[ measure  ] %s: origin-only reprojection would be %.1f mm off\n", crs, 1000 * origin_only);
    EXPECT_GT(1000 * origin_only, 10 * err);
    std::printf("[ measure  ] %s: %zu vertices, max error %.4f mm vs direct PROJ, %.3g vertices/s\n", crs,
                mesh.vertex_count(), err, r.vertices_per_second);
    EXPECT_LT(err, 1.0);
    // Positions are metres in ENU at the centre: small, z up.
    for (float p : mesh.positions) EXPECT_LT(std::abs(p), 100.0f);
}

INSTANTIATE_TEST_SUITE_P(Projected, FarFromCentralMeridian,
                         ::testing::Values(std::make_tuple("EPSG:4547", 35.0, 117.0),    // CGCS2000 3° GK CM 114E
                                           std::make_tuple("EPSG:32650", 35.0, 114.0)));  // UTM 50N, CM 117E

TEST(GeoreferenceMesh, WktAndOffsetGiveTheSamePlacement) {
    // Metashape / RealityCapture export coordinates minus a shift: --origin adds it back.
    std::vector<Eigen::Vector3d> absolute;
    Mesh shifted = patch_at("EPSG:32650", 35.0, 114.0, 20, absolute);
    const Eigen::Vector3d shift(shifted.origin[0], shifted.origin[1], 0.0);
    shifted.origin = {0, 0, shifted.origin[2]};
    Direct any("EPSG:32650");
    PJ* crs = proj_create(any.ctx, "EPSG:32650");
    Georeference g;
    g.srs = proj_as_wkt(any.ctx, crs, PJ_WKT2_2019, nullptr);
    proj_destroy(crs);
    g.offset = {shift[0], shift[1], shift[2]};
    const GeoreferenceResult r = georeference_mesh(shifted, g);
    EXPECT_LT(max_error_mm("EPSG:32650", r, shifted, absolute), 1.0);
    EXPECT_NE(r.crs_name.find("UTM zone 50N"), std::string::npos) << r.crs_name;
}

TEST(GeoreferenceMesh, GeoidHeightsUseTheInstalledGrid) {
    // EGM96 (egm96_15.gtx ships in proj-data): orthometric heights become ellipsoidal ones.
    if (!fs::exists("/usr/share/proj/egm96_15.gtx") && !fs::exists("/usr/share/proj/us_nga_egm96_15.tif"))
        GTEST_SKIP() << "EGM96 grid not installed";
    std::vector<Eigen::Vector3d> absolute;
    Mesh mesh = patch_at("EPSG:4547", 35.0, 117.0, 10, absolute);
    Mesh ellipsoidal = mesh;
    Georeference g;
    g.srs = "EPSG:4547+5773";
    const GeoreferenceResult r = georeference_mesh(mesh, g);
    g.srs = "EPSG:4547";
    const GeoreferenceResult e = georeference_mesh(ellipsoidal, g);
    EXPECT_GT(std::abs(r.centre_lla[2] - e.centre_lla[2]), 5.0) << "geoid undulation not applied";
    EXPECT_EQ(r.input_heights, "EGM96 height");
    EXPECT_EQ(e.input_heights, "ellipsoidal");
    EXPECT_LT(max_error_mm("EPSG:4547+5773", r, mesh, absolute), 1.0);
}

TEST(GeoreferenceMesh, MissingGeoidGridIsNamed) {
    std::vector<Eigen::Vector3d> absolute;
    Mesh mesh = patch_at("EPSG:32650", 35.0, 114.0, 5, absolute);
    Georeference g;
    g.srs = "EPSG:32650+3855";  // EGM2008 height: us_nga_egm08_25.tif is not in proj-data
    try {
        georeference_mesh(mesh, g);
        FAIL() << "expected InputError for the missing EGM2008 grid";
    } catch (const InputError& e) {
        EXPECT_NE(std::string(e.what()).find("egm08"), std::string::npos) << e.what();
        EXPECT_NE(std::string(e.what()).find("not installed"), std::string::npos) << e.what();
    }
}

TEST(GeoreferenceMesh, UnknownOrUnplaceableSrsIsAnInputError) {
    std::vector<Eigen::Vector3d> absolute;
    Mesh mesh = patch_at("EPSG:32650", 35.0, 114.0, 5, absolute);
    Georeference g;
    g.srs = "EPSG:999999";
    EXPECT_THROW(georeference_mesh(mesh, g), InputError);
    g.srs = "not a crs";
    EXPECT_THROW(georeference_mesh(mesh, g), InputError);
    g.srs = "EPSG:4326";  // UTM metres taken for degrees
    EXPECT_THROW(georeference_mesh(mesh, g), InputError);
}

TEST(GeoreferenceMesh, LocalFrameKeepsCoordinatesAndAddsTheOffset) {
    std::vector<Eigen::Vector3d> absolute;
    Mesh mesh = patch_at("EPSG:32650", 35.0, 114.0, 5, absolute);
    const auto positions = mesh.positions;
    Georeference g;
    g.srs = "LOCAL";
    g.offset = {10, 20, 30};
    const GeoreferenceResult r = georeference_mesh(mesh, g);
    EXPECT_FALSE(r.on_earth);
    EXPECT_EQ(mesh.positions, positions);
    for (std::size_t v = 0; v < absolute.size(); ++v)
        EXPECT_LT((placed(r, mesh, v) - absolute[v] - Eigen::Vector3d(10, 20, 30)).norm(), 1e-9);
}

TEST(GeoreferenceMesh, ThroughputOnAMillionVertices) {
    std::vector<Eigen::Vector3d> absolute;
    Mesh mesh = patch_at("EPSG:4547", 35.0, 117.0, 1000, absolute);
    Georeference g;
    g.srs = "EPSG:4547";
    const GeoreferenceResult r = georeference_mesh(mesh, g);
    std::printf("[ measure  ] georeference_mesh EPSG:4547 → ENU: %zu vertices, %.3g vertices/s\n", mesh.vertex_count(),
                r.vertices_per_second);
    EXPECT_GT(r.vertices_per_second, 1e5);
    Direct direct("EPSG:4547");
    double worst = 0;
    for (std::size_t v = 0; v < absolute.size(); v += 997) worst = std::max(worst, (placed(r, mesh, v) - direct(absolute[v])).norm());
    EXPECT_LT(worst, 1e-3);
}

// The whole build: metadata.xml with an EPSG SRS and SRSOrigin; root × tile transforms × leaf vertex
// lands known input points at the ECEF position PROJ gives them directly.
TEST(GeoreferenceMesh, BuiltTilesetLandsInputPointsAtTheirEcefPosition) {
    const fs::path dir = temp_dir("build");
    CaveOptions cave;
    cave.triangles = 6000;
    cave.atlases = 1;
    cave.texture_size = 64;
    generate_cave(cave, dir / "Data");
    const std::array<double, 3> srs_origin{245000.0, 3876000.0, 120.0};  // UTM 50N near 35N 114E
    std::ofstream(dir / "metadata.xml") << "<?xml version=\"1.0\"?>\n<ModelMetadata version=\"1\">\n"
                                        << "  <SRS>EPSG:32650</SRS>\n  <SRSOrigin>245000,3876000,120</SRSOrigin>\n</ModelMetadata>\n";
    BuildOptions options;
    options.inputs = {dir / "Data" / "cave.obj"};
    options.output = dir / "out";
    options.tile_triangles = 1500;
    options.quiet = true;
    const nlohmann::json report = build_tileset(options);
    const auto& geo = report["georeference"];
    EXPECT_EQ(geo["srs"], "EPSG:32650");
    EXPECT_EQ(geo["frame"], "ENU");
    EXPECT_NEAR(geo["centre"]["lat"].get<double>(), 35.0, 0.1);
    EXPECT_NEAR(geo["centre"]["lon"].get<double>(), 114.2, 0.1);
    nlohmann::json tileset = nlohmann::json::parse(std::ifstream(dir / "out" / "tileset.json"));
    EXPECT_EQ(tileset["root"]["transform"], geo["root_transform"]);
    EXPECT_TRUE(check_tileset(dir / "out" / "tileset.json").empty());

    std::vector<Eigen::Vector3d> placed_vertices;
    std::function<void(const nlohmann::json&, Eigen::Matrix4d)> walk = [&](const nlohmann::json& tile, Eigen::Matrix4d m) {
        if (tile.contains("transform")) m = m * Eigen::Map<const Eigen::Matrix4d>(tile["transform"].get<std::array<double, 16>>().data());
        if (!tile.contains("children") || tile["children"].empty()) {
            const Mesh leaf = read_gltf(dir / "out" / tile["content"]["uri"].get<std::string>());
            for (std::size_t v = 0; v < leaf.vertex_count(); ++v) {
                Eigen::Vector4d p(leaf.origin[0] + double(leaf.positions[3 * v]), leaf.origin[1] + double(leaf.positions[3 * v + 1]),
                                  leaf.origin[2] + double(leaf.positions[3 * v + 2]), 1.0);
                placed_vertices.push_back((m * p).head<3>());
            }
        }
        if (tile.contains("children"))
            for (const auto& c : tile["children"]) walk(c, m);
    };
    walk(tileset["root"], Eigen::Matrix4d::Identity());
    ASSERT_FALSE(placed_vertices.empty());

    const Mesh input = read_mesh(dir / "Data" / "cave.obj");
    Direct direct("EPSG:32650");
    double worst = 0;
    for (std::size_t v = 0; v < input.vertex_count(); v += input.vertex_count() / 25) {
        const Eigen::Vector3d model(input.origin[0] + input.positions[3 * v] + srs_origin[0],
                                    input.origin[1] + input.positions[3 * v + 1] + srs_origin[1],
                                    input.origin[2] + input.positions[3 * v + 2] + srs_origin[2]);
        const Eigen::Vector3d expected = direct(model);
        double nearest = 1e9;
        for (const auto& p : placed_vertices) nearest = std::min(nearest, (p - expected).norm());
        worst = std::max(worst, nearest);
    }
    std::printf("[ measure  ] built tileset: worst input point %.4f mm from its direct-PROJ ECEF position\n", 1000 * worst);
    EXPECT_LT(worst, 1e-3);
}
