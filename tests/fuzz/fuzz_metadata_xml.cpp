// libFuzzer target: a metadata.xml read, then its SRS as the builder takes it (parse_enu_srs, and
// georeference_mesh on a one-triangle mesh: EPSG codes, WKT and PROJJSON go to PROJ). Each may
// refuse with InputError; what they return must be usable.
#include "fuzz_support.hpp"

#include "tessera/georeference.hpp"
#include "tessera/mesh.hpp"

#include <cmath>

using namespace tessera;
using tessera::fuzz::expect;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const auto file = fuzz::input_file(data, size, "metadata.xml");
    SrsMetadata meta;
    try {
        meta = read_metadata_xml(file);
    } catch (const InputError&) {
        return 0;
    }
    expect(!meta.srs.empty(), "an SRS when the file is accepted");
    for (double v : meta.origin) expect(std::isfinite(v), "a finite SRSOrigin");
    try {
        if (const auto enu = parse_enu_srs(meta.srs)) {
            expect(std::abs((*enu)[0]) <= 90 && std::abs((*enu)[1]) <= 180, "ENU latitude and longitude in range");
            expect(std::isfinite((*enu)[2]), "a finite ENU height");
        }
    } catch (const InputError&) {
        return 0;
    }
    Mesh mesh;
    mesh.positions = {0, 0, 0, 1, 0, 0, 0, 1, 0};
    mesh.indices = {0, 1, 2};
    mesh.triangle_material = {0};
    mesh.materials.resize(1);
    Georeference georeference;
    georeference.srs = meta.srs;
    georeference.offset = meta.origin;
    try {
        const auto result = georeference_mesh(mesh, georeference);
        for (double v : result.root_transform) expect(std::isfinite(v), "a finite root transform");
    } catch (const InputError&) {
    }
    return 0;
}
