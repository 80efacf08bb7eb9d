// Helpers shared by the readers (defined in read_mesh.cpp); private to the tiles library.
#pragma once

#include <array>
#include <cmath>
#include <filesystem>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <memory>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "tessera/mesh.hpp"

namespace tessera::detail {

// A read-only view of a whole file (memory-mapped); throws InputError naming the file.
std::shared_ptr<const std::string_view> map_file(const std::filesystem::path& file);

// Why a texture cannot be used ("" when it can): images are decoded only later, so a missing
// file or a device (/dev/zero, a FIFO) is refused here, where the reader knows the line.
std::string texture_problem(const std::filesystem::path& file);

// Coordinates past this magnitude are no survey frame's (ECEF in millimetres stays below it);
// they would overflow the float positions and the writers' quantization.
constexpr double kMaxCoordinate = 1e10;
inline bool sane_coordinate(double x) { return std::abs(x) <= kMaxCoordinate; }  // false for NaN too
inline std::string coordinate_problem(double x) {
    char text[32];
    std::snprintf(text, sizeof text, "%g", x);
    return "coordinate " + std::string(text) + " is beyond ±1e10 (no survey frame reaches that far)";
}

// The double origin that float positions are made relative to, from a first vertex.
std::array<double, 3> choose_origin(double x, double y, double z);

// Moves the faces and vertices a streaming reader made so far out of `mesh` into a chunk of their
// own, with a copy of the materials.
Mesh take_chunk(Mesh& mesh);

// Completes the vertices a reader made from its pools (`source`: each vertex's pool entry): their
// colours, when any pool entry has one; no uvs when none had any; the origin.
template <class Index>
void finish_vertices(Mesh& part, std::span<const Index> source, const std::vector<std::uint8_t>& pool_colors, bool any_uv,
                     const std::array<double, 3>& origin) {
    if (!any_uv) part.uvs.clear();
    if (!pool_colors.empty()) {
        part.colors.resize(4 * source.size());
        for (std::size_t v = 0; v < source.size(); ++v) std::memcpy(&part.colors[4 * v], &pool_colors[4 * std::size_t(source[v])], 4);
    }
    part.origin = origin;
}

}  // namespace tessera::detail
