// libFuzzer target: the server's WKT geometry parser (annotation selectors). Bad text is a
// GeometryError; an accepted geometry must satisfy parse_wkt's contract and survive to_wkt and
// back unchanged.
#include "fuzz_support.hpp"

#include "tessera/server/geometry.hpp"

#include <cmath>

using namespace tessera::server;
using tessera::fuzz::expect;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    constexpr std::size_t kMaxPoints = 1000;
    Geometry g;
    try {
        g = parse_wkt(tessera::fuzz::as_text(data, size), kMaxPoints);
    } catch (const GeometryError&) {
        return 0;
    }
    std::size_t points = 0;
    for (const auto& part : g.parts) {
        points += part.size();
        for (const auto& p : part)
            for (double v : p) expect(std::isfinite(v), "finite coordinates");
    }
    expect(points <= kMaxPoints, "at most max_points");
    expect(!g.parts.empty(), "at least one part");
    switch (g.kind) {
        case Geometry::Kind::point: expect(g.parts.size() == 1 && g.parts[0].size() == 1, "a point is one point"); break;
        case Geometry::Kind::line: expect(g.parts.size() == 1 && g.parts[0].size() >= 2, "a line has >= 2 points"); break;
        case Geometry::Kind::polygon:
            for (const auto& ring : g.parts) expect(ring.size() >= 4 && ring.front() == ring.back(), "closed rings of >= 4 points");
            break;
    }
    // to_chars writes the shortest text that reads back as the same double.
    const Geometry again = parse_wkt(to_wkt(g), kMaxPoints);
    expect(again.kind == g.kind && again.parts == g.parts, "to_wkt then parse_wkt gives the geometry back");
    const Box3 box = bounding_box(g);
    for (int i = 0; i < 3; ++i) expect(box.min[i] <= box.max[i], "a bounding box with min <= max");
    (void)vertex_length(g);
    (void)vertex_area(g);
    return 0;
}
