// tessera-serve over real HTTP on loopback: the binary is started on --port 0 with a small
// generated tileset and web folder, and checked with a synchronous Beast client.
#include "test_database.hpp"

#include <nlohmann/json.hpp>
#include <gtest/gtest.h>
#include <zlib.h>

#include <chrono>
#include <map>
#include <thread>

namespace {

using namespace tessera::test;

std::string gunzip(const std::string& in) {
    z_stream zs{};
    inflateInit2(&zs, 15 + 16);
    std::string out(1 << 20, '\0');
    zs.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(in.data()));
    zs.avail_in = static_cast<uInt>(in.size());
    zs.next_out = reinterpret_cast<Bytef*>(out.data());
    zs.avail_out = static_cast<uInt>(out.size());
    const int rc = inflate(&zs, Z_FINISH);
    out.resize(zs.total_out);
    inflateEnd(&zs);
    return rc == Z_STREAM_END ? out : "<inflate failed>";
}


class Serve : public ::testing::Test {
protected:
    static void SetUpTestSuite() {
        dir_ = fs::temp_directory_path() / ("tessera-serve-test-" + std::to_string(getpid()));
        fs::remove_all(dir_);
        nlohmann::json tileset{{"asset", {{"version", "1.1"}}}, {"geometricError", 100.0},
                               {"root", {{"boundingVolume", {{"box", {0, 0, 0, 10, 0, 0, 0, 10, 0, 0, 0, 10}}}},
                                         {"geometricError", 10.0}, {"refine", "REPLACE"},
                                         {"content", {{"uri", "tiles/0.glb"}}}}}};
        tileset_json_ = tileset.dump(2) + std::string(400, ' ') + "\n";  // big enough to be gzipped
        write_file(dir_ / "tilesets/site/tileset.json", tileset_json_);
        glb_.resize(4096);
        for (std::size_t i = 0; i < glb_.size(); ++i) glb_[i] = static_cast<char>((i * 7 + 3) & 0xff);
        glb_.replace(0, 4, "glTF");
        write_file(dir_ / "tilesets/site/tiles/0.glb", glb_);
        write_file(dir_ / "tilesets/not-a-tileset/readme.txt", "no tileset.json here");
        write_file(dir_ / "web/index.html", "<!doctype html><title>Tessera</title>\n");
        write_file(dir_ / "web/app.js", "console.log('tessera');\n");
        write_file(dir_ / "secret/secret.txt", "TOP-SECRET");
        fs::create_directory_symlink(dir_ / "secret", dir_ / "tilesets/site/escape");
        fs::create_symlink(dir_ / "secret/secret.txt", dir_ / "tilesets/site/leak.txt");
        server_ = new ServerProcess({"--quiet", "--tilesets", (dir_ / "tilesets").string(), "--db", test_database(dir_, "t.db"),
                                     "--web", (dir_ / "web").string(), "--port", "0", "--threads", "2"});
    }
    static void TearDownTestSuite() {
        delete server_;
        fs::remove_all(dir_);
    }
    void SetUp() override { ASSERT_NE(server_->port(), 0) << "no listening line, got: " << server_->line(); }
    unsigned short port() const { return server_->port(); }

    static inline fs::path dir_;
    static inline std::string tileset_json_, glb_;
    static inline ServerProcess* server_ = nullptr;
};

TEST_F(Serve, HealthReportsDbAndTilesets) {
    auto r = get(port(), "/api/health");
    ASSERT_EQ(r.result_int(), 200);
    EXPECT_EQ(header(r, http::field::content_type), "application/json");
    EXPECT_EQ(header(r, http::field::cache_control), "no-store");
    auto j = nlohmann::json::parse(r.body());
    EXPECT_EQ(j["status"], "ok");
    EXPECT_EQ(j["db"], "ok");
    EXPECT_EQ(j["tilesets"], 1);
    EXPECT_TRUE(j["version"].is_string());
}

TEST_F(Serve, TilesetListHasNamesAndUrls) {
    auto r = get(port(), "/api/tilesets");
    ASSERT_EQ(r.result_int(), 200);
    auto j = nlohmann::json::parse(r.body());
    ASSERT_EQ(j.size(), 1u);
    EXPECT_EQ(j[0]["name"], "site");
    EXPECT_EQ(j[0]["url"], "/tilesets/site/tileset.json");
}

TEST_F(Serve, UnknownApiRouteIsJson404) {
    auto r = get(port(), "/api/nothing");
    EXPECT_EQ(r.result_int(), 404);
    auto j = nlohmann::json::parse(r.body());
    EXPECT_EQ(j["status"], 404);
    EXPECT_TRUE(j["error"].is_string());
}

TEST_F(Serve, TilesetJsonAndGlbWithTypesAndCaching) {
    auto t = get(port(), "/tilesets/site/tileset.json");
    ASSERT_EQ(t.result_int(), 200);
    EXPECT_EQ(header(t, http::field::content_type), "application/json");
    EXPECT_EQ(header(t, http::field::cache_control), "no-cache");
    EXPECT_EQ(t.body(), tileset_json_);
    auto g = get(port(), "/tilesets/site/tiles/0.glb");
    ASSERT_EQ(g.result_int(), 200);
    EXPECT_EQ(header(g, http::field::content_type), "model/gltf-binary");
    EXPECT_EQ(header(g, http::field::cache_control), "public, max-age=3600");
    EXPECT_FALSE(header(g, http::field::last_modified).empty());
    EXPECT_EQ(header(g, http::field::accept_ranges), "bytes");
    EXPECT_EQ(g.body(), glb_);
    EXPECT_EQ(get(port(), "/tilesets/site/tiles/missing.glb").result_int(), 404);
    EXPECT_EQ(get(port(), "/tilesets/site/tiles").result_int(), 404);  // no directory listings
}

TEST_F(Serve, WebViewerIndexAndAssets) {
    auto r = get(port(), "/");
    ASSERT_EQ(r.result_int(), 200);
    EXPECT_EQ(header(r, http::field::content_type), "text/html; charset=utf-8");
    EXPECT_NE(r.body().find("Tessera"), std::string::npos);
    auto js = get(port(), "/app.js?v=1");
    ASSERT_EQ(js.result_int(), 200);
    EXPECT_EQ(header(js, http::field::content_type), "text/javascript; charset=utf-8");
}

TEST_F(Serve, ETagAndIfNoneMatchGive304) {
    auto r = get(port(), "/tilesets/site/tiles/0.glb");
    const auto etag = header(r, http::field::etag);
    ASSERT_FALSE(etag.empty());
    EXPECT_EQ(etag.front(), '"');
    for (const std::string& inm : std::vector<std::string>{etag, "*", "\"other\", " + etag}) {
        auto c = get(port(), "/tilesets/site/tiles/0.glb", {{"If-None-Match", inm}});
        EXPECT_EQ(c.result_int(), 304) << inm;
        EXPECT_TRUE(c.body().empty());
        EXPECT_EQ(header(c, http::field::etag), etag);
    }
    EXPECT_EQ(get(port(), "/tilesets/site/tiles/0.glb", {{"If-None-Match", "\"other\""}}).result_int(), 200);
}

TEST_F(Serve, RangesGive206AndUnsatisfiable416) {
    const std::string url = "/tilesets/site/tiles/0.glb";
    auto r = get(port(), url, {{"Range", "bytes=10-19"}});
    ASSERT_EQ(r.result_int(), 206);
    EXPECT_EQ(r.body(), glb_.substr(10, 10));
    EXPECT_EQ(header(r, http::field::content_range), "bytes 10-19/4096");
    r = get(port(), url, {{"Range", "bytes=4000-"}});
    ASSERT_EQ(r.result_int(), 206);
    EXPECT_EQ(r.body(), glb_.substr(4000));
    EXPECT_EQ(header(r, http::field::content_range), "bytes 4000-4095/4096");
    r = get(port(), url, {{"Range", "bytes=-16"}});
    ASSERT_EQ(r.result_int(), 206);
    EXPECT_EQ(r.body(), glb_.substr(4096 - 16));
    r = get(port(), url, {{"Range", "bytes=5000-"}});
    EXPECT_EQ(r.result_int(), 416);
    EXPECT_EQ(header(r, http::field::content_range), "bytes */4096");
    r = get(port(), url, {{"Range", "bytes=0-1,5-6"}});  // multi-range: whole body
    EXPECT_EQ(r.result_int(), 200);
    EXPECT_EQ(r.body(), glb_);
}

TEST_F(Serve, HeadHasHeadersButNoBody) {
    Connection c(port());
    auto r = c.send(http::verb::head, "/tilesets/site/tiles/0.glb");
    EXPECT_EQ(r.result_int(), 200);
    EXPECT_EQ(header(r, http::field::content_length), "4096");
    EXPECT_EQ(header(r, http::field::content_type), "model/gltf-binary");
    EXPECT_TRUE(r.body().empty());
    // The connection is still in sync: a GET after the HEAD reads the right reply.
    auto h = c.send(http::verb::head, "/api/health");
    EXPECT_EQ(h.result_int(), 200);
    EXPECT_NE(header(h, http::field::content_length), "0");
    EXPECT_EQ(c.send(http::verb::get, "/tilesets/site/tiles/0.glb").body(), glb_);
}

TEST_F(Serve, GzipWhenAcceptedWithItsOwnETag) {
    const std::string url = "/tilesets/site/tileset.json";
    auto plain = get(port(), url);
    auto gz = get(port(), url, {{"Accept-Encoding", "gzip, deflate"}});
    ASSERT_EQ(gz.result_int(), 200);
    EXPECT_EQ(header(gz, http::field::content_encoding), "gzip");
    EXPECT_NE(header(gz, http::field::vary).find("Accept-Encoding"), std::string::npos);
    EXPECT_NE(header(gz, http::field::etag), header(plain, http::field::etag));
    EXPECT_LT(gz.body().size(), tileset_json_.size());
    EXPECT_EQ(gunzip(gz.body()), tileset_json_);
    // The gzip ETag revalidates the gzip variant.
    auto again = get(port(), url, {{"Accept-Encoding", "gzip"}, {"If-None-Match", header(gz, http::field::etag)}});
    EXPECT_EQ(again.result_int(), 304);
    // No gzip for ranges or binary tiles.
    auto ranged = get(port(), url, {{"Accept-Encoding", "gzip"}, {"Range", "bytes=0-9"}});
    EXPECT_EQ(ranged.result_int(), 206);
    EXPECT_TRUE(header(ranged, http::field::content_encoding).empty());
    EXPECT_EQ(ranged.body(), tileset_json_.substr(0, 10));
    auto glb = get(port(), "/tilesets/site/tiles/0.glb", {{"Accept-Encoding", "gzip"}});
    EXPECT_TRUE(header(glb, http::field::content_encoding).empty());
}

TEST_F(Serve, TraversalIsRefused) {
    for (const char* target : {"/tilesets/../secret/secret.txt", "/tilesets/site/%2e%2e/%2e%2e/secret/secret.txt",
                               "/tilesets/site%2f..%2f..%2fsecret%2fsecret.txt", "/tilesets/site/..\\..\\secret\\secret.txt",
                               "/tilesets/site/%5c..%5csecret.txt", "/tilesets/site/tileset.json%00.glb", "/../secret/secret.txt"}) {
        auto r = get(port(), target);
        EXPECT_EQ(r.result_int(), 400) << target;
        EXPECT_EQ(r.body().find("TOP-SECRET"), std::string::npos) << target;
    }
    for (const char* target : {"/tilesets/site/escape/secret.txt", "/tilesets/site/leak.txt"}) {
        auto r = get(port(), target);
        EXPECT_EQ(r.result_int(), 403) << target;
        EXPECT_EQ(r.body().find("TOP-SECRET"), std::string::npos) << target;
    }
}

TEST_F(Serve, OtherMethodsGive405WithAllow) {
    auto r = Connection(port()).send(http::verb::post, "/tilesets/site/tileset.json");
    EXPECT_EQ(r.result_int(), 405);
    EXPECT_EQ(header(r, http::field::allow), "GET, HEAD, OPTIONS");
    auto api = Connection(port()).send(http::verb::delete_, "/api/health");
    EXPECT_EQ(api.result_int(), 405);
    EXPECT_EQ(nlohmann::json::parse(api.body())["status"], 405);
}

TEST_F(Serve, KeepAliveServesTwoRequestsOnOneConnection) {
    Connection c(port());
    auto a = c.send(http::verb::get, "/api/health");
    EXPECT_TRUE(a.keep_alive());
    auto b = c.send(http::verb::get, "/tilesets/site/tiles/0.glb");
    EXPECT_EQ(a.result_int(), 200);
    EXPECT_EQ(b.result_int(), 200);
    EXPECT_EQ(b.body(), glb_);
}

TEST_F(Serve, MalformedRequestsAreAnsweredAndServerSurvives) {
    EXPECT_TRUE(Connection(port()).raw("GARBAGE\r\n\r\n").starts_with("HTTP/1.1 400"));
    EXPECT_TRUE(Connection(port()).raw("GET /x HTTP/9.9\r\n\r\n").starts_with("HTTP/1.1 400"));
    const std::string big_header = "GET / HTTP/1.1\r\nHost: x\r\nX-Big: " + std::string(20000, 'a') + "\r\n\r\n";
    EXPECT_TRUE(Connection(port()).raw(big_header).starts_with("HTTP/1.1 431"));
    EXPECT_EQ(get(port(), "/" + std::string(9000, 'a')).result_int(), 414);
    Connection(port()).write_only("GET / HT");  // cut off mid-request, then closed
    EXPECT_EQ(get(port(), "/api/health").result_int(), 200);
}

// After the first request the file is cached and later plain GETs take the prepared path (the
// header made once, the body sent with sendfile); both must give the same reply.
TEST_F(Serve, CachedFilesGiveTheSameHeadersAndBytesEveryTime) {
    std::string big(3 * 1024 * 1024 + 17, '\0');  // more than a socket buffer takes at once
    for (std::size_t i = 0; i < big.size(); ++i) big[i] = static_cast<char>((i * 131 + i / 4096) & 0xff);
    write_file(dir_ / "tilesets/site/tiles/big.glb", big);
    auto headers_of = [](const Reply& r) {
        std::map<std::string, std::string> out;
        for (const auto& f : r) out[std::string(f.name_string())] = std::string(f.value());
        return out;
    };
    for (const char* url : {"/tilesets/site/tiles/0.glb", "/tilesets/site/tiles/big.glb", "/tilesets/site/tileset.json"}) {
        Connection c(port());
        const auto first = c.send(http::verb::get, url);
        ASSERT_EQ(first.result_int(), 200) << url;
        for (int i = 0; i < 3; ++i) {
            const auto again = c.send(http::verb::get, url);
            ASSERT_EQ(again.result_int(), 200) << url;
            EXPECT_EQ(headers_of(again), headers_of(first)) << url;
            EXPECT_EQ(again.body(), first.body()) << url;
        }
        EXPECT_EQ(first.body(), std::string(url).ends_with("big.glb") ? big : std::string(url).ends_with("0.glb") ? glb_ : tileset_json_);
    }
    // Connection: close is honoured on that path, and the server closes after the reply.
    Connection c(port());
    c.send(http::verb::get, "/tilesets/site/tiles/0.glb");
    const auto raw = c.raw("GET /tilesets/site/tiles/0.glb HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n");
    EXPECT_NE(raw.find("Connection: close\r\n"), std::string::npos);
    EXPECT_TRUE(raw.ends_with(glb_)) << raw.size();
    // A file rewritten in place, same size, is served new at once.
    auto changed = big;
    changed[12345] = static_cast<char>(changed[12345] + 1);
    write_file(dir_ / "tilesets/site/tiles/big.glb", changed);
    EXPECT_EQ(get(port(), "/tilesets/site/tiles/big.glb").body(), changed);
    fs::remove(dir_ / "tilesets/site/tiles/big.glb");
    EXPECT_EQ(get(port(), "/tilesets/site/tiles/big.glb").result_int(), 404);
}

// Bytes that differ at every offset of a long file, so a wrong offset cannot pass.
std::string pattern(std::size_t size, unsigned seed) {
    std::string out(size, '\0');
    for (std::size_t i = 0; i < size; ++i) out[i] = static_cast<char>((i * 131 + i / 4099 + seed) & 0xff);
    return out;
}

// The builder replaces files by rename: the cache entry (which keeps its old file open) must give
// way to the new file at once, whole and in ranges.
TEST_F(Serve, FileReplacedByRenameIsServedNew) {
    const auto file = dir_ / "tilesets/site/tiles/renamed.glb";
    for (std::size_t size : {std::size_t(3000), std::size_t(200'000), std::size_t(5 * 1024 * 1024 + 3)}) {
        const auto before = pattern(size, 1), after = pattern(size, 2);
        write_file(file, before);
        Connection c(port());
        EXPECT_EQ(c.send(http::verb::get, "/tilesets/site/tiles/renamed.glb").body(), before) << size;
        EXPECT_EQ(c.send(http::verb::get, "/tilesets/site/tiles/renamed.glb").body(), before) << size;
        write_file(dir_ / "tilesets/site/tiles/renamed.glb.partial", after);
        fs::rename(dir_ / "tilesets/site/tiles/renamed.glb.partial", file);
        EXPECT_EQ(c.send(http::verb::get, "/tilesets/site/tiles/renamed.glb").body(), after) << size;
        EXPECT_EQ(c.send(http::verb::get, "/tilesets/site/tiles/renamed.glb", {{"Range", "bytes=1000-1999"}}).body(),
                  after.substr(1000, 1000))
            << size;
        EXPECT_EQ(get(port(), "/tilesets/site/tiles/renamed.glb").body(), after) << size;
    }
    fs::remove(file);
}

// A write through a hard link outside the served folders is seen too (only the file's own watch
// reports it).
TEST_F(Serve, FileWrittenThroughAHardLinkIsServedNew) {
    const auto file = dir_ / "tilesets/site/tiles/linked.glb";
    const auto before = pattern(100'000, 5), after = pattern(100'000, 6);
    write_file(file, before);
    fs::create_directories(dir_ / "elsewhere");
    fs::create_hard_link(file, dir_ / "elsewhere/linked.glb");
    Connection c(port());
    EXPECT_EQ(c.send(http::verb::get, "/tilesets/site/tiles/linked.glb").body(), before);
    const auto old = c.send(http::verb::get, "/tilesets/site/tiles/linked.glb");
    EXPECT_EQ(old.body(), before);
    std::this_thread::sleep_for(std::chrono::milliseconds(10));  // a modification time of its own
    write_file(dir_ / "elsewhere/linked.glb", after);
    // The open file shows the new bytes either way; the ETag tells whether the change was seen.
    const auto now = c.send(http::verb::get, "/tilesets/site/tiles/linked.glb");
    EXPECT_EQ(now.body(), after);
    EXPECT_NE(header(now, http::field::etag), header(old, http::field::etag));
    fs::remove(file);
    fs::remove(dir_ / "elsewhere/linked.glb");
}

// Files above the in-memory size go out with sendfile from the entry's open file: every range
// must be exactly its bytes, and HTTP/1.0 gets the whole file with its own header.
TEST_F(Serve, RangesOfALargeFileAreExact) {
    const auto big = pattern(6 * 1024 * 1024 + 11, 3);
    write_file(dir_ / "tilesets/site/tiles/large.glb", big);
    const std::string url = "/tilesets/site/tiles/large.glb";
    Connection c(port());
    EXPECT_EQ(c.send(http::verb::get, url).body(), big);
    const auto size = std::to_string(big.size());
    struct Case {
        std::string range;
        std::size_t first, length;
    };
    for (const auto& [range, first, length] : std::vector<Case>{{"bytes=0-0", 0, 1},
                                                                {"bytes=1234567-3456789", 1234567, 3456789 - 1234567 + 1},
                                                                {"bytes=6000000-", 6000000, big.size() - 6000000},
                                                                {"bytes=-70000", big.size() - 70000, 70000},
                                                                {"bytes=0-99999999", 0, big.size()}}) {
        auto r = c.send(http::verb::get, url, {{"Range", range}});
        ASSERT_EQ(r.result_int(), 206) << range;
        EXPECT_EQ(header(r, http::field::content_range),
                  "bytes " + std::to_string(first) + "-" + std::to_string(first + length - 1) + "/" + size)
            << range;
        EXPECT_EQ(header(r, http::field::content_length), std::to_string(length)) << range;
        EXPECT_TRUE(r.body() == big.substr(first, length)) << range;
    }
    const auto raw = Connection(port()).raw("GET " + url + " HTTP/1.0\r\n\r\n");
    EXPECT_TRUE(raw.starts_with("HTTP/1.0 200 OK\r\n")) << raw.substr(0, 100);
    EXPECT_NE(raw.find("Content-Length: " + size + "\r\n"), std::string::npos);
    EXPECT_TRUE(raw.ends_with(big));
    fs::remove(dir_ / "tilesets/site/tiles/large.glb");
}

// Clients that go away in the middle of large replies: the server keeps running and holds no
// more descriptors than before (the cached file's own stays open).
TEST_F(Serve, ClientsClosingMidTransferLeakNothing) {
    const auto big = pattern(24 * 1024 * 1024, 4);  // more than the socket buffers hold
    write_file(dir_ / "tilesets/site/tiles/huge.glb", big);
    const std::string url = "/tilesets/site/tiles/huge.glb";
    ASSERT_EQ(get(port(), url).body(), big);
    const auto fd_dir = fs::path("/proc") / std::to_string(server_->pid()) / "fd";
    auto open_fds = [&] { return std::distance(fs::directory_iterator(fd_dir), fs::directory_iterator()); };
    const auto before = open_fds();
    for (int i = 0; i < 20; ++i) {
        Connection c(port());
        c.write_only("GET " + url + " HTTP/1.1\r\nHost: x\r\n\r\n");
        EXPECT_GT(c.read_some(1 << 16), 0u);
        if (i % 2) c.reset();  // else a plain close; the rest of the reply is refused either way
    }
    auto after = open_fds();
    for (int i = 0; i < 100 && after > before; ++i) {
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
        after = open_fds();
    }
    EXPECT_EQ(after, before);
    EXPECT_EQ(get(port(), url).body(), big);
    fs::remove(dir_ / "tilesets/site/tiles/huge.glb");
}

TEST_F(Serve, NoCorsHeadersUnlessConfigured) {
    auto r = get(port(), "/api/health", {{"Origin", "https://example.org"}});
    EXPECT_TRUE(header(r, http::field::access_control_allow_origin).empty());
}

class ServeConfigured : public Serve {};

TEST_F(ServeConfigured, CorsHeadersAndPreflight) {
    ServerProcess cors({"--quiet", "--tilesets", (dir_ / "tilesets").string(), "--db", (dir_ / "cors.db").string(),
                        "--web", (dir_ / "web").string(), "--port", "0", "--cors-origin", "https://example.org"});
    ASSERT_NE(cors.port(), 0) << cors.line();
    auto r = get(cors.port(), "/tilesets/site/tiles/0.glb", {{"Origin", "https://example.org"}});
    EXPECT_EQ(header(r, http::field::access_control_allow_origin), "https://example.org");
    EXPECT_NE(header(r, http::field::access_control_expose_headers).find("ETag"), std::string::npos);
    EXPECT_NE(header(r, http::field::access_control_expose_headers).find("Content-Range"), std::string::npos);
    EXPECT_NE(header(r, http::field::vary).find("Origin"), std::string::npos);
    auto p = Connection(cors.port()).send(http::verb::options, "/tilesets/site/tiles/0.glb",
                                          {{"Origin", "https://example.org"}, {"Access-Control-Request-Method", "GET"},
                                           {"Access-Control-Request-Headers", "range"}});
    EXPECT_EQ(p.result_int(), 204);
    EXPECT_EQ(header(p, http::field::access_control_allow_origin), "https://example.org");
    EXPECT_NE(header(p, http::field::access_control_allow_methods).find("GET"), std::string::npos);
    const auto allowed = header(p, http::field::access_control_allow_headers);
    for (const char* h : {"Range", "If-None-Match", "If-Match", "Authorization"})
        EXPECT_NE(allowed.find(h), std::string::npos) << h;
    EXPECT_EQ(cors.stop(), 0);
}

TEST_F(ServeConfigured, ConfigFileSuppliesOptionsAndFlagsOverrideIt) {
    const auto config = dir_ / "serve.json";
    std::ofstream(config) << nlohmann::json{{"tilesets", (dir_ / "tilesets").string()}, {"db", (dir_ / "cfg.db").string()},
                                            {"web", (dir_ / "web").string()}, {"port", 0}, {"max-age", 60}, {"quiet", true}}
                                 .dump();
    ServerProcess from_config({"--config", config.string()});
    ASSERT_NE(from_config.port(), 0) << from_config.line();
    auto r = get(from_config.port(), "/tilesets/site/tiles/0.glb");
    EXPECT_EQ(r.result_int(), 200);
    EXPECT_EQ(header(r, http::field::cache_control), "public, max-age=60");
    ServerProcess overridden({"--config", config.string(), "--max-age", "120"});
    ASSERT_NE(overridden.port(), 0) << overridden.line();
    EXPECT_EQ(header(get(overridden.port(), "/tilesets/site/tiles/0.glb"), http::field::cache_control), "public, max-age=120");
}

TEST_F(ServeConfigured, SigtermShutsDownCleanly) {
    ServerProcess s({"--quiet", "--tilesets", (dir_ / "tilesets").string(), "--db", (dir_ / "stop.db").string(), "--port", "0"});
    ASSERT_NE(s.port(), 0) << s.line();
    Connection idle(s.port());  // an open keep-alive connection must not block shutdown
    EXPECT_EQ(get(s.port(), "/api/health").result_int(), 200);
    EXPECT_EQ(s.stop(), 0);
}

TEST_F(ServeConfigured, BadTilesetsFolderFailsWithoutListening) {
    ServerProcess s({"--quiet", "--tilesets", (dir_ / "nope").string(), "--db", (dir_ / "bad.db").string(), "--port", "0"});
    EXPECT_EQ(s.port(), 0);
    EXPECT_EQ(s.stop(), 1);
}

}  // namespace
