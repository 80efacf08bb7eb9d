#include "tessera/server/database.hpp"

#include "tessera/server/annotation_store.hpp"
#include "tessera/server/migration.hpp"

#include <sqlite3.h>
#include <sys/statvfs.h>

#include <stdexcept>
#include <vector>

namespace tessera::server {
namespace {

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
    // Listings splice each annotation's stored JSON into the page instead of parsing it: the JSON
    // moves to its own table (the annotations rows stay small for the index-driven filters and
    // counts), kept as clients see it but for the members that depend on the server's URL. The
    // geometry is kept as WKT for the exact tile and zone tests, the measured tileset version for
    // the recompute check, the live count per tileset for unfiltered totals. Revisions of an
    // annotation may be removed only once it is deleted (a purge).
    {3, "listing documents, stored geometry, counts, purges",
     R"sql(
CREATE TABLE annotation_documents(
  seq INTEGER PRIMARY KEY REFERENCES annotations(seq),
  listing TEXT NOT NULL);
INSERT INTO annotation_documents(seq, listing)
  SELECT seq, json_set(json_remove(body, '$.id', '$.continues'),
                       '$.creator', json_object('type', 'Person', 'name', creator),
                       '$.created', created, '$.modified', modified)
  FROM annotations;
ALTER TABLE annotations ADD COLUMN measured_version TEXT NOT NULL DEFAULT '';
ALTER TABLE annotations ADD COLUMN wkt TEXT NOT NULL DEFAULT '';
UPDATE annotations SET
  measured_version = coalesce(json_extract(body, '$.measurement.tilesetVersion'), ''),
  wkt = CASE json_extract(body, '$.target.selector.type')
          WHEN 'PointSelector' THEN printf('POINT Z (%.17g %.17g %.17g)', json_extract(body, '$.target.selector.x'),
                                           json_extract(body, '$.target.selector.y'), json_extract(body, '$.target.selector.z'))
          ELSE json_extract(body, '$.target.selector.value') END;
ALTER TABLE annotations DROP COLUMN body;
CREATE TABLE tileset_counts(tileset TEXT PRIMARY KEY, live INTEGER NOT NULL) WITHOUT ROWID;
INSERT INTO tileset_counts(tileset, live) SELECT tileset, count(*) FROM annotations WHERE deleted = 0 GROUP BY tileset;
CREATE TRIGGER annotations_count_insert AFTER INSERT ON annotations WHEN new.deleted = 0 BEGIN
  INSERT INTO tileset_counts(tileset, live) VALUES(new.tileset, 1) ON CONFLICT(tileset) DO UPDATE SET live = live + 1;
END;
CREATE TRIGGER annotations_count_update AFTER UPDATE OF tileset, deleted ON annotations BEGIN
  UPDATE tileset_counts SET live = live - 1 WHERE old.deleted = 0 AND tileset = old.tileset;
  INSERT INTO tileset_counts(tileset, live) SELECT new.tileset, 1 WHERE new.deleted = 0
    ON CONFLICT(tileset) DO UPDATE SET live = live + 1;
END;
CREATE TRIGGER annotations_count_delete AFTER DELETE ON annotations WHEN old.deleted = 0 BEGIN
  UPDATE tileset_counts SET live = live - 1 WHERE tileset = old.tileset;
END;
DROP TRIGGER revisions_no_delete;
CREATE TRIGGER revisions_no_delete BEFORE DELETE ON revisions
  WHEN coalesce((SELECT deleted FROM annotations WHERE seq = old.annotation_seq), 0) = 0
  BEGIN SELECT RAISE(ABORT, 'revisions are append-only (a purge removes those of deleted annotations)'); END;
CREATE TABLE purges(
  seq INTEGER PRIMARY KEY,
  at TEXT NOT NULL,
  author TEXT NOT NULL,
  tileset TEXT NOT NULL,
  deleted_before TEXT NOT NULL,
  ids TEXT NOT NULL);
)sql"},
    // The R*Tree answers a box query alone: it holds only live annotations, and their tileset as
    // a fourth dimension, so that neither the tileset nor the deletion needs the annotations row
    // of every match. A tileset spans [id, id + 0.5] (exact in float32), not a single value:
    // with no extent in one dimension every box has no volume, and the R*Tree, which places and
    // splits its entries by volume, degrades to a list (a 0.2 m query then took 140 ms, not
    // 0.1 ms, at 1 M annotations). Triggers keep it in step with the rows.
    {4, "spatial index of live annotations per tileset",
     R"sql(
CREATE TABLE tileset_ids(id INTEGER PRIMARY KEY, name TEXT NOT NULL UNIQUE);
INSERT INTO tileset_ids(name) SELECT DISTINCT tileset FROM annotations ORDER BY tileset;
DROP TABLE annotation_boxes;
CREATE VIRTUAL TABLE annotation_boxes USING rtree(seq, mint, maxt, minx, maxx, miny, maxy, minz, maxz);
INSERT INTO annotation_boxes SELECT a.seq, t.id, t.id + 0.5, a.minx, a.maxx, a.miny, a.maxy, a.minz, a.maxz
  FROM annotations a JOIN tileset_ids t ON t.name = a.tileset WHERE a.deleted = 0;
CREATE TRIGGER annotation_boxes_insert AFTER INSERT ON annotations WHEN new.deleted = 0 BEGIN
  INSERT OR IGNORE INTO tileset_ids(name) VALUES(new.tileset);
  INSERT INTO annotation_boxes SELECT new.seq, id, id + 0.5, new.minx, new.maxx, new.miny, new.maxy, new.minz, new.maxz
    FROM tileset_ids WHERE name = new.tileset;
END;
CREATE TRIGGER annotation_boxes_update AFTER UPDATE OF tileset, deleted, minx, miny, minz, maxx, maxy, maxz ON annotations BEGIN
  DELETE FROM annotation_boxes WHERE seq = old.seq;
  INSERT OR IGNORE INTO tileset_ids(name) SELECT new.tileset WHERE new.deleted = 0;
  INSERT INTO annotation_boxes SELECT new.seq, id, id + 0.5, new.minx, new.maxx, new.miny, new.maxy, new.minz, new.maxz
    FROM tileset_ids WHERE name = new.tileset AND new.deleted = 0;
END;
CREATE TRIGGER annotation_boxes_delete AFTER DELETE ON annotations BEGIN
  DELETE FROM annotation_boxes WHERE seq = old.seq;
END;
)sql"},
};

// Writes queued while one transaction commits join the next one, up to this many.
constexpr std::size_t kMaxBatch = 512;

void exec_on(sqlite3* db, const std::filesystem::path& file, const char* sql) {
    char* err = nullptr;
    if (const int rc = sqlite3_exec(db, sql, nullptr, nullptr, &err); rc != SQLITE_OK) {
        std::string msg = err ? err : "unknown error";
        sqlite3_free(err);
        msg = "database " + file.string() + ": " + msg;
        if ((rc & 0xff) == SQLITE_FULL) throw StorageFull(msg);
        throw std::runtime_error(msg + " (in: " + sql + ")");
    }
}

// cache_mib: SQLite's own page cache; reads of the file beyond it come through the memory map
// (and the OS page cache), shared by every connection.
sqlite3* open_connection(const std::filesystem::path& file, int cache_mib) {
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
        // Memory-mapped reads (SQLite caps the map at 2 GiB): the R*Tree, index and row pages of a
        // million annotations stay in memory without a copy per connection.
        exec_on(db, file, ("PRAGMA cache_size=-" + std::to_string(cache_mib * 1024)).c_str());
        exec_on(db, file, "PRAGMA mmap_size=2147418112");
    } catch (...) {
        sqlite3_close(db);
        throw;
    }
    return db;
}

// The writer's cache holds what a batch of inserts touches; readers mostly read through the map.
constexpr int kWriterCacheMiB = 64;
constexpr int kReaderCacheMiB = 8;

}  // namespace

Database::Database(const std::filesystem::path& file) : file_(file) {
    writer_ = open_connection(file, kWriterCacheMiB);
    try {
        migrate(writer_);
        if (auto status = check(); status != "ok") throw std::runtime_error(status);
        // A database that opens but cannot be written (read-only file or mount) would fail every
        // write later: refuse it now, with a write that is rolled back.
        try {
            exec_on(writer_, file_, "SAVEPOINT probe");
            exec_on(writer_, file_, "INSERT INTO meta(key, value) VALUES('write_probe', '') ON CONFLICT(key) DO NOTHING");
            exec_on(writer_, file_, "ROLLBACK TO probe");
            exec_on(writer_, file_, "RELEASE probe");
        } catch (const std::exception& e) {
            throw std::runtime_error(std::string(e.what()) + ": tessera-serve must be able to write its database (check the "
                                     "file's permissions and how its filesystem is mounted)");
        }
    } catch (...) {
        for (auto* reader : idle_readers_) sqlite3_close(reader);
        sqlite3_close(writer_);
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
    for (auto* reader : idle_readers_) sqlite3_close(reader);
}

Database::ReadLease Database::read() {
    {
        std::lock_guard lock(readers_mutex_);
        if (!idle_readers_.empty()) {
            auto* connection = idle_readers_.back();
            idle_readers_.pop_back();
            return ReadLease(*this, connection);
        }
    }
    return ReadLease(*this, open_connection(file_, kReaderCacheMiB));
}

void Database::release(sqlite3* connection) {
    std::lock_guard lock(readers_mutex_);
    idle_readers_.push_back(connection);
}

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
    // A batch that found the storage full says so in check_write() until one commits cleanly.
    std::string full;
    auto note = [&](const std::exception_ptr& e) {
        if (!e || !full.empty()) return;
        try {
            std::rethrow_exception(e);
        } catch (const StorageFull& f) {
            full = f.what();
        } catch (...) {
        }
    };
    note(commit_error);
    for (const auto& e : errors) note(e);
    {
        std::lock_guard lock(queue_mutex_);
        ++commits_;
        write_problem_ = full.empty() ? "" : "the last write failed: " + full;
    }
    for (std::size_t i = 0; i < batch.size(); ++i) {
        if (commit_error) batch[i].done.set_exception(commit_error);
        else if (errors[i]) batch[i].done.set_exception(errors[i]);
        else batch[i].done.set_value();
    }
}

void Database::migrate(sqlite3* db) {
    exec_on(db, file_, "CREATE TABLE IF NOT EXISTS schema_migrations(version INTEGER PRIMARY KEY, name TEXT NOT NULL, applied_at TEXT NOT NULL)");
    int current = 0;
    sqlite3_stmt* stmt = nullptr;
    if (sqlite3_prepare_v2(db, "SELECT coalesce(max(version), 0) FROM schema_migrations", -1, &stmt, nullptr) == SQLITE_OK &&
        sqlite3_step(stmt) == SQLITE_ROW)
        current = sqlite3_column_int(stmt, 0);
    sqlite3_finalize(stmt);
    if (current > kSchemaVersion)
        throw std::runtime_error("database " + file_.string() + ": schema version " + std::to_string(current) +
                                 " is newer than this tessera-serve (" + std::to_string(kSchemaVersion) + ")");
    for (const auto& m : kMigrations) {
        if (m.version <= current) continue;
        exec_on(db, file_, "BEGIN IMMEDIATE");
        try {
            exec_on(db, file_, m.sql);
            const std::string record = "INSERT INTO schema_migrations(version, name, applied_at) VALUES(" +
                                       std::to_string(m.version) + ", '" + m.name + "', strftime('%Y-%m-%dT%H:%M:%SZ', 'now'));"
                                       "INSERT INTO meta(key, value) VALUES('schema_version', '" + std::to_string(m.version) +
                                       "') ON CONFLICT(key) DO UPDATE SET value = excluded.value;";
            exec_on(db, file_, record.c_str());
            exec_on(db, file_, "COMMIT");
        } catch (...) {
            sqlite3_exec(db, "ROLLBACK", nullptr, nullptr, nullptr);
            throw;
        }
    }
}

std::string Database::check_write() {
    struct statvfs fs {};
    if (::statvfs(file_.parent_path().empty() ? "." : file_.parent_path().c_str(), &fs) == 0 && (fs.f_flag & ST_RDONLY))
        return "database " + file_.string() + " is on a read-only filesystem";
    if (sqlite3_db_readonly(writer_, "main") == 1) return "database " + file_.string() + " is read-only";
    std::lock_guard lock(queue_mutex_);
    return write_problem_.empty() ? "ok" : write_problem_;
}

std::string Database::check() {
    const auto lease = read();
    sqlite3* db = lease.get();
    sqlite3_stmt* stmt = nullptr;
    if (sqlite3_prepare_v2(db, "SELECT value FROM meta WHERE key = 'schema_version'", -1, &stmt, nullptr) !=
        SQLITE_OK)
        return std::string("database ") + file_.string() + ": " + sqlite3_errmsg(db);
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
        result = std::string("database ") + file_.string() + ": " + sqlite3_errmsg(db);
    }
    sqlite3_finalize(stmt);
    return result;
}

}  // namespace tessera::server
