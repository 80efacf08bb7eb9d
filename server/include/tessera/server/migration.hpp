#pragma once
// One step of a store's schema (SQLite and PostgreSQL each keep their own append-only list).

namespace tessera::server {

struct Migration {
    int version;
    const char* name;
    const char* sql;
};

}  // namespace tessera::server
