#include "tessera/builder/partition.hpp"
#include "tessera/large_buffer.hpp"

#include <algorithm>
#include <array>
#include <cassert>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <memory>
#include <numeric>
#include <span>
#include <unordered_set>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>

namespace tessera {

namespace {

// Below this many triangles a node's subtree is built on the calling thread.
constexpr std::size_t kParallelTriangles = 1 << 16;

// A triangle and its centroid, side by side: the median cuts move these, so a cut reads its
// triangles' centroids in order instead of gathering them from an array indexed by triangle.
struct Item {
    float c[3];
    std::uint32_t triangle;
};

struct Partitioner {
    const std::vector<std::uint32_t>& indices;
    std::size_t max_triangles;

    // A node before numbering: subtrees are built on TBB's threads (disjoint spans of the
    // triangle order), then numbered depth-first, root first, as a serial build would number them.
    struct Node {
        std::vector<std::uint32_t> indices;
        std::vector<Node> children;
    };

    // Median split of `items` along the longest axis of their centroid bounds.
    static std::array<std::span<Item>, 2> split(std::span<Item> items) {
        float lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
        for (const Item& item : items)
            for (int k = 0; k < 3; ++k) {
                lo[k] = std::min(lo[k], item.c[k]);
                hi[k] = std::max(hi[k], item.c[k]);
            }
        int axis = 0;
        for (int k = 1; k < 3; ++k)
            if (hi[k] - lo[k] > hi[axis] - lo[axis]) axis = k;
        const std::size_t mid = items.size() / 2;
        std::nth_element(items.begin(), items.begin() + std::ptrdiff_t(mid), items.end(),
                         [axis](const Item& a, const Item& b) { return a.c[axis] < b.c[axis]; });
        return {items.subspan(0, mid), items.subspan(mid)};
    }

    void build(std::span<Item> items, int depth, Node& node) const {
        if (items.size() <= max_triangles || depth >= 30) {
            std::vector<std::uint32_t> tris(items.size());
            for (std::size_t i = 0; i < items.size(); ++i) tris[i] = items[i].triangle;
            std::sort(tris.begin(), tris.end());  // keeps the source order: better vertex locality
            auto& leaf = node.indices;
            leaf.reserve(tris.size() * 3);
            for (std::uint32_t t : tris)
                for (int c = 0; c < 3; ++c) leaf.push_back(indices[3 * std::size_t(t) + c]);
            return;
        }
        // kSplitsPerLevel median cuts in turn, each part cut along its own longest axis.
        std::vector<std::span<Item>> parts{items};
        for (int s = 0; s < kSplitsPerLevel; ++s) {
            std::vector<std::span<Item>> next(2 * parts.size());
            tbb::parallel_for(std::size_t(0), parts.size(), [&](std::size_t i) {
                const auto halves = split(parts[i]);
                next[2 * i] = halves[0];
                next[2 * i + 1] = halves[1];
            });
            parts = std::move(next);
        }
        std::erase_if(parts, [](std::span<Item> part) { return part.empty(); });
        node.children.resize(parts.size());
        if (items.size() < kParallelTriangles) {
            for (std::size_t i = 0; i < parts.size(); ++i) build(parts[i], depth + 1, node.children[i]);
            return;
        }
        tbb::parallel_for(std::size_t(0), parts.size(), [&](std::size_t i) { build(parts[i], depth + 1, node.children[i]); });
    }

    static int number(Node& node, const std::string& path, int depth, std::vector<TileNode>& nodes) {
        const int id = int(nodes.size());
        nodes.push_back(TileNode{path, depth, {}, std::move(node.indices)});
        for (std::size_t i = 0; i < node.children.size(); ++i) {
            const int child = number(node.children[i], path + char('0' + i), depth + 1, nodes);
            nodes[std::size_t(id)].children.push_back(child);
        }
        node.children.clear();
        return id;
    }
};

}  // namespace

void triangle_centroid(const Mesh& mesh, std::size_t t, float c[3]) {
    for (int k = 0; k < 3; ++k) {
        float s = 0;
        for (int j = 0; j < 3; ++j) s += mesh.positions[3 * std::size_t(mesh.indices[3 * t + std::size_t(j)]) + std::size_t(k)];
        c[k] = s / 3.0f;
    }
}

std::vector<TileNode> partition_kdtree(const Mesh& mesh, std::size_t max_triangles) {
    assert(max_triangles > 0);
    const std::size_t n = mesh.triangle_count();
    // Not value-initialised: the pages are first touched by the threads that fill them.
    const std::unique_ptr<Item[]> items(new Item[n]);
    advise_huge_pages(items.get(), n * sizeof(Item));
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 1 << 16), [&](const tbb::blocked_range<std::size_t>& r) {
        for (std::size_t t = r.begin(); t < r.end(); ++t) {
            triangle_centroid(mesh, t, items[t].c);
            items[t].triangle = std::uint32_t(t);
        }
    });
    const Partitioner p{mesh.indices, max_triangles};
    Partitioner::Node root;
    p.build(std::span<Item>(items.get(), n), 0, root);
    std::vector<TileNode> nodes;
    Partitioner::number(root, "", 0, nodes);
    return nodes;
}

}  // namespace tessera

namespace tessera {

namespace {

// Median of `points` (xyz triples, indices `ids`) along their longest axis: the same cut as
// Partitioner::split, recorded as a plane.
std::pair<int, float> median_plane(const std::vector<float>& points, std::span<std::uint32_t> ids) {
    float lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (std::uint32_t t : ids)
        for (int k = 0; k < 3; ++k) {
            lo[k] = std::min(lo[k], points[3 * std::size_t(t) + k]);
            hi[k] = std::max(hi[k], points[3 * std::size_t(t) + k]);
        }
    int axis = 0;
    for (int k = 1; k < 3; ++k)
        if (hi[k] - lo[k] > hi[axis] - lo[axis]) axis = k;
    if (ids.empty()) return {axis, 0.0f};
    const std::size_t mid = ids.size() / 2;
    std::nth_element(ids.begin(), ids.begin() + std::ptrdiff_t(mid), ids.end(), [&](std::uint32_t a, std::uint32_t b) {
        return points[3 * std::size_t(a) + axis] < points[3 * std::size_t(b) + axis];
    });
    return {axis, points[3 * std::size_t(ids[mid]) + axis]};
}

std::size_t split_at(const std::vector<float>& points, std::span<std::uint32_t> ids, int axis, float value) {
    auto it = std::partition(ids.begin(), ids.end(), [&](std::uint32_t t) { return points[3 * std::size_t(t) + axis] < value; });
    return std::size_t(it - ids.begin());
}

struct BucketBuilder {
    const std::vector<float>& points;
    std::size_t max_samples;
    BucketTree tree;

    int build(std::span<std::uint32_t> ids, const std::string& path, int depth) {
        const int id = int(tree.nodes.size());
        tree.nodes.push_back(BucketTree::Node{});
        tree.nodes.back().path = path;
        tree.nodes.back().depth = depth;
        if (ids.size() <= max_samples || depth >= 12) {
            tree.nodes[std::size_t(id)].bucket = int(tree.bucket_nodes.size());
            tree.bucket_nodes.push_back(id);
            return id;
        }
        // The same cuts as Partitioner::build, each recorded as a plane, in heap order.
        BucketTree::Node& node = tree.nodes[std::size_t(id)];
        std::vector<std::span<std::uint32_t>> parts{ids};
        std::size_t plane = 0;
        for (int s = 0; s < kSplitsPerLevel; ++s) {
            std::vector<std::span<std::uint32_t>> next;
            for (auto part : parts) {
                const auto [a, v] = median_plane(points, part);
                const std::size_t m = split_at(points, part, a, v);
                node.axis[plane] = a;
                node.value[plane] = v;
                ++plane;
                next.push_back(part.subspan(0, m));
                next.push_back(part.subspan(m));
            }
            parts = std::move(next);
        }
        for (std::size_t q = 0; q < parts.size(); ++q) {
            const int child = build(parts[q], path + char('0' + q), depth + 1);
            tree.nodes[std::size_t(id)].children.push_back(child);
        }
        return id;
    }
};

template <class T>
void put(std::ofstream& out, const T* data, std::size_t count) {
    out.write(reinterpret_cast<const char*>(data), std::streamsize(sizeof(T) * count));
}

template <class T>
void get(std::ifstream& in, T* data, std::size_t count, const std::filesystem::path& file) {
    in.read(reinterpret_cast<char*>(data), std::streamsize(sizeof(T) * count));
    if (!in) throw std::runtime_error(file.string() + ": truncated bucket file");
}

}  // namespace

int BucketTree::bucket_of(const float c[3]) const {
    int id = 0;
    while (!nodes[std::size_t(id)].children.empty()) {
        const Node& n = nodes[std::size_t(id)];
        std::size_t plane = 0;  // the two cuts after plane p are planes 2p + 1 and 2p + 2
        for (int s = 0; s < kSplitsPerLevel; ++s) plane = 2 * plane + (c[n.axis[plane]] < n.value[plane] ? 1 : 2);
        id = n.children[plane - n.axis.size()];
    }
    return nodes[std::size_t(id)].bucket;
}

nlohmann::json BucketTree::to_json() const {
    nlohmann::json j = nlohmann::json::array();
    for (const Node& n : nodes)
        j.push_back({{"path", n.path}, {"depth", n.depth}, {"axis", n.axis}, {"value", n.value},
                     {"children", n.children}, {"bucket", n.bucket}});
    return j;
}

BucketTree BucketTree::from_json(const nlohmann::json& j) {
    BucketTree t;
    for (const auto& e : j) {
        Node n;
        n.path = e.at("path").get<std::string>();
        n.depth = e.at("depth").get<int>();
        n.axis = e.at("axis").get<decltype(n.axis)>();
        n.value = e.at("value").get<decltype(n.value)>();
        n.children = e.at("children").get<std::vector<int>>();
        n.bucket = e.at("bucket").get<int>();
        if (n.bucket >= 0) t.bucket_nodes.push_back(int(t.nodes.size()));
        t.nodes.push_back(std::move(n));
    }
    return t;
}

BucketTree make_bucket_tree(std::vector<float> sample_centroids, std::size_t max_samples) {
    std::vector<std::uint32_t> ids(sample_centroids.size() / 3);
    std::iota(ids.begin(), ids.end(), 0u);
    BucketBuilder b{sample_centroids, std::max<std::size_t>(1, max_samples), {}};
    b.build(ids, "", 0);
    return std::move(b.tree);
}

std::uint64_t BorderWelder::cell_key(long long x, long long y, long long z) const {
    // 21 bits per axis (two's complement, wrapped): collisions only cost a distance check.
    return (std::uint64_t(x) & 0x1fffff) | ((std::uint64_t(y) & 0x1fffff) << 21) | ((std::uint64_t(z) & 0x1fffff) << 42);
}

namespace {

struct PositionKey {
    std::array<std::uint32_t, 3> bits;
    bool operator==(const PositionKey&) const = default;
};
struct PositionHash {
    std::size_t operator()(const PositionKey& k) const {
        std::uint64_t h = 1469598103934665603ull;
        for (std::uint32_t b : k.bits) h = (h ^ b) * 1099511628211ull;
        return std::size_t(h);
    }
};

PositionKey position_key(std::span<const float> positions, std::uint32_t v) {
    PositionKey k;
    std::memcpy(k.bits.data(), &positions[3 * std::size_t(v)], 12);
    return k;
}

// Position ids (vertices at the same position share one) and, per position id, whether it lies
// on an open border edge of the triangles.
struct BorderTopology {
    std::vector<std::uint32_t> position_of;    // per index entry of the triangles
    std::vector<char> on_border;               // per position id
    std::size_t border_edges = 0;
};

BorderTopology border_topology(std::span<const float> positions, std::span<const std::uint32_t> indices) {
    BorderTopology t;
    std::unordered_map<PositionKey, std::uint32_t, PositionHash> ids;
    ids.reserve(indices.size() / 4);
    t.position_of.resize(indices.size());
    for (std::size_t i = 0; i < indices.size(); ++i)
        t.position_of[i] = ids.try_emplace(position_key(positions, indices[i]), std::uint32_t(ids.size())).first->second;
    std::unordered_map<std::uint64_t, int> edges;  // undirected edge → uses
    edges.reserve(indices.size());
    for (std::size_t tri = 0; tri + 2 < indices.size(); tri += 3)
        for (int e = 0; e < 3; ++e) {
            std::uint32_t a = t.position_of[tri + std::size_t(e)], b = t.position_of[tri + std::size_t((e + 1) % 3)];
            if (a == b) continue;
            if (a > b) std::swap(a, b);
            ++edges[(std::uint64_t(a) << 32) | b];
        }
    t.on_border.assign(ids.size(), 0);
    for (const auto& [edge, uses] : edges)
        if (uses == 1) {
            ++t.border_edges;
            t.on_border[std::size_t(edge >> 32)] = 1;
            t.on_border[std::size_t(edge & 0xffffffffu)] = 1;
        }
    return t;
}

}  // namespace

std::size_t count_border_edges(std::span<const float> positions, std::span<const std::uint32_t> indices) {
    return border_topology(positions, indices).border_edges;
}

std::size_t BorderWelder::weld(Mesh& mesh, std::size_t first_triangle, std::size_t end_triangle) {
    const int part = parts_++;
    if (!(tolerance_ > 0)) return 0;
    const std::span<const std::uint32_t> indices(mesh.indices.data() + 3 * first_triangle, 3 * (end_triangle - first_triangle));
    const BorderTopology topo = border_topology(mesh.positions, indices);
    // One representative vertex per border position; every vertex at that position moves with it.
    std::vector<std::vector<std::uint32_t>> vertices_at(topo.on_border.size());
    std::vector<std::uint32_t> material_at(topo.on_border.size(), 0);  // of the representative vertex
    {
        std::unordered_set<std::uint32_t> seen;  // a part is a small range of a large mesh
        for (std::size_t i = 0; i < indices.size(); ++i) {
            const std::uint32_t p = topo.position_of[i], v = indices[i];
            if (!topo.on_border[p] || !seen.insert(v).second) continue;
            if (vertices_at[p].empty() && first_triangle + i / 3 < mesh.triangle_material.size())
                material_at[p] = mesh.triangle_material[first_triangle + i / 3];
            vertices_at[p].push_back(v);
        }
    }
    const auto uv_of = [&](std::uint32_t v, float* uv) {
        uv[0] = mesh.has_uvs() ? mesh.uvs[2 * std::size_t(v)] : 0.0f;
        uv[1] = mesh.has_uvs() ? mesh.uvs[2 * std::size_t(v) + 1] : 0.0f;
    };
    const double inv = 1.0 / tolerance_;
    std::size_t moved = 0;
    std::vector<Point> mine;
    for (std::size_t p = 0; p < vertices_at.size(); ++p) {
        if (vertices_at[p].empty()) continue;
        float* here = &mesh.positions[3 * std::size_t(vertices_at[p][0])];
        const long long cx = (long long)std::floor(here[0] * inv), cy = (long long)std::floor(here[1] * inv),
                        cz = (long long)std::floor(here[2] * inv);
        const Point* best = nullptr;
        double best_d2 = tolerance_ * tolerance_;
        for (long long dx = -1; dx <= 1; ++dx)
            for (long long dy = -1; dy <= 1; ++dy)
                for (long long dz = -1; dz <= 1; ++dz) {
                    auto it = cells_.find(cell_key(cx + dx, cy + dy, cz + dz));
                    if (it == cells_.end()) continue;
                    for (const Point& q : it->second) {
                        if (q.part == part) continue;
                        double d2 = 0;
                        for (int k = 0; k < 3; ++k) d2 += (double(q.p[k]) - here[k]) * (double(q.p[k]) - here[k]);
                        if (d2 <= best_d2) {
                            best_d2 = d2;
                            best = &q;
                        }
                    }
                }
        if (best) {
            WeldMatch match{{best->material, material_at[p]}, {{best->uv[0], best->uv[1]}, {0, 0}}};
            uv_of(vertices_at[p][0], match.uv[1]);
            matches_.push_back(match);
            if (std::memcmp(best->p, here, 12) != 0) {
                ++moved;
                for (std::uint32_t v : vertices_at[p]) std::copy_n(best->p, 3, &mesh.positions[3 * std::size_t(v)]);
            }
            continue;  // already registered
        }
        Point q{{here[0], here[1], here[2]}, part, material_at[p], {0, 0}};
        uv_of(vertices_at[p][0], q.uv);
        mine.push_back(q);
    }
    for (const Point& q : mine) {
        cells_[cell_key((long long)std::floor(q.p[0] * inv), (long long)std::floor(q.p[1] * inv),
                        (long long)std::floor(q.p[2] * inv))]
            .push_back(q);
        ++count_;
    }
    return moved;
}

void append_bucket_block(const std::filesystem::path& file, const Mesh& mesh, std::span<const std::uint32_t> corners,
                         std::span<const std::uint32_t> material, bool uvs, bool colors) {
    std::vector<std::uint32_t> source, local;
    if (corners.data() == mesh.indices.data() && corners.size() == mesh.indices.size()) {
        // The whole mesh (a staged input part): its vertices as they are.
        source.resize(mesh.vertex_count());
        std::iota(source.begin(), source.end(), 0u);
        local.assign(corners.begin(), corners.end());
    } else {
        // The vertices the corners use, numbered in order of first use.
        constexpr std::uint32_t unused = std::numeric_limits<std::uint32_t>::max();
        std::vector<std::uint32_t> remap(mesh.vertex_count(), unused);
        local.reserve(corners.size());
        for (std::uint32_t v : corners) {
            std::uint32_t& id = remap[v];
            if (id == unused) {
                id = std::uint32_t(source.size());
                source.push_back(v);
            }
            local.push_back(id);
        }
    }
    std::vector<float> p(3 * source.size()), uv(uvs ? 2 * source.size() : 0, 0.0f);
    std::vector<std::uint8_t> rgba(colors ? 4 * source.size() : 0, 255);
    for (std::size_t i = 0; i < source.size(); ++i) {
        std::copy_n(&mesh.positions[3 * std::size_t(source[i])], 3, &p[3 * i]);
        if (uvs && mesh.has_uvs()) std::copy_n(&mesh.uvs[2 * std::size_t(source[i])], 2, &uv[2 * i]);
        if (colors && mesh.has_colors()) std::copy_n(&mesh.colors[4 * std::size_t(source[i])], 4, &rgba[4 * i]);
    }
    std::ofstream out(file, std::ios::binary | std::ios::app);
    const std::uint64_t header[3] = {source.size(), material.size(), std::uint64_t(uvs) | (std::uint64_t(colors) << 1)};
    put(out, header, 3);
    put(out, p.data(), p.size());
    put(out, uv.data(), uv.size());
    put(out, rgba.data(), rgba.size());
    put(out, local.data(), local.size());
    put(out, material.data(), material.size());
    out.flush();
    if (!out) throw std::runtime_error(file.string() + ": cannot write (disk full?)");
}

namespace {

struct VertexKey {
    std::array<std::uint32_t, 3> p{};
    std::array<std::uint32_t, 2> uv{};
    std::uint32_t rgba = 0, material = 0;
    bool operator==(const VertexKey&) const = default;
};
struct VertexHash {
    std::size_t operator()(const VertexKey& k) const {
        std::uint64_t h = 1469598103934665603ull;
        for (std::uint32_t b : k.p) h = (h ^ b) * 1099511628211ull;
        for (std::uint32_t b : k.uv) h = (h ^ b) * 1099511628211ull;
        h = (h ^ k.rgba) * 1099511628211ull;
        return std::size_t((h ^ k.material) * 1099511628211ull);
    }
};

}  // namespace

Mesh read_bucket(const std::filesystem::path& file, const std::vector<Material>& materials, bool weld) {
    Mesh mesh;
    mesh.materials = materials;
    std::ifstream in(file, std::ios::binary);
    if (!in) throw std::runtime_error(file.string() + ": cannot open bucket file");
    in.seekg(0, std::ios::end);
    const auto size = std::uint64_t(in.tellg());
    in.seekg(0);
    std::unordered_map<VertexKey, std::uint32_t, VertexHash> ids;
    bool uvs = false, colors = false;
    std::vector<float> p, uv;
    std::vector<std::uint8_t> rgba;
    std::vector<std::uint32_t> local, material;
    while (std::uint64_t(in.tellg()) < size) {
        std::uint64_t header[3];
        get(in, header, 3, file);
        const std::size_t nv = header[0], nt = header[1];
        uvs = header[2] & 1;
        colors = header[2] & 2;
        p.resize(3 * nv);
        uv.resize(uvs ? 2 * nv : 0);
        rgba.resize(colors ? 4 * nv : 0);
        local.resize(3 * nt);
        material.resize(nt);
        get(in, p.data(), p.size(), file);
        get(in, uv.data(), uv.size(), file);
        get(in, rgba.data(), rgba.size(), file);
        get(in, local.data(), local.size(), file);
        get(in, material.data(), material.size(), file);
        std::vector<std::uint32_t> vertex_material(nv, 0);
        for (std::size_t t = 0; t < nt; ++t)
            for (int c = 0; c < 3; ++c) {
                if (local[3 * t + std::size_t(c)] >= nv) throw std::runtime_error(file.string() + ": corrupt bucket block");
                vertex_material[local[3 * t + std::size_t(c)]] = material[t];
            }
        std::vector<std::uint32_t> to_global(nv);
        if (!weld) {
            const auto base = std::uint32_t(mesh.vertex_count());
            for (std::size_t v = 0; v < nv; ++v) to_global[v] = base + std::uint32_t(v);
            mesh.positions.insert(mesh.positions.end(), p.begin(), p.end());
            mesh.uvs.insert(mesh.uvs.end(), uv.begin(), uv.end());
            mesh.colors.insert(mesh.colors.end(), rgba.begin(), rgba.end());
        }
        for (std::size_t v = 0; v < nv && weld; ++v) {
            VertexKey k;
            std::memcpy(k.p.data(), &p[3 * v], 12);
            if (uvs) std::memcpy(k.uv.data(), &uv[2 * v], 8);
            if (colors) std::memcpy(&k.rgba, &rgba[4 * v], 4);
            k.material = vertex_material[v];
            auto [it, inserted] = ids.try_emplace(k, std::uint32_t(mesh.vertex_count()));
            if (inserted) {
                mesh.positions.insert(mesh.positions.end(), &p[3 * v], &p[3 * v] + 3);
                if (uvs) mesh.uvs.insert(mesh.uvs.end(), &uv[2 * v], &uv[2 * v] + 2);
                if (colors) mesh.colors.insert(mesh.colors.end(), &rgba[4 * v], &rgba[4 * v] + 4);
            }
            to_global[v] = it->second;
        }
        for (std::uint32_t i : local) mesh.indices.push_back(to_global[i]);
        for (std::uint32_t m : material) {
            if (m >= materials.size()) throw std::runtime_error(file.string() + ": corrupt bucket block (material)");
            mesh.triangle_material.push_back(m);
        }
    }
    return mesh;
}

}  // namespace tessera
