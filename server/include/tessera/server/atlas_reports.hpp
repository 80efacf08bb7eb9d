#pragma once
// Plain functions from annotation records to the atlas's reports: statistics per concept, family,
// campaign and severity; the change between two campaigns; and the export formats.
#include "tessera/server/annotation.hpp"
#include "tessera/server/vocabulary.hpp"

#include <nlohmann/json.hpp>

#include <string>
#include <vector>

namespace tessera::server {

// A named part of a site that statistics count by (a niche, a wall, a cave).
struct Zone {
    std::string name;
    Region region;
};

// Zones of one tileset from config: [{"name": ..., "box": {"min": [x,y,z], "max": [x,y,z]}} or
// {"name": ..., "prism": {"polygon": [[x,y], ...], "z": [zmin, zmax]}}, ...] in the tileset's local
// frame. Throws std::runtime_error naming `where`, the zone and the field.
std::vector<Zone> parse_zones(const nlohmann::json& list, const std::string& where);

// Counts, areas and lengths by concept, family, campaign, severity and zone. An annotation counts
// in every zone its geometry meets (zones may overlap), and in the row {"zone": null} if in none.
nlohmann::json atlas_statistics(const std::vector<AnnotationRecord>& records, const Vocabulary& vocabulary,
                                const std::vector<Zone>& zones = {});

// A `to` annotation is matched to a `from` one through its `continues` link or, without one, by
// geometric overlap: same family, and their bounding boxes — each grown by kOverlapMargin on every
// side so that flat and thin ones have volume — share at least kOverlapThreshold of the smaller
// box's volume (the best such pair first, each annotation matched once). Matched pairs are
// continued (grown / shrunk / unchanged by area, or by length for lines, 1 % tolerance), with
// "matchedBy" "continues" or "overlap"; unmatched `to` ones are new, unmatched `from` ones resolved.
constexpr double kOverlapMargin = 0.02;    // m
constexpr double kOverlapThreshold = 0.5;
// The share of the smaller grown box that the two grown boxes have in common (0 to 1).
double box_overlap(const Box3& a, const Box3& b);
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
