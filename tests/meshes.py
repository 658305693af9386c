# SPDX-License-Identifier: GPL-3.0-or-later
"""Test meshes: grids, random Delaunay meshes, a torus, shapes with holes."""
from __future__ import annotations

import numpy as np

import tetvol
from tetvol import reference


def grid_matrix(n, lo=0.0, hi=1.0, offset=(0.0, 0.0, 0.0)):
    h = (hi - lo) / (n - 1)
    return np.array([[h, 0, 0, lo + offset[0]], [0, h, 0, lo + offset[1]], [0, 0, h, lo + offset[2]], [0, 0, 0, 1.0]])


def grid_mesh(n, f, split=6, active=None, lo=0.0, hi=1.0, offset=(0.0, 0.0, 0.0), field="value",
              own_gradients=False):
    """A grid split into tets. own_gradients: shade with Green–Gauss over this mesh rather than
    over the whole grid (what the reference computes when cells are masked out)."""
    axis = np.linspace(lo, hi, n)
    x, y, z = np.meshgrid(axis + offset[0], axis + offset[1], axis + offset[2], indexing="ij")
    mesh = tetvol.from_grid(f(x, y, z), grid_matrix(n, lo, hi, offset), split=split, active=active, field=field)
    if own_gradients:
        mesh = tetvol.TetMesh(mesh.points, mesh.tets, mesh.point_data)
    return mesh


def flat_quad_mesh(values=None):
    """A square with a pyramid above (cut along one diagonal) and below (along the other),
    glued by the flat tet of the square's four corners: a zero-volume tet inside the mesh."""
    points = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 1], [0.5, 0.5, -1]], dtype=float)
    tets = np.array([[0, 1, 2, 3], [0, 1, 2, 4], [0, 2, 3, 4], [0, 1, 3, 5], [1, 2, 3, 5]])
    values = points @ np.array([1.0, 2.0, 3.0]) if values is None else values
    return tetvol.TetMesh(points, tets, {"value": values})


def delaunay_mesh(rng, n_points=300, f=None, corners=False):
    """Delaunay tets of random points in [-1, 1]^3. With corners=True the cube's corners are added:
    four cospherical points per face then give a flat tet on some faces (a real-world degenerate)."""
    from scipy.spatial import Delaunay

    points = rng.uniform(-1, 1, (n_points, 3))
    if corners:
        cube = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
        points = np.vstack([cube, points])
    tri = Delaunay(points)
    f = f or (lambda p: np.sin(2 * p[:, 0]) + p[:, 1] * p[:, 2] + 0.5 * p[:, 2])
    return tetvol.TetMesh(points, tri.simplices, {"value": f(points)})


def torus_mesh(n_around=24, n_tube=8, n_radial=3, major=1.0, minor=0.4, f=None):
    """A solid torus from a structured (radius, angle around the tube, angle around the axis) grid,
    periodic in both angles, split conformingly into tets."""
    radii = np.linspace(0.0, minor, n_radial + 1)[1:]  # rings; the tube's centre line is its own node set
    phi = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    theta = np.linspace(0, 2 * np.pi, n_tube, endpoint=False)
    # Node (a, r, t) with r = 0 the centre line (one node per a), r >= 1 the rings.
    points = []
    index = {}
    for a, p in enumerate(phi):
        centre = np.array([major * np.cos(p), major * np.sin(p), 0.0])
        index[(a, 0, 0)] = len(points)
        points.append(centre)
        for r, rad in enumerate(radii, start=1):
            for t, th in enumerate(theta):
                radial = np.array([np.cos(p), np.sin(p), 0.0])
                index[(a, r, t)] = len(points)
                points.append(centre + rad * (np.cos(th) * radial + np.sin(th) * np.array([0, 0, 1.0])))
    points = np.array(points)

    def node(a, r, t):
        return index[(a % n_around, r, 0 if r == 0 else t % n_tube)]

    wedges, hexes = [], []
    for a in range(n_around):
        for t in range(n_tube):
            # Inner wedges: centre line and first ring.
            wedges.append([node(a, 0, 0), node(a, 1, t), node(a, 1, t + 1),
                           node(a + 1, 0, 0), node(a + 1, 1, t), node(a + 1, 1, t + 1)])
            for r in range(1, n_radial):
                hexes.append([node(a, r, t), node(a, r + 1, t), node(a, r + 1, t + 1), node(a, r, t + 1),
                              node(a + 1, r, t), node(a + 1, r + 1, t), node(a + 1, r + 1, t + 1), node(a + 1, r, t + 1)])
    from tetvol import _core

    tets = [_core.split_cells("wedge", np.array(wedges, dtype=np.int64), points)]
    if hexes:
        tets.append(_core.split_cells("hexahedron", np.array(hexes, dtype=np.int64), points))
    f = f or (lambda p: p[:, 2] + 0.5 * p[:, 0])
    return tetvol.TetMesh(points, np.concatenate(tets), {"value": f(points)})


def render_both(mesh, camera, width, height, tf=None, isosurfaces=(), field="value", mode="preint", shading=None,
                normals="smooth", **kwargs):
    """The fast render (no early termination) and the float64 reference of the same scene."""
    result = tetvol.render(mesh, camera, width, height, tf=tf, isosurfaces=isosurfaces, field=field, mode=mode,
                           early_termination=None, shading=shading, normals=normals, **kwargs)
    ref_shading = None
    if shading is not None:
        ref_shading = (shading.ambient, shading.diffuse, shading.specular, shading.shininess,
                       [(l.direction, np.asarray(l.color) * l.intensity) for l in shading.lights])
    rgba, depth = reference.render_reference(
        mesh.points, mesh.tets, mesh.point_data[field], camera.to_json(), width, height,
        tf=None if tf is None else tf.points, isosurfaces=[(i.value, i.color, i.opacity) for i in isosurfaces],
        shading=ref_shading, normals=normals)
    return result, rgba, depth
