#pragma once
// The server's SQLite file: WAL, foreign keys, and versioned migrations recorded in
// schema_migrations (each applied once, in its own transaction). The annotation store's tables
// are migration 2; meta.schema_version mirrors the latest applied version for /api/health.
//
// Two connections: one for reads (handle(), serialised by mutex()) and one owned by a writer
// thread that runs queued writes in group commits: every write waiting when a transaction starts
// goes into it (each in its own savepoint), and each caller is released only after the COMMIT
// (WAL, synchronous=FULL: the WAL is fsynced) returned. One fsync then covers many requests.
#include <condition_variable>
#include <deque>
#include <exception>
#include <filesystem>
#include <functional>
#include <future>
#include <mutex>
#include <string>
#include <thread>

struct sqlite3;

namespace tessera::server {

class Database {
public:
    static constexpr int kSchemaVersion = 2;

    // Opens or creates the file, switches it to WAL and applies pending migrations.
    // Throws std::runtime_error naming the file on failure (also for a file newer than this build).
    explicit Database(const std::filesystem::path& file);
    ~Database();
    Database(const Database&) = delete;
    Database& operator=(const Database&) = delete;

    // "ok", or a message saying what is wrong (for /api/health).
    std::string check();

    // The connection and the lock that serialises its use (one connection, FULLMUTEX; the lock
    // keeps multi-statement transactions whole).
    sqlite3* handle() const { return db_; }
    std::mutex& mutex() { return mutex_; }
    const std::filesystem::path& file() const { return file_; }
    void exec(const char* sql);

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
    void migrate();
    void writer_loop();
    void commit_batch(std::deque<WriteJob>& batch);
    std::filesystem::path file_;
    sqlite3* db_ = nullptr;
    std::mutex mutex_;

    sqlite3* writer_ = nullptr;
    mutable std::mutex queue_mutex_;
    std::condition_variable queue_cv_;
    std::deque<WriteJob> queue_;
    bool stopping_ = false;
    std::size_t commits_ = 0;
    std::thread writer_thread_;
};

}  // namespace tessera::server
