// read_ply: Stanford PLY, ASCII and binary (both endians), as scanners and MeshLab write it.
#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <bit>
#include <charconv>
#include <cmath>
#include <cstring>
#include <functional>
#include <limits>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "tessera/large_buffer.hpp"
#include "tessera/readers.hpp"
#include "reader_detail.hpp"


namespace tessera {
namespace {

constexpr std::uint32_t kNone = std::numeric_limits<std::uint32_t>::max();

enum class Type : std::uint8_t { i8, u8, i16, u16, i32, u32, f32, f64 };

bool parse_type(std::string_view s, Type& t) {
    if (s == "char" || s == "int8") t = Type::i8;
    else if (s == "uchar" || s == "uint8") t = Type::u8;
    else if (s == "short" || s == "int16") t = Type::i16;
    else if (s == "ushort" || s == "uint16") t = Type::u16;
    else if (s == "int" || s == "int32") t = Type::i32;
    else if (s == "uint" || s == "uint32") t = Type::u32;
    else if (s == "float" || s == "float32") t = Type::f32;
    else if (s == "double" || s == "float64") t = Type::f64;
    else return false;
    return true;
}
std::size_t type_size(Type t) {
    switch (t) {
        case Type::i8: case Type::u8: return 1;
        case Type::i16: case Type::u16: return 2;
        case Type::i32: case Type::u32: case Type::f32: return 4;
        case Type::f64: return 8;
    }
    return 0;
}
bool is_float(Type t) { return t == Type::f32 || t == Type::f64; }

// What a vertex or face property means to Tessera.
enum class Role : std::uint8_t { skip, x, y, z, r, g, b, a, u, v, indices, texcoord, texnumber };

struct Property {
    std::string name;
    Type type = Type::f32;
    bool list = false;
    Type count_type = Type::u8;
    Role role = Role::skip;
};

struct Element {
    std::string name;
    std::uint64_t count = 0;
    std::vector<Property> properties;
};

inline bool is_space(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\n' || c == '\f' || c == '\v'; }

Role vertex_role(std::string_view n) {
    if (n == "x") return Role::x;
    if (n == "y") return Role::y;
    if (n == "z") return Role::z;
    if (n == "red" || n == "diffuse_red" || n == "r") return Role::r;
    if (n == "green" || n == "diffuse_green" || n == "g") return Role::g;
    if (n == "blue" || n == "diffuse_blue" || n == "b") return Role::b;
    if (n == "alpha" || n == "diffuse_alpha") return Role::a;
    if (n == "s" || n == "u" || n == "texture_u" || n == "texture_s") return Role::u;
    if (n == "t" || n == "v" || n == "texture_v" || n == "texture_t") return Role::v;
    return Role::skip;
}
Role face_role(std::string_view n, bool list) {
    if (list && (n == "vertex_indices" || n == "vertex_index")) return Role::indices;
    if (list && n == "texcoord") return Role::texcoord;
    if (!list && n == "texnumber") return Role::texnumber;
    return Role::skip;
}

class PlyReader {
public:
    explicit PlyReader(std::filesystem::path file) : file_(std::move(file)) {}

    Mesh read() {
        parse(nullptr, 0);
        return finish();
    }

    // The faces in chunks of at most `max_triangles` (cut after a face record), each a mesh with
    // its own vertices; the pages of the file already read are given back as it goes, so memory
    // holds the vertex pools and one chunk.
    void read_chunks(std::size_t max_triangles, const std::function<void(Mesh&)>& chunk) {
        parse(&chunk, max_triangles);
        if (mesh_.triangle_count() > 0 || chunks_ == 0) {
            Mesh last = finish();
            chunk(last);
        }
    }

private:
    // ---- errors ----------------------------------------------------------------------------
    [[noreturn]] void fail(const std::string& what) const {
        std::string where = file_.string();
        if (!binary_ || in_header_) where += ":" + std::to_string(line_);
        if (binary_ && element_) where += ": " + element_->name + " " + std::to_string(record_);
        throw InputError(where + ": " + what);
    }
    [[noreturn]] void fail_truncated() const {
        fail("unexpected end of file (header declares " + std::to_string(element_->count) + " " +
             element_->name + " elements)");
    }

    // ---- header ----------------------------------------------------------------------------
    std::string_view header_line() {
        if (p_ >= end_) fail("unexpected end of file in header (no end_header)");
        ++line_;
        const char* nl = static_cast<const char*>(std::memchr(p_, '\n', std::size_t(end_ - p_)));
        if (!nl) fail("unexpected end of file in header (no end_header)");
        const char* le = nl;
        std::string_view s(p_, std::size_t(le - p_));
        p_ = nl ? nl + 1 : end_;
        if (!s.empty() && s.back() == '\r') s.remove_suffix(1);
        return s;
    }
    static std::vector<std::string_view> words(std::string_view s) {
        std::vector<std::string_view> w;
        std::size_t i = 0;
        while (i < s.size()) {
            while (i < s.size() && is_space(s[i])) ++i;
            std::size_t j = i;
            while (j < s.size() && !is_space(s[j])) ++j;
            if (j > i) w.push_back(s.substr(i, j - i));
            i = j;
        }
        return w;
    }

    void parse_header() {
        if (header_line() != "ply") fail("not a PLY file (first line is not 'ply')");
        bool have_format = false;
        for (;;) {
            const std::string_view line = header_line();
            const auto w = words(line);
            if (w.empty()) continue;
            if (w[0] == "end_header") break;
            if (w[0] == "format") {
                if (w.size() < 2) fail("format without a type");
                if (w[1] == "ascii") binary_ = false;
                else if (w[1] == "binary_little_endian") binary_ = true, swap_ = std::endian::native != std::endian::little;
                else if (w[1] == "binary_big_endian") binary_ = true, swap_ = std::endian::native != std::endian::big;
                else fail("unknown format '" + std::string(w[1]) + "'");
                have_format = true;
            } else if (w[0] == "comment") {
                // MeshLab: "comment TextureFile name.png" (one per texture, in texnumber order)
                if (w.size() >= 2 && (w[1] == "TextureFile" || w[1] == "texturefile")) {
                    const std::size_t at = line.find(w[1]) + w[1].size();
                    std::string_view name = line.substr(at);
                    while (!name.empty() && is_space(name.front())) name.remove_prefix(1);
                    while (!name.empty() && is_space(name.back())) name.remove_suffix(1);
                    add_texture(name);
                }
            } else if (w[0] == "obj_info") {
            } else if (w[0] == "element") {
                if (w.size() != 3) fail("expected 'element <name> <count>'");
                Element e;
                e.name = std::string(w[1]);
                auto [q, ec] = std::from_chars(w[2].data(), w[2].data() + w[2].size(), e.count);
                if (ec != std::errc() || q != w[2].data() + w[2].size()) fail("malformed element count '" + std::string(w[2]) + "'");
                elements_.push_back(std::move(e));
            } else if (w[0] == "property") {
                if (elements_.empty()) fail("property before any element");
                Element& e = elements_.back();
                Property prop;
                if (w.size() == 5 && w[1] == "list") {
                    prop.list = true;
                    if (!parse_type(w[2], prop.count_type) || is_float(prop.count_type))
                        fail("bad list count type '" + std::string(w[2]) + "'");
                    if (!parse_type(w[3], prop.type)) fail("unknown property type '" + std::string(w[3]) + "'");
                    prop.name = std::string(w[4]);
                } else if (w.size() == 3) {
                    if (!parse_type(w[1], prop.type)) fail("unknown property type '" + std::string(w[1]) + "'");
                    prop.name = std::string(w[2]);
                } else {
                    fail("expected 'property <type> <name>' or 'property list <count type> <type> <name>'");
                }
                if (e.name == "vertex" && !prop.list) prop.role = vertex_role(prop.name);
                if (e.name == "face") prop.role = face_role(prop.name, prop.list);
                e.properties.push_back(std::move(prop));
            } else {
                fail("unknown header line '" + std::string(line) + "'");
            }
        }
        if (!have_format) fail("header has no format line");
        check_counts();
        in_header_ = false;
        ++line_;  // ASCII data starts on the line after end_header
    }

    // Every record takes some bytes (binary: its scalars and list counts; ASCII: a digit and a
    // separator per property), so the counts are bounded by what follows the header: a count
    // that lies is refused before any loop runs over it.
    void check_counts() const {
        const std::uint64_t available = std::uint64_t(end_ - p_) + 1;  // the last ASCII value may lack its separator
        std::uint64_t needed = 0;
        for (const Element& e : elements_) {
            std::uint64_t record = 0;
            for (const Property& prop : e.properties) record += binary_ ? type_size(prop.list ? prop.count_type : prop.type) : 2;
            if (record == 0 && e.count > 0)
                fail("element " + e.name + " declares " + std::to_string(e.count) + " records but no properties");
            if (record > 0 && e.count > (available - needed) / record)
                fail("unexpected end of file (header declares " + std::to_string(e.count) + " " + e.name + " elements of at least " +
                     std::to_string(record) + " bytes each; " + std::to_string(available - 1) + " bytes follow the header)");
            needed += record * e.count;
        }
    }

    void add_texture(std::string_view written) {
        std::string s(written);
        std::replace(s.begin(), s.end(), '\\', '/');
        const auto path = std::filesystem::absolute(file_.parent_path() / s).lexically_normal();
        if (const std::string problem = detail::texture_problem(path); !problem.empty())
            fail("texture '" + s + "' " + problem + " (" + path.string() + ")");
        Material m{std::filesystem::path(s).stem().string()};
        m.texture_file = path;
        mesh_.materials.push_back(std::move(m));
    }

    // ---- values ----------------------------------------------------------------------------
    template <class U>
    U load_raw() {
        U u;
        std::memcpy(&u, p_, sizeof(U));
        p_ += sizeof(U);
        if (swap_) {
            if constexpr (sizeof(U) == 2) u = static_cast<U>(__builtin_bswap16(static_cast<std::uint16_t>(u)));
            else if constexpr (sizeof(U) == 4) u = static_cast<U>(__builtin_bswap32(static_cast<std::uint32_t>(u)));
            else if constexpr (sizeof(U) == 8) u = static_cast<U>(__builtin_bswap64(static_cast<std::uint64_t>(u)));
        }
        return u;
    }

    double value(Type t) {
        if (!binary_) return ascii_value();
        if (std::size_t(end_ - p_) < type_size(t)) fail_truncated();
        switch (t) {
            case Type::i8: return static_cast<std::int8_t>(load_raw<std::uint8_t>());
            case Type::u8: return load_raw<std::uint8_t>();
            case Type::i16: return static_cast<std::int16_t>(load_raw<std::uint16_t>());
            case Type::u16: return load_raw<std::uint16_t>();
            case Type::i32: return static_cast<std::int32_t>(load_raw<std::uint32_t>());
            case Type::u32: return load_raw<std::uint32_t>();
            case Type::f32: return std::bit_cast<float>(load_raw<std::uint32_t>());
            case Type::f64: return std::bit_cast<double>(load_raw<std::uint64_t>());
        }
        return 0.0;
    }

    double ascii_value() {
        while (p_ < end_ && is_space(*p_)) {
            if (*p_ == '\n') ++line_;
            ++p_;
        }
        if (p_ == end_) fail_truncated();
        const char* start = p_;
        double d = 0.0;
        auto [q, ec] = std::from_chars(p_ + (*p_ == '+'), end_, d);
        if (ec != std::errc() || (q < end_ && !is_space(*q))) {
            const char* t = start;
            while (t < end_ && !is_space(*t)) ++t;
            fail("malformed number '" + std::string(start, t) + "'");
        }
        p_ = q;
        return d;
    }

    std::size_t list_count(const Property& prop) {
        const double n = value(prop.count_type);
        if (!(n >= 0) || n != std::floor(n)) fail("bad list length " + std::to_string(n) + " in " + prop.name);
        return static_cast<std::size_t>(n);
    }

    void skip_property(const Property& prop) {
        if (!prop.list) {
            if (binary_) {
                if (std::size_t(end_ - p_) < type_size(prop.type)) fail_truncated();
                p_ += type_size(prop.type);
            } else {
                ascii_value();
            }
            return;
        }
        const std::size_t n = list_count(prop);
        if (binary_) {
            if (std::size_t(end_ - p_) / type_size(prop.type) < n) fail_truncated();
            p_ += n * type_size(prop.type);
        } else {
            for (std::size_t i = 0; i < n; ++i) ascii_value();
        }
    }

    void skip_element(const Element& e) {
        for (record_ = 0; record_ < e.count; ++record_)
            for (const Property& prop : e.properties) skip_property(prop);
    }

    // ---- elements --------------------------------------------------------------------------
    void parse(const std::function<void(Mesh&)>* chunk, std::size_t max_triangles) {
        text_ = detail::map_file(file_);
        p_ = text_->data();
        end_ = p_ + text_->size();
        released_ = p_;
        chunk_ = chunk;
        max_triangles_ = max_triangles;
        parse_header();
        for (const Element& e : elements_) {
            element_ = &e;
            if (e.name == "vertex") read_vertices(e);
            else if (e.name == "face") read_faces(e);
            else skip_element(e);
        }
        element_ = nullptr;
        if (!have_faces_) throw InputError(file_.string() + ": no face element (a point cloud is not a mesh)");
        if (mesh_.triangle_count() == 0 && chunks_ == 0) throw InputError(file_.string() + ": no faces");
    }

    Mesh finish() {
        detail::finish_vertices(mesh_, std::span<const std::uint32_t>(vertex_source_), pool_colors_, any_uv_, origin_);
        return std::move(mesh_);
    }

    // Hands the faces so far on as a mesh of their own and starts the next chunk; gives the
    // pages read back to the kernel.
    void flush() {
        Mesh part = detail::take_chunk(mesh_);
        detail::finish_vertices(part, std::span<const std::uint32_t>(vertex_source_), pool_colors_, any_uv_, origin_);
        for (std::uint32_t source : vertex_source_) first_vertex_of_source_[source] = kNone;
        vertex_source_.clear();
        vertex_material_.clear();
        next_same_source_.clear();
        ++chunks_;
        (*chunk_)(part);
        const std::size_t page = std::size_t(::sysconf(_SC_PAGESIZE));
        if (p_ - released_ > (std::ptrdiff_t(64) << 20)) {
            const char* to = text_->data() + (std::size_t(p_ - text_->data()) / page) * page;
            ::madvise(const_cast<char*>(released_), std::size_t(to - released_), MADV_DONTNEED);
            released_ = to;
        }
    }

    std::size_t plausible(std::uint64_t count) const {  // never reserve more than the file can hold
        return static_cast<std::size_t>(std::min<std::uint64_t>(count, std::uint64_t(end_ - p_) / 3 + 1));
    }

    void read_vertices(const Element& e) {
        if (have_vertices_) fail("second vertex element");
        have_vertices_ = true;
        if (e.count >= kNone) fail("too many vertices");
        bool has[13] = {};
        for (const Property& prop : e.properties) has[int(prop.role)] = true;
        if (!has[int(Role::x)] || !has[int(Role::y)] || !has[int(Role::z)]) fail("vertex element lacks x, y or z");
        const bool colors = has[int(Role::r)] || has[int(Role::g)] || has[int(Role::b)];
        vertex_has_uv_ = has[int(Role::u)] && has[int(Role::v)];
        reserve_huge(pool_positions_, 3 * plausible(e.count));
        if (colors) reserve_huge(pool_colors_, 4 * plausible(e.count));
        if (vertex_has_uv_) reserve_huge(pool_uvs_, 2 * plausible(e.count));
        for (record_ = 0; record_ < e.count; ++record_) {
            double xyz[3] = {0, 0, 0}, rgba[4] = {255, 255, 255, 255}, uv[2] = {0, 0};
            for (const Property& prop : e.properties) {
                if (prop.role == Role::skip) {
                    skip_property(prop);
                    continue;
                }
                const double d = value(prop.type);
                const int r = int(prop.role);
                if (r <= int(Role::z)) xyz[r - int(Role::x)] = d;
                else if (r <= int(Role::a)) rgba[r - int(Role::r)] = is_float(prop.type) ? d * 255.0 : d;
                else uv[r - int(Role::u)] = d;
            }
            if (!std::isfinite(xyz[0]) || !std::isfinite(xyz[1]) || !std::isfinite(xyz[2]))
                fail("vertex " + std::to_string(record_) + " has a non-finite coordinate");
            for (double x : xyz)
                if (!detail::sane_coordinate(x)) fail("vertex " + std::to_string(record_) + ": " + detail::coordinate_problem(x));
            if (record_ == 0) origin_ = detail::choose_origin(xyz[0], xyz[1], xyz[2]);
            for (int i = 0; i < 3; ++i) pool_positions_.push_back(static_cast<float>(xyz[i] - origin_[i]));
            if (colors)
                for (double c : rgba) pool_colors_.push_back(static_cast<std::uint8_t>(std::lround(std::clamp(c, 0.0, 255.0))));
            if (vertex_has_uv_) {
                if (!std::isfinite(uv[0]) || !std::isfinite(uv[1])) fail("vertex " + std::to_string(record_) + " has a non-finite texture coordinate");
                pool_uvs_.push_back(static_cast<float>(uv[0]));
                pool_uvs_.push_back(static_cast<float>(1.0 - uv[1]));  // PLY v grows upwards
            }
        }
        reserve_huge(first_vertex_of_source_, std::size_t(e.count));
        first_vertex_of_source_.assign(std::size_t(e.count), kNone);
    }

    void read_faces(const Element& e) {
        if (!have_vertices_) fail("face element before the vertex element");
        have_faces_ = true;
        bool has_indices = false;
        for (const Property& prop : e.properties) has_indices |= prop.role == Role::indices;
        if (!has_indices) fail("face element has no vertex_indices list");
        if (mesh_.materials.empty()) mesh_.materials.push_back(Material{"default"});
        const std::size_t nv = pool_positions_.size() / 3;
        reserve_huge(mesh_.indices, 3 * plausible(e.count));
        for (record_ = 0; record_ < e.count; ++record_) {
            corners_.clear();
            corner_uvs_.clear();
            std::uint32_t material = 0;
            for (const Property& prop : e.properties) {
                if (prop.role == Role::indices) {
                    const std::size_t n = list_count(prop);
                    for (std::size_t i = 0; i < n; ++i) {
                        const double d = value(prop.type);
                        if (!(d >= 0 && d < double(nv)) || d != std::floor(d))
                            fail("face " + std::to_string(record_) + ": vertex index " + format_index(d) +
                                 " out of range (" + std::to_string(nv) + " vertices)");
                        corners_.push_back(static_cast<std::uint32_t>(d));
                    }
                } else if (prop.role == Role::texcoord) {
                    const std::size_t n = list_count(prop);
                    for (std::size_t i = 0; i < n; ++i) {
                        const double d = value(prop.type);
                        if (!std::isfinite(d)) fail("face " + std::to_string(record_) + " has a non-finite texture coordinate");
                        corner_uvs_.push_back(static_cast<float>(i % 2 ? 1.0 - d : d));
                    }
                } else if (prop.role == Role::texnumber) {
                    const double d = value(prop.type);
                    if (!(d >= 0 && d < double(mesh_.materials.size())) || d != std::floor(d))
                        fail("face " + std::to_string(record_) + ": texnumber " + format_index(d) + " out of range (" +
                             std::to_string(mesh_.materials.size()) + " textures)");
                    material = static_cast<std::uint32_t>(d);
                } else {
                    skip_property(prop);
                }
            }
            if (corners_.size() < 3) fail("face " + std::to_string(record_) + " has fewer than 3 vertices");
            const bool wedge_uv = !corner_uvs_.empty();
            if (wedge_uv && corner_uvs_.size() != 2 * corners_.size())
                fail("face " + std::to_string(record_) + ": texcoord has " + std::to_string(corner_uvs_.size()) +
                     " values, expected " + std::to_string(2 * corners_.size()));
            for (std::size_t i = 1; i + 1 < corners_.size(); ++i)  // PLY polygons are convex in practice
                for (std::size_t c : {std::size_t(0), i, i + 1}) {
                    float uv[2] = {0, 0};
                    bool has_uv = false;
                    if (wedge_uv) {
                        uv[0] = corner_uvs_[2 * c], uv[1] = corner_uvs_[2 * c + 1], has_uv = true;
                    } else if (vertex_has_uv_) {
                        uv[0] = pool_uvs_[2 * std::size_t(corners_[c])], uv[1] = pool_uvs_[2 * std::size_t(corners_[c]) + 1];
                        has_uv = true;
                    }
                    grow_huge(mesh_.indices, 1);
                    mesh_.indices.push_back(vertex_for(corners_[c], uv, has_uv, material));
                }
            grow_huge(mesh_.triangle_material, corners_.size() - 2);
            mesh_.triangle_material.insert(mesh_.triangle_material.end(), corners_.size() - 2, material);
            if (chunk_ && mesh_.triangle_count() >= max_triangles_) flush();
        }
    }

    static std::string format_index(double d) {
        if (d == std::floor(d) && std::abs(d) < 1e18) return std::to_string(static_cast<long long>(d));
        return std::to_string(d);
    }

    // Vertices are shared on (source vertex, uv, material): MeshLab's per-corner texcoords and
    // texture boundaries become seams.
    std::uint32_t vertex_for(std::uint32_t source, const float uv[2], bool has_uv, std::uint32_t material) {
        std::uint32_t& head = first_vertex_of_source_[source];
        for (std::uint32_t v = head; v != kNone; v = next_same_source_[v])
            if (vertex_material_[v] == material && std::memcmp(&mesh_.uvs[2 * std::size_t(v)], uv, 2 * sizeof(float)) == 0)
                return v;
        const std::size_t id = vertex_source_.size();
        if (id >= kNone) fail("more than 4 billion vertices");
        const float* q = &pool_positions_[3 * std::size_t(source)];
        grow_huge(mesh_.positions, 3);
        grow_huge(mesh_.uvs, 2);
        grow_huge(vertex_source_, 1);
        grow_huge(vertex_material_, 1);
        grow_huge(next_same_source_, 1);
        mesh_.positions.insert(mesh_.positions.end(), q, q + 3);
        mesh_.uvs.insert(mesh_.uvs.end(), uv, uv + 2);
        any_uv_ |= has_uv;
        vertex_source_.push_back(source);
        vertex_material_.push_back(material);
        next_same_source_.push_back(head);
        head = static_cast<std::uint32_t>(id);
        return head;
    }

    std::filesystem::path file_;
    std::shared_ptr<const std::string_view> text_;
    const char* p_ = nullptr;
    const char* end_ = nullptr;
    const char* released_ = nullptr;  // the pages before it are given back (chunked reading)
    const std::function<void(Mesh&)>* chunk_ = nullptr;
    std::size_t max_triangles_ = 0, chunks_ = 0;
    bool binary_ = false, swap_ = false, in_header_ = true;
    std::size_t line_ = 0;
    const Element* element_ = nullptr;
    std::uint64_t record_ = 0;
    std::vector<Element> elements_;

    std::array<double, 3> origin_{0, 0, 0};
    std::vector<float> pool_positions_, pool_uvs_;
    std::vector<std::uint8_t> pool_colors_;
    std::vector<std::uint32_t> first_vertex_of_source_;
    bool have_vertices_ = false, have_faces_ = false, vertex_has_uv_ = false, any_uv_ = false;

    std::vector<std::uint32_t> vertex_source_, vertex_material_, next_same_source_;
    std::vector<std::uint32_t> corners_;
    std::vector<float> corner_uvs_;
    Mesh mesh_;
};

}  // namespace

Mesh read_ply(const std::filesystem::path& file) { return PlyReader(file).read(); }

void read_ply_chunks(const std::filesystem::path& file, std::size_t max_triangles, const std::function<void(Mesh&)>& chunk) {
    PlyReader(file).read_chunks(std::max<std::size_t>(1, max_triangles), chunk);
}

}  // namespace tessera
