#pragma once
// The deterioration atlas over HTTP (Web Annotation Protocol style): one container of annotations
// per tileset, single annotations with ETag / If-Match, revisions and restore, statistics,
// campaign comparison, export and the vocabulary. Bearer tokens gate every write.
#include "tessera/server/annotation_store.hpp"
#include "tessera/server/atlas_reports.hpp"
#include "tessera/server/options.hpp"
#include "tessera/server/surface_measure.hpp"
#include "tessera/server/tile_index.hpp"
#include "tessera/server/vocabulary.hpp"

#include <boost/beast/http.hpp>
#include <nlohmann/json.hpp>

#include <chrono>
#include <condition_variable>
#include <deque>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <stdexcept>
#include <string>
#include <thread>
#include <utility>
#include <vector>

namespace tessera::server {

struct ApiReply {
    boost::beast::http::status status = boost::beast::http::status::ok;
    std::string body;
    std::string content_type = "application/json";
    std::vector<std::pair<boost::beast::http::field, std::string>> headers;
};

// Any client or store error the HTTP layer turns into a JSON error reply: {"error", "status"} and
// the members of `details` (a 403's requiredRole and role).
struct ApiError : std::runtime_error {
    ApiError(boost::beast::http::status status, const std::string& message, nlohmann::json details = nlohmann::json::object())
        : std::runtime_error(message), status(status), details(std::move(details)) {}
    boost::beast::http::status status;
    nlohmann::json details;
};

class AnnotationApi {
public:
    // Throws std::runtime_error when a vocabulary extension cannot be read.
    AnnotationApi(const ServerOptions& options, AnnotationStore& store, std::filesystem::path tilesets_root);
    ~AnnotationApi();
    AnnotationApi(const AnnotationApi&) = delete;
    AnnotationApi& operator=(const AnnotationApi&) = delete;

    // The Allow value of an annotation route, or nullptr if `segments` (decoded /api/... path) is none.
    static const char* allow(const std::vector<std::string>& segments);

    // The user of a known bearer token in an Authorization value; nullopt for any other value.
    std::optional<std::string> user_of(std::string_view authorization) const;

    // Handles a request whose route allow() knows and whose method it allows. Throws ApiError.
    ApiReply handle(const boost::beast::http::request<boost::beast::http::string_body>& req,
                    const std::vector<std::string>& segments, std::string_view query);

private:
    enum class Route { me, vocabulary, annotations, statistics, compare, export_, distance, recompute, purge, annotation, revisions, restore };
    struct RouteEntry {
        std::size_t segments;      // of the decoded path, "api" included
        const char* first;         // segment 1
        const char* last;          // segment 3 of four-segment routes
        const char* allow;
        Route route;
    };
    static const RouteEntry* find_route(const std::vector<std::string>& segments);

    struct Caller {
        std::string user;
        Role role = Role::none;  // none: no token
    };
    const ApiToken* token_of(std::string_view authorization) const;
    Caller authenticate(const boost::beast::http::request<boost::beast::http::string_body>& req) const;
    // Throws 401 without a token, 403 (naming the role needed and the caller's) below `needed`.
    void require(const Caller& caller, Role needed, const std::string& action) const;
    ApiReply dispatch(const boost::beast::http::request<boost::beast::http::string_body>& req,
                      const std::vector<std::string>& segments, std::string_view query);
    void require_tileset(const std::string& name) const;
    // The filters of a listing, statistics or export from its query (400 for a bad one), and the
    // same filters as query text for the links of the reply.
    struct Filters {
        AnnotationFilter filter;
        std::string query;
    };
    Filters parse_filters(const std::string& tileset, const std::map<std::string, std::string>& query) const;
    struct OnSurface {
        std::optional<SurfaceMeasurement> measurement;  // nullopt: no surface under the geometry
        std::size_t tiles = 0;
        std::string tileset_version;  // TileIndex::version when measured ("" without a readable tileset)
        bool no_mesh = false;         // the tileset has no glb/glTF tile: nothing to measure on
        std::string unavailable;      // why the surface could not be loaded, if it could not
        // With check_vertices: the geometry's vertex farthest from the surface, and the margin
        // around its box within which the surface was looked for (a farther distance is a bound).
        std::optional<FarthestVertex> farthest;
        double searched = 0;
    };
    OnSurface on_surface(const std::string& tileset, const Geometry& g, bool check_vertices = false) const;
    // Replaces the vertex measures by ones on the leaf tiles' surface and records the tileset
    // version it looked at. Geometry off the surface is refused (400) when `refuse_off_surface`,
    // else, like a surface that cannot be loaded, recorded as "unmeasured" with the reason: a
    // measurement is never silently the flat one. A tileset without mesh tiles keeps the vertex
    // measures, saying why.
    void measure(AnnotationRecord& rec, bool refuse_off_surface) const;
    // The record of a new version from a client document: validated, measured, server fields
    // kept. Geometry that differs from the current one is refused off the surface unless
    // `restoring` (an earlier revision comes back as it was, measured or not).
    AnnotationRecord rebuild(const nlohmann::json& doc, const AnnotationRecord& current, bool restoring = false) const;
    // "" when the tileset cannot be read.
    std::string tileset_version(const std::string& tileset) const;
    // Measures again, in place, the records measured on another version of their tileset (all of
    // them with `force`); each is a revision with action "recompute" by "system". Returns the count.
    std::size_t refresh(std::vector<AnnotationRecord>& records, bool force = false);
    // Reads never measure: the annotations measured on another version of their tileset are
    // queued for one background thread, which measures them again (refresh) one at a time, each
    // within --work-timeout. Until then a read shows the stored measurement and its version.
    void remeasure_stale(const std::vector<AnnotationRecord>& records);
    void remeasure_later(const std::string& id, const std::string& version);
    void remeasure_loop();

    // The tileset's tiles and version, re-read when tileset.json changes or the entry is 2 s old.
    std::shared_ptr<const TileIndex> tile_index(const std::string& tileset) const;
    // The configured zones of the tileset, else its top-level tiles.
    std::vector<Zone> zones_of(const std::string& tileset) const;

    Vocabulary vocabulary_;
    std::vector<ApiToken> tokens_;
    bool public_read_ = true;
    std::string public_url_;
    std::filesystem::path tilesets_root_;
    AnnotationStore* store_;
    std::map<std::string, std::vector<Zone>> zones_;
    struct CachedIndex {
        std::string stat_key;
        std::chrono::steady_clock::time_point read_at;
        std::shared_ptr<const TileIndex> index;
    };
    mutable std::mutex tile_mutex_;
    mutable std::map<std::string, CachedIndex> tile_indexes_;
    std::chrono::steady_clock::duration work_timeout_;
    std::mutex remeasure_mutex_;
    std::condition_variable remeasure_cv_;
    std::deque<std::string> remeasure_queue_;
    std::set<std::string> queued_, unmeasurable_;  // ids queued; "id@version" that failed on that version
    bool stopping_ = false;
    std::thread remeasurer_;  // started with the first annotation queued
};

}  // namespace tessera::server
