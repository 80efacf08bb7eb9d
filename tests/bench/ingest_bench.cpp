// The stages of a build before and around the LOD's own work, one at a time, on any input:
//   tessera_ingest_bench INPUT [TILE_TRIANGLES] [ROUNDS]
// read (read_mesh), partition (partition_kdtree), the model's open boundary
// (open_boundary_vertices) and the border edges of every leaf tile (border_edges, as the LOD asks
// for them per tile), each ROUNDS times (default 1). Prints one JSON line per stage: wall and CPU
// seconds (of the fastest round) and a hash of what the stage gave, so that a change to a stage can
// be checked to give the same result (the hashes) in less time (the seconds), and the minor page
// faults (fresh memory first touched: in a VM they cost as much as the work).
#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <string>

#include <tbb/parallel_for.h>

#include "tessera/builder/partition.hpp"
#include "tessera/builder/simplify.hpp"
#include "tessera/builder/skirt.hpp"
#include "tessera/readers.hpp"

namespace {

double cpu_seconds() {
    rusage u{};
    ::getrusage(RUSAGE_SELF, &u);
    return double(u.ru_utime.tv_sec + u.ru_stime.tv_sec) + 1e-6 * double(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

struct Hash {
    std::uint64_t h = 1469598103934665603ull;
    void bytes(const void* data, std::size_t n) {
        const auto* p = static_cast<const unsigned char*>(data);
        for (std::size_t i = 0; i < n; ++i) h = (h ^ p[i]) * 1099511628211ull;
    }
    template <class T>
    void add(const std::vector<T>& v) {
        const std::uint64_t n = v.size();
        bytes(&n, sizeof n);
        bytes(v.data(), v.size() * sizeof(T));
    }
};

// Runs `stage` `rounds` times and prints the fastest round's figures (minor page faults of the
// last) with the hash of what it made (`hash`, not timed).
void measure(const char* name, int rounds, const std::function<void()>& stage, const std::function<std::uint64_t()>& hash) {
    double best_wall = 1e300, best_cpu = 1e300;
    long faults = 0;
    for (int r = 0; r < rounds; ++r) {
        rusage u0{}, u1{};
        ::getrusage(RUSAGE_SELF, &u0);
        const double c0 = cpu_seconds();
        const auto t0 = std::chrono::steady_clock::now();
        stage();
        best_wall = std::min(best_wall, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
        best_cpu = std::min(best_cpu, cpu_seconds() - c0);
        ::getrusage(RUSAGE_SELF, &u1);
        faults = u1.ru_minflt - u0.ru_minflt;
    }
    std::printf("{\"stage\": \"%s\", \"wall_s\": %.3f, \"cpu_s\": %.3f, \"minor_faults\": %ld, \"hash\": \"%016llx\"}\n", name,
                best_wall, best_cpu, faults, static_cast<unsigned long long>(hash()));
    std::fflush(stdout);
}

}  // namespace

int main(int argc, char** argv) {
    if (argc < 2 || argc > 4) {
        std::fprintf(stderr, "usage: %s INPUT [TILE_TRIANGLES] [ROUNDS]\n", argv[0]);
        return 2;
    }
    const std::size_t tile_triangles = argc > 2 ? std::strtoull(argv[2], nullptr, 10) : 32768;
    const int rounds = argc > 3 ? std::max(1, std::atoi(argv[3])) : 1;
    try {
        tessera::Mesh mesh;
        measure(
            "read", rounds,
            [&] {
                mesh = tessera::Mesh();
                mesh = tessera::read_mesh(argv[1]);
            },
            [&] {
                Hash h;
                h.add(mesh.positions);
                h.add(mesh.uvs);
                h.add(mesh.colors);
                h.add(mesh.indices);
                h.add(mesh.triangle_material);
                h.bytes(mesh.origin.data(), sizeof mesh.origin);
                return h.h;
            });
        std::printf("{\"triangles\": %zu, \"vertices\": %zu}\n", mesh.triangle_count(), mesh.vertex_count());
        std::vector<tessera::TileNode> nodes;
        measure(
            "partition", rounds, [&] { nodes = tessera::partition_kdtree(mesh, tile_triangles); },
            [&] {
                Hash h;
                for (const auto& n : nodes) {
                    h.bytes(n.path.data(), n.path.size());
                    h.add(n.children);
                    h.add(n.indices);
                }
                return h.h;
            });
        std::vector<std::uint8_t> open;
        measure(
            "open_boundary", rounds, [&] { open = tessera::open_boundary_vertices(mesh); },
            [&] {
                Hash h;
                h.add(open);
                return h.h;
            });
        std::vector<tessera::LocalMesh> leaves;
        for (const auto& n : nodes)
            if (n.children.empty()) leaves.push_back(tessera::make_local(mesh, n.indices));
        std::vector<std::vector<tessera::BorderEdge>> borders(leaves.size());
        measure(
            "border_edges", rounds,
            [&] {
                tbb::parallel_for(std::size_t(0), leaves.size(),
                                  [&](std::size_t i) { borders[i] = tessera::border_edges(leaves[i].positions, leaves[i].indices); });
            },
            [&] {
                Hash h;
                for (const auto& b : borders) h.add(b);
                return h.h;
            });
    } catch (const std::exception& e) {
        std::fprintf(stderr, "%s\n", e.what());
        return 1;
    }
    return 0;
}
