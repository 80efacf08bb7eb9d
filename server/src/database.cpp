#include "tessera/server/database.hpp"

#include <sqlite3.h>

#include <stdexcept>

namespace tessera::server {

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
        exec("CREATE TABLE IF NOT EXISTS meta(key TEXT PRIMARY KEY, value TEXT)");
        exec("INSERT OR IGNORE INTO meta(key, value) VALUES('schema_version', '1')");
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
