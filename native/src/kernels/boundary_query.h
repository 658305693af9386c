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

// Slab test, conservative: the far distance grows by 3 ulps of itself (pbrt's
// 1 + 2 gamma(3) bound on the rounding of the slab distances) and NaNs from
// 0 * inf leave an axis unconstrained.
TETVOL_HD inline bool box_overlaps(const BvhNode& node, const RayBox& ray, float t_lo, float t_hi) {
    const float o[3] = {ray.o.x, ray.o.y, ray.o.z};
    const float inv[3] = {ray.inv_d.x, ray.inv_d.y, ray.inv_d.z};
    for (int a = 0; a < 3; ++a) {
        float t_near = (node.lo[a] - o[a]) * inv[a];
        float t_far = (node.hi[a] - o[a]) * inv[a];
        if (t_near > t_far) {
            const float tmp = t_near;
            t_near = t_far;
            t_far = tmp;
        }
        // Scaling (not adding |t_far| eps) keeps infinities of axis-parallel rays infinite.
        t_far *= t_far > 0.0f ? 1.0f + 6.0f * 5.96046448e-8f : 1.0f - 6.0f * 5.96046448e-8f;
        t_lo = t_near > t_lo ? t_near : t_lo;
        t_hi = t_far < t_hi ? t_far : t_hi;
        if (t_lo > t_hi) return false;
    }
    return true;
}

// Nearest inward boundary crossing with depth >= t_min and > t_after (the
// second bound keeps a re-entry from finding the face the ray last entered
// through). Ties go to the lower face index so the answer is deterministic.
// `hint` is a face to test first (the previous ray's entry, or -1): when it is
// crossed, its depth bounds the search from the start. tests counts face
// tests, for statistics.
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
    int32_t stack[64];
    int top = 0;
    stack[top++] = 0;
    while (top > 0) {
        const int32_t index = stack[--top];
        const BvhNode& node = m.nodes[index];
        if (!box_overlaps(node, box, lo_bound, best_t + slack)) continue;
        if (node.count > 0) {
            for (int32_t f = node.index; f < node.index + node.count; ++f) {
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
        } else {
            const int axis = -node.count;
            const float dir = axis == 0 ? r.dir.x : (axis == 1 ? r.dir.y : r.dir.z);
            const int32_t first = index + 1, second = node.index;
            // Push the far child first so the near one is visited next.
            if (top + 2 > 64) continue;  // cannot happen for a tree of depth < 63
            if (dir >= 0.0f) {
                stack[top++] = second;
                stack[top++] = first;
            } else {
                stack[top++] = first;
                stack[top++] = second;
            }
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
