// build_tileset on a small generated cave: a valid tileset, a consistent report, atomic
// replacement of the output folder, and clean failures.
#include "tessera/builder/cave_generator.hpp"
#include "tessera/builder/image_codec.hpp"
#include "tessera/builder/pipeline.hpp"
#include "tessera/mesh.hpp"
#include "tessera/readers.hpp"
#include "tessera/tileset.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <bit>
#include <fstream>
#include <map>
#include <set>

namespace {

#include <sys/wait.h>
#include <unistd.h>

namespace fs = std::filesystem;
using nlohmann::json;

fs::path work_dir(const std::string& name) {
    // Per process: ctest runs each test in its own process, several at once with -j.
    const fs::path dir = fs::path(TESSERA_BINARY_DIR) / ("pipeline-tests-" + std::to_string(::getpid())) / name;
    fs::remove_all(dir);
    fs::create_directories(dir);
    return dir;
}

json read_json(const fs::path& file) {
    std::ifstream in(file);
    return json::parse(in);
}

// Names in `dir` that start with `prefix`.
std::vector<std::string> entries_starting(const fs::path& dir, const std::string& prefix) {
    std::vector<std::string> names;
    for (const auto& e : fs::directory_iterator(dir))
        if (e.path().filename().string().starts_with(prefix)) names.push_back(e.path().filename().string());
    return names;
}

std::string joined(const std::vector<std::string>& v) {
    std::string s;
    for (const auto& x : v) s += x + "\n";
    return s;
}

struct Pipeline : ::testing::Test {
    static inline fs::path cave_dir;
    static inline tessera::CaveInfo cave;

    static void SetUpTestSuite() {
        cave_dir = work_dir("cave");
        tessera::CaveOptions o;
        o.triangles = 30000;
        o.atlases = 2;
        o.texture_size = 256;
        cave = tessera::generate_cave(o, cave_dir);
    }
    static void TearDownTestSuite() { fs::remove_all(cave_dir.parent_path()); }

    static tessera::BuildOptions options(const fs::path& output) {
        tessera::BuildOptions b;
        b.inputs = {cave_dir / "cave.obj"};
        b.output = output;
        b.tile_triangles = 2000;
        b.quiet = true;
        b.jobs = 2;
        b.error_samples = 20000;
        return b;
    }
};

void collect(const json& tile, int depth, std::vector<std::pair<const json*, int>>& out) {
    out.push_back({&tile, depth});
    if (tile.contains("children"))
        for (const auto& c : tile["children"]) collect(c, depth + 1, out);
}

TEST_F(Pipeline, BuildsValidTilesetAndConsistentReport) {
    const fs::path root = work_dir("build");
    const fs::path out = root / "cave";
    const json report = tessera::build_tileset(options(out));

    ASSERT_TRUE(fs::exists(out / "tileset.json"));
    const auto problems = tessera::check_tileset(out / "tileset.json", {.tessera_conventions = true});
    EXPECT_TRUE(problems.empty()) << joined(problems);
    EXPECT_EQ(read_json(out / "build-report.json"), report);

    const json tileset = read_json(out / "tileset.json");
    EXPECT_EQ(tileset["asset"]["version"], "1.1");
    EXPECT_EQ(tileset["root"]["refine"], "REPLACE");
    std::vector<std::pair<const json*, int>> tiles;
    collect(tileset["root"], 0, tiles);
    EXPECT_EQ(tiles.size(), report["tile_count"].get<std::size_t>());

    std::map<std::string, json> by_uri;
    for (const auto& t : report["tiles"]) by_uri[t["uri"].get<std::string>()] = t;
    EXPECT_EQ(by_uri.size(), tiles.size()) << "content uris are unique";

    std::size_t leaf_triangles = 0;
    for (const auto& [tile, depth] : tiles) {
        ASSERT_TRUE(tile->contains("content"));
        const std::string uri = (*tile)["content"]["uri"];
        EXPECT_TRUE(fs::is_regular_file(out / uri)) << uri;
        ASSERT_TRUE(by_uri.count(uri)) << uri;
        const json& r = by_uri[uri];
        EXPECT_EQ(r["bytes"].get<std::size_t>(), fs::file_size(out / uri)) << uri;
        const bool leaf = !tile->contains("children");
        const double error = (*tile)["geometricError"];
        if (leaf) {
            EXPECT_EQ(error, 0.0) << uri;
            EXPECT_LE(r["triangles"].get<std::size_t>(), 2000u) << uri;
            leaf_triangles += r["triangles"].get<std::size_t>();
        } else {
            EXPECT_GT(error, 0.0) << "inner tile " << uri << " must refine";
            EXPECT_LT(error, 2.0) << uri << ": errors are measured, not guessed (cave is ~10 m)";
            std::size_t children_triangles = 0;
            for (const auto& c : (*tile)["children"]) children_triangles += by_uri[c["content"]["uri"].get<std::string>()]["triangles"].get<std::size_t>();
            EXPECT_LT(r["triangles"].get<std::size_t>(), children_triangles) << uri << " is simplified";
        }
    }
    EXPECT_EQ(leaf_triangles, report["input"]["triangles"].get<std::size_t>());
    EXPECT_EQ(report["input"]["triangles"].get<std::uint64_t>(), cave.triangles);

    const json& levels = report["levels"];
    ASSERT_GE(levels.size(), 3u);
    for (std::size_t d = 0; d + 1 < levels.size(); ++d) {
        EXPECT_EQ(levels[d]["depth"], int(d));
        EXPECT_LT(levels[d]["triangles"].get<std::size_t>(), levels[d + 1]["triangles"].get<std::size_t>()) << "depth " << d;
        EXPECT_GT(levels[d]["geometric_error_min"].get<double>(), 0.0) << "depth " << d;
    }
    EXPECT_EQ(levels.back()["geometric_error_max"].get<double>(), 0.0);
    EXPECT_GT(levels[0]["texel_size_min"].get<double>(), levels.back()["texel_size_min"].get<double>())
        << "coarse levels use coarser texels";
    EXPECT_GE(levels[0]["texel_size_min"].get<double>(), 0.99 * levels[0]["geometric_error_min"].get<double>())
        << "texels follow the geometric error";
    EXPECT_GT(levels[0]["baked_texels"].get<std::size_t>(), 0u) << "coarse levels are baked";
    EXPECT_GE(levels[0]["atlas_used"].get<double>(), 0.7);
    EXPECT_GT(tileset["geometricError"].get<double>(), tileset["root"]["geometricError"].get<double>());
    EXPECT_TRUE(entries_starting(root, "cave.").empty()) << joined(entries_starting(root, "cave."));
}

TEST_F(Pipeline, RebuildReplacesTheFolder) {
    const fs::path root = work_dir("rebuild");
    const fs::path out = root / "cave";
    auto o = options(out);
    o.tile_triangles = 8000;
    tessera::build_tileset(o);
    std::ofstream(out / "stale.txt") << "from the first build";
    o.tile_triangles = 4000;
    const json report = tessera::build_tileset(o);
    EXPECT_FALSE(fs::exists(out / "stale.txt")) << "the folder is replaced, not merged";
    EXPECT_EQ(read_json(out / "build-report.json")["options"]["tile_triangles"], 4000);
    EXPECT_TRUE(tessera::check_tileset(out / "tileset.json").empty());
    const auto names = entries_starting(root, "");
    EXPECT_EQ(names, std::vector<std::string>{"cave"}) << "no .partial-* or .old-* left: " << joined(names);
    // Every glb in the folder is referenced by the new tileset (nothing left from the first build).
    std::set<std::string> uris;
    for (const auto& t : report["tiles"]) uris.insert(t["uri"].get<std::string>());
    for (const auto& e : fs::recursive_directory_iterator(out / "Data"))
        if (e.is_regular_file()) {
            EXPECT_TRUE(uris.count(fs::relative(e.path(), out).generic_string())) << e.path();
        }
}

TEST_F(Pipeline, GeoreferencedBuildHasEcefRootTransform) {
    const fs::path out = work_dir("georef") / "cave";
    auto o = options(out);
    o.tile_triangles = 8000;
    o.origin_lla = std::array<double, 3>{40.1, 113.1, 1150.0};
    const json report = tessera::build_tileset(o);
    const json tileset = read_json(out / "tileset.json");
    ASSERT_TRUE(tileset["root"].contains("transform"));
    const auto t = tileset["root"]["transform"].get<std::array<double, 16>>();
    const auto enu = tessera::enu_to_ecef(40.1, 113.1, 1150.0);
    for (int i = 12; i < 15; ++i) EXPECT_NEAR(t[i], enu[i], 100.0) << "origin within the cave's extent";
    EXPECT_TRUE(tessera::check_tileset(out / "tileset.json").empty());
    EXPECT_TRUE(report.contains("georeference"));
}

TEST_F(Pipeline, FlatTexturedWallStillRefines) {
    // A mural on a flat wall: simplification is exact, so the measured distance is 0, but the
    // coarse tiles carry downsampled textures; an inner tile with geometricError 0 is never
    // refined by a client and the full-resolution texture is never shown.
    const fs::path root = work_dir("flat-wall");
    fs::copy(cave_dir / "atlas_0.jpg", root / "wall.jpg");
    {
        std::ofstream obj(root / "wall.obj");
        obj << "mtllib wall.mtl\nusemtl wall\n";
        const int n = 60;
        for (int y = 0; y <= n; ++y)
            for (int x = 0; x <= n; ++x) obj << "v " << 0.1 * x << " 0 " << 0.1 * y << "\nvt " << double(x) / n << " " << double(y) / n << "\n";
        for (int y = 0; y < n; ++y)
            for (int x = 0; x < n; ++x) {
                const int a = y * (n + 1) + x + 1, b = a + 1, c = a + n + 2, d = a + n + 1;
                obj << "f " << a << "/" << a << " " << b << "/" << b << " " << c << "/" << c << "\n";
                obj << "f " << a << "/" << a << " " << c << "/" << c << " " << d << "/" << d << "\n";
            }
        std::ofstream(root / "wall.mtl") << "newmtl wall\nKd 1 1 1\nmap_Kd wall.jpg\n";
    }
    auto o = options(root / "out");
    o.inputs = {root / "wall.obj"};
    o.tile_triangles = 500;
    tessera::build_tileset(o);
    const json tileset = read_json(root / "out" / "tileset.json");
    EXPECT_TRUE(tessera::check_tileset(root / "out" / "tileset.json").empty());
    std::vector<std::pair<const json*, int>> tiles;
    collect(tileset["root"], 0, tiles);
    ASSERT_GT(tiles.size(), 1u);
    for (const auto& [tile, depth] : tiles)
        if (tile->contains("children")) {
            EXPECT_GT((*tile)["geometricError"].get<double>(), 0.0) << (*tile)["content"]["uri"] << " is never refined";
        }
}

TEST_F(Pipeline, InputErrorLeavesNoOutput) {
    const fs::path root = work_dir("input-error");
    std::ofstream(root / "bad.obj") << "v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n";
    auto o = options(root / "out");
    o.inputs = {root / "bad.obj"};
    try {
        tessera::build_tileset(o);
        FAIL() << "no InputError";
    } catch (const tessera::InputError& e) {
        EXPECT_NE(std::string(e.what()).find("bad.obj"), std::string::npos) << e.what();
    }
    const auto names = entries_starting(root, "");
    EXPECT_EQ(names, std::vector<std::string>{"bad.obj"}) << joined(names);
}

TEST_F(Pipeline, MissingTextureFailsCleanly) {
    const fs::path root = work_dir("missing-texture");
    for (const auto& e : fs::directory_iterator(cave_dir)) fs::copy(e.path(), root / e.path().filename());
    fs::remove(root / "atlas_1.jpg");
    auto o = options(root / "out");
    o.inputs = {root / "cave.obj"};
    try {
        tessera::build_tileset(o);
        FAIL() << "no InputError";
    } catch (const tessera::InputError& e) {
        EXPECT_NE(std::string(e.what()).find("atlas_1.jpg"), std::string::npos) << e.what();
    }
    EXPECT_TRUE(entries_starting(root, "out").empty()) << joined(entries_starting(root, "out"));
}

TEST_F(Pipeline, CorruptTextureFailsDuringLodAndRemovesPartialFolder) {
    // The file exists, so reading succeeds; decoding fails inside the parallel LOD stage, after
    // the partial folder was made, and an earlier tileset in the output folder stays untouched.
    const fs::path root = work_dir("corrupt-texture");
    for (const auto& e : fs::directory_iterator(cave_dir)) fs::copy(e.path(), root / e.path().filename());
    auto o = options(root / "out");
    o.inputs = {root / "cave.obj"};
    o.tile_triangles = 16000;
    tessera::build_tileset(o);
    const std::string before = read_json(root / "out" / "tileset.json").dump();
    std::ofstream(root / "atlas_1.jpg", std::ios::binary | std::ios::trunc) << "not a jpeg at all";
    o.tile_triangles = 4000;
    try {
        tessera::build_tileset(o);
        FAIL() << "no InputError";
    } catch (const tessera::InputError& e) {
        EXPECT_NE(std::string(e.what()).find("atlas_1.jpg"), std::string::npos) << e.what();
    }
    EXPECT_EQ(entries_starting(root, "out"), std::vector<std::string>{"out"}) << joined(entries_starting(root, "out"));
    EXPECT_EQ(read_json(root / "out" / "tileset.json").dump(), before);
    EXPECT_TRUE(tessera::check_tileset(root / "out" / "tileset.json").empty());
}

TEST_F(Pipeline, RefusesFolderHoldingOtherFiles) {
    const fs::path root = work_dir("refuse");
    fs::create_directories(root / "out");
    std::ofstream(root / "out" / "thesis.docx") << "precious";
    EXPECT_THROW(tessera::build_tileset(options(root / "out")), std::runtime_error);
    EXPECT_TRUE(fs::exists(root / "out" / "thesis.docx"));
    const auto names = entries_starting(root, "");
    EXPECT_EQ(names, std::vector<std::string>{"out"}) << joined(names);
}

TEST_F(Pipeline, BuildsIntoAnEmptyExistingFolder) {
    const fs::path root = work_dir("empty-existing");
    fs::create_directories(root / "out");
    auto o = options(root / "out");
    o.tile_triangles = 16000;
    tessera::build_tileset(o);
    EXPECT_TRUE(tessera::check_tileset(root / "out" / "tileset.json").empty());
}

// Runs the build, expects an InputError whose message holds every one of `parts`.
void expect_input_error(const tessera::BuildOptions& o, const std::vector<std::string>& parts) {
    try {
        tessera::build_tileset(o);
        ADD_FAILURE() << "no InputError";
    } catch (const tessera::InputError& e) {
        for (const auto& part : parts) EXPECT_NE(std::string(e.what()).find(part), std::string::npos) << e.what();
    }
}

// A textured quad (two triangles) whose texture is `side`² pixels, in dir/quad.obj.
fs::path textured_quad(const fs::path& dir, int side) {
    std::vector<std::uint8_t> rgb(std::size_t(side) * std::size_t(side) * 3, 90);
    tessera::write_image_file((dir / "big.png").string(), side, side, rgb.data(), "zip:3");
    std::ofstream(dir / "quad.mtl") << "newmtl wall\nmap_Kd big.png\n";
    std::ofstream(dir / "quad.obj") << "mtllib quad.mtl\nv 0 0 0\nv 4 0 0\nv 4 4 0\nv 0 4 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
                                       "usemtl wall\nf 1/1 2/2 3/3\nf 1/1 3/3 4/4\n";
    return dir / "quad.obj";
}

TEST_F(Pipeline, TextureBeyondTheMemoryLimitIsRefusedBeforeDecoding) {
    const fs::path root = work_dir("big-texture");
    auto o = options(root / "out");
    o.inputs = {textured_quad(root, 1024)};  // 3 MB decoded
    o.memory_limit = 8 << 20;                // a quarter: 2 MB a texture
    expect_input_error(o, {"big.png", "texture too large: 1024x1024: 3 MB decoded, over the 2 MB", "--memory-limit"});
    EXPECT_TRUE(entries_starting(root, "out").empty()) << joined(entries_starting(root, "out"));
    o.memory_limit = 16 << 20;
    tessera::build_tileset(o);
    EXPECT_TRUE(tessera::check_tileset(root / "out" / "tileset.json").empty());
}

TEST_F(Pipeline, AcceptedOdditiesAreWarnedAboutInTheReport) {
    const fs::path root = work_dir("warnings");
    std::ofstream(root / "odd.obj") << "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nusemtl nosuch\nf 1 2 3\nf 2 4 3\nf 1 1 2\n";
    auto o = options(root / "out");
    o.inputs = {root / "odd.obj"};
    const json report = tessera::build_tileset(o);
    const std::string warnings = report.at("warnings").dump();
    EXPECT_NE(warnings.find("odd.obj:5: usemtl 'nosuch'"), std::string::npos) << warnings;
    EXPECT_NE(warnings.find("odd.obj: 1 of 3 faces are degenerate (two corners at one position) and were dropped"), std::string::npos) << warnings;
    EXPECT_EQ(read_json(root / "out" / "build-report.json")["warnings"], report["warnings"]);
    EXPECT_EQ(report["input"]["triangles"].get<int>(), 2);
}

TEST_F(Pipeline, AllDegenerateFacesAreAnInputError) {
    const fs::path root = work_dir("degenerate");
    std::ofstream(root / "flat.obj") << "v 0 0 0\nv 0 0 0\nv 0 0 0\nv 1 0 0\nf 1 2 3\nf 1 1 4\n";
    auto o = options(root / "out");
    o.inputs = {root / "flat.obj"};
    expect_input_error(o, {"flat.obj", "all 2 faces are degenerate"});
    EXPECT_TRUE(entries_starting(root, "out").empty()) << joined(entries_starting(root, "out"));
}

TEST_F(Pipeline, MetadataSrsErrorsNameTheFile) {
    const fs::path root = work_dir("metadata");
    std::ofstream(root / "quad.obj") << "v 0 0 0\nv 4 0 0\nv 4 4 0\nv 0 4 0\nf 1 2 3\nf 1 3 4\n";
    auto o = options(root / "out");
    o.inputs = {root / "quad.obj"};
    std::ofstream(root / "metadata.xml") << "<ModelMetadata><SRS>EPSG:99999999</SRS></ModelMetadata>\n";
    expect_input_error(o, {(root / "metadata.xml").string() + ": <SRS>: SRS 'EPSG:99999999'"});
    std::ofstream(root / "metadata.xml", std::ios::trunc) << "<ModelMetadata><SRS>ENU:95,10</SRS></ModelMetadata>\n";
    expect_input_error(o, {(root / "metadata.xml").string() + ": <SRS>", "latitude within ±90°"});
}

TEST_F(Pipeline, FoldersOfKilledBuildsBesideTheOutputAreRemoved) {
    const fs::path root = work_dir("stale");
    const pid_t dead = ::fork();
    if (dead == 0) ::_exit(0);
    ASSERT_GT(dead, 0);
    ::waitpid(dead, nullptr, 0);  // reaped: no process has this pid now
    const std::string gone = std::to_string(dead), alive = std::to_string(::getppid());
    for (const std::string& name : std::vector<std::string>{"out.partial-" + gone, "out.old-" + gone, "out.partial-" + gone + ".copy-" + gone, "out.partial-" + alive,
                                    "out.partial-x1"}) {
        fs::create_directories(root / name / "Data");
        std::ofstream(root / name / "Data" / "t.glb") << "glTF";
    }
    auto o = options(root / "out");
    o.tile_triangles = 16000;
    const json report = tessera::build_tileset(o);
    auto names = entries_starting(root, "out");
    std::sort(names.begin(), names.end());
    // A live process's folder and one not named by a pid stay.
    EXPECT_EQ(names, (std::vector<std::string>{"out", "out.partial-" + alive, "out.partial-x1"})) << joined(names);
    EXPECT_NE(report["warnings"].dump().find("out.partial-" + gone + ", left by build process " + gone), std::string::npos) << report["warnings"].dump();
}

}  // namespace

// Tiles whose decoded vertices lie outside their box, and how far the farthest one lies out.
std::pair<std::size_t, double> tiles_outside_their_boxes(const fs::path& out) {
    const json tileset = read_json(out / "tileset.json");
    std::vector<std::pair<const json*, int>> tiles;
    collect(tileset["root"], 0, tiles);
    std::size_t outside = 0;
    double farthest = 0;
    for (const auto& [tile, depth] : tiles) {
        const auto a = (*tile)["boundingVolume"]["box"].get<std::array<double, 12>>();
        tessera::OrientedBox box;
        box.center = {a[0], a[1], a[2]};
        for (int k = 0; k < 3; ++k) box.half_axes.col(k) = Eigen::Vector3d(a[3 + 3 * k], a[4 + 3 * k], a[5 + 3 * k]);
        const tessera::Mesh decoded = tessera::read_mesh(out / (*tile)["content"]["uri"].get<std::string>());
        double worst = 0;
        for (std::size_t v = 0; v < decoded.vertex_count(); ++v) {
            const Eigen::Vector3d p(decoded.origin[0] + decoded.positions[3 * v], decoded.origin[1] + decoded.positions[3 * v + 1],
                                    decoded.origin[2] + decoded.positions[3 * v + 2]);
            const Eigen::Vector3d d = p - box.center;
            for (int k = 0; k < 3; ++k) {
                const double length = box.half_axes.col(k).norm();
                worst = std::max(worst, std::abs(d.dot(box.half_axes.col(k))) / length - length);
            }
        }
        outside += worst > 1e-7;
        farthest = std::max(farthest, worst);
    }
    return {outside, farthest};
}

// A client decodes Draco's quantised positions: they, not the positions before encoding, must lie
// inside each tile's box (a coarse step makes the difference plain).
TEST_F(Pipeline, BoxesContainTheDecodedPositions) {
    const fs::path root = work_dir("decoded-boxes");
    for (double step : {1e-4, 2e-3}) {
        tessera::BuildOptions o = options(root / ("step-" + std::to_string(step)));
        o.glb.position_step = step;
        tessera::build_tileset(o);
        const auto [outside, farthest] = tiles_outside_their_boxes(o.output);
        EXPECT_EQ(outside, 0u) << "step " << step << ": farthest decoded vertex " << farthest << " m outside its box";
    }
}

// A small, finely scanned object: an icosphere of `subdivisions` levels and radius `radius` (m),
// each vertex moved by up to 15 % of an edge along each axis, as a scan's uneven triangles.
fs::path write_fine_sphere(const fs::path& dir, double radius, int subdivisions) {
    std::vector<Eigen::Vector3d> v;
    const double g = (1 + std::sqrt(5.0)) / 2;
    for (double a : {-1.0, 1.0})
        for (double b : {-g, g}) v.insert(v.end(), {{0, a, b}, {a, b, 0}, {b, 0, a}});
    for (auto& p : v) p.normalize();
    std::vector<std::array<int, 3>> f;
    for (int i = 0; i < 12; ++i)
        for (int j = i + 1; j < 12; ++j)
            for (int k = j + 1; k < 12; ++k)
                if ((v[i] - v[j]).norm() < 1.1 && (v[j] - v[k]).norm() < 1.1 && (v[i] - v[k]).norm() < 1.1) {
                    const bool outward = (v[j] - v[i]).cross(v[k] - v[i]).dot(v[i]) > 0;
                    f.push_back(outward ? std::array{i, j, k} : std::array{i, k, j});
                }
    for (int s = 0; s < subdivisions; ++s) {
        std::map<std::pair<int, int>, int> middle;
        const auto mid = [&](int a, int b) {
            const auto key = std::minmax(a, b);
            const auto [it, added] = middle.try_emplace(key, int(v.size()));
            if (added) v.push_back((v[a] + v[b]).normalized());
            return it->second;
        };
        std::vector<std::array<int, 3>> next;
        for (const auto& t : f) {
            const int ab = mid(t[0], t[1]), bc = mid(t[1], t[2]), ca = mid(t[2], t[0]);
            next.insert(next.end(), {{t[0], ab, ca}, {t[1], bc, ab}, {t[2], ca, bc}, {ab, bc, ca}});
        }
        f = std::move(next);
    }
    const double edge = radius * 1.1 / double(1 << subdivisions);
    std::ofstream out(dir / "sphere.obj");
    out.precision(9);
    std::uint32_t state = 1;
    const auto jitter = [&] {
        state = state * 1664525u + 1013904223u;
        return 0.3 * edge * (double(state >> 8) / double(1 << 24) - 0.5);
    };
    for (const auto& p : v) {
        const Eigen::Vector3d q = p * radius + Eigen::Vector3d(jitter(), jitter(), jitter());
        out << "v " << q.x() << ' ' << q.y() << ' ' << q.z() << '\n';
    }
    for (const auto& t : f) out << "f " << t[0] + 1 << ' ' << t[1] + 1 << ' ' << t[2] + 1 << '\n';
    return dir / "sphere.obj";
}

// Leaf triangles whose decoded area is nil (thinner than 1e-4 of their longest edge), and all.
std::pair<std::size_t, std::size_t> collapsed_leaf_triangles(const fs::path& out) {
    const json tileset = read_json(out / "tileset.json");
    std::vector<std::pair<const json*, int>> tiles;
    collect(tileset["root"], 0, tiles);
    std::size_t collapsed = 0, all = 0;
    for (const auto& [tile, depth] : tiles) {
        if (tile->contains("children")) continue;
        const tessera::Mesh m = tessera::read_mesh(out / (*tile)["content"]["uri"].get<std::string>());
        const auto at = [&](std::uint32_t i) { return Eigen::Vector3d(m.positions[3 * i], m.positions[3 * i + 1], m.positions[3 * i + 2]); };
        for (std::size_t t = 0; t < m.triangle_count(); ++t) {
            const Eigen::Vector3d a = at(m.indices[3 * t]), b = at(m.indices[3 * t + 1]), c = at(m.indices[3 * t + 2]);
            const double longest = std::max({(b - a).squaredNorm(), (c - b).squaredNorm(), (a - c).squaredNorm()});
            collapsed += (b - a).cross(c - a).norm() <= 1e-4 * longest;
            ++all;
        }
    }
    return {collapsed, all};
}

// The default step follows the input: a 1 cm sphere with 0.1 mm edges keeps its triangles (the
// fixed 0.1 mm step rounded a quarter of them to nothing), the report says which step it took, and
// a step given that collapses many is warned about.
TEST_F(Pipeline, DefaultPositionStepKeepsTheTrianglesOfASmallFineObject) {
    const fs::path root = work_dir("fine-sphere");
    tessera::BuildOptions o = options(root / "default");
    o.inputs = {write_fine_sphere(root, 0.005, 6)};
    o.tile_triangles = 8000;
    const json report = tessera::build_tileset(o);
    const auto [collapsed, all] = collapsed_leaf_triangles(o.output);
    EXPECT_EQ(all, 20u << 12);
    EXPECT_LE(double(collapsed), 1e-3 * double(all)) << collapsed << " of " << all << " leaf triangles decode with no area";
    ASSERT_TRUE(report.contains("position_step"));
    EXPECT_EQ(report["position_step"]["from"], "input");
    EXPECT_LT(report["position_step"]["step"].get<double>(), 1e-4);
    EXPECT_EQ(report["options"]["position_step"], report["position_step"]["step"]);
    for (const auto& w : report["warnings"]) EXPECT_EQ(w.get<std::string>().find("--position-step"), std::string::npos) << w;

    o.output = root / "given";
    o.glb.position_step = 1e-4;
    const json given = tessera::build_tileset(o);
    EXPECT_EQ(given["position_step"]["from"], "--position-step");
    EXPECT_GT(given["position_step"]["collapsed_share"].get<double>(), 0.01);
    bool warned = false;
    for (const auto& w : given["warnings"]) warned |= w.get<std::string>().find("--position-step 0.0001 m rounds") != std::string::npos;
    EXPECT_TRUE(warned) << given["warnings"].dump();
}

// The demo cave's scale keeps the 0.1 mm default: its tiles stay as they were.
TEST_F(Pipeline, DefaultPositionStepOfACaveIsATenthOfAMillimetre) {
    const json report = tessera::build_tileset(options(work_dir("cave-step") / "out"));
    EXPECT_EQ(report["position_step"]["step"].get<double>(), 1e-4);
}
