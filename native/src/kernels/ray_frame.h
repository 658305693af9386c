// SPDX-License-Identifier: GPL-3.0-or-later
//
// Ray-plane projection and exact orientation tests: the geometric core of a
// watertight tet walk (after Aman, Demirci, Güdükbay 2022, who project the
// vertices onto a plane orthogonal to the ray).
//
// Every vertex is projected onto a 2D frame (u, w) orthogonal to the unit ray
// direction d, with the ray at the origin, and gets its depth z = (v - o) . d.
// Whether the ray passes left or right of an edge (P, Q) is the sign of the 2D
// cross product P x Q. That sign is computed exactly: the coordinates are
// float, their products are exact in double, and the sign of a rounded
// difference of two exact doubles is exact. Hence the test for edge (Q, P) is
// the exact negation of the test for (P, Q), whatever the compiler fuses, and
// two tets sharing a face always agree on which side of its edges the ray is.
//
// Zeros (a ray exactly through an edge or vertex, or an edge parallel to the
// ray) are broken by a symbolic perturbation that is one fixed, infinitesimal
// displacement of the whole configuration, so the walk behaves exactly like
// the walk of a ray in general position: it never leaks, stops early or
// cycles on a valid mesh. The perturbation moves the ray to (eps, eps^2) and
// then each vertex i by delta1 (0, i) + delta2 (i, 0), with
// eps >> eps^2 >> delta1 >> delta2 >> delta1 * eps. See orient_positive().
//
// A ray lying in a face plane makes the three vertices of that face project
// onto one line through the ray, and their products are exact zeros only if
// the projection keeps them on it despite its rounding. make_ray_frame sees
// to that for the planes that structured meshes are made of: when the
// direction is exactly orthogonal to an axis or to a face diagonal
// (d_i = 0, or d_i = +-d_j), that normal becomes a frame vector, and the
// projection onto it cancels exactly for vertices in the ray's plane. The
// perturbation then decides, and puts the ray on a fixed side: that of
// increasing x_i for a plane x_i = c (docs/method.md, The walk).
//
// The test runs in float first: the float product difference has the exact
// sign unless it is within 2^-14 of the products (Shewchuk's filter idea in
// its simplest form), and only then is the exact double product formed. The
// value serves as a barycentric weight: the float one where the filter is
// sure (so within 2^-10 of the exact product), else the exact product rounded
// to float. So the three weights of a face nearly edge-on to the ray (a ray
// in or near its plane) are accurate and of one sign, and the exit depth they
// give lies on that face, instead of anywhere along the ray (the rare exact
// cases, 2e-5 of the edge tests of a typical frame, run out of line).
//
// Everything here is written over a lane type L (kernels/lanes.h): one ray,
// or eight side by side.
#pragma once

#include <cstdint>

#include "../common/vec.h"
#include "lanes.h"

namespace tetvol {

template <class L>
struct LaneVec3 {
    struct type {
        typename L::F x, y, z;
    };
};
template <>
struct LaneVec3<Scalar> {
    using type = Vec3f;
};
template <class L>
using Vec3T = typename LaneVec3<L>::type;

template <class L>
struct RayFrameT {
    Vec3T<L> o;    // origin
    Vec3T<L> d;    // depth axis: the unit direction, divided by the ray's speed (see below)
    Vec3T<L> u;    // (u, w, d / |d|) is a right-handed orthonormal frame
    Vec3T<L> w;
    Vec3T<L> dir;  // the ray's direction, speed included (for slab tests)
};
// Its fields that a packet's walk reads (dir, for the entry queries' slab
// tests, stays with each lane's scalar tracer).
#define TETVOL_RAY_FRAME_FIELDS(X) X(vec3, o) X(vec3, d) X(vec3, u) X(vec3, w)
using RayFrame = RayFrameT<Scalar>;

// Orthonormal frame around a unit vector with no branch on the axis choice
// (the construction of Duff et al., "Building an Orthonormal Basis,
// Revisited", JCGT 2017).
template <class L>
TETVOL_HD TETVOL_INLINE RayFrameT<L> make_duff_frame(const Vec3T<L>& o, const Vec3T<L>& d) {
    using F = typename L::F;
    const F sign = select(d.z >= F(0.0f), F(1.0f), F(-1.0f));
    const F a = F(-1.0f) / (sign + d.z);
    const F b = d.x * d.y * a;
    RayFrameT<L> r;
    r.o = o;
    r.d = d;
    r.dir = d;
    r.u = Vec3T<L>{F(1.0f) + sign * d.x * d.x * a, sign * b, -(sign * d.x)};
    r.w = Vec3T<L>{b, sign + d.y * d.y * a, -d.y};
    return r;
}
// Which side of a mesh's structured planes a ray lying in one is put on, as
// bits: bit i (axis planes x_i = c) and bit 3 + 2 p + s (the diagonal planes
// of the pair p = (0, 1), (1, 2), (0, 2), s = 0 for x_i - x_j, 1 for
// x_i + x_j) set means the side of decreasing x_i (of decreasing x_i -+ x_j)
// rather than increasing. A mesh in a scene sets them so that the side is a
// rule of the world, not of its own frame (make_local_frame): then instances
// that touch, mirrored or not, cover a shared plane exactly once.
using PlaneSides = uint32_t;
TETVOL_HD constexpr int diagonal_side_bit(int i, int j, bool plus) {
    return 3 + 2 * (i == 0 ? (j == 1 ? 0 : 2) : 1) + (plus ? 1 : 0);
}

// The ray's frame. Where d lies in a plane of a structured mesh, exactly
// (in float), the frame keeps the plane's vertices on one projected line
// (see the top of this file): d = +-e_k gives u, w = the other two axes; a
// zero component d_i gives w = e_i; d_i = +-d_j (no zero) gives w = (e_i -+
// e_j) / sqrt 2. In each case u = w x d, exact in the first two. Every other
// direction gets Duff's frame. The choice of signs puts a ray perturbed
// along u, then w, on the side of increasing x_i of every axis plane
// x_i = c it lies in (and of x_i -+ x_j where w is that diagonal), or of
// decreasing where `sides` says so (negating u and w, or along an axis
// choosing which of the two is u, keeps the frame right-handed); the
// float64 reference (tetvol.reference) shifts its rays the same way.
TETVOL_HD inline RayFrame make_ray_frame(Vec3f o, Vec3f d, PlaneSides sides = 0) {
    const float c[3] = {d.x, d.y, d.z};
    const int zeros = (c[0] == 0.0f) + (c[1] == 0.0f) + (c[2] == 0.0f);
    Vec3f w{0.0f, 0.0f, 0.0f}, u{0.0f, 0.0f, 0.0f};
    if (zeros == 2) {
        // Along axis k: (e_i, e_j, e_k) is right-handed for i = k + 1, j = k + 2.
        const int k = c[0] != 0.0f ? 0 : (c[1] != 0.0f ? 1 : 2);
        const int i = k == 2 ? 0 : k + 1, j = i == 2 ? 0 : i + 1;
        // The perturbation's signs along e_i and e_j; (s_i e_i) x (s_j e_j) = s_i s_j e_k must be
        // the direction's sign, else e_j's multiple is u and e_i's is w.
        const float si = (sides >> i) & 1u ? -1.0f : 1.0f, sj = (sides >> j) & 1u ? -1.0f : 1.0f;
        const bool i_first = (si * sj > 0.0f) == (c[k] > 0.0f);
        float* uu = &u.x;
        float* ww = &w.x;
        uu[i_first ? i : j] = i_first ? si : sj;
        ww[i_first ? j : i] = i_first ? sj : si;
    } else if (zeros == 1) {
        int i;
        if (c[0] == 0.0f) {
            i = 0;
            w = Vec3f{1.0f, 0.0f, 0.0f};
            u = Vec3f{0.0f, -d.z, d.y};
        } else if (c[1] == 0.0f) {
            i = 1;
            w = Vec3f{0.0f, 1.0f, 0.0f};
            u = Vec3f{d.z, 0.0f, -d.x};
        } else {
            i = 2;
            w = Vec3f{0.0f, 0.0f, 1.0f};
            u = Vec3f{-d.y, d.x, 0.0f};
        }
        if ((sides >> i) & 1u) {
            w = Vec3f{-w.x, -w.y, -w.z};
            u = Vec3f{-u.x, -u.y, -u.z};
        }
    } else if (zeros == 0 && (fabsf(c[0]) == fabsf(c[1]) || fabsf(c[1]) == fabsf(c[2]) || fabsf(c[0]) == fabsf(c[2]))) {
        const int i = fabsf(c[0]) == fabsf(c[1]) ? 0 : (fabsf(c[1]) == fabsf(c[2]) ? 1 : 0);
        const int j = i == 0 && fabsf(c[0]) == fabsf(c[1]) ? 1 : 2;
        constexpr float s = 0.707106781186547524f;
        float* ww = &w.x;
        ww[i] = s;
        ww[j] = (c[i] == c[j]) ? -s : s;  // w . d = 0
        if ((sides >> diagonal_side_bit(i, j, c[i] != c[j])) & 1u) {
            ww[i] = -ww[i];
            ww[j] = -ww[j];
        }
        u = Vec3f{sub_rn(mul_rn(w.y, d.z), mul_rn(w.z, d.y)), sub_rn(mul_rn(w.z, d.x), mul_rn(w.x, d.z)),
                  sub_rn(mul_rn(w.x, d.y), mul_rn(w.y, d.x))};
    } else {
        return make_duff_frame<Scalar>(o, d);
    }
    RayFrame r;
    r.o = o;
    r.d = d;
    r.dir = d;
    r.u = u;
    r.w = w;
    return r;
}

// A ray whose parameter runs at `speed` mesh units per unit of t (a scene
// instance's ray: t is world distance, the mesh may be scaled): projected
// depths come out in units of t because the depth axis is the unit direction
// divided by the speed. The (u, w) plane, and so every orientation test, is
// that of the unit direction.
TETVOL_HD inline RayFrame make_ray_frame(Vec3f o, Vec3f unit_dir, float speed, PlaneSides sides) {
    RayFrame r = make_ray_frame(o, unit_dir, sides);
    if (speed != 1.0f) {
        const float inv = 1.0f / speed;
        r.d = Vec3f{unit_dir.x * inv, unit_dir.y * inv, unit_dir.z * inv};
        r.dir = Vec3f{unit_dir.x * speed, unit_dir.y * speed, unit_dir.z * speed};
    }
    return r;
}

// A vertex as the walk sees it: 2D position in the ray frame, depth along the
// ray, scalar value and global index (the index feeds the tie-breaking rule).
template <class L>
struct ProjVertexT {
    typename L::F x, y;
    typename L::F z;
    typename L::F f;
    typename L::I id;
};
// The fields of a ray's state, each list once beside its struct: X(kind, name)
// with kind lane (one number), vertex (a ProjVertex, by this list), vec3 or
// vec4; the packet tracer moves a ray's state into its lane and back by
// these lists (render/packet_tracer.cpp), so a field added to a struct and its
// list travels with no other change.
#define TETVOL_PROJ_VERTEX_FIELDS(X) X(lane, x) X(lane, y) X(lane, z) X(lane, f) X(lane, id)
using ProjVertex = ProjVertexT<Scalar>;

// The one place where vertices are projected. Its rounding is pinned down
// (mul_rn/add_rn, and -ffp-contract=off on the host) so that projecting the
// same vertex for the same ray gives bit-identical results everywhere, in
// every lane type.
template <class L>
TETVOL_HD TETVOL_INLINE ProjVertexT<L> project_vertex(const RayFrameT<L>& r, typename L::F vx, typename L::F vy,
                                                      typename L::F vz, typename L::F vf, typename L::I id) {
    using F = typename L::F;
    const F px = sub_rn(vx, r.o.x);
    const F py = sub_rn(vy, r.o.y);
    const F pz = sub_rn(vz, r.o.z);
    ProjVertexT<L> out;
    out.x = add_rn(add_rn(mul_rn(px, r.u.x), mul_rn(py, r.u.y)), mul_rn(pz, r.u.z));
    out.y = add_rn(add_rn(mul_rn(px, r.w.x), mul_rn(py, r.w.y)), mul_rn(pz, r.w.z));
    out.z = add_rn(add_rn(mul_rn(px, r.d.x), mul_rn(py, r.d.y)), mul_rn(pz, r.d.z));
    out.f = vf;
    out.id = id;
    return out;
}
TETVOL_HD TETVOL_INLINE ProjVertex project_vertex(const RayFrame& r, Vec4f v, int32_t id) {
    return project_vertex<Scalar>(r, v.x, v.y, v.z, v.w, id);
}

// A vertex's 2D position in double, for cross2.
template <class L>
struct XYDouble {
    typename L::D x, y;
};
template <class L>
TETVOL_HD TETVOL_INLINE XYDouble<L> xy_double(const ProjVertexT<L>& p) {
    return XYDouble<L>{to_double(p.x), to_double(p.y)};
}

// Twice the signed area of the triangle (ray, P, Q): exact products of the
// float coordinates, one rounding.
template <class L>
TETVOL_HD TETVOL_INLINE typename L::D cross2(const XYDouble<L>& p, const XYDouble<L>& q) {
    return p.x * q.y - p.y * q.x;
}
template <class L>
TETVOL_HD TETVOL_INLINE typename L::D cross2(const ProjVertexT<L>& p, const ProjVertexT<L>& q) {
    return cross2<L>(xy_double<L>(p), xy_double<L>(q));
}

// Sign of the exact cross2(p, q) under the symbolic perturbation described
// above; never zero, and orient_positive(q, p) == !orient_positive(p, q).
template <class L>
TETVOL_HD TETVOL_INLINE typename L::M orient_positive(typename L::D c, const ProjVertexT<L>& p,
                                                      const ProjVertexT<L>& q) {
    using F = typename L::F;
    // Ray moved to (eps, eps^2): c + eps (p.y - q.y) + eps^2 (q.x - p.x).
    // p and q projecting to the same point (an edge parallel to the ray):
    // moving vertex i by delta1 (0, i) + delta2 (i, 0) gives
    // (id_q - id_p) (delta1 (p.x - eps) - delta2 (p.y - eps^2)).
    const F zero(0.0f);
    const typename L::M s = select(p.x != zero, p.x > zero, p.y < zero);
    const typename L::M coincident = select(q.id > p.id, s, !s);
    const typename L::D dzero(0.0);
    return select(c != dzero, c > dzero, select(p.y != q.y, p.y > q.y, select(p.x != q.x, q.x > p.x, coincident)));
}

// The edge (P, Q) as seen by the ray: the float cross product P x Q (a
// barycentric weight) and whether the ray passes it positively.
template <class L>
struct EdgeTest {
    typename L::F value;
    typename L::M positive;
};

// The float product difference and whether its sign is certain.
template <class L>
struct FilteredCross {
    typename L::F value;
    typename L::M sure;
};

template <class L>
TETVOL_HD TETVOL_INLINE FilteredCross<L> filtered_cross(const ProjVertexT<L>& p, const ProjVertexT<L>& q) {
    using F = typename L::F;
    const F ab = p.x * q.y, cd = p.y * q.x;
    const F c = ab - cd;
    // |fl(ab - cd) - exact| <= 2^-24 (|ab| + |cd|) (1 + 2^-23): a margin of 4
    // would decide the sign; 2^-14 also makes the value accurate to 2^-10 (a
    // weight). Below 2^-100 the products may be subnormal, where relative
    // bounds fail.
    const F size = abs_lanes(ab) + abs_lanes(cd);
    return FilteredCross<L>{c, typename L::M((abs_lanes(c) > F(0x1p-14f) * size) & (size > F(0x1p-100f)))};
}

// For the lanes where the float product was not sure: the exact decision, and
// the exact product rounded to float as the value (its sign agrees with the
// decision, or it is zero).
template <class L>
TETVOL_HD TETVOL_INLINE void edge_test_exact(const ProjVertexT<L>& p, const ProjVertexT<L>& q, typename L::M sure,
                                             EdgeTest<L>& t) {
    const typename L::D c = cross2<L>(p, q);
    t.positive = select(sure, t.positive, orient_positive<L>(c, p, q));
    t.value = select(sure, t.value, to_float(c));
}

template <class L>
TETVOL_HD TETVOL_INLINE EdgeTest<L> edge_test(const ProjVertexT<L>& p, const ProjVertexT<L>& q) {
    const FilteredCross<L> c = filtered_cross<L>(p, q);
    EdgeTest<L> out{c.value, c.value > typename L::F(0.0f)};
    if (!all(c.sure)) edge_test_exact<L>(p, q, c.sure, out);
    return out;
}

// The exact decisions and values for the lanes whose float product was not
// sure. Kept out of line: inlined, the compiler holds the vertices live across
// the rare branch and spills them on every step.
template <class L>
TETVOL_HD TETVOL_NOINLINE void edge_tests_exact(const ProjVertexT<L>& p, const ProjVertexT<L>& q0,
                                                const ProjVertexT<L>& q1, const ProjVertexT<L>& q2, EdgeTest<L>& t0,
                                                EdgeTest<L>& t1, EdgeTest<L>& t2) {
    edge_test_exact<L>(p, q0, filtered_cross<L>(p, q0).sure, t0);
    edge_test_exact<L>(p, q1, filtered_cross<L>(p, q1).sure, t1);
    edge_test_exact<L>(p, q2, filtered_cross<L>(p, q2).sure, t2);
}

// The three edges (P, Q0), (P, Q1), (P, Q2) with one check for the exact
// fallback: the same results as three edge_test calls.
template <class L>
TETVOL_HD TETVOL_INLINE void edge_tests(const ProjVertexT<L>& p, const ProjVertexT<L>& q0, const ProjVertexT<L>& q1,
                                        const ProjVertexT<L>& q2, EdgeTest<L>& t0, EdgeTest<L>& t1,
                                        EdgeTest<L>& t2) {
    using F = typename L::F;
    const FilteredCross<L> c0 = filtered_cross<L>(p, q0), c1 = filtered_cross<L>(p, q1), c2 = filtered_cross<L>(p, q2);
    t0 = EdgeTest<L>{c0.value, c0.value > F(0.0f)};
    t1 = EdgeTest<L>{c1.value, c1.value > F(0.0f)};
    t2 = EdgeTest<L>{c2.value, c2.value > F(0.0f)};
    if (!all(c0.sure & c1.sure & c2.sure)) edge_tests_exact<L>(p, q0, q1, q2, t0, t1, t2);
}

}  // namespace tetvol
