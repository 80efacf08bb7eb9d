#pragma once
// Maps one parsed HTTP request to one response: /api/*, /tilesets/<name>/<path>, and the web
// viewer for every other path. Thread-safe; one instance is shared by all sessions.
#include "tessera/server/annotation_api.hpp"
#include "tessera/server/database.hpp"
#include "tessera/server/options.hpp"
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
struct CachedFile;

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

// Tells, without a path lookup per request, whether any cached file may have changed: inotify
// watches each cached file and every folder above it up to its root, and any event advances a
// counter. generation() first applies what the kernel has queued
// (one ioctl(FIONREAD) when nothing is), so a change made before a request arrived is always
// seen. Folders on filesystems whose changes may come from other machines (NFS, SMB, FUSE …),
// where inotify reports nothing, are not watched.
class ChangeWatch {
public:
    ChangeWatch();
    ~ChangeWatch();
    ChangeWatch(const ChangeWatch&) = delete;
    ChangeWatch& operator=(const ChangeWatch&) = delete;

    std::uint64_t generation();
    // Watches `file` and the folders above it up to `root`; false if one cannot be (then the
    // caller checks the file on every request).
    bool watch(const std::filesystem::path& file, const std::filesystem::path& root);

private:
    int fd_ = -1;
    std::atomic<std::uint64_t> generation_{1};
    std::atomic<bool> draining_{false};
    std::mutex mutex_;
};

// What a static file's answer needs, kept per URL path: the resolved file, its validators, the
// file opened once and, for files up to kMemoryBytes, the bytes. A request checks that the file is
// unchanged (inode, size and mtime from a stat(2)) unless the ChangeWatch has reported nothing
// since the last check, so a rebuilt or replaced file is re-resolved and re-opened, never served
// stale.
struct CachedFile {
    CachedFile() = default;
    CachedFile(const CachedFile&) = delete;
    CachedFile& operator=(const CachedFile&) = delete;
    ~CachedFile();
    std::filesystem::path file;
    std::string cache_control, type, etag, last_modified;
    bool compressible = false;
    std::uint64_t size = 0;
    std::int64_t mtime_ns = 0;
    std::time_t mtime_s = 0;
    std::uint64_t inode = 0, device = 0;
    int fd = -1;                              // open for reading, O_CLOEXEC; closed with the entry
    bool watched = false;                     // it and its folders are in the ChangeWatch
    mutable std::atomic<std::uint64_t> checked_at{0};  // the watch's generation at the last check
    std::shared_ptr<const std::string> data;  // null for larger files (sent with sendfile)
    // The complete header block of the 200 reply (FileReply), keeping the connection or closing it.
    std::string head_keep_alive, head_close;
};

// Cleared whole when its bytes or its open files pass their budget; the open files are bounded by
// `max_entries` (each entry holds one).
class FileCache {
public:
    // Up to this size a file's bytes are kept and go out with the header in one sendmsg(2); larger
    // ones go with sendfile(2), which spares the copy into the socket (the demo cave's 60 KiB tiles:
    // 27.8 µs CPU per request, against 29.6 µs with every file up to 4 MiB kept, in one run).
    static constexpr std::size_t kMemoryBytes = 16 * 1024;
    explicit FileCache(std::size_t max_entries) : max_entries_(max_entries) {}
    std::shared_ptr<const CachedFile> get(const std::string& key);
    void put(const std::string& key, std::shared_ptr<const CachedFile> entry);

private:
    static constexpr std::size_t kBudget = 512 * 1024 * 1024;
    const std::size_t max_entries_;
    std::shared_mutex mutex_;
    std::unordered_map<std::string, std::shared_ptr<const CachedFile>> entries_;
    std::size_t bytes_ = 0;
};

// Token buckets keyed by client (bearer token, else address): `rate` requests per second, bursts
// of up to max(rate, 1). Idle full buckets are dropped when the table grows large.
class RateLimiter {
public:
    explicit RateLimiter(double rate) : rate_(rate), capacity_(std::max(rate, 1.0)) {}
    bool enabled() const { return rate_ > 0; }
    // 0 if the request may go ahead, else the seconds until it could (for Retry-After).
    double take(const std::string& client);

private:
    struct Bucket {
        double tokens;
        double at;  // seconds on the steady clock
    };
    const double rate_, capacity_;
    std::mutex mutex_;
    std::unordered_map<std::string, Bucket> buckets_;
};

class RequestHandler {
public:
    // Throws std::runtime_error if the tilesets folder does not exist.
    RequestHandler(const ServerOptions& options, AnnotationStore& store);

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
    StringResponse error(const Request& req, http::status status, const std::string& message, bool api) const;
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
    AnnotationStore& store_;
    RateLimiter read_limit_, write_limit_;
    AnnotationApi annotations_;
    GzipCache gzip_cache_;
    ChangeWatch watch_;
    FileCache file_cache_;
};

}  // namespace tessera::server
