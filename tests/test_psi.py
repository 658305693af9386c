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



# Out-of-domain input (issue 11): every psi and zeta evaluation reachable from Python takes any
# float without crashing, reading out of bounds or hanging, and returns what kernels/psi.h,
# fast_math.h and special_functions.h define for it.

F32 = np.finfo(np.float32)
SPECIAL = np.array([0.0, -0.0, 1e-45, -1e-45, F32.tiny, 1e-30, 0.25, 0.5, 1.0, 3.0, 87.0, 89.0, 1e3, 1e9, 3e9,
                    1e30, 1e31, 1e38, F32.max, np.inf, -0.25, -0.5, -1.0, -2.0, -87.0, -88.0, -1e9, -3e9, -1e30,
                    -F32.max, -np.inf, np.nan, -np.nan], dtype=np.float32)


def hostile_floats(rng, n):
    """Special values, random magnitudes of both signs from 1e-40 to 3e38, and random bit patterns
    (NaNs with payloads, denormals, infinities)."""
    magnitudes = (10.0 ** rng.uniform(-40, 38.5, n)).astype(np.float32) * rng.choice([-1, 1], n).astype(np.float32)
    bits = rng.integers(0, 2**32, n, dtype=np.uint64).astype(np.uint32).view(np.float32)
    return np.concatenate([SPECIAL, magnitudes, bits])


def hostile_pairs(rng, n):
    a, b = np.meshgrid(SPECIAL, SPECIAL)
    x, y = hostile_floats(rng, n), hostile_floats(rng, n)
    return np.concatenate([a.ravel(), x, y[::-1]]), np.concatenate([b.ravel(), y, rng.permutation(x)])


def clamp(x, lo, hi):
    """The kernels' clamp: NaN reads as lo."""
    x = np.asarray(x, dtype=np.float32)
    return np.where(np.isnan(x), np.float32(lo), np.minimum(np.maximum(x, np.float32(lo)), np.float32(hi)))


HOSTILE_SCRIPT = r"""
import numpy as np
from tetvol import _core
x = np.array([-0.5, np.nan, -np.nan, np.inf, -np.inf, 3e9, -3e9, 1e38, -1e38, -1e-45], np.float32)
bits = np.random.default_rng(1).integers(0, 2**32, 100000, dtype=np.uint64).astype(np.uint32).view(np.float32)
x = np.concatenate([x, bits])
y = np.concatenate([x[1:], x[:1]])
for n in (2, 3, 301, 512):
    _core.psi_lookup(x, y, n); _core.psi_lookup(y, x, n)
_core.psi_lookup(np.array([-0.5], np.float32), np.array([1], np.float32), 301)
_core.psi_exact(x, y); _core.psi_thin(x, y)
for f in (_core.exp_thin, _core.exp_nonpositive, _core.erfcx, _core.dawson):
    f(x)
for a in (-1e300, -1.0, float("nan"), float("inf"), -float("inf"), 1e300, 0.0):
    for b in (-1e300, -1.0, float("nan"), float("inf"), -float("inf"), 1e300, 0.0):
        _core.psi_reference(a, b)
print("survived")
"""


def test07_out_of_domain_input_neither_crashes_nor_hangs():
    import subprocess
    import sys

    # In a child process: a crash must fail this test, not end the test run.
    run = subprocess.run([sys.executable, "-c", HOSTILE_SCRIPT], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0 and "survived" in run.stdout, (run.returncode, run.stderr[-2000:])


@pytest.mark.parametrize("n", [2, 3, 301, 512])
def test08_table_lookup_reads_depths_clamped_to_its_domain(rng, n):
    a, b = hostile_pairs(rng, 20000)
    out = _core.psi_lookup(a, b, n)
    # Below 0 and NaN read as 0, beyond 1e30 (+inf included) as 1e30: psi there, bit for bit.
    ca, cb = clamp(a, 0, 1e30), clamp(b, 0, 1e30)
    assert np.array_equal(out, _core.psi_lookup(ca, cb, n))
    assert np.all(np.isfinite(out)) and np.all(out >= 0) and np.all(out <= 1 + 1e-6)
    assert _core.psi_lookup(np.float32([-0.5]), np.float32([1]), 301)[0] == _core.psi_lookup(
        np.float32([0]), np.float32([1]), 301)[0]
    # Infinite depths: psi is 0 there, and the table's last row and column hold it.
    inf = np.float32([np.inf])
    assert _core.psi_lookup(inf, np.float32([0.0]), n)[0] < 1e-6
    assert _core.psi_lookup(np.float32([0.0]), inf, n)[0] < 1e-6


def test09_closed_form_reads_depths_clamped_to_its_domain(rng):
    a, b = hostile_pairs(rng, 20000)
    out = _core.psi_exact(a, b)
    ca, cb = clamp(a, 0, 1e30), clamp(b, 0, 1e30)
    assert np.array_equal(out, _core.psi_exact(ca, cb))
    assert np.all(np.isfinite(out)) and np.all(out >= 0) and np.all(out <= 1 + 1e-6)
    # At the clamp psi is (close to) its limit 0, as the double reference says for +inf.
    big = np.float32([1e30, 1e30, 0.0, np.inf])
    assert np.all(_core.psi_exact(big, np.float32([0.0, 1e30, 1e30, np.inf])) < 2e-15)
    # The double reference clamps the same way from below (and stops: a negative depth grows the integrand).
    assert _core.psi_reference(-1e300, 0.0) == _core.psi_reference(0.0, 0.0) == pytest.approx(1.0)
    assert _core.psi_reference(float("nan"), 2.0) == _core.psi_reference(0.0, 2.0)
    assert _core.psi_reference(2.0, -3.0) == _core.psi_reference(2.0, 0.0)


def test10_exp_and_special_functions_read_arguments_clamped_to_their_domain(rng):
    x = hostile_floats(rng, 50000)
    e = _core.exp_nonpositive(x)
    assert np.array_equal(e, _core.exp_nonpositive(clamp(x, -87, 0)))  # NaN reads as -87
    assert np.all(np.isfinite(e)) and np.all(e >= 0) and np.all(e <= 1 + 1e-6)
    assert _core.exp_nonpositive(np.float32([np.inf, 1e9, np.nan]))[:2].tolist() == [1.0, 1.0]
    erfcx = _core.erfcx(x)
    assert np.array_equal(erfcx, _core.erfcx(clamp(x, 0, 1e30)))
    assert np.all(np.isfinite(erfcx)) and np.all(erfcx >= 0) and np.all(erfcx <= 1 + 1e-6)
    assert _core.erfcx(np.float32([np.inf]))[0] == pytest.approx(1 / (1e30 * np.sqrt(np.pi)), rel=1e-5)
    dawson = _core.dawson(x)
    assert np.array_equal(dawson, _core.dawson(clamp(x, 0, np.inf)))
    assert np.all(np.isfinite(dawson)) and np.all(dawson >= 0) and np.all(dawson < 0.55)
    assert _core.dawson(np.float32([np.inf]))[0] == 0.0


def test11_thin_polynomials_are_plain_polynomials_outside_their_range(rng):
    # Not clamped (the per-step hot path; the integrator calls them only for thin segments), but
    # safe everywhere: the value of the polynomial, finite for moderate input.
    x = np.concatenate([rng.uniform(-1e3, 1e3, 1000), [-1e3, 1e3]]).astype(np.float32)
    assert np.all(np.isfinite(_core.exp_thin(x))) and np.all(np.isfinite(_core.psi_thin(x, x[::-1])))
    a, b = hostile_pairs(rng, 1000)
    thin = _core.psi_thin(a, b)
    assert thin.shape == a.shape and np.all(np.isfinite(thin[np.isfinite(a) & np.isfinite(b) & (abs(a) < 1e6)
                                                             & (abs(b) < 1e6)]))
