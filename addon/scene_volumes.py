# SPDX-License-Identifier: GPL-3.0-or-later
"""What a frame renders, read from Blender: the visible Volume objects' grids, imported tet meshes,
the camera and the Sun lights.

Grids come from the *evaluated* volume, so file-backed volumes, VDB sequences (the depsgraph's frame),
modifiers and Geometry Nodes volumes all work: an object without modifiers is read from its file
(``frame_filepath``), any other is saved with ``VolumeGrids.save`` into the extension's cache folder
and read back with Blender's bundled OpenVDB module: Blender's Python API gives a grid's metadata and
matrix but not its voxels, so the voxels always come through a .vdb file.
"""
import os
import tempfile
import threading
import weakref

import bpy
import numpy as np

from .logic import camera as camera_logic
from .logic import conversion
from .logic import grids as grid_logic
from .logic import sequence
from .logic.conversion import VolumeSource


class SceneError(ValueError):
    """The scene cannot be rendered as it is; the message says what to change."""


def openvdb_module():
    """Blender's bundled OpenVDB module: ``openvdb`` from 4.4, ``pyopenvdb`` before."""
    if hasattr(bpy.utils, "expose_bundled_modules"):  # the bpy module (4.4+) keeps them off sys.path
        bpy.utils.expose_bundled_modules()
    try:
        import openvdb
        return openvdb
    except ImportError:
        pass
    try:
        import pyopenvdb
        return pyopenvdb
    except ImportError:
        raise SceneError("this Blender has no OpenVDB Python module (openvdb or pyopenvdb)") from None


def cache_folder() -> str:
    package = __package__.rpartition(".")[0] or __package__
    try:
        return bpy.utils.extension_path_user(package, path="cache", create=True)
    except (ValueError, AttributeError):  # not loaded as an extension (4.1 or a plain add-on)
        folder = os.path.join(bpy.app.tempdir or "/tmp", "tetvol_cache")
        os.makedirs(folder, exist_ok=True)
        return folder


def renders(instance, seen_by_camera: bool = True) -> bool:
    """Whether an instance shows in renders: a viewport depsgraph (the Render to Image operator) also
    holds objects hidden from renders or from the camera. ``seen_by_camera=False`` for what lights the
    scene rather than appears in it: Blender's lights are not visible to the camera (``visible_camera``
    is False by default), and that says nothing of whether they light a volume."""
    obj = instance.object
    if instance.is_instance and instance.parent is not None and instance.parent.original.hide_render:
        return False   # a hidden instancer hides its instances
    if obj.original.hide_render:
        return False
    return not seen_by_camera or getattr(obj, "visible_camera", True)


def instance_label(instance) -> str:
    label = f"object {instance.object.original.name!r}"
    if instance.is_instance:   # persistent_id is unique only among one instancer's instances
        parent = instance.parent.original.name if instance.parent is not None else ""
        label += f" (instance {tuple(instance.persistent_id)[:2]} of {parent!r})"
    return label


def _volume_objects(depsgraph):
    """Evaluated Volume objects visible in the render, with their world matrices and labels
    (instances too, each with its own label; instances of one volume share its conversion)."""
    for instance in depsgraph.object_instances:
        obj = instance.object
        if obj.type == "VOLUME" and renders(instance):
            yield obj, np.array(instance.matrix_world, dtype=np.float64), instance_label(instance)


# Evaluated volumes (modifiers, Geometry Nodes) are saved to a .vdb (Blender's data: on the main
# thread, about 20 ms for smoke.vdb) and read back (twice that, and a digest): in the viewport the
# reading is left to the render worker. Each saved volume is kept, by its original object, with the
# state it was saved in (the object's and its data's geometry updates seen so far, the frame,
# viewport or render), and saved again only when that state changes, not at every scene update (a
# camera move, a ramp edit) nor once per instance.
_geometry_updates = {}   # ("object", session_uid) or ("data", volume name) -> updates seen
_evaluated = {}          # original object's session_uid -> (state, _SavedGrids)


def _remove_file(path):
    try:
        os.remove(path)
    except OSError:
        pass


class _SavedGrids:
    """An evaluated volume's grids, saved now to a temporary .vdb in the cache folder (only the main
    thread may read Blender's data) and read from it once, by whichever thread first asks
    (:meth:`read`), which removes the file; a file never read goes with the object."""

    def __init__(self, grids, label, dense):
        handle, path = tempfile.mkstemp(prefix="evaluated_", suffix=".vdb", dir=cache_folder())
        os.close(handle)
        self._remove = weakref.finalize(self, _remove_file, path)
        if not grids.save(path):
            self._remove()
            raise SceneError(f"{label}: could not save the evaluated grids to {path}")
        self._path, self._dense = path, dense
        self._lock = threading.Lock()
        self._grid = self._error = None

    def read(self):
        with self._lock:
            if self._grid is None and self._error is None:
                try:
                    self._grid = self._dense(self._path)
                except SceneError as error:
                    self._error = error
                finally:
                    self._remove()
            if self._error is not None:
                raise self._error
            return self._grid


@bpy.app.handlers.persistent
def note_geometry_updates(scene, depsgraph):
    """depsgraph_update_post: count the geometry updates of Volume objects and Volume data."""
    for update in depsgraph.updates:
        if not update.is_updated_geometry:
            continue
        item = update.id
        if isinstance(item, bpy.types.Object) and item.type == "VOLUME":
            key = ("object", item.original.session_uid)
        elif isinstance(item, bpy.types.Volume):
            key = ("data", item.original.name)
        else:
            continue
        _geometry_updates[key] = _geometry_updates.get(key, 0) + 1


def _evaluated_state(obj, state, name, emission) -> tuple:
    original = obj.original
    data = original.data.name if original.data is not None else ""
    return (_geometry_updates.get(("object", original.session_uid), 0), _geometry_updates.get(("data", data), 0),
            data, state, name, emission.grid if emission else None)


def read_volume(obj, matrix_world, vdb, label=None, state=None) -> VolumeSource:
    """The chosen grid of the evaluated Volume object ``obj``, placed by ``matrix_world``.

    A volume read from its file without modifiers is named by the file (path, size, modification
    time) and the grid, so a cached conversion is found without reading a voxel; any other is saved
    from its evaluated grids. With a ``state`` (the viewport's: the depsgraph's frame and mode) it is
    named by that state and the object's geometry updates, kept while they stay as they were, and
    read when first asked for (by the viewport's worker, off the main thread); without one (a final
    render) it is read now and named by a digest of its values."""
    volume = obj.data
    grids = volume.grids
    original = obj.original
    label = label or f"object {original.name!r}"
    if not grids.load():
        path = bpy.path.abspath(grids.frame_filepath) if grids.frame_filepath else ""
        error = getattr(grids, "error_message", "") or "cannot load its grids"
        raise SceneError(f"{label}: {error}" + (f" (file {path})" if path else ""))
    available = [(g.name, g.data_type) for g in grids]
    requested = getattr(getattr(original.data, "tetvol", None), "grid", "") if original.data else ""
    try:
        name = grid_logic.choose_grid(available, requested)
    except grid_logic.GridError as error:
        raise SceneError(f"{label}: {error}") from None
    label = f"{label}, grid {name!r}"
    path = bpy.path.abspath(grids.frame_filepath) if grids.frame_filepath else ""
    emission = emission_settings(original.data, available, label)

    def dense(file_path):
        try:
            if emission is None:
                d, emission_grid = grid_logic.read_dense(vdb, file_path, name), None
            else:
                d, emission_grid = grid_logic.read_together(vdb, file_path, [name, emission.grid])
        except grid_logic.GridError as error:
            raise SceneError(f"{label}: {error}") from None
        # The grid transform maps index to the grid's space, which is Blender's object space.
        return conversion.Grid(d.values, d.index_to_grid, d.is_level_set, d.active_voxels,
                               None if emission_grid is None else emission_grid.values)

    if path and len(original.modifiers) == 0 and os.path.isfile(path):
        info = os.stat(path)
        key = ("file", os.path.realpath(path), info.st_size, info.st_mtime_ns, name,
               emission.grid if emission else None)
        return VolumeSource(label, key, matrix_world, lambda: dense(path), emission)
    key = _evaluated_state(obj, state, name, emission) if state is not None else None
    kept = _evaluated.get(original.session_uid) if key is not None else None
    if kept is not None and kept[0] == key:
        saved = kept[1]
    else:
        saved = _SavedGrids(grids, label, dense)
        if key is not None:
            _evaluated[original.session_uid] = (key, saved)
    if key is not None:   # the viewport: read by its worker, named by the state it was saved in
        return VolumeSource(label, ("evaluated", original.session_uid, key), matrix_world, saved.read, emission)
    grid = saved.read()   # a final render: named by its values, so that a conversion of them is found
    source = VolumeSource(label, conversion.digest_key(grid, name), matrix_world, lambda: grid, emission)
    source._grid = grid
    return source


def emission_settings(volume, available, label) -> conversion.EmissionSettings | None:
    """The Volume's emission grid and how it glows (None without one); the grid must be a float grid
    of the volume."""
    s = getattr(volume, "tetvol", None) if volume is not None else None
    if s is None or not s.emission_grid:
        return None
    kinds = dict(available)
    if kinds.get(s.emission_grid) not in grid_logic.FLOAT_TYPES:
        listing = ", ".join(f"{n} ({k.lower()})" for n, k in available) or "none"
        what = "no grid of that name" if s.emission_grid not in kinds else "not a float grid"
        raise SceneError(f"{label}: emission grid {s.emission_grid!r}: {what}; the volume has: {listing}")
    ramp = ()
    if s.emission_mode == "RAMP":
        from . import tf_nodes
        ramp = tf_nodes.unit_emission_points(s)
        if not ramp:
            raise SceneError(f"{label}: the emission ramp was never created: press Create Emission Ramp in the "
                             "Volume's TetVol panel")
    return conversion.EmissionSettings(s.emission_grid, s.emission_mode, s.blackbody_intensity, s.temperature,
                                       tuple(s.blackbody_tint), tuple(s.emission_color), s.emission_strength, ramp,
                                       s.temperature_units)


def volume_data(scene) -> list:
    """The Volume data of the scene's Volume objects, each once."""
    seen = {}
    for obj in scene.objects:
        if obj.type == "VOLUME" and obj.data is not None:
            seen[obj.data.name] = obj.data
    return list(seen.values())


def volume_sources(depsgraph, reuse_evaluated: bool = False) -> list:
    """The frame's volumes. ``reuse_evaluated`` (the viewport, whose depsgraph reports each update):
    an evaluated volume read before is kept while its geometry and the frame stay as they were; a
    final render reads every one afresh (its depsgraph is new, so its updates say nothing)."""
    vdb = None
    sources = []
    state = None
    if reuse_evaluated:
        note_geometry_updates(None, depsgraph)   # this update's, before the handler may run
        scene = depsgraph.scene
        state = (scene.frame_current, scene.frame_subframe, depsgraph.mode)
    for obj, matrix_world, label in _volume_objects(depsgraph):
        vdb = vdb or openvdb_module()
        sources.append(read_volume(obj, matrix_world, vdb, label, state))
    return sources


def blender_camera(scene, depsgraph=None, override=None) -> camera_logic.BlenderCamera:
    """The render camera (``override``: the engine's camera_override) as the depsgraph evaluates it
    (animation, constraints, drivers at the frame being rendered)."""
    cam = override or scene.camera
    if cam is None:
        raise SceneError("the scene has no camera: add one and make it the active camera")
    if cam.type != "CAMERA":
        raise SceneError(f"the scene camera {cam.name!r} is not a camera object")
    if depsgraph is not None:
        cam = cam.evaluated_get(depsgraph)
    data = cam.data
    matrix = cam.matrix_world
    return camera_logic.BlenderCamera(
        name=cam.name, matrix_world=tuple(tuple(row) for row in matrix), type=data.type, lens=data.lens,
        sensor_width=data.sensor_width, sensor_height=data.sensor_height, sensor_fit=data.sensor_fit,
        ortho_scale=data.ortho_scale, shift_x=data.shift_x, shift_y=data.shift_y,
        clip_start=data.clip_start, clip_end=data.clip_end)


# Object types that draw geometry in Cycles and EEVEE, which TetVol does not render.
_OTHER_GEOMETRY = {"MESH", "CURVE", "CURVES", "SURFACE", "META", "FONT", "POINTCLOUD", "GREASEPENCIL"}


def unrendered_objects(depsgraph) -> list:
    """Names of the visible objects with geometry that TetVol leaves out of its image (everything but
    Volume objects and imported tetrahedral meshes). The depsgraph's objects, not its instances: a
    scene scattering a mesh a million times names it once without a million steps in Python."""
    names = []
    for obj in depsgraph.objects:
        settings = getattr(obj.original, "tetvol", None)
        imported = obj.type == "MESH" and settings is not None and settings.mesh_path
        visible = not obj.original.hide_render and getattr(obj, "visible_camera", True)
        if obj.type in _OTHER_GEOMETRY and not imported and visible:
            names.append(obj.original.name)
    return names


def scene_lights(depsgraph) -> list:
    """The visible lights as plain data, for lit volumes (frame.volume_lights makes tetvol lights of
    them): ("SUN", direction of travel, colour, strength), ("POINT", position, colour, power),
    ("SPOT", position, direction, colour, power, spot size, blend), ("AREA", position, x axis, y axis,
    x size, y size, colour, power). An area light's size is its own times the object's scale; a disk
    or ellipse is taken as the rectangle it is drawn in (a note says so)."""
    lights = []
    for instance in depsgraph.object_instances:
        obj = instance.object
        if obj.type != "LIGHT" or not renders(instance, seen_by_camera=False):
            continue
        light = obj.data
        m = np.array(instance.matrix_world)
        position, down = m[:3, 3].copy(), -m[:3, 2]
        colour, energy = tuple(light.color), float(light.energy)
        if light.type == "SUN":
            lights.append(("SUN", tuple(down), colour, energy))
        elif light.type == "POINT":
            lights.append(("POINT", tuple(position), colour, energy))
        elif light.type == "SPOT":
            lights.append(("SPOT", tuple(position), tuple(down), colour, energy, float(light.spot_size),
                           float(light.spot_blend)))
        elif light.type == "AREA":
            ax, ay = m[:3, 0], m[:3, 1]
            sx, sy = float(np.linalg.norm(ax)), float(np.linalg.norm(ay))
            size_x = float(light.size) * sx
            size_y = float(light.size_y if light.shape in ("RECTANGLE", "ELLIPSE") else light.size) * sy
            lights.append(("AREA", tuple(position), tuple(ax / sx), tuple(ay / sy), size_x, size_y, colour, energy,
                           light.shape))
    return lights


#: Where scene_lights' plain data of each kind holds the light's colour.
_LIGHT_COLOUR = {"SUN": 2, "POINT": 2, "SPOT": 3, "AREA": 6}


def light_colour(light) -> tuple:
    """The colour of a light of scene_lights."""
    return light[_LIGHT_COLOUR[light[0]]]


class ImportedMesh:
    """A tetrahedral mesh file shown by an object (``Object.tetvol.mesh_path``): the mesh in the
    file's (object) space, its field, its range and the instance's world matrix."""

    def __init__(self, label, mesh, field, value_range, matrix_world):
        self.label = label
        self.mesh = mesh
        self.field = field
        self.value_range = value_range
        self.matrix_world = matrix_world


_imported_cache = {}  # (path, mtime, field) -> (mesh, field, range)


def clear_cache():
    _imported_cache.clear()
    _evaluated.clear()
    _geometry_updates.clear()


def load_tet_mesh(path: str, field: str = "", solution: str = "", function: str = "", cell_data: str = "CELLS"):
    """(tetvol mesh, field name) of a mesh file (with a PLOT3D grid's solution and function files; its
    cell data per cell or averaged to the points); raises SceneError naming the file."""
    from . import native
    tetvol = native.load()
    try:
        mesh = tetvol.load(path, q=solution or None, function=function or None, cell_data=cell_data.lower())
    except tetvol.errors.TetvolError as error:
        raise SceneError(str(error)) from None
    names = mesh.field_names + mesh.cell_field_names
    if not names:
        raise SceneError(f"{path}: the mesh has no point or cell field to render")
    if field and field not in names:
        raise SceneError(f"{path}: no field {field!r}; it has {', '.join(names)}")
    return mesh, field or names[0]


def field_values(mesh, field: str):
    """A point or cell field's values."""
    return mesh.cell_data[field] if mesh.is_cell_field(field) else mesh.point_data[field]


def series_step_path(path: str, frame: int, frame_start: int) -> str:
    """The file of a time series (a .pvd or one of numbered files) shown at ``frame``."""
    from . import native
    tetvol = native.load()
    try:
        series = tetvol.load_series(path)
    except tetvol.errors.TetvolError as error:
        raise SceneError(str(error)) from None
    return step_file(series, sequence.step_for_frame(frame, frame_start, len(series)), path)


def step_file(series, step: int, path: str) -> str:
    """The file of a series' step; a .pvd step of several parts (a parallel run's pieces, which
    tetvol.load_series joins) is not one file the add-on can cache and draw: said so."""
    where = series.paths[step]
    if isinstance(where, tuple):
        raise SceneError(f"{path}: step {step} has {len(where)} parts (a parallel run's pieces): the add-on shows a "
                         "series of one file per step; join them (ParaView: Merge Blocks) or render the series with "
                         "tetvol.render_series")
    return str(where)


def imported_meshes(depsgraph) -> list:
    """The visible objects that show an imported tetrahedral mesh. A file is loaded once (cached on
    its path, modification time and field) and shared by every object and instance showing it."""
    out, live = [], set()
    for instance in depsgraph.object_instances:
        obj = instance.object
        settings = getattr(obj.original, "tetvol", None)
        if obj.type != "MESH" or settings is None or not settings.mesh_path or not renders(instance):
            continue
        path = bpy.path.abspath(settings.mesh_path)
        if not os.path.isfile(path):
            raise SceneError(f"object {obj.original.name!r}: mesh file not found: {path}")
        if settings.sequence:
            path = series_step_path(path, depsgraph.scene.frame_current, settings.frame_start)
        companions = []
        for role, companion in (("solution", settings.solution_path), ("function file", settings.function_path)):
            companion = bpy.path.abspath(companion) if companion else ""
            if companion and not os.path.isfile(companion):
                raise SceneError(f"object {obj.original.name!r}: PLOT3D {role} not found: {companion}")
            companions.append(companion)
        key = (os.path.realpath(path), os.path.getmtime(path), settings.field, settings.cell_data,
               *((os.path.realpath(c), os.path.getmtime(c)) if c else None for c in companions))
        live.add(key)
        hit = _imported_cache.get(key)
        if hit is None:
            mesh, field = load_tet_mesh(path, settings.field, *companions, cell_data=settings.cell_data)
            values = np.asarray(field_values(mesh, field))
            hit = (mesh, field, (float(values.min()), float(values.max())))
            _imported_cache[key] = hit
        out.append(ImportedMesh(instance_label(instance), hit[0], hit[1], hit[2],
                                np.array(instance.matrix_world, dtype=np.float64)))
    for key in [k for k in _imported_cache if k not in live]:
        del _imported_cache[key]
    return out
