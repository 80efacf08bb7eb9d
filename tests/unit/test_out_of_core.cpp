// The out-of-core build: buckets on disk (forced by a tiny memory limit) give the same tileset
// structure as the in-memory build, an interrupted build resumes to the same tileset, and a
// ContextCapture folder of several tiles builds into one seamless model.
#include "tessera/builder/cave_generator.hpp"
#include "tessera/builder/partition.hpp"
#include "tessera/builder/pipeline.hpp"
#include "tessera/readers.hpp"
#include "tessera/tileset.hpp"

#include <gtest/gtest.h>

#include "test_files.hpp"

#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <map>
#include <sstream>

namespace {

namespace fs = std::filesystem;
using nlohmann::json;

using tessera::test::bytes_of;
using tessera::test::read_json;

fs::path work_dir(const std::string& name) { return tessera::test::fresh_dir("out-of-core-tests", name); }

std::string joined(const std::vector<std::string>& v) {
    std::string s;
    for (const auto& x : v) s += x + "\n";
    return s;
}

struct OutOfCore : ::testing::Test {
    static inline fs::path cave_dir;

    static void SetUpTestSuite() {
        cave_dir = work_dir("cave");
        tessera::CaveOptions o;
        o.triangles = 60000;
        o.atlases = 2;
        o.texture_size = 256;
        tessera::generate_cave(o, cave_dir);
    }
    static void TearDownTestSuite() { fs::remove_all(cave_dir.parent_path()); }

    static tessera::BuildOptions options(const fs::path& output) {
        tessera::BuildOptions b;
        b.inputs = {cave_dir / "cave.obj"};
        b.output = output;
        b.tile_triangles = 1000;
        b.quiet = true;
        b.jobs = 2;
        b.error_samples = 20000;
        return b;
    }
    // Out of core (a 4 MB limit) into root/NAME, temporary files in root/temp: the options, and
    // the same as tessera-build's arguments.
    static tessera::BuildOptions split_options(const fs::path& root, const std::string& name) {
        tessera::BuildOptions b = options(root / name);
        b.memory_limit = 4'000'000;
        b.temp_dir = root / "temp";
        return b;
    }
    static std::string split_args(const fs::path& root, const std::string& name) {
        return " " + (cave_dir / "cave.obj").string() + " -o " + (root / name).string() +
               " --tile-triangles 1000 -j 2 --error-samples 20000 --memory-limit 4000000 --temp-dir " + (root / "temp").string() + " -q";
    }
    static inline const fs::path exe = fs::path(TESSERA_BINARY_DIR) / "builder" / "tessera-build";
};

// Per depth: the triangles of the report's levels.
std::map<int, std::size_t> triangles_per_depth(const json& report) {
    std::map<int, std::size_t> m;
    // The surface's triangles: skirts hang along every border, and the top levels' sources (the
    // buckets' root tiles) have borders where the single build has none.
    for (const auto& l : report["levels"])
        m[l["depth"].get<int>()] = l["triangles"].get<std::size_t>() - l["skirt_triangles"].get<std::size_t>();
    return m;
}

TEST_F(OutOfCore, BucketsOnDiskGiveTheSameTreeAsOneBucket) {
    const fs::path root = work_dir("buckets");
    const json single = tessera::build_tileset(options(root / "single"));
    EXPECT_FALSE(single["out_of_core"].get<bool>());

    tessera::BuildOptions b = options(root / "buckets");
    b.memory_limit = 4'000'000;  // 11 thousand triangles a bucket: the 60 thousand need several
    b.temp_dir = root / "temp";
    const json split = tessera::build_tileset(b);
    ASSERT_TRUE(split["out_of_core"].get<bool>());
    const json buckets = tessera::test::stage_named(split, "buckets")["buckets"];
    EXPECT_GE(buckets["count"].get<int>(), 4) << buckets.dump();
    EXPECT_EQ(buckets["built"], buckets["count"]);
    EXPECT_GT(split["temp_disk_peak_mb"].get<double>(), 0.5) << "the triangles went through bucket files";
    EXPECT_TRUE(fs::is_empty(root / "temp")) << "the bucket files are removed after the build";

    const auto problems = tessera::check_tileset(root / "buckets" / "tileset.json", {.tessera_conventions = true});
    EXPECT_TRUE(problems.empty()) << joined(problems);
    EXPECT_EQ(split["input"]["triangles"], single["input"]["triangles"]);

    // Same levels; the leaves hold every input triangle; each coarser level within a few percent
    // of the one-bucket build (the bucket cuts come from a sample; the borders between buckets
    // weld, else the locked borders would keep far more triangles at the top).
    const auto a = triangles_per_depth(single), c = triangles_per_depth(split);
    ASSERT_EQ(a.size(), c.size());
    EXPECT_EQ(c.rbegin()->second, single["input"]["triangles"].get<std::size_t>());
    for (const auto& [depth, n] : a) {
        ASSERT_TRUE(c.count(depth)) << depth;
        EXPECT_NEAR(double(c.at(depth)), double(n), 0.05 * double(n)) << "depth " << depth;
    }
    // Declared errors stay honest bounds: at least what the single build measured directly
    // against the full resolution, up to the sum of the levels' errors.
    const auto& la = single["levels"];
    const auto& lc = split["levels"];
    EXPECT_GE(lc[0]["geometric_error_max"].get<double>(), 0.7 * la[0]["geometric_error_max"].get<double>());
    EXPECT_LT(lc[0]["geometric_error_max"].get<double>(), 3.0 * la[0]["geometric_error_max"].get<double>());

    // Every tile of the tileset is on disk with the bytes the report gives.
    std::size_t tiles = 0;
    for (const auto& t : split["tiles"]) {
        ++tiles;
        const fs::path f = root / "buckets" / t["uri"].get<std::string>();
        ASSERT_TRUE(fs::is_regular_file(f)) << f;
        EXPECT_EQ(fs::file_size(f), t["bytes"].get<std::size_t>()) << f;
    }
    EXPECT_EQ(tiles, split["tile_count"].get<std::size_t>());
}

TEST_F(OutOfCore, InterruptedBuildResumesToTheSameTileset) {
    const fs::path root = work_dir("resume");
    const json full = tessera::build_tileset(split_options(root, "full"));
    ASSERT_TRUE(fs::exists(exe)) << exe;
    const std::string args = split_args(root, "resumed");
    // The test hook stops the process (as a kill would) after two buckets, built one at a time so
    // that no third finishes beside the second.
    std::string one_at_a_time = args;
    one_at_a_time.replace(one_at_a_time.find(" -j 2 "), 6, " -j 1 ");
    const int stopped = std::system(("TESSERA_TEST_EXIT_AFTER_BUCKETS=2 " + exe.string() + one_at_a_time + " > /dev/null 2>&1").c_str());
    ASSERT_TRUE(WIFEXITED(stopped));
    EXPECT_EQ(WEXITSTATUS(stopped), 75);
    EXPECT_FALSE(fs::exists(root / "resumed" / "tileset.json"));
    EXPECT_TRUE(fs::exists(root / "resumed.partial")) << "finished buckets' tiles are kept";

    // --resume builds only the buckets left.
    const int resumed_status = std::system((exe.string() + args + " --resume > /dev/null 2>&1").c_str());
    ASSERT_TRUE(WIFEXITED(resumed_status));
    ASSERT_EQ(WEXITSTATUS(resumed_status), 0);
    const json resumed = read_json(root / "resumed" / "build-report.json");
    EXPECT_TRUE(resumed["resumed"].get<bool>());
    const json& buckets = resumed["stages"][0]["buckets"];
    EXPECT_EQ(buckets["resumed"].get<int>(), 2) << buckets.dump();
    EXPECT_EQ(buckets["built"].get<int>() + 2, buckets["count"].get<int>()) << buckets.dump();
    EXPECT_FALSE(fs::exists(root / "resumed.partial"));

    // The same tileset as the uninterrupted build: tileset.json and every tile, byte for byte.
    EXPECT_EQ(bytes_of(root / "resumed" / "tileset.json"), bytes_of(root / "full" / "tileset.json"));
    std::size_t compared = 0;
    for (const auto& t : full["tiles"]) {
        const std::string uri = t["uri"];
        EXPECT_EQ(bytes_of(root / "resumed" / uri), bytes_of(root / "full" / uri)) << uri;
        ++compared;
    }
    EXPECT_EQ(compared, full["tile_count"].get<std::size_t>());

    // Without --resume a stale partial build is discarded, not reused.
    EXPECT_EQ(std::system(("TESSERA_TEST_EXIT_AFTER_BUCKETS=1 " + exe.string() + args + " > /dev/null 2>&1").c_str()) >> 8, 75);
    ASSERT_EQ(std::system((exe.string() + args + " > /dev/null 2>&1").c_str()), 0);
    EXPECT_FALSE(read_json(root / "resumed" / "build-report.json")["resumed"].get<bool>());
}

TEST_F(OutOfCore, ResumeVerifiesWhatItReuses) {
    // Two subtrees finished, then damaged as a crash or a full disk would: one's result file cut
    // short, a tile of the other truncated. --resume builds both again, says why, and the tileset
    // is the uninterrupted build's, byte for byte.
    const fs::path root = work_dir("resume-verify");
    const json full = tessera::build_tileset(split_options(root, "full"));
    const std::string args = split_args(root, "resumed");
    // One subtree at a time until the hook: with two at once, a second may finish beside the one
    // that stops the process, and three results are left instead of two.
    std::string one_at_a_time = args;
    one_at_a_time.replace(one_at_a_time.find(" -j 2 "), 6, " -j 1 ");
    ASSERT_EQ(std::system(("TESSERA_TEST_EXIT_AFTER_BUCKETS=2 " + exe.string() + one_at_a_time + " > /dev/null 2>&1").c_str()) >> 8, 75);
    const fs::path work = tessera::default_work_folder(split_options(root, "resumed"));
    std::vector<fs::path> results;
    for (const auto& e : fs::directory_iterator(work))
        if (e.path().extension() == ".json" && e.path().filename().string().starts_with("bucket-")) results.push_back(e.path());
    ASSERT_EQ(results.size(), 2u);
    std::sort(results.begin(), results.end());
    const std::string first = results[0].filename().string(), second = results[1].filename().string();
    const std::string tile = read_json(results[1])["files"][0]["uri"].get<std::string>();
    const fs::path tile_file = root / "resumed.partial" / tile;
    const std::string text = bytes_of(results[0]);
    std::ofstream(results[0], std::ios::trunc) << text.substr(0, text.size() / 2);
    fs::resize_file(tile_file, fs::file_size(tile_file) / 2);

    ASSERT_EQ(std::system((exe.string() + args + " --resume > " + (root / "log").string() + " 2>&1").c_str()), 0) << bytes_of(root / "log");
    const json resumed = read_json(root / "resumed" / "build-report.json");
    const json& buckets = resumed["stages"][0]["buckets"];
    EXPECT_EQ(buckets["resumed"].get<int>(), 0) << buckets.dump();
    const std::string warnings = resumed["warnings"].dump();
    EXPECT_NE(warnings.find(first + " is not a subtree result of this tessera-build"), std::string::npos) << warnings;
    EXPECT_NE(warnings.find(tile + " has " + std::to_string(fs::file_size(root / "full" / tile) / 2) + " bytes, " +
                            std::to_string(fs::file_size(root / "full" / tile)) + " were written"),
              std::string::npos) << warnings;
    EXPECT_NE(bytes_of(root / "log").find("warning: --resume: subtree"), std::string::npos) << bytes_of(root / "log");
    EXPECT_TRUE(tessera::check_tileset(root / "resumed" / "tileset.json").empty());
    for (const auto& t : full["tiles"]) {
        const std::string uri = t["uri"];
        EXPECT_EQ(bytes_of(root / "resumed" / uri), bytes_of(root / "full" / uri)) << uri;
    }
}

TEST(BucketTree, SplitsLikeThePartitionAndFindsEveryCell) {
    std::vector<float> points;
    for (int i = 0; i < 4000; ++i) points.insert(points.end(), {float(i % 40), float((i / 40) % 10) * 0.5f, float(i / 400) * 0.1f});
    const tessera::BucketTree tree = tessera::make_bucket_tree(points, 300);
    std::vector<int> counts(tree.bucket_nodes.size(), 0);
    for (std::size_t i = 0; i < points.size() / 3; ++i) ++counts[std::size_t(tree.bucket_of(&points[3 * i]))];
    for (std::size_t b = 0; b < counts.size(); ++b) EXPECT_LE(counts[b], 300) << "bucket " << b;
    EXPECT_GE(tree.bucket_nodes.size(), 16u);
    const tessera::BucketTree again = tessera::BucketTree::from_json(json::parse(tree.to_json().dump()));
    for (std::size_t i = 0; i < points.size() / 3; ++i) EXPECT_EQ(again.bucket_of(&points[3 * i]), tree.bucket_of(&points[3 * i]));
}

TEST(BucketFile, BlocksWeldIdenticalVerticesAndKeepAttributes) {
    const fs::path dir = work_dir("bucket-file");
    tessera::Mesh m;
    m.positions = {0, 0, 0, 1, 0, 0, 0, 1, 0, 1, 1, 0};
    m.uvs = {0, 0, 1, 0, 0, 1, 1, 1};
    m.indices = {0, 1, 2, 1, 3, 2};
    m.triangle_material = {0, 0};
    m.materials.resize(1);
    const std::vector<std::uint32_t> first = {0, 1, 2}, second = {1, 3, 2}, material = {0};
    tessera::append_bucket_block(dir / "b.bin", m, first, material, true, true);
    tessera::append_bucket_block(dir / "b.bin", m, second, material, true, true);
    const tessera::Mesh back = tessera::read_bucket(dir / "b.bin", m.materials);
    EXPECT_EQ(back.triangle_count(), 2u);
    EXPECT_EQ(back.vertex_count(), 4u) << "the two shared vertices of the blocks are one again";
    EXPECT_EQ(tessera::count_border_edges(back.positions, back.indices), 4u);
    ASSERT_EQ(back.colors.size(), 16u);
    EXPECT_EQ(back.colors[0], 255) << "missing colours are written white";
    std::ofstream(dir / "b.bin", std::ios::app) << "garbage";
    EXPECT_THROW(tessera::read_bucket(dir / "b.bin", m.materials), std::runtime_error);
}

TEST(BorderWelder, JoinsNearbyBorderVerticesOfDifferentParts) {
    // Two squares side by side, written as separate parts whose shared edge is 0.03 mm apart.
    tessera::Mesh m;
    m.positions = {0, 0, 0, 1, 0, 0, 0, 1, 0, 1, 1, 0,                        // part 0
                   1.00003f, 0, 0, 2, 0, 0, 1.00003f, 1, 0, 2, 1, 0};         // part 1
    m.indices = {0, 1, 2, 1, 3, 2, 4, 5, 6, 5, 7, 6};
    EXPECT_EQ(tessera::count_border_edges(m.positions, m.indices), 8u);
    tessera::BorderWelder welder(0.0001);
    EXPECT_EQ(welder.weld(m, 0, 2), 0u);
    EXPECT_EQ(welder.weld(m, 2, 4), 2u);
    EXPECT_EQ(m.positions[12], 1.0f);
    EXPECT_EQ(tessera::count_border_edges(m.positions, m.indices), 6u) << "the seam is closed";
    tessera::BorderWelder strict(0.00001);
    m.positions[12] = m.positions[18] = 1.00003f;
    strict.weld(m, 0, 2);
    EXPECT_EQ(strict.weld(m, 2, 4), 0u) << "beyond the tolerance nothing moves";
}

}  // namespace

namespace {

// Positions and indices of a plain (not Draco) glb's first primitive, as written.
void append_glb_triangles(const fs::path& file, std::vector<float>& positions, std::vector<std::uint32_t>& indices) {
    const std::string glb = bytes_of(file);
    ASSERT_GE(glb.size(), 28u) << file;
    std::uint32_t json_length = 0;
    std::memcpy(&json_length, glb.data() + 12, 4);
    const json gltf = json::parse(glb.substr(20, json_length));
    const std::size_t bin = 20 + json_length + 8;
    const json& primitive = gltf["meshes"][0]["primitives"][0];
    ASSERT_FALSE(primitive.contains("extensions")) << "built with Draco: " << file;
    const auto view_of = [&](int accessor) -> std::pair<const char*, std::size_t> {
        const json& a = gltf["accessors"][std::size_t(accessor)];
        const json& v = gltf["bufferViews"][a["bufferView"].get<std::size_t>()];
        return {glb.data() + bin + v.value("byteOffset", 0) + a.value("byteOffset", 0), a["count"].get<std::size_t>()};
    };
    const auto [p, vertices] = view_of(primitive["attributes"]["POSITION"].get<int>());
    const auto base = std::uint32_t(positions.size() / 3);
    positions.resize(positions.size() + 3 * vertices);
    std::memcpy(positions.data() + 3 * base, p, 12 * vertices);
    const int index_accessor = primitive["indices"].get<int>();
    const auto [ix, count] = view_of(index_accessor);
    const int type = gltf["accessors"][std::size_t(index_accessor)]["componentType"].get<int>();
    for (std::size_t i = 0; i < count; ++i) {
        std::uint32_t v = 0;
        if (type == 5125) std::memcpy(&v, ix + 4 * i, 4);
        else if (type == 5123) {
            std::uint16_t s = 0;
            std::memcpy(&s, ix + 2 * i, 2);
            v = s;
        } else v = std::uint8_t(ix[i]);
        indices.push_back(base + v);
    }
}

// Open border edges of the union of the leaf tiles (vertices at one position count as one).
std::size_t leaf_border_edges(const fs::path& out, const json& report) {
    std::vector<float> positions;
    std::vector<std::uint32_t> indices;
    std::size_t leaves = 0;
    const int depth = report["levels"].back()["depth"].get<int>();
    for (const auto& t : report["tiles"])
        if (t["depth"].get<int>() == depth) {
            append_glb_triangles(out / t["uri"].get<std::string>(), positions, indices);
            ++leaves;
        }
    EXPECT_GT(leaves, 1u);
    EXPECT_EQ(indices.size() / 3, report["input"]["triangles"].get<std::size_t>());
    return tessera::count_border_edges(positions, indices);
}

}  // namespace

TEST(ContextCapture, TwoTileFoldersBuildIntoOneSeamlessModel) {
    const fs::path root = work_dir("context-capture");
    tessera::CaveOptions o;
    o.triangles = 40000;
    o.atlases = 2;
    o.texture_size = 256;
    o.context_capture_tiles = 2;
    const tessera::CaveInfo info = tessera::generate_cave(o, root / "production");
    const fs::path data = root / "production" / "Data";
    ASSERT_TRUE(fs::exists(data / "Tile_+000_+000" / "Tile_+000_+000.obj"));
    ASSERT_TRUE(fs::exists(data / "Tile_+001_+000" / "Tile_+001_+000.obj"));
    ASSERT_TRUE(fs::exists(root / "production" / "metadata.xml"));

    // The whole cave is closed; its two tiles, read as they are, leave the seam open.
    const tessera::Mesh whole = tessera::read_mesh(root / "production" / "cave.obj");
    const std::size_t closed = tessera::count_border_edges(whole.positions, whole.indices);
    tessera::Mesh tiles = tessera::read_mesh(data / "Tile_+000_+000" / "Tile_+000_+000.obj");
    const tessera::Mesh second = tessera::read_mesh(data / "Tile_+001_+000" / "Tile_+001_+000.obj");
    EXPECT_GT(tiles.triangle_count(), info.triangles / 4);
    EXPECT_GT(second.triangle_count(), info.triangles / 4);
    tessera::append_mesh(tiles, second);
    ASSERT_EQ(tiles.triangle_count(), whole.triangle_count());
    const std::size_t before = tessera::count_border_edges(tiles.positions, tiles.indices);
    EXPECT_GT(before, closed + 50) << "the seam between the tiles is open before welding";

    for (const bool out_of_core : {false, true}) {
        SCOPED_TRACE(out_of_core ? "out of core" : "in memory");
        tessera::BuildOptions b;
        b.inputs = {root / "production"};  // the folder: Data/Tile_*/Tile_*.obj and metadata.xml
        b.output = root / (out_of_core ? "ooc" : "tileset");
        b.tile_triangles = 2000;
        b.quiet = true;
        b.jobs = 2;
        b.error_samples = 10000;
        b.glb.draco = false;  // positions as built, to compare them bit for bit
        if (out_of_core) {
            b.memory_limit = 3'000'000;
            b.temp_dir = root / "temp";
        }
        const json report = tessera::build_tileset(b);
        EXPECT_EQ(report["out_of_core"].get<bool>(), out_of_core);
        EXPECT_EQ(report["inputs"].size(), 2u);
        EXPECT_EQ(report["georeference"]["frame"], "ENU") << "metadata.xml beside Data/ is used";
        EXPECT_GT(report["georeference"]["welded_border_vertices"].get<std::size_t>(), 20u);
        const auto problems = tessera::check_tileset(b.output / "tileset.json");
        EXPECT_TRUE(problems.empty()) << joined(problems);
        EXPECT_EQ(leaf_border_edges(b.output, report), closed) << "no open border where the tiles meet (" << before
                                                               << " border edges before welding)";
    }
}

TEST(ContextCapture, FolderWithoutTilesIsAnInputError) {
    const fs::path root = work_dir("empty-production");
    fs::create_directories(root / "Data" / "other");
    tessera::BuildOptions b;
    b.inputs = {root};
    b.output = root / "out";
    b.quiet = true;
    EXPECT_THROW(tessera::build_tileset(b), tessera::InputError);
}
