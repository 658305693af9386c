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
#pragma once

#include <cstdint>

#include "../mesh/tet_topology.h"
#include "mesh_view.h"
#include "ray_frame.h"

namespace tetvol {

struct WalkState {
    int32_t tet;
    TetRecord rec;
    ProjVertex face[3];  // entry face A, B, C, clockwise as seen along the ray
    double edge[3];      // cross2(A, B), cross2(B, C), cross2(C, A)
    ProjVertex apex;     // N, the vertex opposite the entry face
    float t_in;
    float f_in;
};

// What one step crossed, with what an isosurface hit needs to interpolate
// vertex gradients: barycentric weights at entry over (A, B, C) and at exit
// over (A, B, C, N), both for the vertex order ids[0..3] = A, B, C, N.
struct Segment {
    float t0, t1;
    float f0, f1;
    int32_t tet;
    int32_t ids[4];
    float bary_in[3];
    float bary_out[4];
};

// Entry-face depth and scalar from its edge cross products.
TETVOL_HD inline void face_point(const ProjVertex face[3], const double edge[3], float& t, float& f, float bary[3]) {
    const double sum = edge[0] + edge[1] + edge[2];
    if (sum != 0.0) {
        const double inv = 1.0 / sum;
        bary[0] = static_cast<float>(edge[1] * inv);
        bary[1] = static_cast<float>(edge[2] * inv);
        bary[2] = static_cast<float>(edge[0] * inv);
    } else {  // unreachable with exact signs; keep the walk alive regardless
        bary[0] = 1.0f;
        bary[1] = bary[2] = 0.0f;
    }
    t = bary[0] * face[0].z + bary[1] * face[1].z + bary[2] * face[2].z;
    f = bary[0] * face[0].f + bary[1] * face[1].f + bary[2] * face[2].f;
}

// Starts a walk in `tet` through its face `local_face` whose projected
// vertices (clockwise, as found by the boundary query or the eye-tet test) and
// edge cross products are given.
TETVOL_HD inline void walk_begin(const MeshView& m, const RayFrame& r, int32_t tet, int local_face,
                                 const ProjVertex face[3], const double edge[3], WalkState& s) {
    s.tet = tet;
    s.rec = m.tets[tet];
    for (int i = 0; i < 3; ++i) {
        s.face[i] = face[i];
        s.edge[i] = edge[i];
    }
    const int32_t apex = s.rec.v[local_face];
    s.apex = project_vertex(r, m.verts[apex], apex);
    float bary[3];
    face_point(s.face, s.edge, s.t_in, s.f_in, bary);
}

enum class StepResult : int32_t { Inside = 0, LeftMesh = 1 };

// Advances one tet. Fills seg; returns LeftMesh when the exit face is on the
// boundary (then s is unchanged except for t_in/f_in, which hold the exit).
// degenerate counts steps whose sign pattern was impossible (never observed
// with exact signs; kept as a guard and a statistic).
TETVOL_HD inline StepResult walk_step(const MeshView& m, const RayFrame& r, WalkState& s, Segment& seg,
                                      uint32_t& degenerate) {
    const ProjVertex& n = s.apex;
    const double d[3] = {cross2(n, s.face[0]), cross2(n, s.face[1]), cross2(n, s.face[2])};
    const unsigned code = (orient_positive(d[0], n, s.face[0]) ? 1u : 0u) |
                          (orient_positive(d[1], n, s.face[1]) ? 2u : 0u) |
                          (orient_positive(d[2], n, s.face[2]) ? 4u : 0u);
    // Exit case e: the exit face is (N, face[e], face[e+1]); see the header.
    constexpr int8_t exit_case[8] = {0, 2, 0, 2, 1, 1, 0, 0};
    degenerate += (code == 0u || code == 7u) ? 1u : 0u;
    const int e = exit_case[code];
    const int e1 = e == 2 ? 0 : e + 1;
    const int e2 = e1 == 2 ? 0 : e1 + 1;
    const ProjVertex u = s.face[e];
    const ProjVertex v = s.face[e1];
    const int32_t dropped = s.face[e2].id;

    const double edge_nu = d[e];
    const double edge_uv = s.edge[e];
    const double edge_vn = -d[e1];
    const double sum = edge_nu + edge_uv + edge_vn;
    float wn, wu, wv;
    if (sum != 0.0) {
        const double inv = 1.0 / sum;
        wn = static_cast<float>(edge_uv * inv);
        wu = static_cast<float>(edge_vn * inv);
        wv = static_cast<float>(edge_nu * inv);
    } else {
        wn = wu = wv = 0.0f;
    }
    float t_out = sum != 0.0 ? wn * n.z + wu * u.z + wv * v.z : s.t_in;
    const float f_out = sum != 0.0 ? wn * n.f + wu * u.f + wv * v.f : s.f_in;
    t_out = t_out > s.t_in ? t_out : s.t_in;

    seg.t0 = s.t_in;
    seg.t1 = t_out;
    seg.f0 = s.f_in;
    seg.f1 = f_out;
    seg.tet = s.tet;
    seg.ids[0] = s.face[0].id;
    seg.ids[1] = s.face[1].id;
    seg.ids[2] = s.face[2].id;
    seg.ids[3] = n.id;
    {
        const double in_sum = s.edge[0] + s.edge[1] + s.edge[2];
        const double inv = in_sum != 0.0 ? 1.0 / in_sum : 0.0;
        seg.bary_in[0] = static_cast<float>(s.edge[1] * inv);
        seg.bary_in[1] = static_cast<float>(s.edge[2] * inv);
        seg.bary_in[2] = static_cast<float>(s.edge[0] * inv);
    }
    seg.bary_out[e] = wu;
    seg.bary_out[e1] = wv;
    seg.bary_out[e2] = 0.0f;
    seg.bary_out[3] = wn;

    // The neighbour across the exit face is the one opposite the dropped vertex.
    const int32_t* vid = s.rec.v;
    const int slot = (vid[1] == dropped ? 1 : 0) + (vid[2] == dropped ? 2 : 0) + (vid[3] == dropped ? 3 : 0);
    const int32_t next = s.rec.nb[slot];
    s.t_in = t_out;
    s.f_in = f_out;
    if (next == kNoNeighbor) return StepResult::LeftMesh;

    s.tet = face_ref_tet(next);
    s.rec = m.tets[s.tet];
    const int32_t apex = s.rec.v[face_ref_face(next)];
    s.face[0] = n;
    s.face[1] = u;
    s.face[2] = v;
    s.edge[0] = edge_nu;
    s.edge[1] = edge_uv;
    s.edge[2] = edge_vn;
    s.apex = project_vertex(r, m.verts[apex], apex);
    return StepResult::Inside;
}

}  // namespace tetvol
