#include "tessera/builder/simplify.hpp"

#include <algorithm>
#include <numeric>

#include <meshoptimizer.h>

#include "tessera/builder/skirt.hpp"

static_assert(MESHOPTIMIZER_VERSION >= 220, "meshoptimizer 0.22 or later (CMakeLists.txt fetches it)");

namespace tessera {

LocalMesh make_local(const Mesh& mesh, std::span<const std::uint32_t> indices) {
    LocalMesh local;
    // Mesh vertex → local vertex in an open-addressed table (linear probing) with a slot per index,
    // so never full (a closed surface fills a sixth of it): std::unordered_map took a node
    // allocation per vertex, and malloc and free were 5 % of the untextured build's CPU.
    std::size_t size = 64;
    while (size < indices.size()) size *= 2;
    std::vector<std::uint64_t> slots(size, ~std::uint64_t(0));  // mesh vertex << 32 | local vertex
    local.indices.reserve(indices.size());
    for (std::uint32_t v : indices) {
        std::size_t h = (std::size_t(v) * 0x9E3779B1u) & (size - 1);
        while (slots[h] != ~std::uint64_t(0) && std::uint32_t(slots[h] >> 32) != v) h = (h + 1) & (size - 1);
        if (slots[h] == ~std::uint64_t(0)) {
            slots[h] = std::uint64_t(v) << 32 | std::uint32_t(local.source_vertex.size());
            local.source_vertex.push_back(v);
        }
        local.indices.push_back(std::uint32_t(slots[h]));
    }
    local.positions.resize(local.source_vertex.size() * 3);
    for (std::size_t i = 0; i < local.source_vertex.size(); ++i)
        std::copy_n(&mesh.positions[3 * std::size_t(local.source_vertex[i])], 3, &local.positions[3 * i]);
    return local;
}

std::vector<std::uint32_t> weld_by_position(std::span<const float> positions) {
    const std::size_t nv = positions.size() / 3;
    if (nv == 0) return {};
    // meshopt wants whole triangles: the identity list is padded with its last vertex.
    std::vector<std::uint32_t> identity((nv + 2) / 3 * 3, std::uint32_t(nv - 1)), shadow(identity.size());
    for (std::size_t i = 0; i < nv; ++i) identity[i] = std::uint32_t(i);
    meshopt_generateShadowIndexBuffer(shadow.data(), identity.data(), identity.size(), positions.data(), nv,
                                      sizeof(float) * 3, sizeof(float) * 3);
    shadow.resize(nv);
    return shadow;
}

LocalMesh simplification_input(const Mesh& mesh, std::span<const std::uint32_t> indices, Seams seams) {
    LocalMesh local = make_local(mesh, indices);
    if (seams == Seams::keep) return local;
    // One vertex per position, and only those: meshopt reads unused duplicates as seams.
    const std::vector<std::uint32_t> weld = weld_by_position(local.positions);
    std::vector<std::uint32_t> compact(weld.size(), ~0u);
    LocalMesh welded;
    for (std::size_t v = 0; v < weld.size(); ++v) {
        if (weld[v] != v) continue;
        compact[v] = std::uint32_t(welded.source_vertex.size());
        welded.source_vertex.push_back(local.source_vertex[v]);
        welded.positions.insert(welded.positions.end(), &local.positions[3 * v], &local.positions[3 * v] + 3);
    }
    welded.indices.reserve(local.indices.size());
    for (std::uint32_t v : local.indices) welded.indices.push_back(compact[weld[v]]);
    welded.one_per_position = true;
    return welded;
}

std::vector<std::uint32_t> position_weld(const LocalMesh& mesh) {
    if (!mesh.one_per_position) return weld_by_position(mesh.positions);
    std::vector<std::uint32_t> identity(mesh.positions.size() / 3);
    std::iota(identity.begin(), identity.end(), 0u);
    return identity;
}

namespace {

// meshopt_simplify on a prepared input; local indices out.
std::vector<std::uint32_t> simplify_to_local(const LocalMesh& input, std::size_t target_triangles, Borders borders) {
    // meshopt_simplify asserts target ≤ input: a tile already within its target stays as it is.
    if (target_triangles * 3 >= input.indices.size()) return input.indices;
    std::vector<std::uint32_t> out(input.indices.size());
    const std::size_t count = meshopt_simplify(out.data(), input.indices.data(), input.indices.size(), input.positions.data(),
                                               input.source_vertex.size(), sizeof(float) * 3, target_triangles * 3, 1.0f,
                                               borders == Borders::lock ? meshopt_SimplifyLockBorder : 0, nullptr);
    out.resize(count);
    return out;
}

std::vector<std::uint32_t> to_source(const LocalMesh& input, std::vector<std::uint32_t> local) {
    for (auto& v : local) v = input.source_vertex[v];
    return local;
}

}  // namespace

std::vector<std::uint32_t> simplify_tile(const LocalMesh& input, std::size_t target_triangles, Borders borders) {
    return to_source(input, simplify_to_local(input, target_triangles, borders));
}

std::vector<std::uint32_t> simplify_tile(const Mesh& mesh, std::span<const std::uint32_t> indices,
                                         std::size_t target_triangles, Seams seams, Borders borders) {
    if (target_triangles * 3 >= indices.size()) return {indices.begin(), indices.end()};
    return simplify_tile(simplification_input(mesh, indices, seams), target_triangles, borders);
}

std::vector<std::uint32_t> simplify_within_budget(const LocalMesh& input, std::size_t target_triangles, std::size_t budget) {
    std::size_t target = std::max<std::size_t>(1, std::min(target_triangles, budget));
    std::vector<std::uint32_t> out;
    const std::vector<std::uint32_t> weld = position_weld(input);
    // The skirt grows with the border, which shrinks as the surface does: two rounds settle it.
    for (int round = 0; round < 4; ++round) {
        out = simplify_to_local(input, target, Borders::simplify);
        const std::size_t skirt = 2 * border_edges_welded(weld, out).size();
        if (out.size() / 3 + skirt <= budget || target == 1) break;
        const std::size_t over = out.size() / 3 + skirt - budget;
        target = target > over + 1 ? target - over : 1;
    }
    return to_source(input, std::move(out));
}

std::vector<std::uint32_t> simplify_within_budget(const Mesh& mesh, std::span<const std::uint32_t> indices,
                                                  std::size_t target_triangles, std::size_t budget, Seams seams) {
    return simplify_within_budget(simplification_input(mesh, indices, seams), target_triangles, budget);
}

}  // namespace tessera
