// Helpers shared by the readers (defined in read_mesh.cpp); private to the tiles library.
#pragma once

#include <array>
#include <filesystem>
#include <memory>
#include <string_view>

namespace tessera::detail {

// A read-only view of a whole file (memory-mapped); throws InputError naming the file.
std::shared_ptr<const std::string_view> map_file(const std::filesystem::path& file);

// The double origin that float positions are made relative to, from a first vertex.
std::array<double, 3> choose_origin(double x, double y, double z);

}  // namespace tessera::detail
