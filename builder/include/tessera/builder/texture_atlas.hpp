// Texture: each tile gets its own atlas holding only the texels its triangles use.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <memory>
#include <mutex>
#include <atomic>
#include <span>
#include <vector>

#include "tessera/builder/simplify.hpp"
#include "tessera/glb_writer.hpp"
#include "tessera/mesh.hpp"

namespace tessera {

struct RgbImage {
    int width = 0, height = 0;
    std::vector<std::uint8_t> pixels;  // RGB8, row 0 at the top
};

// Decoded source textures and their downsampled versions, loaded on first use; thread-safe.
// Out of core, each subtree pins the textures its triangles use while it is built: textures no
// subtree pins are freed, least recently unpinned first, once the cache holds more than
// `keep_bytes`, so that an input of many textures is never decoded all at once.
class TextureCache {
public:
    // Every texture's full resolution is refused past `max_texture_bytes` decoded (decode_texture).
    explicit TextureCache(const Mesh& mesh, std::uint64_t max_texture_bytes = std::numeric_limits<std::uint64_t>::max(),
                          std::uint64_t keep_bytes = std::numeric_limits<std::uint64_t>::max());
    // Texture of `material` downsampled by 2^shift. Throws InputError when it cannot be decoded.
    // The reference stays valid while the material is pinned (always, if nothing ever unpins).
    const RgbImage& get(std::uint32_t material, int shift);
    std::size_t bytes_decoded() const;
    void pin(std::span<const std::uint32_t> materials);
    void unpin(std::span<const std::uint32_t> materials);
    // Serves `materials` no finer than the level at which all of them (and their coarser levels)
    // fit `bytes`, judged from their full size when last decoded: the top levels of a large build
    // need every texture at once, but none near its full resolution. Returns that level.
    int coarsen_to_fit(std::span<const std::uint32_t> materials, std::uint64_t bytes);

private:
    struct Entry {
        std::mutex mutex;
        std::vector<std::unique_ptr<RgbImage>> levels;
        int pins = 0;                   // under pins_mutex_
        std::uint64_t unpinned_at = 0;  // under pins_mutex_
        std::uint64_t full_bytes = 0;   // level 0's, once decoded (kept when freed)
    };
    std::atomic<int> floor_{0};         // levels finer than this are not kept
    const Mesh& mesh_;
    std::uint64_t max_texture_bytes_, keep_bytes_;
    std::vector<std::unique_ptr<Entry>> entries_;
    std::mutex pins_mutex_;  // taken before an entry's mutex, never after
    std::uint64_t clock_ = 0;
};

// The textured materials that `triangle_material` uses, each once (for TextureCache::pin).
std::vector<std::uint32_t> used_textures(const Mesh& mesh, std::span<const std::uint32_t> triangle_material);

struct AtlasOptions {
    int shift = 0;          // downsampling of the source texels: 2^shift
    int max_size = 4096;    // largest atlas side; a tile needing more is downsampled further
    int gutter = 2;         // texels of real neighbouring texture around every chart
    int jpeg_quality = 90;
};

struct AtlasStats {
    int width = 0, height = 0;
    int shift = 0;              // the shift finally used
    double used_fraction = 0;   // chart texels / atlas texels
    std::size_t charts = 0;
    double texel_size = 0;      // metres per atlas texel on the surface (area-weighted), 0 if untextured
    bool baked = false;         // the atlas was baked from the finer surface (bake.hpp), not cropped
    std::size_t baked_texels = 0, bake_misses = 0;  // texels baked; of those, filled from the nearest point
};

// Builds a tile's glTF content: the local vertices, uvs remapped into a new atlas made of the
// charts (uv-connected triangle groups) cropped from the source textures, and the atlas as JPEG.
// Tiles without textured materials keep vertex colours (if any) and get no image.
// `source_vertex_material` is vertex_materials(mesh), computed once per mesh.
TileContent make_tile_content(const Mesh& mesh, std::span<const std::uint32_t> source_vertex_material,
                              const LocalMesh& local, TextureCache& textures, const AtlasOptions& options,
                              AtlasStats* stats = nullptr);

// The tile's textured surface in square metres and in source texels: sums over tiles combine
// into the source texel size of their union.
struct TexelArea {
    double surface = 0, texels = 0;
    double texel_size() const { return texels > 0 ? std::sqrt(surface / texels) : 0.0; }
    TexelArea& operator+=(const TexelArea& o) { surface += o.surface, texels += o.texels; return *this; }
};
TexelArea texel_area(const Mesh& mesh, std::span<const std::uint32_t> source_vertex_material, const LocalMesh& local,
                     TextureCache& textures);

// Metres per source texel on the tile's textured surface (area-weighted), 0 if untextured.
double source_texel_size(const Mesh& mesh, std::span<const std::uint32_t> source_vertex_material, const LocalMesh& local,
                         TextureCache& textures);

// The downsampling (2^shift) whose texels are the coarsest at most 2 × `error` long, so that half
// a texel stays within the geometric error the tile declares anyway.
int texture_shift_for_error(double error, double source_texel);

// Material of every vertex (vertices are unique per material, see mesh.hpp).
std::vector<std::uint32_t> vertex_materials(const Mesh& mesh);

// Packs rectangles (w, h) into the smallest square-ish atlas found (stb_rect_pack): their corners
// in `at`, the atlas extent in width × height. False when it would exceed max_size.
bool pack_rectangles(std::span<const std::array<int, 2>> sizes, int max_size, std::vector<std::array<int, 2>>& at,
                     int& width, int& height);

// Baseline (sequential) JPEG with libjpeg's standard Huffman tables, or progressive: the same
// pixels in fewer bytes.
std::vector<std::uint8_t> encode_jpeg(const RgbImage& image, int quality, bool progressive = true);
std::vector<std::uint8_t> encode_png(const RgbImage& image);  // lossless

// The material's texture decoded to RGB8. Throws InputError naming the file when it cannot be read
// or its pixels would take more than `max_bytes` (checked from the header, before decoding); warns
// when the decoder read past damage (a truncated JPEG).
RgbImage decode_texture(const Material& material, std::uint64_t max_bytes = std::numeric_limits<std::uint64_t>::max());

}  // namespace tessera
