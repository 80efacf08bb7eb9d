#include "tessera/server/request_handler.hpp"

#include "tessera/server/static_files.hpp"

#include <nlohmann/json.hpp>

#include <boost/beast/core/buffers_to_string.hpp>

#include <fcntl.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cerrno>
#include <stdexcept>

#ifndef TESSERA_VERSION
#define TESSERA_VERSION "unknown"
#endif

namespace tessera::server {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// Below this, gzip framing costs more than it saves; above, files are sent uncompressed
// rather than read whole into memory.
constexpr std::size_t kMinGzipBytes = 256;
constexpr std::uint64_t kMaxGzipBytes = 16 * 1024 * 1024;

constexpr const char* kStaticAllow = "GET, HEAD, OPTIONS";
// What the annotation API answers when the server runs without a store.
constexpr const char* kNoStore = "no annotation store: tessera-serve was started without --db FILE|URI, so it serves tiles and the viewer only";

// Read-only /api routes; each annotation route has its own Allow (AnnotationApi::allow), which
// is also what CORS preflights get as Access-Control-Allow-Methods.
constexpr const char* kApiAllow = "GET, HEAD, OPTIONS";

// Beast 1.74 hands out boost::string_view; the rest of the server speaks std::string_view.
std::string_view field(const http::fields& f, http::field name) {
    const auto v = f[name];
    return {v.data(), v.size()};
}

bool starts_with_segment(std::string_view path, std::string_view prefix) {
    return path == prefix || (path.starts_with(prefix) && path.size() > prefix.size() && path[prefix.size()] == '/');
}

std::string percent_encode_segment(std::string_view s) {
    static constexpr char kHex[] = "0123456789ABCDEF";
    std::string out;
    for (unsigned char c : s) {
        if (std::isalnum(c) || c == '-' || c == '_' || c == '.' || c == '~') {
            out += static_cast<char>(c);
        } else {
            out += '%';
            out += kHex[c >> 4];
            out += kHex[c & 15];
        }
    }
    return out;
}

void add_vary(http::fields& f, std::string_view token) {
    const auto current = field(f, http::field::vary);
    if (current.empty()) f.set(http::field::vary, std::string(token));
    else if (current.find(token) == std::string_view::npos) f.set(http::field::vary, std::string(current) + ", " + std::string(token));
}

// The first `size` bytes of an open file; nullopt if it has fewer or cannot be read.
std::optional<std::string> read_file(int fd, std::uint64_t size) {
    std::string data(size, '\0');
    for (std::size_t done = 0; done < size;) {
        const auto n = ::pread(fd, data.data() + done, size - done, static_cast<off_t>(done));
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) return std::nullopt;
        done += static_cast<std::size_t>(n);
    }
    return data;
}

// A quarter of the open-file limit for the cache's files: the rest serves connections and the
// database.
std::size_t cached_file_limit() {
    rlimit limit{};
    if (::getrlimit(RLIMIT_NOFILE, &limit) != 0 || limit.rlim_cur == RLIM_INFINITY) return 100'000;
    return std::clamp<std::size_t>(limit.rlim_cur / 4, 16, 100'000);
}

// HEAD gets the headers GET would have, Content-Length included, and no body.
EmptyResponse headers_only(const http::response_header<>& header, std::uint64_t content_length) {
    EmptyResponse res{header};
    res.content_length(content_length);
    return res;
}

std::vector<std::string> list_tilesets(const fs::path& root) {
    std::vector<std::string> names;
    std::error_code ec;
    for (fs::directory_iterator it(root, ec), end; !ec && it != end; it.increment(ec)) {
        const auto name = it->path().filename().string();
        if (name.empty() || name.front() == '.') continue;
        if (resolve_under(root, {name, "tileset.json"}).status == PathStatus::ok) names.push_back(name);
    }
    std::sort(names.begin(), names.end());
    return names;
}

fs::path checked_tilesets_root(const fs::path& folder) {
    std::error_code ec;
    auto root = fs::canonical(folder, ec);
    if (ec || !fs::is_directory(root)) throw std::runtime_error("--tilesets " + folder.string() + ": not a directory");
    return root;
}

// Whether `st` is still the file the cache entry was made from.
bool unchanged(const struct stat& st, const CachedFile& f) {
    return S_ISREG(st.st_mode) && static_cast<std::uint64_t>(st.st_ino) == f.inode && static_cast<std::uint64_t>(st.st_dev) == f.device &&
           static_cast<std::uint64_t>(st.st_size) == f.size &&
           static_cast<std::int64_t>(st.st_mtim.tv_sec) * 1'000'000'000 + st.st_mtim.tv_nsec == f.mtime_ns;
}

}  // namespace

std::string header_bytes(const http::response_header<>& header) {
    http::fields::writer writer(header, header.version(), header.result_int());
    return boost::beast::buffers_to_string(writer.get());
}

RequestHandler::RequestHandler(const ServerOptions& options, AnnotationStore* store)
    : cors_origin_(options.cors_origin),
      asset_cache_control_("public, max-age=" + std::to_string(options.max_age)),
      store_(store),
      read_limit_(options.rate_read),
      write_limit_(options.rate_write),
      annotations_(store ? std::make_unique<AnnotationApi>(options, *store, checked_tilesets_root(options.tilesets)) : nullptr),
      file_cache_(cached_file_limit()) {
    tilesets_root_ = checked_tilesets_root(options.tilesets);
    std::error_code ec;
    for (const auto& candidate : options.web.empty() ? default_web_roots() : std::vector<fs::path>{options.web}) {
        auto web = fs::canonical(candidate, ec);
        if (!ec && fs::is_directory(web)) {
            web_root_ = std::move(web);
            break;
        }
    }
}

bool RequestHandler::is_blocking(const Request& req) {
    const std::string_view target{req.target().data(), req.target().size()};
    return starts_with_segment(target.substr(0, target.find('?')), "/api");
}

std::optional<Response> RequestHandler::rate_limited(const Request& req, const std::string& address) {
    if (!is_blocking(req) || req.method() == http::verb::options) return std::nullopt;
    const bool read = req.method() == http::verb::get || req.method() == http::verb::head;
    auto& limit = read ? read_limit_ : write_limit_;
    if (!limit.enabled()) return std::nullopt;
    // Only a known token has a bucket of its own: any other string would be new state per request.
    const auto user = annotations_ ? annotations_->user_of(field(req, http::field::authorization)) : std::nullopt;
    const std::string client = user ? "user " + *user : "address " + address;
    const double wait = limit.take(client);
    if (wait <= 0) return std::nullopt;
    auto res = error(req, http::status::too_many_requests,
                     std::string("too many ") + (read ? "reads" : "writes") + "; retry after the Retry-After seconds", true);
    res.set(http::field::retry_after, std::to_string(static_cast<long>(std::ceil(wait))));
    Response out = std::move(res);
    decorate(req, out);
    return out;
}

std::size_t RequestHandler::tileset_count() const { return list_tilesets(tilesets_root_).size(); }

Response RequestHandler::handle(const Request& req) {
    const std::string_view target{req.target().data(), req.target().size()};
    Response res = [&]() -> Response {
        if (target.size() > kTargetLimit) return error(req, http::status::uri_too_long, "request target too long", false);
        if (target.empty() || target.front() != '/') return error(req, http::status::bad_request, "request target must be an absolute path", false);
        // RFC 9112 3.2: an HTTP/1.1 request has exactly one Host.
        const auto hosts = req.count(http::field::host);
        if ((req.version() >= 11 && hosts == 0) || hosts > 1)
            return error(req, http::status::bad_request, hosts ? "more than one Host header" : "HTTP/1.1 request without a Host header", false);
        const auto path = target.substr(0, target.find('?'));
        const auto query = target.find('?') == std::string_view::npos ? std::string_view() : target.substr(target.find('?') + 1);
        if (starts_with_segment(path, "/api")) return handle_api(req, path, query);
        return handle_static(req, path);
    }();
    // HEAD of anything built as a string body: same headers, no body.
    if (req.method() == http::verb::head) {
        if (auto* s = std::get_if<StringResponse>(&res)) {
            const auto size = s->body().size();
            res = headers_only(s->base(), size);
        }
    }
    decorate(req, res);
    return res;
}

template <class Message>
void RequestHandler::decorate_message(Message& msg, unsigned version, bool keep_alive) const {
    msg.version(version);
    msg.set(http::field::server, "tessera-serve/" TESSERA_VERSION);
    if (!msg.has_content_length() && msg.result() != http::status::not_modified && msg.result() != http::status::no_content)
        msg.content_length(0);
    msg.keep_alive(keep_alive);
    if (!cors_origin_.empty()) {
        msg.set(http::field::access_control_allow_origin, cors_origin_);
        msg.set(http::field::access_control_expose_headers, "ETag, Location, Content-Range, Content-Length, Content-Encoding");
        if (cors_origin_ != "*") add_vary(msg.base(), "Origin");
    }
}

void RequestHandler::decorate(const Request& req, Response& res) const {
    std::visit(
        [&](auto& msg) {
            if constexpr (!std::is_same_v<std::decay_t<decltype(msg)>, FileReply>)
                decorate_message(msg, req.version(), req.keep_alive());
            else if (msg.header)
                decorate_message(*msg.header, req.version(), req.keep_alive());  // else the entry's prepared header
        },
        res);
}

StringResponse RequestHandler::error(const Request& req, http::status status, const std::string& message, bool api,
                                     const json& details) const {
    StringResponse res{status, req.version()};
    if (api) {
        res.set(http::field::content_type, "application/json");
        res.set(http::field::cache_control, "no-store");
        json body{{"error", message}, {"status", static_cast<int>(status)}};
        body.update(details);
        res.body() = body.dump(-1, ' ', false, json::error_handler_t::replace);
    } else {
        res.set(http::field::content_type, "text/plain; charset=utf-8");
        res.body() = message + "\n";
    }
    res.prepare_payload();
    return res;
}

StringResponse RequestHandler::bad_request_response(http::status status, const std::string& message) const {
    StringResponse res{status, 11};
    res.set(http::field::server, "tessera-serve/" TESSERA_VERSION);
    res.set(http::field::content_type, "text/plain; charset=utf-8");
    res.body() = message + "\n";
    res.keep_alive(false);
    res.prepare_payload();
    return res;
}

StringResponse RequestHandler::json_response(const Request& req, http::status status, std::string body) const {
    StringResponse res{status, req.version()};
    res.set(http::field::content_type, "application/json");
    res.set(http::field::cache_control, "no-store");
    res.set(http::field::vary, "Accept-Encoding");
    if (body.size() >= kMinGzipBytes && accepts_gzip(field(req, http::field::accept_encoding))) {
        body = gzip_compress(body);
        res.set(http::field::content_encoding, "gzip");
    }
    res.body() = std::move(body);
    res.prepare_payload();
    return res;
}

EmptyResponse RequestHandler::options_response(const Request& req, const char* allow) const {
    EmptyResponse res{http::status::no_content, req.version()};
    res.set(http::field::allow, allow);
    const bool preflight = req.count(http::field::origin) && req.count(http::field::access_control_request_method);
    if (preflight && !cors_origin_.empty()) {
        res.set(http::field::access_control_allow_methods, allow);
        res.set(http::field::access_control_allow_headers,
                "Authorization, Content-Type, If-Match, If-None-Match, Range");
        res.set(http::field::access_control_max_age, "600");
    }
    return res;
}

Response RequestHandler::handle_api(const Request& req, std::string_view path, std::string_view query) {
    // Every /api reply is JSON, which holds only UTF-8: a path that is not is refused before
    // any part of it can reach a reply.
    const auto segments = decode_path_segments(path);
    if (!valid_utf8(path) || (segments && !std::all_of(segments->begin(), segments->end(), [](const auto& s) { return valid_utf8(s); })))
        return error(req, http::status::bad_request, "request path is not valid UTF-8", true);
    if (segments && segments->size() >= 2) {
        if (const char* allow = AnnotationApi::allow(*segments)) {
            if (req.method() == http::verb::options) return options_response(req, allow);
            const std::string allowed(allow);
            const std::string method(req.method_string());
            if (req.method() == http::verb::unknown || allowed.find(method) == std::string::npos ||
                (method == "HEAD" && allowed.find("GET") == std::string::npos)) {
                auto res = error(req, http::status::method_not_allowed, "method not allowed", true);
                res.set(http::field::allow, allow);
                return res;
            }
            if (!annotations_) return error(req, http::status::service_unavailable, kNoStore, true);
            try {
                auto reply = annotations_->handle(req, *segments, query);
                StringResponse res{reply.status, req.version()};
                if (!reply.content_type.empty()) res.set(http::field::content_type, reply.content_type);
                res.set(http::field::cache_control, "no-store");
                res.set(http::field::allow, allow);
                for (const auto& [name, value] : reply.headers) res.set(name, value);
                res.body() = std::move(reply.body);
                res.prepare_payload();
                return res;
            } catch (const ApiError& e) {
                auto res = error(req, e.status, e.what(), true, e.details);
                if (e.status == http::status::unauthorized) res.set(http::field::www_authenticate, "Bearer realm=\"tessera\"");
                return res;
            } catch (const StorageFull& e) {
                std::fprintf(stderr, "tessera-serve: %s %s: %s\n", std::string(req.method_string()).c_str(), std::string(path).c_str(), e.what());
                return error(req, http::status::insufficient_storage,
                             std::string("the annotation store is full, nothing was written: ") + e.what(), true);
            } catch (const std::exception& e) {
                std::fprintf(stderr, "tessera-serve: %s %s: %s\n", std::string(req.method_string()).c_str(),
                             std::string(path).c_str(), e.what());
                return error(req, http::status::internal_server_error, "internal error (see the server log)", true);
            }
        }
    }
    const bool known = path == "/api/health" || path == "/api/tilesets";
    if (!known) return error(req, http::status::not_found, "no such API route: " + std::string(path), true);
    if (req.method() == http::verb::options) return options_response(req, kApiAllow);
    if (req.method() != http::verb::get && req.method() != http::verb::head) {
        auto res = error(req, http::status::method_not_allowed, "method not allowed", true);
        res.set(http::field::allow, kApiAllow);
        return res;
    }
    if (path == "/api/health") {
        // What is checked: the schema can be read, and writes can go through (not read-only,
        // and the last write did not find the storage full).
        if (!store_) {
            const json body{{"status", "ok"}, {"version", TESSERA_VERSION}, {"db", nullptr}, {"annotations", kNoStore},
                            {"tilesets", tileset_count()}};
            return json_response(req, http::status::ok, body.dump());
        }
        const auto read = store_->check();
        const auto write = read == "ok" ? store_->check_write() : std::string("not checked: the database cannot be read");
        const bool ok = read == "ok" && write == "ok";
        json body{{"status", ok ? "ok" : "error"},
                  {"version", TESSERA_VERSION},
                  {"db", ok ? "ok" : read != "ok" ? read : write},
                  {"checks", {{"dbRead", read}, {"dbWrite", write}}},
                  {"tilesets", tileset_count()}};
        return json_response(req, ok ? http::status::ok : http::status::service_unavailable, body.dump());
    }
    json list = json::array();
    for (const auto& name : list_tilesets(tilesets_root_))
        list.push_back({{"name", name}, {"url", "/tilesets/" + percent_encode_segment(name) + "/tileset.json"}});
    // A folder name need not be UTF-8; its URL is exact, its name shown with U+FFFD.
    return json_response(req, http::status::ok, list.dump(-1, ' ', false, json::error_handler_t::replace));
}

Response RequestHandler::handle_static(const Request& req, std::string_view path) {
    if (req.method() == http::verb::options) return options_response(req, kStaticAllow);
    if (req.method() != http::verb::get && req.method() != http::verb::head) {
        auto res = error(req, http::status::method_not_allowed, "method not allowed", false);
        res.set(http::field::allow, kStaticAllow);
        return res;
    }
    // The cached answer for this URL path stands while the file it resolved to is unchanged.
    const std::string key(path);
    if (auto hit = file_cache_.get(key); hit && fresh(*hit)) {
        if (plain_get(req, *hit)) return FileReply{hit, req.keep_alive(), 0, hit->size, std::nullopt};
        return serve_cached(req, hit);
    }
    auto segments = decode_path_segments(path);
    if (!segments) return error(req, http::status::bad_request, "malformed or escaping path", false);

    const bool tileset = starts_with_segment(path, "/tilesets");
    const fs::path* root = nullptr;
    if (tileset) {
        segments->erase(segments->begin());
        root = &tilesets_root_;
    } else if (web_root_) {
        root = &*web_root_;
    } else {
        return error(req, http::status::not_found, "no web viewer folder configured (--web)", false);
    }
    auto resolved = resolve_under(*root, *segments);
    if (resolved.status == PathStatus::ok && !tileset && fs::is_directory(resolved.path)) {
        segments->push_back("index.html");
        resolved = resolve_under(*root, *segments);
    }
    switch (resolved.status) {
        case PathStatus::ok: break;
        case PathStatus::forbidden: return error(req, http::status::forbidden, "forbidden", false);
        case PathStatus::bad_request: return error(req, http::status::bad_request, "bad path", false);
        case PathStatus::not_found: return error(req, http::status::not_found, "not found", false);
    }
    // tileset.json (and external tileset JSON) and index.html change in place between builds;
    // everything else is revalidated after max-age.
    const auto ext = resolved.path.extension();
    const bool revalidate = (tileset && ext == ".json") || (!tileset && ext == ".html");
    return serve_file(req, key, resolved.path, *root, revalidate ? "no-cache" : asset_cache_control_);
}

Response RequestHandler::serve_file(const Request& req, const std::string& key, const fs::path& file, const fs::path& root,
                                    const std::string& cache_control) {
    auto entry = std::make_shared<CachedFile>();
    // Watched before the file is opened: a change after the open is reported, one before it is
    // what the open finds.
    const auto generation = watch_.generation();
    entry->watched = watch_.watch(file, root);
    entry->checked_at = generation;
    entry->fd = ::open(file.c_str(), O_RDONLY | O_CLOEXEC);
    if (entry->fd < 0 && errno == EACCES) return error(req, http::status::forbidden, "cannot read file", false);
    struct stat st {};
    if (entry->fd < 0 || ::fstat(entry->fd, &st) != 0 || !S_ISREG(st.st_mode)) return error(req, http::status::not_found, "not found", false);
    entry->file = file;
    entry->cache_control = cache_control;
    entry->type = std::string(mime_type(file.filename().string()));
    entry->compressible = is_compressible(entry->type);
    entry->size = static_cast<std::uint64_t>(st.st_size);
    entry->mtime_ns = static_cast<std::int64_t>(st.st_mtim.tv_sec) * 1'000'000'000 + st.st_mtim.tv_nsec;
    entry->mtime_s = st.st_mtim.tv_sec;
    entry->inode = static_cast<std::uint64_t>(st.st_ino);
    entry->device = static_cast<std::uint64_t>(st.st_dev);
    entry->etag = make_etag(entry->size, entry->mtime_ns);
    entry->last_modified = http_date(st.st_mtim.tv_sec);
    if (entry->size <= FileCache::kMemoryBytes) {
        auto data = read_file(entry->fd, entry->size);
        if (!data) return error(req, http::status::forbidden, "cannot read file", false);
        entry->data = std::make_shared<const std::string>(std::move(*data));
    }
    entry->head_keep_alive = prepared_head(*entry, true);
    entry->head_close = prepared_head(*entry, false);
    file_cache_.put(key, entry);
    return serve_cached(req, entry);
}

// The header serve_cached() and decorate() give a 200 with the whole file, as bytes.
std::string RequestHandler::prepared_head(const CachedFile& f, bool keep_alive) const {
    EmptyResponse h{http::status::ok, 11};
    h.set(http::field::content_type, f.type);
    h.set(http::field::etag, f.etag);
    h.set(http::field::last_modified, f.last_modified);
    h.set(http::field::cache_control, f.cache_control);
    h.set(http::field::accept_ranges, "bytes");
    if (f.compressible) h.set(http::field::vary, "Accept-Encoding");
    h.content_length(f.size);
    decorate_message(h, 11, keep_alive);
    return header_bytes(h.base());
}

bool RequestHandler::plain_get(const Request& req, const CachedFile& f) {
    return req.method() == http::verb::get && req.version() == 11 && !req.count(http::field::range) &&
           !req.count(http::field::if_none_match) && !req.count(http::field::if_modified_since) &&
           !(f.compressible && f.size >= kMinGzipBytes && accepts_gzip(field(req, http::field::accept_encoding)));
}

bool RequestHandler::fresh(const CachedFile& f) {
    const auto generation = watch_.generation();
    if (f.watched && f.checked_at == generation) return true;
    struct stat st {};
    if (::stat(f.file.c_str(), &st) != 0 || !unchanged(st, f)) return false;
    f.checked_at = generation;  // the count from before the stat: a change during it is seen next time
    return true;
}

Response RequestHandler::serve_cached(const Request& req, const std::shared_ptr<const CachedFile>& entry) {
    const CachedFile& f = *entry;
    const auto size = f.size;
    const auto range_header = field(req, http::field::range);
    const bool gzip = f.compressible && range_header.empty() && size >= kMinGzipBytes && size <= kMaxGzipBytes &&
                      accepts_gzip(field(req, http::field::accept_encoding));
    const std::string& identity_etag = f.etag;
    const std::string etag = gzip ? gzip_etag(identity_etag) : identity_etag;

    http::response_header<> header;
    header.version(req.version());
    header.set(http::field::content_type, f.type);
    header.set(http::field::etag, etag);
    header.set(http::field::last_modified, f.last_modified);
    header.set(http::field::cache_control, f.cache_control);
    header.set(http::field::accept_ranges, "bytes");
    if (f.compressible) header.set(http::field::vary, "Accept-Encoding");

    const auto inm = field(req, http::field::if_none_match);
    bool not_modified = false;
    if (!inm.empty()) {
        not_modified = if_none_match_matches(inm, etag);
    } else if (auto ims = parse_http_date(field(req, http::field::if_modified_since))) {
        not_modified = f.mtime_s <= *ims;
    }
    if (not_modified) {
        header.result(http::status::not_modified);
        return EmptyResponse{header};
    }

    const bool head = req.method() == http::verb::head;
    RangeResult range;
    // If-Range with a stale validator means "send it all" (RFC 9110 13.1.5).
    const auto if_range = field(req, http::field::if_range);
    if (!range_header.empty() && (if_range.empty() || if_range == identity_etag)) range = parse_range(range_header, size);

    if (range.status == RangeStatus::unsatisfiable) {
        auto res = error(req, http::status::range_not_satisfiable, "range not satisfiable", false);
        res.set(http::field::content_range, "bytes */" + std::to_string(size));
        return res;
    }
    // The bytes [first, first + length) of the entry, sent by the session.
    auto body = [&](std::uint64_t first, std::uint64_t length) -> Response {
        if (head) return headers_only(header, length);
        return FileReply{entry, req.keep_alive(), first, length, headers_only(header, length)};
    };
    if (range.status == RangeStatus::ok) {
        const auto length = range.range.last - range.range.first + 1;
        header.result(http::status::partial_content);
        header.set(http::field::content_range, "bytes " + std::to_string(range.range.first) + "-" +
                                                   std::to_string(range.range.last) + "/" + std::to_string(size));
        return body(range.range.first, length);
    }
    header.result(http::status::ok);
    if (gzip) {
        const auto cache_key = f.file.string();
        auto data = gzip_cache_.get(cache_key, etag);
        if (!data) {
            std::optional<std::string> raw;
            if (!f.data) raw = read_file(f.fd, size);
            if (!f.data && !raw) return error(req, http::status::forbidden, "cannot read file", false);
            data = std::make_shared<const std::string>(gzip_compress(f.data ? *f.data : *raw));
            gzip_cache_.put(cache_key, etag, data);
        }
        header.set(http::field::content_encoding, "gzip");
        if (head) return headers_only(header, data->size());
        SharedResponse res{header};
        res.body() = {data, 0, data->size()};
        res.content_length(data->size());
        return res;
    }
    return body(0, size);
}

}  // namespace tessera::server
