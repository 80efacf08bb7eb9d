// Tileset model: OrientedBox fitting and containment, check_tileset on hand-written tilesets,
// write_file_atomic, enu_to_ecef against the closed-form WGS84 formulas.
#include "tessera/tileset.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <random>
#include <sstream>

namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using tessera::OrientedBox;

fs::path work_dir(const std::string& name) {
    const fs::path dir = fs::path(TESSERA_BINARY_DIR) / "tileset-tests" / name;
    fs::remove_all(dir);
    fs::create_directories(dir);
    return dir;
}

Eigen::Matrix3d rotation(double ax, double ay, double az) {
    return (Eigen::AngleAxisd(az, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(ay, Eigen::Vector3d::UnitY()) *
            Eigen::AngleAxisd(ax, Eigen::Vector3d::UnitX()))
        .toRotationMatrix();
}

// ---- OrientedBox ----

TEST(TilesetBox, FitContainsAllPointsAndIsTightForRotatedThinBox) {
    // Points filling a 4 × 1 × 0.02 box, rotated and moved far from the origin.
    const Eigen::Matrix3d rot = rotation(0.3, -0.7, 1.1);
    const Eigen::Vector3d centre(1000.0, -250.0, 42.0), half(2.0, 0.5, 0.01);
    std::mt19937 rng(7);
    std::uniform_real_distribution<double> unit(-1.0, 1.0);
    std::vector<double> xyz;
    std::vector<Eigen::Vector3d> points;
    for (int i = 0; i < 4000; ++i) {
        Eigen::Vector3d local(unit(rng), unit(rng), unit(rng));
        if (i < 8) local = Eigen::Vector3d((i & 1) ? 1 : -1, (i & 2) ? 1 : -1, (i & 4) ? 1 : -1);  // the corners
        const Eigen::Vector3d p = centre + rot * local.cwiseProduct(half);
        points.push_back(p);
        xyz.insert(xyz.end(), {p.x(), p.y(), p.z()});
    }
    const OrientedBox box = OrientedBox::fit(xyz);
    for (const auto& p : points) EXPECT_TRUE(box.contains(p, 1e-9));
    const double volume = 8.0 * std::abs(box.half_axes.determinant());
    const double truth = 8.0 * half.prod();
    EXPECT_LT(volume, truth * 1.1) << "fitted volume " << volume << " vs " << truth;
    EXPECT_GT(box.half_axes.determinant(), 0) << "right-handed axes";
    EXPECT_NEAR((box.center - centre).norm(), 0.0, 1e-6);
    // Columns are orthogonal.
    const Eigen::Matrix3d g = box.half_axes.transpose() * box.half_axes;
    EXPECT_NEAR(g(0, 1), 0.0, 1e-9);
    EXPECT_NEAR(g(0, 2), 0.0, 1e-9);
    EXPECT_NEAR(g(1, 2), 0.0, 1e-9);
}

TEST(TilesetBox, FlatAndDegenerateInputsKeepInvertibleBox) {
    const std::vector<double> flat = {0, 0, 5, 1, 0, 5, 0, 1, 5, 1, 1, 5};
    const OrientedBox box = OrientedBox::fit(flat, 0.01);
    EXPECT_GT(std::abs(box.half_axes.determinant()), 0.0);
    EXPECT_GE(box.half_axes.colwise().norm().minCoeff(), 0.01 - 1e-12);
    for (std::size_t i = 0; i < flat.size(); i += 3) EXPECT_TRUE(box.contains({flat[i], flat[i + 1], flat[i + 2]}, 1e-9));

    const OrientedBox point = OrientedBox::fit(std::vector<double>{3, 4, 5});
    EXPECT_TRUE(point.contains({3, 4, 5}, 0));
    EXPECT_GT(std::abs(point.half_axes.determinant()), 0.0);

    const OrientedBox none = OrientedBox::fit(std::vector<double>{});
    EXPECT_GT(std::abs(none.half_axes.determinant()), 0.0);
}

TEST(TilesetBox, ContainsNestedButNotShifted) {
    OrientedBox outer;
    outer.center = {10, 20, 30};
    outer.half_axes = rotation(0.2, 0.4, 0.9) * Eigen::Vector3d(3, 2, 1).asDiagonal();
    OrientedBox inner = outer;
    inner.half_axes = outer.half_axes * 0.5;
    inner.center = outer.center + outer.half_axes * Eigen::Vector3d(0.4, -0.4, 0.4);
    EXPECT_TRUE(outer.contains(inner, 1e-9));
    EXPECT_TRUE(outer.contains(outer, 1e-9));
    EXPECT_FALSE(inner.contains(outer, 1e-9));

    OrientedBox shifted = inner;
    shifted.center = outer.center + outer.half_axes * Eigen::Vector3d(0.6, 0, 0);  // pokes out along axis 0
    EXPECT_FALSE(outer.contains(shifted, 1e-9));
    EXPECT_TRUE(outer.contains(shifted, 0.2 * 3 + 1e-6)) << "tolerance is in metres";

    // Point tests along each axis, just inside and just outside.
    for (int k = 0; k < 3; ++k) {
        const Eigen::Vector3d a = outer.half_axes.col(k);
        EXPECT_TRUE(outer.contains(outer.center + a * 0.999, 0));
        EXPECT_FALSE(outer.contains(outer.center + a * 1.001, 0));
        EXPECT_TRUE(outer.contains(outer.center - a * 1.001, 0.002 * a.norm()));
    }
}

TEST(TilesetBox, CornersAndArrayLayout) {
    OrientedBox b;
    b.center = {1, 2, 3};
    b.half_axes << 1, 0, 0, 0, 2, 0, 0, 0, 3;
    const auto a = b.to_array();
    EXPECT_EQ(a, (std::array<double, 12>{1, 2, 3, 1, 0, 0, 0, 2, 0, 0, 0, 3}));
    b.half_axes.col(0) = Eigen::Vector3d(1, 1, 0);
    b.half_axes.col(1) = Eigen::Vector3d(-2, 2, 0);
    EXPECT_EQ(b.to_array()[3], 1);
    EXPECT_EQ(b.to_array()[4], 1);  // x axis column first: (1, 1, 0)
    EXPECT_EQ(b.to_array()[5], 0);
    for (const auto& c : b.corners()) EXPECT_TRUE(b.contains(c, 1e-9));
}

// ---- check_tileset ----

// A glb of a JSON chunk alone: header, chunk header, "{}" padded to 4 bytes.
std::string minimal_glb() {
    const std::uint32_t words[5] = {0x46546C67u, 2, 24, 4, 0x4E4F534Au};
    return std::string(reinterpret_cast<const char*>(words), sizeof words) + "{}  ";
}

struct TilesetFixture : ::testing::Test {
    fs::path dir;
    json tileset;

    void SetUp() override {
        dir = work_dir(::testing::UnitTest::GetInstance()->current_test_info()->name());
        fs::create_directories(dir / "Data");
        for (const char* name : {"Data/root.glb", "Data/a.glb", "Data/b.glb"}) std::ofstream(dir / name, std::ios::binary) << minimal_glb();
        tileset = json::parse(R"({
          "asset": {"version": "1.1"},
          "geometricError": 20,
          "root": {
            "boundingVolume": {"box": [0,0,0, 4,0,0, 0,4,0, 0,0,4]},
            "geometricError": 5, "refine": "REPLACE",
            "transform": [1,0,0,0, 0,1,0,0, 0,0,1,0, 100,200,300,1],
            "content": {"uri": "Data/root.glb"},
            "children": [
              {"boundingVolume": {"box": [-2,0,0, 2,0,0, 0,4,0, 0,0,4]}, "geometricError": 0,
               "content": {"uri": "Data/a.glb"}},
              {"boundingVolume": {"box": [2,0,0, 2,0,0, 0,4,0, 0,0,4]}, "geometricError": 0,
               "content": {"uri": "Data/b.glb"}}
            ]
          }
        })");
    }

    std::vector<std::string> check(bool tessera_conventions = false) {
        std::ofstream(dir / "tileset.json") << tileset.dump(1);
        return tessera::check_tileset(dir / "tileset.json", {.tessera_conventions = tessera_conventions});
    }

    // Exactly one problem, mentioning `word`.
    void expect_problem(const std::string& word, bool tessera_conventions = false) {
        const auto problems = check(tessera_conventions);
        std::ostringstream all;
        for (const auto& p : problems) all << p << "\n";
        ASSERT_EQ(problems.size(), 1u) << all.str();
        EXPECT_NE(problems[0].find(word), std::string::npos) << problems[0];
    }
};

TEST_F(TilesetFixture, ValidTilesetPasses) {
    const auto problems = check();
    EXPECT_TRUE(problems.empty()) << (problems.empty() ? "" : problems[0]);
}

TEST_F(TilesetFixture, ToJsonOutputPasses) {
    tessera::Tileset t;
    t.geometric_error = 10;
    t.root.geometric_error = 3;
    t.root.content_uri = "Data/root.glb";
    t.root.box.half_axes = Eigen::Matrix3d::Identity() * 4;
    t.root.transform = std::array<double, 16>{1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 5, 6, 7, 1};
    tessera::Tile child;
    child.box.half_axes = Eigen::Matrix3d::Identity() * 2;
    child.content_uri = "Data/a.glb";
    t.root.children.push_back(child);
    tileset = tessera::to_json(t);
    EXPECT_EQ(tileset["asset"]["version"], "1.1");
    EXPECT_EQ(tileset["root"]["refine"], "REPLACE");
    EXPECT_FALSE(tileset["root"]["children"][0].contains("refine"));
    EXPECT_EQ(tileset["root"]["transform"][12], 5);
    EXPECT_TRUE(check().empty());
}

TEST_F(TilesetFixture, MissingContentFile) {
    fs::remove(dir / "Data/b.glb");
    expect_problem("Data/b.glb");
}

// The specification does not require spatial coherence, nor errors that shrink downwards, nor
// leaves at 0 (Cesium's own samples have leaves with an error): Tessera's conventions only.
TEST_F(TilesetFixture, ChildBoxOutsideParent) {
    tileset["root"]["children"][1]["boundingVolume"]["box"][0] = 3;
    EXPECT_TRUE(check().empty());
    expect_problem("inside", true);
}

TEST_F(TilesetFixture, ChildErrorAboveParent) {
    tileset["root"]["children"][0]["children"] = json::array({tileset["root"]["children"][1]});
    tileset["root"]["children"][0]["children"][0]["boundingVolume"]["box"] = {-2, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1};
    tileset["root"]["children"][0]["geometricError"] = 6;
    EXPECT_TRUE(check().empty());
    expect_problem("exceeds", true);
}

TEST_F(TilesetFixture, RootErrorAboveTilesetError) {
    tileset["geometricError"] = 4;
    EXPECT_TRUE(check().empty());
    expect_problem("exceeds", true);
}

TEST_F(TilesetFixture, LeafWithNonZeroError) {
    tileset["root"]["children"][0]["geometricError"] = 0.5;
    const auto problems = check();
    EXPECT_TRUE(problems.empty()) << problems.front();
    expect_problem("leaf", true);
}

// An implicit quadtree as Cesium's samples write it: content and subtree URIs are templates, and
// only the root subtree must exist.
TEST_F(TilesetFixture, ImplicitTilingTemplatesAreNotFiles) {
    fs::create_directories(dir / "subtrees" / "0" / "0");
    std::ofstream(dir / "subtrees/0/0/0.subtree", std::ios::binary) << "subt";
    tileset["root"].erase("children");
    tileset["root"]["content"]["uri"] = "content/{level}/{x}/{y}.glb";
    tileset["root"]["implicitTiling"] = {{"subdivisionScheme", "QUADTREE"}, {"subtreeLevels", 3}, {"availableLevels", 6},
                                         {"subtrees", {{"uri", "subtrees/{level}/{x}/{y}.subtree"}}}};
    const auto problems = check(true);
    EXPECT_TRUE(problems.empty()) << problems.front();
    tileset["root"]["content"]["uri"] = "content/{level}/{x}/{y}/{z}.glb";
    expect_problem("{z}");
    tileset["root"]["content"]["uri"] = "content/{level}/{x}/{y}.glb";
    fs::remove(dir / "subtrees/0/0/0.subtree");
    expect_problem("root subtree 'subtrees/0/0/0.subtree'");
}

// A b3dm: 28-byte header, feature table JSON (and binary), batch table, then the glb; the
// specification pads every part to 8 bytes within the file.
std::string b3dm(const std::string& feature_json, const std::string& batch_json, const std::string& glb) {
    const std::uint32_t header[7] = {0x6D643362u, 1, std::uint32_t(28 + feature_json.size() + batch_json.size() + glb.size()),
                                     std::uint32_t(feature_json.size()), 0, std::uint32_t(batch_json.size()), 0};
    return std::string(reinterpret_cast<const char*>(header), sizeof header) + feature_json + batch_json + glb;
}

TEST_F(TilesetFixture, B3dmPartsOnEightByteBoundaries) {
    // 28 + 20 = 48 and 48 + 16 = 64: aligned; the glb of 24 bytes ends at 88.
    std::ofstream(dir / "Data/a.b3dm", std::ios::binary) << b3dm(R"({"BATCH_LENGTH":0}  )", R"({"id":[]}       )", minimal_glb());
    tileset["root"]["children"][0]["content"]["uri"] = "Data/a.b3dm";
    const auto problems = check();
    EXPECT_TRUE(problems.empty()) << problems.front();
    std::ofstream(dir / "Data/a.b3dm", std::ios::binary | std::ios::trunc) << b3dm(R"({"BATCH_LENGTH":0})", "", minimal_glb() + "  ");
    expect_problem("feature table JSON ends at byte 46, not on an 8-byte boundary");
    std::string glb = minimal_glb();
    glb[8] = 30;  // the glb inside declares more than the b3dm holds
    std::ofstream(dir / "Data/a.b3dm", std::ios::binary | std::ios::trunc) << b3dm(R"({"BATCH_LENGTH":0}  )", R"({"id":[]}       )", glb);
    expect_problem("its glb: its header declares 30 bytes");
}

TEST_F(TilesetFixture, NoRefineAtRoot) {
    tileset["root"].erase("refine");
    expect_problem("refine");
}

TEST_F(TilesetFixture, BadRefineValue) {
    tileset["root"]["refine"] = "replace";
    expect_problem("refine");
}

TEST_F(TilesetFixture, TransformLastRowNotAffine) {
    tileset["root"]["transform"][3] = 0.5;
    expect_problem("affine");
}

TEST_F(TilesetFixture, TransformWrongSize) {
    tileset["root"]["transform"].erase(15);
    expect_problem("16");
}

TEST_F(TilesetFixture, ContentUriLeavingTheFolder) {
    std::ofstream(dir.parent_path() / "outside.glb") << "glTF";
    tileset["root"]["children"][0]["content"]["uri"] = "../outside.glb";
    expect_problem("leaves");
    tileset["root"]["children"][0]["content"]["uri"] = "Data/../../outside.glb";
    expect_problem("leaves");
}

TEST_F(TilesetFixture, EmptyContentFile) {
    std::ofstream(dir / "Data/a.glb", std::ios::trunc).close();
    expect_problem("empty");
}

TEST_F(TilesetFixture, TruncatedOrMalformedGlb) {
    const std::string glb = minimal_glb();
    std::ofstream(dir / "Data/a.glb", std::ios::binary | std::ios::trunc) << glb.substr(0, 22);
    expect_problem("its header declares 24 bytes, the file has 22 (truncated?)");
    std::ofstream(dir / "Data/a.glb", std::ios::binary | std::ios::trunc) << glb.substr(0, 10);
    expect_problem("truncated (no 12-byte glb header)");
    std::string chunk = glb;
    chunk[12] = 9;  // the JSON chunk claims more than the file holds
    std::ofstream(dir / "Data/a.glb", std::ios::binary | std::ios::trunc) << chunk;
    expect_problem("chunk 0 declares 9 bytes, 4 remain");
    std::ofstream(dir / "Data/a.glb", std::ios::binary | std::ios::trunc) << "GLTF" + glb.substr(4);
    expect_problem("not a glb");
}

TEST_F(TilesetFixture, MalformedJsonFile) {
    std::ofstream(dir / "tileset.json") << R"({"asset": {"version": "1.1"}, "root": )";
    const auto problems = tessera::check_tileset(dir / "tileset.json");
    ASSERT_EQ(problems.size(), 1u);
    EXPECT_NE(problems[0].find("JSON"), std::string::npos) << problems[0];
    EXPECT_NE(problems[0].find("tileset.json"), std::string::npos) << problems[0];
}

TEST_F(TilesetFixture, MissingFile) {
    const auto problems = tessera::check_tileset(dir / "nothing.json");
    ASSERT_EQ(problems.size(), 1u);
    EXPECT_NE(problems[0].find("nothing.json"), std::string::npos);
}

TEST_F(TilesetFixture, AssetVersionMissing) {
    tileset["asset"].erase("version");
    expect_problem("asset.version");
}

TEST_F(TilesetFixture, AssetVersionWrong) {
    tileset["asset"]["version"] = "2.0";
    expect_problem("asset.version");
}

TEST_F(TilesetFixture, MissingBoundingVolume) {
    tileset["root"]["children"][0].erase("boundingVolume");
    expect_problem("boundingVolume");
}

TEST_F(TilesetFixture, NonFiniteOrMissingGeometricError) {
    tileset["root"]["children"][0].erase("geometricError");
    expect_problem("geometricError");
}

TEST_F(TilesetFixture, SeveralProblemsAllReported) {
    tileset["asset"].erase("version");
    tileset["root"].erase("refine");
    fs::remove(dir / "Data/a.glb");
    tileset["root"]["children"][1]["geometricError"] = 1;
    EXPECT_EQ(check(true).size(), 4u);
}

// ---- write_file_atomic ----

TEST(TilesetWrite, AtomicWriteLeavesCompleteFileAndNoTemporary) {
    const fs::path dir = work_dir("atomic");
    std::vector<std::uint8_t> bytes(1 << 20);
    for (std::size_t i = 0; i < bytes.size(); ++i) bytes[i] = std::uint8_t(i * 31 + 7);
    tessera::write_file_atomic(dir / "a.bin", bytes);
    tessera::write_file_atomic(dir / "b.json", std::string("{\"x\": 1}"));
    tessera::write_file_atomic(dir / "b.json", std::string("{\"x\": 2}"));  // replaces
    std::ifstream in(dir / "a.bin", std::ios::binary);
    std::vector<std::uint8_t> back((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    EXPECT_EQ(back, bytes);
    std::ifstream j(dir / "b.json");
    EXPECT_EQ(std::string((std::istreambuf_iterator<char>(j)), std::istreambuf_iterator<char>()), "{\"x\": 2}");
    std::vector<std::string> names;
    for (const auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename().string());
    std::sort(names.begin(), names.end());
    EXPECT_EQ(names, (std::vector<std::string>{"a.bin", "b.json"}));
}

TEST(TilesetWrite, AtomicWriteIntoMissingFolderThrows) {
    const fs::path dir = work_dir("atomic-missing");
    EXPECT_THROW(tessera::write_file_atomic(dir / "no" / "such" / "x.bin", std::string("x")), std::exception);
    EXPECT_FALSE(fs::exists(dir / "no"));
}

// ---- enu_to_ecef ----

Eigen::Vector3d wgs84_ecef(double lat_deg, double lon_deg, double h) {
    const double a = 6378137.0, f = 1.0 / 298.257223563, e2 = f * (2 - f);
    const double lat = lat_deg * M_PI / 180, lon = lon_deg * M_PI / 180;
    const double n = a / std::sqrt(1 - e2 * std::sin(lat) * std::sin(lat));
    return {(n + h) * std::cos(lat) * std::cos(lon), (n + h) * std::cos(lat) * std::sin(lon), (n * (1 - e2) + h) * std::sin(lat)};
}

TEST(TilesetEnu, EquatorPrimeMeridian) {
    const auto m = tessera::enu_to_ecef(0, 0, 0);
    const Eigen::Map<const Eigen::Matrix4d> t(m.data());
    EXPECT_NEAR(t(0, 3), 6378137.0, 1e-3);
    EXPECT_NEAR(t(1, 3), 0.0, 1e-3);
    EXPECT_NEAR(t(2, 3), 0.0, 1e-3);
    // Columns: east = +y, north = +z, up = +x.
    EXPECT_LT((t.col(0).head<3>() - Eigen::Vector3d(0, 1, 0)).norm(), 1e-12);
    EXPECT_LT((t.col(1).head<3>() - Eigen::Vector3d(0, 0, 1)).norm(), 1e-12);
    EXPECT_LT((t.col(2).head<3>() - Eigen::Vector3d(1, 0, 0)).norm(), 1e-12);
    EXPECT_EQ(t.row(3), Eigen::RowVector4d(0, 0, 0, 1));
}

TEST(TilesetEnu, MatchesClosedFormWgs84) {
    struct Place {
        double lat, lon, h;
    };
    for (const Place& p : {Place{40.0, 116.0, 50.0}, Place{40.1, 113.1, 1150.0}, Place{-33.9, 151.2, 20.0},
                           Place{64.1, -21.9, 0.0}, Place{-89.0, 10.0, 2800.0}}) {
        SCOPED_TRACE(testing::Message() << p.lat << ", " << p.lon);
        const auto m = tessera::enu_to_ecef(p.lat, p.lon, p.h);
        const Eigen::Map<const Eigen::Matrix4d> t(m.data());
        const Eigen::Vector3d expected = wgs84_ecef(p.lat, p.lon, p.h);
        EXPECT_LT((t.block<3, 1>(0, 3) - expected).norm(), 1e-3);
        const Eigen::Matrix3d r = t.block<3, 3>(0, 0);
        EXPECT_TRUE((r.transpose() * r).isApprox(Eigen::Matrix3d::Identity(), 1e-12));
        EXPECT_NEAR(r.determinant(), 1.0, 1e-12);
        // Up is the ellipsoid normal: moving up 1 km in ENU lands at height h + 1000.
        const Eigen::Vector3d up_1km = (t * Eigen::Vector4d(0, 0, 1000, 1)).head<3>();
        EXPECT_LT((up_1km - wgs84_ecef(p.lat, p.lon, p.h + 1000)).norm(), 1e-3);
        // North points to growing latitude: 10 m north ≈ the point at lat + 10 m / meridian radius.
        const double a = 6378137.0, f = 1.0 / 298.257223563, e2 = f * (2 - f), s = std::sin(p.lat * M_PI / 180);
        const double meridian = a * (1 - e2) / std::pow(1 - e2 * s * s, 1.5) + p.h;
        const Eigen::Vector3d north_10 = (t * Eigen::Vector4d(0, 10, 0, 1)).head<3>();
        EXPECT_LT((north_10 - wgs84_ecef(p.lat + 10.0 / meridian * 180 / M_PI, p.lon, p.h)).norm(), 1e-3);
        EXPECT_EQ(t.row(3), Eigen::RowVector4d(0, 0, 0, 1));
    }
}

}  // namespace
