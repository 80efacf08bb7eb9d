// Per-level fidelity figures of build-report.json: declared vs measured error, skirts, texels,
// atlas use and baking misses.
#pragma once

#include <nlohmann/json.hpp>

namespace tessera {

// Adds one tile (its build-report record) to its level's entry `level`; call
// finish_fidelity_figures once all are in.
void add_fidelity_figures(nlohmann::json& level, const nlohmann::json& tile);
nlohmann::json finish_fidelity_figures(nlohmann::json level);

}  // namespace tessera
