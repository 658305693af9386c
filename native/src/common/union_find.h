// SPDX-License-Identifier: GPL-3.0-or-later
//
// Disjoint sets with path halving; a set's representative is its smallest
// element, so the result does not depend on the order of the unions (which
// keeps parallel callers' output deterministic once the unions are done).
#pragma once

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <numeric>
#include <vector>

#include "uninitialized_vector.h"

namespace tetvol {

struct UnionFind {
    std::vector<int32_t> parent;
    explicit UnionFind(int64_t n) : parent(static_cast<size_t>(n)) { std::iota(parent.begin(), parent.end(), 0); }
    int32_t find(int32_t x) {
        while (parent[x] != x) {
            parent[x] = parent[parent[x]];
            x = parent[x];
        }
        return x;
    }
    void unite(int32_t a, int32_t b) {
        a = find(a);
        b = find(b);
        if (a != b) parent[std::max(a, b)] = std::min(a, b);
    }
};

// The same sets for unions from several threads at once: a root is linked
// under the smaller root by compare-and-swap (retried when another thread
// linked it first), and path halving only ever moves a parent to a smaller
// index, so every thread's finds stay valid. The representatives once the
// unions are done are the sets' smallest elements, as above.
struct ConcurrentUnionFind {
    UninitializedVector<std::atomic<int32_t>> parent;
    // Sets {0} .. {n-1}, written by the caller's parallel loop (init).
    explicit ConcurrentUnionFind(int64_t n) : parent(static_cast<size_t>(n)) {}
    void init(int64_t begin, int64_t end) {
        for (int64_t x = begin; x < end; ++x) parent[x].store(static_cast<int32_t>(x), std::memory_order_relaxed);
    }
    int32_t find(int32_t x) {
        for (;;) {
            int32_t p = parent[x].load(std::memory_order_relaxed);
            if (p == x) return x;
            const int32_t g = parent[p].load(std::memory_order_relaxed);
            if (g != p) parent[x].compare_exchange_weak(p, g, std::memory_order_relaxed);
            x = g;
        }
    }
    void unite(int32_t a, int32_t b) {
        for (;;) {
            a = find(a);
            b = find(b);
            if (a == b) return;
            if (a < b) std::swap(a, b);
            int32_t root = a;
            if (parent[a].compare_exchange_strong(root, b, std::memory_order_relaxed)) return;
        }
    }
};

}  // namespace tetvol
