#include "tessera/server/vocabulary.hpp"

#include <algorithm>
#include <deque>
#include <stdexcept>

namespace tessera::server {

extern const char* const kDefaultVocabularyJson;  // generated from configs/vocabulary.json

namespace {

using nlohmann::json;

std::vector<std::string> string_list(const json& c, const char* key, const std::string& where) {
    std::vector<std::string> out;
    if (!c.contains(key)) return out;
    const auto& v = c[key];
    if (!v.is_array()) throw std::runtime_error(where + ": \"" + key + "\" must be an array of concept ids");
    for (const auto& s : v) {
        if (!s.is_string()) throw std::runtime_error(where + ": \"" + key + "\" must be an array of concept ids");
        out.push_back(s.get<std::string>());
    }
    return out;
}

void add_unique(std::vector<std::string>& v, const std::string& s) {
    if (std::find(v.begin(), v.end(), s) == v.end()) v.push_back(s);
}

}  // namespace

Vocabulary Vocabulary::builtin() {
    Vocabulary v;
    v.extend(json::parse(kDefaultVocabularyJson), "built-in vocabulary (configs/vocabulary.json)");
    return v;
}

void Vocabulary::extend(const json& doc, const std::string& where) {
    if (!doc.is_object()) throw std::runtime_error(where + ": expected a JSON object");
    if (doc.contains("schemes")) {
        if (!doc["schemes"].is_array()) throw std::runtime_error(where + ": \"schemes\" must be an array");
        for (const auto& s : doc["schemes"]) {
            if (!s.is_object() || !s.contains("id") || !s["id"].is_string())
                throw std::runtime_error(where + ": every scheme needs a string \"id\"");
            schemes_.push_back(s);
        }
    }
    if (doc.contains("families")) {
        for (const auto& f : string_list(doc, "families", where)) add_unique(families_, f);
    }
    if (!doc.contains("concepts") || !doc["concepts"].is_array())
        throw std::runtime_error(where + ": \"concepts\" must be an array");
    std::map<std::string, Concept> added;
    for (const auto& c : doc["concepts"]) {
        if (!c.is_object() || !c.contains("id") || !c["id"].is_string() || c["id"].get<std::string>().empty())
            throw std::runtime_error(where + ": every concept needs a non-empty string \"id\"");
        Concept k;
        k.id = c["id"].get<std::string>();
        const std::string at = where + ", concept \"" + k.id + "\"";
        if (concepts_.count(k.id) || added.count(k.id)) throw std::runtime_error(at + ": defined twice");
        if (!c.contains("inScheme") || !c["inScheme"].is_string()) throw std::runtime_error(at + ": needs a string \"inScheme\"");
        k.scheme = c["inScheme"].get<std::string>();
        if (!c.contains("prefLabel") || !c["prefLabel"].is_object() || c["prefLabel"].empty())
            throw std::runtime_error(at + ": needs \"prefLabel\" as an object of language -> label");
        for (const auto& [lang, label] : c["prefLabel"].items())
            if (!label.is_string()) throw std::runtime_error(at + ": prefLabel \"" + lang + "\" must be a string");
        k.pref_label = c["prefLabel"];
        k.broader = string_list(c, "broader", at);
        k.narrower = string_list(c, "narrower", at);
        k.exact_match = string_list(c, "exactMatch", at);
        k.close_match = string_list(c, "closeMatch", at);
        added.emplace(k.id, std::move(k));
    }
    auto merged = concepts_;
    merged.insert(added.begin(), added.end());
    for (const auto& [id, k] : added) {
        for (const auto* list : {&k.broader, &k.narrower, &k.exact_match, &k.close_match})
            for (const auto& ref : *list)
                if (!merged.count(ref))
                    throw std::runtime_error(where + ", concept \"" + id + "\": refers to unknown concept \"" + ref + "\"");
    }
    for (const auto& f : families_)
        if (!merged.count(f)) throw std::runtime_error(where + ": family \"" + f + "\" is not a concept");
    concepts_ = std::move(merged);
    link();
}

void Vocabulary::link() {
    for (auto& [id, k] : concepts_) {
        for (const auto& b : k.broader) add_unique(concepts_[b].narrower, id);
        for (const auto& n : k.narrower) add_unique(concepts_[n].broader, id);
        for (const auto& m : k.exact_match) add_unique(concepts_[m].exact_match, id);
        for (const auto& m : k.close_match) add_unique(concepts_[m].close_match, id);
    }
    // Nearest family breadth-first: broader links and mappings count as one step each.
    for (auto& [id, k] : concepts_) {
        k.family.clear();
        std::deque<std::string> queue{id};
        std::set<std::string> seen{id};
        while (!queue.empty()) {
            const auto cur = queue.front();
            queue.pop_front();
            if (is_family(cur)) {
                k.family = cur;
                break;
            }
            const auto& c = concepts_.at(cur);
            for (const auto* list : {&c.broader, &c.exact_match, &c.close_match})
                for (const auto& next : *list)
                    if (seen.insert(next).second) queue.push_back(next);
        }
    }
}

const Concept* Vocabulary::find(const std::string& id) const {
    auto it = concepts_.find(id);
    return it == concepts_.end() ? nullptr : &it->second;
}

std::set<std::string> Vocabulary::with_narrower(const std::string& id) const {
    std::set<std::string> out;
    std::vector<std::string> stack{id};
    while (!stack.empty()) {
        auto cur = stack.back();
        stack.pop_back();
        if (!out.insert(cur).second) continue;
        if (const auto* c = find(cur))
            for (const auto& n : c->narrower) stack.push_back(n);
    }
    return out;
}

bool Vocabulary::is_family(const std::string& id) const {
    return std::find(families_.begin(), families_.end(), id) != families_.end();
}

json Vocabulary::to_json() const {
    json concepts = json::array();
    for (const auto& [id, k] : concepts_) {
        json c{{"id", id}, {"type", "Concept"}, {"inScheme", k.scheme}, {"prefLabel", k.pref_label}};
        if (!k.broader.empty()) c["broader"] = k.broader;
        if (!k.narrower.empty()) c["narrower"] = k.narrower;
        if (!k.exact_match.empty()) c["exactMatch"] = k.exact_match;
        if (!k.close_match.empty()) c["closeMatch"] = k.close_match;
        if (!k.family.empty()) c["family"] = k.family;
        concepts.push_back(std::move(c));
    }
    return {{"schemes", schemes_}, {"families", families_}, {"concepts", std::move(concepts)}};
}

}  // namespace tessera::server
