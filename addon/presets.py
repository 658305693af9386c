# SPDX-License-Identifier: GPL-3.0-or-later
"""Render presets: a look, that is the transfer function (ramp, curve, range, density), the isosurfaces
(placed in the data range, as the ramp is) and the shading, stored as a Python preset file that
Blender's preset menu runs. Quality settings are left as the artist set them.

The ramp and curve cannot be written by ``AddPresetBase``'s attribute dump, so :meth:`add` writes
the scalar settings itself and one call to ``bpy.ops.tetvol.preset_apply_data`` with the rest as
JSON: a stable operator id, since the module path of an extension depends on the repository it was
installed from (``bl_ext.user_default.tetvol`` or another), so a preset cannot import it. Built-in presets ship in ``presets/tetvol/render/``.
"""
import json
import os

import bpy
from bl_operators.presets import AddPresetBase
from bl_ui.utils import PresetPanel
from bpy.props import StringProperty

from . import frame, scene_volumes, tf_nodes
from .logic import presets as preset_logic

PRESET_SUBDIR = "tetvol/render"
PRESET_ROOT = os.path.dirname(os.path.abspath(__file__))  # holds presets/tetvol/render/*.py


class TETVOL_PT_presets(PresetPanel, bpy.types.Panel):
    bl_label = "TetVol Render Presets"
    preset_subdir = PRESET_SUBDIR
    preset_operator = "script.execute_preset"
    preset_add_operator = "tetvol.preset_add"


def settings_data(settings, data_range: tuple, volume=None) -> dict:
    """The preset's JSON part: ramp, curve and isosurfaces, each at its fraction of ``data_range``, and
    the emission of ``volume`` (the active Volume) where it has an emission grid."""
    low, high = data_range
    data = {"transfer_function": tf_nodes.to_dict(settings),
            "isosurfaces": [{"enabled": item.enabled, "color": list(item.color), "opacity": item.opacity,
                             "fraction": preset_logic.isovalue_fraction(item.value, low, high)}
                            for item in settings.isosurfaces]}
    v = getattr(volume, "tetvol", None)
    if v is not None and v.emission_grid:
        data["emission"] = {"grids": [v.emission_grid], "mode": v.emission_mode, "intensity": v.blackbody_intensity,
                            "temperature": v.temperature, "units": v.temperature_units,
                            "tint": list(v.blackbody_tint), "color": list(v.emission_color),
                            "strength": v.emission_strength}
    return data


def apply_look_emission(volume, emission, look: str) -> None:
    """Gives ``volume`` a look's emission (``emission``: the preset's entry, None for none) and records
    ``look`` (its JSON) as applied, so that the look reaches a volume once: at the preset, or when the
    volume first appears in the scene after it (:func:`give_new_volumes_the_look`)."""
    v = volume.tetvol
    v.look_applied = look
    if emission is None:
        # A preset without light turns the volumes' light off, so that switching from Fire to a smoke
        # preset does not leave the flame glowing.
        v.emission_grid = ""
        return
    volume.grids.load()
    grid = preset_logic.emission_grid([(g.name, g.data_type) for g in volume.grids], emission["grids"])
    if grid is None:
        return
    v.emission_grid, v.emission_mode = grid, emission["mode"]
    v.blackbody_intensity, v.temperature, v.blackbody_tint = (emission["intensity"], emission["temperature"],
                                                              emission["tint"])
    v.temperature_units = emission.get("units", "SCALED")   # presets written before the setting scaled the grid
    v.emission_color, v.emission_strength = emission["color"], emission["strength"]


@bpy.app.handlers.persistent
def give_new_volumes_the_look(scene, depsgraph=None):
    """A Volume imported after a preset with emission (Fire before the VDB) gets the preset's emission
    as the volumes present at the preset did; runs after each depsgraph update, and touches only
    volumes that have not had the scene's look."""
    look = scene.tetvol.look_emission if scene is not None else ""
    if not look:
        return
    pending = [v for v in scene_volumes.volume_data(scene) if v.tetvol.look_applied != look]
    if not pending:
        return
    try:
        emission = preset_logic.validate_emission(json.loads(look))
    except (ValueError, KeyError, TypeError):
        return   # a look written by hand that does not parse: the preset already said so when applied
    for volume in pending:
        apply_look_emission(volume, emission, look)


def apply_data(settings, data: dict, data_range: tuple, volumes=()) -> None:
    data = preset_logic.validate_data(data)
    low, high = data_range
    tf_nodes.from_dict(settings, data["transfer_function"])
    settings.isosurfaces.clear()
    for entry in data["isosurfaces"]:
        item = settings.isosurfaces.add()
        item.enabled, item.value = entry["enabled"], preset_logic.isovalue(entry, low, high)
        item.color, item.opacity = entry["color"], entry["opacity"]
    settings.isosurface_index = 0
    emission = data.get("emission")
    look = json.dumps(emission, sort_keys=True) if emission is not None else ""
    settings.look_emission = look
    for volume in volumes:
        apply_look_emission(volume, emission, look)


def current_range(context) -> tuple:
    """The data range a frame would map now (the preset file set the range mode before this runs)."""
    return frame.data_range(context.scene, context.evaluated_depsgraph_get())


class TETVOL_OT_preset_add(AddPresetBase, bpy.types.Operator):
    """Add or remove a TetVol render preset"""
    bl_idname = "tetvol.preset_add"
    bl_label = "Add TetVol Render Preset"
    preset_menu = "TETVOL_PT_presets"
    preset_subdir = PRESET_SUBDIR
    preset_defines = ["settings = bpy.context.scene.tetvol"]
    preset_values = [f"settings.{name}" for name in preset_logic.SCALAR_SETTINGS]

    def add(self, context, filepath):
        settings = context.scene.tetvol
        scalars = {name: getattr(settings, name) for name in preset_logic.SCALAR_SETTINGS}
        active = context.active_object
        volume = active.data if active is not None and active.type == "VOLUME" else None
        text = preset_logic.preset_text(scalars, settings_data(settings, current_range(context), volume))
        with open(filepath, "w", encoding="utf-8") as handle:
            handle.write(text)


class TETVOL_OT_preset_apply_data(bpy.types.Operator):
    """Apply a preset's transfer function and isosurfaces (preset files call this)"""
    bl_idname = "tetvol.preset_apply_data"
    bl_label = "Apply TetVol Preset Data"
    bl_options = {"INTERNAL", "UNDO"}
    data: StringProperty(options={"HIDDEN", "SKIP_SAVE"})

    def execute(self, context):
        try:
            apply_data(context.scene.tetvol, json.loads(self.data), current_range(context),
                       scene_volumes.volume_data(context.scene))
        except (ValueError, KeyError, TypeError) as error:
            self.report({"ERROR"}, f"TetVol preset: {error}")
            return {"CANCELLED"}
        return {"FINISHED"}


classes = (TETVOL_PT_presets, TETVOL_OT_preset_add, TETVOL_OT_preset_apply_data)


def _install_presets_for_old_blender():
    """Before ``register_preset_path`` (its first version is not documented), copy the built-in
    presets into the user's preset folder, leaving files the user changed alone."""
    import shutil
    source = os.path.join(PRESET_ROOT, "presets", *PRESET_SUBDIR.split("/"))
    target = bpy.utils.user_resource("SCRIPTS", path=os.path.join("presets", *PRESET_SUBDIR.split("/")), create=True)
    for name in os.listdir(source):
        if name.endswith(".py") and not os.path.exists(os.path.join(target, name)):
            shutil.copyfile(os.path.join(source, name), os.path.join(target, name))


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.app.handlers.depsgraph_update_post.append(give_new_volumes_the_look)
    if hasattr(bpy.utils, "register_preset_path"):
        bpy.utils.register_preset_path(PRESET_ROOT)
    else:
        _install_presets_for_old_blender()


def unregister():
    if give_new_volumes_the_look in bpy.app.handlers.depsgraph_update_post:
        bpy.app.handlers.depsgraph_update_post.remove(give_new_volumes_the_look)
    if hasattr(bpy.utils, "unregister_preset_path"):
        bpy.utils.unregister_preset_path(PRESET_ROOT)
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
