// SPDX-License-Identifier: GPL-3.0-or-later
//
// Disjoint sets with path halving; a set's representative is its smallest
// element, so the result does not depend on the order of the unions (which
// keeps parallel callers' output deterministic once the unions are done).
#pragma once

#include <algorithm>
#include <cstdint>
#include <numeric>
#include <vector>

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

}  // namespace tetvol
