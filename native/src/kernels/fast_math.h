// SPDX-License-Identifier: GPL-3.0-or-later
//
// exp of a non-positive argument, inline and branch-free in every lane type,
// to about 2e-8 relative error (the fit: tools/fit_special_functions.py). A
// library expf is a function call on the host, cannot run eight lanes at
// once, and would give the host and the device different results.
#pragma once

#include <cstdint>

#include "../common/host_device.h"
#include "lanes.h"
#include "special_function_coeffs.h"

namespace tetvol {

// e^x for x <= 0; arguments below -87, and NaN, give e^-87 (~1.6e-38, the
// smallest normal float), which is zero for every use here; arguments above 0
// (+inf included) read as 0 and give 1. The clamp keeps the exponent n in
// [-126, 0], so the conversion to integer and exp2_int are always defined.
template <class F>
TETVOL_HD TETVOL_INLINE F exp_nonpositive(F x) {
    using namespace special_fit;
    x = min_lanes(max_lanes(x, F(-87.0f)), F(0.0f));
    // x = n ln2 + r, |r| <= ln2 / 2; truncating y - 0.5 rounds y <= 0 to nearest.
    const F y = x * F(1.44269504088896341f);
    const auto n = truncate_to_int(y - F(0.5f));
    const F fn = to_float(n);
    F r = x - fn * F(0.693359375f);  // Cody–Waite: ln2 in two parts
    r = r - fn * F(-2.12194440e-4f);
    // Degree-6 fit evaluated by Estrin's scheme: three levels of multiply-add
    // instead of a chain of six.
    const F r2 = r * r;
    const F p01 = F(exp_c0) + F(exp_c1) * r, p23 = F(exp_c2) + F(exp_c3) * r, p45 = F(exp_c4) + F(exp_c5) * r;
    const F p = (p01 + r2 * p23) + (r2 * r2) * (p45 + r2 * F(exp_c6));
    return p * exp2_int(n);
}

// 1 - e^x for -1/4 <= x <= 0 (the opacity of a thin segment, see psi_thin):
// the terms of exp_thin's fit beyond its constant, fitted to e^x - 1 in
// relative error, so it is accurate to a few 1e-9 relatively however small x
// is, where 1 - exp_thin(x) would cancel.
template <class F>
TETVOL_HD TETVOL_INLINE F one_minus_exp_thin(F x) {
    using namespace special_fit;
    return x * (F(-exp_thin_c1) +
                x * (F(-exp_thin_c2) + x * (F(-exp_thin_c3) + x * (F(-exp_thin_c4) + x * F(-exp_thin_c5)))));
}

// e^x for -1/4 <= x <= 0 (the transmittance of a thin segment): a degree-5
// fit with no range reduction, half the work of exp_nonpositive. Bit for bit
// 1 - one_minus_exp_thin(x) (negated coefficients round alike). A polynomial,
// so safe on any input, but e^x only on [-1/4, 0]: unclamped, being on the
// per-step hot path, where the thin test guarantees the range.
template <class F>
TETVOL_HD TETVOL_INLINE F exp_thin(F x) {
    return F(special_fit::exp_thin_c0) - one_minus_exp_thin(x);
}

}  // namespace tetvol
