// SPDX-License-Identifier: GPL-3.0-or-later
#include "bvh_build.h"

#include <algorithm>
#include <cstdint>
#include <utility>
#include <vector>

#include "../common/parallel.h"
#include "../common/uninitialized_vector.h"

namespace tetvol {

namespace {

// Per face its box (computed once: a node's box is the union of its faces')
// and its centroid, the split key.
struct FaceBox {
    float lo[3], hi[3], centroid[3];
};

// From this depth on nodes split at the median (so the tree stays within the
// traversal's stack whatever the faces: 2^31 faces take 31 median levels).
constexpr int kMiddleDepth = 28;

struct Box {
    float lo[3], hi[3];
    static Box empty() {
        Box b;
        for (int a = 0; a < 3; ++a) {
            b.lo[a] = 3.0e38f;
            b.hi[a] = -3.0e38f;
        }
        return b;
    }
    void extend(const float plo[3], const float phi[3]) {
        for (int a = 0; a < 3; ++a) {
            lo[a] = std::min(lo[a], plo[a]);
            hi[a] = std::max(hi[a], phi[a]);
        }
    }
};

// The node written for faces [begin, end) and, for an interior node, where its faces split.
struct Split {
    BvhNode node;
    int32_t mid;  // end for a leaf
};

struct Builder {
    float pad;
    UninitializedVector<FaceBox> boxes;
    UninitializedVector<int32_t> order;

    struct Bounds {
        Box box, centroids;
    };
    static Bounds join(Bounds b, const Bounds& o) {
        b.box.extend(o.box.lo, o.box.hi);
        b.centroids.extend(o.centroids.lo, o.centroids.hi);
        return b;
    }
    Bounds extend(int64_t begin, int64_t end) const {
        Bounds b{Box::empty(), Box::empty()};
        for (int64_t i = begin; i < end; ++i) {
            const FaceBox& f = boxes[order[i]];
            b.box.extend(f.lo, f.hi);
            b.centroids.extend(f.centroid, f.centroid);
        }
        return b;
    }

    // Over faces [begin, end) the node's box and its split, on the longest
    // axis of the faces' centroids: at the middle of their range (a partition,
    // cheaper than a median's selection, and it follows where the surface is),
    // else, where that leaves a side empty or from kMiddleDepth on, at their
    // median (the lower face first on ties). The faces are reordered about the
    // split. Only the bounds run in parallel, by exact min and max, so no
    // split depends on `threads`.
    Split split(int32_t begin, int32_t end, int depth, int threads) {
        Split out;
        BvhNode& node = out.node;
        auto chunk = [&](int64_t first, int64_t last) { return extend(begin + first, begin + last); };
        const Bounds bounds = threads <= 1 ? extend(begin, end)
                                           : parallel_reduce(end - begin, threads, 1 << 15,
                                                             Bounds{Box::empty(), Box::empty()}, chunk, join);
        for (int a = 0; a < 3; ++a) {
            node.lo[a] = bounds.box.lo[a] - pad;
            node.hi[a] = bounds.box.hi[a] + pad;
        }
        if (end - begin <= kBvhLeafSize) {
            node.index = begin;
            node.count = end - begin;
            out.mid = end;
            return out;
        }
        const float* clo = bounds.centroids.lo;
        const float* chi = bounds.centroids.hi;
        int axis = 0;
        for (int a = 1; a < 3; ++a)
            if (chi[a] - clo[a] > chi[axis] - clo[axis]) axis = a;
        int32_t mid = end;
        if (depth < kMiddleDepth && chi[axis] > clo[axis]) {
            const float middle = 0.5f * (clo[axis] + chi[axis]);
            mid = static_cast<int32_t>(std::partition(order.begin() + begin, order.begin() + end,
                                                      [&](int32_t f) { return boxes[f].centroid[axis] < middle; }) -
                                       order.begin());
        }
        if (mid == begin || mid == end) {
            mid = begin + (end - begin) / 2;
            std::nth_element(order.begin() + begin, order.begin() + mid, order.begin() + end,
                             [&](int32_t x, int32_t y) {
                                 const float cx = boxes[x].centroid[axis], cy = boxes[y].centroid[axis];
                                 return cx != cy ? cx < cy : x < y;
                             });
        }
        node.count = -axis;
        out.mid = mid;
        return out;
    }

    // The subtree over [begin, end) appended to `nodes` depth first; its
    // second children's indices count from nodes' start.
    void build(int32_t begin, int32_t end, int depth, std::vector<BvhNode>& nodes) {
        const Split s = split(begin, end, depth, 1);
        const size_t index = nodes.size();
        nodes.push_back(s.node);
        if (s.mid == end) return;
        build(begin, s.mid, depth + 1, nodes);
        nodes[index].index = static_cast<int32_t>(nodes.size());
        build(s.mid, end, depth + 1, nodes);
    }
};

}  // namespace

UninitializedVector<BvhNode> build_face_bvh(UninitializedVector<BoundaryFace>& faces, const Vec3f* positions,
                                            float pad, int threads) {
    Builder b{pad, {}, {}};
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
    // The top levels one level at a time, each level's nodes in parallel
    // (the root's bounds too), until there are subtrees enough to balance the
    // threads (a middle split's halves are uneven); then those subtrees in
    // parallel, each into its own nodes; then all in depth-first order. Every split is the serial build's, so the tree and the face
    // order do not depend on the threads.
    struct Top {
        int32_t begin, end, depth;
        BvhNode node;
        int32_t first = -1, second = -1;  // children in `tops`, for an interior top node
        int32_t subtree = -1;             // else its subtree's index in `subtrees`
    };
    std::vector<Top> tops{{0, n, 0, BvhNode{}}};
    std::vector<int32_t> level{0};
    std::vector<int32_t> leaves;  // tops built as subtrees
    while (!level.empty()) {
        if (static_cast<int64_t>(level.size() + leaves.size()) >= 8 * int64_t(threads)) {
            leaves.insert(leaves.end(), level.begin(), level.end());
            break;
        }
        const int64_t count = static_cast<int64_t>(level.size());
        const int inner = std::max<int>(1, threads / static_cast<int>(count));
        std::vector<Split> splits(static_cast<size_t>(count));
        parallel_for(count, threads, 1, [&](int64_t first, int64_t last) {
            for (int64_t s = first; s < last; ++s) {
                const Top& t = tops[level[s]];
                splits[s] = b.split(t.begin, t.end, t.depth, inner);
            }
        });
        std::vector<int32_t> next;
        for (int64_t s = 0; s < count; ++s) {
            const int32_t id = level[s];
            tops[id].node = splits[s].node;
            const Top t = tops[id];
            if (splits[s].mid == t.end) continue;  // a leaf
            const int32_t first = static_cast<int32_t>(tops.size());
            tops.push_back(Top{t.begin, splits[s].mid, t.depth + 1, BvhNode{}});
            tops.push_back(Top{splits[s].mid, t.end, t.depth + 1, BvhNode{}});
            tops[id].first = first;
            tops[id].second = first + 1;
            next.push_back(first);
            next.push_back(first + 1);
        }
        level.swap(next);
    }
    std::vector<std::vector<BvhNode>> subtrees(leaves.size());
    for (size_t s = 0; s < leaves.size(); ++s) tops[leaves[s]].subtree = static_cast<int32_t>(s);
    parallel_for(static_cast<int64_t>(leaves.size()), threads, 1, [&](int64_t first, int64_t last) {
        for (int64_t s = first; s < last; ++s) {
            const Top& t = tops[leaves[s]];
            b.build(t.begin, t.end, t.depth, subtrees[s]);
        }
    });
    size_t total = 0;
    for (const Top& t : tops) total += t.subtree >= 0 ? subtrees[t.subtree].size() : (t.first >= 0 ? 1 : 0);
    // Tops that split into no subtree and no children are leaves of the top levels.
    for (const Top& t : tops) total += (t.subtree < 0 && t.first < 0) ? 1 : 0;
    UninitializedVector<BvhNode> nodes(total);
    size_t written = 0;
    auto emit = [&](auto&& self, int32_t id) -> void {
        const Top& t = tops[id];
        if (t.subtree >= 0) {
            const std::vector<BvhNode>& sub = subtrees[t.subtree];
            const int32_t offset = static_cast<int32_t>(written);
            for (BvhNode node : sub) {
                if (node.count <= 0) node.index += offset;
                nodes[written++] = node;
            }
            return;
        }
        const size_t index = written++;
        nodes[index] = t.node;
        if (t.first < 0) return;
        self(self, t.first);
        nodes[index].index = static_cast<int32_t>(written);
        self(self, t.second);
    };
    emit(emit, 0);
    UninitializedVector<BoundaryFace> sorted(n);
    parallel_for(n, threads, 1 << 14, [&](int64_t first, int64_t last) {
        for (int64_t i = first; i < last; ++i) sorted[i] = faces[b.order[i]];
    });
    faces.swap(sorted);
    return nodes;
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
