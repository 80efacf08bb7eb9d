#pragma once
// The server's SQLite file: WAL, foreign keys, and versioned migrations recorded in
// schema_migrations (each applied once, in its own transaction). The annotation store's tables
// are migration 2; meta.schema_version mirrors the latest applied version for /api/health.
#include <filesystem>
#include <mutex>
#include <string>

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

private:
    void migrate();
    std::filesystem::path file_;
    sqlite3* db_ = nullptr;
    std::mutex mutex_;
};

}  // namespace tessera::server
