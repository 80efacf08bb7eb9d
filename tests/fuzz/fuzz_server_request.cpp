// libFuzzer target: the server's request path as a whole, in-process. The input is the bytes of
// one HTTP request; Beast's parser reads its header with the session's limit, the rest is its
// body, and RequestHandler::handle
// (URL decoding, query parsing, routing, the annotation API and its JSON, static files, ranges)
// answers it against a real SQLite store in a temporary folder and a tileset of one tile.
//
// handle() declares no exceptions and the session does not catch any: anything it throws ends
// the server, so here it is a crash too (nothing is caught). A 500 reply is one as well: the API
// turns exceptions it did not expect into "internal error", and no client bytes should reach one
// when the database is healthy.
#include "fuzz_support.hpp"

#include "tessera/glb_writer.hpp"
#include "tessera/server/annotation_store.hpp"
#include "tessera/server/request_handler.hpp"
#include "tessera/server/sha256.hpp"

#include <boost/beast/core.hpp>

#include <cctype>

using namespace tessera::server;
using tessera::fuzz::expect;
namespace fs = std::filesystem;
namespace beast = boost::beast;
using nlohmann::json;

namespace {

void write_text(const fs::path& file, const std::string& text) {
    fs::create_directories(file.parent_path());
    std::ofstream(file, std::ios::binary) << text;
}

// A 1 m square at z = 0 as the tileset's only leaf, so that annotations on it are measured.
void write_tileset(const fs::path& dir) {
    tessera::TileContent square;
    square.positions = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0};
    square.indices = {0, 1, 2, 0, 2, 3};
    const auto glb = tessera::write_glb(square);
    write_text(dir / "tiles/0.glb", std::string(glb.begin(), glb.end()));
    const json box = {0.5, 0.5, 0, 0.5, 0, 0, 0, 0.5, 0, 0, 0, 0.01};
    json leaf{{"boundingVolume", {{"box", box}}}, {"geometricError", 0.0}, {"content", {{"uri", "tiles/0.glb"}}}};
    json root{{"boundingVolume", {{"box", box}}}, {"geometricError", 0.5}, {"refine", "REPLACE"},
              {"children", json::array({leaf})}};
    const json tileset{{"asset", {{"version", "1.1"}}}, {"geometricError", 1.0}, {"root", root}};
    write_text(dir / "tileset.json", tileset.dump());
}

struct Server {
    std::unique_ptr<AnnotationStore> store;
    std::unique_ptr<RequestHandler> handler;
};

Server& server() {
    static Server s = [] {
        const auto dir = tessera::fuzz::scratch_dir();
        write_tileset(dir / "tilesets/site");
        write_text(dir / "web/index.html", "<!doctype html><title>viewer</title>\n");
        ServerOptions options;
        options.tilesets = dir / "tilesets";
        options.db = (dir / "annotations.sqlite").string();
        options.web = dir / "web";
        options.quiet = true;
        // The dictionary's "Authorization: Bearer fuzz-admin" and "Bearer fuzz-surveyor" reach the writes.
        options.tokens = {{sha256_hex("fuzz-admin"), "admin", Role::admin},
                          {sha256_hex("fuzz-surveyor"), "surveyor", Role::surveyor}};
        Server out;
        out.store = open_annotation_store(options.db);
        out.handler = std::make_unique<RequestHandler>(options, out.store.get());
        return out;
    }();
    return s;
}

// A reply Beast will write as given: no field value that could end the header early.
template <class Fields>
void expect_clean_fields(const Fields& fields) {
    for (const auto& f : fields)
        for (char c : f.value()) expect(c != '\r' && c != '\n' && c != '\0', "no CR, LF or NUL in a reply's field");
}

bool valid_utf8(const std::string& s) {
    try {
        (void)json(s).dump();
        return true;
    } catch (const json::type_error&) {
        return false;
    }
}

// %XX escapes decoded, '+' as a space: what the server's URL and query decoding make of it.
std::string percent_decoded(std::string_view s) {
    std::string out;
    for (std::size_t i = 0; i < s.size(); ++i) {
        if (s[i] == '%' && i + 2 < s.size() && std::isxdigit(static_cast<unsigned char>(s[i + 1])) &&
            std::isxdigit(static_cast<unsigned char>(s[i + 2]))) {
            out += static_cast<char>(std::stoi(std::string(s.substr(i + 1, 2)), nullptr, 16));
            i += 2;
        } else {
            out += s[i] == '+' ? ' ' : s[i];
        }
    }
    return out;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    auto& handler = *server().handler;
    // The header as the session's parser reads it; the bytes after it are the body, with the
    // Content-Length set to match, so that mutations of a JSON body reach the API at all.
    const auto text = tessera::fuzz::as_text(data, size);
    const auto header_end = text.find("\r\n\r\n");
    if (header_end == std::string_view::npos || size - header_end - 4 > kBodyLimit) return 0;
    http::request_parser<http::string_body> parser;
    parser.header_limit(kHeaderLimit);
    beast::error_code ec;
    parser.put(boost::asio::const_buffer(data, header_end + 4), ec);
    if (ec == http::error::need_more) ec = {};  // a body was announced: it is set below
    if (ec || !parser.is_header_done()) return 0;  // the session answers these from the parser's error alone
    Request req = parser.release();
    req.body() = std::string(text.substr(header_end + 4));
    if (!req.body().empty() || req.has_content_length() || req.chunked()) req.prepare_payload();

    // TESSERA_FUZZ_KNOWN_UTF8=1 lets a long run look past a known crash whose fix is pending
    // (regressions-pending/README.md): invalid UTF-8 of the target echoed into JSON
    // (type_error.316), thrown out of handle() or turned into a 500 inside the API.
    static const bool skip_known_utf8 = std::getenv("TESSERA_FUZZ_KNOWN_UTF8") != nullptr;
    const bool known_utf8 = skip_known_utf8 && !valid_utf8(percent_decoded({req.target().data(), req.target().size()}));
    Response res;
    try {
        res = handler.handle(req);
    } catch (const json::type_error& e) {
        if (!skip_known_utf8 || e.id != 316) throw;
        return 0;
    }
    if (known_utf8) return 0;
    if (auto* file = std::get_if<FileReply>(&res)) {
        expect(file->file != nullptr, "a file reply has its file");
        expect(file->offset + file->length <= file->file->size, "a file reply's bytes lie inside the file");
        if (file->header) expect_clean_fields(file->header->base());
        return 0;
    }
    if (auto* s = std::get_if<StringResponse>(&res)) {
        expect(s->result() != http::status::internal_server_error, "no 500 for any request");
        expect_clean_fields(s->base());
        const auto type = s->base()[http::field::content_type];
        const bool is_json = type.starts_with("application/") && type.find("json") != std::string_view::npos;
        if (is_json && s->base()[http::field::content_encoding].empty() && req.method() != http::verb::head)
            expect(json::accept(s->body()), "a JSON reply's body is JSON");
    } else if (auto* e = std::get_if<EmptyResponse>(&res)) {
        expect(e->result() != http::status::internal_server_error, "no 500 for any request");
        expect_clean_fields(e->base());
    } else if (auto* shared = std::get_if<SharedResponse>(&res)) {
        expect_clean_fields(shared->base());
        const auto& body = shared->body();
        expect(body.data && body.offset + body.length <= body.data->size(), "a shared reply's bytes lie inside its buffer");
    }
    return 0;
}
