// SPDX-License-Identifier: GPL-3.0-or-later
//
// Where a ray enters the mesh: the nearest boundary face, past a given depth,
// through which the ray goes inwards. A BVH over the boundary faces finds it
// for the first entry and for every re-entry (non-convex meshes, holes,
// cavities, hanging faces, several components).
//
// The face test is the walk's own test (kernels/ray_frame.h): a face is entered
// when its outward-ordered vertices project clockwise around the ray, all
// three edges decided by the exact, perturbed orientation. So the query and
// the walk can never disagree about whether a ray passes a face or its edge.
#pragma once

#include <cstdint>
#if defined(__SSE2__) && !defined(__CUDA_ARCH__)
#include <emmintrin.h>
#endif

#include "mesh_view.h"
#include "ray_frame.h"
#include "tet_walk.h"

namespace tetvol {

struct EntryHit {
    int32_t face = -1;  // index into MeshView::faces
    float t = 0.0f;
    ProjVertex verts[3];
    float edge[3];
};

// Tests one boundary face; on an inward crossing fills the projected vertices,
// edge cross products and depth. Otherwise, when `outside_edge` is given, it
// receives an edge the ray passes outside of (-1 if none: the face is
// crossed outwards).
TETVOL_HD inline bool entry_face_test(const MeshView& m, const RayFrame& r, int32_t face, EntryHit& out,
                                      int* outside_edge = nullptr) {
    const BoundaryFace& bf = m.faces[face];
    ProjVertex p[3];
    for (int i = 0; i < 3; ++i) p[i] = project_vertex(r, m.verts[bf.v[i]], bf.v[i]);
    float e[3];
    for (int i = 0; i < 3; ++i) {
        const EdgeTest<Scalar> edge = edge_test<Scalar>(p[i], p[i == 2 ? 0 : i + 1]);
        if (edge.positive) {
            if (outside_edge) *outside_edge = i;
            return false;
        }
        e[i] = edge.value;
    }
    float t, f, bary[3];
    face_point(p[0], p[1], p[2], e[0], e[1], e[2], t, f, bary);
    out.face = face;
    out.t = t;
    for (int i = 0; i < 3; ++i) {
        out.verts[i] = p[i];
        out.edge[i] = e[i];
    }
    return true;
}

// Walks over the boundary surface from face `start` towards the ray: while
// the ray passes outside an edge of the current face, step to the boundary
// face across that edge. On the front of the mesh the projected faces tile
// the image plane, so from the previous ray's entry face this reaches the
// new entry in a step or two; on a silhouette it may wander, hence the cap.
// Only a hint: the answer is checked like any BVH candidate.
TETVOL_HD inline bool walk_to_entry(const MeshView& m, const RayFrame& r, int32_t start, float t_min, float t_after,
                                    EntryHit& hit, uint32_t& tests) {
    constexpr int kMaxSteps = 8;
    int32_t face = start, previous = -1;
    for (int step = 0; step < kMaxSteps && face >= 0; ++step) {
        ++tests;
        int edge = -1;
        if (entry_face_test(m, r, face, hit, &edge)) return hit.t >= t_min && hit.t > t_after;
        if (m.face_adjacent == nullptr) return false;
        int32_t next = m.face_adjacent[3 * face + edge];
        if (next == previous) {  // back and forth across one edge: try the face's next edge
            const int other = edge == 2 ? 0 : edge + 1;
            next = m.face_adjacent[3 * face + other];
        }
        previous = face;
        face = next;
    }
    return false;
}

struct RayBox {
    Vec3f o;
    Vec3f inv_d;
};

// Slab tests of a wide node's four boxes against the ray over [t_lo, t_hi],
// conservative: each far distance grows by 3 ulps of itself (pbrt's
// 1 + 2 gamma(3) bound on the rounding of the slab distances) and NaNs from
// 0 * inf leave an axis unconstrained. Returns the slots hit as bits (empty
// slots never) and each slot's entry distance in t_near.
TETVOL_HD inline uint32_t wide_node_hits_portable(const BvhWideNode& node, const RayBox& ray, float t_lo, float t_hi,
                                                  float t_near[4]) {
    const float o[3] = {ray.o.x, ray.o.y, ray.o.z};
    const float inv[3] = {ray.inv_d.x, ray.inv_d.y, ray.inv_d.z};
    float lo[4], hi[4];
    for (int i = 0; i < 4; ++i) {
        lo[i] = t_lo;
        hi[i] = t_hi;
    }
    for (int a = 0; a < 3; ++a)
        for (int i = 0; i < 4; ++i) {
            const float t0 = (node.lo[a][i] - o[a]) * inv[a];
            const float t1 = (node.hi[a][i] - o[a]) * inv[a];
            const float near_t = t0 > t1 ? t1 : t0;
            float far_t = t0 > t1 ? t0 : t1;
            // Scaling (not adding |far| eps) keeps infinities of axis-parallel rays infinite.
            far_t *= far_t > 0.0f ? 1.0f + 6.0f * 5.96046448e-8f : 1.0f - 6.0f * 5.96046448e-8f;
            lo[i] = near_t > lo[i] ? near_t : lo[i];
            hi[i] = far_t < hi[i] ? far_t : hi[i];
        }
    uint32_t hits = 0;
    for (int i = 0; i < 4; ++i) {
        t_near[i] = lo[i];
        hits |= (lo[i] <= hi[i] && node.count[i] >= 0) ? 1u << i : 0u;
    }
    return hits;
}

// The same, four-wide in SSE on the CPU (bit for bit: core test
// wide_node_tests_agree): min(t1, t0) is t0 > t1 ? t1 : t0 and max(t0, t1) is
// t0 > t1 ? t0 : t1, NaNs included, as are the bounds' max and min.
TETVOL_HD inline uint32_t wide_node_hits(const BvhWideNode& node, const RayBox& ray, float t_lo, float t_hi,
                                         float t_near[4]) {
#if defined(__SSE2__) && !defined(__CUDA_ARCH__)
    const float o[3] = {ray.o.x, ray.o.y, ray.o.z};
    const float inv[3] = {ray.inv_d.x, ray.inv_d.y, ray.inv_d.z};
    __m128 lo4 = _mm_set1_ps(t_lo), hi4 = _mm_set1_ps(t_hi);
    const __m128 grow = _mm_set1_ps(1.0f + 6.0f * 5.96046448e-8f), shrink = _mm_set1_ps(1.0f - 6.0f * 5.96046448e-8f);
    for (int a = 0; a < 3; ++a) {
        const __m128 oa = _mm_set1_ps(o[a]), ia = _mm_set1_ps(inv[a]);
        const __m128 t0 = _mm_mul_ps(_mm_sub_ps(_mm_load_ps(node.lo[a]), oa), ia);
        const __m128 t1 = _mm_mul_ps(_mm_sub_ps(_mm_load_ps(node.hi[a]), oa), ia);
        const __m128 near_t = _mm_min_ps(t1, t0);
        __m128 far_t = _mm_max_ps(t0, t1);
        const __m128 positive = _mm_cmpgt_ps(far_t, _mm_setzero_ps());
        far_t = _mm_mul_ps(far_t, _mm_or_ps(_mm_and_ps(positive, grow), _mm_andnot_ps(positive, shrink)));
        lo4 = _mm_max_ps(near_t, lo4);
        hi4 = _mm_min_ps(far_t, hi4);
    }
    _mm_storeu_ps(t_near, lo4);
    const __m128i used = _mm_cmpgt_epi32(_mm_load_si128(reinterpret_cast<const __m128i*>(node.count)),
                                         _mm_set1_epi32(-1));
    return static_cast<uint32_t>(_mm_movemask_ps(_mm_and_ps(_mm_cmple_ps(lo4, hi4), _mm_castsi128_ps(used))));
#else
    return wide_node_hits_portable(node, ray, t_lo, t_hi, t_near);
#endif
}

// Nearest inward boundary crossing with depth >= t_min and > t_after (the
// second bound keeps a re-entry from finding the face the ray last entered
// through). Ties go to the lower face index so the answer is deterministic
// (the traversal order only decides how soon it is found). `hint` is a face
// to test first (the previous ray's entry, or -1): when it is crossed, its
// depth bounds the search from the start. tests counts face tests, for
// statistics.
TETVOL_HD inline bool find_entry(const MeshView& m, const RayFrame& r, float t_min, float t_after, float slack,
                                 int32_t hint, EntryHit& best, uint32_t& tests) {
    if (m.num_nodes == 0) return false;
    const float lo_bound = (t_min > t_after ? t_min : t_after) - slack;
    float best_t = 3.0e38f;
    bool found = false;
    if (hint >= 0 && hint < m.num_faces && walk_to_entry(m, r, hint, t_min, t_after, best, tests)) {
        // A line crosses the boundary of a convex mesh inwards at most once.
        if (m.convex) return true;
        best_t = best.t;
        hint = best.face;
        found = true;
    }
    RayBox box;
    box.o = r.o;
    box.inv_d = Vec3f{1.0f / r.dir.x, 1.0f / r.dir.y, 1.0f / r.dir.z};
    // Wide nodes to visit, each with its box's entry distance, nearest on top.
    // A visit pushes at most three more than it pops, over a depth of at most
    // 32 (the binary tree's 63, two levels a node).
    constexpr int kStack = 100;
    int32_t stack_node[kStack];
    float stack_t[kStack];
    int top = 0;
    stack_node[top] = 0;
    stack_t[top++] = -3.0e38f;
    while (top > 0) {
        --top;
        if (stack_t[top] > best_t + slack) continue;  // a nearer crossing was found since it was pushed
        const BvhWideNode& node = m.nodes[stack_node[top]];
        float t_near[4];
        const uint32_t hits = wide_node_hits(node, box, lo_bound, best_t + slack, t_near);
        // Leaves at once; then the inner nodes hit, pushed farthest first.
        int32_t inner[4];
        int n_inner = 0;
        for (int i = 0; i < 4; ++i) {
            if (!((hits >> i) & 1u)) continue;
            if (node.count[i] == 0) {
                inner[n_inner++] = i;
                continue;
            }
            for (int32_t f = node.child[i]; f < node.child[i] + node.count[i]; ++f) {
                EntryHit hit;
                ++tests;
                if (f == hint || !entry_face_test(m, r, f, hit)) continue;
                if (!(hit.t >= t_min) || !(hit.t > t_after)) continue;
                if (hit.t < best_t || (hit.t == best_t && f < best.face)) {
                    best = hit;
                    best_t = hit.t;
                    found = true;
                    if (m.convex) return true;  // the only inward crossing
                }
            }
        }
        for (int j = 1; j < n_inner; ++j)  // by entry distance, farthest first
            for (int k = j; k > 0 && t_near[inner[k - 1]] < t_near[inner[k]]; --k) {
                const int tmp = inner[k];
                inner[k] = inner[k - 1];
                inner[k - 1] = tmp;
            }
        for (int j = 0; j < n_inner; ++j) {
            const int i = inner[j];
            if (t_near[i] > best_t + slack || top >= kStack) continue;  // (the stack cannot fill: see above)
            stack_node[top] = node.child[i];
            stack_t[top++] = t_near[i];
        }
    }
    return found;
}

// Starts a walk through the boundary face `hit` found: the tet's vertex
// opposite it is its XOR word without the face's three (kernels/mesh_view.h).
TETVOL_HD inline void walk_begin_at_boundary(const MeshView& m, const RayFrame& r, const EntryHit& hit, WalkState& s) {
    const int32_t tet = face_ref_tet(m.faces[hit.face].face_ref);
    const int32_t apex = m.vertex_xor[tet] ^ hit.verts[0].id ^ hit.verts[1].id ^ hit.verts[2].id;
    walk_begin(m, r, tet, apex, hit.verts, hit.edge, s);
}

}  // namespace tetvol
