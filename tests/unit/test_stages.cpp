// The build stages (partition, subtrees --shard, merge) and tessera-build --mpi give the tileset
// of the single-process build: the same generated cave built in one process, as 3 shards run one
// after another (one killed mid-way and rerun; shards from the --shard flag, Slurm's and
// Kubernetes' array indices), and under mpirun -np 2, compared file by file.
#include "tessera/builder/cave_generator.hpp"
#include "tessera/builder/pipeline.hpp"
#include "tessera/tileset.hpp"

#include <gtest/gtest.h>

#include "test_files.hpp"

#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

namespace {

namespace fs = std::filesystem;
using nlohmann::json;

using tessera::test::bytes_of;
using tessera::test::read_json;

fs::path work_dir(const std::string& name) { return tessera::test::fresh_dir("stages-tests", name); }

// Exit code of a shell command (its output to `log`).
int run(const std::string& command, const fs::path& log) {
    const int status = std::system((command + " >> " + log.string() + " 2>&1").c_str());
    return WIFEXITED(status) ? WEXITSTATUS(status) : 128;
}

const fs::path exe = fs::path(TESSERA_BINARY_DIR) / "builder" / "tessera-build";

// Every file of a tileset folder but its build report, by path.
std::map<std::string, std::string> tileset_files(const fs::path& dir) {
    std::map<std::string, std::string> files;
    for (const auto& e : fs::recursive_directory_iterator(dir))
        if (e.is_regular_file() && e.path().filename() != "build-report.json")
            files[fs::relative(e.path(), dir).string()] = bytes_of(e.path());
    return files;
}

// Per tile: its triangles and declared geometric error, from the report.
std::map<std::string, std::pair<std::size_t, double>> tile_figures(const fs::path& dir) {
    std::map<std::string, std::pair<std::size_t, double>> m;
    const auto report = read_json(dir / "build-report.json");  // a temporary would die before the loop
    for (const auto& t : report["tiles"])
        m[t["uri"].get<std::string>()] = {t["triangles"].get<std::size_t>(), t["geometric_error"].get<double>()};
    return m;
}

void expect_same_tileset(const fs::path& a, const fs::path& b) {
    SCOPED_TRACE(a.string() + " vs " + b.string());
    const auto fa = tileset_files(a), fb = tileset_files(b);
    std::set<std::string> pa, pb;
    for (const auto& [p, _] : fa) pa.insert(p);
    for (const auto& [p, _] : fb) pb.insert(p);
    ASSERT_EQ(pa, pb) << "the same files";
    EXPECT_EQ(read_json(a / "tileset.json"), read_json(b / "tileset.json")) << "same tree, boxes and geometric errors";
    EXPECT_EQ(tile_figures(a), tile_figures(b)) << "same triangles and geometric error per tile";
    std::size_t equal = 0;
    for (const auto& [p, bytes] : fa) {
        EXPECT_EQ(bytes, fb.at(p)) << p << " differs";
        equal += bytes == fb.at(p);
    }
    EXPECT_EQ(equal, fa.size());
    EXPECT_TRUE(tessera::check_tileset(b / "tileset.json").empty());
}

TEST(Stages, ShardsAndMpiBuildTheSingleProcessTileset) {
    const fs::path root = work_dir("equivalence");
    tessera::CaveOptions cave;
    cave.triangles = 40000;
    cave.atlases = 2;
    cave.texture_size = 256;
    tessera::generate_cave(cave, root / "cave");
    const fs::path log = root / "log.txt";
    // ~13 thousand triangles of budget: buckets of at most half that, so 6 or more subtrees.
    const std::string build_options = " --tile-triangles 1000 --error-samples 20000 --memory-limit 4000000 -q";
    const std::string input = " " + (root / "cave" / "cave.obj").string();

    ASSERT_EQ(run(exe.string() + input + " -o " + (root / "single").string() + build_options + " -j 2 --temp-dir " +
                  (root / "temp").string(), log), 0) << bytes_of(log);
    const json single = read_json(root / "single" / "build-report.json");
    ASSERT_TRUE(single["out_of_core"].get<bool>());

    // Stages: partition, then three shards one after another.
    const fs::path work = root / "work";
    const std::string w = " --work " + work.string();
    ASSERT_EQ(run(exe.string() + " partition" + input + w + build_options, log), 0) << bytes_of(log);
    const json manifest = tessera::read_manifest(work);
    const std::vector<std::size_t> all = tessera::subtrees_largest_first(manifest);
    ASSERT_GE(all.size(), 6u) << manifest["subtrees"].dump();
    // The shares are disjoint, cover every subtree and are balanced within the largest subtree.
    std::set<std::size_t> covered;
    std::vector<std::uint64_t> load;
    const auto triangles = manifest["bucket_triangles"].get<std::vector<std::uint64_t>>();
    for (int i = 0; i < 3; ++i) {
        load.push_back(0);
        for (std::size_t b : tessera::shard_subtrees(manifest, i, 3)) {
            EXPECT_TRUE(covered.insert(b).second) << "subtree " << b << " in two shards";
            load.back() += triangles[b];
        }
    }
    EXPECT_EQ(covered.size(), all.size());
    EXPECT_LE(*std::max_element(load.begin(), load.end()) - *std::min_element(load.begin(), load.end()), triangles[all[0]]);

    // Merging before the subtrees are built fails, naming what is missing, and leaves no output.
    ASSERT_EQ(run(exe.string() + " merge" + w + " -o " + (root / "early").string() + " -q", log), 1);
    EXPECT_NE(bytes_of(log).find("subtrees are not built yet"), std::string::npos) << bytes_of(log);
    EXPECT_FALSE(fs::exists(root / "early"));

    // Shard 0 is killed after its first subtree (the test hook exits as a kill would), and rerun:
    // it builds only what is left.
    ASSERT_EQ(run("TESSERA_TEST_EXIT_AFTER_BUCKETS=1 " + exe.string() + " subtrees" + w + " --shard 0/3 -j 2 -q", log), 75);
    ASSERT_EQ(run(exe.string() + " subtrees" + w + " --shard 0/3 -j 2 -q", log), 0) << bytes_of(log);
    EXPECT_NE(bytes_of(log).find("1 already built"), std::string::npos) << bytes_of(log);
    // Shard 1 from a Kubernetes Indexed Job's index, with 4 threads but a budget (5,000 triangles)
    // that holds only two of its subtrees at once; shard 2 from a Slurm array's.
    const std::size_t before = bytes_of(log).size();
    ASSERT_EQ(run("JOB_COMPLETION_INDEX=1 " + exe.string() + " subtrees" + w + " --shard-count 3 -j 4 --memory-limit 1500000 -q", log), 0)
        << bytes_of(log);
    const std::string shard1 = bytes_of(log).substr(before);
    EXPECT_TRUE(shard1.find("at most 2 at once") != std::string::npos || shard1.find("at most 1 at once") != std::string::npos)
        << shard1;
    ASSERT_EQ(run("SLURM_ARRAY_TASK_ID=3 SLURM_ARRAY_TASK_MIN=1 SLURM_ARRAY_TASK_COUNT=3 " + exe.string() + " subtrees" + w +
                  " -j 1 -q", log), 0) << bytes_of(log);
    ASSERT_EQ(run(exe.string() + " merge" + w + " -o " + (root / "sharded").string() + " -j 2 -q", log), 0) << bytes_of(log);
    EXPECT_FALSE(fs::exists(work)) << "the work folder goes once the tileset is in place";
    expect_same_tileset(root / "single", root / "sharded");

#ifdef TESSERA_MPIEXEC
    // MPI: two ranks on loopback, one thread each.
    const std::string mpirun = std::string(TESSERA_MPIEXEC) +
                               " --allow-run-as-root --oversubscribe -np 2 --mca btl self,tcp --mca btl_tcp_if_include lo"
                               " --mca oob_tcp_if_include lo ";
    ASSERT_EQ(run(mpirun + exe.string() + " --mpi" + input + " -o " + (root / "mpi").string() + build_options + " -j 1 --temp-dir " +
                  (root / "temp").string(), log), 0) << bytes_of(log);
    expect_same_tileset(root / "single", root / "mpi");
#endif
    fs::remove_all(root.parent_path());
}

TEST(Stages, BadStageArgumentsAreRefused) {
    const fs::path root = work_dir("arguments");
    const fs::path log = root / "log.txt";
    EXPECT_EQ(run(exe.string() + " subtrees --work " + (root / "none").string(), log), 2);
    EXPECT_NE(bytes_of(log).find("holds no partition"), std::string::npos) << bytes_of(log);
    EXPECT_EQ(run(exe.string() + " subtrees --work " + root.string() + " --shard 3/3", log), 2);
    EXPECT_EQ(run(exe.string() + " merge -o " + (root / "out").string(), log), 2);
    EXPECT_EQ(run("JOB_COMPLETION_INDEX=0 " + exe.string() + " subtrees --work " + root.string(), log), 2);
    EXPECT_NE(bytes_of(log).find("--shard-count"), std::string::npos) << bytes_of(log);
    // A work folder holding something else is not cleared by a partition.
    std::ofstream(root / "keep.txt") << "mine";
    EXPECT_EQ(run(exe.string() + " partition " + (root / "keep.txt").string() + " --work " + root.string(), log), 2);
    EXPECT_TRUE(fs::exists(root / "keep.txt"));
    fs::remove_all(root.parent_path());
}

}  // namespace
