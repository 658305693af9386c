# SPDX-License-Identifier: GPL-3.0-or-later
"""The TETVOL render engine: F12, ``bpy.ops.render.render``, ``blender -b ... -E TETVOL -f/-a``, and the
3D viewport's Rendered mode (``view_update``/``view_draw``, run by ``viewport.ViewportSession``).

Tiles are handed to Blender as they finish (``begin_result``/``end_result``), progress and stats are
reported between them, and ``test_break`` cancels the frame within a tile. Errors go through
``self.report({'ERROR'}, ...)``, which makes a scripted ``render.render`` raise instead of writing an
empty image: an exception escaping ``render()`` is only printed by Blender, and the render succeeds.
"""
import bpy
import numpy as np

from . import frame, native, scene_volumes, viewport
from .logic import camera as camera_logic
from .logic import conversion, grids, transfer

#: Built-in panels this engine uses (format, output, colour management, volume data, ...).
COMPATIBLE_PANELS = (   # names as in Blender 5.0's bl_ui; missing ones (other versions) are skipped
    "RENDER_PT_format", "RENDER_PT_format_presets", "RENDER_PT_frame_range", "RENDER_PT_time_stretching",
    "RENDER_PT_output", "RENDER_PT_output_views", "RENDER_PT_output_color_management",
    "RENDER_PT_output_pixel_density", "RENDER_PT_encoding", "RENDER_PT_encoding_video",
    "RENDER_PT_encoding_audio", "RENDER_PT_post_processing", "RENDER_PT_stamp", "RENDER_PT_stamp_note",
    "RENDER_PT_stamp_burn", "RENDER_PT_color_management", "RENDER_PT_color_management_curves",
    "RENDER_PT_color_management_working_space", "RENDER_PT_color_management_white_balance",
    "VIEWLAYER_PT_layer", "DATA_PT_context_volume", "DATA_PT_volume_file", "DATA_PT_volume_grids",
    "DATA_PT_custom_props_volume", "DATA_PT_camera", "DATA_PT_lens", "DATA_PT_camera_display",
    "DATA_PT_camera_safe_areas", "DATA_PT_context_camera", "DATA_PT_light", "DATA_PT_context_light",
    "WORLD_PT_context_world", "WORLD_PT_custom_props",
)

#: What a frame can raise that is the scene's or the installation's fault, not a bug.
EXPECTED_ERRORS = (native.NativeUnavailable, scene_volumes.SceneError, camera_logic.CameraError,
                   conversion.ConversionError, grids.GridError, transfer.TransferFunctionError)


def expected_errors():
    """EXPECTED_ERRORS plus tetvol's own error classes when the native module loads."""
    try:
        return EXPECTED_ERRORS + (native.load().errors.TetvolError,)
    except native.NativeUnavailable:
        return EXPECTED_ERRORS


class TETVOL_RenderEngine(bpy.types.RenderEngine):
    bl_idname = "TETVOL"
    bl_label = "TetVol"
    bl_use_preview = False
    bl_use_postprocess = True
    bl_use_eevee_viewport = True  # the viewport's material preview uses EEVEE

    def view_update(self, context, depsgraph):
        """The viewport's scene changed: re-read it (main thread); the render runs on the session's thread."""
        self._viewport_session().update(context, depsgraph)

    def view_draw(self, context, depsgraph):
        self._viewport_session().draw(self, context, depsgraph)

    def _viewport_session(self):
        session = getattr(self, "_viewport", None)
        if session is None:
            session = self._viewport = viewport.ViewportSession()
        return session

    def update_render_passes(self, scene=None, renderlayer=None):
        self.register_pass(scene, renderlayer, "Combined", 4, "RGBA", "COLOR")
        if renderlayer.use_pass_z:
            self.register_pass(scene, renderlayer, "Depth", 1, "Z", "VALUE")

    def render(self, depsgraph):
        scene = depsgraph.scene
        render = scene.render
        try:
            width, height = frame.image_size(scene)
            # With a render border Blender's result covers only the border; tiles are placed relative to it.
            region = camera_logic.border_region(width, height, render.use_border, render.border_min_x,
                                                render.border_max_x, render.border_min_y, render.border_max_y)
            self.update_stats("TetVol", "reading volumes")
            # Conversion takes the first fifth of the progress bar, ray casting the rest.
            prepared = frame.prepare(depsgraph, scene, width, height, progress=lambda f: self.update_progress(0.2 * f),
                                     cancel=self.test_break, region=region, camera_override=self.camera_override)
            for warning in prepared.stats["warnings"]:
                self.report({"WARNING"}, f"TetVol: {warning}")
            self.update_stats("TetVol", frame.summary(prepared.stats) + "; rendering")
            layer_name = depsgraph.view_layer.name

            def on_tile(x, y, w, h, rgba, depth):
                self._write(x, prepared.height - y - h, w, h, rgba, depth, layer_name)

            rgba, depth, stats, cancelled = frame.render(prepared, on_tile=on_tile,
                                                         progress=lambda f: self.update_progress(0.2 + 0.8 * f),
                                                         cancel=self.test_break)
        except expected_errors() as error:
            if type(error).__name__ == "CancelledError":
                frame.LAST_STATS[scene.name] = "cancelled"
                return
            self._fail(f"TetVol: {error}")
            return
        except Exception as error:  # a bug: say so, or Blender would write an empty image and report success
            import traceback
            traceback.print_exc()
            self._fail(f"TetVol internal error ({type(error).__name__}: {error}); the traceback is in the console")
            return
        if cancelled:
            frame.LAST_STATS[scene.name] = frame.summary(prepared.stats) + "; cancelled"
            return
        for warning in stats.get("warnings", ()):
            self.report({"WARNING"}, f"TetVol: {warning}")
        summary = frame.summary(prepared.stats, stats)
        frame.LAST_STATS[scene.name] = summary
        self.update_stats("TetVol", summary)

    def _fail(self, message):
        # The report fails the operator (a script's RuntimeError); error_set shows the message in the
        # render window, which only an interactive session has, and would repeat it in that RuntimeError.
        self.report({"ERROR"}, message)
        if hasattr(self, "error_set") and not bpy.app.background:
            self.error_set(message)

    def _write(self, x, y, w, h, rgba, depth, layer_name):
        """One tile into the render result; (x, y) is its bottom-left corner, Blender's rows bottom-up."""
        result = self.begin_result(x, y, w, h, layer=layer_name)
        passes = result.layers[0].passes
        passes["Combined"].rect.foreach_set(np.ascontiguousarray(rgba[::-1], dtype=np.float32).ravel())
        depth_pass = passes.get("Depth")
        if depth_pass is not None:
            z = np.where(np.isfinite(depth), depth, 1e10)[::-1]
            depth_pass.rect.foreach_set(np.ascontiguousarray(z, dtype=np.float32).ravel())
        self.end_result(result)


def _panels():
    for name in COMPATIBLE_PANELS:
        panel = getattr(bpy.types, name, None)
        if panel is not None and hasattr(panel, "COMPAT_ENGINES"):
            yield panel


@bpy.app.handlers.persistent
def _forget_conversions(*_):
    """A newly loaded file has other volumes: drop the previous file's meshes and stats."""
    conversion.CACHE.clear()
    scene_volumes.clear_cache()
    frame.clear_state()


def register():
    bpy.utils.register_class(TETVOL_RenderEngine)
    bpy.app.handlers.load_post.append(_forget_conversions)
    bpy.app.handlers.depsgraph_update_post.append(scene_volumes.note_geometry_updates)
    for panel in _panels():
        panel.COMPAT_ENGINES.add(TETVOL_RenderEngine.bl_idname)


def unregister():
    viewport.close_all()
    if _forget_conversions in bpy.app.handlers.load_post:
        bpy.app.handlers.load_post.remove(_forget_conversions)
    if scene_volumes.note_geometry_updates in bpy.app.handlers.depsgraph_update_post:
        bpy.app.handlers.depsgraph_update_post.remove(scene_volumes.note_geometry_updates)
    for panel in _panels():
        panel.COMPAT_ENGINES.discard(TETVOL_RenderEngine.bl_idname)
    bpy.utils.unregister_class(TETVOL_RenderEngine)
