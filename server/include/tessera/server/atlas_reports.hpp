#pragma once
// Plain functions from annotation records to the atlas's reports: statistics per concept, family,
// campaign and severity; the change between two campaigns; and the export formats.
#include "tessera/server/annotation.hpp"
#include "tessera/server/vocabulary.hpp"

#include <nlohmann/json.hpp>

#include <string>
#include <vector>

namespace tessera::server {

nlohmann::json atlas_statistics(const std::vector<AnnotationRecord>& records, const Vocabulary& vocabulary);

// `to` annotations that continue a `from` one are continued (grown / shrunk / unchanged by area,
// or by length for lines, 1 % tolerance); other `to` ones are new; `from` ones nobody continues are resolved.
nlohmann::json compare_campaigns(const std::vector<AnnotationRecord>& from, const std::vector<AnnotationRecord>& to,
                                 const std::string& base);

// JSON-FG FeatureCollection in the tileset's local metric frame: `place` holds the 3D geometry,
// `geometry` is null (RFC 7946 coordinates are WGS 84 only).
nlohmann::json export_features(const std::vector<AnnotationRecord>& records, const Vocabulary& vocabulary,
                               const std::string& base);
// RFC 4180 CSV, one row per annotation, header first.
std::string export_csv(const std::vector<AnnotationRecord>& records, const Vocabulary& vocabulary);

}  // namespace tessera::server
