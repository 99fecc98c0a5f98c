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
from ..massprops import column_union_intervals  # one merge of the balls on a column, shared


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
    for k in range(nx * ny):
        a = start[k]
        b = start[k + 1]
        if b - a > 1:
            z[a:b] = np.sort(z[a:b])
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
def column_overlap(start, z, x0, y0, h, nx, ny, centers, radii):
    """Exact-in-z volumes of shape, union of balls and their intersection.

    Returns (3,) float: shape volume, union volume, intersection volume
    (midpoint rule in ``x, y`` with cell area ``h**2``).
    """
    n = radii.shape[0]
    lo = np.empty(max(n, 1))
    hi = np.empty(max(n, 1))
    vs = 0.0
    vu = 0.0
    vi = 0.0
    for i in range(nx):
        px = x0 + i * h
        for j in range(ny):
            py = y0 + j * h
            c = i * ny + j
            a = start[c]
            b = start[c + 1]
            npair = (b - a) // 2
            ls = 0.0
            for p in range(npair):
                ls += z[a + 2 * p + 1] - z[a + 2 * p]
            m = column_union_intervals(px, py, centers, radii, lo, hi)
            lu = 0.0
            for q in range(m):
                lu += hi[q] - lo[q]
            li = 0.0
            if m > 0 and npair > 0:
                for p in range(npair):
                    za = z[a + 2 * p]
                    zb = z[a + 2 * p + 1]
                    for q in range(m):
                        li += _overlap(za, zb, lo[q], hi[q])
            vs += ls
            vu += lu
            vi += li
    area = h * h
    return np.array([vs * area, vu * area, vi * area])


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
            dx = x - params[3 * i]
            dy = y - params[3 * i + 1]
            dz = zz - params[3 * i + 2]
            r = params[3 * n + i]
            if r < rmin:
                r = rmin
            d2 = dx * dx + dy * dy + dz * dz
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
            for k in range(max(0, ck - ir), min(nz, ck + ir + 1)):
                if dj + (k - ck) * (k - ck) <= r2 and inside[i, j, k] and not covered[i, j, k]:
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
            for k in range(max(0, ck - ir), min(nz, ck + ir + 1)):
                if dj + (k - ck) * (k - ck) <= r2:
                    covered[i, j, k] = True


@njit
def min_union_loss(params, pts, target, weight, eps, rmin):
    """Soft symmetric-difference loss with the exact union distance.

    The union's signed distance outside is ``d(p) = min_i (|p - c_i| - r_i)``
    (a lower bound in magnitude inside); its soft occupancy is
    ``u = sigmoid(-d / eps)`` and the loss ``sum_p w_p (u_p - t_p)^2``.
    Unlike a product of per-ball sigmoids this has no bias where several
    balls meet the surface (overlaps count once, as in the true union);
    the gradient goes to the ball nearest each point.

    Parameters and returns as :func:`soft_union_loss`.
    """
    n = params.shape[0] // 4
    grad = np.zeros(params.shape[0])
    loss = 0.0
    M = pts.shape[0]
    cut = 6.0 * eps
    for p in range(M):
        x = pts[p, 0]
        y = pts[p, 1]
        zz = pts[p, 2]
        best = np.inf
        ib = -1
        bd = 0.0
        for i in range(n):
            dx = x - params[3 * i]
            dy = y - params[3 * i + 1]
            dz = zz - params[3 * i + 2]
            r = params[3 * n + i]
            if r < rmin:
                r = rmin
            d2 = dx * dx + dy * dy + dz * dz
            # |p - c| - r < best  <=>  d2 < (best + r)^2 when best + r > 0
            lim = best + r
            if lim > 0.0 and d2 >= lim * lim:
                continue
            d = np.sqrt(d2)
            sd = d - r
            if sd < best:
                best = sd
                ib = i
                bd = d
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


# ---------------------------------------------------------------- exact-IoU local search
@njit
def _column_lengths(start, z, c, px, py, centers, radii, idx, nidx, lo, hi):
    """(union length, intersection length) on column ``c`` at ``(px, py)``.

    Only the balls ``idx[:nidx]`` are considered; ``lo``/``hi`` are scratch.
    """
    m = 0
    for q in range(nidx):
        s = idx[q]
        dx = px - centers[s, 0]
        dy = py - centers[s, 1]
        d2 = radii[s] * radii[s] - dx * dx - dy * dy
        if d2 > 0.0:
            half = np.sqrt(d2)
            a = centers[s, 2] - half
            b = centers[s, 2] + half
            # insertion by lower end
            k = m
            while k > 0 and lo[k - 1] > a:
                lo[k] = lo[k - 1]
                hi[k] = hi[k - 1]
                k -= 1
            lo[k] = a
            hi[k] = b
            m += 1
    if m == 0:
        return 0.0, 0.0
    # merge in place
    k = 0
    for q in range(1, m):
        if lo[q] <= hi[k]:
            if hi[q] > hi[k]:
                hi[k] = hi[q]
        else:
            k += 1
            lo[k] = lo[q]
            hi[k] = hi[q]
    m = k + 1
    lu = 0.0
    for q in range(m):
        lu += hi[q] - lo[q]
    li = 0.0
    a0 = start[c]
    npair = (start[c + 1] - a0) // 2
    for p in range(npair):
        za = z[a0 + 2 * p]
        zb = z[a0 + 2 * p + 1]
        for q in range(m):
            li += _overlap(za, zb, lo[q], hi[q])
    return lu, li


@njit
def _trial(start, z, x0, y0, h, nx, ny, centers, radii, s, nc0, nc1, nc2, nr, lu, li,
           idx, lo, hi, cols, new_lu, new_li):
    """Change in (union, intersection) column sums if ball ``s`` moves to (nc, nr).

    Fills ``cols[:k]``, ``new_lu[:k]``, ``new_li[:k]`` with the affected
    columns and their new lengths; returns (k, d_union, d_inter) with sums
    in length units (multiply by ``h**2`` for volumes), or k = -1 when the
    new ball leaves the column grid.
    """
    n = radii.shape[0]
    oc0 = centers[s, 0]
    oc1 = centers[s, 1]
    oc2 = centers[s, 2]
    orr = radii[s]
    bx0 = min(oc0 - orr, nc0 - nr)
    bx1 = max(oc0 + orr, nc0 + nr)
    by0 = min(oc1 - orr, nc1 - nr)
    by1 = max(oc1 + orr, nc1 + nr)
    i0 = int(np.ceil((bx0 - x0) / h))
    i1 = int(np.floor((bx1 - x0) / h))
    j0 = int(np.ceil((by0 - y0) / h))
    j1 = int(np.floor((by1 - y0) / h))
    if i0 < 0 or j0 < 0 or i1 >= nx or j1 >= ny:
        return -1, 0.0, 0.0
    # balls that can touch the affected box
    nidx = 0
    for q in range(n):
        r = radii[q]
        if q == s:
            idx[nidx] = q
            nidx += 1
        elif (centers[q, 0] + r >= bx0 and centers[q, 0] - r <= bx1
              and centers[q, 1] + r >= by0 and centers[q, 1] - r <= by1):
            idx[nidx] = q
            nidx += 1
    centers[s, 0] = nc0
    centers[s, 1] = nc1
    centers[s, 2] = nc2
    radii[s] = nr
    k = 0
    du = 0.0
    di = 0.0
    or2 = orr * orr
    nr2 = nr * nr
    for i in range(i0, i1 + 1):
        px = x0 + i * h
        for j in range(j0, j1 + 1):
            py = y0 + j * h
            d_o = (px - oc0) ** 2 + (py - oc1) ** 2
            d_n = (px - nc0) ** 2 + (py - nc1) ** 2
            if d_o >= or2 and d_n >= nr2:
                continue
            c = i * ny + j
            a, b = _column_lengths(start, z, c, px, py, centers, radii, idx, nidx, lo, hi)
            cols[k] = c
            new_lu[k] = a
            new_li[k] = b
            du += a - lu[c]
            di += b - li[c]
            k += 1
    centers[s, 0] = oc0
    centers[s, 1] = oc1
    centers[s, 2] = oc2
    radii[s] = orr
    return k, du, di


@njit
def column_state(start, z, x0, y0, h, nx, ny, centers, radii):
    """Per-column union and intersection lengths and the shape's total length.

    Returns (lu (nx*ny,), li (nx*ny,), shape length sum).
    """
    n = radii.shape[0]
    lu = np.zeros(nx * ny)
    li = np.zeros(nx * ny)
    idx = np.arange(n)
    lo = np.empty(max(n, 1))
    hi = np.empty(max(n, 1))
    ls = 0.0
    for i in range(nx):
        px = x0 + i * h
        for j in range(ny):
            py = y0 + j * h
            c = i * ny + j
            a0 = start[c]
            for p in range((start[c + 1] - a0) // 2):
                ls += z[a0 + 2 * p + 1] - z[a0 + 2 * p]
            a, b = _column_lengths(start, z, c, px, py, centers, radii, idx, n, lo, hi)
            lu[c] = a
            li[c] = b
    return lu, li, ls


@njit
def iou_pattern_search(start, z, x0, y0, h, nx, ny, centers, radii, step, step_min, max_sweeps, rmin,
                       active):
    """Coordinate pattern search on centres and radii maximising the exact column IoU.

    Each active ball in turn tries ``+-step`` on x, y, z and r (and repeats a
    successful move while it keeps improving); a ball's step halves after a
    sweep without improvement, and the search ends when every step is below
    ``step_min`` or after ``max_sweeps`` sweeps.  IoU is ``V_i / (V_s + V_u
    - V_i)`` with column volumes exact in z (see :func:`column_overlap`).

    Parameters
    ----------
    centers : (n, 3) float, modified in place
    radii : (n,) float, modified in place
    step : (n,) float, initial step per ball, modified
    active : (n,) bool, which balls may move

    Returns
    -------
    iou : float, final column IoU;  evaluations : int
    """
    n = radii.shape[0]
    lu, li, ls = column_state(start, z, x0, y0, h, nx, ny, centers, radii)
    vu = lu.sum()
    vi = li.sum()
    idx = np.empty(max(n, 1), np.int64)
    lo = np.empty(max(n, 1))
    hi = np.empty(max(n, 1))
    cap = nx * ny
    cols = np.empty(cap, np.int64)
    nlu = np.empty(cap)
    nli = np.empty(cap)
    evals = 0
    iou = vi / (ls + vu - vi)
    for sweep in range(max_sweeps):
        any_big = False
        for s in range(n):
            if not active[s] or step[s] < step_min:
                continue
            any_big = True
            moved = False
            for d in range(8):
                ax = d // 2
                sg = 1.0 if d % 2 == 0 else -1.0
                for rep in range(4):
                    nc = centers[s].copy()
                    nr = radii[s]
                    if ax < 3:
                        nc[ax] += sg * step[s]
                    else:
                        nr += sg * step[s]
                        if nr < rmin:
                            break
                    k, du, di = _trial(start, z, x0, y0, h, nx, ny, centers, radii, s, nc[0], nc[1], nc[2],
                                       nr, lu, li, idx, lo, hi, cols, nlu, nli)
                    evals += 1
                    if k < 0:
                        break
                    v = (vi + di) / (ls + vu + du - vi - di)
                    if v > iou + 1e-12:
                        iou = v
                        vu += du
                        vi += di
                        for q in range(k):
                            lu[cols[q]] = nlu[q]
                            li[cols[q]] = nli[q]
                        centers[s, 0] = nc[0]
                        centers[s, 1] = nc[1]
                        centers[s, 2] = nc[2]
                        radii[s] = nr
                        moved = True
                    else:
                        break
            if not moved:
                step[s] *= 0.5
        if not any_big:
            break
    # recompute from scratch (removes drift of the running sums)
    lu, li, ls = column_state(start, z, x0, y0, h, nx, ny, centers, radii)
    vu = lu.sum()
    vi = li.sum()
    return vi / (ls + vu - vi), evals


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
