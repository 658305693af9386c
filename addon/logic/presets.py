# SPDX-License-Identifier: GPL-3.0-or-later
"""The preset file format: Python that Blender's ``script.execute_preset`` runs, assigning the scalar
settings and passing the ramp, curve and isosurfaces as JSON to ``bpy.ops.tetvol.preset_apply_data``.
Also used by tools that write the built-in presets."""
from __future__ import annotations

import json
import math

#: Settings a preset stores besides the ramp, curve and isosurfaces.
SCALAR_SETTINGS = ("range_mode", "range_low", "range_high", "extinction_scale", "light_mode", "ambient",
                   "diffuse", "specular", "shininess", "mode", "use_early_termination", "early_termination",
                   "samples", "split")


def preset_text(scalars: dict, data: dict) -> str:
    lines = ["import bpy", "settings = bpy.context.scene.tetvol"]
    for name in SCALAR_SETTINGS:
        lines.append(f"settings.{name} = {scalars[name]!r}")
    lines.append(f"bpy.ops.tetvol.preset_apply_data(data={json.dumps(validate_data(data), sort_keys=True)!r})")
    return "\n".join(lines) + "\n"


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
    for i, iso in enumerate(data["isosurfaces"]):
        _number(iso["value"], f"isosurface {i} value")
        if not 0.0 <= _number(iso["opacity"], f"isosurface {i} opacity") <= 1.0 or len(iso["color"]) != 3:
            raise ValueError(f"isosurface {i}: opacity must be in [0, 1] and colour RGB")
    return data
