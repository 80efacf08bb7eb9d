#include "tessera/builder/colour_balance.hpp"

#include <algorithm>
#include <cmath>

#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>
#include <tbb/parallel_for.h>

#include "tessera/builder/bake.hpp"
#include "tessera/builder/texture_atlas.hpp"
#include "tessera/tileset.hpp"

namespace tessera {

namespace {

double to_linear(double srgb255) {
    const double c = std::clamp(srgb255 / 255.0, 0.0, 1.0);
    return c <= 0.04045 ? c / 12.92 : std::pow((c + 0.055) / 1.055, 2.4);
}

double to_srgb255(double linear) {
    const double c = std::clamp(linear, 0.0, 1.0);
    return 255.0 * (c <= 0.0031308 ? 12.92 * c : 1.055 * std::pow(c, 1 / 2.4) - 0.055);
}

// The texture around uv: 3×3 bilinear taps one texel apart, so that single noisy texels (JPEG,
// sensor noise) weigh less.
std::array<double, 3> sample_around(const RgbImage& image, float u, float v) {
    std::array<double, 3> sum{0, 0, 0};
    for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
            const auto c = sample_bilinear(image, u + double(dx) / image.width, v + double(dy) / image.height);
            for (int k = 0; k < 3; ++k) sum[std::size_t(k)] += c[std::size_t(k)] / 9.0;
        }
    return sum;
}

struct ColourPair {
    int set[2];
    std::array<double, 3> srgb[2];
};

// One channel: per set (gain, offset) minimising Σ w_k (g_a x_a + o_a − g_b x_b − o_b)² plus the
// regularisation towards (1, 0), from the sparse normal equations.
void solve_channel(const std::vector<ColourPair>& pairs, int channel, std::size_t sets, const ColourBalanceOptions& options,
                   std::vector<ColourAdjustment>& out) {
    std::vector<double> x[2];
    for (int s = 0; s < 2; ++s)
        for (const auto& p : pairs) x[s].push_back(to_linear(p.srgb[s][std::size_t(channel)]));
    std::vector<double> uses(sets, 0), mean(sets, 0);
    for (std::size_t k = 0; k < pairs.size(); ++k)
        for (int s = 0; s < 2; ++s) {
            uses[std::size_t(pairs[k].set[s])] += 1;
            mean[std::size_t(pairs[k].set[s])] += x[s][k];
        }
    std::vector<double> weight(pairs.size(), 1.0);
    Eigen::VectorXd solution;
    for (int round = 0; round <= options.robust_iterations; ++round) {
        std::vector<Eigen::Triplet<double>> entries;
        Eigen::VectorXd rhs = Eigen::VectorXd::Zero(Eigen::Index(2 * sets));
        for (std::size_t k = 0; k < pairs.size(); ++k) {
            const int index[4] = {2 * pairs[k].set[0], 2 * pairs[k].set[0] + 1, 2 * pairs[k].set[1], 2 * pairs[k].set[1] + 1};
            const double row[4] = {x[0][k], 1.0, -x[1][k], -1.0};
            for (int i = 0; i < 4; ++i)
                for (int j = 0; j < 4; ++j) entries.emplace_back(index[i], index[j], weight[k] * row[i] * row[j]);
        }
        for (std::size_t p = 0; p < sets; ++p) {
            const double n = std::max(uses[p], 1.0), m = std::max(uses[p] > 0 ? mean[p] / uses[p] : 1.0, 0.01);
            const double g = options.gain_weight * n * m * m, o = options.offset_weight * n;
            entries.emplace_back(Eigen::Index(2 * p), Eigen::Index(2 * p), g);
            entries.emplace_back(Eigen::Index(2 * p + 1), Eigen::Index(2 * p + 1), o);
            rhs[Eigen::Index(2 * p)] += g;  // towards gain 1
        }
        Eigen::SparseMatrix<double> normal(Eigen::Index(2 * sets), Eigen::Index(2 * sets));
        normal.setFromTriplets(entries.begin(), entries.end());
        Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver(normal);
        if (solver.info() != Eigen::Success) throw std::runtime_error("colour balance: the normal equations are singular");
        solution = solver.solve(rhs);
        // Huber weights from the residuals: pairs that disagree for reasons other than exposure
        // (occlusion, a misregistered uv) stop pulling the fit.
        std::vector<double> residual(pairs.size());
        for (std::size_t k = 0; k < pairs.size(); ++k)
            residual[k] = std::abs(solution[2 * pairs[k].set[0]] * x[0][k] + solution[2 * pairs[k].set[0] + 1] -
                                   solution[2 * pairs[k].set[1]] * x[1][k] - solution[2 * pairs[k].set[1] + 1]);
        std::vector<double> sorted = residual;
        std::nth_element(sorted.begin(), sorted.begin() + std::ptrdiff_t(sorted.size() / 2), sorted.end());
        const double threshold = 1.345 * 1.4826 * sorted[sorted.size() / 2];
        if (!(threshold > 1e-9)) break;
        for (std::size_t k = 0; k < pairs.size(); ++k) weight[k] = residual[k] <= threshold ? 1.0 : threshold / residual[k];
    }
    for (std::size_t p = 0; p < sets; ++p) {
        out[p].gain[std::size_t(channel)] = solution[Eigen::Index(2 * p)];
        out[p].offset[std::size_t(channel)] = solution[Eigen::Index(2 * p + 1)];
    }
}

}  // namespace

bool ColourAdjustment::identity() const {
    for (int k = 0; k < 3; ++k)
        if (std::abs(gain[std::size_t(k)] - 1) > 1e-4 || std::abs(offset[std::size_t(k)]) > 1e-5) return false;
    return true;
}

std::array<double, 3> ColourAdjustment::apply(const std::array<double, 3>& srgb) const {
    std::array<double, 3> out;
    for (std::size_t k = 0; k < 3; ++k) out[k] = to_srgb255(gain[k] * to_linear(srgb[k]) + offset[k]);
    return out;
}

ColourBalance solve_colour_balance(std::span<const WeldMatch> matches, std::span<const int> material_sets,
                                   const std::vector<Material>& materials, const ColourBalanceOptions& options) {
    ColourBalance result;
    const auto set_of = [&](std::uint32_t m) { return m < material_sets.size() ? material_sets[m] : -1; };
    int sets = 0;
    for (int s : material_sets) sets = std::max(sets, s + 1);
    result.sets.assign(std::size_t(sets), ColourAdjustment{});

    // A match is a pair when both sides are textured and of different sets.
    const auto sets_of = [&](const WeldMatch& m, int& a, int& b) {
        if (m.material[0] >= materials.size() || m.material[1] >= materials.size()) return false;
        a = set_of(m.material[0]), b = set_of(m.material[1]);
        return a >= 0 && b >= 0 && a != b && materials[m.material[0]].has_texture() && materials[m.material[1]].has_texture();
    };
    // The sides to sample, grouped by material so that each texture is decoded once.
    std::vector<std::vector<std::pair<std::size_t, int>>> sides(materials.size());
    int a = 0, b = 0;
    for (std::size_t i = 0; i < matches.size(); ++i)
        if (sets_of(matches[i], a, b))
            for (int s = 0; s < 2; ++s) sides[matches[i].material[s]].emplace_back(i, s);
    std::vector<std::array<std::array<double, 3>, 2>> colour(matches.size());
    tbb::parallel_for(std::size_t(0), materials.size(), [&](std::size_t m) {
        if (sides[m].empty()) return;
        const RgbImage image = decode_texture(materials[m]);
        for (auto [i, s] : sides[m]) colour[i][std::size_t(s)] = sample_around(image, matches[i].uv[s][0], matches[i].uv[s][1]);
    });
    std::vector<ColourPair> pairs;
    for (std::size_t i = 0; i < matches.size(); ++i)
        if (sets_of(matches[i], a, b)) pairs.push_back({{a, b}, {colour[i][0], colour[i][1]}});
    result.pairs = pairs.size();
    if (pairs.empty()) return result;
    for (int channel = 0; channel < 3; ++channel) solve_channel(pairs, channel, std::size_t(sets), options, result.sets);
    for (const auto& p : pairs) {
        result.seam_delta_e_before += delta_e76(p.srgb[0], p.srgb[1]);
        result.seam_delta_e_after += delta_e76(result.sets[std::size_t(p.set[0])].apply(p.srgb[0]),
                                               result.sets[std::size_t(p.set[1])].apply(p.srgb[1]));
    }
    result.seam_delta_e_before /= double(pairs.size());
    result.seam_delta_e_after /= double(pairs.size());
    return result;
}

void apply_colour_balance(const ColourBalance& balance, std::span<const int> material_sets, std::vector<Material>& materials) {
    for (std::size_t m = 0; m < std::min(materials.size(), material_sets.size()); ++m) {
        const int set = material_sets[m];
        if (set < 0 || std::size_t(set) >= balance.sets.size() || !materials[m].has_texture()) continue;
        const ColourAdjustment& adjustment = balance.sets[std::size_t(set)];
        if (adjustment.identity()) continue;
        std::vector<std::uint8_t>& table = materials[m].colour_table;
        table.resize(3 * 256);
        for (int k = 0; k < 3; ++k)
            for (int v = 0; v < 256; ++v) {
                std::array<double, 3> c{double(v), double(v), double(v)};
                table[std::size_t(256 * k + v)] = std::uint8_t(std::lround(adjustment.apply(c)[std::size_t(k)]));
            }
    }
}

nlohmann::json balance_colours(const BorderWelder& welder, std::vector<Material>& materials, const nlohmann::json& inputs) {
    std::vector<int> material_sets;
    for (std::size_t f = 0; f < inputs.size(); ++f)
        material_sets.insert(material_sets.end(), inputs[f].value("materials", std::size_t(0)), int(f));
    material_sets.resize(materials.size(), -1);
    const ColourBalance balance = solve_colour_balance(welder.matches(), material_sets, materials);
    apply_colour_balance(balance, material_sets, materials);
    nlohmann::json sets = nlohmann::json::array();
    for (std::size_t f = 0; f < balance.sets.size(); ++f)
        sets.push_back({{"input", f}, {"file", inputs[f].value("file", "")}, {"gain", balance.sets[f].gain},
                        {"offset", balance.sets[f].offset}});
    return {{"colour_space", "linear RGB"}, {"pairs", balance.pairs}, {"seam_delta_e_before", balance.seam_delta_e_before},
            {"seam_delta_e_after", balance.seam_delta_e_after}, {"sets", sets}};
}

}  // namespace tessera
