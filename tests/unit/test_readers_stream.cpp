// Streaming OBJ, PLY and glTF: the chunks together are the file read whole; the OBJ parsed in
// pieces on several threads reads as the same mesh whatever the pieces' boundaries cut; a PLY and
// a glb of the same mesh build out of core into the same tileset as the OBJ.
#include "tessera/builder/cave_generator.hpp"
#include "tessera/builder/pipeline.hpp"
#include "tessera/glb_writer.hpp"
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

// Resident memory of this process (VmRSS), bytes.
std::size_t resident_bytes() {
    std::ifstream status("/proc/self/status");
    for (std::string line; std::getline(status, line);)
        if (line.rfind("VmRSS:", 0) == 0) return std::stoull(line.substr(6)) * 1024;
    return 0;
}

TEST(ReadObjChunks, StreamedReadDoesNotHoldTheFile) {
    // A streamed OBJ is read for its v/f line counts before it is parsed: that pass must give the
    // pages it counted back, or the whole file is resident before the first chunk (a 100 M cave's
    // read peaked at 7.56 GB so). A grid with a long comment after every vertex: about 100 MB of
    // file for a few MB of mesh.
    const fs::path dir = tessera::test::fresh_dir("readers-stream", "resident");
    const int columns = 500, rows = 300;
    {
        std::ofstream out(dir / "padded.obj");
        const std::string comment = "# " + std::string(600, 'x') + "\n";
        for (int r = 0; r < rows; ++r) {
            for (int c = 0; c < columns; ++c) out << "v " << c << ' ' << r << " 0\n" << comment;
            if (r == 0) continue;
            for (int c = 1; c < columns; ++c) {
                const int a = (r - 1) * columns + c, b = a + 1, d = a + columns, e = d + 1;
                out << "f " << a << ' ' << b << ' ' << e << "\nf " << a << ' ' << e << ' ' << d << '\n';
            }
        }
    }
    const std::size_t file_bytes = fs::file_size(dir / "padded.obj");
    ASSERT_GT(file_bytes, std::size_t(90) << 20);
    // Pieces in flight take room too: two threads' worth whatever the machine (10–29 MB here).
    const tbb::global_control threads(tbb::global_control::max_allowed_parallelism, 2);
    const std::size_t before = resident_bytes();
    std::size_t at_first_chunk = 0, triangles = 0;
    tessera::read_obj_chunks(dir / "padded.obj", 2000, [&](tessera::Mesh& chunk) {
        if (at_first_chunk == 0) at_first_chunk = resident_bytes();
        triangles += chunk.triangle_count();
    });
    EXPECT_EQ(triangles, std::size_t(2) * (columns - 1) * (rows - 1));
    const std::size_t grown = at_first_chunk > before ? at_first_chunk - before : 0;
    EXPECT_LT(grown, file_bytes / 2) << "resident before the first chunk: " << (grown >> 20) << " MB of a " << (file_bytes >> 20) << " MB file";
    fs::remove_all(dir.parent_path());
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

// `first` and `second` (files in `dir` of the same mesh) built out of core, both streamed in
// chunks: the same tileset, byte for byte.
void expect_same_out_of_core_build(const fs::path& dir, const std::string& first, const std::string& second) {
    std::map<std::string, std::string> files[2];
    for (int k = 0; k < 2; ++k) {
        const std::string& input = k ? second : first;
        tessera::BuildOptions b;
        b.inputs = {dir / input};
        b.output = dir / ("built-" + input);
        b.tile_triangles = 1000;
        b.quiet = true;
        b.jobs = 2;
        b.error_samples = 10000;
        b.memory_limit = 2'400'000;  // 6,857 triangles a bucket: several buckets, several chunks
        b.temp_dir = dir / "temp";
        const nlohmann::json report = tessera::build_tileset(b);
        ASSERT_TRUE(report["out_of_core"].get<bool>());
        EXPECT_TRUE(report["inputs"][0].value("streamed", false)) << input;
        EXPECT_GE(tessera::test::stage_named(report, "buckets")["buckets"]["count"].get<int>(), 4);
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
}

TEST(ReadPlyChunks, OutOfCorePlyBuildEqualsTheObjBuild) {
    const fs::path dir = generated_cave("ply-build", 30000, 2, 128);
    obj_to_ply(dir / "cave.obj", dir / "cave.ply", PlyFormat::little);
    expect_same_out_of_core_build(dir, "cave.obj", "cave.ply");
    fs::remove_all(dir.parent_path());
}

// ---------------------------------------------------------------------------------------------
// glTF / glb

// The mesh of `obj` as a glb written by the project's glb writer (one primitive, the one texture
// embedded): its positions as they are, the origin as the node's translation, so that the glb
// reads back as the OBJ's floats.
std::string obj_to_glb(const fs::path& obj, const fs::path& glb, bool draco) {
    const tessera::Mesh m = tessera::read_obj(obj);
    tessera::TileContent c;
    c.positions = m.positions;
    c.uvs = m.uvs;
    c.colors = m.colors;
    c.indices = m.indices;
    if (!m.materials.empty() && m.materials[0].has_texture()) {
        const std::string jpeg = tessera::test::bytes_of(m.materials[0].texture_file);
        c.image.assign(jpeg.begin(), jpeg.end());
    }
    tessera::GlbOptions options;
    options.draco = draco;
    std::vector<std::uint8_t> bytes = tessera::write_glb(c, options);
    // Put the origin into the node (glTF is y-up: z-up (x, y, z) is (x, z, -y)).
    std::uint32_t json_length;
    std::memcpy(&json_length, &bytes[12], 4);
    nlohmann::json j = nlohmann::json::parse(bytes.begin() + 20, bytes.begin() + 20 + json_length);
    j["nodes"][0]["translation"] = {m.origin[0], m.origin[2], -m.origin[1]};
    std::string text = j.dump();
    while (text.size() % 4) text.push_back(' ');
    std::string out(bytes.begin(), bytes.begin() + 12);
    const auto u32 = [&](std::uint32_t v) { out.append(reinterpret_cast<const char*>(&v), 4); };
    u32(std::uint32_t(text.size()));
    out += "JSON";
    out += text;
    out.append(bytes.begin() + 20 + json_length, bytes.end());
    const auto total = std::uint32_t(out.size());
    std::memcpy(&out[8], &total, 4);
    std::ofstream(glb, std::ios::binary) << out;
    return out;
}

TEST(ReadGltfChunks, CaveGlbChunksAreTheWholeFile) {
    const fs::path dir = generated_cave("glb", 20000, 1, 64);
    const tessera::Mesh obj = tessera::read_obj(dir / "cave.obj");
    for (const bool draco : {false, true}) {
        SCOPED_TRACE(draco ? "Draco" : "plain");
        obj_to_glb(dir / "cave.obj", dir / "cave.glb", draco);
        const tessera::Mesh whole = tessera::read_gltf(dir / "cave.glb");
        ASSERT_EQ(whole.triangle_count(), obj.triangle_count());
        ASSERT_EQ(whole.materials.size(), 1u);
        EXPECT_FALSE(whole.materials[0].texture_bytes.empty());
        if (!draco) {  // the OBJ's floats, vertex for vertex
            EXPECT_EQ(whole.origin, obj.origin);
            EXPECT_EQ(whole.positions, obj.positions);
            EXPECT_EQ(whole.uvs, obj.uvs);
            EXPECT_EQ(whole.indices, obj.indices);
        }
        expect_chunks_are_whole(whole, 3000, [&](const auto& chunk) { tessera::read_gltf_chunks(dir / "cave.glb", 3000, chunk); }, 6);
        EXPECT_EQ(tessera::gltf_triangle_count(dir / "cave.glb"), obj.triangle_count());
    }
    fs::remove_all(dir.parent_path());
}

// A grid of n × n vertices: positions, uvs and colours, and the triangles' indices.
struct Grid {
    std::vector<float> positions, uvs;
    std::vector<std::uint8_t> colors;
    std::vector<std::uint32_t> triangles;
    explicit Grid(int n, float z) {
        for (int y = 0; y < n; ++y)
            for (int x = 0; x < n; ++x) {
                positions.insert(positions.end(), {float(x), float((x * 3 + y) % 5) * 0.1f, float(y) + z});
                uvs.insert(uvs.end(), {float(x) / float(n - 1), float(y) / float(n - 1)});
                colors.insert(colors.end(), {std::uint8_t(20 * x), std::uint8_t(10 * y), 200, 255});
            }
        for (int y = 0; y + 1 < n; ++y)
            for (int x = 0; x + 1 < n; ++x) {
                const auto v = std::uint32_t(y * n + x), u = std::uint32_t(n);
                triangles.insert(triangles.end(), {v, v + 1, v + u + 1, v, v + u + 1, v + u});
            }
    }
};

// Appends `v` to `bin` (4-byte aligned) and a bufferView of it; returns the view's index.
template <class T>
int add_view(nlohmann::json& j, std::vector<std::uint8_t>& bin, int buffer, const std::vector<T>& v, int stride = 0) {
    while (bin.size() % 4) bin.push_back(0);
    nlohmann::json view = {{"buffer", buffer}, {"byteOffset", bin.size()}, {"byteLength", v.size() * sizeof(T)}};
    if (stride) view["byteStride"] = stride;
    const auto* p = reinterpret_cast<const std::uint8_t*>(v.data());
    bin.insert(bin.end(), p, p + v.size() * sizeof(T));
    j["bufferViews"].push_back(view);
    return int(j["bufferViews"].size() - 1);
}
int add_accessor(nlohmann::json& j, int view, int component_type, std::size_t count, const char* type, std::size_t offset = 0) {
    j["accessors"].push_back({{"bufferView", view}, {"componentType", component_type}, {"count", count}, {"type", type}, {"byteOffset", offset}});
    return int(j["accessors"].size() - 1);
}

// A .gltf with two external .bin files, three meshes over six nodes (translation, rotation,
// matrix, a mirroring scale, one mesh instanced twice) and primitives of every kind: u8, u16 and
// u32 indices, an interleaved bufferView (byteStride), colours, a primitive without uvs, one
// without material, non-indexed triangles, a strip and a fan.
nlohmann::json multi_primitive_gltf(const fs::path& dir) {
    nlohmann::json j = {{"asset", {{"version", "2.0"}}}, {"scene", 0}, {"accessors", nlohmann::json::array()},
                        {"bufferViews", nlohmann::json::array()}};
    std::vector<std::uint8_t> bin[2];
    const Grid a(9, 0), b(6, 20), c(12, 40);
    // mesh 0 primitive 0: u16 indices, positions and uvs, material 0
    const int a_pos = add_accessor(j, add_view(j, bin[0], 0, a.positions), 5126, a.positions.size() / 3, "VEC3");
    const int a_uv = add_accessor(j, add_view(j, bin[0], 0, a.uvs), 5126, a.uvs.size() / 2, "VEC2");
    const int a_idx = add_accessor(j, add_view(j, bin[0], 0, std::vector<std::uint16_t>(a.triangles.begin(), a.triangles.end())), 5123,
                                   a.triangles.size(), "SCALAR");
    // mesh 0 primitive 1: u8 indices, colours (u8, normalized), no uvs, material 1
    const int b_pos = add_accessor(j, add_view(j, bin[0], 0, b.positions), 5126, b.positions.size() / 3, "VEC3");
    const int b_col = add_accessor(j, add_view(j, bin[0], 0, b.colors), 5121, b.colors.size() / 4, "VEC4");
    j["accessors"][std::size_t(b_col)]["normalized"] = true;
    const int b_idx = add_accessor(j, add_view(j, bin[0], 0, std::vector<std::uint8_t>(b.triangles.begin(), b.triangles.end())), 5121,
                                   b.triangles.size(), "SCALAR");
    // mesh 1 primitive 0 (second buffer): interleaved position + uv (stride 20), u32 indices, no material
    std::vector<float> interleaved;
    for (std::size_t v = 0; v < c.positions.size() / 3; ++v)
        interleaved.insert(interleaved.end(), {c.positions[3 * v], c.positions[3 * v + 1], c.positions[3 * v + 2], c.uvs[2 * v], c.uvs[2 * v + 1]});
    const int c_view = add_view(j, bin[1], 1, interleaved, 20);
    const int c_pos = add_accessor(j, c_view, 5126, c.positions.size() / 3, "VEC3");
    const int c_uv = add_accessor(j, c_view, 5126, c.uvs.size() / 2, "VEC2", 12);
    const int c_idx = add_accessor(j, add_view(j, bin[1], 1, c.triangles), 5125, c.triangles.size(), "SCALAR");
    // mesh 1 primitive 1: non-indexed triangles (every corner its own vertex), material 0
    std::vector<float> soup;
    for (std::uint32_t i : b.triangles) soup.insert(soup.end(), {b.positions[3 * i], b.positions[3 * i + 1] + 5, b.positions[3 * i + 2]});
    const int d_pos = add_accessor(j, add_view(j, bin[1], 1, soup), 5126, soup.size() / 3, "VEC3");
    // mesh 2: a strip over a's first row pairs (non-indexed) and a fan with u16 indices
    std::vector<float> strip;
    for (int x = 0; x < 9; ++x)
        for (int r = 0; r < 2; ++r) strip.insert(strip.end(), {a.positions[3 * std::size_t(r * 9 + x)], 7.0f, a.positions[3 * std::size_t(r * 9 + x) + 2]});
    const int e_pos = add_accessor(j, add_view(j, bin[1], 1, strip), 5126, strip.size() / 3, "VEC3");
    const int f_idx = add_accessor(j, add_view(j, bin[1], 1, std::vector<std::uint16_t>{40, 0, 1, 2, 3, 4, 5, 6, 7, 8, 17, 26}), 5123, 12, "SCALAR");
    j["meshes"] = {
        {{"primitives",
          {{{"attributes", {{"POSITION", a_pos}, {"TEXCOORD_0", a_uv}}}, {"indices", a_idx}, {"material", 0}},
           {{"attributes", {{"POSITION", b_pos}, {"COLOR_0", b_col}}}, {"indices", b_idx}, {"material", 1}}}}},
        {{"primitives",
          {{{"attributes", {{"POSITION", c_pos}, {"TEXCOORD_0", c_uv}}}, {"indices", c_idx}},
           {{"attributes", {{"POSITION", d_pos}}}, {"material", 0}}}}},
        {{"primitives",
          {{{"attributes", {{"POSITION", e_pos}}}, {"mode", 5}, {"material", 1}},
           {{"attributes", {{"POSITION", a_pos}, {"TEXCOORD_0", a_uv}}}, {"indices", f_idx}, {"mode", 6}, {"material", 0}}}}}};
    j["nodes"] = {
        {{"translation", {100.0, 5.0, -30.0}}, {"children", {1, 2}}},
        {{"mesh", 0}, {"rotation", {0.0, 0.38268343, 0.0, 0.92387953}}},
        {{"mesh", 1}, {"scale", {-1.0, 1.0, 1.0}}, {"children", {3}}},
        {{"mesh", 0}, {"matrix", {1, 0, 0, 0, 0, 0, 1, 0, 0, -1, 0, 0, 3, 4, 5, 1}}},
        {{"mesh", 2}, {"translation", {0.0, 0.0, 60.0}}},
        {{"mesh", 1}},  // not in the scene
    };
    j["scenes"] = {{{"nodes", {0, 4}}}};
    std::ofstream(dir / "tex.jpg") << "jpeg";
    j["images"] = {{{"uri", "tex.jpg"}}};
    j["textures"] = {{{"source", 0}}};
    j["materials"] = {{{"name", "stone"}, {"pbrMetallicRoughness", {{"baseColorTexture", {{"index", 0}}}}}}, {{"name", "paint"}}};
    for (int k = 0; k < 2; ++k) {
        const std::string name = k ? "more.bin" : "scene.bin";
        std::ofstream(dir / name, std::ios::binary).write(reinterpret_cast<const char*>(bin[k].data()), std::streamsize(bin[k].size()));
        j["buffers"].push_back({{"uri", name}, {"byteLength", bin[k].size()}});
    }
    return j;
}

TEST(ReadGltfChunks, MultiPrimitiveGltfWithExternalBuffers) {
    const fs::path dir = tessera::test::fresh_dir("readers-stream", "gltf");
    const nlohmann::json j = multi_primitive_gltf(dir);
    std::ofstream(dir / "scene.gltf") << j.dump();
    const tessera::Mesh whole = tessera::read_gltf(dir / "scene.gltf");
    // mesh 0 twice (128 + 50), mesh 1 once (242 + 50), the strip (16) and the fan (10)
    const std::size_t triangles = 2 * (128 + 50) + 242 + 50 + 16 + 10;
    ASSERT_EQ(whole.triangle_count(), triangles);
    EXPECT_EQ(tessera::gltf_triangle_count(dir / "scene.gltf"), triangles);
    ASSERT_TRUE(whole.has_uvs());
    ASSERT_TRUE(whole.has_colors());
    ASSERT_EQ(whole.materials.size(), 3u);  // stone, paint, default (in the order first used)
    EXPECT_EQ(whole.materials[0].name, "stone");
    EXPECT_EQ(whole.materials[0].texture_file, fs::absolute(dir / "tex.jpg").lexically_normal());
    EXPECT_EQ(whole.materials[2].name, "default");
    // Node transforms: the strip's first corner, glTF (0, 7, 0) under node 4's translation, is
    // z-up (0, -60, 7); the origin came from the first vertex, node 0 · node 1 of (0, 0, 0).
    EXPECT_EQ(whole.origin, (std::array<double, 3>{100, 30, 5}));
    const std::size_t strip = 2 * (128 + 50) + 242 + 50, corner = whole.indices[3 * strip];
    EXPECT_FLOAT_EQ(whole.positions[3 * corner], -100.0f);
    EXPECT_FLOAT_EQ(whole.positions[3 * corner + 1], -90.0f);
    EXPECT_FLOAT_EQ(whole.positions[3 * corner + 2], 2.0f);
    // The mirroring node keeps the faces' orientation: mesh 1's first triangle faces down (z-up)
    // like mesh 0's.
    const auto normal_z = [&](std::size_t t) {
        float p[3][3];
        for (int c = 0; c < 3; ++c)
            for (int k = 0; k < 3; ++k) p[c][k] = whole.positions[3 * std::size_t(whole.indices[3 * t + std::size_t(c)]) + std::size_t(k)];
        return (p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) - (p[1][1] - p[0][1]) * (p[2][0] - p[0][0]);
    };
    EXPECT_LT(normal_z(0), 0.0f);
    EXPECT_LT(normal_z(128 + 50), 0.0f);
    for (const std::size_t max : {std::size_t(7), std::size_t(64), std::size_t(1000)}) {
        SCOPED_TRACE(max);
        expect_chunks_are_whole(whole, max, [&](const auto& chunk) { tessera::read_gltf_chunks(dir / "scene.gltf", max, chunk); },
                                std::max<std::size_t>(1, triangles / max));
    }
    fs::remove_all(dir.parent_path());
}

// Expects read_gltf_chunks of `file` to fail with every one of `parts` in its message.
void expect_chunks_error(const fs::path& file, std::size_t max_triangles, std::initializer_list<std::string> parts) {
    try {
        tessera::read_gltf_chunks(file, max_triangles, [](tessera::Mesh&) {});
        ADD_FAILURE() << file << ": expected an InputError";
    } catch (const tessera::InputError& e) {
        const std::string what = e.what();
        EXPECT_NE(what.find(file.string() + ": "), std::string::npos) << what;
        for (const std::string& part : parts) EXPECT_NE(what.find(part), std::string::npos) << what;
    }
}

TEST(ReadGltfChunks, BadInputNamesTheFileAndWhatIsWrong) {
    const fs::path dir = generated_cave("glb-bad", 20000, 1, 64);
    const std::string glb = obj_to_glb(dir / "cave.obj", dir / "cave.glb", false);
    std::uint32_t json_length;
    std::memcpy(&json_length, &glb[12], 4);
    const nlohmann::json j = nlohmann::json::parse(glb.begin() + 20, glb.begin() + 20 + json_length);
    const std::size_t bin = 20 + json_length + 8;  // the BIN chunk's data
    const auto view_of = [&](int accessor) {      // the byte offset of an accessor's data in the file
        const auto& a = j["accessors"][std::size_t(accessor)];
        return bin + j["bufferViews"][a["bufferView"].get<std::size_t>()]["byteOffset"].get<std::size_t>() + a.value("byteOffset", std::size_t(0));
    };
    const auto& prim = j["meshes"][0]["primitives"][0];
    const std::size_t vertices = j["accessors"][prim["attributes"]["POSITION"].get<std::size_t>()]["count"].get<std::size_t>();
    const auto write = [&](const std::string& name, const std::string& bytes) {
        std::ofstream(dir / name, std::ios::binary) << bytes;
        return dir / name;
    };

    // Cut short: the header's length; a BIN chunk longer than the file holds.
    expect_chunks_error(write("cut.glb", glb.substr(0, glb.size() - 100)), 3000,
                        {"truncated glb: its header declares " + std::to_string(glb.size()) + " bytes, the file has " + std::to_string(glb.size() - 100)});
    std::string longer = glb;
    std::uint32_t bin_length;
    std::memcpy(&bin_length, &longer[bin - 8], 4);
    bin_length += 64;
    std::memcpy(&longer[bin - 8], &bin_length, 4);
    expect_chunks_error(write("bin.glb", longer), 3000, {"truncated BIN chunk: " + std::to_string(bin_length) + " bytes declared"});
    // Bad JSON.
    std::string junk = glb;
    junk[20 + json_length / 2] = '}';
    expect_chunks_error(write("junk.glb", junk), 3000, {"cannot parse the JSON"});
    // An accessor reaching past its bufferView.
    nlohmann::json big = j;
    big["accessors"][prim["indices"].get<std::size_t>()]["count"] = 3 * 40000;
    std::string text = big.dump();
    text.resize(json_length, ' ');  // same length, so the BIN chunk stays where it was
    ASSERT_LE(big.dump().size(), std::size_t(json_length));
    expect_chunks_error(write("range.glb", glb.substr(0, 20) + text + glb.substr(20 + json_length)), 3000,
                        {"mesh 0 primitive 0 indices: accessor " + prim["indices"].dump() + " (120000 elements) reaches past the end of its bufferView"});
    // An index past the vertices in the last triangle, a NaN in the last vertex: in a later
    // chunk, after the chunks before it were handed on.
    std::string index = glb;
    const auto& indices = j["accessors"][prim["indices"].get<std::size_t>()];
    const std::size_t size = indices["componentType"] == 5123 ? 2 : 4;  // u16 or u32, as the writer chose
    const std::uint32_t far = size == 2 ? 65535 : 99999999;
    ASSERT_GT(far, vertices);
    std::memcpy(&index[view_of(prim["indices"].get<int>()) + size * (indices["count"].get<std::size_t>() - 1)], &far, size);  // little endian
    std::size_t chunks = 0;
    try {
        tessera::read_gltf_chunks(write("index.glb", index), 3000, [&](tessera::Mesh&) { ++chunks; });
        ADD_FAILURE() << "expected an InputError";
    } catch (const tessera::InputError& e) {
        EXPECT_NE(std::string(e.what()).find((dir / "index.glb").string() + ": mesh 0 primitive 0: index " + std::to_string(far) + " out of range (" +
                                             std::to_string(vertices) + " vertices)"),
                  std::string::npos)
            << e.what();
    }
    EXPECT_GE(chunks, 5u);
    std::string nan = glb;
    const float q = std::nanf("");
    std::memcpy(&nan[view_of(prim["attributes"]["POSITION"].get<int>()) + 12 * (vertices - 1)], &q, 4);
    expect_chunks_error(write("nan.glb", nan), 3000, {"mesh 0 primitive 0: vertex " + std::to_string(vertices - 1) + " has a non-finite coordinate"});

    // A .gltf whose external .bin is shorter than its byteLength, or missing.
    const fs::path gltf_dir = dir / "gltf";
    fs::create_directories(gltf_dir);
    nlohmann::json scene = multi_primitive_gltf(gltf_dir);
    std::ofstream(gltf_dir / "scene.gltf") << scene.dump();
    fs::resize_file(gltf_dir / "more.bin", fs::file_size(gltf_dir / "more.bin") - 8);
    expect_chunks_error(gltf_dir / "scene.gltf", 100,
                        {"buffer 1: " + std::to_string(fs::file_size(gltf_dir / "more.bin")) + " bytes, its byteLength says " +
                         scene["buffers"][1]["byteLength"].dump() + " (truncated file?)"});
    fs::remove(gltf_dir / "more.bin");
    expect_chunks_error(gltf_dir / "scene.gltf", 100, {"buffer 1: 'more.bin' not found"});
    fs::remove_all(dir.parent_path());
}

// The same mesh as OBJ and as glb (one atlas, embedded), built out of core: the same tileset.
TEST(ReadGltfChunks, OutOfCoreGlbBuildEqualsTheObjBuild) {
    const fs::path dir = generated_cave("glb-build", 30000, 1, 128);
    obj_to_glb(dir / "cave.obj", dir / "cave.glb", false);
    expect_same_out_of_core_build(dir, "cave.obj", "cave.glb");
    fs::remove_all(dir.parent_path());
}

}  // namespace
