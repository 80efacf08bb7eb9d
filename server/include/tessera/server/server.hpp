#pragma once
// tessera-serve's HTTP listener: an io_context run by N threads, one asynchronous session per
// connection (Beast), stopped cleanly by SIGINT or SIGTERM.
#include "tessera/server/options.hpp"

namespace tessera::server {

// Opens the database, binds, prints "tessera-serve listening on http://HOST:PORT/" on stdout and
// serves until a signal arrives. Throws std::runtime_error on setup errors (bad folder, db, bind).
void run_server(const ServerOptions& options);

}  // namespace tessera::server
