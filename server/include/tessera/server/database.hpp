#pragma once
// The server's SQLite file: WAL, foreign keys, and versioned migrations recorded in
// schema_migrations (each applied once, in its own transaction). The annotation store's tables
// are migrations 2 and 3; meta.schema_version mirrors the latest applied version for /api/health.
//
// Reads run on a pool of connections (read(): one per concurrent reader, WAL lets them read beside
// the writer and each other). Writes go to one connection owned by a writer thread that runs
// queued writes in group commits: every write waiting when a transaction starts goes into it
// (each in its own savepoint), and each caller is released only after the COMMIT (WAL,
// synchronous=FULL: the WAL is fsynced) returned. One fsync then covers many requests.
#include <condition_variable>
#include <deque>
#include <exception>
#include <filesystem>
#include <functional>
#include <future>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

struct sqlite3;

namespace tessera::server {

class Database {
public:
    static constexpr int kSchemaVersion = 4;

    // Opens or creates the file, switches it to WAL and applies pending migrations.
    // Throws std::runtime_error naming the file on failure (also for a file newer than this build).
    explicit Database(const std::filesystem::path& file);
    ~Database();
    Database(const Database&) = delete;
    Database& operator=(const Database&) = delete;

    // "ok", or a message saying what is wrong (for /api/health).
    std::string check();
    // "ok", or why writes fail (AnnotationStore::check_write).
    std::string check_write();

    // A read connection for the lease's lifetime, back to the pool when it ends. Statements run
    // on it see one committed state per statement; wrap several in a transaction to share one.
    class ReadLease {
    public:
        ReadLease(Database& db, sqlite3* connection) : db_(&db), connection_(connection) {}
        ~ReadLease() { db_->release(connection_); }
        ReadLease(const ReadLease&) = delete;
        ReadLease& operator=(const ReadLease&) = delete;
        sqlite3* get() const { return connection_; }

    private:
        Database* db_;
        sqlite3* connection_;
    };
    ReadLease read();
    const std::filesystem::path& file() const { return file_; }

    // Runs `job` on the writer connection inside a group-commit transaction and returns once that
    // transaction is durable. If the job throws, its changes are rolled back (savepoint) and the
    // exception is rethrown here; the other jobs of the batch are unaffected. A failed COMMIT
    // fails every job of the batch. Thread-safe; callers block, so call it from a worker thread.
    void write(std::function<void(sqlite3*)> job);

    // Transactions committed and jobs run by the writer so far (for tests and the log).
    std::size_t commits() const;

private:
    struct WriteJob {
        std::function<void(sqlite3*)> run;
        std::promise<void> done;
    };
    void migrate(sqlite3* db);
    void release(sqlite3* connection);
    void writer_loop();
    void commit_batch(std::deque<WriteJob>& batch);
    std::filesystem::path file_;
    std::mutex readers_mutex_;
    std::vector<sqlite3*> idle_readers_;

    sqlite3* writer_ = nullptr;
    mutable std::mutex queue_mutex_;
    std::condition_variable queue_cv_;
    std::deque<WriteJob> queue_;
    bool stopping_ = false;
    std::size_t commits_ = 0;
    std::string write_problem_;  // the last batch's StorageFull message; "" after a good commit
    std::thread writer_thread_;
};

}  // namespace tessera::server
