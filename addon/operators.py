# SPDX-License-Identifier: GPL-3.0-or-later
"""Operators under ``bpy.ops.tetvol``: set-up of the transfer function, the isosurface list, rendering
into an image (shown in an Image Editor, optionally written to disk), conversion on its own and the
import of tetrahedral mesh files. Each reports errors to the user and leaves the scene as it was."""
import os
from pathlib import Path

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from . import engine, frame, native, properties, scene_volumes, tf_nodes

IMAGE_NAME = "TetVol Render"


class TETVOL_OT_tf_init(bpy.types.Operator):
    """Create the colour ramp and opacity curve of the TetVol transfer function"""
    bl_idname = "tetvol.tf_init"
    bl_label = "Create Transfer Function"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        tf_nodes.ensure_tree(context.scene.tetvol)
        return {"FINISHED"}


class TETVOL_OT_emission_ramp_init(bpy.types.Operator):
    """Create the colour ramp of this volume's emission"""
    bl_idname = "tetvol.emission_ramp_init"
    bl_label = "Create Emission Ramp"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return getattr(context, "volume", None) is not None

    def execute(self, context):
        tf_nodes.ensure_emission_tree(context.volume.tetvol)
        return {"FINISHED"}


class TETVOL_OT_isosurface_add(bpy.types.Operator):
    """Add an isosurface at the middle of the data range"""
    bl_idname = "tetvol.isosurface_add"
    bl_label = "Add Isosurface"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        settings = context.scene.tetvol
        low, high = frame.data_range(context.scene, context.evaluated_depsgraph_get())
        item = settings.isosurfaces.add()
        item.value = 0.5 * (low + high)
        settings.isosurface_index = len(settings.isosurfaces) - 1
        return {"FINISHED"}


class TETVOL_OT_tf_single_user(bpy.types.Operator):
    """Give this scene its own copy of the transfer function (scene copies share one)"""
    bl_idname = "tetvol.tf_single_user"
    bl_label = "Make Single User"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        settings = context.scene.tetvol
        if settings.tf_tree is not None and settings.tf_tree.users > 1:
            settings.tf_tree = settings.tf_tree.copy()
        return {"FINISHED"}


class TETVOL_OT_isosurface_remove(bpy.types.Operator):
    """Remove the selected isosurface"""
    bl_idname = "tetvol.isosurface_remove"
    bl_label = "Remove Isosurface"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return len(context.scene.tetvol.isosurfaces) > 0

    def execute(self, context):
        settings = context.scene.tetvol
        index = settings.isosurface_index
        if not 0 <= index < len(settings.isosurfaces):
            self.report({"WARNING"}, "no isosurface selected")
            return {"CANCELLED"}
        settings.isosurfaces.remove(index)
        settings.isosurface_index = max(0, min(index, len(settings.isosurfaces) - 1))
        return {"FINISHED"}


class TETVOL_OT_range_from_data(bpy.types.Operator):
    """Set the manual data range to the values of the visible volumes at this frame"""
    bl_idname = "tetvol.range_from_data"
    bl_label = "Range from Data"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        try:
            found = frame.automatic_range(context.evaluated_depsgraph_get())
        except engine.expected_errors() as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        if found is None:
            self.report({"ERROR"}, "no visible Volume object or imported tetrahedral mesh to read a range from")
            return {"CANCELLED"}
        settings = context.scene.tetvol
        settings.range_low, settings.range_high = found
        settings.range_mode = "MANUAL"
        return {"FINISHED"}


class TETVOL_OT_convert(bpy.types.Operator):
    """Convert the visible volumes to tetrahedra now (renders reuse the result while nothing changes)"""
    bl_idname = "tetvol.convert"
    bl_label = "Convert Volumes"

    def execute(self, context):
        scene = context.scene
        try:
            width, height = frame.image_size(scene)
            prepared = frame.prepare(context.evaluated_depsgraph_get(), scene, width, height)
        except engine.expected_errors() as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        summary = frame.summary(prepared.stats)
        frame.LAST_STATS[scene.name] = summary
        self.report({"INFO"}, summary)
        return {"FINISHED"}


def _show_in_image_editor(context, image):
    for window in context.window_manager.windows:
        for area in window.screen.areas:
            if area.type == "IMAGE_EDITOR":
                area.spaces.active.image = image
                area.tag_redraw()


class TETVOL_OT_render_image(bpy.types.Operator):
    """Render the scene camera with TetVol into the image "TetVol Render" (shown in open Image Editors)
    without the F12 pipeline; optionally write it to a file (EXR: linear, PNG: sRGB). It renders the
    whole frame (no render border) of the view layer's depsgraph, leaving out what is hidden from
    renders; modifiers differing between viewport and render are evaluated as in the viewport"""
    bl_idname = "tetvol.render_image"
    bl_label = "Render to Image"
    # The tooltip: Blender shows a docstring's line breaks and indentation as they are.
    bl_description = ("Render the scene camera with TetVol into the image \"TetVol Render\" (shown in open "
                      "Image Editors) without F12; optionally write it to a file (EXR: linear, PNG: sRGB)")
    filepath: StringProperty(name="File", subtype="FILE_PATH", default="",
                             description="Also write the image here (.exr or .png); empty: do not write")

    def execute(self, context):
        scene = context.scene
        wm = context.window_manager
        try:
            width, height = frame.image_size(scene)
            wm.progress_begin(0, 100)
            try:
                prepared = frame.prepare(context.evaluated_depsgraph_get(), scene, width, height)
                rgba, depth, stats, _ = frame.render(prepared, progress=lambda f: wm.progress_update(100 * f))
            finally:
                wm.progress_end()
            path = bpy.path.abspath(self.filepath) if self.filepath else ""
            if path:
                write_image(path, rgba)
        except engine.expected_errors() as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        image = bpy.data.images.get(IMAGE_NAME)
        if image is not None and (tuple(image.size) != (width, height) or not image.is_float):
            bpy.data.images.remove(image)
            image = None
        if image is None:
            image = bpy.data.images.new(IMAGE_NAME, width=width, height=height, alpha=True, float_buffer=True)
        image.alpha_mode = "PREMUL"
        image.pixels.foreach_set(np.ascontiguousarray(rgba[::-1], dtype=np.float32).ravel())
        image.update()
        _show_in_image_editor(context, image)
        for warning in stats.get("warnings", ()):
            self.report({"WARNING"}, f"TetVol: {warning}")
        summary = frame.summary(prepared.stats, stats)
        frame.LAST_STATS[scene.name] = summary
        self.report({"INFO"}, summary + (f"; wrote {path}" if path else ""))
        return {"FINISHED"}


def write_image(path: str, rgba) -> None:
    """EXR (linear, premultiplied) or PNG (sRGB) through OpenImageIO: Blender's bundled module inside
    Blender (the bpy module keeps it off sys.path until ``expose_bundled_modules``)."""
    if hasattr(bpy.utils, "expose_bundled_modules"):
        bpy.utils.expose_bundled_modules()
    folder = os.path.dirname(path)
    if folder:
        os.makedirs(folder, exist_ok=True)
    native.load().write_image(path, rgba)


def plot3d_companion(grid: str, suffixes: tuple) -> str:
    """A PLOT3D grid's solution or function file beside it: the grid's name with one of ``suffixes``
    (grid.xyz -> grid.q), or with its 'xyz' or 'x' part replaced (bluntfinxyz.bin -> bluntfinq.bin)."""
    folder, name = os.path.split(grid)
    stem, extension = os.path.splitext(name)
    candidates = [stem + suffix for suffix in suffixes]
    for part in ("xyz", "x"):
        if part in stem:
            head, _, tail = stem.rpartition(part)
            candidates += [head + suffix.lstrip(".") + tail + extension for suffix in suffixes]
    return next((os.path.join(folder, c) for c in candidates if os.path.isfile(os.path.join(folder, c))), "")


class TETVOL_OT_import_mesh(bpy.types.Operator, ImportHelper):
    """Import a tetrahedral mesh file (.vtu, .vtk, .msh, .npz, ...) or a PLOT3D grid (with its solution
    and function files) as an object TetVol renders; the viewport draws its boundary surface"""
    bl_idname = "tetvol.import_mesh"
    bl_label = "Import Tetrahedral Mesh"
    bl_description = ("Import a tetrahedral mesh (.vtu, .vtk, .msh, .npz, a .pvd series, ...) or a PLOT3D grid as "
                      "an object TetVol renders; the viewport draws its boundary")
    bl_options = {"REGISTER", "UNDO"}
    filter_glob: StringProperty(
        default="*.vtu;*.vtk;*.msh;*.npz;*.xdmf;*.mesh;*.pvd;*.xyz;*.x;*.p3d;*.g;*.grd;*.bin", options={"HIDDEN"})
    field: StringProperty(name="Field", default="", description="Point field to render (empty: the first)")
    solution: StringProperty(name="PLOT3D Solution", subtype="FILE_PATH", default="",
                             description="Solution (.q) file of a PLOT3D grid (empty: one named like the grid, "
                                         "if there is one beside it)")
    function: StringProperty(name="PLOT3D Functions", subtype="FILE_PATH", default="",
                             description="Function (.f) file of a PLOT3D grid (empty: one named like the grid, "
                                         "if there is one beside it)")
    cell_data: EnumProperty(name="Cell Data", default="CELLS", items=properties.CELL_DATA_ITEMS,
                            description="How the file's cell data (one value per cell) is rendered")
    sequence: BoolProperty(name="Sequence", default=True,
                           description="A .pvd collection, or a file numbered like others beside it, is a time "
                                       "series: the object shows the step of the current frame")

    def execute(self, context):
        path = bpy.path.abspath(self.filepath)
        solution = bpy.path.abspath(self.solution) if self.solution else ""
        function = bpy.path.abspath(self.function) if self.function else ""
        sequence = False
        try:
            tetvol = native.load()
            if os.path.splitext(path)[1].lower() in tetvol.io.PLOT3D_GRID_SUFFIXES + (".bin",):
                solution = solution or plot3d_companion(path, (".q",))
                function = function or plot3d_companion(path, (".f",))
            shown = path  # the file whose mesh the viewport draws: a series' first step
            if path.lower().endswith(".pvd") or (self.sequence and len(tetvol.series.numbered_run(Path(path))) > 1):
                sequence = True
                shown = scene_volumes.step_file(tetvol.load_series(path), 0, path)
            mesh, field = scene_volumes.load_tet_mesh(shown, self.field, solution, function, self.cell_data)
        except engine.expected_errors() as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        points = np.asarray(mesh.points, dtype=np.float64)
        tets = np.asarray(mesh.tets)
        neighbors = np.asarray(mesh.neighbors)
        # Face f of a tet is the one opposite vertex f; boundary faces have no neighbour.
        opposite = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])
        tet_index, face_index = np.nonzero(neighbors < 0)
        triangles = tets[tet_index[:, None], opposite[face_index]]
        used, triangles = np.unique(triangles, return_inverse=True)
        triangles = triangles.reshape(-1, 3)
        name = bpy.path.display_name_from_filepath(path)
        data = bpy.data.meshes.new(name)
        data.from_pydata(points[used].tolist(), [], triangles.tolist())
        data.update()
        obj = bpy.data.objects.new(name, data)
        obj.tetvol.mesh_path = path
        obj.tetvol.field = field
        obj.tetvol.solution_path = solution
        obj.tetvol.function_path = function
        obj.tetvol.cell_data = self.cell_data
        obj.tetvol.sequence = sequence
        obj.tetvol.frame_start = context.scene.frame_start
        obj.display_type = "WIRE"
        context.collection.objects.link(obj)
        self.report({"INFO"}, f"{path}: {mesh.num_tets:,} tets, field {field!r}, "
                              f"{len(triangles):,} boundary triangles")
        return {"FINISHED"}


def menu_import(self, context):
    self.layout.operator(TETVOL_OT_import_mesh.bl_idname, text="Tetrahedral Mesh (TetVol)")


classes = (TETVOL_OT_tf_init, TETVOL_OT_tf_single_user, TETVOL_OT_emission_ramp_init, TETVOL_OT_isosurface_add,
           TETVOL_OT_isosurface_remove, TETVOL_OT_range_from_data, TETVOL_OT_convert, TETVOL_OT_render_image,
           TETVOL_OT_import_mesh)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.TOPBAR_MT_file_import.append(menu_import)


def unregister():
    bpy.types.TOPBAR_MT_file_import.remove(menu_import)
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
