// Unit tests of the pieces behind static serving: ranges, validators, paths, options.
#include "tessera/server/options.hpp"
#include "tessera/server/static_files.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

using namespace tessera::server;

TEST(ParseRange, ClosedOpenAndSuffixForms) {
    auto r = parse_range("bytes=10-19", 100);
    ASSERT_EQ(r.status, RangeStatus::ok);
    EXPECT_EQ(r.range.first, 10u);
    EXPECT_EQ(r.range.last, 19u);
    r = parse_range("bytes=90-", 100);
    ASSERT_EQ(r.status, RangeStatus::ok);
    EXPECT_EQ(r.range.first, 90u);
    EXPECT_EQ(r.range.last, 99u);
    r = parse_range("bytes=-10", 100);
    ASSERT_EQ(r.status, RangeStatus::ok);
    EXPECT_EQ(r.range.first, 90u);
    EXPECT_EQ(r.range.last, 99u);
    r = parse_range("bytes=-500", 100);  // longer suffix than the file: the whole file
    ASSERT_EQ(r.status, RangeStatus::ok);
    EXPECT_EQ(r.range.first, 0u);
    r = parse_range("bytes=50-5000", 100);  // last clamps to the end
    ASSERT_EQ(r.status, RangeStatus::ok);
    EXPECT_EQ(r.range.last, 99u);
}

TEST(ParseRange, UnsatisfiableAndIgnored) {
    EXPECT_EQ(parse_range("bytes=100-", 100).status, RangeStatus::unsatisfiable);
    EXPECT_EQ(parse_range("bytes=-0", 100).status, RangeStatus::unsatisfiable);
    EXPECT_EQ(parse_range("bytes=0-", 0).status, RangeStatus::unsatisfiable);
    EXPECT_EQ(parse_range("bytes=0-1,5-6", 100).status, RangeStatus::none);
    EXPECT_EQ(parse_range("items=0-1", 100).status, RangeStatus::none);
    EXPECT_EQ(parse_range("bytes=5-1", 100).status, RangeStatus::none);
    EXPECT_EQ(parse_range("bytes=a-b", 100).status, RangeStatus::none);
    EXPECT_EQ(parse_range("bytes=99999999999999999999999-", 100).status, RangeStatus::none);
}

TEST(Validators, IfNoneMatchListsStarAndWeak) {
    const std::string etag = make_etag(10, 20);
    EXPECT_TRUE(if_none_match_matches(etag, etag));
    EXPECT_TRUE(if_none_match_matches("*", etag));
    EXPECT_TRUE(if_none_match_matches("\"x\", " + etag, etag));
    EXPECT_TRUE(if_none_match_matches("W/" + etag, etag));
    EXPECT_FALSE(if_none_match_matches("\"x\", \"y\"", etag));
    EXPECT_NE(gzip_etag(etag), etag);
    EXPECT_EQ(gzip_etag("\"a\""), "\"a-gz\"");
}

TEST(Validators, HttpDateRoundTrip) {
    EXPECT_EQ(http_date(784111777), "Sun, 06 Nov 1994 08:49:37 GMT");
    EXPECT_EQ(parse_http_date("Sun, 06 Nov 1994 08:49:37 GMT"), std::optional<std::time_t>(784111777));
    EXPECT_FALSE(parse_http_date("yesterday"));
}

TEST(AcceptEncoding, GzipTokensAndQZero) {
    EXPECT_TRUE(accepts_gzip("gzip"));
    EXPECT_TRUE(accepts_gzip("br, gzip;q=0.8, deflate"));
    EXPECT_TRUE(accepts_gzip("*"));
    EXPECT_FALSE(accepts_gzip("gzip;q=0"));
    EXPECT_FALSE(accepts_gzip("br, deflate"));
    EXPECT_FALSE(accepts_gzip(""));
}

TEST(MimeType, KnownAndDefault) {
    EXPECT_EQ(mime_type("tileset.json"), "application/json");
    EXPECT_EQ(mime_type("a/b/0.GLB"), "model/gltf-binary");
    EXPECT_EQ(mime_type("x.gltf"), "model/gltf+json");
    EXPECT_EQ(mime_type("t.ktx2"), "image/ktx2");
    EXPECT_EQ(mime_type("t.webp"), "image/webp");
    EXPECT_EQ(mime_type("index.html"), "text/html; charset=utf-8");
    EXPECT_EQ(mime_type("m.wasm"), "application/wasm");
    EXPECT_EQ(mime_type("0.subtree"), "application/octet-stream");
    EXPECT_EQ(mime_type("noext"), "application/octet-stream");
    EXPECT_EQ(mime_type("dir.d/noext"), "application/octet-stream");
    EXPECT_TRUE(is_compressible("application/json"));
    EXPECT_FALSE(is_compressible("model/gltf-binary"));
}

TEST(DecodePath, SegmentsAndRefusals) {
    auto s = decode_path_segments("/tilesets/a%20b//c.json");
    ASSERT_TRUE(s);
    EXPECT_EQ(*s, (std::vector<std::string>{"tilesets", "a b", "c.json"}));
    for (const char* bad : {"/a/../b", "/a/%2e%2e/b", "/a/%2E%2e/b", "/a%2fb", "/a%2Fb", "/a\\b", "/a%5cb",
                            "/a%00b", "/a/./b", "/a%zz", "/a%2", "relative"})
        EXPECT_FALSE(decode_path_segments(bad)) << bad;
}

TEST(ResolveUnder, SymlinkOutOfRootIsForbidden) {
    namespace fs = std::filesystem;
    const auto base = fs::temp_directory_path() / ("tessera-resolve-" + std::to_string(::getpid()));
    fs::remove_all(base);
    fs::create_directories(base / "root" / "sub");
    fs::create_directories(base / "root-other");
    std::ofstream(base / "root" / "sub" / "f.txt") << "x";
    std::ofstream(base / "root-other" / "g.txt") << "y";
    fs::create_symlink(base / "root-other", base / "root" / "out");
    fs::create_symlink(base / "root" / "sub", base / "root" / "in");
    const auto root = fs::canonical(base / "root");
    EXPECT_EQ(resolve_under(root, {"sub", "f.txt"}).status, PathStatus::ok);
    EXPECT_EQ(resolve_under(root, {"in", "f.txt"}).status, PathStatus::ok);
    EXPECT_EQ(resolve_under(root, {"out", "g.txt"}).status, PathStatus::forbidden);
    EXPECT_EQ(resolve_under(root, {"missing"}).status, PathStatus::not_found);
    EXPECT_EQ(resolve_under(root, {".hidden"}).status, PathStatus::not_found);
    fs::remove_all(base);
}

TEST(Options, RequiredFlagsHelpAndConfigOverride) {
    EXPECT_EQ(parse_options({"--help"}).exit_code, 0);
    EXPECT_FALSE(parse_options({"--help"}).options);
    auto missing = parse_options({"--tilesets", "t", "--db", "d"});
    EXPECT_EQ(missing.exit_code, 2);
    EXPECT_NE(missing.message.find("--port"), std::string::npos);

    const auto config = std::filesystem::temp_directory_path() / ("tessera-opts-" + std::to_string(::getpid()) + ".json");
    std::ofstream(config) << R"({"tilesets": "ts", "db": "x.db", "port": 9000, "max-age": 60, "cors-origin": "*"})";
    auto parsed = parse_options({"--config", config.string(), "--port", "0"});
    ASSERT_TRUE(parsed.options) << parsed.message;
    EXPECT_EQ(parsed.options->tilesets, "ts");
    EXPECT_EQ(parsed.options->port, 0);
    EXPECT_EQ(parsed.options->max_age, 60u);
    EXPECT_EQ(parsed.options->cors_origin, "*");
    EXPECT_EQ(parsed.options->host, "127.0.0.1");

    std::ofstream(config) << R"({"tilesets": "ts", "db": "x.db", "port": 1, "colour": "red"})";
    auto unknown = parse_options({"--config", config.string()});
    EXPECT_EQ(unknown.exit_code, 2);
    EXPECT_NE(unknown.message.find("colour"), std::string::npos);
    std::filesystem::remove(config);
}

TEST(Options, ShippedDefaultConfigParses) {
    auto parsed = parse_options({"--config", TESSERA_SOURCE_DIR "/configs/tessera-serve.json"});
    ASSERT_TRUE(parsed.options) << parsed.message;
    EXPECT_EQ(parsed.options->port, 8080);
    EXPECT_EQ(parsed.options->web, "web/dist");
}
