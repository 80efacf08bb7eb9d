// Annotation store benchmark (issue 3, Targets): a store of N annotations (default 1,000,000) on
// the surface of a built tileset, then, through a real tessera-serve over loopback HTTP:
//   - bounding-box queries (GET .../annotations?bbox=...) from one keep-alive client, for cubes
//     of a few sizes: p50 / p95 / p99 and the mean number of matches,
//   - durable creates (POST, point annotations, 201 only after the commit) from C concurrent
//     keep-alive clients: creates per second, and the store holds exactly the acknowledged ones.
// The store is bulk-loaded through the store code itself (create_annotations: the rows a create
// writes, 5,000 per transaction), with annotations validated by the same read_annotation the API
// uses: small polygons around random points of the leaf tiles' triangles, in the triangle's
// plane, measured by their vertices and stamped with the tileset version (as the API stamps an
// annotation it measured), so that listings do not measure them again.
// It is kept as WORK/annotations-N.db and copied for each run, so runs start from the same N.
//   tessera_annotation_bench --tilesets DIR --tileset NAME --work DIR
//                            [--annotations N] [--queries Q] [--clients C] [--seconds S]
#include "server_process.hpp"

#include "tessera/server/annotation.hpp"
#include "tessera/server/annotation_store.hpp"
#include "tessera/server/database.hpp"
#include "tessera/server/surface_measure.hpp"
#include "tessera/server/tile_index.hpp"
#include "tessera/server/vocabulary.hpp"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

namespace {

using namespace tessera::test;
using nlohmann::json;
using Clock = std::chrono::steady_clock;
using namespace tessera::server;

constexpr const char* kToken = "annotation-bench-token";
const char* const kConcepts[] = {"iscs:crack", "iscs:flaking", "wwt0001:qijia", "iscs:efflorescence", "iscs:detachment"};

struct Point {
    double x, y, z;
};

// Random points on the leaf surface, each with two unit vectors spanning its triangle's plane.
struct SurfaceSampler {
    explicit SurfaceSampler(const SurfacePatch& s) : surface(s), pick(0, s.indices.size() / 3 - 1) {}
    Point vertex(std::uint32_t i) const {
        return {surface.positions[3 * i], surface.positions[3 * i + 1], surface.positions[3 * i + 2]};
    }
    void sample(std::mt19937_64& rng, Point& p, Point& u, Point& v) {
        const auto t = pick(rng);
        const Point a = vertex(surface.indices[3 * t]), b = vertex(surface.indices[3 * t + 1]), c = vertex(surface.indices[3 * t + 2]);
        double r1 = unit(rng), r2 = unit(rng);
        if (r1 + r2 > 1) r1 = 1 - r1, r2 = 1 - r2;
        p = {a.x + r1 * (b.x - a.x) + r2 * (c.x - a.x), a.y + r1 * (b.y - a.y) + r2 * (c.y - a.y), a.z + r1 * (b.z - a.z) + r2 * (c.z - a.z)};
        Point e1{b.x - a.x, b.y - a.y, b.z - a.z}, e2{c.x - a.x, c.y - a.y, c.z - a.z};
        Point n{e1.y * e2.z - e1.z * e2.y, e1.z * e2.x - e1.x * e2.z, e1.x * e2.y - e1.y * e2.x};
        auto normalise = [](Point q) {
            const double l = std::sqrt(q.x * q.x + q.y * q.y + q.z * q.z);
            return l > 0 ? Point{q.x / l, q.y / l, q.z / l} : Point{1, 0, 0};
        };
        u = normalise(e1);
        n = normalise(n);
        v = {n.y * u.z - n.z * u.y, n.z * u.x - n.x * u.z, n.x * u.y - n.y * u.x};
    }
    const SurfacePatch& surface;
    std::uniform_int_distribution<std::size_t> pick;
    std::uniform_real_distribution<double> unit{0, 1};
};

std::string fmt(double v) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.4f", v);
    return buf;
}

// A flaking patch of 2-20 cm on the wall: a quadrilateral in the triangle's plane.
json patch_annotation(std::mt19937_64& rng, SurfaceSampler& sampler, int i) {
    Point p, u, v;
    sampler.sample(rng, p, u, v);
    const double s = std::uniform_real_distribution<double>(0.01, 0.1)(rng);
    std::string wkt = "POLYGON Z ((";
    const double corners[5][2] = {{-1, -1}, {1, -1}, {1, 1}, {-1, 1}, {-1, -1}};
    for (int k = 0; k < 5; ++k) {
        const double a = corners[k][0] * s, b = corners[k][1] * s;
        if (k) wkt += ", ";
        wkt += fmt(p.x + a * u.x + b * v.x) + " " + fmt(p.y + a * u.y + b * v.y) + " " + fmt(p.z + a * u.z + b * v.z);
    }
    wkt += "))";
    return {{"type", "Annotation"},
            {"motivation", "assessing"},
            {"body", json::array({{{"type", "SpecificResource"}, {"purpose", "classifying"}, {"source", kConcepts[i % 5]}},
                                  {{"type", "TextualBody"}, {"purpose", "describing"}, {"value", "bench patch " + std::to_string(i)}, {"language", "en"}},
                                  {{"type", "Assessment"}, {"purpose", "assessing"}, {"severity", 1 + i % 5}}})},
            {"target", {{"selector", {{"type", "WktSelector"}, {"value", wkt}}},
                        {"state", {{"type", "TimeState"}, {"campaign", std::to_string(2020 + i % 5)}}}}}};
}

void bulk_load(const fs::path& db_file, const fs::path& tileset_json, const std::string& tileset, std::size_t n) {
    const auto start = Clock::now();
    const auto surface = load_leaf_surface(tileset_json, {{-1e9, -1e9, -1e9}, {1e9, 1e9, 1e9}}, 0);
    if (surface.indices.empty()) throw std::runtime_error(tileset_json.string() + ": no leaf triangles");
    std::fprintf(stderr, "  leaf surface read in %.1f s\n", std::chrono::duration<double>(Clock::now() - start).count());
    const auto version = tessera::server::read_tile_index(tileset_json).version;
    const auto tmp = fs::path(db_file.string() + ".partial");
    for (const char* ext : {"", "-wal", "-shm"}) fs::remove(tmp.string() + ext);
    {
        Database db(tmp);
        const auto vocabulary = Vocabulary::builtin();
        constexpr std::size_t kBatch = 5000;
        std::atomic<std::size_t> next{0};
        std::vector<std::thread> threads;
        for (int t = 0; t < 2; ++t)  // one builds its batch while the writer stores the other's
            threads.emplace_back([&, t] {
                std::mt19937_64 rng(1000 + t);
                SurfaceSampler sampler(surface);
                char id[40];
                for (std::size_t first; (first = next.fetch_add(kBatch)) < n;) {
                    std::vector<NewAnnotation> batch;
                    for (std::size_t i = first; i < std::min(n, first + kBatch); ++i) {
                        NewAnnotation a;
                        auto& rec = a.record;
                        rec.tileset = tileset;
                        read_annotation(patch_annotation(rng, sampler, static_cast<int>(i)), vocabulary, rec);
                        rec.json["measurement"]["tilesetVersion"] = version;
                        std::snprintf(id, sizeof id, "bench%011zu", i);
                        rec.id = id;
                        rec.creator = a.author = "bench";
                        rec.created = rec.modified = "2024-05-01T00:00:00.000Z";
                        auto snap = present_annotation(rec, "");
                        snap.erase("@context");  // as the API keeps its revisions
                        snap["revision"] = 1;
                        a.snapshot = snap.dump();
                        batch.push_back(std::move(a));
                    }
                    create_annotations(db, batch);
                    if ((first / kBatch) % 20 == 0 && first)
                        std::fprintf(stderr, "  loaded %zu after %.1f s\n", first, std::chrono::duration<double>(Clock::now() - start).count());
                }
            });
        for (auto& t : threads) t.join();
    }
    fs::rename(tmp, db_file);
    for (const char* ext : {"-wal", "-shm"}) fs::remove(tmp.string() + ext);
    const double seconds = std::chrono::duration<double>(Clock::now() - start).count();
    std::printf("bulk load: %zu annotations in %.1f s, %.0f/s (store code, 5,000 per transaction; %zu leaf triangles)\n", n,
                seconds, static_cast<double>(n) / seconds, surface.indices.size() / 3);
}

const std::vector<std::pair<std::string, std::string>> kWriter{{"Authorization", std::string("Bearer ") + kToken},
                                                               {"Content-Type", "application/ld+json"}};

double percentile(std::vector<double> v, double p) {
    std::sort(v.begin(), v.end());
    return v[std::min(v.size() - 1, static_cast<std::size_t>(p * static_cast<double>(v.size())))];
}

}  // namespace

int main(int argc, char** argv) {
    std::map<std::string, std::string> opt{{"annotations", "1000000"}, {"queries", "2000"}, {"clients", "16"},
                                           {"seconds", "10"}, {"tileset", "cave"}};
    for (int i = 1; i + 1 < argc; i += 2) opt[std::string(argv[i]).substr(2)] = argv[i + 1];
    for (const char* key : {"tilesets", "work"})
        if (!opt.count(key)) {
            std::fprintf(stderr, "usage: %s --tilesets DIR --work DIR [--tileset NAME] [--annotations N] "
                                 "[--queries Q] [--clients C] [--seconds S]\n", argv[0]);
            return 2;
        }
    try {
        const std::size_t n = std::stoul(opt["annotations"]);
        const int queries = std::stoi(opt["queries"]), clients = std::stoi(opt["clients"]);
        const double seconds = std::stod(opt["seconds"]);
        const fs::path work = opt["work"], tilesets = opt["tilesets"];
        const std::string tileset = opt["tileset"];
        const auto tileset_json = tilesets / tileset / "tileset.json";
        fs::create_directories(work);
        const auto cached = work / ("annotations-" + std::to_string(n) + ".db");
        if (!fs::exists(cached)) bulk_load(cached, tileset_json, tileset, n);
        const auto db = work / "annotation-bench-run.db";
        for (const char* ext : {"", "-wal", "-shm"}) fs::remove(db.string() + ext);
        fs::copy_file(cached, db);
        write_file(work / "tokens.json", json::array({{{"token", kToken}, {"user", "bench"}, {"role", "surveyor"}}}).dump());
        ServerProcess server({"--tilesets", tilesets.string(), "--db", db.string(), "--port", "0", "--quiet", "--tokens",
                              (work / "tokens.json").string()});
        if (!server.port()) throw std::runtime_error("tessera-serve did not start: " + server.line());
        const std::string container = "/api/tilesets/" + tileset + "/annotations";
        auto total_of = [&](Connection& c, const std::string& query) {
            const auto r = c.send(http::verb::get, container + query);
            if (r.result_int() != 200) throw std::runtime_error(container + query + " answered " + std::to_string(r.result_int()));
            return json::parse(r.body())["partOf"]["total"].get<std::size_t>();
        };

        // Query boxes: cubes around random points of the surface, so that every query finds
        // annotations; 0.2-1 m is a stretch of wall a conservator looks at, 2 m a whole niche.
        const auto surface = load_leaf_surface(tileset_json, {{-1e9, -1e9, -1e9}, {1e9, 1e9, 1e9}}, 0);
        SurfaceSampler sampler(surface);
        std::mt19937_64 rng(7);
        Connection reader(server.port());
        std::printf("store: %zu annotations\n", total_of(reader, "?limit=1"));
        struct Size {
            const char* name;
            double half_min, half_max;
        };
        const Size sizes[] = {{"0.2 m", 0.1, 0.1}, {"0.5 m", 0.25, 0.25}, {"1 m", 0.5, 0.5}, {"0.2-1 m", 0.1, 0.5}, {"2 m", 1, 1}};
        std::vector<std::pair<const Size*, Box3>> boxes;
        for (const auto& size : sizes) {
            std::vector<double> ms;
            std::size_t matched = 0;
            const int count = queries / static_cast<int>(std::size(sizes));
            for (int q = -count / 10; q < count; ++q) {  // the first tenth warms the caches, unmeasured
                Point p, u, v;
                sampler.sample(rng, p, u, v);
                const double h = std::uniform_real_distribution<double>(size.half_min, size.half_max + 1e-12)(rng);
                const std::string query = "?bbox=" + fmt(p.x - h) + "," + fmt(p.y - h) + "," + fmt(p.z - h) + "," + fmt(p.x + h) +
                                          "," + fmt(p.y + h) + "," + fmt(p.z + h);
                const auto t0 = Clock::now();
                const auto r = reader.send(http::verb::get, container + query);
                const auto dt = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
                if (r.result_int() != 200) throw std::runtime_error(query + " answered " + std::to_string(r.result_int()));
                const auto total = json::parse(r.body())["partOf"]["total"].get<std::size_t>();
                if (q < 0) continue;
                ms.push_back(dt);
                matched += total;
                boxes.push_back({&size, {{p.x - h, p.y - h, p.z - h}, {p.x + h, p.y + h, p.z + h}}});
            }
            std::printf("bbox query, cubes of %s (1 client, %d queries, first page of 100): p50 %.2f ms, p95 %.2f ms, p99 %.2f ms, "
                        "max %.2f ms, mean matches %.0f\n",
                        size.name, count, percentile(ms, 0.5), percentile(ms, 0.95), percentile(ms, 0.99), percentile(ms, 1.0),
                        static_cast<double>(matched) / count);
        }

        // The same boxes straight through the store (no HTTP): what SQLite itself costs.
        {
            Database direct(db);
            auto store = make_sqlite_annotation_store(direct);
            std::map<const Size*, std::vector<double>> store_ms;
            for (const auto& [size, box] : boxes) {
                AnnotationFilter f;
                f.tileset = tileset;
                f.bbox = box;
                std::size_t found = 0;
                const auto t0 = Clock::now();
                store->find_listing(f, 0, 100, &found);
                store_ms[size].push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
            }
            for (const auto& size : sizes)
                std::printf("bbox query in the store alone, cubes of %s (find_listing: count + first 100 rows): p50 %.2f ms, p99 %.2f ms\n",
                            size.name, percentile(store_ms[&size], 0.5), percentile(store_ms[&size], 0.99));
        }

        // Durable creates: every 201 comes after its group commit (WAL, synchronous=FULL).
        std::atomic<std::size_t> created{0}, failed{0};
        std::atomic<bool> stop{false};
        std::vector<std::thread> writers;
        const auto t0 = Clock::now();
        for (int c = 0; c < clients; ++c)
            writers.emplace_back([&, c] {
                std::mt19937_64 wrng(100 + c);
                SurfaceSampler ws(surface);
                Connection client(server.port());
                for (int i = 0; !stop; ++i) {
                    Point p, u, v;
                    ws.sample(wrng, p, u, v);
                    json a{{"type", "Annotation"},
                           {"motivation", "assessing"},
                           {"body", json::array({{{"type", "SpecificResource"}, {"purpose", "classifying"}, {"source", kConcepts[i % 5]}}})},
                           {"target", {{"selector", {{"type", "PointSelector"}, {"x", p.x}, {"y", p.y}, {"z", p.z}}},
                                       {"state", {{"type", "TimeState"}, {"campaign", "bench-creates"}}}}}};
                    if (client.send(http::verb::post, container, kWriter, a.dump()).result_int() == 201) ++created;
                    else ++failed;
                }
            });
        std::this_thread::sleep_for(std::chrono::duration<double>(seconds));
        stop = true;
        for (auto& t : writers) t.join();
        const double elapsed = std::chrono::duration<double>(Clock::now() - t0).count();
        Connection counter(server.port());  // the reader's connection idled past the request timeout meanwhile
        const auto stored = total_of(counter, "?campaign=bench-creates&limit=1");
        std::printf("durable creates (%d clients, keep-alive, point annotations, %.1f s): %.0f creates/s, %zu answered 201, "
                    "%zu other, %zu found in the store afterwards\n",
                    clients, elapsed, static_cast<double>(created) / elapsed, created.load(), failed.load(), stored);
        if (stored != created) throw std::runtime_error("the store holds a different number of created annotations");
    } catch (const std::exception& e) {
        std::fprintf(stderr, "annotation_bench: %s\n", e.what());
        return 1;
    }
    return 0;
}
