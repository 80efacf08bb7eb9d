// Georeferencing metadata that reconstructions ship with (ContextCapture's metadata.xml).
#pragma once

#include <array>
#include <filesystem>
#include <optional>
#include <string>

namespace tessera {

struct SrsMetadata {
    std::filesystem::path file;
    std::string srs;                        // as written: "EPSG:n", "ENU:lat,lon" or WKT
    std::array<double, 3> origin{0, 0, 0};  // SRSOrigin: added to every model coordinate
};

// Reads <SRS> and <SRSOrigin> of a metadata.xml; throws InputError naming the file when malformed.
SrsMetadata read_metadata_xml(const std::filesystem::path& file);

// The metadata.xml that belongs to an input file: in its folder or up to two folders above
// (ContextCapture writes Production/metadata.xml beside Data/Tile_*/Tile_*.obj).
std::optional<std::filesystem::path> find_metadata_xml(const std::filesystem::path& input);

// "ENU:lat,lon" (optionally ",height") → lat, lon, height; nullopt for other SRS forms.
// Throws InputError when it starts with ENU: but the numbers are malformed or out of range.
std::optional<std::array<double, 3>> parse_enu_srs(const std::string& srs);

}  // namespace tessera
