#pragma once
// The store a server test runs on: SQLite, or PostgreSQL for the *_pg tests (tests/server/CMakeLists.txt).
#include "server_process.hpp"

#ifdef TESSERA_WITH_POSTGRESQL
#include <libpq-fe.h>
#endif
#include <gtest/gtest.h>

#include <cctype>
#include <cstdlib>
#include <fstream>
#include <mutex>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

namespace tessera::test {

// The annotation tests run against SQLite, or against PostgreSQL when TESSERA_TEST_POSTGRESQL
// names a server (a URI ending in '/' to which a database name is appended, whose user may create
// databases) or TESSERA_TEST_POSTGRESQL_FILE a file holding one (what tests/server/pg_test_server.sh
// writes; ctest runs it for the *_pg tests). "" means SQLite.
inline std::string postgresql_server() {
    if (const char* uri = std::getenv("TESSERA_TEST_POSTGRESQL"); uri && *uri) return uri;
    const char* file = std::getenv("TESSERA_TEST_POSTGRESQL_FILE");
    if (!file || !*file) return {};
    std::ifstream in(file);
    std::string uri;
    if (!(in >> uri))
        throw std::runtime_error(std::string("TESSERA_TEST_POSTGRESQL_FILE=") + file +
                                 " cannot be read: the PostgreSQL test server is not running (see the output of the "
                                 "pg.server.start test, tests/server/pg_test_server.sh)");
    return uri;
}
inline bool testing_postgresql() { return !postgresql_server().empty(); }

#ifdef TESSERA_WITH_POSTGRESQL
// Runs SQL on a PostgreSQL database; throws with the server's message.
inline void pg_exec(const std::string& uri, const std::string& sql) {
    std::unique_ptr<PGconn, void (*)(PGconn*)> conn(PQconnectdb(uri.c_str()), PQfinish);
    if (PQstatus(conn.get()) != CONNECTION_OK) throw std::runtime_error(std::string("test database: ") + PQerrorMessage(conn.get()));
    std::unique_ptr<PGresult, void (*)(PGresult*)> res(PQexec(conn.get(), sql.c_str()), PQclear);
    const auto status = PQresultStatus(res.get());
    if (status != PGRES_COMMAND_OK && status != PGRES_TUPLES_OK)
        throw std::runtime_error("test database: " + sql + ": " + PQresultErrorMessage(res.get()));
}

// The databases this test process made, dropped after its last test (a gtest environment: at
// exit, libpq's TLS library may already be torn down).
class TestDatabases : public ::testing::Environment {
public:
    // Makes the database empty the first time `name` is asked for (one thread at a time, so a
    // second caller finds it made).
    void make(const std::string& server, const std::string& name) {
        std::lock_guard lock(mutex_);
        server_ = server;
        if (!names_.insert(name).second) return;
        pg_exec(server + "postgres", "DROP DATABASE IF EXISTS " + name + " WITH (FORCE)");
        pg_exec(server + "postgres", "CREATE DATABASE " + name);
    }
    void TearDown() override {
        for (const auto& name : names_) {
            try {
                pg_exec(server_ + "postgres", "DROP DATABASE IF EXISTS " + name + " WITH (FORCE)");
            } catch (const std::exception&) {
                // the test server is gone already, and the database with it
            }
        }
    }

private:
    std::mutex mutex_;
    std::string server_;
    std::set<std::string> names_;
};
inline TestDatabases* const test_databases = static_cast<TestDatabases*>(::testing::AddGlobalTestEnvironment(new TestDatabases));
#endif

// The --db value of a test's store `name`: the SQLite file dir/name, or (testing PostgreSQL) a
// database of this test process made empty the first time the name is asked for, so a test that
// reopens its store gets the same one.
inline std::string test_database(const fs::path& dir, const std::string& name) {
    const auto server = postgresql_server();
    if (server.empty()) return (dir / name).string();
#ifdef TESSERA_WITH_POSTGRESQL
    std::string db = "t" + std::to_string(getpid()) + "_";
    for (char c : name) db += std::isalnum(static_cast<unsigned char>(c)) ? static_cast<char>(std::tolower(static_cast<unsigned char>(c))) : '_';
    db = db.substr(0, 63);
    test_databases->make(server, db);
    return server + db;
#else
    throw std::runtime_error("these tests were built without libpq, so they cannot run against PostgreSQL");
#endif
}

// The command line of a test server: dir/tilesets, the store `db` (test_database), dir/tokens.json,
// any free port, two I/O threads, then `extra`.
inline std::vector<std::string> server_args(const fs::path& dir, const std::string& db, const std::vector<std::string>& extra = {}) {
    std::vector<std::string> a{"--quiet", "--tilesets", (dir / "tilesets").string(), "--db", test_database(dir, db),
                               "--port", "0", "--threads", "2", "--tokens", (dir / "tokens.json").string()};
    a.insert(a.end(), extra.begin(), extra.end());
    return a;
}

}  // namespace tessera::test
