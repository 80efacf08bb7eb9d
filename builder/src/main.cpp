// tessera-build: the command line. It only parses options and calls the pipeline.
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <optional>
#include <sstream>
#include <string>
#include <string_view>

#include <unistd.h>

#include <boost/program_options.hpp>
#include <nlohmann/json.hpp>

#include "tessera/builder/cave_generator.hpp"
#include "tessera/builder/production_generator.hpp"
#ifdef TESSERA_WITH_MPI
#include "tessera/builder/mpi.hpp"
#endif
#include "tessera/builder/pipeline.hpp"
#include "tessera/builder/verify.hpp"
#include "tessera/georeference.hpp"
#include "tessera/mesh.hpp"
#include "tessera/tileset.hpp"

namespace po = boost::program_options;
namespace fs = std::filesystem;

namespace {

// glibc's malloc tuned for a build (its tunables, read only at start-up, so the program runs itself
// again once with them set; a start costs 0.02 s), on top of large_allocations.cpp's operator new:
// - glibc.malloc.hugetlb=1: transparent huge pages for all of malloc's large blocks, its threads'
//   arenas included. In a VM a fresh 4 KB page costs about 10 µs to fault in.
// - blocks under 256 MB from the heap, and freed memory kept there (mmap_threshold, top_pad,
//   trim_threshold): the tiles' working arrays, freed and allocated again thousands of times, are
//   then faulted in and zeroed by the kernel once, not at every tile. Peak RSS: about the same at
//   10 M triangles (1.8 GB), 1.75 → 1.92 GB at 100 M (out of core).
// The untextured 10 M cave: 20.0 → 19.7 s user, 1.0–1.6 → 0.7 s system. Left alone where
// GLIBC_TUNABLES already sets a malloc tunable.
void run_again_with_tuned_malloc(char** argv) {
#ifdef __GLIBC__
    const char* tunables = std::getenv("GLIBC_TUNABLES");
    if (tunables && std::string_view(tunables).find("glibc.malloc.") != std::string_view::npos) return;
    const std::string before = tunables ? tunables : "";
    const std::string ours =
        "glibc.malloc.hugetlb=1:glibc.malloc.mmap_threshold=268435456:glibc.malloc.top_pad=268435456:"
        "glibc.malloc.trim_threshold=4294967296";
    const std::string with = before.empty() ? ours : before + ":" + ours;
    if (::setenv("GLIBC_TUNABLES", with.c_str(), 1) != 0) return;
    ::execv("/proc/self/exe", argv);
    // Not run again (no /proc): on as it was.
    if (tunables) ::setenv("GLIBC_TUNABLES", before.c_str(), 1);
    else ::unsetenv("GLIBC_TUNABLES");
#else
    (void)argv;
#endif
}

const char* usage =
    "Usage:\n"
    "  tessera-build [options] INPUT... -o OUTDIR   build a 3D Tiles 1.1 tileset from OBJ/PLY/glTF/glb\n"
    "  tessera-build sample [options] -o DIR          write a procedural textured cave (OBJ+MTL+JPEG)\n"
    "  tessera-build check [--tessera] TILESET.json   check a tileset's structure against 3D Tiles 1.1 (--tessera: and Tessera's conventions)\n"
    "  tessera-build verify TILESET.json --source INPUT...   measure a tileset against its source\n"
    "Build stages over a shared work folder (the same tileset as one build; see README \"Running on a cluster\"):\n"
    "  tessera-build partition [options] INPUT... --work DIR   ingest, colour balance, buckets on disk, manifest\n"
    "  tessera-build subtrees --work DIR [--shard i/N]          build a share of the subtrees (finished ones are skipped)\n"
    "  tessera-build merge --work DIR -o OUTDIR                 the top levels and tileset.json\n"
    "  mpirun -np N tessera-build --mpi [options] INPUT... -o OUTDIR   all three under MPI\n\n";

// Options from a JSON config file ({"tile-triangles": 20000, ...}) as if given as flags; values
// given on the command line win because they are stored first.
std::vector<std::string> config_arguments(const fs::path& file) {
    std::ifstream in(file);
    if (!in) throw tessera::InputError(file.string() + ": cannot open config file");
    nlohmann::json j;
    try {
        j = nlohmann::json::parse(in);
    } catch (const std::exception& e) {
        throw tessera::InputError(file.string() + ": not valid JSON: " + e.what());
    }
    if (!j.is_object()) throw tessera::InputError(file.string() + ": config must be a JSON object");
    std::vector<std::string> args;
    for (auto& [key, value] : j.items()) {
        if (value.is_boolean()) {
            if (value.get<bool>()) args.push_back("--" + key);
        } else if (value.is_array()) {
            for (auto& v : value) args.push_back("--" + key + "=" + (v.is_string() ? v.get<std::string>() : v.dump()));
        } else {
            args.push_back("--" + key + "=" + (value.is_string() ? value.get<std::string>() : value.dump()));
        }
    }
    return args;
}

std::array<double, 3> parse_lla(const std::string& text) {
    std::array<double, 3> v{0, 0, 0};
    std::stringstream ss(text);
    std::string part;
    int n = 0;
    while (std::getline(ss, part, ',')) {
        if (n == 3) throw tessera::InputError("--origin-lla: expected lat,lon[,height], got '" + text + "'");
        try {
            std::size_t used = 0;
            v[std::size_t(n)] = std::stod(part, &used);
            if (used != part.size()) throw std::invalid_argument(part);
        } catch (const std::exception&) {
            throw tessera::InputError("--origin-lla: '" + part + "' is not a number");
        }
        ++n;
    }
    if (n < 2 || std::abs(v[0]) > 90 || std::abs(v[1]) > 180)
        throw tessera::InputError("--origin-lla: expected lat,lon[,height] in degrees and metres, got '" + text + "'");
    return v;
}

int run_sample(int argc, char** argv) {
    po::options_description desc("sample options");
    tessera::CaveOptions cave;
    std::string output, production;
    desc.add_options()("help,h", "show this help")
        ("triangles", po::value<std::uint64_t>(&cave.triangles)->default_value(cave.triangles), "approximate triangle count")
        ("atlases", po::value<int>(&cave.atlases)->default_value(cave.atlases), "number of texture atlases (materials)")
        ("texture-size", po::value<int>(&cave.texture_size)->default_value(cave.texture_size), "atlas side in pixels")
        ("seed", po::value<std::uint32_t>(&cave.seed)->default_value(cave.seed), "random seed")
        ("context-capture", po::value<int>(&cave.context_capture_tiles)->default_value(0), "N ≥ 2: also write the cave as a ContextCapture production of N tiles (metadata.xml, Data/Tile_*/Tile_*.obj)")
        ("context-capture-rows", po::value<int>(&cave.context_capture_rows)->default_value(0), "M ≥ 1: with --context-capture N, cut the cave into N × M tiles over the angle around its centre and the height (all N meet at the floor's and the dome's centre) instead of N slabs along x")
        ("brightness-jitter", po::value<double>(&cave.brightness_jitter)->default_value(0), "with --context-capture or --production: each tile's textures scaled by a fixed random gain within ±this fraction (e.g. 0.08)")
        ("production", po::value<std::string>(&production), "AxU: instead of the cave, a tiled production of a walled, domed cave with an open front: A × U tiles over the angle around and the height (all A meet at the apex), binary PLY with a texture each, written one tile at a time")
        ("output,o", po::value<std::string>(&output), "output folder");
    po::variables_map vm;
    po::store(po::parse_command_line(argc, argv, desc), vm);
    po::notify(vm);
    if (vm.count("help")) {
        std::cout << usage << desc << "\n";
        return 0;
    }
    if (output.empty()) throw tessera::InputError("sample: -o DIR is required");
    if (cave.triangles < 1000 || cave.atlases < 1 || cave.texture_size < 16)
        throw tessera::InputError("sample: need --triangles ≥ 1000, --atlases ≥ 1, --texture-size ≥ 16");
    if (!production.empty()) {
        tessera::ProductionOptions p;
        char x = 0, rest = 0;
        if (std::sscanf(production.c_str(), "%d%c%d%c", &p.tiles_around, &x, &p.tiles_up, &rest) != 3 || (x != 'x' && x != 'X'))
            throw tessera::InputError("--production: expected AxU (tiles around and up, e.g. 8x8), got '" + production + "'");
        p.triangles = cave.triangles;
        p.texture_size = cave.texture_size;
        p.brightness_jitter = cave.brightness_jitter;
        p.seed = cave.seed;
        tessera::ProductionInfo info;
        try {
            info = tessera::generate_production(p, output);
        } catch (const std::invalid_argument& e) {
            throw tessera::InputError(std::string("sample: ") + e.what());
        }
        std::cout << "wrote " << (fs::path(output) / "Data").string() << ": " << info.tiles << " tiles, " << info.triangles
                  << " triangles, " << info.vertices << " vertices\n";
        return 0;
    }
    tessera::CaveInfo info = tessera::generate_cave(cave, output);
    std::cout << "wrote " << (fs::path(output) / "cave.obj").string() << ": " << info.triangles << " triangles, "
              << info.vertices << " vertices, " << info.niches.size() << " niches\n";
    return 0;
}

// "4G", "512M", "100000000" → bytes.
std::uint64_t parse_bytes(const std::string& text, const std::string& what) {
    std::size_t end = 0;
    double value = 0;
    try {
        value = std::stod(text, &end);
    } catch (const std::exception&) {
        end = 0;
    }
    const std::string unit = text.substr(std::min(end, text.size()));
    double scale = 1;
    if (unit == "K" || unit == "k") scale = 1024.0;
    else if (unit == "M" || unit == "m") scale = 1024.0 * 1024;
    else if (unit == "G" || unit == "g") scale = 1024.0 * 1024 * 1024;
    else if (!unit.empty()) end = 0;
    if (end == 0 || !(value > 0)) throw tessera::InputError(what + ": expected a size like 4G, 512M or a number of bytes, got '" + text + "'");
    return std::uint64_t(value * scale);
}

int run_check(int argc, char** argv) {
    tessera::TilesetCheckOptions options;
    std::vector<std::string> files;
    for (int i = 1; i < argc; ++i) {
        const std::string arg = argv[i];
        if (arg == "--help" || arg == "-h") {
            std::cout << usage;
            return 0;
        }
        if (arg == "--tessera") options.tessera_conventions = true;
        else files.push_back(arg);
    }
    if (files.size() != 1) {
        std::cout << usage;
        return 2;
    }
    auto problems = tessera::check_tileset(files[0], options);
    for (const auto& p : problems) std::cout << p << "\n";
    std::cout << files[0] << ": " << problems.size() << " problem(s)\n";
    return problems.empty() ? 0 : 1;
}

int run_verify(int argc, char** argv) {
    po::options_description desc("verify options");
    tessera::VerifyOptions options;
    std::vector<std::string> tileset, source;
    std::string report;
    desc.add_options()("help,h", "show this help")
        ("source", po::value<std::vector<std::string>>(&source)->multitoken(), "the input the tileset was built from (files or ContextCapture folders)")
        ("report", po::value<std::string>(&report), "JSON report file (default: verify-report.json beside the tileset)")
        ("cuts", po::value<int>(&options.cuts)->default_value(options.cuts), "random REPLACE cuts (those mixing levels are ray cast)")
        ("rays", po::value<int>(&options.rays_per_viewpoint)->default_value(options.rays_per_viewpoint), "rays per viewpoint and cut")
        ("viewpoints", po::value<int>(&options.viewpoints)->default_value(options.viewpoints), "eye points inside the model")
        ("samples", po::value<std::size_t>(&options.hausdorff_samples)->default_value(options.hausdorff_samples), "surface samples per tile for the Hausdorff distance (the tile on a lattice of up to 2 × this; every vertex of its leaves, and random points between them up to this)")
        ("quiet,q", "no progress on stderr")
        ("tileset", po::value<std::vector<std::string>>(&tileset), "TILESET.json");
    po::positional_options_description positional;
    positional.add("tileset", 1);
    po::variables_map vm;
    po::store(po::command_line_parser(argc, argv).options(desc).positional(positional).run(), vm);
    po::notify(vm);
    if (vm.count("help")) {
        std::cout << usage << desc << "\n";
        return 0;
    }
    if (tileset.size() != 1 || source.empty()) throw tessera::InputError("verify: TILESET.json and --source INPUT... are required");
    options.quiet = vm.count("quiet") > 0;
    std::vector<fs::path> inputs(source.begin(), source.end());
    const tessera::VerifyResult result = tessera::verify_tileset(tileset[0], inputs, options);
    const fs::path file = report.empty() ? fs::path(tileset[0]).parent_path() / "verify-report.json" : fs::path(report);
    tessera::write_file_atomic(file, result.report.dump(2));
    std::cout << tessera::verify_table(result) << "report: " << file.string() << "\n";
    return 0;
}

// "i/N" → {i, N}.
std::pair<int, int> parse_shard(const std::string& text) {
    const auto slash = text.find('/');
    try {
        if (slash != std::string::npos) {
            std::size_t a = 0, b = 0;
            const int i = std::stoi(text.substr(0, slash), &a), n = std::stoi(text.substr(slash + 1), &b);
            if (a == slash && b == text.size() - slash - 1 && n >= 1 && i >= 0 && i < n) return {i, n};
        }
    } catch (const std::exception&) {
    }
    throw tessera::InputError("--shard: expected i/N with 0 <= i < N (e.g. 0/3), got '" + text + "'");
}

int env_int(const char* name, const char* what) {
    const char* value = std::getenv(name);
    if (!value) return -1;
    try {
        std::size_t used = 0;
        const int v = std::stoi(value, &used);
        if (used == std::string(value).size() && v >= 0) return v;
    } catch (const std::exception&) {
    }
    throw tessera::InputError(std::string(name) + "='" + value + "' is not " + what);
}

// The shard of a `subtrees` job: --shard i/N, else the scheduler's array index (Slurm:
// SLURM_ARRAY_TASK_ID from SLURM_ARRAY_TASK_MIN, of SLURM_ARRAY_TASK_COUNT; Kubernetes Indexed
// Job: JOB_COMPLETION_INDEX, of --shard-count); none: every subtree in this one job.
std::optional<std::pair<int, int>> decide_shard(const std::string& shard, int shard_count) {
    if (!shard.empty()) return parse_shard(shard);
    if (const int id = env_int("SLURM_ARRAY_TASK_ID", "an array index"); id >= 0) {
        const int count = env_int("SLURM_ARRAY_TASK_COUNT", "a task count");
        const int min = std::max(0, env_int("SLURM_ARRAY_TASK_MIN", "an array index"));
        if (count < 1) throw tessera::InputError("SLURM_ARRAY_TASK_ID is set but SLURM_ARRAY_TASK_COUNT is not");
        return parse_shard(std::to_string(id - min) + "/" + std::to_string(count));
    }
    if (const int index = env_int("JOB_COMPLETION_INDEX", "an index"); index >= 0) {
        if (shard_count < 1) throw tessera::InputError("JOB_COMPLETION_INDEX is set: give the Job's completions as --shard-count N");
        return parse_shard(std::to_string(index) + "/" + std::to_string(shard_count));
    }
    if (shard_count > 0) throw tessera::InputError("--shard-count needs JOB_COMPLETION_INDEX (or give --shard i/N)");
    return std::nullopt;
}

// `command`: "" (the whole build, or --mpi), "partition", "subtrees" or "merge".
int run_build(int argc, char** argv, const std::string& command) {
    tessera::BuildOptions options;
    std::string output, origin_lla, config, origin, control_points, memory_limit, temp_dir, work, shard;
    int shard_count = 0;
    std::vector<std::string> inputs;
    po::options_description desc("options");
    desc.add_options()("help,h", "show this help")
        ("output,o", po::value<std::string>(&output), "output tileset folder (served as /tilesets/<name>/ when inside the server's --tilesets DIR)")
        ("tile-triangles", po::value<std::size_t>(&options.tile_triangles)->default_value(options.tile_triangles), "maximum triangles of a leaf tile")
        ("srs", po::value<std::string>(&options.srs), "coordinate system of the input: EPSG:n (also EPSG:n+m for a vertical datum), ENU:lat,lon[,h], WKT, or LOCAL; default: metadata.xml's <SRS>, else LOCAL. Every vertex is reprojected")
        ("origin", po::value<std::string>(&origin), "x,y,z added to every input coordinate, in the --srs units (metadata.xml's <SRSOrigin>, Metashape's export shift, RealityCapture's export offset); default: <SRSOrigin>, else 0")
        ("origin-lla", po::value<std::string>(&origin_lla), "shorthand for --srs ENU:lat,lon[,height]: the input frame is east-north-up there (WGS84 degrees, ellipsoidal metres)")
        ("control-points", po::value<std::string>(&control_points), "CSV name,x,y,z,X,Y,Z with a header row: model coordinates (input + --origin) and surveyed ones in --srs; fits a 7-parameter similarity applied to every vertex")
        ("control-threshold", po::value<double>(&options.control_threshold)->default_value(options.control_threshold, "0.05"), "control points whose residual exceeds this many metres are flagged")
        ("no-draco", "write plain glTF buffers instead of Draco compression")
        ("position-step", po::value<double>(&options.glb.position_step), "Draco position quantisation step of the leaves, metres (default: 0.1 mm, finer for a finely scanned object: an eighth of its median edge or finer, so that triangles keep their area)")
        ("jpeg-quality", po::value<int>(&options.jpeg_quality)->default_value(options.jpeg_quality), "JPEG quality of tile textures (1-100)")
        ("max-texture-size", po::value<int>(&options.max_texture_size)->default_value(options.max_texture_size), "largest tile atlas side, pixels")
        ("error-samples", po::value<std::size_t>(&options.error_samples)->default_value(options.error_samples), "surface samples per tile for the measured geometric error (its surface takes up to 4 × this; every vertex of the full resolution it replaces is measured)")
        ("jobs,j", po::value<int>(&options.jobs)->default_value(0), "worker threads (0 = all cores)")
        ("memory-limit", po::value<std::string>(&memory_limit)->default_value("4G"), "memory budget: an input whose build would need more is split into buckets on disk, each built on its own (bytes, or with K/M/G)")
        ("temp-dir", po::value<std::string>(&temp_dir), "folder for the on-disk buckets (default: the system's temporary folder)")
        ("resume", "continue an interrupted out-of-core build: buckets it finished are not built again")
        ("weld-tolerance", po::value<double>(&options.weld_tolerance)->default_value(options.weld_tolerance, "0.0001"), "metres: border vertices of different input files (e.g. ContextCapture tiles) closer than this are joined")
        ("no-colour-balance", "keep the input files' texture colours as they are (no gain/offset homogenisation across their seams)")
        ("config", po::value<std::string>(&config), "JSON file with any of these options (flags win)")
        ("quiet,q", "no progress on stderr")
        ("work", po::value<std::string>(&work), "partition/subtrees/merge, --mpi: the shared work folder of the stages (--mpi default: under --temp-dir)")
        ("shard", po::value<std::string>(&shard), "subtrees: build share i of N (0-based), e.g. 2/8; default: from SLURM_ARRAY_TASK_ID/COUNT or JOB_COMPLETION_INDEX, else all")
        ("shard-count", po::value<int>(&shard_count)->default_value(0), "subtrees: the number of shards when the index comes from JOB_COMPLETION_INDEX")
        ("mpi", "run the stages under MPI (mpirun -np N): rank 0 partitions, every rank builds subtrees, rank 0 merges")
        ("input", po::value<std::vector<std::string>>(&inputs), "input files (OBJ, PLY, glTF, glb) or ContextCapture folders (Data/Tile_*/Tile_*.obj|ply)");
    po::positional_options_description positional;
    positional.add("input", -1);
    po::variables_map vm;
    po::store(po::command_line_parser(argc, argv).options(desc).positional(positional).run(), vm);
    if (vm.count("config")) {
        auto args = config_arguments(vm["config"].as<std::string>());
        po::store(po::command_line_parser(args).options(desc).positional(positional).run(), vm);
    }
    po::notify(vm);
    if (vm.count("help")) {
        std::cout << usage << desc << "\n";
        return 0;
    }
    const bool reads_input = command.empty() || command == "partition";
    const bool writes_output = command.empty() || command == "merge";
    if (reads_input && inputs.empty()) throw tessera::InputError("no INPUT given (see --help)");
    if (!reads_input && !inputs.empty()) throw tessera::InputError(command + ": takes no INPUT (the partition has it): " + inputs.front());
    if (writes_output && output.empty()) throw tessera::InputError("no output folder given: -o OUTDIR (see --help)");
    if (!command.empty() && work.empty()) throw tessera::InputError(command + ": --work DIR is required");
    if (command.empty() && !work.empty() && !vm.count("mpi")) throw tessera::InputError("--work is for the stages and --mpi");
    if (options.jpeg_quality < 1 || options.jpeg_quality > 100) throw tessera::InputError("--jpeg-quality must be 1-100");
    if (options.max_texture_size < 64 || options.max_texture_size > 16384)
        throw tessera::InputError("--max-texture-size must be 64-16384");
    if (vm.count("position-step") && !(options.glb.position_step > 0)) throw tessera::InputError("--position-step must be positive");
    for (const auto& i : inputs) options.inputs.emplace_back(i);
    options.output = output;
    options.glb.draco = !vm.count("no-draco");
    options.quiet = vm.count("quiet") > 0;
    if (!origin_lla.empty()) {
        if (!options.srs.empty()) throw tessera::InputError("give either --srs or --origin-lla, not both");
        options.origin_lla = parse_lla(origin_lla);
    }
    if (!origin.empty()) options.origin = tessera::parse_xyz(origin, "--origin");
    if (!control_points.empty()) options.control_points = control_points;
    if (!(options.control_threshold > 0)) throw tessera::InputError("--control-threshold must be positive");
    options.memory_limit = parse_bytes(memory_limit, "--memory-limit");
    if (options.memory_limit < (1ull << 20)) throw tessera::InputError("--memory-limit must be at least 1M");
    if (!temp_dir.empty()) options.temp_dir = temp_dir;
    options.resume = vm.count("resume") > 0;
    options.colour_balance = !vm.count("no-colour-balance");
    if (!(options.weld_tolerance >= 0)) throw tessera::InputError("--weld-tolerance must be 0 or more");
    if (command == "partition") {
        const nlohmann::json manifest = tessera::run_build_stage(options, {tessera::BuildStage::partition, work, {}, {}});
        std::printf("partitioned %zu input triangles into %zu subtrees in %s\n", manifest["input"]["triangles"].get<std::size_t>(),
                    tessera::subtrees_largest_first(manifest).size(), work.c_str());
        return 0;
    }
    if (command == "subtrees") {
        tessera::BuildStage stage{tessera::BuildStage::subtrees, work, {}, {}};
        if (const auto s = decide_shard(shard, shard_count)) {
            stage.share = tessera::shard_subtrees(tessera::read_manifest(work), s->first, s->second);
            if (stage.share.empty()) {
                std::printf("shard %d/%d: no subtrees to build\n", s->first, s->second);
                return 0;
            }
        }
        const nlohmann::json report = tessera::run_build_stage(options, stage);
        const auto& b = report["stages"].back()["buckets"];
        std::printf("subtrees in %s: %zu built, %zu already built, at most %d at once, %.1f s, peak %.0f MB\n", work.c_str(),
                    b["built"].get<std::size_t>(), b["resumed"].get<std::size_t>(), b["concurrent_max"].get<int>(),
                    report["wall_s"].get<double>(), report["peak_rss_mb"].get<double>());
        return 0;
    }
    if (!shard.empty() || shard_count > 0) throw tessera::InputError("--shard and --shard-count are for the subtrees stage");
    nlohmann::json report;
    if (command == "merge") {
        report = tessera::run_build_stage(options, {tessera::BuildStage::merge, work, {}, {}});
    } else if (vm.count("mpi")) {
#ifdef TESSERA_WITH_MPI
        report = tessera::build_with_mpi(options, work);
        if (report.is_null()) return 0;  // ranks other than 0
#else
        throw tessera::InputError("--mpi: this tessera-build was built without MPI (install libopenmpi-dev and rebuild)");
#endif
    } else {
        report = tessera::build_tileset(options);
    }
    std::printf("built %s: %zu tiles, %zu levels, %zu input triangles, %.1f s, peak %.0f MB\n",
                (fs::path(output) / "tileset.json").string().c_str(), report["tile_count"].get<std::size_t>(),
                report["levels"].size(), report["input"]["triangles"].get<std::size_t>(), report["wall_s"].get<double>(),
                report["peak_rss_mb"].get<double>());
    return 0;
}

}  // namespace

int main(int argc, char** argv) {
    run_again_with_tuned_malloc(argv);
    try {
        if (argc >= 2 && std::string(argv[1]) == "sample") return run_sample(argc - 1, argv + 1);
        if (argc >= 2 && std::string(argv[1]) == "check") return run_check(argc - 1, argv + 1);
        if (argc >= 2 && std::string(argv[1]) == "verify") return run_verify(argc - 1, argv + 1);
        for (const char* stage : {"partition", "subtrees", "merge"})
            if (argc >= 2 && std::string(argv[1]) == stage) return run_build(argc - 1, argv + 1, stage);
        if (argc < 2) {
            std::cerr << usage << "Run tessera-build --help for the options.\n";
            return 2;
        }
        return run_build(argc, argv, "");
    } catch (const tessera::InputError& e) {
        std::cerr << "tessera-build: error: " << e.what() << "\n";
        return 2;
    } catch (const po::error& e) {
        std::cerr << "tessera-build: error: " << e.what() << " (see --help)\n";
        return 2;
    } catch (const std::exception& e) {
        std::cerr << "tessera-build: failed: " << e.what() << "\n";
        return 1;
    }
}
