// SPDX-License-Identifier: GPL-3.0-or-later
//
// The function psi of partial pre-integration (Moreland & Angel 2004; docs/method.md,
// "The volume integral"). Along a ray segment of length D whose extinction goes linearly from tau_f
// (front) to tau_b (back), with optical depths a = tau_f D and b = tau_b D,
//
//   psi(a, b) = int_0^1 exp(-(a x + (b - a) x^2 / 2)) dx,
//
// and a colour varying linearly from C_f to C_b emits
// C_f (1 - psi) + C_b (psi - zeta), zeta = exp(-(a + b) / 2) being the
// segment's transmittance. psi does not depend on the transfer function.
//
// Three evaluations:
//  * psi_thin, for optically thin segments (a + b <= 1/2, where most steps of
//    a fine mesh lie): a polynomial of total degree 4 in a and b fitted by
//    tools/fit_special_functions.py, within 1.6e-8 of psi in double and one
//    float ulp at 1 evaluated in float32; its part beyond the constant gives
//    1 - psi accurately however thin the segment (one_minus_psi_thin, the
//    emission weight, with one_minus_exp_thin for 1 - zeta, so that neither
//    weight is formed by cancellation). Fourteen multiply-adds and no
//    memory access: on the 1M-tet benchmark frame the table's sixteen scalar
//    loads per eight lanes cost 12 % of the frame, and the polynomial is more
//    accurate than the table there (the table's own error is 1.5e-5 at 512^2).
//    Both modes use it below the threshold (with exp_thin for zeta,
//    kernels/fast_math.h), the two below for thicker segments, so "preint" and
//    "exact" differ only where some segment is thicker than 1/2.
//  * psi_lookup: bilinear interpolation in an n x n table sampled at
//    gamma = 1 - 1/sqrt(1 + depth) on both axes. Moreland & Angel index by
//    depth / (1 + depth); near a large back depth psi behaves like
//    b^(-1/2), which that index turns into a square-root cusp at the table edge
//    (bilinear error 3e-2 at 128^2), while the square-root index keeps psi
//    smooth to the edge (9e-5 at 128^2, falling as 1/n^2). The table itself is
//    built in double by quadrature (render/psi_table.cpp).
//  * psi_exact: table-free float32 closed form. For small total depth
//    (a + b <= 3) 5-point Gauss–Legendre on [0, 1] is exact to 3e-8; beyond it
//    the closed forms of Williams, Max & Stein (1998) are stable because zeta
//    < 0.23 bounds the cancellation:
//      b > a: psi = sqrt(pi) / (2 sqrt(k)) (erfcx(a/(2 sqrt k)) - zeta erfcx(b/(2 sqrt k))),
//      b < a: psi = 1/sqrt(m) (F(a/(2 sqrt m)) - zeta F(b/(2 sqrt m))),
//    with k = (b - a) / 2, m = -k and F Dawson's integral.
//
// Domain. psi is defined for optical depths a, b >= 0, and every evaluation
// takes any float (negative, NaN, infinite, denormal) without undefined
// behaviour, out-of-bounds reads or unbounded loops:
//  * psi_lookup and psi_exact read a depth below 0, or NaN, as 0 and one above
//    kPsiMaxDepth (+inf included) as kPsiMaxDepth, where psi < 2e-15
//    (psi_clamp_depth: a max and a min per depth, no branch). So they return
//    psi(clamp(a), clamp(b)), finite when psi_exact's zeta is.
//  * psi_thin is a polynomial (no memory access, no conversion to integer),
//    safe on any input but psi only where the integrator calls it, a, b >= 0
//    and a + b <= psi_thin_depth; it is left unclamped because it is the
//    per-step hot path. The same holds for exp_thin (kernels/fast_math.h).
#pragma once

#include <cmath>

#include "../common/host_device.h"
#include "fast_math.h"
#include "lanes.h"
#include "special_functions.h"

namespace tetvol {

// How integrate_piece evaluates psi: the table (preint mode), and the depth
// a + b up to which the thin-segment polynomials serve instead, in both modes
// (negative: never, for measuring the table and the closed forms alone).
struct PsiParams {
    const float* data = nullptr;  // n * n, row = front depth index, column = back depth index
    int32_t n = 0;
    float thin_depth = special_fit::psi_thin_depth;
};

// Depths beyond this read as it: psi(kPsiMaxDepth, b) < 1e-30 and
// psi(a, kPsiMaxDepth) < 2e-15, zero for every use, while 1 + depth, products
// with the closed forms' scales and a + b stay finite in float.
constexpr float kPsiMaxDepth = 1e30f;

// A depth clamped to [0, kPsiMaxDepth], NaN to 0 (max_lanes returns its
// second operand for a NaN first one, in every lane type).
template <class F>
TETVOL_HD TETVOL_INLINE F psi_clamp_depth(F depth) {
    return min_lanes(max_lanes(depth, F(0.0f)), F(kPsiMaxDepth));
}

// 1 - psi(a, b) of a thin segment, the weight of its front colour: the fit's
// terms without the constant (kernels/special_function_coeffs.h), negated.
// Its linear terms are psi's own, a/3 + b/6, so it is accurate relatively
// (4e-8 below a depth of 1e-3) however thin the segment, where 1 - psi_thin
// would cancel: a medium of extinction 1e-8 and colour 1e6 emits.
template <class F>
TETVOL_HD TETVOL_INLINE F one_minus_psi_thin(F a, F b) {
    using namespace special_fit;
    // Horner in b over polynomials in a.
    const F q0 = a * (F(-psi_thin_c10) + a * (F(-psi_thin_c20) + a * (F(-psi_thin_c30) + a * F(-psi_thin_c40))));
    const F q1 = F(-psi_thin_c01) + a * (F(-psi_thin_c11) + a * (F(-psi_thin_c21) + a * F(-psi_thin_c31)));
    const F q2 = F(-psi_thin_c02) + a * (F(-psi_thin_c12) + a * F(-psi_thin_c22));
    const F q3 = F(-psi_thin_c03) + a * F(-psi_thin_c13);
    return q0 + b * (q1 + b * (q2 + b * (q3 + b * F(-psi_thin_c04))));
}

// The first moment of a thin segment's transmittance, int_0^1 u T(u) du with
// T(u) = e^-(a u + (b - a) u^2 / 2) (a + b <= 1/2): the weight of an emission
// field's back value on the segment (psi minus it weighs the front value). A
// polynomial of total degree 4 fitted by tools/fit_special_functions.py, within
// 1.6e-8 of the moment (about 1/2) in double.
template <class F>
TETVOL_HD TETVOL_INLINE F emission_back_thin(F a, F b) {
    using namespace special_fit;
    const F q0 = F(emission_back_c00) +
                 a * (F(emission_back_c10) + a * (F(emission_back_c20) + a * (F(emission_back_c30) + a * F(emission_back_c40))));
    const F q1 = F(emission_back_c01) + a * (F(emission_back_c11) + a * (F(emission_back_c21) + a * F(emission_back_c31)));
    const F q2 = F(emission_back_c02) + a * (F(emission_back_c12) + a * F(emission_back_c22));
    const F q3 = F(emission_back_c03) + a * F(emission_back_c13);
    return q0 + b * (q1 + b * (q2 + b * (q3 + b * F(emission_back_c04))));
}

template <class F>
TETVOL_HD TETVOL_INLINE F psi_thin(F a, F b) {
    return F(1.0f) - one_minus_psi_thin(a, b);
}

template <class F>
TETVOL_HD TETVOL_INLINE F psi_gamma(F depth) {
    return F(1.0f) - rsqrt_approx(F(1.0f) + depth);
}

// Inverse of psi_gamma, in double for the table builder; +inf at gamma = 1.
inline double psi_depth_of_gamma(double gamma) {
    if (gamma >= 1.0) return INFINITY;
    const double s = 1.0 - gamma;
    return 1.0 / (s * s) - 1.0;
}

template <class L>
TETVOL_HD TETVOL_INLINE typename L::F psi_lookup(const PsiParams& table, typename L::F a, typename L::F b) {
    using F = typename L::F;
    using I = typename L::I;
    const F scale(static_cast<float>(table.n - 1));
    // Clamped depths give gamma in [-1e-7, 1] (the rounding of rsqrt at 1),
    // so both indices truncate into [0, n - 1] and the corners lie in the table.
    const F fi = psi_gamma(psi_clamp_depth(a)) * scale;
    const F fj = psi_gamma(psi_clamp_depth(b)) * scale;
    const I last(table.n - 2);
    I i = truncate_to_int(fi), j = truncate_to_int(fj);
    i = min_lanes(i, last);
    j = min_lanes(j, last);
    const F ti = fi - to_float(i);
    const F tj = fj - to_float(j);
    const I at = i * I(table.n) + j;
    F t00, t01, t10, t11;
    gather_block(table.data, at, table.n, t00, t01, t10, t11);
    const F top = t00 + tj * (t01 - t00);
    const F bottom = t10 + tj * (t11 - t10);
    return top + ti * (bottom - top);
}

// zeta = exp(-(a + b) / 2) is passed in: the caller needs it anyway (for
// depths outside the domain, the zeta of the clamped depths). Lanes take the
// branch their depths call for; a packet whose lanes disagree evaluates both
// and selects.
template <class L>
TETVOL_HD inline typename L::F psi_exact(typename L::F a, typename L::F b, typename L::F zeta) {
    using F = typename L::F;
    a = psi_clamp_depth(a);
    b = psi_clamp_depth(b);
    const auto small = a + b <= F(3.0f);
    F out(0.0f);
    if (any(small)) {
        // Gauss–Legendre nodes on [0, 1] (x = (1 + xi) / 2) and half weights.
        constexpr float x[5] = {0.046910077030668f, 0.230765344947158f, 0.5f, 0.769234655052842f,
                                0.953089922969332f};
        constexpr float w[5] = {0.118463442528095f, 0.239314335249683f, 0.284444444444444f, 0.239314335249683f,
                                0.118463442528095f};
        const F k = F(0.5f) * (b - a);
        F sum(0.0f);
        for (int q = 0; q < 5; ++q) sum = sum + F(w[q]) * exp_nonpositive(-((a + k * F(x[q])) * F(x[q])));
        out = sum;
    }
    if (all(small)) return out;
    const F k = F(0.5f) * (b - a);
    const auto rising = k > F(0.0f), falling = k < F(0.0f);
    const F r = sqrt_lanes(select(rising, k, -k));
    const F h = F(0.5f) / r;
    F closed = (F(1.0f) - zeta) / a;  // constant extinction: a == b > 1.5
    if (any(and_not(rising, small)))
        closed = select(rising, (F(0.886226925452758f) / r) * (erfcx_f(a * h) - zeta * erfcx_f(b * h)), closed);
    if (any(and_not(falling, small))) closed = select(falling, (dawson_f(a * h) - zeta * dawson_f(b * h)) / r, closed);
    return select(small, out, closed);
}

}  // namespace tetvol
