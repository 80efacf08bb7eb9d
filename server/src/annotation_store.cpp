#include "tessera/server/annotation_store.hpp"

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

}  // namespace tessera::server
