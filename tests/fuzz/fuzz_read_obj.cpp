// libFuzzer target: read_obj and read_obj_chunks on the input (reader_target.hpp).
#include "reader_target.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    return tessera::fuzz::read_input(data, size, "input.obj", tessera::read_obj, tessera::read_obj_chunks, false);
}
