// SPDX-License-Identifier: GPL-3.0-or-later
//
// The two transcendental functions of the integration inner loop, inline and
// branch-free on host and device: exp of a non-positive argument and an
// approximate reciprocal square root, both to about 2e-7 relative error (far
// below the float32 rounding of the accumulated colour). A library expf is a
// function call on the host, and its result would differ between the host
// and the device.
#pragma once

#include <cmath>
#include <cstdint>
#include <cstring>

#include "../common/host_device.h"
#include "special_function_coeffs.h"

#if !TETVOL_DEVICE_PASS && (defined(__SSE__) || defined(__x86_64__) || defined(_M_X64))
#include <xmmintrin.h>
#define TETVOL_HAVE_SSE_RSQRT 1
#endif

namespace tetvol {

// e^x for x <= 0; arguments below -87 give e^-87 (~1.6e-38, the smallest
// normal float), which is zero for every use here.
TETVOL_HD inline float exp_nonpositive(float x) {
    x = x > -87.0f ? x : -87.0f;
    // x = n ln2 + r, |r| <= ln2 / 2; truncating y - 0.5 rounds y <= 0 to nearest.
    const float y = x * 1.44269504088896341f;
    const int n = static_cast<int>(y - 0.5f);
    const float fn = static_cast<float>(n);
    float r = x - fn * 0.693359375f;  // Cody–Waite: ln2 in two parts
    r = r - fn * -2.12194440e-4f;
    // Degree-6 fit (tools/fit_special_functions.py), evaluated by Estrin's
    // scheme: three levels of multiply-add instead of a chain of six.
    using namespace special_fit;
    const float r2 = r * r;
    const float p01 = exp_c0 + exp_c1 * r, p23 = exp_c2 + exp_c3 * r, p45 = exp_c4 + exp_c5 * r;
    const float p = (p01 + r2 * p23) + (r2 * r2) * (p45 + r2 * exp_c6);
    const uint32_t bits = static_cast<uint32_t>(n + 127) << 23;
    float scale;
#if TETVOL_DEVICE_PASS
    scale = __uint_as_float(bits);
#else
    std::memcpy(&scale, &bits, sizeof(scale));
#endif
    return p * scale;
}

// 1 / sqrt(x) for x > 0.
TETVOL_HD inline float rsqrt_approx(float x) {
#if TETVOL_DEVICE_PASS
    return rsqrtf(x);
#elif defined(TETVOL_HAVE_SSE_RSQRT)
    const float y = _mm_cvtss_f32(_mm_rsqrt_ss(_mm_set_ss(x)));
    return y * (1.5f - 0.5f * x * y * y);  // one Newton step: 12 bits -> 22 bits
#else
    return 1.0f / sqrtf(x);
#endif
}

}  // namespace tetvol
