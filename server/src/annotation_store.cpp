#include "tessera/server/annotation_store.hpp"
#ifdef TESSERA_WITH_POSTGRESQL
#include "tessera/server/pg_annotation_store.hpp"
#endif

#include <algorithm>
#include <stdexcept>

namespace tessera::server {
std::vector<StoredAnnotation> AnnotationStore::find_listing(const AnnotationFilter& filter, std::size_t offset,
                                                            std::size_t limit, std::size_t* total) {
    std::vector<StoredAnnotation> out;
    for (const auto& r : find(filter, offset, limit, total)) {
        const bool point = r.json.at("target").at("selector").value("type", "") == "PointSelector";
        const auto measurement = r.json.value("measurement", nlohmann::json::object());
        out.push_back({r.id, r.tileset, r.continues, r.revision, point, measurement.value("tilesetVersion", ""), stored_listing(r)});
    }
    return out;
}

std::vector<std::string> AnnotationStore::purge(const std::string&, const std::string&, const std::string&, const std::string&) {
    throw std::runtime_error("this annotation store cannot purge deleted annotations");
}

bool is_postgresql_uri(const std::string& database) {
    return database.starts_with("postgresql://") || database.starts_with("postgres://");
}

std::unique_ptr<AnnotationStore> open_annotation_store(const std::string& database) {
    if (!is_postgresql_uri(database)) return open_sqlite_annotation_store(database);
#ifdef TESSERA_WITH_POSTGRESQL
    return make_pg_annotation_store(database);
#else
    throw std::runtime_error("--db " + database.substr(0, database.find(':')) +
                             "://…: this tessera-serve was built without PostgreSQL support (install libpq-dev and configure again)");
#endif
}

std::optional<Box3> index_box(const AnnotationFilter& f, bool& empty) {
    std::optional<Box3> box = f.bbox;
    for (const auto& region : f.within) {
        const auto b = bounds(region);
        if (!box) box = b;
        else
            for (int k = 0; k < 3; ++k) {
                box->min[k] = std::max(box->min[k], b.min[k]);
                box->max[k] = std::min(box->max[k], b.max[k]);
            }
    }
    empty = box && (box->min[0] > box->max[0] || box->min[1] > box->max[1] || box->min[2] > box->max[2]);
    return box;
}

bool meets_regions(const AnnotationFilter& f, const AnnotationRecord& r) {
    if (f.within.empty()) return true;
    const auto g = stored_geometry(r.json);
    return std::all_of(f.within.begin(), f.within.end(), [&](const Region& region) { return intersects(region, g); });
}

}  // namespace tessera::server
