// generate_cave: triangle budget, files, determinism, niches, and a structural parse of the OBJ.
#include "tessera/builder/image_codec.hpp"
#include "tessera/builder/cave_generator.hpp"
#include "tessera/glb_writer.hpp"
#include "tessera/readers.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <set>
#include <sstream>
#include <string>

namespace {

namespace fs = std::filesystem;
using tessera::CaveInfo;
using tessera::CaveOptions;
using tessera::generate_cave;

fs::path work_dir(const std::string& name) {
    const fs::path dir = fs::path(TESSERA_BINARY_DIR) / "cave-tests" / name;
    fs::remove_all(dir);
    return dir;
}

std::string read_all(const fs::path& file) {
    std::ifstream in(file, std::ios::binary);
    std::ostringstream s;
    s << in.rdbuf();
    return s.str();
}

std::uint64_t fnv1a(const std::string& bytes) {
    std::uint64_t h = 1469598103934665603ull;
    for (unsigned char c : bytes) h = (h ^ c) * 1099511628211ull;
    return h;
}

struct ObjStats {
    std::uint64_t v = 0, vt = 0, f = 0;
    std::set<std::string> materials_used;
    std::string mtllib;
    double min[3] = {1e30, 1e30, 1e30}, max[3] = {-1e30, -1e30, -1e30};
    bool indices_ok = true, uv_in_unit = true;
};

// Counts v/vt/f lines and checks every face corner refers to an existing v and vt.
ObjStats scan_obj(const fs::path& file) {
    ObjStats s;
    std::ifstream in(file);
    std::string line;
    std::uint64_t max_v = 0, max_vt = 0;
    while (std::getline(in, line)) {
        if (line.rfind("v ", 0) == 0) {
            ++s.v;
            double p[3];
            std::istringstream(line.substr(2)) >> p[0] >> p[1] >> p[2];
            for (int a = 0; a < 3; ++a) s.min[a] = std::min(s.min[a], p[a]), s.max[a] = std::max(s.max[a], p[a]);
        } else if (line.rfind("vt ", 0) == 0) {
            ++s.vt;
            double u, v;
            std::istringstream(line.substr(3)) >> u >> v;
            if (u < 0 || u > 1 || v < 0 || v > 1) s.uv_in_unit = false;
        } else if (line.rfind("f ", 0) == 0) {
            ++s.f;
            std::istringstream is(line.substr(2));
            std::string corner;
            int corners = 0;
            while (is >> corner) {
                ++corners;
                const auto slash = corner.find('/');
                if (slash == std::string::npos) {
                    s.indices_ok = false;
                    continue;
                }
                const std::uint64_t vi = std::stoull(corner.substr(0, slash));
                const std::uint64_t ti = std::stoull(corner.substr(slash + 1));
                // Vertices are all written before faces, so indices must not exceed the counts.
                if (vi < 1 || vi > s.v || ti < 1 || ti > s.vt) s.indices_ok = false;
                max_v = std::max(max_v, vi), max_vt = std::max(max_vt, ti);
            }
            if (corners != 3) s.indices_ok = false;
        } else if (line.rfind("usemtl ", 0) == 0) {
            s.materials_used.insert(line.substr(7));
        } else if (line.rfind("mtllib ", 0) == 0) {
            s.mtllib = line.substr(7);
        }
    }
    return s;
}

TEST(CaveGenerator, TriangleCountsWithinFivePercent) {
    for (std::uint64_t target : {10'000ull, 200'000ull}) {
        CaveOptions o;
        o.triangles = target;
        o.atlases = 3;
        o.texture_size = 256;
        const fs::path dir = work_dir("count_" + std::to_string(target));
        const CaveInfo info = generate_cave(o, dir);
        EXPECT_NEAR(double(info.triangles), double(target), 0.05 * target) << target;
        const ObjStats s = scan_obj(dir / "cave.obj");
        EXPECT_EQ(s.f, info.triangles);
        EXPECT_EQ(s.v, info.vertices);
        EXPECT_TRUE(s.indices_ok);
        EXPECT_TRUE(s.uv_in_unit);
        EXPECT_EQ(s.mtllib, "cave.mtl");
    }
}

TEST(CaveGenerator, WritesFilesAndMaterialsReferenceAllAtlases) {
    CaveOptions o;
    o.triangles = 20'000;
    o.atlases = 5;
    o.texture_size = 128;
    const fs::path dir = work_dir("files");
    const CaveInfo info = generate_cave(o, dir);
    for (const char* f : {"cave.obj", "cave.mtl", "cave.json"}) EXPECT_TRUE(fs::exists(dir / f)) << f;
    const std::string mtl = read_all(dir / "cave.mtl");
    const ObjStats s = scan_obj(dir / "cave.obj");
    EXPECT_EQ(s.materials_used.size(), 5u);
    for (int k = 0; k < 5; ++k) {
        const std::string name = "atlas_" + std::to_string(k);
        EXPECT_NE(mtl.find("newmtl " + name + "\n"), std::string::npos) << name;
        EXPECT_NE(mtl.find("map_Kd " + name + ".jpg\n"), std::string::npos) << name;
        EXPECT_TRUE(s.materials_used.count(name)) << name;
        const tessera::DecodedImage image = tessera::read_rgb_file((dir / (name + ".jpg")).string());
        EXPECT_EQ(image.width, 128);
        EXPECT_EQ(image.height, 128);
        const std::string bytes = read_all(dir / (name + ".jpg"));
        EXPECT_EQ(bytes.substr(0, 3), "\xFF\xD8\xFF") << name << " is not a JPEG";
    }
    for (const auto& e : fs::directory_iterator(dir))
        EXPECT_EQ(e.path().string().find(".tmp"), std::string::npos) << "left over " << e.path();

    const auto j = nlohmann::json::parse(read_all(dir / "cave.json"));
    EXPECT_EQ(j["triangles"].get<std::uint64_t>(), info.triangles);
    EXPECT_EQ(j["vertices"].get<std::uint64_t>(), info.vertices);
    EXPECT_EQ(j["niches"].size(), info.niches.size());

    // The mesh has the advertised shape: ~12 m × 9 m, walls + dome ~11 m, inside the extent.
    for (int a = 0; a < 3; ++a) {
        EXPECT_GE(s.min[a], info.extent[0][a] - 1e-3);
        EXPECT_LE(s.max[a], info.extent[1][a] + 1e-3);
    }
    EXPECT_NEAR(s.max[0] - s.min[0], 12.0, 1.2);
    EXPECT_NEAR(s.max[1] - s.min[1], 9.0, 1.2);
    EXPECT_NEAR(s.max[2] - s.min[2], 11.0, 0.5);
}

TEST(CaveGenerator, DeterministicForASeed) {
    CaveOptions o;
    o.triangles = 30'000;
    o.atlases = 2;
    o.texture_size = 64;
    o.seed = 42;
    const fs::path a = work_dir("seed_a"), b = work_dir("seed_b"), c = work_dir("seed_c");
    generate_cave(o, a);
    generate_cave(o, b);
    o.seed = 43;
    generate_cave(o, c);
    EXPECT_EQ(fnv1a(read_all(a / "cave.obj")), fnv1a(read_all(b / "cave.obj")));
    EXPECT_EQ(read_all(a / "cave.json"), read_all(b / "cave.json"));
    EXPECT_EQ(fnv1a(read_all(a / "atlas_0.jpg")), fnv1a(read_all(b / "atlas_0.jpg")));
    EXPECT_NE(fnv1a(read_all(a / "cave.obj")), fnv1a(read_all(c / "cave.obj")));
}

TEST(CaveGenerator, NichesAreInsideTheExtentAndCarved) {
    CaveOptions o;
    o.triangles = 200'000;
    o.atlases = 4;
    o.texture_size = 64;
    const fs::path dir = work_dir("niches");
    const CaveInfo info = generate_cave(o, dir);
    ASSERT_GE(info.niches.size(), 4u);
    ASSERT_LE(info.niches.size(), 8u);

    // Load the positions once to look at the carved surface.
    std::vector<double> pos;
    {
        std::ifstream in(dir / "cave.obj");
        std::string line;
        while (std::getline(in, line))
            if (line.rfind("v ", 0) == 0) {
                double p[3];
                std::istringstream(line.substr(2)) >> p[0] >> p[1] >> p[2];
                pos.insert(pos.end(), p, p + 3);
            }
    }
    for (const auto& n : info.niches) {
        for (int a = 0; a < 3; ++a) {
            EXPECT_GT(n.center[a], info.extent[0][a]);
            EXPECT_LT(n.center[a], info.extent[1][a]);
        }
        EXPECT_NEAR(std::hypot(n.normal[0], n.normal[1], n.normal[2]), 1.0, 1e-9);
        // Inward: pointing towards the cave's vertical axis.
        EXPECT_LT(n.normal[0] * n.center[0] + n.normal[1] * n.center[1], 0.0);
        EXPECT_GE(n.width, 0.4);
        EXPECT_LE(n.width, 1.7);
        EXPECT_GE(n.depth, 0.2);
        EXPECT_LE(n.depth, 0.5);
        EXPECT_GT(n.height, 0.5);
        // The vertices in the middle of the niche lie `depth` behind the mouth (± relief).
        int behind = 0;
        for (std::size_t i = 0; i < pos.size(); i += 3) {
            const double d[3] = {pos[i] - n.center[0], pos[i + 1] - n.center[1], pos[i + 2] - n.center[2]};
            const double along_normal = d[0] * n.normal[0] + d[1] * n.normal[1];
            const double lateral = std::abs(-d[0] * n.normal[1] + d[1] * n.normal[0]);
            if (lateral < 0.3 * n.width && std::abs(d[2]) < 0.3 * n.height && along_normal < 0) {
                ++behind;
                EXPECT_NEAR(-along_normal, n.depth, 0.05);
            }
        }
        EXPECT_GT(behind, 4);
    }
}

TEST(CaveGenerator, RejectsBadOptions) {
    CaveOptions o;
    o.triangles = 10;
    EXPECT_THROW(generate_cave(o, work_dir("bad")), std::invalid_argument);
    o.triangles = 10'000;
    o.atlases = 0;
    EXPECT_THROW(generate_cave(o, work_dir("bad")), std::invalid_argument);
}

// The project's OBJ reader loads the cave with every atlas; a one-material tile cut from it gives
// realistic glb sizes (noisy relief, uv seams) and one more sample for the Khronos validator.
TEST(CaveGenerator, ReadsBackWithReadObjAndCompresses) {
    CaveOptions o;
    o.triangles = 200'000;
    o.atlases = 4;
    o.texture_size = 256;
    const fs::path dir = work_dir("readback");
    const CaveInfo info = generate_cave(o, dir);
    const tessera::Mesh mesh = tessera::read_obj(dir / "cave.obj");
    EXPECT_EQ(mesh.triangle_count(), info.triangles);
    ASSERT_EQ(mesh.materials.size(), 4u);
    for (const auto& m : mesh.materials) EXPECT_TRUE(m.has_texture()) << m.name;
    ASSERT_TRUE(mesh.has_uvs());

    tessera::TileContent tile;
    std::vector<std::uint32_t> remap(mesh.vertex_count(), UINT32_MAX);
    for (std::size_t t = 0; t < mesh.triangle_count(); ++t) {
        if (mesh.triangle_material[t] != 0) continue;
        for (int k = 0; k < 3; ++k) {
            const std::uint32_t v = mesh.indices[3 * t + k];
            if (remap[v] == UINT32_MAX) {
                remap[v] = static_cast<std::uint32_t>(tile.positions.size() / 3);
                for (int a = 0; a < 3; ++a) tile.positions.push_back(mesh.positions[3 * v + a]);
                tile.uvs.push_back(mesh.uvs[2 * v]);
                tile.uvs.push_back(mesh.uvs[2 * v + 1]);
            }
            tile.indices.push_back(remap[v]);
        }
    }
    const std::string jpg = read_all(dir / "atlas_0.jpg");
    tile.image.assign(jpg.begin(), jpg.end());
    tessera::GlbOptions plain;
    plain.draco = false;
    const auto a = tessera::write_glb(tile, plain);
    const auto b = tessera::write_glb(tile);
    const double tris = double(tile.indices.size() / 3);
    std::cout << "[ glb size ] cave tile, " << tris << " triangles: plain " << (a.size() - jpg.size()) / tris
              << " B/triangle, draco " << (b.size() - jpg.size()) / tris << " B/triangle (image excluded)\n";
    EXPECT_LT(b.size(), a.size());
    const fs::path samples = fs::path(TESSERA_BINARY_DIR) / "glb-samples";
    fs::create_directories(samples);
    std::ofstream(samples / "cave_tile_draco.glb", std::ios::binary)
        .write(reinterpret_cast<const char*>(b.data()), std::streamsize(b.size()));
}

// Throughput figure for the README; set TESSERA_CAVE_BENCH_TRIANGLES for bigger runs.
TEST(CaveGenerator, Throughput) {
    CaveOptions o;
    o.triangles = 1'000'000;
    if (const char* env = std::getenv("TESSERA_CAVE_BENCH_TRIANGLES")) o.triangles = std::stoull(env);
    o.atlases = 4;
    o.texture_size = 1024;
    const fs::path dir = work_dir("throughput");
    const auto t0 = std::chrono::steady_clock::now();
    const CaveInfo info = generate_cave(o, dir);
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::cout << "[ cave ] " << info.triangles << " triangles in " << s << " s: " << info.triangles / s
              << " triangles/s, obj " << fs::file_size(dir / "cave.obj") / 1e6 << " MB\n";
    EXPECT_NEAR(double(info.triangles), double(o.triangles), 0.05 * o.triangles);
    fs::remove_all(dir);
}

}  // namespace
