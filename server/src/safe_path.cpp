#include "tessera/server/static_files.hpp"

#include <algorithm>

namespace tessera::server {
namespace {

int hex_value(char c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

}  // namespace

std::optional<std::vector<std::string>> decode_path_segments(std::string_view url_path) {
    if (url_path.empty() || url_path.front() != '/') return std::nullopt;
    std::vector<std::string> segments;
    std::size_t pos = 1;
    while (pos <= url_path.size()) {
        auto end = url_path.find('/', pos);
        if (end == std::string_view::npos) end = url_path.size();
        const auto raw = url_path.substr(pos, end - pos);
        std::string seg;
        for (std::size_t i = 0; i < raw.size(); ++i) {
            char c = raw[i];
            if (c == '%') {
                if (i + 2 >= raw.size()) return std::nullopt;
                const int hi = hex_value(raw[i + 1]), lo = hex_value(raw[i + 2]);
                if (hi < 0 || lo < 0) return std::nullopt;
                c = static_cast<char>(hi * 16 + lo);
                i += 2;
            }
            // Decoded '/' or '\\' would create a segment boundary the checks below never saw.
            if (c == '/' || c == '\\' || static_cast<unsigned char>(c) < 0x20 || c == 0x7f) return std::nullopt;
            seg += c;
        }
        if (seg == "." || seg == "..") return std::nullopt;
        if (!seg.empty()) segments.push_back(std::move(seg));
        pos = end + 1;
    }
    return segments;
}

ResolvedPath resolve_under(const std::filesystem::path& canonical_root, const std::vector<std::string>& segments) {
    std::filesystem::path p = canonical_root;
    for (const auto& seg : segments) {
        if (seg.front() == '.') return {PathStatus::not_found, {}};
        p /= seg;
    }
    std::error_code ec;
    auto resolved = std::filesystem::canonical(p, ec);
    if (ec) return {PathStatus::not_found, {}};
    // Component-wise prefix test: "/srv/tiles-old" must not pass as inside "/srv/tiles".
    const auto [root_end, _] = std::mismatch(canonical_root.begin(), canonical_root.end(), resolved.begin(), resolved.end());
    if (root_end != canonical_root.end()) return {PathStatus::forbidden, {}};
    return {PathStatus::ok, std::move(resolved)};
}

}  // namespace tessera::server
