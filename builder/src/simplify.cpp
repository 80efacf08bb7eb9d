#include "tessera/builder/simplify.hpp"

#include <algorithm>
#include <unordered_map>

#include <meshoptimizer.h>

namespace tessera {

LocalMesh make_local(const Mesh& mesh, std::span<const std::uint32_t> indices) {
    LocalMesh local;
    std::unordered_map<std::uint32_t, std::uint32_t> remap;
    remap.reserve(indices.size() / 2);
    local.indices.reserve(indices.size());
    for (std::uint32_t v : indices) {
        auto [it, inserted] = remap.try_emplace(v, std::uint32_t(local.source_vertex.size()));
        if (inserted) local.source_vertex.push_back(v);
        local.indices.push_back(it->second);
    }
    local.positions.resize(local.source_vertex.size() * 3);
    for (std::size_t i = 0; i < local.source_vertex.size(); ++i)
        std::copy_n(&mesh.positions[3 * std::size_t(local.source_vertex[i])], 3, &local.positions[3 * i]);
    return local;
}

std::vector<std::uint32_t> simplify_tile(const Mesh& mesh, std::span<const std::uint32_t> indices,
                                         std::size_t target_triangles) {
    // meshopt_simplify asserts target ≤ input: a tile already within its target stays as it is.
    if (target_triangles * 3 >= indices.size()) return {indices.begin(), indices.end()};
    LocalMesh local = make_local(mesh, indices);
    std::vector<std::uint32_t> out(local.indices.size());
    // The triangle count drives the simplification; the measured error is what gets declared.
    const float no_error_limit = 1.0f;
    std::size_t count = meshopt_simplify(out.data(), local.indices.data(), local.indices.size(), local.positions.data(),
                                         local.source_vertex.size(), sizeof(float) * 3, target_triangles * 3,
                                         no_error_limit, meshopt_SimplifyLockBorder, nullptr);
    out.resize(count);
    for (auto& v : out) v = local.source_vertex[v];
    return out;
}

}  // namespace tessera
