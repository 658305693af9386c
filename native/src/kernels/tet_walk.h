// SPDX-License-Identifier: GPL-3.0-or-later
//
// One step of the tet walk: from the face a ray entered a tet through, find
// the face it leaves through, the depth and scalar there, and the next tet.
//
// State: the entry face (A, B, C) ordered so the ray sees it clockwise (all
// three edge tests negative), the tet's fourth vertex N, and the three edge
// cross products of the entry face. Of the other three faces exactly one is
// crossed outwards (kernels/ray_frame.h explains why exactly one under the
// symbolic perturbation); the signs of N x A, N x B, N x C pick it:
//   exit (N, A, B) when [N x B > 0, N x A < 0]
//   exit (N, B, C) when [N x C > 0, N x B < 0]
//   exit (N, C, A) when [N x A > 0, N x C < 0]
// Written as (N, U, V), the exit face is again clockwise for the next tet, so
// the state carries over with one new vertex per step and no orientation
// bookkeeping. Barycentric coordinates at entry and exit are ratios of the
// same cross products, so no per-tet matrices are stored.
//
// The face's three projected vertices live in fixed slots and the state
// names which slot holds A, B and C, so a step writes one slot (the dropped
// vertex's, taken over by N) instead of moving vertices around; N itself is
// carried by value, so the next step's tests need not wait for that store.
// Exit selection is arithmetic, not branches: which face a ray
// leaves through is close to random, and a mispredicted branch costs as much
// as the rest of the step.
//
// A step is two calls: walk_exit finds the exit (the caller then integrates
// the segment, and may look at the state for an isosurface hit), and
// walk_advance moves the state into the next tet.
#pragma once

#include <cstdint>

#include "../mesh/tet_topology.h"
#include "mesh_view.h"
#include "ray_frame.h"

namespace tetvol {

struct WalkState {
    int32_t tet;
    ProjVertex v[3];  // the entry face's vertices, in slots
    int32_t face[3];  // slots of A, B, C (clockwise as seen along the ray)
    ProjVertex apex;  // N, the vertex opposite the entry face
    double edge[3];   // cross2(A, B), cross2(B, C), cross2(C, A)
    float t_in;
    float f_in;
};

// Position of vertex id in a tet record (it is one of the four).
TETVOL_HD inline int32_t record_position(const TetRecord& rec, int32_t id) {
    return (rec.v[1] == id ? 1 : 0) + (rec.v[2] == id ? 2 : 0) + (rec.v[3] == id ? 3 : 0);
}

// Where a step leaves its tet: through (N, face[e], face[e + 1]), at depth
// t_out with scalar f_out; the exit point's weights of N, U = face[e] and
// V = face[e + 1]; and the two new edge products the next state needs.
struct WalkExit {
    int32_t e;
    float t_out, f_out;
    float w_apex, w_u, w_v;
    double edge_nu, edge_vn;
    bool degenerate;  // impossible sign pattern (never seen with exact signs)
};

// Depth, scalar and weights of the point where the ray crosses a clockwise
// face, from its edge cross products.
TETVOL_HD inline void face_point(const ProjVertex& a, const ProjVertex& b, const ProjVertex& c, const double edge[3],
                                 float& t, float& f, float bary[3]) {
    const float e0 = static_cast<float>(edge[0]), e1 = static_cast<float>(edge[1]), e2 = static_cast<float>(edge[2]);
    const float sum = e0 + e1 + e2;
    if (sum != 0.0f) {
        const float inv = 1.0f / sum;
        bary[0] = e1 * inv;
        bary[1] = e2 * inv;
        bary[2] = e0 * inv;
    } else {  // unreachable with exact signs; keep the walk alive regardless
        bary[0] = 1.0f;
        bary[1] = bary[2] = 0.0f;
    }
    t = bary[0] * a.z + bary[1] * b.z + bary[2] * c.z;
    f = bary[0] * a.f + bary[1] * b.f + bary[2] * c.f;
}

// Starts a walk in `tet` through its face `local_face`, given that face's
// projected vertices (clockwise) and edge cross products.
TETVOL_HD inline void walk_begin(const MeshView& m, const RayFrame& r, int32_t tet, int local_face,
                                 const ProjVertex face[3], const double edge[3], WalkState& s) {
    s.tet = tet;
    for (int i = 0; i < 3; ++i) {
        s.v[i] = face[i];
        s.face[i] = i;
        s.edge[i] = edge[i];
    }
    const int32_t apex = m.tets[tet].v[local_face];
    s.apex = project_vertex(r, m.verts[apex], apex);
    float bary[3];
    face_point(s.v[0], s.v[1], s.v[2], s.edge, s.t_in, s.f_in, bary);
}

TETVOL_HD inline int next3(int i) { return i == 2 ? 0 : i + 1; }

TETVOL_HD inline void walk_exit(const WalkState& s, WalkExit& x) {
    const ProjVertex& n = s.apex;
    const ProjVertex& a = s.v[s.face[0]];
    const ProjVertex& b = s.v[s.face[1]];
    const ProjVertex& c = s.v[s.face[2]];
    double d[3];
    d[0] = cross2(n, a);
    d[1] = cross2(n, b);
    d[2] = cross2(n, c);
    int pa, pb, pc;
    if (d[0] != 0.0 && d[1] != 0.0 && d[2] != 0.0) {  // no tie: the signs as they are
        pa = d[0] > 0.0;
        pb = d[1] > 0.0;
        pc = d[2] > 0.0;
    } else {
        pa = orient_positive(d[0], n, a);
        pb = orient_positive(d[1], n, b);
        pc = orient_positive(d[2], n, c);
    }
    // Exit case (see the header): (N, C, A) when pa & !pc, (N, B, C) when
    // pc & !pb, else (N, A, B); the cases exclude each other. All signs equal
    // cannot occur with exact signs.
    x.degenerate = pa == pb && pb == pc;
    const int e = 2 * (pa & (pc ^ 1)) + (pc & (pb ^ 1)), e1 = next3(e);
    x.e = e;
    const double du = d[e], dv = d[e1], edge_uv = s.edge[e];
    x.edge_nu = du;
    x.edge_vn = -dv;
    // Exit weights: ratios of the exit face's edge products (all <= 0 under
    // exact signs, so their float sum only vanishes when all do).
    const float e_nu = static_cast<float>(du), e_uv = static_cast<float>(edge_uv), e_vn = static_cast<float>(-dv);
    const float sum = e_nu + e_uv + e_vn;
    const bool proper = sum != 0.0f;
    const float inv = proper ? 1.0f / sum : 0.0f;
    x.w_apex = e_uv * inv;
    x.w_u = e_vn * inv;
    x.w_v = e_nu * inv;
    const ProjVertex& u = s.v[s.face[e]];
    const ProjVertex& v = s.v[s.face[e1]];
    const float t_out = x.w_apex * n.z + x.w_u * u.z + x.w_v * v.z;
    const float f_out = x.w_apex * n.f + x.w_u * u.f + x.w_v * v.f;
    x.t_out = proper && t_out > s.t_in ? t_out : s.t_in;
    x.f_out = proper ? f_out : s.f_in;
}

// Barycentric coordinates of the entry and exit points over the vertex order
// (A, B, C, N), for interpolating vertex gradients; ids receives their indices.
TETVOL_HD inline void walk_barycentrics(const WalkState& s, const WalkExit& x, float in[4], float out[4],
                                        int32_t ids[4]) {
    float t, f;
    face_point(s.v[s.face[0]], s.v[s.face[1]], s.v[s.face[2]], s.edge, t, f, in);
    in[3] = 0.0f;
    const int e = x.e, e1 = next3(e), e2 = next3(e1);
    out[e] = x.w_u;
    out[e1] = x.w_v;
    out[e2] = 0.0f;
    out[3] = x.w_apex;
    for (int k = 0; k < 3; ++k) ids[k] = s.v[s.face[k]].id;
    ids[3] = s.apex.id;
}

// LeftMeshForGood: the exit face's plane has the whole mesh behind it (see
// kBoundaryFinal), so the ray cannot come back and needs no re-entry query.
enum class StepResult : int32_t { Inside = 0, LeftMesh = 1, LeftMeshForGood = 2 };

// Moves into the neighbour across the exit face. When it leaves the mesh only
// t_in and f_in change; they hold the exit.
TETVOL_HD inline StepResult walk_advance(const MeshView& m, const RayFrame& r, const WalkExit& x, WalkState& s) {
    const int e = x.e, e1 = next3(e), e2 = next3(e1);
    const int32_t slot_u = s.face[e], slot_v = s.face[e1], slot_x = s.face[e2];
    const double edge_uv = s.edge[e];
    s.t_in = x.t_out;
    s.f_in = x.f_out;
    // The neighbour across the exit face is the one opposite the dropped vertex.
    const TetRecord& here = m.tets[s.tet];
    const int32_t next = here.nb[record_position(here, s.v[slot_x].id)];
    if (next < 0) return next == kBoundaryFinal ? StepResult::LeftMeshForGood : StepResult::LeftMesh;
    s.tet = face_ref_tet(next);
    const int32_t apex = m.tets[s.tet].v[face_ref_face(next)];
    // New entry face (N, U, V): N takes the dropped vertex's slot.
    s.v[slot_x] = s.apex;
    s.face[0] = slot_x;
    s.face[1] = slot_u;
    s.face[2] = slot_v;
    s.edge[0] = x.edge_nu;
    s.edge[1] = edge_uv;
    s.edge[2] = x.edge_vn;
    s.apex = project_vertex(r, m.verts[apex], apex);
    return StepResult::Inside;
}

}  // namespace tetvol
