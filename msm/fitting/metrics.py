"""Accuracy of a union of spheres against the solid it approximates.

* Volumes and IoU: exact in ``z`` per column (ray parity for the mesh,
  merged chords for the balls), midpoint rule over a fine ``(x, y)`` grid;
  see :meth:`msm.fitting.solid.Solid.overlap`.
* Surface distances, symmetric: from points spread over the shape's
  surface to the union's outer surface (exact ``min_i |p - c_i| - r_i`` for
  points outside the union; nearest outer-surface sample for points inside
  it), and from points on the union's outer surface (sphere points inside
  no other sphere) to the mesh (exact closest point on the triangles,
  :meth:`msm.fitting.solid.Solid.distance`).
* Inertia: worst relative error of the principal moments of the union
  against those of the shape, both at uniform density.
"""
from __future__ import annotations

import numpy as np

from ..massprops import union_mass_properties


def iou_volumes(solid, centers, radii, columns=400):
    """(iou, union_volume / shape_volume, V_shape, V_union, V_intersection)."""
    vs, vu, vi = solid.overlap(centers, radii, columns=columns)
    return vi / (vs + vu - vi), vu / vs, vs, vu, vi


def voxel_iou(solid, centers, radii, voxels=6_000_000):
    """IoU counted on about ``voxels`` voxel centres in the box of shape and union.

    The measure other tools' figures use (inside tests at voxel centres);
    it cannot resolve gaps much below the voxel size, so near-exact fits
    read higher than by :func:`iou_volumes`.
    """
    from .solid import _JX, _JY
    from . import _kernels as K

    c = np.ascontiguousarray(centers, float).reshape(-1, 3)
    r = np.ascontiguousarray(radii, float).reshape(-1)
    lo = np.minimum(solid.bounds[0], (c - r[:, None]).min(axis=0))
    hi = np.maximum(solid.bounds[1], (c + r[:, None]).max(axis=0))
    h = float(np.prod(hi - lo) / voxels) ** (1.0 / 3.0)
    nx, ny = (int(np.ceil((hi[k] - lo[k]) / h)) + 1 for k in range(2))
    x0, y0, z0 = lo[0] + (0.5 + _JX) * h, lo[1] + (0.5 + _JY) * h, lo[2] + 0.5 * h
    start, z = K.column_hits(solid.tris, x0, y0, h, nx, ny)
    cs, cu, ci = K.column_voxel_counts(start, z, x0, y0, h, nx, ny, z0, c, r)
    return float(ci / (cs + cu - ci))


def _fibonacci(k):
    i = np.arange(k) + 0.5
    phi = np.arccos(1 - 2 * i / k)
    th = np.pi * (1 + 5 ** 0.5) * i
    return np.c_[np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)]


def _ball_distances(points, centers, radii):
    """``|p - c_j| - r_j`` for each point and ball ((m, n) float): ``np.linalg.norm(p - c, axis=-1) - r``
    bit for bit (the squares summed x, y, z in turn, as numpy's reduction over the last axis does),
    without the (m, n, 3) temporaries (3 to 5 times faster)."""
    dx = points[:, 0:1] - centers[:, 0]
    dy = points[:, 1:2] - centers[:, 1]
    dz = points[:, 2:3] - centers[:, 2]
    return np.sqrt(dx * dx + dy * dy + dz * dz) - radii


def union_surface_samples(centers, radii, count=20_000):
    """Points on the outer surface of the union of balls ((m, 3) float).

    ``count`` points spread over the spheres by area, those inside no other
    ball (to ``1e-9`` of the sphere's radius) kept.  Only the balls
    overlapping a sphere (centres nearer than ``(1 + 1e-6)`` times the
    radii's sum) are tested against its points: a ball farther off cannot
    hold any of them, so the points are those of testing every ball
    (the lemon at N = 20: 44 -> 9 ms; N = 100: 160 -> 11 ms).
    """
    c = np.asarray(centers, float).reshape(-1, 3)
    r = np.asarray(radii, float).reshape(-1)
    area = r ** 2
    ks = np.maximum((count * area / area.sum()).astype(int), 12)
    apart = _ball_distances(c, c, 0.0)  # |c_i - c_j|
    pts = []
    for i, (ci, ri, k) in enumerate(zip(c, r, ks)):
        p = ci + ri * _fibonacci(int(k))
        near = np.flatnonzero(apart[i] < (1.0 + 1e-6) * (ri + r))
        d = _ball_distances(p, c[near], r[near])
        pts.append(p[(d >= -1e-9 * ri).all(axis=1)])
    return np.concatenate(pts) if pts else np.zeros((0, 3))


def _exit_distance(points, dirs, centers, radii):
    """Distance along ``dirs`` (unit) from points inside a union of balls to where the ray leaves it ((m,) float)."""
    rel = points[:, None, :] - centers[None]                 # (m, n, 3)
    b = np.einsum("mnk,mk->mn", rel, dirs)
    disc = b * b - (np.einsum("mnk,mnk->mn", rel, rel) - radii[None] ** 2)
    hit = disc > 0
    sq = np.sqrt(np.where(hit, disc, 0.0))
    t0 = np.where(hit, -b - sq, np.inf)
    t1 = np.where(hit, -b + sq, -np.inf)
    t = np.zeros(len(points))
    for _ in range(len(radii)):  # follow overlapping chords until none reaches further
        cover = (t0 <= t[:, None]) & (t1 > t[:, None])
        nt = np.where(cover, t1, t[:, None]).max(axis=1)
        if np.all(nt <= t):
            break
        t = nt
    return t


def surface_distances(solid, centers, radii, count=8000, seed=0):
    """Mean (symmetric) and Hausdorff surface distance, in the shape's unit."""
    import trimesh
    from scipy.spatial import cKDTree

    c = np.asarray(centers, float).reshape(-1, 3)
    r = np.asarray(radii, float).reshape(-1)
    ps, face = trimesh.sample.sample_surface(solid.mesh, count, seed=seed)
    us = union_surface_samples(c, r, count=max(4 * count, 20_000))
    d = _ball_distances(ps, c, r).min(axis=1)
    inside = d < 0
    d_su = np.abs(d)
    if inside.any() and len(us):
        # inside the union: the nearest outer-surface sample, or the way out along the surface
        # normal, whichever is shorter (both bound the distance from above; with many balls the
        # exposed bands are thin and sparsely sampled, the normal ray is then the tighter)
        p_in = ps[inside]
        n_in = solid.mesh.face_normals[face[inside]]
        exit_ = np.minimum(_exit_distance(p_in, n_in, c, r), _exit_distance(p_in, -n_in, c, r))
        d_su[inside] = np.minimum(cKDTree(us).query(p_in)[0], exit_)
    rng = np.random.default_rng(seed)
    sub = us if len(us) <= count else us[rng.choice(len(us), count, replace=False)]
    d_us = solid.distance(sub)  # exact, as trimesh.proximity.closest_point
    mean = 0.5 * (float(d_su.mean()) + float(np.mean(d_us)))
    haus = max(float(d_su.max()), float(np.max(d_us)))
    return mean, haus


def inertia_error(solid, centers, radii):
    """Worst relative error (fraction) of the union's principal moments vs the shape's."""
    mp = union_mass_properties(np.asarray(centers, float), np.asarray(radii, float), 1.0,
                               resolution=200)
    mu = np.linalg.eigvalsh(0.5 * (mp.inertia + mp.inertia.T))
    ms = solid.inertia_principal(1.0)
    return float(np.max(np.abs(mu - ms) / ms))
