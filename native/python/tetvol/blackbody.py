# SPDX-License-Identifier: GPL-3.0-or-later
"""The colour of a blackbody, as Blender's Blackbody node gives it: linear Rec.709 (Blender's default
scene-linear space), normalised to a luminance of 1, negative components clipped to 0, and the
temperature held within 800 to 12,000 K as Blender holds it.

The spectrum is Planck's law, weighed by the CIE 1931 2-degree colour-matching functions (the
standard's 5 nm table, below) into XYZ, and turned into Rec.709 by the sRGB matrix (D65 white).
Only the chromaticity matters (the luminance is normalised away), so the spectrum's constants
cancel. Against Blender 5.0's node the result agrees within 1.3e-3 of the largest channel (at 800 K;
4e-4 from 1000 K up; tests/blender/test_blender_blackbody.py).
"""
from __future__ import annotations

import numpy as np

from .errors import InvalidArgumentError

#: Blender's range: temperatures below and above give these ends' colours.
MIN_KELVIN, MAX_KELVIN = 800.0, 12000.0

#: CIE 1931 2-degree standard observer, x-bar, y-bar, z-bar from 360 to 830 nm every 5 nm
#: (CIE 018:2019, ISO/CIE 11664-1).
_CIE_1931 = np.array([
    (0.0001299, 3.917e-06, 0.0006061), (0.0002321, 6.965e-06, 0.001086), (0.0004149, 1.239e-05, 0.001946), (0.0007416, 2.202e-05, 0.003486),
    (0.001368, 3.9e-05, 0.00645), (0.002236, 6.4e-05, 0.01055), (0.004243, 0.00012, 0.02005), (0.00765, 0.000217, 0.03621),
    (0.01431, 0.000396, 0.06785), (0.02319, 0.00064, 0.1102), (0.04351, 0.00121, 0.2074), (0.07763, 0.00218, 0.3713),
    (0.13438, 0.004, 0.6456), (0.21477, 0.0073, 1.03905), (0.2839, 0.0116, 1.3856), (0.3285, 0.01684, 1.62296),
    (0.34828, 0.023, 1.74706), (0.34806, 0.0298, 1.7826), (0.3362, 0.038, 1.77211), (0.3187, 0.048, 1.7441),
    (0.2908, 0.06, 1.6692), (0.2511, 0.0739, 1.5281), (0.19536, 0.09098, 1.28764), (0.1421, 0.1126, 1.0419),
    (0.09564, 0.13902, 0.81295), (0.05795, 0.1693, 0.6162), (0.03201, 0.20802, 0.46518), (0.0147, 0.2586, 0.3533),
    (0.0049, 0.323, 0.272), (0.0024, 0.4073, 0.2123), (0.0093, 0.503, 0.1582), (0.0291, 0.6082, 0.1117),
    (0.06327, 0.71, 0.07825), (0.1096, 0.7932, 0.05725), (0.1655, 0.862, 0.04216), (0.22575, 0.91485, 0.02984),
    (0.2904, 0.954, 0.0203), (0.3597, 0.9803, 0.0134), (0.43345, 0.99495, 0.00875), (0.51205, 1, 0.00575),
    (0.5945, 0.995, 0.0039), (0.6784, 0.9786, 0.00275), (0.7621, 0.952, 0.0021), (0.8425, 0.9154, 0.0018),
    (0.9163, 0.87, 0.00165), (0.9786, 0.8163, 0.0014), (1.0263, 0.757, 0.0011), (1.0567, 0.6949, 0.001),
    (1.0622, 0.631, 0.0008), (1.0456, 0.5668, 0.0006), (1.0026, 0.503, 0.00034), (0.9384, 0.4412, 0.00024),
    (0.85445, 0.381, 0.00019), (0.7514, 0.321, 0.0001), (0.6424, 0.265, 5e-05), (0.5419, 0.217, 3e-05),
    (0.4479, 0.175, 2e-05), (0.3608, 0.1382, 1e-05), (0.2835, 0.107, 0), (0.2187, 0.0816, 0),
    (0.1649, 0.061, 0), (0.1212, 0.04458, 0), (0.0874, 0.032, 0), (0.0636, 0.0232, 0),
    (0.04677, 0.017, 0), (0.0329, 0.01192, 0), (0.0227, 0.00821, 0), (0.01584, 0.005723, 0),
    (0.0113592, 0.004102, 0), (0.00811092, 0.002929, 0), (0.00579035, 0.002091, 0), (0.00410946, 0.001484, 0),
    (0.00289933, 0.001047, 0), (0.00204919, 0.00074, 0), (0.00143997, 0.00052, 0), (0.000999949, 0.0003611, 0),
    (0.000690079, 0.0002492, 0), (0.000476021, 0.0001719, 0), (0.000332301, 0.00012, 0), (0.000234826, 8.48e-05, 0),
    (0.000166151, 6e-05, 0), (0.000117413, 4.24e-05, 0), (8.30753e-05, 3e-05, 0), (5.87065e-05, 2.12e-05, 0),
    (4.15099e-05, 1.499e-05, 0), (2.93533e-05, 1.06e-05, 0), (2.06738e-05, 7.4657e-06, 0), (1.45598e-05, 5.2578e-06, 0),
    (1.0254e-05, 3.7029e-06, 0), (7.22146e-06, 2.6078e-06, 0), (5.08587e-06, 1.8366e-06, 0), (3.58165e-06, 1.2934e-06, 0),
    (2.52253e-06, 9.1093e-07, 0), (1.77651e-06, 6.4153e-07, 0), (1.25114e-06, 4.5181e-07, 0),
])
_WAVELENGTHS_M = np.arange(360.0, 831.0, 5.0) * 1e-9
_SECOND_RADIATION_CONSTANT = 1.438776877e-2   # h c / k, metre kelvin
_XYZ_TO_REC709 = np.array([[3.2404542, -1.5371385, -0.4985314],
                           [-0.9692660, 1.8760108, 0.0415560],
                           [0.0556434, -0.2040259, 1.0572252]])


def blackbody(temperature) -> np.ndarray:
    """Linear Rec.709 RGB (shape ``temperature``'s + (3,)) of a blackbody at ``temperature`` kelvin,
    luminance 1 before the clip of negative components (which only the reddest colours have)."""
    t = np.asarray(temperature, dtype=np.float64)
    if not np.all(np.isfinite(t)):
        raise InvalidArgumentError("blackbody: temperatures must be finite numbers (kelvin)")
    t = np.clip(t, MIN_KELVIN, MAX_KELVIN)
    lam = _WAVELENGTHS_M
    # Planck's spectral radiance up to a constant; the constant cancels in the normalisation.
    with np.errstate(over="ignore"):
        planck = 1.0 / (lam ** 5 * np.expm1(_SECOND_RADIATION_CONSTANT / (lam * t[..., None])))
    xyz = planck @ _CIE_1931
    rgb = (xyz / xyz[..., 1:2]) @ _XYZ_TO_REC709.T
    return np.maximum(rgb, 0.0)
