// The deterioration atlas over real HTTP: tessera-serve runs as a process with a temporary
// SQLite file and a tokens file; each test uses its own tileset so the figures are its own.
#include "test_database.hpp"

#include "tessera/server/atlas_reports.hpp"
#include "tessera/server/options.hpp"
#include "tessera/server/sha256.hpp"

#include <nlohmann/json.hpp>
#include <gtest/gtest.h>
#include <sqlite3.h>

#include <atomic>
#include <cmath>
#include <chrono>
#include <future>
#include <mutex>
#include <thread>
#include <map>
#include <set>
#include <sstream>

namespace {

using namespace tessera::test;
using nlohmann::json;
using Headers = std::vector<std::pair<std::string, std::string>>;

// alice and dana are surveyors, chen a reviewer, bob a viewer, root an admin.
const Headers kEditor{{"Authorization", "Bearer editor-secret"}, {"Content-Type", "application/ld+json"}};
const Headers kSecondEditor{{"Authorization", "Bearer editor2-secret"}};
const Headers kReader{{"Authorization", "Bearer reader-secret"}};
const Headers kOtherSurveyor{{"Authorization", "Bearer surveyor2-secret"}};
const Headers kAdmin{{"Authorization", "Bearer admin-secret"}};

json annotation(const std::string& concept_id, const json& selector, const std::string& campaign, int severity = 0,
                const std::string& description = "", const std::string& continues = "") {
    json body = json::array({{{"type", "SpecificResource"}, {"purpose", "classifying"}, {"source", concept_id}}});
    if (!description.empty())
        body.push_back({{"type", "TextualBody"}, {"purpose", "describing"}, {"value", description}, {"language", "en"}});
    if (severity) body.push_back({{"purpose", "assessing"}, {"severity", severity}, {"activity", "active"}, {"layer", "ground"}});
    json a{{"@context", "http://www.w3.org/ns/anno.jsonld"},
           {"type", "Annotation"},
           {"motivation", "assessing"},
           {"body", body},
           {"target", {{"selector", selector}, {"state", {{"type", "TimeState"}, {"campaign", campaign}, {"sourceDate", campaign + "-05-01"}}}}}};
    if (!continues.empty()) a["continues"] = continues;
    return a;
}

json wkt(const std::string& value) { return {{"type", "WktSelector"}, {"value", value}}; }
json point(double x, double y, double z) { return {{"type", "PointSelector"}, {"x", x}, {"y", y}, {"z", z}}; }
// An axis-aligned square in the wall plane y = 0, side s, corner (x, 0, z).
json square(double x, double z, double s) {
    std::ostringstream o;
    o << "POLYGON Z ((" << x << " 0 " << z << ", " << x + s << " 0 " << z << ", " << x + s << " 0 " << z + s << ", " << x
      << " 0 " << z + s << ", " << x << " 0 " << z << "))";
    return wkt(o.str());
}

class Atlas : public ::testing::Test {
protected:
    static void SetUpTestSuite() {
        dir_ = fs::temp_directory_path() / ("tessera-atlas-test-" + std::to_string(getpid()));
        fs::remove_all(dir_);
        for (const char* t : {"crud", "race", "history", "filters", "paging", "stats", "compare", "overlap", "export", "auth", "errors",
                              "listing", "prefer", "purge", "boxes", "boxes2"})
            write_file(dir_ / "tilesets" / t / "tileset.json", R"({"asset": {"version": "1.1"}, "geometricError": 1, "root": {}})");
        // Georeferenced: local east-north-up at lon 116°, lat 40° on the ellipsoid (column-major ENU -> ECEF).
        const double lon = 116 * M_PI / 180, lat = 40 * M_PI / 180, a = 6378137.0, e2 = 6.69437999014e-3;
        const double n = a / std::sqrt(1 - e2 * std::sin(lat) * std::sin(lat));
        const json transform{-std::sin(lon), std::cos(lon), 0, 0,
                             -std::sin(lat) * std::cos(lon), -std::sin(lat) * std::sin(lon), std::cos(lat), 0,
                             std::cos(lat) * std::cos(lon), std::cos(lat) * std::sin(lon), std::sin(lat), 0,
                             n * std::cos(lat) * std::cos(lon), n * std::cos(lat) * std::sin(lon), n * (1 - e2) * std::sin(lat), 1};
        write_file(dir_ / "tilesets/geo/tileset.json",
                   json{{"asset", {{"version", "1.1"}}}, {"geometricError", 1}, {"root", {{"transform", transform}}}}.dump());
        write_file(dir_ / "tokens.json", json{{"tokens", {{{"token", "editor-secret"}, {"user", "alice"}, {"role", "surveyor"}},
                                                          {{"token", "editor2-secret"}, {"user", "chen"}, {"role", "reviewer"}},
                                                          {{"token", "surveyor2-secret"}, {"user", "dana"}, {"role", "surveyor"}},
                                                          {{"token", "admin-secret"}, {"user", "root"}, {"role", "admin"}},
                                                          {{"sha256", tessera::server::sha256_hex("reader-secret")}, {"user", "bob"}, {"role", "viewer"}}}}}
                                             .dump());
        write_file(dir_ / "site-vocabulary.json", R"({"schemes": [{"id": "site"}], "concepts": [
            {"id": "site:bat-guano", "inScheme": "site", "prefLabel": {"en": "Bat guano", "zh": "蝙蝠粪"},
             "broader": ["wwt0001:surface"], "closeMatch": ["iscs:deposit"]}]})");
        // Tiles: root/0 is a box turned 45° about z (Tile_0), root/0/0 a small one inside it, root/1 (Tile_1) at x = 10.
        const json tiles{{"asset", {{"version", "1.1"}}}, {"geometricError", 1},
                         {"root", {{"boundingVolume", {{"box", {4, 0, 0, 9, 0, 0, 0, 6, 0, 0, 0, 3}}}}, {"geometricError", 1}, {"refine", "REPLACE"},
                                   {"children", {{{"boundingVolume", {{"box", {0, 0, 0, 1, 1, 0, -0.5, 0.5, 0, 0, 0, 1}}}}, {"geometricError", 0.5},
                                                  {"content", {{"uri", "Data/Tile_0/Tile_0_L1.glb"}}},
                                                  {"children", {{{"boundingVolume", {{"box", {0.5, 0.5, 0, 0.2, 0, 0, 0, 0.2, 0, 0, 0, 0.2}}}},
                                                                 {"geometricError", 0}, {"content", {{"uri", "Data/Tile_0/Tile_0_L2_0.glb"}}}}}}},
                                                 {{"boundingVolume", {{"box", {10, 0, 0, 2, 0, 0, 0, 2, 0, 0, 0, 2}}}}, {"geometricError", 0},
                                                  {"content", {{"uri", "Data/Tile_1/Tile_1_L1.glb"}}}}}}}}};
        write_file(dir_ / "tilesets/tiles/tileset.json", tiles.dump());
        // Two top-level tiles in one folder: neither takes the folder's name as its zone's.
        write_file(dir_ / "tilesets/shared/tileset.json", R"({"asset": {"version": "1.1"}, "geometricError": 1, "root": {
            "boundingVolume": {"box": [0, 0, 0, 9, 0, 0, 0, 9, 0, 0, 0, 9]}, "geometricError": 1, "children": [
              {"boundingVolume": {"box": [-5, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1]}, "geometricError": 0, "content": {"uri": "Data/Block/a.glb"}},
              {"boundingVolume": {"box": [0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1]}, "geometricError": 0, "content": {"uri": "Data/Block/b.glb"}},
              {"boundingVolume": {"box": [5, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1]}, "geometricError": 0, "content": {"uri": "Data/Other/c.glb"}}]}})");
        write_file(dir_ / "tilesets/zoned/tileset.json", R"({"asset": {"version": "1.1"}, "geometricError": 1, "root": {}})");
        write_file(dir_ / "zones.json", R"({"zoned": [
            {"name": "east-wall", "box": {"min": [4, -1, 0], "max": [5, 1, 3]}},
            {"name": "niche", "prism": {"polygon": [[0, 0], [2, 0], [0, 2]], "z": [1, 2]}}]})");
        server_ = new ServerProcess(args("atlas.db"));
    }
    static std::vector<std::string> args(const std::string& db) {
        return {"--quiet", "--tilesets", (dir_ / "tilesets").string(), "--db", test_database(dir_, db), "--port", "0",
                "--threads", "2", "--tokens", (dir_ / "tokens.json").string(), "--vocabulary",
                (dir_ / "site-vocabulary.json").string(), "--cors-origin", "*", "--zones", (dir_ / "zones.json").string()};
    }
    static void TearDownTestSuite() {
        delete server_;
        fs::remove_all(dir_);
    }
    void SetUp() override { ASSERT_NE(server_->port(), 0) << "no listening line, got: " << server_->line(); }
    static unsigned short port() { return server_->port(); }

    static Reply call(http::verb verb, const std::string& target, const Headers& headers = {},
                      const std::optional<std::string>& body = std::nullopt, unsigned short p = 0) {
        return Connection(p ? p : port()).send(verb, target, headers, body);
    }
    // POSTs and returns the new annotation's path (/api/annotations/<id>).
    static std::string create(const std::string& tileset, const json& a, unsigned short p = 0) {
        auto r = call(http::verb::post, "/api/tilesets/" + tileset + "/annotations", kEditor, a.dump(), p);
        EXPECT_EQ(r.result_int(), 201) << r.body();
        return header(r, http::field::location);
    }
    static json get_json(const std::string& target) {
        auto r = get(port(), target);
        EXPECT_EQ(r.result_int(), 200) << target << ": " << r.body();
        return json::parse(r.body());
    }
    static std::set<std::string> concepts_in(const json& page) {
        std::set<std::string> out;
        for (const auto& item : page["items"]) out.insert(item["body"][0]["source"].get<std::string>());
        return out;
    }
    static Headers with_if_match(Headers h, const std::string& etag) {
        h.emplace_back("If-Match", etag);
        return h;
    }

    static inline fs::path dir_;
    static inline ServerProcess* server_ = nullptr;
};

TEST_F(Atlas, CreateReadUpdatePatchDelete) {
    auto a = annotation("wwt0001:qijia", square(0, 0, 2), "2024", 3, "flaking near the Buddha's hand");
    auto created = call(http::verb::post, "/api/tilesets/crud/annotations", kEditor, a.dump());
    ASSERT_EQ(created.result_int(), 201) << created.body();
    const auto location = header(created, http::field::location);
    EXPECT_TRUE(location.starts_with("/api/annotations/"));
    const auto etag1 = header(created, http::field::etag);
    EXPECT_FALSE(etag1.empty());
    auto j = json::parse(created.body());
    EXPECT_EQ(j["id"], "http://127.0.0.1" + location);
    EXPECT_EQ(j["type"], "Annotation");
    EXPECT_EQ(j["motivation"], "assessing");
    EXPECT_EQ(j["creator"]["name"], "alice");
    EXPECT_EQ(j["created"], j["modified"]);
    EXPECT_EQ(j["target"]["source"], "/tilesets/crud/tileset.json");
    EXPECT_EQ(j["target"]["state"]["campaign"], "2024");
    EXPECT_DOUBLE_EQ(j["measurement"]["area"].get<double>(), 4.0);
    EXPECT_EQ(j["@context"][0], "http://www.w3.org/ns/anno.jsonld");

    auto read = get(port(), location);
    ASSERT_EQ(read.result_int(), 200);
    EXPECT_EQ(header(read, http::field::etag), etag1);
    EXPECT_EQ(json::parse(read.body()), j);

    auto b = a;
    b["body"][0]["source"] = "wwt0001:konggu";
    auto put = call(http::verb::put, location, with_if_match(kEditor, etag1), b.dump());
    ASSERT_EQ(put.result_int(), 200) << put.body();
    const auto etag2 = header(put, http::field::etag);
    EXPECT_NE(etag2, etag1);
    EXPECT_EQ(json::parse(put.body())["body"][0]["source"], "wwt0001:konggu");
    EXPECT_EQ(json::parse(put.body())["created"], j["created"]);

    // Merge patch: replace the assessment array element list wholesale, change the campaign, drop nothing else.
    json patch{{"target", {{"state", {{"campaign", "2025"}}}}}};
    auto patched = call(http::verb::patch, location, with_if_match(kEditor, etag2), patch.dump());
    ASSERT_EQ(patched.result_int(), 200) << patched.body();
    auto pj = json::parse(patched.body());
    EXPECT_EQ(pj["target"]["state"]["campaign"], "2025");
    EXPECT_EQ(pj["target"]["state"]["sourceDate"], "2024-05-01");
    EXPECT_EQ(pj["body"][0]["source"], "wwt0001:konggu");
    const auto etag3 = header(patched, http::field::etag);

    auto del = call(http::verb::delete_, location, with_if_match(kEditor, etag3));
    ASSERT_EQ(del.result_int(), 204) << del.body();  // Web Annotation Protocol: No Content
    EXPECT_EQ(get(port(), location).result_int(), 410);
    EXPECT_EQ(get(port(), "/api/annotations/doesnotexist").result_int(), 404);
}

TEST_F(Atlas, StaleOrMissingIfMatchAndTwoRacingClients) {
    const auto location = create("race", annotation("wwt0001:liexi", wkt("LINESTRING Z (0 0 0, 1 0 0)"), "2024"));
    const auto etag = header(get(port(), location), http::field::etag);
    auto changed = annotation("wwt0001:liexi", wkt("LINESTRING Z (0 0 0, 2 0 0)"), "2024");
    EXPECT_EQ(call(http::verb::put, location, kEditor, changed.dump()).result_int(), 428);
    EXPECT_EQ(call(http::verb::delete_, location, kEditor).result_int(), 428);

    // Both clients read the same version and write at once: exactly one wins.
    auto write = [&](const Headers& who, double length) {
        auto body = annotation("wwt0001:liexi", wkt("LINESTRING Z (0 0 0, " + std::to_string(length) + " 0 0)"), "2024");
        return call(http::verb::put, location, with_if_match(who, etag), body.dump()).result_int();
    };
    for (int round = 0; round < 3; ++round) {
        const auto current = header(get(port(), location), http::field::etag);
        auto w = [&](const Headers& who, double length) {
            auto body = annotation("wwt0001:liexi", wkt("LINESTRING Z (0 0 0, " + std::to_string(length) + " 0 0)"), "2024");
            return call(http::verb::put, location, with_if_match(who, current), body.dump()).result_int();
        };
        auto first = std::async(std::launch::async, w, kEditor, 3.0 + round);
        auto second = std::async(std::launch::async, w, kSecondEditor, 5.0 + round);
        std::multiset<unsigned> codes{first.get(), second.get()};
        EXPECT_EQ(codes, (std::multiset<unsigned>{200, 412})) << "round " << round;
    }
    EXPECT_EQ(write(kEditor, 9.0), 412);  // the first ETag is long stale
    auto stale = call(http::verb::patch, location, with_if_match(kEditor, etag), R"({"continues": null})");
    EXPECT_EQ(stale.result_int(), 412);
    EXPECT_NE(json::parse(stale.body())["error"].get<std::string>().find("changed"), std::string::npos);
    auto revisions = get_json(location + "/revisions");
    EXPECT_EQ(revisions["total"], 4);  // create + one winner per round
}

TEST_F(Atlas, RevisionLogSoftDeleteAndRestore) {
    const auto location = create("history", annotation("wwt0001:yanshuang", square(0, 0, 1), "2024", 2));
    auto etag = header(get(port(), location), http::field::etag);
    auto bigger = annotation("wwt0001:yanshuang", square(0, 0, 3), "2024", 4);
    auto put = call(http::verb::put, location, with_if_match(kSecondEditor, etag), bigger.dump());
    ASSERT_EQ(put.result_int(), 200);
    etag = header(put, http::field::etag);
    EXPECT_EQ(get_json("/api/tilesets/history/annotations")["items"].size(), 1u);

    ASSERT_EQ(call(http::verb::delete_, location, with_if_match(kEditor, etag)).result_int(), 204);
    EXPECT_EQ(get_json("/api/tilesets/history/annotations")["items"].size(), 0u);  // hidden from listings
    EXPECT_EQ(get_json("/api/tilesets/history/statistics")["total"]["count"], 0);
    EXPECT_EQ(call(http::verb::put, location, with_if_match(kEditor, "*"), bigger.dump()).result_int(), 410);

    EXPECT_EQ(call(http::verb::post, location + "/restore", kEditor).result_int(), 403);  // restoring is the reviewer's
    auto restored = call(http::verb::post, location + "/restore", kSecondEditor);
    ASSERT_EQ(restored.result_int(), 200) << restored.body();
    EXPECT_DOUBLE_EQ(json::parse(restored.body())["measurement"]["area"].get<double>(), 9.0);
    EXPECT_EQ(get_json("/api/tilesets/history/annotations")["items"].size(), 1u);
    // Restoring an undeleted annotation needs a revision to go back to.
    EXPECT_EQ(call(http::verb::post, location + "/restore", kSecondEditor).result_int(), 409);
    auto back = call(http::verb::post, location + "/restore", kSecondEditor, R"({"revision": 1})");
    ASSERT_EQ(back.result_int(), 200) << back.body();
    auto bj = json::parse(back.body());
    EXPECT_DOUBLE_EQ(bj["measurement"]["area"].get<double>(), 1.0);
    EXPECT_EQ(bj["body"][1]["severity"], 2);
    EXPECT_EQ(call(http::verb::post, location + "/restore", kSecondEditor, R"({"revision": 99})").result_int(), 400);

    auto log = get_json(location + "/revisions");
    ASSERT_EQ(log["total"], 5);
    const std::vector<std::string> actions{"create", "update", "delete", "restore", "restore"};
    const std::vector<std::string> authors{"alice", "chen", "alice", "chen", "chen"};
    for (std::size_t i = 0; i < actions.size(); ++i) {
        EXPECT_EQ(log["items"][i]["revision"], i + 1);
        EXPECT_EQ(log["items"][i]["action"], actions[i]);
        EXPECT_EQ(log["items"][i]["author"], authors[i]);
        EXPECT_TRUE(log["items"][i]["at"].is_string());
        EXPECT_EQ(log["items"][i]["snapshot"]["revision"], i + 1);
    }
    EXPECT_EQ(log["items"][2]["snapshot"]["deleted"], true);
    EXPECT_DOUBLE_EQ(log["items"][1]["snapshot"]["measurement"]["area"].get<double>(), 9.0);
}

TEST_F(Atlas, EveryFilter) {
    create("filters", annotation("wwt0001:qijia", square(0, 0, 1), "2023", 2, "Flaking on the east wall"));
    create("filters", annotation("wwt0001:paozhuang-qijia", square(10, 0, 1), "2023", 4, "blisters"));
    create("filters", annotation("wwt0001:yanshuang", square(20, 0, 1), "2024", 5, "white salt bloom"));
    create("filters", annotation("iscs:lichen", point(30, 0, 5), "2024"));
    auto r = call(http::verb::post, "/api/tilesets/filters/annotations", kSecondEditor,
                  annotation("site:bat-guano", point(40, 1, 1), "2024", 1).dump());
    ASSERT_EQ(r.result_int(), 201) << r.body();  // a concept from the site's vocabulary extension

    const std::string base = "/api/tilesets/filters/annotations?";
    EXPECT_EQ(get_json(base)["partOf"]["total"], 5);
    EXPECT_EQ(concepts_in(get_json(base + "bbox=-1,-1,-1,12,1,2")),
              (std::set<std::string>{"wwt0001:qijia", "wwt0001:paozhuang-qijia"}));
    EXPECT_EQ(concepts_in(get_json(base + "bbox=29.5,-0.5,4.5,30.5,0.5,5.5")), (std::set<std::string>{"iscs:lichen"}));
    EXPECT_EQ(get_json(base + "bbox=100,100,100,101,101,101")["items"].size(), 0u);
    // A concept filter includes its narrower terms.
    EXPECT_EQ(concepts_in(get_json(base + "concept=wwt0001:qijia")),
              (std::set<std::string>{"wwt0001:qijia", "wwt0001:paozhuang-qijia"}));
    EXPECT_EQ(concepts_in(get_json(base + "concept=wwt0001:pigment-layer")),
              (std::set<std::string>{"wwt0001:qijia", "wwt0001:paozhuang-qijia"}));
    EXPECT_EQ(concepts_in(get_json(base + "concept=wwt0001:surface")),
              (std::set<std::string>{"wwt0001:yanshuang", "site:bat-guano"}));
    EXPECT_EQ(concepts_in(get_json(base + "family=iscs:biological-colonization")), (std::set<std::string>{"iscs:lichen"}));
    EXPECT_EQ(concepts_in(get_json(base + "family=iscs:detachment")),
              (std::set<std::string>{"wwt0001:qijia", "wwt0001:paozhuang-qijia"}));
    EXPECT_EQ(concepts_in(get_json(base + "severity=4-5")),
              (std::set<std::string>{"wwt0001:paozhuang-qijia", "wwt0001:yanshuang"}));
    EXPECT_EQ(concepts_in(get_json(base + "severity=1")), (std::set<std::string>{"site:bat-guano"}));
    EXPECT_EQ(get_json(base + "campaign=2023")["items"].size(), 2u);
    EXPECT_EQ(concepts_in(get_json(base + "creator=chen")), (std::set<std::string>{"site:bat-guano"}));
    EXPECT_EQ(concepts_in(get_json(base + "q=salt+BLOOM")), (std::set<std::string>{"wwt0001:yanshuang"}));
    EXPECT_EQ(concepts_in(get_json(base + "q=%E7%9B%90%E9%9C%9C")), (std::set<std::string>{"wwt0001:yanshuang"}));  // 盐霜 label
    EXPECT_EQ(get_json(base + "since=2000-01-01&until=2999-12-31")["items"].size(), 5u);
    EXPECT_EQ(get_json(base + "since=2999-01-01")["items"].size(), 0u);
    EXPECT_EQ(get_json(base + "until=2000-01-01")["items"].size(), 0u);
    EXPECT_EQ(concepts_in(get_json(base + "campaign=2023&severity=4&concept=wwt0001:pigment-layer")),
              (std::set<std::string>{"wwt0001:paozhuang-qijia"}));

    for (const char* bad : {"bbox=1,2,3", "bbox=1,2,3,0,5,6", "bbox=a,0,0,1,1,1", "severity=0", "severity=4-2",
                            "concept=nope:x", "family=wwt0001:qijia", "since=yesterday", "colour=red", "limit=0"}) {
        auto reply = get(port(), base + bad);
        EXPECT_EQ(reply.result_int(), 400) << bad;
        EXPECT_TRUE(json::parse(reply.body())["error"].is_string()) << bad;
    }
    EXPECT_NE(get(port(), base + "concept=nope:x").body().find("nope:x"), std::string::npos);
}

// The campaigns of the items of a listing (the tests name their annotations by campaign).
std::set<std::string> campaigns_in(const json& page) {
    std::set<std::string> out;
    for (const auto& item : page["items"]) out.insert(item["target"]["state"]["campaign"].get<std::string>());
    return out;
}

TEST_F(Atlas, TileFilterTakesTheTilesBoundingVolume) {
    create("tiles", annotation("iscs:crack", point(0.9, 0.9, 0.5), "A"));
    create("tiles", annotation("iscs:crack", point(1.2, -1.2, 0), "B"));  // inside Tile_0's bounds, not its box
    create("tiles", annotation("iscs:crack", wkt("LINESTRING Z (-3 0 0.5, 3 0 0.5)"), "C"));
    create("tiles", annotation("iscs:crack", wkt("POLYGON Z ((-5 -5 0, 5 -5 0, 5 5 0, -5 5 0, -5 -5 0))"), "D"));
    create("tiles", annotation("iscs:crack", wkt("POLYGON Z ((-5 -5 0, 5 -5 0, 5 5 0, -5 5 0, -5 -5 0), (-2 -2 0, 2 -2 0, 2 2 0, -2 2 0, -2 -2 0))"), "E"));
    create("tiles", annotation("iscs:crack", wkt("POLYGON Z ((10 -1 0, 11 -1 0, 11 1 0, 10 1 0, 10 -1 0))"), "F"));
    const std::string base = "/api/tilesets/tiles/annotations?tile=";
    const std::set<std::string> tile0{"A", "C", "D"};
    EXPECT_EQ(campaigns_in(get_json(base + "Data/Tile_0/Tile_0_L1.glb")), tile0);
    EXPECT_EQ(campaigns_in(get_json(base + "root/0")), tile0);
    EXPECT_EQ(campaigns_in(get_json(base + "/tilesets/tiles/Data/Tile_0/Tile_0_L1.glb")), tile0);
    EXPECT_EQ(campaigns_in(get_json(base + "http%3A%2F%2F127.0.0.1%2Ftilesets%2Ftiles%2FData%2FTile_0%2FTile_0_L1.glb")), tile0);
    EXPECT_EQ(campaigns_in(get_json(base + "root/0/0")), (std::set<std::string>{"D"}));
    EXPECT_EQ(campaigns_in(get_json(base + "Data/Tile_1/Tile_1_L1.glb")), (std::set<std::string>{"F"}));
    auto page = get_json(base + "root&limit=2&page=1");
    EXPECT_EQ(page["partOf"]["total"], 6);
    EXPECT_EQ(campaigns_in(page), (std::set<std::string>{"C", "D"}));  // paging after the exact test
    EXPECT_NE(page["next"].get<std::string>().find("tile=root"), std::string::npos);
    EXPECT_EQ(campaigns_in(get_json(base + "root/0&bbox=-4,-0.1,0,4,0.1,1")), (std::set<std::string>{"C", "D"}));
    EXPECT_EQ(get_json("/api/tilesets/tiles/statistics?tile=root/0")["total"]["count"], 3);
    auto bad = get(port(), base + "Data/nope.glb");
    EXPECT_EQ(bad.result_int(), 400);
    EXPECT_NE(json::parse(bad.body())["error"].get<std::string>().find("no tile \"Data/nope.glb\""), std::string::npos);
}

TEST_F(Atlas, ZonesFromConfigOrTheTopLevelTiles) {
    // Without configured zones, the top-level tiles are the zones, named by their block folder.
    create("tiles", annotation("iscs:crack", point(0.1, 0.1, 0.1), "zones-default"));
    create("tiles", annotation("iscs:crack", point(10, 1, 1), "zones-default"));
    create("tiles", annotation("iscs:crack", point(-4, 5, 0), "zones-default"));
    auto rows = [](const json& s) {
        std::map<std::string, int> out;
        for (const auto& r : s["byZone"]) out[r["zone"].is_null() ? "(none)" : r["zone"].get<std::string>()] = r["count"].get<int>();
        return out;
    };
    EXPECT_EQ(rows(get_json("/api/tilesets/tiles/statistics?campaign=zones-default")),
              (std::map<std::string, int>{{"Tile_0", 1}, {"Tile_1", 1}, {"(none)", 1}}));
    EXPECT_EQ(get_json("/api/tilesets/tiles/annotations?campaign=zones-default&zone=Tile_1")["partOf"]["total"], 1);

    create("zoned", annotation("wwt0001:qijia", wkt("POLYGON Z ((4.5 0 0, 5.5 0 0, 5.5 0 1, 4.5 0 1, 4.5 0 0))"), "2024"));  // 1 m², half in
    create("zoned", annotation("iscs:crack", point(0.5, 0.5, 1.5), "2024"));
    create("zoned", annotation("iscs:crack", point(1.5, 1.5, 1.5), "2024"));  // beyond the niche's hypotenuse
    create("zoned", annotation("iscs:crack", wkt("LINESTRING Z (0.2 0.2 0, 0.2 0.2 3)"), "2024"));  // 3 m, through the niche
    const auto s = get_json("/api/tilesets/zoned/statistics");
    EXPECT_EQ(rows(s), (std::map<std::string, int>{{"east-wall", 1}, {"niche", 2}, {"(none)", 1}}));
    ASSERT_EQ(s["byZone"].size(), 3u);
    EXPECT_EQ(s["byZone"][0]["zone"], "east-wall");  // in the configured order
    EXPECT_NEAR(s["byZone"][0]["area"].get<double>(), 1.0, 1e-9);
    EXPECT_NEAR(s["byZone"][1]["length"].get<double>(), 3.0, 1e-9);
    EXPECT_EQ(campaigns_in(get_json("/api/tilesets/zoned/annotations?zone=niche")).size(), 1u);
    EXPECT_EQ(get_json("/api/tilesets/zoned/annotations?zone=niche")["partOf"]["total"], 2);
    auto bad = get(port(), "/api/tilesets/zoned/annotations?zone=west");
    EXPECT_EQ(bad.result_int(), 400);
    EXPECT_NE(json::parse(bad.body())["error"].get<std::string>().find("zones: east-wall, niche"), std::string::npos);
}

TEST(AtlasZones, BadZonesAreNamed) {
    using tessera::server::parse_zones;
    auto message = [](const std::string& text) {
        try {
            parse_zones(json::parse(text), "zones file z.json, tileset \"cave\"");
        } catch (const std::runtime_error& e) {
            return std::string(e.what());
        }
        return std::string();
    };
    EXPECT_EQ(parse_zones(json::parse(R"([{"name": "a", "box": {"min": [0, 0, 0], "max": [1, 1, 1]}}])"), "x").size(), 1u);
    EXPECT_NE(message(R"([{"box": {}}])").find("zone 1: \"name\""), std::string::npos);
    EXPECT_NE(message(R"([{"name": "a", "box": {"min": [0, 0], "max": [1, 1, 1]}}])").find("zone \"a\": \"box\" must be"), std::string::npos);
    EXPECT_NE(message(R"([{"name": "a", "box": {"min": [2, 0, 0], "max": [1, 1, 1]}}])").find("min must be <= max"), std::string::npos);
    EXPECT_NE(message(R"([{"name": "a", "prism": {"polygon": [[0, 0], [1, 0]], "z": [0, 1]}}])").find("at least 3 points"), std::string::npos);
    EXPECT_NE(message(R"([{"name": "a", "box": {"min": [0, 0, 0], "max": [1, 1, 1]}}, {"name": "a", "box": {"min": [0, 0, 0], "max": [1, 1, 1]}}])")
                  .find("a second zone"), std::string::npos);
    EXPECT_NE(message(R"([{"name": "a"}])").find("either \"box\" or \"prism\""), std::string::npos);
}

TEST_F(Atlas, PagingFollowsNext) {
    for (int i = 0; i < 7; ++i) create("paging", annotation("iscs:crack", point(i, 0, 0), "2024"));
    std::string next = "/api/tilesets/paging/annotations?limit=3";
    std::vector<double> xs;
    int pages = 0;
    while (!next.empty()) {
        auto page = get_json(next);
        EXPECT_EQ(page["type"], "AnnotationPage");
        EXPECT_EQ(page["partOf"]["total"], 7);
        EXPECT_EQ(page["startIndex"], pages * 3);
        for (const auto& item : page["items"]) xs.push_back(item["target"]["selector"]["x"].get<double>());
        ++pages;
        next = page.contains("next") ? page["next"].get<std::string>().substr(std::string("http://127.0.0.1").size()) : "";
    }
    EXPECT_EQ(pages, 3);
    EXPECT_EQ(xs, (std::vector<double>{0, 1, 2, 3, 4, 5, 6}));
    auto filtered = get_json("/api/tilesets/paging/annotations?limit=2&bbox=1,-1,-1,4,1,1");
    EXPECT_EQ(filtered["partOf"]["total"], 4);
    EXPECT_NE(filtered["next"].get<std::string>().find("bbox="), std::string::npos);  // filters carry over
}

TEST_F(Atlas, StatisticsOnKnownFigures) {
    create("stats", annotation("wwt0001:qijia", square(0, 0, 2), "2023", 3));            // 4 m2
    create("stats", annotation("wwt0001:qijia", square(5, 0, 1), "2024", 3));            // 1 m2
    create("stats", annotation("wwt0001:fenhua", square(9, 0, 3), "2024", 5));           // 9 m2
    create("stats", annotation("wwt0001:liexi", wkt("LINESTRING Z (0 0 0, 3 0 4, 3 0 5)"), "2024", 2));  // 6 m
    create("stats", annotation("iscs:moss", point(1, 2, 3), "2024"));
    auto s = get_json("/api/tilesets/stats/statistics");
    EXPECT_EQ(s["total"]["count"], 5);
    EXPECT_NEAR(s["total"]["area"].get<double>(), 14.0, 1e-9);
    auto row = [&](const char* group, const char* key, const json& value) {
        for (const auto& r : s[group])
            if (r[key] == value) return r;
        return json();
    };
    auto qijia = row("byConcept", "concept", "wwt0001:qijia");
    EXPECT_EQ(qijia["count"], 2);
    EXPECT_NEAR(qijia["area"].get<double>(), 5.0, 1e-9);
    EXPECT_EQ(qijia["prefLabel"]["zh"], "起甲");
    EXPECT_NEAR(row("byConcept", "concept", "wwt0001:liexi")["length"].get<double>(), 6.0, 1e-9);
    auto detachment = row("byFamily", "family", "iscs:detachment");
    EXPECT_EQ(detachment["count"], 3);  // 起甲 x2 and 粉化
    EXPECT_NEAR(detachment["area"].get<double>(), 14.0, 1e-9);
    EXPECT_EQ(row("byFamily", "family", "iscs:crack-deformation")["count"], 1);
    EXPECT_EQ(row("byFamily", "family", "iscs:biological-colonization")["count"], 1);
    EXPECT_EQ(row("byCampaign", "campaign", "2024")["count"], 4);
    EXPECT_NEAR(row("byCampaign", "campaign", "2023")["area"].get<double>(), 4.0, 1e-9);
    EXPECT_EQ(row("bySeverity", "severity", 3)["count"], 2);
    EXPECT_EQ(row("bySeverity", "severity", nullptr)["count"], 1);  // the moss point has no assessment
    // Statistics take the listing's filters.
    EXPECT_EQ(get_json("/api/tilesets/stats/statistics?campaign=2024&family=iscs:detachment")["total"]["count"], 2);
}

TEST_F(Atlas, CompareTwoCampaigns) {
    const auto grown = create("compare", annotation("wwt0001:yanshuang", square(0, 0, 1), "2023", 2));
    const auto same = create("compare", annotation("wwt0001:liexi", wkt("LINESTRING Z (0 0 0, 2 0 0)"), "2023"));
    const auto gone = create("compare", annotation("wwt0001:meibian", point(5, 0, 5), "2023"));
    const auto shrunk = create("compare", annotation("wwt0001:konggu", square(3, 0, 2), "2023"));
    create("compare", annotation("wwt0001:yanshuang", square(0, 0, 2), "2024", 3, "", grown));
    create("compare", annotation("wwt0001:liexi", wkt("LINESTRING Z (0 0 0, 2 0 0)"), "2024", 0, "", "http://elsewhere" + same));
    create("compare", annotation("wwt0001:konggu", square(3, 0, 1), "2024", 0, "", shrunk));
    create("compare", annotation("wwt0001:tuxie", point(9, 0, 1), "2024"));
    auto c = get_json("/api/tilesets/compare/compare?from=2023&to=2024");
    EXPECT_EQ(c["counts"]["new"], 1);
    EXPECT_EQ(c["counts"]["continued"], 3);
    EXPECT_EQ(c["counts"]["grown"], 1);
    EXPECT_EQ(c["counts"]["shrunk"], 1);
    EXPECT_EQ(c["counts"]["unchanged"], 1);
    EXPECT_EQ(c["counts"]["resolved"], 1);
    EXPECT_EQ(c["resolved"][0]["id"], "http://127.0.0.1" + gone);
    EXPECT_EQ(c["new"][0]["concept"], "wwt0001:tuxie");
    EXPECT_NEAR(c["areaChange"].get<double>(), (4.0 - 1.0) + (1.0 - 4.0), 1e-9);
    for (const auto& k : c["continued"]) {
        if (k["from"] == "http://127.0.0.1" + grown) {
            EXPECT_NEAR(k["areaChange"].get<double>(), 3.0, 1e-9);
        }
    }
    EXPECT_EQ(get(port(), "/api/tilesets/compare/compare?from=2023").result_int(), 400);
    // continues must point at an annotation of the same tileset
    auto bad = call(http::verb::post, "/api/tilesets/compare/annotations", kEditor,
                    annotation("wwt0001:liexi", point(0, 0, 0), "2024", 0, "", "nosuchannotation").dump());
    EXPECT_EQ(bad.result_int(), 400);
    EXPECT_NE(bad.body().find("continues"), std::string::npos);
}

TEST_F(Atlas, CompareMatchesByOverlapWithoutLinks) {
    const auto flaking = create("overlap", annotation("wwt0001:qijia", square(0, 0, 2), "2023"));               // 4 m²
    const auto crack = create("overlap", annotation("wwt0001:liexi", wkt("LINESTRING Z (10 0 0, 12 0 0)"), "2023"));
    const auto salt = create("overlap", annotation("wwt0001:yanshuang", square(20, 0, 1), "2023"));
    const auto gone = create("overlap", annotation("wwt0001:qijia", square(30, 0, 1), "2023"));
    // Same family (detachment), another concept, larger, no link: matched by overlap, grown by 5 m².
    const auto powdering = create("overlap", annotation("wwt0001:fenhua", square(0, 0, 3), "2024"));
    const auto shorter = create("overlap", annotation("wwt0001:liexi", wkt("LINESTRING Z (10 0 0, 11.5 0 0)"), "2024"));
    // Moss where the salt was: another family, so new; the salt itself is continued by a link.
    const auto moss = create("overlap", annotation("iscs:moss", square(20, 0, 1), "2024"));
    create("overlap", annotation("wwt0001:yanshuang", square(20.2, 0, 0.5), "2024", 0, "", salt));
    // Overlaps the flaking at x = 30 by 42 % of its box only: below the threshold, so new.
    const auto beside = create("overlap", annotation("wwt0001:qijia", square(30.6, 0, 1), "2024"));
    auto c = get_json("/api/tilesets/overlap/compare?from=2023&to=2024");
    EXPECT_EQ(c["counts"]["continued"], 3);
    EXPECT_EQ(c["counts"]["byOverlap"], 2);
    EXPECT_EQ(c["counts"]["byContinues"], 1);
    EXPECT_EQ(c["counts"]["new"], 2);
    EXPECT_EQ(c["counts"]["resolved"], 1);
    EXPECT_EQ(c["counts"]["grown"], 1);
    EXPECT_EQ(c["counts"]["shrunk"], 2);
    EXPECT_EQ(c["overlap"]["threshold"], 0.5);
    std::map<std::string, json> pairs;
    for (const auto& p : c["continued"]) pairs[p["to"].get<std::string>().substr(std::string("http://127.0.0.1").size())] = p;
    ASSERT_EQ(pairs.size(), 3u);
    EXPECT_EQ(pairs[powdering]["from"], "http://127.0.0.1" + flaking);
    EXPECT_EQ(pairs[powdering]["matchedBy"], "overlap");
    EXPECT_EQ(pairs[powdering]["change"], "grown");
    EXPECT_EQ(pairs[powdering]["fromConcept"], "wwt0001:qijia");
    EXPECT_NEAR(pairs[powdering]["areaChange"].get<double>(), 5.0, 1e-9);
    EXPECT_NEAR(pairs[powdering]["overlap"].get<double>(), 1.0, 1e-9);
    EXPECT_EQ(pairs[shorter]["from"], "http://127.0.0.1" + crack);
    EXPECT_EQ(pairs[shorter]["change"], "shrunk");
    EXPECT_NEAR(pairs[shorter]["lengthChange"].get<double>(), -0.5, 1e-9);
    std::set<std::string> added, resolved;
    for (const auto& a : c["new"]) added.insert(a["id"].get<std::string>().substr(std::string("http://127.0.0.1").size()));
    for (const auto& a : c["resolved"]) resolved.insert(a["id"].get<std::string>().substr(std::string("http://127.0.0.1").size()));
    EXPECT_EQ(added, (std::set<std::string>{moss, beside}));
    EXPECT_EQ(resolved, (std::set<std::string>{gone}));
    for (const auto& [to, p] : pairs)
        if (p["from"] == "http://127.0.0.1" + salt) {
            EXPECT_EQ(p["matchedBy"], "continues");
        }
    // Net change: the pairs' change plus what is new, minus what is resolved.
    EXPECT_NEAR(c["netAreaChange"].get<double>(), c["areaChange"].get<double>() + 1.0 + 1.0 - 1.0, 1e-9);
}

TEST_F(Atlas, ExportFormatsParse) {
    create("export", annotation("wwt0001:qijia", square(0, 0, 1), "2024", 3, "flaking, \"severe\" near the niche"));
    create("export", annotation("wwt0001:liexi", wkt("LINESTRING Z (0 0 0, 1 1 1)"), "2024"));
    create("export", annotation("iscs:moss", point(1, 2, 3), "2024"));

    auto ld = get(port(), "/api/tilesets/export/export?format=jsonld");
    ASSERT_EQ(ld.result_int(), 200);
    auto collection = json::parse(ld.body());
    EXPECT_EQ(collection["type"], "AnnotationCollection");
    EXPECT_EQ(collection["total"], 3);
    EXPECT_EQ(collection["first"]["items"].size(), 3u);

    auto gj = get(port(), "/api/tilesets/export/export?format=geojson");
    ASSERT_EQ(gj.result_int(), 200);
    EXPECT_EQ(header(gj, http::field::content_type), "application/geo+json");
    auto fc = json::parse(gj.body());
    EXPECT_EQ(fc["type"], "FeatureCollection");
    ASSERT_EQ(fc["features"].size(), 3u);
    std::set<std::string> types;
    for (const auto& f : fc["features"]) {
        EXPECT_EQ(f["type"], "Feature");
        EXPECT_TRUE(f.contains("geometry"));
        EXPECT_TRUE(f["properties"].is_object());
        types.insert(f["place"]["type"].get<std::string>());
        if (f["place"]["type"] == "Polygon") {
            const auto& ring = f["place"]["coordinates"][0];
            EXPECT_EQ(ring.front(), ring.back());
            EXPECT_EQ(ring[0].size(), 3u);
        }
    }
    EXPECT_EQ(types, (std::set<std::string>{"Point", "LineString", "Polygon"}));

    auto csv = get(port(), "/api/tilesets/export/export?format=csv");
    ASSERT_EQ(csv.result_int(), 200);
    EXPECT_TRUE(header(csv, http::field::content_type).starts_with("text/csv"));
    std::vector<std::string> lines;
    std::istringstream in(csv.body());
    for (std::string line; std::getline(in, line);) lines.push_back(line);
    ASSERT_EQ(lines.size(), 4u);
    EXPECT_TRUE(lines[0].starts_with("id,campaign,concept,label_en,label_zh,family,severity"));
    EXPECT_NE(csv.body().find("\"en: flaking, \"\"severe\"\" near the niche\""), std::string::npos);  // RFC 4180 quoting
    EXPECT_NE(csv.body().find("起甲"), std::string::npos);
    EXPECT_EQ(get(port(), "/api/tilesets/export/export?format=shp").result_int(), 400);
}

TEST_F(Atlas, TokensAndRoles) {
    const auto a = annotation("iscs:crack", point(0, 0, 0), "2024").dump();
    const std::string container = "/api/tilesets/auth/annotations";
    auto anonymous = call(http::verb::post, container, {}, a);
    EXPECT_EQ(anonymous.result_int(), 401);
    EXPECT_NE(header(anonymous, http::field::www_authenticate).find("Bearer"), std::string::npos);
    auto refused = call(http::verb::post, container, kReader, a);
    ASSERT_EQ(refused.result_int(), 403);
    EXPECT_EQ(json::parse(refused.body())["requiredRole"], "surveyor");
    EXPECT_EQ(json::parse(refused.body())["role"], "viewer");
    EXPECT_NE(json::parse(refused.body())["error"].get<std::string>().find("bob is a viewer"), std::string::npos);
    EXPECT_EQ(call(http::verb::post, container, {{"Authorization", "Bearer wrong"}}, a).result_int(), 401);
    EXPECT_EQ(call(http::verb::post, container, {{"Authorization", "Basic abc"}}, a).result_int(), 401);
    const auto location = create("auth", annotation("iscs:crack", point(0, 0, 0), "2024"));  // alice's
    EXPECT_EQ(get(port(), location).result_int(), 200);             // reading needs no token
    EXPECT_EQ(get(port(), container, kReader).result_int(), 200);   // nor is a viewer refused
    auto etag = header(get(port(), location), http::field::etag);
    EXPECT_EQ(call(http::verb::delete_, location, with_if_match({}, etag)).result_int(), 401);
    EXPECT_EQ(call(http::verb::delete_, location, with_if_match(kReader, etag)).result_int(), 403);
    EXPECT_EQ(call(http::verb::post, location + "/restore", kReader).result_int(), 403);
    // Another surveyor may not touch alice's annotation, whatever the method; alice and a reviewer may.
    const std::string severity3 = R"({"body": [{"purpose": "classifying", "source": "iscs:crack"}, {"purpose": "assessing", "severity": 3}]})";
    for (auto verb : {http::verb::patch, http::verb::delete_}) {
        auto r = call(verb, location, with_if_match(kOtherSurveyor, etag), severity3);
        ASSERT_EQ(r.result_int(), 403) << r.body();
        EXPECT_EQ(json::parse(r.body())["requiredRole"], "reviewer");
        EXPECT_EQ(json::parse(r.body())["role"], "surveyor");
    }
    auto own = call(http::verb::patch, location, with_if_match(kEditor, etag), severity3);
    ASSERT_EQ(own.result_int(), 200) << own.body();
    etag = header(own, http::field::etag);
    auto reviewed = call(http::verb::patch, location, with_if_match(kSecondEditor, etag), R"({"target": {"state": {"campaign": "2025"}}})");
    ASSERT_EQ(reviewed.result_int(), 200) << reviewed.body();
    EXPECT_EQ(json::parse(reviewed.body())["creator"]["name"], "alice");  // the creator stays
    etag = header(reviewed, http::field::etag);
    // A surveyor deletes its own, but only a reviewer restores.
    ASSERT_EQ(call(http::verb::delete_, location, with_if_match(kEditor, etag)).result_int(), 204);
    auto restore = call(http::verb::post, location + "/restore", kEditor);
    EXPECT_EQ(restore.result_int(), 403);
    EXPECT_EQ(json::parse(restore.body())["requiredRole"], "reviewer");
    EXPECT_EQ(call(http::verb::post, location + "/restore", kAdmin).result_int(), 200);
    auto log = get_json(location + "/revisions");
    ASSERT_EQ(log["total"], 5);
    EXPECT_EQ(log["items"][2]["author"], "chen");
    EXPECT_EQ(log["items"][4]["author"], "root");
}

TEST_F(Atlas, WhoAmI) {
    auto me = [&](const Headers& h, unsigned short p = 0) {
        auto r = call(http::verb::get, "/api/me", h, std::nullopt, p);
        EXPECT_EQ(r.result_int(), 200) << r.body();
        return json::parse(r.body());
    };
    auto can = [](const json& j) {
        std::string out;
        for (const char* k : {"read", "create", "editOwn", "editAny", "restore", "admin"}) out += j["can"][k].get<bool>() ? '1' : '0';
        return out;
    };
    const auto nobody = me({});
    EXPECT_EQ(nobody["authenticated"], false);
    EXPECT_TRUE(nobody["user"].is_null());
    EXPECT_EQ(nobody["role"], "viewer");
    EXPECT_EQ(can(nobody), "100000");
    EXPECT_EQ(me(kReader)["role"], "viewer");
    EXPECT_EQ(can(me(kReader)), "100000");
    const auto alice = me(kEditor);
    EXPECT_EQ(alice["authenticated"], true);
    EXPECT_EQ(alice["user"], "alice");
    EXPECT_EQ(alice["role"], "surveyor");
    EXPECT_EQ(can(alice), "111000");
    EXPECT_EQ(me(kSecondEditor)["role"], "reviewer");
    EXPECT_EQ(can(me(kSecondEditor)), "111110");
    EXPECT_EQ(me(kAdmin)["role"], "admin");
    EXPECT_EQ(can(me(kAdmin)), "111111");
    EXPECT_EQ(call(http::verb::get, "/api/me", {{"Authorization", "Bearer wrong"}}).result_int(), 401);

    // With public-read off, reading needs a token (of any role), and /api/me says so.
    auto private_args = args("private.db");
    private_args.insert(private_args.end(), {"--public-read", "false"});
    ServerProcess server(private_args);
    ASSERT_NE(server.port(), 0) << server.line();
    const auto closed = me({}, server.port());
    EXPECT_EQ(closed["authenticated"], false);
    EXPECT_TRUE(closed["role"].is_null());
    EXPECT_EQ(can(closed), "000000");
    EXPECT_EQ(can(me(kReader, server.port())), "100000");
    EXPECT_EQ(call(http::verb::get, "/api/tilesets/auth/annotations", {}, std::nullopt, server.port()).result_int(), 401);
    EXPECT_EQ(call(http::verb::get, "/api/tilesets/auth/statistics", {}, std::nullopt, server.port()).result_int(), 401);
    EXPECT_EQ(call(http::verb::get, "/api/tilesets/auth/annotations", kReader, std::nullopt, server.port()).result_int(), 200);
}

TEST(AtlasOptions, RolesAndPublicReadFromFilesAndFlags) {
    const auto dir = fs::temp_directory_path() / ("tessera-roles-test-" + std::to_string(getpid()));
    auto parse = [&](const std::string& tokens, std::vector<std::string> extra = {}) {
        write_file(dir / "tokens.json", tokens);
        std::vector<std::string> a{"--tilesets", dir.string(), "--db", (dir / "x.db").string(), "--port", "0", "--tokens",
                                   (dir / "tokens.json").string()};
        a.insert(a.end(), extra.begin(), extra.end());
        return tessera::server::parse_options(a);
    };
    using tessera::server::Role;
    const auto ok = parse(R"([{"token": "a", "user": "li", "role": "surveyor"}, {"token": "b", "user": "wang", "role": "reviewer"}])");
    ASSERT_TRUE(ok.options) << ok.message;
    EXPECT_EQ(ok.options->tokens.at(0).role, Role::surveyor);
    EXPECT_EQ(ok.options->tokens.at(1).role, Role::reviewer);
    EXPECT_TRUE(ok.options->public_read);
    const auto closed = parse(R"([{"token": "a", "user": "li", "role": "viewer"}])", {"--public-read", "false"});
    ASSERT_TRUE(closed.options) << closed.message;
    EXPECT_FALSE(closed.options->public_read);
    // The old names are refused with the new ones, so a stale tokens file is fixed, not half-read.
    const auto editor = parse(R"([{"token": "a", "user": "li", "role": "editor"}])");
    EXPECT_FALSE(editor.options);
    EXPECT_EQ(editor.exit_code, 2);
    EXPECT_NE(editor.message.find("token 1: role must be viewer, surveyor, reviewer or admin, not \"editor\" (editor is now surveyor"),
              std::string::npos) << editor.message;
    EXPECT_NE(parse(R"([{"token": "a", "user": "li", "role": "reader"}])").message.find("reader is now viewer"), std::string::npos);
    fs::remove_all(dir);
}

TEST_F(Atlas, BadInputGetsClearErrors) {
    const std::string container = "/api/tilesets/errors/annotations";
    auto message = [&](const std::string& body) {
        auto r = call(http::verb::post, container, kEditor, body);
        EXPECT_EQ(r.result_int(), 400) << body;
        return json::parse(r.body())["error"].get<std::string>();
    };
    EXPECT_NE(message("{\"body\": [").find("malformed JSON"), std::string::npos);
    EXPECT_NE(message(annotation("wwt0001:nope", point(0, 0, 0), "2024").dump()).find("unknown concept \"wwt0001:nope\""),
              std::string::npos);
    EXPECT_NE(message(annotation("wwt0001:liexi", wkt("LINESTRING Z (0 0 0)"), "2024").dump()).find("target.selector.value"),
              std::string::npos);
    EXPECT_NE(message(annotation("wwt0001:liexi", wkt("POLYGON Z ((0 0 0, 1 0 0, 1 1 0, 0 1 0))"), "2024").dump()).find("not closed"),
              std::string::npos);
    EXPECT_NE(message(annotation("wwt0001:liexi", wkt("LINESTRING Z (0 0 0, 1 0 inf)"), "2024").dump()).find("target.selector.value"),
              std::string::npos);
    EXPECT_NE(message(annotation("wwt0001:liexi", point(0, 0, 0), "2024", 9).dump()).find("body[1].severity"), std::string::npos);
    auto no_campaign = annotation("wwt0001:liexi", point(0, 0, 0), "2024");
    no_campaign["target"]["state"].erase("campaign");
    EXPECT_NE(message(no_campaign.dump()).find("target.state.campaign"), std::string::npos);
    EXPECT_NE(message("[1, 2]").find("annotation"), std::string::npos);

    EXPECT_EQ(call(http::verb::post, "/api/tilesets/nosuch/annotations", kEditor, annotation("iscs:crack", point(0, 0, 0), "1").dump())
                  .result_int(), 404);
    EXPECT_EQ(get(port(), "/api/tilesets/nosuch/statistics").result_int(), 404);
    EXPECT_EQ(call(http::verb::delete_, "/api/tilesets/errors/annotations", kEditor).result_int(), 405);

    // Larger than the 1 MiB body limit: 413 before any parsing.
    const std::string huge = "{\"pad\": \"" + std::string(2 * 1024 * 1024, 'x') + "\"}";
    auto raw = Connection(port()).raw("POST " + container + " HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer editor-secret\r\n"
                                      "Content-Type: application/json\r\nContent-Length: " + std::to_string(huge.size()) +
                                      "\r\n\r\n" + huge);
    EXPECT_TRUE(raw.starts_with("HTTP/1.1 413")) << raw.substr(0, 40);
    EXPECT_EQ(get(port(), "/api/health").result_int(), 200);
}

TEST_F(Atlas, VocabularyAndPreflight) {
    auto v = get_json("/api/vocabulary");
    EXPECT_EQ(v["families"].size(), 5u);
    bool found = false;
    for (const auto& c : v["concepts"])
        if (c["id"] == "site:bat-guano") found = c["family"] == "iscs:discoloration-deposit";
    EXPECT_TRUE(found);
    auto p = call(http::verb::options, "/api/annotations/abc",
                  {{"Origin", "https://viewer.example"}, {"Access-Control-Request-Method", "PATCH"}});
    EXPECT_EQ(p.result_int(), 204);
    for (const char* m : {"PUT", "PATCH", "DELETE"})
        EXPECT_NE(header(p, http::field::access_control_allow_methods).find(m), std::string::npos) << m;
}

TEST_F(Atlas, ReopeningTheDatabaseKeepsEverything) {
    std::string location, etag;
    {
        ServerProcess first(args("reopen.db"));
        ASSERT_NE(first.port(), 0) << first.line();
        location = create("crud", annotation("wwt0001:sujian", square(0, 0, 1), "2022", 4), first.port());
        auto r = Connection(first.port()).send(http::verb::get, location);
        etag = header(r, http::field::etag);
        EXPECT_EQ(first.stop(), 0);
    }
    ServerProcess second(args("reopen.db"));
    ASSERT_NE(second.port(), 0) << second.line();
    auto r = Connection(second.port()).send(http::verb::get, location);
    ASSERT_EQ(r.result_int(), 200);
    EXPECT_EQ(header(r, http::field::etag), etag);
    EXPECT_EQ(json::parse(r.body())["body"][0]["source"], "wwt0001:sujian");
    auto health = json::parse(Connection(second.port()).send(http::verb::get, "/api/health").body());
    EXPECT_EQ(health["db"], "ok");
    auto revisions = json::parse(Connection(second.port()).send(http::verb::get, location + "/revisions").body());
    EXPECT_EQ(revisions["total"], 1);
}

TEST_F(Atlas, VersionOneDatabaseIsMigratedInPlace) {
    // A file written by tessera-serve v1: only meta(schema_version = 1), no migrations table.
    const auto file = dir_ / "v1.db";
    sqlite3* db = nullptr;
    ASSERT_EQ(sqlite3_open(file.c_str(), &db), SQLITE_OK);
    ASSERT_EQ(sqlite3_exec(db, "PRAGMA journal_mode=WAL; CREATE TABLE meta(key TEXT PRIMARY KEY, value TEXT);"
                               "INSERT INTO meta VALUES('schema_version', '1'); INSERT INTO meta VALUES('site', 'kept');",
                           nullptr, nullptr, nullptr), SQLITE_OK);
    sqlite3_close(db);
    {
        ServerProcess s(args("v1.db"));
        ASSERT_NE(s.port(), 0) << s.line();
        EXPECT_EQ(json::parse(Connection(s.port()).send(http::verb::get, "/api/health").body())["db"], "ok");
        create("crud", annotation("iscs:crack", point(0, 0, 0), "2024"), s.port());
    }
    ASSERT_EQ(sqlite3_open(file.c_str(), &db), SQLITE_OK);
    std::vector<std::string> rows;
    sqlite3_exec(db, "SELECT version || ':' || name FROM schema_migrations ORDER BY version; SELECT value FROM meta WHERE key IN ('site', 'schema_version') ORDER BY key",
                 [](void* out, int, char** values, char**) {
                     static_cast<std::vector<std::string>*>(out)->push_back(values[0]);
                     return 0;
                 },
                 &rows, nullptr);
    sqlite3_close(db);
    EXPECT_EQ(rows, (std::vector<std::string>{"1:meta table", "2:annotation store",
                                              "3:listing documents, stored geometry, counts, purges",
                                              "4:spatial index of live annotations per tileset", "4", "kept"}));
}

TEST_F(Atlas, EveryAcknowledgedWriteSurvivesKillNine) {
    auto server = std::make_unique<ServerProcess>(args("durable.db"));
    ASSERT_NE(server->port(), 0) << server->line();
    const auto p = server->port();
    std::atomic<bool> stop{false};
    std::mutex mutex;
    std::vector<std::string> acknowledged;
    std::vector<std::thread> clients;
    for (int c = 0; c < 8; ++c)
        clients.emplace_back([&, c] {
            try {
                Connection connection(p);
                for (int i = 0; !stop; ++i) {
                    auto r = connection.send(http::verb::post, "/api/tilesets/crud/annotations", kEditor,
                                             annotation("iscs:crack", point(c, i, 0), "burst").dump());
                    if (r.result_int() != 201) break;
                    std::lock_guard lock(mutex);
                    acknowledged.push_back(header(r, http::field::location));
                }
            } catch (const std::exception&) {
                // the server died under us: expected
            }
        });
    while (true) {
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
        std::lock_guard lock(mutex);
        if (acknowledged.size() >= 40) break;
    }
    server->kill_hard();
    stop = true;
    for (auto& t : clients) t.join();
    ServerProcess restarted(args("durable.db"));
    ASSERT_NE(restarted.port(), 0) << restarted.line();
    for (const auto& location : acknowledged)
        EXPECT_EQ(Connection(restarted.port()).send(http::verb::get, location).result_int(), 200) << location;
    auto listing = json::parse(Connection(restarted.port()).send(http::verb::get, "/api/tilesets/crud/annotations?campaign=burst&limit=1").body());
    EXPECT_GE(listing["partOf"]["total"].get<std::size_t>(), acknowledged.size());
}

TEST_F(Atlas, GeoJsonIsLonLatWhenTheTilesetIsGeoreferenced) {
    create("geo", annotation("iscs:crack", point(0, 0, 0), "2024"));
    create("geo", annotation("iscs:crack", wkt("LINESTRING Z (0 0 0, 0 1000 10)"), "2024"));
    auto fc = json::parse(get(port(), "/api/tilesets/geo/export?format=geojson").body());
    ASSERT_EQ(fc["features"].size(), 2u);
    const auto& origin = fc["features"][0]["geometry"]["coordinates"];
    EXPECT_NEAR(origin[0].get<double>(), 116.0, 1e-9);
    EXPECT_NEAR(origin[1].get<double>(), 40.0, 1e-9);
    EXPECT_NEAR(origin[2].get<double>(), 0.0, 1e-6);
    const auto& north = fc["features"][1]["geometry"]["coordinates"][1];
    EXPECT_NEAR(north[0].get<double>(), 116.0, 1e-6);
    EXPECT_NEAR(north[1].get<double>(), 40.0 + 1000.0 / 111034.0, 2e-5);  // ~111.03 km per degree of latitude at 40°
    EXPECT_NEAR(north[2].get<double>(), 10.0, 0.2);
    EXPECT_EQ(fc["features"][1]["place"]["coordinates"][1][1], 1000.0);  // the local frame stays in place
    // Without a root transform there is no RFC 7946 geometry, only the local place.
    create("errors", annotation("iscs:crack", point(0, 0, 0), "geo-check"));
    auto errors = json::parse(get(port(), "/api/tilesets/errors/export?format=geojson").body());  // outlives the loop
    for (const auto& f : errors["features"]) EXPECT_TRUE(f["geometry"].is_null());
}

TEST_F(Atlas, VersionTwoDatabaseKeepsItsAnnotationsThroughMigrationThree) {
    // A file written with schema 2: the annotation's JSON in annotations.body.
    const auto file = dir_ / "v2.db";
    sqlite3* db = nullptr;
    ASSERT_EQ(sqlite3_open(file.c_str(), &db), SQLITE_OK);
    const char* v2 = R"sql(
PRAGMA journal_mode=WAL;
CREATE TABLE meta(key TEXT PRIMARY KEY, value TEXT);
INSERT INTO meta VALUES('schema_version', '2');
CREATE TABLE schema_migrations(version INTEGER PRIMARY KEY, name TEXT NOT NULL, applied_at TEXT NOT NULL);
INSERT INTO schema_migrations VALUES(1, 'meta table', '2026-01-01T00:00:00Z'), (2, 'annotation store', '2026-01-01T00:00:00Z');
CREATE TABLE annotations(seq INTEGER PRIMARY KEY, id TEXT NOT NULL UNIQUE, tileset TEXT NOT NULL, revision INTEGER NOT NULL,
  deleted INTEGER NOT NULL DEFAULT 0, concept TEXT NOT NULL, family TEXT NOT NULL, campaign TEXT NOT NULL, creator TEXT NOT NULL,
  created TEXT NOT NULL, modified TEXT NOT NULL, severity INTEGER NOT NULL, continues TEXT, search_text TEXT NOT NULL,
  geometry_type TEXT NOT NULL, length REAL NOT NULL, area REAL NOT NULL, minx REAL NOT NULL, miny REAL NOT NULL, minz REAL NOT NULL,
  maxx REAL NOT NULL, maxy REAL NOT NULL, maxz REAL NOT NULL, body TEXT NOT NULL);
CREATE INDEX annotations_tileset ON annotations(tileset, deleted, seq);
CREATE INDEX annotations_campaign ON annotations(tileset, campaign);
CREATE INDEX annotations_continues ON annotations(continues);
CREATE VIRTUAL TABLE annotation_boxes USING rtree(seq, minx, maxx, miny, maxy, minz, maxz);
CREATE TABLE revisions(seq INTEGER PRIMARY KEY, annotation_seq INTEGER NOT NULL REFERENCES annotations(seq), revision INTEGER NOT NULL,
  action TEXT NOT NULL, author TEXT NOT NULL, at TEXT NOT NULL, snapshot TEXT NOT NULL, UNIQUE(annotation_seq, revision));
CREATE TRIGGER revisions_no_update BEFORE UPDATE ON revisions BEGIN SELECT RAISE(ABORT, 'revisions are append-only'); END;
CREATE TRIGGER revisions_no_delete BEFORE DELETE ON revisions BEGIN SELECT RAISE(ABORT, 'revisions are append-only'); END;
INSERT INTO annotations VALUES(1, 'old1', 'tiles', 1, 0, 'iscs:crack', 'iscs:cracks-deformation', '2019', 'alice',
  '2019-05-01T00:00:00.000Z', '2019-05-01T00:00:00.000Z', 0, '', 'crack 2019', 'Point', 0, 0, 0.5, 0.5, 0.125, 0.5, 0.5, 0.125,
  '{"body":[{"purpose":"classifying","source":"iscs:crack","type":"SpecificResource"}],"measurement":{"area":0.0,"length":0.0,"method":"vertices","unit":"m"},"motivation":"assessing","target":{"selector":{"type":"PointSelector","x":0.5,"y":0.5,"z":0.125},"source":"/tilesets/tiles/tileset.json","state":{"campaign":"2019","type":"TimeState"},"type":"SpecificResource"},"type":"Annotation"}');
INSERT INTO annotations VALUES(2, 'old2', 'tiles', 1, 0, 'iscs:crack', 'iscs:cracks-deformation', '2021', 'alice',
  '2021-05-01T00:00:00.000Z', '2021-05-01T00:00:00.000Z', 0, 'old1', 'crack 2021', 'LineString', 2, 0, 9.5, 0, 0, 11.5, 0, 0,
  '{"body":[{"purpose":"classifying","source":"iscs:crack","type":"SpecificResource"}],"continues":"old1","measurement":{"area":0.0,"length":2.0,"method":"vertices","unit":"m"},"motivation":"assessing","target":{"selector":{"type":"WktSelector","value":"LINESTRING Z (9.5 0 0, 11.5 0 0)"},"source":"/tilesets/tiles/tileset.json","state":{"campaign":"2021","type":"TimeState"},"type":"SpecificResource"},"type":"Annotation"}');
INSERT INTO annotation_boxes VALUES(1, 0.5, 0.5, 0.5, 0.5, 0.125, 0.125), (2, 9.5, 11.5, 0, 0, 0, 0);
INSERT INTO revisions(annotation_seq, revision, action, author, at, snapshot) VALUES(1, 1, 'create', 'alice', '2019-05-01T00:00:00.000Z', '{}'),
  (2, 1, 'create', 'alice', '2021-05-01T00:00:00.000Z', '{}');
)sql";
    ASSERT_EQ(sqlite3_exec(db, v2, nullptr, nullptr, nullptr), SQLITE_OK) << sqlite3_errmsg(db);
    sqlite3_close(db);
    ServerProcess s(args("v2.db"));
    ASSERT_NE(s.port(), 0) << s.line();
    auto fetch = [&](const std::string& target) {
        auto r = Connection(s.port()).send(http::verb::get, target);
        EXPECT_EQ(r.result_int(), 200) << target << ": " << r.body();
        return json::parse(r.body());
    };
    const auto one = fetch("/api/annotations/old1");
    EXPECT_EQ(one["creator"]["name"], "alice");
    EXPECT_EQ(one["target"]["selector"]["x"], 0.5);
    EXPECT_EQ(one["created"], "2019-05-01T00:00:00.000Z");
    auto two = fetch("/api/annotations/old2");
    // Read before it was measured on this tileset: measured again in the background, which
    // records the tileset's version.
    for (int attempt = 0; !two["measurement"].contains("tilesetVersion"); ++attempt) {
        ASSERT_LT(attempt, 200) << "not measured again in 10 s";
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
        two = fetch("/api/annotations/old2");
    }
    EXPECT_EQ(two["continues"], "http://127.0.0.1/api/annotations/old1");
    EXPECT_EQ(fetch("/api/tilesets/tiles/annotations")["partOf"]["total"], 2);  // the live count of the tileset
    EXPECT_EQ(fetch("/api/tilesets/tiles/annotations")["items"][1], two);
    // The stored geometry (WKT) answers the exact tile tests: the point lies in root/0/0, the line crosses root/1.
    EXPECT_EQ(fetch("/api/tilesets/tiles/annotations?tile=root/0/0")["items"][0]["id"], one["id"]);
    EXPECT_EQ(fetch("/api/tilesets/tiles/annotations?tile=root/1")["items"][0]["id"], two["id"]);
    EXPECT_EQ(fetch("/api/tilesets/tiles/annotations?bbox=9,-1,-1,10,1,1")["partOf"]["total"], 1);
}

// The listing writes each item from the stored JSON without parsing it; it must be the same
// annotation a GET of it gives, continues link and all.
TEST_F(Atlas, ListingItemsAreTheAnnotationsAsReadOneByOne) {
    const auto first = create("listing", annotation("wwt0001:qijia", square(0, 0, 1), "2023", 2, "起甲，\"东壁\" \\ 下部"));
    const auto second = create("listing", annotation("iscs:crack", wkt("LINESTRING Z (0 0 0, 0.5 0 0.25)"), "2024", 0, "", first));
    const auto third = create("listing", annotation("iscs:crack", point(0.1, 0.2, 0.3), "2024"));
    const auto page = get_json("/api/tilesets/listing/annotations");
    ASSERT_EQ(page["items"].size(), 3u);
    EXPECT_EQ(page["items"][0], get_json(first));
    EXPECT_EQ(page["items"][1], get_json(second));
    EXPECT_EQ(page["items"][2], get_json(third));
    EXPECT_EQ(page["items"][1]["continues"], "http://127.0.0.1" + first);
    EXPECT_EQ(page["items"][0]["body"][1]["value"], "起甲，\"东壁\" \\ 下部");
    // The host a client used is the base of every id; one that is no host[:port] is refused.
    auto other = get(port(), "/api/tilesets/listing/annotations?limit=1", {{"Host", "atlas.example.org:8080"}});
    ASSERT_EQ(other.result_int(), 200) << other.body();
    EXPECT_EQ(json::parse(other.body())["items"][0]["id"], "http://atlas.example.org:8080" + first);
    EXPECT_EQ(get(port(), "/api/tilesets/listing/annotations?limit=1", {{"Host", "a\"b"}}).result_int(), 400);
}

TEST_F(Atlas, WebAnnotationProtocolHeadersAndPreferences) {
    std::vector<std::string> made;
    for (int i = 0; i < 3; ++i) made.push_back(create("prefer", annotation("iscs:crack", point(i, 0, 0), "2024")));
    const std::string container = "/api/tilesets/prefer/annotations";
    auto page = get(port(), container + "?limit=2");
    ASSERT_EQ(page.result_int(), 200);
    const auto link = header(page, http::field::link);
    EXPECT_NE(link.find("<http://www.w3.org/ns/ldp#BasicContainer>; rel=\"type\""), std::string::npos) << link;
    EXPECT_NE(link.find("<http://www.w3.org/TR/annotation-protocol/>; rel=\"http://www.w3.org/ns/ldp#constrainedBy\""), std::string::npos);
    EXPECT_NE(header(page, http::field::vary).find("Prefer"), std::string::npos);
    EXPECT_NE(header(page, http::field::vary).find("Accept"), std::string::npos);
    EXPECT_NE(header(page, http::field::allow).find("POST"), std::string::npos);
    EXPECT_NE(header(page, http::field::accept_post).find("application/ld+json"), std::string::npos);
    const auto etag = header(page, http::field::etag);
    EXPECT_FALSE(etag.empty());
    auto body = json::parse(page.body());
    EXPECT_EQ(body["type"], "AnnotationPage");
    EXPECT_EQ(header(page, http::field::content_location), body["id"]);
    EXPECT_EQ(body["partOf"]["type"], json::array({"BasicContainer", "AnnotationCollection"}));
    EXPECT_EQ(header(get(port(), container + "?limit=2"), http::field::etag), etag);  // same content, same validator

    // PreferMinimalContainer: the container's description, no annotations.
    const std::string ldp = "return=representation;include=\"http://www.w3.org/ns/ldp#PreferMinimalContainer\"";
    auto minimal = get(port(), container + "?limit=2", {{"Prefer", ldp}});
    ASSERT_EQ(minimal.result_int(), 200);
    EXPECT_EQ(header(minimal, http::field::preference_applied), "return=representation");
    auto m = json::parse(minimal.body());
    EXPECT_EQ(m["type"], json::array({"BasicContainer", "AnnotationCollection"}));
    EXPECT_EQ(m["total"], 3);
    EXPECT_FALSE(m.contains("items"));
    EXPECT_EQ(header(minimal, http::field::content_location), m["id"]);
    EXPECT_TRUE(m["first"].is_string());
    auto last = json::parse(get(port(), m["last"].get<std::string>().substr(16)).body());
    EXPECT_EQ(last["items"].size(), 1u);
    EXPECT_TRUE(last.contains("prev"));

    // PreferContainedIRIs: the first page embedded, its items (and the next page's) as IRIs.
    auto iris = json::parse(get(port(), container + "?limit=2", {{"Prefer", "return=representation; include=\"http://www.w3.org/ns/oa#PreferContainedIRIs\""}}).body());
    ASSERT_EQ(iris["first"]["items"].size(), 2u);
    EXPECT_EQ(iris["first"]["items"][0], "http://127.0.0.1" + made[0]);
    auto next = json::parse(get(port(), iris["first"]["next"].get<std::string>().substr(16)).body());
    EXPECT_EQ(next["items"], json::array({"http://127.0.0.1" + made[2]}));
    // PreferContainedDescriptions: the first page embedded with whole annotations.
    auto full = json::parse(get(port(), container, {{"Prefer", "return=representation;include=\"http://www.w3.org/ns/oa#PreferContainedDescriptions\""}}).body());
    EXPECT_EQ(full["first"]["items"][1], get_json(made[1]));

    // One annotation: its Link type, Vary and Allow; a DELETE answers 204 with the new ETag.
    auto one = get(port(), made[0]);
    EXPECT_EQ(header(one, http::field::link), "<http://www.w3.org/ns/ldp#Resource>; rel=\"type\"");
    EXPECT_NE(header(one, http::field::vary).find("Accept"), std::string::npos);
    EXPECT_NE(header(one, http::field::allow).find("DELETE"), std::string::npos);
    auto del = call(http::verb::delete_, made[0], with_if_match(kEditor, header(one, http::field::etag)));
    EXPECT_EQ(del.result_int(), 204);
    EXPECT_TRUE(del.body().empty());
    EXPECT_NE(header(del, http::field::etag), header(one, http::field::etag));
    EXPECT_NE(header(get(port(), container + "?limit=2"), http::field::etag), etag);  // the listing changed
}

TEST_F(Atlas, PurgeRemovesDeletedAnnotationsForGood) {
    const auto kept = create("purge", annotation("iscs:crack", point(0, 0, 0), "2024"));
    const auto gone = create("purge", annotation("iscs:crack", point(1, 0, 0), "2024"));
    const auto undeleted = create("purge", annotation("iscs:crack", point(2, 0, 0), "2024"));
    for (const auto& l : {gone, undeleted})
        ASSERT_EQ(call(http::verb::delete_, l, with_if_match(kEditor, header(get(port(), l), http::field::etag))).result_int(), 204);
    ASSERT_EQ(call(http::verb::post, undeleted + "/restore", kSecondEditor).result_int(), 200);
    const std::string purge = "/api/tilesets/purge/purge";
    EXPECT_EQ(call(http::verb::post, purge, kEditor, R"({"before": "2999-01-01"})").result_int(), 403);
    EXPECT_EQ(call(http::verb::post, purge, {}, R"({"before": "2999-01-01"})").result_int(), 401);
    auto bad = call(http::verb::post, purge, kAdmin, R"({"before": "soon"})");
    EXPECT_EQ(bad.result_int(), 400);
    EXPECT_NE(json::parse(bad.body())["error"].get<std::string>().find("before"), std::string::npos);
    EXPECT_EQ(call(http::verb::post, purge, kAdmin).result_int(), 400);
    // Deleted after the date given: kept, and still restorable.
    auto none = call(http::verb::post, purge, kAdmin, R"({"before": "2000-01-01"})");
    ASSERT_EQ(none.result_int(), 200) << none.body();
    EXPECT_EQ(json::parse(none.body())["purged"], 0);
    EXPECT_EQ(get(port(), gone).result_int(), 410);
    auto done = call(http::verb::post, purge, kAdmin, R"({"before": "2999-01-01"})");
    ASSERT_EQ(done.result_int(), 200) << done.body();
    const auto d = json::parse(done.body());
    EXPECT_EQ(d["purged"], 1);
    EXPECT_EQ(d["ids"], json::array({gone.substr(std::string("/api/annotations/").size())}));
    EXPECT_EQ(get(port(), gone).result_int(), 404);
    EXPECT_EQ(get(port(), gone + "/revisions").result_int(), 404);
    EXPECT_EQ(call(http::verb::post, gone + "/restore", kSecondEditor).result_int(), 404);
    EXPECT_EQ(get(port(), kept).result_int(), 200);
    EXPECT_EQ(get_json(undeleted + "/revisions")["total"], 3);  // create, delete, restore: untouched
    EXPECT_EQ(get_json("/api/tilesets/purge/annotations")["partOf"]["total"], 2);
    EXPECT_EQ(json::parse(call(http::verb::post, purge, kAdmin, R"({"before": "2999-01-01"})").body())["purged"], 0);
}

TEST_F(Atlas, DefaultZoneNamesAreUnique) {
    create("shared", annotation("iscs:crack", point(-5, 0, 0), "2024"));
    create("shared", annotation("iscs:crack", point(0, 0, 0), "2024"));
    create("shared", annotation("iscs:crack", point(5, 0, 0), "2024"));
    std::set<std::string> names;
    const auto stats = get_json("/api/tilesets/shared/statistics");
    for (const auto& r : stats["byZone"])
        if (!r["zone"].is_null()) names.insert(r["zone"].get<std::string>());
    EXPECT_EQ(names, (std::set<std::string>{"root/0", "root/1", "Other"}));
    EXPECT_EQ(get_json("/api/tilesets/shared/annotations?zone=root/1")["partOf"]["total"], 1);
}

}  // namespace

// The box query is answered by the spatial index alone: it must follow every write (deletes,
// restores, moves, purges), keep tilesets apart, and stay exact at its float32 faces.
TEST_F(Atlas, BoxQueriesFollowEveryWriteAndAreExactAtTheFaces) {
    const std::string base = "/api/tilesets/boxes/annotations?bbox=";
    auto total = [&](const std::string& box, const std::string& tileset = "boxes") {
        return get_json("/api/tilesets/" + tileset + "/annotations?bbox=" + box)["partOf"]["total"].get<int>();
    };
    // 0.1 is not a float32: the index rounds its box outwards, the answer must not.
    const auto near = create("boxes", annotation("iscs:crack", point(0.1, 0.2, 0.3), "2024"));
    EXPECT_EQ(total("0.1,0.2,0.3,1,1,1"), 1);
    EXPECT_EQ(total("0.10000000000001,0,0,1,1,1"), 0);
    EXPECT_EQ(total("0,0,0,0.09999999999999,1,1"), 0);
    EXPECT_EQ(total("0,0,0.30000000000001,1,1,1"), 0);
    EXPECT_EQ(total("-1,-1,-1,0.1,0.2,0.3"), 1);
    // The same place in another tileset is not counted here.
    EXPECT_EQ(total("0,0,0,1,1,1", "boxes2"), 0);  // no annotation there yet
    create("boxes2", annotation("iscs:crack", point(0.1, 0.2, 0.3), "2024"));
    EXPECT_EQ(total("0,0,0,1,1,1"), 1);
    EXPECT_EQ(total("0,0,0,1,1,1", "boxes2"), 1);
    // Deleted: gone from the answer; restored: back.
    const auto second = create("boxes", annotation("iscs:flaking", square(0.5, 0.5, 0.2), "2024"));
    EXPECT_EQ(total("0,-1,0,1,1,1"), 2);
    ASSERT_EQ(call(http::verb::delete_, second, with_if_match(kEditor, header(get(port(), second), http::field::etag))).result_int(), 204);
    EXPECT_EQ(total("0,-1,0,1,1,1"), 1);
    auto page = get_json(base + "0,-1,0,1,1,1");
    ASSERT_EQ(page["items"].size(), 1u);
    EXPECT_EQ(page["items"][0]["id"], "http://127.0.0.1" + near);
    ASSERT_EQ(call(http::verb::post, second + "/restore", kSecondEditor).result_int(), 200);
    EXPECT_EQ(total("0,-1,0,1,1,1"), 2);
    // Moved: found at its new place only.
    auto moved = annotation("iscs:crack", point(7, 7, 7), "2024");
    ASSERT_EQ(call(http::verb::put, near, with_if_match(kEditor, header(get(port(), near), http::field::etag)), moved.dump()).result_int(), 200);
    EXPECT_EQ(total("0,0.1,0,1,1,1"), 0);
    EXPECT_EQ(total("6.5,6.5,6.5,7.5,7.5,7.5"), 1);
    // Paging over the index's answer: oldest first, every match once.
    std::vector<std::string> made;
    for (int i = 0; i < 5; ++i) made.push_back(create("boxes", annotation("iscs:crack", point(20 + 0.01 * i, 0, 0), "2024")));
    std::vector<std::string> seen;
    for (std::string next = base + "19,-1,-1,21,1,1&limit=2"; !next.empty();) {
        const auto p = get_json(next.substr(next.find("/api/")));
        EXPECT_EQ(p["partOf"]["total"], 5);
        for (const auto& item : p["items"]) seen.push_back(item["id"].get<std::string>().substr(std::string("http://127.0.0.1").size()));
        next = p.value("next", "");
    }
    EXPECT_EQ(seen, made);
    const auto beyond = get_json(base + "19,-1,-1,21,1,1&limit=2&page=7");  // past the last page
    EXPECT_EQ(beyond["partOf"]["total"], 5);
    EXPECT_TRUE(beyond["items"].empty());
    // Purged: deleted for good, and not found by the index either.
    ASSERT_EQ(call(http::verb::delete_, made[0], with_if_match(kEditor, header(get(port(), made[0]), http::field::etag))).result_int(), 204);
    ASSERT_EQ(call(http::verb::post, "/api/tilesets/boxes/purge", kAdmin, R"({"before": "2999-01-01"})").result_int(), 200);
    EXPECT_EQ(total("19,-1,-1,21,1,1"), 4);
}
