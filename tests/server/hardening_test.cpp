// Hostile requests over real sockets against tessera-serve: bytes that are not UTF-8, JSON nested
// past any use, framing that could smuggle a request, Host values that would leak into ids, and
// clients that try to hold memory (connections, bodies, random tokens). Each must get a 4xx or
// 503 that names the problem, and the server must go on answering.
#include "test_database.hpp"

#include <nlohmann/json.hpp>
#include <gtest/gtest.h>

#include <random>

namespace {

using namespace tessera::test;
using nlohmann::json;
using Headers = std::vector<std::pair<std::string, std::string>>;

const Headers kSurveyor{{"Authorization", "Bearer surveyor-secret"}, {"Content-Type", "application/ld+json"}};

json point_annotation(double x) {
    return {{"type", "Annotation"},
            {"body", json::array({{{"purpose", "classifying"}, {"source", "iscs:crack"}}})},
            {"target", {{"selector", {{"type", "PointSelector"}, {"x", x}, {"y", 0}, {"z", 0}}},
                        {"state", {{"type", "TimeState"}, {"campaign", "2024"}}}}}};
}

// The status of the first answer in raw bytes from the server (0 if there is none).
int first_status(const std::string& raw) {
    return raw.starts_with("HTTP/1.") && raw.size() >= 12 ? std::stoi(raw.substr(9, 3)) : 0;
}

std::size_t answers(const std::string& raw) {
    std::size_t n = 0;
    for (auto pos = raw.find("HTTP/1.1 "); pos != std::string::npos; pos = raw.find("HTTP/1.1 ", pos + 1)) ++n;
    return n;
}

class Hardening : public ::testing::Test {
protected:
    static void SetUpTestSuite() {
        dir_ = fs::temp_directory_path() / ("tessera-hardening-test-" + std::to_string(getpid()));
        fs::remove_all(dir_);
        write_file(dir_ / "tilesets/wall/tileset.json", R"({"asset": {"version": "1.1"}, "geometricError": 1, "root": {}})");
        write_file(dir_ / "tokens.json", R"([{"token": "surveyor-secret", "user": "alice", "role": "surveyor"}])");
    }
    static void TearDownTestSuite() { fs::remove_all(dir_); }

    static std::vector<std::string> args(const std::string& db, const std::vector<std::string>& extra = {}) {
        return server_args(dir_, db, extra);
    }

    static inline fs::path dir_;
};

TEST_F(Hardening, BytesThatAreNotUtf8AreA400NamingWhereAndTheServerLives) {
    ServerProcess server(args("utf8.db", {"--public-read", "false"}));
    ASSERT_NE(server.port(), 0) << server.line();
    auto expect_400 = [&](const std::string& raw, const std::string& named) {
        const auto reply = Connection(server.port()).raw(raw);
        EXPECT_EQ(first_status(reply), 400) << raw << "\n" << reply;
        EXPECT_NE(reply.find(named), std::string::npos) << reply;
        EXPECT_EQ(get(server.port(), "/api/health").result_int(), 200) << "after " << raw;
    };
    const std::string auth = "Authorization: Bearer surveyor-secret\r\n";
    expect_400("GET /api/tilesets/wall/annotations?concept=%ff HTTP/1.1\r\nHost: x\r\nConnection: close\r\n" + auth + "\r\n", "query parameter concept");
    expect_400("GET /api/tilesets/wall/annotations?%ff=1 HTTP/1.1\r\nHost: x\r\nConnection: close\r\n" + auth + "\r\n", "query parameter name");
    expect_400("GET /api/annotations/%ff HTTP/1.1\r\nHost: x\r\nConnection: close\r\n" + auth + "\r\n", "path is not valid UTF-8");
    // Raw bytes in the path, with no token: refused before any route or token check.
    expect_400("GET /api/\xff HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n", "path is not valid UTF-8");
    expect_400("GET /api/tilesets/\xff\xfe/annotations HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n", "path is not valid UTF-8");
    const std::string body = "{\"type\": \"Annotation\", \"x\": \"\xff\"}";
    expect_400("POST /api/tilesets/wall/annotations HTTP/1.1\r\nHost: x\r\nConnection: close\r\n" + auth + "Content-Length: " + std::to_string(body.size()) +
                   "\r\n\r\n" + body,
               "malformed JSON");
    // Well-formed UTF-8 in a parameter is fine (an unknown concept, said so).
    const auto reply = get(server.port(), "/api/tilesets/wall/annotations?concept=%E8%A3%82", {{"Authorization", "Bearer surveyor-secret"}});
    EXPECT_EQ(reply.result_int(), 400);
    EXPECT_NE(reply.body().find("unknown concept"), std::string::npos) << reply.body();
}

TEST_F(Hardening, JsonNestedPastTheDepthLimitIsA400) {
    ServerProcess server(args("depth.db"));
    ASSERT_NE(server.port(), 0) << server.line();
    auto nested = [](std::size_t depth) {
        auto doc = point_annotation(1).dump();
        doc.pop_back();
        return doc + ",\"extra\":" + std::string(depth, '[') + std::string(depth, ']') + "}";
    };
    // 59,000 arrays deep: 118 KB, well under the body limit.
    auto deep = Connection(server.port()).send(http::verb::post, "/api/tilesets/wall/annotations", kSurveyor, nested(59'000));
    EXPECT_EQ(deep.result_int(), 400);
    EXPECT_NE(deep.body().find("nested deeper than"), std::string::npos) << deep.body();
    // A document of ordinary depth goes in.
    EXPECT_EQ(Connection(server.port()).send(http::verb::post, "/api/tilesets/wall/annotations", kSurveyor, nested(40)).result_int(), 201);
    EXPECT_EQ(get(server.port(), "/api/health").result_int(), 200);
}

TEST_F(Hardening, TransferEncodingOtherThanChunkedIsA400AndClosesTheConnection) {
    ServerProcess server(args("te.db"));
    ASSERT_NE(server.port(), 0) << server.line();
    // Read as bodiless, these bytes would be a second request (smuggled past a proxy that framed
    // the body by its Transfer-Encoding).
    const std::string smuggled = "GET /api/me HTTP/1.1\r\nHost: x\r\n\r\n";
    const auto reply = Connection(server.port()).raw("POST /api/tilesets/wall/annotations HTTP/1.1\r\nHost: x\r\n"
                                                     "Authorization: Bearer surveyor-secret\r\nTransfer-Encoding: gzip\r\n\r\n" + smuggled);
    EXPECT_EQ(first_status(reply), 400) << reply;
    EXPECT_EQ(answers(reply), 1u) << reply;
    EXPECT_NE(reply.find("Transfer-Encoding"), std::string::npos) << reply;
    // Chunked still works.
    const auto body = point_annotation(2).dump();
    char size[16];
    std::snprintf(size, sizeof size, "%zx", body.size());
    const auto chunked = Connection(server.port()).raw("POST /api/tilesets/wall/annotations HTTP/1.1\r\nHost: x\r\nConnection: close\r\n"
                                                       "Authorization: Bearer surveyor-secret\r\nTransfer-Encoding: chunked\r\n\r\n" +
                                                       std::string(size) + "\r\n" + body + "\r\n0\r\n\r\n");
    EXPECT_EQ(first_status(chunked), 201) << chunked;
}

TEST_F(Hardening, Http11WithoutHostIsA400) {
    ServerProcess server(args("host.db"));
    ASSERT_NE(server.port(), 0) << server.line();
    EXPECT_EQ(first_status(Connection(server.port()).raw("GET /api/health HTTP/1.1\r\nConnection: close\r\n\r\n")), 400);
    EXPECT_EQ(first_status(Connection(server.port()).raw("GET /api/health HTTP/1.1\r\nHost: a\r\nHost: b\r\nConnection: close\r\n\r\n")), 400);
    EXPECT_EQ(first_status(Connection(server.port()).raw("GET /api/health HTTP/1.0\r\n\r\n")), 200);
}

TEST_F(Hardening, HostIsValidatedBeforeItIsCopiedIntoIds) {
    ServerProcess server(args("ids.db"));
    ASSERT_NE(server.port(), 0) << server.line();
    const auto created = Connection(server.port()).send(http::verb::post, "/api/tilesets/wall/annotations", kSurveyor, point_annotation(3).dump());
    ASSERT_EQ(created.result_int(), 201) << created.body();
    const auto location = header(created, http::field::location);
    for (const std::string host : {"evil\"}, {\"x", "a b", "\xff", "x/y", "[::1", "x:80:80"}) {
        const auto reply = Connection(server.port()).raw("GET " + location + " HTTP/1.1\r\nHost: " + host + "\r\nConnection: close\r\n\r\n");
        EXPECT_EQ(first_status(reply), 400) << host << "\n" << reply;
        EXPECT_NE(reply.find("Host header"), std::string::npos) << reply;
    }
    for (const std::string host : {"atlas.example.org", "127.0.0.1:8080", "[::1]:8080"}) {
        const auto reply = get(server.port(), location, {{"Host", host}});
        EXPECT_EQ(reply.result_int(), 200) << host;
        EXPECT_EQ(json::parse(reply.body())["id"], "http://" + host + location);
    }
    EXPECT_EQ(get(server.port(), "/api/health").result_int(), 200);
}

TEST_F(Hardening, PublicUrlIsWhatIdsStartWith) {
    ServerProcess server(args("public.db", {"--public-url", "https://atlas.example.org/site/"}));
    ASSERT_NE(server.port(), 0) << server.line();
    const auto created = Connection(server.port()).send(http::verb::post, "/api/tilesets/wall/annotations", kSurveyor, point_annotation(4).dump());
    ASSERT_EQ(created.result_int(), 201) << created.body();
    const auto location = header(created, http::field::location);
    const auto reply = get(server.port(), location, {{"Host", "anything.invalid"}});
    EXPECT_EQ(json::parse(reply.body())["id"], "https://atlas.example.org/site" + location);
    const auto page = get(server.port(), "/api/tilesets/wall/annotations", {{"Host", "anything.invalid"}});
    EXPECT_EQ(header(page, http::field::content_location).rfind("https://atlas.example.org/site/api/tilesets/wall/annotations", 0), 0u)
        << header(page, http::field::content_location);
    ServerProcess refused(args("public2.db", {"--public-url", "ftp://x\"y"}));
    EXPECT_EQ(refused.port(), 0);
    EXPECT_EQ(refused.stop(), 2);
}

TEST_F(Hardening, IfMatchComparesStrongly) {
    ServerProcess server(args("ifmatch.db"));
    ASSERT_NE(server.port(), 0) << server.line();
    const auto created = Connection(server.port()).send(http::verb::post, "/api/tilesets/wall/annotations", kSurveyor, point_annotation(5).dump());
    ASSERT_EQ(created.result_int(), 201);
    const auto location = header(created, http::field::location);
    const auto etag = header(created, http::field::etag);
    const std::string patch = R"({"target": {"state": {"campaign": "2025"}}})";
    auto with = [&](const std::string& if_match) {
        auto h = kSurveyor;
        h.emplace_back("If-Match", if_match);
        return Connection(server.port()).send(http::verb::patch, location, h, patch).result_int();
    };
    EXPECT_EQ(with("W/" + etag), 412);  // RFC 9110 13.1.1: a weak tag never matches in If-Match
    EXPECT_EQ(with("\"other\", " + etag), 200);
}

TEST_F(Hardening, UnknownTokensShareTheirAddressRateBucket) {
    ServerProcess server(args("tokens.db", {"--rate-read", "5"}));
    ASSERT_NE(server.port(), 0) << server.line();
    Connection c(server.port());
    std::mt19937_64 rng(7);
    int refused = 0;
    for (int i = 0; i < 30; ++i) {
        const auto r = c.send(http::verb::get, "/api/tilesets/wall/annotations", {{"Authorization", "Bearer random-" + std::to_string(rng())}});
        refused += r.result_int() == 429;
        EXPECT_TRUE(r.result_int() == 401 || r.result_int() == 429) << r.result_int();
    }
    // A burst of 5 and about 5 a second: most of the 30 are refused, as for one anonymous client.
    EXPECT_GE(refused, 15);
    // A known token still has a bucket of its own.
    EXPECT_EQ(c.send(http::verb::get, "/api/tilesets/wall/annotations", {{"Authorization", "Bearer surveyor-secret"}}).result_int(), 200);
}

TEST_F(Hardening, ConnectionsPastTheCapAreRefusedWith503) {
    ServerProcess server(args("connections.db", {"--max-connections", "4"}));
    ASSERT_NE(server.port(), 0) << server.line();
    std::vector<std::unique_ptr<Connection>> open;
    for (int i = 0; i < 4; ++i) {
        open.push_back(std::make_unique<Connection>(server.port()));
        EXPECT_EQ(open.back()->send(http::verb::get, "/api/health").result_int(), 200);  // accepted and served
    }
    const auto refused = Connection(server.port()).raw("");
    EXPECT_EQ(first_status(refused), 503) << refused;
    EXPECT_NE(refused.find("--max-connections"), std::string::npos) << refused;
    open.pop_back();  // one goes: a new one is served
    for (int attempt = 0;; ++attempt) {
        Connection next(server.port());
        const auto reply = next.raw("GET /api/health HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n");
        if (first_status(reply) == 200) break;
        ASSERT_LT(attempt, 50) << reply;
        std::this_thread::sleep_for(std::chrono::milliseconds(20));  // the server has yet to see the close
    }
    for (auto& c : open) EXPECT_EQ(c->send(http::verb::get, "/api/health").result_int(), 200);
}

TEST_F(Hardening, BodiesPastTheMemoryBudgetAreRefusedWith503) {
    ServerProcess server(args("bodies.db", {"--max-body-memory", "2"}));
    ASSERT_NE(server.port(), 0) << server.line();
    // Two uploads of 1,000,000 bytes in progress hold the 2 MiB; a third is refused at its header.
    const std::string head = "POST /api/tilesets/wall/annotations HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer surveyor-secret\r\n"
                             "Connection: close\r\nContent-Length: 1000000\r\n\r\n";
    Connection first(server.port()), second(server.port());
    first.write_only(head + std::string(1000, ' '));
    second.write_only(head + std::string(1000, ' '));
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    const auto refused = Connection(server.port()).raw(head);
    EXPECT_EQ(first_status(refused), 503) << refused;
    EXPECT_NE(refused.find("--max-body-memory"), std::string::npos) << refused;
    // Small requests need no budget; once an upload ends its bytes are free again.
    EXPECT_EQ(get(server.port(), "/api/health").result_int(), 200);
    const auto done = first.raw(std::string(999'000, ' '));
    EXPECT_EQ(first_status(done), 400) << done.substr(0, 200);  // blanks are no annotation
    const auto body = point_annotation(6).dump();
    EXPECT_EQ(Connection(server.port()).send(http::verb::post, "/api/tilesets/wall/annotations", kSurveyor, body).result_int(), 201);
}

}  // namespace
