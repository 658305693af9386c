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

// One medium and an emission field on a thin piece (optical depth A + B <=
// 1/2), in lanes: the medium's own light by partial pre-integration, C_f (1 -
// psi) + C_b (psi - zeta) (thin_weights, as integrate_piece), and the field's,
// linear from E_f to E_b, as D (E_f (psi - m) + E_b m) with m = int_0^1 u T du
// (emission_back_thin): the same integral as integrate_overlap_piece's, in
// closed form, a third of its operations. Composites where `on` and returns
// the thin lanes; the caller integrates the others with integrate_overlap_piece.
template <class L>
TETVOL_HD TETVOL_INLINE typename L::M integrate_emitting_thin(typename L::F length, const Vec4T<L>& cf,
                                                              const Vec4T<L>& cb, const Vec4T<L>& ef,
                                                              const Vec4T<L>& eb, RadianceT<L>& acc, typename L::M on) {
    using F = typename L::F;
    const F a = min_lanes(cf.w * length, F(1e30f)), b = min_lanes(cb.w * length, F(1e30f));
    const F depth = a + b;
    const typename L::M thin = depth <= F(special_fit::psi_thin_depth);
    const F half = F(-0.5f) * depth;
    F zeta, wf, wb;
    thin_weights<F>(a, b, half, zeta, wf, wb);
    const F back = emission_back_thin(a, b);
    const F front = (F(1.0f) - wf) - back;
    const F eff = length * front, efb = length * back;
    const typename L::M lit = on & thin;
    const F t = acc.transmittance;
    acc.r = select(lit, acc.r + t * ((cf.x * wf + cb.x * wb) + (ef.x * eff + eb.x * efb)), acc.r);
    acc.g = select(lit, acc.g + t * ((cf.y * wf + cb.y * wb) + (ef.y * eff + eb.y * efb)), acc.g);
    acc.b = select(lit, acc.b + t * ((cf.z * wf + cb.z * wb) + (ef.z * eff + eb.z * efb)), acc.b);
    acc.transmittance = select(lit, t * zeta, t);
    acc.optical_depth = select(lit, acc.optical_depth - half, acc.optical_depth);
    return thin;
}

}  // namespace tetvol
