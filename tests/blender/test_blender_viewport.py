# SPDX-License-Identifier: GPL-3.0-or-later
"""The viewport's Rendered mode: its camera against Blender's own projection (bpy_extras.view3d_utils
on the startup file's 3D view and on synthetic regions with Blender's camera matrices), the session's
progressive passes through to the full image F12 would give, and the draw path where a GPU context
exists."""
import gc
import os
import threading
import time

import bpy
import numpy as np
import pytest
from blender_helpers import add_camera, import_volume, write_vdb


class Region:
    def __init__(self, width, height):
        self.width, self.height = width, height


class RegionData:
    """What view3d_utils and the add-on read of a RegionView3D."""

    def __init__(self, view_matrix, window_matrix, view_perspective="PERSP"):
        import mathutils
        self.view_matrix = mathutils.Matrix(view_matrix)
        self.window_matrix = mathutils.Matrix(window_matrix)
        self.perspective_matrix = self.window_matrix @ self.view_matrix
        self.is_perspective = abs(self.window_matrix[3][2]) > 0
        self.view_perspective = view_perspective


def check_rays_against_blender(addon, tetvol, region, rv3d, rng, count=60):
    """Points along the add-on's pixel rays project, by Blender's location_3d_to_region_2d, onto
    those pixels' centres (and Blender's ray direction there is the add-on's)."""
    from bpy_extras import view3d_utils
    arguments = addon.logic.camera.viewport_camera_arguments(np.array(rv3d.view_matrix),
                                                             np.array(rv3d.window_matrix), region.width,
                                                             region.height)
    camera = tetvol.Camera(**arguments)
    origins, directions = camera.rays(region.width, region.height)
    worst = 0.0
    for _ in range(count):
        row, col = int(rng.integers(region.height)), int(rng.integers(region.width))
        t = rng.uniform(max(camera.near, 0.0) + 0.5, 20.0)
        point = origins[row, col] + t * directions[row, col]
        x, y = view3d_utils.location_3d_to_region_2d(region, rv3d, point)
        worst = max(worst, abs(x - (col + 0.5)), abs(y - (region.height - row - 0.5)))
        blender_direction = np.array(view3d_utils.region_2d_to_vector_3d(region, rv3d, (col + 0.5,
                                                                                          region.height - row - 0.5)))
        # mathutils works in float32 and inverts the whole perspective matrix (near 0.01, far 1000 in
        # the startup view), which leaves about 1e-4 of its own error in the direction.
        assert np.abs(blender_direction - directions[row, col]).max() < 1e-3
    assert worst < 1e-2, worst   # hundredths of a pixel: mathutils' float32 on a region 1574 pixels wide
    return arguments


def test_viewport_camera_of_the_startup_3d_view(addon, tetvol):
    bpy.ops.wm.read_homefile()
    area = next(a for a in bpy.context.window_manager.windows[0].screen.areas if a.type == "VIEW_3D")
    region = next(r for r in area.regions if r.type == "WINDOW")
    rv3d = area.spaces.active.region_3d
    arguments = check_rays_against_blender(addon, tetvol, region, rv3d, np.random.default_rng(1))
    assert arguments["projection"] == "perspective"
    assert arguments["near"] == pytest.approx(area.spaces.active.clip_start, rel=1e-4)


@pytest.mark.parametrize("kind", ["PERSP", "ORTHO"])
def test_viewport_camera_through_blender_camera_matrices(scene, addon, tetvol, kind):
    """Blender's own projection of a camera (Object.calc_matrix_camera) with random lens, sensor fit,
    shift and clipping, as the viewport's camera view holds it, zoomed and panned in clip space as
    the camera view's zoom and offset do."""
    rng = np.random.default_rng(7 if kind == "PERSP" else 8)
    for trial in range(6):
        width, height = int(rng.integers(40, 300)), int(rng.integers(40, 300))
        cam = add_camera(scene, tuple(rng.uniform(-6, 6, 3)), tuple(rng.uniform(-1, 1, 3)),
                         lens=float(rng.uniform(15, 120)), kind=kind, ortho_scale=float(rng.uniform(1, 10)),
                         sensor_fit=str(rng.choice(["AUTO", "HORIZONTAL", "VERTICAL"])),
                         shift=tuple(rng.uniform(-0.3, 0.3, 2)))
        cam.data.clip_start, cam.data.clip_end = float(rng.uniform(0.05, 0.5)), float(rng.uniform(50, 500))
        depsgraph = bpy.context.evaluated_depsgraph_get()
        window = np.array(cam.calc_matrix_camera(depsgraph, x=width, y=height))
        if trial % 2:
            zoom, offset = rng.uniform(0.5, 2.0), rng.uniform(-0.4, 0.4, 2)
            clip_space = np.diag([zoom, zoom, 1.0, 1.0])
            clip_space[:2, 3] = offset
            window = clip_space @ window
        view = np.linalg.inv(np.array(cam.matrix_world))
        rv3d = RegionData(view, window, view_perspective="CAMERA")
        arguments = check_rays_against_blender(addon, tetvol, Region(width, height), rv3d, rng)
        assert arguments["projection"] == ("perspective" if kind == "PERSP" else "orthographic")
        if kind == "PERSP":
            assert arguments["near"] == pytest.approx(cam.data.clip_start, rel=1e-4)
            assert arguments["far"] == pytest.approx(cam.data.clip_end, rel=1e-3)


def test_viewport_camera_refuses_degenerate_matrices(addon):
    camera = addon.logic.camera
    with pytest.raises(camera.CameraError):
        camera.viewport_camera_arguments(np.eye(4), np.zeros((4, 4)), 10, 10)
    with pytest.raises(camera.CameraError):
        camera.viewport_camera_arguments(np.full((4, 4), np.nan), np.eye(4), 10, 10)
    with pytest.raises(camera.CameraError):
        camera.viewport_camera_arguments(np.eye(4), np.eye(4), 0, 10)


class FakeEngine:
    def __init__(self):
        self.stats, self.redraws = [], 0

    def update_stats(self, a, b):
        self.stats.append(b)

    def tag_redraw(self):
        self.redraws += 1


class ViewContext:
    def __init__(self, region, rv3d):
        self.region, self.region_data = region, rv3d


def _camera_view(cam, width, height):
    depsgraph = bpy.context.evaluated_depsgraph_get()
    window = np.array(cam.calc_matrix_camera(depsgraph, x=width, y=height))
    return ViewContext(Region(width, height), RegionData(np.linalg.inv(np.array(cam.matrix_world)), window))


def _run(session, engine, context, drawn, timeout=60.0):
    depsgraph = bpy.context.evaluated_depsgraph_get()
    start = time.perf_counter()
    while True:
        session.draw(engine, context, depsgraph)
        if session._runner.idle and drawn and drawn[-1].generation == session._generation:
            session.draw(engine, context, depsgraph)
            return
        assert time.perf_counter() - start < timeout, engine.stats[-3:]
        time.sleep(0.005)


def test_session_refines_to_the_full_render_and_restarts_on_changes(scene, addon, tetvol, vdb, tmp_path,
                                                                     monkeypatch):
    """From coarse passes to the image F12's frame gives for the same view; a transfer-function edit
    (which sends no depsgraph update) and a new view each restart it, with no conversion for either."""
    from tetvol import progressive
    published = []   # every finished pass (a draw shows only the newest)
    original = progressive.render_progressively

    def recording(scene_, camera_for, plan, publish, cancelled, **kwargs):
        def spy(step, result):
            published.append(step)
            publish(step, result)
        return original(scene_, camera_for, plan, spy, cancelled, **kwargs)

    monkeypatch.setattr(progressive, "render_progressively", recording)
    n = 12
    x = np.linspace(0.0, 1.0, n)
    values = (x[:, None, None] + x[None, :, None] ** 2 + 0.5 * x[None, None, :]).astype(np.float32)
    import_volume(write_vdb(vdb, tmp_path / "ramp.vdb", values, voxel_size=0.1))
    cam = add_camera(scene, (0.55, -3.0, 0.9), (0.55, 0.55, 0.55), lens=40.0)
    scene.tetvol.samples = "4"
    session = addon.viewport.ViewportSession()
    drawn = []
    session._draw_image = lambda engine, sc, region, image: drawn.append(image)
    engine = FakeEngine()
    context = _camera_view(cam, 192, 128)
    try:
        session.update(context, bpy.context.evaluated_depsgraph_get())
        _run(session, engine, context, drawn)
        assert published == progressive.passes(192, 128, 4) and published[0].pixel_size > 1
        mine = [d for d in drawn if d.generation == session._generation]
        assert mine[-1].samples == 4 and mine[-1].pixel_size == 1 and mine[-1].rgba.shape == (128, 192, 4)
        prepared = addon.frame.build(session._inputs)
        expected = tetvol.render(prepared.scene, prepared.camera, 192, 128, samples=4, background=prepared.background,
                                 **prepared.render_arguments).rgba
        assert np.array_equal(mine[-1].rgba, expected)
        assert any("done" in text for text in engine.stats) and engine.redraws > 0

        # A ramp edit: no view_update, yet the next draw restarts, and nothing is converted again.
        first_generation = session._generation
        ramp = scene.tetvol.tf_tree.nodes["Colour"].color_ramp
        ramp.elements[0].color = (1.0, 0.0, 0.0, 1.0)
        _run(session, engine, context, drawn)
        assert session._generation == first_generation + 1
        assert not addon.frame.build(session._inputs).stats["converted"]
        assert not np.array_equal(drawn[-1].rgba, expected)

        # Orbit: a new view restarts from a coarse pass.
        # A larger viewport pixel size: the passes stop there.
        scene.tetvol.viewport_pixel_size = "4"
        before = len(published)
        session.update(context, bpy.context.evaluated_depsgraph_get())
        _run(session, engine, context, drawn)
        assert published[before:] == progressive.passes(192, 128, 4, pixel_size=4)
        assert drawn[-1].rgba.shape == (32, 48, 4)
        first_generation += 1

        cam.location = (2.5, -2.0, 1.2)
        bpy.context.view_layer.update()
        context = _camera_view(cam, 192, 128)
        before = len(published)
        _run(session, engine, context, drawn)
        assert session._generation == first_generation + 2
        assert published[before:] == progressive.passes(192, 128, 4, pixel_size=4)   # from its first pass again
    finally:
        session.close()


def test_session_reports_scene_errors_in_the_header(scene, addon):
    add_camera(scene, (0, -5, 0), (0, 0, 0))
    session = addon.viewport.ViewportSession()
    session._draw_image = lambda *a: None
    engine = FakeEngine()
    try:
        context = _camera_view(scene.camera, 32, 24)
        session.update(context, bpy.context.evaluated_depsgraph_get())
        session.draw(engine, context, bpy.context.evaluated_depsgraph_get())
        assert "nothing to render" in engine.stats[-1]
    finally:
        session.close()
    assert session._runner.stop(timeout=5)


def test_draw_path_offscreen(scene, addon, tetvol):
    import gpu
    try:
        offscreen = gpu.types.GPUOffScreen(32, 24)
    except SystemError as error:
        pytest.skip(f"headless Blender offers no GPU context here ({error})")
    session = addon.viewport.ViewportSession()
    rgba = np.zeros((24, 32, 4), np.float32)
    rgba[..., 0], rgba[..., 3] = 0.5, 1.0
    image = addon.viewport.ViewImage(1, 1, 1, rgba)

    class Engine(FakeEngine):
        def bind_display_space_shader(self, scene):
            pass

        def unbind_display_space_shader(self):
            pass

    try:
        with offscreen.bind():
            fb = gpu.state.active_framebuffer_get()
            fb.clear(color=(0.0, 0.0, 0.0, 0.0))
            with gpu.matrix.push_pop():
                gpu.matrix.load_matrix(np.eye(4).tolist())
                gpu.matrix.load_projection_matrix(np.eye(4).tolist())
                gpu.matrix.translate((-1.0, -1.0))
                gpu.matrix.scale((2.0 / 32, 2.0 / 24))
                session._draw_image(Engine(), scene, Region(32, 24), image)
            pixels = np.array(fb.read_color(0, 0, 32, 24, 4, 0, "FLOAT").to_list())
        assert np.allclose(pixels[..., 0], 0.5, atol=2e-3) and np.allclose(pixels[..., 3], 1.0, atol=2e-3)
    finally:
        session.close()
        offscreen.free()


def test_a_dropped_session_ends_its_thread(scene, addon):
    import gc
    import threading
    session = addon.viewport.ViewportSession()
    runner = session._runner
    del session
    gc.collect()
    deadline = time.perf_counter() + 5
    while runner._thread.is_alive() and time.perf_counter() < deadline:
        time.sleep(0.01)
    assert not runner._thread.is_alive()
    assert not [t for t in threading.enumerate() if t.name == "tetvol-viewport" and t.is_alive()
                and t is runner._thread]


def _session_on(scene, addon, cam, width=64, height=48):
    session = addon.viewport.ViewportSession()
    drawn = []
    session._draw_image = lambda engine, sc, region, image: drawn.append(image)
    return session, drawn, FakeEngine(), _camera_view(cam, width, height)


def test_session_shows_render_errors_and_the_frame_warnings_in_the_header(scene, addon, vdb, tmp_path, monkeypatch):
    """A render that fails (a backend, memory) is said in the header, not 'rendering' forever; the
    frame's warnings (here: the CUDA backend saved where there is none) are shown there too."""
    from tetvol import errors, progressive
    n = 8
    import_volume(write_vdb(vdb, tmp_path / "box.vdb", np.full((n, n, n), 0.5, np.float32), voxel_size=0.1))
    cam = add_camera(scene, (0.35, -3.0, 0.35), (0.35, 0.35, 0.35))

    def failing(*args, **kwargs):
        raise errors.BackendUnavailableError("the device went away")

    monkeypatch.setattr(progressive, "render_progressively", failing)
    session, drawn, engine, context = _session_on(scene, addon, cam)
    try:
        session.update(context, bpy.context.evaluated_depsgraph_get())
        start = time.perf_counter()
        while not session._runner.idle and time.perf_counter() - start < 30:
            time.sleep(0.01)
        session.draw(engine, context, bpy.context.evaluated_depsgraph_get())
        assert engine.stats[-1] == "TetVol: the device went away"
    finally:
        session.close()
    monkeypatch.undo()
    if addon.native.cuda_status()[0]:
        return
    scene.tetvol.backend = "CUDA"
    session, drawn, engine, context = _session_on(scene, addon, cam)
    try:
        session.update(context, bpy.context.evaluated_depsgraph_get())
        _run(session, engine, context, drawn)
        assert "backend CUDA cannot run here" in engine.stats[-1] and "done" in engine.stats[-1]
    finally:
        session.close()


def test_emission_ramp_edits_restart_the_session(scene, addon, vdb, tmp_path):
    """An edit of a Volume's emission ramp sends no depsgraph update, yet the next draw restarts the
    render (as a transfer-function edit does), and the flame's colour changes."""
    from blender_helpers import write_fire_vdb
    obj = import_volume(write_fire_vdb(vdb, tmp_path / "fire.vdb"))
    cam = add_camera(scene, (0.35, -5.0, 0.35), (0.35, 0.35, 0.35))
    settings = obj.data.tetvol
    settings.emission_grid, settings.emission_mode, settings.emission_strength = "flame", "RAMP", 3.0
    ramp = addon.tf_nodes.ensure_emission_tree(settings).color_ramp
    bpy.context.view_layer.update()
    session, drawn, engine, context = _session_on(scene, addon, cam)
    try:
        session.update(context, bpy.context.evaluated_depsgraph_get())
        _run(session, engine, context, drawn)
        first, before = session._generation, drawn[-1].rgba
        ramp.elements[-1].color = (0.0, 0.2, 1.0, 1.0)   # the flame turns blue
        _run(session, engine, context, drawn)
        assert session._generation == first + 1
        after = drawn[-1].rgba
        assert after[..., 2].max() > before[..., 2].max() + 0.05 and after[..., 0].max() < before[..., 0].max()
    finally:
        session.close()


def gn_volume_cube(scene, density):
    """A Volume object whose grid exists only in memory: a Geometry Nodes Volume Cube."""
    tree = bpy.data.node_groups.new("VolCube", "GeometryNodeTree")
    tree.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    tree.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    cube = tree.nodes.new("GeometryNodeVolumeCube")
    cube.inputs["Density"].default_value = density
    for axis in "XYZ":
        cube.inputs[f"Resolution {axis}"].default_value = 8
    tree.links.new(cube.outputs[0], tree.nodes.new("NodeGroupOutput").inputs[0])
    obj = bpy.data.objects.new("GN Volume", bpy.data.volumes.new("GN Volume"))
    scene.collection.objects.link(obj)
    obj.modifiers.new("GN", "NODES").node_group = tree
    return obj, cube


def test_viewport_reads_an_evaluated_volume_again_only_when_it_changes(scene, addon, monkeypatch):
    """A modifier's volume is saved on the main thread and read back when asked for: the viewport
    keeps it while its geometry and the frame are unchanged (a camera move, a ramp edit, another
    object's change), reads it again when its modifier changes, and a final render always reads it
    afresh."""
    obj, cube = gn_volume_cube(scene, 1.0)
    add_camera(scene, (0.0, -4.0, 1.0), (0.0, 0.0, 0.0))
    other = bpy.data.objects.new("Empty", None)
    scene.collection.objects.link(other)
    reads = []
    original = addon.scene_volumes.grid_logic.read_dense
    monkeypatch.setattr(addon.scene_volumes.grid_logic, "read_dense",
                        lambda *args: reads.append(1) or original(*args))

    def viewport_read():
        bpy.context.view_layer.update()
        depsgraph = bpy.context.evaluated_depsgraph_get()
        inputs = addon.frame.read(depsgraph, scene, 32, 24, reuse_evaluated=True)
        return inputs, float(np.max(inputs.sources[0].grid().values))

    _, peak = viewport_read()
    assert len(reads) == 1 and peak == pytest.approx(1.0)
    scene.camera.location.x += 0.3
    other.location.z += 1.0
    scene.tetvol.density = 2.0
    _, peak = viewport_read()
    assert len(reads) == 1 and peak == pytest.approx(1.0)        # kept
    cube.inputs["Density"].default_value = 2.5
    _, peak = viewport_read()
    assert len(reads) == 2 and peak == pytest.approx(2.5)        # the modifier changed: read again
    depsgraph = bpy.context.evaluated_depsgraph_get()
    addon.frame.read(depsgraph, scene, 32, 24)
    assert len(reads) == 3                                        # not kept outside the viewport


def test_viewport_reads_an_evaluated_volume_off_the_main_thread(scene, addon, monkeypatch):
    """In the viewport the main thread only saves a modifier's volume: its voxels are read by the
    worker (here another thread) from the saved file, which is then removed, and a saved file never
    read is removed with its volume; an unreadable file is reported in the worker, as the viewport
    shows errors."""
    obj, cube = gn_volume_cube(scene, 1.0)
    add_camera(scene, (0.0, -4.0, 1.0), (0.0, 0.0, 0.0))
    reads = []
    original = addon.scene_volumes.grid_logic.read_dense
    monkeypatch.setattr(addon.scene_volumes.grid_logic, "read_dense",
                        lambda *args: reads.append(threading.get_ident()) or original(*args))
    folder = addon.scene_volumes.cache_folder()
    saved = lambda: sorted(f for f in os.listdir(folder) if f.startswith("evaluated_"))
    before = saved()
    bpy.context.view_layer.update()
    inputs = addon.frame.read(bpy.context.evaluated_depsgraph_get(), scene, 32, 24, reuse_evaluated=True)
    source = inputs.sources[0]
    assert not source.was_read and reads == [] and len(saved()) == len(before) + 1
    peaks = []
    worker = threading.Thread(target=lambda: peaks.append(float(np.max(source.grid().values))))
    worker.start()
    worker.join()
    assert peaks == [pytest.approx(1.0)] and reads == [worker.ident] and saved() == before
    # A new state before the worker read the old one: the old file goes with the old volume.
    cube.inputs["Density"].default_value = 2.0
    bpy.context.view_layer.update()
    inputs = addon.frame.read(bpy.context.evaluated_depsgraph_get(), scene, 32, 24, reuse_evaluated=True)
    assert len(saved()) == len(before) + 1
    cube.inputs["Density"].default_value = 3.0
    bpy.context.view_layer.update()
    inputs = addon.frame.read(bpy.context.evaluated_depsgraph_get(), scene, 32, 24, reuse_evaluated=True)
    gc.collect()
    assert len(saved()) == len(before) + 1                        # the 2.0 file is gone
    path = os.path.join(folder, saved()[-1])
    with open(path, "wb") as broken:
        broken.write(b"not a vdb")
    with pytest.raises(addon.scene_volumes.SceneError, match="grid 'density'"):
        inputs.sources[0].grid()
    with pytest.raises(addon.scene_volumes.SceneError, match="grid 'density'"):
        inputs.sources[0].grid()                                  # the same error again, not a missing file
    assert saved() == before
