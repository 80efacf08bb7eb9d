#pragma once
// SHA-256 (FIPS 180-4), so API tokens can be kept in config files as hashes only.
#include <string>
#include <string_view>

namespace tessera::server {

// Lower-case hex digest of the bytes.
std::string sha256_hex(std::string_view bytes);

}  // namespace tessera::server
