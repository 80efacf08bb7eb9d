#pragma once
// The server's SQLite file. Today it only holds the schema version; the annotation store
// (a later issue) adds its tables here.
#include <filesystem>
#include <mutex>
#include <string>

struct sqlite3;

namespace tessera::server {

class Database {
public:
    static constexpr int kSchemaVersion = 1;

    // Opens or creates the file, switches it to WAL and creates the meta table.
    // Throws std::runtime_error naming the file on failure.
    explicit Database(const std::filesystem::path& file);
    ~Database();
    Database(const Database&) = delete;
    Database& operator=(const Database&) = delete;

    // "ok", or a message saying what is wrong (for /api/health).
    std::string check();

private:
    void exec(const char* sql);
    std::filesystem::path file_;
    sqlite3* db_ = nullptr;
    std::mutex mutex_;
};

}  // namespace tessera::server
