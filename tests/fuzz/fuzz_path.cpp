// libFuzzer target: URL path decoding (decode_path_segments) and resolution under a root holding
// a file, a hidden file and a symlink that leads out of it. Refusal is nullopt; what is accepted
// must name no other file than it appears to, and a resolved path must stay inside the root.
#include "fuzz_support.hpp"

#include "tessera/server/static_files.hpp"

using namespace tessera::server;
using tessera::fuzz::expect;
namespace fs = std::filesystem;

namespace {

const fs::path& root() {
    static const fs::path dir = [] {
        const auto base = tessera::fuzz::scratch_dir();
        fs::create_directories(base / "root/site");
        fs::create_directories(base / "outside");
        std::ofstream(base / "root/site/tileset.json") << "{}";
        std::ofstream(base / "root/.hidden") << "secret";
        std::ofstream(base / "outside/secret.txt") << "secret";
        std::error_code ec;
        fs::create_directory_symlink(base / "outside", base / "root/out", ec);
        return fs::canonical(base / "root");
    }();
    return dir;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const auto segments = decode_path_segments(tessera::fuzz::as_text(data, size));
    if (!segments) return 0;
    for (const auto& seg : *segments) {
        expect(!seg.empty() && seg != "." && seg != "..", "no empty, '.' or '..' segment");
        for (unsigned char c : seg) expect(c != '/' && c != '\\' && c >= 0x20 && c != 0x7f, "no separator or control byte in a segment");
    }
    const auto resolved = resolve_under(root(), *segments);
    if (resolved.status == PathStatus::ok) {
        const auto inside = root().string() + "/";
        expect(resolved.path == root() || resolved.path.string().starts_with(inside), "a resolved path inside the root");
        expect(resolved.path.filename() != ".hidden", "hidden files are not found");
    }
    return 0;
}
