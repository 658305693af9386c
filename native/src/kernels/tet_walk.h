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
// same cross products, so no per-tet matrices are stored; and since the state
// holds all four vertex indices of the tet, the topology only needs, per face,
// the next tet, and per tet the XOR of its vertex indices, from which the new
// vertex follows (kernels/mesh_view.h).
//
// The choice among the three exits is made with selects, not branches: which
// face a ray leaves through is close to random, and a mispredicted branch
// costs as much as the rest of the step. The same code serves one ray or
// eight side by side (kernels/lanes.h).
//
// A step is two calls that fill the next state beside the current one (the
// caller swaps them): walk_exit finds the exit and writes the next entry
// face, the caller integrates the segment (and may look at the current state
// for an isosurface hit), and walk_advance loads and projects the next tet's
// new vertex. Writing the next face straight into its place, rather than into
// the exit and then copying, spares the eight-wide packets a fifth of their
// memory traffic.
#pragma once

#include <cstdint>

#include "../mesh/tet_topology.h"
#include "mesh_view.h"
#include "ray_frame.h"

namespace tetvol {

template <class L>
struct WalkStateT {
    typename L::I tet;
    ProjVertexT<L> a, b, c;          // entry face, clockwise as seen along the ray
    ProjVertexT<L> n;                // the vertex opposite the entry face
    typename L::F e_ab, e_bc, e_ca;  // A x B, B x C, C x A (float; weights only)
    typename L::F t_in, f_in;
};
using WalkState = WalkStateT<Scalar>;
// Its fields (kernels/ray_frame.h, TETVOL_PROJ_VERTEX_FIELDS).
#define TETVOL_WALK_STATE_FIELDS(X)                                                                       \
    X(lane, tet) X(vertex, a) X(vertex, b) X(vertex, c) X(vertex, n) X(lane, e_ab) X(lane, e_bc) X(lane, e_ca) \
    X(lane, t_in) X(lane, f_in)

// Where a step leaves its tet: through (N, U, V), U and V being two of A, B,
// C (X the third, which the step drops), at depth t_out with scalar f_out.
// (N, U, V) itself goes into the next state.
template <class L>
struct WalkExitT {
    typename L::I x_id;                       // vertex index of X
    typename L::F w_apex, w_u, w_v;           // exit point weights of N, U, V
    typename L::F t_out, f_out;
    typename L::I u_index;                    // 0, 1, 2: U is A, B or C (for barycentrics)
    typename L::M degenerate;                 // impossible sign pattern (never seen with exact signs)
};
using WalkExit = WalkExitT<Scalar>;

template <class L>
TETVOL_HD TETVOL_INLINE ProjVertexT<L> select(typename L::M m, const ProjVertexT<L>& p, const ProjVertexT<L>& q) {
    return ProjVertexT<L>{select(m, p.x, q.x), select(m, p.y, q.y), select(m, p.z, q.z), select(m, p.f, q.f),
                          select(m, p.id, q.id)};
}

// The scalar at a point of a face with vertex values f0, f1, f2 and weights
// w0, w1, w2 (>= 0, summing to 1 up to rounding): f_p + w_q (f_q - f_p) +
// w_r (f_r - f_p), p being the vertex of largest weight. Then the value is
// exactly the common one wherever the point's own simplex has equal values:
// a face of equal values (the differences vanish), an edge of equal values
// with the third weight zero (p is on the edge), a vertex (the other weights
// zero); a plain weighted sum is off by the rounding of the weights' sum.
// And it never leaves the face's range (w_q + w_r <= 2/3: the differences
// are added with room to spare), so a plateau of the field is exactly flat
// and a value met there is never crossed by rounding alone (docs/method.md,
// Isosurfaces). The walk, its entry and every backend interpolate with this
// one function; it costs a step thirteen operations more than the weighted
// sum (three compares, three mask operations, six selects and the
// differences), without a branch.
template <class F>
TETVOL_HD TETVOL_INLINE F face_value(F f0, F f1, F f2, F w0, F w1, F w2) {
    const auto big0 = (w0 >= w1) & (w0 >= w2);
    const auto big1 = and_not(w1 >= w2, big0);
    const auto second_is_2 = big0 | big1;  // q, r are the others in order
    const F fp = select(big0, f0, select(big1, f1, f2));
    const F fq = select(big0, f1, f0), wq = select(big0, w1, w0);
    const F fr = select(second_is_2, f2, f1), wr = select(second_is_2, w2, w1);
    return fp + wq * (fq - fp) + wr * (fr - fp);
}

// Depth, scalar and weights of the point where the ray crosses the clockwise
// face (a, b, c), from its edge cross products.
TETVOL_HD inline void face_point(const ProjVertex& a, const ProjVertex& b, const ProjVertex& c, float e0, float e1,
                                 float e2, float& t, float& f, float bary[3]) {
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
    f = face_value(a.f, b.f, c.f, bary[0], bary[1], bary[2]);
}

// Starts a walk in `tet` through one of its faces, given that face's
// projected vertices (clockwise), its edge cross products and the tet's
// vertex opposite it.
TETVOL_HD inline void walk_begin(const MeshView& m, const RayFrame& r, int32_t tet, int32_t apex,
                                 const ProjVertex face[3], const float edge[3], WalkState& s) {
    s.tet = tet;
    s.a = face[0];
    s.b = face[1];
    s.c = face[2];
    s.e_ab = edge[0];
    s.e_bc = edge[1];
    s.e_ca = edge[2];
    s.n = project_vertex(r, m.verts[apex], apex);
    if (m.cell_values) s.a.f = s.b.f = s.c.f = s.n.f = m.cell_values[tet];
    float bary[3];
    face_point(s.a, s.b, s.c, s.e_ab, s.e_bc, s.e_ca, s.t_in, s.f_in, bary);
}

// Finds the exit of state s: fills x, and in `next` the entry face (N, U, V)
// with its edge products (next.a, b, c, e_ab, e_bc, e_ca).
template <class L>
TETVOL_HD TETVOL_INLINE void walk_exit(const WalkStateT<L>& s, WalkExitT<L>& x, WalkStateT<L>& next) {
    using F = typename L::F;
    using M = typename L::M;
    using I = typename L::I;
    EdgeTest<L> ta, tb, tc;
    edge_tests<L>(s.n, s.a, s.b, s.c, ta, tb, tc);
    const M pa = ta.positive, pb = tb.positive, pc = tc.positive;
    const F d0 = ta.value, d1 = tb.value, d2 = tc.value;
    // Exit (N, C, A) when pa & !pc, (N, B, C) when pc & !pb, else (N, A, B):
    // the cases exclude each other. All signs equal cannot occur.
    const M exit_ca = and_not(pa, pc);
    const M exit_bc = and_not(pc, pb);
    x.degenerate = !((pa ^ pb) | (pb ^ pc));
    const ProjVertexT<L> u = select<L>(exit_ca, s.c, select<L>(exit_bc, s.b, s.a));
    const ProjVertexT<L> v = select<L>(exit_ca, s.a, select<L>(exit_bc, s.c, s.b));
    x.x_id = select(exit_ca, s.b.id, select(exit_bc, s.a.id, s.c.id));
    x.u_index = select(exit_ca, I(2), select(exit_bc, I(1), I(0)));
    const F e_nu = select(exit_ca, d2, select(exit_bc, d1, d0));
    const F e_uv = select(exit_ca, s.e_ca, select(exit_bc, s.e_bc, s.e_ab));
    const F e_vn = -select(exit_ca, d0, select(exit_bc, d2, d1));
    // Exit weights: ratios of the exit face's edge products (of one sign, or
    // zero, under exact signs, so their sum only vanishes when all do; then
    // the weights are not finite and the exit falls back to the entry).
    const F sum = e_nu + e_uv + e_vn;
    const M proper = sum != F(0.0f);
    const F inv = F(1.0f) / sum;
    x.w_apex = e_uv * inv;
    x.w_u = e_vn * inv;
    x.w_v = e_nu * inv;
    const F t_out = x.w_apex * s.n.z + x.w_u * u.z + x.w_v * v.z;
    const F f_out = face_value(s.n.f, u.f, v.f, x.w_apex, x.w_u, x.w_v);
    x.t_out = select(proper & (t_out > s.t_in), t_out, s.t_in);
    x.f_out = select(proper, f_out, s.f_in);
    next.a = s.n;
    next.b = u;
    next.c = v;
    next.e_ab = e_nu;
    next.e_bc = e_uv;
    next.e_ca = e_vn;
}

// Barycentric coordinates of the entry and exit points over the vertex order
// (A, B, C, N), for interpolating vertex gradients; ids receives their indices.
TETVOL_HD inline void walk_barycentrics(const WalkState& s, const WalkExit& x, float in[4], float out[4],
                                        int32_t ids[4]) {
    float t, f;
    face_point(s.a, s.b, s.c, s.e_ab, s.e_bc, s.e_ca, t, f, in);
    in[3] = 0.0f;
    const int e = x.u_index, e1 = e == 2 ? 0 : e + 1, e2 = e1 == 2 ? 0 : e1 + 1;
    out[e] = x.w_u;
    out[e1] = x.w_v;
    out[e2] = 0.0f;
    out[3] = x.w_apex;
    ids[0] = s.a.id;
    ids[1] = s.b.id;
    ids[2] = s.c.id;
    ids[3] = s.n.id;
}

// Outcome of walk_advance per lane: still inside, or left through a boundary
// face, `final` when that face's plane has the whole mesh behind it (see
// kBoundaryFinal), so the ray cannot come back and needs no re-entry query.
template <class L>
struct AdvanceResultT {
    typename L::M left;
    typename L::M final_exit;
};

// Completes `next` for the lanes in `apply`: the neighbour across their exit
// face and its vertex opposite the entry face. In every lane next.t_in and
// next.f_in become the exit and next.tet a valid tet (the current one where
// the lane does not move); lanes outside `apply`, or leaving the mesh, have
// the rest of `next` unspecified.
template <class L>
TETVOL_HD TETVOL_INLINE AdvanceResultT<L> walk_advance(const MeshView& m, const RayFrameT<L>& r,
                                                       const WalkExitT<L>& x, const WalkStateT<L>& s,
                                                       WalkStateT<L>& next, typename L::M apply) {
    using I = typename L::I;
    next.t_in = x.t_out;
    next.f_in = x.f_out;
    // The exit face is the one opposite the dropped vertex X; its slot in the
    // topology is X's rank among the tet's vertices (N, U, V and X).
    I slot(0);
    slot = add_mask(slot, x.x_id > next.a.id);
    slot = add_mask(slot, x.x_id > next.b.id);
    slot = add_mask(slot, x.x_id > next.c.id);
    const I next_tet = load_int(m.next, s.tet * I(4) + slot);
    AdvanceResultT<L> out;
    out.left = apply & (next_tet < I(0));
    out.final_exit = apply & (next_tet == I(kBoundaryFinal));
    const typename L::M go = and_not(apply, out.left);
    next.tet = select(go, next_tet, s.tet);
    if (!any(go)) return out;
    // The new vertex from the next tet's XOR word; where a lane does not move,
    // the same word of its own tet gives its vertex opposite the exit face, so
    // apex is a valid vertex in every lane (kernels/mesh_view.h) and nothing
    // here needs a mask. The next step's first load, the new tet's row of
    // neighbours, is asked for now, so that on a mesh larger than the cache
    // its miss overlaps this vertex load instead of following it
    // (docs/method.md, The CPU loop).
    prefetch_row(m.next, next.tet, 16);
    const I apex = load_int(m.vertex_xor, next.tet) ^ next.a.id ^ next.b.id ^ next.c.id;
    typename L::F p[4];
    load4(reinterpret_cast<const float*>(m.verts), apex, p);
    next.n = project_vertex<L>(r, p[0], p[1], p[2], p[3], apex);
    if (m.cell_values) {
        // A cell field: the tet entered holds one value, the exit its own
        // (face_value of equal values is exactly that value).
        const typename L::F value = load_float(m.cell_values, next.tet);
        next.a.f = next.b.f = next.c.f = next.n.f = value;
        next.f_in = value;
    }
    return out;
}

}  // namespace tetvol
