// SPDX-License-Identifier: GPL-3.0-or-later
#include "bvh_build.h"

#include <algorithm>
#include <cstdint>

namespace tetvol {

namespace {

// Per face its box (computed once: a node's box is the union of its faces')
// and its centroid, the split key.
struct FaceBox {
    float lo[3], hi[3], centroid[3];
};

struct Builder {
    std::vector<BoundaryFace>& faces;
    const Vec3f* positions;
    float pad;
    std::vector<FaceBox> boxes;
    std::vector<int32_t> order;
    std::vector<BvhNode> nodes;

    void face_bounds(int32_t begin, int32_t end, float lo[3], float hi[3]) const {
        for (int a = 0; a < 3; ++a) {
            lo[a] = 3.0e38f;
            hi[a] = -3.0e38f;
        }
        for (int32_t i = begin; i < end; ++i) {
            const FaceBox& b = boxes[order[i]];
            for (int a = 0; a < 3; ++a) {
                lo[a] = std::min(lo[a], b.lo[a]);
                hi[a] = std::max(hi[a], b.hi[a]);
            }
        }
        for (int a = 0; a < 3; ++a) {
            lo[a] -= pad;
            hi[a] += pad;
        }
    }

    int32_t build(int32_t begin, int32_t end) {
        const int32_t index = static_cast<int32_t>(nodes.size());
        nodes.emplace_back();
        BvhNode node;
        face_bounds(begin, end, node.lo, node.hi);
        if (end - begin <= kBvhLeafSize) {
            node.index = begin;
            node.count = end - begin;
            nodes[index] = node;
            return index;
        }
        float clo[3] = {3.0e38f, 3.0e38f, 3.0e38f}, chi[3] = {-3.0e38f, -3.0e38f, -3.0e38f};
        for (int32_t i = begin; i < end; ++i)
            for (int a = 0; a < 3; ++a) {
                clo[a] = std::min(clo[a], boxes[order[i]].centroid[a]);
                chi[a] = std::max(chi[a], boxes[order[i]].centroid[a]);
            }
        int axis = 0;
        for (int a = 1; a < 3; ++a)
            if (chi[a] - clo[a] > chi[axis] - clo[axis]) axis = a;
        const int32_t mid = begin + (end - begin) / 2;
        std::nth_element(order.begin() + begin, order.begin() + mid, order.begin() + end, [&](int32_t x, int32_t y) {
            const float cx = boxes[x].centroid[axis], cy = boxes[y].centroid[axis];
            return cx != cy ? cx < cy : x < y;
        });
        build(begin, mid);
        const int32_t second = build(mid, end);
        node.index = second;
        node.count = -axis;
        nodes[index] = node;
        return index;
    }
};

}  // namespace

std::vector<BvhNode> build_face_bvh(std::vector<BoundaryFace>& faces, const Vec3f* positions, float pad) {
    Builder b{faces, positions, pad, {}, {}, {}};
    const int32_t n = static_cast<int32_t>(faces.size());
    if (n == 0) return {};
    b.boxes.resize(n);
    b.order.resize(n);
    for (int32_t i = 0; i < n; ++i) {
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
        b.order[i] = i;
    }
    b.nodes.reserve(2 * (n / kBvhLeafSize + 1));
    b.build(0, n);
    std::vector<BoundaryFace> sorted(n);
    for (int32_t i = 0; i < n; ++i) sorted[i] = faces[b.order[i]];
    faces.swap(sorted);
    return std::move(b.nodes);
}

}  // namespace tetvol
