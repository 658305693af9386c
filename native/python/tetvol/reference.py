# SPDX-License-Identifier: GPL-3.0-or-later
"""An independent float64 reference renderer: what the tests and benchmarks measure tetvol against.

It shares no code with tetvol's fast path: its own camera rays, its own
ray-tet intersection (slabs against the four face planes of every tet the
ray's pixel may see, in double precision), its own per-tet linear fields and
Green–Gauss gradients, and numerical quadrature of the emission–absorption
integral (Gauss–Legendre on pieces cut at the transfer function's control
points and at isosurface hits, subdivided until each carries an optical depth
of at most 1) instead of psi. Only the definitions are common: the transfer
function is piecewise linear in the scalar with constant ends, the emitted
radiance is colour times extinction, isosurfaces are shaded with two-sided
Blinn–Phong and a headlight unless lights are given.

Rays are moved by a tiny offset into general position: by ``jitter`` times
the mesh size along u and 1e-3 of that along w, where (u, w, d) is the
orthonormal frame of Duff et al. (2017) around the ray direction d. That is
the direction in which tetvol's symbolic perturbation moves a ray, so a ray
lying exactly on the mesh boundary is resolved to the same side by both. The
image is continuous in the ray position away from boundaries and isosurface
silhouettes, so elsewhere the offset changes pixels by O(jitter) while it
removes every tie a ray through a vertex or along an edge would create.
"""
from __future__ import annotations

import math

import numpy as np

GAUSS = {n: np.polynomial.legendre.leggauss(n) for n in (4, 8, 16, 32)}


# --- camera -------------------------------------------------------------------

def sample_pixels(size: int, stride: int) -> np.ndarray:
    """The pixel indices a strided reference samples along one axis: stride // 2, then every stride-th."""
    return np.arange(stride // 2, size, stride)


def camera_rays(camera_json: dict, width: int, height: int, stride: int = 1):
    """Origins and unit directions (n, 3) through the pixel centres of the camera JSON's image
    (row 0 on top), for every stride-th pixel in each direction (see sample_pixels)."""
    eye = np.asarray(camera_json["eye"], dtype=np.float64)
    target = np.asarray(camera_json["target"], dtype=np.float64)
    up = np.asarray(camera_json["up"], dtype=np.float64)
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    upv = np.cross(right, forward)
    aspect = width / height
    if camera_json["projection"] == "perspective":
        half_h = math.tan(math.radians(camera_json["fov_y"]) / 2)
    else:
        half_h = camera_json["height"] / 2
    half_w = half_h * aspect
    shift = camera_json.get("shift", (0.0, 0.0))
    size = 2 * max(half_w, half_h)
    cx, cy = shift[0] * size, shift[1] * size
    xs = cx - half_w + (sample_pixels(width, stride) + 0.5) * (2 * half_w) / width
    ys = cy + half_h - (sample_pixels(height, stride) + 0.5) * (2 * half_h) / height
    gx, gy = np.meshgrid(xs, ys)
    offsets = gx.reshape(-1, 1) * right + gy.reshape(-1, 1) * upv
    if camera_json["projection"] == "perspective":
        d = forward + offsets
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        o = np.broadcast_to(eye, d.shape).copy()
    else:
        o = eye + offsets
        d = np.broadcast_to(forward, o.shape).copy()
    return o, d, dict(eye=eye, forward=forward, right=right, up=upv, half_w=half_w, half_h=half_h, cx=cx, cy=cy,
                      stride=stride, columns=len(xs), rows=len(ys))


def _frame(d):
    """Unit vectors u, w with (u, w, d) right-handed orthonormal: tetvol's choice
    (kernels/ray_frame.h, make_ray_frame), made on the direction rounded to float32 as
    tetvol sees it. Where that direction is exactly orthogonal to an axis or a face
    diagonal, the frame holds the axes or that diagonal, so a ray lying in such a plane is
    shifted off it to the same side as tetvol's perturbation (that of increasing x_i for a
    plane x_i = c); elsewhere it is Duff et al.'s frame (JCGT 2017)."""
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    sign = np.where(z >= 0, 1.0, -1.0)
    a = -1.0 / (sign + z)
    b = x * y * a
    u = np.stack([1 + sign * x * x * a, sign * b, -sign * x], axis=1)
    w = np.stack([b, sign + y * y * a, -y], axis=1)
    c = d.astype(np.float32)
    zero = c == 0
    zeros = zero.sum(axis=1)
    m = np.abs(c)
    r = np.sqrt(0.5)
    # Two zeros, along axis k: u, w = e_(k+1), e_(k+2), swapped for -e_k.
    along = zeros == 2
    k = np.argmax(~zero, axis=1)
    first, second = (k + 1) % 3, (k + 2) % 3
    swap = c[np.arange(len(d)), k] < 0
    first, second = np.where(swap, second, first), np.where(swap, first, second)
    eye = np.eye(3)
    # One zero component i: w = e_i. None, |d_p| = |d_q|: w = (e_p -+ e_q) / sqrt 2.
    w_struct = np.zeros_like(w)
    one = zeros == 1
    w_struct[one] = eye[np.argmax(zero[one], axis=1)]
    diagonal = np.zeros(len(d), dtype=bool)
    for p, q in ((0, 1), (1, 2), (0, 2)):
        pick = (zeros == 0) & ~diagonal & (m[:, p] == m[:, q])
        w_struct[pick, p] = r
        w_struct[pick, q] = np.where(c[pick, p] == c[pick, q], -r, r)
        diagonal |= pick
    struct = one | diagonal
    u_struct = np.cross(w_struct[struct], d[struct])
    u[struct] = u_struct / np.linalg.norm(u_struct, axis=1, keepdims=True)
    w[struct] = w_struct[struct]
    u[along], w[along] = eye[first[along]], eye[second[along]]
    return u, w


# --- mesh quantities ----------------------------------------------------------

def tet_geometry(points, tets, values):
    """Per tet: signed 6*volume, gradient of the linear interpolant, inverse edge matrix."""
    p = points[tets]  # (M, 4, 3)
    edges = p[:, 1:, :] - p[:, :1, :]  # rows v1-v0, v2-v0, v3-v0
    det = np.linalg.det(edges)
    df = values[tets[:, 1:]] - values[tets[:, :1]]
    ok = np.abs(det) > 1e-14 * np.max(np.abs(edges), axis=(1, 2)) ** 3
    grad = np.zeros((len(tets), 3))
    inv = np.zeros((len(tets), 3, 3))
    if ok.any():
        inv[ok] = np.linalg.inv(edges[ok])  # edges @ g = df
        grad[ok] = np.einsum("mij,mj->mi", inv[ok], df[ok])
    return det, grad, inv, ok


def green_gauss(points, tets, values):
    """Volume-weighted mean of the per-tet gradients around each vertex."""
    det, grad, _, ok = tet_geometry(points, tets, values)
    vol = np.where(ok, np.abs(det), 0.0)
    acc = np.zeros((len(points), 3))
    wsum = np.zeros(len(points))
    for k in range(4):
        np.add.at(acc, tets[:, k], grad * vol[:, None])
        np.add.at(wsum, tets[:, k], vol)
    out = np.zeros_like(acc)
    nz = wsum > 0
    out[nz] = acc[nz] / wsum[nz, None]
    return out


# --- segments -----------------------------------------------------------------

def _candidate_pairs(points, tets, rays_o, rays_d, cam, camera_json, width, height):
    """(tet, ray) pairs whose pixel lies in the tet's projected bounding box (plus a margin)."""
    p = points[tets]
    m = len(tets)
    rel = p - cam["eye"]
    x = rel @ cam["right"]
    y = rel @ cam["up"]
    z = rel @ cam["forward"]
    px_size = 2 * cam["half_w"] / width
    py_size = 2 * cam["half_h"] / height
    if camera_json["projection"] == "perspective":
        front = np.all(z > 1e-9, axis=1)
        sx = np.where(front[:, None], x / np.where(z > 1e-9, z, 1), 0)
        sy = np.where(front[:, None], y / np.where(z > 1e-9, z, 1), 0)
    else:
        front = np.ones(m, dtype=bool)
        sx, sy = x, y
    # Pixel index ranges, one pixel of margin on each side.
    i0 = np.floor((sx.min(1) - (cam["cx"] - cam["half_w"])) / px_size - 0.5).astype(np.int64) - 1
    i1 = np.floor((sx.max(1) - (cam["cx"] - cam["half_w"])) / px_size - 0.5).astype(np.int64) + 2
    j0 = np.floor(((cam["cy"] + cam["half_h"]) - sy.max(1)) / py_size - 0.5).astype(np.int64) - 1
    j1 = np.floor(((cam["cy"] + cam["half_h"]) - sy.min(1)) / py_size - 0.5).astype(np.int64) + 2
    # Tets crossing the eye plane may cover any pixel.
    i0[~front], i1[~front], j0[~front], j1[~front] = 0, width, 0, height
    # Full-image pixel ranges [i0, i1) to ranges of the sampled pixels.
    stride, offset = cam["stride"], cam["stride"] // 2
    columns, rows = cam["columns"], cam["rows"]
    i0, i1 = -((offset - i0) // stride), -((offset - i1) // stride)
    j0, j1 = -((offset - j0) // stride), -((offset - j1) // stride)
    i0, i1 = np.clip(i0, 0, columns), np.clip(i1, 0, columns)
    j0, j1 = np.clip(j0, 0, rows), np.clip(j1, 0, rows)
    nx, ny = np.maximum(i1 - i0, 0), np.maximum(j1 - j0, 0)
    counts = nx * ny
    tet_idx = np.repeat(np.arange(m), counts)
    starts = np.repeat(np.cumsum(counts) - counts, counts)
    local = np.arange(counts.sum()) - starts
    nxr = np.repeat(nx, counts)
    ii = np.repeat(i0, counts) + local % np.maximum(nxr, 1)
    jj = np.repeat(j0, counts) + local // np.maximum(nxr, 1)
    return tet_idx, jj * columns + ii


def _tet_value(points, tets, values, inv, tet_ids, x):
    """The linear field of each tet at points x on its boundary, as tetvol defines it there: by
    barycentric coordinates, clamped to the values of the vertices with a non-zero coordinate. So a
    point of a face whose values are equal gets exactly that value, as in tetvol's walk
    (kernels/tet_walk.h). Coordinates below 1e-6 count as zero: a ray shifted off a face, edge or
    vertex into general position (see render_reference's jitter, 1e-9 of the mesh size) sees the
    field's values there, as tetvol's ray does, whose perturbation decides which tets it crosses but
    not the scalar it meets; the values change by at most 1e-6 of a tet's range."""
    ids = tets[tet_ids]
    lam123 = np.einsum("mj,mji->mi", x - points[ids[:, 0]], inv[tet_ids])
    lam = np.concatenate([1 - lam123.sum(1, keepdims=True), lam123], axis=1)
    lam = np.where(lam < 1e-6, 0.0, lam)
    f = values[ids]
    total = lam.sum(1)
    value = (lam * f).sum(1) / np.where(total > 0, total, 1.0)
    used = lam > 0
    lo = np.where(used, f, np.inf).min(1)
    hi = np.where(used, f, -np.inf).max(1)
    return np.where(total > 0, np.clip(value, lo, hi), f[:, 0])


def segments(points, tets, values, rays_o, rays_d, camera_json, width, height, chunk=200_000, stride=1):
    """All (ray, t0, t1, f0, f1, tet) with t1 > t0 where a ray crosses a tet's interior, clipped to [near, far]."""
    near = float(camera_json.get("near", 0.0))
    far = float(camera_json.get("far", np.inf))
    det, grad, inv, ok = tet_geometry(points, tets, values)
    _, _, cam = camera_rays(camera_json, width, height, stride)
    keep = np.nonzero(ok)[0]
    out = []
    for start in range(0, len(keep), chunk):
        sel = keep[start:start + chunk]
        t_idx, r_idx = _candidate_pairs(points, tets[sel], rays_o, rays_d, cam, camera_json, width, height)
        if len(t_idx) == 0:
            continue
        tet_ids = sel[t_idx]
        p = points[tets[tet_ids]]  # (P, 4, 3)
        o = rays_o[r_idx]
        d = rays_d[r_idx]
        t_in = np.full(len(tet_ids), -np.inf)
        t_out = np.full(len(tet_ids), np.inf)
        valid = np.ones(len(tet_ids), dtype=bool)
        for k in range(4):
            others = [i for i in range(4) if i != k]
            a, b, c = p[:, others[0]], p[:, others[1]], p[:, others[2]]
            n = np.cross(b - a, c - a)
            # Orient n away from the opposite vertex.
            flip = np.einsum("ij,ij->i", n, p[:, k] - a) > 0
            n[flip] *= -1
            nd = np.einsum("ij,ij->i", n, d)
            num = -np.einsum("ij,ij->i", n, o - a)  # inside when n.(o + t d - a) <= 0  <=>  t nd <= num
            with np.errstate(divide="ignore", invalid="ignore"):
                t = num / nd
            entering = nd < 0
            exiting = nd > 0
            t_in = np.where(entering, np.maximum(t_in, t), t_in)
            t_out = np.where(exiting, np.minimum(t_out, t), t_out)
            valid &= ~((nd == 0) & (num < 0))
        finite = np.isfinite(t_in) & np.isfinite(t_out)
        t_in = np.maximum(t_in, near)
        t_out = np.minimum(t_out, far)
        hit = valid & finite & (t_out > t_in)
        if not hit.any():
            continue
        tet_ids, r_idx, t_in, t_out = tet_ids[hit], r_idx[hit], t_in[hit], t_out[hit]
        o, d = rays_o[r_idx], rays_d[r_idx]
        fa = _tet_value(points, tets, values, inv, tet_ids, o + t_in[:, None] * d)
        fb = _tet_value(points, tets, values, inv, tet_ids, o + t_out[:, None] * d)
        out.append(np.stack([r_idx.astype(np.float64), t_in, t_out, fa, fb, tet_ids.astype(np.float64)], axis=1))
    if not out:
        return np.zeros((0, 6))
    seg = np.concatenate(out)
    order = np.lexsort((seg[:, 1], seg[:, 0]))
    return seg[order]


# --- integration --------------------------------------------------------------

def _tf_eval(tf_points, s, below=False):
    """The transfer function at s; at a jump, the value after it, or with below=True the limit
    from below (the value before it)."""
    v = tf_points[:, 0]
    if below:
        return np.stack([np.interp(-s, -v[::-1], tf_points[::-1, c]) for c in range(1, 5)], axis=-1)
    return np.stack([np.interp(s, v, tf_points[:, c]) for c in range(1, 5)], axis=-1)


def _shade(color, n, view, shading):
    ambient, diffuse, specular, shininess, lights = shading
    flip = np.einsum("ij,ij->i", n, view) < 0
    n = np.where(flip[:, None], -n, n)
    if not lights:
        nl = np.einsum("ij,ij->i", n, view)
        diff = np.repeat(nl[:, None], 3, axis=1)
        spec = np.repeat((np.maximum(nl, 0) ** shininess)[:, None], 3, axis=1)
    else:
        diff = np.zeros_like(color)
        spec = np.zeros_like(color)
        for direction, light_color in lights:
            to_light = -np.asarray(direction, dtype=np.float64)
            to_light /= np.linalg.norm(to_light)
            nl = n @ to_light
            lit = nl > 0
            diff += np.where(lit[:, None], nl[:, None] * light_color, 0)
            h = view + to_light
            h /= np.maximum(np.linalg.norm(h, axis=1, keepdims=True), 1e-300)
            nh = np.maximum(np.einsum("ij,ij->i", n, h), 0)
            spec += np.where(lit[:, None], (nh ** shininess)[:, None] * light_color, 0)
    return color * (ambient + diffuse * diff) + specular * spec


def render_reference(points, tets, values, camera_json, width, height, tf=None, isosurfaces=(), shading=None,
                     normals="smooth", order=16, jitter=1e-9, stride=1, emission=None):
    """Premultiplied RGBA (H, W, 4) and depth (H, W) in float64; with stride > 1 only every
    stride-th pixel in each direction (starting at stride // 2, see sample_pixels), which
    estimates an image error at a fraction of the cost.

    tf: (K, 5) array of (value, r, g, b, extinction) or None. isosurfaces:
    [(value, (r, g, b), opacity)]. shading: (ambient, diffuse, specular,
    shininess, [(direction, color * intensity), ...]). emission: None, or
    (point values g, (J, 4) points (value, r, g, b)): radiance per unit length
    E(g), piecewise linear in a second point field g of the mesh and clamped
    at the ends, added to the transfer function's colour times extinction (the
    extinction stays the transfer function's, zero without one).
    """
    points = np.asarray(points, dtype=np.float64)
    tets = np.asarray(tets, dtype=np.int64)
    values = np.asarray(values, dtype=np.float64)
    shading = shading or (0.2, 0.7, 0.3, 32.0, [])
    o, d, cam = camera_rays(camera_json, width, height, stride)
    full_width, full_height = width, height
    width, height = cam["columns"], cam["rows"]  # the sampled image from here on
    if jitter:
        scale = np.linalg.norm(points.max(0) - points.min(0))
        u, w = _frame(d)
        o = o + (jitter * scale) * u + (1e-3 * jitter * scale) * w
    n_rays = width * height
    seg = segments(points, tets, values, o, d, camera_json, full_width, full_height, stride=stride)
    rgb = np.zeros((n_rays, 3))
    trans = np.ones(n_rays)
    depth = np.full(n_rays, np.inf)
    if len(seg) == 0:
        return _image(rgb, trans, depth, width, height)
    ray, t0, t1, f0, f1, tet = seg.T
    ray = ray.astype(np.int64)
    tet = tet.astype(np.int64)
    tf = None if tf is None else np.asarray(tf, dtype=np.float64)
    if emission is not None:
        g_values = np.asarray(emission[0], dtype=np.float64)
        e_points = np.asarray(emission[1], dtype=np.float64)
        e_tf = np.column_stack([e_points[:, :4], np.zeros(len(e_points))])   # (value, r, g, b, 0): _tf_eval's shape
        _, _, inv_g, _ = tet_geometry(points, tets, g_values)
        g0 = _tet_value(points, tets, g_values, inv_g, tet, o[ray] + t0[:, None] * d[ray])
        g1 = _tet_value(points, tets, g_values, inv_g, tet, o[ray] + t1[:, None] * d[ray])
        if tf is None:   # emission alone: no extinction, one piece per control value of E
            tf = np.array([[0.0, 0.0, 0.0, 0.0, 0.0]])
    else:
        g0 = g1 = np.zeros(len(seg))
    isos = sorted(isosurfaces, key=lambda iso: iso[0])

    # Breakpoints inside each segment, as fractions s in (0, 1), with the
    # scalar there (exactly the value met): TF control values and isovalues
    # crossed by the scalar. A crossing is c in (min, max] of the segment's
    # scalars, tetvol's rule (the isosurface bounds {f >= c}).
    df = f1 - f0
    dg = g1 - g0
    with np.errstate(divide="ignore", invalid="ignore"):
        cuts, cut_values, cut_g = [], [], []
        if tf is not None:
            for v in np.unique(tf[:, 0]):
                s = (v - f0) / df
                cuts.append(np.where((df != 0) & (s > 0) & (s < 1), s, np.nan))
                cut_values.append(np.full(len(seg), v))
                cut_g.append(g0 + s * dg)
        if emission is not None:
            # The emission field's control values: g is linear on the segment, so each is one fraction.
            for v in np.unique(e_tf[:, 0]):
                s = (v - g0) / dg
                cuts.append(np.where((dg != 0) & (s > 0) & (s < 1), s, np.nan))
                cut_values.append(f0 + s * df)
                cut_g.append(np.full(len(seg), v))
        hits = []
        for index, (value, _, _) in enumerate(isos):
            s = (value - f0) / df
            crossing = (df != 0) & (((f0 < value) & (value <= f1)) | ((f1 < value) & (value <= f0)))
            hits.append(np.where(crossing, np.clip(s, 0, 1), np.nan))
            cuts.append(hits[-1])
            cut_values.append(np.full(len(seg), value))
            cut_g.append(g0 + hits[-1] * dg)
    cut = np.stack([np.zeros(len(seg))] + cuts + [np.ones(len(seg))], axis=1)
    cut_value = np.stack([f0] + cut_values + [f1], axis=1)
    cut_gv = np.stack([g0] + cut_g + [g1], axis=1)
    by_s = np.argsort(cut, axis=1, kind="stable")  # NaN (no cut) last
    cut, cut_value = np.take_along_axis(cut, by_s, 1), np.take_along_axis(cut_value, by_s, 1)
    cut_gv = np.take_along_axis(cut_gv, by_s, 1)
    # Events: volume pieces between consecutive cuts, and surface hits at cuts.
    lo = cut[:, :-1]
    hi = cut[:, 1:]
    finite = np.isfinite(hi) & np.isfinite(lo) & (hi > lo)
    seg_idx = np.repeat(np.arange(len(seg)), finite.sum(1))
    s_lo = lo[finite]
    s_hi = hi[finite]
    f_lo = cut_value[:, :-1][finite]
    f_hi = cut_value[:, 1:][finite]
    g_lo = cut_gv[:, :-1][finite]
    g_hi = cut_gv[:, 1:][finite]
    events_t = []
    events_ray = []
    events_rgb = []
    events_log_t = []
    if tf is not None and len(seg_idx):
        length = (t1 - t0)[seg_idx] * (s_hi - s_lo)
        # Each end of a piece takes the transfer function's limit from inside the piece:
        # at a jump, the value before it where the scalar rises to it or falls from it;
        # a constant piece takes the value at its scalar (after a jump, np.interp's and
        # tetvol's convention).
        ca = np.where((f_hi < f_lo)[:, None], _tf_eval(tf, f_lo, below=True), _tf_eval(tf, f_lo))
        cb = np.where((f_hi > f_lo)[:, None], _tf_eval(tf, f_hi, below=True), _tf_eval(tf, f_hi))
        if emission is not None:   # the emission's ends, by the same one-sided rule on g
            ea = np.where((g_hi < g_lo)[:, None], _tf_eval(e_tf, g_lo, below=True), _tf_eval(e_tf, g_lo))[:, :3]
            eb = np.where((g_hi > g_lo)[:, None], _tf_eval(e_tf, g_hi, below=True), _tf_eval(e_tf, g_hi))[:, :3]
        else:
            ea = eb = np.zeros((len(length), 3))
        # Subdivide each piece until its optical depth is at most 1.
        depth_piece = 0.5 * (ca[:, 3] + cb[:, 3]) * length
        parts = np.maximum(1, np.ceil(depth_piece)).astype(np.int64)
        rep = np.repeat(np.arange(len(length)), parts)
        k = np.arange(parts.sum()) - np.repeat(np.cumsum(parts) - parts, parts)
        u0 = k / parts[rep]
        u1 = (k + 1) / parts[rep]
        c0 = ca[rep] + (cb[rep] - ca[rep]) * u0[:, None]
        c1 = ca[rep] + (cb[rep] - ca[rep]) * u1[:, None]
        e0 = ea[rep] + (eb[rep] - ea[rep]) * u0[:, None]
        e1 = ea[rep] + (eb[rep] - ea[rep]) * u1[:, None]
        dl = length[rep] * (u1 - u0)
        nodes, weights = GAUSS[order]
        x = 0.5 * (nodes + 1)  # on [0, 1]
        w = 0.5 * weights
        tau0, tau1 = c0[:, 3], c1[:, 3]
        # Optical depth from the piece start: dl * (tau0 x + (tau1 - tau0) x^2 / 2).
        q = dl[:, None] * (tau0[:, None] * x + 0.5 * (tau1 - tau0)[:, None] * x * x)
        tau_x = tau0[:, None] + (tau1 - tau0)[:, None] * x
        emit = np.zeros((len(dl), 3))
        for ch in range(3):
            col = c0[:, ch, None] + (c1[:, ch] - c0[:, ch])[:, None] * x
            extra = e0[:, ch, None] + (e1[:, ch] - e0[:, ch])[:, None] * x
            emit[:, ch] = dl * np.sum(w * (col * tau_x + extra) * np.exp(-q), axis=1)
        # Keyed by the piece's middle, so a surface at a piece boundary sorts between its neighbours.
        u_mid = 0.5 * (u0 + u1)
        events_t.append(t0[seg_idx][rep] + (t1 - t0)[seg_idx][rep] * (s_lo[rep] + (s_hi - s_lo)[rep] * u_mid))
        events_ray.append(ray[seg_idx][rep])
        events_rgb.append(emit)
        events_log_t.append(-0.5 * dl * (tau0 + tau1))
    if isos:
        scale_t = np.linalg.norm(points.max(0) - points.min(0))
        gg = green_gauss(points, tets, values) if normals == "smooth" else None
        _, grad, inv, _ = tet_geometry(points, tets, values)
        for index, (value, color, opacity) in enumerate(isos):
            s = hits[index]
            has = np.isfinite(s)
            if not has.any():
                continue
            sh = s[has]
            th = t0[has] + sh * (t1 - t0)[has]
            r = ray[has]
            tt = tet[has]
            # A ray that touches the surface at one point (rising to the isovalue at a face, edge
            # or vertex and falling from it in the next tet) meets it once there, as in tetvol;
            # "one point" within 2^-20 of the mesh size, as there (the shift into general position
            # makes it a passage of about 1e-8 through a tet, tetvol's depths are float).
            by_t = np.lexsort((th, r))
            th, r, tt, sh = th[by_t], r[by_t], tt[by_t], sh[by_t]
            again = np.r_[False, (r[1:] == r[:-1]) & (th[1:] - th[:-1] <= 2.0**-20 * scale_t)]
            th, r, tt, sh = th[~again], r[~again], tt[~again], sh[~again]
            x = o[r] + th[:, None] * d[r]
            if gg is not None:
                # x - v0 = sum_j lam_j (v_j - v0) = edges^T lam, so lam = (x - v0) @ inv(edges).
                lam123 = np.einsum("mj,mji->mi", x - points[tets[tt, 0]], inv[tt])
                lam = np.concatenate([1 - lam123.sum(1, keepdims=True), lam123], axis=1)
                n = np.einsum("mk,mkj->mj", lam, gg[tets[tt]])
                weak = np.linalg.norm(n, axis=1) <= 1e-15
                n[weak] = grad[tt][weak]
            else:
                n = grad[tt].copy()
            norm = np.linalg.norm(n, axis=1, keepdims=True)
            n = np.where(norm > 0, n / np.where(norm > 0, norm, 1), -d[r])
            shaded = _shade(np.broadcast_to(np.asarray(color, dtype=np.float64), (len(th), 3)), n, -d[r], shading)
            events_t.append(th)
            events_ray.append(r)
            events_rgb.append(shaded * opacity)
            events_log_t.append(np.full(len(th), math.log(max(1 - opacity, 1e-300))))
            # Depth: first isosurface hit along the ray.
            np.minimum.at(depth, r, th)
    if not events_t:
        return _image(rgb, trans, depth, width, height)
    et = np.concatenate(events_t)
    er = np.concatenate(events_ray)
    ergb = np.concatenate(events_rgb)
    elog = np.concatenate(events_log_t)
    order_idx = np.lexsort((et, er))
    et, er, ergb, elog = et[order_idx], er[order_idx], ergb[order_idx], elog[order_idx]
    csum = np.cumsum(elog)
    first = np.r_[True, er[1:] != er[:-1]]
    group_start = np.maximum.accumulate(np.where(first, np.arange(len(er)), 0))
    before = np.where(first, 0.0, csum - elog - (csum[group_start] - elog[group_start]))
    transmit_before = np.exp(before)
    np.add.at(rgb, er, ergb * transmit_before[:, None])
    total_log = np.zeros(n_rays)
    np.add.at(total_log, er, elog)
    trans = np.exp(total_log)
    return _image(rgb, trans, depth, width, height)


def _image(rgb, trans, depth, width, height):
    rgba = np.concatenate([rgb, (1 - trans)[:, None]], axis=1).reshape(height, width, 4)
    return rgba, depth.reshape(height, width)


# --- scenes of several volumes -------------------------------------------------

def render_reference_scene(volumes, camera_json, width, height, shading=None, normals="smooth", order=16,
                           jitter=1e-9, stride=1):
    """Premultiplied RGBA (H, W, 4) and depth (H, W) in float64 of several volumes, which may
    overlap: ``volumes`` is a list of dicts with ``points`` (world coordinates), ``tets``,
    ``values``, ``tf`` ((K, 5) or None) and ``isosurfaces`` ([(value, (r, g, b), opacity)]).

    Where volumes overlap they are overlapping media: along each ray the union of every volume's
    segment ends, transfer-function cuts and isosurface hits splits the ray into intervals on which
    every medium's colour and extinction are linear; on each, the summed extinction and the summed
    emission (colour times extinction per medium) are integrated by Gauss–Legendre on pieces of
    optical depth at most 1/2, and isosurfaces are composited at their depths. A ray at a time, so
    for small images (tests).
    """
    shading = shading or (0.2, 0.7, 0.3, 32.0, [])
    o, d, cam = camera_rays(camera_json, width, height, stride)
    full_width, full_height = width, height
    width, height = cam["columns"], cam["rows"]
    all_points = np.concatenate([np.asarray(v["points"], dtype=np.float64) for v in volumes])
    if jitter:
        scale = np.linalg.norm(all_points.max(0) - all_points.min(0))
        u, w = _frame(d)
        o = o + (jitter * scale) * u + (1e-3 * jitter * scale) * w
    n_rays = width * height
    nodes, weights = GAUSS[order]
    x_nodes, w_nodes = 0.5 * (nodes + 1), 0.5 * weights

    # Per volume: its segments by ray, its field data for normals.
    per_volume = []
    for v in volumes:
        points = np.asarray(v["points"], dtype=np.float64)
        tets = np.asarray(v["tets"], dtype=np.int64)
        values = np.asarray(v["values"], dtype=np.float64)
        seg = segments(points, tets, values, o, d, camera_json, full_width, full_height, stride=stride)
        tf = None if v.get("tf") is None else np.asarray(v["tf"], dtype=np.float64)
        isos = sorted(v.get("isosurfaces", ()), key=lambda iso: iso[0])
        normals_data = None
        if isos:
            _, grad, inv, _ = tet_geometry(points, tets, values)
            gg = green_gauss(points, tets, values) if normals == "smooth" else None
            normals_data = (points, tets, grad, inv, gg)
        starts = np.searchsorted(seg[:, 0], np.arange(n_rays + 1)) if len(seg) else np.zeros(n_rays + 1, int)
        per_volume.append((seg, starts, tf, isos, normals_data))

    rgb = np.zeros((n_rays, 3))
    trans = np.ones(n_rays)
    depth = np.full(n_rays, np.inf)
    for r in range(n_rays):
        pieces = []   # per volume: (t0, t1, f0, f1, tet) rows of this ray
        cuts = []
        surfaces = []  # (t, volume, tet, isosurface)
        for k, (seg, starts, tf, isos, _) in enumerate(per_volume):
            rows = seg[starts[r]:starts[r + 1]]
            pieces.append(rows)
            for t0, t1, f0, f1, tet in rows[:, 1:]:
                cuts += [t0, t1]
                df = f1 - f0
                if df == 0:
                    continue
                if tf is not None:
                    s = (np.unique(tf[:, 0]) - f0) / df
                    cuts += list(t0 + s[(s > 0) & (s < 1)] * (t1 - t0))
                for index, (value, _, _) in enumerate(isos):
                    if (f0 < value <= f1) or (f1 < value <= f0):
                        t_hit = t0 + min(max((value - f0) / df, 0.0), 1.0) * (t1 - t0)
                        cuts.append(t_hit)
                        surfaces.append((t_hit, k, int(tet), index))
        if not cuts:
            continue
        bounds = np.unique(np.array(cuts))
        surfaces.sort()
        colour = np.zeros(3)
        log_t = 0.0
        next_surface = 0
        for a, b in zip(bounds[:-1], bounds[1:]):
            # Surfaces at or before this interval's start come first.
            while next_surface < len(surfaces) and surfaces[next_surface][0] <= a:
                colour, log_t = _reference_surface(surfaces[next_surface], per_volume, o[r], d[r], shading,
                                                   colour, log_t, depth, r)
                next_surface += 1
            mid = 0.5 * (a + b)
            media = []
            for k, rows in enumerate(pieces):
                tf = per_volume[k][2]
                if tf is None or len(rows) == 0:
                    continue
                inside = np.nonzero((rows[:, 1] <= mid) & (mid <= rows[:, 2]))[0]
                for i in inside:
                    t0, t1, f0, f1 = rows[i, 1:5]
                    fa = f0 + (a - t0) / (t1 - t0) * (f1 - f0)
                    fb = f0 + (b - t0) / (t1 - t0) * (f1 - f0)
                    media.append((_tf_eval(tf, np.array(fa)), _tf_eval(tf, np.array(fb))))
            if not media:
                continue
            length = b - a
            front = np.array([m[0] for m in media])
            back = np.array([m[1] for m in media])
            depth_piece = 0.5 * length * (front[:, 3].sum() + back[:, 3].sum())
            parts = max(1, int(math.ceil(2 * depth_piece)))
            for p in range(parts):
                u0, u1 = p / parts, (p + 1) / parts
                x = u0 + (u1 - u0) * x_nodes  # node positions on [0, 1] of the interval
                c = front[None, :, :] + (back - front)[None, :, :] * x[:, None, None]  # (nodes, media, 4)
                tau = c[:, :, 3]
                emission = np.einsum("nm,nmc->nc", tau, c[:, :, :3])
                # Optical depth from the piece start u0 to each node.
                tau0, tau1 = front[:, 3].sum(), back[:, 3].sum()
                rate_u0 = tau0 + (tau1 - tau0) * u0
                q = length * ((x - u0) * rate_u0 + 0.5 * (tau1 - tau0) * (x - u0) ** 2)
                dl = length * (u1 - u0)
                colour = colour + math.exp(log_t) * dl * np.einsum("n,n,nc->c", w_nodes, np.exp(-q), emission)
                log_t -= dl * 0.5 * ((tau0 + (tau1 - tau0) * u0) + (tau0 + (tau1 - tau0) * u1))
        while next_surface < len(surfaces):
            colour, log_t = _reference_surface(surfaces[next_surface], per_volume, o[r], d[r], shading, colour,
                                               log_t, depth, r)
            next_surface += 1
        rgb[r] = colour
        trans[r] = math.exp(log_t)
    return _image(rgb, trans, depth, width, height)


def _reference_surface(surface, per_volume, origin, direction, shading, colour, log_t, depth, ray):
    """Composites one isosurface hit (t, volume, tet, index) of render_reference_scene."""
    t_hit, k, tet, index = surface
    _, _, _, isos, (points, tets, grad, inv, gg) = per_volume[k]
    value, iso_colour, opacity = isos[index]
    x = origin + t_hit * direction
    if gg is not None:
        lam123 = (x - points[tets[tet, 0]]) @ inv[tet]
        lam = np.concatenate([[1 - lam123.sum()], lam123])
        n = lam @ gg[tets[tet]]
        if np.linalg.norm(n) <= 1e-15:
            n = grad[tet].copy()
    else:
        n = grad[tet].copy()
    norm = np.linalg.norm(n)
    n = n / norm if norm > 0 else -direction
    shaded = _shade(np.asarray(iso_colour, dtype=np.float64)[None, :], n[None, :], -direction[None, :], shading)[0]
    colour = colour + math.exp(log_t) * opacity * shaded
    log_t += math.log(max(1 - opacity, 1e-300))
    depth[ray] = min(depth[ray], t_hit)
    return colour, log_t


# --- the trilinear interpolant of a grid ----------------------------------------------------------

def _integration_matrix(order: int):
    """Gauss–Legendre nodes x and weights w on [0, 1], and S with (S @ g)[i] = the integral of the
    degree order-1 interpolant of g at the nodes from 0 to x[i] (spectral integration)."""
    nodes, weights = np.polynomial.legendre.leggauss(order)
    x, w = 0.5 * (nodes + 1), 0.5 * weights
    # Lagrange basis in the Legendre basis on [-1, 1]: V c = I, then integrate each column.
    vander = np.polynomial.legendre.legvander(nodes, order - 1)
    coefficients = np.linalg.solve(vander, np.eye(order))          # column j: basis polynomial j
    integrated = np.polynomial.legendre.legint(coefficients, lbnd=-1.0, axis=0)
    s = 0.5 * np.polynomial.legendre.legval(nodes, integrated).T   # rows: nodes; the 1/2 maps [-1, 1] to [0, 1]
    return x, w, s


# The split templates of tetvol.from_grid (native/src/mesh/grid_to_tets.cpp: kKuhn, kFiveEven,
# kFiveOdd), corners numbered c = 4 di + 2 dj + dk. The 5-split takes the odd templates in the cells
# with (i + j + k) odd.
_KUHN = ((0, 4, 6, 7), (0, 4, 5, 7), (0, 2, 6, 7), (0, 2, 3, 7), (0, 1, 5, 7), (0, 1, 3, 7))
_FIVE_EVEN = ((0, 6, 5, 3), (4, 0, 6, 5), (2, 0, 6, 3), (1, 0, 5, 3), (7, 6, 5, 3))
_FIVE_ODD = ((4, 2, 1, 7), (0, 4, 2, 1), (6, 4, 2, 7), (5, 4, 1, 7), (3, 2, 1, 7))
_CORNER_OFFSETS = np.array([((c >> 2) & 1, (c >> 1) & 1, c & 1) for c in range(8)], dtype=np.int64)


def _split_templates(split: int):
    """Per cell parity (0 even, 1 odd): the split's tets as corner numbers (T, 4), the inverses of
    their edge matrices in index space (T, 3, 3; rows of the edge matrix v_k - v_0) and their index
    volumes (T,)."""
    if split == 6:
        sets = (_KUHN, _KUHN)
    elif split == 5:
        sets = (_FIVE_EVEN, _FIVE_ODD)
    else:
        raise ValueError(f"split: expected 5 or 6 (tetvol.from_grid's splits), got {split!r}")
    out = []
    for templates in sets:
        tets = np.array(templates, dtype=np.int64)
        corners = _CORNER_OFFSETS[tets].astype(np.float64)   # (T, 4, 3)
        edges = corners[:, 1:] - corners[:, :1]
        out.append((tets, np.linalg.inv(edges), np.abs(np.linalg.det(edges)) / 6))
    return out


def grid_green_gauss(values, index_to_world, split: int = 6) -> np.ndarray:
    """Green–Gauss gradients (nx, ny, nz, 3), in world units, at the nodes of a grid split into
    tets as ``tetvol.from_grid(values, index_to_world, split=split)`` splits every cell: at each
    node the volume-weighted mean of the gradients of the split's tets around it (what
    ``green_gauss`` gives over those tets, computed on the grid)."""
    values = np.asarray(values, dtype=np.float64)
    inverse = np.linalg.inv(np.asarray(index_to_world, dtype=np.float64))[:3, :3]
    nx, ny, nz = values.shape
    box = (slice(0, nx - 1), slice(0, ny - 1), slice(0, nz - 1))

    def at(c):   # the cells' corner c, as a view of the node array
        di, dj, dk = _CORNER_OFFSETS[c]
        return (slice(di, di + nx - 1), slice(dj, dj + ny - 1), slice(dk, dk + nz - 1))

    acc = np.zeros(values.shape + (3,))
    weight_sum = np.zeros(values.shape)
    templates = _split_templates(split)
    if split == 5:
        i, j, k = np.ogrid[box]
        odd = ((i + j + k) & 1).astype(np.float64)
        masks = (1.0 - odd, odd)
    else:
        masks = (np.ones((nx - 1, ny - 1, nz - 1)),)
    for (tets, inv, volume), mask in zip(templates, masks):
        for q in range(len(tets)):
            df = np.stack([values[at(tets[q, m])] - values[at(tets[q, 0])] for m in (1, 2, 3)], axis=-1)
            weight = volume[q] * mask
            weighted = (df @ inv[q].T) * weight[..., None]   # edges @ g = df
            for c in tets[q]:
                acc[at(c)] += weighted
                weight_sum[at(c)] += weight
    return (acc / weight_sum[..., None]) @ inverse


def _lerp(a, b, t):
    """a + t (b - a), exactly a at t = 0, exactly b at t = 1 and exactly a where a == b."""
    return np.where(t <= 0.5, a + t * (b - a), b - (1.0 - t) * (b - a))


def _trilinear_at(corners, local):
    """The trilinear interpolant of a cell's corner values (8 arrays, corner c = 4 di + 2 dj + dk) at
    local coordinates (n, 3) in [0, 1], by nested interpolation along x, then y, then z: exactly
    the common value on a face, edge or corner whose nodes share it (and in a cell whose corners do),
    and on a shared face the same bits from either cell."""
    u, v, w = local[:, 0], local[:, 1], local[:, 2]
    x = [_lerp(corners[c], corners[4 + c], u) for c in range(4)]          # (dj, dk) = 00, 01, 10, 11
    y = [_lerp(x[0], x[2], v), _lerp(x[1], x[3], v)]                      # dk = 0, 1
    return _lerp(y[0], y[1], w)


def _snap(local, eps=1e-10):
    """Local coordinates of a point on a cell's face: within eps of 0 or 1 made exactly 0 or 1."""
    local = np.clip(local, 0.0, 1.0)
    return np.where(local < eps, 0.0, np.where(local > 1.0 - eps, 1.0, local))


def _horner(coefficients, s):
    """The cubics a0 + a1 s + a2 s^2 + a3 s^3 with coefficients (n, 4) at s (n,) or (n, k)."""
    a = coefficients if s.ndim == 1 else coefficients[:, None, :]
    return ((a[..., 3] * s + a[..., 2]) * s + a[..., 1]) * s + a[..., 0]


def _critical_points(coefficients):
    """The roots (n, 2) in (0, 1) of each cubic's derivative where it changes sign there (NaN where
    none): the points that cut the cubic into monotone pieces. Stable quadratic formula, then two
    Newton steps."""
    big_a, big_b, big_c = 3 * coefficients[:, 3], 2 * coefficients[:, 2], coefficients[:, 1]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        disc = big_b * big_b - 4 * big_a * big_c
        root = np.sqrt(np.maximum(disc, 0.0))
        q = -0.5 * (big_b + np.where(big_b >= 0, root, -root))
        # disc == 0 is a double root: the derivative keeps its sign, the cubic is monotone through it.
        r1 = np.where((disc > 0) & (big_a != 0), q / big_a, np.nan)
        r2 = np.where((disc > 0) & (q != 0), big_c / q, np.nan)
        roots = np.stack([r1, r2], axis=1)
        for _ in range(2):
            slope = big_c[:, None] + roots * (big_b[:, None] + roots * big_a[:, None])
            curvature = big_b[:, None] + 2 * big_a[:, None] * roots
            better = roots - slope / curvature
            roots = np.where(np.isfinite(better) & (better > 0) & (better < 1), better, roots)
    return np.where((roots > 0) & (roots < 1), roots, np.nan)


class _Cubics:
    """A field's cubics along the ray's segments in cells (s in [0, 1] across each segment), with
    its values at the segments' ends (shared: a segment's end value is the next segment's start
    value, bit for bit, so a value met at a cell face counts once) and its monotone pieces."""

    def __init__(self, grid, cell, q0, q1, step, ray):
        corners = [grid[cell[:, 0] + di, cell[:, 1] + dj, cell[:, 2] + dk] for di, dj, dk in _CORNER_OFFSETS]
        f000, f001, f010, f011, f100, f101, f110, f111 = corners
        c1, c2, c3 = f100 - f000, f010 - f000, f001 - f000
        c4 = f110 - f100 - f010 + f000                  # uv
        c5 = f101 - f100 - f001 + f000                  # uw
        c6 = f011 - f010 - f001 + f000                  # vw
        c7 = f111 - f110 - f101 - f011 + f100 + f010 + f001 - f000
        u0, v0, w0 = q0[:, 0], q0[:, 1], q0[:, 2]
        eu, ev, ew = step[:, 0], step[:, 1], step[:, 2]
        a1 = (c1 * eu + c2 * ev + c3 * ew + c4 * (u0 * ev + eu * v0) + c5 * (u0 * ew + eu * w0)
              + c6 * (v0 * ew + ev * w0) + c7 * (eu * v0 * w0 + u0 * ev * w0 + u0 * v0 * ew))
        a2 = c4 * eu * ev + c5 * eu * ew + c6 * ev * ew + c7 * (eu * ev * w0 + eu * v0 * ew + u0 * ev * ew)
        a3 = c7 * eu * ev * ew
        start = _trilinear_at(corners, _snap(q0))
        end = _trilinear_at(corners, _snap(q1))
        same_ray = ray[1:] == ray[:-1]
        end[:-1] = np.where(same_ray, start[1:], end[:-1])
        self.corners = corners
        self.coefficients = np.stack([start, a1, a2, a3], axis=1)
        # Monotone pieces: breakpoints (n, 4) sorted, NaN last, and the field there.
        crit = _critical_points(self.coefficients)
        s = np.concatenate([np.zeros((len(start), 1)), crit, np.ones((len(start), 1))], axis=1)
        f = np.concatenate([start[:, None], _horner(self.coefficients, np.nan_to_num(crit)), end[:, None]], axis=1)
        by = np.argsort(s, axis=1)
        self.s = np.take_along_axis(s, by, 1)
        self.f = np.take_along_axis(f, by, 1)
        self.valid = np.isfinite(self.s[:, 1:]) & (self.s[:, 1:] > self.s[:, :-1])

    def crossings(self, value):
        """Where the field passes between < value and >= value, on each monotone piece (the rule of
        crosses_isovalue, kernels/render_ray.h): (segment, fraction s) found by bisection to float64,
        s the first point of {f >= value} on a rising piece, the last on a falling one."""
        g = self.f - value
        low, high = g[:, :-1], g[:, 1:]
        up = self.valid & (low < 0) & (high >= 0)
        down = self.valid & (high < 0) & (low >= 0)
        seg, k = np.nonzero(up | down)
        if not len(seg):
            return seg, np.zeros(0)
        lo, hi, rising = self.s[seg, k], self.s[seg, k + 1], up[seg, k]
        coefficients = self.coefficients[seg]
        for _ in range(60):
            m = 0.5 * (lo + hi)
            at_or_above = _horner(coefficients, m) >= value
            to_hi = at_or_above == rising     # the boundary point lies in [lo, m]
            lo, hi = np.where(to_hi, lo, m), np.where(to_hi, m, hi)
        return seg, np.where(rising, hi, lo)

    def gradient(self, seg, local):
        """The trilinear interpolant's gradient in index space at local coordinates (n, 3) of the
        segments' cells."""
        c = [x[seg] for x in self.corners]
        u, v, w = local[:, 0], local[:, 1], local[:, 2]
        du = ((1 - v) * (1 - w) * (c[4] - c[0]) + (1 - v) * w * (c[5] - c[1]) + v * (1 - w) * (c[6] - c[2])
              + v * w * (c[7] - c[3]))
        dv = ((1 - u) * (1 - w) * (c[2] - c[0]) + (1 - u) * w * (c[3] - c[1]) + u * (1 - w) * (c[6] - c[4])
              + u * w * (c[7] - c[5]))
        dw = ((1 - u) * (1 - v) * (c[1] - c[0]) + (1 - u) * v * (c[3] - c[2]) + u * (1 - v) * (c[5] - c[4])
              + u * v * (c[7] - c[6]))
        return np.stack([du, dv, dw], axis=1)


def _isosurface_rows(isosurfaces):
    rows = []
    for iso in isosurfaces:
        if hasattr(iso, "value"):   # tetvol.Isosurface
            iso = (iso.value, iso.color, iso.opacity)
        value, colour, opacity = iso
        rows.append((float(value), np.asarray(colour, dtype=np.float64).reshape(3), float(opacity)))
    return sorted(rows, key=lambda row: row[0])


def render_trilinear(values, index_to_world, camera_json, width, height, tf=None, stride=1, order=8, chunk=2048,
                     cuts_per_cell=None, isosurfaces=(), shading=None, normals="smooth", split=6, emission=None,
                     return_depth=False):
    """Premultiplied RGBA (H, W, 4), float64, of the emission–absorption integral and isosurfaces
    of the grid's *trilinear* interpolant: the truth of a VDB as OpenVDB's box sampler and Cycles
    read it, against which a tet split (or any other renderer) has a discretisation error of its
    own. With ``return_depth=True``, (rgba, depth) as ``render_reference`` returns them: depth (H, W)
    the distance along the ray to its first isosurface hit, inf where none.

    ``values`` (nx, ny, nz) sit at the grid nodes, ``index_to_world`` maps node indices to the world
    (as ``tetvol.from_grid`` takes them); the domain is the box of nodes. ``tf``: (K, 5) control
    points (value, r, g, b, extinction), emission colour times extinction, or None (no medium).
    ``isosurfaces``: [(value, (r, g, b), opacity)] (or tetvol.Isosurface), ``shading`` as in
    ``render_reference`` ((ambient, diffuse, specular, shininess, [(direction, colour * intensity)]),
    a headlight without lights). ``emission``: None, or (g, (J, 4) points (value, r, g, b)) with g
    a second grid of the same shape: radiance per unit length E(g) of g's own trilinear
    interpolant, piecewise linear and held at the ends, added to C tau; the extinction stays the
    transfer function's (zero without one).

    Each ray, in index space, is cut at the node planes; within a cell each field is a cubic along
    it, cut at its critical points into monotone pieces. A piece crosses a value c where the field
    goes from < c to >= c or from >= c to < c (the isosurface is the boundary of {f >= c}, as in
    tetvol: a plateau at c shows no surface inside it, a ray touching c at one point meets it once,
    the second of two hits of one isovalue within 2^-20 of the grid's size being dropped), located
    by bisection to float64; values at the cells' faces are shared by the two segments meeting
    there. The integral is cut at every crossing of a transfer-function control value by the field,
    of an emission control value by g and at every isosurface hit; each piece is subdivided to an
    optical depth of at most 1 and integrated by Gauss–Legendre of ``order`` nodes, the
    transmittance inside a piece by spectral integration of the extinction at the same nodes, and
    surfaces composite front to back between the pieces.

    Hit normals: ``"smooth"`` interpolates the Green–Gauss vertex gradients of the grid's linear
    split (``split`` 6 or 5, tetvol.from_grid's; ``grid_green_gauss``) with the barycentric
    coordinates of the hit in the split's tet that holds it, falling back to that tet's own gradient
    where they vanish (as tetvol does); ``"flat"`` takes that tet's gradient; ``"trilinear"`` the
    trilinear interpolant's own gradient at the hit. Either falls back to the view direction.
    ``cuts_per_cell`` is accepted for compatibility and unused (control values are found on the
    monotone pieces). Shares no code with tetvol's renderer or the tet reference above but the
    camera rays and the shading formula.
    """
    values = np.ascontiguousarray(values, dtype=np.float64)
    if values.ndim != 3 or min(values.shape) < 2:
        raise ValueError(f"values: expected a 3-D grid of at least 2 nodes per axis, got shape {values.shape}")
    if normals not in ("smooth", "flat", "trilinear"):
        raise ValueError(f"normals: expected 'smooth', 'flat' or 'trilinear', got {normals!r}")
    matrix = np.asarray(index_to_world, dtype=np.float64)
    inverse = np.linalg.inv(matrix)
    ctx = {"values": values, "upper": np.array(values.shape, dtype=np.float64) - 1,
           "tf": None if tf is None else np.asarray(tf, dtype=np.float64), "isos": _isosurface_rows(isosurfaces),
           "shading": shading or (0.2, 0.7, 0.3, 32.0, []), "normals": normals, "split": split,
           "inverse": inverse[:3, :3]}
    ctx["templates"] = _split_templates(split)
    ctx["controls"] = np.unique(ctx["tf"][:, 0]) if ctx["tf"] is not None else np.zeros(0)
    if emission is not None:
        g = np.ascontiguousarray(emission[0], dtype=np.float64)
        if g.shape != values.shape:
            raise ValueError(f"emission: its grid has shape {g.shape}, the values {values.shape}")
        points = np.atleast_2d(np.asarray(emission[1], dtype=np.float64))[:, :4]   # (value, r, g, b)[, 0]
        points = points[np.argsort(points[:, 0], kind="stable")]
        ctx["emission"] = (g, points, np.unique(points[:, 0]))
    else:
        ctx["emission"] = None
    if ctx["isos"] and normals == "smooth":
        ctx["green_gauss"] = grid_green_gauss(values, matrix, split)
    box = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)]) * ctx["upper"]
    world_box = box @ matrix[:3, :3].T + matrix[:3, 3]
    ctx["again"] = 2.0**-20 * np.linalg.norm(world_box.max(0) - world_box.min(0))
    o, d, cam = camera_rays(camera_json, width, height, stride)
    rows, columns = cam["rows"], cam["columns"]
    # Rays in index space: p(t) = oi + t di, t still the world distance along the ray.
    oi = o @ inverse[:3, :3].T + inverse[:3, 3]
    di = d @ inverse[:3, :3].T
    ctx["x_nodes"], ctx["w_nodes"], ctx["s_matrix"] = _integration_matrix(order)
    rgb = np.zeros((len(o), 3))
    log_transmittance = np.zeros(len(o))
    depth = np.full(len(o), np.inf)
    for start in range(0, len(o), chunk):
        sl = slice(start, min(start + chunk, len(o)))
        _trilinear_chunk(ctx, oi[sl], di[sl], d[sl], rgb[sl], log_transmittance[sl], depth[sl])
    alpha = 1 - np.exp(log_transmittance)
    rgba = np.concatenate([rgb, alpha[:, None]], axis=1).reshape(rows, columns, 4)
    return (rgba, depth.reshape(rows, columns)) if return_depth else rgba


def _trilinear_chunk(ctx, o, d, world_d, rgb_out, log_t_out, depth_out):
    values, upper, tf, isos = ctx["values"], ctx["upper"], ctx["tf"], ctx["isos"]
    x_nodes, w_nodes, s_matrix = ctx["x_nodes"], ctx["w_nodes"], ctx["s_matrix"]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_d = 1.0 / d
        t_a = (0.0 - o) * inv_d
        t_b = (upper - o) * inv_d
    t_near = np.nanmax(np.where(np.isnan(t_a), -np.inf, np.minimum(t_a, t_b)), axis=1)
    t_far = np.nanmin(np.where(np.isnan(t_a), np.inf, np.maximum(t_a, t_b)), axis=1)
    # A ray parallel to an axis outside the box never enters.
    outside = np.any((d == 0) & ((o < 0) | (o > upper)), axis=1)
    t_near = np.maximum(t_near, 0.0)
    hit = (t_far > t_near) & ~outside
    if not hit.any():
        return
    rays = np.nonzero(hit)[0]
    o, d, t_near, t_far, world_d = o[rays], d[rays], t_near[rays], t_far[rays], world_d[rays]
    # Every crossing of a node plane inside (t_near, t_far), per ray; NaN where none.
    crossings = [t_near[:, None], t_far[:, None]]
    for axis in range(3):
        planes = np.arange(int(upper[axis]) + 1, dtype=np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (planes[None, :] - o[:, axis, None]) / d[:, axis, None]
        t = np.where((t > t_near[:, None]) & (t < t_far[:, None]), t, np.nan)
        crossings.append(t)
    t_all = np.sort(np.concatenate(crossings, axis=1), axis=1)   # NaN last
    ta, tb = t_all[:, :-1], t_all[:, 1:]
    valid = np.isfinite(tb) & (tb > ta)
    ray = np.repeat(np.arange(len(rays)), valid.sum(1))
    ta, tb = ta[valid], tb[valid]
    mid = o[ray] + (0.5 * (ta + tb))[:, None] * d[ray]
    cell = np.clip(np.floor(mid), 0, upper - 1).astype(np.int64)
    length = tb - ta
    # Local coordinates in the cell at the segment's ends, and their change across it.
    q0 = o[ray] + ta[:, None] * d[ray] - cell
    q1 = o[ray] + tb[:, None] * d[ray] - cell
    step = length[:, None] * d[ray]
    field = _Cubics(values, cell, q0, q1, step, ray)
    light = None
    if ctx["emission"] is not None:
        g_grid, e_points, e_controls = ctx["emission"]
        light = _Cubics(g_grid, cell, q0, q1, step, ray)

    # Cuts: control values of either function crossed by its field, and isosurface hits.
    cut_seg, cut_s = [], []
    for value in ctx["controls"]:
        seg_c, s_c = field.crossings(value)
        cut_seg.append(seg_c)
        cut_s.append(s_c)
    if light is not None:
        for value in e_controls:
            seg_c, s_c = light.crossings(value)
            cut_seg.append(seg_c)
            cut_s.append(s_c)
    surfaces = []   # (segment, s, index) of the hits kept
    for index, (value, _, _) in enumerate(isos):
        seg_h, s_h = field.crossings(value)
        cut_seg.append(seg_h)
        cut_s.append(s_h)
        # A ray touching the surface at one point (at a face, or at a critical point inside a cell)
        # meets it once: the second of two hits within 2^-20 of the grid's size is dropped.
        t_h, r_h = ta[seg_h] + s_h * length[seg_h], ray[seg_h]
        by = np.lexsort((t_h, r_h))
        seg_h, s_h, t_h, r_h = seg_h[by], s_h[by], t_h[by], r_h[by]
        again = np.r_[False, (r_h[1:] == r_h[:-1]) & (t_h[1:] - t_h[:-1] <= ctx["again"])][:len(seg_h)]
        surfaces.append((seg_h[~again], s_h[~again], np.full((~again).sum(), index)))

    events_ray, events_key_t, events_key_s, events_kind, events_rgb, events_log = [], [], [], [], [], []
    segs = np.arange(len(ta))
    if tf is not None or light is not None:
        seg_all = np.concatenate([segs, segs] + cut_seg)
        s_all = np.concatenate([np.zeros(len(segs)), np.ones(len(segs))] + cut_s)
        by = np.lexsort((s_all, seg_all))
        seg_all, s_all = seg_all[by], s_all[by]
        same = seg_all[1:] == seg_all[:-1]
        p_seg, p_lo, p_hi = seg_all[:-1][same], s_all[:-1][same], s_all[1:][same]

        def integrate(p_seg, p_lo, p_hi):
            s = p_lo[:, None] + (p_hi - p_lo)[:, None] * x_nodes[None, :]
            f = _horner(field.coefficients[p_seg], s)
            tau = np.interp(f, tf[:, 0], tf[:, 4]) if tf is not None else np.zeros_like(f)
            dl = length[p_seg] * (p_hi - p_lo)
            return s, f, tau, dl

        s, f, tau, dl = integrate(p_seg, p_lo, p_hi)
        depth = dl * (tau @ w_nodes)
        deep = depth > 1.0
        if deep.any():   # split those pieces into equal parts of optical depth about 1 or less
            parts = np.where(deep, np.ceil(depth * 1.5).astype(np.int64), 1)
            rep = np.repeat(np.arange(len(p_seg)), parts)
            k = np.arange(parts.sum()) - np.repeat(np.cumsum(parts) - parts, parts)
            width = (p_hi - p_lo)[rep] / parts[rep]
            p_seg, p_lo = p_seg[rep], p_lo[rep] + k * width
            p_hi = p_lo + width
            s, f, tau, dl = integrate(p_seg, p_lo, p_hi)
        inside = dl[:, None] * (tau @ s_matrix.T)              # optical depth from the piece start to each node
        if tf is not None:
            colour = np.stack([np.interp(f, tf[:, 0], tf[:, c]) for c in (1, 2, 3)], axis=-1)
            emitted = dl[:, None] * np.einsum("j,pj,pjc->pc", w_nodes, tau * np.exp(-inside), colour)
        else:
            emitted = np.zeros((len(p_seg), 3))
        if light is not None:
            g = _horner(light.coefficients[p_seg], s)
            radiance = np.stack([np.interp(g, e_points[:, 0], e_points[:, c]) for c in (1, 2, 3)], axis=-1)
            emitted = emitted + dl[:, None] * np.einsum("j,pj,pjc->pc", w_nodes, np.exp(-inside), radiance)
        events_ray.append(ray[p_seg])
        events_key_t.append(ta[p_seg])
        events_key_s.append(p_lo)
        events_kind.append(np.ones(len(p_seg), dtype=np.int64))
        events_rgb.append(emitted)
        events_log.append(-dl * (tau @ w_nodes))
    for seg_h, s_h, index in surfaces:
        if not len(seg_h):
            continue
        value, colour, opacity = isos[index[0]]
        t_h, r_h = ta[seg_h] + s_h * length[seg_h], ray[seg_h]
        local = np.clip(q0[seg_h] + s_h[:, None] * step[seg_h], 0.0, 1.0)
        n = _hit_normals(ctx, field, seg_h, cell[seg_h], local)
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        direction = world_d[r_h]
        n = np.where(norm > 0, n / np.where(norm > 0, norm, 1), -direction)
        shaded = _shade(np.broadcast_to(colour, (len(seg_h), 3)), n, -direction, ctx["shading"])
        events_ray.append(r_h)
        events_key_t.append(ta[seg_h])
        events_key_s.append(s_h)
        events_kind.append(np.zeros(len(seg_h), dtype=np.int64))   # before a piece starting at the hit
        events_rgb.append(shaded * opacity)
        events_log.append(np.full(len(seg_h), math.log(max(1 - opacity, 1e-300))))
        depth_out_rays = np.full(len(rays), np.inf)
        np.minimum.at(depth_out_rays, r_h, t_h)
        depth_out[rays] = np.minimum(depth_out[rays], depth_out_rays)
    if not events_ray:
        return
    er = np.concatenate(events_ray)
    order_idx = np.lexsort((np.concatenate(events_kind), np.concatenate(events_key_s), np.concatenate(events_key_t),
                            er))
    er = er[order_idx]
    ergb, elog = np.concatenate(events_rgb)[order_idx], np.concatenate(events_log)[order_idx]
    # Front to back along each ray: the transmittance before each event, a cumulative sum per ray
    # (in a table of rays by rank, so one ray's sum does not carry the rounding of the ones before).
    counts = np.bincount(er, minlength=len(rays))
    rank = np.arange(len(er)) - np.repeat(np.cumsum(counts) - counts, counts)
    table = np.zeros((len(rays), counts.max() + 1))
    table[er, rank + 1] = elog
    before = np.cumsum(table, axis=1)[er, rank]
    contribution = ergb * np.exp(before)[:, None]
    rgb_out[rays] = np.stack([np.bincount(er, weights=contribution[:, c], minlength=len(rays)) for c in range(3)],
                             axis=1)
    log_t_out[rays] = np.bincount(er, weights=elog, minlength=len(rays))


def _hit_normals(ctx, field, seg, cell, local):
    """World-space gradients at hits (segments seg, cells (n, 3), local coordinates (n, 3))."""
    inverse = ctx["inverse"]
    if ctx["normals"] == "trilinear":
        return field.gradient(seg, local) @ inverse
    parity = (cell.sum(axis=1) & 1) if ctx["split"] == 5 else np.zeros(len(cell), dtype=np.int64)
    n = np.zeros((len(cell), 3))
    for p, (tets, inv, _) in enumerate(ctx["templates"]):
        pick = np.nonzero(parity == p)[0]
        if not len(pick):
            continue
        x = local[pick]
        # Barycentric coordinates of the hit in each of the cell's tets; it lies in the one whose
        # smallest coordinate is largest (>= 0 up to rounding).
        base = _CORNER_OFFSETS[tets[:, 0]].astype(np.float64)          # (T, 3)
        lam123 = np.einsum("htj,tji->hti", x[:, None, :] - base[None], inv)
        lam = np.concatenate([1 - lam123.sum(axis=2, keepdims=True), lam123], axis=2)   # (h, T, 4)
        q = np.argmax(lam.min(axis=2), axis=1)
        lam = lam[np.arange(len(pick)), q]                              # (h, 4)
        corner_ids = tets[q]                                            # (h, 4)
        nodes = cell[pick, None, :] + _CORNER_OFFSETS[corner_ids]       # (h, 4, 3)
        f = np.stack([field.corners[c][seg[pick]] for c in range(8)], axis=1)   # (h, 8)
        fv = np.take_along_axis(f, corner_ids, axis=1)
        flat = np.einsum("hij,hj->hi", inv[q], fv[:, 1:] - fv[:, :1]) @ inverse   # edges @ g = df
        if ctx["normals"] == "smooth":
            gg = ctx["green_gauss"][nodes[..., 0], nodes[..., 1], nodes[..., 2]]   # (h, 4, 3)
            smooth = np.einsum("hk,hkj->hj", lam, gg)
            weak = np.linalg.norm(smooth, axis=1) <= 1e-15
            n[pick] = np.where(weak[:, None], flat, smooth)
        else:
            n[pick] = flat
    return n
