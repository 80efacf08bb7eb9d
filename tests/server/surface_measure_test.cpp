// Measurements on the full-resolution surface against analytic surfaces (cylinder and sphere
// patches: within 0.5 %), and the same over HTTP with a tileset of Draco glb leaf tiles.
#include "test_database.hpp"

#include "tessera/glb_writer.hpp"
#include "tessera/server/surface_measure.hpp"

#include <nlohmann/json.hpp>
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <sstream>
#include <thread>

namespace {

using namespace tessera::server;
using nlohmann::json;
constexpr double kPi = std::numbers::pi;

// A cylinder around z of radius r, angles [t0, t1] (measured from +y towards +x), heights [0, h].
SurfacePatch cylinder(double r, double t0, double t1, double h, int columns, int rows) {
    SurfacePatch s;
    for (int i = 0; i <= columns; ++i)
        for (int j = 0; j <= rows; ++j) {
            const double t = t0 + (t1 - t0) * i / columns;
            s.positions.insert(s.positions.end(), {r * std::sin(t), r * std::cos(t), h * j / rows});
        }
    for (int i = 0; i < columns; ++i)
        for (int j = 0; j < rows; ++j) {
            const auto a = static_cast<std::uint32_t>(i * (rows + 1) + j), b = a + static_cast<std::uint32_t>(rows + 1);
            s.indices.insert(s.indices.end(), {a, b, a + 1, a + 1, b, b + 1});
        }
    return s;
}

// The upper hemisphere of radius r around the origin.
SurfacePatch hemisphere(double r, int rings, int sectors) {
    SurfacePatch s;
    for (int i = 0; i <= rings; ++i)
        for (int j = 0; j <= sectors; ++j) {
            const double polar = 0.5 * kPi * i / rings, az = 2 * kPi * j / sectors;
            s.positions.insert(s.positions.end(), {r * std::sin(polar) * std::cos(az), r * std::sin(polar) * std::sin(az), r * std::cos(polar)});
        }
    for (int i = 0; i < rings; ++i)
        for (int j = 0; j < sectors; ++j) {
            const auto a = static_cast<std::uint32_t>(i * (sectors + 1) + j), b = a + static_cast<std::uint32_t>(sectors + 1);
            s.indices.insert(s.indices.end(), {a, b, a + 1, a + 1, b, b + 1});
        }
    return s;
}

std::string coords(double x, double y, double z) {
    std::ostringstream o;
    o.precision(12);
    o << x << " " << y << " " << z;
    return o.str();
}

// A patch of the cylinder as the user draws it: points along the bottom arc, up, back along the top.
std::string cylinder_patch_wkt(double r, double a, double z0, double z1, int n) {
    std::string w = "POLYGON Z ((";
    for (int i = 0; i <= n; ++i) {
        const double t = -a + 2 * a * i / n;
        w += coords(r * std::sin(t), r * std::cos(t), z0) + ", ";
    }
    for (int i = n; i >= 0; --i) {
        const double t = -a + 2 * a * i / n;
        w += coords(r * std::sin(t), r * std::cos(t), z1) + ", ";
    }
    return w + coords(r * std::sin(-a), r * std::cos(-a), z0) + "))";
}

TEST(SurfaceMeasure, CylinderPatchAreaWithinHalfAPercent) {
    const double r = 5, a = 30 * kPi / 180, h = 2;
    const auto surface = cylinder(r, -kPi / 2, kPi / 2, 3, 180, 6);
    const auto m = measure_on_surface(parse_wkt(cylinder_patch_wkt(r, a, 0.5, 0.5 + h, 12)), surface);
    ASSERT_TRUE(m);
    const double exact = 2 * a * r * h;
    EXPECT_NEAR(m->area / exact, 1.0, 0.005) << m->area << " vs " << exact;
    // The same outline measured in its plane (the 2D way) is several percent short.
    EXPECT_LT(vertex_area(parse_wkt(cylinder_patch_wkt(r, a, 0.5, 0.5 + h, 12))), 0.97 * exact);
}

TEST(SurfaceMeasure, SphericalCapAreaWithinHalfAPercent) {
    const double r = 3, alpha = 40 * kPi / 180;
    const auto surface = hemisphere(r, 90, 180);
    std::string w = "POLYGON Z ((";
    const int n = 256;
    for (int i = 0; i <= n; ++i) {
        const double az = 2 * kPi * (i % n) / n;
        w += (i ? ", " : "") + coords(r * std::sin(alpha) * std::cos(az), r * std::sin(alpha) * std::sin(az), r * std::cos(alpha));
    }
    w += "))";
    const auto m = measure_on_surface(parse_wkt(w), surface);
    ASSERT_TRUE(m);
    const double exact = 2 * kPi * r * r * (1 - std::cos(alpha));
    EXPECT_NEAR(m->area / exact, 1.0, 0.005) << m->area << " vs " << exact;
}

TEST(SurfaceMeasure, PolylineLengthAlongACylinder) {
    const double r = 5, a = 40 * kPi / 180;
    const auto surface = cylinder(r, -kPi / 2, kPi / 2, 3, 180, 6);
    // Three clicks along a horizontal arc: the chords are short by 2 %, the draped line is not.
    const auto line = parse_wkt("LINESTRING Z (" + coords(r * std::sin(-a), r * std::cos(-a), 1) + ", " + coords(0, r, 1) + ", " +
                                coords(r * std::sin(a), r * std::cos(a), 1) + ")");
    const auto m = measure_on_surface(line, surface);
    ASSERT_TRUE(m);
    const double exact = 2 * a * r;
    EXPECT_NEAR(m->length / exact, 1.0, 0.005) << m->length << " vs " << exact;
    EXPECT_LT(vertex_length(line), 0.985 * exact);
    // A sloping line (a helix) on the same wall.
    const auto helix = parse_wkt("LINESTRING Z (" + coords(r * std::sin(-a), r * std::cos(-a), 0.5) + ", " + coords(0, r, 1.25) + ", " +
                                 coords(r * std::sin(a), r * std::cos(a), 2) + ")");
    const double helix_exact = std::hypot(2 * a * r, 1.5);
    EXPECT_NEAR(measure_on_surface(helix, surface)->length / helix_exact, 1.0, 0.005);
}

TEST(SurfaceMeasure, NothingUnderTheGeometry) {
    const auto surface = cylinder(5, -0.5, 0.5, 1, 10, 2);
    EXPECT_FALSE(measure_on_surface(parse_wkt("POLYGON Z ((100 0 0, 101 0 0, 101 0 1, 100 0 1, 100 0 0))"), surface));
}

using namespace tessera::test;

// A tileset of two Draco glb leaves (the two halves of a cylinder wall) under one root.
void write_cylinder_tileset(const fs::path& dir, double r) {
    json children = json::array();
    for (int half = 0; half < 2; ++half) {
        const auto part = cylinder(r, half == 0 ? -kPi / 2 : 0, half == 0 ? 0 : kPi / 2, 3, 90, 6);
        tessera::TileContent content;
        for (double v : part.positions) content.positions.push_back(static_cast<float>(v));
        content.indices = part.indices;
        const auto glb = tessera::write_glb(content);
        const std::string name = "tiles/" + std::to_string(half) + ".glb";
        write_file(dir / name, std::string(glb.begin(), glb.end()));
        const double cx = half == 0 ? -r / 2 : r / 2;
        children.push_back({{"boundingVolume", {{"box", {cx, r / 2, 1.5, r / 2, 0, 0, 0, r / 2, 0, 0, 0, 1.5}}}},
                            {"geometricError", 0.0}, {"content", {{"uri", name}}}});
    }
    json tileset{{"asset", {{"version", "1.1"}}}, {"geometricError", 1.0},
                 {"root", {{"boundingVolume", {{"box", {0, r / 2, 1.5, r, 0, 0, 0, r / 2, 0, 0, 0, 1.5}}}}, {"geometricError", 0.5},
                           {"refine", "REPLACE"}, {"children", children}}}};
    write_file(dir / "tileset.json", tileset.dump());
}

TEST(SurfaceMeasureHttp, AnnotationsAreMeasuredOnTheLeafTiles) {
    const auto dir = fs::temp_directory_path() / ("tessera-measure-test-" + std::to_string(getpid()));
    fs::remove_all(dir);
    const double r = 5, a = 30 * kPi / 180;
    write_cylinder_tileset(dir / "tilesets/wall", r);
    write_file(dir / "tokens.json", R"([{"token": "t", "user": "surveyor", "role": "surveyor"}])");
    ServerProcess server({"--quiet", "--tilesets", (dir / "tilesets").string(), "--db", test_database(dir, "measure.db"), "--port", "0",
                          "--tokens", (dir / "tokens.json").string()});
    ASSERT_NE(server.port(), 0) << server.line();
    auto post = [&](const std::string& concept_id, const std::string& value) {
        json a{{"body", {{{"purpose", "classifying"}, {"source", concept_id}}}},
               {"target", {{"selector", {{"type", "WktSelector"}, {"value", value}}}, {"state", {{"type", "TimeState"}, {"campaign", "2024"}}}}}};
        auto reply = Connection(server.port()).send(http::verb::post, "/api/tilesets/wall/annotations", {{"Authorization", "Bearer t"}}, a.dump());
        EXPECT_EQ(reply.result_int(), 201) << reply.body();
        return json::parse(reply.body());
    };
    // The patch spans both leaf tiles (it straddles the angle 0).
    const auto patch = post("wwt0001:qijia", cylinder_patch_wkt(r, a, 0.5, 2.5, 12));
    const auto& m = patch["measurement"];
    EXPECT_EQ(m["method"], "surface-draped-area");
    EXPECT_EQ(m["tiles"], 2);
    EXPECT_TRUE(m["tilesetVersion"].is_string());
    EXPECT_NEAR(m["area"].get<double>() / (2 * a * r * 2), 1.0, 0.005);
    EXPECT_LT(m["vertexArea"].get<double>(), m["area"].get<double>());
    const auto crack = post("wwt0001:liexi", "LINESTRING Z (" + coords(r * std::sin(-a), r * std::cos(-a), 1) + ", " + coords(0, r, 1) +
                                                 ", " + coords(r * std::sin(a), r * std::cos(a), 1) + ")");
    EXPECT_EQ(crack["measurement"]["method"], "surface-draped-length");
    EXPECT_NEAR(crack["measurement"]["length"].get<double>() / (2 * a * r), 1.0, 0.005);
    // Statistics add up the surface figures, not the vertex ones.
    auto stats = json::parse(Connection(server.port()).send(http::verb::get, "/api/tilesets/wall/statistics").body());
    EXPECT_NEAR(stats["total"]["area"].get<double>(), m["area"].get<double>(), 1e-9);
    EXPECT_NEAR(stats["total"]["length"].get<double>(), crack["measurement"]["length"].get<double>(), 1e-9);
    // Point to point: straight, and along the wall between the two ends of the arc.
    const std::string from = std::to_string(r * std::sin(-a)) + "," + std::to_string(r * std::cos(-a)) + ",1";
    const std::string to = std::to_string(r * std::sin(a)) + "," + std::to_string(r * std::cos(a)) + ",1";
    auto d = json::parse(Connection(server.port()).send(http::verb::get, "/api/tilesets/wall/distance?from=" + from + "&to=" + to).body());
    EXPECT_NEAR(d["straight"].get<double>(), 2 * r * std::sin(a), 1e-4);
    EXPECT_NEAR(d["alongSurface"].get<double>() / (2 * a * r), 1.0, 0.005);
    EXPECT_EQ(Connection(server.port()).send(http::verb::get, "/api/tilesets/wall/distance?from=1,2&to=" + to).result_int(), 400);
    server.stop();
    fs::remove_all(dir);
}

// Geometry drawn in another frame (here 2 m off, as source coordinates sent without the origin)
// finds no surface under it: it is refused, naming its farthest vertex and how far it is, rather
// than stored with its flat area. A polygon within the tolerance is measured on the surface.
TEST(SurfaceMeasureHttp, GeometryOffTheSurfaceIsRefusedSayingHowFar) {
    const auto dir = fs::temp_directory_path() / ("tessera-off-surface-test-" + std::to_string(getpid()));
    fs::remove_all(dir);
    const double r = 5, a = 30 * kPi / 180;
    write_cylinder_tileset(dir / "tilesets/wall", r);
    write_file(dir / "tokens.json", R"([{"token": "t", "user": "surveyor", "role": "surveyor"}])");
    ServerProcess server({"--quiet", "--tilesets", (dir / "tilesets").string(), "--db", test_database(dir, "off.db"), "--port", "0",
                          "--tokens", (dir / "tokens.json").string()});
    ASSERT_NE(server.port(), 0) << server.line();
    auto post = [&](const std::string& concept_id, const std::string& value) {
        json an{{"body", {{{"purpose", "classifying"}, {"source", concept_id}}}},
                {"target", {{"selector", {{"type", "WktSelector"}, {"value", value}}}, {"state", {{"type", "TimeState"}, {"campaign", "2024"}}}}}};
        return Connection(server.port()).send(http::verb::post, "/api/tilesets/wall/annotations", {{"Authorization", "Bearer t"}}, an.dump());
    };
    // The patch of the first test moved 2 m along y: its middle vertices (angle 0) are 2 m out.
    std::string shifted = "POLYGON Z ((";
    for (int i = 0; i <= 12; ++i) shifted += coords(r * std::sin(-a + 2 * a * i / 12), r * std::cos(-a + 2 * a * i / 12) + 2, 0.5) + ", ";
    for (int i = 12; i >= 0; --i) shifted += coords(r * std::sin(-a + 2 * a * i / 12), r * std::cos(-a + 2 * a * i / 12) + 2, 2.5) + ", ";
    shifted += coords(r * std::sin(-a), r * std::cos(-a) + 2, 0.5) + "))";
    const auto refused = post("wwt0001:qijia", shifted);
    ASSERT_EQ(refused.result_int(), 400) << refused.body();
    const auto error = json::parse(refused.body());
    const auto& off = error["offSurface"];
    EXPECT_NEAR(off["distance"].get<double>(), 2.0, 1e-3) << error;
    EXPECT_TRUE(off["vertex"] == 7 || off["vertex"] == 20) << error;  // angle 0, bottom or top row (from 1)
    EXPECT_NEAR(off["point"][1].get<double>(), r + 2, 1e-6) << error;
    EXPECT_EQ(off["tolerance"], kOnSurfaceTolerance);
    const auto message = error["error"].get<std::string>();
    EXPECT_TRUE(message.starts_with("target.selector: vertex ")) << message;
    EXPECT_NE(message.find(" is 2.000 m from the surface"), std::string::npos) << message;
    // A crack drawn the same way is refused too.
    const auto line = post("wwt0001:liexi", "LINESTRING Z (" + coords(0, r + 2, 1) + ", " + coords(r * std::sin(a), r * std::cos(a) + 2, 1) + ")");
    ASSERT_EQ(line.result_int(), 400) << line.body();
    EXPECT_NEAR(json::parse(line.body())["offSurface"]["distance"].get<double>(), 2.0, 1e-3) << line.body();
    // Nothing was stored.
    EXPECT_EQ(json::parse(get(server.port(), "/api/tilesets/wall/annotations").body())["partOf"]["total"], 0);
    // 1 cm out, within the tolerance: measured on the surface.
    const auto close = post("wwt0001:qijia", cylinder_patch_wkt(r + 0.01, a, 0.5, 2.5, 12));
    ASSERT_EQ(close.result_int(), 201) << close.body();
    const auto m = json::parse(close.body())["measurement"];
    EXPECT_EQ(m["method"], "surface-draped-area") << m;
    EXPECT_NEAR(m["area"].get<double>() / (2 * a * r * 2), 1.0, 0.005) << m;
    server.stop();
    fs::remove_all(dir);
}

// A leaf tile that cannot be read leaves the annotation accepted but unmeasured, saying why,
// never with the flat area in place of the surface one.
TEST(SurfaceMeasureHttp, AnUnreadableTileIsSaidInsteadOfAFlatMeasure) {
    const auto dir = fs::temp_directory_path() / ("tessera-unreadable-tile-test-" + std::to_string(getpid()));
    fs::remove_all(dir);
    const double r = 5, a = 30 * kPi / 180;
    write_cylinder_tileset(dir / "tilesets/wall", r);
    write_file(dir / "tilesets/wall/tiles/0.glb", "not a glb");
    write_file(dir / "tilesets/wall/tiles/1.glb", "not a glb");
    write_file(dir / "tokens.json", R"([{"token": "t", "user": "surveyor", "role": "surveyor"}])");
    ServerProcess server({"--quiet", "--tilesets", (dir / "tilesets").string(), "--db", test_database(dir, "unreadable.db"), "--port", "0",
                          "--tokens", (dir / "tokens.json").string()});
    ASSERT_NE(server.port(), 0) << server.line();
    json an{{"body", {{{"purpose", "classifying"}, {"source", "wwt0001:qijia"}}}},
            {"target", {{"selector", {{"type", "WktSelector"}, {"value", cylinder_patch_wkt(r, a, 0.5, 2.5, 12)}}},
                        {"state", {{"type", "TimeState"}, {"campaign", "2024"}}}}}};
    const auto reply = Connection(server.port()).send(http::verb::post, "/api/tilesets/wall/annotations", {{"Authorization", "Bearer t"}}, an.dump());
    ASSERT_EQ(reply.result_int(), 201) << reply.body();
    const auto m = json::parse(reply.body())["measurement"];
    EXPECT_EQ(m["method"], "unmeasured") << m;
    EXPECT_TRUE(m["area"].is_null()) << m;
    EXPECT_NE(m["reason"].get<std::string>().find("the surface could not be loaded"), std::string::npos) << m;
    EXPECT_GT(m["vertexArea"].get<double>(), 0) << m;
    // Statistics do not count the flat area as measured.
    auto stats = json::parse(Connection(server.port()).send(http::verb::get, "/api/tilesets/wall/statistics").body());
    EXPECT_EQ(stats["total"]["area"], 0.0) << stats;
    server.stop();
    fs::remove_all(dir);
}

// A corrugated wall y = amplitude * sin(pi x) over x in [-0.5, 2.5], z in [0, 3], one Draco leaf.
void write_relief_tileset(const fs::path& dir, double amplitude) {
    const int columns = 300, rows = 30;
    tessera::TileContent content;
    for (int i = 0; i <= columns; ++i)
        for (int j = 0; j <= rows; ++j) {
            const double x = -0.5 + 3.0 * i / columns;
            content.positions.insert(content.positions.end(),
                                     {static_cast<float>(x), static_cast<float>(amplitude * std::sin(kPi * x)), static_cast<float>(3.0 * j / rows)});
        }
    for (int i = 0; i < columns; ++i)
        for (int j = 0; j < rows; ++j) {
            const auto a = static_cast<std::uint32_t>(i * (rows + 1) + j), b = a + static_cast<std::uint32_t>(rows + 1);
            content.indices.insert(content.indices.end(), {a, b, a + 1, a + 1, b, b + 1});
        }
    const auto glb = tessera::write_glb(content);
    write_file(dir / "tiles/wall.glb", std::string(glb.begin(), glb.end()));
    const json box{1, 0, 1.5, 1.5, 0, 0, 0, 1, 0, 0, 0, 1.5};
    write_file(dir / "tileset.json", json{{"asset", {{"version", "1.1"}}}, {"geometricError", 1.0},
                                          {"root", {{"boundingVolume", {{"box", box}}}, {"geometricError", 0.0}, {"refine", "REPLACE"},
                                                    {"content", {{"uri", "tiles/wall.glb"}}}}}}
                                         .dump());
}

// The area of that wall over x in [0, 2], z in [0.5, 2.5]: 2 * integral of sqrt(1 + (a pi cos pi x)^2) dx.
double relief_area(double amplitude) {
    const int n = 20000;
    double sum = 0;
    for (int i = 0; i <= n; ++i) {
        const double x = 2.0 * i / n, w = i == 0 || i == n ? 1 : i % 2 ? 4 : 2;
        sum += w * std::sqrt(1 + std::pow(amplitude * kPi * std::cos(kPi * x), 2));
    }
    return 2 * sum * (2.0 / n) / 3;
}

TEST(SurfaceMeasureHttp, MeasurementsFollowARebuiltTileset) {
    const auto dir = fs::temp_directory_path() / ("tessera-recompute-test-" + std::to_string(getpid()));
    fs::remove_all(dir);
    const auto wall = dir / "tilesets/relief";
    write_relief_tileset(wall, 0.2);
    write_file(dir / "tokens.json", R"([{"token": "s", "user": "li", "role": "surveyor"}, {"token": "a", "user": "root", "role": "admin"}])");
    ServerProcess server({"--quiet", "--tilesets", (dir / "tilesets").string(), "--db", test_database(dir, "recompute.db"), "--port", "0",
                          "--tokens", (dir / "tokens.json").string()});
    ASSERT_NE(server.port(), 0) << server.line();
    auto call = [&](http::verb verb, const std::string& target, const std::string& token = "", const std::optional<std::string>& body = std::nullopt) {
        std::vector<std::pair<std::string, std::string>> h;
        if (!token.empty()) h.emplace_back("Authorization", "Bearer " + token);
        return Connection(server.port()).send(verb, target, h, body);
    };
    const json a{{"body", {{{"purpose", "classifying"}, {"source", "wwt0001:qijia"}}}},
                 {"target", {{"selector", {{"type", "WktSelector"}, {"value", "POLYGON Z ((0 0 0.5, 2 0 0.5, 2 0 2.5, 0 0 2.5, 0 0 0.5))"}}},
                             {"state", {{"type", "TimeState"}, {"campaign", "2024"}}}}}};
    auto created = call(http::verb::post, "/api/tilesets/relief/annotations", "s", a.dump());
    ASSERT_EQ(created.result_int(), 201) << created.body();
    const auto location = header(created, http::field::location);
    const auto first = json::parse(created.body())["measurement"];
    EXPECT_EQ(first["method"], "surface-draped-area");
    EXPECT_NEAR(first["area"].get<double>() / relief_area(0.2), 1.0, 0.005) << first;

    // Rebuilt into the same folder with 2.5 times the relief: a read queues the annotation to be
    // measured again in the background and shows the stored measurement until that is done.
    auto rebuild = [&](double amplitude) {
        const auto next = dir / "tilesets/relief.partial";
        write_relief_tileset(next, amplitude);
        fs::remove_all(wall);
        fs::rename(next, wall);
    };
    rebuild(0.5);
    auto read = call(http::verb::get, location);
    ASSERT_EQ(read.result_int(), 200);
    EXPECT_EQ(json::parse(read.body())["measurement"]["tilesetVersion"], first["tilesetVersion"]);
    for (int attempt = 0; json::parse(read.body())["measurement"]["tilesetVersion"] == first["tilesetVersion"]; ++attempt) {
        ASSERT_LT(attempt, 200) << "not measured again in 10 s";
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
        read = call(http::verb::get, location);
    }
    const auto second = json::parse(read.body())["measurement"];
    EXPECT_NEAR(second["area"].get<double>() / relief_area(0.5), 1.0, 0.005) << second;
    EXPECT_GT(second["area"].get<double>(), 1.2 * first["area"].get<double>());
    EXPECT_NE(second["tilesetVersion"], first["tilesetVersion"]);
    EXPECT_NE(header(read, http::field::etag), header(created, http::field::etag));
    auto log = json::parse(call(http::verb::get, location + "/revisions").body());
    ASSERT_EQ(log["total"], 2);
    EXPECT_EQ(log["items"][1]["action"], "recompute");
    EXPECT_EQ(log["items"][1]["author"], "system");
    EXPECT_EQ(log["items"][1]["snapshot"]["measurement"]["area"], second["area"]);
    EXPECT_EQ(json::parse(call(http::verb::get, location).body())["measurement"], second);  // measured once per version

    // Again, recomputed by an admin before anyone reads it.
    rebuild(0.35);
    auto refused = call(http::verb::post, "/api/tilesets/relief/recompute", "s");
    EXPECT_EQ(refused.result_int(), 403);
    EXPECT_EQ(json::parse(refused.body())["requiredRole"], "admin");
    auto recomputed = call(http::verb::post, "/api/tilesets/relief/recompute", "a");
    ASSERT_EQ(recomputed.result_int(), 200) << recomputed.body();
    EXPECT_EQ(json::parse(recomputed.body())["recomputed"], 1);
    EXPECT_EQ(json::parse(call(http::verb::post, "/api/tilesets/relief/recompute", "a").body())["recomputed"], 0);  // up to date
    EXPECT_EQ(json::parse(call(http::verb::post, "/api/tilesets/relief/recompute", "a", R"({"all": true})").body())["recomputed"], 1);
    log = json::parse(call(http::verb::get, location + "/revisions").body());
    EXPECT_EQ(log["total"], 4);
    const auto third = log["items"][2]["snapshot"]["measurement"];
    EXPECT_NEAR(third["area"].get<double>() / relief_area(0.35), 1.0, 0.005) << third;
    auto stats = json::parse(call(http::verb::get, "/api/tilesets/relief/statistics").body());
    EXPECT_NEAR(stats["total"]["area"].get<double>(), third["area"].get<double>(), 1e-9);
    server.stop();
    fs::remove_all(dir);
}

}  // namespace
