// Mesh: the plain, flat data every stage passes along (readers → partition → simplify → writer).
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <stdexcept>
#include <string>
#include <vector>

namespace tessera {

// A material of the input: a base colour and optionally one texture, given either as a file
// (OBJ/MTL, glTF with uri) or as encoded bytes (glb, data URI).
struct Material {
    std::string name;
    std::array<float, 4> color{1.0f, 1.0f, 1.0f, 1.0f};  // linear RGBA factor
    std::filesystem::path texture_file;                   // absolute or relative to the cwd
    std::vector<std::uint8_t> texture_bytes;              // encoded image (JPEG/PNG) if embedded
    std::vector<std::uint8_t> colour_table;               // 3 × 256: sRGB value per channel the decoded texture maps to (colour balance), or empty
    bool has_texture() const { return !texture_file.empty() || !texture_bytes.empty(); }
};

// Indexed triangle mesh in struct-of-arrays form.
// - positions are float, relative to `origin` (double), so large georeferenced coordinates keep
//   their precision; the frame is z-up, metres.
// - uvs use the glTF convention: (0,0) is the top-left corner of the image, v grows downwards.
// - a vertex is used by triangles of a single material only (readers split shared vertices), so
//   vertex attributes and material boundaries are both seams for the simplifier.
struct Mesh {
    std::vector<float> positions;               // 3 per vertex
    std::vector<float> uvs;                     // 2 per vertex, or empty
    std::vector<std::uint8_t> colors;           // 4 per vertex (RGBA8, sRGB), or empty
    std::vector<std::uint32_t> indices;         // 3 per triangle
    std::vector<std::uint32_t> triangle_material;  // 1 per triangle, index into materials
    std::vector<Material> materials;            // at least one when there are triangles
    std::array<double, 3> origin{0.0, 0.0, 0.0};

    std::size_t vertex_count() const { return positions.size() / 3; }
    std::size_t triangle_count() const { return indices.size() / 3; }
    bool has_uvs() const { return !uvs.empty(); }
    bool has_colors() const { return !colors.empty(); }
};

// A problem with the user's input: the message names the file and the line or element.
struct InputError : std::runtime_error {
    using std::runtime_error::runtime_error;
};

// An oddity of the input that is accepted (an undefined material, a truncated image): one line
// naming the file and the line or element. It goes to the sink the program installed (the builder
// prints it and lists it in its report), else to stderr; thread-safe.
void warn(const std::string& message);
// Installs `sink` (empty: stderr) and returns the one it replaces.
std::function<void(const std::string&)> set_warning_sink(std::function<void(const std::string&)> sink);

}  // namespace tessera
