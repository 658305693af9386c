# SPDX-License-Identifier: GPL-3.0-or-later
"""Fit the float32 approximations of erfcx and Dawson's integral used by the
table-free ("exact") partial pre-integration kernel, and write them as a C++
header.

Why fit our own: the kernel must run in float32 on the CPU and on the GPU with
no library call (CUDA has erfcx but no Dawson; C++ has neither), and published
tables such as Numerical Recipes' come with licence terms we do not want in a
GPL code base. Chebyshev fits against SciPy's double-precision functions are a
few lines and reproducible: run

    python tools/fit_special_functions.py > native/src/kernels/special_function_coeffs.h

It also fits the polynomial of exp_nonpositive (native/src/common/fast_math.h):
e^r on |r| <= ln2 / 2, degree 6; and psi_thin (native/src/kernels/psi.h):
psi(a, b) - 1 on the triangle a, b >= 0, a + b <= 1/2, a polynomial of total
degree 4 in a and b with no constant term and psi's own linear terms, the
others by least squares reweighted towards minimax (Lawson), so that 1 - psi,
the emission weight of such a segment, is accurate however thin it is (see
fit_psi_thin); with exp_thin, e^x on [-1/4, 0] (the transmittance of those
segments) without range reduction, degree 5, its terms beyond the constant
fitted to e^x - 1 in relative error likewise (1 - zeta, the segment's
opacity); and on the same triangle the first moment of the transmittance,
int_0^1 u e^-(a u + (b - a) u^2 / 2) du, the weight of an emission field's
value at the back of a thin segment (kernels/overlap_integral.h), degree 4
with its series' constant and linear terms 1/2 - 5a/24 - b/8.

Forms (x >= 0):
  erfcx(x)  = ChebE(y) / (1 + 2x),          y = (x - 2) / (x + 2)
  dawson(x) = x * ChebA(2 x^2 / 6.25 - 1),  x <= 2.5
            = (1/x) * ChebB(t),             2.5 < x <= 10, t affine in 1/x
            = asymptotic series,            x > 10
"""
import sys

import numpy as np
from numpy.polynomial import chebyshev as cheb
from scipy.special import dawsn, erfcx

N_NODES = 4000
ERFCX_K = 2.0
ERFCX_DEGREE = 12
DAWSON_A = 2.5
DAWSON_A_DEGREE = 12
DAWSON_B_HI = 10.0
DAWSON_B_DEGREE = 13


def nodes():
    return np.cos(np.pi * (np.arange(N_NODES) + 0.5) / N_NODES)


def fit_erfcx():
    y = nodes()
    x = ERFCX_K * (1 + y) / (1 - y)
    coeffs = cheb.chebfit(y, (1 + 2 * x) * erfcx(x), ERFCX_DEGREE)
    xt = np.concatenate([np.linspace(0, 20, 400001), np.geomspace(20, 1e12, 20001)])
    approx = cheb.chebval((xt - ERFCX_K) / (xt + ERFCX_K), coeffs) / (1 + 2 * xt)
    return coeffs, np.max(np.abs(approx / erfcx(xt) - 1))


def fit_dawson_a():
    t = nodes()
    x = np.sqrt((t + 1) / 2) * DAWSON_A
    g = np.where(x > 0, dawsn(x) / np.where(x > 0, x, 1), 1.0)
    coeffs = cheb.chebfit(t, g, DAWSON_A_DEGREE)
    xt = np.linspace(1e-6, DAWSON_A, 200001)
    approx = xt * cheb.chebval(2 * xt * xt / DAWSON_A**2 - 1, coeffs)
    return coeffs, np.max(np.abs(approx / dawsn(xt) - 1))


def dawson_b_variable(x):
    return (1 / x - 1 / DAWSON_B_HI) / (1 / DAWSON_A - 1 / DAWSON_B_HI) * 2 - 1


def fit_dawson_b():
    t = nodes()
    u = (t + 1) / 2 * (1 / DAWSON_A - 1 / DAWSON_B_HI) + 1 / DAWSON_B_HI
    x = 1 / u
    coeffs = cheb.chebfit(t, x * dawsn(x), DAWSON_B_DEGREE)
    xt = np.linspace(DAWSON_A, DAWSON_B_HI, 200001)
    approx = cheb.chebval(dawson_b_variable(xt), coeffs) / xt
    return coeffs, np.max(np.abs(approx / dawsn(xt) - 1))


EXP_DEGREE = 6


def fit_exp():
    h = np.log(2) / 2 + 1e-3
    r = nodes() * h
    coeffs = cheb.cheb2poly(cheb.chebfit(r / h, np.exp(r), EXP_DEGREE)) / h ** np.arange(EXP_DEGREE + 1)
    coeffs = coeffs.astype(np.float32).astype(np.float64)
    rt = np.linspace(-h, h, 200001)
    return coeffs, np.max(np.abs(np.polynomial.polynomial.polyval(rt, coeffs) / np.exp(rt) - 1))


PSI_THIN_DEPTH = 0.5
PSI_THIN_DEGREE = 4


EXP_THIN_DEGREE = 5


def fit_exp_thin():
    """e^x = 1 + x g(x) on [-h, 0]: g, of degree 4, fitted to (e^x - 1) / x, so that x g(x) is
    within a few 1e-9 of e^x - 1 relatively, down to x = 0."""
    h = PSI_THIN_DEPTH / 2
    t = nodes()
    x = h * (t - 1) / 2
    poly_t = np.polynomial.Polynomial(cheb.cheb2poly(cheb.chebfit(t, np.expm1(x) / x, EXP_THIN_DEGREE - 1)))
    g = poly_t(np.polynomial.Polynomial([1, 2 / h])).coef  # in x = h (t - 1) / 2
    coeffs = np.concatenate([[1.0], g]).astype(np.float32).astype(np.float64)
    xt = np.linspace(-h, 0, 200001)
    xs = -np.geomspace(1e-12, h, 20001)
    minus_one = np.polynomial.polynomial.polyval(xs, np.concatenate([[0.0], coeffs[1:]]))
    return coeffs, max(np.max(np.abs(np.polynomial.polynomial.polyval(xt, coeffs) / np.exp(xt) - 1)),
                       np.max(np.abs(minus_one / np.expm1(xs) - 1)))


def psi_thin_terms():
    """Exponents (i, j) of a^i b^j in the order psi_thin's Horner scheme reads them."""
    return [(i, n - i) for n in range(1, PSI_THIN_DEGREE + 1) for i in range(n, -1, -1)]


def psi_double(a, b):
    """psi by 40-point Gauss-Legendre in double: the integrand is entire and, for
    a + b <= 1/2, within 1e-15 of its degree-79 interpolant."""
    x, w = np.polynomial.legendre.leggauss(40)
    x, w = 0.5 * (x + 1), 0.5 * w
    a, b = np.asarray(a)[..., None], np.asarray(b)[..., None]
    return (w * np.exp(-(a * x + 0.5 * (b - a) * x * x))).sum(-1)


def psi_minus_one(a, b):
    """psi - 1 in double without cancellation: -int_0^1 (1 - e^-u(x)) dx with u(x) = a x + (b - a) x^2 / 2,
    by 40-point Gauss-Legendre on -expm1."""
    x, w = np.polynomial.legendre.leggauss(40)
    x, w = 0.5 * (x + 1), 0.5 * w
    a, b = np.asarray(a)[..., None], np.asarray(b)[..., None]
    return (w * np.expm1(-(a * x + 0.5 * (b - a) * x * x))).sum(-1)


def thin_triangle(rng, n):
    """Points of the triangle a, b >= 0, a + b <= 1/2: uniform, and log-spaced towards its corner
    (where the relative error of psi - 1 is decided by the linear terms)."""
    a, b = rng.uniform(0, PSI_THIN_DEPTH, (2, n))
    keep = a + b <= PSI_THIN_DEPTH
    depth = np.geomspace(1e-10, PSI_THIN_DEPTH, n // 4)
    share = rng.uniform(0, 1, n // 4)
    share[:8], share[8:16] = 0.0, 1.0
    return np.concatenate([a[keep], depth * share]), np.concatenate([b[keep], depth * (1 - share)])


def lawson(design, rhs, rounds=200):
    """Least squares reweighted towards the minimax solution (Lawson's algorithm): coefficients whose
    largest residual of design @ c - rhs is nearly the least."""
    weight = np.ones(len(rhs))
    for _ in range(rounds):
        coeffs = np.linalg.lstsq(design * weight[:, None], rhs * weight, rcond=None)[0]
        residual = np.abs(design @ coeffs - rhs)
        weight = weight * np.sqrt(residual / residual.max() + 1e-3)
        weight /= weight.max()
    return coeffs


def fit_psi_thin():
    """psi - 1 = sum c_ij a^i b^j (no constant term). The linear terms are psi's own, -a/3 - b/6
    (rounded to float), so that 1 - psi is right to float precision relatively however thin the
    segment; the others minimise the largest error relative to |psi - 1| + 0.05 (relative for thin
    segments, absolute for the thickest) by Lawson's reweighted least squares."""
    g = np.linspace(0, PSI_THIN_DEPTH, 301)
    a, b = (v.ravel() for v in np.meshgrid(g, g))
    keep = (a + b <= PSI_THIN_DEPTH * (1 + 1e-12)) & (a + b > 0)
    depth = np.geomspace(1e-8, PSI_THIN_DEPTH, 200)
    share = np.linspace(0, 1, 21)
    a = np.concatenate([a[keep], np.outer(depth, share).ravel()])
    b = np.concatenate([b[keep], np.outer(depth, 1 - share).ravel()])
    terms = psi_thin_terms()
    linear = {(1, 0): float(np.float32(-1 / 3)), (0, 1): float(np.float32(-1 / 6))}
    rest = [t for t in terms if t not in linear]
    target = psi_minus_one(a, b)
    scale = 1 / (np.abs(target) + 0.05)
    design = np.stack([a**i * b**j for i, j in rest], -1) * scale[:, None]
    rhs = (target - linear[(1, 0)] * a - linear[(0, 1)] * b) * scale
    coeffs = lawson(design, rhs)
    fitted = {**dict(zip(rest, coeffs.astype(np.float32).astype(np.float64))), **linear}
    coeffs = np.array([fitted[t] for t in terms])
    at, bt = thin_triangle(np.random.default_rng(7), 400000)
    approx = np.stack([at**i * bt**j for i, j in terms], -1) @ coeffs
    exact = psi_minus_one(at, bt)
    thin = (at + bt > 0) & (at + bt < 1e-3)
    return (dict(zip(terms, coeffs)), np.max(np.abs(approx - exact)),
            np.max(np.abs(approx[thin] / exact[thin] - 1)))


def first_moment(a, b):
    """int_0^1 u T(u) du, T(u) = e^-(a u + (b - a) u^2 / 2), by 40-point Gauss-Legendre in double."""
    x, w = np.polynomial.legendre.leggauss(40)
    x, w = 0.5 * (x + 1), 0.5 * w
    a, b = np.asarray(a)[..., None], np.asarray(b)[..., None]
    return (w * x * np.exp(-(a * x + 0.5 * (b - a) * x * x))).sum(-1)


def fit_emission_back_thin():
    """int_0^1 u T(u) du = sum c_ij a^i b^j on the thin triangle: the constant 1/2 and linear terms
    -5/24, -1/8 of its series, the others minimising the largest absolute error (Lawson)."""
    at, bt = thin_triangle(np.random.default_rng(11), 200000)
    terms = [(0, 0)] + psi_thin_terms()
    fixed = {(0, 0): 0.5, (1, 0): float(np.float32(-5 / 24)), (0, 1): float(np.float32(-1 / 8))}
    rest = [t for t in terms if t not in fixed]
    target = first_moment(at, bt)
    design = np.stack([at**i * bt**j for i, j in rest], -1)
    rhs = target - sum(c * at**i * bt**j for (i, j), c in fixed.items())
    coeffs = lawson(design, rhs)
    fitted = {**dict(zip(rest, coeffs.astype(np.float32).astype(np.float64))), **fixed}
    coeffs = np.array([fitted[t] for t in terms])
    a, b = thin_triangle(np.random.default_rng(13), 400000)
    approx = np.stack([a**i * b**j for i, j in terms], -1) @ coeffs
    return dict(zip(terms, coeffs)), np.max(np.abs(approx - first_moment(a, b)))


def dawson_asymptotic_error():
    x = np.geomspace(DAWSON_B_HI, 1e8, 20001)
    r = 1 / (x * x)
    series = (1 + r * (0.5 + r * (0.75 + r * (1.875 + r * 6.5625)))) / (2 * x)
    return np.max(np.abs(series / dawsn(x) - 1))


def emit(name, coeffs):
    """One host/device function returning the Chebyshev series at t in [-1, 1]."""
    body = ",\n        ".join(f"{c:.9e}f" for c in coeffs)
    return (f"template <class F>\nTETVOL_HD inline F {name}(F t) {{\n"
            f"    constexpr float c[{len(coeffs)}] = {{\n        {body}}};\n"
            f"    return chebyshev_sum(c, t);\n}}\n")


def main():
    erfcx_c, erfcx_err = fit_erfcx()
    da_c, da_err = fit_dawson_a()
    db_c, db_err = fit_dawson_b()
    asym_err = dawson_asymptotic_error()
    exp_c, exp_err = fit_exp()
    psi_c, psi_err, psi_rel = fit_psi_thin()
    exp_thin_c, exp_thin_err = fit_exp_thin()
    back_c, back_err = fit_emission_back_thin()
    out = sys.stdout
    out.write("// SPDX-License-Identifier: GPL-3.0-or-later\n")
    out.write("// Generated by tools/fit_special_functions.py; do not edit by hand.\n")
    out.write("// Chebyshev coefficients (Clenshaw order: c0 first). Max relative error of the fit\n")
    out.write(f"// in double: erfcx {erfcx_err:.1e}, dawson A {da_err:.1e}, dawson B {db_err:.1e}, "
              f"dawson asymptotic {asym_err:.1e}, exp {exp_err:.1e};\n"
              f"// error of psi_thin in double {psi_err:.1e} (of psi - 1 below a depth of 1e-3: {psi_rel:.1e} relative),\n"
              f"// relative error of exp_thin and of its terms beyond the constant (e^x - 1) {exp_thin_err:.1e};\n"
              f"// error of emission_back_thin in double {back_err:.1e}.\n")
    out.write("#pragma once\n\n#include \"../common/host_device.h\"\n\n")
    out.write("namespace tetvol {\nnamespace special_fit {\n\n")
    out.write("// Clenshaw recurrence for sum_k c[k] T_k(t), for any lane type F.\n")
    out.write("template <int N, class F>\nTETVOL_HD inline F chebyshev_sum(const float (&c)[N], F t) {\n"
              "    F b1(0.0f), b2(0.0f);\n    const F two_t = F(2.0f) * t;\n"
              "#if defined(__CUDACC__)\n#pragma unroll\n#endif\n"
              "    for (int k = N - 1; k >= 1; --k) {\n"
              "        const F b0 = F(c[k]) + two_t * b1 - b2;\n        b2 = b1;\n        b1 = b0;\n    }\n"
              "    return F(c[0]) + t * b1 - b2;\n}\n\n")
    out.write(f"constexpr float erfcx_k = {ERFCX_K}f;\n")
    out.write(f"constexpr float dawson_a = {DAWSON_A}f;\n")
    out.write(f"constexpr float dawson_b_hi = {DAWSON_B_HI}f;\n\n")
    out.write("// (1 + 2x) erfcx(x) at t = (x - k) / (x + k).\n" + emit("erfcx_scaled", erfcx_c) + "\n")
    out.write("// dawson(x) / x at t = 2 x^2 / a^2 - 1, x <= a.\n" + emit("dawson_small", da_c) + "\n")
    out.write("// x dawson(x) at t affine in 1/x, a < x <= b_hi.\n" + emit("dawson_mid", db_c) + "\n")
    # Scalars rather than an array: device code may read namespace-scope
    # constexpr scalars, not arrays.
    out.write("// Monomial coefficients of e^r on |r| <= ln2 / 2 (exp_c0 is the constant term).\n")
    for i, c in enumerate(exp_c):
        out.write(f"constexpr float exp_c{i} = {c:.9e}f;\n")
    out.write("\n")
    out.write(f"// psi(a, b) - 1 = sum c_ij a^i b^j for a, b >= 0, a + b <= {PSI_THIN_DEPTH} (linear terms -1/3, -1/6).\n")
    out.write(f"constexpr float psi_thin_depth = {PSI_THIN_DEPTH}f;\n")
    for (i, j), c in psi_c.items():
        out.write(f"constexpr float psi_thin_c{i}{j} = {c:.9e}f;\n")
    out.write("\n")
    out.write(f"// Monomial coefficients of e^x on [-{PSI_THIN_DEPTH / 2}, 0] (beyond the constant: e^x - 1 in relative error).\n")
    for i, c in enumerate(exp_thin_c):
        out.write(f"constexpr float exp_thin_c{i} = {c:.9e}f;\n")
    out.write("\n")
    out.write(f"// int_0^1 u e^-(a u + (b - a) u^2 / 2) du = sum c_ij a^i b^j for a, b >= 0, a + b <= {PSI_THIN_DEPTH}.\n")
    for (i, j), c in back_c.items():
        out.write(f"constexpr float emission_back_c{i}{j} = {c:.9e}f;\n")
    out.write("\n")
    out.write("}  // namespace special_fit\n}  // namespace tetvol\n")


if __name__ == "__main__":
    main()
