# SPDX-License-Identifier: GPL-3.0-or-later
"""The add-on's do_versions: settings saved by an older TetVol are brought up to this one's names as a
file loads, and stamped with this version as it is saved (the rules: ``addon.logic.versioning``)."""
import bpy

from .logic import versioning as logic


def _stored(block):
    """The ID properties holding a data-block's TetVol settings as saved, or None where they were never
    set. Blender 5.0 keeps properties defined by bpy.props apart from custom properties (``block["tetvol"]``
    no longer reaches them) behind ``bl_system_properties_get``; earlier versions keep them with the
    custom properties."""
    get_system = getattr(block, "bl_system_properties_get", None)
    container = get_system() if get_system is not None else block
    stored = container.get("tetvol") if container is not None else None
    return stored if stored is not None and hasattr(stored, "keys") else None


def _groups():
    """(owner, data-block, stored settings) of every local data-block with TetVol settings in the file
    (linked data is read-only)."""
    for owner, blocks in (("scene", bpy.data.scenes), ("volume", bpy.data.volumes), ("object", bpy.data.objects)):
        for block in blocks:
            if block.library is not None:
                continue
            stored = _stored(block)
            if stored is not None:
                yield owner, block, stored


@bpy.app.handlers.persistent
def do_versions(*_):
    for owner, block, stored in _groups():
        for line in logic.upgrade(owner, stored):
            print(f"TetVol: {block.name!r}: {line}")


@bpy.app.handlers.persistent
def stamp_versions(*_):
    for _owner, _block, stored in _groups():
        logic.stamp(stored)


def _upgrade_open_file():
    """The file open when the add-on is enabled was loaded before the handler existed."""
    try:
        do_versions()
    except AttributeError:   # bpy.data is not readable yet (registration at start-up): load_post will run
        pass
    return None


def register():
    bpy.app.handlers.load_post.append(do_versions)
    bpy.app.handlers.save_pre.append(stamp_versions)
    bpy.app.timers.register(_upgrade_open_file, first_interval=0.0)


def unregister():
    if bpy.app.timers.is_registered(_upgrade_open_file):
        bpy.app.timers.unregister(_upgrade_open_file)
    for handlers, handler in ((bpy.app.handlers.load_post, do_versions), (bpy.app.handlers.save_pre, stamp_versions)):
        if handler in handlers:
            handlers.remove(handler)
