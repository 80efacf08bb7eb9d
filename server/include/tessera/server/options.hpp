#pragma once
// Command line and JSON config of tessera-serve. Flags override config values.
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

namespace tessera::server {

// Roles of the annotation API, each allowed what the one before it is:
// viewer reads (needed only when public-read is off); surveyor creates annotations and edits or
// deletes its own; reviewer edits, deletes and restores anyone's; admin also recomputes measurements.
enum class Role { none = 0, viewer, surveyor, reviewer, admin };

// "viewer", "surveyor", "reviewer", "admin" ("" for none).
const char* role_name(Role role);
// nullopt for a name that is no role.
std::optional<Role> role_from_name(const std::string& name);

// An API token from the config file or --tokens. Files give either "sha256" (hex digest of the
// token; preferred) or the plain "token".
struct ApiToken {
    std::string token_sha256;  // lower-case hex
    std::string user;
    Role role = Role::viewer;
};

struct ServerOptions {
    std::filesystem::path tilesets;     // --tilesets DIR (required)
    std::string db;                     // --db FILE|URI: a SQLite file, or postgresql://…; empty: no annotation store
    std::uint16_t port = 0;             // --port N (required; 0 = any free port)
    std::string host = "127.0.0.1";     // --host
    std::filesystem::path web;          // --web DIR; empty: the first of default_web_roots() that exists
    unsigned threads = 0;               // --threads N (0 = hardware concurrency)
    std::string cors_origin;            // --cors-origin ORIGIN (empty = no CORS headers)
    unsigned max_age = 3600;            // --max-age SECONDS for tiles and static assets
    bool quiet = false;                 // --quiet: no per-request log lines
    std::vector<std::filesystem::path> vocabulary;  // --vocabulary FILE (repeatable): extends the built-in one
    std::vector<ApiToken> tokens;       // config "tokens" and --tokens FILE
    double rate_read = 0;               // --rate-read R: API reads per second per token/address (0 = no limit)
    double rate_write = 0;              // --rate-write R: API writes per second per token/address (0 = no limit)
    unsigned request_timeout = 30;      // --request-timeout S: to receive one request (headers and body), idle included
    unsigned shutdown_timeout = 10;     // --shutdown-timeout S: on SIGTERM/SIGINT, wait this long for in-flight requests
    bool public_read = true;            // --public-read: reading the annotation API needs no token
    std::filesystem::path zones;        // --zones FILE: named zones per tileset (empty = top-level tiles)
    std::string public_url;             // --public-url URL: base of ids and Content-Location (empty = from Host)
    unsigned max_connections = 1024;    // --max-connections N: open connections at once; more are refused
    unsigned max_body_memory = 64;      // --max-body-memory MIB: request bodies being received at once
    unsigned work_timeout = 10;         // --work-timeout S: the most one API request may work on a worker
};

// Result of parsing: either options to run with, or text to print and an exit code
// (--help prints usage and exits 0; an error prints a message and exits 2).
struct ParseResult {
    std::optional<ServerOptions> options;
    std::string message;
    int exit_code = 0;
};

ParseResult parse_options(const std::vector<std::string>& args);

// Where the viewer is looked for without --web, so that it is found from any working directory:
// an install prefix's share/tessera/web (above the executable's bin/), the web/dist of the source
// tree this executable was built from, and web/dist in the working directory.
std::vector<std::filesystem::path> default_web_roots();

}  // namespace tessera::server
