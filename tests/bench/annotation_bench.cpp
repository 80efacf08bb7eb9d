// Annotation store benchmark (issue 3, Targets): a store of N annotations (default 1,000,000) on
// the surface of a built tileset, then, through a real tessera-serve over loopback HTTP:
//   - bounding-box queries (GET .../annotations?bbox=...) from one keep-alive client: p50 / p99,
//   - durable creates (POST, point annotations, 201 only after the commit) from C concurrent
//     keep-alive clients: creates per second.
// The store is bulk-loaded through the store code itself (create_annotations: the rows a create
// writes, 5,000 per transaction), with annotations validated by the same read_annotation the API
// uses: small polygons around random points of the leaf tiles' triangles.
// It is kept as WORK/annotations-N.db and copied for each run, so runs start from the same N.
//   tessera_annotation_bench --serve EXE --tilesets DIR --tileset NAME --work DIR
//                            [--annotations N] [--queries Q] [--clients C] [--seconds S]
#include "tessera/server/annotation.hpp"
#include "tessera/server/annotation_store.hpp"
#include "tessera/server/database.hpp"
#include "tessera/server/surface_measure.hpp"
#include "tessera/server/vocabulary.hpp"

#include <boost/asio/connect.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <nlohmann/json.hpp>

#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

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

namespace fs = std::filesystem;
namespace beast = boost::beast;
namespace http = beast::http;
namespace net = boost::asio;
using tcp = net::ip::tcp;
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
                        std::snprintf(id, sizeof id, "bench%011zu", i);
                        rec.id = id;
                        rec.creator = a.author = "bench";
                        rec.created = rec.modified = "2024-05-01T00:00:00.000Z";
                        auto snap = present_annotation(rec, "");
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
    std::printf("bulk load: %zu annotations in %.1f s (store code, 5,000 per transaction; %zu leaf triangles)\n", n,
                std::chrono::duration<double>(Clock::now() - start).count(), surface.indices.size() / 3);
}

class Server {
public:
    explicit Server(const std::vector<std::string>& args) {
        int fds[2];
        if (pipe(fds) != 0) throw std::runtime_error("pipe");
        pid_ = fork();
        if (pid_ == 0) {
            dup2(fds[1], STDOUT_FILENO);
            close(fds[0]);
            close(fds[1]);
            std::vector<char*> argv;
            auto copy = args;
            for (auto& a : copy) argv.push_back(a.data());
            argv.push_back(nullptr);
            execv(argv[0], argv.data());
            _exit(127);
        }
        close(fds[1]);
        std::string line;
        while (line.find('\n') == std::string::npos) {
            pollfd p{fds[0], POLLIN, 0};
            if (poll(&p, 1, 60000) <= 0) break;
            char buf[256];
            const auto got = read(fds[0], buf, sizeof buf);
            if (got <= 0) break;
            line.append(buf, static_cast<std::size_t>(got));
        }
        close(fds[0]);
        const auto colon = line.rfind(':');
        if (line.find("listening") == std::string::npos || colon == std::string::npos)
            throw std::runtime_error("tessera-serve did not start: " + line);
        port = static_cast<unsigned short>(std::stoi(line.substr(colon + 1)));
    }
    ~Server() {
        kill(pid_, SIGTERM);
        int status = 0;
        waitpid(pid_, &status, 0);
    }
    unsigned short port = 0;

private:
    pid_t pid_ = -1;
};

class Client {
public:
    explicit Client(unsigned short port) : socket_(ioc_) {
        socket_.connect({net::ip::make_address("127.0.0.1"), port});
        socket_.set_option(tcp::no_delay(true));
    }
    unsigned send(http::verb method, const std::string& target, const std::string& body = {}) {
        http::request<http::string_body> req{method, target, 11};
        req.set(http::field::host, "127.0.0.1");
        if (!body.empty()) {
            req.set(http::field::authorization, std::string("Bearer ") + kToken);
            req.set(http::field::content_type, "application/ld+json");
            req.body() = body;
            req.prepare_payload();
        }
        http::write(socket_, req);
        http::response_parser<http::string_body> parser;
        parser.body_limit(64 * 1024 * 1024);
        http::read(socket_, buffer_, parser);
        last_body = parser.get().body();
        return parser.get().result_int();
    }
    std::string last_body;

private:
    net::io_context ioc_;
    tcp::socket socket_;
    beast::flat_buffer buffer_;
};

double percentile(std::vector<double> v, double p) {
    std::sort(v.begin(), v.end());
    return v[std::min(v.size() - 1, static_cast<std::size_t>(p * static_cast<double>(v.size())))];
}

}  // namespace

int main(int argc, char** argv) {
    std::map<std::string, std::string> opt{{"annotations", "1000000"}, {"queries", "2000"}, {"clients", "16"},
                                           {"seconds", "10"}, {"tileset", "cave"}};
    for (int i = 1; i + 1 < argc; i += 2) opt[std::string(argv[i]).substr(2)] = argv[i + 1];
    for (const char* key : {"serve", "tilesets", "work"})
        if (!opt.count(key)) {
            std::fprintf(stderr, "usage: %s --serve EXE --tilesets DIR --work DIR [--tileset NAME] [--annotations N] "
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
        {
            std::ofstream tokens(work / "tokens.json");
            tokens << json::array({{{"token", kToken}, {"user", "bench"}, {"role", "surveyor"}}}).dump();
        }
        Server server({opt["serve"], "--tilesets", tilesets.string(), "--db", db.string(), "--port", "0", "--quiet",
                       "--tokens", (work / "tokens.json").string()});
        const std::string container = "/api/tilesets/" + tileset + "/annotations";

        // Query boxes: cubes of 0.2-1 m (a stretch of wall a conservator looks at) around random
        // points of the surface, so that every query finds annotations.
        const auto surface = load_leaf_surface(tileset_json, {{-1e9, -1e9, -1e9}, {1e9, 1e9, 1e9}}, 0);
        SurfaceSampler sampler(surface);
        std::mt19937_64 rng(7);
        Client reader(server.port);
        std::vector<double> ms;
        std::vector<Box3> boxes;
        std::size_t matched = 0;
        for (int q = -queries / 10; q < queries; ++q) {  // the first tenth warms the caches, unmeasured
            Point p, u, v;
            sampler.sample(rng, p, u, v);
            const double h = std::uniform_real_distribution<double>(0.1, 0.5)(rng);
            const std::string target = container + "?bbox=" + fmt(p.x - h) + "," + fmt(p.y - h) + "," + fmt(p.z - h) + "," +
                                       fmt(p.x + h) + "," + fmt(p.y + h) + "," + fmt(p.z + h);
            const auto t0 = Clock::now();
            const auto status = reader.send(http::verb::get, target);
            const auto dt = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
            if (status != 200) throw std::runtime_error("bbox query answered " + std::to_string(status) + ": " + reader.last_body);
            if (q < 0) continue;
            ms.push_back(dt);
            boxes.push_back({{p.x - h, p.y - h, p.z - h}, {p.x + h, p.y + h, p.z + h}});
            matched += json::parse(reader.last_body)["partOf"]["total"].get<std::size_t>();
        }
        const auto total = json::parse((reader.send(http::verb::get, container + "?limit=1"), reader.last_body))["partOf"]["total"].get<std::size_t>();
        std::printf("store: %zu annotations\n", total);
        std::printf("bbox query (1 client, %d queries, cubes 0.2-1 m, first page of 100): p50 %.2f ms, p99 %.2f ms, "
                    "max %.2f ms, mean matches %.0f\n",
                    queries, percentile(ms, 0.5), percentile(ms, 0.99), percentile(ms, 1.0),
                    static_cast<double>(matched) / queries);

        // The same boxes straight through the store (no HTTP, no JSON): what SQLite itself costs.
        {
            Database direct(db);
            auto store = make_sqlite_annotation_store(direct);
            std::vector<double> store_ms;
            for (const auto& box : boxes) {
                AnnotationFilter f;
                f.tileset = tileset;
                f.bbox = box;
                std::size_t found = 0;
                const auto t0 = Clock::now();
                store->find(f, 0, 100, &found);
                store_ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
            }
            std::printf("bbox query in the store alone (find: count + first 100 rows): p50 %.2f ms, p99 %.2f ms\n",
                        percentile(store_ms, 0.5), percentile(store_ms, 0.99));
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
                Client client(server.port);
                for (int i = 0; !stop; ++i) {
                    Point p, u, v;
                    ws.sample(wrng, p, u, v);
                    json a{{"type", "Annotation"},
                           {"motivation", "assessing"},
                           {"body", json::array({{{"type", "SpecificResource"}, {"purpose", "classifying"}, {"source", kConcepts[i % 5]}}})},
                           {"target", {{"selector", {{"type", "PointSelector"}, {"x", p.x}, {"y", p.y}, {"z", p.z}}},
                                       {"state", {{"type", "TimeState"}, {"campaign", "bench-creates"}}}}}};
                    if (client.send(http::verb::post, container, a.dump()) == 201) ++created;
                    else ++failed;
                }
            });
        std::this_thread::sleep_for(std::chrono::duration<double>(seconds));
        stop = true;
        for (auto& t : writers) t.join();
        const double elapsed = std::chrono::duration<double>(Clock::now() - t0).count();
        const auto stored = json::parse((reader.send(http::verb::get, container + "?campaign=bench-creates&limit=1"), reader.last_body))["partOf"]["total"].get<std::size_t>();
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
