#pragma once
// One disease occurrence as a W3C Web Annotation (motivation "assessing"): validation of what a
// client sends, the canonical JSON-LD the store keeps, and the indexed fields derived from it.
#include "tessera/server/geometry.hpp"
#include "tessera/server/vocabulary.hpp"

#include <nlohmann/json.hpp>

#include <stdexcept>
#include <string>
#include <string_view>

namespace tessera::server {

// A client error in an annotation, with the JSON path of the field at fault ("body[0].source").
struct ValidationError : std::runtime_error {
    ValidationError(const std::string& field, const std::string& what)
        : std::runtime_error(field + ": " + what), field(field) {}
    std::string field;
};

struct AnnotationRecord {
    std::string id;
    std::string tileset;
    long revision = 0;
    bool deleted = false;
    std::string concept_id, family, campaign, creator, created, modified, continues;
    int severity = 0;           // 0 when no assessment body
    std::string search_text;    // descriptions, labels and campaign, lower-cased for q=
    Geometry geometry;
    Box3 box;
    double length = 0, area = 0;  // from the vertices (method "vertices")
    nlohmann::json json;          // canonical annotation, short id, without the server base URL
};

// The JSON-LD @context every annotation is written with.
const nlohmann::json& annotation_context();

// Validates a client annotation and fills `rec` (concept, geometry, campaign, ...). Server-managed
// properties in the input (id, creator, created, modified) are ignored; the caller sets them.
// Throws ValidationError naming the field.
void read_annotation(const nlohmann::json& in, const Vocabulary& vocabulary, AnnotationRecord& rec);

// The geometry of a stored (canonical) annotation, from its target's selector.
Geometry stored_geometry(const nlohmann::json& annotation);

// The short id of an annotation given as an id or as a URL ending in /api/annotations/<id>.
std::string annotation_id_from_reference(const std::string& ref);

// The annotation as clients see it: absolute id and continues URLs under base ("http://host").
nlohmann::json present_annotation(const AnnotationRecord& rec, const std::string& base);

// What a store keeps so that a listing need not parse and re-serialise each annotation: the
// presented annotation without the members that name the server ("@context", "id", "continues"),
// as a compact JSON object. append_presented() writes present_annotation(rec, base) from it
// (members in another order), record_json() gets the record's canonical JSON back.
std::string stored_listing(const AnnotationRecord& rec);
void append_presented(std::string& out, std::string_view listing, const std::string& id, const std::string& continues,
                      const std::string& base);
nlohmann::json record_json(std::string_view listing, const std::string& continues);

}  // namespace tessera::server
