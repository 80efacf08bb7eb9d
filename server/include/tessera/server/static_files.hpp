#pragma once
// Building blocks of static file serving, each a plain function with its own tests:
// MIME types, safe path resolution, and the HTTP semantics of ETags, ranges and dates.
#include <cstdint>
#include <ctime>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace tessera::server {

// Content-Type for a file name, by extension (case-insensitive); application/octet-stream if unknown.
std::string_view mime_type(std::string_view filename);
// Worth gzipping: JSON, glTF JSON, HTML, JS, CSS, SVG, plain text.
bool is_compressible(std::string_view content_type);

// --- safe paths ---------------------------------------------------------------------------
enum class PathStatus { ok, bad_request, forbidden, not_found };

// Splits a URL path (no query) into percent-decoded segments. Refuses (nullopt) anything that
// could name a different file than it appears to: "." or ".." segments (raw or encoded),
// an encoded '/', backslashes, NUL bytes, control characters and malformed %-escapes.
std::optional<std::vector<std::string>> decode_path_segments(std::string_view url_path);

struct ResolvedPath {
    PathStatus status = PathStatus::not_found;
    std::filesystem::path path;  // canonical, inside the root when status == ok
};
// Resolves segments under a canonical root. Symlinks are followed, and a result outside the
// root is forbidden; a missing file or a hidden (dot) segment is not_found.
ResolvedPath resolve_under(const std::filesystem::path& canonical_root, const std::vector<std::string>& segments);

// --- HTTP semantics (RFC 9110) -----------------------------------------------------------
// Strong validator from size and modification time in nanoseconds, quoted: "<size>-<mtime>".
std::string make_etag(std::uint64_t size, std::int64_t mtime_ns);
// The same ETag for the gzip variant: "<size>-<mtime>-gz".
std::string gzip_etag(const std::string& etag);
// If-None-Match against the current ETag: "*", comma lists and W/ (weak comparison).
bool if_none_match_matches(std::string_view header, std::string_view etag);
// If-Match against the current ETag: "*" or a comma list, compared strongly (RFC 9110 13.1.1):
// a weak tag, in the header or as the current ETag, never matches.
bool if_match_matches(std::string_view header, std::string_view etag);

// Well-formed UTF-8 (RFC 3629): no overlong forms, surrogates or code points past U+10FFFF.
bool valid_utf8(std::string_view text);
// A Host header value (RFC 9110 7.2): a reg-name, IPv4 or [IPv6] literal, and an optional port.
bool valid_host(std::string_view host);

std::string http_date(std::time_t t);
std::optional<std::time_t> parse_http_date(std::string_view text);

struct ByteRange {
    std::uint64_t first = 0;
    std::uint64_t last = 0;  // inclusive
};
enum class RangeStatus { none, ok, unsatisfiable };
struct RangeResult {
    RangeStatus status = RangeStatus::none;
    ByteRange range;
};
// A single "bytes=a-b", "bytes=a-" or "bytes=-n" against a file of `size` bytes.
// Syntax errors, other units and multiple ranges give `none` (serve the full body).
RangeResult parse_range(std::string_view header, std::uint64_t size);

// True when Accept-Encoding allows gzip (a "gzip" or "*" token whose q is not 0).
bool accepts_gzip(std::string_view accept_encoding);

// gzip (RFC 1952) of the input, level 6.
std::string gzip_compress(std::string_view input);

}  // namespace tessera::server
