// The glTF reader read whole and streamed in chunks, on a glb made from an OBJ:
//   tessera_gltf_read make MESH OUT.glb [draco] → MESH (any input format) as a glb: plain buffers
//                                                 or Draco, the first material's texture embedded
//   tessera_gltf_read whole|chunks FILE.glb    → one JSON line: triangles, seconds, peak RSS
// Run each read in a process of its own (tests/bench/gltf_read.sh) so that the peak RSS is its own.
#include <sys/resource.h>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iostream>
#include <iterator>
#include <string>

#include "tessera/glb_writer.hpp"
#include "tessera/readers.hpp"

namespace {

long peak_rss_mb() {
    rusage u{};
    ::getrusage(RUSAGE_SELF, &u);
    return u.ru_maxrss / 1024;
}

int make(const std::filesystem::path& input, const std::filesystem::path& glb, bool draco) {
    tessera::Mesh m = tessera::read_mesh(input);
    tessera::TileContent c;
    for (std::size_t i = 0; i < m.positions.size(); ++i) c.positions.push_back(float(double(m.positions[i]) + m.origin[i % 3]));
    c.uvs = std::move(m.uvs);
    c.colors = std::move(m.colors);
    c.indices = std::move(m.indices);
    if (!m.materials.empty() && !m.materials[0].texture_bytes.empty()) {
        c.image = m.materials[0].texture_bytes;
    } else if (!m.materials.empty() && m.materials[0].has_texture()) {
        std::ifstream in(m.materials[0].texture_file, std::ios::binary);
        c.image.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
    }
    tessera::GlbOptions options;
    options.draco = draco;
    const auto bytes = tessera::write_glb(c, options);
    std::ofstream(glb, std::ios::binary).write(reinterpret_cast<const char*>(bytes.data()), std::streamsize(bytes.size()));
    std::printf("{\"glb\": \"%s\", \"triangles\": %zu, \"bytes\": %zu}\n", glb.c_str(), c.indices.size() / 3, bytes.size());
    return 0;
}

}  // namespace

int main(int argc, char** argv) {
    if ((argc == 4 || (argc == 5 && std::strcmp(argv[4], "draco") == 0)) && std::strcmp(argv[1], "make") == 0)
        return make(argv[2], argv[3], argc == 5);
    if (argc != 3 || (std::strcmp(argv[1], "whole") != 0 && std::strcmp(argv[1], "chunks") != 0)) {
        std::fprintf(stderr, "usage: %s make MESH OUT.glb [draco] | whole FILE.glb | chunks FILE.glb\n", argv[0]);
        return 2;
    }
    const auto t0 = std::chrono::steady_clock::now();
    std::size_t triangles = 0, chunks = 0;
    try {
        if (std::strcmp(argv[1], "whole") == 0) {
            triangles = tessera::read_gltf(argv[2]).triangle_count();
            chunks = 1;
        } else {
            tessera::read_gltf_chunks(argv[2], 4'000'000, [&](tessera::Mesh& chunk) { triangles += chunk.triangle_count(), ++chunks; });
        }
    } catch (const tessera::InputError& e) {
        std::fprintf(stderr, "%s\n", e.what());
        return 2;
    }
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::printf("{\"read\": \"%s\", \"triangles\": %zu, \"chunks\": %zu, \"seconds\": %.2f, \"peak_rss_mb\": %ld}\n", argv[1], triangles, chunks,
                s, peak_rss_mb());
    return 0;
}
