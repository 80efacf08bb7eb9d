// read_osgb: OpenSceneGraph scene files (.osgb) as ContextCapture/Smart3D deliver them, read
// through OpenSceneGraph's own plugins. A tile is a PagedLOD tree of files; its mesh is the
// finest level, followed file by file, with each file released once it is walked.
#include <fcntl.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <functional>
#include <string_view>
#include <cctype>
#include <cstdio>
#include <fstream>
#include <limits>
#include <mutex>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include <osg/Array>
#include <osg/Geode>
#include <osg/Geometry>
#include <osg/Image>
#include <osg/LOD>
#include <osg/Notify>
#include <osg/PagedLOD>
#include <osg/Texture>
#include <osg/Transform>
#include <osg/TriangleIndexFunctor>
#include <osgDB/Options>
#include <osgDB/ReaderWriter>
#include <osgDB/Registry>

#include "tessera/readers.hpp"
#include "reader_detail.hpp"

namespace fs = std::filesystem;

namespace tessera {
namespace {

// Nesting of nodes and files together: deeper is a cycle or a broken file, not a production
// (ContextCapture's trees are some twenty files deep).
constexpr int kMaxDepth = 256;

// OpenSceneGraph reports what went wrong through its notify stream, not its return values: keep
// the last message of a read for the error, instead of letting it go to stderr.
struct NotifyCapture : osg::NotifyHandler {
    std::mutex mutex;
    std::string last;
    void notify(osg::NotifySeverity severity, const char* message) override {
        if (severity > osg::WARN) return;
        std::string text(message);
        while (!text.empty() && std::isspace(static_cast<unsigned char>(text.back()))) text.pop_back();
        std::lock_guard lock(mutex);
        if (!text.empty()) last = text;
    }
    std::string take() {
        std::lock_guard lock(mutex);
        return std::exchange(last, {});
    }
};

NotifyCapture& notify_capture() {
    static const osg::ref_ptr<NotifyCapture> capture = [] {
        osg::ref_ptr<NotifyCapture> handler = new NotifyCapture;
        osg::setNotifyLevel(osg::WARN);
        osg::setNotifyHandler(handler.get());
        return handler;
    }();
    return *capture;
}

std::string lower_extension(const fs::path& file) {
    std::string ext = file.extension().string();
    for (char& c : ext) c = char(std::tolower(static_cast<unsigned char>(c)));
    return ext.empty() ? ext : ext.substr(1);
}

// Reads one scene file whole; its database path is its folder, so that external images and
// PagedLOD children resolve against it as OpenSceneGraph itself would resolve them.
osg::ref_ptr<osg::Node> load_scene(const fs::path& file) {
    const std::string ext = lower_extension(file);
    osgDB::ReaderWriter* rw = osgDB::Registry::instance()->getReaderWriterForExtension(ext);
    if (!rw)
        throw std::runtime_error("OpenSceneGraph has no reader for ." + ext + " files (is the osgdb_osg plugin installed?), needed for " +
                                 file.string());
    std::ifstream in(file, std::ios::binary);
    if (!in) throw InputError(file.string() + ": cannot open");
    // A read past the end throws at once: OpenSceneGraph would go on reading counts from a failed
    // stream, for minutes.
    in.exceptions(std::ios::failbit | std::ios::badbit);
    osg::ref_ptr<osgDB::Options> options = new osgDB::Options;
    // Absolute: OpenSceneGraph gives it to the PagedLODs that name no path of their own.
    options->setDatabasePath(fs::absolute(file).parent_path().string());
    options->setObjectCacheHint(osgDB::Options::CACHE_NONE);
    notify_capture().take();
    osgDB::ReaderWriter::ReadResult result;
    try {
        result = rw->readNode(in, options.get());
    } catch (const std::ios_base::failure&) {
        throw InputError(file.string() + ": truncated or corrupt: its data ends before the scene does");
    } catch (const std::bad_alloc&) {
        throw InputError(file.string() + ": corrupt: its counts ask for more memory than a file of its size can fill");
    } catch (const std::exception& e) {
        throw InputError(file.string() + ": not a readable ." + ext + " scene (" + e.what() + ")");
    } catch (...) {
        throw InputError(file.string() + ": not a readable ." + ext + " scene");
    }
    std::string why = notify_capture().take();
    if (why.empty()) why = result.message();
    if (!result.validNode())
        throw InputError(file.string() + ": not a readable ." + ext + " scene, corrupt or truncated" + (why.empty() ? "" : " (" + why + ")"));
    return result.getNode();
}

// The first texture image of unit 0 in `state`, or null.
const osg::Image* texture_image(const osg::StateSet* state) {
    if (!state) return nullptr;
    const auto* texture = dynamic_cast<const osg::Texture*>(state->getTextureAttribute(0, osg::StateAttribute::TEXTURE));
    return texture && texture->getNumImages() > 0 ? texture->getImage(0) : nullptr;
}

// An image the builder's codec decodes: 8-bit grey, grey-alpha, RGB or RGBA as they are, any other
// layout (BGR, 16-bit, float, S3TC) converted through OpenSceneGraph's own colour lookup.
osg::ref_ptr<const osg::Image> as_8bit(const osg::Image& image) {
    const GLenum format = image.getPixelFormat();
    if (image.getDataType() == GL_UNSIGNED_BYTE && !image.isCompressed() &&
        (format == GL_RGB || format == GL_RGBA || format == GL_LUMINANCE || format == GL_LUMINANCE_ALPHA))
        return &image;
    osg::ref_ptr<osg::Image> rgb = new osg::Image;
    rgb->allocateImage(image.s(), image.t(), 1, GL_RGB, GL_UNSIGNED_BYTE);
    for (int y = 0; y < image.t(); ++y)
        for (int x = 0; x < image.s(); ++x) {
            const osg::Vec4 c = image.getColor(unsigned(x), unsigned(y));
            unsigned char* p = rgb->data(unsigned(x), unsigned(y));
            for (int k = 0; k < 3; ++k) p[k] = static_cast<unsigned char>(std::clamp(c[k], 0.0f, 1.0f) * 255.0f + 0.5f);
        }
    return rgb;
}

// Collects the triangles of a geometry's primitive sets (strips and fans unrolled by OpenSceneGraph);
// the repeated corners that join strips are no surface and are left out here.
struct TriangleSink {
    std::vector<std::uint32_t>* corners = nullptr;
    void operator()(unsigned a, unsigned b, unsigned c) const {
        if (a == b || b == c || c == a) return;
        corners->insert(corners->end(), {std::uint32_t(a), std::uint32_t(b), std::uint32_t(c)});
    }
};

class OsgbReader {
public:
    Mesh mesh;

    std::function<void(const fs::path&)> on_file;  // called before each file is parsed
    std::function<void()> on_parsed;                // and after

    void read_file(const fs::path& file, const osg::Matrixd& to_world, const osg::Image* inherited, int depth) {
        const fs::path key = fs::weakly_canonical(file);
        if (!files_.insert(key).second)
            throw InputError(file.string() + ": reached a second time through the PagedLOD tree (a cycle or a shared child file)");
        if (on_file) on_file(file);
        const osg::ref_ptr<osg::Node> root = load_scene(file);
        if (on_parsed) on_parsed();
        ++level_;
        walk(*root, to_world, inherited, file, depth + 1);
        // This file's images go with it; entries keep a reference so an address is never reused meanwhile.
        std::erase_if(materials_, [&](const auto& entry) { return entry.second.level == level_; });
        --level_;
    }

    void finish() {
        if (!any_uv_) mesh.uvs.clear();
        if (!any_color_) mesh.colors.clear();
    }

private:
    struct ImageMaterial {
        std::uint32_t material;
        osg::ref_ptr<const osg::Image> image;
        int level;
    };

    std::set<fs::path> files_;
    std::unordered_map<const osg::Image*, ImageMaterial> materials_;
    int level_ = 0;
    std::optional<std::uint32_t> untextured_;
    bool any_uv_ = false, any_color_ = false;
    std::vector<std::uint32_t> corners_;

    void walk(const osg::Node& node, const osg::Matrixd& to_world, const osg::Image* inherited, const fs::path& file, int depth) {
        if (depth > kMaxDepth)
            throw InputError(file.string() + ": scene nested more than " + std::to_string(kMaxDepth) + " levels deep (a cycle?)");
        if (const osg::Image* own = texture_image(node.getStateSet())) inherited = own;
        if (const osg::Geometry* geometry = node.asGeometry()) return add_geometry(*geometry, to_world, inherited, file);
        if (const auto* lod = dynamic_cast<const osg::LOD*>(&node); lod && lod->getNumRanges() > 0)
            return walk_finest(*lod, to_world, inherited, file, depth);
        osg::Matrixd inner = to_world;
        if (const osg::Transform* transform = node.asTransform()) transform->computeLocalToWorldMatrix(inner, nullptr);
        if (const osg::Group* group = node.asGroup())
            for (unsigned i = 0; i < group->getNumChildren(); ++i) walk(*group->getChild(i), inner, inherited, file, depth + 1);
    }

    // The finest range of a LOD: the largest on-screen size, or the nearest distance. Every child
    // of that range is walked; a PagedLOD's child that is a file name is read from its database path.
    void walk_finest(const osg::LOD& lod, const osg::Matrixd& to_world, const osg::Image* inherited, const fs::path& file, int depth) {
        const bool pixels = lod.getRangeMode() == osg::LOD::PIXEL_SIZE_ON_SCREEN;
        unsigned finest = 0;
        for (unsigned i = 1; i < lod.getNumRanges(); ++i)
            if (pixels ? lod.getMaxRange(i) > lod.getMaxRange(finest) : lod.getMinRange(i) < lod.getMinRange(finest)) finest = i;
        const auto* paged = dynamic_cast<const osg::PagedLOD*>(&lod);
        for (unsigned i = 0; i < lod.getNumRanges(); ++i) {
            if (lod.getMinRange(i) != lod.getMinRange(finest) || lod.getMaxRange(i) != lod.getMaxRange(finest)) continue;
            const std::string name = paged && i < paged->getNumFileNames() ? paged->getFileName(i) : std::string();
            if (!name.empty()) {
                const fs::path child = child_path(*paged, name, file);
                std::error_code ec;
                if (!fs::is_regular_file(child, ec))
                    throw InputError(file.string() + ": PagedLOD child file " + child.string() + " not found");
                read_file(child, to_world, inherited, depth);
            } else if (i < lod.getNumChildren()) {
                walk(*lod.getChild(i), to_world, inherited, file, depth + 1);
            }
        }
    }

    static fs::path child_path(const osg::PagedLOD& lod, const std::string& name, const fs::path& file) {
        const fs::path own(name);
        if (own.is_absolute()) return own;
        const fs::path base(lod.getDatabasePath());
        const fs::path folder = base.empty() ? file.parent_path() : base.is_absolute() ? base : file.parent_path() / base;
        return (folder / own).lexically_normal();
    }

    std::uint32_t material_of(const osg::Image* image, const fs::path& file) {
        if (!image) {
            if (!untextured_) {
                untextured_ = std::uint32_t(mesh.materials.size());
                mesh.materials.push_back(Material{.name = file.filename().string() + ": untextured"});
            }
            return *untextured_;
        }
        if (const auto it = materials_.find(image); it != materials_.end()) return it->second.material;
        Material m;
        m.name = file.string() + ": texture " + (image->getFileName().empty() ? std::to_string(materials_.size()) : image->getFileName());
        // An image kept as its own file (JPEG or PNG beside the tile) is used as it is; an embedded
        // one is re-encoded losslessly, since OpenSceneGraph keeps only its decoded pixels.
        const fs::path external = image->getFileName().empty() ? fs::path() : file.parent_path() / image->getFileName();
        const std::string ext = lower_extension(external);
        std::error_code ec;
        if ((ext == "jpg" || ext == "jpeg" || ext == "png") && fs::is_regular_file(external, ec)) {
            m.texture_file = external;
        } else {
            if (!image->data() || image->s() <= 0 || image->t() <= 0)
                throw InputError(m.name + ": texture has no pixels in the file and is not found beside it");
            m.texture_bytes = encode_png(*image, m.name);
        }
        materials_.emplace(image, ImageMaterial{std::uint32_t(mesh.materials.size()), image, level_});
        mesh.materials.push_back(std::move(m));
        return std::uint32_t(mesh.materials.size() - 1);
    }

    static std::vector<std::uint8_t> encode_png(const osg::Image& image, const std::string& name) {
        osgDB::ReaderWriter* rw = osgDB::Registry::instance()->getReaderWriterForExtension("png");
        if (!rw) throw std::runtime_error("OpenSceneGraph has no PNG writer (osgdb_png plugin), needed for " + name);
        const osg::ref_ptr<const osg::Image> pixels = as_8bit(image);
        // Fast deflate: the bytes are decoded once more by the build and never kept.
        osg::ref_ptr<osgDB::Options> options = new osgDB::Options("PNG_COMPRESSION 1");
        std::ostringstream out;
        const auto result = rw->writeImage(*pixels, out, options.get());
        if (!result.success()) throw InputError(name + ": texture cannot be re-encoded as PNG (" + result.message() + ")");
        const std::string bytes = std::move(out).str();
        return std::vector<std::uint8_t>(bytes.begin(), bytes.end());
    }

    void add_geometry(const osg::Geometry& geometry, const osg::Matrixd& to_world, const osg::Image* image, const fs::path& file) {
        const osg::Array* vertices = geometry.getVertexArray();
        if (!vertices || vertices->getNumElements() == 0) return;
        const std::size_t n = vertices->getNumElements();
        const std::string where = file.string() + ": geometry '" + geometry.getName() + "'";
        if (n > std::numeric_limits<std::uint32_t>::max() - mesh.vertex_count()) throw InputError(where + ": more than 2^32 vertices in one tile");
        corners_.clear();
        osg::TriangleIndexFunctor<TriangleSink> triangles;
        triangles.corners = &corners_;
        geometry.accept(triangles);
        if (corners_.empty()) return;  // points or lines only
        for (const std::uint32_t c : corners_)
            if (c >= n)
                throw InputError(where + ": a primitive set refers to vertex " + std::to_string(c) + " of " + std::to_string(n));
        if (const osg::Image* own = texture_image(geometry.getStateSet())) image = own;

        const auto base = std::uint32_t(mesh.vertex_count());
        if (mesh.positions.empty()) {
            const osg::Vec3d first = vertex(*vertices, 0, where) * to_world;
            mesh.origin = detail::choose_origin(first.x(), first.y(), first.z());
        }
        mesh.positions.reserve(mesh.positions.size() + 3 * n);
        for (std::size_t v = 0; v < n; ++v) {
            const osg::Vec3d p = vertex(*vertices, v, where) * to_world;
            for (int k = 0; k < 3; ++k) {
                if (!detail::sane_coordinate(p[k])) throw InputError(where + ": vertex " + std::to_string(v) + ": " + detail::coordinate_problem(p[k]));
                mesh.positions.push_back(static_cast<float>(p[k] - mesh.origin[std::size_t(k)]));
            }
        }
        add_uvs(geometry.getTexCoordArray(0), n, where);
        add_colors(geometry.getColorArray(), n, where);

        const std::uint32_t material = material_of(image, file);
        mesh.indices.reserve(mesh.indices.size() + corners_.size());
        for (const std::uint32_t c : corners_) mesh.indices.push_back(base + c);
        mesh.triangle_material.insert(mesh.triangle_material.end(), corners_.size() / 3, material);
    }

    static osg::Vec3d vertex(const osg::Array& array, std::size_t v, const std::string& where) {
        switch (array.getType()) {
            case osg::Array::Vec3ArrayType: return osg::Vec3d(static_cast<const osg::Vec3Array&>(array)[v]);
            case osg::Array::Vec3dArrayType: return static_cast<const osg::Vec3dArray&>(array)[v];
            default: throw InputError(where + ": vertices of type " + array.className() + " (expected Vec3Array or Vec3dArray)");
        }
    }

    // uvs in the mesh's convention: OpenSceneGraph's t = 0 is the image's last row.
    void add_uvs(const osg::Array* array, std::size_t n, const std::string& where) {
        const std::size_t first = 2 * (mesh.vertex_count() - n);
        mesh.uvs.resize(first, 0.0f);
        const bool given = array && array->getNumElements() > 0;
        if (given && array->getNumElements() < n)
            throw InputError(where + ": " + std::to_string(array->getNumElements()) + " texture coordinates for " + std::to_string(n) + " vertices");
        mesh.uvs.resize(first + 2 * n, 0.0f);
        if (!given) return;
        any_uv_ = true;
        for (std::size_t v = 0; v < n; ++v) {
            double s, t;
            if (array->getType() == osg::Array::Vec2ArrayType) {
                const osg::Vec2& st = static_cast<const osg::Vec2Array&>(*array)[v];
                s = st.x(), t = st.y();
            } else if (array->getType() == osg::Array::Vec2dArrayType) {
                const osg::Vec2d& st = static_cast<const osg::Vec2dArray&>(*array)[v];
                s = st.x(), t = st.y();
            } else {
                throw InputError(where + ": texture coordinates of type " + array->className() + " (expected Vec2Array)");
            }
            mesh.uvs[first + 2 * v] = float(s);
            mesh.uvs[first + 2 * v + 1] = float(1.0 - t);
        }
    }

    // Per-vertex colours only: an overall colour is OpenSceneGraph's default white, not data.
    void add_colors(const osg::Array* array, std::size_t n, const std::string& where) {
        const std::size_t first = 4 * (mesh.vertex_count() - n);
        const bool given = array && array->getBinding() == osg::Array::BIND_PER_VERTEX && array->getNumElements() > 0;
        if (!given && !any_color_) return;
        if (given && !any_color_) {
            mesh.colors.assign(first, 255);
            any_color_ = true;
        }
        mesh.colors.resize(first + 4 * n, 255);
        if (!given) return;
        if (array->getNumElements() < n)
            throw InputError(where + ": " + std::to_string(array->getNumElements()) + " colours for " + std::to_string(n) + " vertices");
        const auto byte = [](float c) { return static_cast<std::uint8_t>(std::clamp(c, 0.0f, 1.0f) * 255.0f + 0.5f); };
        for (std::size_t v = 0; v < n; ++v) {
            std::uint8_t* out = &mesh.colors[first + 4 * v];
            switch (array->getType()) {
                case osg::Array::Vec4ubArrayType: {
                    const osg::Vec4ub& c = static_cast<const osg::Vec4ubArray&>(*array)[v];
                    for (int k = 0; k < 4; ++k) out[k] = c[k];
                    break;
                }
                case osg::Array::Vec4ArrayType: {
                    const osg::Vec4& c = static_cast<const osg::Vec4Array&>(*array)[v];
                    for (int k = 0; k < 4; ++k) out[k] = byte(c[k]);
                    break;
                }
                case osg::Array::Vec3ArrayType: {
                    const osg::Vec3& c = static_cast<const osg::Vec3Array&>(*array)[v];
                    for (int k = 0; k < 3; ++k) out[k] = byte(c[k]);
                    break;
                }
                default: throw InputError(where + ": colours of type " + array->className() + " (expected Vec4Array, Vec4ubArray or Vec3Array)");
            }
        }
    }
};

// The child's messages to the parent: the file it starts reading, then the mesh or the error.
enum Message : char { kFile = 'F', kMesh = 'M', kInputError = 'I', kOtherError = 'R' };

void put(std::string& out, const void* data, std::size_t n) {
    if (n) out.append(static_cast<const char*>(data), n);
}
template <class T>
void put_vector(std::string& out, const std::vector<T>& v) {
    const std::uint64_t n = v.size();
    put(out, &n, sizeof n);
    put(out, v.data(), n * sizeof(T));
}
void put_string(std::string& out, const std::string& s) { put_vector(out, std::vector<char>(s.begin(), s.end())); }

struct Cursor {
    std::string_view in;
    void get(void* data, std::size_t n) {
        if (n > in.size()) throw std::runtime_error("short message");
        if (n == 0) return;  // an empty vector's data() may be null, which memcpy may not take
        std::memcpy(data, in.data(), n);
        in.remove_prefix(n);
    }
    template <class T>
    std::vector<T> vector() {
        std::uint64_t n = 0;
        get(&n, sizeof n);
        if (n > in.size() / sizeof(T)) throw std::runtime_error("short message");
        std::vector<T> v(n);
        get(v.data(), n * sizeof(T));
        return v;
    }
    std::string string() {
        const auto v = vector<char>();
        return std::string(v.begin(), v.end());
    }
};

std::string encode_mesh(const Mesh& mesh) {
    std::string out(1, kMesh);
    put_vector(out, mesh.positions), put_vector(out, mesh.uvs), put_vector(out, mesh.colors);
    put_vector(out, mesh.indices), put_vector(out, mesh.triangle_material);
    put(out, mesh.origin.data(), sizeof mesh.origin);
    const std::uint64_t materials = mesh.materials.size();
    put(out, &materials, sizeof materials);
    for (const Material& m : mesh.materials) {
        put_string(out, m.name), put_string(out, m.texture_file.string());
        put(out, m.color.data(), sizeof m.color);
        put_vector(out, m.texture_bytes);
    }
    return out;
}

Mesh decode_mesh(Cursor& c) {
    Mesh mesh;
    mesh.positions = c.vector<float>(), mesh.uvs = c.vector<float>(), mesh.colors = c.vector<std::uint8_t>();
    mesh.indices = c.vector<std::uint32_t>(), mesh.triangle_material = c.vector<std::uint32_t>();
    c.get(mesh.origin.data(), sizeof mesh.origin);
    std::uint64_t materials = 0;
    c.get(&materials, sizeof materials);
    for (std::uint64_t i = 0; i < materials; ++i) {
        Material m;
        m.name = c.string(), m.texture_file = c.string();
        c.get(m.color.data(), sizeof m.color);
        m.texture_bytes = c.vector<std::uint8_t>();
        mesh.materials.push_back(std::move(m));
    }
    return mesh;
}

bool write_all(int fd, std::string_view data) {
    while (!data.empty()) {
        const ssize_t n = ::write(fd, data.data(), data.size());
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) return false;
        data.remove_prefix(std::size_t(n));
    }
    return true;
}

Mesh read_tree(const fs::path& file, const std::function<void(const fs::path&)>& on_file, const std::function<void()>& on_parsed) {
    notify_capture();
    OsgbReader reader;
    reader.on_file = on_file;
    reader.on_parsed = on_parsed;
    reader.read_file(file, osg::Matrixd::identity(), nullptr, 0);
    reader.finish();
    return std::move(reader.mesh);
}

// Memory a reading child may add to what it inherits: a corrupt count makes OpenSceneGraph
// allocate without bound, and the cap turns that into an error instead of the machine's swap.
constexpr std::uint64_t kChildMemory = std::uint64_t(4) << 30;
// Per file: embedded JPEGs decode to some 20-50 times their bytes, and the PNG re-encoding needs
// its buffers on top.
constexpr std::uint64_t kFileMemoryBase = std::uint64_t(256) << 20, kFileMemoryFactor = 64;

std::uint64_t address_space_bytes() {
    std::ifstream statm("/proc/self/statm");
    std::uint64_t pages = 0;
    statm >> pages;
    return pages * std::uint64_t(::sysconf(_SC_PAGESIZE));
}

}  // namespace

// OpenSceneGraph's binary reader trusts the counts in the file: a truncated or corrupt one can
// crash it. So the tree is read in a child process, which sends back the mesh or the error, and
// a crash becomes an error naming the file it was reading.
Mesh read_osgb(const fs::path& file) {
    int fds[2];
    if (::pipe2(fds, O_CLOEXEC) != 0) throw std::runtime_error(std::string("read_osgb: pipe: ") + std::strerror(errno));
    const std::uint64_t cap = address_space_bytes() + kChildMemory;
    const pid_t pid = ::fork();
    if (pid < 0) {
        ::close(fds[0]), ::close(fds[1]);
        throw std::runtime_error(std::string("read_osgb: fork: ") + std::strerror(errno));
    }
    if (pid == 0) {
        ::close(fds[0]);
        const rlimit limit{cap, cap};
        ::setrlimit(RLIMIT_AS, &limit);
        std::string reply;
        fs::path current = file;
        try {
            const Mesh mesh = read_tree(file, [&](const fs::path& f) {
                current = f;
                // Parsing a file takes some multiple of its size; a corrupt count past that fails
                // at once instead of filling gigabytes first.
                std::error_code ec;
                const std::uint64_t size = fs::file_size(f, ec);
                const rlimit per_file{std::min(cap, address_space_bytes() + kFileMemoryBase + kFileMemoryFactor * (ec ? 0 : size)), cap};
                ::setrlimit(RLIMIT_AS, &per_file);
                std::string note(1, kFile);
                put_string(note, f.string());
                write_all(fds[1], note);
            }, [&] {
                const rlimit whole{cap, cap};
                ::setrlimit(RLIMIT_AS, &whole);
            });
            reply = encode_mesh(mesh);
        } catch (const InputError& e) {
            reply.assign(1, kInputError), put_string(reply, e.what());
        } catch (const std::bad_alloc&) {
            reply.assign(1, kInputError),
                put_string(reply, current.string() + ": corrupt or truncated: its counts ask for more memory than a tile may take");
        } catch (const std::exception& e) {
            reply.assign(1, kOtherError), put_string(reply, e.what());
        }
        ::_exit(write_all(fds[1], reply) ? 0 : 1);
    }
    ::close(fds[1]);
    std::string data;
    char buffer[1 << 16];
    for (;;) {
        const ssize_t n = ::read(fds[0], buffer, sizeof buffer);
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) break;
        data.append(buffer, std::size_t(n));
    }
    ::close(fds[0]);
    int status = 0;
    while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
    }
    Cursor c{data};
    fs::path reading = file;
    try {
        while (!c.in.empty()) {
            char kind = 0;
            c.get(&kind, 1);
            if (kind == kFile) reading = c.string();
            else if (kind == kMesh) return decode_mesh(c);
            else if (kind == kInputError) throw InputError(c.string());
            else if (kind == kOtherError) throw std::runtime_error(c.string());
            else break;
        }
    } catch (const InputError&) {
        throw;
    } catch (const std::runtime_error& e) {
        if (std::string_view(e.what()) != "short message") throw;
    }
    const std::string how = WIFSIGNALED(status) ? std::string("signal ") + ::strsignal(WTERMSIG(status))
                                                : "exit status " + std::to_string(WEXITSTATUS(status));
    throw InputError(reading.string() + ": not a readable OSGB scene, corrupt or truncated (OpenSceneGraph stopped with " + how + ")");
}

}  // namespace tessera
