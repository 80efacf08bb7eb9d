// Where a tileset's bytes go, per depth: the glb files' JPEG atlases, their Draco geometry, and
// within the geometry the share of the texture coordinates and of the skirts (measured by encoding
// each tile's decoded mesh again without them, with the same writer and the tile's own position
// step and uv bits as read from its Draco data). Skirt triangles are those with a corner on the
// tile's open border (a flange's outer edge), so this holds for closed models such as the
// generated cave, whose tiles have no other open border.
//   tessera_lod_bytes TILESET.json   → one JSON object per depth on stdout
#include <algorithm>
#include <cmath>
#include <cstring>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <map>
#include <unordered_map>

#include <nlohmann/json.hpp>

#include "tessera/builder/tile_builder.hpp"
#include "tessera/glb_writer.hpp"
#include "tessera/readers.hpp"

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

struct Depth {
    std::size_t tiles = 0, triangles = 0, skirt_triangles = 0, vertices = 0;
    double bytes = 0, jpeg = 0, draco = 0, draco_again = 0, draco_no_uv = 0, draco_no_skirt = 0;
};

json glb_json(const std::vector<char>& file) {
    std::uint32_t length = 0;
    std::memcpy(&length, file.data() + 12, 4);
    return json::parse(file.begin() + 20, file.begin() + 20 + length);
}

// The larger side of a JPEG image, from its start-of-frame marker (0 if none is found).
int jpeg_side(const std::vector<std::uint8_t>& jpeg) {
    for (std::size_t i = 2; i + 9 < jpeg.size();) {
        if (jpeg[i] != 0xFF) return 0;
        const int marker = jpeg[i + 1];
        const std::size_t length = std::size_t(jpeg[i + 2]) << 8 | jpeg[i + 3];
        if (marker >= 0xC0 && marker <= 0xC3)
            return std::max(int(jpeg[i + 5]) << 8 | jpeg[i + 6], int(jpeg[i + 7]) << 8 | jpeg[i + 8]);
        i += 2 + length;
    }
    return 0;
}

void walk(const json& tile, int depth, const fs::path& folder, std::map<int, Depth>& depths) {
    if (tile.contains("content")) {
        const fs::path file = folder / tile["content"]["uri"].get<std::string>();
        std::ifstream in(file, std::ios::binary);
        const std::vector<char> bytes((std::istreambuf_iterator<char>(in)), {});
        const json gltf = glb_json(bytes);
        Depth& d = depths[depth];
        ++d.tiles;
        d.bytes += double(bytes.size());
        const json& views = gltf["bufferViews"];
        if (gltf.contains("images"))
            for (const json& image : gltf["images"]) d.jpeg += views[image["bufferView"].get<int>()]["byteLength"].get<double>();
        const json& primitive = gltf["meshes"][0]["primitives"][0];
        if (primitive.contains("extensions"))
            d.draco += views[primitive["extensions"]["KHR_draco_mesh_compression"]["bufferView"].get<int>()]["byteLength"].get<double>();

        const tessera::Mesh mesh = tessera::read_mesh(file);
        tessera::TileContent content;
        content.positions = mesh.positions;
        content.uvs = mesh.uvs;
        content.indices = mesh.indices;
        // The decoded positions lie on Draco's grid: its step is the smallest gap between two
        // distinct coordinates along an axis (up to the float rounding of the decoder).
        double step = 1e-4;
        {
            std::vector<float> xs;
            for (std::size_t v = 0; v < mesh.vertex_count(); ++v) xs.push_back(mesh.positions[3 * v]);
            std::sort(xs.begin(), xs.end());
            double gap = 1e9;
            for (std::size_t i = 1; i < xs.size(); ++i)
                if (xs[i] - xs[i - 1] > 1e-6f) gap = std::min(gap, double(xs[i] - xs[i - 1]));
            if (gap < 1e9) step = gap * 1.001;
        }
        tessera::GlbOptions o;
        o.position_step = step;
        // As the builder writes them: the uv bits follow the atlas (its side read from the JPEG),
        // and inner tiles at Draco's slowest setting.
        const bool inner = tile["geometricError"].get<double>() > 0;
        if (!mesh.materials.empty())
            o.uv_bits = tessera::atlas_uv_bits(o.uv_bits, jpeg_side(mesh.materials[0].texture_bytes),
                                               inner ? tessera::kBakedUvSteps : tessera::kLeafUvSteps);
        if (inner) o.draco_speed = 0;
        auto draco_bytes = [&](const tessera::TileContent& c) {
            const std::vector<std::uint8_t> glb = tessera::write_glb(c, o);
            std::vector<char> chars(glb.begin(), glb.end());
            const json g = glb_json(chars);
            return g["bufferViews"][g["meshes"][0]["primitives"][0]["extensions"]["KHR_draco_mesh_compression"]["bufferView"].get<int>()]["byteLength"]
                .get<double>();
        };
        d.draco_again += draco_bytes(content);
        tessera::TileContent no_uv = content;
        no_uv.uvs.clear();
        d.draco_no_uv += draco_bytes(no_uv);
        // Open border: edges (by position) used once.
        std::map<std::array<float, 3>, std::uint32_t> weld;
        std::vector<std::uint32_t> id(mesh.vertex_count());
        for (std::size_t v = 0; v < id.size(); ++v)
            id[v] = weld.try_emplace({mesh.positions[3 * v], mesh.positions[3 * v + 1], mesh.positions[3 * v + 2]}, std::uint32_t(weld.size()))
                        .first->second;
        std::unordered_map<std::uint64_t, int> uses;
        auto key = [&](std::uint32_t a, std::uint32_t b) {
            a = id[a], b = id[b];
            return a < b ? std::uint64_t(a) << 32 | b : std::uint64_t(b) << 32 | a;
        };
        for (std::size_t t = 0; t < mesh.indices.size(); t += 3)
            for (int k = 0; k < 3; ++k) ++uses[key(mesh.indices[t + k], mesh.indices[t + (k + 1) % 3])];
        std::vector<std::uint8_t> open(weld.size(), 0);
        for (std::size_t t = 0; t < mesh.indices.size(); t += 3)
            for (int k = 0; k < 3; ++k) {
                const std::uint32_t a = mesh.indices[t + k], b = mesh.indices[t + (k + 1) % 3];
                if (uses[key(a, b)] == 1) open[id[a]] = open[id[b]] = 1;
            }
        tessera::TileContent surface = content;
        surface.indices.clear();
        for (std::size_t t = 0; t < mesh.indices.size(); t += 3) {
            const bool skirt = inner && (open[id[mesh.indices[t]]] || open[id[mesh.indices[t + 1]]] || open[id[mesh.indices[t + 2]]]);
            if (skirt)
                ++d.skirt_triangles;
            else
                surface.indices.insert(surface.indices.end(), mesh.indices.begin() + std::ptrdiff_t(t), mesh.indices.begin() + std::ptrdiff_t(t + 3));
        }
        d.triangles += mesh.triangle_count();
        d.vertices += mesh.vertex_count();
        d.draco_no_skirt += surface.indices.empty() ? 0 : draco_bytes(surface);
    }
    if (tile.contains("children"))
        for (const json& child : tile["children"]) walk(child, depth + 1, folder, depths);
}

}  // namespace

int main(int argc, char** argv) {
    if (argc != 2) {
        std::cerr << "usage: tessera_lod_bytes TILESET.json\n";
        return 2;
    }
    try {
        const fs::path file = argv[1];
        std::ifstream in(file);
        const json tileset = json::parse(in);
        std::map<int, Depth> depths;
        walk(tileset["root"], 0, file.parent_path(), depths);
        const double mb = 1 << 20;
        for (const auto& [depth, d] : depths) {
            // The split of the written Draco bytes in the proportions of the re-encoded ones.
            const double scale = d.draco_again > 0 ? d.draco / d.draco_again : 0;
            std::cout << json{{"depth", depth},
                              {"tiles", d.tiles},
                              {"triangles", d.triangles},
                              {"skirt_triangles", d.skirt_triangles},
                              {"vertices", d.vertices},
                              {"mb", d.bytes / mb},
                              {"jpeg_mb", d.jpeg / mb},
                              {"draco_mb", d.draco / mb},
                              {"draco_again_mb", d.draco_again / mb},
                              {"uv_mb", (d.draco_again - d.draco_no_uv) * scale / mb},
                              {"skirt_mb", (d.draco_again - d.draco_no_skirt) * scale / mb},
                              {"other_mb", (d.bytes - d.jpeg - d.draco) / mb},
                              {"draco_bytes_per_triangle", d.draco / double(std::max<std::size_t>(1, d.triangles))}}
                             .dump()
                      << "\n";
        }
    } catch (const std::exception& e) {
        std::cerr << "tessera_lod_bytes: " << e.what() << "\n";
        return 1;
    }
}
