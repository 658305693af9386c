# SPDX-License-Identifier: GPL-3.0-or-later
"""psi of partial pre-integration: the double quadrature that fills the table, the float closed form
and the table lookup, each against independent evaluations (SciPy's special functions and quad)."""
import numpy as np
import pytest
from scipy import integrate, special

from tetvol import _core


def psi_scipy(a, b):
    """Closed forms with SciPy's double-precision erfcx and Dawson (Williams, Max & Stein 1998)."""
    k = 0.5 * (b - a)
    zeta = np.exp(-0.5 * (a + b))
    if abs(k) < 1e-9 * max(a, b, 1e-300) or a + b < 1e-12:
        return 1.0 if a == 0 else -np.expm1(-a) / a
    if k > 0:
        r = np.sqrt(k)
        return np.sqrt(np.pi) / (2 * r) * (special.erfcx(a / (2 * r)) - zeta * special.erfcx(b / (2 * r)))
    r = np.sqrt(-k)
    return (special.dawsn(a / (2 * r)) - zeta * special.dawsn(b / (2 * r))) / r


def psi_quad(a, b):
    k = 0.5 * (b - a)
    return integrate.quad(lambda x: np.exp(-(a + k * x) * x), 0, 1, epsabs=1e-15, epsrel=1e-13, limit=400)[0]


def sample_depths(rng, n):
    a = 10 ** rng.uniform(-4, 3, n)
    b = 10 ** rng.uniform(-4, 3, n)
    a[: n // 8] = 0
    b[n // 8: n // 4] = 0
    b[n // 4: 3 * n // 8] = a[n // 4: 3 * n // 8] * (1 + 1e-6)  # nearly constant extinction
    return a, b


def test01_reference_quadrature_matches_scipy(rng):
    a, b = sample_depths(rng, 400)
    for x, y in zip(a, b):
        assert _core.psi_reference(x, y) == pytest.approx(psi_quad(x, y), abs=1e-12, rel=1e-10)
    for x, y in [(0.5, 40.0), (40.0, 0.5), (3.0, 3.0), (200.0, 900.0)]:
        assert _core.psi_reference(x, y) == pytest.approx(psi_scipy(x, y), rel=1e-10)
    assert _core.psi_reference(0.0, 0.0) == pytest.approx(1.0, abs=1e-15)
    assert _core.psi_reference(np.inf, 1.0) == 0.0


def test02_float_closed_form_is_exact_to_float_precision(rng):
    a, b = sample_depths(rng, 20000)
    exact = np.array([_core.psi_reference(x, y) for x, y in zip(a, b)])
    approx = _core.psi_exact(a.astype(np.float32), b.astype(np.float32))
    # Compare with the reference at the float32-rounded inputs.
    exact32 = np.array([_core.psi_reference(float(x), float(y))
                        for x, y in zip(a.astype(np.float32), b.astype(np.float32))])
    assert np.max(np.abs(approx - exact32)) < 1e-6
    assert np.max(np.abs(approx - exact32) / np.maximum(exact32, 1e-30)) < 5e-6
    assert np.all(np.isfinite(approx)) and np.all(approx >= 0)
    del exact


@pytest.mark.parametrize("n, bound", [(128, 2e-4), (512, 1.5e-5), (1024, 4e-6)])
def test03_table_lookup_error_falls_as_one_over_n_squared(rng, n, bound):
    a, b = sample_depths(rng, 5000)
    exact = np.array([_core.psi_reference(float(x), float(y))
                      for x, y in zip(a.astype(np.float32), b.astype(np.float32))])
    approx = _core.psi_lookup(a.astype(np.float32), b.astype(np.float32), n)
    assert np.max(np.abs(approx - exact)) < bound


def test04_special_functions_in_float():
    x = np.concatenate([np.linspace(0, 12, 20001), np.geomspace(12, 1e8, 2001)]).astype(np.float32)
    xd = x.astype(np.float64)
    assert np.max(np.abs(_core.erfcx(x) / special.erfcx(xd) - 1)) < 4e-7
    d = special.dawsn(xd)
    rel = np.abs(_core.dawson(x) - d) / np.where(d > 0, d, 1)
    assert np.max(rel[1:]) < 4e-7 and _core.dawson(np.zeros(1, np.float32))[0] == 0


def thin_depths(rng, n):
    """a, b >= 0 with a + b <= 1/2 (psi_thin's domain), with its edges and corners."""
    a, b = rng.uniform(0, 0.5, (2, 4 * n))
    keep = a + b <= 0.5
    a, b = a[keep][:n], b[keep][:n]
    edge = np.linspace(0, 0.5, 101)
    a = np.concatenate([a, edge, np.zeros(101), edge, 0.5 - edge]).astype(np.float32)
    b = np.concatenate([b, np.zeros(101), edge, 0.5 - edge, edge]).astype(np.float32)
    return a, b


def test05_thin_segment_polynomial_is_exact_to_float_precision(rng):
    a, b = thin_depths(rng, 4000)
    exact = np.array([_core.psi_reference(float(x), float(y)) for x, y in zip(a, b)])
    thin = _core.psi_thin(a, b)
    assert np.max(np.abs(thin - exact)) < 1e-7
    assert _core.psi_thin(np.zeros(1, np.float32), np.zeros(1, np.float32))[0] == 1.0
    # At the threshold it meets the thick-segment evaluations within their own accuracy.
    edge = np.linspace(0, 0.5, 51).astype(np.float32)
    other = (0.5 - edge).astype(np.float32)
    assert np.max(np.abs(_core.psi_thin(edge, other) - _core.psi_exact(edge, other))) < 2e-7
    assert np.max(np.abs(_core.psi_thin(edge, other) - _core.psi_lookup(edge, other, 512))) < 1.5e-5


def test06_thin_segment_transmittance_matches_exp():
    x = np.linspace(-0.25, 0, 100001).astype(np.float32)
    exact = np.exp(x.astype(np.float64))
    assert np.max(np.abs(_core.exp_thin(x) / exact - 1)) < 1.5e-7
    assert _core.exp_thin(np.zeros(1, np.float32))[0] == 1.0
    general = _core.exp_nonpositive(x)
    assert np.max(np.abs(_core.exp_thin(x) - general)) < 2.5e-7

