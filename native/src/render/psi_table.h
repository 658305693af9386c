// SPDX-License-Identifier: GPL-3.0-or-later
//
// The partial pre-integration table (kernels/psi.h) and the double-precision
// quadrature that fills it. The quadrature shares nothing with the float
// closed form of psi_exact, so each checks the other in the tests.
#pragma once

#include <memory>
#include <vector>

namespace tetvol {

// psi(a, b) = int_0^1 exp(-(a x + (b - a) x^2 / 2)) dx in double, by
// Gauss–Legendre panels sized so the exponent changes by at most 2 across a
// panel, stopping once the integrand is below 1e-19. Accurate to about 1e-15.
double psi_reference(double a, double b);

using PsiTable = std::shared_ptr<const std::vector<float>>;

// n x n table at gamma_i = i / (n - 1) on both axes (depth = psi_depth_of_gamma).
// The tables of the kPsiTablesKept sizes used last are kept (a 512^2 table
// takes 0.1 s to build and 1 MB); a frame holds its table while it renders,
// so evicting one never pulls it from under a renderer. Thread-safe.
constexpr int kPsiTablesKept = 4;
PsiTable psi_table(int n, int threads);

}  // namespace tetvol
