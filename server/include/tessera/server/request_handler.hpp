#pragma once
// Maps one parsed HTTP request to one response: /api/*, /tilesets/<name>/<path>, and the web
// viewer for every other path. Thread-safe; one instance is shared by all sessions.
#include "tessera/server/annotation_api.hpp"
#include "tessera/server/database.hpp"
#include "tessera/server/file_cache.hpp"
#include "tessera/server/options.hpp"
#include "tessera/server/rate_limiter.hpp"
#include "tessera/server/shared_buffer_body.hpp"

#include <boost/beast/http.hpp>

#include <algorithm>
#include <atomic>
#include <filesystem>
#include <memory>
#include <ctime>
#include <mutex>
#include <shared_mutex>
#include <optional>
#include <string>
#include <unordered_map>
#include <utility>
#include <variant>

namespace tessera::server {

namespace http = boost::beast::http;

using Request = http::request<http::string_body>;
using StringResponse = http::response<http::string_body>;
using EmptyResponse = http::response<http::empty_body>;
using SharedResponse = http::response<SharedBufferBody>;

// Bytes [offset, offset + length) of a cached file, its file just checked unchanged: the session
// sends the header, then the bytes from the entry's memory or with sendfile(2) from its open
// file, each in as few calls as the socket takes. A plain GET of the whole file over HTTP/1.1 (no
// range, no validators, no gzip) uses the header prepared with the entry; other replies (ranges,
// HTTP/1.0) carry their own.
struct FileReply {
    std::shared_ptr<const CachedFile> file;
    bool keep_alive = true;
    std::uint64_t offset = 0, length = 0;
    std::optional<EmptyResponse> header;  // with Content-Length; decorated like any reply
};
// The bytes of a response header as sent: status line, fields, blank line.
std::string header_bytes(const http::response_header<>& header);
using Response = std::variant<StringResponse, EmptyResponse, SharedResponse, FileReply>;

// Limits the session applies while reading, and the handler for the target.
inline constexpr std::size_t kHeaderLimit = 16 * 1024;
inline constexpr std::size_t kBodyLimit = 1024 * 1024;
inline constexpr std::size_t kTargetLimit = 8 * 1024;

class RequestHandler {
public:
    // Throws std::runtime_error if the tilesets folder does not exist. Without a store (no --db)
    // the annotation API answers 503 and tiles and the viewer are served as usual.
    RequestHandler(const ServerOptions& options, AnnotationStore* store);

    Response handle(const Request& req);

    // API requests wait for SQLite (and the group commit): sessions run them on worker threads.
    static bool is_blocking(const Request& req);

    // 429 with Retry-After if the client (its bearer token, else `address`) is over its API read or
    // write rate; nullopt to go ahead. Static files are not limited.
    std::optional<Response> rate_limited(const Request& req, const std::string& address);

    // Error reply for requests that could not be parsed (no request to look at).
    StringResponse bad_request_response(http::status status, const std::string& message) const;

    std::size_t tileset_count() const;
    bool has_web_root() const { return web_root_.has_value(); }

private:
    Response handle_api(const Request& req, std::string_view path, std::string_view query);
    Response handle_static(const Request& req, std::string_view path);
    Response serve_file(const Request& req, const std::string& key, const std::filesystem::path& file,
                        const std::filesystem::path& root, const std::string& cache_control);
    // Whether the entry still is its file (see CachedFile).
    bool fresh(const CachedFile& file);
    Response serve_cached(const Request& req, const std::shared_ptr<const CachedFile>& file);
    // A GET of the whole file over HTTP/1.1 without validators or gzip: the prepared header fits.
    static bool plain_get(const Request& req, const CachedFile& file);
    std::string prepared_head(const CachedFile& file, bool keep_alive) const;
    StringResponse error(const Request& req, http::status status, const std::string& message, bool api,
                         const nlohmann::json& details = nlohmann::json::object()) const;
    StringResponse json_response(const Request& req, http::status status, std::string body) const;
    EmptyResponse options_response(const Request& req, const char* allow) const;
    void decorate(const Request& req, Response& res) const;
    // The fields every reply carries: version, Server, Connection, CORS (and Content-Length 0 when unset).
    template <class Message>
    void decorate_message(Message& msg, unsigned version, bool keep_alive) const;

    std::filesystem::path tilesets_root_;
    std::optional<std::filesystem::path> web_root_;
    std::string cors_origin_;
    std::string asset_cache_control_;
    AnnotationStore* store_;
    RateLimiter read_limit_, write_limit_;
    std::unique_ptr<AnnotationApi> annotations_;  // null without a store
    GzipCache gzip_cache_;
    ChangeWatch watch_;
    FileCache file_cache_;
};

}  // namespace tessera::server
