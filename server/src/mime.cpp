#include "tessera/server/static_files.hpp"

#include <algorithm>
#include <array>
#include <cctype>
#include <utility>

namespace tessera::server {

std::string_view mime_type(std::string_view filename) {
    static constexpr std::array<std::pair<std::string_view, std::string_view>, 22> kTypes{{
        {"json", "application/json"},
        {"glb", "model/gltf-binary"},
        {"gltf", "model/gltf+json"},
        {"bin", "application/octet-stream"},
        {"subtree", "application/octet-stream"},
        {"b3dm", "application/octet-stream"},
        {"pnts", "application/octet-stream"},
        {"jpg", "image/jpeg"},
        {"jpeg", "image/jpeg"},
        {"png", "image/png"},
        {"webp", "image/webp"},
        {"ktx2", "image/ktx2"},
        {"html", "text/html; charset=utf-8"},
        {"htm", "text/html; charset=utf-8"},
        {"js", "text/javascript; charset=utf-8"},
        {"mjs", "text/javascript; charset=utf-8"},
        {"css", "text/css; charset=utf-8"},
        {"svg", "image/svg+xml"},
        {"wasm", "application/wasm"},
        {"txt", "text/plain; charset=utf-8"},
        {"map", "application/json"},
        {"ico", "image/x-icon"},
    }};
    const auto dot = filename.rfind('.');
    const auto slash = filename.find_last_of('/');
    if (dot == std::string_view::npos || (slash != std::string_view::npos && dot < slash)) return "application/octet-stream";
    std::string ext(filename.substr(dot + 1));
    std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    for (const auto& [e, type] : kTypes)
        if (e == ext) return type;
    return "application/octet-stream";
}

bool is_compressible(std::string_view type) {
    return type.starts_with("application/json") || type.starts_with("model/gltf+json") ||
           type.starts_with("text/") || type.starts_with("image/svg+xml");
}

}  // namespace tessera::server
