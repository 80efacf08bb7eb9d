#include "tessera/server/annotation_api.hpp"

#include "tessera/server/atlas_reports.hpp"
#include "tessera/server/sha256.hpp"
#include "tessera/server/static_files.hpp"
#include "tessera/server/surface_measure.hpp"
#include "tessera/server/work_deadline.hpp"

#include <sys/stat.h>

#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <fstream>
#include <map>
#include <random>

namespace tessera::server {
namespace {

namespace http = boost::beast::http;
using nlohmann::json;
using Req = http::request<http::string_body>;

constexpr std::size_t kDefaultPageSize = 100;
constexpr std::size_t kMaxPageSize = 1000;
constexpr int kMaxJsonDepth = 64;
constexpr const char* kJsonLd = "application/ld+json; profile=\"http://www.w3.org/ns/anno.jsonld\"";

std::string_view field(const Req& req, http::field name) {
    const auto v = req[name];
    return {v.data(), v.size()};
}

[[noreturn]] void fail(http::status status, const std::string& message) { throw ApiError(status, message); }

std::string now_iso() {
    const auto now = std::chrono::system_clock::now();
    const auto ms = std::chrono::duration_cast<std::chrono::milliseconds>(now.time_since_epoch()).count();
    const std::time_t secs = static_cast<std::time_t>(ms / 1000);
    std::tm tm{};
    gmtime_r(&secs, &tm);
    char buf[64];
    std::snprintf(buf, sizeof buf, "%04d-%02d-%02dT%02d:%02d:%02d.%03dZ", tm.tm_year + 1900, tm.tm_mon + 1, tm.tm_mday,
                  tm.tm_hour, tm.tm_min, tm.tm_sec, static_cast<int>(ms % 1000));
    return buf;
}

std::string new_id() {
    static thread_local std::mt19937_64 rng{std::random_device{}()};
    char buf[40];
    std::snprintf(buf, sizeof buf, "%016llx%016llx", static_cast<unsigned long long>(rng()),
                  static_cast<unsigned long long>(rng()));
    return buf;
}

std::string etag_of(const AnnotationRecord& r) { return "\"" + r.id + "-" + std::to_string(r.revision) + "\""; }

int hex_value(char c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

std::string url_decode(std::string_view s, const std::string& name) {
    std::string out;
    for (std::size_t i = 0; i < s.size(); ++i) {
        if (s[i] == '+') out += ' ';
        else if (s[i] == '%') {
            if (i + 2 >= s.size() + 0 || hex_value(s[i + 1]) < 0 || hex_value(s[i + 2]) < 0)
                fail(http::status::bad_request, "query parameter " + name + ": malformed %-escape");
            out += static_cast<char>(hex_value(s[i + 1]) * 16 + hex_value(s[i + 2]));
            i += 2;
        } else out += s[i];
    }
    if (!valid_utf8(out))
        fail(http::status::bad_request, name == "name" ? "a query parameter name is not valid UTF-8" : "query parameter " + name + ": not valid UTF-8");
    return out;
}

std::map<std::string, std::string> parse_query(std::string_view q) {
    std::map<std::string, std::string> out;
    while (!q.empty()) {
        const auto amp = q.find('&');
        const auto item = q.substr(0, amp);
        if (!item.empty()) {
            const auto eq = item.find('=');
            const auto key = url_decode(item.substr(0, eq), "name");
            out[key] = eq == std::string_view::npos ? "" : url_decode(item.substr(eq + 1), key);
        }
        if (amp == std::string_view::npos) break;
        q.remove_prefix(amp + 1);
    }
    return out;
}

std::string encode(const std::string& s) {
    static constexpr char kHex[] = "0123456789ABCDEF";
    std::string out;
    for (unsigned char c : s) {
        if (std::isalnum(c) || c == '-' || c == '_' || c == '.' || c == '~' || c == ',' || c == ':') out += static_cast<char>(c);
        else {
            out += '%';
            out += kHex[c >> 4];
            out += kHex[c & 15];
        }
    }
    return out;
}

long long parse_integer(const std::string& text, const std::string& name, long long lo, long long hi) {
    std::size_t used = 0;
    long long v = 0;
    try {
        v = std::stoll(text, &used);
    } catch (...) {
        used = 0;
    }
    if (used == 0 || used != text.size() || v < lo || v > hi)
        fail(http::status::bad_request, "query parameter " + name + ": expected an integer from " + std::to_string(lo) +
                                            " to " + std::to_string(hi) + ", got \"" + text + "\"");
    return v;
}

json parse_body(const Req& req) {
    // Bounded at parse time: copying, dumping or merging a deeper document recurses once per level.
    const auto bounded = [](int depth, json::parse_event_t, json&) {
        if (depth > kMaxJsonDepth)
            fail(http::status::bad_request, "request body: JSON nested deeper than " + std::to_string(kMaxJsonDepth) + " levels");
        return true;
    };
    try {
        return json::parse(req.body(), bounded);
    } catch (const json::parse_error& e) {
        fail(http::status::bad_request, std::string("malformed JSON in request body: ") + e.what());
    } catch (const json::out_of_range& e) {
        fail(http::status::bad_request, std::string("request body: ") + e.what());  // 406: a number beyond double's range
    }
}

// Exactly `count` comma-separated finite numbers, else none.
std::vector<double> finite_numbers(const std::string& text, std::size_t count) {
    std::vector<double> out;
    for (std::size_t pos = 0;;) {
        const auto comma = text.find(',', pos);
        const auto part = text.substr(pos, comma == std::string::npos ? std::string::npos : comma - pos);
        char* end = nullptr;
        const double v = std::strtod(part.c_str(), &end);
        if (part.empty() || *end != '\0' || !std::isfinite(v) || out.size() == count) return {};
        out.push_back(v);
        if (comma == std::string::npos) break;
        pos = comma + 1;
    }
    return out.size() == count ? out : std::vector<double>{};
}

bool valid_date_prefix(const std::string& s) {
    // YYYY-MM-DD, optionally followed by a time; digits where digits belong.
    if (s.size() < 10 || s[4] != '-' || s[7] != '-') return false;
    for (int i : {0, 1, 2, 3, 5, 6, 8, 9})
        if (!std::isdigit(static_cast<unsigned char>(s[i]))) return false;
    return true;
}

// The revision log's copy of an annotation after a write.
std::string snapshot_of(const AnnotationRecord& rec) {
    auto j = present_annotation(rec, "");
    j.erase("@context");  // the same for every revision: added back when the log is read
    j["revision"] = rec.revision + 1;  // the revision this snapshot becomes
    if (rec.deleted) j["deleted"] = true;
    return j.dump();
}

// The Link headers of the Web Annotation Protocol: a container, and one annotation.
constexpr const char* kContainerLinks =
    "<http://www.w3.org/ns/ldp#BasicContainer>; rel=\"type\", "
    "<http://www.w3.org/TR/annotation-protocol/>; rel=\"http://www.w3.org/ns/ldp#constrainedBy\"";
constexpr const char* kResourceLink = "<http://www.w3.org/ns/ldp#Resource>; rel=\"type\"";

// What a Prefer header (RFC 7240) asks of a container: one of the protocol's three
// representations, or none when it names none of them.
enum class ContainerPreference { none, minimal, iris, descriptions };

ContainerPreference container_preference(std::string_view prefer) {
    bool representation = false;
    std::string include;
    while (!prefer.empty()) {
        const auto semi = prefer.find_first_of(";,");
        auto item = prefer.substr(0, semi);
        while (!item.empty() && item.front() == ' ') item.remove_prefix(1);
        while (!item.empty() && item.back() == ' ') item.remove_suffix(1);
        if (item == "return=representation") representation = true;
        if (item.starts_with("include=")) include += " " + std::string(item.substr(8));
        if (semi == std::string_view::npos) break;
        prefer.remove_prefix(semi + 1);
    }
    if (!representation) return ContainerPreference::none;
    if (include.find("http://www.w3.org/ns/ldp#PreferMinimalContainer") != std::string::npos) return ContainerPreference::minimal;
    if (include.find("http://www.w3.org/ns/oa#PreferContainedIRIs") != std::string::npos) return ContainerPreference::iris;
    if (include.find("http://www.w3.org/ns/oa#PreferContainedDescriptions") != std::string::npos)
        return ContainerPreference::descriptions;
    return ContainerPreference::none;
}

// A strong validator of a reply's exact bytes.
std::string content_etag(std::string_view body) {
    char buf[24];
    std::snprintf(buf, sizeof buf, "\"%016zx\"", std::hash<std::string_view>{}(body));
    return buf;
}

json with_context(json snapshot) {
    if (!snapshot.contains("@context")) snapshot["@context"] = annotation_context();
    return snapshot;
}

// Points are not measured on the surface. (Records from a store carry their JSON, not always
// their parsed geometry.)
bool is_point(const AnnotationRecord& r) {
    const auto target = r.json.find("target");
    return target != r.json.end() && target->contains("selector") && (*target)["selector"].value("type", "") == "PointSelector";
}

std::string measured_version(const AnnotationRecord& r) {
    const auto m = r.json.find("measurement");
    return m != r.json.end() && m->is_object() ? m->value("tilesetVersion", "") : "";
}

// What ids and Content-Location start with: --public-url, else the Host the client used.
std::string base_url(const Req& req, const std::string& public_url) {
    if (!public_url.empty()) return public_url;
    const auto host = field(req, http::field::host);
    if (host.empty()) return {};
    if (!valid_host(host)) fail(http::status::bad_request, "Host header: expected host[:port]");
    return "http://" + std::string(host);
}

}  // namespace

AnnotationApi::AnnotationApi(const ServerOptions& options, AnnotationStore& store, std::filesystem::path tilesets_root)
    : vocabulary_(Vocabulary::builtin()),
      tokens_(options.tokens),
      public_read_(options.public_read),
      public_url_(options.public_url),
      tilesets_root_(std::move(tilesets_root)),
      store_(&store),
      work_timeout_(std::chrono::seconds(options.work_timeout)) {
    for (const auto& file : options.vocabulary) {
        std::ifstream in(file);
        if (!in) throw std::runtime_error("cannot read vocabulary file " + file.string());
        json doc;
        try {
            in >> doc;
        } catch (const json::parse_error& e) {
            throw std::runtime_error("vocabulary file " + file.string() + " is not valid JSON: " + e.what());
        }
        vocabulary_.extend(doc, "vocabulary file " + file.string());
    }
    if (!options.zones.empty()) {
        const std::string where = "zones file " + options.zones.string();
        std::ifstream in(options.zones);
        if (!in) throw std::runtime_error("cannot read " + where);
        json doc;
        try {
            in >> doc;
        } catch (const json::parse_error& e) {
            throw std::runtime_error(where + " is not valid JSON: " + e.what());
        }
        if (!doc.is_object()) throw std::runtime_error(where + ": expected {\"<tileset>\": [zones], ...}");
        for (const auto& [tileset, list] : doc.items()) zones_[tileset] = parse_zones(list, where + ", tileset \"" + tileset + "\"");
    }
}

std::shared_ptr<const TileIndex> AnnotationApi::tile_index(const std::string& tileset) const {
    const auto file = tilesets_root_ / tileset / "tileset.json";
    struct stat st {};
    if (::stat(file.c_str(), &st) != 0) fail(http::status::not_found, "no such tileset: " + tileset);
    const std::string key = std::to_string(st.st_ino) + ":" + std::to_string(st.st_size) + ":" + std::to_string(st.st_mtim.tv_sec) +
                            "." + std::to_string(st.st_mtim.tv_nsec);
    const auto now = std::chrono::steady_clock::now();
    {
        std::lock_guard lock(tile_mutex_);
        const auto it = tile_indexes_.find(tileset);
        if (it != tile_indexes_.end() && it->second.stat_key == key && now - it->second.read_at < std::chrono::seconds(2))
            return it->second.index;
    }
    std::shared_ptr<const TileIndex> index;
    try {
        index = std::make_shared<const TileIndex>(read_tile_index(file));
    } catch (const std::exception& e) {
        fail(http::status::internal_server_error, std::string("tileset ") + tileset + ": " + e.what());
    }
    std::lock_guard lock(tile_mutex_);
    tile_indexes_[tileset] = {key, now, index};
    return index;
}

std::vector<Zone> AnnotationApi::zones_of(const std::string& tileset) const {
    if (const auto it = zones_.find(tileset); it != zones_.end()) return it->second;
    // Default: the top-level tiles, named by their block folder (Data/Tile_3/...) when they have one.
    const auto index = tile_index(tileset);
    std::vector<Zone> out;
    const int top = index->tiles.size() > 1 ? 1 : 0;
    for (const auto& t : index->tiles) {
        if (t.depth != top || !t.volume) continue;
        const auto folder = std::filesystem::path(t.uri).parent_path().filename().string();
        out.push_back({folder.empty() ? t.path : folder, *t.volume});
    }
    // A folder shared by several top-level tiles names none of them: each is named by its path
    // (root/0, ...), which is unique and cannot look like a folder name.
    std::map<std::string, int> uses;
    for (const auto& z : out) ++uses[z.name];
    std::size_t i = 0;
    for (const auto& t : index->tiles) {
        if (t.depth != top || !t.volume) continue;
        if (uses[out[i].name] > 1) out[i].name = t.path;
        ++i;
    }
    return out;
}

const AnnotationApi::RouteEntry* AnnotationApi::find_route(const std::vector<std::string>& s) {
    // The annotation API's routes, /api/<first>[/{tileset or id}[/<last>]], and their methods.
    static constexpr RouteEntry kRoutes[] = {
        {2, "me", "", "GET, HEAD, OPTIONS", Route::me},
        {2, "vocabulary", "", "GET, HEAD, OPTIONS", Route::vocabulary},
        {4, "tilesets", "annotations", "GET, HEAD, POST, OPTIONS", Route::annotations},
        {4, "tilesets", "statistics", "GET, HEAD, OPTIONS", Route::statistics},
        {4, "tilesets", "compare", "GET, HEAD, OPTIONS", Route::compare},
        {4, "tilesets", "export", "GET, HEAD, OPTIONS", Route::export_},
        {4, "tilesets", "distance", "GET, HEAD, OPTIONS", Route::distance},
        {4, "tilesets", "recompute", "POST, OPTIONS", Route::recompute},
        {4, "tilesets", "purge", "POST, OPTIONS", Route::purge},
        {3, "annotations", "", "GET, HEAD, PUT, PATCH, DELETE, OPTIONS", Route::annotation},
        {4, "annotations", "revisions", "GET, HEAD, OPTIONS", Route::revisions},
        {4, "annotations", "restore", "POST, OPTIONS", Route::restore},
    };
    for (const auto& r : kRoutes)
        if (s.size() == r.segments && s[1] == r.first && (r.segments < 4 || s[3] == r.last)) return &r;
    return nullptr;
}

const char* AnnotationApi::allow(const std::vector<std::string>& s) {
    const auto* route = find_route(s);
    return route ? route->allow : nullptr;
}

const ApiToken* AnnotationApi::token_of(std::string_view auth) const {
    if (!auth.starts_with("Bearer ")) return nullptr;
    // Only digests are kept; comparing digests leaks nothing useful about the token through timing.
    const auto digest = sha256_hex(auth.substr(7));
    for (const auto& t : tokens_)
        if (t.token_sha256 == digest) return &t;
    return nullptr;
}

std::optional<std::string> AnnotationApi::user_of(std::string_view authorization) const {
    const auto* t = token_of(authorization);
    return t ? std::optional<std::string>(t->user) : std::nullopt;
}

AnnotationApi::Caller AnnotationApi::authenticate(const Req& req) const {
    const auto auth = field(req, http::field::authorization);
    if (auth.empty()) return {};
    if (!auth.starts_with("Bearer ")) fail(http::status::unauthorized, "Authorization must be \"Bearer <token>\"");
    if (const auto* t = token_of(auth)) return {t->user, t->role};
    fail(http::status::unauthorized, "unknown or revoked token");
}

void AnnotationApi::require(const Caller& caller, Role needed, const std::string& action) const {
    if (caller.role >= needed) return;
    if (caller.role == Role::none)
        fail(http::status::unauthorized, action + " needs a token with role " + role_name(needed) +
                                             " or above: Authorization: Bearer <token>");
    // The reply names the role the action needs and the caller's.
    throw ApiError(http::status::forbidden,
                   action + " needs the " + std::string(role_name(needed)) + " role or above; " + caller.user + " is a " + role_name(caller.role),
                   {{"requiredRole", role_name(needed)}, {"role", role_name(caller.role)}});
}

std::string AnnotationApi::tileset_version(const std::string& tileset) const {
    try {
        return tile_index(tileset)->version;
    } catch (const std::exception&) {
        return {};
    }
}

AnnotationApi::OnSurface AnnotationApi::on_surface(const std::string& tileset, const Geometry& g, bool check_vertices) const {
    OnSurface out;
    out.tileset_version = tileset_version(tileset);
    if (out.tileset_version.empty()) {
        out.unavailable = "tileset " + tileset + " cannot be read";
        return out;
    }
    const auto index = tile_index(tileset);
    out.no_mesh = std::none_of(index->tiles.begin(), index->tiles.end(), [](const auto& t) {
        const auto ext = std::filesystem::path(t.uri).extension();
        return ext == ".glb" || ext == ".gltf";
    });
    if (out.no_mesh) return out;
    // Tiles a little beyond the geometry's box still carry surface inside the polygon's slab.
    const auto b = bounding_box(g);
    const double margin = 0.25 * std::hypot(b.max[0] - b.min[0], b.max[1] - b.min[1], b.max[2] - b.min[2]) + 1e-3;
    const auto file = tilesets_root_ / tileset / "tileset.json";
    try {
        const auto surface = load_leaf_surface(file, b, margin);
        out.tiles = surface.tiles;
        if (check_vertices) {
            out.farthest = farthest_vertex(g, surface);
            out.searched = margin;
            if (out.farthest->distance > kOnSurfaceTolerance) {
                // Off the surface: look once as far out as that vertex (or wider, when no tile
                // was near), so that the reply says how far it is.
                const double wider = std::isfinite(out.farthest->distance) ? out.farthest->distance : 4 * margin + 1;
                if (wider > margin) {
                    try {
                        out.farthest = farthest_vertex(g, load_leaf_surface(file, b, wider));
                        out.searched = wider;
                    } catch (const MeasureTooLarge&) {
                    }
                }
                return out;
            }
        }
        out.measurement = measure_on_surface(g, surface);
    } catch (const MeasureTooLarge&) {
        throw;
    } catch (const WorkTimeout&) {
        throw;
    } catch (const std::exception& e) {
        // A broken tile must not block mapping: the annotation is kept unmeasured, saying why.
        std::fprintf(stderr, "tessera-serve: measuring on %s: %s\n", tileset.c_str(), e.what());
        out.unavailable = e.what();
    }
    return out;
}

void AnnotationApi::measure(AnnotationRecord& rec, bool refuse_off_surface) const {
    if (rec.geometry.kind == Geometry::Kind::point) return;
    const auto m = on_surface(rec.tileset, rec.geometry, true);
    auto& out = rec.json["measurement"];
    if (m.no_mesh) {
        out["reason"] = "tileset " + rec.tileset + " has no mesh tiles to measure on";
        out["tilesetVersion"] = m.tileset_version;
        return;
    }
    std::string why;
    if (!m.unavailable.empty()) {
        why = "the surface could not be loaded: " + m.unavailable;
    } else if (m.farthest && m.farthest->distance > kOnSurfaceTolerance) {
        std::size_t count = 0;
        for (const auto& ring : rec.geometry.parts) count += ring.size();
        const auto& f = *m.farthest;
        const bool exact = f.distance <= m.searched;
        char where[160], how_far[64], tolerance[16];
        std::snprintf(where, sizeof where, "vertex %zu of %zu (%.4f %.4f %.4f)", f.index + 1, count, f.point[0], f.point[1], f.point[2]);
        std::snprintf(how_far, sizeof how_far, exact ? "%.3f m" : "more than %.3f m", exact ? f.distance : m.searched);
        std::snprintf(tolerance, sizeof tolerance, "%.2f m", kOnSurfaceTolerance);
        const std::string off = std::string(where) + " is " + how_far + " from the surface of tileset " + rec.tileset +
                                ", the farthest of its vertices (tolerance " + tolerance + ")";
        if (refuse_off_surface)
            throw ApiError(http::status::bad_request,
                           "target.selector: " + off + "; is it in the tileset frame (source coordinates minus asset.extras.tessera.origin)?",
                           {{"offSurface", {{"vertex", f.index + 1}, {"point", f.point}, {"distance", exact ? json(f.distance) : json(nullptr)},
                                            {"atLeast", exact ? f.distance : m.searched}, {"tolerance", kOnSurfaceTolerance}}}});
        why = off;
    } else if (!m.measurement) {
        why = "no surface triangle under the geometry";
    }
    if (!why.empty()) {
        rec.area = rec.length = 0;
        out = {{"method", "unmeasured"}, {"reason", why}, {"area", nullptr}, {"length", nullptr}, {"unit", "m"},
               {"vertexArea", vertex_area(rec.geometry)}, {"vertexLength", vertex_length(rec.geometry)}};
        if (!m.tileset_version.empty()) out["tilesetVersion"] = m.tileset_version;
        return;
    }
    const bool polygon = rec.geometry.kind == Geometry::Kind::polygon;
    if (polygon) rec.area = m.measurement->area;
    else rec.length = m.measurement->length;
    out = {{"method", polygon ? "surface-draped-area" : "surface-draped-length"},
           {"area", rec.area}, {"length", rec.length}, {"unit", "m"},
           {"vertexArea", vertex_area(rec.geometry)}, {"vertexLength", vertex_length(rec.geometry)},
           {"tiles", m.tiles}, {"triangles", m.measurement->triangles}, {"tilesetVersion", m.tileset_version}};
}

AnnotationRecord AnnotationApi::rebuild(const json& doc, const AnnotationRecord& current, bool restoring) const {
    AnnotationRecord next;
    next.tileset = current.tileset;
    try {
        read_annotation(doc, vocabulary_, next);
    } catch (const ValidationError& e) {
        fail(http::status::bad_request, e.what());
    }
    // Only geometry being drawn now is refused; one measured before keeps its place when the
    // tileset is rebuilt and is recorded as unmeasured there instead.
    const auto selector = [](const json& a) { return a.contains("target") ? a["target"].value("selector", json()) : json(); };
    measure(next, !restoring && selector(next.json) != selector(current.json));
    next.id = current.id;
    next.creator = current.creator;
    next.created = current.created;
    next.modified = now_iso();
    next.revision = current.revision;
    return next;
}

AnnotationApi::~AnnotationApi() {
    {
        std::lock_guard lock(remeasure_mutex_);
        stopping_ = true;
    }
    remeasure_cv_.notify_all();
    if (remeasurer_.joinable()) remeasurer_.join();
}

void AnnotationApi::remeasure_later(const std::string& id, const std::string& version) {
    std::lock_guard lock(remeasure_mutex_);
    if (stopping_ || unmeasurable_.count(id + "@" + version) || !queued_.insert(id).second) return;
    remeasure_queue_.push_back(id);
    if (!remeasurer_.joinable()) remeasurer_ = std::thread([this] { remeasure_loop(); });
    remeasure_cv_.notify_one();
}

void AnnotationApi::remeasure_stale(const std::vector<AnnotationRecord>& records) {
    std::map<std::string, std::string> versions;
    for (const auto& r : records) {
        if (r.deleted || is_point(r)) continue;
        auto v = versions.find(r.tileset);
        if (v == versions.end()) v = versions.emplace(r.tileset, tileset_version(r.tileset)).first;
        if (!v->second.empty() && measured_version(r) != v->second) remeasure_later(r.id, v->second);
    }
}

void AnnotationApi::remeasure_loop() {
    for (;;) {
        std::string id;
        {
            std::unique_lock lock(remeasure_mutex_);
            remeasure_cv_.wait(lock, [&] { return stopping_ || !remeasure_queue_.empty(); });
            if (stopping_) return;
            id = std::move(remeasure_queue_.front());
            remeasure_queue_.pop_front();
        }
        std::string missed;  // the version it could not be measured on, if any
        try {
            const WorkDeadline deadline(work_timeout_);
            if (auto rec = store_->get(id); rec && !rec->deleted) {
                std::vector<AnnotationRecord> one{std::move(*rec)};
                refresh(one);
                const auto version = tileset_version(one[0].tileset);
                if (measured_version(one[0]) != version) missed = version;
            }
        } catch (const std::exception& e) {
            std::fprintf(stderr, "tessera-serve: measuring annotation %s again: %s\n", id.c_str(), e.what());
        }
        std::lock_guard lock(remeasure_mutex_);
        queued_.erase(id);
        // Not tried again on the same tileset version: each read would queue it once more.
        if (!missed.empty()) unmeasurable_.insert(id + "@" + missed);
    }
}

std::size_t AnnotationApi::refresh(std::vector<AnnotationRecord>& records, bool force) {
    std::map<std::string, std::string> versions;
    std::size_t count = 0;
    for (auto& r : records) {
        if (r.deleted || is_point(r)) continue;
        auto v = versions.find(r.tileset);
        if (v == versions.end()) v = versions.emplace(r.tileset, tileset_version(r.tileset)).first;
        if (v->second.empty()) continue;
        if (!force && r.json["measurement"].value("tilesetVersion", "") == v->second) continue;
        try {
            auto next = rebuild(present_annotation(r, ""), r);
            switch (store_->replace(next, r.revision, "recompute", "system", snapshot_of(next))) {
                case WriteStatus::ok:
                    next.revision = r.revision + 1;
                    r = std::move(next);
                    ++count;
                    break;
                case WriteStatus::conflict:  // written meanwhile, and measured by that write
                    if (auto fresh = store_->get(r.id)) r = std::move(*fresh);
                    break;
                case WriteStatus::not_found: break;
            }
        } catch (const WorkTimeout&) {
            throw;  // the ones measured so far stay measured
        } catch (const std::exception& e) {
            std::fprintf(stderr, "tessera-serve: recomputing annotation %s: %s\n", r.id.c_str(), e.what());
        }
    }
    return count;
}

void AnnotationApi::require_tileset(const std::string& name) const {
    if (resolve_under(tilesets_root_, {name, "tileset.json"}).status != PathStatus::ok)
        fail(http::status::not_found, "no such tileset: " + name);
}

AnnotationApi::Filters AnnotationApi::parse_filters(const std::string& tileset, const std::map<std::string, std::string>& query) const {
    Filters out;
    out.filter.tileset = tileset;
    for (const auto& [key, value] : query) {
        if (key == "page" || key == "limit" || key == "format" || key == "from" || key == "to" || key == "iris") continue;
        out.query += (out.query.empty() ? "" : "&") + encode(key) + "=" + encode(value);
        if (key == "bbox") {
            const auto v = finite_numbers(value, 6);
            if (v.empty()) fail(http::status::bad_request, "query parameter bbox: expected 6 finite numbers minx,miny,minz,maxx,maxy,maxz");
            if (v[0] > v[3] || v[1] > v[4] || v[2] > v[5])
                fail(http::status::bad_request, "query parameter bbox: each min must be <= its max");
            out.filter.bbox = Box3{{v[0], v[1], v[2]}, {v[3], v[4], v[5]}};
        } else if (key == "concept") {
            if (!vocabulary_.find(value)) fail(http::status::bad_request, "query parameter concept: unknown concept \"" + value + "\"");
            out.filter.concepts = vocabulary_.with_narrower(value);
        } else if (key == "family") {
            if (!vocabulary_.is_family(value)) fail(http::status::bad_request, "query parameter family: unknown family \"" + value + "\"");
            out.filter.family = value;
        } else if (key == "severity") {
            const auto dash = value.find('-');
            out.filter.severity_min = static_cast<int>(parse_integer(value.substr(0, dash), "severity", 1, 5));
            out.filter.severity_max = dash == std::string::npos ? out.filter.severity_min
                                                       : static_cast<int>(parse_integer(value.substr(dash + 1), "severity", 1, 5));
            if (out.filter.severity_min > out.filter.severity_max) fail(http::status::bad_request, "query parameter severity: empty range " + value);
        } else if (key == "tile") {
            const auto index = tile_index(tileset);
            const auto* tile = find_tile(*index, tileset, value);
            if (!tile)
                fail(http::status::bad_request, "query parameter tile: no tile \"" + value + "\" in tileset " + tileset +
                                                    " (give a content URI such as Data/Tile_0/Tile_0_L1.glb or a path such as root/0/1)");
            if (!tile->volume)
                fail(http::status::bad_request, "query parameter tile: tile " + tile->path + " has no box or sphere bounding volume");
            out.filter.within.push_back(*tile->volume);
        } else if (key == "zone") {
            const auto zones = zones_of(tileset);
            const auto it = std::find_if(zones.begin(), zones.end(), [&wanted = value](const Zone& z) { return z.name == wanted; });
            if (it == zones.end()) {
                std::string names;
                for (const auto& z : zones) names += (names.empty() ? "" : ", ") + z.name;
                fail(http::status::bad_request, "query parameter zone: no zone \"" + value + "\" in tileset " + tileset +
                                                    " (zones: " + (names.empty() ? "none" : names) + ")");
            }
            out.filter.within.push_back(it->region);
        } else if (key == "campaign") out.filter.campaign = value;
        else if (key == "creator") out.filter.creator = value;
        else if (key == "q") {
            for (auto& c : out.filter.text = value) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
        } else if (key == "since" || key == "until") {
            if (!valid_date_prefix(value)) fail(http::status::bad_request, "query parameter " + key + ": expected an ISO 8601 date YYYY-MM-DD[Thh:mm:ss]");
            (key == "since" ? out.filter.created_from : out.filter.created_to) = value;
        } else {
            fail(http::status::bad_request, "unknown query parameter " + key +
                                                " (filters: bbox, tile, zone, concept, family, severity, campaign, creator, since, until, q; page, limit)");
        }
    }
    return out;
}

ApiReply AnnotationApi::handle(const Req& req, const std::vector<std::string>& s, std::string_view query_text) {
    const WorkDeadline deadline(work_timeout_);
    try {
        return dispatch(req, s, query_text);
    } catch (const MeasureTooLarge& e) {
        fail(http::status::payload_too_large, std::string("target.selector: ") + e.what());
    } catch (const WorkTimeout&) {
        fail(http::status::service_unavailable, "the request needed more than the server's --work-timeout of " +
                                                    std::to_string(std::chrono::duration_cast<std::chrono::seconds>(work_timeout_).count()) +
                                                    " s; nothing more was done");
    }
}

ApiReply AnnotationApi::dispatch(const Req& req, const std::vector<std::string>& s, std::string_view query_text) {
    const auto* entry = find_route(s);
    if (!entry) fail(http::status::not_found, "no such API route");
    const Route route = entry->route;
    const auto caller = authenticate(req);
    if (route == Route::me) {
        const bool signed_in = caller.role != Role::none;
        const bool read = signed_in || public_read_;
        json role = signed_in ? json(role_name(caller.role)) : public_read_ ? json("viewer") : json(nullptr);
        return ApiReply{http::status::ok,
                        json{{"authenticated", signed_in},
                             {"user", signed_in ? json(caller.user) : json(nullptr)},
                             {"role", role},
                             {"can", {{"read", read}, {"create", caller.role >= Role::surveyor}, {"editOwn", caller.role >= Role::surveyor},
                                      {"editAny", caller.role >= Role::reviewer}, {"restore", caller.role >= Role::reviewer},
                                      {"admin", caller.role >= Role::admin}}}}
                            .dump(),
                        "application/json",
                        {}};
    }
    const bool write = req.method() != http::verb::get && req.method() != http::verb::head;
    if (!write && !public_read_) require(caller, Role::viewer, "reading (public-read is off)");
    if (write) require(caller, Role::surveyor, "writing");
    const auto query = parse_query(query_text);
    const auto base = base_url(req, public_url_);
    auto json_reply = [](http::status st, const json& j, const char* type = "application/json") {
        return ApiReply{st, j.dump(), type, {}};
    };

    if (route == Route::vocabulary) return json_reply(http::status::ok, vocabulary_.to_json());

    auto check_continues = [&](const AnnotationRecord& rec) {
        if (rec.continues.empty()) return;
        if (rec.continues == rec.id) fail(http::status::bad_request, "continues: an annotation cannot continue itself");
        auto earlier = store_->get(rec.continues);
        if (!earlier || earlier->tileset != rec.tileset)
            fail(http::status::bad_request, "continues: no annotation " + rec.continues + " in tileset " + rec.tileset);
    };
    auto reply_for = [&](http::status st, const AnnotationRecord& rec) {
        ApiReply r{st, present_annotation(rec, base).dump(), kJsonLd, {}};
        r.headers.emplace_back(http::field::etag, etag_of(rec));
        r.headers.emplace_back(http::field::link, kResourceLink);
        r.headers.emplace_back(http::field::vary, "Accept");
        return r;
    };
    auto snapshot = [](const AnnotationRecord& rec) { return snapshot_of(rec); };

    if (s[1] == "tilesets") {
        const auto& tileset = s[2];
        require_tileset(tileset);
        if (route == Route::annotations && req.method() == http::verb::post) {
            AnnotationRecord rec;
            rec.tileset = tileset;
            rec.id = new_id();
            rec.creator = caller.user;
            rec = rebuild(parse_body(req), rec);
            rec.created = rec.modified;
            rec.revision = 0;
            check_continues(rec);
            store_->create(rec, caller.user, snapshot(rec));
            rec.revision = 1;
            auto r = reply_for(http::status::created, rec);
            r.headers.emplace_back(http::field::location, "/api/annotations/" + rec.id);
            return r;
        }
        if (route == Route::recompute) {
            require(caller, Role::admin, "recomputing measurements");
            bool all = false;
            if (!req.body().empty()) {
                const auto body = parse_body(req);
                if (!body.is_object() || (body.contains("all") && !body["all"].is_boolean()))
                    fail(http::status::bad_request, "all: must be true or false");
                all = body.value("all", false);
            }
            AnnotationFilter every;
            every.tileset = tileset;
            auto records = store_->find(every, 0, static_cast<std::size_t>(-1) / 2, nullptr);
            const auto count = refresh(records, all);
            return json_reply(http::status::ok, {{"tileset", tileset}, {"tilesetVersion", tileset_version(tileset)},
                                                 {"checked", records.size()}, {"recomputed", count}});
        }
        if (route == Route::purge) {
            // Hard delete, for data that must go (a privacy request, test data): the annotations
            // deleted before the date, with their revisions. Each purge is logged and recorded.
            require(caller, Role::admin, "purging deleted annotations");
            const auto body = req.body().empty() ? json::object() : parse_body(req);
            if (!body.is_object() || !body.contains("before") || !body["before"].is_string() ||
                !valid_date_prefix(body["before"].get<std::string>()))
                fail(http::status::bad_request, "before: expected an ISO 8601 date YYYY-MM-DD[Thh:mm:ss]: annotations deleted "
                                                "before it are removed for good");
            const auto before = body["before"].get<std::string>();
            const auto ids = store_->purge(tileset, before, caller.user, now_iso());
            std::fprintf(stderr, "tessera-serve: purge by %s: %zu annotations of tileset %s deleted before %s removed with their revisions\n",
                         caller.user.c_str(), ids.size(), tileset.c_str(), before.c_str());
            return json_reply(http::status::ok, {{"tileset", tileset}, {"before", before}, {"purged", ids.size()}, {"ids", ids}});
        }
        if (route == Route::distance) {
            // Point to point: the straight distance, and the one along the surface between them.
            auto point_of = [&](const char* name) {
                const auto it = query.find(name);
                if (it == query.end()) fail(http::status::bad_request, std::string("distance needs ") + name + "=x,y,z");
                const auto v = finite_numbers(it->second, 3);
                if (v.empty()) fail(http::status::bad_request, std::string("query parameter ") + name + ": expected 3 finite numbers x,y,z");
                return std::array<double, 3>{v[0], v[1], v[2]};
            };
            const auto a = point_of("from"), b = point_of("to");
            const Geometry line{Geometry::Kind::line, {{a, b}}};
            json out{{"from", a}, {"to", b}, {"straight", vertex_length(line)}, {"unit", "m"}, {"alongSurface", nullptr}};
            if (const auto m = on_surface(tileset, line); m.measurement) {
                out["alongSurface"] = m.measurement->length;
                out["method"] = "surface-draped-length";
                out["tilesetVersion"] = m.tileset_version;
            }
            return json_reply(http::status::ok, out);
        }
        // Listing, statistics and export share the filters.
        // Named, not a structured binding: clang 14 (the fuzz build) cannot capture those in lambdas.
        const Filters filters = parse_filters(tileset, query);
        const AnnotationFilter& f = filters.filter;
        const std::string& filter_query = filters.query;
        if (route == Route::annotations) {
            const auto limit = query.count("limit") ? static_cast<std::size_t>(parse_integer(query.at("limit"), "limit", 1, kMaxPageSize)) : kDefaultPageSize;
            const auto page = query.count("page") ? static_cast<std::size_t>(parse_integer(query.at("page"), "page", 0, 1'000'000'000)) : 0;
            // The container itself answers with its first page (what clients of this API read)
            // unless a Prefer header asks for the Web Annotation Protocol's container description.
            const auto preference = query.count("page") ? ContainerPreference::none : container_preference(field(req, http::field::prefer));
            bool iris = preference == ContainerPreference::iris;
            if (query.count("iris")) iris = parse_integer(query.at("iris"), "iris", 0, 1) == 1;
            std::size_t total = 0;
            const auto rows = store_->find_listing(f, page * limit, preference == ContainerPreference::minimal ? 0 : limit, &total);
            const std::string container = base + "/api/tilesets/" + encode(tileset) + "/annotations";
            const std::string collection = container + (filter_query.empty() ? "" : "?" + filter_query);
            auto page_url = [&](std::size_t p) {
                return container + "?" + (filter_query.empty() ? "" : filter_query + "&") + (iris ? "iris=1&" : "") +
                       "limit=" + std::to_string(limit) + "&page=" + std::to_string(p);
            };
            const std::size_t last = total == 0 ? 0 : (total - 1) / limit;
            auto links = [&](json& out, bool with_context) {
                if (page < last) out["next"] = page_url(page + 1);
                if (page > 0) out["prev"] = page_url(std::min(page - 1, last));
                if (!with_context) out.erase("@context");
            };
            json envelope{{"@context", annotation_context()},
                          {"id", page_url(page)},
                          {"type", "AnnotationPage"},
                          {"partOf", {{"id", collection}, {"type", json::array({"BasicContainer", "AnnotationCollection"})},
                                      {"total", total}, {"first", page_url(0)}, {"last", page_url(last)}}},
                          {"startIndex", page * limit}};
            links(envelope, preference == ContainerPreference::none);
            // The items are the stored JSON as it is; one measured on another version of the
            // tileset is measured again in the background, not in this request.
            const auto version = rows.empty() || iris ? std::string() : tileset_version(tileset);
            // One buffer for the page, sized for it up front: growing a string of a few hundred
            // kB by doubling copies it and faults in fresh pages at each step.
            std::string items = envelope.dump();
            items.pop_back();  // the closing brace: the items follow
            std::size_t size = items.size() + 16;
            for (const auto& row : rows) size += row.listing.size() + row.id.size() + row.continues.size() + 2 * base.size() + 512;
            items.reserve(size);
            items += ",\"items\":[";
            for (std::size_t i = 0; i < rows.size(); ++i) {
                const auto& row = rows[i];
                if (i > 0) items += ',';
                if (iris) {
                    items += json(base + "/api/annotations/" + row.id).dump();
                } else {
                    if (!row.point && !version.empty() && row.measured_version != version) remeasure_later(row.id, version);
                    append_presented(items, row.listing, row.id, row.continues, base);
                }
            }
            items += "]}";
            std::string body = std::move(items), location = page_url(page);
            if (preference != ContainerPreference::none) {
                json description{{"@context", annotation_context()}, {"id", collection},
                                 {"type", json::array({"BasicContainer", "AnnotationCollection"})},
                                 {"label", "Deterioration atlas of " + tileset}, {"total", total},
                                 {"first", page_url(0)}, {"last", page_url(last)}};
                auto text = description.dump();
                if (preference != ContainerPreference::minimal) {
                    description.erase("first");
                    text = description.dump();
                    text.pop_back();
                    text += ",\"first\":" + body + "}";
                }
                body = std::move(text);
                location = collection;
            }
            ApiReply r{http::status::ok, std::move(body), kJsonLd, {}};
            r.headers.emplace_back(http::field::link, kContainerLinks);
            r.headers.emplace_back(http::field::vary, "Accept, Prefer");
            r.headers.emplace_back(http::field::content_location, location);
            r.headers.emplace_back(http::field::etag, content_etag(r.body));
            if (preference != ContainerPreference::none) r.headers.emplace_back(http::field::preference_applied, "return=representation");
            r.headers.emplace_back(http::field::accept_post, kJsonLd);
            return r;
        }
        auto all = store_->find(f, 0, static_cast<std::size_t>(-1) / 2, nullptr);
        remeasure_stale(all);
        if (route == Route::statistics) {
            auto stats = atlas_statistics(all, vocabulary_, zones_of(tileset));
            stats["tileset"] = tileset;
            return json_reply(http::status::ok, stats);
        }
        if (route == Route::compare) {
            if (!query.count("from") || !query.count("to") || query.at("from").empty() || query.at("to").empty())
                fail(http::status::bad_request, "compare needs from=<campaign>&to=<campaign>");
            std::vector<AnnotationRecord> from, to;
            for (const auto& r : all) {
                if (r.campaign == query.at("from")) from.push_back(r);
                else if (r.campaign == query.at("to")) to.push_back(r);
            }
            auto out = compare_campaigns(from, to, base);
            out["tileset"] = tileset;
            out["from"] = query.at("from");
            out["to"] = query.at("to");
            return json_reply(http::status::ok, out);
        }
        // Route::export_
        const auto format = query.count("format") ? query.at("format") : "jsonld";
        ApiReply r;
        if (format == "jsonld") {
            json items = json::array();
            for (const auto& a : all) items.push_back(present_annotation(a, base));
            json out{{"@context", annotation_context()}, {"id", base + "/api/tilesets/" + encode(tileset) + "/annotations"},
                     {"type", "AnnotationCollection"}, {"label", "Deterioration atlas of " + tileset}, {"total", all.size()},
                     {"first", {{"type", "AnnotationPage"}, {"startIndex", 0}, {"items", std::move(items)}}}};
            r = json_reply(http::status::ok, out, kJsonLd);
        } else if (format == "geojson") {
            json transform = nullptr;
            try {
                std::ifstream in(tilesets_root_ / tileset / "tileset.json");
                const auto t = json::parse(in);
                if (t.contains("root") && t["root"].contains("transform")) transform = t["root"]["transform"];
            } catch (const std::exception&) {
                // an unreadable tileset.json exports in the local frame only
            }
            r = json_reply(http::status::ok, export_features(all, vocabulary_, base, transform), "application/geo+json");
        } else if (format == "csv") {
            r = ApiReply{http::status::ok, export_csv(all, vocabulary_), "text/csv; charset=utf-8", {}};
        } else {
            fail(http::status::bad_request, "query parameter format: expected jsonld, geojson or csv, not \"" + format + "\"");
        }
        const char* ext = format == "csv" ? "csv" : format == "geojson" ? "geojson" : "jsonld";
        r.headers.emplace_back(http::field::content_disposition, "attachment; filename=\"" + tileset + "-annotations." + ext + "\"");
        return r;
    }

    // /api/annotations/{id}[/revisions|/restore]
    const auto& id = s[2];
    auto current = store_->get(id);
    if (!current) fail(http::status::not_found, "no such annotation: " + id);
    if (route == Route::revisions) {
        json items = json::array();
        for (const auto& rev : store_->revisions(id))
            items.push_back({{"revision", rev.revision}, {"action", rev.action}, {"author", rev.author}, {"at", rev.at},
                             {"snapshot", with_context(json::parse(rev.snapshot))}});
        return json_reply(http::status::ok, {{"annotation", base + "/api/annotations/" + id}, {"total", items.size()}, {"items", items}});
    }
    if (req.method() == http::verb::get || req.method() == http::verb::head) {
        if (current->deleted)
            fail(http::status::gone, "annotation " + id + " was deleted; POST /api/annotations/" + id + "/restore brings it back");
        remeasure_stale({*current});
        return reply_for(http::status::ok, *current);
    }
    // Writes: If-Match is required (428) and must name the current version (412).
    const auto if_match = field(req, http::field::if_match);
    const bool restore = route == Route::restore;
    if (restore) require(caller, Role::reviewer, "restoring an annotation");
    else if (current->creator != caller.user) require(caller, Role::reviewer, "changing another user's annotation");
    if (if_match.empty() && !restore)
        fail(http::status::precondition_required, "If-Match with the annotation's current ETag is required");
    if (!if_match.empty() && !if_match_matches(if_match, etag_of(*current))) {
        ApiError e(http::status::precondition_failed, "annotation " + id + " changed since that ETag; current is " + etag_of(*current));
        throw e;
    }
    AnnotationRecord next;
    std::string action;
    if (restore) {
        // Body {"revision": n} brings back that revision's content; empty undeletes the current one.
        json snap = present_annotation(*current, "");
        if (!req.body().empty()) {
            const auto body = parse_body(req);
            if (!body.is_object() || (body.contains("revision") && !body["revision"].is_number_integer()))
                fail(http::status::bad_request, "revision: must be an integer");
            if (body.contains("revision")) {
                const auto wanted = body["revision"].get<long>();
                bool found = false;
                for (const auto& rev : store_->revisions(id))
                    if (rev.revision == wanted) {
                        snap = json::parse(rev.snapshot);
                        found = true;
                    }
                if (!found) fail(http::status::bad_request, "revision: annotation " + id + " has no revision " + std::to_string(wanted));
            }
        } else if (!current->deleted) {
            fail(http::status::conflict, "annotation " + id + " is not deleted; give {\"revision\": n} to restore an earlier version");
        }
        next = rebuild(snap, *current, true);
        action = "restore";
    } else if (current->deleted) {
        fail(http::status::gone, "annotation " + id + " was deleted; restore it first");
    } else if (req.method() == http::verb::delete_) {
        next = *current;
        next.deleted = true;
        next.modified = now_iso();
        action = "delete";
    } else if (req.method() == http::verb::put) {
        next = rebuild(parse_body(req), *current);
        action = "update";
    } else {  // PATCH: JSON merge patch (RFC 7386) over the annotation as clients see it
        const auto patch = parse_body(req);
        if (!patch.is_object()) fail(http::status::bad_request, "a merge patch must be a JSON object");
        auto doc = present_annotation(*current, "");
        doc.merge_patch(patch);
        next = rebuild(doc, *current);
        action = "update";
    }
    check_continues(next);
    switch (store_->replace(next, current->revision, action, caller.user, snapshot(next))) {
        case WriteStatus::ok: break;
        case WriteStatus::not_found: fail(http::status::not_found, "no such annotation: " + id);
        case WriteStatus::conflict:
            fail(http::status::precondition_failed, "annotation " + id + " changed concurrently; fetch it again");
    }
    next.revision = current->revision + 1;
    if (next.deleted) {  // 204, as the Web Annotation Protocol asks; the ETag names the deleting revision
        ApiReply r{http::status::no_content, "", "", {}};
        r.headers.emplace_back(http::field::etag, etag_of(next));
        return r;
    }
    return reply_for(http::status::ok, next);
}

}  // namespace tessera::server
