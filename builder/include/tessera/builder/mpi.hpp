// tessera-build --mpi: the build stages (pipeline.hpp, BuildStage) under MPI. Only in a
// tessera-build configured with MPI (TESSERA_WITH_MPI).
#pragma once

#include <filesystem>

#include <nlohmann/json.hpp>

#include "tessera/builder/pipeline.hpp"

namespace tessera {

// Initialises MPI; rank 0 partitions into `work` (empty: default_work_folder), then every rank
// builds subtrees, handed out one at a time by rank 0 on request, largest first; rank 0 merges.
// Returns the build report on rank 0, null on the other ranks. Throws like build_tileset (on every
// rank when the partition failed).
nlohmann::json build_with_mpi(const BuildOptions& options, std::filesystem::path work);

}  // namespace tessera
