// Annotations that are not what they claim, over real HTTP: numbers past double's range,
// coordinates whose lengths overflow, polygons that cross themselves or hold a hole outside, and
// text that a spreadsheet would run as a formula when the CSV export is opened.
#include "test_database.hpp"

#include <nlohmann/json.hpp>
#include <gtest/gtest.h>

namespace {

using namespace tessera::test;
using nlohmann::json;
using Headers = std::vector<std::pair<std::string, std::string>>;

const Headers kSurveyor{{"Authorization", "Bearer surveyor-secret"}, {"Content-Type", "application/ld+json"}};

json annotation(const json& selector, const std::string& campaign = "2024", const std::string& layer = "plaster") {
    return {{"type", "Annotation"},
            {"body", json::array({{{"purpose", "classifying"}, {"source", "iscs:crack"}},
                                  {{"purpose", "assessing"}, {"severity", 2}, {"layer", layer}}})},
            {"target", {{"selector", selector}, {"state", {{"type", "TimeState"}, {"campaign", campaign}}}}}};
}
json wkt(const std::string& value) { return {{"type", "WktSelector"}, {"value", value}}; }

class Validation : public ::testing::Test {
protected:
    void SetUp() override {
        dir_ = fs::temp_directory_path() / ("tessera-validation-test-" + std::to_string(getpid()));
        fs::remove_all(dir_);
        write_file(dir_ / "tilesets/wall/tileset.json", R"({"asset": {"version": "1.1"}, "geometricError": 1, "root": {}})");
        write_file(dir_ / "tokens.json", R"([{"token": "surveyor-secret", "user": "alice", "role": "surveyor"}])");
        const auto* test = ::testing::UnitTest::GetInstance()->current_test_info();
        server_ = std::make_unique<ServerProcess>(server_args(dir_, std::string(test->name()) + ".db"));
        ASSERT_NE(server_->port(), 0) << server_->line();
    }
    void TearDown() override {
        server_.reset();
        fs::remove_all(dir_);
    }
    Reply post(const std::string& body) {
        return Connection(server_->port()).send(http::verb::post, "/api/tilesets/wall/annotations", kSurveyor, body);
    }
    // A 400 whose message contains `named`.
    void expect_400(const std::string& body, const std::string& named) {
        const auto reply = post(body);
        EXPECT_EQ(reply.result_int(), 400) << body.substr(0, 200) << "\n" << reply.body();
        EXPECT_NE(reply.body().find(named), std::string::npos) << reply.body();
    }

    fs::path dir_;
    std::unique_ptr<ServerProcess> server_;
};

TEST_F(Validation, NumbersPastTheRangeOfDoubleAreA400) {
    auto doc = annotation({{"type", "PointSelector"}, {"x", 1}, {"y", 2}, {"z", 3}}).dump();
    const auto severity = doc.find("\"severity\":2");
    ASSERT_NE(severity, std::string::npos);
    expect_400(std::string(doc).replace(severity, 12, "\"severity\":1e400"), "number overflow");
    expect_400(std::string(doc).replace(doc.find("\"x\":1"), 5, "\"x\":-1e400"), "number overflow");
    EXPECT_EQ(get(server_->port(), "/api/health").result_int(), 200);
}

TEST_F(Validation, CoordinatesWhoseLengthsOverflowAreA400) {
    expect_400(annotation(wkt("LINESTRING Z (-1e308 0 0, 1e308 0 0)")).dump(), "within +-1e9");
    expect_400(annotation({{"type", "PointSelector"}, {"x", 1e300}, {"y", 0}, {"z", 0}}).dump(), "within +-1e9");
    EXPECT_EQ(post(annotation(wkt("LINESTRING Z (-1000 0 0, 1000 0 0)")).dump()).result_int(), 201);
}

TEST_F(Validation, PolygonsThatCrossThemselvesOrHaveAHoleOutsideAreA400) {
    // A bow tie: its two lobes cancel in the vector area, which came out 0 and was stored.
    expect_400(annotation(wkt("POLYGON Z ((0 0 0, 1 1 0, 1 0 0, 0 1 0, 0 0 0))")).dump(), "POLYGON Z");
    expect_400(annotation(wkt("POLYGON Z ((0 0 0, 2 2 0, 2 0 0, 0 1 0, 0 0 0))")).dump(), "cross themselves");
    expect_400(annotation(wkt("POLYGON Z ((0 0 0, 1 0 0, 1 1 0, 0 1 0, 0 0 0), (5 5 0, 6 5 0, 6 6 0, 5 6 0, 5 5 0))")).dump(),
               "hole outside");
    expect_400(annotation(wkt("POLYGON Z ((0 0 0, 1 0 0, 2 0 0, 0 0 0))")).dump(), "no area");
    // On a wall (x z plane), with a hole inside: accepted, its area the ring's less the hole's.
    const auto ok = post(annotation(wkt("POLYGON Z ((0 0 0, 2 0 0, 2 0 2, 0 0 2, 0 0 0), (0.5 0 0.5, 1 0 0.5, 1 0 1, 0.5 0 1, 0.5 0 0.5))")).dump());
    ASSERT_EQ(ok.result_int(), 201) << ok.body();
    EXPECT_NEAR(json::parse(ok.body())["measurement"]["area"].get<double>(), 3.75, 1e-12);
}

TEST_F(Validation, CsvCellsThatASpreadsheetWouldRunAreQuoted) {
    ASSERT_EQ(post(annotation(wkt("LINESTRING Z (-1 0 0, 1 0 0)"), "=HYPERLINK(\"http://x\")", "@SUM(A1)").dump()).result_int(), 201);
    ASSERT_EQ(post(annotation({{"type", "PointSelector"}, {"x", -2.5}, {"y", 0}, {"z", 0}}, "+1", "-1+2").dump()).result_int(), 201);
    ASSERT_EQ(post(annotation({{"type", "PointSelector"}, {"x", 0}, {"y", 0}, {"z", 0}}, "\tx", "\r=1").dump()).result_int(), 201);
    const auto csv = get(server_->port(), "/api/tilesets/wall/export?format=csv").body();
    EXPECT_NE(csv.find(",\"'=HYPERLINK(\"\"http://x\"\")\","), std::string::npos) << csv;
    EXPECT_NE(csv.find(",'@SUM(A1),"), std::string::npos) << csv;
    EXPECT_NE(csv.find(",'+1,"), std::string::npos) << csv;
    EXPECT_NE(csv.find(",'-1+2,"), std::string::npos) << csv;
    EXPECT_NE(csv.find(",'\tx,"), std::string::npos) << csv;
    EXPECT_NE(csv.find(",\"'\r=1\","), std::string::npos) << csv;
    // No cell starts with a formula character unquoted; numbers (severity, length, area) stay numbers.
    for (std::size_t pos = 0; (pos = csv.find(',', pos)) != std::string::npos; ++pos) {
        const char next = pos + 1 < csv.size() ? csv[pos + 1] : ',';
        EXPECT_TRUE(next != '=' && next != '+' && next != '@' && next != '\t' && next != '\r') << csv.substr(pos, 40);
    }
    EXPECT_NE(csv.find(",2,"), std::string::npos) << csv;
    EXPECT_NE(csv.find("POINT Z (-2.500000 0"), std::string::npos) << csv;
}

}  // namespace
