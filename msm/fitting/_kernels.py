"""Numba kernels for fitting: column ray parity, union-of-spheres columns, soft-IoU loss.

All kernels are module-level functions of arrays and scalars (see
``msm._jit``).  Lengths are in whatever unit the caller uses (the fitting
code passes voxel units or metres consistently).

Columns
-------
A *column* is a vertical line ``(x, y)``.  A closed triangle mesh cuts it in
an even number of points; sorted, consecutive pairs are the inside intervals
(ray parity, exact for a watertight mesh).  A ball cuts it in one interval;
merged, the balls give the union's intervals.  Intersection and union
lengths per column are then exact in ``z``, so volumes and IoU carry only
the 2-D quadrature error of the ``(x, y)`` grid (the same idea as
:mod:`msm.massprops`).
"""
from __future__ import annotations

import numpy as np

from .._jit import njit
from ..dem.meshsurface import _tri_d2  # Ericson's point-triangle distance, one implementation
from ..massprops import merge_chord  # one merge of the balls on a column, shared


@njit
def column_hits(tris, x0, y0, h, nx, ny):
    """Where every column of a regular ``(x, y)`` grid crosses a triangle mesh.

    Parameters
    ----------
    tris : (m, 3, 3) float
        Triangle vertices.
    x0, y0 : float
        Position of column (0, 0).
    h : float
        Column spacing.
    nx, ny : int

    Returns
    -------
    start : (nx * ny + 1,) int64
        CSR offsets: the hits of column ``i * ny + j`` are ``z[start[k]:start[k + 1]]``.
    z : (total,) float
        Sorted hit heights per column.
    """
    m = tris.shape[0]
    counts = np.zeros(nx * ny + 1, np.int64)
    start = np.zeros(nx * ny + 1, np.int64)
    z = np.empty(0, np.float64)
    fill = np.zeros(nx * ny, np.int64)
    for pass_ in range(2):
        if pass_ == 1:
            for k in range(nx * ny):
                start[k + 1] = start[k] + counts[k]
            z = np.empty(start[nx * ny], np.float64)
            fill = start[:-1].copy()
        for t in range(m):
            ax = tris[t, 0, 0]
            ay = tris[t, 0, 1]
            bx = tris[t, 1, 0]
            by = tris[t, 1, 1]
            cx = tris[t, 2, 0]
            cy = tris[t, 2, 1]
            det = (by - cy) * (ax - cx) + (cx - bx) * (ay - cy)
            if det == 0.0:
                continue
            xmin = min(ax, min(bx, cx))
            xmax = max(ax, max(bx, cx))
            ymin = min(ay, min(by, cy))
            ymax = max(ay, max(by, cy))
            i0 = max(0, int(np.ceil((xmin - x0) / h)))
            i1 = min(nx - 1, int(np.floor((xmax - x0) / h)))
            j0 = max(0, int(np.ceil((ymin - y0) / h)))
            j1 = min(ny - 1, int(np.floor((ymax - y0) / h)))
            for i in range(i0, i1 + 1):
                px = x0 + i * h
                for j in range(j0, j1 + 1):
                    py = y0 + j * h
                    l1 = ((by - cy) * (px - cx) + (cx - bx) * (py - cy)) / det
                    l2 = ((cy - ay) * (px - cx) + (ax - cx) * (py - cy)) / det
                    l3 = 1.0 - l1 - l2
                    # half-open rule on edges so a ray through a shared edge counts once
                    if l1 < 0.0 or l2 < 0.0 or l3 < 0.0:
                        continue
                    if l1 == 0.0 or l2 == 0.0 or l3 == 0.0:
                        # exactly on an edge: nudge decision by a fixed tie-break direction
                        e = 1e-9 * h
                        qx = px + e
                        qy = py + 0.7548776662466927 * e
                        k1 = ((by - cy) * (qx - cx) + (cx - bx) * (qy - cy)) / det
                        k2 = ((cy - ay) * (qx - cx) + (ax - cx) * (qy - cy)) / det
                        if k1 < 0.0 or k2 < 0.0 or 1.0 - k1 - k2 < 0.0:
                            continue
                    k = i * ny + j
                    if pass_ == 0:
                        counts[k] += 1
                    else:
                        z[fill[k]] = l1 * tris[t, 0, 2] + l2 * tris[t, 1, 2] + l3 * tris[t, 2, 2]
                        fill[k] += 1
    for k in range(nx * ny):  # a column crosses a few facets: insertion sort (np.sort compiles a quicksort)
        for q in range(start[k] + 1, start[k + 1]):
            v = z[q]
            p = q - 1
            while p >= start[k] and z[p] > v:
                z[p + 1] = z[p]
                p -= 1
            z[p + 1] = v
    return start, z


@njit
def _overlap(a0, a1, b0, b1):
    lo = a0 if a0 > b0 else b0
    hi = a1 if a1 < b1 else b1
    return hi - lo if hi > lo else 0.0


@njit
def voxel_fractions(start, z, nx, ny, sub, z0, h, nz):
    """Inside fraction of each voxel from sub-column hits.

    The hits come from :func:`column_hits` on a grid of ``nx * sub`` by
    ``ny * sub`` sub-columns (spacing ``h / sub``, sub-column centres inside
    each voxel); the fraction of voxel ``(i, j, k)`` (centre height
    ``z0 + k h``) is the mean over its ``sub**2`` sub-columns of the inside
    length in ``[zc - h/2, zc + h/2]``, divided by ``h``.

    Returns
    -------
    (nx, ny, nz) float32 in [0, 1]
    """
    out = np.zeros((nx, ny, nz), np.float32)
    nys = ny * sub
    w = 1.0 / (sub * sub * h)
    for i in range(nx):
        for j in range(ny):
            for si in range(sub):
                for sj in range(sub):
                    c = (i * sub + si) * nys + (j * sub + sj)
                    a = start[c]
                    b = start[c + 1]
                    npair = (b - a) // 2
                    for p in range(npair):
                        za = z[a + 2 * p]
                        zb = z[a + 2 * p + 1]
                        k0 = max(0, int(np.floor((za - z0) / h + 0.5)))
                        k1 = min(nz - 1, int(np.floor((zb - z0) / h + 0.5)))
                        for k in range(k0, k1 + 1):
                            zc = z0 + k * h
                            out[i, j, k] += _overlap(za, zb, zc - 0.5 * h, zc + 0.5 * h) * w
    return out


@njit
def _inside_length(start, z):
    """Total inside length of all columns (times ``h**2``: the shape's column volume)."""
    total = 0.0
    for c in range(start.shape[0] - 1):
        for p in range((start[c + 1] - start[c]) // 2):
            total += z[start[c] + 2 * p + 1] - z[start[c] + 2 * p]
    return total


@njit
def _points_in(a, b, z0, h):
    """Number of grid heights ``z0 + k h`` in ``[a, b)``."""
    if b <= a:
        return 0.0
    return float(max(0, int(np.ceil((b - z0) / h)) - int(np.ceil((a - z0) / h))))


@njit
def _measure(a, b, z0, h, counting):
    """Length of ``[a, b]``, or with ``counting`` the grid heights in it."""
    if counting:
        return _points_in(a, b, z0, h)
    return b - a if b > a else 0.0


@njit
def _footprints(x0, y0, h, nx, ny, centers, radii):
    """Each ball's box of grid columns, rows ``boxes[0] <= i <= boxes[1]`` and columns
    ``boxes[2] <= j <= boxes[3]`` ((4, n) int, clipped to the grid: empty where one ends before it
    starts), and the sum of the boxes' widths in ``j`` (the most (ball, column) pairs of a row)."""
    n = radii.shape[0]
    boxes = np.empty((4, n), np.int64)
    width = 0
    for s in range(n):
        r = radii[s]
        boxes[0, s] = max(0, int(np.ceil((centers[s, 0] - r - x0) / h)))
        boxes[1, s] = min(nx - 1, int(np.floor((centers[s, 0] + r - x0) / h)))
        boxes[2, s] = max(0, int(np.ceil((centers[s, 1] - r - y0) / h)))
        boxes[3, s] = min(ny - 1, int(np.floor((centers[s, 1] + r - y0) / h)))
        width += max(0, boxes[3, s] - boxes[2, s] + 1)
    return boxes, width


@njit(inline="always")
def _disc_held(ws, wt, dy, dz, rst, wc2t):
    """Whether a ball's disc in a row's plane (radius ``ws``) lies in another ball's (radius ``wt``,
    centre ``(dy, dz)`` away; ``rst``: the sum of the balls' radii, ``wc2t``: the other's rim) with
    room to spare: ``e = |(dy, dz)| + w_s < W``, ``W = w_t - 1e-6 (r_s + r_t)``, and
    ``W^2 - e^2 > wc2_t (1 + 1e-9)``.

    Then on every column of the row the ball's chord (exact, or smoothed: shorter) lies inside the
    other's exact chord (``q_t >= wc2_t`` wherever the first has a chord), more than
    ``1e-6 (r_s + r_t)`` from its ends, far above the rounding of either chord (at most ``~4e-8 r``
    at a disc's rim): the row's unions, their ends and the ends' owners are those without it (see
    :func:`_drop_enclosed`).  Scalars only: an inlined kernel's array arguments cost a reference
    count each (two atomic calls per array per test: 18% of an N = 100 refinement's time).
    """
    if wt <= ws:
        return False
    e = np.sqrt(dy * dy + dz * dz) + ws
    big = wt - 1e-6 * rst
    return e < big and big * big - e * e > wc2t * (1.0 + 1e-9)


@njit
def _row_unions(i, px, y0, h, centers, radii, boxes, wc2s, fs, js, cnt, ball, ustart, ulo, uhi, uol, uoh):
    """The union's merged intervals on every column of row ``i`` (at ``x = px``).

    The balls over the row are taken in index order, each over the columns
    its disc ``q = r^2 - dx^2 - dy^2 > 0`` can reach (the row's chord of the
    disc, one column of margin; ``q`` is tested, computed as
    ``(r^2 - dx^2) - dy^2``, the same bits as :func:`~msm.massprops.half_chord`'s).
    A ball cuts ``cz -+ half``, ``half = sqrt(q)`` where ``q >= wc2s[s]`` and
    the smooth rim of :func:`smooth_half_chord` nearer the rim (``wc2s = 0``:
    the exact chords).  Column ``j``'s intervals are ``ulo[t], uhi[t]`` for
    ``ustart[j] <= t < ustart[j + 1]``, sorted, with the balls owning their
    ends in ``uol``, ``uoh``: what :func:`~msm.massprops.merge_chord` gives for
    the column's chords in index order, bit for bit.  Where the chords chain
    into one interval (nearly every column) its ends are the extreme chord
    ends, each owned by the first ball reaching it, as merge_chord leaves
    them: each column keeps the chain grown from its first chord, its ends
    and their owners (the chain's ends are the extreme ends of the chords
    that joined it), and the chords that miss the chain are tried again once
    all have come, a late one taking an end it ties with when it comes first
    in index order (a few comparisons per chord instead of merge_chord's
    insertions, six to eight times faster at 10 to 30 balls a column).  A
    column whose chords do not chain is merged by merge_chord.

    ``boxes`` is :func:`_footprints`'s ``(4, n)``; the rest is
    :func:`_row_scratch`'s.  Returns the number of intervals in the row.
    """
    n = radii.shape[0]
    ny = cnt.shape[0] - 1  # (cnt: spare room since the chains start from empty columns)
    qrow, lo, hi = fs[0], fs[1], fs[2]
    ja, jb, own_lo, own_hi = js[0], js[1], js[2], js[3]
    # per-column state: chords so far, the chain from the first chord and its ends' owners
    cl = fs[5, :ny]
    ch = fs[6, :ny]
    cl[:] = np.inf
    ch[:] = -np.inf
    ol = js[4, :ny]
    oh = js[5, :ny]
    bad = js[6, :ny]
    hv = fs[7, :ny]
    ma = uhi  # chords that missed their column's chain: (column, lower, upper, ball), in the output's room
    mb = ulo  # (at most the row's pairs) until the intervals are written
    mj = ball
    ms = uol
    nm = 0
    # the balls over the row, their discs' radii in the row's plane, and the widest disc
    wr = fs[8]
    held_in = js[7]  # the ball whose disc last held each ball's (-1: none yet)
    wide = -1
    for s in range(n):
        us = np.uint64(s)
        ja[us] = 1
        jb[us] = 0
        wr[us] = 0.0
        if i < boxes[0, us] or i > boxes[1, us]:
            continue
        dx = px - centers[us, 0]
        q0 = radii[us] * radii[us] - dx * dx
        qrow[us] = q0
        if q0 > 0.0:
            wr[us] = np.sqrt(q0)
            if wide < 0 or wr[us] > wr[wide]:
                wide = s
    for s in range(n):
        w = wr[s]
        if w <= 0.0:
            continue
        # a disc held in another one's changes no column of the row (see _disc_held): skipped
        t = held_in[s]
        if t >= 0 and t != s and _disc_held(w, wr[t], centers[s, 1] - centers[t, 1], centers[s, 2] - centers[t, 2],
                                            radii[s] + radii[t], wc2s[t]):
            continue
        t = wide
        if t != s and _disc_held(w, wr[t], centers[s, 1] - centers[t, 1], centers[s, 2] - centers[t, 2],
                                 radii[s] + radii[t], wc2s[t]):
            held_in[s] = wide
            continue
        q0 = qrow[s]
        ja[s] = max(boxes[2, s], int(np.floor((centers[s, 1] - w - y0) / h)))
        jb[s] = min(boxes[3, s], int(np.ceil((centers[s, 1] + w - y0) / h)))
        cy = centers[s, 1]
        cz = centers[s, 2]
        wc2 = wc2s[s]
        # the rim's divisors (unused without a rim: any positive number)
        wcd = np.sqrt(wc2) if wc2 > 0.0 else 1.0
        wc3 = wc2 * wcd if wc2 > 0.0 else 1.0
        # the half chords first: sqrt(q) in a loop the compiler vectorises, then the smooth rim (or 0
        # where q <= 0) on the columns where q < wc2, which are those at either end (q, rounded, falls
        # away from the centre's column on both sides), then the columns' state
        for j in range(ja[s], jb[s] + 1):
            u = np.uint64(j)  # an unsigned index: no wraparound test (j >= 0)
            dy = (y0 + j * h) - cy
            hv[u] = np.sqrt(q0 - dy * dy)
        jl = ja[s]
        while jl <= jb[s]:
            dy = (y0 + jl * h) - cy
            qq = q0 - dy * dy
            if qq >= wc2:
                break
            hv[np.uint64(jl)] = 1.5 * qq / wcd - 0.5 * qq * qq / wc3 if qq > 0.0 else 0.0
            jl += 1
        jr = jb[s]
        while jr > jl:
            dy = (y0 + jr * h) - cy
            qq = q0 - dy * dy
            if qq >= wc2:
                break
            hv[np.uint64(jr)] = 1.5 * qq / wcd - 0.5 * qq * qq / wc3 if qq > 0.0 else 0.0
            jr -= 1
        for j in range(ja[s], jb[s] + 1):
            u = np.uint64(j)
            half = hv[u]
            if half > 0.0:
                a = cz - half
                b = cz + half
                c0 = cl[u]
                c1 = ch[u]
                # joins the chain (the first chord starts it: an empty column's is (inf, -inf)), and
                # its ends may be the column's
                if (a <= c1 and b >= c0) or c1 == -np.inf:
                    if a < c0:
                        cl[u] = a
                        ol[u] = s
                    if b > c1:
                        ch[u] = b
                        oh[u] = s
                else:  # waits
                    ma[nm] = a
                    mb[nm] = b
                    mj[nm] = j
                    ms[nm] = s
                    nm += 1
    # the waiting chords tried again until none joins; one that joins late owns an end it ties
    # with when it comes first in index order (the owner is the first ball reaching the end)
    while nm > 0:
        left = 0
        for u in range(nm):
            j = mj[u]
            a = ma[u]
            b = mb[u]
            s = ms[u]
            if a <= ch[j] and b >= cl[j]:
                if a < cl[j] or (a == cl[j] and s < ol[j]):
                    cl[j] = a
                    ol[j] = s
                if b > ch[j] or (b == ch[j] and s < oh[j]):
                    ch[j] = b
                    oh[j] = s
            else:
                ma[left] = a
                mb[left] = b
                mj[left] = j
                ms[left] = s
                left += 1
        if left == nm:
            break
        nm = left
    bad[:] = 0
    for u in range(nm):
        bad[mj[u]] = 1
    pos = 0
    for j in range(ny):
        u = np.uint64(j)
        ustart[u] = pos
        if ch[u] == -np.inf:  # no chord
            continue
        if bad[u] == 0:
            up = np.uint64(pos)
            ulo[up] = cl[u]
            uhi[up] = ch[u]
            uol[up] = ol[u]
            uoh[up] = oh[u]
            pos += 1
            continue
        py = y0 + j * h
        m = 0
        for s in range(n):
            if j < ja[s] or j > jb[s]:
                continue
            dy = py - centers[s, 1]
            qq = qrow[s] - dy * dy
            if qq <= 0.0:
                continue
            wc2 = wc2s[s]
            if qq >= wc2:
                half = np.sqrt(qq)
            else:
                wc = np.sqrt(wc2)
                half = 1.5 * qq / wc - 0.5 * qq * qq / (wc2 * wc)
            if half > 0.0:
                m = merge_chord(lo, hi, own_lo, own_hi, m, centers[s, 2] - half, centers[s, 2] + half, s)
        for t in range(m):
            ulo[pos] = lo[t]
            uhi[pos] = hi[t]
            uol[pos] = own_lo[t]
            uoh[pos] = own_hi[t]
            pos += 1
    ustart[ny] = pos
    return pos


@njit
def _drop_enclosed(centers, radii, wc2s, boxes):
    """Empty the boxes of the balls that lie inside another ball with room to spare: their chords
    change no column's union, its ends or their owners, and they own no end (zero gradient).

    Ball ``s`` is dropped when ``d + r_s < R`` and ``R^2 - (d + r_s)^2 > wc2_t (1 + 1e-9)`` for a
    ball ``t``, ``d = |c_s - c_t|``, ``R = r_t (1 - 1e-6)``: every chord of ``s`` (exact, or
    smoothed, which is shorter) lies inside the exact chord of ``t`` on the same column (``t``'s
    ``q >= wc2_t`` wherever ``s`` has a chord), more than ``1e-6 r_t`` from its ends (a chord's
    rounding is at most ``~4e-8 r``, at its disc's rim).  The union
    of a column's chords, its ends and each end's owner (the first ball reaching it) are then those
    without ``s``, in the chained and in the merged case alike, so
    :func:`_row_unions` skips ``s`` and gives the same intervals bit for bit (balls buried in one
    big ball are common at N = 100: a sixth of the lemon's (ball, column) pairs).
    """
    n = radii.shape[0]
    for s in range(n):
        rs = radii[s]
        for t in range(n):
            rt = radii[t]
            if t == s or rt <= rs or boxes[0, t] > boxes[1, t]:  # a dropped ball holds none
                continue
            dx = centers[s, 0] - centers[t, 0]
            dy = centers[s, 1] - centers[t, 1]
            dz = centers[s, 2] - centers[t, 2]
            d2 = dx * dx + dy * dy + dz * dz
            gap = rt - rs
            if d2 >= gap * gap:
                continue
            e = np.sqrt(d2) + rs
            big = rt * (1.0 - 1e-6)
            if e < big and big * big - e * e > wc2s[t] * (1.0 + 1e-9):
                boxes[0, s] = 1
                boxes[1, s] = 0
                break


@njit
def _row_scratch(x0, y0, h, nx, ny, centers, radii, rim):
    """The arrays :func:`_row_unions` works in: boxes, ``wc2s = rim r h``, per-ball and per-column
    scratch, counts, and room for a row's (ball, column) pairs (missed chords, then the intervals)."""
    boxes, width = _footprints(x0, y0, h, nx, ny, centers, radii)
    n = radii.shape[0]
    nb = max(n, 1, ny)
    wc2s = np.zeros(max(n, 1))
    for s in range(n):
        wc2s[s] = rim * radii[s] * h
    _drop_enclosed(centers, radii, wc2s, boxes)
    cap = max(width, 1)
    js = np.empty((8, nb), np.int64)
    js[7] = -1
    return (boxes, wc2s, np.empty((9, nb)), js, np.zeros(ny + 1, np.int64),
            np.empty(cap, np.int64), np.zeros(ny + 1, np.int64), np.empty(cap), np.empty(cap),
            np.empty(cap, np.int64), np.empty(cap, np.int64))


@njit
def _column_sums(start, z, x0, y0, h, nx, ny, centers, radii, z0, counting):
    """Per-column measures of shape, union and intersection, summed (see the two callers).

    The union per column is :func:`_row_unions`'s, the intervals of
    :func:`~msm.massprops.column_union_intervals` bit for bit.
    """
    boxes, wc2s, fs, js, cnt, ball, ustart, ulo, uhi, uol, uoh = _row_scratch(x0, y0, h, nx, ny, centers, radii,
                                                                              0.0)
    vs = 0.0
    vu = 0.0
    vi = 0.0
    for i in range(nx):
        px = x0 + i * h
        _row_unions(i, px, y0, h, centers, radii, boxes, wc2s, fs, js, cnt, ball, ustart, ulo, uhi, uol, uoh)
        for j in range(ny):
            c = i * ny + j
            a = start[c]
            npair = (start[c + 1] - a) // 2
            for p in range(npair):
                vs += _measure(z[a + 2 * p], z[a + 2 * p + 1], z0, h, counting)
            for q in range(ustart[j], ustart[j + 1]):
                vu += _measure(ulo[q], uhi[q], z0, h, counting)
                for p in range(npair):
                    vi += _measure(max(z[a + 2 * p], ulo[q]), min(z[a + 2 * p + 1], uhi[q]), z0, h, counting)
    return vs, vu, vi


@njit
def column_overlap(start, z, x0, y0, h, nx, ny, centers, radii):
    """Exact-in-z volumes of shape, union of balls and their intersection.

    Returns (3,) float: shape volume, union volume, intersection volume
    (midpoint rule in ``x, y`` with cell area ``h**2``).
    """
    vs, vu, vi = _column_sums(start, z, x0, y0, h, nx, ny, centers, radii, 0.0, False)
    area = h * h
    return np.array([vs * area, vu * area, vi * area])


@njit
def column_voxel_counts(start, z, x0, y0, h, nx, ny, z0, centers, radii):
    """Voxel-centre counts of shape, union of balls and both, on a cubic grid of spacing ``h``.

    The voxel centres are ``(x0 + i h, y0 + j h, z0 + k h)``; a centre is in
    the shape by ray parity on its column and in the union if it is in a
    ball.  This is how voxel IoU figures of other tools are measured
    (inside tests at voxel centres), done per column with intervals.

    Returns (3,) float: shape, union, intersection counts.
    """
    vs, vu, vi = _column_sums(start, z, x0, y0, h, nx, ny, centers, radii, z0, True)
    return np.array([vs, vu, vi])


@njit
def _ball_d2(params, n, i, x, y, z, rmin):
    """Squared distance from ``(x, y, z)`` to the centre of ball ``i`` of packed ``params``, and its radius (at least ``rmin``)."""
    dx = x - params[3 * i]
    dy = y - params[3 * i + 1]
    dz = z - params[3 * i + 2]
    r = params[3 * n + i]
    return dx * dx + dy * dy + dz * dz, (r if r >= rmin else rmin)


@njit
def soft_union_loss(params, pts, target, weight, eps, rmin):
    """Soft symmetric-difference loss of a union of balls against a target.

    The union's soft occupancy at a point is ``u = 1 - prod_i (1 - s_i)``
    with ``s_i = sigmoid(-(|p - c_i| - r_i) / eps)`` (a "probabilistic
    union"); the loss is ``sum_p w_p (u_p - t_p)^2``, a smooth stand-in for
    the volume of the symmetric difference (which 1 - IoU is a monotone
    function of, at fixed shape volume).

    Parameters
    ----------
    params : (4 n,) float
        ``[c_0x, c_0y, c_0z, ..., r_0, ..., r_{n-1}]``: centres then radii.
    pts : (M, 3) float
    target : (M,) float32 in [0, 1]
        Inside fraction of the shape around each point.
    weight : (M,) float
    eps : float
        Sigmoid width.
    rmin : float
        Radii below this are treated as ``rmin`` (the optimiser bounds them too).

    Returns
    -------
    loss : float
    grad : (4 n,) float
    """
    n = params.shape[0] // 4
    grad = np.zeros(params.shape[0])
    loss = 0.0
    M = pts.shape[0]
    s = np.empty(n)
    dist = np.empty(n)
    near = np.empty(n, np.int64)
    cut = 6.0 * eps
    deep = -6.0 * eps
    for p in range(M):
        x = pts[p, 0]
        y = pts[p, 1]
        zz = pts[p, 2]
        q = 1.0  # prod (1 - s_i)
        m = 0
        saturated = False
        for i in range(n):
            d2, r = _ball_d2(params, n, i, x, y, zz, rmin)
            rc = r + cut
            if d2 > rc * rc:
                continue
            d = np.sqrt(d2)
            sd = d - r
            if sd < deep:
                saturated = True  # deep inside one ball: u = 1, no gradient
                break
            e = np.exp(sd / eps)
            si = 1.0 / (1.0 + e)
            s[m] = si
            dist[m] = d
            near[m] = i
            m += 1
            q *= e * si  # 1 - s_i = e / (1 + e)
        w = weight[p]
        if saturated:
            res = 1.0 - target[p]
            loss += w * res * res
            continue
        u = 1.0 - q
        res = u - target[p]
        loss += w * res * res
        if m == 0:
            continue
        g = 2.0 * w * res  # dL/du
        for a in range(m):
            i = near[a]
            si = s[a]
            # du/ds_i = prod_{j != i} (1 - s_j) = q / (1 - s_i);  ds_i/d(sd_i) = -s_i (1 - s_i) / eps
            gsd = -g * q * si / eps
            d = dist[a]
            if d > 1e-12:
                grad[3 * i] += gsd * (params[3 * i] - x) / d
                grad[3 * i + 1] += gsd * (params[3 * i + 1] - y) / d
                grad[3 * i + 2] += gsd * (params[3 * i + 2] - zz) / d
            if params[3 * n + i] >= rmin:
                grad[3 * n + i] -= gsd
    return loss, grad


@njit
def _k_reach(dj, r2):
    """The largest ``t >= 0`` with ``dj + t * t <= r2`` (``dj`` an integer <= ``r2``): the ball's reach
    along ``k`` on a ``(i, j)`` line, the same test as comparing each voxel."""
    t = int(np.sqrt(max(r2 - dj, 0.0)))
    while dj + (t + 1) * (t + 1) <= r2:
        t += 1
    while t > 0 and dj + t * t > r2:
        t -= 1
    return t


@njit
def ball_uncovered(covered, inside, ci, cj, ck, rv):
    """Number of inside, not yet covered voxels within ``rv`` voxels of (ci, cj, ck)."""
    nx, ny, nz = covered.shape
    r2 = rv * rv
    ir = int(np.ceil(rv))
    cnt = 0
    for i in range(max(0, ci - ir), min(nx, ci + ir + 1)):
        di = (i - ci) * (i - ci)
        for j in range(max(0, cj - ir), min(ny, cj + ir + 1)):
            dj = di + (j - cj) * (j - cj)
            if dj > r2:
                continue
            t = _k_reach(dj, r2)
            for k in range(max(0, ck - t), min(nz, ck + t + 1)):
                if inside[i, j, k] and not covered[i, j, k]:
                    cnt += 1
    return cnt


@njit
def ball_mark(covered, ci, cj, ck, rv):
    """Mark the voxels within ``rv`` voxels of (ci, cj, ck) covered."""
    nx, ny, nz = covered.shape
    r2 = rv * rv
    ir = int(np.ceil(rv))
    for i in range(max(0, ci - ir), min(nx, ci + ir + 1)):
        di = (i - ci) * (i - ci)
        for j in range(max(0, cj - ir), min(ny, cj + ir + 1)):
            dj = di + (j - cj) * (j - cj)
            if dj > r2:
                continue
            t = _k_reach(dj, r2)
            for k in range(max(0, ck - t), min(nz, ck + t + 1)):
                covered[i, j, k] = True


@njit
def _held_balls(params, n, rmin):
    """Which balls of packed ``params`` (radii at least ``rmin``) lie inside another one with room
    to spare ((n,) bool): ``|c_s - c_t| + r_s < r_t (1 - 1e-6)``.

    Such a ball is never the nearest to any point: ``|p - c_s| - r_s >= |p - c_t| - r_t + delta``
    (``delta = r_t - |c_s - c_t| - r_s > 1e-6 r_t``, far above the rounding of either distance), so
    in :func:`min_union_loss` it never wins a point, nor changes which of the others does (it
    can only hold a point for a while before its container, or a nearer ball, takes it) or
    their order: the result is that with it, bit for bit (at N = 100 the soft stages carry up to
    90 of 100 balls inside others).  A chain of them ends in a ball held by none.
    """
    held = np.zeros(n, np.bool_)
    for s in range(n):
        rs = params[3 * n + s]
        rs = rs if rs >= rmin else rmin
        for t in range(n):
            rt = params[3 * n + t]
            rt = rt if rt >= rmin else rmin
            if t == s or rt <= rs:
                continue
            dx = params[3 * s] - params[3 * t]
            dy = params[3 * s + 1] - params[3 * t + 1]
            dz = params[3 * s + 2] - params[3 * t + 2]
            d2 = dx * dx + dy * dy + dz * dz
            gap = rt - rs
            if d2 >= gap * gap:
                continue
            if np.sqrt(d2) + rs < rt * (1.0 - 1e-6):
                held[s] = True
                break
    return held


@njit
def min_union_loss(params, pts, target, weight, bstart, bcen, brad, eps, rmin):
    """Soft symmetric-difference loss with the exact union distance.

    The union's signed distance outside is ``d(p) = min_i (|p - c_i| - r_i)``
    (a lower bound in magnitude inside); its soft occupancy is
    ``u = sigmoid(-d / eps)`` and the loss ``sum_p w_p (u_p - t_p)^2``.
    Unlike a product of per-ball sigmoids this has no bias where several
    balls meet the surface (overlaps count once, as in the true union);
    the gradient goes to the ball nearest each point.

    The points come in blocks: block ``b`` holds points
    ``bstart[b]:bstart[b + 1]``, all within ``brad[b]`` of ``bcen[b]``.  A
    ball that cannot be the nearest to any point of the block is skipped
    there, and a block wholly deeper than ``6 eps`` inside or
    outside the union adds its constant without a look at its points, so the
    result is that of the plain loop over all points and balls (one block of
    radius ``inf`` is that loop).

    Parameters and returns as :func:`soft_union_loss`, plus the blocks.
    """
    n = params.shape[0] // 4
    grad = np.zeros(params.shape[0])
    loss = 0.0
    cut = 6.0 * eps
    lo = np.empty(n)
    sdv = np.empty(n)
    cand = np.empty(n, np.int64)
    kx = np.empty(n)  # the block's candidates' centres and radii (at least rmin), contiguous
    ky = np.empty(n)
    kz = np.empty(n)
    kr = np.empty(n)
    big = 0
    for b in range(bstart.shape[0] - 1):
        big = max(big, bstart[b + 1] - bstart[b])
    vbest = np.empty(big)
    px_ = np.empty(big)
    py_ = np.empty(big)
    pz_ = np.empty(big)
    vib = np.empty(big, np.int64)
    vbd = np.empty(big)
    held = _held_balls(params, n, rmin)
    for b in range(bstart.shape[0] - 1):
        rho = brad[b]
        up = np.inf
        low = np.inf
        for i in range(n):  # branch-free, so vectorised; then the bounds
            d2, r = _ball_d2(params, n, i, bcen[b, 0], bcen[b, 1], bcen[b, 2], rmin)
            sdv[i] = np.sqrt(d2) - r
        for i in range(n):
            sd = sdv[i]
            lo[i] = sd - rho
            if sd + rho < up:
                up = sd + rho  # no point of the block is farther than this from the union
            if sd - rho < low:
                low = sd - rho
        p0 = bstart[b]
        p1 = bstart[b + 1]
        if up < -cut or low > cut:  # the whole block deep inside or far outside: constant
            t_in = 1.0 if up < -cut else 0.0
            for p in range(p0, p1):
                res = t_in - target[p]
                loss += weight[p] * res * res
            continue
        m = 0
        for i in range(n):
            if lo[i] <= up:
                cand[m] = i
                m += 1
                if lo[i] < lo[cand[0]]:  # the nearest ball first: its distance prunes the others sooner
                    cand[m - 1] = cand[0]
                    cand[0] = i
        m2 = 0  # without the balls held inside another (never the nearest), the others' order kept
        for a in range(m):
            i = cand[a]
            cand[m2] = i
            m2 += not held[i]
        m = m2
        for a in range(m):
            i = cand[a]
            kx[a] = params[3 * i]
            ky[a] = params[3 * i + 1]
            kz[a] = params[3 * i + 2]
            rr = params[3 * n + i]
            kr[a] = rr if rr >= rmin else rmin
        npb = p1 - p0
        for q in range(npb):
            vbest[q] = np.inf
            vib[q] = -1
            vbd[q] = 0.0
            px_[q] = pts[p0 + q, 0]
            py_[q] = pts[p0 + q, 1]
            pz_[q] = pts[p0 + q, 2]
        # candidate by candidate over the block's points (the point's coordinates copied apart, the
        # tests as selects: a loop the compiler vectorises), the nearest ball of each point found with
        # the same tests in the same order as a loop over its candidates (1.3 to 1.9x faster)
        for a in range(m):
            i = cand[a]
            cx = kx[a]
            cy = ky[a]
            cz = kz[a]
            r = kr[a]
            for q in range(npb):
                ex = px_[q] - cx  # _ball_d2's arithmetic
                ey = py_[q] - cy
                ez = pz_[q] - cz
                d2 = ex * ex + ey * ey + ez * ez
                b0 = vbest[q]
                lim = b0 + r
                d = np.sqrt(d2)
                sd = d - r
                # |p - c| - r < best  <=>  d2 < (best + r)^2 when best + r > 0 (the pruning of one point's loop)
                take = (sd < b0) & ((lim <= 0.0) | (d2 < lim * lim))
                vbest[q] = sd if take else b0
                vib[q] = i if take else vib[q]
                vbd[q] = d if take else vbd[q]
        for p in range(p0, p1):
            x = pts[p, 0]
            y = pts[p, 1]
            zz = pts[p, 2]
            best = vbest[p - p0]
            ib = vib[p - p0]
            bd = vbd[p - p0]
            w = weight[p]
            if best > cut:
                res = -target[p]
                loss += w * res * res
                continue
            if best < -cut:
                res = 1.0 - target[p]
                loss += w * res * res
                continue
            u = 1.0 / (1.0 + np.exp(best / eps))
            res = u - target[p]
            loss += w * res * res
            gsd = 2.0 * w * res * (-u * (1.0 - u) / eps)
            i = ib
            if bd > 1e-12:
                grad[3 * i] += gsd * (params[3 * i] - x) / bd
                grad[3 * i + 1] += gsd * (params[3 * i + 1] - y) / bd
                grad[3 * i + 2] += gsd * (params[3 * i + 2] - zz) / bd
            if params[3 * n + i] >= rmin:
                grad[3 * n + i] -= gsd
    return loss, grad


@njit
def smooth_half_chord(px, py, centers, radii, s, wc2):
    """Half chord of ball ``s`` on the column ``(px, py)`` with a smooth rim, and its derivative in ``q``.

    With ``q = r^2 - dx^2 - dy^2`` the half chord is ``sqrt(q)`` where
    ``q >= wc2`` and, nearer the rim, the quadratic in ``q`` that meets it
    with the same slope and is 0 at ``q = 0``.  The exact chord has an
    infinite slope at the rim, so a sum over columns of exact chords is
    dominated by the few columns that happen to lie nearest the rims: its
    derivative is noise where the union's surface runs along the columns.
    The smooth rim has a bounded slope, so the column volume is a function
    whose gradient is exact.  It takes ``(pi / 6) wc^3`` from each ball
    (``wc2 = 0.5 r h``: 0.14% of a ball of 10 columns' radius).
    Returns ``(half, d half / d q)``; ``(0, 0)`` off the footprint.
    """
    dx = px - centers[s, 0]
    dy = py - centers[s, 1]
    return _smooth_half(radii[s] * radii[s] - dx * dx - dy * dy, wc2)


@njit(inline="always")
def _smooth_half(q, wc2):
    """:func:`smooth_half_chord` of ``q = r^2 - dx^2 - dy^2`` (scalars: see :func:`_disc_held`)."""
    if q <= 0.0:
        return 0.0, 0.0
    if q >= wc2:
        w = np.sqrt(q)
        return w, 0.5 / w
    wc = np.sqrt(wc2)
    return 1.5 * q / wc - 0.5 * q * q / (wc2 * wc), 1.5 / wc - q / (wc2 * wc)


# ---------------------------------------------------------------- exact-IoU gradient
@njit
def column_iou_grad(start, z, x0, y0, h, nx, ny, centers, radii, rim=0.0):
    """Column volumes of shape, union and intersection, and the gradients of the last two.

    The volumes are those of :func:`column_overlap` (exact in ``z``, midpoint
    rule in ``x, y``) but for the rims of the balls, which are smoothed
    (:func:`smooth_half_chord`, ``wc2 = rim r h``) so that the volumes are
    a function whose gradient this is, not a noisy sum dominated by the
    columns nearest the rims.  With ``rim = 0`` the chords are exact and
    the gradient is that of the continuous volume instead: ``1 / w`` capped
    at its mean over the rim cell, ``sqrt(2 / (r h))``, and the
    ``0.35 sqrt(h / r)`` part of the rim that the columns miss restored
    (``dV/dr`` of a lone ball is ``4 pi r^2`` within about 1% for
    ``r >= 10 h``).  That gradient is better for few balls, the smooth rim
    for many, where the L-BFGS steps stall on the noise of the exact
    chords.  The derivatives with respect to a ball's
    centre and radius come from the chord ends the ball owns: on a column
    at horizontal offset ``(dx, dy)`` from the centre the chord is
    ``cz -+ w(q)``, ``q = r^2 - dx^2 - dy^2``, so a union end moves by
    ``-+2 w'(q) (dx, dy)``, ``1`` and ``-+2 w'(q) r`` per unit change of
    ``(cx, cy), cz, r``; an end counts for the intersection when it lies
    inside the shape.

    The union per column is :func:`_row_unions`'s (balls binned by row and
    column, so the cost is the footprint area of the balls, not ``n`` times
    the columns; one interval found by comparisons where the chords chain).

    Returns
    -------
    vs, vu, vi : float
        Shape, union and intersection volumes (unit^3).
    gu, gi : (n, 4) float
        d vu and d vi with respect to ``(cx, cy, cz, r)`` of each ball (unit^2).
    """
    return _iou_grad(start, z, x0, y0, h, nx, ny, centers, radii, rim, _inside_length(start, z))


@njit
def _iou_grad(start, z, x0, y0, h, nx, ny, centers, radii, rim, vs):
    """:func:`column_iou_grad`'s body (called from Python through that kernel, from numba here: a
    kernel built ahead of time is not a dispatcher another kernel can call); ``vs``: the shape's
    :func:`_inside_length` (the same on every call of a refinement)."""
    n = radii.shape[0]
    boxes, wc2s, fs, js, cnt, ball, ustart, ulo, uhi, uol, uoh = _row_scratch(x0, y0, h, nx, ny, centers, radii,
                                                                              rim)
    gu = np.zeros((n, 4))
    gi = np.zeros((n, 4))
    vu = 0.0
    vi = 0.0
    for i in range(nx):
        px = x0 + i * h
        # the union's intervals on the row's columns (smoothed rims with rim > 0), with the balls owning
        # each end
        if _row_unions(i, px, y0, h, centers, radii, boxes, wc2s, fs, js, cnt, ball, ustart, ulo, uhi, uol,
                       uoh) == 0:
            continue
        for j in range(ny):
            # unsigned indices (all >= 0): no wraparound tests in the loops
            uj = np.uint64(j)
            if ustart[uj + 1] == ustart[uj]:
                continue
            py = y0 + j * h
            c = np.uint64(i * ny + j)
            a0 = np.uint64(start[c])
            npair = (start[c + 1] - start[c]) // 2
            for q in range(ustart[uj], ustart[uj + 1]):
                uq = np.uint64(q)
                lo = ulo[uq]
                hi = uhi[uq]
                vu += hi - lo
                in_lo = False
                in_hi = False
                for p in range(npair):
                    za = z[a0 + np.uint64(2 * p)]
                    zb = z[a0 + np.uint64(2 * p + 1)]
                    vi += _overlap(za, zb, lo, hi)
                    if za < lo < zb:
                        in_lo = True
                    if za < hi < zb:
                        in_hi = True
                for e in range(2):
                    s = np.uint64(uol[uq] if e == 0 else uoh[uq])
                    dx = px - centers[s, 0]
                    dy = py - centers[s, 1]
                    r = radii[s]
                    if rim > 0.0:
                        iw = 2.0 * _smooth_half(r * r - dx * dx - dy * dy, rim * r * h)[1]
                    else:
                        w = np.sqrt(max(r * r - dx * dx - dy * dy, 0.0))
                        iw = 1.0 / (max(w, np.sqrt(0.5 * r * h)) * (1.0 - 0.35 * np.sqrt(min(h / r, 1.0))))
                    # d length / d end (-1 low, +1 high) times d end / d(cx, cy, cz, r)
                    g0 = dx * iw
                    g1 = dy * iw
                    g2 = -1.0 if e == 0 else 1.0
                    g3 = r * iw
                    gu[s, 0] += g0
                    gu[s, 1] += g1
                    gu[s, 2] += g2
                    gu[s, 3] += g3
                    if in_lo if e == 0 else in_hi:
                        gi[s, 0] += g0
                        gi[s, 1] += g1
                        gi[s, 2] += g2
                        gi[s, 3] += g3
    area = h * h
    return vs * area, vu * area, vi * area, gu * area, gi * area


@njit
def _minus_iou_grad(start, z, x0, y0, h, nx, ny, x, n, rim, move, free, vs):
    """Minus the column IoU and its gradient for packed ``x = (centres.ravel(), radii)`` (times
    ``move`` where ``free``), as :meth:`msm.fitting.methods.ColumnGrid.value_and_grad` computes
    them from :func:`column_iou_grad` (the same operations in the same order: the same bits)."""
    c = x[: 3 * n].reshape((n, 3))
    r = x[3 * n:].copy()
    vs, vu, vi, gu, gi = _iou_grad(start, z, x0, y0, h, nx, ny, c, r, rim, vs)
    d = vs + vu - vi
    su = vs + vu
    dd = d * d
    g = np.empty(4 * n)
    for s in range(n):
        for k in range(3):
            g[3 * s + k] = -((gi[s, k] * su - vi * gu[s, k]) / dd)
        g[3 * n + s] = -((gi[s, 3] * su - vi * gu[s, 3]) / dd)
    if free:
        for k in range(4 * n):
            g[k] = g[k] * move[k]
    return -vi / d, g


@njit
def _on_grid(x, n, x0, y0, xmax, ymax):
    """Whether every ball of packed ``x`` has its footprint on the columns (ColumnGrid.fits)."""
    for s in range(n):
        cx = x[3 * s]
        cy = x[3 * s + 1]
        r = x[3 * n + s]
        if not (cx - r >= x0 and cy - r >= y0 and cx + r <= xmax and cy + r <= ymax):
            return False
    return True


@njit
def column_refine(start, z, x0, y0, h, nx, ny, x, n, rim, iters, memory, rmin, ftol, move, free, step0):
    """L-BFGS with Armijo backtracking on minus the column IoU (:func:`column_iou_grad`), the loop
    of :meth:`msm.fitting.methods.ColumnGrid.refine` (see there) in one kernel: the same steps,
    products and tests in the same order, the dot products BLAS's ``ddot`` as numpy's ``@`` (the
    same bits), so that the Python loop's 0.3 to 0.5 CPU s of an N = 100 fit (the two-loop
    recursion over up to 50 pairs a step, numpy calls) goes.

    ``x``: packed ``(centres.ravel(), radii)`` on the grid, radii at least ``rmin`` (not
    modified); ``move``: 1 for the coordinates that move, 0 for those held (used where
    ``free``); ``step0``: the first step's length.  Returns the last ``x`` and its value (minus
    the IoU, smoothed where ``rim > 0``).
    """
    m4 = 4 * n
    xmax = x0 + (nx - 1) * h
    ymax = y0 + (ny - 1) * h
    x = x.copy()
    vs = _inside_length(start, z)  # the shape's, once
    f, g = _minus_iou_grad(start, z, x0, y0, h, nx, ny, x, n, rim, move, free, vs)
    S = np.empty((memory + 1, m4))
    Y = np.empty((memory + 1, m4))
    YS = np.empty(memory + 1)
    alpha = np.empty(memory + 1)
    head = 0  # the oldest pair's row; rows head, head + 1, ... (mod memory + 1) oldest to newest
    npair = 0
    q = np.empty(m4)
    d = np.empty(m4)
    xn = np.empty(m4)
    stall = 0
    for _ in range(iters):
        q[:] = g  # the two-loop recursion
        for k in range(npair - 1, -1, -1):
            row = (head + k) % (memory + 1)
            a = np.dot(S[row], q) / YS[row]
            alpha[k] = a
            for i in range(m4):
                q[i] -= a * Y[row, i]
        if npair > 0:
            row = (head + npair - 1) % (memory + 1)
            sc = np.dot(S[row], Y[row]) / np.dot(Y[row], Y[row])
        else:
            sc = step0 / (np.abs(g).max() + 1e-300)
        for i in range(m4):
            q[i] *= sc
        for k in range(npair):
            row = (head + k) % (memory + 1)
            b = alpha[k] - np.dot(Y[row], q) / YS[row]
            for i in range(m4):
                q[i] += b * S[row, i]
        for i in range(m4):
            d[i] = -q[i]
        gd = np.dot(g, d)
        if gd >= 0.0:
            npair = 0
            head = 0
            gmax = np.abs(g).max() + 1e-300
            for i in range(m4):
                d[i] = -g[i] * step0 / gmax
            gd = np.dot(g, d)
        t = 1.0
        found = False
        for _try in range(12):
            for i in range(m4):
                xn[i] = x[i] + t * d[i]
            for i in range(3 * n, m4):
                if xn[i] < rmin:  # noqa: PLR1730 (np.maximum's: a NaN stays)
                    xn[i] = rmin
            if _on_grid(xn, n, x0, y0, xmax, ymax):
                fn, gn = _minus_iou_grad(start, z, x0, y0, h, nx, ny, xn, n, rim, move, free, vs)
                if fn <= f + 1e-4 * t * gd:
                    found = True
                    break
            t *= 0.3
        if not found:
            if npair == 0:
                break
            npair = 0
            head = 0
            continue
        row = (head + npair) % (memory + 1)
        for i in range(m4):
            S[row, i] = xn[i] - x[i]
            Y[row, i] = gn[i] - g[i]
        sy = np.dot(S[row], Y[row])
        if sy > 1e-12 * np.sqrt(np.dot(S[row], S[row])) * np.sqrt(np.dot(Y[row], Y[row])):
            YS[row] = np.dot(Y[row], S[row])
            npair += 1
            if npair > memory:
                head = (head + 1) % (memory + 1)
                npair -= 1
        stall = stall + 1 if f - fn < ftol * abs(f) else 0
        x[:] = xn
        f = fn
        g = gn
        if stall >= 5:
            break
    return x, f


@njit(inline="always")
def _keep_open(order, jb, j, na):
    """Drop from ``order[:na]`` the balls whose last column ``jb`` is before column ``j`` (in
    place, the order kept); returns how many are left."""
    k2 = 0
    for k in range(na):
        t = order[k]
        order[k2] = t
        k2 += jb[t] >= j
    return k2


@njit(inline="always")
def _insert_sorted(keys, ids, n, key, idv):
    """Insert ``key`` (with ``idv``) into the sorted ``keys[:n]`` (``ids[:n]`` alongside), after
    the equal keys: one step of an insertion sort."""
    q = n
    while q > 0 and keys[q - 1] > key:
        keys[q] = keys[q - 1]
        ids[q] = ids[q - 1]
        q -= 1
    keys[q] = key
    ids[q] = idv


@njit(inline="always")
def _resort(order, keys, rcz, hv, sign, na):
    """Sort ``order[:na]`` by chord end ``rcz + sign hv`` (lower ends: ``sign`` -1, upper: +1),
    the ends into ``keys``, by insertion from the last column's order (nearly sorted: few moves)."""
    for k in range(na):
        t = order[k]
        _insert_sorted(keys, order, k, rcz[t] + sign * hv[t], t)


@njit(inline="always")
def _column_gaps(start, z, c, j, lz, ls, uz, us, ml, mu, rg, rgi, rid, rcol, rz, m):
    """Column ``c``'s sweep over its chords' ends in order (lower ``lz[:ml]``, upper ``uz[:mu]``,
    the balls' ids ``ls``, ``us``): its gaps of positive length from ``m`` on (length, part
    inside the shape, the sole ball covering it or -1, and ``j``); returns the new ``m``."""
    lz[ml] = np.inf
    a0 = start[c]
    npair = (start[c + 1] - a0) // 2
    a = 0
    b = 0
    count = 0
    ids = 0
    za = 0.0
    for q in range(2 * mu):  # the ends merged upwards (lower first at a tie), the gaps below each
        lower = lz[a] <= uz[b]
        zb = lz[a] if lower else uz[b]
        gap = zb - za
        if (count > 0) & (gap > 0.0):
            inside = 0.0
            for p in range(npair):
                inside += _overlap(z[a0 + 2 * p], z[a0 + 2 * p + 1], za, zb)
            rg[m] = gap
            rgi[m] = inside
            rid[m] = ids if count == 1 else -1
            rcol[m] = j
            rz[m, 0] = za
            rz[m, 1] = zb
            m += 1
        la = ls[a]
        ub = us[b]
        count += 1 if lower else -1
        ids += la if lower else -ub
        a += 1 if lower else 0
        b += 0 if lower else 1
        za = zb
    return m


@njit
def _unique_column(i, j, start, z, y0, h, ny, centers, rlist, rq0, ra, rb, nr, lz, ls, uz, us, rg, rgi, rid, rcol, rz,
                   m):
    """Column ``(i, j)``'s gaps as :func:`_unique_row` finds them (the same chords, ends and
    tests; its ends sorted afresh: the order of ends at one height changes no gap), from the
    balls that reach row ``i`` (:func:`_row_balls`); returns the new ``m``."""
    py = y0 + j * h
    ml = 0
    for k in range(nr):
        if j < ra[k] or j > rb[k]:
            continue
        s = rlist[k]
        dy = py - centers[s, 1]
        d2 = rq0[k] - dy * dy
        hv = np.sqrt(d2) if d2 > 0.0 else 0.0
        if not hv > 0.0:
            continue
        lo = centers[s, 2] + -1.0 * hv
        hi = centers[s, 2] + 1.0 * hv
        _insert_sorted(lz, ls, ml, lo, s)  # insertion by end (ids with them)
        _insert_sorted(uz, us, ml, hi, s)
        ml += 1
    if ml == 0:
        return m
    return _column_gaps(start, z, i * ny + j, j, lz, ls, uz, us, ml, ml, rg, rgi, rid, rcol, rz, m)


@njit
def _unique_scratch(n, ny):
    """:func:`_unique_row`'s work arrays for ``n`` balls and ``ny`` columns a row, and its gap
    records (at most two gaps a ball and column)."""
    nb = max(n, 1)
    # per ball over the row (index t): id, centre y and z, r^2 - dx^2, first and last column
    rs = np.empty(nb, np.int64)
    rcy = np.empty(nb)
    rcz = np.empty(nb)
    q0s = np.empty(nb)
    ja = np.empty(nb, np.int64)
    jb = np.empty(nb, np.int64)
    hv = np.empty(nb)  # the half chord on the current column
    al = np.empty(nb, np.int64)  # the active balls by lower end, and those ends
    lk = np.empty(nb)
    au = np.empty(nb, np.int64)  # by upper end
    uk = np.empty(nb)
    lz = np.empty(nb + 1)  # the column's chords' ends in order (ids), with a sentinel lower end
    ls = np.empty(nb + 1, np.int64)
    uz = np.empty(nb + 1)
    us = np.empty(nb + 1, np.int64)
    rg = np.empty(2 * nb * ny)  # the row's gaps of positive length: length, part inside, sole ball or -1
    rgi = np.empty(2 * nb * ny)
    rid = np.empty(2 * nb * ny, np.int64)
    rcol = np.empty(2 * nb * ny, np.int64)
    rz = np.empty((2 * nb * ny, 2))  # and its ends
    return rs, rcy, rcz, q0s, ja, jb, hv, al, lk, au, uk, lz, ls, uz, us, rg, rgi, rid, rcol, rz


@njit
def _unique_row(i, start, z, x0, y0, h, ny, centers, radii, rs, rcy, rcz, q0s, ja, jb, hv, al, lk, au, uk, lz, ls,
                uz, us, rg, rgi, rid, rcol, rz):
    """Row ``i`` of :func:`column_unique`'s sweep: its gaps of positive length, column by column
    upwards, into ``rg`` (length), ``rgi`` (part inside the shape), ``rid`` (the sole ball over
    the gap, or -1 where several are), ``rcol`` (the column) and ``rz`` (its ends); returns how many (what :func:`column_unique` and
    :func:`park_buried` sum, in this order)."""
    px = x0 + i * h
    m = 0
    nr = _row_balls(px, y0, h, ny, centers, radii, rs, q0s, ja, jb)
    for t in range(nr):
        rcy[t] = centers[rs[t], 1]
        rcz[t] = centers[rs[t], 2]
    if nr == 0:
        return 0
    enter = np.argsort(ja[:nr])
    ne = 0
    na = 0
    for j in range(ny):
        if na > 0:  # the balls whose columns ended leave both orders
            _keep_open(al, jb, j, na)
            na = _keep_open(au, jb, j, na)
        while ne < nr and ja[enter[ne]] == j:
            al[na] = enter[ne]
            au[na] = enter[ne]
            na += 1
            ne += 1
        if na == 0:
            if ne >= nr:
                break
            continue
        py = y0 + j * h
        for k in range(na):
            t = al[k]
            dy = py - rcy[t]
            d2 = q0s[t] - dy * dy
            hv[t] = np.sqrt(d2) if d2 > 0.0 else 0.0
        _resort(al, lk, rcz, hv, -1.0, na)  # insertion sorts from the last column's orders
        _resort(au, uk, rcz, hv, 1.0, na)
        ml = 0  # the chords the column cuts (half > 0)
        for k in range(na):
            t = al[k]
            lz[ml] = lk[k]
            ls[ml] = rs[t]
            ml += hv[t] > 0.0
        mu = 0
        for k in range(na):
            t = au[k]
            uz[mu] = uk[k]
            us[mu] = rs[t]
            mu += hv[t] > 0.0
        if mu == 0:
            continue
        m = _column_gaps(start, z, i * ny + j, j, lz, ls, uz, us, ml, mu, rg, rgi, rid, rcol, rz, m)
    return m


@njit
def column_unique(start, z, x0, y0, h, nx, ny, centers, radii):
    """Column volumes and, per ball, the union volume only it covers (and its part inside the shape).

    Removing ball ``s`` takes ``uu[s]`` from the union and ``ui[s]`` from the
    intersection, so the IoU without it is
    ``(vi - ui[s]) / (vs + vu - uu[s] - vi + ui[s])``: every ball's
    contribution in one pass over the columns (a sweep over the chord ends
    with a cover count; where the count is one, the sum of the covering ids
    is the sole ball's id).

    Row by row, the balls whose disc reaches the row (``q0 = r^2 - dx^2 > 0``)
    are active over the columns their row chord's box holds (one column of
    margin each side), entering and leaving as ``j`` goes up.  The active
    balls' lower and upper chord ends are kept in two orders carried from
    column to column: the next column's ends are nearly in the same order,
    so the insertion sort that restores it moves few of them (the previous
    kernel sorted each column's ends afresh, most of its time).  A ball's
    chord ``sqrt(q0 - dy^2)`` is :func:`~msm.massprops.half_chord`'s, bit for
    bit; those that miss the column (``half = 0``) stay in the orders but
    are left out of the sweep.  Only the gaps of positive length between
    ends count, each with the cover count and id sum of all the ends below
    it, so the order of ends at the same height changes nothing; the sweep
    adds its gaps in the same order as before (column by column, upwards),
    the zero gaps as ``+ 0.0`` (no change to a sum of non-negative lengths):
    the volumes are the previous kernel's bit for bit (N = 100 parking
    layouts: 13 -> 7 ms a call).

    Returns
    -------
    vs, vu, vi : float;  uu, ui : (n,) float (unit^3)
    """
    n = radii.shape[0]
    uu = np.zeros(n)
    ui = np.zeros(n)
    vs = _inside_length(start, z)
    vu = 0.0
    vi = 0.0
    sc = _unique_scratch(n, ny)
    rg, rgi, rid = sc[15], sc[16], sc[17]
    for i in range(nx):
        m = _unique_row(i, start, z, x0, y0, h, ny, centers, radii, *sc)
        for k in range(m):  # vu, vi, uu, ui as the sweep added them (its gaps of zero length added 0.0)
            vu += rg[k]
            vi += rgi[k]
            t = rid[k]
            if t >= 0:
                uu[t] += rg[k]
                ui[t] += rgi[k]
    area = h * h
    return vs * area, vu * area, vi * area, uu * area, ui * area


@njit
def _grow(a, m):
    """``a`` with room for at least ``m`` elements (doubled, the first ones kept)."""
    if a.shape[0] >= m:
        return a
    b = np.empty(max(m, 2 * a.shape[0]), a.dtype)
    b[:a.shape[0]] = a
    return b


@njit
def _row_balls(px, y0, h, ny, centers, radii, rlist, rq0, ra, rb):
    """The balls that take part in the row at ``px``, with their ``r^2 - dx^2`` and first and last
    columns (:func:`_unique_row`'s tests and values); returns how many."""
    nr = 0
    for s in range(radii.shape[0]):
        dx = px - centers[s, 0]
        q0 = radii[s] * radii[s] - dx * dx
        if q0 <= 0.0:
            continue
        w = np.sqrt(q0)
        a = max(0, int(np.floor((centers[s, 1] - w - y0) / h)))
        b = min(ny - 1, int(np.ceil((centers[s, 1] + w - y0) / h)))
        if b < a:
            continue
        rlist[nr] = s
        rq0[nr] = q0
        ra[nr] = a
        rb[nr] = b
        nr += 1
    return nr


@njit
def _mark_columns(dirty, i, px, y0, h, ny, cx, cy, r):
    """Mark in ``dirty`` the columns of row ``i`` a ball of centre ``(cx, cy)`` and radius ``r``
    is active on in :func:`_unique_row` (its first to last column there); returns whether any."""
    dx = px - cx
    q0 = r * r - dx * dx
    if q0 <= 0.0:
        return False
    w = np.sqrt(q0)
    a = max(0, int(np.floor((cy - w - y0) / h)))
    b = min(ny - 1, int(np.ceil((cy + w - y0) / h)))
    for j in range(a, b + 1):
        dirty[i * ny + j] = True
    return b >= a


@njit
def _room(cofs, ccap, fz, fid, tail, k, m):
    """Room for ``m`` gaps in column ``k`` of the gap store of :func:`park_buried` (the caller
    then writes all of them): where it has less, the column moves to the store's end (the store
    doubled when full), with room for ``2 m``.  Returns the store and its end."""
    if m <= ccap[k]:
        return fz, fid, tail
    cap = 2 * m
    if tail + cap > fz.shape[0]:
        grow = max(tail + cap, 2 * fz.shape[0])
        nz = np.empty((grow, 4))
        nid = np.empty(grow, np.int64)
        nz[:tail] = fz[:tail]
        nid[:tail] = fid[:tail]
        fz, fid = nz, nid
    cofs[k] = tail
    ccap[k] = cap
    return fz, fid, tail + cap


@njit
def _put_gap(fz, fid, e, za, zb, z, a0, npair, t):
    """Gap ``[za, zb]`` as :func:`_column_gaps` records it, at ``e``."""
    inside = 0.0
    for p in range(npair):
        inside += _overlap(z[a0 + 2 * p], z[a0 + 2 * p + 1], za, zb)
    fz[e, 0] = zb - za
    fz[e, 1] = inside
    fz[e, 2] = za
    fz[e, 3] = zb
    fid[e] = t


@njit
def _insert_chord(fz, fid, a0, cnt, lo, hi, z, za0, npair):
    """A chord ``[lo, hi]`` inside the union's gaps ``fz[a0:a0 + cnt]`` (a ball within another),
    in place (room for two more gaps after them): the gaps it cuts split at its ends, those
    within it covered twice (no sole ball); the gaps a fresh sweep (:func:`_column_gaps`) finds.
    Returns how many."""
    e1 = a0
    while e1 < a0 + cnt and fz[e1, 3] <= lo:  # the gaps below the chord (or ending at it) stay
        e1 += 1
    e2 = a0 + cnt - 1
    while e2 >= e1 and fz[e2, 2] >= hi:  # and those above
        e2 -= 1
    if e2 < e1:
        return cnt
    below = fz[e1, 2] < lo
    above = fz[e2, 3] > hi
    extra = (1 if below else 0) + (1 if above else 0)
    if extra > 0:  # the gaps above the chord move up
        for e in range(a0 + cnt - 1, e2, -1):
            for f in range(4):
                fz[e + extra, f] = fz[e, f]
            fid[e + extra] = fid[e]
    sh = 1 if below else 0
    za_top = fz[e2, 3]
    id_top = fid[e2]
    za_bot = fz[e1, 2]
    id_bot = fid[e1]
    for e in range(e2, e1 - 1, -1):  # the gaps the chord covers (cut at its ends), from the top
        za = fz[e, 2]
        zb = fz[e, 3]
        p = lo if za < lo else za  # noqa: FURB136 (as the test below)
        q = hi if hi < zb else zb  # noqa: FURB136 (the tests spelt out, as the split below)
        if p == za and q == zb:
            if sh:
                for f in range(4):
                    fz[e + sh, f] = fz[e, f]
        else:
            _put_gap(fz, fid, e + sh, p, q, z, za0, npair, -1)
        fid[e + sh] = -1
    if above:
        _put_gap(fz, fid, e2 + sh + 1, hi, za_top, z, za0, npair, id_top)
    if below:
        _put_gap(fz, fid, e1, za_bot, lo, z, za0, npair, id_bot)
    return cnt + extra


@njit
def park_buried(start, z, x0, y0, h, nx, ny, centers, radii, each, total):
    """``msm.fitting._park_buried`` on the columns: balls that each add at most ``each`` of IoU,
    least first (the lowest index at a tie), moved to the centre of the ball reaching deepest
    around them at half its radius, until ``total`` of IoU in all would be lost.

    The contributions after each move are :meth:`~msm.fitting.methods.ColumnGrid.contributions`'
    (:func:`column_unique`'s sums: the same gaps, with their ends kept, added in the same order:
    the same bits).  After a move only the columns the ball left are swept again
    (:func:`_unique_column`); on those it entered, inside the ball it is parked in, its chord
    splits the gaps it cuts (:func:`_insert_chord`, in place), and the sums start again from
    those before the first row the move touched (kept row by row): the lemon's and orange's ~50
    moves at N = 100 swept every column each time (the orange's parking 0.25-0.34 against
    0.49-0.61 CPU s, JIT both ways, load 3.4).  Returns centres, radii (copies) and how many were parked.
    """
    n = radii.shape[0]
    c = centers.copy()
    r = radii.copy()
    parked = np.zeros(n, np.bool_)
    if n <= 1:
        return c, r, 0
    area = h * h
    vs = _inside_length(start, z) * area
    nc = nx * ny
    sc = _unique_scratch(n, ny)
    lz, ls, uz, us = sc[11], sc[12], sc[13], sc[14]
    rg, rgi, rid, rcol, rz = sc[15], sc[16], sc[17], sc[18], sc[19]
    # every column's gaps (length, part inside, ends) and sole balls: column k's are
    # fz, fid[cofs[k]:cofs[k] + ccnt[k]], with room for ccap[k] (SLACK more than at first)
    SLACK = 4
    ccnt = np.zeros(nc, np.int64)
    for i in range(nx):
        m = _unique_row(i, start, z, x0, y0, h, ny, c, r, *sc)
        for k in range(m):
            ccnt[i * ny + rcol[k]] += 1
    cofs = np.zeros(nc, np.int64)
    ccap = ccnt + SLACK
    for k in range(1, nc):
        cofs[k] = cofs[k - 1] + ccap[k - 1]
    tail = cofs[nc - 1] + ccap[nc - 1]
    fz = np.empty((tail + tail // 4, 4))
    fid = np.empty(tail + tail // 4, np.int64)
    for i in range(nx):  # the sweep again, its gaps into their columns
        m = _unique_row(i, start, z, x0, y0, h, ny, c, r, *sc)
        q = 0
        while q < m:
            k = i * ny + rcol[q]
            a0 = cofs[k]
            for e in range(ccnt[k]):
                fz[a0 + e, 0] = rg[q + e]
                fz[a0 + e, 1] = rgi[q + e]
                fz[a0 + e, 2] = rz[q + e, 0]
                fz[a0 + e, 3] = rz[q + e, 1]
                fid[a0 + e] = rid[q + e]
            q += ccnt[k]
    uu = np.empty(n)
    ui = np.empty(n)
    con = np.empty(n)
    left = np.zeros(nc, np.bool_)
    rlist = np.empty(n, np.int64)
    rq0 = np.empty(n)
    ra = np.empty(n, np.int64)
    rb = np.empty(n, np.int64)
    lost = 0.0
    # the sums as they stood before each row (the rows before the first a move touched add the
    # same gaps again: their sums are kept)
    # (row nx: after the last; a move that touches no column, a ball between them, starts there)
    ck_v = np.zeros((nx + 1, 2))
    ck_u = np.zeros((nx + 1, 2, n))
    first = 0
    while True:
        vu = ck_v[first, 0]
        vi = ck_v[first, 1]
        uu[:] = ck_u[first, 0]
        ui[:] = ck_u[first, 1]
        for i in range(first, nx):  # column_unique's sums, in its order
            ck_v[i, 0] = vu
            ck_v[i, 1] = vi
            ck_u[i, 0] = uu
            ck_u[i, 1] = ui
            for k in range(i * ny, (i + 1) * ny):
                a0 = cofs[k]
                for e in range(a0, a0 + ccnt[k]):
                    vu += fz[e, 0]
                    vi += fz[e, 1]
                    t = fid[e]
                    if t >= 0:
                        uu[t] += fz[e, 0]
                        ui[t] += fz[e, 1]
        ck_v[nx, 0] = vu
        ck_v[nx, 1] = vi
        ck_u[nx, 0] = uu
        ck_u[nx, 1] = ui
        vu *= area
        vi *= area
        base = vi / (vs + vu - vi)
        for t in range(n):  # ColumnGrid.contributions' expression, term by term
            uua = uu[t] * area
            uia = ui[t] * area
            con[t] = base - (vi - uia) / (vs + vu - uua - vi + uia)
        s = -1
        for t in range(n):
            if con[t] <= each and not parked[t] and (s < 0 or con[t] < con[s]):
                s = t
        if s < 0:
            break
        lost += con[s] if not (0.0 > con[s]) else 0.0
        if lost > total:
            break
        j = -1
        best = 0.0
        for t in range(n):
            if t == s:
                continue
            dx = c[t, 0] - c[s, 0]
            dy = c[t, 1] - c[s, 1]
            dz = c[t, 2] - c[s, 2]
            reach = r[t] - np.sqrt(dx * dx + dy * dy + dz * dz)
            if j < 0 or reach > best:
                j = t
                best = reach
        left[:] = False
        first = nx
        for i in range(nx):  # the columns the ball leaves
            if _mark_columns(left, i, x0 + i * h, y0, h, ny, c[s, 0], c[s, 1], r[s]):
                first = min(first, i)
        c[s, 0] = c[j, 0]
        c[s, 1] = c[j, 1]
        c[s, 2] = c[j, 2]
        r[s] = 0.5 * r[j]
        parked[s] = True
        for i in range(nx):
            px = x0 + i * h
            dx = px - c[s, 0]
            q0 = r[s] * r[s] - dx * dx
            ia = 0
            ib = -1
            if q0 > 0.0:  # the columns it enters (_unique_row's first and last)
                w = np.sqrt(q0)
                ia = max(0, int(np.floor((c[s, 1] - w - y0) / h)))
                ib = min(ny - 1, int(np.ceil((c[s, 1] + w - y0) / h)))
            nr = -1
            for jj in range(ny):
                k = i * ny + jj
                if left[k]:  # swept afresh
                    if nr < 0:
                        nr = _row_balls(px, y0, h, ny, c, r, rlist, rq0, ra, rb)
                    m2 = _unique_column(i, jj, start, z, y0, h, ny, c, rlist, rq0, ra, rb, nr, lz, ls, uz, us,
                                        rg, rgi, rid, rcol, rz, 0)
                    fz, fid, tail = _room(cofs, ccap, fz, fid, tail, k, m2)
                    a0 = cofs[k]
                    for e in range(m2):
                        fz[a0 + e, 0] = rg[e]
                        fz[a0 + e, 1] = rgi[e]
                        fz[a0 + e, 2] = rz[e, 0]
                        fz[a0 + e, 3] = rz[e, 1]
                        fid[a0 + e] = rid[e]
                    ccnt[k] = m2
                elif ia <= jj <= ib:  # its chord cuts the gaps of the ball it is parked in
                    dy = (y0 + jj * h) - c[s, 1]
                    d2 = q0 - dy * dy
                    hv = np.sqrt(d2) if d2 > 0.0 else 0.0
                    if not hv > 0.0:
                        continue
                    lo = c[s, 2] + -1.0 * hv
                    hi = c[s, 2] + 1.0 * hv
                    za0 = start[k]
                    if ccnt[k] + 2 > ccap[k]:  # room for two more gaps: the column moves, with its gaps
                        a0 = cofs[k]
                        fz, fid, tail = _room(cofs, ccap, fz, fid, tail, k, ccnt[k] + 2)
                        b0 = cofs[k]
                        for e in range(ccnt[k]):
                            for f in range(4):
                                fz[b0 + e, f] = fz[a0 + e, f]
                            fid[b0 + e] = fid[a0 + e]
                    ccnt[k] = _insert_chord(fz, fid, cofs[k], ccnt[k], lo, hi, z, za0, (start[k + 1] - za0) // 2)
                    first = min(first, i)
    npk = 0
    for t in range(n):
        npk += parked[t]
    return c, r, npk


@njit
def union_distance_grid(nx, ny, nz, centers, radii):
    """``min_i (|p - c_i| - r_i)`` at the voxel centres ``p = (i, j, k)`` ((nx, ny, nz) float32).

    Centres and radii in voxel units; a ball only writes within ``r + 2`` voxels
    of its centre, elsewhere the value is a large positive number.
    """
    out = np.full((nx, ny, nz), 1e9, np.float32)
    for s in range(radii.shape[0]):
        cx = centers[s, 0]
        cy = centers[s, 1]
        cz = centers[s, 2]
        r = radii[s]
        reach = r + 2.0
        for i in range(max(0, int(cx - reach)), min(nx, int(cx + reach) + 2)):
            for j in range(max(0, int(cy - reach)), min(ny, int(cy + reach) + 2)):
                for k in range(max(0, int(cz - reach)), min(nz, int(cz + reach) + 2)):
                    d = np.sqrt((i - cx) ** 2 + (j - cy) ** 2 + (k - cz) ** 2) - r
                    if d < out[i, j, k]:
                        out[i, j, k] = d
    return out


@njit
def mesh_distances(points, bound, vertices, faces, face_normals, grid_lo, pitch, grid_n, cell_start,
                   cell_tris):
    """Exact distance from each point to a triangle mesh ((m,) float64).

    ``bound`` (m,) is an upper bound of each distance (the nearest vertex, say):
    only the triangles binned in the grid cells within ``bound`` of the point
    are tested (Ericson's closest point on a triangle, via
    :func:`msm.dem.meshsurface._tri_d2`, which skips a triangle whose plane is
    already farther than the best so far).  The grid is that of
    :class:`msm.dem.meshsurface.MeshSurface` (``grid_lo``, ``pitch``,
    ``grid_n``; CSR ``cell_start``, ``cell_tris``).
    """
    m = points.shape[0]
    out = np.empty(m)
    nx = grid_n[0]
    ny = grid_n[1]
    nz = grid_n[2]
    for i in range(m):
        px = points[i, 0]
        py = points[i, 1]
        pz = points[i, 2]
        reach = bound[i]
        best2 = reach * reach
        lo0 = max(np.int64(np.floor((px - reach - grid_lo[0]) / pitch)), 0)
        lo1 = max(np.int64(np.floor((py - reach - grid_lo[1]) / pitch)), 0)
        lo2 = max(np.int64(np.floor((pz - reach - grid_lo[2]) / pitch)), 0)
        hi0 = min(np.int64(np.floor((px + reach - grid_lo[0]) / pitch)), nx - 1)
        hi1 = min(np.int64(np.floor((py + reach - grid_lo[1]) / pitch)), ny - 1)
        hi2 = min(np.int64(np.floor((pz + reach - grid_lo[2]) / pitch)), nz - 1)
        for iz in range(lo2, hi2 + 1):
            for iy in range(lo1, hi1 + 1):
                for ix in range(lo0, hi0 + 1):
                    cid = ix + nx * (iy + ny * iz)
                    for q in range(cell_start[cid], cell_start[cid + 1]):
                        d2 = _tri_d2(px, py, pz, vertices, faces, face_normals, cell_tris[q], best2)
                        if d2 < best2:
                            best2 = d2
        out[i] = np.sqrt(best2)
    return out


# the kernels built ahead of time at install replace their dispatchers here when built (msm.dem.aot)
from ..dem.aot import use_built as _use_built  # noqa: E402

_use_built(globals())
