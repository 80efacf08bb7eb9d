// A tiled reconstruction as photogrammetry delivers large sites: a wall and a dome (a surface of
// revolution with an open front) cut into tiles over its around/up parameters, each tile a binary
// PLY with its own texture. All tiles of the top row meet at the dome's apex, where every tile's
// last row is a fan of long thin triangles around one pole vertex; the front opening leaves open
// borders. The tiles are written one at a time, straight from the parametrisation, so that a
// production of hundreds of millions of triangles needs one tile's texture in memory.
#include "tessera/builder/production_generator.hpp"
#include "tessera/builder/image_codec.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <stdexcept>
#include <string>
#include <vector>

#include <tbb/parallel_for.h>

namespace tessera {
namespace {

constexpr double kRadius = 5.5;        // plan radius, metres
constexpr double kWallHeight = 8.0;    // the dome springs from here
constexpr double kGap = 40.0 * M_PI / 180.0;  // the front opening, around the −x axis
constexpr double kWallShare = 0.6;     // of the up parameter

std::uint32_t mix(std::uint32_t h) {
    h ^= h >> 16, h *= 0x7feb352du, h ^= h >> 15, h *= 0x846ca68bu;
    return h ^ (h >> 16);
}

// Relief along the surface normal, metres: a few octaves of ridges, about ±3 cm in all.
double relief(double u, double v, std::uint32_t seed) {
    const double phase = double(mix(seed) % 1000) / 1000.0 * 2 * M_PI;
    return 0.015 * std::sin(7 * u + phase) * std::sin(11 * v) + 0.008 * std::sin(31 * u + 3) * std::cos(23 * v + phase) +
           0.004 * std::sin(97 * u + 1) * std::sin(89 * v + 2);
}

struct Surface {
    int nu, nv;
    std::uint32_t seed;
    // Grid vertex (i, j), j = nv the apex.
    void position(int i, int j, double p[3]) const {
        const double u = M_PI + 0.5 * kGap + (2 * M_PI - kGap) * double(i) / nu;  // 0 faces +x: the gap is at −x
        const double v = double(j) / nv;
        const double d = relief(u, v, seed);
        if (v <= kWallShare) {
            const double r = kRadius + d;
            p[0] = r * std::cos(u), p[1] = r * std::sin(u), p[2] = kWallHeight * v / kWallShare;
            return;
        }
        // The relief fades towards the apex (as cos² of the elevation) so that the pole is the top.
        const double a = (v - kWallShare) / (1 - kWallShare) * M_PI / 2;
        const double radial = j == nv ? kRadius : kRadius + d * std::cos(a) * std::cos(a);
        const double r = j == nv ? 0.0 : radial * std::cos(a);
        p[0] = r * std::cos(u), p[1] = r * std::sin(u), p[2] = kWallHeight + radial * (j == nv ? 1.0 : std::sin(a));
    }
};

class BinaryFile {
public:
    explicit BinaryFile(const std::filesystem::path& path) : path_(path), out_(path, std::ios::binary) {
        if (!out_) throw std::runtime_error("generate_production: cannot create " + path.string());
    }
    template <class T>
    void put(T value) {
        if (buffer_.size() + sizeof(T) > kBuffer) flush();
        const auto* bytes = reinterpret_cast<const char*>(&value);
        buffer_.insert(buffer_.end(), bytes, bytes + sizeof(T));
    }
    void text(const std::string& s) { buffer_.insert(buffer_.end(), s.begin(), s.end()); }
    void close() {
        flush();
        out_.close();
        if (!out_) throw std::runtime_error("generate_production: cannot write " + path_.string());
    }

private:
    static constexpr std::size_t kBuffer = 8u << 20;
    void flush() {
        out_.write(buffer_.data(), std::streamsize(buffer_.size()));
        buffer_.clear();
    }
    std::filesystem::path path_;
    std::ofstream out_;
    std::vector<char> buffer_;
};

// Stone of one tile: a metre grid of mortar lines over noisy ochre, scaled by the tile's gain.
void write_texture(const std::filesystem::path& file, int size, double gain, std::uint32_t seed) {
    std::vector<std::uint8_t> rgb(std::size_t(size) * size * 3);
    tbb::parallel_for(0, size, [&](int y) {
        for (int x = 0; x < size; ++x) {
            const double n = double(mix(seed ^ mix(std::uint32_t(y * size + x))) % 1000) / 1000.0;
            const bool line = (x * 16 / size) != ((x + 1) * 16 / size) || (y * 16 / size) != ((y + 1) * 16 / size);
            const double base[3] = {0.62, 0.52, 0.40};
            for (int c = 0; c < 3; ++c) {
                const double value = line ? 0.12 : base[c] * (0.85 + 0.3 * n);
                rgb[(std::size_t(y) * size + x) * 3 + c] = std::uint8_t(std::clamp(value * gain * 255 + 0.5, 0.0, 255.0));
            }
        }
    });
    write_image_file(file.string(), size, size, rgb.data(), "jpeg:90");
}

}  // namespace

ProductionInfo generate_production(const ProductionOptions& options, const std::filesystem::path& dir) {
    if (options.tiles_around < 1 || options.tiles_up < 1 || options.tiles_around > 256 || options.tiles_up > 256)
        throw std::invalid_argument("generate_production: tiles must be 1..256 around and up");
    if (options.triangles < 1000 * std::uint64_t(options.tiles_around) * std::uint64_t(options.tiles_up))
        throw std::invalid_argument("generate_production: at least 1000 triangles a tile are needed");
    if (options.texture_size < 16 || options.texture_size > 16384)
        throw std::invalid_argument("generate_production: texture_size must be in 16..16384");
    if (!(options.brightness_jitter >= 0 && options.brightness_jitter < 0.5))
        throw std::invalid_argument("generate_production: brightness_jitter must be in [0, 0.5)");
    // Quads about square: around is (2π − gap)·R long, up is the wall plus a quarter circle.
    const double aspect = (2 * M_PI - kGap) * kRadius / (kWallHeight + 0.5 * M_PI * kRadius);
    const double quads = 0.5 * double(options.triangles);
    Surface s{std::max(options.tiles_around, int(std::lround(std::sqrt(quads * aspect)))), 0, options.seed};
    s.nv = std::max(options.tiles_up, int(std::lround(quads / s.nu)));

    ProductionInfo info;
    info.tiles = options.tiles_around * options.tiles_up;
    for (int k = 0; k < 3; ++k) info.extent[0][k] = INFINITY, info.extent[1][k] = -INFINITY;
    for (int ti = 0; ti < options.tiles_around; ++ti)
        for (int tj = 0; tj < options.tiles_up; ++tj) {
            const int i0 = int(std::int64_t(ti) * s.nu / options.tiles_around), i1 = int(std::int64_t(ti + 1) * s.nu / options.tiles_around);
            const int j0 = int(std::int64_t(tj) * s.nv / options.tiles_up), j1 = int(std::int64_t(tj + 1) * s.nv / options.tiles_up);
            const bool apex = j1 == s.nv;  // the last row is a fan around one pole vertex
            const int rows = apex ? j1 - j0 : j1 - j0 + 1;  // grid rows below the pole
            const std::uint64_t vertices = std::uint64_t(i1 - i0 + 1) * std::uint64_t(rows) + (apex ? 1 : 0);
            const std::uint64_t triangles = std::uint64_t(i1 - i0) * (2 * std::uint64_t(j1 - j0) - (apex ? 1 : 0));
            char name[32];
            std::snprintf(name, sizeof name, "Tile_+%03d_+%03d", ti, tj);
            const std::filesystem::path folder = dir / "Data" / name;
            std::filesystem::create_directories(folder);
            const std::uint32_t tile_seed = mix(options.seed * 7919u + std::uint32_t(ti * 256 + tj));
            const double gain = 1 + options.brightness_jitter * (2.0 * double(tile_seed % 10001) / 10000.0 - 1);
            write_texture(folder / (std::string(name) + ".jpg"), options.texture_size, gain, tile_seed);

            const std::filesystem::path ply = folder / (std::string(name) + ".ply");
            std::filesystem::path tmp = ply;
            tmp += ".tmp";
            BinaryFile out(tmp);
            out.text("ply\nformat binary_little_endian 1.0\ncomment TextureFile " + std::string(name) + ".jpg\nelement vertex " +
                     std::to_string(vertices) +
                     "\nproperty float x\nproperty float y\nproperty float z\nproperty float s\nproperty float t\nelement face " +
                     std::to_string(triangles) + "\nproperty list uchar int vertex_indices\nend_header\n");
            // Half a texel of margin keeps the texture's border out of reach of bilinear lookups.
            const double margin = 0.5 / options.texture_size;
            const auto vertex = [&](int i, int j, double su, double tv) {
                double p[3];
                s.position(i, j, p);
                for (int k = 0; k < 3; ++k) {
                    info.extent[0][k] = std::min(info.extent[0][k], p[k]);
                    info.extent[1][k] = std::max(info.extent[1][k], p[k]);
                    out.put(float(p[k]));
                }
                out.put(float(margin + (1 - 2 * margin) * su)), out.put(float(margin + (1 - 2 * margin) * tv));
            };
            for (int r = 0; r < rows; ++r)
                for (int i = i0; i <= i1; ++i) vertex(i, j0 + r, double(i - i0) / (i1 - i0), double(r) / (j1 - j0));
            if (apex) vertex(i0, s.nv, 0.5, 1.0);
            const auto id = [&](int i, int r) { return std::int32_t(std::int64_t(r) * (i1 - i0 + 1) + (i - i0)); };
            const std::int32_t pole = std::int32_t(vertices - 1);
            const auto face = [&](std::int32_t a, std::int32_t b, std::int32_t c) {
                out.put(std::uint8_t(3)), out.put(a), out.put(b), out.put(c);
            };
            for (int r = 0; r < j1 - j0; ++r)
                for (int i = i0; i < i1; ++i) {
                    if (apex && r == rows - 1) {
                        face(id(i, r), id(i + 1, r), pole);
                        continue;
                    }
                    face(id(i, r), id(i + 1, r), id(i + 1, r + 1));
                    face(id(i, r), id(i + 1, r + 1), id(i, r + 1));
                }
            out.close();
            std::filesystem::rename(tmp, ply);
            info.triangles += triangles;
            info.vertices += vertices;
        }
    std::ofstream meta(dir / "metadata.xml");
    meta << "<?xml version=\"1.0\" encoding=\"utf-8\"?>\n<ModelMetadata version=\"1\">\n"
            "\t<SRS>ENU:40.1097,113.1250</SRS>\n\t<SRSOrigin>0,0,0</SRSOrigin>\n</ModelMetadata>\n";
    if (!meta) throw std::runtime_error("generate_production: cannot write " + (dir / "metadata.xml").string());
    return info;
}

}  // namespace tessera
