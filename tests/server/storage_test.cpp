// The annotation store's disk over real HTTP, on SQLite: a full disk (a small tmpfs) is a 507 that
// says so and /api/health reports it; a database file that cannot be written (a read-only bind
// mount: it stops root too) is refused at start-up. Each server runs in a mount namespace of its
// own (unshare(1)), so the mounts vanish with it.
#include "server_process.hpp"

#include <nlohmann/json.hpp>
#include <gtest/gtest.h>

namespace {

using namespace tessera::test;
using nlohmann::json;

// unshare(1) gives the server a private mount namespace (as root, or as a user mapped to root);
// `setup` runs in it on the folder or file "$0" before the server starts.
std::vector<std::string> in_own_mounts(const fs::path& target, const std::string& setup) {
    return {"unshare", "--user", "--map-root-user", "--mount", "sh", "-c", setup + " && exec \"$@\"", target.string()};
}

class Storage : public ::testing::Test {
protected:
    void SetUp() override {
        dir_ = fs::temp_directory_path() / ("tessera-storage-test-" + std::to_string(getpid()));
        fs::remove_all(dir_);
        write_file(dir_ / "tilesets/wall/tileset.json", R"({"asset": {"version": "1.1"}, "geometricError": 1, "root": {}})");
        write_file(dir_ / "tokens.json", R"([{"token": "s", "user": "alice", "role": "surveyor"}])");
        fs::create_directories(dir_ / "db");
    }
    void TearDown() override { fs::remove_all(dir_); }
    std::vector<std::string> args(const fs::path& db) const {
        return {"--quiet", "--tilesets", (dir_ / "tilesets").string(), "--db", db.string(), "--port", "0", "--tokens",
                (dir_ / "tokens.json").string()};
    }
    fs::path dir_;
};

std::string annotation(int i, std::size_t description) {
    return json{{"body", json::array({{{"purpose", "classifying"}, {"source", "iscs:crack"}},
                                      {{"purpose", "describing"}, {"value", std::string(description, 'x')}, {"language", "en"}}})},
                {"target", {{"selector", {{"type", "PointSelector"}, {"x", i}, {"y", 0}, {"z", 0}}},
                            {"state", {{"type", "TimeState"}, {"campaign", "2024"}}}}}}
        .dump();
}

TEST_F(Storage, FullDiskIsA507ThatSaysSoAndHealthReportsIt) {
    ServerProcess server(args(dir_ / "db/atlas.db"), in_own_mounts(dir_ / "db", "mount -t tmpfs -o size=512k tmpfs \"$0\""));
    ASSERT_NE(server.port(), 0) << "the server did not start in a mount namespace of its own: " << server.line();
    EXPECT_EQ(get(server.port(), "/api/health").result_int(), 200);
    Reply refused;
    for (int i = 0; i < 40; ++i) {
        refused = Connection(server.port()).send(http::verb::post, "/api/tilesets/wall/annotations", {{"Authorization", "Bearer s"}},
                                                 annotation(i, 40'000));
        if (refused.result_int() != 201) break;
    }
    ASSERT_EQ(refused.result_int(), 507) << refused.body();
    EXPECT_NE(refused.body().find("full"), std::string::npos) << refused.body();
    const auto health = get(server.port(), "/api/health");
    EXPECT_EQ(health.result_int(), 503) << health.body();
    const auto checks = json::parse(health.body())["checks"];
    EXPECT_EQ(checks["dbRead"], "ok");
    EXPECT_NE(checks["dbWrite"].get<std::string>().find("full"), std::string::npos) << health.body();
    // Reads still work.
    EXPECT_EQ(get(server.port(), "/api/tilesets/wall/annotations").result_int(), 200);
}

TEST_F(Storage, DatabaseThatCannotBeWrittenIsRefusedAtStartUp) {
    const auto db = dir_ / "db/atlas.db";
    {
        ServerProcess first(args(db));
        ASSERT_NE(first.port(), 0) << first.line();
        ASSERT_EQ(first.stop(), 0);
    }
    ServerProcess server(args(db), in_own_mounts(db, "mount --bind \"$0\" \"$0\" && mount -o remount,bind,ro \"$0\""));
    EXPECT_EQ(server.port(), 0) << "started on a read-only database: " << server.line();
    EXPECT_NE(server.stop(), 0);
}

}  // namespace
