// SPDX-License-Identifier: GPL-3.0-or-later
//
// A grid's own interpolant along a step through a tet cut from one of its
// cells (docs/method.md, Trilinear cells). Inside a cell the grid's truth is
// the trilinear interpolant of the cell's eight corner values; a tet whose four
// vertices are corners of the cell sees it as the tet's linear interpolant L
// plus a bubble that vanishes at the tet's vertices:
//
//   f(P) = L(P) + sum_m d_m (m(u(P)) - L[m](P)),   m in {uv, vw, uw, uvw},
//
// u(P) the point's coordinates in the cell, d_m the cell's coefficients of the
// monomials and L[m] the tet's linear interpolant of m (the monomial's values
// at its corners, weighted by the point's barycentric coordinates). The walk's
// face values are L at the step's ends, and u and L[m] are linear along the
// step, so the field is a cubic in the step's fraction s.
//
// The parity frame. A grid node (i, j, k) has the parity bits (i & 1, j & 1,
// k & 1); the eight corners of any cell carry the eight parities, once each,
// and a corner's parity is its coordinate in the cell mirrored along the axes
// where the cell's origin is odd. So a vertex's corner in its cell is its
// parity, with no cell origin to store, and each cell's coefficients are kept
// in that frame (render/prepared_mesh.cpp computes them).
//
// Integration: the step is cut where the cubic changes direction (so each
// part is monotone), then where it meets a control value of the transfer
// function or an isovalue (a monotone part meets each at most once; the root
// is found by safeguarded Newton steps). On every piece colour and extinction
// are linear functions of a cubic, and the piece is integrated by 4-point
// Gauss–Legendre on sub-pieces of optical depth at most 1/2, the transmittance
// exact at each node (the extinction's integral is a quartic in closed form),
// as kernels/overlap_integral.h does for overlapping media. Both integration
// modes take this rule on such steps: partial pre-integration's psi assumes a
// linear scalar.
#pragma once

#include <cmath>
#include <cstdint>

#include "../common/vec.h"
#include "fast_math.h"
#include "volume_integral.h"

namespace tetvol {

// c0 + c1 s + c2 s^2 + c3 s^3, in one ray or in lanes.
template <class L>
struct CubicT {
    using F = typename L::F;
    F c0{0.0f}, c1{0.0f}, c2{0.0f}, c3{0.0f};

    TETVOL_HD TETVOL_INLINE F operator()(F s) const { return c0 + s * (c1 + s * (c2 + s * c3)); }
    TETVOL_HD TETVOL_INLINE F derivative(F s) const { return c1 + s * (F(2.0f) * c2 + s * (F(3.0f) * c3)); }
    // The same polynomial in r = s - a: evaluated on a piece starting at a,
    // without the cancellation of differences of values at large s.
    TETVOL_HD CubicT shifted(F a) const {
        CubicT out;
        out.c0 = (*this)(a);
        out.c1 = derivative(a);
        out.c2 = c2 + F(3.0f) * c3 * a;
        out.c3 = c3;
        return out;
    }
    // Bounds of the cubic on [0, 1]: its Bernstein coefficients' range holds it.
    TETVOL_HD TETVOL_INLINE void bounds01(F& lo, F& hi) const {
        const F b0 = c0, b1 = c0 + c1 * F(1.0f / 3.0f), b2 = c0 + F(2.0f / 3.0f) * c1 + c2 * F(1.0f / 3.0f);
        const F b3 = c0 + c1 + c2 + c3;
        lo = min_lanes(min_lanes(b0, b1), min_lanes(b2, b3));
        hi = max_lanes(max_lanes(b0, b1), max_lanes(b2, b3));
    }
};
using Cubic = CubicT<Scalar>;

// The range of the cubic on [0, 1] itself, where bounds01's hull is too wide
// to say a step stays on one interval (a cell of values >= 0 never dips below
// 0, while its hull may): its ends (c0 and `end`, the step's own end values)
// and its turning points inside. Branch-free, so lanes and a single ray give
// the same bits.
template <class L>
TETVOL_HD TETVOL_INLINE void cubic_range01(const CubicT<L>& p, typename L::F end, typename L::F& lo,
                                           typename L::F& hi) {
    using F = typename L::F;
    using M = typename L::M;
    const F zero(0.0f), one(1.0f);
    const F a = F(3.0f) * p.c3, b = F(2.0f) * p.c2, c = p.c1;  // the derivative a s^2 + b s + c
    const F disc = b * b - F(4.0f) * a * c;
    const M quadratic = (a != zero) & (disc >= zero);
    const F root = sqrt_lanes(select(quadratic, disc, zero));
    const F q = F(-0.5f) * (b + select(b < zero, -root, root));
    const M q_nonzero = q != zero;
    const F r1 = select(quadratic, q / select(quadratic, a, one), F(2.0f));
    const F r2 = select(quadratic & q_nonzero, c / select(q_nonzero, q, one), F(2.0f));
    const M linear = (a == zero) & (b != zero);
    const F r3 = select(linear, -c / select(linear, b, one), F(2.0f));
    lo = min_lanes(p.c0, end);
    hi = max_lanes(p.c0, end);
    const F rs[3] = {r1, r2, r3};
    for (int k = 0; k < 3; ++k) {
        const M inside = (rs[k] > zero) & (rs[k] < one);
        const F v = p(select(inside, rs[k], zero));
        lo = select(inside, min_lanes(lo, v), lo);
        hi = select(inside, max_lanes(hi, v), hi);
    }
}

// The monomials x, y, z, xy, yz, xz, xyz of a point in the parity frame: the
// sums of its simplex's corners' monomials weighted by its barycentric
// coordinates (a corner's own coordinates are its parity, bits 2, 1, 0 of its
// vertex index). They do not depend on the cell: a face between two cells has
// the same corners in both.
template <class L>
struct CornerMomentsT {
    using F = typename L::F;
    F x{0.0f}, y{0.0f}, z{0.0f}, xy{0.0f}, yz{0.0f}, xz{0.0f}, xyz{0.0f};

    TETVOL_HD TETVOL_INLINE void add(typename L::I vertex, F w) {
        using I = typename L::I;
        const typename L::M bx = bit_and(vertex, I(4)) == I(4), by = bit_and(vertex, I(2)) == I(2),
                            bz = bit_and(vertex, I(1)) == I(1);
        const F zero(0.0f);
        x = x + select(bx, w, zero);
        y = y + select(by, w, zero);
        z = z + select(bz, w, zero);
        xy = xy + select(bx & by, w, zero);
        yz = yz + select(by & bz, w, zero);
        xz = xz + select(bx & bz, w, zero);
        xyz = xyz + select(bx & by & bz, w, zero);
    }
};
using CornerMoments = CornerMomentsT<Scalar>;
// Its fields (kernels/ray_frame.h, TETVOL_PROJ_VERTEX_FIELDS).
#define TETVOL_CORNER_MOMENT_FIELDS(X) \
    X(lane, x) X(lane, y) X(lane, z) X(lane, xy) X(lane, yz) X(lane, xz) X(lane, xyz)

// The bubble's value at a point with moments p (d: coefficients of xy, yz, xz, xyz).
template <class L>
TETVOL_HD TETVOL_INLINE typename L::F bubble_at(const Vec4T<L>& d, const CornerMomentsT<L>& p) {
    return d.x * (p.x * p.y - p.xy) + d.y * (p.y * p.z - p.yz) + d.z * (p.x * p.z - p.xz) +
           d.w * (p.x * p.y * p.z - p.xyz);
}

// The field along a step as a cubic in s, from the linear face values f_in,
// f_out (the walk's), the step's end moments and the cell's coefficients d;
// its end values are taken as f_start and f_end exactly (the curve is moved by
// the rounding of its own ends, linearly, so a value carried from the previous
// step is kept bit for bit).
template <class L>
TETVOL_HD TETVOL_INLINE CubicT<L> step_cubic(const Vec4T<L>& d, const CornerMomentsT<L>& in,
                                             const CornerMomentsT<L>& out, typename L::F f_in, typename L::F f_out,
                                             typename L::F f_start, typename L::F f_end) {
    using F = typename L::F;
    const F ax = in.x, ay = in.y, az = in.z;
    const F bx = out.x - in.x, by = out.y - in.y, bz = out.z - in.z;
    CubicT<L> c;
    c.c0 = f_in + bubble_at<L>(d, in);
    c.c1 = (f_out - f_in) + d.x * (ax * by + bx * ay - (out.xy - in.xy)) + d.y * (ay * bz + by * az - (out.yz - in.yz)) +
           d.z * (ax * bz + bx * az - (out.xz - in.xz)) +
           d.w * (bx * ay * az + ax * by * az + ax * ay * bz - (out.xyz - in.xyz));
    c.c2 = d.x * bx * by + d.y * by * bz + d.z * bx * bz + d.w * (ax * by * bz + bx * ay * bz + bx * by * az);
    c.c3 = d.w * bx * by * bz;
    // Ends: c(0) = c0 to rounding, c(1) its sum; move them onto the given values.
    const F e0 = f_start - c.c0, e1 = f_end - (c.c0 + c.c1 + c.c2 + c.c3);
    c.c0 = f_start;
    c.c1 = c.c1 + (e1 - e0);
    return c;
}

// Points in (0, 1) where the cubic turns (its derivative's roots), ascending; returns how many.
TETVOL_HD inline int32_t cubic_turning_points(const Cubic& p, float out[2]) {
    const float a = 3.0f * p.c3, b = 2.0f * p.c2, c = p.c1;
    int32_t n = 0;
    float r[2];
    if (a == 0.0f) {
        if (b != 0.0f) r[n++] = -c / b;
    } else {
        const float disc = b * b - 4.0f * a * c;
        if (disc > 0.0f) {
            const float q = -0.5f * (b + copysignf(sqrtf(disc), b));
            if (q != 0.0f) {
                r[n++] = q / a;
                r[n++] = c / q;
            } else {
                r[n++] = 0.0f;
            }
        }
    }
    int32_t m = 0;
    for (int32_t i = 0; i < n; ++i)
        if (r[i] > 0.0f && r[i] < 1.0f) out[m++] = r[i];
    if (m == 2 && out[0] > out[1]) {
        const float t = out[0];
        out[0] = out[1];
        out[1] = t;
    }
    return m;
}

// Where the cubic, monotone on [sa, sb] from fa = p(sa) to fb = p(sb), takes
// `value` (strictly between fa and fb, or equal to either end, which returns
// that end): safeguarded Newton steps inside a shrinking bracket, to the
// float next to the root.
TETVOL_HD inline float cubic_root(const Cubic& p, float value, float sa, float sb, float fa, float fb) {
    if (value == fa) return sa;
    if (value == fb) return sb;
    const bool rising = fb > fa;
    float lo = sa, hi = sb;  // p(lo) on the side of fa, p(hi) on the side of fb
    float s = sa + (sb - sa) * ((value - fa) / (fb - fa));
    if (!(s > lo && s < hi)) s = 0.5f * (lo + hi);
    for (int32_t it = 0; it < 40; ++it) {
        const float v = p(s) - value;
        if (v == 0.0f) return s;
        if ((v < 0.0f) == rising) lo = s;
        else hi = s;
        const float d = p.derivative(s);
        float next = d != 0.0f ? s - v / d : lo;
        if (!(next > lo && next < hi)) next = 0.5f * (lo + hi);
        if (next == s || !(hi - lo > 0.0f) || next == lo || next == hi) break;
        s = next;
    }
    return s;
}

// An interval of a piecewise-linear function: base + (value - anchor) slope.
template <class L>
struct FunctionPieceT {
    Vec4T<L> base, slope;
    typename L::F anchor;
};
using FunctionPiece = FunctionPieceT<Scalar>;

TETVOL_HD inline FunctionPiece function_piece(const TfView& f, int32_t idx) {
    TfCursor c;
    tf_select_interval(f, idx, c);
    return FunctionPiece{c.base, c.slope, c.anchor};
}

template <class L>
TETVOL_HD TETVOL_INLINE FunctionPieceT<L> function_piece(const TfCursorT<L>& c) {
    return FunctionPieceT<L>{c.base, c.slope, c.anchor};
}

// A piece's extinction along it, tau(r) = t[0] + t[1] r + t[2] r^2 + t[3] r^3
// for r in [0, width] (per unit of the ray's t, the field being the cubic f in
// r), and its optical depth, the integral over the piece times `length`.
template <class L>
TETVOL_HD TETVOL_INLINE typename L::F cubic_extinction(const FunctionPieceT<L>& tf, const CubicT<L>& f,
                                                       typename L::F width, typename L::F length,
                                                       typename L::F t[4]) {
    using F = typename L::F;
    const F ts = tf.slope.w;
    t[0] = tf.base.w + ts * (f.c0 - tf.anchor);
    t[1] = ts * f.c1;
    t[2] = ts * f.c2;
    t[3] = ts * f.c3;
    const F total = length * width * (t[0] + width * (F(0.5f) * t[1] + width * (F(1.0f / 3.0f) * t[2] +
                                                                               width * (F(0.25f) * t[3]))));
    return min_lanes(max_lanes(total, F(0.0f)), F(1e30f));
}

// The 4-point Gauss–Legendre rule on [0, 1] (functions, so that device code can read them).
TETVOL_HD TETVOL_INLINE float gauss4_node(int q) {
    return q == 0 ? 0.0694318442029737f : (q == 1 ? 0.3300094782075719f : (q == 2 ? 0.6699905217924281f : 0.9305681557970263f));
}
TETVOL_HD TETVOL_INLINE float gauss4_weight(int q) { return q == 0 || q == 3 ? 0.1739274225687269f : 0.3260725774312731f; }

// Composites, where `on`, a piece of length `span` (in t) whose quadrature sums
// are s_r, s_g, s_b (per unit of the piece) and whose transmittance is
// `through`, of optical depth `total`.
template <class L>
TETVOL_HD TETVOL_INLINE void composite_cubic_piece(typename L::F span, typename L::F s_r, typename L::F s_g,
                                                   typename L::F s_b, typename L::F through, typename L::F total,
                                                   RadianceT<L>& acc, typename L::M on) {
    const typename L::F trans = acc.transmittance;
    acc.r = select(on, acc.r + trans * span * s_r, acc.r);
    acc.g = select(on, acc.g + trans * span * s_g, acc.g);
    acc.b = select(on, acc.b + trans * span * s_b, acc.b);
    acc.transmittance = select(on, trans * through, trans);
    acc.optical_depth = select(on, acc.optical_depth + total, acc.optical_depth);
}

// The optical depth from a piece's start to r, from its extinction's
// coefficients t (cubic_extinction): the quartic integral, clamped at 0.
template <class L>
TETVOL_HD TETVOL_INLINE typename L::F cubic_depth_at(const typename L::F t[4], typename L::F length,
                                                     typename L::F r) {
    using F = typename L::F;
    return max_lanes(length * r * (t[0] + r * (F(0.5f) * t[1] + r * (F(1.0f / 3.0f) * t[2] + r * (F(0.25f) * t[3])))),
                     F(0.0f));
}

// A thin piece (optical depth `total` <= 1/4, from cubic_extinction),
// composited where `on`: 4-point Gauss–Legendre, the transmittance at each
// node by the thin-segment exponential of the exact depth there; with an
// emission field E (`em`, its interval, and `g`, its cubic; null: none) each
// node's light is the medium's colour times its extinction plus E's value
// there. The form every path shares (scalar tracer and packets).
template <class L>
TETVOL_HD TETVOL_INLINE void integrate_thin_cubic(const FunctionPieceT<L>& tf, const CubicT<L>& f,
                                                  const typename L::F t[4], typename L::F width,
                                                  typename L::F length, typename L::F total, RadianceT<L>& acc,
                                                  typename L::M on, const FunctionPieceT<L>* em = nullptr,
                                                  const CubicT<L>* g = nullptr) {
    using F = typename L::F;
    F sum_r(0.0f), sum_g(0.0f), sum_b(0.0f);
    for (int q = 0; q < 4; ++q) {
        const F r = width * F(gauss4_node(q));
        const F v = f(r) - tf.anchor;
        const F tau = max_lanes(tf.base.w + tf.slope.w * v, F(0.0f));
        const F through = F(gauss4_weight(q)) * exp_thin(-cubic_depth_at<L>(t, length, r));
        if (em != nullptr) {
            const F gv = (*g)(r) - em->anchor;
            sum_r = sum_r + through * ((tf.base.x + tf.slope.x * v) * tau + (em->base.x + em->slope.x * gv));
            sum_g = sum_g + through * ((tf.base.y + tf.slope.y * v) * tau + (em->base.y + em->slope.y * gv));
            sum_b = sum_b + through * ((tf.base.z + tf.slope.z * v) * tau + (em->base.z + em->slope.z * gv));
        } else {
            const F w = through * tau;
            sum_r = sum_r + w * (tf.base.x + tf.slope.x * v);
            sum_g = sum_g + w * (tf.base.y + tf.slope.y * v);
            sum_b = sum_b + w * (tf.base.z + tf.slope.z * v);
        }
    }
    composite_cubic_piece<L>(width * length, sum_r, sum_g, sum_b, exp_thin(-total), total, acc, on);
}

// What one piece of a trilinear step carries: the transfer function's interval
// and the field as a cubic in the piece's own parameter r in [0, width] (r =
// s - start), and, with an emission field, E's interval and that field's cubic.
struct CubicPieceInput {
    FunctionPiece tf;
    Cubic f;
    bool emits = false;
    FunctionPiece emission;
    Cubic g;
};

// Composites a piece of the step: width (in s) times `length` (in t) is its
// length along the ray. Transmittance from the extinction's exact integral,
// emission by 4-point Gauss–Legendre on sub-pieces of optical depth at most
// 1/2 (a thin piece, optical depth at most 1/4, is integrate_thin_cubic).
TETVOL_HD inline void integrate_cubic_piece(const CubicPieceInput& in, float width, float length, Radiance& acc) {
    if (!(width > 0.0f) || !(length > 0.0f)) return;
    float t[4];
    const float total = cubic_extinction<Scalar>(in.tf, in.f, width, length, t);
    if (total <= 0.25f) {
        integrate_thin_cubic<Scalar>(in.tf, in.f, t, width, length, total, acc, true,
                                     in.emits ? &in.emission : nullptr, in.emits ? &in.g : nullptr);
        return;
    }
    auto depth = [&](float r) { return cubic_depth_at<Scalar>(t, length, r); };
    // The radiance per unit length at r: colour times extinction, plus the emission field's.
    auto emitted = [&](float r, float out[3]) {
        const float f = in.f(r) - in.tf.anchor;
        float tau = in.tf.base.w + in.tf.slope.w * f;
        tau = tau > 0.0f ? tau : 0.0f;
        out[0] = (in.tf.base.x + in.tf.slope.x * f) * tau;
        out[1] = (in.tf.base.y + in.tf.slope.y * f) * tau;
        out[2] = (in.tf.base.z + in.tf.slope.z * f) * tau;
        if (in.emits) {
            const float g = in.g(r) - in.emission.anchor;
            out[0] += in.emission.base.x + in.emission.slope.x * g;
            out[1] += in.emission.base.y + in.emission.slope.y * g;
            out[2] += in.emission.base.z + in.emission.slope.z * g;
        }
    };
    // Sub-pieces short enough that each holds at most 1/2 of optical depth:
    // the extinction's largest value on the piece bounds its rate.
    const Cubic tau_r{t[0], t[1] * width, t[2] * width * width, t[3] * width * width * width};
    float lo, hi;
    tau_r.bounds01(lo, hi);
    const float rate = hi * width * length;  // the piece's optical depth at the bound
    int32_t n = static_cast<int32_t>(ceilf(fminf(rate, 512.0f) * 2.0f));
    n = n < 1 ? 1 : (n > 1024 ? 1024 : n);
    const float h = width / static_cast<float>(n);
    float sum[3] = {0.0f, 0.0f, 0.0f};
    for (int32_t k = 0; k < n; ++k) {
        const float r0 = h * static_cast<float>(k);
        if (exp_nonpositive(-depth(r0)) < 1e-9f) break;  // what is left cannot show
        for (int q = 0; q < 4; ++q) {
            const float r = r0 + h * gauss4_node(q);
            float e[3];
            emitted(r, e);
            const float w = gauss4_weight(q) * exp_nonpositive(-depth(r));
            for (int c = 0; c < 3; ++c) sum[c] += w * e[c];
        }
    }
    const float trans = acc.transmittance;
    const float scale = h * length;
    acc.r += trans * scale * sum[0];
    acc.g += trans * scale * sum[1];
    acc.b += trans * scale * sum[2];
    acc.transmittance = trans * exp_nonpositive(-total);
    acc.optical_depth += total;
}

// integrate_cubic_piece for a whole step (width 1) with an emission field, in
// lanes, where the step is thick (optical depth above 1/4: thinner ones are
// integrate_thin_cubic) but one sub-piece (its extinction's bound
// gives an optical depth of at most 1/2): the same operations in the same
// order, so each lane gets the scalar function's bits (the packet tracer's
// glowing trilinear steps). Composites where `on`; returns the lanes it took,
// the caller takes the scalar function for the others.
template <class L>
TETVOL_HD TETVOL_INLINE typename L::M integrate_cubic_emitting(const FunctionPieceT<L>& tf, const CubicT<L>& f,
                                                               const FunctionPieceT<L>& em, const CubicT<L>& g,
                                                               typename L::F length, RadianceT<L>& acc,
                                                               typename L::M on) {
    using F = typename L::F;
    using M = typename L::M;
    const F one(1.0f), zero(0.0f);
    F t[4];
    const F total = cubic_extinction<L>(tf, f, one, length, t);
    const CubicT<L> tau_r{t[0], t[1] * one, t[2] * one * one, t[3] * one * one * one};
    F lo, hi;
    tau_r.bounds01(lo, hi);
    const F rate = hi * one * length;
    const M single = on & (length > zero) & (rate * F(2.0f) <= one);  // ceil(2 rate) <= 1: one sub-piece
    if (!any(single)) return single;
    F sum_r(0.0f), sum_g(0.0f), sum_b(0.0f);
    for (int q = 0; q < 4; ++q) {
        const F r = zero + one * F(gauss4_node(q));
        const F fv = f(r) - tf.anchor;
        const F tau = max_lanes(tf.base.w + tf.slope.w * fv, zero);
        const F gv = g(r) - em.anchor;
        const F e_r = (tf.base.x + tf.slope.x * fv) * tau + (em.base.x + em.slope.x * gv);
        const F e_g = (tf.base.y + tf.slope.y * fv) * tau + (em.base.y + em.slope.y * gv);
        const F e_b = (tf.base.z + tf.slope.z * fv) * tau + (em.base.z + em.slope.z * gv);
        const F w = F(gauss4_weight(q)) * exp_nonpositive(-cubic_depth_at<L>(t, length, r));
        sum_r = sum_r + w * e_r;
        sum_g = sum_g + w * e_g;
        sum_b = sum_b + w * e_b;
    }
    composite_cubic_piece<L>(one * length, sum_r, sum_g, sum_b, exp_nonpositive(-total), total, acc, single);
    return single;
}

}  // namespace tetvol
