// Readers for the reconstruction formats users bring: OBJ (+MTL), PLY, glTF/glb.
#pragma once

#include <filesystem>

#include "tessera/mesh.hpp"

namespace tessera {

// Each reader returns a Mesh obeying the invariants documented in mesh.hpp, or throws InputError
// whose message names the file and the line (OBJ, ASCII PLY) or element (binary PLY, glTF).
Mesh read_obj(const std::filesystem::path& file);
Mesh read_ply(const std::filesystem::path& file);
Mesh read_gltf(const std::filesystem::path& file);  // .gltf or .glb

// Dispatch on the extension (case-insensitive); throws InputError for an unknown one.
Mesh read_mesh(const std::filesystem::path& file);

// Append `part` to `into`, offsetting indices and materials; origins are reconciled in double.
void append_mesh(Mesh& into, const Mesh& part);

}  // namespace tessera
