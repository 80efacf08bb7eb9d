// Readers for the reconstruction formats users bring: OBJ (+MTL), PLY, glTF/glb, OSGB.
#pragma once

#include <filesystem>
#include <functional>

#include "tessera/mesh.hpp"

namespace tessera {

// Each reader returns a Mesh obeying the invariants documented in mesh.hpp, or throws InputError
// whose message names the file and the line (OBJ, ASCII PLY) or element (binary PLY, glTF).
Mesh read_obj(const std::filesystem::path& file);
Mesh read_ply(const std::filesystem::path& file);
Mesh read_gltf(const std::filesystem::path& file);  // .gltf or .glb
// OpenSceneGraph .osgb (ContextCapture/Smart3D tiles), through OpenSceneGraph's plugins: the
// finest level of every (Paged)LOD, its child files read one at a time from its database path;
// every Geometry under Groups, Geodes and Transforms (transforms applied), triangles, strips and
// fans; uvs of unit 0; per-vertex colours; textures as the external JPEG/PNG file when one is
// beside the tile, else the embedded pixels re-encoded as PNG bytes. A file that cannot be read, a
// missing child file, a cycle of files or an index out of range is an InputError naming the file.
Mesh read_osgb(const std::filesystem::path& file);

// read_obj parses the file in 4 MB pieces on TBB's threads and stitches them in file order, so
// the mesh (vertex numbering included) is the one a serial parse gives.
// Streaming OBJ: the faces in file order, in chunks of at most `max_triangles` triangles, each a
// Mesh of its own (its vertices, origin and material ids of the whole file: every chunk lists the
// materials known so far, the last one all of them). Memory holds the file's `v`/`vt` lists, one
// chunk and a few pieces per thread; the parsed part of the file is released as it goes. Same
// errors as read_obj.
void read_obj_chunks(const std::filesystem::path& file, std::size_t max_triangles,
                     const std::function<void(Mesh&)>& chunk);

// Streaming PLY (ASCII, binary little and big endian), as read_obj_chunks: the faces in file
// order in chunks of at most `max_triangles`; memory holds the vertex element and one chunk.
void read_ply_chunks(const std::filesystem::path& file, std::size_t max_triangles,
                     const std::function<void(Mesh&)>& chunk);

// Streaming glTF/glb, as read_ply_chunks: the triangles of the default scene's primitives in node
// order, in chunks of at most `max_triangles`. The JSON is parsed whole (it is small); the glb's
// BIN chunk and external .bin buffers are memory-mapped and read in place (data: URIs are decoded
// whole), so memory holds one chunk and the current primitive's vertex remap: 4 bytes per vertex
// of the primitive (a Draco primitive also its decoded Draco mesh, read in place). read_gltf is
// the same pass without the cuts.
void read_gltf_chunks(const std::filesystem::path& file, std::size_t max_triangles,
                      const std::function<void(Mesh&)>& chunk);

// The triangles a glTF/glb declares (its primitives' index counts), from the JSON alone.
std::uint64_t gltf_triangle_count(const std::filesystem::path& file);

// Removes the triangles two of whose corners are one vertex or lie at one position: they have no
// surface, and Draco refuses a mesh of nothing else. Returns how many were removed; the vertices
// stay.
std::size_t drop_degenerate_triangles(Mesh& mesh);

// Dispatch on the extension (case-insensitive); throws InputError for an unknown one.
Mesh read_mesh(const std::filesystem::path& file);

// Append `part` to `into`, offsetting indices and materials; origins are reconciled in double.
// The rvalue form moves `part` into an empty `into` instead of copying it.
void append_mesh(Mesh& into, const Mesh& part);
void append_mesh(Mesh& into, Mesh&& part);

}  // namespace tessera
