// SPDX-License-Identifier: GPL-3.0-or-later
//
// float32 scaled complementary error function erfcx(x) = exp(x^2) erfc(x) and
// Dawson's integral F(x) = exp(-x^2) int_0^x exp(t^2) dt, for x >= 0, with a
// relative error of a few 1e-7 (the fits are in special_function_coeffs.h,
// made by tools/fit_special_functions.py). No exp, no library call: a handful
// of multiply-adds and one or two divisions, on the host and on the device.
#pragma once

#include "../common/host_device.h"
#include "special_function_coeffs.h"

namespace tetvol {

TETVOL_HD inline float erfcx_f(float x) {
    const float k = special_fit::erfcx_k;
    const float t = (x - k) / (x + k);
    return special_fit::erfcx_scaled(t) / (1.0f + 2.0f * x);
}

TETVOL_HD inline float dawson_f(float x) {
    const float a = special_fit::dawson_a;
    const float b = special_fit::dawson_b_hi;
    if (x <= a) return x * special_fit::dawson_small(2.0f * x * x / (a * a) - 1.0f);
    const float inv = 1.0f / x;
    if (x <= b) return inv * special_fit::dawson_mid((inv - 1.0f / b) / (1.0f / a - 1.0f / b) * 2.0f - 1.0f);
    // Asymptotic series 1/(2x) (1 + 1/(2x^2) + 3/(4x^4) + 15/(8x^6) + 105/(16x^8)).
    const float r = inv * inv;
    return 0.5f * inv * (1.0f + r * (0.5f + r * (0.75f + r * (1.875f + r * 6.5625f))));
}

}  // namespace tetvol
