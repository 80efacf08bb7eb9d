// Helpers of the builder tests that work with files: a fresh folder per test process, a JSON file,
// a file's bytes.
#pragma once

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <unistd.h>

#include <nlohmann/json.hpp>

namespace tessera::test {

// TESSERA_BINARY_DIR/<suite>-<pid>/<name>, empty. Per process: ctest runs each test in its own
// process, several at once with -j.
inline std::filesystem::path fresh_dir(const std::string& suite, const std::string& name) {
    const std::filesystem::path dir = std::filesystem::path(TESSERA_BINARY_DIR) / (suite + "-" + std::to_string(::getpid())) / name;
    std::filesystem::remove_all(dir);
    std::filesystem::create_directories(dir);
    return dir;
}

inline nlohmann::json read_json(const std::filesystem::path& file) {
    std::ifstream in(file);
    return nlohmann::json::parse(in);
}

inline std::string bytes_of(const std::filesystem::path& file) {
    std::ifstream in(file, std::ios::binary);
    std::ostringstream s;
    s << in.rdbuf();
    return s.str();
}

}  // namespace tessera::test
