#include "tessera/builder/tile_report.hpp"

#include <algorithm>
#include <cmath>

namespace tessera {

void add_fidelity_figures(nlohmann::json& level, const nlohmann::json& tile) {
    const double declared_error = tile.value("geometric_error", 0.0), measured_error = tile.value("measured_error", 0.0);
    const double texel_size = tile.value("texel_size", 0.0), used = tile.value("atlas_used", 0.0);
    const double atlas_texels = tile.contains("atlas") ? tile["atlas"][0].get<double>() * tile["atlas"][1].get<double>() : 0.0;
    auto add = [&](const char* key, double v) { level[key] = level.value(key, 0.0) + v; };
    auto low = [&](const char* key, double v) { level[key] = std::min(level.value(key, double(INFINITY)), v); };
    auto high = [&](const char* key, double v) { level[key] = std::max(level.value(key, -double(INFINITY)), v); };
    high("measured_error_max", measured_error);
    if (measured_error > 0) {
        low("declared_over_measured_min", declared_error / measured_error);
        high("declared_over_measured_max", declared_error / measured_error);
    }
    add("skirt_triangles", tile.value("skirt_triangles", 0.0));
    if (texel_size > 0) {
        low("texel_size_min", texel_size);
        high("texel_size_max", texel_size);
        add("atlas_texels", atlas_texels);
        add("atlas_used_texels", used * atlas_texels);
    }
    add("baked_texels", tile.value("baked_texels", 0.0));
    add("bake_misses", tile.value("bake_misses", 0.0));
}

nlohmann::json finish_fidelity_figures(nlohmann::json level) {
    const double texels = level.value("atlas_texels", 0.0);
    level["atlas_used"] = texels > 0 ? level.value("atlas_used_texels", 0.0) / texels : 0.0;
    level.erase("atlas_texels");
    level.erase("atlas_used_texels");
    const double baked = level.value("baked_texels", 0.0);
    level["bake_miss_fraction"] = baked > 0 ? level.value("bake_misses", 0.0) / baked : 0.0;
    for (const char* key : {"skirt_triangles", "baked_texels", "bake_misses"})
        level[key] = std::size_t(level.value(key, 0.0));
    return level;
}

}  // namespace tessera
