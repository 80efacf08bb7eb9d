// tessera-serve: streams 3D Tiles and the web viewer over HTTP. See server/README section.
#include "tessera/server/options.hpp"
#include "tessera/server/server.hpp"

#include <malloc.h>

#include <cstdio>
#include <exception>
#include <string>
#include <vector>

int main(int argc, char** argv) {
    // Responses of a few hundred kB (annotation pages) are made and freed on every request: kept
    // in the heap rather than mapped and unmapped each time (or trimmed from a thread's arena),
    // their pages are not faulted in again for every request.
    mallopt(M_MMAP_THRESHOLD, 32 << 20);
    mallopt(M_TRIM_THRESHOLD, 256 << 20);
    const std::vector<std::string> args(argv + 1, argv + argc);
    const auto parsed = tessera::server::parse_options(args);
    if (!parsed.options) {
        std::fputs(parsed.message.c_str(), parsed.exit_code == 0 ? stdout : stderr);
        return parsed.exit_code;
    }
    try {
        tessera::server::run_server(*parsed.options);
    } catch (const std::exception& e) {
        std::fprintf(stderr, "tessera-serve: %s\n", e.what());
        return 1;
    }
    std::fputs("tessera-serve: stopped\n", stderr);
    return 0;
}
