# SPDX-License-Identifier: GPL-3.0-or-later
"""The TETVOL engine in the 3D viewport's Rendered shading mode: progressive, off the main thread.

Blender calls ``view_update`` when the scene's data changes and ``view_draw`` on every redraw, both
on its main thread. :class:`ViewportSession` reads what a frame needs there (``frame.read``: the
scene, the transfer function over [0, 1], the viewport's camera from its region matrices) and
hands the rest to one background thread (``tetvol.progressive.LatestJobRunner``): conversion (with
its progress in the viewport's header), then passes from large pixels to the full viewport and
then to the quality's samples per pixel. Any change (view, transfer function, isosurfaces,
shading, objects, frame) submits a new job, which cancels the one in flight once that one's coarse
first pass is done (so an orbit shows each view it can); until the new job's first pass is done the
previous image stays. The main thread only swaps in the newest image and draws it
(a float texture through Blender's display transform, premultiplied over the viewport), asking
for another redraw while work is under way.

Transfer-function edits do not reach ``view_update`` (a ramp edit sends the depsgraph no update),
so ``view_draw`` compares the ramp and curve's state itself.
"""
import dataclasses
import threading
import weakref

import numpy as np

from . import frame, native, scene_volumes, tf_nodes
from .logic import camera as camera_logic

#: Sessions alive, closed when the add-on is disabled.
SESSIONS = weakref.WeakSet()


@dataclasses.dataclass
class ViewImage:
    generation: int
    pixel_size: int
    samples: int
    rgba: np.ndarray          # (H, W, 4) premultiplied linear, top-down


def viewport_camera(context) -> tuple:
    """(tetvol.Camera keywords, width, height) of the viewport region being drawn."""
    region, rv3d = context.region, context.region_data
    width, height = int(region.width), int(region.height)
    arguments = camera_logic.viewport_camera_arguments(np.array(rv3d.view_matrix), np.array(rv3d.window_matrix),
                                                       width, height)
    return arguments, width, height


def _transfer_key(scene) -> tuple:
    """What the image depends on that sends no depsgraph update: the transfer function's ramp and
    curve, and the emission ramps of the scene's volumes."""
    settings = scene.tetvol
    emission = tuple((volume.name, tf_nodes.emission_state(volume.tetvol))
                     for volume in scene_volumes.volume_data(scene) if volume.tetvol.emission_grid)
    return tf_nodes.state(settings), float(settings.density), emission


def pixel_size(settings, preferences) -> int:
    """The viewport's final pixel size: the setting, or the interface's (HiDPI) pixel size."""
    if settings.viewport_pixel_size == "AUTO":
        return max(1, int(round(getattr(preferences.system, "pixel_size", 1.0))))
    return int(settings.viewport_pixel_size)


class ViewportSession:
    """One viewport's progressive render: the newest inputs, the runner, the newest image."""

    def __init__(self):
        from tetvol import progressive
        self._runner = progressive.LatestJobRunner(name="tetvol-viewport")
        self._lock = threading.Lock()
        self._inputs = None           # frame.FrameInputs of the newest job
        self._submitted_key = None
        self._transfer = None
        self._generation = 0
        self._image = None            # the newest finished pass, a ViewImage
        self._status = "TetVol: starting"
        self._error = None            # a message for the artist, shown instead of the status
        self._texture = None
        self._texture_image = None
        SESSIONS.add(self)
        # The engine holds the session; once Blender frees the engine (the viewport left Rendered mode),
        # the session goes and its thread with it. (Not RenderEngine.__del__: by then its RNA is gone.)
        weakref.finalize(self, self._runner.stop, 0.0)

    # --- main thread -------------------------------------------------------------------------------

    def update(self, context, depsgraph):
        """``view_update``: re-read the scene (objects, settings, frame) and restart if it changed."""
        self._read(context, depsgraph)

    def draw(self, engine, context, depsgraph):
        """``view_draw``: restart on a new view or transfer function, draw the newest image."""
        scene = _scene(context, depsgraph)
        try:
            view = viewport_camera(context)
        except camera_logic.CameraError as error:
            self._set_error(f"TetVol: {error}")
            view = None
        if view is not None:
            if self._inputs is None or _transfer_key(scene) != self._transfer:
                self._read(context, depsgraph, view)
            elif (repr(view[0]), view[1], view[2]) != (repr(self._inputs.camera_arguments), self._inputs.width,
                                                       self._inputs.height):
                self._submit(dataclasses.replace(self._inputs, camera_arguments=view[0], width=view[1],
                                                 height=view[2]))
        with self._lock:
            image, status, error = self._image, self._status, self._error
        engine.update_stats("", error or status)
        if image is not None:
            self._draw_image(engine, depsgraph.scene, context.region, image)
        if not self._runner.idle:
            engine.tag_redraw()   # poll for the next pass (the worker must not touch Blender)

    def close(self):
        self._runner.stop(timeout=0.0)   # the thread is a daemon; the job in flight sees the cancel and ends
        self._texture = self._texture_image = None

    # --- reading and submitting --------------------------------------------------------------------

    def _read(self, context, depsgraph, view=None):
        scene = _scene(context, depsgraph)
        try:
            arguments, width, height = view or viewport_camera(context)
            import bpy
            inputs = dataclasses.replace(frame.read(depsgraph, scene, width, height, camera_arguments=arguments,
                                                    reuse_evaluated=True),
                                         pixel_size=pixel_size(scene.tetvol, bpy.context.preferences))
        except (ValueError, OSError, native.NativeUnavailable) as error:
            self._transfer = _transfer_key(scene)
            self._set_error(f"TetVol: {error}")
            return
        self._transfer = _transfer_key(scene)
        self._submit(inputs)

    def _set_error(self, message):
        with self._lock:
            self._error = message

    def _submit(self, inputs):
        key = inputs.key()
        if key == self._submitted_key:
            return
        self._submitted_key = key
        self._inputs = inputs
        self._generation += 1
        generation = self._generation
        with self._lock:
            self._error = None
        self._runner.submit(lambda cancelled: self._job(inputs, generation, cancelled))

    # --- the worker thread (reads no Blender data) -------------------------------------------------

    def _job(self, inputs, generation, cancelled):
        from tetvol import progressive
        tetvol = native.load()

        def status(text):
            with self._lock:
                if generation == self._generation:
                    self._status = text

        status("TetVol: converting")
        try:
            prepared = frame.build(inputs, progress=lambda f: status(f"TetVol: converting {f:.0%}"), cancel=cancelled)
        except tetvol.errors.CancelledError:
            return
        except (ValueError, OSError, RuntimeError) as error:
            with self._lock:
                if generation == self._generation:
                    self._error = f"TetVol: {error}"
            return
        plan = progressive.passes(inputs.width, inputs.height, inputs.samples, pixel_size=inputs.pixel_size)
        summary = frame.summary(prepared.stats)
        warnings = prepared.stats.get("warnings", ())
        if warnings:  # what F12 reports as warnings, here in the header
            summary += "; " + "; ".join(warnings)

        def publish(step, result):
            with self._lock:
                if generation != self._generation:
                    return
                self._image = ViewImage(generation, step.pixel_size, step.samples, result.rgba)
                done = step == plan[-1]
                self._status = f"TetVol: {summary}; " + (
                    f"done in {result.stats.get('wall_seconds', 0.0):.2f} s" if done else
                    f"refining ({step.width}x{step.height}{f', {step.samples} samples' if step.samples > 1 else ''})")

        status(f"TetVol: {summary}; rendering")
        try:
            progressive.render_progressively(prepared.scene, lambda step: prepared.camera, plan, publish, cancelled,
                                             background=prepared.background, **prepared.render_arguments)
        except tetvol.errors.CancelledError:
            return
        except (ValueError, OSError, RuntimeError, tetvol.errors.TetvolError) as error:
            # A render that cannot run (a backend, memory): said in the header, not "rendering" forever.
            with self._lock:
                if generation == self._generation:
                    self._error = f"TetVol: {error}"

    # --- drawing ----------------------------------------------------------------------------------

    def _draw_image(self, engine, scene, region, image):
        import gpu
        from gpu_extras.presets import draw_texture_2d

        if self._texture_image is not image:
            height, width = image.rgba.shape[:2]
            pixels = np.ascontiguousarray(image.rgba[::-1], dtype=np.float32).ravel()   # GPU rows go bottom-up
            buffer = gpu.types.Buffer("FLOAT", pixels.size, pixels)
            self._texture = gpu.types.GPUTexture((width, height), format="RGBA16F", data=buffer)
            self._texture_image = image
        previous = gpu.state.blend_get()
        gpu.state.blend_set("ALPHA_PREMULT")
        engine.bind_display_space_shader(scene)   # the scene's view transform, as F12's result shows
        try:
            draw_texture_2d(self._texture, (0, 0), region.width, region.height)
        finally:
            engine.unbind_display_space_shader()
            gpu.state.blend_set(previous)


def _scene(context, depsgraph):
    """The scene whose settings and ramp the artist edits (the original: its edits are there first)."""
    return getattr(context, "scene", None) or depsgraph.scene


def close_all():
    for session in list(SESSIONS):
        session.close()
