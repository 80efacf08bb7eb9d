// libFuzzer target: an annotation as a client sends it (JSON text), validated by read_annotation
// with the built-in vocabulary. Bad JSON is json::parse_error (or out_of_range for a number too large), a bad annotation ValidationError;
// an accepted one must come back unchanged from the store's listing form and its selector.
#include "fuzz_support.hpp"

#include "tessera/server/annotation.hpp"

using namespace tessera::server;
using tessera::fuzz::expect;
using nlohmann::json;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    static const Vocabulary vocabulary = Vocabulary::builtin();
    json in;
    try {
        in = json::parse(tessera::fuzz::as_text(data, size));
    } catch (const json::parse_error&) {
        return 0;
    } catch (const json::out_of_range&) {  // 406: a number beyond double's range
        return 0;
    }
    AnnotationRecord rec;
    rec.tileset = "site";
    rec.id = "a1";
    try {
        read_annotation(in, vocabulary, rec);
    } catch (const ValidationError&) {
        return 0;
    }
    expect(!rec.concept_id.empty() && vocabulary.find(rec.concept_id), "a known concept");
    expect(rec.severity >= 0 && rec.severity <= 5, "severity 0 (none) or 1 to 5");

    json expected = rec.json;
    for (const char* key : {"@context", "id", "continues", "creator", "created", "modified"}) expected.erase(key);
    expect(record_json(stored_listing(rec), "") == expected, "the listing form gives the canonical annotation back");

    const Geometry stored = stored_geometry(rec.json);
    expect(stored.kind == rec.geometry.kind && stored.parts == rec.geometry.parts, "the stored selector gives the geometry back");
    (void)present_annotation(rec, "http://localhost").dump();
    return 0;
}
