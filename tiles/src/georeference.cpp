#include "tessera/georeference.hpp"

#include <cmath>
#include <cstring>
#include <fstream>
#include <sstream>
#include <vector>

#include "tessera/mesh.hpp"

namespace tessera {

namespace {

std::string trim(std::string s) {
    const char* ws = " \t\r\n";
    s.erase(0, s.find_first_not_of(ws));
    s.erase(s.find_last_not_of(ws) + 1);
    return s;
}

// Text of the first <tag>…</tag>, or nullopt. metadata.xml is flat and small; no schema to honour.
std::optional<std::string> element(const std::string& xml, const std::string& tag) {
    const auto open = xml.find("<" + tag + ">");
    if (open == std::string::npos) return std::nullopt;
    const auto start = open + tag.size() + 2;
    const auto close = xml.find("</" + tag + ">", start);
    if (close == std::string::npos) return std::nullopt;
    return trim(xml.substr(start, close - start));
}

// WKT inside <SRS> carries quotes, which writers may escape as entities.
std::string unescape_xml(std::string s) {
    static const std::pair<const char*, const char*> entities[] = {
        {"&quot;", "\""}, {"&apos;", "'"}, {"&lt;", "<"}, {"&gt;", ">"}, {"&amp;", "&"}};
    for (const auto& [from, to] : entities)
        for (std::size_t at = s.find(from); at != std::string::npos; at = s.find(from, at + 1)) s.replace(at, std::strlen(from), to);
    return s;
}

std::vector<double> numbers(const std::string& text, const std::string& where) {
    std::vector<double> values;
    std::stringstream ss(text);
    std::string part;
    while (std::getline(ss, part, ',')) {
        part = trim(part);
        std::size_t used = 0;
        double v = 0;
        try {
            v = std::stod(part, &used);
        } catch (const std::exception&) {
            used = 0;
        }
        if (used == 0 || used != part.size() || !std::isfinite(v))
            throw InputError(where + ": '" + part + "' is not a number");
        values.push_back(v);
    }
    return values;
}

}  // namespace

SrsMetadata read_metadata_xml(const std::filesystem::path& file) {
    std::ifstream in(file, std::ios::binary);
    if (!in) throw InputError(file.string() + ": cannot open");
    std::stringstream buffer;
    buffer << in.rdbuf();
    const std::string xml = buffer.str();
    SrsMetadata meta;
    meta.file = file;
    auto srs = element(xml, "SRS");
    if (!srs || srs->empty()) throw InputError(file.string() + ": no <SRS> element");
    meta.srs = unescape_xml(*srs);
    if (auto origin = element(xml, "SRSOrigin"); origin && !origin->empty()) {
        auto v = numbers(*origin, file.string() + ": <SRSOrigin>");
        if (v.size() < 2 || v.size() > 3) throw InputError(file.string() + ": <SRSOrigin> must be x,y[,z]");
        for (std::size_t i = 0; i < v.size(); ++i) meta.origin[i] = v[i];
    }
    return meta;
}

std::optional<std::filesystem::path> find_metadata_xml(const std::filesystem::path& input) {
    auto dir = std::filesystem::absolute(input).parent_path();
    for (int up = 0; up < 3 && !dir.empty(); ++up, dir = dir.parent_path()) {
        if (std::filesystem::is_regular_file(dir / "metadata.xml")) return dir / "metadata.xml";
        if (dir == dir.parent_path()) break;
    }
    return std::nullopt;
}

std::optional<std::array<double, 3>> parse_enu_srs(const std::string& srs) {
    if (srs.rfind("ENU:", 0) != 0) return std::nullopt;
    auto v = numbers(srs.substr(4), "SRS '" + srs + "'");
    if (v.size() < 2 || v.size() > 3 || std::abs(v[0]) > 90 || std::abs(v[1]) > 180)
        throw InputError("SRS '" + srs + "': expected ENU:lat,lon with latitude within ±90° and longitude within ±180°");
    return std::array<double, 3>{v[0], v[1], v.size() > 2 ? v[2] : 0.0};
}

std::array<double, 3> parse_xyz(const std::string& text, const std::string& what) {
    auto v = numbers(text, what);
    if (v.size() < 2 || v.size() > 3) throw InputError(what + ": expected x,y[,z], got '" + text + "'");
    return {v[0], v[1], v.size() > 2 ? v[2] : 0.0};
}

}  // namespace tessera
