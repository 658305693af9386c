// SPDX-License-Identifier: GPL-3.0-or-later
//
// The partial pre-integration table (kernels/psi.h) and the double-precision
// quadrature that fills it. The quadrature shares nothing with the float
// closed form of psi_exact, so each checks the other in the tests.
#pragma once

#include <vector>

namespace tetvol {

// psi(a, b) = int_0^1 exp(-(a x + (b - a) x^2 / 2)) dx in double, by
// Gauss–Legendre panels sized so the exponent changes by at most 2 across a
// panel, stopping once the integrand is below 1e-19. Accurate to about 1e-15.
double psi_reference(double a, double b);

// n x n table at gamma_i = i / (n - 1) on both axes (depth = psi_depth_of_gamma).
// Built once per size and kept for the life of the process; thread-safe.
const std::vector<float>& psi_table(int n, int threads);

}  // namespace tetvol
