// glb writer: one tile's content as a binary glTF 2.0 file (Draco-compressed by default; with
// its texture embedded and KHR_materials_unlit, or, untextured, lit through vertex normals).
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace tessera {

// One primitive, one material. Positions are in the tileset's z-up frame (metres); the writer
// converts to glTF's y-up (3D Tiles applies the y-up→z-up rotation when it loads glTF content).
struct TileContent {
    std::vector<float> positions;         // 3 per vertex
    std::vector<float> uvs;               // 2 per vertex (glTF convention) or empty
    std::vector<std::uint8_t> colors;     // 4 per vertex RGBA8 sRGB, or empty
    std::vector<std::uint32_t> indices;   // 3 per triangle
    std::vector<std::uint8_t> image;      // encoded texture (JPEG or PNG) or empty
    std::string image_mime = "image/jpeg";
};

struct GlbOptions {
    bool draco = true;
    double position_step = 1e-4;  // Draco position quantisation step, metres (0.1 mm)
    int uv_bits = 14;             // Draco texture-coordinate quantisation bits
    int normal_bits = 10;         // Draco normal quantisation bits (untextured tiles)
    int draco_speed = 5;          // 0 = best compression .. 10 = fastest
};

// Throws std::invalid_argument when the content is inconsistent (index out of range, sizes).
std::vector<std::uint8_t> write_glb(const TileContent& content, const GlbOptions& options = {});

// The Draco position step a glb written by write_glb records (asset.extras.tessera.positionStep:
// its positions moved by at most half of it per axis), or 0 if it records none (no Draco, another
// writer, not a glb).
double glb_position_step(const std::filesystem::path& file);

}  // namespace tessera
