#include "tessera/builder/texture_atlas.hpp"
#include "tessera/builder/image_codec.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <numeric>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <stb/stb_image_resize.h>
#include <stb/stb_rect_pack.h>
#include <tbb/parallel_for.h>

namespace tessera {

namespace {

std::string texture_name(const Material& m) {
    return m.texture_file.empty() ? "embedded texture of material '" + m.name + "'" : m.texture_file.string();
}

// Halves the texture with stb's resampler in sRGB space (OIIO's generic resize was 60 % of a build).
RgbImage halve(const RgbImage& src) {
    const int w = std::max(1, src.width / 2), h = std::max(1, src.height / 2);
    RgbImage img{w, h, std::vector<std::uint8_t>(std::size_t(w) * h * 3)};
    if (!stbir_resize_uint8_srgb(src.pixels.data(), src.width, src.height, 0, img.pixels.data(), w, h, 0, 3,
                                 STBIR_ALPHA_CHANNEL_NONE, 0))
        throw std::runtime_error("texture downsampling failed");
    return img;
}

struct DisjointSets {
    std::vector<std::uint32_t> parent;
    explicit DisjointSets(std::size_t n) : parent(n) { std::iota(parent.begin(), parent.end(), 0u); }
    std::uint32_t find(std::uint32_t x) {
        while (parent[x] != x) x = parent[x] = parent[parent[x]];
        return x;
    }
    void unite(std::uint32_t a, std::uint32_t b) { parent[find(a)] = find(b); }
};

struct Chart {
    std::uint32_t material = 0;
    bool textured = false;
    float umin = INFINITY, vmin = INFINITY, umax = -INFINITY, vmax = -INFINITY;
    int x0 = 0, y0 = 0, w = 0, h = 0;  // source rectangle (texels at the chosen shift)
    int ax = 0, ay = 0;                 // position in the atlas
    const RgbImage* texture = nullptr;  // the source texture at the chosen shift
};

constexpr int solid_patch = 4;

// Packs the charts' rectangles into the smallest atlas found; false when it exceeds max_size.
bool pack(std::vector<Chart>& charts, int max_size, int& width, int& height) {
    std::vector<std::array<int, 2>> sizes(charts.size()), at;
    for (std::size_t i = 0; i < charts.size(); ++i) sizes[i] = {charts[i].w, charts[i].h};
    if (!pack_rectangles(sizes, max_size, at, width, height)) return false;
    for (std::size_t i = 0; i < charts.size(); ++i) charts[i].ax = at[i][0], charts[i].ay = at[i][1];
    return true;
}

}  // namespace

bool pack_rectangles(std::span<const std::array<int, 2>> sizes, int max_size, std::vector<std::array<int, 2>>& at,
                     int& width, int& height) {
    double area = 0;
    int widest = 0;
    for (const auto& s : sizes) {
        area += double(s[0]) * s[1];
        widest = std::max({widest, s[0], s[1]});
    }
    if (widest > max_size) return false;
    // Skyline packing into a square of `side`; the atlas is the packed rectangles' bounds.
    auto pack = [&](int side, std::vector<std::array<int, 2>>& corner, int& w, int& h) {
        std::vector<stbrp_rect> rects(sizes.size());
        for (std::size_t i = 0; i < sizes.size(); ++i) rects[i] = stbrp_rect{int(i), sizes[i][0], sizes[i][1], 0, 0, 0};
        std::vector<stbrp_node> nodes(static_cast<std::size_t>(side), stbrp_node{});
        stbrp_context ctx;
        stbrp_init_target(&ctx, side, side, nodes.data(), side);
        if (!stbrp_pack_rects(&ctx, rects.data(), int(rects.size()))) return false;
        w = h = 0;
        corner.assign(sizes.size(), {0, 0});
        for (const auto& r : rects) {
            corner[std::size_t(r.id)] = {r.x, r.y};
            w = std::max(w, r.x + r.w);
            h = std::max(h, r.y + r.h);
        }
        return true;
    };
    // The side grows by 15 % from about the charts' area until they fit (capped at max_size, which
    // is tried last: charts that fit it exactly must not be downsampled), then a bisection between
    // the last side that failed and the first that fits finds a tighter one: a 15 % step alone
    // left up to 30 % of an atlas empty (the 10 M cave's emptiest inner atlas was 69.4 % used).
    int failed = 0, side = std::min(max_size, std::max(widest, int(std::ceil(std::sqrt(area * 1.1)))));
    while (!pack(side, at, width, height)) {
        if (side == max_size) return false;
        failed = side;
        side = std::min(max_size, std::max(side + 4, int(side * 1.15)));
    }
    std::vector<std::array<int, 2>> corner;
    for (int low = std::max(failed, widest - 1), high = side; high - low > 1;) {
        const int mid = low + (high - low) / 2;
        int w = 0, h = 0;
        if (!pack(mid, corner, w, h)) {
            low = mid;
            continue;
        }
        high = mid;
        if (double(w) * h < double(width) * height) at.swap(corner), width = w, height = h;
    }
    return true;
}

RgbImage decode_texture(const Material& material, std::uint64_t max_bytes) {
    DecodedImage raw;
    std::string error;
    const auto& b = material.texture_bytes;
    const bool png = b.size() >= 4 && b[0] == 0x89 && b[1] == 'P' && b[2] == 'N' && b[3] == 'G';
    switch (image_codec().decode(material.texture_file.string(), b, png ? "embedded.png" : "embedded.jpg", 65536, max_bytes, raw, error)) {
        case ImageCodec::Status::ok: break;
        case ImageCodec::Status::unreadable: throw InputError(texture_name(material) + ": cannot read texture: " + error);
        case ImageCodec::Status::bad_size: throw InputError(texture_name(material) + ": texture has unusable size " + error);
        case ImageCodec::Status::too_large:
            throw InputError(texture_name(material) + ": texture too large: " + error + ", over the " + std::to_string(max_bytes >> 20) +
                             " MB a texture may take (a quarter of --memory-limit); downsample it or raise the limit");
        case ImageCodec::Status::corrupt: throw InputError(texture_name(material) + ": texture is corrupt or truncated: " + error);
    }
    if (!error.empty()) warn(texture_name(material) + ": texture damaged, read as far as it goes: " + error);
    RgbImage image = raw.channels == 3 ? RgbImage{raw.width, raw.height, std::move(raw.pixels)} : RgbImage{raw.width, raw.height, rgb_pixels(raw)};
    if (material.colour_table.size() == 3 * 256)
        tbb::parallel_for(tbb::blocked_range<std::size_t>(0, image.pixels.size() / 3, 1 << 16), [&](const auto& r) {
            for (std::size_t i = r.begin(); i < r.end(); ++i)
                for (std::size_t k = 0; k < 3; ++k) image.pixels[3 * i + k] = material.colour_table[256 * k + image.pixels[3 * i + k]];
        });
    return image;
}

TextureCache::TextureCache(const Mesh& mesh, std::uint64_t max_texture_bytes, std::uint64_t keep_bytes)
    : mesh_(mesh), max_texture_bytes_(max_texture_bytes), keep_bytes_(keep_bytes) {
    for (std::size_t i = 0; i < mesh.materials.size(); ++i) entries_.push_back(std::make_unique<Entry>());
}

const RgbImage& TextureCache::get(std::uint32_t material, int shift) {
    Entry& e = *entries_.at(material);
    std::lock_guard lock(e.mutex);
    const int floor = floor_.load();
    const int level = std::max(shift, floor);
    if (level >= int(e.levels.size()) || !e.levels[std::size_t(level)]) {
        // A level finer than those kept (freed below the floor) is decoded again from the file.
        if (e.levels.empty() || level < int(e.levels.size())) {
            e.levels.clear();
            e.levels.push_back(std::make_unique<RgbImage>(decode_texture(mesh_.materials[material], max_texture_bytes_)));
            e.full_bytes = e.levels[0]->pixels.size();
        }
        while (int(e.levels.size()) <= level) e.levels.push_back(std::make_unique<RgbImage>(halve(*e.levels.back())));
        for (int i = 0; i < std::min(floor, level); ++i) e.levels[std::size_t(i)].reset();
    }
    return *e.levels[std::size_t(level)];
}

int TextureCache::coarsen_to_fit(std::span<const std::uint32_t> materials, std::uint64_t bytes) {
    double full = 0;
    {
        std::lock_guard lock(pins_mutex_);
        for (std::uint32_t m : materials) full += double(entries_.at(m)->full_bytes);
    }
    // A level and all coarser ones take 4/3 of it.
    int floor = 0;
    while (floor < 16 && full * 4.0 / 3.0 / double(std::uint64_t(1) << (2 * floor)) > double(bytes)) ++floor;
    floor_ = floor;
    for (const auto& e : entries_) {
        std::lock_guard lock(e->mutex);
        if (e->levels.empty() || !e->levels.back()) continue;
        while (int(e->levels.size()) <= floor) e->levels.push_back(std::make_unique<RgbImage>(halve(*e->levels.back())));
        for (int i = 0; i < floor; ++i) e->levels[std::size_t(i)].reset();
    }
    return floor;
}

void TextureCache::pin(std::span<const std::uint32_t> materials) {
    std::lock_guard lock(pins_mutex_);
    for (std::uint32_t m : materials) ++entries_.at(m)->pins;
}

void TextureCache::unpin(std::span<const std::uint32_t> materials) {
    std::lock_guard lock(pins_mutex_);
    for (std::uint32_t m : materials) {
        Entry& e = *entries_.at(m);
        --e.pins;
        e.unpinned_at = ++clock_;
    }
    std::uint64_t held = 0;
    std::vector<std::pair<std::uint64_t, Entry*>> idle;  // (unpinned at, entry)
    for (const auto& e : entries_) {
        std::lock_guard entry_lock(e->mutex);
        for (const auto& l : e->levels) held += l ? l->pixels.size() : 0;
        if (e->pins == 0 && !e->levels.empty()) idle.emplace_back(e->unpinned_at, e.get());
    }
    std::sort(idle.begin(), idle.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
    for (const auto& [when, e] : idle) {
        if (held <= keep_bytes_) break;
        std::lock_guard entry_lock(e->mutex);
        for (const auto& l : e->levels) held -= l ? l->pixels.size() : 0;
        e->levels.clear();
    }
}

std::vector<std::uint32_t> used_textures(const Mesh& mesh, std::span<const std::uint32_t> triangle_material) {
    std::vector<char> used(mesh.materials.size(), 0);
    for (std::uint32_t m : triangle_material)
        if (m < used.size()) used[m] = 1;
    std::vector<std::uint32_t> out;
    for (std::size_t m = 0; m < used.size(); ++m)
        if (used[m] && mesh.has_uvs() && mesh.materials[m].has_texture()) out.push_back(std::uint32_t(m));
    return out;
}

std::size_t TextureCache::bytes_decoded() const {
    std::size_t bytes = 0;
    for (const auto& e : entries_) {
        std::lock_guard lock(e->mutex);
        for (const auto& l : e->levels) bytes += l ? l->pixels.size() : 0;
    }
    return bytes;
}

namespace {

std::vector<std::uint8_t> encode_image(const RgbImage& image, const char* name, const std::string& compression, bool progressive = false) {
    std::vector<std::uint8_t> bytes;
    std::string error;
    if (!image_codec().encode(name, image.width, image.height, image.pixels.data(), compression, progressive, bytes, error))
        throw std::runtime_error(error);
    return bytes;
}

}  // namespace

// Progressive: libjpeg then codes the same quantised coefficients with Huffman tables made for
// the image (optimised coding is implied), a few per cent fewer bytes for the same pixels.
std::vector<std::uint8_t> encode_jpeg(const RgbImage& image, int quality, bool progressive) {
    return encode_image(image, "tile.jpg", "jpeg:" + std::to_string(quality), progressive);
}

std::vector<std::uint8_t> encode_png(const RgbImage& image) { return encode_image(image, "texture.png", "zip:3"); }

std::vector<std::uint32_t> vertex_materials(const Mesh& mesh) {
    std::vector<std::uint32_t> material(mesh.vertex_count(), 0);
    for (std::size_t t = 0; t < mesh.triangle_count() && t < mesh.triangle_material.size(); ++t)
        for (int c = 0; c < 3; ++c) material[mesh.indices[3 * t + c]] = mesh.triangle_material[t];
    return material;
}

double source_texel_size(const Mesh& mesh, std::span<const std::uint32_t> source_vertex_material, const LocalMesh& local,
                         TextureCache& textures) {
    return texel_area(mesh, source_vertex_material, local, textures).texel_size();
}

TexelArea texel_area(const Mesh& mesh, std::span<const std::uint32_t> source_vertex_material, const LocalMesh& local,
                     TextureCache& textures) {
    if (!mesh.has_uvs()) return {};
    double surface_area = 0, texels = 0;
    const float* p = local.positions.data();
    for (std::size_t t = 0; t + 2 < local.indices.size(); t += 3) {
        const std::uint32_t i0 = local.indices[t], i1 = local.indices[t + 1], i2 = local.indices[t + 2];
        const std::uint32_t material = source_vertex_material[local.source_vertex[i0]];
        if (!mesh.materials[material].has_texture()) continue;
        const RgbImage& tex = textures.get(material, 0);
        const float* uv0 = &mesh.uvs[2 * std::size_t(local.source_vertex[i0])];
        const float* uv1 = &mesh.uvs[2 * std::size_t(local.source_vertex[i1])];
        const float* uv2 = &mesh.uvs[2 * std::size_t(local.source_vertex[i2])];
        const double du1 = (uv1[0] - uv0[0]) * tex.width, dv1 = (uv1[1] - uv0[1]) * tex.height;
        const double du2 = (uv2[0] - uv0[0]) * tex.width, dv2 = (uv2[1] - uv0[1]) * tex.height;
        const Eigen::Vector3d a(p[3 * i0], p[3 * i0 + 1], p[3 * i0 + 2]), b(p[3 * i1], p[3 * i1 + 1], p[3 * i1 + 2]),
            c(p[3 * i2], p[3 * i2 + 1], p[3 * i2 + 2]);
        surface_area += 0.5 * (b - a).cross(c - a).norm();
        texels += 0.5 * std::abs(du1 * dv2 - du2 * dv1);
    }
    return {surface_area, texels};
}

int texture_shift_for_error(double error, double source_texel) {
    if (!(source_texel > 0) || !(error > 0)) return 0;
    return std::clamp(int(std::floor(std::log2(2 * error / source_texel))), 0, 16);
}

TileContent make_tile_content(const Mesh& mesh, std::span<const std::uint32_t> source_vertex_material,
                              const LocalMesh& local, TextureCache& textures, const AtlasOptions& options,
                              AtlasStats* stats) {
    TileContent content;
    content.positions = local.positions;
    content.indices = local.indices;
    const std::size_t nv = local.source_vertex.size();
    std::vector<std::uint32_t> vertex_material(nv, 0);
    for (std::size_t i = 0; i < nv; ++i) vertex_material[i] = source_vertex_material[local.source_vertex[i]];

    bool any_textured = false;
    if (mesh.has_uvs())
        for (std::size_t i = 0; i < nv && !any_textured; ++i)
            any_textured = mesh.materials[vertex_material[i]].has_texture();
    if (!any_textured) {
        if (mesh.has_colors()) {
            content.colors.resize(nv * 4);
            for (std::size_t i = 0; i < nv; ++i)
                std::copy_n(&mesh.colors[4 * std::size_t(local.source_vertex[i])], 4, &content.colors[4 * i]);
        }
        if (stats) *stats = AtlasStats{};
        return content;
    }

    // Charts: vertices connected through triangles (shared vertices share uvs by construction).
    DisjointSets sets(nv);
    for (std::size_t t = 0; t + 2 < local.indices.size(); t += 3) {
        sets.unite(local.indices[t], local.indices[t + 1]);
        sets.unite(local.indices[t + 1], local.indices[t + 2]);
    }
    std::vector<std::int32_t> chart_of_root(nv, -1);
    std::vector<std::uint32_t> vertex_chart(nv);
    std::vector<Chart> charts;
    for (std::size_t i = 0; i < nv; ++i) {
        std::uint32_t r = sets.find(std::uint32_t(i));
        if (chart_of_root[r] < 0) {
            chart_of_root[r] = std::int32_t(charts.size());
            Chart c;
            c.material = vertex_material[i];
            c.textured = mesh.materials[c.material].has_texture();
            charts.push_back(c);
        }
        Chart& c = charts[std::size_t(chart_of_root[r])];
        vertex_chart[i] = std::uint32_t(chart_of_root[r]);
        const float u = mesh.uvs[2 * std::size_t(local.source_vertex[i])], v = mesh.uvs[2 * std::size_t(local.source_vertex[i]) + 1];
        c.umin = std::min(c.umin, u), c.umax = std::max(c.umax, u);
        c.vmin = std::min(c.vmin, v), c.vmax = std::max(c.vmax, v);
    }

    int shift = options.shift, width = 0, height = 0;
    for (;; ++shift) {
        for (auto& c : charts) {
            if (!c.textured) {
                c.x0 = c.y0 = 0, c.w = c.h = solid_patch;
                continue;
            }
            c.texture = &textures.get(c.material, shift);
            const RgbImage& tex = *c.texture;
            c.x0 = int(std::floor(c.umin * tex.width)) - options.gutter;
            c.y0 = int(std::floor(c.vmin * tex.height)) - options.gutter;
            c.w = std::max(1, int(std::ceil(c.umax * tex.width)) + options.gutter - c.x0);
            c.h = std::max(1, int(std::ceil(c.vmax * tex.height)) + options.gutter - c.y0);
        }
        if (pack(charts, options.max_size, width, height)) break;
        if (shift > 16) throw std::runtime_error("tile texture cannot fit a " + std::to_string(options.max_size) + " atlas");
    }

    RgbImage atlas{width, height, std::vector<std::uint8_t>(std::size_t(width) * height * 3, 128)};
    double used = 0;
    for (const auto& c : charts) {
        used += double(c.w) * c.h;
        std::uint8_t solid[3];
        const RgbImage* tex = c.texture;
        if (!tex)
            for (int k = 0; k < 3; ++k)
                solid[k] = std::uint8_t(std::clamp(std::pow(mesh.materials[c.material].color[k], 1 / 2.2f), 0.0f, 1.0f) * 255 + 0.5f);
        for (int y = 0; y < c.h; ++y) {
            std::uint8_t* dst = &atlas.pixels[(std::size_t(c.ay + y) * width + c.ax) * 3];
            if (!tex) {
                for (int x = 0; x < c.w; ++x) std::copy_n(solid, 3, dst + 3 * x);
                continue;
            }
            // Repeat addressing, as a renderer samples uvs outside [0,1].
            const int sy = ((c.y0 + y) % tex->height + tex->height) % tex->height;
            for (int x = 0; x < c.w; ++x) {
                const int sx = ((c.x0 + x) % tex->width + tex->width) % tex->width;
                std::copy_n(&tex->pixels[(std::size_t(sy) * tex->width + sx) * 3], 3, dst + 3 * x);
            }
        }
    }

    content.uvs.resize(nv * 2);
    for (std::size_t i = 0; i < nv; ++i) {
        const Chart& c = charts[vertex_chart[i]];
        if (!c.textured) {
            content.uvs[2 * i] = (c.ax + solid_patch * 0.5f) / float(width);
            content.uvs[2 * i + 1] = (c.ay + solid_patch * 0.5f) / float(height);
            continue;
        }
        const RgbImage& tex = *c.texture;
        const double u = mesh.uvs[2 * std::size_t(local.source_vertex[i])], v = mesh.uvs[2 * std::size_t(local.source_vertex[i]) + 1];
        content.uvs[2 * i] = float((u * tex.width - c.x0 + c.ax) / width);
        content.uvs[2 * i + 1] = float((v * tex.height - c.y0 + c.ay) / height);
    }
    // Texel size on the surface: sqrt(surface area / atlas texel area) over the textured triangles.
    double surface_area = 0, texel_area = 0;
    for (std::size_t t = 0; t + 2 < local.indices.size(); t += 3) {
        const std::uint32_t i0 = local.indices[t], i1 = local.indices[t + 1], i2 = local.indices[t + 2];
        if (!charts[vertex_chart[i0]].textured) continue;
        const float* p = local.positions.data();
        const Eigen::Vector3d a(p[3 * i0], p[3 * i0 + 1], p[3 * i0 + 2]), b(p[3 * i1], p[3 * i1 + 1], p[3 * i1 + 2]),
            c(p[3 * i2], p[3 * i2 + 1], p[3 * i2 + 2]);
        const float* uv = content.uvs.data();
        const double du1 = (uv[2 * i1] - uv[2 * i0]) * width, dv1 = (uv[2 * i1 + 1] - uv[2 * i0 + 1]) * height;
        const double du2 = (uv[2 * i2] - uv[2 * i0]) * width, dv2 = (uv[2 * i2 + 1] - uv[2 * i0 + 1]) * height;
        surface_area += 0.5 * (b - a).cross(c - a).norm();
        texel_area += 0.5 * std::abs(du1 * dv2 - du2 * dv1);
    }
    content.image = encode_jpeg(atlas, options.jpeg_quality);
    content.image_mime = "image/jpeg";
    if (stats)
        *stats = AtlasStats{width, height, shift, used / (double(width) * height), charts.size(),
                            texel_area > 0 ? std::sqrt(surface_area / texel_area) : 0.0};
    return content;
}

}  // namespace tessera
