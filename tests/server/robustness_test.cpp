// tessera-serve under pressure, over real HTTP on loopback: rate limits per token (429 and
// Retry-After), the request timeout against slow clients, group-committed writes racing on one
// annotation, and graceful shutdown in the middle of a burst of writes.
#include "test_database.hpp"

#include <nlohmann/json.hpp>
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <mutex>
#include <thread>

namespace {

using namespace tessera::test;
using nlohmann::json;
using Headers = std::vector<std::pair<std::string, std::string>>;
using Clock = std::chrono::steady_clock;

const Headers kEditor{{"Authorization", "Bearer editor-secret"}, {"Content-Type", "application/ld+json"}};
const Headers kEditor2{{"Authorization", "Bearer editor2-secret"}, {"Content-Type", "application/ld+json"}};

std::string crack(double x, double y, const std::string& campaign) {
    return json{{"type", "Annotation"},
                {"motivation", "assessing"},
                {"body", json::array({{{"type", "SpecificResource"}, {"purpose", "classifying"}, {"source", "iscs:crack"}}})},
                {"target", {{"selector", {{"type", "PointSelector"}, {"x", x}, {"y", y}, {"z", 0}}},
                            {"state", {{"type", "TimeState"}, {"campaign", campaign}}}}}}
        .dump();
}

class Robust : public ::testing::Test {
protected:
    static void SetUpTestSuite() {
        dir_ = fs::temp_directory_path() / ("tessera-robust-test-" + std::to_string(getpid()));
        fs::remove_all(dir_);
        write_file(dir_ / "tilesets/wall/tileset.json", R"({"asset": {"version": "1.1"}, "geometricError": 1, "root": {}})");
        write_file(dir_ / "tokens.json", json{{{"token", "editor-secret"}, {"user", "alice"}, {"role", "surveyor"}},
                                              {{"token", "editor2-secret"}, {"user", "chen"}, {"role", "reviewer"}}}
                                             .dump());
    }
    static void TearDownTestSuite() { fs::remove_all(dir_); }

    static std::vector<std::string> args(const std::string& db, const std::vector<std::string>& extra = {}) {
        return server_args(dir_, db, extra);
    }

    static inline fs::path dir_;
};

TEST_F(Robust, RateLimitsPerTokenAnswer429WithRetryAfter) {
    ServerProcess server(args("rate.db", {"--rate-read", "5", "--rate-write", "2"}));
    ASSERT_NE(server.port(), 0) << server.line();
    Connection c(server.port());
    // Sends until refused: at least the burst goes through first. (The bucket refills at the rate
    // per second meanwhile, so on a slow machine a request or two more may pass.)
    auto until_refused = [&](auto send, int burst) {
        for (int passed = 0; passed < 100; ++passed) {
            auto r = send(passed);
            if (r.result_int() == 429) {
                EXPECT_GE(passed, burst);
                return r;
            }
            EXPECT_LT(r.result_int(), 300) << r.body();
        }
        ADD_FAILURE() << "never refused";
        return Reply{};
    };
    // Reads: a burst of 5 goes through, then they are refused; writes have their own bucket.
    auto refused = until_refused([&](int) { return c.send(http::verb::get, "/api/tilesets/wall/annotations", kEditor); }, 5);
    EXPECT_GE(std::stoi(header(refused, http::field::retry_after)), 1);
    EXPECT_EQ(json::parse(refused.body())["status"], 429);
    int written = 0;
    auto refused_write = until_refused(
        [&](int i) {
            auto r = c.send(http::verb::post, "/api/tilesets/wall/annotations", kEditor, crack(i, 0, "r"));
            written += r.result_int() == 201;
            return r;
        },
        2);
    // Another token has buckets of its own; anonymous clients are keyed by address; tiles are not limited.
    EXPECT_EQ(c.send(http::verb::get, "/api/tilesets/wall/annotations", kEditor2).result_int(), 200);
    EXPECT_EQ(c.send(http::verb::post, "/api/tilesets/wall/annotations", kEditor2, crack(50, 0, "r")).result_int(), 201);
    until_refused([&](int) { return c.send(http::verb::get, "/api/tilesets/wall/annotations"); }, 5);
    for (int i = 0; i < 20; ++i) EXPECT_EQ(c.send(http::verb::get, "/tilesets/wall/tileset.json").result_int(), 200);
    // The refused write was not stored; after Retry-After the bucket has refilled.
    std::this_thread::sleep_for(std::chrono::seconds(std::stoi(header(refused_write, http::field::retry_after))));
    EXPECT_EQ(c.send(http::verb::post, "/api/tilesets/wall/annotations", kEditor, crack(60, 0, "r")).result_int(), 201);
    std::this_thread::sleep_for(std::chrono::seconds(1));
    auto page = json::parse(c.send(http::verb::get, "/api/tilesets/wall/annotations?campaign=r", kEditor2).body());
    EXPECT_EQ(page["partOf"]["total"], written + 2);
}

TEST_F(Robust, SlowClientIsCutAtTheRequestTimeout) {
    ServerProcess server(args("slow.db", {"--request-timeout", "1"}));
    ASSERT_NE(server.port(), 0) << server.line();
    Connection slow(server.port());
    slow.write_only("GET /api/health HTTP/1.1\r\nHost: x\r\n");
    // Slow loris: one header line every 200 ms keeps the connection busy but never finishes.
    const auto start = Clock::now();
    std::atomic<bool> cut{false};
    std::thread reader([&] {
        slow.raw("");  // returns when the server closes the connection
        cut = true;
    });
    for (int i = 0; i < 25 && !cut; ++i) {
        std::this_thread::sleep_for(std::chrono::milliseconds(200));
        try {
            slow.write_only("X-Slow-" + std::to_string(i) + ": y\r\n");
        } catch (const std::exception&) {
            break;
        }
    }
    reader.join();
    const double seconds = std::chrono::duration<double>(Clock::now() - start).count();
    EXPECT_TRUE(cut);
    EXPECT_GE(seconds, 0.8);
    EXPECT_LT(seconds, 3.0);
    // Others were served meanwhile and still are.
    EXPECT_EQ(get(server.port(), "/api/health").result_int(), 200);
}

TEST_F(Robust, RacingEditsOfOneAnnotationHaveOneWinnerAndAnExactLog) {
    ServerProcess server(args("race.db"));
    ASSERT_NE(server.port(), 0) << server.line();
    auto created = Connection(server.port()).send(http::verb::post, "/api/tilesets/wall/annotations", kEditor, crack(0, 0, "race"));
    ASSERT_EQ(created.result_int(), 201);
    const auto location = header(created, http::field::location);
    const auto etag = header(created, http::field::etag);
    // 16 edits from the same version at once: group commit may put them in one transaction, and
    // still exactly one may win.
    constexpr int kClients = 16;
    std::vector<std::unique_ptr<Connection>> connections;
    for (int i = 0; i < kClients; ++i) connections.push_back(std::make_unique<Connection>(server.port()));
    std::atomic<int> ok{0}, stale{0}, other{0};
    std::atomic<bool> go{false};
    std::vector<std::thread> threads;
    for (int i = 0; i < kClients; ++i)
        threads.emplace_back([&, i] {
            while (!go) std::this_thread::yield();
            auto h = kEditor;
            h.emplace_back("If-Match", etag);
            const auto r = connections[i]->send(http::verb::patch, location, h,
                                                json{{"target", {{"state", {{"campaign", "race-" + std::to_string(i)}}}}}}.dump());
            (r.result_int() == 200 ? ok : r.result_int() == 412 ? stale : other)++;
        });
    go = true;
    for (auto& t : threads) t.join();
    EXPECT_EQ(ok, 1);
    EXPECT_EQ(stale, kClients - 1);
    EXPECT_EQ(other, 0);
    auto log = json::parse(get(server.port(), location + "/revisions").body());
    ASSERT_EQ(log["total"], 2);
    EXPECT_EQ(log["items"][1]["revision"], 2);
    EXPECT_EQ(log["items"][1]["action"], "update");
}

TEST_F(Robust, SigtermDuringAWriteBurstAnswersInFlightWritesAndExitsZero) {
    auto server = std::make_unique<ServerProcess>(args("shutdown.db"));
    ASSERT_NE(server->port(), 0) << server->line();
    const auto p = server->port();
    std::mutex mutex;
    std::vector<std::string> acknowledged;
    std::atomic<int> closing_answers{0}, other_status{0};
    std::vector<std::thread> clients;
    for (int c = 0; c < 16; ++c)
        clients.emplace_back([&, c] {
            try {
                Connection connection(p);
                for (int i = 0;; ++i) {
                    auto r = connection.send(http::verb::post, "/api/tilesets/wall/annotations", kEditor, crack(c, i, "burst"));
                    if (r.result_int() != 201) {
                        ++other_status;
                        return;
                    }
                    {
                        std::lock_guard lock(mutex);
                        acknowledged.push_back(header(r, http::field::location));
                    }
                    // A server that stops says so on its last answer; a client then stops too.
                    if (!r.keep_alive()) {
                        ++closing_answers;
                        return;
                    }
                }
            } catch (const std::exception&) {
                // The connection was closed before this request was read: allowed, no answer owed.
            }
        });
    while (true) {
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
        std::lock_guard lock(mutex);
        if (acknowledged.size() >= 100) break;
    }
    const auto t0 = Clock::now();
    EXPECT_EQ(server->stop(), 0);  // SIGTERM, then the exit status
    EXPECT_LT(std::chrono::duration<double>(Clock::now() - t0).count(), 5.0);
    for (auto& t : clients) t.join();
    EXPECT_GT(closing_answers, 0) << "no write was in flight at SIGTERM, or in-flight writes were dropped";
    EXPECT_EQ(other_status, 0);
    server.reset();
    ServerProcess restarted(args("shutdown.db"));
    ASSERT_NE(restarted.port(), 0) << restarted.line();
    Connection check(restarted.port());
    for (const auto& location : acknowledged) EXPECT_EQ(check.send(http::verb::get, location).result_int(), 200) << location;
    auto page = json::parse(check.send(http::verb::get, "/api/tilesets/wall/annotations?campaign=burst&limit=1").body());
    EXPECT_EQ(page["partOf"]["total"].get<std::size_t>(), acknowledged.size());
}

TEST_F(Robust, BadLimitOptionsAreRefused) {
    ServerProcess server(args("bad.db", {"--request-timeout", "0"}));
    EXPECT_EQ(server.port(), 0);
    EXPECT_EQ(server.stop(), 2);
}

}  // namespace
