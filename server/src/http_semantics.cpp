#include "tessera/server/static_files.hpp"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cstdio>

namespace tessera::server {
namespace {

std::string_view trim(std::string_view s) {
    while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
    while (!s.empty() && (s.back() == ' ' || s.back() == '\t')) s.remove_suffix(1);
    return s;
}

bool iequals(std::string_view a, std::string_view b) {
    if (a.size() != b.size()) return false;
    for (std::size_t i = 0; i < a.size(); ++i)
        if (std::tolower(static_cast<unsigned char>(a[i])) != std::tolower(static_cast<unsigned char>(b[i]))) return false;
    return true;
}

std::optional<std::uint64_t> parse_u64(std::string_view s) {
    if (s.empty()) return std::nullopt;
    std::uint64_t v = 0;
    auto [ptr, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
    if (ec != std::errc{} || ptr != s.data() + s.size()) return std::nullopt;
    return v;
}

std::string_view strip_weak(std::string_view tag) { return tag.starts_with("W/") ? tag.substr(2) : tag; }

}  // namespace

std::string make_etag(std::uint64_t size, std::int64_t mtime_ns) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "\"%llx-%llx\"", static_cast<unsigned long long>(size),
                  static_cast<unsigned long long>(mtime_ns));
    return buf;
}

std::string gzip_etag(const std::string& etag) {
    if (etag.size() >= 2 && etag.back() == '"') return etag.substr(0, etag.size() - 1) + "-gz\"";
    return etag + "-gz";
}

bool if_none_match_matches(std::string_view header, std::string_view etag) {
    header = trim(header);
    if (header == "*") return true;
    while (!header.empty()) {
        auto comma = header.find(',');
        auto item = trim(header.substr(0, comma));
        if (!item.empty() && strip_weak(item) == strip_weak(etag)) return true;
        if (comma == std::string_view::npos) break;
        header.remove_prefix(comma + 1);
    }
    return false;
}

bool if_match_matches(std::string_view header, std::string_view etag) {
    header = trim(header);
    if (header == "*") return true;
    if (etag.starts_with("W/")) return false;
    while (!header.empty()) {
        auto comma = header.find(',');
        auto item = trim(header.substr(0, comma));
        if (item == etag) return true;
        if (comma == std::string_view::npos) break;
        header.remove_prefix(comma + 1);
    }
    return false;
}

bool valid_utf8(std::string_view text) {
    const auto* s = reinterpret_cast<const unsigned char*>(text.data());
    const std::size_t n = text.size();
    for (std::size_t i = 0; i < n;) {
        const unsigned char c = s[i];
        if (c < 0x80) {
            ++i;
            continue;
        }
        std::size_t length = 0;
        unsigned char lo = 0x80, hi = 0xbf;  // the range of the second byte (RFC 3629 section 4)
        if (c >= 0xc2 && c <= 0xdf) length = 2;
        else if (c >= 0xe0 && c <= 0xef) {
            length = 3;
            if (c == 0xe0) lo = 0xa0;
            if (c == 0xed) hi = 0x9f;
        } else if (c >= 0xf0 && c <= 0xf4) {
            length = 4;
            if (c == 0xf0) lo = 0x90;
            if (c == 0xf4) hi = 0x8f;
        } else {
            return false;
        }
        if (i + length > n || s[i + 1] < lo || s[i + 1] > hi) return false;
        for (std::size_t k = 2; k < length; ++k)
            if (s[i + k] < 0x80 || s[i + k] > 0xbf) return false;
        i += length;
    }
    return true;
}

bool valid_host(std::string_view host) {
    if (host.empty()) return false;
    std::string_view name = host, port;
    if (host.front() == '[') {
        const auto close = host.find(']');
        if (close == std::string_view::npos) return false;
        const auto literal = host.substr(1, close - 1);
        if (literal.empty() || literal.find_first_not_of("0123456789abcdefABCDEF:.") != std::string_view::npos) return false;
        const auto rest = host.substr(close + 1);
        if (!rest.empty() && rest.front() != ':') return false;
        port = rest.empty() ? rest : rest.substr(1);
        name = {};
    } else if (const auto colon = host.rfind(':'); colon != std::string_view::npos) {
        name = host.substr(0, colon);
        port = host.substr(colon + 1);
        if (name.empty()) return false;
    }
    // Letters, digits and "-._~" only: nothing that could leave a URL or a JSON string.
    for (char c : name)
        if (!std::isalnum(static_cast<unsigned char>(c)) && c != '-' && c != '.' && c != '_' && c != '~') return false;
    if (host.back() == ':') return false;
    return port.size() <= 5 && port.find_first_not_of("0123456789") == std::string_view::npos;
}

std::string http_date(std::time_t t) {
    std::tm tm{};
    gmtime_r(&t, &tm);
    static constexpr const char* kDays[] = {"Sun", "Mon", "Tue", "Wed", "Thu", "Fri", "Sat"};
    static constexpr const char* kMonths[] = {"Jan", "Feb", "Mar", "Apr", "May", "Jun",
                                              "Jul", "Aug", "Sep", "Oct", "Nov", "Dec"};
    char buf[40];
    std::snprintf(buf, sizeof buf, "%s, %02d %s %04d %02d:%02d:%02d GMT", kDays[tm.tm_wday], tm.tm_mday,
                  kMonths[tm.tm_mon], tm.tm_year + 1900, tm.tm_hour, tm.tm_min, tm.tm_sec);
    return buf;
}

std::optional<std::time_t> parse_http_date(std::string_view text) {
    // Only the IMF-fixdate form that every current client sends.
    std::tm tm{};
    const std::string s(trim(text));
    const char* end = strptime(s.c_str(), "%a, %d %b %Y %H:%M:%S GMT", &tm);
    if (!end || *end != '\0') return std::nullopt;
    return timegm(&tm);
}

RangeResult parse_range(std::string_view header, std::uint64_t size) {
    header = trim(header);
    if (header.size() < 6 || !iequals(header.substr(0, 6), "bytes=")) return {};
    auto spec = trim(header.substr(6));
    if (spec.find(',') != std::string_view::npos) return {};
    const auto dash = spec.find('-');
    if (dash == std::string_view::npos) return {};
    const auto first_text = trim(spec.substr(0, dash));
    const auto last_text = trim(spec.substr(dash + 1));
    if (first_text.empty()) {  // suffix range: the last n bytes
        auto n = parse_u64(last_text);
        if (!n) return {};
        if (*n == 0 || size == 0) return {RangeStatus::unsatisfiable, {}};
        const auto len = std::min(*n, size);
        return {RangeStatus::ok, {size - len, size - 1}};
    }
    auto first = parse_u64(first_text);
    if (!first) return {};
    std::uint64_t last = size == 0 ? 0 : size - 1;
    if (!last_text.empty()) {
        auto l = parse_u64(last_text);
        if (!l || *l < *first) return {};
        last = std::min(*l, last);
    }
    if (*first >= size) return {RangeStatus::unsatisfiable, {}};
    return {RangeStatus::ok, {*first, last}};
}

bool accepts_gzip(std::string_view header) {
    while (!header.empty()) {
        auto comma = header.find(',');
        auto item = trim(header.substr(0, comma));
        auto semi = item.find(';');
        auto coding = trim(item.substr(0, semi));
        if (iequals(coding, "gzip") || coding == "*") {
            bool zero = false;
            if (semi != std::string_view::npos) {
                auto param = trim(item.substr(semi + 1));
                if (param.starts_with("q=") || param.starts_with("Q=")) {
                    auto q = trim(param.substr(2));
                    zero = q.find_first_not_of("0.") == std::string_view::npos;
                }
            }
            if (!zero) return true;
        }
        if (comma == std::string_view::npos) break;
        header.remove_prefix(comma + 1);
    }
    return false;
}

}  // namespace tessera::server
