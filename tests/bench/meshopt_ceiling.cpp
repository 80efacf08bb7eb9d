// The speed ceiling of the LOD stage: one meshopt_simplify over a whole input mesh, timed alone.
// Usage: tessera_meshopt_ceiling MESH.obj [ratio=0.25]
#include <chrono>
#include <cstdio>
#include <string>
#include <vector>

#include <meshoptimizer.h>

#include "tessera/readers.hpp"

int main(int argc, char** argv) {
    if (argc < 2) {
        std::fprintf(stderr, "usage: %s MESH [ratio]\n", argv[0]);
        return 2;
    }
    const double ratio = argc > 2 ? std::stod(argv[2]) : 0.25;
    try {
        auto t0 = std::chrono::steady_clock::now();
        tessera::Mesh mesh = tessera::read_mesh(argv[1]);
        auto t1 = std::chrono::steady_clock::now();
        std::vector<unsigned> out(mesh.indices.size());
        const std::size_t target = std::size_t(double(mesh.indices.size() / 3) * ratio) * 3;
        std::size_t n = meshopt_simplify(out.data(), mesh.indices.data(), mesh.indices.size(), mesh.positions.data(),
                                         mesh.vertex_count(), 12, target, 1.0f, meshopt_SimplifyLockBorder, nullptr);
        auto t2 = std::chrono::steady_clock::now();
        const double read_s = std::chrono::duration<double>(t1 - t0).count();
        const double simplify_s = std::chrono::duration<double>(t2 - t1).count();
        std::printf("{\"triangles\": %zu, \"read_s\": %.3f, \"meshopt_simplify_s\": %.3f, \"output_triangles\": %zu, "
                    "\"meshopt_triangles_per_s\": %.0f}\n",
                    mesh.triangle_count(), read_s, simplify_s, n / 3, double(mesh.triangle_count()) / simplify_s);
    } catch (const std::exception& e) {
        std::fprintf(stderr, "error: %s\n", e.what());
        return 1;
    }
    return 0;
}
