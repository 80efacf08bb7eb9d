// Large buffers in transparent huge pages: a fresh buffer is faulted in by the kernel a page at a
// time on first touch, and with 4 KB pages the faults of a 10 M triangle mesh's arrays cost more
// than the work that fills them (in a VM, about half of the OBJ read and of the partition).
#pragma once

#include <algorithm>
#include <cstddef>
#include <iterator>
#include <vector>

namespace tessera {

// Marks the whole 2 MB pages within [data, data + bytes) for transparent huge pages
// (madvise MADV_HUGEPAGE); pages already touched stay as they are. Does nothing for less than
// 4 MB or where the kernel refuses.
void advise_huge_pages(void* data, std::size_t bytes);

// v.reserve(n) into a buffer advised before anything is written to it.
template <class T>
void reserve_huge(std::vector<T>& v, std::size_t n) {
    if (n <= v.capacity()) return;
    std::vector<T> w;
    w.reserve(n);
    advise_huge_pages(w.data(), n * sizeof(T));
    w.insert(w.end(), std::make_move_iterator(v.begin()), std::make_move_iterator(v.end()));
    v.swap(w);
}

// Room for `more` elements past v.size(), growing geometrically as push_back does.
template <class T>
void grow_huge(std::vector<T>& v, std::size_t more) {
    if (v.size() + more > v.capacity()) reserve_huge(v, std::max(2 * v.capacity(), v.size() + more));
}

}  // namespace tessera
