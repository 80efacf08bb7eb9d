// Streaming OBJ and PLY: the chunks together are the file read whole; the OBJ parsed in pieces on
// several threads reads as the same mesh whatever the pieces' boundaries cut; a PLY of the same
// mesh builds out of core into the same tileset as the OBJ.
#include "tessera/builder/cave_generator.hpp"
#include "tessera/builder/pipeline.hpp"
#include "tessera/readers.hpp"

#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <unistd.h>

#include <bit>
#include <charconv>
#include <cstring>
#include <fstream>
#include <map>
#include <sstream>

#include "test_files.hpp"

namespace {

namespace fs = std::filesystem;

// Every triangle of `a` is the same triangle of `b` (positions, uvs, colours, material), and the
// vertices are numbered alike.
void expect_same_mesh(const tessera::Mesh& a, const tessera::Mesh& b) {
    EXPECT_EQ(a.origin, b.origin);
    EXPECT_EQ(a.positions, b.positions);
    EXPECT_EQ(a.uvs, b.uvs);
    EXPECT_EQ(a.colors, b.colors);
    EXPECT_EQ(a.indices, b.indices);
    EXPECT_EQ(a.triangle_material, b.triangle_material);
    ASSERT_EQ(a.materials.size(), b.materials.size());
    for (std::size_t m = 0; m < a.materials.size(); ++m) {
        EXPECT_EQ(a.materials[m].name, b.materials[m].name);
        EXPECT_EQ(a.materials[m].texture_file, b.materials[m].texture_file);
    }
}

// A generated cave in a fresh folder of its own (cave.obj, its .mtl and atlases).
fs::path generated_cave(const std::string& name, std::uint64_t triangles, int atlases, int texture_size) {
    const fs::path dir = tessera::test::fresh_dir("readers-stream", name);
    tessera::CaveOptions o;
    o.triangles = triangles;
    o.atlases = atlases;
    o.texture_size = texture_size;
    tessera::generate_cave(o, dir);
    return dir;
}

// The chunks of a streaming reader, put back together: equals the whole-file read triangle by
// triangle (positions, uvs, colours and material of every corner).
void expect_chunks_are_whole(const tessera::Mesh& whole, std::size_t max_triangles,
                             const std::function<void(const std::function<void(tessera::Mesh&)>&)>& read, std::size_t min_chunks) {
    std::size_t chunks = 0, triangles = 0;
    std::vector<tessera::Material> materials;
    read([&](tessera::Mesh& chunk) {
        ++chunks;
        EXPECT_LE(chunk.triangle_count(), max_triangles + 1) << "cut after the face that reaches the limit";
        EXPECT_GT(chunk.triangle_count(), 0u);
        EXPECT_EQ(chunk.has_uvs(), whole.has_uvs());
        EXPECT_EQ(chunk.has_colors(), whole.has_colors());
        EXPECT_EQ(chunk.origin, whole.origin);
        EXPECT_EQ(chunk.uvs.size(), chunk.has_uvs() ? 2 * chunk.vertex_count() : 0);
        EXPECT_GE(chunk.materials.size(), materials.size()) << "materials are only added";
        materials = chunk.materials;
        for (std::size_t t = 0; t < chunk.triangle_count(); ++t, ++triangles) {
            ASSERT_LT(triangles, whole.triangle_count());
            EXPECT_EQ(chunk.triangle_material[t], whole.triangle_material[triangles]);
            for (int c = 0; c < 3; ++c) {
                const std::uint32_t a = chunk.indices[3 * t + std::size_t(c)], b = whole.indices[3 * triangles + std::size_t(c)];
                ASSERT_LT(a, chunk.vertex_count());
                for (int k = 0; k < 3; ++k)
                    ASSERT_EQ(chunk.positions[3 * std::size_t(a) + std::size_t(k)], whole.positions[3 * std::size_t(b) + std::size_t(k)]);
                for (int k = 0; k < 2 && chunk.has_uvs(); ++k)
                    ASSERT_EQ(chunk.uvs[2 * std::size_t(a) + std::size_t(k)], whole.uvs[2 * std::size_t(b) + std::size_t(k)]);
                for (int k = 0; k < 4 && chunk.has_colors(); ++k)
                    ASSERT_EQ(chunk.colors[4 * std::size_t(a) + std::size_t(k)], whole.colors[4 * std::size_t(b) + std::size_t(k)]);
            }
        }
    });
    EXPECT_EQ(triangles, whole.triangle_count());
    EXPECT_GE(chunks, min_chunks);
    ASSERT_EQ(materials.size(), whole.materials.size());
    for (std::size_t m = 0; m < materials.size(); ++m) EXPECT_EQ(materials[m].texture_file, whole.materials[m].texture_file);
}

TEST(ReadObjChunks, ChunksTogetherAreTheWholeFile) {
    const fs::path dir = generated_cave("obj", 20000, 3, 64);
    const tessera::Mesh whole = tessera::read_obj(dir / "cave.obj");

    expect_chunks_are_whole(whole, 3000, [&](const auto& chunk) { tessera::read_obj_chunks(dir / "cave.obj", 3000, chunk); }, 6);

    // Errors are the reader's: file and line.
    std::ofstream(dir / "bad.obj") << "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 9\n";
    try {
        tessera::read_obj_chunks(dir / "bad.obj", 1, [](tessera::Mesh&) {});
        ADD_FAILURE() << "expected an InputError";
    } catch (const tessera::InputError& e) {
        EXPECT_NE(std::string(e.what()).find("bad.obj:5"), std::string::npos) << e.what();
    }
    fs::remove_all(dir.parent_path());
}

// An OBJ of a grid of `columns` × `rows` quads (two triangles each, one `vt` per `v`), larger
// than one parse piece (4 MB): faces written after their row's vertices, every other row with
// relative (negative) indices, every third face line continued with '\', a usemtl per row and
// vertex colours from row 5 on. The plain variant writes the same mesh with absolute indices on
// single lines.
std::string grid_obj(int columns, int rows, bool plain) {
    std::string s = "# grid\nmtllib grid.mtl\n";
    char line[160];
    std::size_t face = 0;
    for (int r = 0; r <= rows; ++r) {
        for (int c = 0; c <= columns; ++c) {
            if (r >= 5)
                std::snprintf(line, sizeof line, "v %.4f %.4f %.4f %.3f %.3f %.3f\n", 1000.0 + 0.01 * c, 2000.0 + 0.01 * r,
                              0.001 * ((c * 7 + r * 3) % 11), (c % 5) / 4.0, (r % 3) / 2.0, 0.5);
            else
                std::snprintf(line, sizeof line, "v %.4f %.4f %.4f\n", 1000.0 + 0.01 * c, 2000.0 + 0.01 * r, 0.001 * ((c * 7 + r * 3) % 11));
            s += line;
            std::snprintf(line, sizeof line, "vt %.5f %.5f\n", double(c) / columns, double(r) / rows);
            s += line;
        }
        if (r == 0) continue;
        s += r % 2 ? "usemtl a\n" : "usemtl b\n";
        const long long count = (long long)(r + 1) * (columns + 1);  // vertices so far
        for (int c = 0; c < columns; ++c) {
            const long long v00 = (long long)(r - 1) * (columns + 1) + c + 1, v01 = v00 + 1, v10 = v00 + columns + 1, v11 = v10 + 1;
            for (const auto& tri : {std::array<long long, 3>{v00, v01, v11}, std::array<long long, 3>{v00, v11, v10}}) {
                const bool relative = !plain && r % 2 == 0;
                const bool continued = !plain && ++face % 3 == 0;
                s += "f";
                for (int k = 0; k < 3; ++k) {
                    const long long i = relative ? tri[std::size_t(k)] - count - 1 : tri[std::size_t(k)];
                    std::snprintf(line, sizeof line, " %lld/%lld", i, i);
                    s += line;
                    if (continued && k == 1) s += " \\\n ";
                }
                s += "\n";
            }
        }
    }
    return s;
}

TEST(ReadObjPieces, RelativeIndicesContinuedLinesAndColoursAcrossPieces) {
    const fs::path dir = tessera::test::fresh_dir("readers-stream", "pieces");
    std::ofstream(dir / "grid.mtl") << "newmtl a\nKd 1 0 0\nnewmtl b\nKd 0 1 0\n";
    const int columns = 400, rows = 260;  // 208,000 triangles, ~12 MB: three pieces and more
    std::ofstream(dir / "grid.obj") << grid_obj(columns, rows, false);
    std::ofstream(dir / "plain.obj") << grid_obj(columns, rows, true);
    ASSERT_GT(fs::file_size(dir / "grid.obj"), std::uintmax_t(9) << 20);
    const tessera::Mesh plain = tessera::read_obj(dir / "plain.obj");
    ASSERT_EQ(plain.triangle_count(), std::size_t(2 * columns * rows));
    ASSERT_TRUE(plain.has_colors());
    EXPECT_EQ(plain.colors[3], 255);
    EXPECT_EQ(plain.origin, (std::array<double, 3>{1000, 2000, 0}));
    // Vertex 0 is white (rows before 5 have no colour); the last vertex of the last row has one.
    EXPECT_EQ(plain.colors[0], 255);
    ASSERT_EQ(plain.materials.size(), 2u);
    for (const int threads : {1, 2}) {
        SCOPED_TRACE(std::to_string(threads) + " threads");
        tbb::global_control limit(tbb::global_control::max_allowed_parallelism, std::size_t(threads));
        const tessera::Mesh grid = tessera::read_obj(dir / "grid.obj");
        expect_same_mesh(grid, plain);
        expect_chunks_are_whole(plain, 7000, [&](const auto& chunk) { tessera::read_obj_chunks(dir / "grid.obj", 7000, chunk); }, 29);
    }

    // Errors far into the file name its line, counted over every piece before (continued lines
    // count as the lines they are).
    std::string text = grid_obj(columns, rows, false);
    std::size_t lines = 0, at = 0;
    for (std::size_t i = 0; i < text.size() * 3 / 4; ++i) lines += text[i] == '\n';
    at = text.find("\nv ", text.size() * 3 / 4);
    ASSERT_NE(at, std::string::npos);
    for (std::size_t i = text.size() * 3 / 4; i <= at; ++i) lines += text[i] == '\n';
    text.replace(at + 3, 1, "x");  // "v x.xxx ...": a malformed number on line lines + 1
    std::ofstream(dir / "bad.obj") << text;
    for (const bool chunked : {false, true}) {
        try {
            if (chunked)
                tessera::read_obj_chunks(dir / "bad.obj", 5000, [](tessera::Mesh&) {});
            else
                tessera::read_obj(dir / "bad.obj");
            ADD_FAILURE() << "expected an InputError";
        } catch (const tessera::InputError& e) {
            EXPECT_NE(std::string(e.what()).find("bad.obj:" + std::to_string(lines + 1) + ": malformed number"), std::string::npos)
                << e.what();
        }
    }
    // A relative index reaching before the first vertex, in the last piece.
    text = grid_obj(columns, rows, true);
    text += "f 1 2 -999999999\n";
    std::ofstream(dir / "range.obj") << text;
    std::size_t total_lines = 0;
    for (char ch : text) total_lines += ch == '\n';
    try {
        tessera::read_obj(dir / "range.obj");
        ADD_FAILURE() << "expected an InputError";
    } catch (const tessera::InputError& e) {
        EXPECT_NE(std::string(e.what()).find("range.obj:" + std::to_string(total_lines) + ": face vertex index -999999999 out of range (" +
                                             std::to_string((columns + 1) * (rows + 1)) + " vertices)"),
                  std::string::npos)
            << e.what();
    }
    fs::remove_all(dir.parent_path());
}

// A PLY of what cave.obj holds: its `v` values (as doubles, so that they read as the same
// floats), per-face texture coordinates (MeshLab's texcoord list) of its `vt` values and texnumber
// from its usemtl, TextureFile comments in the order the OBJ first uses its materials.
enum class PlyFormat { ascii, little, big };
void obj_to_ply(const fs::path& obj, const fs::path& ply, PlyFormat format) {
    std::ifstream in(obj);
    std::vector<double> v, vt;
    std::vector<std::array<long long, 6>> faces;  // v and vt of three corners (1-based)
    std::vector<int> face_material;
    std::map<std::string, int> material_of;
    std::vector<std::string> materials;
    int current = -1;
    std::string line;
    while (std::getline(in, line)) {
        std::istringstream ls(line);
        std::string key;
        ls >> key;
        const auto number = [](const std::string& t) {
            double d = 0;
            std::from_chars(t.data(), t.data() + t.size(), d);
            return d;
        };
        std::string a, b, c;
        if (key == "v") {
            ls >> a >> b >> c;
            v.insert(v.end(), {number(a), number(b), number(c)});
        } else if (key == "vt") {
            ls >> a >> b;
            vt.insert(vt.end(), {number(a), number(b)});
        } else if (key == "usemtl") {
            ls >> a;
            current = material_of.emplace(a, int(materials.size())).first->second;
            if (current == int(materials.size())) materials.push_back(a);
        } else if (key == "f") {
            std::array<long long, 6> f{};
            for (int k = 0; k < 3; ++k) {
                ls >> a;
                ASSERT_EQ(std::sscanf(a.c_str(), "%lld/%lld", &f[std::size_t(2 * k)], &f[std::size_t(2 * k + 1)]), 2) << a;
            }
            faces.push_back(f);
            face_material.push_back(current);
        }
    }
    std::ostringstream head;
    head << "ply\nformat " << (format == PlyFormat::ascii ? "ascii" : format == PlyFormat::little ? "binary_little_endian" : "binary_big_endian")
         << " 1.0\n";
    for (const std::string& m : materials) head << "comment TextureFile " << m << ".jpg\n";
    head << "element vertex " << v.size() / 3 << "\nproperty double x\nproperty double y\nproperty double z\n"
         << "element face " << faces.size() << "\nproperty list uchar int vertex_indices\nproperty list uchar double texcoord\n"
         << "property int texnumber\nend_header\n";
    std::ofstream out(ply, std::ios::binary);
    out << head.str();
    const auto put = [&](auto x) {
        if (format == PlyFormat::ascii) {
            char buf[64];
            const auto r = std::to_chars(buf, buf + sizeof buf, x);
            out.write(buf, r.ptr - buf);
            out.put(' ');
            return;
        }
        auto bits = std::bit_cast<std::array<char, sizeof(x)>>(x);
        if ((format == PlyFormat::big) != (std::endian::native == std::endian::big)) std::reverse(bits.begin(), bits.end());
        out.write(bits.data(), std::streamsize(bits.size()));
    };
    const auto end_line = [&] {
        if (format == PlyFormat::ascii) out.put('\n');
    };
    for (std::size_t i = 0; i < v.size(); i += 3) {
        put(v[i]), put(v[i + 1]), put(v[i + 2]);
        end_line();
    }
    for (std::size_t f = 0; f < faces.size(); ++f) {
        if (format == PlyFormat::ascii) out << "3 "; else put(std::uint8_t(3));
        for (int k = 0; k < 3; ++k) put(std::int32_t(faces[f][std::size_t(2 * k)] - 1));
        if (format == PlyFormat::ascii) out << "6 "; else put(std::uint8_t(6));
        for (int k = 0; k < 3; ++k) {
            const std::size_t t = std::size_t(faces[f][std::size_t(2 * k + 1)] - 1);
            put(vt[2 * t]), put(vt[2 * t + 1]);
        }
        put(std::int32_t(face_material[f]));
        end_line();
    }
}

TEST(ReadPlyChunks, ChunksTogetherAreTheWholeFileInEveryFormat) {
    const fs::path dir = generated_cave("ply", 20000, 3, 64);
    const tessera::Mesh obj = tessera::read_obj(dir / "cave.obj");
    for (const PlyFormat format : {PlyFormat::ascii, PlyFormat::little, PlyFormat::big}) {
        SCOPED_TRACE(int(format));
        obj_to_ply(dir / "cave.obj", dir / "cave.ply", format);
        const tessera::Mesh whole = tessera::read_ply(dir / "cave.ply");
        expect_same_mesh(whole, obj);  // the same mesh as the OBJ, vertex for vertex
        expect_chunks_are_whole(whole, 3000, [&](const auto& chunk) { tessera::read_ply_chunks(dir / "cave.ply", 3000, chunk); }, 6);
    }

    // A file cut in its faces: the error names the file, the face and what is wrong; the chunks
    // before it were read.
    obj_to_ply(dir / "cave.obj", dir / "cave.ply", PlyFormat::little);
    std::ifstream in(dir / "cave.ply", std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    bytes.resize(bytes.size() - 1000);
    std::ofstream(dir / "cut.ply", std::ios::binary) << bytes;
    std::size_t chunks = 0;
    try {
        tessera::read_ply_chunks(dir / "cut.ply", 3000, [&](tessera::Mesh&) { ++chunks; });
        ADD_FAILURE() << "expected an InputError";
    } catch (const tessera::InputError& e) {
        const std::string what = e.what();
        EXPECT_NE(what.find("cut.ply: face "), std::string::npos) << what;
        EXPECT_NE(what.find("unexpected end of file (header declares " + std::to_string(obj.triangle_count()) + " face elements)"),
                  std::string::npos)
            << what;
    }
    EXPECT_GE(chunks, 5u);
    // A face index past the vertices, in a later chunk of an ASCII file: file, line and face.
    obj_to_ply(dir / "cave.obj", dir / "cave.ply", PlyFormat::ascii);
    std::ifstream ain(dir / "cave.ply");
    std::string text((std::istreambuf_iterator<char>(ain)), std::istreambuf_iterator<char>());
    const std::size_t last = text.rfind("\n3 ", text.size() - 2);
    ASSERT_NE(last, std::string::npos);
    text.replace(last + 3, text.find(' ', last + 3) - (last + 3), "99999999");
    std::ofstream(dir / "range.ply") << text;
    try {
        tessera::read_ply_chunks(dir / "range.ply", 3000, [](tessera::Mesh&) {});
        ADD_FAILURE() << "expected an InputError";
    } catch (const tessera::InputError& e) {
        EXPECT_NE(std::string(e.what()).find("range.ply:"), std::string::npos) << e.what();
        EXPECT_NE(std::string(e.what()).find("face " + std::to_string(obj.triangle_count() - 1) + ": vertex index 99999999 out of range"),
                  std::string::npos)
            << e.what();
    }
    fs::remove_all(dir.parent_path());
}

// The same mesh as OBJ and as binary PLY, built out of core (both streamed in chunks): the same
// tileset, byte for byte.
TEST(ReadPlyChunks, OutOfCorePlyBuildEqualsTheObjBuild) {
    const fs::path dir = generated_cave("ply-build", 30000, 2, 128);
    obj_to_ply(dir / "cave.obj", dir / "cave.ply", PlyFormat::little);
    std::map<std::string, std::string> files[2];
    for (int k = 0; k < 2; ++k) {
        tessera::BuildOptions b;
        b.inputs = {dir / (k ? "cave.ply" : "cave.obj")};
        b.output = dir / (k ? "ply" : "obj");
        b.tile_triangles = 1000;
        b.quiet = true;
        b.jobs = 2;
        b.error_samples = 10000;
        b.memory_limit = 2'400'000;  // 8,000 triangles a bucket: several buckets, several chunks
        b.temp_dir = dir / "temp";
        const nlohmann::json report = tessera::build_tileset(b);
        ASSERT_TRUE(report["out_of_core"].get<bool>());
        EXPECT_TRUE(report["inputs"][0].value("streamed", false));
        EXPECT_GE(report["stages"][2]["buckets"]["count"].get<int>(), 4);
        for (const auto& e : fs::recursive_directory_iterator(b.output))
            if (e.is_regular_file() && e.path().filename() != "build-report.json")
                files[k][fs::relative(e.path(), b.output).string()] = tessera::test::bytes_of(e.path());
    }
    EXPECT_GT(files[0].size(), 20u);
    ASSERT_EQ(files[0].size(), files[1].size());
    for (const auto& [name, bytes] : files[0]) {
        ASSERT_TRUE(files[1].count(name)) << name;
        EXPECT_TRUE(files[1][name] == bytes) << name << " differs";
    }
    fs::remove_all(dir.parent_path());
}

}  // namespace
