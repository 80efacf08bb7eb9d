#include "tessera/server/pg_database.hpp"
#include "tessera/server/annotation_store.hpp"
#include "tessera/server/migration.hpp"

#include <libpq-fe.h>
#include <poll.h>

#include <charconv>
#include <cstdio>
#include <cstdlib>
#include <stdexcept>

namespace tessera::server {
namespace {

// Append only, like the SQLite migrations: a released migration is never edited. PostgreSQL has
// its own sequence of versions (its schema is not the SQLite file's).
constexpr Migration kMigrations[] = {
    {1, "meta table", "CREATE TABLE meta(key text PRIMARY KEY, value text);"},
    {2, "annotation store",
     R"sql(
CREATE EXTENSION IF NOT EXISTS cube;
CREATE TABLE annotations(
  seq bigint GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
  id text NOT NULL UNIQUE,
  tileset text NOT NULL,
  revision bigint NOT NULL,
  deleted boolean NOT NULL DEFAULT false,
  concept text NOT NULL,
  family text NOT NULL,
  campaign text NOT NULL,
  creator text NOT NULL,
  created text NOT NULL,
  modified text NOT NULL,
  severity integer NOT NULL,
  continues text,
  search_text text NOT NULL,
  geometry_type text NOT NULL,
  length double precision NOT NULL,
  area double precision NOT NULL,
  minx double precision NOT NULL, miny double precision NOT NULL, minz double precision NOT NULL,
  maxx double precision NOT NULL, maxy double precision NOT NULL, maxz double precision NOT NULL,
  body text NOT NULL);
CREATE INDEX annotations_tileset ON annotations(tileset, deleted, seq);
CREATE INDEX annotations_campaign ON annotations(tileset, campaign);
CREATE INDEX annotations_continues ON annotations(continues);
CREATE INDEX annotations_box ON annotations USING gist (cube(ARRAY[minx, miny, minz], ARRAY[maxx, maxy, maxz])) WHERE NOT deleted;
CREATE TABLE revisions(
  seq bigint GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
  annotation_seq bigint NOT NULL REFERENCES annotations(seq),
  revision bigint NOT NULL,
  action text NOT NULL,
  author text NOT NULL,
  at text NOT NULL,
  snapshot text NOT NULL,
  UNIQUE(annotation_seq, revision));
CREATE FUNCTION revisions_append_only() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
  IF TG_OP = 'DELETE' AND coalesce((SELECT deleted FROM annotations WHERE seq = OLD.annotation_seq), false) THEN
    RETURN OLD;
  END IF;
  RAISE EXCEPTION 'revisions are append-only (a purge removes those of deleted annotations)';
END$$;
CREATE TRIGGER revisions_no_change BEFORE UPDATE OR DELETE ON revisions
  FOR EACH ROW EXECUTE FUNCTION revisions_append_only();
CREATE TRIGGER revisions_no_truncate BEFORE TRUNCATE ON revisions
  FOR EACH STATEMENT EXECUTE FUNCTION revisions_append_only();
CREATE TABLE purges(
  seq bigint GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
  at text NOT NULL,
  author text NOT NULL,
  tileset text NOT NULL,
  deleted_before text NOT NULL,
  ids text NOT NULL);
)sql"},
};

// pg_advisory_lock key held while migrating ("tessera" in ASCII): replicas starting together
// wait for each other here instead of applying a migration twice.
constexpr const char* kMigrationLock = "32762643847738465";

// postgresql://user:secret@host/db → postgresql://user:***@host/db; password=… parameters too.
std::string without_password(std::string uri) {
    if (const auto scheme = uri.find("://"); scheme != std::string::npos) {
        const auto at = uri.find('@', scheme + 3);
        const auto colon = uri.find(':', scheme + 3);
        const auto slash = uri.find('/', scheme + 3);
        if (at != std::string::npos && colon < at && (slash == std::string::npos || at < slash))
            uri.replace(colon + 1, at - colon - 1, "***");
    }
    for (std::size_t p = uri.find("password="); p != std::string::npos; p = uri.find("password=", p + 1)) {
        const auto end = uri.find_first_of("& ", p);
        uri.replace(p + 9, (end == std::string::npos ? uri.size() : end) - p - 9, "***");
    }
    return uri;
}

// libpq prints NOTICEs ("… already exists, skipping") on stderr by default; keep warnings only.
void on_notice(void*, const char* message) {
    if (std::string_view(message).starts_with("NOTICE")) return;
    std::fprintf(stderr, "tessera-serve: PostgreSQL: %s", message);
}

std::string trimmed(const char* message) {
    std::string s = message ? message : "";
    while (!s.empty() && (s.back() == '\n' || s.back() == ' ')) s.pop_back();
    return s;
}

}  // namespace

PgResult::~PgResult() { PQclear(res_); }
int PgResult::rows() const { return PQntuples(res_); }
long PgResult::affected() const { return std::strtol(PQcmdTuples(res_), nullptr, 10); }
bool PgResult::null(int row, int col) const { return PQgetisnull(res_, row, col) != 0; }
std::string PgResult::text(int row, int col) const {
    return {PQgetvalue(res_, row, col), static_cast<std::size_t>(PQgetlength(res_, row, col))};
}
long long PgResult::integer(int row, int col) const { return std::strtoll(PQgetvalue(res_, row, col), nullptr, 10); }
double PgResult::real(int row, int col) const { return std::strtod(PQgetvalue(res_, row, col), nullptr); }

std::string pg_real(double v) {
    char buf[32];
    const auto end = std::to_chars(buf, buf + sizeof buf, v).ptr;
    return {buf, end};
}

PgDatabase::PgDatabase(const std::string& uri) : uri_(uri), name_(without_password(uri)) {
    idle_.push_back(connect());
    open_ = 1;
    migrate();
    if (auto status = check(); status != "ok") throw std::runtime_error(status);
    // A database this role cannot write (read-only transactions, a standby) would fail every
    // write later: refuse it now, with a write that is rolled back.
    auto conn = lease();
    try {
        conn.exec("BEGIN");
        conn.exec("INSERT INTO meta(key, value) VALUES('write_probe', '') ON CONFLICT(key) DO NOTHING");
        conn.exec("ROLLBACK");
    } catch (const std::exception& e) {
        try {
            conn.exec("ROLLBACK");
        } catch (const std::exception&) {
            // no transaction left to end
        }
        throw std::runtime_error(std::string(e.what()) + ": tessera-serve must be able to write its database");
    }
}

PgDatabase::~PgDatabase() {
    for (auto* c : idle_) PQfinish(c);
}

pg_conn* PgDatabase::connect() {
    PGconn* conn = PQconnectdb(uri_.c_str());
    if (!conn || PQstatus(conn) != CONNECTION_OK) {
        const std::string why = conn ? trimmed(PQerrorMessage(conn)) : "out of memory";
        PQfinish(conn);
        throw std::runtime_error("cannot connect to PostgreSQL database " + name_ + ": " + why);
    }
    PQsetNoticeProcessor(conn, on_notice, nullptr);
    return conn;
}

PgDatabase::Lease PgDatabase::lease() {
    std::unique_lock lock(mutex_);
    released_.wait(lock, [&] { return !idle_.empty() || open_ < kMaxConnections; });
    if (idle_.empty()) {
        ++open_;
        lock.unlock();
        try {
            return Lease(*this, connect());
        } catch (...) {
            lock.lock();
            --open_;
            released_.notify_one();
            throw;
        }
    }
    auto* conn = idle_.back();
    idle_.pop_back();
    lock.unlock();
    // A connection the server closed (restart, failover, pg_terminate_backend, idle timeout) is
    // reopened before use, not left to fail the request that would use it. An idle connection
    // (no LISTEN here) has nothing to read unless the server said goodbye or hung up.
    pollfd p{PQsocket(conn), POLLIN, 0};
    if (PQstatus(conn) != CONNECTION_OK || poll(&p, 1, 0) != 0) PQreset(conn);
    if (PQstatus(conn) != CONNECTION_OK) {
        const std::string why = trimmed(PQerrorMessage(conn));
        PQfinish(conn);
        lock.lock();
        --open_;
        released_.notify_one();
        throw std::runtime_error("lost the connection to PostgreSQL database " + name_ + ": " + why);
    }
    return Lease(*this, conn);
}

PgDatabase::Lease::~Lease() {
    if (!conn_) return;
    std::lock_guard lock(db_->mutex_);
    // Only a connection outside any transaction goes back to the pool.
    if (PQtransactionStatus(conn_) == PQTRANS_IDLE || PQstatus(conn_) != CONNECTION_OK) {
        db_->idle_.push_back(conn_);
    } else {
        PQfinish(conn_);
        --db_->open_;
    }
    db_->released_.notify_one();
}

PgResult PgDatabase::Lease::exec(const std::string& sql, const std::vector<std::string>& params) {
    PGresult* res = nullptr;
    if (params.empty()) {
        res = PQexec(conn_, sql.c_str());  // may hold several statements (migrations)
    } else {
        std::vector<const char*> values;
        values.reserve(params.size());
        for (const auto& p : params) values.push_back(p.c_str());
        res = PQexecParams(conn_, sql.c_str(), static_cast<int>(params.size()), nullptr, values.data(), nullptr, nullptr, 0);
    }
    PgResult result(res);
    const auto status = PQresultStatus(res);
    if (status != PGRES_COMMAND_OK && status != PGRES_TUPLES_OK) {
        const char* state = res ? PQresultErrorField(res, PG_DIAG_SQLSTATE) : nullptr;
        const std::string what = res && *PQresultErrorMessage(res) ? trimmed(PQresultErrorMessage(res)) : trimmed(PQerrorMessage(conn_));
        const std::string message = "PostgreSQL database " + db_->name_ + ": " + what + (state ? std::string(" (SQLSTATE ") + state + ")" : "");
        if (state && std::string_view(state) == "53100") {  // disk_full
            std::lock_guard lock(db_->mutex_);
            db_->write_problem_ = "the last write failed: " + message;
            throw StorageFull(message);
        }
        throw std::runtime_error(message);
    }
    if (sql == "COMMIT") {
        std::lock_guard lock(db_->mutex_);
        db_->write_problem_.clear();
    }
    return result;
}

void PgDatabase::migrate() {
    auto conn = lease();
    conn.exec(std::string("SELECT pg_advisory_lock(") + kMigrationLock + ")");
    try {
        conn.exec("CREATE TABLE IF NOT EXISTS schema_migrations(version integer PRIMARY KEY, name text NOT NULL, "
                  "applied_at timestamptz NOT NULL DEFAULT now())");
        const int current = static_cast<int>(conn.exec("SELECT coalesce(max(version), 0) FROM schema_migrations").integer(0, 0));
        if (current > kSchemaVersion)
            throw std::runtime_error("PostgreSQL database " + name_ + ": schema version " + std::to_string(current) +
                                     " is newer than this tessera-serve (" + std::to_string(kSchemaVersion) + ")");
        for (const auto& m : kMigrations) {
            if (m.version <= current) continue;
            conn.exec("BEGIN");
            try {
                conn.exec(m.sql);
                conn.exec("INSERT INTO schema_migrations(version, name) VALUES($1, $2)", {std::to_string(m.version), m.name});
                conn.exec("INSERT INTO meta(key, value) VALUES('schema_version', $1) ON CONFLICT(key) DO UPDATE SET value = excluded.value",
                          {std::to_string(m.version)});
                conn.exec("COMMIT");
            } catch (const std::exception& e) {
                conn.exec("ROLLBACK");
                throw std::runtime_error("migration " + std::to_string(m.version) + " (" + m.name + ") failed: " + e.what());
            }
        }
    } catch (...) {
        try {
            conn.exec(std::string("SELECT pg_advisory_unlock(") + kMigrationLock + ")");
        } catch (const std::exception&) {
            // the session's end releases it
        }
        throw;
    }
    conn.exec(std::string("SELECT pg_advisory_unlock(") + kMigrationLock + ")");
}

std::string PgDatabase::check_write() {
    try {
        auto conn = lease();
        if (conn.exec("SELECT current_setting('transaction_read_only')").text(0, 0) == "on")
            return "PostgreSQL database " + name_ + " is read-only (transaction_read_only is on)";
    } catch (const std::exception& e) {
        return e.what();
    }
    std::lock_guard lock(mutex_);
    return write_problem_.empty() ? "ok" : write_problem_;
}

std::string PgDatabase::check() {
    try {
        auto conn = lease();
        const auto r = conn.exec("SELECT value FROM meta WHERE key = 'schema_version'");
        if (r.rows() == 0) return "PostgreSQL database " + name_ + ": meta table has no schema_version";
        const auto version = r.text(0, 0);
        return version == std::to_string(kSchemaVersion) ? "ok" : "PostgreSQL database " + name_ + ": unsupported schema_version " + version;
    } catch (const std::exception& e) {
        return e.what();
    }
}

}  // namespace tessera::server
