// Tests of the input readers (OBJ/MTL, PLY, glTF/glb with Draco) on small files written here.
#include <gtest/gtest.h>

#include <draco/compression/encode.h>
#include <draco/mesh/triangle_soup_mesh_builder.h>

#include <bit>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "tessera/readers.hpp"

namespace fs = std::filesystem;
using namespace tessera;

namespace {

class ReadTest : public ::testing::Test {
protected:
    void SetUp() override {
        const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
        dir_ = fs::temp_directory_path() /
               ("tessera-readers-" + std::to_string(::getpid()) + "-" + info->test_suite_name() + "-" + info->name());
        fs::remove_all(dir_);
        fs::create_directories(dir_);
    }
    void TearDown() override { fs::remove_all(dir_); }

    fs::path write(const std::string& name, const std::string& content) const {
        const fs::path p = dir_ / name;
        fs::create_directories(p.parent_path());
        std::ofstream(p, std::ios::binary) << content;
        return p;
    }
    fs::path write(const std::string& name, const std::vector<std::uint8_t>& bytes) const {
        return write(name, std::string(bytes.begin(), bytes.end()));
    }

    fs::path dir_;
};

// Runs fn, expects an InputError whose message contains every one of `parts`.
void expect_input_error(const std::function<void()>& fn, const std::vector<std::string>& parts) {
    try {
        fn();
        ADD_FAILURE() << "expected InputError containing '" << parts.front() << "'";
    } catch (const InputError& e) {
        for (const auto& part : parts) EXPECT_NE(std::string(e.what()).find(part), std::string::npos) << e.what();
    } catch (const std::exception& e) {
        ADD_FAILURE() << "expected InputError, got: " << e.what();
    }
}

std::array<double, 3> world_position(const Mesh& m, std::size_t v) {
    return {m.origin[0] + m.positions[3 * v], m.origin[1] + m.positions[3 * v + 1], m.origin[2] + m.positions[3 * v + 2]};
}

double total_area(const Mesh& m) {
    double area = 0;
    for (std::size_t t = 0; t < m.triangle_count(); ++t) {
        const float* a = &m.positions[3 * m.indices[3 * t]];
        const float* b = &m.positions[3 * m.indices[3 * t + 1]];
        const float* c = &m.positions[3 * m.indices[3 * t + 2]];
        const double u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]}, w[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
        const double x[3] = {u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]};
        area += 0.5 * std::sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]);
    }
    return area;
}

void expect_invariants(const Mesh& m) {
    ASSERT_EQ(m.positions.size() % 3, 0u);
    ASSERT_EQ(m.indices.size() % 3, 0u);
    ASSERT_EQ(m.triangle_material.size(), m.triangle_count());
    if (m.has_uvs()) { ASSERT_EQ(m.uvs.size(), 2 * m.vertex_count()); }
    if (m.has_colors()) { ASSERT_EQ(m.colors.size(), 4 * m.vertex_count()); }
    ASSERT_FALSE(m.materials.empty());
    std::vector<std::uint32_t> material_of(m.vertex_count(), UINT32_MAX);
    for (std::size_t t = 0; t < m.triangle_count(); ++t) {
        ASSERT_LT(m.triangle_material[t], m.materials.size());
        for (int c = 0; c < 3; ++c) {
            const std::uint32_t v = m.indices[3 * t + c];
            ASSERT_LT(v, m.vertex_count());
            if (material_of[v] == UINT32_MAX) material_of[v] = m.triangle_material[t];
            ASSERT_EQ(material_of[v], m.triangle_material[t]) << "vertex " << v << " shared by two materials";
        }
    }
}

// ---------------------------------------------------------------------------------------------
// OBJ

TEST_F(ReadTest, ReadObjTriangleQuadAndPolygon) {
    const auto obj = write("a.obj",
                           "# comment\n"
                           "o thing\ng group\ns 1\n"
                           "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\nv 2 1 0\nv 3 0.5 0\n"
                           "vn 0 0 1\n"
                           "f 1 2 3\n"
                           "f 1 2 3 4\n"
                           "f 2 5 7 6 3\n");
    const Mesh m = read_obj(obj);
    expect_invariants(m);
    EXPECT_EQ(m.triangle_count(), 1u + 2u + 3u);
    EXPECT_EQ(m.vertex_count(), 7u);
    EXPECT_FALSE(m.has_uvs());
    EXPECT_FALSE(m.has_colors());
    ASSERT_EQ(m.materials.size(), 1u);
    EXPECT_EQ(m.materials[0].name, "default");
    EXPECT_NEAR(total_area(m), 0.5 + 1.0 + (1.0 + 0.5), 1e-6);
}

TEST_F(ReadTest, ReadObjFaceFormatsAndNegativeIndices) {
    const auto obj = write("a.obj",
                           "v 0 0 0\nv 1 0 0\nv 0 1 0\n"
                           "vt 0 0\nvt 1 0\nvt 0 1\n"
                           "vn 0 0 1\n"
                           "f 1/1 2/2 3/3\n"
                           "f 1//1 2//1 3//1\n"
                           "f 1/1/1 2/2/1 3/3/1\n"
                           "f -3/-3 -2/-2 -1/-1\n");
    const Mesh m = read_obj(obj);
    expect_invariants(m);
    EXPECT_EQ(m.triangle_count(), 4u);
    // (position, uv) pairs: 3 with uv, 3 without: faces 1, 3, 4 share vertices.
    EXPECT_EQ(m.vertex_count(), 6u);
    EXPECT_EQ(m.indices[0], m.indices[9]);
    EXPECT_EQ(m.indices[2], m.indices[11]);
    EXPECT_EQ(m.indices[0], m.indices[6]);
}

TEST_F(ReadTest, ReadObjUvFlipAndSeams) {
    const auto obj = write("a.obj",
                           "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\n"
                           "vt 0.25 0.75\nvt 0.5 0.0\nvt 0 1\nvt 1 1\nvt 0.9 0.9\n"
                           "f 1/1 2/2 3/3\n"
                           "f 2/5 4/4 3/3\n");  // position 2 with another uv: a seam
    const Mesh m = read_obj(obj);
    expect_invariants(m);
    EXPECT_EQ(m.vertex_count(), 5u);
    ASSERT_TRUE(m.has_uvs());
    EXPECT_FLOAT_EQ(m.uvs[0], 0.25f);
    EXPECT_FLOAT_EQ(m.uvs[1], 0.25f);  // v' = 1 - v
    EXPECT_FLOAT_EQ(m.uvs[3], 1.0f);
    EXPECT_EQ(m.indices[2], m.indices[5]);  // 3/3 shared
}

TEST_F(ReadTest, ReadObjVertexColorsCrlfContinuationAndComments) {
    const auto obj = write("a.obj",
                           "v 0 0 0 1 0 0\r\n"
                           "v 1 0 0 0 1 0   # trailing comment\r\n"
                           "v 0 1 0 \\\r\n 0 0 255\r\n"
                           "f 1 2 \\\n 3\r\n");
    const Mesh m = read_obj(obj);
    expect_invariants(m);
    EXPECT_EQ(m.triangle_count(), 1u);
    ASSERT_TRUE(m.has_colors());
    EXPECT_EQ(m.colors[0], 255);
    EXPECT_EQ(m.colors[1], 0);
    EXPECT_EQ(m.colors[5], 255);
    EXPECT_EQ(m.colors[10], 255);  // 0..255 values recognised
    EXPECT_EQ(m.colors[11], 255);
    EXPECT_EQ(m.colors[8], 0);
}

TEST_F(ReadTest, ReadObjPositionOnlyFacesAndUvsLater) {
    // Lines the reader's line count does not see as `v`/`f` (tab, leading blank, CRLF, continued)
    // read as any others; faces without uvs, then faces with uvs on the same positions.
    const auto obj = write("a.obj",
                           "v\t0 0 0\r\n"
                           " v 1 0 0\n"
                           "v 1 1 0\nv 0 1 0\n"
                           "f\t1 2 3\r\n"
                           "f 1 3 \\\n 4\n"
                           "vt 0 0\nvt 1 0\nvt 1 1\n"
                           "f 1/1 2/2 3/3\n"
                           "f -4 -2 -1\n");
    const Mesh m = read_obj(obj);
    expect_invariants(m);
    ASSERT_EQ(m.triangle_count(), 4u);
    EXPECT_EQ(m.vertex_count(), 4u + 3u) << "a position with and without a uv is two vertices";
    const std::vector<std::uint32_t> expected{0, 1, 2, 0, 2, 3, 4, 5, 6, 0, 2, 3};
    EXPECT_EQ(m.indices, expected);
    ASSERT_TRUE(m.has_uvs());
    for (std::size_t k = 0; k < 8; ++k) EXPECT_EQ(m.uvs[k], 0.0f) << "the vertices made before any uv";
    EXPECT_FLOAT_EQ(m.uvs[2 * 5], 1.0f);
    EXPECT_FLOAT_EQ(m.uvs[2 * 5 + 1], 1.0f);  // v' = 1 - v

    // The same surface with one `vt` per `v` on every corner: the same positions and indices.
    const Mesh plain = read_obj(write("p.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\nf 3 4 1\n"));
    const Mesh with_uvs =
        read_obj(write("u.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
                                "f 1/1 2/2 3/3\nf 1/1 3/3 4/4\nf 3/3 4/4 1/1\n"));
    EXPECT_FALSE(plain.has_uvs());
    EXPECT_EQ(plain.positions, with_uvs.positions);
    EXPECT_EQ(plain.indices, with_uvs.indices);
    EXPECT_EQ(plain.triangle_material, with_uvs.triangle_material);
}

TEST_F(ReadTest, ReadObjConcavePolygonsAreEarClipped) {
    // Quad with its reflex corner at vertex 2 (a dart), and an L-shaped hexagon.
    const auto obj = write("a.obj",
                           "v 0 0 0\nv 2 1 0\nv 0.5 0 0\nv 2 -1 0\n"
                           "v 10 0 0\nv 12 0 0\nv 12 1 0\nv 11 1 0\nv 11 2 0\nv 10 2 0\n"
                           "f 2 3 4 1\n"
                           "f 5 6 7 8 9 10\n");
    const Mesh m = read_obj(obj);
    expect_invariants(m);
    EXPECT_EQ(m.triangle_count(), 2u + 4u);
    // dart area: 2 * triangle (0,0)-(2,1)-(0.5,0) = 2 * 0.25 ; L area: 3
    EXPECT_NEAR(total_area(m), 0.5 + 3.0, 1e-5);
}

TEST_F(ReadTest, ReadObjLargeCoordinatesKeepPrecision) {
    const auto obj = write("a.obj",
                           "v 500000.123 4000000.456 100.789\n"
                           "v 500001.124 4000000.457 100.790\n"
                           "v 500000.125 4000001.458 100.791\n"
                           "f 1 2 3\n");
    const Mesh m = read_obj(obj);
    EXPECT_EQ(m.origin[0], 500000.0);
    EXPECT_EQ(m.origin[1], 4000000.0);
    const auto p = world_position(m, 1);
    EXPECT_NEAR(p[0], 500001.124, 1e-5);
    EXPECT_NEAR(p[1], 4000000.457, 1e-5);
    EXPECT_NEAR(p[2], 100.790, 1e-5);
}

TEST_F(ReadTest, ReadObjMaterialsAndTextures) {
    write("textures/wall.jpg", "jpeg");
    write("mats/floor.png", "png");
    write("my mats.mtl",
          "newmtl wall\r\n"
          "Kd 0.8 0.8 0.8\r\n"
          "map_Kd -s 1 1 1 -o 0 0 -bm 0.5 textures\\wall.jpg\r\n"
          "newmtl red paint\n"
          "Kd 1 0 0\n"
          "d 0.5\n");
    write("mats/b.mtl", "newmtl floor\nmap_Kd floor.png\n");
    write("a.mtl", "newmtl unused\nKd 0 0 1\n");
    const auto obj = write("a.obj",
                           "mtllib my mats.mtl\n"
                           "mtllib a.mtl mats/b.mtl\n"
                           "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\n"
                           "vt 0 0\nvt 1 0\nvt 0 1\nvt 1 1\n"
                           "f 1/1 2/2 3/3\n"        // before any usemtl: default
                           "usemtl wall\n"
                           "f 1/1 2/2 3/3\n"
                           "usemtl red paint\n"
                           "f 2/2 4/4 3/3\n"
                           "usemtl floor\n"
                           "f 2/2 4/4 3/3\n"
                           "usemtl nowhere\n"       // undefined: default
                           "f 1/1 2/2 4/4\n");
    const Mesh m = read_obj(obj);
    expect_invariants(m);
    ASSERT_EQ(m.materials.size(), 4u);
    EXPECT_EQ(m.materials[0].name, "default");
    EXPECT_EQ(m.materials[1].name, "wall");
    EXPECT_EQ(m.materials[1].texture_file, fs::absolute(dir_ / "textures/wall.jpg").lexically_normal());
    EXPECT_EQ(m.materials[1].color[0], 1.0f);  // Kd does not tint textures
    EXPECT_EQ(m.materials[2].name, "red paint");
    EXPECT_FALSE(m.materials[2].has_texture());
    EXPECT_EQ(m.materials[2].color[1], 0.0f);
    EXPECT_EQ(m.materials[2].color[3], 0.5f);
    EXPECT_EQ(m.materials[3].texture_file, fs::absolute(dir_ / "mats/floor.png").lexically_normal());
    EXPECT_EQ(m.triangle_material, (std::vector<std::uint32_t>{0, 1, 2, 3, 0}));
    // Every face is in a different material from its neighbour: no vertex is shared across them.
    EXPECT_EQ(m.vertex_count(), 3u + 3u + 3u + 3u + 1u);  // last face reuses default's 1/1 and 2/2
}

TEST_F(ReadTest, ReadObjBadInput) {
    expect_input_error([&] { read_obj(dir_ / "missing.obj"); }, {"missing.obj", "cannot open"});
    const std::string tri = "v 0 0 0\nv 1 0 0\nv 0 1 0\n";
    expect_input_error([&] { read_obj(write("zero.obj", tri + "f 0 1 2\n")); }, {"zero.obj:4:", "index 0 out of range (3 vertices)"});
    expect_input_error([&] { read_obj(write("far.obj", tri + "f 1 2 99999\n")); }, {"far.obj:4:", "index 99999 out of range (3 vertices)"});
    expect_input_error([&] { read_obj(write("neg.obj", tri + "f -1 -2 -4\n")); }, {"neg.obj:4:", "index -4 out of range"});
    expect_input_error([&] { read_obj(write("uv.obj", tri + "vt 0 0\nf 1/1 2/2 3/1\n")); }, {"uv.obj:5:", "texture coordinate index 2 out of range"});
    expect_input_error([&] { read_obj(write("num.obj", "v 0 0 0\nv 1 0x 0\n")); }, {"num.obj:2:", "malformed number '0x'"});
    expect_input_error([&] { read_obj(write("nan.obj", "v 0 0 0\nv 1 nan 0\n")); }, {"nan.obj:2:", "non-finite"});
    expect_input_error([&] { read_obj(write("inf.obj", "v 0 0 inf\n")); }, {"inf.obj:1:", "non-finite"});
    expect_input_error([&] { read_obj(write("short.obj", "v 0 0\n")); }, {"short.obj:1:", "3 coordinates"});
    expect_input_error([&] { read_obj(write("corner.obj", tri + "f 1 2 3a\n")); }, {"corner.obj:4:", "malformed face corner '3a'"});
    expect_input_error([&] { read_obj(write("two.obj", tri + "f 1 2\n")); }, {"two.obj:4:", "at least 3"});
    expect_input_error([&] { read_obj(write("empty.obj", tri)); }, {"empty.obj", "no faces"});
    expect_input_error([&] { read_obj(write("nomtl.obj", "# x\nmtllib gone.mtl\n" + tri + "f 1 2 3\n")); },
                       {"nomtl.obj:2:", "gone.mtl"});
    write("notex.mtl", "newmtl a\nKd 1 1 1\nmap_Kd missing.jpg\n");
    expect_input_error([&] { read_obj(write("notex.obj", "mtllib notex.mtl\n" + tri + "f 1 2 3\n")); },
                       {"notex.mtl:3:", "missing.jpg"});
}

TEST_F(ReadTest, ReadObjSpeed) {
    // A 708 x 708 grid: ~1M triangles with uvs, written as a photogrammetry tool would.
    const int n = 708;
    std::string text;
    text.reserve(60u << 20);
    char line[128];
    for (int y = 0; y < n; ++y)
        for (int x = 0; x < n; ++x) {
            std::snprintf(line, sizeof line, "v %.6f %.6f %.6f\n", 500000.0 + x * 0.01, 4000000.0 + y * 0.01, 100.0 + 0.001 * ((x * y) % 97));
            text += line;
        }
    for (int y = 0; y < n; ++y)
        for (int x = 0; x < n; ++x) {
            std::snprintf(line, sizeof line, "vt %.6f %.6f\n", x / double(n - 1), y / double(n - 1));
            text += line;
        }
    for (int y = 0; y + 1 < n; ++y)
        for (int x = 0; x + 1 < n; ++x) {
            const int a = y * n + x + 1, b = a + 1, c = a + n, d = c + 1;
            std::snprintf(line, sizeof line, "f %d/%d %d/%d %d/%d\nf %d/%d %d/%d %d/%d\n", a, a, b, b, d, d, a, a, d, d, c, c);
            text += line;
        }
    const auto obj = write("big.obj", text);
    const auto t0 = std::chrono::steady_clock::now();
    const Mesh m = read_obj(obj);
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    EXPECT_EQ(m.triangle_count(), 2u * (n - 1) * (n - 1));
    EXPECT_EQ(m.vertex_count(), std::size_t(n) * n);
    const double mb = double(text.size()) / 1e6;
    std::printf("[ speed    ] read_obj: %.1f MB, %zu triangles in %.3f s = %.1f MB/s\n", mb, m.triangle_count(), s, mb / s);
    RecordProperty("read_obj_MBps", std::to_string(mb / s));
}

// ---------------------------------------------------------------------------------------------
// PLY

// The same two-triangle square in each PLY flavour, with properties and elements to skip.
struct PlyWriter {
    bool big_endian = false;
    std::vector<std::uint8_t> out;
    template <class T>
    void put(T v) {
        std::uint8_t b[sizeof(T)];
        std::memcpy(b, &v, sizeof(T));
        if (big_endian != (std::endian::native == std::endian::big)) std::reverse(b, b + sizeof(T));
        out.insert(out.end(), b, b + sizeof(T));
    }
};

const char* kPlyVertexHeader =
    "comment made by a test\n"
    "obj_info nothing\n"
    "element vertex 4\n"
    "property double x\nproperty double y\nproperty double z\n"
    "property float nx\n"
    "property uchar red\nproperty uchar green\nproperty uchar blue\n"
    "property float s\nproperty float t\n"
    "element face 2\n"
    "property uchar flags\n"
    "property list uchar int vertex_indices\n"
    "property list int float extra\n"
    "element edge 1\n"
    "property int vertex1\nproperty int vertex2\n"
    "end_header\n";

std::vector<std::uint8_t> binary_square_ply(bool big_endian) {
    PlyWriter w{big_endian};
    const std::string header = std::string("ply\nformat ") + (big_endian ? "binary_big_endian" : "binary_little_endian") + " 1.0\n" + kPlyVertexHeader;
    w.out.assign(header.begin(), header.end());
    const double xy[4][2] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
    for (int i = 0; i < 4; ++i) {
        w.put(500000.0 + xy[i][0]);
        w.put(4000000.0 + xy[i][1]);
        w.put(12.5);
        w.put(0.0f);
        w.put(std::uint8_t(10 * i)), w.put(std::uint8_t(20)), w.put(std::uint8_t(30));
        w.put(float(xy[i][0])), w.put(float(xy[i][1]));
    }
    const int faces[2][3] = {{0, 1, 2}, {0, 2, 3}};
    for (const auto& f : faces) {
        w.put(std::uint8_t(7));
        w.put(std::uint8_t(3));
        for (int v : f) w.put(std::int32_t(v));
        w.put(std::int32_t(2)), w.put(1.5f), w.put(2.5f);
    }
    w.put(std::int32_t(0)), w.put(std::int32_t(1));
    return w.out;
}

const char* kAsciiSquare =
    "ply\nformat ascii 1.0\n"
    "%s"
    "500000 4000000 12.5 0 0 20 30 0 0\n"
    "500001 4000000 12.5 0 10 20 30 1 0\n"
    "500001 4000001 12.5 0 20 20 30 1 1\n"
    "500000 4000001 12.5 0 30 20 30 0 1\n"
    "7 3 0 1 2 2 1.5 2.5\n"
    "7 3 0 2 3 0\n"
    "0 1\n";

std::string ascii_square_ply() {
    char buf[2048];
    std::snprintf(buf, sizeof buf, kAsciiSquare, kPlyVertexHeader);
    return buf;
}

void expect_square(const Mesh& m) {
    expect_invariants(m);
    EXPECT_EQ(m.vertex_count(), 4u);
    EXPECT_EQ(m.triangle_count(), 2u);
    EXPECT_EQ(m.origin[0], 500000.0);
    EXPECT_EQ(m.origin[1], 4000000.0);
    const auto p = world_position(m, 2);
    EXPECT_DOUBLE_EQ(p[0], 500001.0);
    EXPECT_DOUBLE_EQ(p[1], 4000001.0);
    EXPECT_DOUBLE_EQ(p[2], 12.5);
    ASSERT_TRUE(m.has_colors());
    EXPECT_EQ(m.colors[4 * 3], 30);
    EXPECT_EQ(m.colors[4 * 3 + 2], 30);
    ASSERT_TRUE(m.has_uvs());
    EXPECT_FLOAT_EQ(m.uvs[2 * 3 + 1], 0.0f);  // t = 1 flipped
    EXPECT_FLOAT_EQ(m.uvs[2 * 1 + 1], 1.0f);
    EXPECT_EQ(m.indices, (std::vector<std::uint32_t>{0, 1, 2, 0, 2, 3}));
}

TEST_F(ReadTest, ReadPlyAscii) { expect_square(read_ply(write("a.ply", ascii_square_ply()))); }
TEST_F(ReadTest, ReadPlyBinaryLittleEndian) { expect_square(read_ply(write("le.ply", binary_square_ply(false)))); }
TEST_F(ReadTest, ReadPlyBinaryBigEndian) { expect_square(read_ply(write("be.ply", binary_square_ply(true)))); }

TEST_F(ReadTest, ReadPlyCrlfHeaderAndPolygons) {
    const Mesh m = read_ply(write("q.ply",
                                  "ply\r\nformat ascii 1.0\r\nelement vertex 5\r\nproperty float x\r\nproperty float y\r\n"
                                  "property float z\r\nelement face 1\r\nproperty list uchar uint vertex_index\r\nend_header\r\n"
                                  "0 0 0\r\n1 0 0\r\n2 1 0\r\n1 2 0\r\n0 1 0\r\n5 0 1 2 3 4\r\n"));
    expect_invariants(m);
    EXPECT_EQ(m.triangle_count(), 3u);
    EXPECT_FALSE(m.has_uvs());
    EXPECT_FALSE(m.has_colors());
}

TEST_F(ReadTest, ReadPlyMeshLabTexcoordsAndTextures) {
    write("tex0.png", "png");
    write("sub/tex1.jpg", "jpg");
    const Mesh m = read_ply(write("ml.ply",
                                  "ply\nformat ascii 1.0\ncomment TextureFile tex0.png\ncomment TextureFile sub/tex1.jpg\n"
                                  "element vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
                                  "element face 3\nproperty list uchar int vertex_indices\nproperty list uchar float texcoord\n"
                                  "property int texnumber\nend_header\n"
                                  "0 0 0\n1 0 0\n1 1 0\n0 1 0\n"
                                  "3 0 1 2 6 0 0 1 0 1 1 0\n"
                                  "3 0 2 3 6 0 0 1 1 0 1 0\n"    // 0 and 2 with the same uvs: shared
                                  "3 0 1 3 6 0.5 0.5 1 0 0 1 1\n"  // same positions, other texture: split
                                  ));
    expect_invariants(m);
    EXPECT_EQ(m.triangle_count(), 3u);
    EXPECT_EQ(m.vertex_count(), 4u + 3u);
    ASSERT_EQ(m.materials.size(), 2u);
    EXPECT_EQ(m.materials[0].texture_file, fs::absolute(dir_ / "tex0.png").lexically_normal());
    EXPECT_EQ(m.materials[1].texture_file, fs::absolute(dir_ / "sub/tex1.jpg").lexically_normal());
    EXPECT_EQ(m.triangle_material, (std::vector<std::uint32_t>{0, 0, 1}));
    EXPECT_FLOAT_EQ(m.uvs[2 * m.indices[2] + 1], 0.0f);  // t = 1 flipped
}

TEST_F(ReadTest, ReadPlyBadInput) {
    expect_input_error([&] { read_ply(dir_ / "none.ply"); }, {"none.ply", "cannot open"});
    expect_input_error([&] { read_ply(write("notply.ply", "solid x\n")); }, {"notply.ply:1:", "not a PLY"});
    auto bin = binary_square_ply(false);
    for (std::size_t cut : {bin.size() - 3, bin.size() - 30, bin.size() - 120}) {
        const std::vector<std::uint8_t> part(bin.begin(), bin.begin() + std::ptrdiff_t(cut));
        expect_input_error([&] { read_ply(write("cut.ply", part)); }, {"cut.ply", "unexpected end of file"});
    }
    expect_input_error([&] { read_ply(write("head.ply", std::vector<std::uint8_t>(bin.begin(), bin.begin() + 40))); },
                       {"head.ply", "end_header"});
    std::string lie = ascii_square_ply();
    lie.replace(lie.find("element face 2"), 14, "element face 9");
    expect_input_error([&] { read_ply(write("lie.ply", lie)); }, {"lie.ply:", "unexpected end of file (header declares 9 face"});
    std::string range = ascii_square_ply();
    range.replace(range.find("7 3 0 2 3"), 9, "7 3 0 2 9");
    expect_input_error([&] { read_ply(write("range.ply", range)); }, {"range.ply:28:", "face 1: vertex index 9 out of range (4 vertices)"});
    std::string malformed = ascii_square_ply();
    malformed.replace(malformed.find("12.5"), 4, "12,5");
    expect_input_error([&] { read_ply(write("bad.ply", malformed)); }, {"bad.ply:23:", "malformed number '12,5'"});
    std::string nan = ascii_square_ply();
    nan.replace(nan.find("12.5"), 4, "nan ");
    expect_input_error([&] { read_ply(write("nan.ply", nan)); }, {"nan.ply", "non-finite"});
    // binary NaN: the first z becomes NaN
    auto nan_bin = bin;
    const std::size_t z0 = std::string(bin.begin(), bin.end()).find("end_header\n") + 11 + 16;
    const double q = std::nan("");
    std::memcpy(&nan_bin[z0], &q, 8);
    expect_input_error([&] { read_ply(write("nanbin.ply", nan_bin)); }, {"nanbin.ply: vertex 0:", "non-finite"});
    expect_input_error([&] { read_ply(write("tex.ply", "ply\nformat ascii 1.0\ncomment TextureFile gone.png\nelement vertex 0\nend_header\n")); },
                       {"tex.ply:3:", "gone.png"});
    expect_input_error([&] { read_ply(write("cloud.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n")); },
                       {"cloud.ply", "no face element"});
    expect_input_error([&] { read_ply(write("type.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty real x\nend_header\n")); },
                       {"type.ply:4:", "unknown property type 'real'"});
}

// ---------------------------------------------------------------------------------------------
// glTF

std::string base64(const std::vector<std::uint8_t>& in) {
    static const char* t = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    std::string out;
    for (std::size_t i = 0; i < in.size(); i += 3) {
        std::uint32_t v = std::uint32_t(in[i]) << 16;
        if (i + 1 < in.size()) v |= std::uint32_t(in[i + 1]) << 8;
        if (i + 2 < in.size()) v |= in[i + 2];
        out += t[(v >> 18) & 63];
        out += t[(v >> 12) & 63];
        out += i + 1 < in.size() ? t[(v >> 6) & 63] : '=';
        out += i + 2 < in.size() ? t[v & 63] : '=';
    }
    return out;
}

template <class T>
void append(std::vector<std::uint8_t>& b, const std::vector<T>& v) {
    const auto* p = reinterpret_cast<const std::uint8_t*>(v.data());
    b.insert(b.end(), p, p + v.size() * sizeof(T));
    while (b.size() % 4) b.push_back(0);
}

// A glTF with one quad (two triangles) of positions, uvs, colours and indices in one buffer.
struct GltfQuad {
    std::vector<std::uint8_t> bin;
    nlohmann::json j;
    GltfQuad() {
        const std::vector<float> pos = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0};
        const std::vector<float> uv = {0, 0, 1, 0, 1, 1, 0, 1};
        const std::vector<std::uint8_t> col = {255, 0, 0, 255, 0, 255, 0, 255, 0, 0, 255, 255, 188, 188, 188, 128};
        const std::vector<std::uint16_t> idx = {0, 1, 2, 0, 2, 3};
        append(bin, pos);
        append(bin, uv);
        append(bin, col);
        append(bin, idx);
        j = {
            {"asset", {{"version", "2.0"}}},
            {"scene", 0},
            {"scenes", {{{"nodes", {0}}}}},
            {"nodes", {{{"children", {1}}, {"translation", {10.0, 20.0, 30.0}}}, {{"mesh", 0}, {"scale", {2.0, 2.0, 2.0}}}}},
            {"meshes", {{{"primitives", {{{"attributes", {{"POSITION", 0}, {"TEXCOORD_0", 1}, {"COLOR_0", 2}}}, {"indices", 3}, {"material", 0}}}}}}},
            {"materials", {{{"name", "painted"}, {"pbrMetallicRoughness", {{"baseColorFactor", {0.5, 0.6, 0.7, 1.0}}}}}}},
            {"accessors",
             {{{"bufferView", 0}, {"componentType", 5126}, {"count", 4}, {"type", "VEC3"}, {"min", {0, 0, 0}}, {"max", {1, 1, 0}}},
              {{"bufferView", 1}, {"componentType", 5126}, {"count", 4}, {"type", "VEC2"}},
              {{"bufferView", 2}, {"componentType", 5121}, {"normalized", true}, {"count", 4}, {"type", "VEC4"}},
              {{"bufferView", 3}, {"componentType", 5123}, {"count", 6}, {"type", "SCALAR"}}}},
            {"bufferViews",
             {{{"buffer", 0}, {"byteOffset", 0}, {"byteLength", 48}},
              {{"buffer", 0}, {"byteOffset", 48}, {"byteLength", 32}},
              {{"buffer", 0}, {"byteOffset", 80}, {"byteLength", 16}},
              {{"buffer", 0}, {"byteOffset", 96}, {"byteLength", 12}}}},
            {"buffers", {{{"byteLength", 108}}}},
        };
    }
    void add_image(const nlohmann::json& image) {
        // json::array: a braced single element is the element itself under clang, an array under g++.
        j["images"] = nlohmann::json::array({image});
        j["textures"] = nlohmann::json::array({nlohmann::json{{"source", 0}}});
        j["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"] = {{"index", 0}};
    }
    std::vector<std::uint8_t> glb() const {
        std::string js = j.dump();
        while (js.size() % 4) js.push_back(' ');
        std::vector<std::uint8_t> out;
        auto u32 = [&](std::uint32_t v) { out.insert(out.end(), reinterpret_cast<std::uint8_t*>(&v), reinterpret_cast<std::uint8_t*>(&v) + 4); };
        out.insert(out.end(), {'g', 'l', 'T', 'F'});
        u32(2);
        u32(std::uint32_t(12 + 8 + js.size() + 8 + bin.size()));
        u32(std::uint32_t(js.size()));
        out.insert(out.end(), {'J', 'S', 'O', 'N'});
        out.insert(out.end(), js.begin(), js.end());
        u32(std::uint32_t(bin.size()));
        out.insert(out.end(), {'B', 'I', 'N', 0});
        out.insert(out.end(), bin.begin(), bin.end());
        return out;
    }
};

TEST_F(ReadTest, ReadGltfYUpTransformAndMaterial) {
    GltfQuad q;
    write("quad.bin", q.bin);
    q.j["buffers"][0]["uri"] = "quad.bin";
    write("tex/my image.jpg", "jpeg");
    q.add_image({{"uri", "tex/my%20image.jpg"}});
    const Mesh m = read_gltf(write("quad.gltf", q.j.dump()));
    expect_invariants(m);
    EXPECT_EQ(m.vertex_count(), 4u);
    EXPECT_EQ(m.triangle_count(), 2u);
    // glTF (1,1,0) scaled by 2, translated by (10,20,30) = (12,22,30) y-up = (12,-30,22) z-up
    const auto p = world_position(m, 2);
    EXPECT_DOUBLE_EQ(p[0], 12.0);
    EXPECT_DOUBLE_EQ(p[1], -30.0);
    EXPECT_DOUBLE_EQ(p[2], 22.0);
    ASSERT_TRUE(m.has_uvs());
    EXPECT_FLOAT_EQ(m.uvs[5], 1.0f);  // glTF uvs are kept as they are
    ASSERT_TRUE(m.has_colors());
    EXPECT_EQ(m.colors[0], 255);
    EXPECT_EQ(m.colors[12], 223);  // linear 188/255 -> sRGB
    EXPECT_EQ(m.colors[15], 128);
    ASSERT_EQ(m.materials.size(), 1u);
    EXPECT_EQ(m.materials[0].name, "painted");
    EXPECT_FLOAT_EQ(m.materials[0].color[1], 0.6f);
    EXPECT_EQ(m.materials[0].texture_file, fs::absolute(dir_ / "tex/my image.jpg").lexically_normal());
}

TEST_F(ReadTest, ReadGltfEmbeddedImagesAndGlb) {
    GltfQuad q;
    const std::vector<std::uint8_t> jpeg = {0xFF, 0xD8, 0xFF, 0xE0, 1, 2, 3, 4, 0xFF, 0xD9};
    {  // data URIs for buffer and image
        GltfQuad d = q;
        d.j["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64(d.bin);
        d.add_image({{"uri", "data:image/jpeg;base64," + base64(jpeg)}, {"mimeType", "image/jpeg"}});
        const Mesh m = read_gltf(write("data.gltf", d.j.dump()));
        ASSERT_EQ(m.materials.size(), 1u);
        EXPECT_TRUE(m.materials[0].texture_file.empty());
        EXPECT_EQ(m.materials[0].texture_bytes, jpeg);
    }
    {  // glb with the image in a bufferView
        GltfQuad g = q;
        const std::size_t at = g.bin.size();
        append(g.bin, jpeg);
        g.j["buffers"][0]["byteLength"] = g.bin.size();
        g.j["bufferViews"].push_back({{"buffer", 0}, {"byteOffset", at}, {"byteLength", jpeg.size()}});
        g.add_image({{"bufferView", 4}, {"mimeType", "image/jpeg"}});
        const auto glb = g.glb();
        const Mesh m = read_mesh(write("quad.GLB", glb));
        expect_invariants(m);
        EXPECT_EQ(m.triangle_count(), 2u);
        EXPECT_EQ(m.materials[0].texture_bytes, jpeg);
        for (std::size_t cut : {glb.size() - 20, glb.size() / 2, std::size_t(30), std::size_t(8)})
            expect_input_error([&] { read_gltf(write("cut.glb", std::vector<std::uint8_t>(glb.begin(), glb.begin() + std::ptrdiff_t(cut)))); },
                               {"cut.glb"});
    }
}

TEST_F(ReadTest, ReadGltfStripsFansAndNonIndexed) {
    GltfQuad q;
    q.j["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64(q.bin);
    q.j["nodes"] = {{{"mesh", 0}}};
    auto& prim = q.j["meshes"][0]["primitives"][0];
    prim.erase("indices");
    prim["mode"] = 6;  // fan over 0,1,2,3
    Mesh m = read_gltf(write("fan.gltf", q.j.dump()));
    EXPECT_EQ(m.triangle_count(), 2u);
    EXPECT_NEAR(total_area(m), 1.0, 1e-6);
    prim["mode"] = 5;  // strip 0,1,2,3: (0,1,2) (2,1,3)
    m = read_gltf(write("strip.gltf", q.j.dump()));
    EXPECT_EQ(m.triangle_count(), 2u);
    prim["mode"] = 1;
    expect_input_error([&] { read_gltf(write("lines.gltf", q.j.dump())); }, {"lines.gltf", "mesh 0 primitive 0", "not a surface"});
}

TEST_F(ReadTest, ReadGltfDraco) {
    // A 10 x 10 grid encoded with draco, stored as KHR_draco_mesh_compression.
    const int n = 10, faces = 2 * (n - 1) * (n - 1);
    draco::TriangleSoupMeshBuilder builder;
    builder.Start(faces);
    const int pos = builder.AddAttribute(draco::GeometryAttribute::POSITION, 3, draco::DT_FLOAT32);
    const int tex = builder.AddAttribute(draco::GeometryAttribute::TEX_COORD, 2, draco::DT_FLOAT32);
    int f = 0;
    auto P = [&](int x, int y) { return std::array<float, 3>{float(x), float((x + y) % 3), float(y)}; };
    auto T = [&](int x, int y) { return std::array<float, 2>{x / float(n - 1), y / float(n - 1)}; };
    for (int y = 0; y + 1 < n; ++y)
        for (int x = 0; x + 1 < n; ++x)
            for (const auto& tri : {std::array<std::array<int, 2>, 3>{{{x, y}, {x + 1, y}, {x + 1, y + 1}}},
                                    std::array<std::array<int, 2>, 3>{{{x, y}, {x + 1, y + 1}, {x, y + 1}}}}) {
                const auto p0 = P(tri[0][0], tri[0][1]), p1 = P(tri[1][0], tri[1][1]), p2 = P(tri[2][0], tri[2][1]);
                const auto t0 = T(tri[0][0], tri[0][1]), t1 = T(tri[1][0], tri[1][1]), t2 = T(tri[2][0], tri[2][1]);
                builder.SetAttributeValuesForFace(pos, draco::FaceIndex(f), p0.data(), p1.data(), p2.data());
                builder.SetAttributeValuesForFace(tex, draco::FaceIndex(f), t0.data(), t1.data(), t2.data());
                ++f;
            }
    const auto dmesh = builder.Finalize();
    ASSERT_TRUE(dmesh);
    draco::Encoder encoder;
    encoder.SetAttributeQuantization(draco::GeometryAttribute::POSITION, 16);
    encoder.SetAttributeQuantization(draco::GeometryAttribute::TEX_COORD, 14);
    draco::EncoderBuffer encoded;
    ASSERT_TRUE(encoder.EncodeMeshToBuffer(*dmesh, &encoded).ok());
    std::vector<std::uint8_t> bin(encoded.data(), encoded.data() + encoded.size());
    while (bin.size() % 4) bin.push_back(0);

    nlohmann::json j = {
        {"asset", {{"version", "2.0"}}},
        {"extensionsUsed", {"KHR_draco_mesh_compression"}},
        {"extensionsRequired", {"KHR_draco_mesh_compression"}},
        {"scenes", {{{"nodes", {0}}}}},
        {"nodes", {{{"mesh", 0}}}},
        {"meshes",
         {{{"primitives",
            {{{"attributes", {{"POSITION", 0}, {"TEXCOORD_0", 1}}},
              {"indices", 2},
              {"extensions",
               {{"KHR_draco_mesh_compression",
                 {{"bufferView", 0},
                  {"attributes", {{"POSITION", dmesh->attribute(pos)->unique_id()}, {"TEXCOORD_0", dmesh->attribute(tex)->unique_id()}}}}}}}}}}}}},
        {"accessors",
         {{{"componentType", 5126}, {"count", dmesh->num_points()}, {"type", "VEC3"}, {"min", {0, 0, 0}}, {"max", {n - 1, 2, n - 1}}},
          {{"componentType", 5126}, {"count", dmesh->num_points()}, {"type", "VEC2"}},
          {{"componentType", 5125}, {"count", 3 * faces}, {"type", "SCALAR"}}}},
        {"bufferViews", {{{"buffer", 0}, {"byteOffset", 0}, {"byteLength", encoded.size()}}}},
        {"buffers", {{{"byteLength", bin.size()}, {"uri", "data:application/octet-stream;base64," + base64(bin)}}}},
    };
    const Mesh m = read_gltf(write("draco.gltf", j.dump()));
    expect_invariants(m);
    EXPECT_EQ(m.triangle_count(), std::size_t(faces));
    EXPECT_EQ(m.vertex_count(), dmesh->num_points());
    ASSERT_TRUE(m.has_uvs());
    EXPECT_NEAR(total_area(m), [&] {  // same area as the source grid, up to quantization
        Mesh src;
        for (int y = 0; y + 1 < n; ++y)
            for (int x = 0; x + 1 < n; ++x) {
                for (auto [a, b] : {std::pair{x, y}, {x + 1, y}, {x + 1, y + 1}, {x, y + 1}}) {
                    const auto p = P(a, b);
                    src.positions.insert(src.positions.end(), p.begin(), p.end());
                }
                const auto base = std::uint32_t(src.vertex_count() - 4);
                src.indices.insert(src.indices.end(), {base, base + 1, base + 2, base, base + 2, base + 3});
            }
        return total_area(src);
    }(), 1e-2);
    // glTF y-up to z-up: the grid's y (0..2) becomes z, its z (0..9) becomes -y.
    float min_y = 1e9f, max_z = -1e9f;
    for (std::size_t v = 0; v < m.vertex_count(); ++v) {
        min_y = std::min<float>(min_y, float(world_position(m, v)[1]));
        max_z = std::max<float>(max_z, float(world_position(m, v)[2]));
    }
    EXPECT_NEAR(min_y, -(n - 1), 1e-3);
    EXPECT_NEAR(max_z, 2.0, 1e-3);

    bin[bin.size() / 2] ^= 0xFF;  // corrupt the Draco data: an error, never a crash
    bin.resize(bin.size() / 2);
    j["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64(bin);
    j["buffers"][0]["byteLength"] = bin.size();
    expect_input_error([&] { read_gltf(write("broken.gltf", j.dump())); }, {"broken.gltf", "Draco"});
}

TEST_F(ReadTest, ReadGltfBadInput) {
    expect_input_error([&] { read_gltf(dir_ / "none.gltf"); }, {"none.gltf", "cannot open"});
    expect_input_error([&] { read_gltf(write("junk.gltf", "{ not json")); }, {"junk.gltf", "cannot parse"});
    GltfQuad q;
    q.j["buffers"][0]["uri"] = "missing.bin";
    expect_input_error([&] { read_gltf(write("nobin.gltf", q.j.dump())); }, {"nobin.gltf", "buffer 0: 'missing.bin' not found"});
    q.j["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64(q.bin);
    GltfQuad bad = q;
    bad.j["accessors"][3]["count"] = 600;
    expect_input_error([&] { read_gltf(write("count.gltf", bad.j.dump())); }, {"count.gltf", "accessor 3"});
    bad = q;
    {
        auto bin = q.bin;
        const std::uint16_t big = 70;
        std::memcpy(&bin[96 + 2], &big, 2);
        bad.j["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64(bin);
    }
    expect_input_error([&] { read_gltf(write("index.gltf", bad.j.dump())); }, {"index.gltf", "mesh 0 primitive 0: index 70 out of range (4 vertices)"});
    bad = q;
    {
        auto bin = q.bin;
        const float inf = INFINITY;
        std::memcpy(&bin[4], &inf, 4);
        bad.j["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64(bin);
    }
    expect_input_error([&] { read_gltf(write("inf.gltf", bad.j.dump())); }, {"inf.gltf", "non-finite"});
    bad = q;
    bad.add_image({{"uri", "gone.jpg"}});
    expect_input_error([&] { read_gltf(write("img.gltf", bad.j.dump())); }, {"img.gltf", "gone.jpg", "not found"});
}

TEST_F(ReadTest, ReadGltfBaliMaskScan) {
    const fs::path scan = "/work/shared/data/bali-mask/mask-gltf-2.0-binary-valid.gltf";
    if (!fs::exists(scan)) GTEST_SKIP() << "real scan not present at " << scan << "; skipping";
    const auto t0 = std::chrono::steady_clock::now();
    const Mesh m = read_mesh(scan);
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::printf("[ speed    ] bali mask: %zu triangles, %zu vertices in %.3f s\n", m.triangle_count(), m.vertex_count(), s);
    expect_invariants(m);
    EXPECT_EQ(m.triangle_count(), 100000u);
    EXPECT_EQ(m.vertex_count(), 62383u);
    ASSERT_TRUE(m.has_uvs());
    ASSERT_EQ(m.materials.size(), 1u);
    ASSERT_TRUE(m.materials[0].has_texture());
    EXPECT_EQ(m.materials[0].texture_file, scan.parent_path() / "Image_0.jpg");
    EXPECT_TRUE(fs::exists(m.materials[0].texture_file));
    // accessor bounds, y-up: x in [-0.116, 0.105], y in [-0.132, 0.093], z in [0.032, 0.160]
    double lo[3] = {1e9, 1e9, 1e9}, hi[3] = {-1e9, -1e9, -1e9};
    for (std::size_t v = 0; v < m.vertex_count(); ++v) {
        const auto p = world_position(m, v);
        for (int k = 0; k < 3; ++k) lo[k] = std::min(lo[k], p[k]), hi[k] = std::max(hi[k], p[k]);
    }
    EXPECT_NEAR(lo[0], -0.11596, 1e-4);
    EXPECT_NEAR(hi[0], 0.10536, 1e-4);
    EXPECT_NEAR(lo[1], -0.15964, 1e-4);  // -z_max
    EXPECT_NEAR(hi[1], -0.03224, 1e-4);  // -z_min
    EXPECT_NEAR(lo[2], -0.13214, 1e-4);  // y_min
    EXPECT_NEAR(hi[2], 0.09284, 1e-4);
    for (float uv : m.uvs) ASSERT_TRUE(uv >= -0.01f && uv <= 1.01f);
}

// Tiny files that claim huge work: each is refused in well under a second, naming what lies.
double seconds_of(const std::function<void()>& fn) {
    const auto start = std::chrono::steady_clock::now();
    fn();
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

TEST_F(ReadTest, ReadPlyCountsAreBoundedByTheFileSize) {
    const std::string square = ascii_square_ply();
    std::string junk = square;
    junk.insert(junk.find("element vertex"), "element junk 18446744073709551615\n");
    EXPECT_LT(seconds_of([&] { expect_input_error([&] { read_ply(write("junk.ply", junk)); }, {"junk.ply:", "element junk declares 18446744073709551615 records but no properties"}); }), 1.0);
    // Counts beyond what the bytes after the header can hold, ASCII and binary.
    std::string faces = square;
    faces.replace(faces.find("element face 2"), 14, "element face 4000000000");
    EXPECT_LT(seconds_of([&] { expect_input_error([&] { read_ply(write("faces.ply", faces)); }, {"faces.ply:", "header declares 4000000000 face elements"}); }), 1.0);
    auto bin = binary_square_ply(false);
    std::string text(bin.begin(), bin.end());
    text.replace(text.find("element vertex 4"), 16, "element vertex 4000000000");
    text.insert(text.find("element vertex"), "element skip 18000000000000000000\nproperty double w\n");
    EXPECT_LT(seconds_of([&] { expect_input_error([&] { read_ply(write("big.ply", text)); }, {"big.ply:", "header declares 18000000000000000000 skip elements of at least 8 bytes"}); }), 1.0);
}

TEST_F(ReadTest, ReadGltfNodesMustFormTrees) {
    // Each node lists the next one twice, 40 levels deep: walked as a tree that is 2^40 visits.
    GltfQuad q;
    q.j["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64(q.bin);
    GltfQuad twice = q;
    twice.j["nodes"] = nlohmann::json::array();
    for (int i = 0; i < 40; ++i) twice.j["nodes"].push_back({{"children", {i + 1, i + 1}}});
    twice.j["nodes"].push_back({{"mesh", 0}});
    EXPECT_LT(seconds_of([&] { expect_input_error([&] { read_gltf(write("twice.gltf", twice.j.dump())); }, {"twice.gltf", "node 1 is a child of node 0 and again of node 0", "trees"}); }), 1.0);
    expect_input_error([&] { gltf_triangle_count(write("twice.gltf", twice.j.dump())); }, {"twice.gltf", "node 1"});
    GltfQuad shared = q;  // a DAG: two parents of one node
    shared.j["nodes"] = {{{"children", {1, 2}}}, {{"children", {2}}}, {{"mesh", 0}}};
    expect_input_error([&] { read_gltf(write("dag.gltf", shared.j.dump())); }, {"dag.gltf", "node 2 is a child of node 0 and again of node 1"});
    GltfQuad cycle = q;  // 1 -> 2 -> 1, reached from the root 0
    cycle.j["nodes"] = {{{"children", {1}}}, {{"children", {2}}, {"mesh", 0}}, {{"children", {1}}}};
    expect_input_error([&] { read_gltf(write("cycle.gltf", cycle.j.dump())); }, {"cycle.gltf", "node 1 is a child of node 0 and again of node 2"});
    GltfQuad self = q;
    self.j["nodes"] = {{{"children", {0}}, {"mesh", 0}}};
    expect_input_error([&] { read_gltf(write("self.gltf", self.j.dump())); }, {"self.gltf", "node 0 is a child of node 0"});
    GltfQuad inner_root = q;  // the scene lists a child as a root: it would be walked twice
    inner_root.j["scenes"][0]["nodes"] = {0, 1};
    expect_input_error([&] { read_gltf(write("root.gltf", inner_root.j.dump())); }, {"root.gltf", "scene 0: node 1 is not a root"});
    GltfQuad listed = q;
    listed.j["scenes"][0]["nodes"] = {0, 0};
    expect_input_error([&] { read_gltf(write("listed.gltf", listed.j.dump())); }, {"listed.gltf", "lists node 0 twice"});
    // Instances are bounded: 2^16 nodes under one root, each instancing a mesh of 2^16 triangles
    // (one accessor of 3 * 2^16 indices, never read) make 2^32 and more.
    GltfQuad many = q;
    many.j["accessors"][3]["count"] = 3 << 16;
    many.j["nodes"] = {{{"children", nlohmann::json::array()}}};
    for (int i = 1; i <= (1 << 16) + 1; ++i) {
        many.j["nodes"][0]["children"].push_back(i);
        many.j["nodes"].push_back({{"mesh", 0}});
    }
    expect_input_error([&] { read_gltf(write("many.gltf", many.j.dump())); }, {"many.gltf", "more than 2^32 triangles"});
}

TEST_F(ReadTest, ReadTexturesMustBeRegularFiles) {
    // A device never ends (/dev/zero) or is not an image at all: refused where it is named.
    write("dev.mtl", "newmtl m\nmap_Kd /dev/zero\n");
    expect_input_error([&] { read_obj(write("dev.obj", "mtllib dev.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl m\nf 1 2 3\n")); },
                       {"dev.mtl:2:", "texture '/dev/zero' not a regular file"});
    write("fifo.mtl", "newmtl m\nmap_Kd /dev/urandom\n");
    expect_input_error([&] { read_obj(write("fifo.obj", "mtllib fifo.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl m\nf 1 2 3\n")); },
                       {"fifo.mtl:2:", "/dev/urandom", "not a regular file"});
    expect_input_error([&] { read_obj(write("lib.obj", "mtllib /dev/zero\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")); },
                       {"/dev/zero", "not a regular file"});
    std::string ply = ascii_square_ply();
    ply.insert(ply.find("element vertex"), "comment TextureFile /dev/zero\n");
    expect_input_error([&] { read_ply(write("dev.ply", ply)); }, {"dev.ply:", "/dev/zero", "not a regular file"});
    GltfQuad q;
    q.j["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64(q.bin);
    q.add_image({{"uri", "/dev/zero"}});
    expect_input_error([&] { read_gltf(write("dev.gltf", q.j.dump())); }, {"dev.gltf", "image 0", "not a regular file"});
    fs::create_directories(dir_ / "folder.jpg");
    q.j["images"][0]["uri"] = "folder.jpg";
    expect_input_error([&] { read_gltf(write("dir.gltf", q.j.dump())); }, {"dir.gltf", "folder.jpg", "not a regular file"});
}

TEST_F(ReadTest, ReadCoordinatesBeyondAnyFrameAreInputErrors) {
    expect_input_error([&] { read_obj(write("huge.obj", "v 0 0 0\nv 1e300 0 0\nv 0 1 0\nf 1 2 3\n")); },
                       {"huge.obj:2:", "coordinate 1e+300 is beyond ±1e10"});
    expect_input_error([&] { read_obj(write("far.obj", "v 0 0 0\nv 1 0 0\nv 0 -2e10 0\nf 1 2 3\n")); }, {"far.obj:3:", "-2e+10"});
    EXPECT_EQ(read_obj(write("ecef.obj", "v 6378137000 0 0\nv 6378137001 0 0\nv 6378137000 1 0\nf 1 2 3\n")).triangle_count(), 1u);
    std::string ply = ascii_square_ply();
    ply.replace(ply.find("12.5"), 4, "3e38");
    expect_input_error([&] { read_ply(write("huge.ply", ply)); }, {"huge.ply:", "coordinate 3e+38 is beyond"});
    // glTF: float positions, the node transforms (doubles) take them out of range.
    GltfQuad q;
    q.j["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64(q.bin);
    q.j["nodes"][1]["scale"] = {1e300, 1e300, 1e300};
    expect_input_error([&] { read_gltf(write("huge.gltf", q.j.dump())); }, {"huge.gltf", "mesh 0 primitive 0: vertex 1", "beyond ±1e10"});
}

TEST_F(ReadTest, ReadObjWarnsOfUndefinedMaterialsAndLibrariesWithoutMaterials) {
    std::vector<std::string> warnings;
    const auto previous = set_warning_sink([&](const std::string& w) { warnings.push_back(w); });
    write("plain.mtl", "newmtl red\nKd 1 0 0\n");
    write("notes.txt", "root:x:0:0:root:/root:/bin/bash\n");
    const Mesh m = read_obj(write("odd.obj", "mtllib plain.mtl\nmtllib notes.txt\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl nosuch\nf 1 2 3\nusemtl nosuch\nf 1 2 3\nusemtl red\nf 1 2 3\n"));
    set_warning_sink(previous);
    EXPECT_EQ(m.triangle_count(), 3u);
    ASSERT_EQ(warnings.size(), 2u) << (warnings.empty() ? "" : warnings[0]);
    EXPECT_NE(warnings[0].find("notes.txt: no 'newmtl' in it"), std::string::npos) << warnings[0];
    EXPECT_NE(warnings[1].find("odd.obj:6: usemtl 'nosuch': no such material"), std::string::npos) << warnings[1];
}

TEST(DropDegenerateTriangles, RemovesFacesWithCoincidentCornersOnly) {
    Mesh m;
    m.positions = {0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 0, 2, 0, 0};  // vertex 3 at vertex 0's position; 4 collinear
    m.indices = {0, 1, 2, 0, 0, 1, 3, 1, 0, 0, 1, 4, 2, 1, 0};
    m.triangle_material = {0, 1, 2, 3, 4};
    m.materials.resize(5);
    EXPECT_EQ(drop_degenerate_triangles(m), 2u);  // the repeated index and the coincident position
    EXPECT_EQ(m.indices, (std::vector<std::uint32_t>{0, 1, 2, 0, 1, 4, 2, 1, 0}));  // collinear, area 0, but no corners at one point
    EXPECT_EQ(m.triangle_material, (std::vector<std::uint32_t>{0, 3, 4}));
}

TEST_F(ReadTest, ReadTruncatedAtEveryByte) {
    // Binary PLY and glb cut at every length: always an InputError, never a crash or partial mesh.
    const auto ply = binary_square_ply(true);
    GltfQuad q;
    const auto glb = q.glb();
    for (const auto& [name, bytes] : {std::pair{std::string("cut.ply"), ply}, std::pair{std::string("cut.glb"), glb}}) {
        std::size_t errors = 0;
        for (std::size_t n = 0; n < bytes.size(); ++n) {
            const auto p = write(name, std::vector<std::uint8_t>(bytes.begin(), bytes.begin() + std::ptrdiff_t(n)));
            try {
                read_mesh(p);
                ADD_FAILURE() << name << " cut to " << n << " of " << bytes.size() << " bytes was read";
            } catch (const InputError&) {
                ++errors;
            }
        }
        EXPECT_EQ(errors, bytes.size()) << name;
    }
}

// ---------------------------------------------------------------------------------------------
// read_mesh and append_mesh

TEST_F(ReadTest, ReadMeshDispatch) {
    const auto obj = write("UPPER.OBJ", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
    EXPECT_EQ(read_mesh(obj).triangle_count(), 1u);
    const auto ply = write("x.Ply", ascii_square_ply());
    EXPECT_EQ(read_mesh(ply).triangle_count(), 2u);
    expect_input_error([&] { read_mesh(write("x.stl", "solid")); }, {"x.stl", "unknown mesh format '.stl'"});
}

TEST_F(ReadTest, ReadMeshAppend) {
    const Mesh a = read_obj(write("a.obj", "v 500000 4000000 10\nv 500001 4000000 10\nv 500000 4000001 10\nvt 0 0\nf 1/1 2/1 3/1\n"));
    const Mesh b = read_ply(write("b.ply", ascii_square_ply()));
    Mesh all;
    append_mesh(all, a);
    EXPECT_EQ(all.origin, a.origin);
    append_mesh(all, b);
    expect_invariants(all);
    EXPECT_EQ(all.vertex_count(), 3u + 4u);
    EXPECT_EQ(all.triangle_count(), 1u + 2u);
    EXPECT_EQ(all.materials.size(), 2u);
    EXPECT_EQ(all.triangle_material, (std::vector<std::uint32_t>{0, 1, 1}));
    EXPECT_EQ(all.indices[3], 3u);
    const auto p = world_position(all, 3 + 2);
    EXPECT_DOUBLE_EQ(p[0], 500001.0);
    EXPECT_DOUBLE_EQ(p[1], 4000001.0);
    EXPECT_DOUBLE_EQ(p[2], 12.5);
    ASSERT_TRUE(all.has_colors());  // a had none: white
    EXPECT_EQ(all.colors[0], 255);
    EXPECT_EQ(all.colors[4 * 6], 30);
    EXPECT_TRUE(all.has_uvs());
}

}  // namespace
