#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>

#include "tessera/builder/cave_generator.hpp"
#include "tessera/builder/pipeline.hpp"
#include "tessera/georeference.hpp"
#include "tessera/mesh.hpp"
#include "tessera/tileset.hpp"

namespace fs = std::filesystem;
using namespace tessera;

namespace {
fs::path temp_dir(const std::string& name) {
    fs::path dir = fs::temp_directory_path() / ("tessera-georef-" + name + "-" + std::to_string(::getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    return dir;
}
void write(const fs::path& file, const std::string& text) { std::ofstream(file) << text; }
}  // namespace

TEST(Georeference, ReadsSrsAndOrigin) {
    auto dir = temp_dir("read");
    write(dir / "metadata.xml",
          "<?xml version=\"1.0\"?>\n<ModelMetadata version=\"1\">\n  <SRS>ENU:34.05,113.52</SRS>\n"
          "  <SRSOrigin>10.5,-2,3</SRSOrigin>\n</ModelMetadata>\n");
    SrsMetadata meta = read_metadata_xml(dir / "metadata.xml");
    EXPECT_EQ(meta.srs, "ENU:34.05,113.52");
    EXPECT_DOUBLE_EQ(meta.origin[0], 10.5);
    EXPECT_DOUBLE_EQ(meta.origin[1], -2);
    EXPECT_DOUBLE_EQ(meta.origin[2], 3);
    auto lla = parse_enu_srs(meta.srs);
    ASSERT_TRUE(lla);
    EXPECT_DOUBLE_EQ((*lla)[0], 34.05);
    EXPECT_DOUBLE_EQ((*lla)[1], 113.52);
    EXPECT_FALSE(parse_enu_srs("EPSG:4547"));
    EXPECT_THROW(parse_enu_srs("ENU:95,10"), InputError);
    EXPECT_THROW(parse_enu_srs("ENU:abc,10"), InputError);
}

TEST(Georeference, MalformedMetadataNamesTheFile) {
    auto dir = temp_dir("bad");
    write(dir / "metadata.xml", "<ModelMetadata><SRSOrigin>1,2,3</SRSOrigin></ModelMetadata>");
    try {
        read_metadata_xml(dir / "metadata.xml");
        FAIL() << "expected InputError";
    } catch (const InputError& e) {
        EXPECT_NE(std::string(e.what()).find("metadata.xml"), std::string::npos);
        EXPECT_NE(std::string(e.what()).find("SRS"), std::string::npos);
    }
    write(dir / "metadata.xml", "<ModelMetadata><SRS>ENU:1,2</SRS><SRSOrigin>1,x,3</SRSOrigin></ModelMetadata>");
    EXPECT_THROW(read_metadata_xml(dir / "metadata.xml"), InputError);
}

TEST(Georeference, FindsMetadataTwoFoldersUp) {
    auto dir = temp_dir("find");
    fs::create_directories(dir / "Data" / "Tile_000");
    write(dir / "Data" / "Tile_000" / "Tile_000.obj", "");
    EXPECT_FALSE(find_metadata_xml(dir / "Data" / "Tile_000" / "Tile_000.obj"));
    write(dir / "metadata.xml", "<SRS>ENU:1,2</SRS>");
    auto found = find_metadata_xml(dir / "Data" / "Tile_000" / "Tile_000.obj");
    ASSERT_TRUE(found);
    EXPECT_EQ(fs::canonical(*found), fs::canonical(dir / "metadata.xml"));
}

// A ContextCapture-style ENU metadata.xml places the tileset: root transform × vertex lands where
// ENU→ECEF at (lat, lon) puts SRSOrigin + the model coordinate.
TEST(Georeference, EnuMetadataGivesTheRootTransform) {
    auto dir = temp_dir("build");
    CaveOptions cave;
    cave.triangles = 4000;
    cave.atlases = 1;
    cave.texture_size = 64;
    generate_cave(cave, dir / "Data");
    write(dir / "metadata.xml", "<ModelMetadata><SRS>ENU:40.0,116.0</SRS><SRSOrigin>100,200,30</SRSOrigin></ModelMetadata>");
    BuildOptions options;
    options.inputs = {dir / "Data" / "cave.obj"};
    options.output = dir / "out";
    options.tile_triangles = 1000;
    options.quiet = true;
    nlohmann::json report = build_tileset(options);
    ASSERT_TRUE(report.contains("georeference"));
    EXPECT_EQ(report["georeference"]["srs"], "ENU:40.0,116.0");
    std::ifstream in(dir / "out" / "tileset.json");
    nlohmann::json tileset = nlohmann::json::parse(in);
    ASSERT_TRUE(tileset["root"].contains("transform"));
    auto t = tileset["root"]["transform"].get<std::array<double, 16>>();
    Eigen::Map<const Eigen::Matrix4d> root(t.data());
    auto enu = enu_to_ecef(40.0, 116.0, 0.0);
    Eigen::Map<const Eigen::Matrix4d> expected_frame(enu.data());
    // The model point (0,0,0) relative to the stored origin is report.input.origin in model coordinates.
    auto origin = report["input"]["origin"].get<std::array<double, 3>>();
    Eigen::Vector4d local(0, 0, 0, 1);
    Eigen::Vector4d model(origin[0] + 100, origin[1] + 200, origin[2] + 30, 1);
    EXPECT_LT((root * local - expected_frame * model).norm(), 1e-3);
    EXPECT_TRUE(check_tileset(dir / "out" / "tileset.json").empty());
}

// ContextCapture writes the three SRS forms; WKT may come with its quotes escaped.
TEST(Georeference, MetadataWktSrsIsUnescapedAndPlacesTheModel) {
    auto dir = temp_dir("wkt");
    CaveOptions cave;
    cave.triangles = 3000;
    cave.atlases = 1;
    cave.texture_size = 64;
    generate_cave(cave, dir / "Data");
    write(dir / "metadata.xml",
          "<ModelMetadata><SRS>PROJCS[&quot;WGS 84 / UTM zone 50N&quot;,GEOGCS[&quot;WGS 84&quot;,DATUM[&quot;WGS_1984&quot;,"
          "SPHEROID[&quot;WGS 84&quot;,6378137,298.257223563]],PRIMEM[&quot;Greenwich&quot;,0],UNIT[&quot;degree&quot;,"
          "0.0174532925199433]],PROJECTION[&quot;Transverse_Mercator&quot;],PARAMETER[&quot;latitude_of_origin&quot;,0],"
          "PARAMETER[&quot;central_meridian&quot;,117],PARAMETER[&quot;scale_factor&quot;,0.9996],"
          "PARAMETER[&quot;false_easting&quot;,500000],PARAMETER[&quot;false_northing&quot;,0],UNIT[&quot;metre&quot;,1]]</SRS>"
          "<SRSOrigin>245000,3876000,120</SRSOrigin></ModelMetadata>");
    EXPECT_EQ(read_metadata_xml(dir / "metadata.xml").srs.substr(0, 30), "PROJCS[\"WGS 84 / UTM zone 50N\"");
    BuildOptions options;
    options.inputs = {dir / "Data" / "cave.obj"};
    options.output = dir / "out";
    options.quiet = true;
    nlohmann::json report = build_tileset(options);
    EXPECT_EQ(report["georeference"]["crs_name"], "WGS 84 / UTM zone 50N");
    EXPECT_EQ(report["georeference"]["frame"], "ENU");
    EXPECT_NEAR(report["georeference"]["centre"]["lat"].get<double>(), 35.0, 0.1);
    EXPECT_NEAR(report["georeference"]["centre"]["lon"].get<double>(), 114.2, 0.1);
    EXPECT_TRUE(check_tileset(dir / "out" / "tileset.json").empty());
}

TEST(Georeference, ParsesXyz) {
    EXPECT_EQ(parse_xyz("1.5, -2,3", "--origin"), (std::array<double, 3>{1.5, -2, 3}));
    EXPECT_EQ(parse_xyz("500000,4000000", "--origin"), (std::array<double, 3>{500000, 4000000, 0}));
    EXPECT_THROW(parse_xyz("1,2,3,4", "--origin"), InputError);
    EXPECT_THROW(parse_xyz("1,x", "--origin"), InputError);
}
