// PostgreSQL only (registered in the *_pg set): migrations that replicas starting together apply
// once, an older database migrated in place, and two tessera-serve replicas on one database and
// one tileset folder, written through both at once and read back through either.
#include "test_database.hpp"

#include "tessera/server/annotation_store.hpp"

#include <libpq-fe.h>
#include <nlohmann/json.hpp>
#include <gtest/gtest.h>

#include <atomic>
#include <future>
#include <map>
#include <set>
#include <thread>

namespace {

using namespace tessera::test;
using nlohmann::json;
using Headers = std::vector<std::pair<std::string, std::string>>;

// The rows of a query, each row's columns joined by '|'.
std::vector<std::string> pg_rows(const std::string& uri, const std::string& sql) {
    std::unique_ptr<PGconn, void (*)(PGconn*)> conn(PQconnectdb(uri.c_str()), PQfinish);
    if (PQstatus(conn.get()) != CONNECTION_OK) throw std::runtime_error(PQerrorMessage(conn.get()));
    std::unique_ptr<PGresult, void (*)(PGresult*)> res(PQexec(conn.get(), sql.c_str()), PQclear);
    if (PQresultStatus(res.get()) != PGRES_TUPLES_OK) throw std::runtime_error(sql + ": " + PQresultErrorMessage(res.get()));
    std::vector<std::string> out;
    for (int i = 0; i < PQntuples(res.get()); ++i) {
        std::string row;
        for (int j = 0; j < PQnfields(res.get()); ++j) row += (j ? "|" : "") + std::string(PQgetvalue(res.get(), i, j));
        out.push_back(row);
    }
    return out;
}

json point_annotation(double x, double y, double z, const std::string& description) {
    return {{"type", "Annotation"},
            {"motivation", "assessing"},
            {"body", {{{"type", "SpecificResource"}, {"purpose", "classifying"}, {"source", "iscs:crack"}},
                      {{"type", "TextualBody"}, {"purpose", "describing"}, {"value", description}, {"language", "en"}}}},
            {"target", {{"selector", {{"type", "PointSelector"}, {"x", x}, {"y", y}, {"z", z}}},
                        {"state", {{"type", "TimeState"}, {"campaign", "2025"}}}}}};
}

class Pg : public ::testing::Test {
protected:
    void SetUp() override {
        if (!testing_postgresql()) GTEST_SKIP() << "needs PostgreSQL: run as the *_pg tests (ctest -L server-postgresql)";
        dir_ = fs::temp_directory_path() / ("tessera-pg-test-" + std::to_string(getpid()));
        fs::remove_all(dir_);
        write_file(dir_ / "tilesets/site/tileset.json", R"({"asset": {"version": "1.1"}, "geometricError": 1, "root": {}})");
        json tokens = json::array({{{"token", "reviewer"}, {"user", "chen"}, {"role", "reviewer"}}});
        for (int c = 0; c < 16; ++c) tokens.push_back({{"token", "client-" + std::to_string(c)}, {"user", "surveyor" + std::to_string(c)}, {"role", "surveyor"}});
        write_file(dir_ / "tokens.json", tokens.dump());
    }
    void TearDown() override { fs::remove_all(dir_); }
    std::vector<std::string> args(const std::string& db) const {
        return {"--quiet", "--tilesets", (dir_ / "tilesets").string(), "--db", test_database(dir_, db), "--port", "0",
                "--threads", "2", "--tokens", (dir_ / "tokens.json").string()};
    }
    fs::path dir_;
};

TEST_F(Pg, MigrationsStartingTogetherApplyEachVersionOnce) {
    // Six stores opening one empty database at the same moment, as replicas starting together do.
    const auto uri = test_database(dir_, "together");
    std::vector<std::future<std::string>> opened;
    for (int i = 0; i < 6; ++i)
        opened.push_back(std::async(std::launch::async, [&] {
            auto store = tessera::server::open_annotation_store(uri);
            return store->check();
        }));
    for (auto& f : opened) EXPECT_EQ(f.get(), "ok");
    EXPECT_EQ(pg_rows(uri, "SELECT version, name FROM schema_migrations ORDER BY version"),
              (std::vector<std::string>{"1|meta table", "2|annotation store"}));
    EXPECT_EQ(pg_rows(uri, "SELECT value FROM meta WHERE key = 'schema_version'"), std::vector<std::string>{"2"});
}

TEST_F(Pg, OlderDatabaseIsMigratedInPlaceAndANewerOneRefused) {
    // A database at version 1 (the meta table only), with a row of its own.
    const auto older = test_database(dir_, "older");
    pg_exec(older, "CREATE TABLE schema_migrations(version integer PRIMARY KEY, name text NOT NULL, applied_at timestamptz NOT NULL DEFAULT now());"
                   "INSERT INTO schema_migrations(version, name) VALUES(1, 'meta table');"
                   "CREATE TABLE meta(key text PRIMARY KEY, value text);"
                   "INSERT INTO meta VALUES('schema_version', '1'), ('site', 'kept');");
    {
        ServerProcess s(args("older"));
        ASSERT_NE(s.port(), 0) << s.line();
        EXPECT_EQ(json::parse(Connection(s.port()).send(http::verb::get, "/api/health").body())["db"], "ok");
        auto created = Connection(s.port()).send(http::verb::post, "/api/tilesets/site/annotations", {{"Authorization", "Bearer client-0"}},
                                                  point_annotation(0, 0, 0, "after the migration").dump());
        EXPECT_EQ(created.result_int(), 201) << created.body();
    }
    EXPECT_EQ(pg_rows(older, "SELECT version || ':' || name FROM schema_migrations ORDER BY version"),
              (std::vector<std::string>{"1:meta table", "2:annotation store"}));
    EXPECT_EQ(pg_rows(older, "SELECT value FROM meta ORDER BY key"), (std::vector<std::string>{"2", "kept"}));

    // Revisions of a live annotation are append-only in the database itself, whoever writes to it.
    EXPECT_THROW(pg_exec(older, "DELETE FROM revisions"), std::runtime_error);
    EXPECT_THROW(pg_exec(older, "UPDATE revisions SET author = 'someone else'"), std::runtime_error);
    EXPECT_EQ(pg_rows(older, "SELECT count(*) FROM revisions"), std::vector<std::string>{"1"});

    // A database a later tessera-serve migrated further is refused, with a message saying so.
    pg_exec(older, "INSERT INTO schema_migrations(version, name) VALUES(99, 'from the future')");
    try {
        tessera::server::open_annotation_store(older);
        ADD_FAILURE() << "a schema newer than this build was accepted";
    } catch (const std::runtime_error& e) {
        EXPECT_NE(std::string(e.what()).find("schema version 99 is newer than this tessera-serve"), std::string::npos) << e.what();
        EXPECT_EQ(std::string(e.what()).find(older.substr(older.find(':', 13) + 1, 8)), std::string::npos)
            << "the password is in the message: " << e.what();
    }
}

TEST_F(Pg, BadDatabaseUriIsNamedWithoutItsPassword) {
    const auto server = postgresql_server();
    // A user that does not exist, with a password that must not appear in the message.
    const std::string uri = "postgresql://nobody:hunter2secret@" + server.substr(server.find('@') + 1) + "nosuchdb";
    ServerProcess s({"--quiet", "--tilesets", (dir_ / "tilesets").string(), "--db", uri, "--port", "0"});
    EXPECT_EQ(s.port(), 0) << s.line();
    EXPECT_EQ(s.stop(), 1);
    try {
        tessera::server::open_annotation_store(uri);
        ADD_FAILURE() << "connected with a bad user";
    } catch (const std::runtime_error& e) {
        const std::string what = e.what();
        EXPECT_NE(what.find("cannot connect to PostgreSQL database postgresql://nobody:***@"), std::string::npos) << what;
        EXPECT_EQ(what.find("hunter2secret"), std::string::npos) << what;
    }
}

TEST_F(Pg, TwoReplicasShareOneDatabase) {
    // Both start at once on the empty database: one applies the migrations, the other waits.
    auto starting_a = std::async(std::launch::async, [&] { return std::make_unique<ServerProcess>(args("replicas")); });
    auto starting_b = std::async(std::launch::async, [&] { return std::make_unique<ServerProcess>(args("replicas")); });
    auto a = starting_a.get();
    auto b = starting_b.get();
    ASSERT_NE(a->port(), 0) << a->line();
    ASSERT_NE(b->port(), 0) << b->line();
    ASSERT_NE(a->port(), b->port());
    EXPECT_EQ(pg_rows(test_database(dir_, "replicas"), "SELECT count(*) FROM schema_migrations"), std::vector<std::string>{"2"});
    const unsigned short ports[2] = {a->port(), b->port()};

    // 8 clients on each replica create and then edit their annotations, all at the same time.
    constexpr int kClients = 16, kEach = 12;
    std::mutex mutex;
    std::map<std::string, std::string> written;  // location -> description of the last edit
    std::atomic<int> failures{0};
    std::vector<std::thread> clients;
    for (int c = 0; c < kClients; ++c)
        clients.emplace_back([&, c] {
            const Headers auth{{"Authorization", "Bearer client-" + std::to_string(c)}};
            Connection here(ports[c % 2]), there(ports[(c + 1) % 2]);
            for (int i = 0; i < kEach; ++i) {
                const std::string description = "client " + std::to_string(c) + " item " + std::to_string(i);
                auto created = here.send(http::verb::post, "/api/tilesets/site/annotations", auth,
                                         point_annotation(c, i, 0, description).dump());
                if (created.result_int() != 201) {
                    ++failures;
                    continue;
                }
                const auto location = header(created, http::field::location);
                // Every other one is edited through the other replica with the ETag the first gave.
                std::string last = description;
                if (i % 2) {
                    Headers h = auth;
                    h.emplace_back("If-Match", header(created, http::field::etag));
                    last = description + " edited";
                    auto edited = there.send(http::verb::put, location, h, point_annotation(c, i, 0, last).dump());
                    if (edited.result_int() != 200) ++failures;
                }
                std::lock_guard lock(mutex);
                written[location] = last;
            }
        });
    for (auto& t : clients) t.join();
    EXPECT_EQ(failures, 0);
    ASSERT_EQ(written.size(), static_cast<std::size_t>(kClients * kEach));

    // Everything reads back the same through either replica: listing, each annotation, its ETag.
    for (const auto port : ports) {
        std::map<std::string, std::string> listed;
        for (int page = 0;; ++page) {
            auto r = Connection(port).send(http::verb::get, "/api/tilesets/site/annotations?limit=50&page=" + std::to_string(page));
            ASSERT_EQ(r.result_int(), 200) << r.body();
            const auto j = json::parse(r.body());
            EXPECT_EQ(j["partOf"]["total"], kClients * kEach);
            for (const auto& item : j["items"]) {
                const auto id = item["id"].get<std::string>();
                listed["/api/annotations/" + id.substr(id.rfind('/') + 1)] = item["body"][1]["value"].get<std::string>();
            }
            if (!j.contains("next")) break;
        }
        EXPECT_EQ(listed, written) << "through port " << port;
    }
    int checked = 0;
    for (const auto& [location, description] : written) {
        if (++checked % 8) continue;  // a sample, both ways
        auto ra = Connection(ports[0]).send(http::verb::get, location);
        auto rb = Connection(ports[1]).send(http::verb::get, location);
        ASSERT_EQ(ra.result_int(), 200);
        ASSERT_EQ(rb.result_int(), 200);
        EXPECT_EQ(header(ra, http::field::etag), header(rb, http::field::etag));
        EXPECT_EQ(json::parse(ra.body())["body"][1]["value"], description);
    }

    // If-Match across replicas: an edit through B, then A with the ETag from before it is refused.
    const Headers reviewer{{"Authorization", "Bearer reviewer"}};
    const auto location = written.begin()->first;
    const auto stale = header(Connection(ports[0]).send(http::verb::get, location), http::field::etag);
    Headers h = reviewer;
    h.emplace_back("If-Match", stale);
    auto through_b = Connection(ports[1]).send(http::verb::patch, location, h, R"({"target": {"state": {"campaign": "2026"}}})");
    ASSERT_EQ(through_b.result_int(), 200) << through_b.body();
    auto through_a = Connection(ports[0]).send(http::verb::patch, location, h, R"({"target": {"state": {"campaign": "2027"}}})");
    EXPECT_EQ(through_a.result_int(), 412) << through_a.body();
    EXPECT_NE(json::parse(through_a.body())["error"].get<std::string>().find(header(through_b, http::field::etag)), std::string::npos);

    // Racing edits with one ETag, half through each replica: exactly one wins, the log has it once.
    const auto current = header(through_b, http::field::etag);
    std::atomic<int> won{0}, refused{0};
    std::vector<std::thread> racers;
    for (int r = 0; r < 8; ++r)
        racers.emplace_back([&, r] {
            Headers hr = reviewer;
            hr.emplace_back("If-Match", current);
            auto reply = Connection(ports[r % 2]).send(http::verb::patch, location, hr,
                                                        json{{"target", {{"state", {{"campaign", "race " + std::to_string(r)}}}}}}.dump());
            if (reply.result_int() == 200) ++won;
            else if (reply.result_int() == 412) ++refused;
        });
    for (auto& t : racers) t.join();
    EXPECT_EQ(won, 1);
    EXPECT_EQ(refused, 7);
    for (const auto port : ports) {
        const auto log = json::parse(Connection(port).send(http::verb::get, location + "/revisions").body());
        std::vector<long> revisions;
        for (const auto& item : log["items"]) revisions.push_back(item["revision"].get<long>());
        const auto created_odd = written.begin()->second.ends_with("edited");
        std::vector<long> expected{1, 2, 3};
        if (created_odd) expected.push_back(4);
        EXPECT_EQ(revisions, expected) << "through port " << port;
    }

    // Both replicas stay healthy and stop cleanly.
    for (const auto port : ports) EXPECT_EQ(json::parse(Connection(port).send(http::verb::get, "/api/health").body())["db"], "ok");
    EXPECT_EQ(a->stop(), 0);
    EXPECT_EQ(b->stop(), 0);
}

}  // namespace

// The database server ends every connection (a restart or failover does the same): the pooled
// connections are reopened as they are leased, so no request fails for it.
TEST_F(Pg, LostDatabaseConnectionsAreReopenedUnnoticed) {
    ServerProcess s(args("lost"));
    ASSERT_NE(s.port(), 0) << s.line();
    const Headers writer{{"Authorization", "Bearer client-0"}};
    const std::string container = "/api/tilesets/site/annotations";
    Connection c(s.port());
    // Several connections in the pool: concurrent listings while writing.
    std::vector<std::future<unsigned>> reads;
    for (int i = 0; i < 4; ++i)
        reads.push_back(std::async(std::launch::async, [&] { return Connection(s.port()).send(http::verb::get, container).result_int(); }));
    ASSERT_EQ(c.send(http::verb::post, container, writer, point_annotation(0, 0, 0, "before").dump()).result_int(), 201);
    for (auto& r : reads) ASSERT_EQ(r.get(), 200);
    const auto uri = test_database(dir_, "lost");
    const auto db = uri.substr(uri.rfind('/') + 1);
    const auto ended = pg_rows(uri.substr(0, uri.rfind('/') + 1) + "postgres",
                               "SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE datname = '" + db + "'");
    ASSERT_FALSE(ended.empty());
    std::this_thread::sleep_for(std::chrono::milliseconds(200));  // the goodbyes arrive
    for (int i = 0; i < 8; ++i) {
        auto r = c.send(http::verb::get, container);
        ASSERT_EQ(r.result_int(), 200) << i << ": " << r.body();
        EXPECT_EQ(json::parse(r.body())["partOf"]["total"], 1);
    }
    auto after = c.send(http::verb::post, container, writer, point_annotation(1, 0, 0, "after").dump());
    EXPECT_EQ(after.result_int(), 201) << after.body();
    EXPECT_EQ(json::parse(c.send(http::verb::get, container).body())["partOf"]["total"], 2);
}

namespace {

TEST_F(Pg, DatabaseThatCannotBeWrittenIsRefusedAtStartUp) {
    const auto uri = test_database(dir_, "readonly");
    {
        ServerProcess first(args("readonly"));
        ASSERT_NE(first.port(), 0) << first.line();
        EXPECT_EQ(json::parse(get(first.port(), "/api/health").body())["checks"]["dbWrite"], "ok");
    }
    const auto name = uri.substr(uri.rfind('/') + 1);
    const auto admin = uri.substr(0, uri.rfind('/') + 1) + "postgres";  // a read-only database cannot undo it itself
    pg_exec(admin, "ALTER DATABASE " + name + " SET default_transaction_read_only = on");
    ServerProcess refused(args("readonly"));
    EXPECT_EQ(refused.port(), 0) << "started on a read-only database: " << refused.line();
    EXPECT_NE(refused.stop(), 0);
    pg_exec(admin, "ALTER DATABASE " + name + " RESET default_transaction_read_only");
}

}  // namespace
