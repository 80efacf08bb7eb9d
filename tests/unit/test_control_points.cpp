// Control points → 7-parameter similarity: known transforms (with and without noise) are recovered,
// residuals are reported and flagged, bad CSVs name the line.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <random>

#include <Eigen/Geometry>
#include <nlohmann/json.hpp>
#include <proj.h>

#include "tessera/builder/cave_generator.hpp"
#include "tessera/builder/pipeline.hpp"
#include "tessera/georeference.hpp"
#include "tessera/mesh.hpp"
#include "tessera/readers.hpp"

namespace fs = std::filesystem;
using namespace tessera;

namespace {

fs::path temp_dir(const std::string& name) {
    fs::path dir = fs::temp_directory_path() / ("tessera-control-" + name + "-" + std::to_string(::getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    return dir;
}

// A cave's local control network mapped into Gauss-Krüger coordinates (millions of metres).
Similarity known_transform() {
    Similarity s;
    s.scale = 1.000237;
    s.rotation = (Eigen::AngleAxisd(0.7, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(0.002, Eigen::Vector3d::UnitX()) *
                  Eigen::AngleAxisd(-0.001, Eigen::Vector3d::UnitY())).toRotationMatrix();
    s.translation = Eigen::Vector3d(772431.25, 3877210.5, 1103.75);
    return s;
}

std::vector<ControlPoint> points_for(const Similarity& s, int n, double noise, unsigned seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> where(-50.0, 50.0);
    std::normal_distribution<double> jitter(0.0, noise > 0 ? noise : 1.0);
    std::vector<ControlPoint> points;
    for (int i = 0; i < n; ++i) {
        ControlPoint p;
        p.name = "GCP" + std::to_string(i + 1);
        p.model = Eigen::Vector3d(where(rng), where(rng), 0.2 * where(rng));
        p.surveyed = s.apply(p.model);
        if (noise > 0) p.surveyed += Eigen::Vector3d(jitter(rng), jitter(rng), jitter(rng));
        points.push_back(p);
    }
    return points;
}

}  // namespace

TEST(ControlPoints, NoiseFreeRecoversTheTransform) {
    const Similarity s = known_transform();
    const SimilarityFit fit = fit_similarity(points_for(s, 8, 0.0, 1));
    EXPECT_LT(std::abs(fit.transform.scale / s.scale - 1.0), 1e-6);
    EXPECT_LT((fit.transform.rotation - s.rotation).norm(), 1e-9);
    EXPECT_LT((fit.transform.translation - s.translation).norm(), 1e-6);
    EXPECT_LT(fit.rmse, 1e-6);
    EXPECT_LT(fit.max, 1e-6);
}

TEST(ControlPoints, NoisyPointsGiveResidualsAtTheNoiseLevel) {
    const Similarity s = known_transform();
    const double sigma = 0.005;  // 5 mm per axis, a good total-station survey
    const auto points = points_for(s, 40, sigma, 7);
    const SimilarityFit fit = fit_similarity(points);
    // Residual length RMSE ≈ σ·√3·√(1 − 7/(3n)) for 7 parameters fitted to 3n coordinates.
    const double expected = sigma * std::sqrt(3.0 * (1.0 - 7.0 / (3.0 * 40)));
    EXPECT_NEAR(fit.rmse, expected, 0.3 * expected);
    EXPECT_LT(std::abs(fit.transform.scale / s.scale - 1.0), 2e-4);
    EXPECT_LT(Eigen::AngleAxisd(fit.transform.rotation * s.rotation.transpose()).angle(), 2e-4);
    // Every model point lands within a few σ of the true transform.
    for (const auto& p : points) EXPECT_LT((fit.transform.apply(p.model) - s.apply(p.model)).norm(), 5 * sigma);
}

TEST(ControlPoints, ReportFlagsPointsBeyondTheThreshold) {
    auto points = points_for(known_transform(), 10, 0.002, 3);
    points[4].surveyed += Eigen::Vector3d(0.0, 0.0, 0.5);  // a mis-identified target
    const SimilarityFit fit = fit_similarity(points);
    const nlohmann::json report = report_control_points(points, fit, 0.05, nullptr);
    EXPECT_EQ(report["count"], 10);
    EXPECT_TRUE(report["points"][4]["flagged"].get<bool>());
    EXPECT_EQ(report["points"][4]["name"], "GCP5");
    EXPECT_GE(report["flagged"].get<int>(), 1);
    EXPECT_NEAR(report["max"].get<double>(), fit.max, 1e-12);
    EXPECT_GT(fit.max, 0.3);
    // Fitted without it, the others put it the full 0.5 m away; they themselves stay near the noise.
    ASSERT_EQ(fit.leave_one_out.size(), points.size());
    EXPECT_NEAR(fit.leave_one_out[4], 0.5, 0.05);
    EXPECT_EQ(std::max_element(fit.leave_one_out.begin(), fit.leave_one_out.end()) - fit.leave_one_out.begin(), 4);
    EXPECT_NEAR(report["points"][4]["leave_one_out"].get<double>(), fit.leave_one_out[4], 1e-12);
}

TEST(ControlPoints, ReadsCsvWithHeaderCommentsAndBlankLines) {
    const fs::path dir = temp_dir("read");
    std::ofstream(dir / "gcp.csv") << "name,x,y,z,X,Y,Z\r\n# surveyed 2026-05\n\nA, 1, 2, 3, 500001, 4000002, 103\n"
                                   << "\"B\",4,5,6,500004.5,4000005.5,106.25\n";
    const auto points = read_control_points(dir / "gcp.csv");
    ASSERT_EQ(points.size(), 2u);
    EXPECT_EQ(points[0].name, "A");
    EXPECT_EQ(points[1].name, "B");
    EXPECT_EQ(points[1].line, 5);
    EXPECT_DOUBLE_EQ(points[1].surveyed[0], 500004.5);
    EXPECT_DOUBLE_EQ(points[1].surveyed[2], 106.25);
}

TEST(ControlPoints, BadCsvNamesTheLine) {
    const fs::path dir = temp_dir("bad");
    const auto message = [&](const std::string& text) {
        std::ofstream(dir / "gcp.csv") << text;
        try {
            read_control_points(dir / "gcp.csv");
        } catch (const InputError& e) {
            return std::string(e.what());
        }
        return std::string("no error");
    };
    std::string m = message("name,x,y,z,X,Y,Z\nA,1,2,3,4,5,6\nB,1,2,abc,4,5,6\n");
    EXPECT_NE(m.find("gcp.csv:3"), std::string::npos) << m;
    EXPECT_NE(m.find("'abc' is not a number"), std::string::npos) << m;
    m = message("name,x,y,z,X,Y,Z\nA,1,2,3,4,5\n");
    EXPECT_NE(m.find("gcp.csv:2"), std::string::npos) << m;
    EXPECT_NE(m.find("7 comma-separated columns"), std::string::npos) << m;
    m = message("");
    EXPECT_NE(m.find("empty"), std::string::npos) << m;
    EXPECT_THROW(read_control_points(dir / "missing.csv"), InputError);
}

TEST(ControlPoints, TooFewOrCollinearPointsAreErrors) {
    auto points = points_for(known_transform(), 2, 0.0, 5);
    EXPECT_THROW(fit_similarity(points), InputError);
    for (int i = 0; i < 4; ++i) {
        ControlPoint p;
        p.name = "L" + std::to_string(i);
        p.model = Eigen::Vector3d(i, 2.0 * i, 0.5 * i);
        p.surveyed = known_transform().apply(p.model);
        points.push_back(p);
    }
    points.erase(points.begin(), points.begin() + 2);
    EXPECT_THROW(fit_similarity(points), InputError);
}

// A cave in its own frame, tied to CGCS2000 Gauss-Krüger (EPSG:4547) by control points: the build
// fits the similarity, reports the residuals, and places every vertex where PROJ puts its surveyed
// coordinates.
TEST(ControlPoints, BuildPlacesALocalModelThroughControlPoints) {
    const fs::path dir = temp_dir("build");
    CaveOptions cave;
    cave.triangles = 5000;
    cave.atlases = 1;
    cave.texture_size = 64;
    generate_cave(cave, dir / "model");
    const Mesh input = read_mesh(dir / "model" / "cave.obj");
    const Similarity s = known_transform();
    {
        std::ofstream csv(dir / "gcp.csv");
        csv.precision(17);
        csv << "name,x,y,z,X,Y,Z\n";
        for (std::size_t v = 0; v < input.vertex_count(); v += input.vertex_count() / 6) {
            const Eigen::Vector3d m(input.origin[0] + input.positions[3 * v], input.origin[1] + input.positions[3 * v + 1],
                                    input.origin[2] + input.positions[3 * v + 2]);
            const Eigen::Vector3d x = s.apply(m);
            csv << "P" << v << "," << m[0] << "," << m[1] << "," << m[2] << "," << x[0] << "," << x[1] << "," << x[2] << "\n";
        }
    }
    BuildOptions options;
    options.inputs = {dir / "model" / "cave.obj"};
    options.output = dir / "out";
    options.tile_triangles = 1500;
    options.quiet = true;
    options.srs = "EPSG:4547";
    options.control_points = dir / "gcp.csv";
    const nlohmann::json report = build_tileset(options);
    const auto& cp = report["georeference"]["control_points"];
    EXPECT_LT(cp["rmse"].get<double>(), 1e-6);
    EXPECT_EQ(cp["flagged"], 0);
    EXPECT_NEAR(cp["scale"].get<double>(), s.scale, 1e-6 * s.scale);

    // Root × leaf vertices against PROJ's direct EPSG:4547 → EPSG:4978 of the surveyed coordinates.
    PJ_CONTEXT* ctx = proj_context_create();
    PJ* raw = proj_create_crs_to_crs(ctx, "EPSG:4547", "EPSG:4978", nullptr);
    PJ* direct = proj_normalize_for_visualization(ctx, raw);
    nlohmann::json tileset = nlohmann::json::parse(std::ifstream(dir / "out" / "tileset.json"));
    std::vector<Eigen::Vector3d> placed;
    std::function<void(const nlohmann::json&, Eigen::Matrix4d)> walk = [&](const nlohmann::json& tile, Eigen::Matrix4d m) {
        if (tile.contains("transform")) m = m * Eigen::Map<const Eigen::Matrix4d>(tile["transform"].get<std::array<double, 16>>().data());
        if (!tile.contains("children") || tile["children"].empty()) {
            const Mesh leaf = read_gltf(dir / "out" / tile["content"]["uri"].get<std::string>());
            for (std::size_t v = 0; v < leaf.vertex_count(); ++v)
                placed.push_back((m * Eigen::Vector4d(leaf.origin[0] + leaf.positions[3 * v], leaf.origin[1] + leaf.positions[3 * v + 1],
                                                      leaf.origin[2] + leaf.positions[3 * v + 2], 1.0)).head<3>());
        }
        for (const auto& c : tile.value("children", nlohmann::json::array())) walk(c, m);
    };
    walk(tileset["root"], Eigen::Matrix4d::Identity());
    double worst = 0;
    for (std::size_t v = 0; v < input.vertex_count(); v += input.vertex_count() / 20) {
        const Eigen::Vector3d x = s.apply(Eigen::Vector3d(input.origin[0] + input.positions[3 * v],
                                                          input.origin[1] + input.positions[3 * v + 1],
                                                          input.origin[2] + input.positions[3 * v + 2]));
        PJ_COORD e = proj_trans(direct, PJ_FWD, proj_coord(x[0], x[1], x[2], 0));
        double nearest = 1e9;
        for (const auto& p : placed) nearest = std::min(nearest, (p - Eigen::Vector3d(e.xyz.x, e.xyz.y, e.xyz.z)).norm());
        worst = std::max(worst, nearest);
    }
    proj_destroy(direct);
    proj_destroy(raw);
    proj_context_destroy(ctx);
    EXPECT_LT(worst, 1e-3);
}
