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


def _trilinear(values, cells, local):
    """The trilinear interpolant in cells (m, 3) at local coordinates (m, ..., 3) in [0, 1]."""
    i, j, k = (cells[:, a].reshape((-1,) + (1,) * (local.ndim - 2)) for a in range(3))
    u, v, w = local[..., 0], local[..., 1], local[..., 2]
    out = 0.0
    for di in (0, 1):
        for dj in (0, 1):
            for dk in (0, 1):
                weight = (u if di else 1 - u) * (v if dj else 1 - v) * (w if dk else 1 - w)
                out = out + weight * values[i + di, j + dj, k + dk]
    return out


def render_trilinear(values, index_to_world, camera_json, width, height, tf, stride=1, order=8, chunk=2048,
                     cuts_per_cell=8):
    """Premultiplied RGBA (H, W, 4), float64, of the emission–absorption integral through the
    grid's *trilinear* interpolant: the truth of a VDB as OpenVDB's box sampler and Cycles read it,
    against which a tet split (or any other renderer) has a discretisation error of its own.

    ``values`` (nx, ny, nz) sit at the grid nodes, ``index_to_world`` maps node indices to the world
    (as ``tetvol.from_grid`` takes them); the domain is the box of nodes. ``tf``: (K, 5) control
    points (value, r, g, b, extinction), emission colour times extinction. Each ray is cut at the
    cells' faces (the field is a cubic along it within a cell) and where the field crosses a
    control value (found by sign changes on ``cuts_per_cell`` sub-pieces of each cell, then
    bisection), each piece subdivided to an optical depth of at most 1 and integrated by
    Gauss–Legendre of ``order`` nodes, the transmittance inside a piece by spectral integration of
    the extinction at the same nodes. Shares no code with tetvol's renderer or the tet reference
    above but the camera rays.
    """
    values = np.ascontiguousarray(values, dtype=np.float64)
    if values.ndim != 3 or min(values.shape) < 2:
        raise ValueError(f"values: expected a 3-D grid of at least 2 nodes per axis, got shape {values.shape}")
    matrix = np.asarray(index_to_world, dtype=np.float64)
    inverse = np.linalg.inv(matrix)
    tf = np.asarray(tf, dtype=np.float64)
    controls = np.unique(tf[:, 0])
    o, d, cam = camera_rays(camera_json, width, height, stride)
    rows, columns = cam["rows"], cam["columns"]
    # Rays in index space: p(t) = oi + t di, t still the world distance along the ray.
    oi = o @ inverse[:3, :3].T + inverse[:3, 3]
    di = d @ inverse[:3, :3].T
    upper = np.array(values.shape, dtype=np.float64) - 1
    x_nodes, w_nodes, s_matrix = _integration_matrix(order)
    rgb = np.zeros((len(o), 3))
    log_transmittance = np.zeros(len(o))
    for start in range(0, len(o), chunk):
        sl = slice(start, min(start + chunk, len(o)))
        _trilinear_chunk(values, upper, controls, tf, oi[sl], di[sl], x_nodes, w_nodes, s_matrix, cuts_per_cell,
                         rgb[sl], log_transmittance[sl])
    alpha = 1 - np.exp(log_transmittance)
    return np.concatenate([rgb, alpha[:, None]], axis=1).reshape(rows, columns, 4)


def _trilinear_chunk(values, upper, controls, tf, o, d, x_nodes, w_nodes, s_matrix, cuts_per_cell, rgb_out,
                     log_t_out):
    n = len(o)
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
    o, d, t_near, t_far = o[rays], d[rays], t_near[rays], t_far[rays]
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

    def field(seg, s):   # the field on segments seg at fractions s (shape (len(seg), k))
        p = o[ray[seg], None, :] + (ta[seg, None] + s * length[seg, None])[..., None] * d[ray[seg], None, :]
        return _trilinear(values, cell[seg], np.clip(p - cell[seg, None, :], 0.0, 1.0))

    # Cuts where the field crosses a control value: sign changes on sub-pieces, then bisection.
    segs = np.arange(len(ta))
    grid_s = np.linspace(0.0, 1.0, cuts_per_cell + 1)[None, :].repeat(len(ta), 0)
    f_grid = field(segs, grid_s)
    pieces_seg, pieces_lo, pieces_hi = [segs], [np.zeros(len(ta))], [np.ones(len(ta))]
    cut_seg, cut_s = [], []
    for value in controls:
        g = f_grid - value
        change = (g[:, :-1] * g[:, 1:] < 0)
        seg_c, sub = np.nonzero(change)
        if not len(seg_c):
            continue
        lo, hi = grid_s[seg_c, sub], grid_s[seg_c, sub + 1]
        g_lo = g[seg_c, sub]
        for _ in range(52):
            m = 0.5 * (lo + hi)
            g_m = field(seg_c, m[:, None])[:, 0] - value
            left = np.sign(g_m) == np.sign(g_lo)
            lo, hi = np.where(left, m, lo), np.where(left, hi, m)
            g_lo = np.where(left, g_m, g_lo)
        cut_seg.append(seg_c)
        cut_s.append(0.5 * (lo + hi))
    if cut_seg:
        cs, cv = np.concatenate(cut_seg), np.concatenate(cut_s)
        # Pieces: per segment the sorted cut fractions with 0 and 1.
        seg_all = np.concatenate([segs, segs, cs])
        s_all = np.concatenate([np.zeros(len(segs)), np.ones(len(segs)), cv])
        by = np.lexsort((s_all, seg_all))
        seg_all, s_all = seg_all[by], s_all[by]
        same = seg_all[1:] == seg_all[:-1]
        pieces_seg, pieces_lo, pieces_hi = [seg_all[:-1][same]], [s_all[:-1][same]], [s_all[1:][same]]
    p_seg, p_lo, p_hi = pieces_seg[0], pieces_lo[0], pieces_hi[0]

    def integrate(p_seg, p_lo, p_hi):
        s = p_lo[:, None] + (p_hi - p_lo)[:, None] * x_nodes[None, :]
        f = field(p_seg, s)
        tau = np.interp(f, tf[:, 0], tf[:, 4])
        dl = length[p_seg] * (p_hi - p_lo)
        return f, tau, dl

    f, tau, dl = integrate(p_seg, p_lo, p_hi)
    depth = dl * (tau @ w_nodes)
    deep = depth > 1.0
    if deep.any():   # split those pieces into equal parts of optical depth about 1 or less
        parts = np.where(deep, np.ceil(depth * 1.5).astype(np.int64), 1)
        rep = np.repeat(np.arange(len(p_seg)), parts)
        k = np.arange(parts.sum()) - np.repeat(np.cumsum(parts) - parts, parts)
        width = (p_hi - p_lo)[rep] / parts[rep]
        p_seg, p_lo = p_seg[rep], p_lo[rep] + k * width
        p_hi = p_lo + width
        f, tau, dl = integrate(p_seg, p_lo, p_hi)
    colour = np.stack([np.interp(f, tf[:, 0], tf[:, c]) for c in (1, 2, 3)], axis=-1)
    inside = dl[:, None] * (tau @ s_matrix.T)              # optical depth from the piece start to each node
    emission = dl[:, None] * np.einsum("j,pj,pjc->pc", w_nodes, tau * np.exp(-inside), colour)
    piece_log_t = -dl * (tau @ w_nodes)
    # Front to back along each ray: pieces in order of (ray, segment, fraction).
    piece_ray = ray[p_seg]
    order_idx = np.lexsort((p_lo, ta[p_seg], piece_ray))
    piece_ray, emission, piece_log_t = piece_ray[order_idx], emission[order_idx], piece_log_t[order_idx]
    csum = np.cumsum(piece_log_t)
    first = np.r_[True, piece_ray[1:] != piece_ray[:-1]]
    group_start = np.maximum.accumulate(np.where(first, np.arange(len(piece_ray)), 0))
    before = csum - piece_log_t - (csum[group_start] - piece_log_t[group_start])
    contribution = emission * np.exp(before)[:, None]
    total_rgb = np.zeros((len(rays), 3))
    np.add.at(total_rgb, piece_ray, contribution)
    total_log = np.zeros(len(rays))
    np.add.at(total_log, piece_ray, piece_log_t)
    rgb_out[rays] = total_rgb
    log_t_out[rays] = total_log
