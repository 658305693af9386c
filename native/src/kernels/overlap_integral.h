// SPDX-License-Identifier: GPL-3.0-or-later
//
// Emission–absorption where several media overlap. Over a piece of length D
// on which every medium's colour C_i and extinction tau_i vary linearly (no
// control value of any transfer function crossed), the media add:
// extinction tau = sum tau_i (linear), emission E = sum C_i tau_i (quadratic in
// the depth, unless one medium alone is present). With u = x / D in [0, 1],
// A = tau(0) D and B = tau(1) D, the piece transmits
//
//   zeta = exp(-(A + B) / 2)  and emits  D int_0^1 E(u) T(u) du,
//   T(u) = exp(-(A u + (B - A) u^2 / 2)).
//
// For one medium this is partial pre-integration's C_f (1 - psi) + C_b (psi -
// zeta) (kernels/volume_integral.h). With a quadratic E it needs the moments
// int u^k T du, k <= 2, whose closed forms (by parts from psi) divide by
// B - A and cancel catastrophically as the extinction becomes constant, which
// it is on every plateau of a transfer function. The integral is taken instead
// by 4-point Gauss–Legendre on sub-pieces of optical depth at most 1/2, with
// T evaluated exactly at each node: on such a sub-piece the integrand is a
// quadratic times an exponential that changes by a factor of at most e^(1/2),
// for which the rule's error is below 1e-9 relative, far under float32
// rounding. Sub-pieces stop once T < 1e-9 (what is left cannot show). A thin
// piece (A + B <= 1/2) is one sub-piece whose T comes from the thin-segment
// polynomial instead of exp.
#pragma once

#include <cmath>
#include <cstdint>

#include "../common/vec.h"
#include "fast_math.h"
#include "volume_integral.h"

namespace tetvol {

// The medium-by-medium ends of one piece: colour (x, y, z) and extinction (w)
// at the front and at the back.
struct MediumEnds {
    Vec4f front, back;
};

// Optical depth per unit of u at u (the rate r(u) = A + (B - A) u) and the
// largest step h from u over which the depth r(u) h + (B - A) h^2 / 2 stays
// within `budget`.
TETVOL_HD inline float depth_step(float a, float b, float u, float budget) {
    const float rate = a + (b - a) * u;
    const float k = 0.5f * (b - a);
    if (k > 0.0f) return 2.0f * budget / (rate + sqrtf(rate * rate + 4.0f * k * budget));
    return rate > 0.0f ? budget / rate : 1.0f;
}

// Composites one piece of length `length` holding `n` overlapping media into
// acc (premultiplied colour and transmittance, front to back). `extra`, when
// given, is radiance per unit length of its own (an emission field: front in
// extra[0], back in extra[1]) going linearly along the piece and added to the
// media's colour times extinction.
TETVOL_HD inline void integrate_overlap_piece(float length, int32_t n, const MediumEnds* media, Radiance& acc,
                                              const Vec3f* extra = nullptr) {
    // Emission E(u) = e0 + e1 u + e2 u^2 per channel (units of 1/u: times D).
    float e0[3] = {0, 0, 0}, e1[3] = {0, 0, 0}, e2[3] = {0, 0, 0};
    if (extra) {
        const float ef[3] = {extra[0].x, extra[0].y, extra[0].z}, eb[3] = {extra[1].x, extra[1].y, extra[1].z};
        for (int c = 0; c < 3; ++c) {
            e0[c] = ef[c] * length;
            e1[c] = (eb[c] - ef[c]) * length;
        }
    }
    float a = 0.0f, b = 0.0f;
    for (int32_t i = 0; i < n; ++i) {
        const Vec4f& f = media[i].front;
        const Vec4f& k = media[i].back;
        const float t0 = f.w * length, t1 = k.w * length;
        a += t0;
        b += t1;
        const float cf[3] = {f.x, f.y, f.z}, cb[3] = {k.x, k.y, k.z};
        for (int c = 0; c < 3; ++c) {
            // (cf + (cb - cf) u)(t0 + (t1 - t0) u)
            e0[c] += cf[c] * t0;
            e1[c] += cf[c] * (t1 - t0) + (cb[c] - cf[c]) * t0;
            e2[c] += (cb[c] - cf[c]) * (t1 - t0);
        }
    }
    if (!(a + b > 0.0f)) {
        // No extinction: the emission's own integral, D (E(0) + E(1)) / 2 (the media emit nothing).
        if (extra) {
            const float trans = acc.transmittance;
            acc.r += trans * (e0[0] + 0.5f * e1[0]);
            acc.g += trans * (e0[1] + 0.5f * e1[1]);
            acc.b += trans * (e0[2] + 0.5f * e1[2]);
        }
        return;
    }
    a = a < 1e30f ? a : 1e30f;
    b = b < 1e30f ? b : 1e30f;
    constexpr float kNodes[4] = {0.0694318442029737f, 0.3300094782075719f, 0.6699905217924281f,
                                 0.9305681557970263f};  // on [0, 1]
    constexpr float kWeights[4] = {0.1739274225687269f, 0.3260725774312731f, 0.3260725774312731f,
                                   0.1739274225687269f};
    double sum[3] = {0.0, 0.0, 0.0};
    if (a + b <= 0.5f) {
        // Thin (the common piece on a fine mesh): one sub-piece, and T by the
        // thin-segment exponential, exact to float there (kernels/fast_math.h).
        for (int q = 0; q < 4; ++q) {
            const float x = kNodes[q];
            const float w = kWeights[q] * exp_thin(-(a * x + 0.5f * (b - a) * x * x));
            for (int c = 0; c < 3; ++c) sum[c] += w * (e0[c] + x * (e1[c] + x * e2[c]));
        }
        const float trans = acc.transmittance;
        acc.r += trans * static_cast<float>(sum[0]);
        acc.g += trans * static_cast<float>(sum[1]);
        acc.b += trans * static_cast<float>(sum[2]);
        acc.transmittance = trans * exp_thin(-0.5f * (a + b));
        acc.optical_depth += 0.5f * (a + b);
        return;
    }
    float u = 0.0f;
    for (int guard = 0; guard < 256 && u < 1.0f; ++guard) {
        float h = depth_step(a, b, u, 0.5f);
        if (!(h < 1.0f - u)) h = 1.0f - u;
        for (int q = 0; q < 4; ++q) {
            const float x = u + h * kNodes[q];
            const float t = expf(-(a * x + 0.5f * (b - a) * x * x));
            const float w = h * kWeights[q] * t;
            for (int c = 0; c < 3; ++c) sum[c] += w * (e0[c] + x * (e1[c] + x * e2[c]));
        }
        u += h;
        if (expf(-(a * u + 0.5f * (b - a) * u * u)) < 1e-9f) break;
    }
    const float trans = acc.transmittance;
    acc.r += trans * static_cast<float>(sum[0]);
    acc.g += trans * static_cast<float>(sum[1]);
    acc.b += trans * static_cast<float>(sum[2]);
    acc.transmittance = trans * expf(-0.5f * (a + b));
    acc.optical_depth += 0.5f * (a + b);
}

// integrate_overlap_piece for one medium and an emission field, in lanes,
// where the piece is thin (optical depth A + B <= 1/2, or none): the same
// operations in the same order, so each lane gets the scalar function's bits
// (the packet tracer's glowing steps; its caller checks `thin` and takes the
// scalar function for the other lanes). Composites where `on`.
template <class L>
TETVOL_HD TETVOL_INLINE typename L::M integrate_emitting_thin(typename L::F length, const Vec4T<L>& cf,
                                                              const Vec4T<L>& cb, const Vec4T<L>& ef,
                                                              const Vec4T<L>& eb, RadianceT<L>& acc, typename L::M on) {
    using F = typename L::F;
    using D = typename L::D;
    const F zero(0.0f);
    const F t0 = cf.w * length, t1 = cb.w * length;
    const F fc[3] = {cf.x, cf.y, cf.z}, bc[3] = {cb.x, cb.y, cb.z};
    const F fe[3] = {ef.x, ef.y, ef.z}, be[3] = {eb.x, eb.y, eb.z};
    F e0[3], e1[3], e2[3];
    for (int c = 0; c < 3; ++c) {
        e0[c] = fe[c] * length + fc[c] * t0;
        e1[c] = (be[c] - fe[c]) * length + (fc[c] * (t1 - t0) + (bc[c] - fc[c]) * t0);
        e2[c] = zero + (bc[c] - fc[c]) * (t1 - t0);
    }
    F a = zero + t0, b = zero + t1;
    const typename L::M absorbs = a + b > zero;
    a = min_lanes(a, F(1e30f));
    b = min_lanes(b, F(1e30f));
    const typename L::M thin = !absorbs | (a + b <= F(0.5f));
    const F trans = acc.transmittance;
    // No extinction: the emission's own integral, D (E(0) + E(1)) / 2.
    const typename L::M clear = on & !absorbs;
    // Thin: 4-point Gauss-Legendre, T by the thin-segment exponential, the sums in double.
    constexpr float kNodes[4] = {0.0694318442029737f, 0.3300094782075719f, 0.6699905217924281f,
                                 0.9305681557970263f};  // as integrate_overlap_piece's
    constexpr float kWeights[4] = {0.1739274225687269f, 0.3260725774312731f, 0.3260725774312731f,
                                   0.1739274225687269f};
    D sum[3] = {D(0.0), D(0.0), D(0.0)};
    for (int q = 0; q < 4; ++q) {
        const F x(kNodes[q]);
        const F w = F(kWeights[q]) * exp_thin(-(a * x + F(0.5f) * (b - a) * x * x));
        for (int c = 0; c < 3; ++c) sum[c] = sum[c] + to_double(w * (e0[c] + x * (e1[c] + x * e2[c])));
    }
    const typename L::M lit = on & absorbs & thin;
    acc.r = select(clear, acc.r + trans * (e0[0] + F(0.5f) * e1[0]), select(lit, acc.r + trans * to_float(sum[0]), acc.r));
    acc.g = select(clear, acc.g + trans * (e0[1] + F(0.5f) * e1[1]), select(lit, acc.g + trans * to_float(sum[1]), acc.g));
    acc.b = select(clear, acc.b + trans * (e0[2] + F(0.5f) * e1[2]), select(lit, acc.b + trans * to_float(sum[2]), acc.b));
    acc.transmittance = select(lit, trans * exp_thin(-F(0.5f) * (a + b)), trans);
    acc.optical_depth = select(lit, acc.optical_depth + F(0.5f) * (a + b), acc.optical_depth);
    return thin;
}

}  // namespace tetvol
