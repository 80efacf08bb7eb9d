// read_mesh: dispatch on the file extension, append_mesh, and the small helpers the readers share.
#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <cstdio>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <utility>

#include "tessera/large_buffer.hpp"
#include "tessera/readers.hpp"
#include "reader_detail.hpp"

namespace tessera::detail {

// A read-only view of a whole file, memory-mapped so that multi-GB inputs are paged in by the
// kernel instead of copied into the heap; the view unmaps when the last owner lets go.
std::shared_ptr<const std::string_view> map_file(const std::filesystem::path& file) {
    const int fd = ::open(file.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) throw InputError(file.string() + ": cannot open (" + std::strerror(errno) + ")");
    struct stat st {};
    if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
        ::close(fd);
        throw InputError(file.string() + ": not a regular file");
    }
    const auto size = static_cast<std::size_t>(st.st_size);
    if (size == 0) {
        ::close(fd);
        return std::make_shared<const std::string_view>();
    }
    void* p = ::mmap(nullptr, size, PROT_READ, MAP_PRIVATE, fd, 0);
    ::close(fd);
    if (p == MAP_FAILED) throw InputError(file.string() + ": cannot map (" + std::strerror(errno) + ")");
    ::madvise(p, size, MADV_SEQUENTIAL);
    return std::shared_ptr<const std::string_view>(
        new std::string_view(static_cast<const char*>(p), size), [p, size](const std::string_view* v) {
            ::munmap(p, size);
            delete v;
        });
}

// Origin of a mesh given its first vertex: whole metres, so that small models keep origin 0 and
// georeferenced ones keep float positions within ~1 km of it (precision better than 0.1 mm).
std::array<double, 3> choose_origin(double x, double y, double z) {
    return {std::round(x), std::round(y), std::round(z)};
}

std::string texture_problem(const std::filesystem::path& file) {
    std::error_code ec;
    const auto status = std::filesystem::status(file, ec);
    if (!std::filesystem::exists(status)) return "not found";
    if (!std::filesystem::is_regular_file(status)) return "not a regular file";
    return {};
}

Mesh take_chunk(Mesh& mesh) {
    Mesh part;
    part.materials = mesh.materials;
    std::swap(part.positions, mesh.positions);
    std::swap(part.uvs, mesh.uvs);
    std::swap(part.indices, mesh.indices);
    std::swap(part.triangle_material, mesh.triangle_material);
    return part;
}

}  // namespace tessera::detail

namespace tessera {

namespace {
std::mutex warning_mutex;
std::function<void(const std::string&)> warning_sink;
}  // namespace

void warn(const std::string& message) {
    std::lock_guard lock(warning_mutex);
    if (warning_sink) warning_sink(message);
    else std::fprintf(stderr, "warning: %s\n", message.c_str());
}

std::function<void(const std::string&)> set_warning_sink(std::function<void(const std::string&)> sink) {
    std::lock_guard lock(warning_mutex);
    std::swap(warning_sink, sink);
    return sink;
}

Mesh read_mesh(const std::filesystem::path& file) {
    std::string ext = file.extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(),
                   [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    if (ext == ".obj") return read_obj(file);
    if (ext == ".ply") return read_ply(file);
    if (ext == ".gltf" || ext == ".glb") return read_gltf(file);
    if (ext == ".osgb") return read_osgb(file);
    throw InputError(file.string() + ": unknown mesh format '" + ext +
                     "' (expected .obj, .ply, .gltf, .glb or .osgb)");
}

std::size_t drop_degenerate_triangles(Mesh& mesh) {
    const auto same = [&](std::uint32_t a, std::uint32_t b) {
        const float* p = &mesh.positions[3 * std::size_t(a)];
        const float* q = &mesh.positions[3 * std::size_t(b)];
        return a == b || (p[0] == q[0] && p[1] == q[1] && p[2] == q[2]);
    };
    std::size_t kept = 0;
    const std::size_t n = mesh.triangle_count();
    for (std::size_t t = 0; t < n; ++t) {
        const std::uint32_t* c = &mesh.indices[3 * t];
        if (same(c[0], c[1]) || same(c[1], c[2]) || same(c[2], c[0])) continue;
        if (kept != t) {
            std::memmove(&mesh.indices[3 * kept], c, 3 * sizeof(std::uint32_t));
            mesh.triangle_material[kept] = mesh.triangle_material[t];
        }
        ++kept;
    }
    mesh.indices.resize(3 * kept);
    mesh.triangle_material.resize(kept);
    return n - kept;
}

void append_mesh(Mesh& into, Mesh&& part) {
    if (into.vertex_count() == 0 && into.triangle_count() == 0) {
        auto materials = std::move(into.materials);
        into = std::move(part);
        // Materials `into` had without geometry stay first, so its indices remain valid.
        if (!materials.empty()) {
            into.materials.insert(into.materials.begin(), materials.begin(), materials.end());
            for (auto& m : into.triangle_material) m += static_cast<std::uint32_t>(materials.size());
        }
        return;
    }
    append_mesh(into, std::as_const(part));
}

void append_mesh(Mesh& into, const Mesh& part) {
    if (into.vertex_count() == 0 && into.triangle_count() == 0) return append_mesh(into, Mesh(part));
    const std::size_t base_vertex = into.vertex_count();
    const std::size_t part_vertices = part.vertex_count();
    const auto base_material = static_cast<std::uint32_t>(into.materials.size());

    const double offset[3] = {part.origin[0] - into.origin[0], part.origin[1] - into.origin[1],
                              part.origin[2] - into.origin[2]};
    reserve_huge(into.positions, into.positions.size() + part.positions.size());
    for (std::size_t i = 0; i < part.positions.size(); ++i)
        into.positions.push_back(static_cast<float>(double(part.positions[i]) + offset[i % 3]));

    if (into.has_uvs() || part.has_uvs()) {
        reserve_huge(into.uvs, 2 * (base_vertex + part_vertices));
        into.uvs.resize(2 * base_vertex, 0.0f);
        if (part.has_uvs())
            into.uvs.insert(into.uvs.end(), part.uvs.begin(), part.uvs.end());
        else
            into.uvs.resize(2 * (base_vertex + part_vertices), 0.0f);
    }
    if (into.has_colors() || part.has_colors()) {
        reserve_huge(into.colors, 4 * (base_vertex + part_vertices));
        into.colors.resize(4 * base_vertex, 255);
        if (part.has_colors())
            into.colors.insert(into.colors.end(), part.colors.begin(), part.colors.end());
        else
            into.colors.resize(4 * (base_vertex + part_vertices), 255);
    }

    reserve_huge(into.indices, into.indices.size() + part.indices.size());
    for (std::uint32_t i : part.indices) into.indices.push_back(i + static_cast<std::uint32_t>(base_vertex));
    reserve_huge(into.triangle_material, into.triangle_material.size() + part.triangle_material.size());
    for (std::uint32_t m : part.triangle_material) into.triangle_material.push_back(m + base_material);
    into.materials.insert(into.materials.end(), part.materials.begin(), part.materials.end());
}

}  // namespace tessera
