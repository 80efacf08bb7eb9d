// libFuzzer target: read_gltf and read_gltf_chunks on the input (reader_target.hpp).
#include "reader_target.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    return tessera::fuzz::read_input(data, size, "input.gltf", tessera::read_gltf, tessera::read_gltf_chunks, true);
}
