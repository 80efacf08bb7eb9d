// tessera-build's global operator new: blocks of 4 MB and more are marked for transparent huge
// pages before anything touches them. Most of a build's memory is fresh (meshoptimizer's and
// Draco's working arrays, a tile's buffers), and in a VM a fresh 4 KB page costs about 10 µs to
// fault in: 0.38 GB/s on first touch against about 17 GB/s in 2 MB pages on this project's build
// machines. main.cpp also sets glibc's tunable glibc.malloc.hugetlb=1 for malloc's own blocks and
// arenas; both together measured faster than either alone (untextured 10 M: 11.2 s, against 11.7
// with the tunable alone and 11.9 with this alone).
#include <cstdlib>
#include <new>

#include "tessera/large_buffer.hpp"

void* operator new(std::size_t bytes) {
    void* p = std::malloc(bytes ? bytes : 1);
    if (!p) throw std::bad_alloc();
    if (bytes >= (std::size_t(4) << 20)) tessera::advise_huge_pages(p, bytes);
    return p;
}

void* operator new(std::size_t bytes, const std::nothrow_t&) noexcept {
    void* p = std::malloc(bytes ? bytes : 1);
    if (p && bytes >= (std::size_t(4) << 20)) tessera::advise_huge_pages(p, bytes);
    return p;
}

void operator delete(void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete(void* p, const std::nothrow_t&) noexcept { std::free(p); }
