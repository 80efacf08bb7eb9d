#include "tessera/server/annotation.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>

namespace tessera::server {
namespace {

using nlohmann::json;

const json& member(const json& obj, const char* key, const std::string& path) {
    if (!obj.contains(key)) throw ValidationError(path + "." + key, "is required");
    return obj[key];
}

std::string string_member(const json& obj, const char* key, const std::string& path, bool required = true) {
    if (!obj.contains(key)) {
        if (required) throw ValidationError(path + "." + key, "is required");
        return {};
    }
    const auto& v = obj[key];
    if (!v.is_string() || v.get<std::string>().empty())
        throw ValidationError(path + "." + key, "must be a non-empty string");
    return v.get<std::string>();
}

double coordinate(const json& sel, const char* key, const std::string& path) {
    const auto& v = member(sel, key, path);
    if (!v.is_number()) throw ValidationError(path + "." + key, "must be a number");
    const double d = v.get<double>();
    if (!std::isfinite(d) || std::abs(d) > kMaxCoordinate) throw ValidationError(path + "." + key, "must be a finite number within +-1e9");
    return d;
}

std::string lower(std::string s) {
    for (auto& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    return s;
}

// BCP 47 in its common shape: letters, digits and hyphens, starting with 2-3 letters.
bool plausible_language_tag(const std::string& s) {
    if (s.size() < 2 || s.size() > 35) return false;
    std::size_t letters = 0;
    while (letters < s.size() && std::isalpha(static_cast<unsigned char>(s[letters]))) ++letters;
    if (letters < 2 || letters > 3) return false;
    return std::all_of(s.begin(), s.end(), [](char c) { return std::isalnum(static_cast<unsigned char>(c)) || c == '-'; });
}

void read_target(const json& in, AnnotationRecord& rec, json& out) {
    const std::string path = "target";
    const auto& target = member(in, "target", "annotation");
    if (!target.is_object()) throw ValidationError(path, "must be an object with source, selector and state");
    out = target;
    out["type"] = "SpecificResource";
    if (target.contains("source") && !target["source"].is_string())
        throw ValidationError(path + ".source", "must be a string (the tileset URL)");
    out["source"] = "/tilesets/" + rec.tileset + "/tileset.json";

    const auto& sel = member(target, "selector", path);
    const std::string sp = path + ".selector";
    if (!sel.is_object()) throw ValidationError(sp, "must be an object");
    const auto type = string_member(sel, "type", sp);
    if (type == "PointSelector") {
        const Point3 p{coordinate(sel, "x", sp), coordinate(sel, "y", sp), coordinate(sel, "z", sp)};
        rec.geometry = Geometry{Geometry::Kind::point, {{p}}};
        out["selector"] = {{"type", "PointSelector"}, {"x", p[0]}, {"y", p[1]}, {"z", p[2]}};
    } else if (type == "WktSelector") {
        const auto value = string_member(sel, "value", sp);
        try {
            rec.geometry = parse_wkt(value);
            check_polygon(rec.geometry);
        } catch (const GeometryError& e) {
            throw ValidationError(sp + ".value", e.what());
        }
        if (rec.geometry.kind == Geometry::Kind::point)
            throw ValidationError(sp + ".value", "use a PointSelector for points; WKT takes LINESTRING Z or POLYGON Z");
        out["selector"] = {{"type", "WktSelector"}, {"value", to_wkt(rec.geometry)}};
    } else {
        throw ValidationError(sp + ".type", "must be \"PointSelector\" or \"WktSelector\", not \"" + type + "\"");
    }

    const auto& state = member(target, "state", path);
    const std::string st = path + ".state";
    if (!state.is_object()) throw ValidationError(st, "must be a TimeState object with a campaign");
    if (string_member(state, "type", st) != "TimeState") throw ValidationError(st + ".type", "must be \"TimeState\"");
    rec.campaign = string_member(state, "campaign", st);
    string_member(state, "sourceDate", st, false);  // optional, but a string when given
}

}  // namespace

const json& annotation_context() {
    static const json context = json::array(
        {"http://www.w3.org/ns/anno.jsonld",
         {{"tessera", "https://w3id.org/tessera/ns#"},
          {"PointSelector", "tessera:PointSelector"},
          {"WktSelector", "tessera:WktSelector"},
          {"Assessment", "tessera:Assessment"},
          {"x", "tessera:x"}, {"y", "tessera:y"}, {"z", "tessera:z"},
          {"severity", "tessera:severity"},
          {"activity", "tessera:activity"},
          {"layer", "tessera:layer"},
          {"campaign", "tessera:campaign"},
          {"measurement", "tessera:measurement"},
          {"continues", {{"@id", "tessera:continues"}, {"@type", "@id"}}}}});
    return context;
}

void read_annotation(const json& in, const Vocabulary& vocabulary, AnnotationRecord& rec) {
    if (!in.is_object()) throw ValidationError("annotation", "must be a JSON object");
    if (in.contains("type") && in["type"] != "Annotation") throw ValidationError("type", "must be \"Annotation\"");
    if (in.contains("motivation") && in["motivation"] != "assessing")
        throw ValidationError("motivation", "must be \"assessing\"");

    json out = in;
    for (const char* managed : {"id", "creator", "created", "modified", "measurement", "generator", "@context", "revision", "deleted"})
        out.erase(managed);
    out["type"] = "Annotation";
    out["motivation"] = "assessing";

    // Bodies: exactly one classification, at most one assessment, any number of descriptions.
    const auto& body_in = member(in, "body", "annotation");
    const json bodies = body_in.is_array() ? body_in : json::array({body_in});
    json body_out = json::array();
    rec.concept_id.clear();
    rec.severity = 0;
    std::string text;
    bool assessed = false;
    for (std::size_t i = 0; i < bodies.size(); ++i) {
        const auto& b = bodies[i];
        const std::string bp = "body[" + std::to_string(i) + "]";
        if (!b.is_object()) throw ValidationError(bp, "must be an object");
        const auto purpose = string_member(b, "purpose", bp);
        if (purpose == "classifying") {
            if (!rec.concept_id.empty()) throw ValidationError(bp, "a second classifying body; give exactly one concept");
            const auto source = string_member(b, "source", bp);
            const auto* c = vocabulary.find(source);
            if (!c) throw ValidationError(bp + ".source", "unknown concept \"" + source + "\" (see GET /api/vocabulary)");
            rec.concept_id = c->id;
            rec.family = c->family;
            body_out.push_back({{"type", "SpecificResource"}, {"purpose", "classifying"}, {"source", c->id}});
            for (const auto& [lang, label] : c->pref_label.items()) {
                text += ' ';
                text += label.get<std::string>();
            }
        } else if (purpose == "describing") {
            if (b.contains("type") && b["type"] != "TextualBody") throw ValidationError(bp + ".type", "must be \"TextualBody\"");
            const auto value = string_member(b, "value", bp);
            const auto language = string_member(b, "language", bp);
            if (!plausible_language_tag(language))
                throw ValidationError(bp + ".language", "must be a BCP 47 language tag such as \"zh\" or \"en\"");
            body_out.push_back({{"type", "TextualBody"}, {"purpose", "describing"}, {"value", value},
                                {"language", language}, {"format", "text/plain"}});
            text += ' ';
            text += value;
        } else if (purpose == "assessing") {
            if (assessed) throw ValidationError(bp, "a second assessing body; give at most one assessment");
            assessed = true;
            const auto& sev = member(b, "severity", bp);
            if (!sev.is_number_integer() || sev.get<long long>() < 1 || sev.get<long long>() > 5)
                throw ValidationError(bp + ".severity", "must be an integer from 1 to 5");
            rec.severity = static_cast<int>(sev.get<long long>());
            json a{{"type", "Assessment"}, {"purpose", "assessing"}, {"severity", rec.severity}};
            const auto activity = string_member(b, "activity", bp, false);
            if (!activity.empty()) {
                if (activity != "active" && activity != "inactive" && activity != "unknown")
                    throw ValidationError(bp + ".activity", "must be \"active\", \"inactive\" or \"unknown\"");
                a["activity"] = activity;
            }
            const auto layer = string_member(b, "layer", bp, false);
            if (!layer.empty()) a["layer"] = layer;
            body_out.push_back(std::move(a));
        } else {
            throw ValidationError(bp + ".purpose", "must be \"classifying\", \"describing\" or \"assessing\", not \"" + purpose + "\"");
        }
    }
    if (rec.concept_id.empty()) throw ValidationError("body", "needs one body with purpose \"classifying\" and a concept as source");
    out["body"] = std::move(body_out);

    json target;
    read_target(in, rec, target);
    out["target"] = std::move(target);

    rec.continues.clear();
    if (in.contains("continues")) {
        const auto ref = string_member(in, "continues", "annotation");
        rec.continues = annotation_id_from_reference(ref);
        if (rec.continues.empty()) throw ValidationError("continues", "must be an annotation id or URL");
        out["continues"] = rec.continues;
    }

    rec.box = bounding_box(rec.geometry);
    // Totals add lengths of lines and areas of polygons; a polygon's perimeter is not a "length".
    rec.length = rec.geometry.kind == Geometry::Kind::line ? vertex_length(rec.geometry) : 0.0;
    rec.area = vertex_area(rec.geometry);
    rec.search_text = lower(text + " " + rec.concept_id + " " + rec.campaign);
    out["measurement"] = {{"method", "vertices"}, {"length", rec.length}, {"area", rec.area}, {"unit", "m"}};
    rec.json = std::move(out);
}

Geometry stored_geometry(const json& annotation) {
    const auto& sel = annotation.at("target").at("selector");
    if (sel.at("type") == "PointSelector")
        return Geometry{Geometry::Kind::point, {{Point3{sel.at("x").get<double>(), sel.at("y").get<double>(), sel.at("z").get<double>()}}}};
    return parse_wkt(sel.at("value").get<std::string>());
}

std::string annotation_id_from_reference(const std::string& ref) {
    const std::string marker = "/api/annotations/";
    auto pos = ref.rfind(marker);
    std::string id = pos == std::string::npos ? ref : ref.substr(pos + marker.size());
    const bool ok = !id.empty() && id.size() <= 64 && std::all_of(id.begin(), id.end(), [](char c) {
        return std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_';
    });
    return ok ? id : std::string();
}

json present_annotation(const AnnotationRecord& rec, const std::string& base) {
    json out;
    out["@context"] = annotation_context();
    out["id"] = base + "/api/annotations/" + rec.id;
    for (const auto& [k, v] : rec.json.items())
        if (k != "id") out[k] = v;
    out["creator"] = {{"type", "Person"}, {"name", rec.creator}};
    out["created"] = rec.created;
    out["modified"] = rec.modified;
    if (!rec.continues.empty()) out["continues"] = base + "/api/annotations/" + rec.continues;
    return out;
}

std::string stored_listing(const AnnotationRecord& rec) {
    // present_annotation(rec, "") without the members that name the server, written member by
    // member rather than through a copy of the whole document.
    const json people{{"type", "Person"}, {"name", rec.creator}};
    std::string out = "{\"created\":";
    out += json(rec.created).dump();
    out += ",\"creator\":";
    out += people.dump();
    out += ",\"modified\":";
    out += json(rec.modified).dump();
    for (const auto& [key, value] : rec.json.items()) {
        if (key == "@context" || key == "id" || key == "continues" || key == "creator" || key == "created" || key == "modified")
            continue;
        out += ',';
        out += json(key).dump();
        out += ':';
        out += value.dump();
    }
    return out + '}';
}

void append_presented(std::string& out, std::string_view listing, const std::string& id, const std::string& continues,
                      const std::string& base) {
    static const std::string context = "{\"@context\":" + annotation_context().dump() + ",\"id\":";
    const auto url = [&](const std::string& ref) { return nlohmann::json(base + "/api/annotations/" + ref).dump(); };
    out += context;
    out += url(id);
    if (!continues.empty()) {
        out += ",\"continues\":";
        out += url(continues);
    }
    if (listing.size() > 2) out += ',';  // listing is "{...}": its members follow ours
    out.append(listing.substr(1));
}

json record_json(std::string_view listing, const std::string& continues) {
    auto j = json::parse(listing);
    for (const char* key : {"creator", "created", "modified"}) j.erase(key);
    if (!continues.empty()) j["continues"] = continues;
    return j;
}

}  // namespace tessera::server
