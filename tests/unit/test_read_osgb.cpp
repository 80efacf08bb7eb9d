// OSGB input: scenes written by OpenSceneGraph itself (PagedLOD trees with embedded textures, as
// ContextCapture delivers them) read back and built like the same OBJ production.
#include <gtest/gtest.h>

#include <osg/Geode>
#include <osg/Geometry>
#include <osg/MatrixTransform>
#include <osg/PagedLOD>
#include <osg/Texture2D>
#include <osgDB/ReadFile>
#include <osgDB/WriteFile>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>

#include "tessera/builder/texture_atlas.hpp"
#include "tessera/builder/verify.hpp"
#include "tessera/readers.hpp"
#include "tessera/tileset.hpp"
#include "test_files.hpp"

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

void write_scene(const osg::Node& node, const fs::path& file) {
    osg::ref_ptr<osgDB::Options> options = new osgDB::Options("WriteImageHint=IncludeData");
    ASSERT_TRUE(osgDB::writeNodeFile(node, file.string(), options.get())) << file;
}

// The mesh's triangles t with t % stride == 0 as a Geode: one Geometry per material, vertices in
// the mesh's order, positions minus `offset`, the texture loaded from its file and embedded under
// a name that exists nowhere (so only the embedded pixels can be read back).
osg::ref_ptr<osg::Geode> geode_of(const tessera::Mesh& mesh, const osg::Vec3d& offset, std::size_t stride) {
    osg::ref_ptr<osg::Geode> geode = new osg::Geode;
    for (std::uint32_t m = 0; m < mesh.materials.size(); ++m) {
        std::vector<std::uint32_t> triangles;
        std::vector<char> used(mesh.vertex_count(), 0);
        for (std::size_t t = 0; t < mesh.triangle_count(); t += stride)
            if (mesh.triangle_material[t] == m) {
                triangles.push_back(std::uint32_t(t));
                for (int c = 0; c < 3; ++c) used[mesh.indices[3 * t + std::size_t(c)]] = 1;
            }
        if (triangles.empty()) continue;
        std::vector<std::uint32_t> local(mesh.vertex_count(), 0);
        // Double arrays keep every coordinate exact through the offset and the flip of t.
        osg::ref_ptr<osg::Vec3dArray> positions = new osg::Vec3dArray;
        osg::ref_ptr<osg::Vec2dArray> uvs = new osg::Vec2dArray;
        for (std::size_t v = 0; v < mesh.vertex_count(); ++v) {
            if (!used[v]) continue;
            local[v] = std::uint32_t(positions->size());
            osg::Vec3d p;
            for (int k = 0; k < 3; ++k) p[k] = mesh.origin[std::size_t(k)] + double(mesh.positions[3 * v + std::size_t(k)]) - offset[k];
            positions->push_back(p);
            uvs->push_back(osg::Vec2d(mesh.uvs[2 * v], 1.0 - double(mesh.uvs[2 * v + 1])));
        }
        osg::ref_ptr<osg::DrawElementsUInt> faces = new osg::DrawElementsUInt(GL_TRIANGLES);
        for (std::uint32_t t : triangles)
            for (int c = 0; c < 3; ++c) faces->push_back(local[mesh.indices[3 * std::size_t(t) + std::size_t(c)]]);
        osg::ref_ptr<osg::Geometry> geometry = new osg::Geometry;
        geometry->setVertexArray(positions.get());
        geometry->setTexCoordArray(0, uvs.get(), osg::Array::BIND_PER_VERTEX);
        geometry->addPrimitiveSet(faces.get());
        osg::ref_ptr<osg::Image> image = osgDB::readImageFile(mesh.materials[m].texture_file.string());
        EXPECT_TRUE(image.valid()) << mesh.materials[m].texture_file;
        if (image) {
            image->setFileName("embedded-atlas-" + std::to_string(m) + ".png");
            osg::ref_ptr<osg::Texture2D> texture = new osg::Texture2D(image.get());
            geometry->getOrCreateStateSet()->setTextureAttributeAndModes(0, texture.get());
        }
        geode->addDrawable(geometry.get());
    }
    return geode;
}

osg::ref_ptr<osg::PagedLOD> paged(osg::Node* coarse, const std::string& finer) {
    osg::ref_ptr<osg::PagedLOD> lod = new osg::PagedLOD;
    lod->setRangeMode(osg::LOD::PIXEL_SIZE_ON_SCREEN);
    lod->addChild(coarse, 0.0f, 200.0f);
    lod->setFileName(1, finer);
    lod->setRange(1, 200.0f, 1e30f);
    return lod;
}

// Writes the ContextCapture OBJ production `obj` again as an OSGB one in `osgb`: per tile,
// Tile_X.osgb (a coarse level and a PagedLOD to Tile_X_L1.osgb), Tile_X_L1.osgb (a finer one and a
// PagedLOD to Tile_X_L2.osgb), and Tile_X_L2.osgb, the full tile under a MatrixTransform.
void write_osgb_production(const fs::path& obj, const fs::path& osgb) {
    fs::create_directories(osgb / "Data");
    fs::copy_file(obj / "metadata.xml", osgb / "metadata.xml");
    for (const auto& entry : fs::directory_iterator(obj / "Data")) {
        const std::string name = entry.path().filename().string();
        const tessera::Mesh tile = tessera::read_mesh(entry.path() / (name + ".obj"));
        const fs::path folder = osgb / "Data" / name;
        fs::create_directories(folder);
        const osg::Vec3d offset(2.0, -1.0, 0.5);
        osg::ref_ptr<osg::MatrixTransform> placed = new osg::MatrixTransform(osg::Matrixd::translate(offset));
        placed->addChild(geode_of(tile, offset, 1).get());
        write_scene(*placed, folder / (name + "_L2.osgb"));
        write_scene(*paged(geode_of(tile, {}, 2).get(), name + "_L2.osgb"), folder / (name + "_L1.osgb"));
        osg::ref_ptr<osg::Group> root = new osg::Group;
        root->addChild(paged(geode_of(tile, {}, 8).get(), name + "_L1.osgb").get());
        write_scene(*root, folder / (name + ".osgb"));
    }
}

// A generated cave of one atlas in dir/cave, written whole as one .osgb file; returns its mesh.
tessera::Mesh cave_as_osgb(const fs::path& dir, std::uint64_t triangles, int texture_size, const fs::path& file) {
    tessera::CaveOptions o;
    o.triangles = triangles;
    o.atlases = 1;
    o.texture_size = texture_size;
    tessera::generate_cave(o, dir / "cave");
    tessera::Mesh cave = tessera::read_mesh(dir / "cave" / "cave.obj");
    write_scene(*geode_of(cave, {}, 1), file);
    return cave;
}

double max_level_error(const json& report, std::size_t level) { return report["levels"][level]["geometric_error_max"].get<double>(); }

int run_cli(const std::string& args, const fs::path& log) {
    const fs::path exe = fs::path(TESSERA_BINARY_DIR) / "builder" / "tessera-build";
    return std::system((exe.string() + " " + args + " > " + log.string() + " 2>&1").c_str()) >> 8;
}

}  // namespace

// Strips, fans, DrawArrays and DrawElements of several index types, transforms, per-vertex
// colours and the finest level of a plain LOD, read back as OpenSceneGraph wrote them.
TEST(ReadOsgb, PrimitiveSetsTransformsAndColours) {
    const fs::path dir = tessera::test::fresh_dir("osgb", "primitives");
    osg::ref_ptr<osg::Geometry> g = new osg::Geometry;
    osg::ref_ptr<osg::Vec3Array> v = new osg::Vec3Array;
    osg::ref_ptr<osg::Vec4ubArray> colours = new osg::Vec4ubArray;
    for (int i = 0; i < 12; ++i) {
        v->push_back(osg::Vec3(float(i % 4), float(i / 4), 0.0f));
        colours->push_back(osg::Vec4ub(std::uint8_t(10 * i), 7, 200, 255));
    }
    g->setVertexArray(v.get());
    g->setColorArray(colours.get(), osg::Array::BIND_PER_VERTEX);
    g->addPrimitiveSet(new osg::DrawArrays(GL_TRIANGLE_STRIP, 0, 4));  // 2 triangles
    osg::ref_ptr<osg::DrawElementsUShort> fan = new osg::DrawElementsUShort(GL_TRIANGLE_FAN);
    for (unsigned short i : {4, 5, 6, 7, 11}) fan->push_back(i);  // 3 triangles
    g->addPrimitiveSet(fan.get());
    osg::ref_ptr<osg::DrawElementsUByte> list = new osg::DrawElementsUByte(GL_TRIANGLES);
    for (unsigned char i : {8, 9, 10}) list->push_back(i);  // 1 triangle
    g->addPrimitiveSet(list.get());
    g->addPrimitiveSet(new osg::DrawArrays(GL_LINES, 0, 4));  // no surface
    osg::ref_ptr<osg::MatrixTransform> moved = new osg::MatrixTransform(osg::Matrixd::translate(100.0, 0.0, 0.0));
    osg::ref_ptr<osg::Geode> geode = new osg::Geode;
    geode->addDrawable(g.get());
    moved->addChild(geode.get());
    // A plain LOD whose coarse child (far away) must be left out.
    osg::ref_ptr<osg::LOD> lod = new osg::LOD;
    osg::ref_ptr<osg::Geode> coarse = new osg::Geode;
    osg::ref_ptr<osg::Geometry> c = new osg::Geometry;
    c->setVertexArray(v.get());
    c->addPrimitiveSet(new osg::DrawArrays(GL_TRIANGLES, 0, 3));
    coarse->addDrawable(c.get());
    lod->addChild(coarse.get(), 100.0f, 1000.0f);
    lod->addChild(moved.get(), 0.0f, 100.0f);
    write_scene(*lod, dir / "scene.osgb");

    const tessera::Mesh mesh = tessera::read_osgb(dir / "scene.osgb");
    ASSERT_EQ(mesh.triangle_count(), 6u);
    ASSERT_EQ(mesh.vertex_count(), 12u);
    EXPECT_FALSE(mesh.has_uvs());
    ASSERT_TRUE(mesh.has_colors());
    EXPECT_EQ(mesh.colors[4 * 5], 50);
    EXPECT_EQ(mesh.colors[4 * 5 + 2], 200);
    for (std::size_t i = 0; i < 12; ++i)
        EXPECT_DOUBLE_EQ(mesh.origin[0] + mesh.positions[3 * i], 100.0 + double(i % 4)) << "vertex " << i << " moved by its transform";
    // The strip's second triangle keeps the strip's winding: (1, 3, 2).
    EXPECT_EQ(std::vector<std::uint32_t>(mesh.indices.begin(), mesh.indices.begin() + 6), (std::vector<std::uint32_t>{0, 1, 2, 1, 3, 2}));
    EXPECT_EQ(std::vector<std::uint32_t>(mesh.indices.begin() + 6, mesh.indices.begin() + 9), (std::vector<std::uint32_t>{4, 5, 6}));
    EXPECT_EQ(mesh.materials.size(), 1u);
}

// The generated cave as a ContextCapture production, once in OBJ and once in OSGB written by
// OpenSceneGraph: the two build into the same tileset.
TEST(ReadOsgb, ProductionBuildsLikeItsObjProduction) {
    const fs::path dir = tessera::test::fresh_dir("osgb", "production");
    tessera::CaveOptions o;
    o.triangles = 30000;
    o.atlases = 2;
    o.texture_size = 256;
    o.context_capture_tiles = 3;
    o.brightness_jitter = 0.1;  // each tile its own textures, as in a real production
    tessera::generate_cave(o, dir / "obj");
    write_osgb_production(dir / "obj", dir / "osgb");

    // Tile by tile, the OSGB tile reads back as the OBJ tile: its finest level, in the OBJ's order.
    for (const auto& entry : fs::directory_iterator(dir / "obj" / "Data")) {
        const std::string name = entry.path().filename().string();
        const tessera::Mesh from_obj = tessera::read_mesh(entry.path() / (name + ".obj"));
        // Named relative to the working folder, as on a command line.
        const tessera::Mesh from_osgb = tessera::read_mesh(fs::relative(dir / "osgb" / "Data" / name / (name + ".osgb")));
        ASSERT_EQ(from_osgb.triangle_count(), from_obj.triangle_count()) << name;
        ASSERT_EQ(from_osgb.vertex_count(), from_obj.vertex_count()) << name;
        EXPECT_EQ(from_osgb.indices, from_obj.indices) << name;
        EXPECT_EQ(from_osgb.triangle_material, from_obj.triangle_material) << name;
        EXPECT_EQ(from_osgb.origin, from_obj.origin) << name;
        EXPECT_EQ(from_osgb.positions, from_obj.positions) << name;
        EXPECT_EQ(from_osgb.uvs, from_obj.uvs) << name;
        ASSERT_EQ(from_osgb.materials.size(), from_obj.materials.size());
        for (std::size_t m = 0; m < from_obj.materials.size(); ++m) {
            EXPECT_TRUE(from_osgb.materials[m].texture_file.empty()) << "the texture is the embedded one";
            // The embedded pixels, re-encoded, are the atlas's, the right way up.
            const tessera::RgbImage a = tessera::decode_texture(from_obj.materials[m]), b = tessera::decode_texture(from_osgb.materials[m]);
            ASSERT_EQ(b.width, a.width);
            ASSERT_EQ(b.height, a.height);
            double difference = 0;
            for (std::size_t i = 0; i < a.pixels.size(); ++i) difference += std::abs(int(a.pixels[i]) - int(b.pixels[i]));
            EXPECT_LT(difference / double(a.pixels.size()), 0.5) << name << " material " << m;
        }
    }

    std::map<std::string, json> reports;
    std::map<std::string, tessera::VerifyResult> verified;
    for (const char* kind : {"obj", "osgb"}) {
        tessera::BuildOptions b;
        b.inputs = {dir / kind};
        b.output = dir / (std::string(kind) + "-tiles");
        b.tile_triangles = 2000;
        b.quiet = true;
        b.jobs = 2;
        b.error_samples = 10000;
        reports[kind] = tessera::build_tileset(b);
        EXPECT_TRUE(tessera::check_tileset(b.output / "tileset.json").empty()) << kind;
        tessera::VerifyOptions v;
        v.cuts = 2, v.viewpoints = 2, v.rays_per_viewpoint = 200, v.hausdorff_samples = 5000, v.colour_samples = 2000;
        verified[kind] = tessera::verify_tileset(b.output / "tileset.json", {dir / kind}, v);
    }
    const json& a = reports["obj"];
    const json& b = reports["osgb"];
    EXPECT_EQ(b["inputs"].size(), 3u);
    EXPECT_EQ(b["input"]["triangles"], a["input"]["triangles"]);
    EXPECT_EQ(b["georeference"]["frame"], "ENU") << "metadata.xml beside Data/ is used";
    EXPECT_EQ(b["georeference"]["welded_border_vertices"], a["georeference"]["welded_border_vertices"]);
    // The same input, so the same tileset, byte for byte.
    EXPECT_EQ(tessera::test::bytes_of(dir / "osgb-tiles" / "tileset.json"), tessera::test::bytes_of(dir / "obj-tiles" / "tileset.json"));
    for (const auto& tile : a["tiles"]) {
        const std::string uri = tile["uri"].get<std::string>();
        EXPECT_EQ(tessera::test::bytes_of(dir / "osgb-tiles" / uri), tessera::test::bytes_of(dir / "obj-tiles" / uri)) << uri;
    }
    ASSERT_EQ(b["levels"].size(), a["levels"].size());
    for (std::size_t l = 0; l + 1 < a["levels"].size(); ++l)
        EXPECT_NEAR(max_level_error(b, l), max_level_error(a, l), 0.01 * max_level_error(a, l)) << "level " << l;
    const json& la = verified["obj"].report["levels"];
    const json& lb = verified["osgb"].report["levels"];
    ASSERT_EQ(la.size(), lb.size());
    int compared = 0;
    for (std::size_t l = 0; l < la.size(); ++l) {
        if (la[l]["delta_e_mean"].is_null() || lb[l]["delta_e_mean"].is_null()) continue;
        EXPECT_NEAR(lb[l]["delta_e_mean"].get<double>(), la[l]["delta_e_mean"].get<double>(), 1.0) << "level " << l;
        ++compared;
    }
    EXPECT_GT(compared, 0);

    // Out of core, the tiles are read one at a time into staging files: the same input.
    tessera::BuildOptions ooc;
    ooc.inputs = {dir / "osgb"};
    ooc.output = dir / "osgb-ooc";
    ooc.tile_triangles = 2000;
    ooc.quiet = true;
    ooc.jobs = 2;
    ooc.error_samples = 10000;
    ooc.memory_limit = 3'000'000;
    ooc.temp_dir = dir / "temp";
    const json staged = tessera::build_tileset(ooc);
    EXPECT_TRUE(staged["out_of_core"].get<bool>());
    EXPECT_EQ(staged["input"]["triangles"], a["input"]["triangles"]);
    EXPECT_TRUE(tessera::check_tileset(ooc.output / "tileset.json").empty());
}

// One .osgb file is an input of its own, like one OBJ.
TEST(ReadOsgb, SingleFileBuilds) {
    const fs::path dir = tessera::test::fresh_dir("osgb", "single");
    const tessera::Mesh cave = cave_as_osgb(dir, 8000, 128, dir / "cave.osgb");
    tessera::BuildOptions b;
    b.inputs = {dir / "cave.osgb"};
    b.output = dir / "tiles";
    b.tile_triangles = 2000;
    b.quiet = true;
    b.jobs = 2;
    b.error_samples = 5000;
    const json report = tessera::build_tileset(b);
    EXPECT_EQ(report["input"]["triangles"].get<std::size_t>(), cave.triangle_count());
    EXPECT_EQ(report["input"]["textures"].get<std::size_t>(), 1u);
    EXPECT_TRUE(fs::exists(b.output / "tileset.json"));
    EXPECT_TRUE(tessera::check_tileset(b.output / "tileset.json").empty());
}

// A truncated and a corrupt tile stop the build with exit code 2 and a message naming the file.
TEST(ReadOsgb, TruncatedOrCorruptFileIsAnInputErrorNamingIt) {
    const fs::path dir = tessera::test::fresh_dir("osgb", "broken");
    cave_as_osgb(dir, 4000, 64, dir / "good.osgb");
    const std::string good = tessera::test::bytes_of(dir / "good.osgb");
    ASSERT_GT(good.size(), 1000u);

    std::map<std::string, std::string> broken;
    for (const double part : {0.05, 0.5, 0.98}) broken["truncated-" + std::to_string(int(part * 100)) + ".osgb"] = good.substr(0, std::size_t(part * double(good.size())));
    std::string corrupt = good;
    for (std::size_t i = 16; i < corrupt.size(); i += 7) corrupt[i] = char(corrupt[i] ^ 0x5a);
    broken["corrupt.osgb"] = corrupt;
    broken["garbage.osgb"] = std::string(4096, 'x');
    broken["empty.osgb"] = "";
    for (const auto& [name, bytes] : broken) {
        SCOPED_TRACE(name);
        std::ofstream(dir / name, std::ios::binary) << bytes;
        try {
            tessera::read_osgb(dir / name);
            ADD_FAILURE() << "read without error";
        } catch (const tessera::InputError& e) {
            EXPECT_NE(std::string(e.what()).find((dir / name).string()), std::string::npos) << e.what();
        }
    }
    for (const char* name : {"truncated-50.osgb", "corrupt.osgb"}) {
        SCOPED_TRACE(name);
        const fs::path log = dir / (std::string(name) + ".log");
        EXPECT_EQ(run_cli((dir / name).string() + " -q -o " + (dir / "out").string(), log), 2);
        const std::string text = tessera::test::bytes_of(log);
        EXPECT_NE(text.find((dir / name).string()), std::string::npos) << text;
        EXPECT_FALSE(fs::exists(dir / "out" / "tileset.json"));
    }
}

// A PagedLOD naming a file that is not there, or leading back to its own file, is an error that
// names the file; the walk ends.
TEST(ReadOsgb, MissingChildOrCycleIsAnInputError) {
    const fs::path dir = tessera::test::fresh_dir("osgb", "tree");
    osg::ref_ptr<osg::Geode> geode = new osg::Geode;
    osg::ref_ptr<osg::Geometry> g = new osg::Geometry;
    osg::ref_ptr<osg::Vec3Array> v = new osg::Vec3Array;
    v->push_back({0, 0, 0}), v->push_back({1, 0, 0}), v->push_back({0, 1, 0});
    g->setVertexArray(v.get());
    g->addPrimitiveSet(new osg::DrawArrays(GL_TRIANGLES, 0, 3));
    geode->addDrawable(g.get());
    write_scene(*paged(geode.get(), "missing_L1.osgb"), dir / "missing.osgb");
    write_scene(*paged(geode.get(), "b.osgb"), dir / "a.osgb");
    write_scene(*paged(geode.get(), "a.osgb"), dir / "b.osgb");
    try {
        tessera::read_osgb(dir / "missing.osgb");
        ADD_FAILURE() << "no error for a missing child";
    } catch (const tessera::InputError& e) {
        EXPECT_NE(std::string(e.what()).find((dir / "missing_L1.osgb").string()), std::string::npos) << e.what();
        EXPECT_NE(std::string(e.what()).find("not found"), std::string::npos) << e.what();
    }
    try {
        tessera::read_osgb(dir / "a.osgb");
        ADD_FAILURE() << "no error for a cycle";
    } catch (const tessera::InputError& e) {
        EXPECT_NE(std::string(e.what()).find("a.osgb"), std::string::npos) << e.what();
        EXPECT_NE(std::string(e.what()).find("second time"), std::string::npos) << e.what();
    }
}
