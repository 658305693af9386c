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
#pragma once

#include <cstdint>

#include "../common/vec.h"

// On x86 hosts the projection runs as three 4-wide multiplies and two adds.
// Each lane does exactly the scalar operations in the scalar order (no FMA),
// so results are bit-identical to the scalar code the device runs.
#if !TETVOL_DEVICE_PASS && (defined(__SSE2__) || defined(__x86_64__) || defined(_M_X64))
#include <emmintrin.h>
#define TETVOL_SSE_PROJECTION 1
#else
#define TETVOL_SSE_PROJECTION 0
#endif

namespace tetvol {

struct RayFrame {
    Vec3f o;  // origin
    Vec3f d;  // unit direction
    Vec3f u;  // (u, w, d) is a right-handed orthonormal frame
    Vec3f w;
#if TETVOL_SSE_PROJECTION
    // The same frame as SSE columns for project_vertex: (u.x, w.x, d.x, 0), ...
    __m128 col[3];
    __m128 origin;
#endif
};

// Orthonormal frame around a unit vector with no branch on the axis choice
// (the construction of Duff et al., "Building an Orthonormal Basis,
// Revisited", JCGT 2017).
TETVOL_HD inline RayFrame make_ray_frame(Vec3f o, Vec3f d) {
    const float sign = d.z >= 0.0f ? 1.0f : -1.0f;
    const float a = -1.0f / (sign + d.z);
    const float b = d.x * d.y * a;
    RayFrame r;
    r.o = o;
    r.d = d;
    r.u = Vec3f{1.0f + sign * d.x * d.x * a, sign * b, -sign * d.x};
    r.w = Vec3f{b, sign + d.y * d.y * a, -d.y};
#if TETVOL_SSE_PROJECTION
    r.col[0] = _mm_setr_ps(r.u.x, r.w.x, r.d.x, 0.0f);
    r.col[1] = _mm_setr_ps(r.u.y, r.w.y, r.d.y, 0.0f);
    r.col[2] = _mm_setr_ps(r.u.z, r.w.z, r.d.z, 0.0f);
    r.origin = _mm_setr_ps(o.x, o.y, o.z, 0.0f);
#endif
    return r;
}

// A vertex as the walk sees it: 2D position in the ray frame, depth along the
// ray, scalar value and global index (the index feeds the tie-breaking rule).
// x and y are float values held in double, converted once per vertex rather
// than at every orientation test.
struct ProjVertex {
    double x, y;
    float z;
    float f;
    int32_t id;
};

// The one place where vertices are projected. Its rounding is pinned down
// (mul_rn/add_rn, and -ffp-contract=off on the host) so that projecting the
// same vertex for the same ray gives bit-identical results everywhere.
TETVOL_HD inline ProjVertex project_vertex(const RayFrame& r, Vec4f v, int32_t id) {
#if TETVOL_SSE_PROJECTION
    const __m128 p = _mm_sub_ps(_mm_load_ps(&v.x), r.origin);
    const __m128 px = _mm_shuffle_ps(p, p, _MM_SHUFFLE(0, 0, 0, 0));
    const __m128 py = _mm_shuffle_ps(p, p, _MM_SHUFFLE(1, 1, 1, 1));
    const __m128 pz = _mm_shuffle_ps(p, p, _MM_SHUFFLE(2, 2, 2, 2));
    const __m128 q = _mm_add_ps(_mm_add_ps(_mm_mul_ps(px, r.col[0]), _mm_mul_ps(py, r.col[1])), _mm_mul_ps(pz, r.col[2]));
    alignas(16) float out4[4];
    _mm_store_ps(out4, q);
    ProjVertex out;
    out.x = static_cast<double>(out4[0]);
    out.y = static_cast<double>(out4[1]);
    out.z = out4[2];
    out.f = v.w;
    out.id = id;
    return out;
#else
    const float px = sub_rn(v.x, r.o.x);
    const float py = sub_rn(v.y, r.o.y);
    const float pz = sub_rn(v.z, r.o.z);
    ProjVertex out;
    out.x = static_cast<double>(add_rn(add_rn(mul_rn(px, r.u.x), mul_rn(py, r.u.y)), mul_rn(pz, r.u.z)));
    out.y = static_cast<double>(add_rn(add_rn(mul_rn(px, r.w.x), mul_rn(py, r.w.y)), mul_rn(pz, r.w.z)));
    out.z = add_rn(add_rn(mul_rn(px, r.d.x), mul_rn(py, r.d.y)), mul_rn(pz, r.d.z));
    out.f = v.w;
    out.id = id;
    return out;
#endif
}

// Twice the signed area of the triangle (ray, P, Q): exact products of the
// float coordinates, one rounding.
TETVOL_HD inline double cross2(const ProjVertex& p, const ProjVertex& q) { return p.x * q.y - p.y * q.x; }

// Sign of cross2(p, q) under the symbolic perturbation described above; never
// zero, and orient_positive(q, p) == !orient_positive(p, q) always.
TETVOL_HD inline bool orient_positive(double c, const ProjVertex& p, const ProjVertex& q) {
    if (c != 0.0) return c > 0.0;
    // Ray moved to (eps, eps^2): c + eps (p.y - q.y) + eps^2 (q.x - p.x).
    if (p.y != q.y) return p.y > q.y;
    if (p.x != q.x) return q.x > p.x;
    // p and q project to the same point (an edge parallel to the ray). Moving
    // vertex i by delta1 (0, i) + delta2 (i, 0) gives
    // (id_q - id_p) (delta1 (p.x - eps) - delta2 (p.y - eps^2)).
    const bool q_larger = q.id > p.id;
    bool s;
    if (p.x != 0.0) s = p.x > 0.0;
    else if (p.y != 0.0) s = p.y < 0.0;
    else s = false;
    return q_larger ? s : !s;
}

}  // namespace tetvol
