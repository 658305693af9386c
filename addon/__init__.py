# SPDX-License-Identifier: GPL-3.0-or-later
"""The tetvol add-on.

Blender-facing layer: ``properties`` (PropertyGroups), ``versioning`` (saved settings brought up to
this version's names), ``ui`` (panels, lists), ``operators``, ``engine`` (the TETVOL render engine),
``presets`` and ``scene_volumes`` (reading Volume objects).
Pure logic that runs and is tested without Blender lives in ``addon.logic``. Nothing here imports
``bpy`` at module level, so ``addon.logic`` imports in plain Python; the native ``tetvol`` package
is imported lazily through ``addon.native`` so that a missing wheel never stops registration.
"""


def _modules():
    from . import engine, operators, presets, properties, ui, versioning
    # Registration order: property groups first (others point to them), the engine last.
    return (properties, versioning, presets, operators, ui, engine)


def register():
    for module in _modules():
        module.register()


def unregister():
    from . import frame, scene_volumes, tf_nodes
    from .logic import conversion
    for module in reversed(_modules()):
        module.unregister()
    conversion.CACHE.clear()  # no meshes, fitted TFs or stats outlive the add-on
    scene_volumes.clear_cache()
    tf_nodes.clear_cache()
    frame.clear_state()
