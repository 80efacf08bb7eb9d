#pragma once
// The disease vocabulary: SKOS-like concepts in schemes (ICOMOS-ISCS, WW/T 0001-2007, WW/T 0002-2007
// by default), bilingual labels, broader/narrower within a scheme and exactMatch/closeMatch across.
// Every concept resolves to at most one ICOMOS-ISCS family, used for grouping and filtering.
#include <nlohmann/json.hpp>

#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>

namespace tessera::server {

struct Concept {
    std::string id;
    std::string scheme;
    nlohmann::json pref_label;  // {"en": ..., "zh": ...}
    std::vector<std::string> broader, narrower, exact_match, close_match;
    std::string family;  // empty when none is reachable
};

class Vocabulary {
public:
    // The default vocabulary compiled in from configs/vocabulary.json.
    static Vocabulary builtin();

    // Adds the schemes and concepts of another document (a site's extension). New concepts may
    // point at existing ones; redefining an existing id is an error. Throws std::runtime_error
    // naming `where` and the offending concept.
    void extend(const nlohmann::json& doc, const std::string& where);

    const Concept* find(const std::string& id) const;
    // The concept and everything below it through narrower links.
    std::set<std::string> with_narrower(const std::string& id) const;
    bool is_family(const std::string& id) const;
    nlohmann::json to_json() const;

private:
    void link();  // recomputes narrower, symmetric mappings and families
    nlohmann::json schemes_ = nlohmann::json::array();
    std::vector<std::string> families_;
    std::map<std::string, Concept> concepts_;
};

}  // namespace tessera::server
