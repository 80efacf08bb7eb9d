// What tessera-serve does when it is told little: without --db it serves tiles and the viewer, and
// the annotation API says there is no store; without --web it finds the viewer installed with it,
// whatever folder it is started from.
#include "test_database.hpp"

#include <nlohmann/json.hpp>
#include <gtest/gtest.h>

#include <cstdlib>

namespace {

using namespace tessera::test;
using nlohmann::json;

// The server under test as a path (TESSERA_TEST_SERVE_EXE when set, as ServerProcess runs it).
std::string serve_exe() {
    const char* other = std::getenv("TESSERA_TEST_SERVE_EXE");
    return other && *other ? other : TESSERA_SERVE_EXE;
}

void write_tileset(const fs::path& dir) {
    write_file(dir / "tileset.json", R"({"asset": {"version": "1.1"}, "geometricError": 1, "root": {"geometricError": 0,
        "boundingVolume": {"box": [0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1]}, "content": {"uri": "tiles/0.glb"}}})");
    write_file(dir / "tiles/0.glb", "glTF and some bytes");
}

TEST(ServeDefaults, TilesAreServedWithoutADatabase) {
    const auto dir = fs::temp_directory_path() / ("tessera-no-db-test-" + std::to_string(getpid()));
    fs::remove_all(dir);
    write_tileset(dir / "tilesets/site");
    write_file(dir / "web/index.html", "<!doctype html><title>Tessera</title>\n");
    ServerProcess server({"--quiet", "--tilesets", (dir / "tilesets").string(), "--web", (dir / "web").string(), "--port", "0"});
    ASSERT_NE(server.port(), 0) << "no listening line without --db, got: " << server.line();
    EXPECT_EQ(get(server.port(), "/tilesets/site/tiles/0.glb").body(), "glTF and some bytes");
    EXPECT_EQ(get(server.port(), "/tilesets/site/tileset.json").result_int(), 200);
    EXPECT_EQ(get(server.port(), "/").result_int(), 200);
    EXPECT_EQ(json::parse(get(server.port(), "/api/tilesets").body())[0]["name"], "site");
    // Health says there is no store, and is healthy: serving tiles is what this server does.
    const auto health = get(server.port(), "/api/health");
    ASSERT_EQ(health.result_int(), 200) << health.body();
    const auto h = json::parse(health.body());
    EXPECT_EQ(h["status"], "ok");
    EXPECT_TRUE(h["db"].is_null()) << h;
    EXPECT_NE(h["annotations"].get<std::string>().find("no annotation store"), std::string::npos) << h;
    EXPECT_EQ(h["tilesets"], 1);
    // The annotation API answers, as JSON, that there is no store: reads and writes alike.
    for (const auto& [verb, target] : {std::pair{http::verb::get, "/api/tilesets/site/annotations"},
                                       std::pair{http::verb::post, "/api/tilesets/site/annotations"},
                                       std::pair{http::verb::get, "/api/me"}}) {
        const auto r = Connection(server.port()).send(verb, target, {}, verb == http::verb::post ? std::optional<std::string>("{}") : std::nullopt);
        EXPECT_EQ(r.result_int(), 503) << target << ": " << r.body();
        const auto e = json::parse(r.body());
        EXPECT_EQ(e["status"], 503);
        EXPECT_NE(e["error"].get<std::string>().find("no annotation store"), std::string::npos) << e;
        EXPECT_NE(e["error"].get<std::string>().find("--db"), std::string::npos) << e;
    }
    EXPECT_EQ(get(server.port(), "/api/nothing").result_int(), 404);
    EXPECT_EQ(server.stop(), 0);
    fs::remove_all(dir);
}

TEST(ServeDefaults, TheInstalledViewerIsFoundFromAnyWorkingDirectory) {
    const auto dir = fs::temp_directory_path() / ("tessera-default-web-test-" + std::to_string(getpid()));
    fs::remove_all(dir);
    // An install prefix: bin/tessera-serve and share/tessera/web beside it; started elsewhere.
    fs::create_directories(dir / "prefix/bin");
    fs::copy_file(serve_exe(), dir / "prefix/bin/tessera-serve");
    write_file(dir / "prefix/share/tessera/web/index.html", "<!doctype html><title>installed viewer</title>\n");
    write_tileset(dir / "tilesets/site");
    fs::create_directories(dir / "elsewhere");
    // With a store, so that only the viewer's place differs from a server started in the source tree.
    ServerProcess server({"--quiet", "--tilesets", (dir / "tilesets").string(), "--db", test_database(dir, "web.db"), "--port", "0"}, {},
                         (dir / "prefix/bin/tessera-serve").string(), (dir / "elsewhere").string());
    ASSERT_NE(server.port(), 0) << server.line();
    const auto index = get(server.port(), "/");
    EXPECT_EQ(index.result_int(), 200);
    EXPECT_NE(index.body().find("installed viewer"), std::string::npos) << index.body();
    EXPECT_EQ(get(server.port(), "/tilesets/site/tiles/0.glb").result_int(), 200);
    server.stop();
    // A --web that does not exist is refused at start, naming it.
    ServerProcess wrong({"--quiet", "--tilesets", (dir / "tilesets").string(), "--port", "0", "--web", (dir / "missing").string()});
    EXPECT_EQ(wrong.port(), 0) << wrong.line();
    EXPECT_NE(wrong.stop(), 0);
    fs::remove_all(dir);
}

}  // namespace
