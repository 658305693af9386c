// SPDX-License-Identifier: GPL-3.0-or-later
#include "bvh_build.h"

#include <algorithm>
#include <cstdint>
#include <utility>

#include "../common/parallel.h"
#include "../common/uninitialized_vector.h"

namespace tetvol {

namespace {

// Per face its box (computed once: a node's box is the union of its faces')
// and its centroid, the split key.
struct FaceBox {
    float lo[3], hi[3], centroid[3];
};

// Nodes of a subtree over n faces and over n + 1: the split is at the middle,
// so the layout is a function of the count alone, and halving two
// consecutive counts gives two consecutive counts again (one call per level).
std::pair<int64_t, int64_t> subtree_nodes(int64_t n) {
    if (n <= kBvhLeafSize) return {1, n + 1 <= kBvhLeafSize ? 1 : 3};
    const auto [half, half_plus_one] = subtree_nodes(n / 2);
    if (n % 2 == 0) return {1 + 2 * half, 1 + half + half_plus_one};
    return {1 + half + half_plus_one, 1 + 2 * half_plus_one};
}

struct Builder {
    float pad;
    UninitializedVector<FaceBox> boxes;
    UninitializedVector<int32_t> order;
    UninitializedVector<BvhNode> nodes;  // each written once, by split

    // The union of faces' boxes, and of their centroids.
    struct Bounds {
        float lo[3], hi[3], clo[3], chi[3];
    };
    static Bounds empty() {
        Bounds b;
        for (int a = 0; a < 3; ++a) {
            b.lo[a] = b.clo[a] = 3.0e38f;
            b.hi[a] = b.chi[a] = -3.0e38f;
        }
        return b;
    }
    static Bounds join(Bounds b, const Bounds& o) {
        for (int a = 0; a < 3; ++a) {
            b.lo[a] = std::min(b.lo[a], o.lo[a]);
            b.hi[a] = std::max(b.hi[a], o.hi[a]);
            b.clo[a] = std::min(b.clo[a], o.clo[a]);
            b.chi[a] = std::max(b.chi[a], o.chi[a]);
        }
        return b;
    }
    // Over the faces [begin, end).
    Bounds extend(int64_t begin, int64_t end) const {
        Bounds b = empty();
        for (int64_t i = begin; i < end; ++i) {
            const FaceBox& f = boxes[order[i]];
            for (int a = 0; a < 3; ++a) {
                b.lo[a] = std::min(b.lo[a], f.lo[a]);
                b.hi[a] = std::max(b.hi[a], f.hi[a]);
                b.clo[a] = std::min(b.clo[a], f.centroid[a]);
                b.chi[a] = std::max(b.chi[a], f.centroid[a]);
            }
        }
        return b;
    }

    // The same, the boxes padded, on `threads` threads for the top nodes.
    void bounds(int32_t begin, int32_t end, int threads, float lo[3], float hi[3], float clo[3], float chi[3]) const {
        auto chunk = [&](int64_t first, int64_t last) { return extend(begin + first, begin + last); };
        const Bounds b =
            threads <= 1 ? extend(begin, end) : parallel_reduce(end - begin, threads, 1 << 15, empty(), chunk, join);
        for (int a = 0; a < 3; ++a) {
            lo[a] = b.lo[a] - pad;
            hi[a] = b.hi[a] + pad;
            clo[a] = b.clo[a];
            chi[a] = b.chi[a];
        }
    }

    // Writes node `index` over faces [begin, end) and, unless it is a leaf,
    // orders them about its split, leaving its second child's index to the
    // caller; returns the split (end for a leaf).
    int32_t split(int32_t begin, int32_t end, int32_t index, int threads) {
        BvhNode node;
        float clo[3], chi[3];
        bounds(begin, end, threads, node.lo, node.hi, clo, chi);
        if (end - begin <= kBvhLeafSize) {
            node.index = begin;
            node.count = end - begin;
            nodes[index] = node;
            return end;
        }
        int axis = 0;
        for (int a = 1; a < 3; ++a)
            if (chi[a] - clo[a] > chi[axis] - clo[axis]) axis = a;
        const int32_t mid = begin + (end - begin) / 2;
        std::nth_element(order.begin() + begin, order.begin() + mid, order.begin() + end, [&](int32_t x, int32_t y) {
            const float cx = boxes[x].centroid[axis], cy = boxes[y].centroid[axis];
            return cx != cy ? cx < cy : x < y;
        });
        node.count = -axis;
        nodes[index] = node;
        return mid;
    }

    // The subtree over [begin, end) from node `index` on, depth first; returns its node count.
    int32_t build(int32_t begin, int32_t end, int32_t index) {
        const int32_t mid = split(begin, end, index, 1);
        if (mid == end) return 1;
        const int32_t left = build(begin, mid, index + 1);
        nodes[index].index = index + 1 + left;
        return 1 + left + build(mid, end, index + 1 + left);
    }
};

}  // namespace

UninitializedVector<BvhNode> build_face_bvh(UninitializedVector<BoundaryFace>& faces, const Vec3f* positions,
                                            float pad, int threads) {
    Builder b{pad, {}, {}, {}};
    const int32_t n = static_cast<int32_t>(faces.size());
    if (n == 0) return {};
    threads = resolve_thread_count(threads);
    b.boxes.resize(n);
    b.order.resize(n);
    parallel_for(n, threads, 1 << 14, [&](int64_t first, int64_t last) {
        for (int64_t i = first; i < last; ++i) {
            const BoundaryFace& f = faces[i];
            const Vec3f& p0 = positions[f.v[0]];
            const Vec3f& p1 = positions[f.v[1]];
            const Vec3f& p2 = positions[f.v[2]];
            const float xs[3][3] = {{p0.x, p1.x, p2.x}, {p0.y, p1.y, p2.y}, {p0.z, p1.z, p2.z}};
            FaceBox& box = b.boxes[i];
            for (int a = 0; a < 3; ++a) {
                box.lo[a] = std::min({xs[a][0], xs[a][1], xs[a][2]});
                box.hi[a] = std::max({xs[a][0], xs[a][1], xs[a][2]});
                box.centroid[a] = (xs[a][0] + xs[a][1] + xs[a][2]) / 3;
            }
            b.order[i] = static_cast<int32_t>(i);
        }
    });
    b.nodes.resize(static_cast<size_t>(subtree_nodes(n).first));
    // The top levels one level at a time, each level's nodes in parallel (the
    // root's bounds too), until there are subtrees enough to balance the
    // threads; then those subtrees in parallel. Every node sees its faces in
    // the order the serial depth-first build gives them, so the tree and the
    // face order are that build's.
    struct Subtree {
        int32_t begin, end, index;
    };
    std::vector<Subtree> level{{0, n, 0}};
    while (!level.empty() && static_cast<int64_t>(level.size()) < 8 * int64_t(threads)) {
        const int64_t count = static_cast<int64_t>(level.size());
        const int inner = std::max<int>(1, threads / static_cast<int>(count));
        std::vector<Subtree> next(static_cast<size_t>(2 * count), Subtree{0, 0, -1});
        parallel_for(count, threads, 1, [&](int64_t first, int64_t last) {
            for (int64_t s = first; s < last; ++s) {
                const Subtree t = level[s];
                const int32_t mid = b.split(t.begin, t.end, t.index, inner);
                if (mid == t.end) continue;
                const int32_t second = t.index + 1 + static_cast<int32_t>(subtree_nodes(mid - t.begin).first);
                b.nodes[t.index].index = second;
                next[2 * s] = Subtree{t.begin, mid, t.index + 1};
                next[2 * s + 1] = Subtree{mid, t.end, second};
            }
        });
        next.erase(std::remove_if(next.begin(), next.end(), [](const Subtree& t) { return t.index < 0; }), next.end());
        level.swap(next);
    }
    parallel_for(static_cast<int64_t>(level.size()), threads, 1, [&](int64_t first, int64_t last) {
        for (int64_t s = first; s < last; ++s) b.build(level[s].begin, level[s].end, level[s].index);
    });
    UninitializedVector<BoundaryFace> sorted(n);
    parallel_for(n, threads, 1 << 14, [&](int64_t first, int64_t last) {
        for (int64_t i = first; i < last; ++i) sorted[i] = faces[b.order[i]];
    });
    faces.swap(sorted);
    return std::move(b.nodes);
}

UninitializedVector<BvhWideNode> widen_bvh(const UninitializedVector<BvhNode>& nodes) {
    UninitializedVector<BvhWideNode> wide;
    if (nodes.empty()) return wide;
    wide.reserve(nodes.size() / 2 + 1);
    auto set_slot = [](BvhWideNode& w, int i, const BvhNode& b) {
        for (int a = 0; a < 3; ++a) {
            w.lo[a][i] = b.lo[a];
            w.hi[a][i] = b.hi[a];
        }
    };
    // Writes the wide node over binary node `b`'s children (b itself where it is a leaf, the root
    // alone); returns its index. Depth below the binary tree's (at most 63), so recursion is bounded.
    auto build = [&](auto&& self, int32_t b) -> int32_t {
        int32_t slots[4];
        int n = 0;
        if (nodes[b].count > 0) {
            slots[n++] = b;
        } else {
            for (const int32_t c : {b + 1, nodes[b].index}) {
                if (nodes[c].count > 0) {
                    slots[n++] = c;
                } else {
                    slots[n++] = c + 1;
                    slots[n++] = nodes[c].index;
                }
            }
        }
        const int32_t index = static_cast<int32_t>(wide.size());
        wide.push_back(BvhWideNode{});
        BvhWideNode w;
        for (int i = 0; i < 4; ++i) {
            for (int a = 0; a < 3; ++a) {
                w.lo[a][i] = 3.0e38f;
                w.hi[a][i] = -3.0e38f;
            }
            w.child[i] = -1;
            w.count[i] = -1;
        }
        for (int i = 0; i < n; ++i) {
            const BvhNode& c = nodes[slots[i]];
            set_slot(w, i, c);
            if (c.count > 0) {
                w.child[i] = c.index;
                w.count[i] = c.count;
            } else {
                w.child[i] = self(self, slots[i]);
                w.count[i] = 0;
            }
        }
        wide[index] = w;
        return index;
    };
    build(build, 0);
    return wide;
}

}  // namespace tetvol
