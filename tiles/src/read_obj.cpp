// read_obj: Wavefront OBJ + MTL, one pass over a memory-mapped file, no per-line allocation.
#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <functional>
#include <charconv>
#include <cmath>
#include <cstring>
#include <limits>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

#include <tbb/blocked_range.h>
#include <tbb/global_control.h>
#include <tbb/parallel_reduce.h>
#include <tbb/parallel_pipeline.h>

#include "tessera/large_buffer.hpp"
#include "tessera/readers.hpp"
#include "reader_detail.hpp"


namespace tessera {
namespace {

constexpr std::uint32_t kNone = std::numeric_limits<std::uint32_t>::max();

inline bool is_blank(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\f' || c == '\v'; }
inline const char* skip_blank(const char* p, const char* e) {
    while (p < e && is_blank(*p)) ++p;
    return p;
}
inline const char* token_end(const char* p, const char* e) {
    while (p < e && !is_blank(*p)) ++p;
    return p;
}
inline std::string_view trim(std::string_view s) {
    while (!s.empty() && is_blank(s.front())) s.remove_prefix(1);
    while (!s.empty() && is_blank(s.back())) s.remove_suffix(1);
    return s;
}
inline bool iequals(std::string_view a, std::string_view b) {
    if (a.size() != b.size()) return false;
    for (std::size_t i = 0; i < a.size(); ++i)
        if ((a[i] | 0x20) != (b[i] | 0x20)) return false;
    return true;
}

// Calls fn(begin, end, line_number) for each line, CR stripped; joins lines ending in '\'.
// Returns the number of lines.
template <class Fn>
std::size_t for_each_line(std::string_view text, std::string& joined, Fn&& fn) {
    const char* p = text.data();
    const char* const end = p + text.size();
    std::size_t line = 0;
    while (p < end) {
        ++line;
        const std::size_t first_line = line;
        const char* nl = static_cast<const char*>(std::memchr(p, '\n', std::size_t(end - p)));
        const char* le = nl ? nl : end;
        const char* next = nl ? nl + 1 : end;
        const char* t = le;
        if (t > p && t[-1] == '\r') --t;
        if (t > p && t[-1] == '\\') {
            joined.assign(p, t - 1);
            while (next < end) {
                ++line;
                nl = static_cast<const char*>(std::memchr(next, '\n', std::size_t(end - next)));
                le = nl ? nl : end;
                t = le;
                if (t > next && t[-1] == '\r') --t;
                const bool more = t > next && t[-1] == '\\';
                joined.push_back(' ');
                joined.append(next, more ? t - 1 : t);
                next = nl ? nl + 1 : end;
                if (!more) break;
            }
            fn(joined.data(), joined.data() + joined.size(), first_line);
        } else {
            fn(p, t, first_line);
        }
        p = next;
    }
    return line;
}

// Options of map_Kd and how many arguments each takes (-o/-s/-t take up to three numbers).
int map_option_arguments(std::string_view opt) {
    if (opt == "-o" || opt == "-s" || opt == "-t") return -3;
    if (opt == "-mm") return 2;
    if (opt == "-blendu" || opt == "-blendv" || opt == "-cc" || opt == "-clamp" || opt == "-bm" ||
        opt == "-boost" || opt == "-texres" || opt == "-imfchan" || opt == "-type")
        return 1;
    return 0;
}

bool looks_numeric(std::string_view tok) {
    double d;
    if (!tok.empty() && tok.front() == '+') tok.remove_prefix(1);
    auto [q, ec] = std::from_chars(tok.data(), tok.data() + tok.size(), d);
    return ec == std::errc() && q == tok.data() + tok.size();
}

// A texture path as exporters write it: relative to the MTL, maybe with Windows separators or a
// Windows absolute path (then the file is looked for next to the MTL).
std::filesystem::path resolve_texture(std::string_view written, const std::filesystem::path& dir) {
    std::string s(written);
    std::replace(s.begin(), s.end(), '\\', '/');
    std::filesystem::path p(s);
    const bool windows_absolute = s.size() > 2 && s[1] == ':' && s[2] == '/';
    if (!windows_absolute) {
        const auto full = std::filesystem::absolute(p.is_absolute() ? p : dir / p).lexically_normal();
        if (std::filesystem::exists(full) || p.is_absolute()) return full;
    }
    auto beside = std::filesystem::absolute(dir / p.filename()).lexically_normal();
    if (std::filesystem::exists(beside)) return beside;
    return std::filesystem::absolute(dir / p).lexically_normal();
}

constexpr long long kNoIndex = std::numeric_limits<long long>::min();
constexpr std::uint64_t kNoUv = std::numeric_limits<std::uint64_t>::max();
constexpr std::size_t kPieceBytes = std::size_t(4) << 20;

// One byte range of the file, cut at a line end, parsed on its own (on any thread): its `v`, `vt`
// and `f` lines with the indices as written, and its material lines with where they stand among
// the faces. The reader stitches the pieces in file order: that resolves the indices (relative
// ones count the vertices of every piece before) and numbers the lines.
struct Piece {
    const char* begin = nullptr;
    const char* end = nullptr;
    std::size_t lines = 0;
    std::vector<double> positions;      // 3 per `v`
    std::vector<std::uint8_t> colors;   // 4 per `v` (white when it has none)
    std::vector<std::uint8_t> colored;  // 1 per `v`: whether it has a colour
    std::vector<float> uvs;             // 2 per `vt`, v already flipped
    struct Face {
        std::size_t line, first_corner, corners;
        std::size_t vertices, uvs;  // of this piece, before the face
    };
    std::vector<Face> faces;
    std::vector<long long> corners;  // 2 per corner: vertex and uv index as written (kNoIndex: none)
    struct MaterialLine {
        std::size_t line, faces;  // the faces of this piece before it
        bool library;             // mtllib, else usemtl
        std::string text;
    };
    std::vector<MaterialLine> materials;
    // The first malformed line (parsing stops there); if it is a face, faces.back() holds the
    // corners read before the problem, which are resolved first, as a serial parse would.
    std::string error;
    std::size_t error_line = 0;
    bool error_in_face = false;

    // Room for what a piece of `bytes` can hold at most (the shortest lines: "v 1 2 3",
    // "vt 1", "f 1 2 3"), in buffers the kernel faults in as they fill, 2 MB at a time.
    void reserve(std::size_t bytes) {
        const std::size_t lines = bytes / 8 + 1, uv_lines = bytes / 5 + 1, face_corners = bytes / 2 + 1;
        reserve_huge(positions, 3 * lines);
        reserve_huge(colors, 4 * lines);
        reserve_huge(colored, lines);
        reserve_huge(uvs, 2 * uv_lines);
        reserve_huge(faces, lines);
        reserve_huge(corners, 2 * face_corners);
    }

    void clear() {
        lines = 0;
        positions.clear();
        colors.clear();
        colored.clear();
        uvs.clear();
        faces.clear();
        corners.clear();
        materials.clear();
        error.clear();
        error_line = 0;
        error_in_face = false;
    }
};

// Where the piece starting at `from` ends: past the first line end after kPieceBytes that does
// not continue the line ('\' before it).
const char* piece_end(const char* from, const char* end) {
    if (std::size_t(end - from) <= kPieceBytes) return end;
    const char* p = from + kPieceBytes;
    while (const char* nl = static_cast<const char*>(std::memchr(p, '\n', std::size_t(end - p)))) {
        const char* t = nl;
        if (t > from && t[-1] == '\r') --t;
        if (!(t > from && t[-1] == '\\')) return nl + 1;
        p = nl + 1;
    }
    return end;
}

// Lines starting "v " and "f " (tabs and continued lines aside): what the reader reserves room for.
// One pass over the file on TBB's threads, in byte counters that the compiler vectorises: a few
// percent of the parse. With `release` (a streamed file), the pages counted are given back to the
// kernel as it goes: touched whole, the map of a 100 M-triangle OBJ made the read's peak RSS 7.5 GB.
struct LineCounts {
    std::size_t vertices = 0, faces = 0;
};
LineCounts count_lines(std::string_view text, bool release) {
    if (text.size() < 3) return {};
    const char* t = text.data();
    const std::uintptr_t page = std::uintptr_t(::sysconf(_SC_PAGESIZE));
    LineCounts c = tbb::parallel_reduce(
        tbb::blocked_range<std::size_t>(0, text.size() - 2, std::size_t(1) << 20), LineCounts{},
        [t, release, page](const tbb::blocked_range<std::size_t>& r, LineCounts c) {
            for (std::size_t b = r.begin(); b < r.end(); b += 255) {
                const std::size_t e = std::min(b + 255, r.end());
                std::uint8_t v = 0, f = 0;
                for (std::size_t i = b; i < e; ++i) {
                    const std::uint8_t line = (t[i] == '\n') & (t[i + 2] == ' ');
                    v += line & (t[i + 1] == 'v');
                    f += line & (t[i + 1] == 'f');
                }
                c.vertices += v;
                c.faces += f;
            }
            if (release) {
                // The range's whole pages only, at most the grain, 1 MB (a neighbour may still read
                // the bytes around it; a page given back reads the same again, from the page cache).
                const std::uintptr_t a = (reinterpret_cast<std::uintptr_t>(t + r.begin()) + page - 1) & ~(page - 1);
                const std::uintptr_t b = reinterpret_cast<std::uintptr_t>(t + r.end()) & ~(page - 1);
                if (b > a) ::madvise(reinterpret_cast<void*>(a), b - a, MADV_DONTNEED);
            }
            return c;
        },
        [](LineCounts a, const LineCounts& b) {
            a.vertices += b.vertices;
            a.faces += b.faces;
            return a;
        });
    c.vertices += t[0] == 'v' && t[1] == ' ';
    c.faces += t[0] == 'f' && t[1] == ' ';
    return c;
}

class PieceParser {
public:
    explicit PieceParser(Piece& piece) : piece_(piece) {}

    void run() {
        std::string joined;
        try {
            piece_.lines = for_each_line(std::string_view(piece_.begin, std::size_t(piece_.end - piece_.begin)), joined,
                                         [this](const char* b, const char* e, std::size_t line) {
                                             line_ = line;
                                             parse_line(b, e);
                                         });
        } catch (const Malformed& m) {
            piece_.error = m.what;
            piece_.error_line = line_;
        }
    }

private:
    struct Malformed {
        std::string what;
    };
    [[noreturn]] static void fail(std::string what) { throw Malformed{std::move(what)}; }

    // Next number on the line, or false at the end of the line (or at a trailing comment).
    static bool next_number(const char*& p, const char* e, double& out) {
        p = skip_blank(p, e);
        if (p == e || *p == '#') return false;
        const char* start = p;
        if (*p == '+') ++p;
        auto [q, ec] = std::from_chars(p, e, out);
        if (ec != std::errc() || (q < e && !is_blank(*q) && *q != '#'))
            fail("malformed number '" + std::string(start, token_end(start, e)) + "'");
        if (!std::isfinite(out)) fail("non-finite number '" + std::string(start, q) + "'");
        p = q;
        return true;
    }

    void parse_line(const char* p, const char* e) {
        p = skip_blank(p, e);
        if (p == e || *p == '#') return;
        const char* k = token_end(p, e);
        const std::string_view key(p, std::size_t(k - p));
        if (key == "v") return parse_vertex(k, e);
        if (key == "vt") return parse_uv(k, e);
        if (key == "f") return parse_face(k, e);
        if (key == "usemtl" || key == "mtllib")
            piece_.materials.push_back({line_, piece_.faces.size(), key == "mtllib",
                                        std::string(trim(std::string_view(k, std::size_t(e - k))))});
        // vn, o, g, s, l, p and free-form geometry carry nothing Tessera keeps.
    }

    void parse_vertex(const char* p, const char* e) {
        double v[7];
        int n = 0;
        while (n < 7 && next_number(p, e, v[n])) ++n;
        if (n < 3) fail("vertex needs 3 coordinates, found " + std::to_string(n));
        for (int i = 0; i < 3; ++i)
            if (!detail::sane_coordinate(v[i])) fail(detail::coordinate_problem(v[i]));
        piece_.positions.insert(piece_.positions.end(), v, v + 3);
        std::uint8_t c[4] = {255, 255, 255, 255};
        if (n >= 6) {
            const double scale = (v[3] > 1.0 || v[4] > 1.0 || v[5] > 1.0) ? 1.0 / 255.0 : 1.0;
            for (int i = 3; i < 6; ++i)
                c[i - 3] = static_cast<std::uint8_t>(std::lround(std::clamp(v[i] * scale, 0.0, 1.0) * 255.0));
        }
        piece_.colors.insert(piece_.colors.end(), c, c + 4);
        piece_.colored.push_back(n >= 6);
    }

    void parse_uv(const char* p, const char* e) {
        double u = 0.0, v = 0.0, w;
        if (!next_number(p, e, u)) fail("texture coordinate needs at least 1 value");
        if (next_number(p, e, v)) next_number(p, e, w);
        piece_.uvs.push_back(static_cast<float>(u));
        piece_.uvs.push_back(static_cast<float>(1.0 - v));  // OBJ v grows upwards, glTF downwards
    }

    // One integer of a corner token; false if the field is empty ("1//3").
    static bool corner_field(const char*& p, const char* e, long long& out, const char* token) {
        if (p == e || *p == '/') return false;
        auto [q, ec] = std::from_chars(p, e, out);
        if (ec != std::errc() || (q < e && *q != '/' && !is_blank(*q)))
            fail("malformed face corner '" + std::string(token, token_end(token, e)) + "'");
        p = q;
        return true;
    }

    void parse_face(const char* p, const char* e) {
        Piece::Face face{line_, piece_.corners.size() / 2, 0, piece_.colored.size(), piece_.uvs.size() / 2};
        try {
            for (p = skip_blank(p, e); p < e && *p != '#'; p = skip_blank(p, e)) {
                const char* token = p;
                long long vi = 0, ti = 0, ni = 0;
                if (!corner_field(p, e, vi, token)) fail("malformed face corner '" + std::string(token, token_end(token, e)) + "'");
                piece_.corners.insert(piece_.corners.end(), {vi, kNoIndex});
                ++face.corners;
                if (p < e && *p == '/') {
                    ++p;
                    if (corner_field(p, e, ti, token)) piece_.corners.back() = std::max(ti, kNoIndex + 1);
                    if (p < e && *p == '/') {
                        ++p;
                        corner_field(p, e, ni, token);  // normals are not kept
                    }
                }
                if (p < e && !is_blank(*p)) fail("malformed face corner '" + std::string(token, token_end(token, e)) + "'");
            }
        } catch (const Malformed&) {
            piece_.faces.push_back(face);
            piece_.error_in_face = true;
            throw;
        }
        piece_.faces.push_back(face);
    }

    Piece& piece_;
    std::size_t line_ = 0;
};

class ObjReader {
public:
    explicit ObjReader(std::filesystem::path file) : file_(std::move(file)) {}

    Mesh read() {
        parse(nullptr, 0);
        return finish();
    }

    // The faces in chunks of at most `max_triangles` (cut after a face line), each chunk with its
    // own vertices; the pages of the file already parsed are given back as it goes, so memory holds
    // the `v`/`vt` pools, one chunk and the pieces in flight.
    void read_chunks(std::size_t max_triangles, const std::function<void(Mesh&)>& chunk) {
        parse(&chunk, max_triangles);
        if (mesh_.triangle_count() > 0 || chunks_ == 0) {
            Mesh last = finish();
            chunk(last);
        }
    }

private:
    struct Corner {
        std::uint64_t position;
        std::uint64_t uv;
    };

    [[noreturn]] void fail(const std::string& what) const {
        throw InputError(file_.string() + ":" + std::to_string(line_) + ": " + what);
    }

    // Pieces of the file are parsed on TBB's threads and stitched here in file order; with
    // `chunk`, the faces are handed on in chunks and the pages of the file already stitched given
    // back to the kernel.
    void parse(const std::function<void(Mesh&)>* chunk, std::size_t max_triangles) {
        const auto text = detail::map_file(file_);
        const LineCounts lines = count_lines(*text, chunk != nullptr);
        vertex_hint_ = lines.vertices;
        triangle_hint_ = lines.faces;
        chunk_triangles_ = chunk ? max_triangles : 0;
        reserve_huge(pool_positions_, 3 * vertex_hint_);
        reserve_huge(first_vertex_of_position_, vertex_hint_);
        reserve_chunk();
        const char* const end = text->data() + text->size();
        const char* next = text->data();
        const char* released = text->data();
        const std::size_t page = std::size_t(::sysconf(_SC_PAGESIZE));
        const std::size_t threads = tbb::global_control::active_value(tbb::global_control::max_allowed_parallelism);
        // Pieces live in `pieces`, not in the pipeline's tokens: TBB drops the items in flight,
        // unreleased, when a stage throws (a bad line).
        std::vector<std::unique_ptr<Piece>> pieces;
        using Ptr = Piece*;
        // Pieces stitched are parsed into again: their buffers keep their capacity, so that
        // parsing allocates (and faults in) no fresh memory piece after piece.
        std::vector<Ptr> spare;
        std::mutex spare_mutex;
        tbb::parallel_pipeline(
            2 * threads + 2,
            tbb::make_filter<void, Ptr>(tbb::filter_mode::serial_in_order,
                                        [&](tbb::flow_control& control) {
                                            if (next == end) {
                                                control.stop();
                                                return Ptr();
                                            }
                                            Ptr piece = nullptr;
                                            {
                                                std::lock_guard lock(spare_mutex);
                                                if (!spare.empty()) {
                                                    piece = std::move(spare.back());
                                                    spare.pop_back();
                                                }
                                            }
                                            if (piece)
                                                piece->clear();
                                            else
                                                piece = pieces.emplace_back(std::make_unique<Piece>()).get();
                                            piece->begin = next;
                                            piece->end = next = piece_end(next, end);
                                            piece->reserve(std::size_t(piece->end - piece->begin));
                                            return piece;
                                        }) &
                tbb::make_filter<Ptr, Ptr>(tbb::filter_mode::parallel,
                                           [](Ptr piece) {
                                               PieceParser(*piece).run();
                                               return piece;
                                           }) &
                tbb::make_filter<Ptr, void>(tbb::filter_mode::serial_in_order, [&](Ptr piece) {
                    stitch(*piece, chunk, max_triangles);
                    if (chunk && piece->end - released > (std::ptrdiff_t(64) << 20)) {
                        const char* to = text->data() + (std::size_t(piece->end - text->data()) / page) * page;
                        ::madvise(const_cast<char*>(released), std::size_t(to - released), MADV_DONTNEED);
                        released = to;
                    }
                    std::lock_guard lock(spare_mutex);
                    spare.push_back(std::move(piece));
                }));
    }

    // A parsed piece, in file order: its vertices join the pools, its faces are resolved and
    // emitted, its material lines take effect where they stood.
    void stitch(const Piece& piece, const std::function<void(Mesh&)>* chunk, std::size_t max_triangles) {
        std::size_t v = 0, t = 0, m = 0;  // the piece's vertices, uvs and material lines taken
        grow_huge(pool_positions_, piece.positions.size());
        grow_huge(first_vertex_of_position_, piece.colored.size());
        grow_huge(pool_uvs_, piece.uvs.size());
        const auto take = [&](std::size_t vertices, std::size_t uvs) {
            for (; v < vertices; ++v) add_vertex(&piece.positions[3 * v], &piece.colors[4 * v], piece.colored[v] != 0);
            pool_uvs_.insert(pool_uvs_.end(), piece.uvs.begin() + std::ptrdiff_t(2 * t), piece.uvs.begin() + std::ptrdiff_t(2 * uvs));
            t = uvs;
        };
        const auto material_lines = [&](std::size_t faces) {
            for (; m < piece.materials.size() && piece.materials[m].faces <= faces; ++m) {
                line_ = line_base_ + piece.materials[m].line;
                if (piece.materials[m].library)
                    load_libraries(piece.materials[m].text);
                else
                    use_material(piece.materials[m].text);
            }
        };
        for (std::size_t f = 0; f < piece.faces.size(); ++f) {
            material_lines(f);
            const Piece::Face& face = piece.faces[f];
            take(face.vertices, face.uvs);
            line_ = line_base_ + face.line;
            const bool broken = piece.error_in_face && f + 1 == piece.faces.size();
            add_face(&piece.corners[2 * face.first_corner], face.corners, broken);
            if (broken) break;
            if (chunk && mesh_.triangle_count() >= max_triangles) flush(*chunk);
        }
        material_lines(piece.faces.size());
        take(piece.colored.size(), piece.uvs.size() / 2);
        if (!piece.error.empty()) {
            line_ = line_base_ + piece.error_line;
            fail(piece.error);
        }
        line_base_ += piece.lines;
    }

    void add_vertex(const double* v, const std::uint8_t* color, bool colored) {
        if (pool_positions_.empty()) origin_ = detail::choose_origin(v[0], v[1], v[2]);
        if (first_vertex_of_position_.size() >= kNone) fail("more than 4 billion vertices");
        for (int i = 0; i < 3; ++i) pool_positions_.push_back(static_cast<float>(v[i] - origin_[std::size_t(i)]));
        first_vertex_of_position_.push_back(kNone);
        if (colored) {
            if (pool_colors_.empty()) pool_colors_.assign(4 * (first_vertex_of_position_.size() - 1), 255);
            pool_colors_.insert(pool_colors_.end(), color, color + 4);
        } else if (!pool_colors_.empty()) {
            pool_colors_.insert(pool_colors_.end(), {255, 255, 255, 255});
        }
    }

    std::uint64_t resolve(long long index, std::size_t count, const char* what) const {
        if (index > 0 && std::size_t(index) <= count) return std::uint64_t(index - 1);
        if (index < 0 && index >= -static_cast<long long>(count)) return std::uint64_t(static_cast<long long>(count) + index);
        fail(std::string("face ") + what + " index " + std::to_string(index) + " out of range (" + std::to_string(count) +
             (what[0] == 'v' ? " vertices)" : " texture coordinates)"));
    }

    // A face's corners as written: resolved against the pools as they are at its line; a face
    // whose line is malformed (`broken`) only has the corners before the problem resolved.
    void add_face(const long long* corner, std::size_t count, bool broken) {
        corners_.clear();
        const std::size_t nv = first_vertex_of_position_.size();
        const std::size_t nt = pool_uvs_.size() / 2;
        for (std::size_t i = 0; i < count; ++i) {
            Corner c{resolve(corner[2 * i], nv, "vertex"), kNoUv};
            if (corner[2 * i + 1] != kNoIndex) c.uv = resolve(corner[2 * i + 1], nt, "texture coordinate");
            corners_.push_back(c);
        }
        if (broken) return;
        if (corners_.size() < 3) fail("face needs at least 3 corners, found " + std::to_string(corners_.size()));
        if (material_ == kNone) material_ = default_material();
        if (corners_.size() == 3) return emit(0, 1, 2);
        if (corners_.size() == 4) return emit_quad();
        emit_polygon();
    }
    std::array<float, 3> corner_position(std::size_t i) const {
        const float* q = &pool_positions_[3 * std::size_t(corners_[i].position)];
        return {q[0], q[1], q[2]};
    }

    std::array<double, 3> newell_normal() const {
        std::array<double, 3> n{0, 0, 0};
        for (std::size_t i = 0, m = corners_.size(); i < m; ++i) {
            const auto a = corner_position(i), b = corner_position((i + 1) % m);
            n[0] += (double(a[1]) - b[1]) * (double(a[2]) + b[2]);
            n[1] += (double(a[2]) - b[2]) * (double(a[0]) + b[0]);
            n[2] += (double(a[0]) - b[0]) * (double(a[1]) + b[1]);
        }
        return n;
    }

    // A concave quad must be split along the diagonal through its reflex corner.
    void emit_quad() {
        const auto n = newell_normal();
        auto reflex = [&](std::size_t i) {
            const auto a = corner_position((i + 3) % 4), b = corner_position(i), c = corner_position((i + 1) % 4);
            const double e1[3] = {double(b[0]) - a[0], double(b[1]) - a[1], double(b[2]) - a[2]};
            const double e2[3] = {double(c[0]) - b[0], double(c[1]) - b[1], double(c[2]) - b[2]};
            const double x[3] = {e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2],
                                 e1[0] * e2[1] - e1[1] * e2[0]};
            return x[0] * n[0] + x[1] * n[1] + x[2] * n[2] < 0.0;
        };
        if (reflex(1) || reflex(3)) {
            emit(1, 2, 3);
            emit(1, 3, 0);
        } else {
            emit(0, 1, 2);
            emit(0, 2, 3);
        }
    }

    // Ear clipping in the plane of the polygon's Newell normal; falls back to a fan when the
    // polygon is degenerate or self-intersecting.
    void emit_polygon() {
        const auto n = newell_normal();
        int axis = 0;
        if (std::abs(n[1]) > std::abs(n[axis])) axis = 1;
        if (std::abs(n[2]) > std::abs(n[axis])) axis = 2;
        const int ax = (axis + 1) % 3, ay = (axis + 2) % 3;
        const double sign = n[axis] >= 0 ? 1.0 : -1.0;
        ring_.clear();
        for (std::size_t i = 0; i < corners_.size(); ++i) ring_.push_back(static_cast<std::uint32_t>(i));
        auto pt = [&](std::uint32_t i) {
            const auto p = corner_position(i);
            return std::array<double, 2>{p[ax], p[ay]};
        };
        auto cross = [](const std::array<double, 2>& a, const std::array<double, 2>& b, const std::array<double, 2>& c) {
            return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
        };
        while (ring_.size() > 3) {
            const std::size_t m = ring_.size();
            bool clipped = false;
            for (std::size_t i = 0; i < m && !clipped; ++i) {
                const std::uint32_t i0 = ring_[(i + m - 1) % m], i1 = ring_[i], i2 = ring_[(i + 1) % m];
                const auto a = pt(i0), b = pt(i1), c = pt(i2);
                if (sign * cross(a, b, c) <= 0.0) continue;  // reflex or flat corner
                bool inside = false;
                for (std::size_t j = 0; j < m && !inside; ++j) {
                    const std::uint32_t k = ring_[j];
                    if (k == i0 || k == i1 || k == i2) continue;
                    const auto q = pt(k);
                    inside = sign * cross(a, b, q) >= 0 && sign * cross(b, c, q) >= 0 && sign * cross(c, a, q) >= 0;
                }
                if (inside) continue;
                emit(i0, i1, i2);
                ring_.erase(ring_.begin() + std::ptrdiff_t(i));
                clipped = true;
            }
            if (!clipped) break;
        }
        for (std::size_t i = 1; i + 1 < ring_.size(); ++i) emit(ring_[0], ring_[i], ring_[i + 1]);
    }

    void emit(std::size_t a, std::size_t b, std::size_t c) {
        grow_huge(mesh_.indices, 3);
        grow_huge(mesh_.triangle_material, 1);
        mesh_.indices.push_back(vertex_for(corners_[a]));
        mesh_.indices.push_back(vertex_for(corners_[b]));
        mesh_.indices.push_back(vertex_for(corners_[c]));
        mesh_.triangle_material.push_back(material_);
    }

    // Vertices are shared on (position, uv, material) only, so uv seams and material boundaries
    // stay seams. Each position keeps a short chain of the vertices made from it.
    std::uint32_t vertex_for(const Corner& c) {
        std::uint32_t& head = first_vertex_of_position_[c.position];
        for (std::uint32_t v = head; v != kNone; v = vertex_key_[v].next)
            if ((any_uv_ ? vertex_uv_[v] : kNoUv) == c.uv && vertex_key_[v].material == material_) return v;
        const std::size_t id = vertex_position_.size();
        if (id >= kNone) fail("more than 4 billion vertices");
        const float* q = &pool_positions_[3 * std::size_t(c.position)];
        grow_huge(mesh_.positions, 3);
        mesh_.positions.insert(mesh_.positions.end(), q, q + 3);
        if (c.uv != kNoUv && !any_uv_) {  // the vertices before had none
            mesh_.uvs.assign(2 * id, 0.0f);
            vertex_uv_.assign(id, kNoUv);
            any_uv_ = true;
        }
        if (any_uv_) {
            grow_huge(mesh_.uvs, 2);
            grow_huge(vertex_uv_, 1);
            if (c.uv != kNoUv)
                mesh_.uvs.insert(mesh_.uvs.end(), &pool_uvs_[2 * std::size_t(c.uv)], &pool_uvs_[2 * std::size_t(c.uv)] + 2);
            else
                mesh_.uvs.insert(mesh_.uvs.end(), {0.0f, 0.0f});
            vertex_uv_.push_back(c.uv);
        }
        grow_huge(vertex_position_, 1);
        grow_huge(vertex_key_, 1);
        vertex_position_.push_back(std::uint32_t(c.position));
        vertex_key_.push_back({material_, head});
        head = static_cast<std::uint32_t>(id);
        return head;
    }

    std::uint32_t default_material() {
        if (default_material_ == kNone) {
            default_material_ = static_cast<std::uint32_t>(mesh_.materials.size());
            mesh_.materials.push_back(Material{"default"});
        }
        return default_material_;
    }

    void use_material(std::string_view name) {
        name_.assign(name);
        if (auto it = used_.find(name_); it != used_.end()) {
            material_ = it->second;
            return;
        }
        auto lib = library_.find(name_);
        if (lib == library_.end()) {
            warn(file_.string() + ":" + std::to_string(line_) + ": usemtl '" + name_ +
                 "': no such material in the material libraries; its faces get the default material");
            material_ = default_material();  // undefined material: keep the faces, default look
            used_.emplace(name_, material_);  // warned once
            return;
        }
        material_ = static_cast<std::uint32_t>(mesh_.materials.size());
        mesh_.materials.push_back(lib->second);
        used_.emplace(name_, material_);
    }

    // "mtllib a.mtl b.mtl" lists several files, but names may contain spaces: the whole rest of
    // the line is tried first.
    void load_libraries(std::string_view rest) {
        if (rest.empty()) fail("mtllib without a file name");
        const auto dir = file_.parent_path();
        if (std::filesystem::exists(dir / std::string(rest))) return load_mtl(dir / std::string(rest));
        const char* p = rest.data();
        const char* e = p + rest.size();
        for (p = skip_blank(p, e); p < e; p = skip_blank(p, e)) {
            const char* t = token_end(p, e);
            std::string name(p, t);
            std::replace(name.begin(), name.end(), '\\', '/');
            const auto path = dir / name;
            if (!std::filesystem::exists(path)) fail("material library '" + name + "' not found (" + path.string() + ")");
            load_mtl(path);
            p = t;
        }
    }

    void load_mtl(const std::filesystem::path& mtl) {
        const auto text = detail::map_file(mtl);
        const auto dir = mtl.parent_path();
        Material* current = nullptr;
        bool current_textured = false, any_material = false;
        std::array<float, 3> kd{1, 1, 1};
        auto settle = [&] {  // Kd tints only untextured materials: exporters write 0.8 beside textures
            if (current && !current_textured) std::copy(kd.begin(), kd.end(), current->color.begin());
        };
        std::string joined;
        for_each_line(*text, joined, [&](const char* p, const char* e, std::size_t line) {
            auto mtl_fail = [&](const std::string& what) {
                throw InputError(mtl.string() + ":" + std::to_string(line) + ": " + what);
            };
            p = skip_blank(p, e);
            if (p == e || *p == '#') return;
            const char* k = token_end(p, e);
            const std::string_view key(p, std::size_t(k - p));
            const std::string_view rest = trim(std::string_view(k, std::size_t(e - k)));
            auto numbers = [&](float* out, int max) {
                int n = 0;
                for (const char* q = rest.data(), *qe = rest.data() + rest.size(); n < max;) {
                    q = skip_blank(q, qe);
                    if (q == qe || *q == '#') break;
                    double d;
                    auto [r, ec] = std::from_chars(q + (*q == '+'), qe, d);
                    if (ec != std::errc() || (r < qe && !is_blank(*r)) || !std::isfinite(d))
                        mtl_fail("malformed number '" + std::string(q, token_end(q, qe)) + "'");
                    out[n++] = static_cast<float>(d);
                    q = r;
                }
                return n;
            };
            if (iequals(key, "newmtl")) {
                settle();
                any_material = true;
                current = &library_[std::string(rest)];
                *current = Material{std::string(rest)};
                current_textured = false;
                kd = {1, 1, 1};
            } else if (!current) {
                return;
            } else if (iequals(key, "Kd")) {
                float c[3];
                const int n = numbers(c, 3);
                if (n == 0) mtl_fail("Kd needs a colour");
                kd = {c[0], n > 1 ? c[1] : c[0], n > 2 ? c[2] : c[0]};
            } else if (iequals(key, "d")) {
                float d[1];
                if (numbers(d, 1) == 1) current->color[3] = std::clamp(d[0], 0.0f, 1.0f);
            } else if (iequals(key, "Tr")) {
                float t[1];
                if (numbers(t, 1) == 1) current->color[3] = std::clamp(1.0f - t[0], 0.0f, 1.0f);
            } else if (iequals(key, "map_Kd")) {
                // Skip options (-s 1 1 1, -o 0 0, -bm 1 ...); the rest of the line is the file name.
                const char* q = rest.data();
                const char* qe = q + rest.size();
                for (q = skip_blank(q, qe); q < qe && *q == '-';) {
                    const char* t = token_end(q, qe);
                    int args = map_option_arguments(std::string_view(q, std::size_t(t - q)));
                    if (args == 0) break;  // not an option: a file name starting with '-'
                    q = skip_blank(t, qe);
                    for (int a = 0; a < std::abs(args) && q < qe; ++a) {
                        t = token_end(q, qe);
                        if (args < 0 && !looks_numeric(std::string_view(q, std::size_t(t - q)))) break;
                        q = skip_blank(t, qe);
                    }
                }
                const std::string_view name = trim(std::string_view(q, std::size_t(qe - q)));
                if (name.empty()) mtl_fail("map_Kd without a file name");
                current->texture_file = resolve_texture(name, dir);
                if (const std::string problem = detail::texture_problem(current->texture_file); !problem.empty())
                    mtl_fail("texture '" + std::string(name) + "' " + problem + " (" + current->texture_file.string() + ")");
                current_textured = true;
                std::fill(current->color.begin(), current->color.begin() + 3, 1.0f);
            }
        });
        settle();
        if (!any_material) warn(mtl.string() + ": no 'newmtl' in it (is it a material library?); its lines are ignored");
    }

    // Room for a chunk's vertices and triangles as the line counts suggest (a vertex per `v`, a
    // triangle per `f`): the arrays are allocated once, not doubled from empty, every doubling a
    // fresh buffer that the kernel faults in and zeroes.
    void reserve_chunk() {
        const std::size_t triangles = chunk_triangles_ ? std::min(triangle_hint_, chunk_triangles_ + 64) : triangle_hint_;
        const std::size_t vertices = chunk_triangles_ ? std::min(vertex_hint_, chunk_triangles_) : vertex_hint_;
        reserve_huge(mesh_.indices, 3 * triangles);
        reserve_huge(mesh_.triangle_material, triangles);
        reserve_huge(mesh_.positions, 3 * vertices);
        reserve_huge(vertex_position_, vertices);
        reserve_huge(vertex_key_, vertices);
    }

    // Hands the faces so far to `chunk` as a mesh of their own and starts the next chunk.
    void flush(const std::function<void(Mesh&)>& chunk) {
        Mesh part = detail::take_chunk(mesh_);
        detail::finish_vertices(part, std::span<const std::uint32_t>(vertex_position_), pool_colors_, any_uv_, origin_);
        for (std::uint32_t position : vertex_position_) first_vertex_of_position_[position] = kNone;
        vertex_position_.clear();
        vertex_key_.clear();
        vertex_uv_.clear();
        ++chunks_;
        chunk(part);
        reserve_chunk();
    }

    Mesh finish() {
        if (mesh_.triangle_count() == 0 && chunks_ == 0) throw InputError(file_.string() + ": no faces");
        detail::finish_vertices(mesh_, std::span<const std::uint32_t>(vertex_position_), pool_colors_, any_uv_, origin_);
        return std::move(mesh_);
    }

    std::filesystem::path file_;
    std::size_t line_ = 0, line_base_ = 0;  // line_base_: the lines of the pieces stitched
    std::string name_;

    std::array<double, 3> origin_{0, 0, 0};
    std::vector<float> pool_positions_;   // every `v`, relative to origin_
    std::vector<std::uint8_t> pool_colors_;  // RGBA per `v` once any `v` has a colour
    std::vector<float> pool_uvs_;         // every `vt`, v already flipped
    std::vector<std::uint32_t> first_vertex_of_position_;

    // Per vertex of the chunk: its `v`, its material and the chunk's vertex made from that `v`
    // before it, and once the file has had a `vt` in a face, its `vt` (kNoUv: none).
    struct VertexKey {
        std::uint32_t material, next;
    };
    std::vector<std::uint32_t> vertex_position_;
    std::vector<VertexKey> vertex_key_;
    std::vector<std::uint64_t> vertex_uv_;
    std::vector<Corner> corners_;
    std::vector<std::uint32_t> ring_;

    std::unordered_map<std::string, Material> library_;
    std::unordered_map<std::string, std::uint32_t> used_;
    std::uint32_t material_ = kNone;
    std::uint32_t default_material_ = kNone;
    bool any_uv_ = false;
    std::size_t chunks_ = 0;
    std::size_t vertex_hint_ = 0, triangle_hint_ = 0, chunk_triangles_ = 0;  // chunk_triangles_: 0 when read whole
    Mesh mesh_;
};

}  // namespace

Mesh read_obj(const std::filesystem::path& file) { return ObjReader(file).read(); }

void read_obj_chunks(const std::filesystem::path& file, std::size_t max_triangles, const std::function<void(Mesh&)>& chunk) {
    ObjReader(file).read_chunks(std::max<std::size_t>(1, max_triangles), chunk);
}

}  // namespace tessera
