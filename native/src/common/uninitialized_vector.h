// SPDX-License-Identifier: GPL-3.0-or-later
//
// A std::vector whose resize(n) and size constructor default-initialise new
// elements: numbers are left unwritten instead of zeroed. A large array's cost
// is then its first touch (the page faults, 90 % of a zeroing resize of 85 MB
// measured), paid by the parallel loop that fills it rather than by a serial
// memset on the caller. resize(n, value), assign and push_back work as usual.
// Only for arrays that a pass then writes whole.
#pragma once

#include <cstdlib>
#include <memory>
#include <new>
#if defined(__linux__)
#include <sys/mman.h>
#endif
#include <type_traits>
#include <utility>
#include <vector>

namespace tetvol {

template <class T>
struct DefaultInitAllocator : std::allocator<T> {
    template <class U>
    struct rebind {
        using other = DefaultInitAllocator<U>;
    };
    DefaultInitAllocator() = default;
    template <class U>
    DefaultInitAllocator(const DefaultInitAllocator<U>&) noexcept {}

    // Arrays of 4 MiB and more on 2 MiB boundaries, marked for transparent huge pages where Linux
    // offers them on request: a 2 MiB page faults in once instead of 512 times, and the walk's random
    // reads over the tets miss the TLB far less.
    static constexpr size_t kHugePage = size_t(1) << 21;
    static constexpr size_t kHugeFrom = size_t(1) << 22;
    T* allocate(size_t n) {
        const size_t bytes = n * sizeof(T);
#if defined(__linux__)
        if (bytes >= kHugeFrom && alignof(T) <= kHugePage) {
            const size_t rounded = (bytes + kHugePage - 1) & ~(kHugePage - 1);
            void* p = std::aligned_alloc(kHugePage, rounded);
            if (!p) throw std::bad_alloc();
            madvise(p, rounded, MADV_HUGEPAGE);  // advice only: a refusal changes nothing
            return static_cast<T*>(p);
        }
#endif
        return std::allocator<T>::allocate(n);
    }
    void deallocate(T* p, size_t n) noexcept {
#if defined(__linux__)
        if (n * sizeof(T) >= kHugeFrom && alignof(T) <= kHugePage) {
            std::free(p);
            return;
        }
#endif
        std::allocator<T>::deallocate(p, n);
    }

    template <class U>
    void construct(U* p) noexcept(std::is_nothrow_default_constructible<U>::value) {
        ::new (static_cast<void*>(p)) U;
    }
    template <class U, class... Args>
    void construct(U* p, Args&&... args) {
        ::new (static_cast<void*>(p)) U(std::forward<Args>(args)...);
    }
};

template <class T, class U>
bool operator==(const DefaultInitAllocator<T>&, const DefaultInitAllocator<U>&) noexcept {
    return true;
}
template <class T, class U>
bool operator!=(const DefaultInitAllocator<T>&, const DefaultInitAllocator<U>&) noexcept {
    return false;
}

template <class T>
using UninitializedVector = std::vector<T, DefaultInitAllocator<T>>;

}  // namespace tetvol
