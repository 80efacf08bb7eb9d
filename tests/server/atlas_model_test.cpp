// Plain-function tests of the atlas's building blocks: strict WKT, measures from vertices,
// the built-in vocabulary and its extension, and annotation validation.
#include "tessera/server/annotation.hpp"
#include "tessera/server/geometry.hpp"
#include "tessera/server/sha256.hpp"
#include "tessera/server/vocabulary.hpp"

#include <gtest/gtest.h>

#include <cmath>

using namespace tessera::server;
using nlohmann::json;

namespace {

std::string wkt_error(const std::string& text) {
    try {
        parse_wkt(text);
    } catch (const GeometryError& e) {
        return e.what();
    }
    return "";
}

}  // namespace

TEST(Wkt, ParsesLinesAndPolygonsWithHoles) {
    auto line = parse_wkt("LINESTRING Z (0 0 0, 3 4 0, 3 4 12)");
    EXPECT_EQ(line.kind, Geometry::Kind::line);
    EXPECT_DOUBLE_EQ(vertex_length(line), 5.0 + 12.0);
    auto poly = parse_wkt("polygon z ((0 0 0, 4 0 0, 4 0 4, 0 0 4, 0 0 0), (1 0 1, 2 0 1, 2 0 2, 1 0 2, 1 0 1))");
    EXPECT_EQ(poly.parts.size(), 2u);
    EXPECT_DOUBLE_EQ(vertex_area(poly), 16.0 - 1.0);  // a vertical wall: area is not taken in plan
    auto box = bounding_box(poly);
    EXPECT_EQ(box.max[2], 4.0);
    EXPECT_EQ(to_wkt(parse_wkt(to_wkt(poly))), to_wkt(poly));
}

TEST(Wkt, RejectsWhatIsNotStrictlyValid) {
    EXPECT_NE(wkt_error("LINESTRING Z (0 0 0)").find("at least 2 points"), std::string::npos);
    EXPECT_NE(wkt_error("POLYGON Z ((0 0 0, 1 0 0, 1 1 0, 0 1 1))").find("not closed"), std::string::npos);
    EXPECT_NE(wkt_error("POLYGON Z ((0 0 0, 1 0 0, 0 0 0))").find("at least 4 points"), std::string::npos);
    EXPECT_NE(wkt_error("LINESTRING (0 0, 1 1)").find("expected Z"), std::string::npos);
    EXPECT_NE(wkt_error("LINESTRING Z (0 0 nan, 1 1 1)").find("number"), std::string::npos);
    EXPECT_NE(wkt_error("LINESTRING Z (0 0 1e999, 1 1 1)").find("number"), std::string::npos);
    EXPECT_NE(wkt_error("LINESTRING Z (0 0 0, 1 1)").find("expected a number"), std::string::npos);
    EXPECT_NE(wkt_error("LINESTRING Z (0 0 0, 1 1 1) extra").find("after the geometry"), std::string::npos);
    EXPECT_NE(wkt_error("CIRCLE Z (0 0 0)").find("expected POINT Z"), std::string::npos);
    EXPECT_NE(wkt_error("LINESTRING Z (0 0 0, 1 1 1").find("expected ')'"), std::string::npos);
    EXPECT_NE(wkt_error("LINESTRING Z (0 0 0 , 1 1 1x)").find("character"), std::string::npos);
}

TEST(VocabularyTest, BuiltinHasFamiliesStandardsAndMappings) {
    const auto v = Vocabulary::builtin();
    for (const char* f : {"iscs:crack-deformation", "iscs:detachment", "iscs:material-loss", "iscs:discoloration-deposit",
                          "iscs:biological-colonization"})
        EXPECT_TRUE(v.is_family(f)) << f;
    // Every WW/T 0001-2007 term the brief names, with its Chinese label.
    const std::map<std::string, std::string> murals{
        {"qijia", "起甲"},       {"fenhua", "粉化"}, {"yanliaoceng-tuoluo", "颜料层脱落"}, {"paozhen", "疱疹"},
        {"guilie", "龟裂"},      {"liexi", "裂隙"},  {"konggu", "空鼓"},      {"dizhang-tuoluo", "地仗脱落"},
        {"sujian", "酥碱"},      {"yanshuang", "盐霜"}, {"meibian", "霉变"},   {"yanxun", "烟熏"},
        {"tuxie", "涂写"},       {"huahen", "划痕"}, {"shuizi", "水渍"}};
    for (const auto& [id, zh] : murals) {
        const auto* c = v.find("wwt0001:" + id);
        ASSERT_TRUE(c) << id;
        EXPECT_EQ(c->pref_label["zh"], zh);
        EXPECT_TRUE(c->pref_label["en"].is_string());
        EXPECT_FALSE(c->family.empty()) << id;
    }
    EXPECT_EQ(v.find("wwt0001:qijia")->family, "iscs:detachment");
    EXPECT_EQ(v.find("wwt0001:yanshuang")->family, "iscs:discoloration-deposit");
    EXPECT_EQ(v.find("wwt0002:plant")->family, "iscs:biological-colonization");
    EXPECT_EQ(v.find("wwt0002:cement-repair")->family, "iscs:discoloration-deposit");
    // Mappings are symmetric; narrower is the inverse of broader.
    const auto* efflorescence = v.find("iscs:efflorescence");
    EXPECT_NE(std::find(efflorescence->exact_match.begin(), efflorescence->exact_match.end(), "wwt0001:yanshuang"),
              efflorescence->exact_match.end());
    const auto below = v.with_narrower("wwt0001:pigment-layer");
    EXPECT_TRUE(below.count("wwt0001:qijia") && below.count("wwt0001:paozhuang-qijia") && below.count("wwt0001:fenhua"));
    EXPECT_FALSE(below.count("wwt0001:konggu"));
}

TEST(VocabularyTest, ExtensionAddsConceptsAndRejectsBadOnes) {
    auto v = Vocabulary::builtin();
    v.extend(json::parse(R"j({"schemes": [{"id": "site"}], "concepts": [
        {"id": "site:bat-guano", "inScheme": "site", "prefLabel": {"en": "Bat guano", "zh": "蝙蝠粪"},
         "broader": ["wwt0001:surface"], "closeMatch": ["iscs:deposit"]}]})j"),
             "test");
    EXPECT_EQ(v.find("site:bat-guano")->family, "iscs:discoloration-deposit");
    EXPECT_TRUE(v.with_narrower("wwt0001:surface").count("site:bat-guano"));
    auto error = [&](const char* doc) {
        try {
            v.extend(json::parse(doc), "site.json");
        } catch (const std::runtime_error& e) {
            return std::string(e.what());
        }
        return std::string();
    };
    EXPECT_NE(error(R"j({"concepts": [{"id": "x:a", "inScheme": "x", "prefLabel": {"en": "A"}, "broader": ["x:nope"]}]})j")
                  .find("unknown concept \"x:nope\""), std::string::npos);
    EXPECT_NE(error(R"j({"concepts": [{"id": "iscs:crack", "inScheme": "x", "prefLabel": {"en": "A"}}]})j").find("defined twice"),
              std::string::npos);
    EXPECT_NE(error(R"j({"concepts": [{"id": "x:b", "inScheme": "x"}]})j").find("prefLabel"), std::string::npos);
}

TEST(AnnotationModel, ValidationNamesTheField) {
    const auto v = Vocabulary::builtin();
    const json good = json::parse(R"j({"body": [{"purpose": "classifying", "source": "wwt0001:liexi"}],
        "target": {"selector": {"type": "WktSelector", "value": "LINESTRING Z (0 0 0, 1 0 0)"},
                   "state": {"type": "TimeState", "campaign": "2024"}}})j");
    AnnotationRecord rec;
    rec.tileset = "site";
    read_annotation(good, v, rec);
    EXPECT_EQ(rec.concept_id, "wwt0001:liexi");
    EXPECT_EQ(rec.family, "iscs:crack-deformation");
    EXPECT_DOUBLE_EQ(rec.length, 1.0);
    auto field_of = [&](const json& patch) {
        json doc = good;
        doc.merge_patch(patch);
        try {
            AnnotationRecord r;
            read_annotation(doc, v, r);
        } catch (const ValidationError& e) {
            return e.field;
        }
        return std::string("<accepted>");
    };
    EXPECT_EQ(field_of({{"body", {{{"purpose", "classifying"}, {"source", "nope:x"}}}}}), "body[0].source");
    EXPECT_EQ(field_of({{"body", {{{"purpose", "classifying"}, {"source", "wwt0001:liexi"}}, {{"purpose", "assessing"}, {"severity", 6}}}}}),
              "body[1].severity");
    EXPECT_EQ(field_of({{"target", {{"selector", {{"value", "LINESTRING Z (0 0 0)"}}}}}}), "target.selector.value");
    EXPECT_EQ(field_of({{"target", {{"state", {{"campaign", nullptr}}}}}}), "target.state.campaign");
    EXPECT_EQ(field_of({{"motivation", "commenting"}}), "motivation");
    EXPECT_EQ(field_of({{"target", {{"selector", {{"type", "PointSelector"}, {"value", nullptr}, {"x", 1}, {"y", "2"}, {"z", 3}}}}}}),
              "target.selector.y");
}

TEST(Sha256, KnownVectors) {
    EXPECT_EQ(tessera::server::sha256_hex(""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
    EXPECT_EQ(tessera::server::sha256_hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
    EXPECT_EQ(tessera::server::sha256_hex("abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq"),
              "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1");
    EXPECT_EQ(tessera::server::sha256_hex(std::string(1000000, 'a')),
              "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0");
}

TEST(Region, OrientedBoxMeetsPointsLinesAndPolygonsExactly) {
    // A box turned 45° about z: its axis-aligned bounds are larger than it is.
    const auto box = box_region({0, 0, 0}, {Point3{1, 1, 0}, Point3{-0.5, 0.5, 0}, Point3{0, 0, 1}});
    EXPECT_TRUE(intersects(box, parse_wkt("POINT Z (0.9 0.9 0.5)")));
    EXPECT_FALSE(intersects(box, parse_wkt("POINT Z (1.2 -1.2 0)")));  // inside the bounds only
    EXPECT_TRUE(intersects(box, parse_wkt("LINESTRING Z (-3 0 0.5, 3 0 0.5)")));  // no vertex inside
    EXPECT_FALSE(intersects(box, parse_wkt("LINESTRING Z (1.2 -1.2 0, 1.5 -0.5 0)")));
    // A polygon the box pierces, with no vertex or edge inside the box; and one whose hole holds it.
    EXPECT_TRUE(intersects(box, parse_wkt("POLYGON Z ((-5 -5 0, 5 -5 0, 5 5 0, -5 5 0, -5 -5 0))")));
    EXPECT_FALSE(intersects(box, parse_wkt("POLYGON Z ((-5 -5 0, 5 -5 0, 5 5 0, -5 5 0, -5 -5 0), (-2 -2 0, 2 -2 0, 2 2 0, -2 2 0, -2 -2 0))")));
    EXPECT_FALSE(intersects(box, parse_wkt("POLYGON Z ((-5 -5 2, 5 -5 2, 5 5 2, -5 5 2, -5 -5 2))")));  // above it
    const auto b = bounds(box);
    EXPECT_DOUBLE_EQ(b.max[0], 1.5);
    EXPECT_DOUBLE_EQ(b.min[2], -1.0);
    // A flat tile (one zero half axis) still holds what lies in its plane.
    const auto flat = box_region({0, 0, 0}, {Point3{1, 0, 0}, Point3{0, 1, 0}, Point3{0, 0, 0}});
    EXPECT_TRUE(intersects(flat, parse_wkt("POINT Z (0.5 0.5 0)")));
    EXPECT_FALSE(intersects(flat, parse_wkt("POINT Z (0.5 0.5 0.01)")));
}

TEST(Region, PrismOverAFootprint) {
    const auto niche = prism_region({{0, 0}, {2, 0}, {0, 2}}, 1, 2);
    EXPECT_TRUE(intersects(niche, parse_wkt("POINT Z (0.5 0.5 1.5)")));
    EXPECT_FALSE(intersects(niche, parse_wkt("POINT Z (1.5 1.5 1.5)")));  // beyond the hypotenuse
    EXPECT_FALSE(intersects(niche, parse_wkt("POINT Z (0.5 0.5 2.5)")));  // above
    EXPECT_TRUE(intersects(niche, parse_wkt("LINESTRING Z (0.2 0.2 0, 0.2 0.2 3)")));  // straight through
    EXPECT_TRUE(intersects(niche, parse_wkt("LINESTRING Z (-1 1 1.5, 3 1 1.5)")));
    EXPECT_TRUE(intersects(niche, parse_wkt("POLYGON Z ((-5 -5 1.5, 5 -5 1.5, 5 5 1.5, -5 5 1.5, -5 -5 1.5))")));
    EXPECT_FALSE(intersects(niche, parse_wkt("POLYGON Z ((3 3 0, 4 3 0, 4 3 3, 3 3 3, 3 3 0))")));
    EXPECT_THROW(prism_region({{0, 0}, {1, 0}}, 0, 1), GeometryError);
    EXPECT_THROW(prism_region({{0, 0}, {1, 0}, {0, 1}}, 2, 1), GeometryError);
}
