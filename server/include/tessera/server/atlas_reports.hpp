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

// GeoJSON FeatureCollection. `place` (JSON-FG) always holds the 3D geometry in the tileset's local
// metric frame; `geometry` holds RFC 7946 lon/lat/height (WGS 84) when the tileset is georeferenced
// (a root transform to ECEF, column-major 4x4, given as `root_transform`), and is null otherwise.
nlohmann::json export_features(const std::vector<AnnotationRecord>& records, const Vocabulary& vocabulary,
                               const std::string& base, const nlohmann::json& root_transform = nullptr);

// WGS 84 longitude, latitude (degrees) and ellipsoidal height (m) of an ECEF point.
Point3 ecef_to_geodetic(const Point3& ecef);
// RFC 4180 CSV, one row per annotation, header first.
std::string export_csv(const std::vector<AnnotationRecord>& records, const Vocabulary& vocabulary);

}  // namespace tessera::server
