// Helpers of the builder tests that work with files: a fresh folder per test process, a JSON file,
// a file's bytes, a generated cave to build.
#pragma once

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <unistd.h>

#include <nlohmann/json.hpp>

#include "tessera/builder/cave_generator.hpp"
#include "tessera/builder/pipeline.hpp"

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

// The build report's stage of that name (null when there is none).
inline nlohmann::json stage_named(const nlohmann::json& report, const std::string& name) {
    for (const auto& stage : report.value("stages", nlohmann::json::array()))
        if (stage.value("name", "") == name) return stage;
    return nullptr;
}

// Generates a cave of `triangles` (textures of texture_size²) in dir/cave; the options build it into dir/tiles.
inline BuildOptions generated_cave(const std::filesystem::path& dir, std::size_t triangles, int atlases, std::size_t tile_triangles,
                                   std::size_t error_samples, int texture_size = 256) {
    CaveOptions o;
    o.triangles = triangles;
    o.atlases = atlases;
    o.texture_size = texture_size;
    generate_cave(o, dir / "cave");
    BuildOptions b;
    b.inputs = {dir / "cave" / "cave.obj"};
    b.output = dir / "tiles";
    b.tile_triangles = tile_triangles;
    b.quiet = true;
    b.jobs = 2;
    b.error_samples = error_samples;
    return b;
}

}  // namespace tessera::test
