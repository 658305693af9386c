# SPDX-License-Identifier: GPL-3.0-or-later
"""Instances that touch along a plane (issue 25, defect 2), against closed forms.

A ray lying in a face plane is put on one side of it by the walk's perturbation. The side is a rule
of the world (the side of increasing world x_i for a plane x_i = c; docs/method.md, The walk), not
of each mesh's own frame, so two instances sharing a face plane cover it exactly once whether the
second is a translated, turned or mirrored copy: a ray in the plane sees one box's chord, never
none and never both. Each case: a random box, a random placement made of a signed permutation
(turns by quarter turns and mirrors) and a translation, and a second instance across one of its
faces (the first mirrored about that face, or moved by the box's width, or both, or turned);
rows of rays in the shared plane (orthographic, and perspective with the eye in the plane), and
the rows next to them as a check of the rest of the image."""
import itertools

import numpy as np
import pytest

import tetvol
from closed_forms import box_chord, box_grid, linear_tf, plane_camera

WIDTH = 21
SIGMA_CHORDS = 0.8  # extinction times the box's largest side


def signed_permutation(rng) -> np.ndarray:
    m = np.eye(3)[rng.permutation(3)]
    return m * rng.choice([-1.0, 1.0], size=3)


def world_box(matrix, lo, hi):
    corners = np.array(list(itertools.product(*zip(lo, hi))))
    world = corners @ matrix[:3, :3].T + matrix[:3, 3]
    return world.min(axis=0), world.max(axis=0)


def touching_pair(rng, k):
    """A box mesh, its two placements (4x4) and the shared plane (axis, coordinate), in world."""
    # Powers of two and their small multiples: every coordinate and map is exact, so the two faces
    # are one plane in the world (rounding in the test's own construction could part them).
    h = 2.0 ** int(rng.integers(-3, 2))
    shape = tuple(int(x) for x in rng.integers(2, 6, 3))
    mesh, lo, hi = box_grid(shape, h, rng.integers(-4, 5, 3) * h, lambda x, y, z: np.full_like(x, 0.5),
                            split=(5, 6)[k % 2])
    first = np.eye(4)
    first[:3, :3] = signed_permutation(rng)
    first[:3, 3] = rng.integers(-6, 7, 3) * h
    wlo, whi = world_box(first, lo, hi)
    axis, upper = k % 3, (k // 3) % 2
    plane = (wlo, whi)[upper][axis]
    kind = ("mirror", "shift", "mirror+turn", "shift+mirror")[k % 4]
    second = first.copy()
    reflect = np.eye(4)
    reflect[axis, axis], reflect[axis, 3] = -1.0, 2.0 * plane
    if kind.startswith("mirror"):
        second = reflect @ first
    else:
        shift = np.eye(4)
        shift[axis, 3] = (whi - wlo)[axis] * (1 if upper else -1)
        second = shift @ first
    if kind.endswith("turn") or kind.endswith("+mirror"):
        # Turned or mirrored about the box's own centre line along `axis`, which keeps the shared face.
        other = [a for a in range(3) if a != axis]
        centre = 0.5 * (np.array(world_box(second, lo, hi)[0]) + np.array(world_box(second, lo, hi)[1]))
        turn = np.eye(4)
        if kind.endswith("turn") and np.isclose((whi - wlo)[other[0]], (whi - wlo)[other[1]]):
            turn[other[0], other[0]], turn[other[0], other[1]] = 0.0, -1.0
            turn[other[1], other[1]], turn[other[1], other[0]] = 0.0, 1.0
        else:
            turn[other[0], other[0]] = -1.0
        move = np.eye(4)
        move[:3, 3] = centre
        second = move @ turn @ np.linalg.inv(move) @ second
    return mesh, lo, hi, first, second, axis, plane, kind


def row_camera(rng, axis, plane, boxes, perspective, width=WIDTH):
    """A camera whose middle row lies in the plane x_axis = plane: orthographic rays along a random
    in-plane direction, or a perspective eye in the plane looking at the boxes' centre there."""
    lo = np.minimum(boxes[0][0], boxes[1][0])
    hi = np.maximum(boxes[0][1], boxes[1][1])
    centre = 0.5 * (lo + hi)
    centre[axis] = plane
    normal = np.eye(3)[axis]
    d = np.cross(normal, rng.normal(size=3))
    d /= np.linalg.norm(d)
    size = (hi - lo).max()
    eye = centre - 3.0 * size * d
    eye[axis] = plane
    if not perspective:
        return plane_camera(eye, d, normal, 1.5 * size, width), 1
    return tetvol.Camera.perspective(eye, centre, normal, 6.0), 3  # 7:1, about the boxes' width


def expected_alpha(camera, width, height, boxes, sigma, perspective):
    o, d = camera.rays(width, height)
    total = np.zeros(o.shape[:-1])
    for blo, bhi in boxes:
        t0, t1, length = box_chord(o, d, blo, bhi)
        if perspective:  # the ray starts at the eye
            length = np.where(length > 0, np.maximum(t1 - np.maximum(t0, 0.0), 0.0), 0.0)
        total += length
    return -np.expm1(-sigma * total), d


@pytest.mark.parametrize("projection", ["orthographic", "perspective"])
@pytest.mark.parametrize("mode, tol", [("exact", 1e-5), ("preint", 2e-4)])
def test01_touching_instances_cover_their_shared_plane_once(projection, mode, tol):
    rng = np.random.default_rng(2501 + (projection == "perspective"))
    perspective = projection == "perspective"
    in_plane_hits = 0
    for k in range(36):
        mesh, lo, hi, first, second, axis, plane, kind = touching_pair(rng, k)
        boxes = [world_box(first, lo, hi), world_box(second, lo, hi)]
        sigma = SIGMA_CHORDS / (hi - lo).max()
        tf = linear_tf(0.0, 1.0, sigma, sigma, (0.9, 0.5, 0.2), (0.9, 0.5, 0.2))
        scene = tetvol.Scene()
        scene.add(mesh, tf=tf, transform=first)
        scene.add(mesh, tf=tf, transform=second)
        camera, height = row_camera(rng, axis, plane, boxes, perspective)
        result = tetvol.render(scene, camera, WIDTH, height, mode=mode, early_termination=None)
        assert result.stats["step_cap_hits"] == 0
        alpha, d = expected_alpha(camera, WIDTH, height, boxes, sigma, perspective)
        row = height // 2
        in_plane = d[row, :, axis] == 0.0
        assert in_plane.all(), "the middle row is not in the plane"
        err = np.abs(result.rgba[..., 3] - alpha).max()
        assert err < tol, (k, kind, axis, plane, result.rgba[row, :, 3], alpha[row])
        in_plane_hits += int((alpha[row] > 0.05).sum())
    assert in_plane_hits > 200


def test02_mirrored_half_model_counts_the_symmetry_plane_once():
    """A half model and its mirror image about its symmetry plane, the eye in that plane: the
    in-plane column is its neighbours' (the shared plane counted once), against one merged mesh of
    both halves."""
    rng = np.random.default_rng(7)
    mesh, lo, hi = box_grid((4, 3, 5), 0.5, (0.0, -1.0, 0.0), lambda x, y, z: 0.3 + 0.2 * x + 0.1 * z)
    tf = linear_tf(0.2, 1.5, 0.2, 1.0, (0.3, 0.6, 0.9), (0.9, 0.6, 0.3))
    mirror = np.diag([-1.0, 1.0, 1.0, 1.0])  # about x = 0, the half model's face
    scene = tetvol.Scene()
    scene.add(mesh, tf=tf)
    scene.add(mesh, tf=tf, transform=mirror)
    whole, _, _ = box_grid((7, 3, 5), 0.5, (-1.5, -1.0, 0.0), lambda x, y, z: 0.3 + 0.2 * np.abs(x) + 0.1 * z)
    for _ in range(6):
        eye = np.array([0.0, rng.uniform(-6, -4), rng.uniform(0.5, 2.0)])
        camera = tetvol.Camera.perspective(eye, [0.0, 0.0, rng.uniform(0.5, 2.0)], [1, 0, 0], 35)
        a = tetvol.render(scene, camera, 15, 15, mode="exact", early_termination=None).rgba
        b = tetvol.render(whole, camera, 15, 15, tf=tf, mode="exact", early_termination=None).rgba
        assert a[..., 3].max() > 0.2
        assert np.abs(a - b).max() < 1e-5


def test03_blunt_fin_and_its_mirror_image_equal_the_whole_model(data_dir):
    """Blunt Fin (a CFD half model, symmetric about y = 0) and its mirror image as two instances,
    eyes in the symmetry plane: the image of one merged mesh of both halves (there the plane is
    interior, walked once), the in-plane row included."""
    mesh = tetvol.load(data_dir / "bluntfinxyz.bin", q=data_dir / "bluntfinq.bin")
    points, tets = np.asarray(mesh.points), np.asarray(mesh.tets)
    density = mesh.point_data["density"]
    merged = tetvol.TetMesh(np.concatenate([points, points * [1, -1, 1]]),
                            np.concatenate([tets, tets[:, [0, 2, 1, 3]] + len(points)]),
                            {"density": np.concatenate([density, density])})
    assert merged.report.duplicate_points > 1000  # the symmetry plane's nodes, merged
    tf = tetvol.TransferFunction([(density.min(), 0.2, 0.4, 0.9, 0.0), (density.max(), 0.9, 0.5, 0.2, 0.6)])
    scene = tetvol.Scene()
    scene.add(mesh, field="density", tf=tf)
    scene.add(mesh, field="density", tf=tf, transform=np.diag([1.0, -1.0, 1.0, 1.0]))
    for eye, target in (([-25, 0, 3], [3, 0, 2]), ([30, 0, 12], [2, 0, 1]), ([3, 0, 30], [3.5, 0, 0])):
        camera = tetvol.Camera.perspective(eye, target, [0, 1, 0], 30)
        assert (camera.rays(15, 15)[1][7, :, 1] == 0).all()  # the middle row lies in the plane
        a = tetvol.render(scene, camera, 15, 15, mode="exact", early_termination=None).rgba
        b = tetvol.render(merged, camera, 15, 15, tf=tf, field="density", mode="exact", early_termination=None).rgba
        assert a[7, :, 3].max() > 0.3 and np.abs(a - b).max() < 1e-5
