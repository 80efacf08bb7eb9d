#pragma once
// Maps one parsed HTTP request to one response: /api/*, /tilesets/<name>/<path>, and the web
// viewer for every other path. Thread-safe; one instance is shared by all sessions.
#include "tessera/server/annotation_api.hpp"
#include "tessera/server/database.hpp"
#include "tessera/server/file_span_body.hpp"
#include "tessera/server/options.hpp"

#include <boost/beast/http.hpp>

#include <filesystem>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <unordered_map>
#include <variant>

namespace tessera::server {

namespace http = boost::beast::http;

using Request = http::request<http::string_body>;
using StringResponse = http::response<http::string_body>;
using SpanResponse = http::response<FileSpanBody>;
using EmptyResponse = http::response<http::empty_body>;
using Response = std::variant<StringResponse, SpanResponse, EmptyResponse>;

// Limits the session applies while reading, and the handler for the target.
inline constexpr std::size_t kHeaderLimit = 16 * 1024;
inline constexpr std::size_t kBodyLimit = 1024 * 1024;
inline constexpr std::size_t kTargetLimit = 8 * 1024;

// Small gzip results kept in memory, keyed by file and ETag; cleared whole when full.
class GzipCache {
public:
    std::shared_ptr<const std::string> get(const std::string& key, const std::string& etag);
    void put(const std::string& key, const std::string& etag, std::shared_ptr<const std::string> data);

private:
    static constexpr std::size_t kBudget = 64 * 1024 * 1024;
    struct Entry {
        std::string etag;
        std::shared_ptr<const std::string> data;
    };
    std::mutex mutex_;
    std::unordered_map<std::string, Entry> entries_;
    std::size_t bytes_ = 0;
};

class RequestHandler {
public:
    // Throws std::runtime_error if the tilesets folder does not exist.
    RequestHandler(const ServerOptions& options, Database& db);

    Response handle(const Request& req);

    // Error reply for requests that could not be parsed (no request to look at).
    StringResponse bad_request_response(http::status status, const std::string& message) const;

    std::size_t tileset_count() const;
    bool has_web_root() const { return web_root_.has_value(); }

private:
    Response handle_api(const Request& req, std::string_view path, std::string_view query);
    Response handle_static(const Request& req, std::string_view path);
    Response serve_file(const Request& req, const std::filesystem::path& file, const std::string& cache_control);
    StringResponse error(const Request& req, http::status status, const std::string& message, bool api) const;
    StringResponse json_response(const Request& req, http::status status, std::string body) const;
    EmptyResponse options_response(const Request& req, const char* allow) const;
    void decorate(const Request& req, Response& res) const;

    std::filesystem::path tilesets_root_;
    std::optional<std::filesystem::path> web_root_;
    std::string cors_origin_;
    std::string asset_cache_control_;
    Database& db_;
    AnnotationApi annotations_;
    GzipCache gzip_cache_;
};

}  // namespace tessera::server
