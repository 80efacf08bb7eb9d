#include "tessera/server/atlas_reports.hpp"

#include <cmath>
#include <algorithm>
#include <functional>
#include <map>
#include <set>
#include <stdexcept>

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

// A text cell that a spreadsheet would run as a formula (=, +, -, @, or a tab or carriage return
// before one) starts with a quote, as OWASP advises against CSV injection; numeric cells pass as
// they are, so that negative numbers stay numbers.
std::string csv_field(const std::string& text, bool numeric = false) {
    const bool formula = !numeric && !text.empty() && std::string_view("=+-@\t\r").find(text.front()) != std::string_view::npos;
    const std::string s = formula ? "'" + text : text;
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

std::vector<Zone> parse_zones(const json& list, const std::string& where) {
    if (!list.is_array()) throw std::runtime_error(where + ": expected an array of zones");
    std::vector<Zone> out;
    auto point = [](const json& p, std::size_t n) {
        if (!p.is_array() || p.size() != n) return false;
        for (const auto& v : p)
            if (!v.is_number() || !std::isfinite(v.get<double>())) return false;
        return true;
    };
    for (std::size_t i = 0; i < list.size(); ++i) {
        const auto& z = list[i];
        const std::string at = where + ", zone " + std::to_string(i + 1);
        if (!z.is_object() || !z.contains("name") || !z["name"].is_string() || z["name"].get<std::string>().empty())
            throw std::runtime_error(at + ": \"name\" must be a non-empty string");
        const auto name = z["name"].get<std::string>();
        const std::string zat = where + ", zone \"" + name + "\"";
        for (const auto& other : out)
            if (other.name == name) throw std::runtime_error(zat + ": a second zone of that name");
        if (z.contains("box") == z.contains("prism")) throw std::runtime_error(zat + ": give either \"box\" or \"prism\"");
        if (z.contains("box")) {
            const auto& b = z["box"];
            if (!b.is_object() || !b.contains("min") || !b.contains("max") || !point(b["min"], 3) || !point(b["max"], 3))
                throw std::runtime_error(zat + ": \"box\" must be {\"min\": [x, y, z], \"max\": [x, y, z]}");
            Box3 box{{b["min"][0].get<double>(), b["min"][1].get<double>(), b["min"][2].get<double>()},
                     {b["max"][0].get<double>(), b["max"][1].get<double>(), b["max"][2].get<double>()}};
            for (int k = 0; k < 3; ++k)
                if (box.min[k] > box.max[k]) throw std::runtime_error(zat + ": box min must be <= max on every axis");
            out.push_back({name, box_region(box)});
            continue;
        }
        const auto& p = z["prism"];
        if (!p.is_object() || !p.contains("polygon") || !p["polygon"].is_array() || !p.contains("z") || !point(p["z"], 2))
            throw std::runtime_error(zat + ": \"prism\" must be {\"polygon\": [[x, y], ...], \"z\": [zmin, zmax]}");
        std::vector<std::array<double, 2>> footprint;
        for (const auto& v : p["polygon"]) {
            if (!point(v, 2)) throw std::runtime_error(zat + ": prism polygon points must be [x, y]");
            footprint.push_back({v[0].get<double>(), v[1].get<double>()});
        }
        try {
            out.push_back({name, prism_region(std::move(footprint), p["z"][0].get<double>(), p["z"][1].get<double>())});
        } catch (const GeometryError& e) {
            throw std::runtime_error(zat + ": " + e.what());
        }
    }
    return out;
}

json atlas_statistics(const std::vector<AnnotationRecord>& records, const Vocabulary& vocabulary, const std::vector<Zone>& zones) {
    Tally total, unzoned;
    std::vector<Tally> by_zone(zones.size());
    std::map<std::string, Tally> by_concept, by_family, by_campaign;
    std::map<int, Tally> by_severity;
    for (const auto& r : records) {
        total.add(r);
        by_concept[r.concept_id].add(r);
        by_family[r.family].add(r);
        by_campaign[r.campaign].add(r);
        by_severity[r.severity].add(r);
        if (zones.empty()) continue;
        const auto g = stored_geometry(r.json);
        bool in_any = false;
        for (std::size_t z = 0; z < zones.size(); ++z)
            if (intersects(zones[z].region, g)) {
                by_zone[z].add(r);
                in_any = true;
            }
        if (!in_any) unzoned.add(r);
    }
    json zone_rows = json::array();
    for (std::size_t z = 0; z < zones.size(); ++z) {
        json row = by_zone[z].to_json();
        row["zone"] = zones[z].name;
        zone_rows.push_back(std::move(row));
    }
    if (unzoned.count) {
        json row = unzoned.to_json();
        row["zone"] = nullptr;
        zone_rows.push_back(std::move(row));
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
            {"bySeverity", group(by_severity, "severity", false)},
            {"byZone", std::move(zone_rows)}};
}

double box_overlap(const Box3& a, const Box3& b) {
    double common = 1, va = 1, vb = 1;
    for (int k = 0; k < 3; ++k) {
        const double alo = a.min[k] - kOverlapMargin, ahi = a.max[k] + kOverlapMargin;
        const double blo = b.min[k] - kOverlapMargin, bhi = b.max[k] + kOverlapMargin;
        common *= std::max(0.0, std::min(ahi, bhi) - std::max(alo, blo));
        va *= ahi - alo;
        vb *= bhi - blo;
    }
    return common / std::min(va, vb);
}

json compare_campaigns(const std::vector<AnnotationRecord>& from, const std::vector<AnnotationRecord>& to,
                       const std::string& base) {
    std::map<std::string, std::size_t> earlier;
    for (std::size_t i = 0; i < from.size(); ++i) earlier[from[i].id] = i;
    auto url = [&](const std::string& id) { return base + "/api/annotations/" + id; };
    // Pairs: continues links first, then the best overlaps among what is left.
    std::vector<std::ptrdiff_t> match(to.size(), -1);  // index into `from`
    std::vector<double> ratio(to.size(), 0);
    std::vector<bool> taken(from.size(), false), linked(to.size(), false);
    for (std::size_t j = 0; j < to.size(); ++j) {
        const auto it = to[j].continues.empty() ? earlier.end() : earlier.find(to[j].continues);
        if (it == earlier.end() || taken[it->second]) continue;
        match[j] = static_cast<std::ptrdiff_t>(it->second);
        taken[it->second] = true;
        linked[j] = true;
    }
    struct Candidate {
        double ratio;
        std::size_t to, from;
    };
    std::vector<Candidate> candidates;
    for (std::size_t j = 0; j < to.size(); ++j) {
        if (match[j] >= 0 || !to[j].continues.empty()) continue;  // a link elsewhere is the surveyor's word
        for (std::size_t i = 0; i < from.size(); ++i) {
            if (taken[i] || from[i].family != to[j].family) continue;
            const double r = box_overlap(from[i].box, to[j].box);
            if (r >= kOverlapThreshold) candidates.push_back({r, j, i});
        }
    }
    std::stable_sort(candidates.begin(), candidates.end(), [](const Candidate& a, const Candidate& b) { return a.ratio > b.ratio; });
    for (const auto& c : candidates) {
        if (match[c.to] >= 0 || taken[c.from]) continue;
        match[c.to] = static_cast<std::ptrdiff_t>(c.from);
        ratio[c.to] = c.ratio;
        taken[c.from] = true;
    }

    json added = json::array(), continued = json::array(), resolved = json::array();
    std::map<std::string, std::size_t> counts{{"new", 0}, {"continued", 0}, {"grown", 0}, {"shrunk", 0},
                                              {"unchanged", 0}, {"resolved", 0}, {"byContinues", 0}, {"byOverlap", 0}};
    double area_change = 0, length_change = 0;  // over matched pairs
    double net_area = 0, net_length = 0;         // also new (+) and resolved (-)
    for (std::size_t j = 0; j < to.size(); ++j) {
        const auto& r = to[j];
        if (match[j] < 0) {
            added.push_back({{"id", url(r.id)}, {"concept", r.concept_id}, {"area", r.area}, {"length", r.length}});
            ++counts["new"];
            net_area += r.area;
            net_length += r.length;
            continue;
        }
        const auto& old = from[static_cast<std::size_t>(match[j])];
        const bool by_area = old.area > 0 || r.area > 0;
        const double before = by_area ? old.area : old.length, after = by_area ? r.area : r.length;
        std::string change = "unchanged";
        if (after > before * 1.01 + 1e-12) change = "grown";
        else if (after < before * 0.99 - 1e-12) change = "shrunk";
        ++counts["continued"];
        ++counts[change];
        ++counts[linked[j] ? "byContinues" : "byOverlap"];
        area_change += r.area - old.area;
        length_change += r.length - old.length;
        json pair{{"from", url(old.id)}, {"to", url(r.id)}, {"concept", r.concept_id}, {"fromConcept", old.concept_id},
                  {"change", change}, {"matchedBy", linked[j] ? "continues" : "overlap"},
                  {"areaBefore", old.area}, {"areaAfter", r.area}, {"areaChange", r.area - old.area},
                  {"lengthBefore", old.length}, {"lengthAfter", r.length}, {"lengthChange", r.length - old.length}};
        if (!linked[j]) pair["overlap"] = ratio[j];
        continued.push_back(std::move(pair));
    }
    for (std::size_t i = 0; i < from.size(); ++i)
        if (!taken[i]) {
            const auto& r = from[i];
            resolved.push_back({{"id", url(r.id)}, {"concept", r.concept_id}, {"area", r.area}, {"length", r.length}});
            ++counts["resolved"];
            net_area -= r.area;
            net_length -= r.length;
        }
    return {{"counts", counts},
            {"areaChange", area_change},
            {"lengthChange", length_change},
            {"netAreaChange", net_area + area_change},
            {"netLengthChange", net_length + length_change},
            {"overlap", {{"margin", kOverlapMargin}, {"threshold", kOverlapThreshold}, {"sameFamily", true}}},
            {"new", added},
            {"continued", continued},
            {"resolved", resolved}};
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
        // Columns 6, 10 and 11 are severity, length_m and area_m2.
        for (std::size_t i = 0; i < row.size(); ++i) out += (i ? "," : "") + csv_field(row[i], i == 6 || i == 10 || i == 11);
        out += "\r\n";
    }
    return out;
}

}  // namespace tessera::server
