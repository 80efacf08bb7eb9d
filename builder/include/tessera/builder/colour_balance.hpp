// Colour homogenisation: reconstruction tiles (texture sets) computed from different photos differ
// in brightness and white balance; one global least-squares adjustment of per-set gain and offset
// per channel, over the colour pairs where the sets meet, removes the steps at their seams.
#pragma once

#include <array>
#include <filesystem>
#include <span>
#include <vector>

#include <nlohmann/json.hpp>

#include "tessera/builder/partition.hpp"
#include "tessera/mesh.hpp"

namespace tessera {

// Per texture set and channel, in linear RGB (0..1): linear' = gain × linear + offset.
struct ColourAdjustment {
    std::array<double, 3> gain{1, 1, 1};
    std::array<double, 3> offset{0, 0, 0};
    bool identity() const;
    std::array<double, 3> apply(const std::array<double, 3>& srgb) const;  // sRGB 0..255 in and out
};

struct ColourBalanceOptions {
    // Regularisation towards no change, relative to the seam pairs of each set: a gain change of
    // δ costs as much as a mismatch of sqrt(gain_weight)·δ·(mean colour) on every pair of the set.
    double gain_weight = 0.01;
    double offset_weight = 0.1;  // an offset of o costs as a mismatch of sqrt(offset_weight)·o per pair
    int robust_iterations = 3;   // Huber reweighting rounds against pairs that disagree for other reasons
};

struct ColourBalance {
    std::vector<ColourAdjustment> sets;  // per texture set (input part)
    std::size_t pairs = 0;               // colour pairs used (both sides textured, different sets)
    double seam_delta_e_before = 0, seam_delta_e_after = 0;  // mean CIE76 ΔE over the pairs
};

// Solves the adjustment from the seams the welder found: every match whose two sides belong to
// different texture sets (`material_sets`: the set of each material, e.g. its input file) gives one
// colour pair, each side sampled from its texture at its uv (3×3 bilinear taps one texel apart).
// The normal equations are sparse (a set couples only with its neighbours) and solved by Eigen's
// SimplicialLDLT, three channels independently, with Huber reweighting.
ColourBalance solve_colour_balance(std::span<const WeldMatch> matches, std::span<const int> material_sets,
                                   const std::vector<Material>& materials, const ColourBalanceOptions& options = {});

// Applies the solved adjustment to every textured material of a changed set: its colour_table, a
// per-channel lookup table that decode_texture applies as it decodes the texture (no texture is
// decoded or written here).
void apply_colour_balance(const ColourBalance& balance, std::span<const int> material_sets, std::vector<Material>& materials);

// Both steps for a build: the texture sets are the input files (`inputs`: the build report's list,
// whose "materials" counts number the materials file by file); solves from the welder's seams,
// applies to `materials` and returns the build-report entry (pairs, seam ΔE before/after, gain and
// offset per file).
nlohmann::json balance_colours(const BorderWelder& welder, std::vector<Material>& materials, const nlohmann::json& inputs);

}  // namespace tessera
