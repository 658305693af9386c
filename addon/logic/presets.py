# SPDX-License-Identifier: GPL-3.0-or-later
"""The preset file format: Python that Blender's ``script.execute_preset`` runs, assigning the scalar
settings and passing the ramp, curve and isosurfaces as JSON to ``bpy.ops.tetvol.preset_apply_data``.
Also used by tools that write the built-in presets."""
from __future__ import annotations

import json
import math

#: Settings a preset stores besides the ramp, curve and isosurfaces: the look (range, density, lights and
#: shading). Quality (integration, early termination, samples, split) and the backend are the artist's
#: choice for the render at hand, and applying a look leaves them as they are.
SCALAR_SETTINGS = ("range_mode", "range_low", "range_high", "density", "light_mode", "ambient",
                   "diffuse", "specular", "shininess", "volume_light", "scatter_color", "anisotropy")


def isovalue_fraction(value: float, low: float, high: float) -> float:
    """Where ``value`` lies in the data range: presets store isovalues so, as the ramp's positions are,
    and give a surface on data of any range."""
    return (float(value) - low) / (high - low)


def isovalue(entry: dict, low: float, high: float) -> float:
    """An isosurface entry's value in a data range (``fraction``), or as stored (``value``: presets
    written before fractions)."""
    if "fraction" in entry:
        return low + float(entry["fraction"]) * (high - low)
    return float(entry["value"])


#: The emission a preset may carry: set on every rendered Volume that has one of ``grids`` (the first
#: it has), left alone on the others; a preset without it turns every volume's emission off.
EMISSION_NUMBERS = ("intensity", "temperature", "strength")
EMISSION_COLOURS = ("tint", "color")


def preset_text(scalars: dict, data: dict) -> str:
    lines = ["import bpy", "settings = bpy.context.scene.tetvol"]
    for name in SCALAR_SETTINGS:
        lines.append(f"settings.{name} = {_literal(scalars[name])}")
    lines.append(f"bpy.ops.tetvol.preset_apply_data(data={json.dumps(validate_data(data), sort_keys=True)!r})")
    return "\n".join(lines) + "\n"


def _literal(value) -> str:
    """A setting as Python source: a number, a name, or a colour (any sequence, Blender's property
    arrays included) as a tuple of numbers."""
    if isinstance(value, (str, bool, int, float)):
        return repr(value)
    return repr(tuple(float(v) for v in value))


def _number(value, what: str) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{what} is not finite: {value}")
    return value


def validate_data(data: dict) -> dict:
    """Check the JSON part of a preset; raises ValueError naming the bad entry."""
    tf = data["transfer_function"]
    if tf.get("interpolation", "LINEAR") not in ("LINEAR", "EASE", "CARDINAL", "B_SPLINE", "CONSTANT"):
        raise ValueError(f"unknown ramp interpolation {tf['interpolation']!r}")
    elements = tf["elements"]
    if not 1 <= len(elements) <= 32:
        raise ValueError(f"a colour ramp has 1 to 32 stops, got {len(elements)}")
    for i, (position, color) in enumerate(elements):
        if not 0.0 <= _number(position, f"ramp stop {i} position") <= 1.0 or len(color) != 4:
            raise ValueError(f"ramp stop {i}: position must be in [0, 1] and colour RGBA, got {position}, {color}")
    opacity = tf["opacity"]
    if len(opacity) < 2:
        raise ValueError(f"the opacity curve needs at least 2 points, got {len(opacity)}")
    for i, (x, y, handle) in enumerate(opacity):
        _number(x, f"opacity point {i} x"), _number(y, f"opacity point {i} y")
        if handle not in ("AUTO", "AUTO_CLAMPED", "VECTOR"):
            raise ValueError(f"opacity point {i}: unknown handle type {handle!r}")
    if data.get("emission") is not None:
        validate_emission(data["emission"])
    for i, iso in enumerate(data["isosurfaces"]):
        if ("fraction" in iso) == ("value" in iso):
            raise ValueError(f"isosurface {i}: give its place in the data range (fraction) or its value, not "
                             f"{'both' if 'value' in iso else 'neither'}")
        key = "fraction" if "fraction" in iso else "value"
        _number(iso[key], f"isosurface {i} {key}")
        if not 0.0 <= _number(iso["opacity"], f"isosurface {i} opacity") <= 1.0 or len(iso["color"]) != 3:
            raise ValueError(f"isosurface {i}: opacity must be in [0, 1] and colour RGB")
    return data


#: What a preset's blackbody takes the emission grid to be (the Volume's Temperature Grid setting).
TEMPERATURE_UNITS = ("AUTO", "SCALED", "KELVIN")


def validate_emission(emission: dict) -> dict:
    """Check a preset's emission entry; raises ValueError naming the bad entry."""
    if emission.get("mode") not in ("BLACKBODY", "COLOR"):
        raise ValueError(f"emission mode must be BLACKBODY or COLOR, got {emission.get('mode')!r}")
    grids = emission.get("grids")
    if not grids or not all(isinstance(g, str) and g for g in grids):
        raise ValueError(f"emission grids: expected grid names, got {grids!r}")
    for name in EMISSION_NUMBERS:
        if not _number(emission[name], f"emission {name}") >= 0:
            raise ValueError(f"emission {name} must be >= 0, got {emission[name]}")
    for name in EMISSION_COLOURS:
        if len(emission[name]) != 3 or min(_number(c, f"emission {name}") for c in emission[name]) < 0:
            raise ValueError(f"emission {name}: expected an RGB colour >= 0, got {emission[name]}")
    if emission.get("units", "SCALED") not in TEMPERATURE_UNITS:
        raise ValueError(f"emission units must be one of {', '.join(TEMPERATURE_UNITS)}, got {emission['units']!r}")
    return emission


def emission_grid(available: list, wanted: list) -> str | None:
    """The first of ``wanted`` among the volume's float grids ``available`` ((name, type) pairs)."""
    floats = {name for name, kind in available if kind in ("FLOAT", "DOUBLE")}
    return next((name for name in wanted if name in floats), None)
