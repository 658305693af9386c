// SPDX-License-Identifier: GPL-3.0-or-later
//
// float32 scaled complementary error function erfcx(x) = exp(x^2) erfc(x) and
// Dawson's integral F(x) = exp(-x^2) int_0^x exp(t^2) dt, for x >= 0, with a
// relative error of a few 1e-7 (the fits are in special_function_coeffs.h,
// made by tools/fit_special_functions.py). No exp, no library call: a handful
// of multiply-adds and one or two divisions, in every lane type.
//
// Outside x >= 0, and for NaN, both read x as 0 (erfcx 1, Dawson 0); erfcx
// reads x above 1e30 (+inf included) as 1e30, where it is 5.6e-31 (its fit's
// argument (x - k) / (x + k) would be inf / inf at +inf). Dawson's integral
// needs no upper clamp: its asymptotic branch gives 0 at +inf.
#pragma once

#include "../common/host_device.h"
#include "lanes.h"
#include "special_function_coeffs.h"

namespace tetvol {

template <class F>
TETVOL_HD inline F erfcx_f(F x) {
    x = min_lanes(max_lanes(x, F(0.0f)), F(1e30f));
    const F k(special_fit::erfcx_k);
    const F t = (x - k) / (x + k);
    return special_fit::erfcx_scaled(t) / (F(1.0f) + F(2.0f) * x);
}

template <class F>
TETVOL_HD inline F dawson_f(F x) {
    const float a = special_fit::dawson_a;
    const float b = special_fit::dawson_b_hi;
    x = max_lanes(x, F(0.0f));
    const auto small = x <= F(a);
    const auto mid = and_not(x <= F(b), small);
    F out(0.0f);
    if (any(small)) out = x * special_fit::dawson_small(F(2.0f) * x * x / F(a * a) - F(1.0f));
    if (!all(small)) {
        const F inv = F(1.0f) / x;
        F rest(0.0f);
        if (any(mid)) rest = inv * special_fit::dawson_mid((inv - F(1.0f / b)) / F(1.0f / a - 1.0f / b) * F(2.0f) - F(1.0f));
        if (!all(small | mid)) {
            // Asymptotic series 1/(2x) (1 + 1/(2x^2) + 3/(4x^4) + 15/(8x^6) + 105/(16x^8)).
            const F r = inv * inv;
            const F tail = F(0.5f) * inv * (F(1.0f) + r * (F(0.5f) + r * (F(0.75f) + r * (F(1.875f) + r * F(6.5625f)))));
            rest = select(mid, rest, tail);
        }
        out = select(small, out, rest);
    }
    return out;
}

}  // namespace tetvol
