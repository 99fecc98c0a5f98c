"""Broad phase between sub-spheres of different bodies: a sorted cell list.

Every sub-sphere gets the integer cell of its centre on a uniform grid of
pitch ``h = 2 max(r) + skin``; the spheres are sorted by a linear cell key
``ix + nx (iy + ny iz)`` (stable sort, so ties keep their index order).  Two
spheres ``i``, ``j`` can only be closer than ``r_i + r_j + skin <= h`` if their
cells differ by at most one in each axis.  With one empty layer of cells
padded on every side, the three cells ``ix - 1 .. ix + 1`` of one ``(iy, iz)``
row have consecutive keys, so the spheres of those three cells form one
contiguous run of the sorted array: nine look-ups give all candidates of a
sphere (the "sorted grid" of Green 2010, *Particle simulation using CUDA*, and
jax-md's cell list, without hashing collisions).  A look-up is an O(1) read of
a dense cell-start table while the grid has at most ``max(8 S, 65536)``
cells, otherwise a binary search over the sorted keys (a body that flew far
away makes the grid sparse, never wrong).  Memory is O(S).

A pair ``(i, j)`` is reported when ``body[i] != body[j]`` and
``|x_i - x_j| < r_i + r_j + skin``.  Output is the pair list sorted
lexicographically with ``i < j``; it is the same for any thread count.

Two passes, race free (STYLE habit 4): pass 1 counts, per sphere ``i``, the
partners ``j > i``; an exclusive prefix sum gives each sphere its own slots;
pass 2 writes them.  The loops are ``prange`` loops, but the kernel is
compiled serial (``njit``, where ``prange`` is ``range``): on two cores a
parallel build did not gain (``benchmarks/bench_startup.py`` section 4
compiles a parallel twin to measure it again) and compiled slower.  The caller owns a fixed-capacity
buffer; if the pairs do not fit, the kernel reports the count it needs
(overflow) and writes nothing, and :func:`find_pairs` grows the buffer and
calls again (jax-md's neighbour-list contract).
"""
from __future__ import annotations

import numpy as np

from msm._jit import njit, numba_names

prange, = numba_names(globals(), "prange")  # numba's, bound lazily

__all__ = ["pair_kernel", "needs_rebuild_kernel", "find_pairs", "brute_force_pairs",
           "NeighborList"]

# Largest number of cells per axis; beyond it the cell grows (still exact).
_MAX_CELLS_AXIS = 1 << 20


@njit
def _bsearch_left(a, x):
    lo = 0
    hi = a.shape[0]
    while lo < hi:
        mid = (lo + hi) >> 1
        if a[mid] < x:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit
def _bsearch_right(a, x):
    lo = 0
    hi = a.shape[0]
    while lo < hi:
        mid = (lo + hi) >> 1
        if a[mid] <= x:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit
def _grid(positions, h):
    """Cell pitch per axis, origin and padded cell counts for ``positions``."""
    s = positions.shape[0]
    lo = np.empty(3)
    hi = np.empty(3)
    for k in range(3):
        lo[k] = positions[0, k]
        hi[k] = positions[0, k]
    for i in range(1, s):
        for k in range(3):
            v = positions[i, k]
            if v < lo[k]:
                lo[k] = v
            if v > hi[k]:
                hi[k] = v
    pitch = np.empty(3)
    n = np.empty(3, np.int64)
    for k in range(3):
        ext = hi[k] - lo[k]
        p = h
        if ext / p > _MAX_CELLS_AXIS - 8:  # keep keys in int64 (exact: bigger cells)
            p = ext / (_MAX_CELLS_AXIS - 8)
        pitch[k] = p
        n[k] = np.int64(ext / p) + 3  # one empty layer each side
    return lo, pitch, n


@njit
def _row_range(skeys, start, dense, kr):
    """Sorted-array run ``[a, b)`` of the cells with keys ``kr - 1 .. kr + 1``."""
    if dense:
        return start[kr - 1], start[kr + 2]
    return _bsearch_left(skeys, kr - 1), _bsearch_right(skeys, kr + 1)


@njit
def _partners(i, keys, nx, ny, skeys, start, dense, order, xs, rs, bs, positions, radii,
              body, skin, pairs, w, write):
    """Count (and, with ``write``, store from row ``w``) the partners ``j > i``."""
    c = 0
    ki = keys[i]
    xi = positions[i, 0]
    yi = positions[i, 1]
    zi = positions[i, 2]
    ri = radii[i] + skin
    bi = body[i]
    for dz in range(-1, 2):
        for dy in range(-1, 2):
            a, b = _row_range(skeys, start, dense, ki + nx * (dy + ny * dz))
            for p in range(a, b):
                if bs[p] == bi:
                    continue
                dx_ = xs[p, 0] - xi
                dy_ = xs[p, 1] - yi
                dz_ = xs[p, 2] - zi
                cut = ri + rs[p]
                if dx_ * dx_ + dy_ * dy_ + dz_ * dz_ < cut * cut:
                    j = order[p]
                    if j > i:
                        if write:
                            pairs[w + c, 0] = i
                            pairs[w + c, 1] = j
                        c += 1
    return c


@njit
def pair_kernel(positions, radii, body, skin, pairs, counts):
    """All pairs of sub-spheres of different bodies within ``r_i + r_j + skin``.

    Parameters
    ----------
    positions : (S, 3) float64, m, world frame
        Sub-sphere centres.
    radii : (S,) float64, m
    body : (S,) int64
        Body index of each sub-sphere; pairs within one body are never reported.
    skin : float, m
        Verlet margin added to the contact distance (``>= 0``).
    pairs : (cap, 2) int32, output
        Filled with the sorted pairs ``(i, j)``, ``i < j``, lexicographic order,
        in rows ``0 .. n_pairs - 1`` when ``n_pairs <= cap``; untouched otherwise.
    counts : (S + 1,) int64, output
        Exclusive prefix sum of per-sphere partner counts: sphere ``i`` owns rows
        ``counts[i]:counts[i + 1]`` (its partners ``j > i``), a CSR index.

    Returns
    -------
    n_pairs : int
        Number of pairs found.  ``n_pairs > pairs.shape[0]`` is the overflow
        flag: nothing was written; grow the buffer to at least ``n_pairs`` and
        call again.
    """
    s = positions.shape[0]
    counts[:] = 0
    if s < 2:
        return 0
    rmax = 0.0
    for i in range(s):
        if radii[i] > rmax:
            rmax = radii[i]
    h = 2.0 * rmax + skin
    lo, pitch, n = _grid(positions, h)
    nx = n[0]
    ny = n[1]
    keys = np.empty(s, np.int64)
    for i in prange(s):
        ix = np.int64((positions[i, 0] - lo[0]) / pitch[0]) + 1
        iy = np.int64((positions[i, 1] - lo[1]) / pitch[1]) + 1
        iz = np.int64((positions[i, 2] - lo[2]) / pitch[2]) + 1
        keys[i] = ix + nx * (iy + ny * iz)
    order = np.argsort(keys, kind="mergesort")
    skeys = np.empty(s, np.int64)
    xs = np.empty((s, 3))
    rs = np.empty(s)
    bs = np.empty(s, body.dtype)
    for p in prange(s):  # sorted copies: the inner loops read contiguous memory
        j = order[p]
        skeys[p] = keys[j]
        xs[p, 0] = positions[j, 0]
        xs[p, 1] = positions[j, 1]
        xs[p, 2] = positions[j, 2]
        rs[p] = radii[j]
        bs[p] = body[j]
    ncell = n[0] * n[1] * n[2]
    dense = ncell <= max(8 * s, 1 << 16)
    if dense:  # start[k] = first sorted position with key >= k
        start = np.empty(ncell + 1, np.int64)
        p = 0
        for k in range(ncell + 1):
            while p < s and skeys[p] < k:
                p += 1
            start[k] = p
    else:
        start = np.empty(1, np.int64)
    # pass 1: count partners j > i
    for p0 in prange(s):  # in cell order: neighbouring spheres share cache lines
        i = order[p0]
        counts[i + 1] = _partners(i, keys, nx, ny, skeys, start, dense, order, xs, rs, bs,
                                  positions, radii, body, skin, pairs, 0, False)
    for i in range(s):
        counts[i + 1] += counts[i]
    total = counts[s]
    if total > pairs.shape[0]:
        return total
    # pass 2: write into own slots, then sort the few partners of i
    for p0 in prange(s):
        i = order[p0]
        a0 = counts[i]
        w = a0 + _partners(i, keys, nx, ny, skeys, start, dense, order, xs, rs, bs,
                           positions, radii, body, skin, pairs, a0, True)
        for p in range(a0 + 1, w):
            v = pairs[p, 1]
            q = p - 1
            while q >= a0 and pairs[q, 1] > v:
                pairs[q + 1, 1] = pairs[q, 1]
                q -= 1
            pairs[q + 1, 1] = v
    return total


@njit
def needs_rebuild_kernel(positions, positions_at_build, skin):
    """``True`` when some sphere moved more than ``skin / 2`` since the build.

    Parameters
    ----------
    positions, positions_at_build : (S, 3) float64, m
    skin : float, m

    Notes
    -----
    With every sphere displaced by less than ``skin / 2`` no pair can have
    closed from beyond ``r_i + r_j + skin`` to contact, so the list built with
    that skin still holds every contact (Verlet 1967).
    """
    lim = 0.25 * skin * skin
    for i in range(positions.shape[0]):
        dx = positions[i, 0] - positions_at_build[i, 0]
        dy = positions[i, 1] - positions_at_build[i, 1]
        dz = positions[i, 2] - positions_at_build[i, 2]
        if dx * dx + dy * dy + dz * dz > lim:
            return True
    return False


def _check(positions, radii, body, skin):
    x = np.ascontiguousarray(positions, dtype=np.float64)
    r = np.ascontiguousarray(radii, dtype=np.float64)
    b = np.ascontiguousarray(body, dtype=np.int64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"positions must have shape (S, 3), got {x.shape}")
    if r.shape != (x.shape[0],) or b.shape != (x.shape[0],):
        raise ValueError(f"radii {r.shape} and body {b.shape} must both have shape ({x.shape[0]},)")
    if not np.all(np.isfinite(x)):
        raise ValueError("positions contain NaN or infinity (did the run blow up?)")
    if x.shape[0] and not (np.all(r > 0) and np.all(np.isfinite(r))):
        raise ValueError("radii must be positive and finite")
    if not (np.isfinite(skin) and skin >= 0):
        raise ValueError(f"skin must be a finite distance >= 0 m, got {skin!r}")
    if x.shape[0] >= np.iinfo(np.int32).max:
        raise ValueError("more than 2**31 spheres do not fit the int32 pair indices")
    return x, r, b, float(skin)


def find_pairs(positions, radii, body, skin=0.0, *, capacity=None, buffer=None):
    """Pairs of sub-spheres of different bodies within ``r_i + r_j + skin``.

    Parameters
    ----------
    positions : (S, 3) float, m;  radii : (S,) float, m;  body : (S,) int
    skin : float, m
    capacity : int, optional
        Initial buffer rows (default ``8 S``).
    buffer : (cap, 2) int32, optional
        A buffer to reuse; a larger one is allocated if it overflows.

    Returns
    -------
    pairs : (n, 2) int32
        Sorted rows ``(i, j)``, ``i < j`` (a view of the buffer).
    buffer : (cap, 2) int32
        The buffer used (keep it for the next call).
    """
    x, r, b, skin = _check(positions, radii, body, skin)
    s = x.shape[0]
    counts = np.zeros(s + 1, np.int64)
    if buffer is None:
        cap = int(capacity) if capacity is not None else max(16, 8 * s)
        buffer = np.empty((max(cap, 1), 2), np.int32)
    while True:
        n = int(pair_kernel(x, r, b, skin, buffer, counts))
        if n <= buffer.shape[0]:
            return buffer[:n], buffer
        buffer = np.empty((int(n * 1.25) + 16, 2), np.int32)  # overflow: grow, retry


class NeighborList:
    """A Verlet list of inter-body sub-sphere pairs, rebuilt when needed.

    Parameters
    ----------
    radii : (S,) float, m;  body : (S,) int
    skin : float, m
        Margin; the list stays valid until a sphere has moved ``skin / 2``.
    """

    def __init__(self, radii, body, skin: float, *, capacity=None):
        self.radii = np.ascontiguousarray(radii, np.float64)
        self.body = np.ascontiguousarray(body, np.int64)
        self.skin = float(skin)
        self.buffer = None if capacity is None else np.empty((int(capacity), 2), np.int32)
        self.reference = None
        self.pairs = np.empty((0, 2), np.int32)
        self.n_builds = 0

    def update(self, positions) -> np.ndarray:
        """Pairs valid for ``positions`` (S, 3), m; rebuilds only when needed."""
        x = np.ascontiguousarray(positions, np.float64)
        if self.reference is None or needs_rebuild_kernel(x, self.reference, self.skin):
            self.pairs, self.buffer = find_pairs(x, self.radii, self.body, self.skin,
                                                 buffer=self.buffer)
            self.reference = x.copy()
            self.n_builds += 1
        return self.pairs


def brute_force_pairs(positions, radii, body, skin=0.0) -> np.ndarray:
    """Slow, obviously correct O(S^2) numpy reference for :func:`find_pairs`."""
    x, r, b, skin = _check(positions, radii, body, skin)
    dx = x[None, :, 0] - x[:, None, 0]
    dy = x[None, :, 1] - x[:, None, 1]
    dz = x[None, :, 2] - x[:, None, 2]
    cut = (r[:, None] + skin) + r[None, :]
    ok = (dx * dx + dy * dy + dz * dz < cut * cut) & (b[:, None] != b[None, :])
    i, j = np.nonzero(np.triu(ok, 1))
    return np.stack([i, j], axis=1).astype(np.int32)


@njit(_nrt=False)
def _sphere_pairs_of_bodies(body_pairs, body_start, sph_first, positions, radii, skin, pairs):
    """Sub-sphere pairs of the body pairs ``body_pairs`` (n, 2), sorted ``a < b`` and
    lexicographically, with ``body_start`` (B + 1,) the CSR rows of each body's partners;
    written to ``pairs`` while they fit.  Returns the number of pairs."""
    n = 0
    cap = pairs.shape[0]
    for a in range(sph_first.shape[0] - 1):
        q0 = body_start[a]
        q1 = body_start[a + 1]
        if q0 == q1:
            continue
        for i in range(sph_first[a], sph_first[a + 1]):
            xi = positions[i, 0]
            yi = positions[i, 1]
            zi = positions[i, 2]
            ri = radii[i] + skin
            for q in range(q0, q1):
                b = body_pairs[q, 1]
                for j in range(sph_first[b], sph_first[b + 1]):
                    dx = positions[j, 0] - xi
                    dy = positions[j, 1] - yi
                    dz = positions[j, 2] - zi
                    cut = ri + radii[j]
                    if dx * dx + dy * dy + dz * dz < cut * cut:
                        if n < cap:
                            pairs[n, 0] = i
                            pairs[n, 1] = j
                        n += 1
    return n


def sphere_pairs_of_bodies(body_pairs, sph_first, positions, radii, skin=0.0, *, buffer=None):
    """The pairs of :func:`find_pairs` for spheres ordered by body, from the pairs of bodies
    whose bounding spheres are within ``reach_a + reach_b + skin`` (``find_pairs`` of the
    bodies): a sphere pair within ``r_i + r_j + skin`` lies inside such a body pair, so this
    tests only the ``n_a n_b`` sphere pairs of each body pair instead of the cell neighbours
    of every sphere (a pile of fruit: a tenth of the tests; the same list, in the same order).

    body_pairs : (n, 2) int, sorted rows ``(a, b)``, ``a < b`` (as ``find_pairs`` returns them);
    sph_first : (B + 1,) int, body ``a`` owns spheres ``sph_first[a]:sph_first[a + 1]``;
    positions (S, 3) m, radii (S,) m.  Returns (pairs (m, 2) int32, sorted, ``i < j``; the buffer).
    """
    bp = np.ascontiguousarray(body_pairs, np.int64).reshape(-1, 2)
    first = np.ascontiguousarray(sph_first, np.int64)
    B = first.shape[0] - 1
    start = np.zeros(B + 1, np.int64)
    np.cumsum(np.bincount(bp[:, 0], minlength=B), out=start[1:])
    x = np.ascontiguousarray(positions, np.float64)
    r = np.ascontiguousarray(radii, np.float64)
    if buffer is None:
        buffer = np.empty((max(16, 4 * x.shape[0]), 2), np.int32)
    while True:
        n = int(_sphere_pairs_of_bodies(bp, start, first, x, r, float(skin), buffer))
        if n <= buffer.shape[0]:
            return buffer[:n], buffer
        buffer = np.empty((int(n * 1.25) + 16, 2), np.int32)  # overflow: grow, retry
