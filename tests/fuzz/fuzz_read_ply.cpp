// libFuzzer target: read_ply and read_ply_chunks on the input (reader_target.hpp).
#include "reader_target.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    return tessera::fuzz::read_input(data, size, "input.ply", tessera::read_ply, tessera::read_ply_chunks, false);
}
