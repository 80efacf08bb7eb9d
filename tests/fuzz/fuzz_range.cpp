// libFuzzer target: the Range header against a file size (the first 8 bytes, the rest is the
// header). parse_range never throws; a satisfiable range must lie inside the file.
#include "fuzz_support.hpp"

#include "tessera/server/static_files.hpp"

#include <cstring>

using namespace tessera::server;
using tessera::fuzz::expect;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    std::uint64_t file_size = 0;
    if (size >= sizeof file_size) {
        std::memcpy(&file_size, data, sizeof file_size);
        data += sizeof file_size;
        size -= sizeof file_size;
    }
    const auto result = parse_range(tessera::fuzz::as_text(data, size), file_size);
    if (result.status == RangeStatus::ok) {
        expect(result.range.first <= result.range.last, "first <= last");
        expect(result.range.last < file_size, "the range ends inside the file");
    }
    return 0;
}
