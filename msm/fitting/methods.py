"""The three fitting methods: ``axial``, ``greedy`` and ``optimize``.

All work on a :class:`FitGrid`: the shape's inside fractions on a voxel grid
(exact in ``z``, see :mod:`msm.fitting.solid`) and a signed distance from
the Euclidean distance transform.  Centres and radii are returned in the
shape's length unit and frame.

References
----------
* Favier, Abbaspour-Fard, Kremmer, Raji (1999), "Shape representation of
  axi-symmetrical, non-spherical particles in discrete element simulation
  using multi-element model particles", Eng. Computations 16(4) 467-480
  (``axial``).
* Li, Xu, Meng (2015), "Modeling irregular particles by the distance
  transform", and CLUMP's Euclidean-distance-transform generator
  (Angelidakis, Nadimi, Utili 2021, SoftwareX 15 100743) (``greedy``).
"""
from __future__ import annotations

import contextlib
import heapq
from typing import NamedTuple

import numpy as np

from . import _kernels as K


class FitGrid:
    """Voxel view of a :class:`~msm.fitting.solid.Solid` used by the methods.

    Parameters
    ----------
    solid : Solid
    target_voxels : int
        About this many voxels in the padded bounding box.
    """

    def __init__(self, solid, target_voxels=160_000):
        from scipy import ndimage

        self.solid = solid
        ext = solid.bounds[1] - solid.bounds[0]
        pitch = float(np.prod(ext + 1e-12) / target_voxels) ** (1.0 / 3.0)
        pitch = min(pitch, solid.eq_radius / 10.0)
        self.pitch = pitch
        self.origin, self.dims = solid.grid(pitch, pad=4)
        self.frac = solid.fractions(self.origin, self.dims, pitch)
        self.inside = self.frac >= 0.5
        if not self.inside.any():
            raise ValueError("the shape is thinner than the fitting grid; it has almost no volume")
        din = _edt_cropped(self.inside)
        dout = ndimage.distance_transform_edt(~self.inside)
        # signed distance to the surface in voxels, negative inside
        self.sd = np.where(self.inside, -(din - 0.5), dout - 0.5)

    def to_world(self, cv, rv):
        return self.origin + np.asarray(cv, float) * self.pitch, np.asarray(rv, float) * self.pitch

    def to_voxels(self, c, r):
        return (np.asarray(c, float) - self.origin) / self.pitch, np.asarray(r, float) / self.pitch

    def samples(self, band=3.0, far=6.0, block=4):
        """Points, targets and weights for the optimiser (voxel units), as :class:`Samples`.

        All voxels within ``band`` voxels of the surface; deeper inside and
        out to ``far`` outside, every second voxel in each direction with
        weight 8.  The points are grouped in cubes of ``block`` voxels (see
        :func:`msm.fitting._kernels.min_union_loss`).
        """
        nx, ny, nz = self.dims
        near = np.abs(self.sd) <= band
        even = ((np.arange(nx) % 2 == 0)[:, None, None] & (np.arange(ny) % 2 == 0)[None, :, None]
                & (np.arange(nz) % 2 == 0)[None, None, :])
        keep = near | (even & ~near & (self.sd <= far))
        w = np.where(near, 1.0, 8.0)[keep]
        frac = self.frac
        pts = np.argwhere(keep)  # the voxels in C order, as np.indices flattened and masked
        cell = pts // int(block)
        nb = cell.max(axis=0) + 1
        key = (cell[:, 0] * nb[1] + cell[:, 1]) * nb[2] + cell[:, 2]
        order = np.argsort(key, kind="stable")
        key, pts, w, tgt = key[order], pts[order].astype(float), w[order], frac[keep][order]
        bstart = np.flatnonzero(np.r_[True, key[1:] != key[:-1], True]).astype(np.int64)
        lo = np.minimum.reduceat(pts, bstart[:-1], axis=0)
        hi = np.maximum.reduceat(pts, bstart[:-1], axis=0)
        bcen = 0.5 * (lo + hi)
        brad = 0.5 * np.linalg.norm(hi - lo, axis=1) + 1e-9
        return Samples(np.ascontiguousarray(pts), np.ascontiguousarray(tgt, np.float32),
                       np.ascontiguousarray(w), bstart, np.ascontiguousarray(bcen), brad)


def _edt_cropped(mask):
    """``scipy.ndimage.distance_transform_edt(mask)``, bit for bit, computed in the box of ``mask``'s
    voxels grown by one (the rest is 0).

    For a voxel in the box, a background voxel outside it has a nearer one on the box's face
    (clamped into the box: the grown layer is background), so the nearest is found in the box,
    and the distance is the square root of the same integer.
    """
    from scipy import ndimage

    if not mask.any():
        return np.zeros(mask.shape)
    nz = [np.flatnonzero(mask.any(axis=tuple(b for b in range(mask.ndim) if b != a))) for a in range(mask.ndim)]
    box = tuple(slice(max(int(k[0]) - 1, 0), min(int(k[-1]) + 2, mask.shape[a])) for a, k in enumerate(nz))
    out = np.zeros(mask.shape)
    out[box] = ndimage.distance_transform_edt(mask[box])
    return out


class Samples(NamedTuple):
    """Sample points of a :class:`FitGrid` for the soft loss, grouped in blocks.

    ``pts`` (M, 3), ``target`` (M,) inside fractions, ``weight`` (M,);
    block ``b`` holds points ``bstart[b]:bstart[b + 1]``, all within
    ``brad[b]`` of ``bcen[b]``.
    """

    pts: np.ndarray
    target: np.ndarray
    weight: np.ndarray
    bstart: np.ndarray
    bcen: np.ndarray
    brad: np.ndarray

    def one_block(self):
        """The same points as one block of infinite radius: the plain loop over all points and balls."""
        return self._replace(bstart=np.array([0, len(self.pts)], np.int64),
                             bcen=np.zeros((1, 3)), brad=np.array([np.inf]))


# ---------------------------------------------------------------- greedy
def greedy_order(grid: FitGrid, n_max: int, max_candidates=6_000, seed=0):
    """Greedy set cover by inscribed balls, largest uncovered volume first.

    Every inside voxel is a candidate centre with its inscribed radius (its
    distance to the surface); at each step the candidate whose ball covers
    the most still-uncovered inside voxels is taken (lazy evaluation: gains
    only shrink, so a stale gain is an upper bound).

    Returns
    -------
    centers : (k, 3) float, voxel units;  radii : (k,) float, voxels;  k <= n_max
    """
    from scipy import ndimage

    inside = grid.inside
    rad = -grid.sd
    # candidates: the medial region (voxels within half a voxel of their neighbourhood's deepest)
    ridge = inside & (rad >= 0.5) & (rad >= ndimage.maximum_filter(rad, size=3) - 0.5)
    cand = np.argwhere(ridge)
    if len(cand) == 0:
        cand = np.argwhere(inside)
    if len(cand) > max_candidates:
        rng = np.random.default_rng(seed)
        r_c = rad[tuple(cand.T)]
        order = np.argsort(-r_c)
        top = order[: max_candidates // 4]
        rest = rng.choice(order[max_candidates // 4:], max_candidates - len(top), replace=False)
        cand = cand[np.concatenate([top, rest])]
    rv = np.maximum(rad[tuple(cand.T)], 0.5)
    covered = np.zeros(grid.dims, bool)
    heap = [(-(4.0 / 3.0) * np.pi * r ** 3 * 1.2, q) for q, r in enumerate(rv)]
    heapq.heapify(heap)
    chosen = []
    while heap and len(chosen) < n_max:
        neg, q = heapq.heappop(heap)
        i, j, k = (int(v) for v in cand[q])
        gain = K.ball_uncovered(covered, inside, i, j, k, float(rv[q]))
        if gain <= 0:
            continue
        if heap and gain < -heap[0][0]:
            heapq.heappush(heap, (-gain, q))
            continue
        chosen.append(q)
        K.ball_mark(covered, i, j, k, float(rv[q]))
    return cand[chosen].astype(float), rv[chosen].astype(float)


# ---------------------------------------------------------------- axial
def axial(grid: FitGrid, n: int):
    """Favier et al. (1999): ``n`` spheres centred on the long principal axis.

    Centres are equally spaced on the axis through the centre of mass along
    the principal direction of smallest moment; each radius is the
    equivalent radius ``sqrt(A / pi)`` of the cross-section ``A`` at the
    centre; the end centres sit one local radius in from the tips.

    Returns centres (n, 3) and radii (n,) in voxel units.
    """
    solid = grid.solid
    moments, axes = np.linalg.eigh(0.5 * (solid.inertia_unit + solid.inertia_unit.T))
    a = axes[:, 0]
    com_v = (solid.com - grid.origin) / grid.pitch
    pts = np.argwhere(grid.inside).astype(float)
    t = (pts - com_v) @ a
    tmin, tmax = t.min() - 0.5, t.max() + 0.5
    nb = max(int(np.ceil(tmax - tmin)), 1)
    hist, edges = np.histogram(t, bins=nb, range=(tmin, tmax))
    width = edges[1] - edges[0]
    R = np.sqrt(hist / width / np.pi)
    mids = 0.5 * (edges[1:] + edges[:-1])

    def prof(x):
        return np.interp(x, mids, R)

    ts = next((x for x in mids if x - tmin >= prof(x)), 0.5 * (tmin + tmax))
    te = next((x for x in mids[::-1] if tmax - x >= prof(x)), 0.5 * (tmin + tmax))
    if n == 1 or te <= ts:
        tk = np.full(n, 0.5 * (ts + te)) if n == 1 else np.linspace(min(ts, te), max(ts, te), n)
    else:
        tk = np.linspace(ts, te, n)
    centers = com_v + tk[:, None] * a
    radii = np.maximum(prof(tk), 0.5)
    return centers, radii


def axial_medial(grid: FitGrid, n: int, axis=None):
    """``n`` inscribed balls centred on a principal axis, equally spaced between its medial ends.

    For a solid of revolution the balls centred on the axis and touching the
    surface have the solid as their envelope, so these balls converge on it
    as ``n`` grows (unlike cross-section radii).  The radius at an axis
    point is its distance to the mesh (:meth:`~msm.fitting.solid.Solid.depth`); the end
    centres are the innermost axis points whose balls reach farthest towards
    each tip (``t - r`` least, ``t + r`` greatest, within half a voxel).

    Parameters
    ----------
    axis : int, optional
        Principal axis index (0: smallest moment, the long axis; default).

    Returns centres (n, 3) and radii (n,) in voxel units.
    """
    from scipy import ndimage

    solid = grid.solid
    _, axes = np.linalg.eigh(0.5 * (solid.inertia_unit + solid.inertia_unit.T))
    a = axes[:, 0 if axis is None else int(axis)]
    com_v = (solid.com - grid.origin) / grid.pitch
    pts = np.argwhere(grid.inside).astype(float)
    t = (pts - com_v) @ a
    ts = np.arange(t.min(), t.max() + 0.25, 0.25)
    P = com_v + ts[:, None] * a
    ok = ndimage.map_coordinates(grid.sd, P.T, order=1, mode="nearest") < -0.5
    if ok.sum() < 1:
        return axial(grid, n)
    ts = ts[ok]
    # distance to the mesh (the voxel distance transform is too coarse near the tips)
    dist = solid.depth(grid.origin + (com_v + ts[:, None] * a) * grid.pitch)
    rad = dist / grid.pitch
    # innermost points whose balls reach as far as any towards each tip (beyond them t + r is flat)
    lo, hi = ts - rad, ts + rad
    tol = 0.001 * float(hi.max() - lo.min())  # the flat part wobbles with the facets
    t0 = ts[lo <= lo.min() + tol].max()
    t1 = ts[hi >= hi.max() - tol].min()
    if t1 < t0:
        t0 = t1 = ts[np.argmax(rad)]
    tk = np.full(1, ts[np.argmax(rad)]) if n == 1 else np.linspace(t0, t1, n)
    rk = np.maximum(np.interp(tk, ts, rad), 0.5)
    return com_v + tk[:, None] * a, rk


def kmeans_start(grid: FitGrid, n: int, seed=0, inflate=1.15):
    """Centroidal (k-means) layout of the inside voxels; radii from the distance transform, inflated.

    Seeded by :func:`kmeans_pp`, then ``scipy.cluster.vq.kmeans2``'s ten Lloyd steps.
    Returns centres (n, 3) and radii (n,) in voxel units.
    """
    from scipy.cluster.vq import kmeans2

    pts = np.argwhere(grid.inside).astype(float)
    if len(pts) > 40_000:
        pts = pts[np.random.default_rng(seed).choice(len(pts), 40_000, replace=False)]
    cen, _ = kmeans2(pts, kmeans_pp(pts, n, seed), minit="matrix")
    ii = np.clip(np.round(cen).astype(int), 0, np.array(grid.dims) - 1)
    return cen, np.maximum(-grid.sd[tuple(ii.T)], 1.0) * inflate


def kmeans_pp(points, k, seed=0):
    """k-means++ seeding (Arthur & Vassilvitskii 2007): ``k`` of ``points`` ((k, d) float).

    The same draws and centres as ``scipy.cluster.vq.kmeans2(points, k, seed=seed, minit="++")``
    (scipy 1.17: a ``RandomState(seed)``, one ``randint`` then one ``uniform`` per centre), but
    the squared distance to the nearest centre so far is kept and updated with each new centre
    instead of recomputed against all of them: ``points * k`` work, not ``points * k^2 / 2``
    (at k = 100 on 40 000 points 0.55 CPU s became 0.12 s, the same centres).
    """
    pts = np.asarray(points, float)
    rng = np.random.RandomState(seed)
    init = np.empty((int(k), pts.shape[1]))
    d2 = None
    for i in range(int(k)):
        if i == 0:
            idx = rng.randint(0, pts.shape[0])
        else:
            di = ((pts - init[i - 1]) ** 2).sum(axis=1)
            d2 = di if d2 is None else np.minimum(d2, di)
            idx = int(np.searchsorted((d2 / d2.sum()).cumsum(), rng.uniform()))
        init[i] = pts[idx]
    return init


def relocate_weakest(grid: FitGrid, centers_v, radii_v, contributions, k=1):
    """Move the ``k`` balls that add least to the IoU to the deepest uncovered inside points.

    Each moved ball is placed, in turn, at the inside voxel farthest from the
    union and the surface (the maximum of the distance transform of the
    uncovered inside region), with that distance as its radius.

    Returns centres (n, 3) and radii (n,) in voxel units (copies).
    """
    c = np.array(centers_v, float)
    r = np.array(radii_v, float)
    order = np.argsort(contributions)[:k]
    keep = np.ones(len(r), bool)
    keep[order] = False
    d = K.union_distance_grid(*grid.dims, np.ascontiguousarray(c[keep]), np.ascontiguousarray(r[keep]))
    unc = grid.inside & (d > 0)
    if not unc.any():
        return c, r
    # the distance to the uncovered region's outside after adding a ball B is min(dt, dist(., B)):
    # one transform, then a local update per placed ball
    dt = _edt_cropped(unc)
    for s in order:
        p = np.unravel_index(int(np.argmax(dt)), grid.dims)
        if dt[p] <= 0:
            break
        c[s] = np.array(p, float)
        r[s] = max(float(dt[p]), 1.0)
        reach = int(np.ceil(r[s] + dt.max())) + 1
        box = tuple(slice(max(0, p[a] - reach), min(grid.dims[a], p[a] + reach + 1)) for a in range(3))
        ii = np.ogrid[box]
        dist = np.sqrt((ii[0] - p[0]) ** 2 + (ii[1] - p[1]) ** 2 + (ii[2] - p[2]) ** 2) - r[s]
        np.minimum(dt[box], np.maximum(dist, 0.0), out=dt[box])
    return c, r


def place_on_errors(grid: FitGrid, centers_v, radii_v, which, shrink=0.93, rho_frac=0.7):
    """Give the balls ``which`` new places under the largest surface errors of the others ("births").

    A ball buried in the union has no gradient, and neither would a new
    ball inscribed where the union already covers: so each ball of
    ``which`` is placed, in turn, as an inscribed ball at depth ``rho``
    (``rho_frac`` times the median radius of the others) under the densest error of the
    others' union in the surface band (inside not covered, or covered
    outside; Gaussian density of width ``0.7 rho``), no two within
    ``2 rho``; the other balls shrink by ``shrink`` so that the new ones
    show and the optimiser can hand coverage over to them.

    Returns centres (n, 3) and radii (n,) in voxel units (copies).
    """
    from scipy import ndimage

    c = np.array(centers_v, float)
    r = np.array(radii_v, float)
    keep = np.ones(len(r), bool)
    keep[np.asarray(which, int)] = False
    if not keep.any():
        return c, r
    d = K.union_distance_grid(*grid.dims, np.ascontiguousarray(c[keep]), np.ascontiguousarray(r[keep]))
    err = ((grid.inside & (d > 0)) | (~grid.inside & (d < 0))) & (np.abs(grid.sd) <= 3.0)
    rho = rho_frac * float(np.median(r[keep]))
    dens = ndimage.gaussian_filter(err.astype(np.float32), sigma=max(0.7 * rho, 1.0))
    depth = -grid.sd
    shell = grid.inside & (np.abs(depth - rho) <= 0.75)
    if not shell.any():
        shell = grid.inside & (depth >= 0.5 * depth.max())
    idx = np.argwhere(shell)
    val = dens[tuple(idx.T)].astype(float)
    for s in which:
        q = int(np.argmax(val))
        if val[q] <= 0:
            break
        c[s] = idx[q]
        r[s] = max(float(depth[tuple(idx[q])]), 1.0)
        val[np.linalg.norm(idx - idx[q], axis=1) < 2.0 * rho] = 0.0
    r[keep] *= shrink
    return c, r


def axial_start(grid: FitGrid, n: int, jitter=0.3, seed=0):
    """:func:`axial` with centres moved ``jitter`` voxels at random, so an optimiser can leave the axis."""
    c, r = axial(grid, n)
    return c + jitter * np.random.default_rng(seed).normal(size=c.shape), r


# ---------------------------------------------------------------- optimize
# Convergence tests (relative gain per step below which a stage stops: L-BFGS-B's ftol in the soft stages,
# five such steps in a row in the exact-IoU refinement).  The soft stages only find the basin the exact
# IoU finishes in; at 1e-12 and 1e-7 (run to the step limit) the fits on the YCB scans took about 30% more
# CPU at N = 5 to 20 for +7e-4 of mean IoU (tests/test_fit.py compares the two on a spheroid).
SOFT_FTOL = 1e-6
REFINE_FTOL = 1e-6

@contextlib.contextmanager
def single_thread_blas():
    """Run with one BLAS thread (restored after), whatever the BLAS (threadpoolctl).

    L-BFGS-B makes many tiny BLAS calls; on a busy machine OpenBLAS's
    spinning worker threads make each of them ten times slower.
    """
    import sys

    # the libraries are looked up again when a module was imported since (a BLAS loaded after the
    # first call, scipy's own, must be limited too); the look-up (2.5 to 5 ms) was 0.03 to 0.05 CPU s
    # of the ten optimise calls of an N = 20 fit
    ctl = _BLAS.get("controller")
    if ctl is None or _BLAS.get("modules") != len(sys.modules):
        from threadpoolctl import ThreadpoolController

        ctl = _BLAS["controller"] = ThreadpoolController()
        _BLAS["modules"] = len(sys.modules)
    with ctl.limit(limits=1, user_api="blas"):
        yield


_BLAS = {}  # the threadpoolctl controller single_thread_blas reuses, and len(sys.modules) when made


def optimize(grid: FitGrid, centers_v, radii_v, *, samples=None, stages=((1.0, 50), (0.3, 70)), loss="min"):
    """Refine centres and radii by L-BFGS-B on a soft symmetric-difference loss.

    See :func:`msm.fitting._kernels.soft_union_loss`.  ``stages`` lists
    (sigmoid width in voxels, iterations): wide first for a smooth start,
    then narrow for accuracy.

    Returns centres (n, 3) and radii (n,) in voxel units.
    """
    from scipy.optimize import minimize

    s = samples if samples is not None else grid.samples()
    n = len(radii_v)
    x = np.concatenate([np.asarray(centers_v, float).reshape(-1), np.asarray(radii_v, float)])
    rmin = 0.5
    bounds = [(None, None)] * (3 * n) + [(rmin, None)] * n
    scale = 1.0 / max(s.weight.sum(), 1.0)
    with single_thread_blas():
        for eps, iters in stages:
            def f(xx, eps=eps):
                if loss == "min":
                    loss_, g = K.min_union_loss(xx, s.pts, s.target, s.weight, s.bstart, s.bcen, s.brad, eps, rmin)
                else:
                    loss_, g = K.soft_union_loss(xx, s.pts, s.target, s.weight, eps, rmin)
                return loss_ * scale, g * scale

            res = minimize(f, x, jac=True, method="L-BFGS-B", bounds=bounds,
                           options={"maxiter": int(iters), "maxcor": 20, "ftol": SOFT_FTOL, "gtol": 1e-10})
            x = res.x
    return x[: 3 * n].reshape(n, 3), x[3 * n:]


# ---------------------------------------------------------------- exact-IoU refinement
class ColumnGrid:
    """Vertical columns through a :class:`~msm.fitting.solid.Solid` for exact-in-z IoU searches.

    Parameters
    ----------
    solid : Solid
    columns : int
        Columns across the larger horizontal extent.
    margin : float
        Extra room around the shape's box (fraction of its extent) that balls may grow into.
    """

    def __init__(self, solid, columns=160, margin=0.15):
        from .solid import _JX, _JY

        blo, bhi = solid.bounds
        ext = bhi - blo
        h = float(max(ext[0], ext[1])) / columns
        pad = int(np.ceil(margin * float(ext.max()) / h)) + 2
        self.h = h
        self.x0 = float(blo[0] - pad * h + 0.5 * h + _JX * h)
        self.y0 = float(blo[1] - pad * h + 0.5 * h + _JY * h)
        self.nx = int(np.ceil(ext[0] / h)) + 2 * pad
        self.ny = int(np.ceil(ext[1] / h)) + 2 * pad
        self.solid = solid
        self.start, self.z = K.column_hits(solid.tris, self.x0, self.y0, h, self.nx, self.ny)

    def fits(self, centers, radii):
        """Whether every ball's footprint lies on the grid."""
        c = np.asarray(centers, float)
        r = np.asarray(radii, float)
        lo_ok = (c[:, 0] - r >= self.x0) & (c[:, 1] - r >= self.y0)
        hi_ok = (c[:, 0] + r <= self.x0 + (self.nx - 1) * self.h) & (c[:, 1] + r <= self.y0 + (self.ny - 1) * self.h)
        return bool(np.all(lo_ok & hi_ok))

    def iou(self, centers, radii):
        c = np.ascontiguousarray(centers, float).reshape(-1, 3)
        r = np.ascontiguousarray(radii, float).reshape(-1)
        if not self.fits(c, r):  # balls off the grid: the solid's own (padded) columns
            vs, vu, vi = self.solid.overlap(c, r, columns=self.nx - 1)
            return float(vi / (vs + vu - vi))
        vs, vu, vi = K.column_overlap(self.start, self.z, self.x0, self.y0, self.h, self.nx, self.ny, c, r)
        return float(vi / (vs + vu - vi))

    def contributions(self, centers, radii):
        """IoU lost when each ball alone is removed ((n,) float; one pass, see :func:`~msm.fitting._kernels.column_unique`)."""
        c = np.ascontiguousarray(centers, float).reshape(-1, 3)
        r = np.ascontiguousarray(radii, float).reshape(-1)
        if not self.fits(c, r):  # balls off the grid: one IoU per ball on the solid's own columns
            full = self.iou(c, r)
            return np.array([full - self.iou(np.delete(c, s, 0), np.delete(r, s)) for s in range(len(r))])
        vs, vu, vi, uu, ui = K.column_unique(self.start, self.z, self.x0, self.y0, self.h, self.nx, self.ny, c, r)
        return vi / (vs + vu - vi) - (vi - ui) / (vs + vu - uu - vi + ui)

    def value_and_grad(self, x, n, rim=0.0):
        """Minus the column IoU and its gradient for packed ``x = (centres.ravel(), radii)``.

        ``rim``: 0 for exact chords (and the gradient of the continuous
        volume), > 0 for rims smoothed over ``q < rim r h`` (a function with
        its exact gradient; see :func:`~msm.fitting._kernels.column_iou_grad`).
        """
        c = x[: 3 * n].reshape(n, 3)
        vs, vu, vi, gu, gi = K.column_iou_grad(self.start, self.z, self.x0, self.y0, self.h, self.nx, self.ny,
                                               np.ascontiguousarray(c), np.ascontiguousarray(x[3 * n:]), float(rim))
        d = vs + vu - vi
        g = (gi * (vs + vu) - vi * gu) / (d * d)  # d(vi / d)
        return -vi / d, -np.concatenate([g[:, :3].reshape(-1), g[:, 3]])

    def refine(self, centers, radii, *, iters=150, memory=12, rmin=None, ftol=None, free=None, rim=0.0):
        """Maximise the exact column IoU by L-BFGS (see :func:`~msm.fitting._kernels.column_iou_grad`).

        The column IoU is piecewise smooth (it has kinks where a column enters
        a ball), so the steps are found by backtracking on the function value
        (Armijo) rather than a Wolfe line search, and the curvature memory is
        dropped when a step fails.  Stops after ``iters`` steps, or when five
        steps in a row gain less than ``ftol`` (relative).  With ``free`` (ball
        indices) only those balls move.  ``rim > 0`` steps on smoothed rims
        (see :meth:`value_and_grad`): for many balls, whose steps stall on
        the noise of the exact chords.

        Returns centres (n, 3), radii (n,) and the (exact) column IoU; the input is not modified.
        """
        ftol = REFINE_FTOL if ftol is None else float(ftol)
        c = np.array(centers, float).reshape(-1, 3)
        r = np.array(radii, float).reshape(-1)
        n = len(r)
        rmin = 0.5 * self.h if rmin is None else float(rmin)
        x = np.concatenate([c.reshape(-1), np.maximum(r, rmin)])
        if not self.fits(x[: 3 * n].reshape(n, 3), x[3 * n:]):
            return c, r, self.iou(c, r)
        move = np.ones(4 * n)
        if free is not None:
            move[:] = 0.0
            free = np.asarray(free, int)
            for k in range(3):
                move[3 * free + k] = 1.0
            move[3 * n + free] = 1.0

        # the loop runs in one kernel (msm.fitting._kernels.column_refine): L-BFGS two-loop recursion
        # over the last ``memory`` (step, gradient change) pairs, Armijo backtracking (12 tries,
        # steps x 0.3), the memory dropped when a step fails or points uphill
        step0 = 0.05 * float(np.mean(r))
        x, f = K.column_refine(self.start, self.z, self.x0, self.y0, self.h, self.nx, self.ny, x, n, float(rim),
                               int(iters), int(memory), rmin, ftol, move, free is not None, step0)
        c, r = x[: 3 * n].reshape(n, 3), x[3 * n:]
        return c, r, (-float(f) if rim == 0.0 else self.iou(c, r))
