#include "tessera/server/database.hpp"

#include <sqlite3.h>

#include <stdexcept>

namespace tessera::server {
namespace {

struct Migration {
    int version;
    const char* name;
    const char* sql;
};

// Append only: a released migration is never edited, a change is a new entry.
constexpr Migration kMigrations[] = {
    {1, "meta table",
     "CREATE TABLE IF NOT EXISTS meta(key TEXT PRIMARY KEY, value TEXT);"},
    {2, "annotation store",
     R"sql(
CREATE TABLE annotations(
  seq INTEGER PRIMARY KEY,
  id TEXT NOT NULL UNIQUE,
  tileset TEXT NOT NULL,
  revision INTEGER NOT NULL,
  deleted INTEGER NOT NULL DEFAULT 0,
  concept TEXT NOT NULL,
  family TEXT NOT NULL,
  campaign TEXT NOT NULL,
  creator TEXT NOT NULL,
  created TEXT NOT NULL,
  modified TEXT NOT NULL,
  severity INTEGER NOT NULL,
  continues TEXT,
  search_text TEXT NOT NULL,
  geometry_type TEXT NOT NULL,
  length REAL NOT NULL,
  area REAL NOT NULL,
  minx REAL NOT NULL, miny REAL NOT NULL, minz REAL NOT NULL,
  maxx REAL NOT NULL, maxy REAL NOT NULL, maxz REAL NOT NULL,
  body TEXT NOT NULL);
CREATE INDEX annotations_tileset ON annotations(tileset, deleted, seq);
CREATE INDEX annotations_campaign ON annotations(tileset, campaign);
CREATE INDEX annotations_continues ON annotations(continues);
CREATE VIRTUAL TABLE annotation_boxes USING rtree(seq, minx, maxx, miny, maxy, minz, maxz);
CREATE TABLE revisions(
  seq INTEGER PRIMARY KEY,
  annotation_seq INTEGER NOT NULL REFERENCES annotations(seq),
  revision INTEGER NOT NULL,
  action TEXT NOT NULL,
  author TEXT NOT NULL,
  at TEXT NOT NULL,
  snapshot TEXT NOT NULL,
  UNIQUE(annotation_seq, revision));
CREATE TRIGGER revisions_no_update BEFORE UPDATE ON revisions BEGIN SELECT RAISE(ABORT, 'revisions are append-only'); END;
CREATE TRIGGER revisions_no_delete BEFORE DELETE ON revisions BEGIN SELECT RAISE(ABORT, 'revisions are append-only'); END;
)sql"},
};

}  // namespace

Database::Database(const std::filesystem::path& file) : file_(file) {
    if (sqlite3_open_v2(file.c_str(), &db_, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_FULLMUTEX,
                        nullptr) != SQLITE_OK) {
        std::string msg = db_ ? sqlite3_errmsg(db_) : "out of memory";
        sqlite3_close(db_);
        db_ = nullptr;
        throw std::runtime_error("cannot open database " + file.string() + ": " + msg);
    }
    sqlite3_busy_timeout(db_, 5000);
    try {
        exec("PRAGMA journal_mode=WAL");
        exec("PRAGMA foreign_keys=ON");
        // NORMAL is durable across process crashes in WAL mode; FULL adds power-loss safety.
        exec("PRAGMA synchronous=FULL");
        migrate();
        if (auto status = check(); status != "ok") throw std::runtime_error(status);
    } catch (...) {
        sqlite3_close(db_);
        db_ = nullptr;
        throw;
    }
}

Database::~Database() { sqlite3_close(db_); }

void Database::exec(const char* sql) {
    char* err = nullptr;
    if (sqlite3_exec(db_, sql, nullptr, nullptr, &err) != SQLITE_OK) {
        std::string msg = err ? err : "unknown error";
        sqlite3_free(err);
        throw std::runtime_error("database " + file_.string() + ": " + msg + " (in: " + sql + ")");
    }
}

void Database::migrate() {
    exec("CREATE TABLE IF NOT EXISTS schema_migrations(version INTEGER PRIMARY KEY, name TEXT NOT NULL, applied_at TEXT NOT NULL)");
    int current = 0;
    sqlite3_stmt* stmt = nullptr;
    if (sqlite3_prepare_v2(db_, "SELECT coalesce(max(version), 0) FROM schema_migrations", -1, &stmt, nullptr) == SQLITE_OK &&
        sqlite3_step(stmt) == SQLITE_ROW)
        current = sqlite3_column_int(stmt, 0);
    sqlite3_finalize(stmt);
    if (current > kSchemaVersion)
        throw std::runtime_error("database " + file_.string() + ": schema version " + std::to_string(current) +
                                 " is newer than this tessera-serve (" + std::to_string(kSchemaVersion) + ")");
    for (const auto& m : kMigrations) {
        if (m.version <= current) continue;
        exec("BEGIN IMMEDIATE");
        try {
            exec(m.sql);
            const std::string record = "INSERT INTO schema_migrations(version, name, applied_at) VALUES(" +
                                       std::to_string(m.version) + ", '" + m.name + "', strftime('%Y-%m-%dT%H:%M:%SZ', 'now'));"
                                       "INSERT INTO meta(key, value) VALUES('schema_version', '" + std::to_string(m.version) +
                                       "') ON CONFLICT(key) DO UPDATE SET value = excluded.value;";
            exec(record.c_str());
            exec("COMMIT");
        } catch (...) {
            sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
            throw;
        }
    }
}

std::string Database::check() {
    std::lock_guard lock(mutex_);
    sqlite3_stmt* stmt = nullptr;
    if (sqlite3_prepare_v2(db_, "SELECT value FROM meta WHERE key = 'schema_version'", -1, &stmt, nullptr) !=
        SQLITE_OK)
        return std::string("database ") + file_.string() + ": " + sqlite3_errmsg(db_);
    std::string result;
    const int rc = sqlite3_step(stmt);
    if (rc == SQLITE_ROW) {
        const auto* text = reinterpret_cast<const char*>(sqlite3_column_text(stmt, 0));
        const std::string version = text ? text : "";
        result = version == std::to_string(kSchemaVersion)
                     ? "ok"
                     : "database " + file_.string() + ": unsupported schema_version " + version;
    } else if (rc == SQLITE_DONE) {
        result = "database " + file_.string() + ": meta table has no schema_version";
    } else {
        result = std::string("database ") + file_.string() + ": " + sqlite3_errmsg(db_);
    }
    sqlite3_finalize(stmt);
    return result;
}

}  // namespace tessera::server
