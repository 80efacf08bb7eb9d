#include "tessera/server/atlas_reports.hpp"

#include <cmath>
#include <functional>
#include <map>
#include <set>

namespace tessera::server {
namespace {

using nlohmann::json;

struct Tally {
    std::size_t count = 0;
    double area = 0, length = 0;
    void add(const AnnotationRecord& r) {
        ++count;
        area += r.area;
        length += r.length;
    }
    json to_json() const { return {{"count", count}, {"area", area}, {"length", length}}; }
};

json label_of(const Vocabulary& v, const std::string& id) {
    const auto* c = v.find(id);
    return c ? c->pref_label : json(nullptr);
}

json body_field(const AnnotationRecord& r, const char* purpose, const char* key) {
    for (const auto& b : r.json.value("body", json::array()))
        if (b.value("purpose", "") == purpose && b.contains(key)) return b[key];
    return nullptr;
}

json place_of(const AnnotationRecord& r) {
    const auto& sel = r.json["target"]["selector"];
    if (sel["type"] == "PointSelector") return {{"type", "Point"}, {"coordinates", {sel["x"], sel["y"], sel["z"]}}};
    const auto g = parse_wkt(sel["value"].get<std::string>());
    auto coords = [](const std::vector<Point3>& pts) {
        json a = json::array();
        for (const auto& p : pts) a.push_back({p[0], p[1], p[2]});
        return a;
    };
    if (g.kind == Geometry::Kind::line) return {{"type", "LineString"}, {"coordinates", coords(g.parts[0])}};
    json rings = json::array();
    for (const auto& ring : g.parts) rings.push_back(coords(ring));
    return {{"type", "Polygon"}, {"coordinates", rings}};
}

json map_coordinates(const json& g, const std::function<json(const json&)>& f) {
    json out = g;
    if (g["type"] == "Point") out["coordinates"] = f(g["coordinates"]);
    else if (g["type"] == "LineString") {
        for (auto& c : out["coordinates"]) c = f(c);
    } else {
        for (auto& ring : out["coordinates"])
            for (auto& c : ring) c = f(c);
    }
    return out;
}

std::string csv_field(const std::string& s) {
    if (s.find_first_of(",\"\r\n") == std::string::npos) return s;
    std::string out = "\"";
    for (char c : s) {
        if (c == '"') out += '"';
        out += c;
    }
    return out + "\"";
}

std::string number_text(double v) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.6f", v);
    return buf;
}

}  // namespace

json atlas_statistics(const std::vector<AnnotationRecord>& records, const Vocabulary& vocabulary) {
    Tally total;
    std::map<std::string, Tally> by_concept, by_family, by_campaign;
    std::map<int, Tally> by_severity;
    for (const auto& r : records) {
        total.add(r);
        by_concept[r.concept_id].add(r);
        by_family[r.family].add(r);
        by_campaign[r.campaign].add(r);
        by_severity[r.severity].add(r);
    }
    auto group = [&](const auto& map, const char* key, bool labels) {
        json out = json::array();
        for (const auto& [k, t] : map) {
            json row = t.to_json();
            if constexpr (std::is_same_v<std::decay_t<decltype(k)>, int>) {
                row[key] = k == 0 ? json(nullptr) : json(k);
            } else {
                row[key] = k.empty() ? json(nullptr) : json(k);
                if (labels) row["prefLabel"] = label_of(vocabulary, k);
            }
            out.push_back(std::move(row));
        }
        return out;
    };
    return {{"total", total.to_json()},
            {"units", {{"area", "m2"}, {"length", "m"}}},
            {"method", "vertices"},
            {"byConcept", group(by_concept, "concept", true)},
            {"byFamily", group(by_family, "family", true)},
            {"byCampaign", group(by_campaign, "campaign", false)},
            {"bySeverity", group(by_severity, "severity", false)}};
}

json compare_campaigns(const std::vector<AnnotationRecord>& from, const std::vector<AnnotationRecord>& to,
                       const std::string& base) {
    std::map<std::string, const AnnotationRecord*> earlier;
    for (const auto& r : from) earlier[r.id] = &r;
    auto url = [&](const std::string& id) { return base + "/api/annotations/" + id; };
    json added = json::array(), continued = json::array(), resolved = json::array();
    std::map<std::string, std::size_t> counts{{"new", 0}, {"continued", 0}, {"grown", 0}, {"shrunk", 0},
                                              {"unchanged", 0}, {"resolved", 0}};
    std::set<std::string> followed;
    double area_change = 0, length_change = 0;
    for (const auto& r : to) {
        auto it = r.continues.empty() ? earlier.end() : earlier.find(r.continues);
        if (it == earlier.end()) {
            added.push_back({{"id", url(r.id)}, {"concept", r.concept_id}, {"area", r.area}, {"length", r.length}});
            ++counts["new"];
            continue;
        }
        const auto& old = *it->second;
        followed.insert(old.id);
        const bool by_area = old.area > 0 || r.area > 0;
        const double before = by_area ? old.area : old.length, after = by_area ? r.area : r.length;
        std::string change = "unchanged";
        if (after > before * 1.01 + 1e-12) change = "grown";
        else if (after < before * 0.99 - 1e-12) change = "shrunk";
        ++counts["continued"];
        ++counts[change];
        area_change += r.area - old.area;
        length_change += r.length - old.length;
        continued.push_back({{"from", url(old.id)}, {"to", url(r.id)}, {"concept", r.concept_id}, {"change", change},
                             {"areaChange", r.area - old.area}, {"lengthChange", r.length - old.length}});
    }
    for (const auto& r : from)
        if (!followed.count(r.id)) {
            resolved.push_back({{"id", url(r.id)}, {"concept", r.concept_id}, {"area", r.area}, {"length", r.length}});
            ++counts["resolved"];
        }
    return {{"counts", counts},       {"areaChange", area_change}, {"lengthChange", length_change},
            {"new", added},           {"continued", continued},    {"resolved", resolved}};
}

Point3 ecef_to_geodetic(const Point3& ecef) {
    constexpr double a = 6378137.0, f = 1 / 298.257223563, e2 = f * (2 - f);
    const double x = ecef[0], y = ecef[1], z = ecef[2];
    const double p = std::hypot(x, y);
    const double lon = std::atan2(y, x);
    double lat = std::atan2(z, p * (1 - e2)), h = 0;
    for (int i = 0; i < 6; ++i) {
        const double n = a / std::sqrt(1 - e2 * std::sin(lat) * std::sin(lat));
        h = p / std::cos(lat) - n;
        lat = std::atan2(z, p * (1 - e2 * n / (n + h)));
    }
    constexpr double deg = 180.0 / 3.14159265358979323846;
    return {lon * deg, lat * deg, h};
}

json export_features(const std::vector<AnnotationRecord>& records, const Vocabulary& vocabulary, const std::string& base,
                     const json& root_transform) {
    const bool georeferenced = root_transform.is_array() && root_transform.size() == 16;
    auto to_wgs84 = [&](const json& c) {
        const double l[3] = {c[0].get<double>(), c[1].get<double>(), c[2].get<double>()};
        Point3 e{};
        for (int row = 0; row < 3; ++row)  // column-major: element (row, col) at col * 4 + row
            e[row] = root_transform[static_cast<std::size_t>(12 + row)].get<double>() +
                     root_transform[static_cast<std::size_t>(row)].get<double>() * l[0] +
                     root_transform[static_cast<std::size_t>(4 + row)].get<double>() * l[1] +
                     root_transform[static_cast<std::size_t>(8 + row)].get<double>() * l[2];
        const auto g = ecef_to_geodetic(e);
        return json::array({g[0], g[1], g[2]});
    };
    json features = json::array();
    for (const auto& r : records) {
        const auto place = place_of(r);
        features.push_back(
            {{"type", "Feature"},
             {"id", base + "/api/annotations/" + r.id},
             {"geometry", georeferenced ? map_coordinates(place, to_wgs84) : json(nullptr)},
             {"place", place},
             {"properties",
              {{"concept", r.concept_id}, {"prefLabel", label_of(vocabulary, r.concept_id)}, {"family", r.family.empty() ? json(nullptr) : json(r.family)},
               {"campaign", r.campaign}, {"severity", r.severity ? json(r.severity) : json(nullptr)},
               {"activity", body_field(r, "assessing", "activity")}, {"layer", body_field(r, "assessing", "layer")},
               {"area", r.area}, {"length", r.length}, {"creator", r.creator}, {"created", r.created},
               {"modified", r.modified}, {"continues", r.continues.empty() ? json(nullptr) : json(base + "/api/annotations/" + r.continues)}}}});
    }
    json out{{"type", "FeatureCollection"},
             {"conformsTo", {"http://www.opengis.net/spec/json-fg-1/0.2/conf/core"}},
             {"coordRefSys", "tileset local metric frame (x y z in metres, before the root transform)"},
             {"features", features}};
    if (georeferenced) out["geometryCrs"] = "http://www.opengis.net/def/crs/OGC/0/CRS84h";
    return out;
}

std::string export_csv(const std::vector<AnnotationRecord>& records, const Vocabulary& vocabulary) {
    std::string out = "id,campaign,concept,label_en,label_zh,family,severity,activity,layer,geometry,length_m,area_m2,"
                      "creator,created,modified,continues,description,wkt\r\n";
    for (const auto& r : records) {
        const auto label = label_of(vocabulary, r.concept_id);
        auto text = [](const json& v) { return v.is_string() ? v.get<std::string>() : v.is_null() ? std::string() : v.dump(); };
        std::string description;
        for (const auto& b : r.json.value("body", json::array()))
            if (b.value("purpose", "") == "describing")
                description += (description.empty() ? "" : " | ") + b.value("language", "") + ": " + b.value("value", "");
        const auto& sel = r.json["target"]["selector"];
        std::string wkt = sel["type"] == "WktSelector" ? sel["value"].get<std::string>()
                                                        : "POINT Z (" + number_text(sel["x"].get<double>()) + " " +
                                                              number_text(sel["y"].get<double>()) + " " +
                                                              number_text(sel["z"].get<double>()) + ")";
        const std::vector<std::string> row{
            r.id, r.campaign, r.concept_id, text(label.is_object() ? label.value("en", json()) : json()),
            text(label.is_object() ? label.value("zh", json()) : json()), r.family,
            r.severity ? std::to_string(r.severity) : "", text(body_field(r, "assessing", "activity")),
            text(body_field(r, "assessing", "layer")), place_of(r)["type"].get<std::string>(), number_text(r.length),
            number_text(r.area), r.creator, r.created, r.modified, r.continues, description, wkt};
        for (std::size_t i = 0; i < row.size(); ++i) out += (i ? "," : "") + csv_field(row[i]);
        out += "\r\n";
    }
    return out;
}

}  // namespace tessera::server
