#pragma once
// A PostgreSQL database for the annotation store (libpq): a pool of connections shared by the API
// worker threads, and versioned migrations recorded in schema_migrations like the SQLite file's.
// Several tessera-serve replicas may open one database at the same time: migrations run under an
// advisory lock, so each is applied once, by whichever replica comes first, in its own transaction.
#include <condition_variable>
#include <cstddef>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

struct pg_conn;
struct pg_result;

namespace tessera::server {

// The rows of one statement (text format), owned.
class PgResult {
public:
    explicit PgResult(pg_result* res) : res_(res) {}
    ~PgResult();
    PgResult(PgResult&& other) noexcept : res_(other.res_) { other.res_ = nullptr; }
    PgResult(const PgResult&) = delete;
    PgResult& operator=(const PgResult&) = delete;

    int rows() const;
    // Rows inserted, updated or deleted by the statement.
    long affected() const;
    bool null(int row, int col) const;
    std::string text(int row, int col) const;
    long long integer(int row, int col) const;
    double real(int row, int col) const;

private:
    pg_result* res_;
};

class PgDatabase {
public:
    static constexpr int kSchemaVersion = 2;
    static constexpr std::size_t kMaxConnections = 16;

    // Connects to `uri` (postgresql://user:password@host:port/dbname?…, or whatever libpq takes)
    // and applies pending migrations. Throws std::runtime_error naming the database (without its
    // password) and what is wrong, also for a database newer than this build.
    explicit PgDatabase(const std::string& uri);
    ~PgDatabase();
    PgDatabase(const PgDatabase&) = delete;
    PgDatabase& operator=(const PgDatabase&) = delete;

    // "ok", or a message saying what is wrong (for /api/health).
    std::string check();
    // "ok", or why writes fail (AnnotationStore::check_write).
    std::string check_write();
    // The URI with its password blanked out, for messages.
    const std::string& name() const { return name_; }

    // One connection of the pool for as long as the lease lives (at most kMaxConnections at once;
    // a caller beyond that waits). A connection found broken is reset when next leased.
    class Lease {
    public:
        Lease(PgDatabase& db, pg_conn* conn) : db_(&db), conn_(conn) {}
        Lease(Lease&& other) noexcept : db_(other.db_), conn_(other.conn_) { other.conn_ = nullptr; }
        Lease(const Lease&) = delete;
        Lease& operator=(const Lease&) = delete;
        ~Lease();
        // Runs one statement with text parameters ($1, $2, …); throws naming the database and the
        // server's message (with its SQLSTATE) when it fails.
        PgResult exec(const std::string& sql, const std::vector<std::string>& params = {});

    private:
        PgDatabase* db_;
        pg_conn* conn_;
    };
    Lease lease();

private:
    pg_conn* connect();
    void migrate();

    std::string uri_, name_;
    std::mutex mutex_;
    std::condition_variable released_;
    std::vector<pg_conn*> idle_;
    std::size_t open_ = 0;
    std::string write_problem_;  // the last StorageFull message; "" after a COMMIT went through
};

// A double as text that reads back to the same double (shortest round trip).
std::string pg_real(double v);

}  // namespace tessera::server
