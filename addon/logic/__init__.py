# SPDX-License-Identifier: GPL-3.0-or-later
"""Pure logic of the add-on: no ``bpy`` here, so every module runs and is tested in plain Python.

``camera``: Blender camera parameters to a tetvol camera. ``transfer``: colour ramp and opacity curve
to a piecewise-linear transfer function. ``grids``: choosing and reading a grid of an OpenVDB file.
``conversion``: grids to tetrahedra, cached. ``presets``: the preset file format. ``sequence``: the
step of a mesh time series at a frame. ``versioning``: the settings' data version and the steps that
bring settings saved by older versions up to it.
"""
