"""msm.fit: analytic shapes, metrics with known answers, bad input, real scans."""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import msm
from msm.fitting import shapes
from msm.fitting import _kernels as K
from msm._jit import njit as _njit
from msm.massprops import half_chord as _half_chord
from msm.fitting.solid import Solid
from msm.fitting import metrics as M
from msm.shape import Shape

from conftest import data_path


def _sphere_volume(r):
    return 4.0 / 3.0 * math.pi * r ** 3


# ------------------------------------------------------------------ kernels
def _naive_loss(x, pts, tgt, w, eps):
    n = len(x) // 4
    c = x[: 3 * n].reshape(n, 3)
    r = x[3 * n:]
    sd = np.linalg.norm(pts[:, None] - c[None], axis=2) - r[None]
    s = 1.0 / (1.0 + np.exp(sd / eps))
    u = 1.0 - np.prod(1.0 - s, axis=1)
    return float(np.sum(w * (u - tgt) ** 2))


def test_soft_loss_matches_naive_and_its_gradient():
    rng = np.random.default_rng(3)
    pts = rng.uniform(-3, 3, (400, 3))
    tgt = (np.linalg.norm(pts, axis=1) < 2).astype(np.float32)
    w = rng.uniform(0.5, 2.0, 400)
    x = np.concatenate([rng.normal(0, 0.5, 9), [1.5, 1.2, 0.9]])
    loss, g = K.soft_union_loss(x, pts, tgt, w, 0.5, 0.1)
    # the kernel drops balls farther than 6 eps (sigmoid < 2.5e-3): close to the naive full sum
    assert loss == pytest.approx(_naive_loss(x, pts, tgt, w, 0.5), rel=2e-2)
    num = np.array([(K.soft_union_loss(x + e, pts, tgt, w, 0.5, 0.1)[0]
                     - K.soft_union_loss(x - e, pts, tgt, w, 0.5, 0.1)[0]) / 2e-6 for e in np.eye(12) * 1e-6])
    np.testing.assert_allclose(g, num, rtol=1e-4, atol=1e-6)


def _naive_min_loss(x, pts, tgt, w, eps, rmin):
    """The nearest-ball soft loss and its gradient in numpy, over every point and ball."""
    n = len(x) // 4
    c = x[: 3 * n].reshape(n, 3)
    r = np.maximum(x[3 * n:], rmin)
    dist = np.linalg.norm(pts[:, None] - c[None], axis=2)
    k = np.argmin(dist - r[None], axis=1)
    sd = dist[np.arange(len(pts)), k] - r[k]
    u = np.where(sd > 6 * eps, 0.0, np.where(sd < -6 * eps, 1.0, 1.0 / (1.0 + np.exp(sd / eps))))
    gsd = np.where(np.abs(sd) <= 6 * eps, 2.0 * w * (u - tgt) * (-u * (1.0 - u) / eps), 0.0)
    g = np.zeros(4 * n)
    unit = (c[k] - pts) / dist[np.arange(len(pts)), k][:, None]
    for a in range(3):
        np.add.at(g, 3 * k + a, gsd * unit[:, a])
    np.add.at(g, 3 * n + k, -gsd * (x[3 * n:][k] >= rmin))
    return float(np.sum(w * (u - tgt) ** 2)), g


@_njit
def _min_loss_point_by_point(params, pts, target, weight, bstart, bcen, brad, eps, rmin):
    """min_union_loss as first written: each point's loop over its block's candidates."""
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
    for b in range(bstart.shape[0] - 1):
        rho = brad[b]
        up = np.inf
        low = np.inf
        for i in range(n):  # branch-free, so vectorised; then the bounds
            d2, r = K._ball_d2(params, n, i, bcen[b, 0], bcen[b, 1], bcen[b, 2], rmin)
            sdv[i] = np.sqrt(d2) - r
        for i in range(n):
            sd = sdv[i]
            lo[i] = sd - rho
            if sd + rho < up:  # noqa: PLR1730 (the kernel as written)
                up = sd + rho  # no point of the block is farther than this from the union
            if sd - rho < low:  # noqa: PLR1730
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
        for a in range(m):
            i = cand[a]
            kx[a] = params[3 * i]
            ky[a] = params[3 * i + 1]
            kz[a] = params[3 * i + 2]
            rr = params[3 * n + i]
            kr[a] = rr if rr >= rmin else rmin  # noqa: FURB136
        for p in range(p0, p1):
            x = pts[p, 0]
            y = pts[p, 1]
            zz = pts[p, 2]
            best = np.inf
            ib = -1
            bd = 0.0
            for a in range(m):
                i = cand[a]
                ex = x - kx[a]  # _ball_d2's arithmetic
                ey = y - ky[a]
                ez = zz - kz[a]
                d2 = ex * ex + ey * ey + ez * ez
                r = kr[a]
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


@pytest.mark.parametrize("eps", [1.0, 0.3])
def test_min_loss_is_the_point_by_point_loop_bit_for_bit(eps):
    """min_union_loss finds each point's nearest ball candidate by candidate over the block (a loop the
    compiler vectorises): the loss and gradient of the loop over each point's candidates, bit for bit."""
    from msm.fitting.methods import FitGrid

    grid = FitGrid(Solid(shapes.spheroid(30.0, 20.0, 20.0)), target_voxels=30_000)
    s = grid.samples(block=4)
    rng = np.random.default_rng(6)
    mid = 0.5 * np.array(grid.dims, float)
    for n in (1, 7, 30):
        c = mid + rng.normal(0, 5.0, (n, 3))
        x = np.concatenate([c.ravel(), rng.uniform(2.0, 9.0, n)])
        x[-1] = 0.2  # below the smallest radius, held at rmin
        if n > 2:
            x[3:6], x[3 * n + 1] = x[0:3], x[3 * n]  # two coincident balls
        for blocks in (s, s.one_block()):
            args = (blocks.pts, blocks.target, blocks.weight, blocks.bstart, blocks.bcen, blocks.brad, eps, 0.5)
            loss, g = K.min_union_loss(x, *args)
            want, gwant = _min_loss_point_by_point(x, *args)
            assert loss == want and np.array_equal(g, gwant)


@pytest.mark.parametrize("eps", [1.0, 0.3])
def test_blocked_min_loss_matches_every_point_and_ball(eps):
    from msm.fitting.methods import FitGrid

    grid = FitGrid(Solid(shapes.spheroid(30.0, 20.0, 20.0)), target_voxels=30_000)
    s = grid.samples(block=4)
    assert len(s.bstart) - 1 > 20 and s.bstart[-1] == len(s.pts)
    rng = np.random.default_rng(5)
    mid = 0.5 * np.array(grid.dims, float)
    c = mid + rng.normal(0, 4.0, (7, 3))
    x = np.concatenate([c.ravel(), rng.uniform(2.0, 9.0, 7)])
    x[-1] = 0.2  # one ball below the smallest radius, held at rmin
    ref, gref = _naive_min_loss(x, s.pts, s.target.astype(float), s.weight, eps, 0.5)
    for blocks in (s, s.one_block()):
        loss, g = K.min_union_loss(x, blocks.pts, blocks.target, blocks.weight, blocks.bstart, blocks.bcen,
                                   blocks.brad, eps, 0.5)
        assert loss == pytest.approx(ref, rel=1e-9)
        np.testing.assert_allclose(g, gref, rtol=1e-7, atol=1e-9 * np.abs(gref).max())


def test_ray_parity_occupancy_matches_analytic_sphere():
    R = 1.0
    solid = Solid(shapes.sphere(R, subdivisions=5))
    origin, dims = solid.grid(0.05, pad=2)
    occ = solid.centre_occupancy(origin, dims, 0.05)
    p = origin + 0.05 * np.indices(dims).reshape(3, -1).T
    d = np.linalg.norm(p, axis=1).reshape(dims)
    far = np.abs(d - R) > 0.01  # the icosphere lies within 0.002 R of the sphere
    assert np.array_equal(occ[far], (d < R)[far])


def test_union_distance_grid_matches_numpy():
    rng = np.random.default_rng(1)
    c = rng.uniform(3, 12, (4, 3))
    r = rng.uniform(1, 4, 4)
    got = K.union_distance_grid(16, 15, 14, c, r)
    p = np.indices((16, 15, 14)).reshape(3, -1).T
    ref = (np.linalg.norm(p[:, None] - c[None], axis=2) - r[None]).min(axis=1).reshape(16, 15, 14)
    near = ref <= 1.0  # the kernel writes only within r + 2 of each centre
    np.testing.assert_allclose(got[near], ref[near], atol=1e-5)
    assert np.all(got[~near] > 1.0 - 1e-5)


def test_column_grid_iou_and_gradient_refinement_recover_a_sphere():
    from msm.fitting.methods import ColumnGrid

    R = 0.03
    solid = Solid(shapes.sphere(R))
    cg = ColumnGrid(solid, columns=80)
    # a ball of radius r at the centre: IoU = (r / R)^3 (sphere inside sphere)
    assert cg.iou([[0, 0, 0]], [0.8 * R]) == pytest.approx(0.8 ** 3, rel=5e-3)
    assert cg.iou([[0, 0, 0]], [0.8 * R]) == pytest.approx(M.iou_volumes(solid, [[0, 0, 0]], [0.8 * R])[0], rel=2e-3)
    # from a shrunk, shifted ball the L-BFGS on the exact column IoU finds the sphere itself
    c, r, v = cg.refine([[0.004, -0.003, 0.002]], [0.8 * R], iters=200)
    assert r[0] == pytest.approx(R, rel=0.01)
    assert np.linalg.norm(c[0]) < 0.01 * R
    assert v > 0.99


def _central(volumes, c, r, s, d, step):
    """Central difference of ``volumes(centres, radii)`` in coordinate ``d`` (3: the radius) of ball ``s``."""
    cp, cm, rp, rm = c.copy(), c.copy(), r.copy(), r.copy()
    if d < 3:
        cp[s, d] += step
        cm[s, d] -= step
    else:
        rp[s] += step
        rm[s] -= step
    return (np.asarray(volumes(cp, rp)) - np.asarray(volumes(cm, rm))) / (2 * step)


def test_column_gradient_matches_the_analytic_derivatives_and_finite_differences():
    from msm.fitting.methods import ColumnGrid

    solid = Solid(shapes.sphere(0.03))
    cg = ColumnGrid(solid, columns=120)
    args = (cg.start, cg.z, cg.x0, cg.y0, cg.h, cg.nx, cg.ny)
    # a lone ball, partly outside the shape: dV/dr is its area 4 pi r^2, dV/dc is zero
    c = np.array([[0.02, 0.001, -0.002]])
    r = np.array([0.012])
    vs, vu, vi, gu, gi = K.column_iou_grad(*args, c, r)
    assert gu[0, 3] == pytest.approx(4 * np.pi * r[0] ** 2, rel=0.015)
    assert np.abs(gu[0, :3]).max() < 0.02 * gu[0, 3]
    # d(V_inside)/dx of a ball crossing the sphere: minus the area of the ball's cap inside, projected
    # on x, against central differences of the column volumes over a step of several columns
    rng = np.random.default_rng(3)
    c = rng.normal(size=(6, 3)) * 0.012
    r = rng.uniform(0.008, 0.016, 6)
    _, _, _, gu, gi = K.column_iou_grad(*args, c, r)
    step = 4 * cg.h
    # The exact column sums are steps in x and y, so the differences carry about 0.015 r^2 of
    # staircase noise.  A tolerance is only a test where the derivative exceeds it: centre
    # derivatives are checked where |dV/dx| > 0.05 (4 pi r^2), at 0.02 (4 pi r^2), so a zero
    # (or a halved) gradient fails; radius derivatives (0.5 to 1) at 0.06.
    checked = 0
    for s in range(len(r)):
        scale = 4 * np.pi * r[s] ** 2
        for d in range(4):
            fd = _central(lambda c_, r_: K.column_overlap(*args, c_, r_), c, r, s, d, step)
            tol = (0.06 if d == 3 else 0.02) * scale
            for g, ref in ((gu[s, d], fd[1]), (gi[s, d], fd[2])):
                if abs(ref) > 2.5 * tol:
                    assert g == pytest.approx(ref, abs=tol), (s, d)
                    checked += d < 3
                elif abs(ref) < tol:
                    assert abs(g) < 2 * tol, (s, d)  # a derivative the differences see as none
    assert checked >= 12  # most centre derivatives are large enough to be checked


def test_smooth_rim_gradient_is_the_derivative_of_its_own_column_volumes():
    """With smoothed rims the gradient is that of the function evaluated, down to tiny steps."""
    from msm.fitting.methods import ColumnGrid

    solid = Solid(shapes.sphere(0.03))
    cg = ColumnGrid(solid, columns=100)
    args = (cg.start, cg.z, cg.x0, cg.y0, cg.h, cg.nx, cg.ny)
    rng = np.random.default_rng(11)
    c = rng.normal(size=(8, 3)) * 0.01
    r = rng.uniform(0.006, 0.02, 8)
    _, _, _, gu, gi = K.column_iou_grad(*args, c, r, 0.5)
    step = 1e-3 * cg.h  # far below a column: the exact chords' sum is dominated by its rim columns here
    for s in range(8):
        for d in range(4):
            fd = _central(lambda c_, r_: np.array(K.column_iou_grad(*args, c_, r_, 0.5)[1:3]), c, r, s, d, step)
            scale = 4 * np.pi * r[s] ** 2
            assert gu[s, d] == pytest.approx(fd[0], abs=0.01 * scale)
            assert gi[s, d] == pytest.approx(fd[1], abs=0.01 * scale)
    # the smoothing takes (pi / 6) wc^3, wc^2 = 0.5 r h, from a lone ball: in the integral; the rim
    # band is a quarter of a column wide, so the columns sample it unevenly
    one_c, one_r = np.zeros((1, 3)), np.array([0.012])
    v0 = K.column_iou_grad(*args, one_c, one_r, 0.0)[1]
    v1 = K.column_iou_grad(*args, one_c, one_r, 0.5)[1]
    lost = np.pi / 6 * (0.5 * one_r[0] * cg.h) ** 1.5
    assert 0.3 * lost < v0 - v1 < 3.0 * lost
    assert (v0 - v1) / v0 < 1e-3  # a ball of 20 columns radius loses under 0.1% of its volume


def _refine_reference(cg, x, n, rim, iters, memory, rmin, ftol, move, free, step0):
    """ColumnGrid.refine's loop as it ran in Python (numpy) before the kernel column_refine."""
    def value_and_grad(x):
        f, g = cg.value_and_grad(x, n, rim)
        return (f, g * move) if free else (f, g)

    f, g = value_and_grad(x)
    S, Y, YS = [], [], []
    stall = 0
    for _ in range(iters):
        q = g.copy()
        alpha = []
        for s, y, ys in zip(reversed(S), reversed(Y), reversed(YS)):
            a = (s @ q) / ys
            alpha.append(a)
            q -= a * y
        q *= (S[-1] @ Y[-1]) / (Y[-1] @ Y[-1]) if S else step0 / (np.abs(g).max() + 1e-300)
        for (s, y, ys), a in zip(zip(S, Y, YS), reversed(alpha)):
            q += (a - (y @ q) / ys) * s
        d = -q
        if g @ d >= 0.0:
            S, Y, YS = [], [], []
            d = -g * step0 / (np.abs(g).max() + 1e-300)
        t = 1.0
        for _ in range(12):
            xn = x + t * d
            xn[3 * n:] = np.maximum(xn[3 * n:], rmin)
            if cg.fits(xn[: 3 * n].reshape(n, 3), xn[3 * n:]):
                fn, gn = value_and_grad(xn)
                if fn <= f + 1e-4 * t * (g @ d):
                    break
            t *= 0.3
        else:
            if not S:
                break
            S, Y, YS = [], [], []
            continue
        s, y = xn - x, gn - g
        if s @ y > 1e-12 * np.linalg.norm(s) * np.linalg.norm(y):
            S.append(s)
            Y.append(y)
            YS.append(y @ s)
            if len(S) > memory:
                S.pop(0)
                Y.pop(0)
                YS.pop(0)
        stall = stall + 1 if f - fn < ftol * abs(f) else 0
        x, f, g = xn, fn, gn
        if stall >= 5:
            break
    return x, f


@pytest.mark.parametrize("rim,memory,free", [(0.0, 12, False), (0.5, 4, False), (0.5, 50, True)])
def test_refine_kernel_is_the_python_loop_bit_for_bit(rim, memory, free):
    """column_refine takes the steps numpy's loop took, to the bit (BLAS ddot for the products), with
    the curvature memory full and cycling (memory 4 over 80 steps) and balls held."""
    from msm.fitting.methods import ColumnGrid

    solid = Solid(shapes.spheroid(0.04, 0.025, 0.02))
    cg = ColumnGrid(solid, columns=60)
    rng = np.random.default_rng(5)
    n = 9
    c = rng.normal(size=(n, 3)) * np.array([0.015, 0.008, 0.006])
    r = rng.uniform(0.006, 0.014, n)
    x = np.concatenate([c.reshape(-1), r])
    move = np.ones(4 * n)
    if free:
        move[:] = 0.0
        for s in (1, 4):
            move[3 * s:3 * s + 3] = 1.0
            move[3 * n + s] = 1.0
    args = (x, n, rim, 80, memory, 0.5 * cg.h, 1e-9, move, free, 0.05 * float(np.mean(r)))
    x_ref, f_ref = _refine_reference(cg, *args)
    x_k, f_k = K.column_refine(cg.start, cg.z, cg.x0, cg.y0, cg.h, cg.nx, cg.ny, *args)
    assert f_k == f_ref
    np.testing.assert_array_equal(x_k, x_ref)
    assert f_ref < cg.value_and_grad(x, n, rim)[0]  # it climbed
    np.testing.assert_array_equal(x, np.concatenate([c.reshape(-1), r]))  # the input is not modified


def test_refine_moves_only_the_free_balls():
    from msm.fitting.methods import ColumnGrid

    solid = Solid(shapes.spheroid(0.04, 0.025, 0.025))
    cg = ColumnGrid(solid, columns=80)
    c = np.array([[-0.02, 0.0, 0.0], [0.02, 0.0, 0.0], [0.0, 0.0, 0.0]])
    r = np.array([0.018, 0.018, 0.01])
    v0 = cg.iou(c, r)
    c2, r2, v = cg.refine(c, r, iters=50, free=[2], rim=0.5)
    np.testing.assert_array_equal(c2[:2], c[:2])
    np.testing.assert_array_equal(r2[:2], r[:2])
    assert v == pytest.approx(cg.iou(c2, r2), abs=1e-12)  # the exact IoU, not the smoothed one
    assert v > v0 and r2[2] > r[2]

def test_one_pass_contributions_match_removing_each_ball():
    from msm.fitting.methods import ColumnGrid

    solid = Solid(shapes.dimpled_apple(subdivisions=4))
    cg = ColumnGrid(solid, columns=70)
    rng = np.random.default_rng(0)
    c = rng.normal(size=(9, 3)) * 0.012
    r = rng.uniform(0.006, 0.02, 9)
    c[8], r[8] = c[0], 0.5 * r[0]  # a buried ball adds nothing
    full = cg.iou(c, r)
    slow = np.array([full - cg.iou(np.delete(c, k, 0), np.delete(r, k)) for k in range(9)])
    np.testing.assert_allclose(cg.contributions(c, r), slow, atol=1e-12)
    assert cg.contributions(c, r)[8] == pytest.approx(0.0, abs=1e-15)


def _unique_every_ball(start, z, x0, y0, h, nx, ny, c, r):
    """column_unique as first written: every ball's chord on every column, all ends in one insertion sort."""
    n = len(r)
    uu, ui = np.zeros(n), np.zeros(n)
    vu = vi = 0.0
    for i in range(nx):
        for j in range(ny):
            px, py = x0 + i * h, y0 + j * h
            a0 = start[i * ny + j]
            hits = z[a0:start[i * ny + j + 1]]
            ez, eo = [], []
            for s in range(n):
                d2 = r[s] * r[s] - (px - c[s, 0]) * (px - c[s, 0]) - (py - c[s, 1]) * (py - c[s, 1])
                half = np.sqrt(d2) if d2 > 0.0 else 0.0
                if half > 0.0:
                    for zz, o in ((c[s, 2] - half, s + 1), (c[s, 2] + half, -(s + 1))):
                        k = len(ez)
                        while k > 0 and ez[k - 1] > zz:
                            k -= 1
                        ez.insert(k, zz)
                        eo.insert(k, o)
            count = ids = 0
            for q in range(len(ez) - 1):
                count += 1 if eo[q] > 0 else -1
                ids += eo[q] - 1 if eo[q] > 0 else -(-eo[q] - 1)
                za, zb = ez[q], ez[q + 1]
                if count == 0 or zb <= za:
                    continue
                inside = 0.0
                for p in range(len(hits) // 2):
                    inside += max(0.0, min(hits[2 * p + 1], zb) - max(hits[2 * p], za))
                vu += zb - za
                vi += inside
                if count == 1:
                    uu[ids] += zb - za
                    ui[ids] += inside
    area = h * h
    return vu * area, vi * area, uu * area, ui * area


@_njit
def _unique_sorted_per_column(start, z, x0, y0, h, nx, ny, centers, radii):
    """column_unique before it carried the ends' orders from column to column: each column's ends
    sorted afresh (insertion sorts of the lower and upper ends apart, merged), the balls over a row by
    centre height."""
    n = radii.shape[0]
    ez = np.empty(2 * max(n, 1))
    eo = np.empty(2 * max(n, 1), np.int64)  # owner + 1 for a lower end, -(owner + 1) for an upper end
    uu = np.zeros(n)
    ui = np.zeros(n)
    vs = K._inside_length(start, z)
    vu = 0.0
    vi = 0.0
    # the balls whose footprint box, one column wider on each side (so that no rounding of the box
    # drops a ball the chord test would keep), holds the row, by centre height; per column those
    # whose box holds it: the same chords as testing every ball.  Their lower and upper ends are
    # sorted apart (by insertion: nearly in order already, the balls going up) and merged.  Ends at
    # the same height may come in another order than one insertion sort of all ends gave, which
    # changes nothing: only the gaps of positive length between ends count, each with the cover
    # count and id sum of all the ends below it (N = 100: 5x faster)
    boxes, _ = K._footprints(x0, y0, h, nx, ny, centers, radii)
    row = np.empty(max(n, 1), np.int64)
    rowz = np.empty(max(n, 1))
    lz = np.empty(max(n, 1))
    lo_ = np.empty(max(n, 1), np.int64)
    uz = np.empty(max(n, 1))
    uo = np.empty(max(n, 1), np.int64)
    for i in range(nx):
        px = x0 + i * h
        nr = 0
        for s in range(n):
            if boxes[0, s] - 1 <= i <= boxes[1, s] + 1:
                row[nr] = s
                rowz[nr] = centers[s, 2]
                nr += 1
        order = np.argsort(rowz[:nr])
        for j in range(ny):
            py = y0 + j * h
            c = i * ny + j
            a0 = start[c]
            npair = (start[c + 1] - a0) // 2
            ml = 0
            mu = 0
            for t in range(nr):
                s = row[order[t]]
                if j < boxes[2, s] - 1 or j > boxes[3, s] + 1:
                    continue
                half = _half_chord(px, py, centers, radii, s)
                if half > 0.0:
                    zz = centers[s, 2] - half
                    k = ml
                    while k > 0 and lz[k - 1] > zz:
                        lz[k] = lz[k - 1]
                        lo_[k] = lo_[k - 1]
                        k -= 1
                    lz[k] = zz
                    lo_[k] = s + 1
                    ml += 1
                    zz = centers[s, 2] + half
                    k = mu
                    while k > 0 and uz[k - 1] > zz:
                        uz[k] = uz[k - 1]
                        uo[k] = uo[k - 1]
                        k -= 1
                    uz[k] = zz
                    uo[k] = -(s + 1)
                    mu += 1
            m = ml + mu
            a = 0
            b = 0
            for q in range(m):
                if b >= mu or (a < ml and lz[a] <= uz[b]):
                    ez[q] = lz[a]
                    eo[q] = lo_[a]
                    a += 1
                else:
                    ez[q] = uz[b]
                    eo[q] = uo[b]
                    b += 1
            count = 0
            ids = 0
            for q in range(m - 1):
                if eo[q] > 0:
                    count += 1
                    ids += eo[q] - 1
                else:
                    count -= 1
                    ids -= -eo[q] - 1
                if count == 0:
                    continue
                za = ez[q]
                zb = ez[q + 1]
                if zb <= za:
                    continue
                inside = 0.0
                for p in range(npair):
                    inside += K._overlap(z[a0 + 2 * p], z[a0 + 2 * p + 1], za, zb)
                vu += zb - za
                vi += inside
                if count == 1:
                    uu[ids] += zb - za
                    ui[ids] += inside
    area = h * h
    return vs * area, vu * area, vi * area, uu * area, ui * area


def test_one_pass_contributions_are_those_of_the_per_column_sorts_bit_for_bit():
    """column_unique carries each row's end orders from column to column: the volumes of sorting every
    column's ends afresh, bit for bit, on fit-like layouts (100 balls, coincident, buried and touching
    ones, equal heights, one off the grid)."""
    from msm.fitting.methods import ColumnGrid

    solid = Solid(shapes.dimpled_apple(subdivisions=3))
    cg = ColumnGrid(solid, columns=60)
    args = (cg.start, cg.z, cg.x0, cg.y0, cg.h, cg.nx, cg.ny)
    rng = np.random.default_rng(11)
    for n in (1, 2, 12, 100):
        c = rng.normal(size=(n, 3)) * 0.012
        r = rng.uniform(0.002, 0.015, n)
        if n > 2:
            c[1], r[1] = c[0], r[0]  # coincident
            c[2], r[2] = c[0], 0.5 * r[0]  # parked inside another
            c[-1, 2] = c[-2, 2]  # the same height
            c[-1, 0] += 0.5  # off the grid
        if n == 100:
            c[3] = c[4] + np.array([r[3] + r[4], 0.0, 0.0])  # touching
            c[5:9, :2] = np.round(c[5:9, :2] / cg.h) * cg.h  # centres on column lines
        got = K.column_unique(*args, c, r)
        want = _unique_sorted_per_column(*args, c, r)
        assert got[:3] == want[:3]
        assert np.array_equal(got[3], want[3]) and np.array_equal(got[4], want[4])


def test_one_pass_contributions_are_those_of_every_ball_in_one_sort_bit_for_bit():
    """column_unique visits only the balls whose footprint holds a column and sorts lower and upper
    chord ends apart: the volumes are those of testing every ball and sorting all ends, bit for bit."""
    from msm.fitting.methods import ColumnGrid

    solid = Solid(shapes.dimpled_apple(subdivisions=3))
    cg = ColumnGrid(solid, columns=24)
    rng = np.random.default_rng(4)
    for trial in range(4):
        n = (3, 9, 20, 30)[trial]
        c = rng.normal(size=(n, 3)) * 0.015
        r = rng.uniform(0.004, 0.02, n)
        c[1], r[1] = c[0], r[0]  # two coincident balls, then one inside another, one off the grid
        c[2], r[2] = c[0] + 0.001, 0.5 * r[0]
        c[-1, 0] += 0.5 if trial % 2 else 0.0
        args = (cg.start, cg.z, cg.x0, cg.y0, cg.h, cg.nx, cg.ny)
        _, vu, vi, uu, ui = K.column_unique(*args, c, r)
        want = _unique_every_ball(*args, c, r)
        assert (vu, vi) == want[:2]
        assert np.array_equal(uu, want[2]) and np.array_equal(ui, want[3])


def _sorted_merge(lo, hi):
    """Reference union of closed intervals: sort by lower end, merge touching ones."""
    out = []
    for a, b in sorted(zip(lo, hi)):
        if out and a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return out


def test_column_union_streaming_merge_matches_sort_and_merge():
    from msm.massprops import column_union_intervals, half_chord

    rng = np.random.default_rng(3)
    for trial in range(200):
        n = int(rng.integers(1, 40))
        c = np.c_[rng.normal(size=(n, 2)) * 0.3, rng.normal(size=n) * rng.choice([0.2, 2.0])]
        r = rng.uniform(0.05, 1.0, n)
        if n > 2:  # a duplicated ball
            c[1], r[1] = c[0], r[0]
        lo, hi = np.empty(n), np.empty(n)
        own_lo, own_hi = np.empty(n, np.int64), np.empty(n, np.int64)
        m = column_union_intervals(0.0, 0.0, c, r, lo, hi, own_lo, own_hi)
        halves = np.array([half_chord(0.0, 0.0, c, r, s) for s in range(n)])
        on = halves > 0
        want = _sorted_merge(c[on, 2] - halves[on], c[on, 2] + halves[on])
        assert m == len(want)
        np.testing.assert_array_equal(np.c_[lo[:m], hi[:m]].reshape(-1, 2), np.array(want).reshape(-1, 2))
        # each end is owned by a ball whose chord ends there (the gradient moves that ball)
        np.testing.assert_array_equal(c[own_lo[:m], 2] - halves[own_lo[:m]], lo[:m])
        np.testing.assert_array_equal(c[own_hi[:m], 2] + halves[own_hi[:m]], hi[:m])


def test_row_unions_match_the_streaming_merge_bit_for_bit():
    """The column kernels' row-binned union (one interval found by comparisons, else merge_chord) gives
    merge_chord's intervals and owners on every column, exact and smoothed rims, for scattered balls
    (several intervals a column), piled-up ones (one) and duplicated ones (tied ends)."""
    from msm.massprops import column_union_intervals, merge_chord

    rng = np.random.default_rng(5)
    nx, ny, h, x0, y0 = 23, 19, 0.1, -1.1, -0.9
    for trial in range(60):
        n = int(rng.integers(1, 30))
        spread = rng.choice([0.2, 0.6, 3.0])
        c = np.c_[rng.normal(size=(n, 2)) * 0.5, rng.normal(size=n) * spread]
        r = rng.uniform(0.05, 0.8, n)
        if n > 3:
            c[2], r[2] = c[0], r[0]
            c[3, 2] = c[1, 2] + r[1] + r[3] - 1e-3  # chords of 1 and 3 nearly touch in z
        rim = float(rng.choice([0.0, 0.5]))
        boxes, wc2s, fs, js, cnt, ball, ustart, ulo, uhi, uol, uoh = K._row_scratch(x0, y0, h, nx, ny, c, r, rim)
        lo, hi = np.empty(n), np.empty(n)
        own_lo, own_hi = np.empty(n, np.int64), np.empty(n, np.int64)
        for i in range(nx):
            px = x0 + i * h
            K._row_unions(i, px, y0, h, c, r, boxes, wc2s, fs, js, cnt, ball, ustart, ulo, uhi, uol, uoh)
            for j in range(ny):
                py = y0 + j * h
                if rim == 0.0:
                    m = column_union_intervals(px, py, c, r, lo, hi, own_lo, own_hi)
                else:
                    m = 0
                    for s in range(n):
                        half = K.smooth_half_chord(px, py, c, r, s, rim * r[s] * h)[0]
                        if half > 0.0:
                            m = merge_chord(lo, hi, own_lo, own_hi, m, c[s, 2] - half, c[s, 2] + half, s)
                got = slice(ustart[j], ustart[j + 1])
                assert ustart[j + 1] - ustart[j] == m, (trial, i, j)
                np.testing.assert_array_equal(ulo[got], lo[:m])
                np.testing.assert_array_equal(uhi[got], hi[:m])
                np.testing.assert_array_equal(uol[got], own_lo[:m])
                np.testing.assert_array_equal(uoh[got], own_hi[:m])


def test_row_unions_give_a_late_joining_chord_the_end_it_ties_when_it_comes_first():
    """A chord that misses its column's chain and joins on the retry owns an end it shares with a
    later ball's chord, as merge_chord in index order gives it: on the column through the centres
    ball 1's chord [-2, -1] misses ball 0's [0, 1], ball 2's [-2, 0.5] joins and reaches -2 first
    in time, ball 1 first in index order (all exact in binary)."""
    from msm.massprops import column_union_intervals

    nx, ny, h, x0, y0 = 17, 17, 0.125, -1.0, -1.0
    c = np.array([[0.0, 0.0, 0.5], [0.0, 0.0, -1.5], [0.0, 0.0, -0.75]])
    r = np.array([0.5, 0.5, 1.25])
    boxes, wc2s, fs, js, cnt, ball, ustart, ulo, uhi, uol, uoh = K._row_scratch(x0, y0, h, nx, ny, c, r, 0.0)
    lo, hi = np.empty(3), np.empty(3)
    own_lo, own_hi = np.empty(3, np.int64), np.empty(3, np.int64)
    i = j = 8  # x = y = 0
    K._row_unions(i, x0 + i * h, y0, h, c, r, boxes, wc2s, fs, js, cnt, ball, ustart, ulo, uhi, uol, uoh)
    m = column_union_intervals(0.0, 0.0, c, r, lo, hi, own_lo, own_hi)
    got = slice(ustart[j], ustart[j + 1])
    assert m == 1 and lo[0] == -2.0 and own_lo[0] == 1
    np.testing.assert_array_equal(ulo[got], lo[:m])
    np.testing.assert_array_equal(uhi[got], hi[:m])
    np.testing.assert_array_equal(uol[got], own_lo[:m])
    np.testing.assert_array_equal(uoh[got], own_hi[:m])


def test_column_gradient_volumes_equal_column_overlap():
    from msm.fitting.methods import ColumnGrid

    cg = ColumnGrid(Solid(shapes.dimpled_apple(subdivisions=4)), columns=60)
    args = (cg.start, cg.z, cg.x0, cg.y0, cg.h, cg.nx, cg.ny)
    rng = np.random.default_rng(4)
    c = rng.normal(size=(40, 3)) * 0.015
    r = rng.uniform(0.003, 0.02, 40)
    c[5], r[5] = c[4], r[4]
    vs, vu, vi, _, _ = K.column_iou_grad(*args, c, r, 0.0)
    np.testing.assert_array_equal([vs, vu, vi], K.column_overlap(*args, c, r))


def test_kmeans_pp_seeding():
    from msm.fitting.methods import kmeans_pp

    pts = np.random.default_rng(1).integers(0, 30, size=(3000, 3)).astype(float)
    a = kmeans_pp(pts, 25, seed=0)
    assert a.shape == (25, 3)
    np.testing.assert_array_equal(a, kmeans_pp(pts, 25, seed=0))  # seeded
    assert a[0].tolist() == pts[np.random.RandomState(0).randint(0, len(pts))].tolist()
    assert all(any((p == q).all() for q in pts) for p in a)  # input points
    # each centre after the first is drawn with probability ~ squared distance to the nearest one
    # so far: a point already chosen has probability 0, so the 25 are distinct here
    assert len({tuple(p) for p in a}) == 25


def test_medial_axis_start_is_the_spheroid_envelope():
    # balls on the axis of a prolate spheroid touching it: r(x) = b sqrt(1 - x^2 / (a^2 - b^2)), |x| <= (a^2 - b^2)/a
    from msm.fitting.methods import FitGrid, axial_medial

    a, b = 0.045, 0.030
    solid = Solid(shapes.spheroid(a, b, b, subdivisions=4))
    g = FitGrid(solid, target_voxels=60_000)
    cv, rv = axial_medial(g, 7)
    cw, rw = g.to_world(cv, rv)
    x = cw[:, 0]
    assert np.all(np.abs(cw[:, 1:]) < 0.5 * g.pitch)
    assert np.max(np.abs(x)) == pytest.approx((a * a - b * b) / a, abs=2 * g.pitch)
    np.testing.assert_allclose(rw, b * np.sqrt(np.clip(1 - x ** 2 / (a * a - b * b), 0, 1)), atol=1.0 * g.pitch)


# ------------------------------------------------------------------ metrics with known answers
def test_metrics_sphere_inside_sphere():
    R, r = 0.03, 0.015
    solid = Solid(shapes.sphere(R))
    iou, vr, vs, vu, vi = M.iou_volumes(solid, [[0, 0, 0]], [r])
    assert vu == pytest.approx(_sphere_volume(r), rel=2e-3)
    assert vi == pytest.approx(vu, rel=1e-9)
    assert iou == pytest.approx(_sphere_volume(r) / solid.volume, rel=3e-3)  # 1/8
    mean, haus = M.surface_distances(solid, [[0, 0, 0]], [r], count=2000)
    assert mean == pytest.approx(R - r, rel=5e-3)
    assert haus == pytest.approx(R - r, rel=5e-3)
    assert M.inertia_error(solid, [[0, 0, 0]], [R]) < 5e-3


def test_metrics_two_disjoint_spheres():
    R = 0.02
    solid = Solid(shapes.sphere(R))
    iou, vr, vs, vu, vi = M.iou_volumes(solid, [[0.05, 0, 0]], [R])
    assert iou == 0.0 and vi == 0.0
    assert vr == pytest.approx(_sphere_volume(R) / solid.volume, rel=3e-3)
    mean, haus = M.surface_distances(solid, [[0.05, 0, 0]], [R], count=2000)
    # nearest points 0.05 - 2R = 0.01 apart, farthest 0.05 + 0 ... Hausdorff = 0.05 (antipode to nearest surface)
    assert haus == pytest.approx(0.05, rel=5e-3)
    assert mean > 0.01


def test_voxel_iou_counts_voxel_centres_like_the_peer_figures():
    R = 0.03
    solid = Solid(shapes.sphere(R))
    for f in (0.6, 0.9):  # a ball inside the sphere: IoU = f^3
        assert M.voxel_iou(solid, [[0, 0, 0]], [f * R], voxels=2_000_000) == pytest.approx(f ** 3, rel=2e-3)
    assert M.voxel_iou(solid, [[0.07, 0, 0]], [R], voxels=500_000) == 0.0


def test_surface_distances_of_many_thin_bands():
    # 40 balls on the axis of a prolate spheroid whose envelope is the spheroid: the union's outer
    # surface is 40 thin bands, the true deviation micrometres (scallops and facets)
    a, b = 0.045, 0.030
    solid = Solid(shapes.spheroid(a, b, b, subdivisions=5))
    x = np.linspace(-(a * a - b * b) / a, (a * a - b * b) / a, 40)
    r = b * np.sqrt(1 - x ** 2 / (a * a - b * b))
    c = np.c_[x, np.zeros_like(x), np.zeros_like(x)]
    mean, haus = M.surface_distances(solid, c, r, count=3000)
    assert mean < 2e-5 and haus < 1e-4  # metres: 0.02 mm mean, 0.1 mm worst


# ------------------------------------------------------------------ methods
def test_sphere_gives_one_sphere():
    R = 0.035
    model, rep = msm.fit(shapes.sphere(R), n=1, units="m")
    assert model.n == 1
    assert model.radii[0] == pytest.approx(R, rel=5e-3)
    assert np.linalg.norm(model.centers[0]) < 1e-3 * R
    assert rep.iou > 0.99


def test_balls_that_add_nothing_are_parked_deep_inside():
    # a sphere needs one ball; with n = 3 the two spare ones must not sit just under the surface,
    # where they would touch the ground during an impact and double the contact stiffness
    R = 0.035
    model, rep = msm.fit(shapes.sphere(R, subdivisions=4), n=3, units="m")
    reach = np.linalg.norm(model.centers, axis=1) + model.radii
    big = int(np.argmax(model.radii))
    assert model.radii[big] == pytest.approx(R, rel=5e-3)
    assert np.all(np.delete(reach, big) <= 0.55 * R)
    assert "parked" in rep.method


def _park_reference(cols, cw, rw):
    """The parking as it ran in Python: all contributions again after each move."""
    cw = np.array(cw, float)
    rw = np.array(rw, float)
    parked = np.zeros(len(rw), bool)
    lost = 0.0
    while len(rw) > 1:
        con = cols.contributions(cw, rw)
        todo = np.flatnonzero((con <= 1e-5) & ~parked)
        if len(todo) == 0:
            break
        s = todo[int(np.argmin(con[todo]))]
        lost += max(float(con[s]), 0.0)
        if lost > 2e-5:
            break
        others = np.flatnonzero(np.arange(len(rw)) != s)
        j = others[int(np.argmax(rw[others] - np.linalg.norm(cw[others] - cw[s], axis=1)))]
        cw[s] = cw[j]
        rw[s] = 0.5 * rw[j]
        parked[s] = True
    return cw, rw, int(parked.sum())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_parking_kernel_is_the_python_loop_bit_for_bit(seed):
    """park_buried sweeps again only the columns a move touches (and splits the gaps of the ball a
    ball is parked in): the same balls parked in the same order to the same places, bit for bit,
    with dozens of small balls buried in a few large ones."""
    from msm.fitting import _park_buried
    from msm.fitting.methods import ColumnGrid

    solid = Solid(shapes.spheroid(0.04, 0.03, 0.025))
    cg = ColumnGrid(solid, columns=70)
    rng = np.random.default_rng(seed)
    big_c = np.array([[-0.015, 0.0, 0.0], [0.015, 0.0, 0.0], [0.0, 0.008, 0.0]])
    big_r = np.array([0.022, 0.02, 0.018])
    k = rng.integers(0, 3, 40)
    small_c = big_c[k] + rng.normal(size=(40, 3)) * 0.004
    small_r = rng.uniform(0.0005, 0.004, 40)
    edge_c = rng.normal(size=(6, 3)) * np.array([0.03, 0.02, 0.018])  # balls that add something
    c = np.vstack([small_c[:20], big_c, edge_c, small_c[20:]])
    r = np.concatenate([small_r[:20], big_r, rng.uniform(0.004, 0.008, 6), small_r[20:]])
    cw, rw, parked = _park_buried(cg, c, r)
    cw0, rw0, parked0 = _park_reference(cg, c, r)
    assert parked == parked0 and parked >= 20
    np.testing.assert_array_equal(cw, cw0)
    np.testing.assert_array_equal(rw, rw0)
    # column_unique from its shared row sweep: the IoU it implies is column_overlap's
    vs, vu, vi, _, _ = K.column_unique(cg.start, cg.z, cg.x0, cg.y0, cg.h, cg.nx, cg.ny, cw, rw)
    assert vi / (vs + vu - vi) == pytest.approx(cg.iou(cw, rw), abs=1e-12)


def test_union_of_two_spheres_is_recovered_exactly():
    # a solid that *is* a union of 2 balls: an exact representation exists
    pitch = 0.0005
    xs = np.arange(-0.04, 0.04 + pitch, pitch)
    ys = np.arange(-0.022, 0.022 + pitch, pitch)
    X, Y, Z = np.meshgrid(xs, ys, ys, indexing="ij")
    sdf = np.minimum(np.sqrt((X + 0.012) ** 2 + Y ** 2 + Z ** 2) - 0.02,
                     np.sqrt((X - 0.018) ** 2 + Y ** 2 + Z ** 2) - 0.015)
    shape = Shape.from_grid(sdf, origin=(xs[0], ys[0], ys[0]), pitch=pitch, kind="sdf")
    model, rep = msm.fit(shape, n=2)
    assert rep.iou > 0.99
    assert sorted(model.radii) == pytest.approx([0.015, 0.020], rel=0.02)


def test_capsule_with_few_spheres():
    # capsule: radius 10 mm, 40 mm between the cap centres (long axis = body x, the smallest moment)
    model, rep = msm.fit(shapes.capsule(0.01, 0.04), n=8, units="m")
    assert rep.iou > 0.975
    assert rep.volume_ratio == pytest.approx(1.0, abs=0.01)
    assert np.all(model.radii < 0.0103) and np.all(model.radii > 0.0097)
    assert np.sort(np.abs(model.centers[:, 0]))[-2:] == pytest.approx([0.02, 0.02], abs=1e-3)
    assert np.all(np.abs(model.centers[:, 1:]) < 5e-4)


def test_accuracy_does_not_drop_with_n_on_spheroids():
    for a, b, c in [(0.045, 0.03, 0.03), (0.035, 0.035, 0.025)]:
        mesh = shapes.spheroid(a, b, c, subdivisions=4)
        ious = [msm.fit(mesh, n=n, units="m", target_voxels=60_000)[1].iou for n in (2, 4, 8)]
        assert ious[0] <= ious[1] + 0.002 and ious[1] <= ious[2] + 0.002, ious


def test_coarse_grids_measure_a_spheroid_and_balls_as_the_fine_ones():
    """The fit's grids are sized to N and the shape (coarser voxels for many balls than the old n^0.75
    growth, 100 to 160 columns for the exact-IoU refinement): each must still measure volumes and IoU
    right.  Against a spheroid's exact polyhedral volume, a ball inside it and a ball around it (IoU the
    ratio of the two volumes) and the report's 400-column IoU of three overlapping balls."""
    from msm.fitting.methods import ColumnGrid, FitGrid

    a, b, c = 0.045, 0.03, 0.025
    solid = Solid(shapes.spheroid(a, b, c, subdivisions=4))
    assert solid.volume == pytest.approx(4.0 / 3.0 * math.pi * a * b * c, rel=3e-3)  # the facets
    for tv in (10_000, 40_000, 160_000):  # inside fractions exact in z: their sum is the volume
        g = FitGrid(solid, target_voxels=tv)
        assert float(g.frac.sum()) * g.pitch ** 3 == pytest.approx(solid.volume, rel=1e-3), tv
    c3 = np.array([[-0.02, 0.0, 0.0], [0.0, 0.005, 0.0], [0.025, -0.004, 0.003]])
    r3 = np.array([0.02, 0.027, 0.018])
    fine = M.iou_volumes(solid, c3, r3, columns=400)[0]
    for cols in (60, 100, 160):
        cg = ColumnGrid(solid, columns=cols)
        assert cg.iou([[0.0, 0.0, 0.0]], [0.02]) == pytest.approx(_sphere_volume(0.02) / solid.volume, rel=1e-3)
        assert cg.iou([[0.0, 0.0, 0.0]], [0.05]) == pytest.approx(solid.volume / _sphere_volume(0.05), rel=1e-3)
        assert cg.iou(c3, r3) == pytest.approx(fine, abs=1e-3), cols


def test_convergence_tests_stop_early_without_losing_iou(monkeypatch):
    """The soft stages and the exact-IoU refinement stop when their steps stall (methods.SOFT_FTOL,
    REFINE_FTOL); run to their step limits instead, the fit of a spheroid is no better."""
    from msm.fitting import methods

    mesh = shapes.spheroid(0.045, 0.03, 0.025, subdivisions=4)
    got = [msm.fit(mesh, n=n, units="m", target_voxels=60_000)[1].iou for n in (3, 6)]
    monkeypatch.setattr(methods, "SOFT_FTOL", 1e-15)
    monkeypatch.setattr(methods, "REFINE_FTOL", 0.0)
    full = [msm.fit(mesh, n=n, units="m", target_voxels=60_000)[1].iou for n in (3, 6)]
    assert got[0] >= full[0] - 1e-3 and got[1] >= full[1] - 1e-3, (got, full)


def test_methods_and_auto_report():
    mesh = shapes.spheroid(0.045, 0.03, 0.03, subdivisions=4)
    res = {m: msm.fit(mesh, n=5, method=m, units="m", target_voxels=60_000)[1] for m in ("axial", "greedy", "optimize")}
    assert res["axial"].method == "axial" and res["greedy"].method == "greedy"
    assert res["optimize"].iou >= max(res["axial"].iou, res["greedy"].iou) - 1e-3
    assert res["greedy"].volume_ratio < 1.0  # inscribed balls only
    _, rep = msm.fit(mesh, n=5, units="m", target_voxels=60_000)
    assert rep.method.startswith("auto: optimize from")


def test_tolerance_gives_smallest_n():
    mesh = shapes.spheroid(0.045, 0.03, 0.03, subdivisions=4)
    model, rep = msm.fit(mesh, tol=0.03, units="m", target_voxels=60_000)
    assert rep.met and rep.iou >= 0.97 - 1e-3
    tried = dict(rep.tried)
    assert tried[rep.n] <= 0.03
    if rep.n > 1:
        assert tried[rep.n - 1] > 0.03


def test_unreachable_tolerance_warns_and_returns_best():
    mesh = shapes.spheroid(0.045, 0.03, 0.03, subdivisions=4)
    with pytest.warns(UserWarning, match="not met"):
        model, rep = msm.fit(mesh, tol=1e-5, n_max=3, units="m", target_voxels=40_000)
    assert rep.met is False and 1 <= rep.n <= 3 and rep.warnings
    assert rep.iou == pytest.approx(max(1 - e for _, e in rep.tried), abs=5e-3)


def test_mass_from_shape_and_spheres_and_default_density():
    mesh = shapes.spheroid(0.045, 0.03, 0.03, subdivisions=4)
    m1, r1 = msm.fit(mesh, n=3, units="m", density=1000.0, target_voxels=40_000)
    assert m1.mass == pytest.approx(1000.0 * mesh.volume, rel=1e-9)
    Ia = 1000.0 * mesh.volume / 5 * np.array([0.03 ** 2 + 0.03 ** 2, 0.045 ** 2 + 0.03 ** 2, 0.045 ** 2 + 0.03 ** 2])
    np.testing.assert_allclose(m1.inertia_principal, np.sort(Ia), rtol=5e-3)
    m2, r2 = msm.fit(mesh, n=3, units="m", density=1000.0, mass_from="spheres", target_voxels=40_000)
    assert m2.mass == pytest.approx(1000.0 * mesh.volume * r2.volume_ratio, rel=5e-3)
    m3, r3 = msm.fit(mesh, n=1, units="m", target_voxels=40_000)
    assert r3.density == pytest.approx(801.0) and any("801" in s for s in r3.notes)
    m4, _ = msm.fit(mesh, n=1, units="m", mass=0.1, target_voxels=40_000)
    assert m4.mass == pytest.approx(0.1)
    assert m1.metadata["fit"]["n"] == 3


def test_unitless_grid_shape_fits_only_with_a_scale():
    ax = np.arange(-12, 13)
    X, Y, Z = np.meshgrid(ax, ax, ax, indexing="ij")
    occ = (X / 10.0) ** 2 + (Y / 7.0) ** 2 + (Z / 7.0) ** 2 <= 1
    shape = Shape.from_grid(occ, pitch=1.0, units="unitless", source="images")
    with pytest.raises(ValueError, match="unit-less.*--diameter-mm.*--px-mm"):
        msm.fit(shape, n=4)  # pixels are not metres: a 21-pixel fruit is not 21 m across
    model, rep = msm.fit(shape, n=4, scale=2e-3)  # 2 mm per pixel
    assert rep.units == "m" and any("scale=0.002" in s for s in rep.notes)
    assert rep.iou > 0.9
    assert model.metadata["shape_volume"] == pytest.approx(shape.to_mesh().volume * 8e-9, rel=1e-9)


@pytest.mark.parametrize("kw, match", [
    ({"n": 0}, "n must be"), ({"n": 2.5}, "n must be"), ({}, "exactly one"), ({"n": 2, "tol": 0.1}, "exactly one"),
    ({"n": 2, "method": "magic"}, "unknown method"), ({"tol": -1}, "tol must"), ({"n": 2, "density": -3}, "density"),
])
def test_bad_arguments(kw, match):
    with pytest.raises(ValueError, match=match):
        msm.fit(shapes.sphere(0.02, subdivisions=2), units="m", **kw)


def test_bad_meshes():
    import trimesh

    with pytest.raises(ValueError, match="empty"):
        msm.fit(trimesh.Trimesh(), n=2, units="m")
    s = shapes.sphere(0.03, subdivisions=3)
    z = s.triangles_center[:, 2]
    open_mesh = trimesh.Trimesh(s.vertices, s.faces[z < 0.01], process=False)  # top cut away
    with pytest.raises(ValueError, match="not closed"):
        msm.fit(open_mesh, n=2, units="m")
    flat = trimesh.Trimesh([[0, 0, 0], [0.05, 0, 0], [0, 0.05, 0]], [[0, 1, 2], [0, 2, 1]], process=False)
    with pytest.raises(ValueError, match="zero volume"):
        msm.fit(flat, n=2, units="m")
    with pytest.raises(ValueError, match="Shape, a trimesh"):
        msm.fit(42, n=2)
    with pytest.raises(FileNotFoundError):
        msm.fit("/nonexistent/apple.ply", n=2)


# ------------------------------------------------------------------ real scans (YCB replicas: shape only)
@pytest.mark.parametrize("name", ["ycb_014_lemon", "ycb_017_orange", "ycb_012_strawberry"])
def test_real_scans_meet_target(name):
    path = data_path("meshes", name + ".ply")  # shipped in tests/data (YCB, CC BY 4.0)
    model, rep = msm.fit(path, n=10)
    assert rep.iou >= 0.95, rep.table()
    assert abs(rep.volume_ratio - 1) < 0.03
    assert rep.inertia_error_pct < 5


def test_greedy_ball_counts_match_a_voxel_by_voxel_reference():
    rng = np.random.default_rng(2)
    for _ in range(100):
        shp = tuple(int(v) for v in rng.integers(4, 25, 3))
        inside = rng.random(shp) < 0.7
        covered = rng.random(shp) < 0.3
        ci, cj, ck = (int(rng.integers(-3, s + 3)) for s in shp)
        rv = float(rng.choice([rng.uniform(0.3, 12.0), float(rng.integers(1, 10)), np.sqrt(float(rng.integers(1, 80)))]))
        ii, jj, kk = np.indices(shp)
        ball = (ii - ci) ** 2 + (jj - cj) ** 2 + (kk - ck) ** 2 <= rv * rv
        assert K.ball_uncovered(covered, inside, ci, cj, ck, rv) == int((ball & inside & ~covered).sum())
        marked = covered.copy()
        K.ball_mark(marked, ci, cj, ck, rv)
        np.testing.assert_array_equal(marked, covered | ball)


def test_stored_hull_is_shape_reference_bit_for_bit():
    """fit() stores the shape's hull from scipy's qhull directly; the list is shape_reference's."""
    from types import SimpleNamespace

    from msm.dem.curvature import shape_reference
    from msm.fitting import _as_shape, _shape_hull_body

    rng = np.random.default_rng(0)
    for src in (shapes.by_name("apple"), _as_shape(data_path("meshes", "ycb_014_lemon.ply"), units="m")):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        body = SimpleNamespace(frame_offset=rng.normal(size=3) * 0.01, frame_rotation=q)
        assert _shape_hull_body(src, body) == shape_reference(src, body)


def test_cropped_distance_transform_is_scipys_bit_for_bit():
    from scipy import ndimage

    from msm.fitting.methods import _edt_cropped

    rng = np.random.default_rng(5)
    for _ in range(30):
        shp = tuple(int(v) for v in rng.integers(1, 24, 3))
        ii = np.indices(shp)
        m = np.zeros(shp, bool)
        for _ in range(int(rng.integers(0, 4))):
            ctr, rad = rng.integers(0, shp), rng.integers(1, 7)
            m |= ((ii - ctr[:, None, None, None]) ** 2).sum(axis=0) <= rad * rad
        m |= rng.random(shp) < 0.01
        assert np.array_equal(_edt_cropped(m), ndimage.distance_transform_edt(m))
