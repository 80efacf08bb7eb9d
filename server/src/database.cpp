#include "tessera/server/database.hpp"

#include <sqlite3.h>

#include <stdexcept>
#include <vector>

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

// Writes queued while one transaction commits join the next one, up to this many.
constexpr std::size_t kMaxBatch = 512;

void exec_on(sqlite3* db, const std::filesystem::path& file, const char* sql) {
    char* err = nullptr;
    if (sqlite3_exec(db, sql, nullptr, nullptr, &err) != SQLITE_OK) {
        std::string msg = err ? err : "unknown error";
        sqlite3_free(err);
        throw std::runtime_error("database " + file.string() + ": " + msg + " (in: " + sql + ")");
    }
}

sqlite3* open_connection(const std::filesystem::path& file) {
    sqlite3* db = nullptr;
    if (sqlite3_open_v2(file.c_str(), &db, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_FULLMUTEX,
                        nullptr) != SQLITE_OK) {
        std::string msg = db ? sqlite3_errmsg(db) : "out of memory";
        sqlite3_close(db);
        throw std::runtime_error("cannot open database " + file.string() + ": " + msg);
    }
    sqlite3_busy_timeout(db, 5000);
    try {
        exec_on(db, file, "PRAGMA journal_mode=WAL");
        exec_on(db, file, "PRAGMA foreign_keys=ON");
        // In WAL mode FULL fsyncs the WAL at every commit: a write acknowledged to a client survives
        // a power cut, not only a crash of the process (NORMAL). Group commit pays for it.
        exec_on(db, file, "PRAGMA synchronous=FULL");
        // 64 MiB page cache and memory-mapped reads: the R*Tree and index pages of a million
        // annotations stay in memory.
        exec_on(db, file, "PRAGMA cache_size=-65536");
        exec_on(db, file, "PRAGMA mmap_size=268435456");
    } catch (...) {
        sqlite3_close(db);
        throw;
    }
    return db;
}

}  // namespace

Database::Database(const std::filesystem::path& file) : file_(file) {
    db_ = open_connection(file);
    try {
        migrate();
        if (auto status = check(); status != "ok") throw std::runtime_error(status);
        writer_ = open_connection(file);
    } catch (...) {
        sqlite3_close(db_);
        db_ = nullptr;
        throw;
    }
    // The WAL is checkpointed by the writer after a commit once it passes 1000 pages (SQLite's
    // default), so it stays small; committed data is durable in the WAL before that.
    writer_thread_ = std::thread([this] { writer_loop(); });
}

Database::~Database() {
    {
        std::lock_guard lock(queue_mutex_);
        stopping_ = true;
    }
    queue_cv_.notify_all();
    writer_thread_.join();  // runs what is still queued first
    sqlite3_close(writer_);
    sqlite3_close(db_);
}

void Database::exec(const char* sql) { exec_on(db_, file_, sql); }

void Database::write(std::function<void(sqlite3*)> job) {
    WriteJob w{std::move(job), {}};
    auto done = w.done.get_future();
    {
        std::lock_guard lock(queue_mutex_);
        if (stopping_) throw std::runtime_error("database " + file_.string() + " is closing");
        queue_.push_back(std::move(w));
    }
    queue_cv_.notify_one();
    done.get();
}

std::size_t Database::commits() const {
    std::lock_guard lock(queue_mutex_);
    return commits_;
}

void Database::writer_loop() {
    std::deque<WriteJob> batch;
    while (true) {
        {
            std::unique_lock lock(queue_mutex_);
            queue_cv_.wait(lock, [&] { return stopping_ || !queue_.empty(); });
            if (queue_.empty()) return;  // stopping, and nothing left
            while (!queue_.empty() && batch.size() < kMaxBatch) {
                batch.push_back(std::move(queue_.front()));
                queue_.pop_front();
            }
        }
        commit_batch(batch);
        batch.clear();
    }
}

void Database::commit_batch(std::deque<WriteJob>& batch) {
    std::vector<std::exception_ptr> errors(batch.size());
    try {
        exec_on(writer_, file_, "BEGIN IMMEDIATE");
    } catch (...) {
        for (auto& job : batch) job.done.set_exception(std::current_exception());
        return;
    }
    for (std::size_t i = 0; i < batch.size(); ++i) {
        try {
            exec_on(writer_, file_, "SAVEPOINT job");
            try {
                batch[i].run(writer_);
            } catch (...) {
                errors[i] = std::current_exception();
                exec_on(writer_, file_, "ROLLBACK TO job");
            }
            exec_on(writer_, file_, "RELEASE job");
        } catch (...) {
            if (!errors[i]) errors[i] = std::current_exception();
        }
    }
    std::exception_ptr commit_error;
    try {
        exec_on(writer_, file_, "COMMIT");
    } catch (...) {
        commit_error = std::current_exception();
        sqlite3_exec(writer_, "ROLLBACK", nullptr, nullptr, nullptr);
    }
    {
        std::lock_guard lock(queue_mutex_);
        ++commits_;
    }
    for (std::size_t i = 0; i < batch.size(); ++i) {
        if (commit_error) batch[i].done.set_exception(commit_error);
        else if (errors[i]) batch[i].done.set_exception(errors[i]);
        else batch[i].done.set_value();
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
