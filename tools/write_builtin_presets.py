# SPDX-License-Identifier: GPL-3.0-or-later
"""Writes the built-in render presets (addon/presets/tetvol/render/*.py) in the add-on's preset format.

Run from the repository root: ``python tools/write_builtin_presets.py``. They were tuned on
the OpenVDB sample ``smoke.vdb`` (density 0 to 5.7, voxels of 0.476 units; the haze's surface at
0.21 of the range is density 1.2 there); docs/presets.png shows them.
"""
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from addon.logic.presets import preset_text  # noqa: E402

BASE = {"range_mode": "AUTO", "range_low": 0.0, "range_high": 1.0, "light_mode": "HEADLIGHT", "ambient": 0.25,
        "diffuse": 0.7, "specular": 0.3, "shininess": 32.0, "volume_light": "EMISSION",
        "scatter_color": (0.8, 0.8, 0.8), "anisotropy": 0.0}


def fire(intensity, temperature, tint):
    """A blackbody on the volume's flame, temperature or heat grid: ``temperature`` kelvin per unit of a
    normalised grid (Blender's flame runs from 0 to 1), a grid in kelvin as it is (units AUTO)."""
    return {"grids": ["flame", "temperature", "heat"], "mode": "BLACKBODY", "intensity": intensity,
            "temperature": temperature, "units": "AUTO", "tint": list(tint), "color": [1.0, 0.45, 0.1],
            "strength": 1.0}


def ramp(stops, opacity, interpolation="LINEAR"):
    return {"interpolation": interpolation, "color_mode": "RGB", "hue_interpolation": "NEAR",
            "elements": [[p, [r, g, b, 1.0]] for p, (r, g, b) in stops],
            "opacity": [[x, y, "AUTO"] for x, y in opacity]}


PRESETS = {
    "Thin Smoke": (dict(density=0.35), ramp(
        [(0.0, (0.55, 0.6, 0.7)), (1.0, (0.95, 0.95, 1.0))],
        [(0.0, 0.0), (0.5, 0.35), (1.0, 1.0)]), []),
    "Dense Cloud": (dict(density=1.5), ramp(
        [(0.0, (0.3, 0.34, 0.42)), (0.35, (0.75, 0.77, 0.82)), (1.0, (1.0, 1.0, 1.0))],
        [(0.0, 0.0), (0.1, 0.4), (1.0, 1.0)]), []),
    # Fire and Explosion: dark smoke absorbs (its ramp nearly black, so that the smoke's own glow does not
    # drown the flame's), the volume's flame or temperature grid glows as a blackbody (Cycles' Principled
    # Volume); on a volume without such a grid they are smoke.
    "Fire": (dict(density=1.2), ramp(
        [(0.0, (0.004, 0.0036, 0.0032)), (1.0, (0.012, 0.011, 0.01))],
        [(0.0, 0.0), (0.2, 0.08), (0.6, 0.45), (1.0, 1.0)]), [],
        fire(intensity=1.0, temperature=3000.0, tint=(1.0, 1.0, 1.0))),
    "Explosion": (dict(density=1.2), ramp(
        [(0.0, (0.002, 0.002, 0.002)), (1.0, (0.008, 0.0072, 0.0064))],
        [(0.0, 0.0), (0.15, 0.2), (1.0, 1.0)]), [],
        fire(intensity=1.0, temperature=4000.0, tint=(1.0, 0.9, 0.8))),
    "Isosurface in Haze": (dict(density=0.12, light_mode="HEADLIGHT"), ramp(
        [(0.0, (0.4, 0.55, 0.8)), (1.0, (0.8, 0.9, 1.0))],
        [(0.0, 0.0), (1.0, 1.0)]), [{"enabled": True, "fraction": 0.21, "color": [0.95, 0.7, 0.35], "opacity": 1.0}]),
    # Lit Smoke: grey smoke lit by the scene's lights and world, its own shadows on it (the ramp's colour
    # is not used; a little forward scattering, as smoke has).
    "Lit Smoke": (dict(density=2.5, volume_light="LIT", scatter_color=(0.85, 0.85, 0.85), anisotropy=0.3), ramp(
        [(0.0, (0.5, 0.5, 0.5)), (1.0, (0.5, 0.5, 0.5))],
        [(0.0, 0.0), (0.4, 0.3), (1.0, 1.0)]), []),
    "Scientific Viridis": (dict(density=0.8), ramp(
        [(0.0, (0.267, 0.005, 0.329)), (0.25, (0.229, 0.322, 0.546)), (0.5, (0.128, 0.567, 0.551)),
         (0.75, (0.369, 0.789, 0.383)), (1.0, (0.993, 0.906, 0.144))],
        [(0.0, 0.0), (1.0, 1.0)]), []),
}


def main():
    folder = ROOT / "addon" / "presets" / "tetvol" / "render"
    folder.mkdir(parents=True, exist_ok=True)
    for name, (scalars, tf, isosurfaces, *emission) in PRESETS.items():
        data = {"transfer_function": tf, "isosurfaces": isosurfaces}
        if emission:
            data["emission"] = emission[0]
        text = preset_text({**BASE, **scalars}, data)
        (folder / (name.replace(" ", "_") + ".py")).write_text(text, encoding="utf-8")
        print("wrote", name)


if __name__ == "__main__":
    main()
