// The work one request may do, over real HTTP on a vault of 100,000 triangles in four Draco glb
// leaves: a line zigzagging across the whole site and a line of 99,999 points are answered within
// seconds (measured, or 413 when past a limit); a read after the tileset changed does not measure
// again in the request; and --work-timeout cuts a request that works longer with a 503.
#include "test_database.hpp"

#include "tessera/glb_writer.hpp"

#include <nlohmann/json.hpp>
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <numbers>
#include <thread>

namespace {

using namespace tessera::test;
using nlohmann::json;
using Clock = std::chrono::steady_clock;
constexpr double kRadius = 3, kLength = 6;

// A half cylinder around the x axis (x in [0, 6], angle 0..pi from +y over +z), in four leaves
// along x, each 100 columns by 125 rows of quads; `bulge` scales the radius (a rebuilt tileset).
void write_vault(const fs::path& dir, double bulge = 1) {
    const int leaves = 4, columns = 100, rows = 125;
    const double r = kRadius * bulge;
    json children = json::array();
    for (int leaf = 0; leaf < leaves; ++leaf) {
        tessera::TileContent content;
        const double x0 = kLength * leaf / leaves, x1 = kLength * (leaf + 1) / leaves;
        for (int i = 0; i <= columns; ++i)
            for (int j = 0; j <= rows; ++j) {
                const double x = x0 + (x1 - x0) * i / columns, t = std::numbers::pi * j / rows;
                content.positions.insert(content.positions.end(),
                                         {static_cast<float>(x), static_cast<float>(r * std::cos(t)), static_cast<float>(r * std::sin(t))});
            }
        for (int i = 0; i < columns; ++i)
            for (int j = 0; j < rows; ++j) {
                const auto a = static_cast<std::uint32_t>(i * (rows + 1) + j), b = a + static_cast<std::uint32_t>(rows + 1);
                content.indices.insert(content.indices.end(), {a, b, a + 1, a + 1, b, b + 1});
            }
        const auto glb = tessera::write_glb(content);
        const std::string name = "tiles/" + std::to_string(leaf) + ".glb";
        write_file(dir / name, std::string(glb.begin(), glb.end()));
        children.push_back({{"boundingVolume", {{"box", {(x0 + x1) / 2, 0, r / 2, (x1 - x0) / 2, 0, 0, 0, r, 0, 0, 0, r / 2}}}},
                            {"geometricError", 0.0}, {"content", {{"uri", name}}}});
    }
    const json tileset{{"asset", {{"version", "1.1"}}}, {"geometricError", 1.0},
                       {"root", {{"boundingVolume", {{"box", {kLength / 2, 0, r / 2, kLength / 2, 0, 0, 0, r, 0, 0, 0, r / 2}}}},
                                 {"geometricError", 0.5}, {"refine", "REPLACE"}, {"children", children}}}};
    write_file(dir / "tileset.json", tileset.dump());
}

std::string line_annotation(const std::string& wkt) {
    return json{{"body", json::array({{{"purpose", "classifying"}, {"source", "wwt0001:liexi"}}})},
                {"target", {{"selector", {{"type", "WktSelector"}, {"value", wkt}}}, {"state", {{"type", "TimeState"}, {"campaign", "2024"}}}}}}
        .dump();
}

// From one foot of the vault to the other and back, `points` times, advancing along x.
std::string zigzag(int points) {
    std::string w = "LINESTRING Z (";
    const double t = 0.2;
    for (int i = 0; i < points; ++i) {
        const double side = i % 2 ? std::cos(std::numbers::pi - t) : std::cos(t);
        char buf[96];
        std::snprintf(buf, sizeof buf, "%s%.4f %.4f %.4f", i ? ", " : "", 0.1 + 5.8 * i / (points - 1), kRadius * side, kRadius * std::sin(t));
        w += buf;
    }
    return w + ")";
}

class MeasureLimits : public ::testing::Test {
protected:
    void SetUp() override {
        dir_ = fs::temp_directory_path() / ("tessera-measure-limits-test-" + std::to_string(getpid()));
        fs::remove_all(dir_);
        write_vault(dir_ / "tilesets/vault");
        write_file(dir_ / "tokens.json", R"([{"token": "s", "user": "li", "role": "surveyor"}, {"token": "a", "user": "root", "role": "admin"}])");
    }
    void TearDown() override { fs::remove_all(dir_); }
    std::vector<std::string> args(const std::string& db, const std::vector<std::string>& extra = {}) const {
        return server_args(dir_, db, extra);
    }
    // The reply and the seconds it took.
    static std::pair<Reply, double> timed(unsigned short port, http::verb verb, const std::string& target, const std::string& token,
                                          const std::optional<std::string>& body = std::nullopt) {
        std::vector<std::pair<std::string, std::string>> h;
        if (!token.empty()) h.emplace_back("Authorization", "Bearer " + token);
        const auto start = Clock::now();
        auto reply = Connection(port).send(verb, target, h, body);
        return {std::move(reply), std::chrono::duration<double>(Clock::now() - start).count()};
    }
    fs::path dir_;
};

TEST_F(MeasureLimits, LineZigzaggingAcrossTheSiteIsAnsweredInSeconds) {
    ServerProcess server(args("zigzag.db"));
    ASSERT_NE(server.port(), 0) << server.line();
    const auto [reply, seconds] = timed(server.port(), http::verb::post, "/api/tilesets/vault/annotations", "s", line_annotation(zigzag(200)));
    std::printf("200-point zigzag across the vault: %d in %.2f s\n", reply.result_int(), seconds);
    EXPECT_LT(seconds, 5.0);
    ASSERT_TRUE(reply.result_int() == 201 || reply.result_int() == 413) << reply.body();
    if (reply.result_int() == 201) EXPECT_EQ(json::parse(reply.body())["measurement"]["method"], "surface-draped-length");
}

TEST_F(MeasureLimits, LineOf99999PointsIsAnsweredInSeconds) {
    ServerProcess server(args("long.db"));
    ASSERT_NE(server.port(), 0) << server.line();
    // Back and forth along the foot of the vault (y = 3, z = 0) in steps of 0.1 m: 900 KB of WKT.
    std::string w = "LINESTRING Z (";
    for (int i = 0; i < 99'999; ++i) {
        const int k = i % 118, step = k < 59 ? k : 118 - k;
        w += (i ? ", " : "") + std::to_string(step / 10) + "." + std::to_string(step % 10) + " 3 0";
    }
    w += ")";
    const auto body = line_annotation(w);
    ASSERT_LT(body.size(), 1024u * 1024u);
    const auto [reply, seconds] = timed(server.port(), http::verb::post, "/api/tilesets/vault/annotations", "s", body);
    std::printf("99,999-point line: %d in %.2f s\n", reply.result_int(), seconds);
    EXPECT_LT(seconds, 5.0);
    ASSERT_TRUE(reply.result_int() == 201 || reply.result_int() == 413) << reply.body().substr(0, 300);
}

TEST_F(MeasureLimits, ReadsAfterTheTilesetChangedDoNotMeasureInTheRequest) {
    ServerProcess server(args("reads.db"));
    ASSERT_NE(server.port(), 0) << server.line();
    // Chords across the vault: each measured once on creation.
    for (int i = 0; i < 10; ++i) {
        const double x = 0.3 + 0.5 * i;
        const auto wkt = "LINESTRING Z (" + std::to_string(x) + " 2.9402 0.596, " + std::to_string(x + 0.2) + " -2.9402 0.596)";
        ASSERT_EQ(Connection(server.port()).send(http::verb::post, "/api/tilesets/vault/annotations", {{"Authorization", "Bearer s"}},
                                                 line_annotation(wkt)).result_int(), 201);
    }
    const auto before = json::parse(get(server.port(), "/api/tilesets/vault/annotations").body())["items"][0]["measurement"]["tilesetVersion"];
    // Rebuilt with 10 % more radius; tileset.json changes, so every line is measured on an old version.
    const auto next = dir_ / "tilesets/vault.partial";
    write_vault(next, 1.1);
    fs::remove_all(dir_ / "tilesets/vault");
    fs::rename(next, dir_ / "tilesets/vault");
    const auto [page, seconds] = timed(server.port(), http::verb::get, "/api/tilesets/vault/annotations", "");
    std::printf("anonymous listing after the tileset changed: %.3f s\n", seconds);
    ASSERT_EQ(page.result_int(), 200);
    EXPECT_LT(seconds, 1.0);
    EXPECT_EQ(json::parse(page.body())["items"][0]["measurement"]["tilesetVersion"], before);  // as stored
    EXPECT_LT(timed(server.port(), http::verb::get, "/api/tilesets/vault/statistics", "").second, 1.0);
    // In the background, each is measured again on the new version.
    for (int attempt = 0;; ++attempt) {
        const auto items = json::parse(get(server.port(), "/api/tilesets/vault/annotations").body())["items"];
        const auto measured = std::count_if(items.begin(), items.end(), [&](const json& a) { return a["measurement"]["tilesetVersion"] != before; });
        if (measured == 10) break;
        ASSERT_LT(attempt, 600) << measured << " of 10 measured again in 60 s";
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
}

TEST_F(MeasureLimits, RequestWorkingPastTheWorkTimeoutIsA503) {
    ServerProcess server(args("timeout.db", {"--work-timeout", "1"}));
    ASSERT_NE(server.port(), 0) << server.line();
    // Enough lines that measuring them all again takes several times the timeout here (the
    // measuring, which is most of each creation, is what recompute does again).
    double spent = 0;
    int made = 0;
    while (spent < 4.0 && made < 2000) {
        const auto [reply, seconds] = timed(server.port(), http::verb::post, "/api/tilesets/vault/annotations", "s", line_annotation(zigzag(40)));
        ASSERT_EQ(reply.result_int(), 201) << reply.body();
        spent += seconds;
        ++made;
    }
    const auto [reply, seconds] = timed(server.port(), http::verb::post, "/api/tilesets/vault/recompute", "a", std::string(R"({"all": true})"));
    std::printf("recompute of %d lines (%.1f s to create) with --work-timeout 1: %d in %.2f s\n", made, spent, reply.result_int(), seconds);
    EXPECT_EQ(reply.result_int(), 503) << reply.body();
    EXPECT_NE(reply.body().find("--work-timeout"), std::string::npos) << reply.body();
    EXPECT_LT(seconds, 3.0);
    EXPECT_EQ(get(server.port(), "/api/health").result_int(), 200);
}

}  // namespace
