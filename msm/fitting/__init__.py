"""Fit a solid with overlapping spheres: ``msm.fit`` and ``msm.FitReport``.

``fit(shape_or_mesh, n=10)`` returns exactly ``n`` spheres;
``fit(shape_or_mesh, tol=0.02)`` the smallest ``n`` whose error on
``metric`` is at most ``tol``.  Errors by metric (all dimensionless):

============== ===========================================================
``"iou"``       ``1 - IoU`` (``tol=0.02``: IoU >= 0.98)
``"volume"``    ``|V_union / V_shape - 1|``
``"mean_distance"`` mean symmetric surface distance / equivalent diameter
``"hausdorff"`` Hausdorff surface distance / equivalent diameter
``"inertia"``   worst relative error of a principal moment of inertia
============== ===========================================================

(the equivalent diameter is that of the sphere of the shape's volume, so
``tol=0.02`` on a 70 mm apple allows 1.4 mm; it works for unit-less shapes).

Methods: ``"axial"`` (Favier et al. 1999), ``"greedy"`` (inscribed balls of
the distance transform, greedy set cover of the volume; Li, Xu & Meng 2015),
``"optimize"`` (L-BFGS-B on a soft symmetric-difference loss, from the
greedy balls, then L-BFGS on the exact column IoU with its analytic
gradient) and ``"auto"`` (several starts -- greedy, inscribed balls on the
medial axis, Favier's axial layout, k-means of the inside, the ``n - 1``
fit plus a ball when known -- optimised on a coarse grid, the balls that add
least moved to the largest uncovered regions, the winner optimised on the
fine grid and finished on the exact column IoU, buried balls revived; the
report says which start won; see ``_Fitter._auto``).

Mass properties come from the *shape* (its exact polyhedral mass, centre of
mass and inertia at ``density``) unless ``mass_from="spheres"``.  With
neither ``density`` nor ``mass`` the density is that of apple flesh,
801 kg/m^3 (``msm.materials.LIBRARY["apple"]``), and the report says so.
"""
from __future__ import annotations

import time
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["fit", "FitReport", "METHODS", "METRICS", "N_LIMIT"]

METHODS = ("auto", "axial", "greedy", "optimize")
METRICS = ("iou", "volume", "mean_distance", "hausdorff", "inertia")
DEFAULT_DENSITY = 801.0  # kg/m^3, apple flesh (msm.materials.LIBRARY["apple"])
MANY = 30  # more balls than this: smoothed rims in the exact-IoU refinement, small births, a long polish
# The most spheres a fit may have.  The fit's grid and its steps grow with n: n = 100 takes several
# seconds, and n = 10 000 ran 420 s without a word; above this limit fit() refuses (set
# msm.fitting.N_LIMIT to go further, at your own risk of hours).
N_LIMIT = 500
# the fitting grid grows as (n / 20) ** GRID_GROWTH above 20 spheres: the voxel stages only find the basin,
# the exact column IoU finishes (0.75 cost the YCB apple and lemon at N = 50 and 100 three times the soft-loss
# time of 0.3 for the same IoU to 2e-4)
GRID_GROWTH = 0.3


@dataclass
class FitReport:
    """How well a multi-sphere model matches its shape.

    Attributes
    ----------
    n : int, number of spheres
    volume_ratio : float, union volume / shape volume
    iou : float, intersection over union (exact in z, 400 columns across)
    mean_surface_distance_mm, hausdorff_mm : float
        Symmetric surface distances, millimetres (shape units if ``units == "unitless"``).
    inertia_error_pct : float
        Worst principal moment of the union against the shape, uniform density, percent.
    method : str, what was run (for ``auto``: what it chose)
    seconds : float, fitting time (metrics not included)
    units : "m" or "unitless"
    metric, tol : the tolerance asked for (None with a fixed ``n``)
    met : bool or None, whether ``tol`` was met
    density : float, kg/m^3 (per unit^3 for unit-less shapes)
    mass : float, kg
    mass_source : "shape" or "spheres"
    eval_seconds : float, time spent on the metrics
    tried : list of (n, error) pairs evaluated during a tolerance search
    warnings, notes : list of str
    """

    n: int
    volume_ratio: float
    iou: float
    mean_surface_distance_mm: float
    hausdorff_mm: float
    inertia_error_pct: float
    method: str
    seconds: float
    units: str = "m"
    metric: str = "iou"
    tol: float | None = None
    met: bool | None = None
    density: float | None = None
    mass: float | None = None
    mass_source: str = "shape"
    eval_seconds: float = 0.0
    tried: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    notes: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return asdict(self)

    def save(self, path) -> Path:
        import json

        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=1))
        tmp.replace(path)
        return path

    def table(self) -> str:
        """The report as a two-column text table."""
        lu = "mm" if self.units == "m" else "units (unit-less shape)"
        rows = [("spheres", f"{self.n}"), ("method", self.method),
                ("IoU", f"{self.iou:.4f}"), ("union / shape volume", f"{self.volume_ratio:.4f}"),
                (f"mean surface distance ({lu})", f"{self.mean_surface_distance_mm:.3f}"),
                (f"Hausdorff distance ({lu})", f"{self.hausdorff_mm:.3f}"),
                ("worst principal inertia error", f"{self.inertia_error_pct:.2f} %"),
                ("mass", f"{self.mass:.6g} kg" if self.mass is not None else "-"),
                ("density", f"{self.density:.6g} kg/m^3" if self.density is not None else "-"),
                ("mass properties from", self.mass_source),
                ("fit time", f"{self.seconds:.2f} s"), ("metric time", f"{self.eval_seconds:.2f} s")]
        if self.tol is not None:
            rows.insert(2, (f"tolerance on {self.metric}", f"{self.tol:g} ({'met' if self.met else 'NOT met'})"))
        w = max(len(k) for k, _ in rows)
        lines = [f"{k:<{w}}  {v}" for k, v in rows]
        lines += [f"warning: {x}" for x in self.warnings] + [f"note: {x}" for x in self.notes]
        return "\n".join(lines)


# ------------------------------------------------------------------ input
def _as_shape(obj, units=None):
    from ..shape import Shape

    if isinstance(obj, Shape):
        return obj
    if isinstance(obj, (str, Path)):
        return Shape.from_mesh(obj, units=units)
    try:
        import trimesh
    except ImportError:  # pragma: no cover
        trimesh = None
    if trimesh is not None and isinstance(obj, trimesh.Trimesh):
        return Shape.from_mesh(obj, units=units)
    raise ValueError(f"fit() takes a Shape, a trimesh.Trimesh or a mesh file path, got {type(obj).__name__}")


def _solid_of(shape):
    from ..meshfile import prepare_mesh
    from .solid import Solid

    if shape.mesh is not None:
        mesh = prepare_mesh(shape.mesh, what=shape.source or "mesh")
    else:
        mesh = shape.to_mesh()
        if not mesh.is_watertight:
            mesh = prepare_mesh(mesh, what="grid solid (marching cubes)")
    if not (mesh.volume > 0):
        raise ValueError(f"{shape.source or 'shape'}: the solid has zero volume; nothing to fit")
    return Solid(mesh)


# ------------------------------------------------------------------ fitting core
class _Fitter:
    """Fits for several n on one grid, caching the greedy order and the fits."""

    def __init__(self, solid, method, target_voxels=160_000, n_hint=20):
        from .methods import FitGrid

        self.solid = solid
        self.method = method
        self.grid = FitGrid(solid, target_voxels=target_voxels)
        self._greedy = None
        self._samples = None
        mom = solid.inertia_principal(1.0)
        gaps = [abs(mom[1] - mom[0]), abs(mom[2] - mom[1])]
        self.axisymmetric = min(gaps) / mom.max() < 0.05
        self.cache = {}
        self.target_voxels = int(target_voxels)
        self._coarse = None
        self._columns_by = {}
        # the fine refinement: 120 columns across (130 for many balls; the cost of a step goes as the
        # square: on the YCB apple, lemon, orange and strawberry at N = 5, 10, 20, 160 columns took 11%
        # more CPU for the same mean IoU to 2e-5, and at N = 50 and 100 on the apple and lemon 47% more
        # for +6e-4), 60 steps (150 at N = 100 took 20% more CPU for the same mean IoU)
        self.fine_columns = 120 if n_hint <= MANY else 130
        self.keep_starts = 2
        self.wide_iters = 30  # the wide soft-loss stage; 40 gains 2e-4 of mean IoU for 40% more time
        self.fine_iters = 60
        self.revive_rounds = 1 if n_hint <= 30 else 2  # each round stops the loop unless it gains
        # the final refinement of more than MANY balls, until five steps in a row gain less than
        # polish_ftol (None: methods.REFINE_FTOL) or polish_iters steps: on the YCB apple, lemon and orange
        # at N = 50 and 100 the old schedule (1200 steps to 1e-7, 4 revive rounds, 160 columns, the grid
        # growing as n^0.75) took 2 to 5 times the CPU for +0.003 of mean IoU; 600 steps to 1e-7 took 50%
        # more CPU than to 1e-6 for +0.0008
        self.polish_iters = 600
        self.polish_ftol = None

    def greedy(self, n):
        from .methods import greedy_order

        if self._greedy is None or (len(self._greedy[1]) < n and self._greedy_nmax < n):
            self._greedy_nmax = max(n, 2 * (0 if self._greedy is None else self._greedy_nmax))
            self._greedy = greedy_order(self.grid, self._greedy_nmax)
        c, r = self._greedy
        c, r = c[:n], r[:n]
        if len(r) < n:  # shape smaller than n inscribed balls: split the largest
            c = np.concatenate([c, np.repeat(c[:1], n - len(r), axis=0)
                                + 0.25 * np.random.default_rng(0).normal(size=(n - len(r), 3))])
            r = np.concatenate([r, np.full(n - len(r), max(r[0] * 0.5, 0.5))])
        return c, r

    def samples(self):
        if self._samples is None:
            self._samples = self.grid.samples()
        return self._samples

    def coarse(self):
        """A grid with about a quarter of the voxels, for comparing starts cheaply."""
        if self._coarse is None:
            from .methods import FitGrid

            nvox = int(np.prod(self.grid.dims))
            tv = max(40_000, self.target_voxels // 4)
            self._coarse = self.grid if nvox < 1.5 * tv else FitGrid(self.solid, target_voxels=tv)
        return self._coarse

    def columns(self, fine=False):
        """Column grids for exact-IoU refinement: coarse (about 100 across) and fine (more for many balls)."""
        from .methods import ColumnGrid

        key = "fine" if fine else "coarse"
        if key not in self._columns_by:
            self._columns_by[key] = ColumnGrid(self.solid, columns=self.fine_columns if fine else 100)
        return self._columns_by[key]

    def fit(self, n):
        if n in self.cache:
            return self.cache[n]
        from .methods import axial, optimize

        g = self.grid
        m = self.method
        if m == "greedy":
            c, r = self.greedy(n)
            label = "greedy"
        elif m == "axial":
            c, r = axial(g, n)
            label = "axial"
        elif m == "optimize":
            c, r = optimize(g, *self.greedy(n), samples=self.samples())
            cw, rw, _ = self.columns(fine=True).refine(*g.to_world(c, r), iters=self.fine_iters)
            c, r = g.to_voxels(cw, rw)
            label = "optimize from greedy"
        else:
            c, r, name = self._auto(n)
            label = f"auto: optimize from {name}"
        cw, rw = g.to_world(c, r)
        cw, rw, parked = _park_buried(self.columns(fine=True), cw, rw)
        if parked:
            label += f"; {parked} buried ball{'s' if parked > 1 else ''} parked"
        self.cache[n] = (cw, rw, label)
        return self.cache[n]

    def _auto(self, n):
        """Several starts, the best optimised on the voxel grids, then finished on the exact column IoU.

        Four stages, each a method: :meth:`_starts` (the layouts to try),
        :meth:`_coarse_stage` (all of them on the coarse voxel grid, the
        best kept), :meth:`_fine_stage` (the winner on the fine voxel grid,
        then L-BFGS on the exact column IoU) and :meth:`_revive` (balls that
        add nothing born again).
        Returns fine-grid voxel centres, radii and the winning start's name.
        """
        starts = self._starts(n)
        raw, (v, name, c, r) = self._coarse_stage(n, starts)
        cw, rw, v1, name = self._fine_stage(n, v, name, c, r, raw)
        cw, rw, name = self._revive(n, cw, rw, v1, name)
        return (*self.grid.to_voxels(cw, rw), name)

    def _starts(self, n):
        """Layouts of ``n`` balls on the coarse grid, by name: greedy set cover, inscribed balls on the
        long axis, Favier's axial layout, k-means of the inside, and the fit for ``n - 1`` (when known)
        plus a ball in the largest uncovered region."""
        from .methods import axial_medial, axial_start, greedy_order, kmeans_start, relocate_weakest

        g, gc = self.grid, self.coarse()
        starts = {}
        gc_greedy = greedy_order(gc, n) if gc is not g else self.greedy(n)
        if len(gc_greedy[1]) == n:
            starts["greedy"] = gc_greedy
        starts["medial axis"] = axial_medial(gc, n)
        starts["axial"] = axial_start(gc, n)
        if n >= 2:
            starts["k-means"] = kmeans_start(gc, n)
        prev = self.cache.get(n - 1)
        if prev is not None:
            cp, rp = gc.to_voxels(prev[0], prev[1])
            cp = np.vstack([cp, cp[:1]])
            rp = np.concatenate([rp, [0.0]])
            starts[f"fit for n={n - 1} plus a ball"] = relocate_weakest(gc, cp, rp, np.r_[np.ones(n - 1), -1.0], k=1)
        return starts

    def _coarse_stage(self, n, starts):
        """Each start gets the wide stage of the soft loss on the coarse voxel grid (forgiving basins),
        the best two the narrow stage, all scored by the exact column IoU; then the balls that add
        least are moved to the largest uncovered regions while that helps.

        Returns the best start as placed and the winner, each ``(IoU, name, centres, radii)`` (coarse
        voxels): an exact layout such as the medial balls of a spheroid can be better than the voxel
        grids resolve, so the fine stage polishes it too.
        """
        from .methods import optimize, relocate_weakest

        gc, cg = self.coarse(), self.columns()
        smp_c = gc.samples()
        quick = ((1.0, self.wide_iters), (0.4, 40))

        def score(c, r):
            return cg.iou(*gc.to_world(c, r))

        raw = max(((score(c0, r0), name, c0, r0) for name, (c0, r0) in starts.items()), key=lambda x: x[0])
        cands = []
        for name, (c0, r0) in starts.items():
            c1, r1 = optimize(gc, c0, r0, samples=smp_c, stages=quick[:1])
            cands.append((score(c1, r1), name, c1, r1))
        cands.sort(key=lambda x: -x[0])
        cands = cands[:self.keep_starts]
        for k, (_, name, c0, r0) in enumerate(cands):
            c1, r1 = optimize(gc, c0, r0, samples=smp_c, stages=quick[1:])
            cands[k] = (score(c1, r1), name, c1, r1)
        cands.sort(key=lambda x: -x[0])
        v, name, c, r = cands[0]
        for _ in range(2 if n >= 2 else 0):  # buried balls add nothing: move the weakest
            con = cg.contributions(*gc.to_world(c, r))
            c1, r1 = relocate_weakest(gc, c, r, con, k=max(1, n // 10))
            c1, r1 = optimize(gc, c1, r1, samples=smp_c, stages=quick)
            v1 = score(c1, r1)
            if v1 <= v:
                break
            v, c, r = v1, c1, r1
            if " + moves" not in name:
                name += " + moves"
        return raw, (v, name, c, r)

    def _fine_stage(self, n, v, name, c, r, raw):
        """The coarse winner and the plain greedy start get the wide stage on the fine voxel grid, the
        better the narrow stage and then L-BFGS on the exact column IoU
        (:meth:`~msm.fitting.methods.ColumnGrid.refine`); the best start as placed is refined the
        same way when it was about as good, and kept if better.

        Returns world centres, radii, the column IoU and the name.
        """
        from .methods import optimize

        g, gc, cols = self.grid, self.coarse(), self.columns(fine=True)
        fine = [(name, *g.to_voxels(*gc.to_world(c, r))), ("greedy", *self.greedy(n))]
        wide, narrow = ((1.0, self.wide_iters),), ((0.3, 50),)
        best = None
        for label, c0, r0 in fine:
            c1, r1 = optimize(g, c0, r0, samples=self.samples(), stages=wide)
            v1 = cols.iou(*g.to_world(c1, r1))
            if best is None or v1 > best[0]:
                best = (v1, c1, r1, label)
        c1, r1 = optimize(g, best[1], best[2], samples=self.samples(), stages=narrow)
        rim = 0.5 if n > MANY else 0.0
        cw, rw, v1 = cols.refine(*g.to_world(c1, r1), iters=self.fine_iters, rim=rim)
        name = best[3]
        if raw[0] >= v - 0.005:  # only a start about as good as placed as optimised can win
            cw2, rw2, v2 = cols.refine(*gc.to_world(raw[2], raw[3]), iters=self.fine_iters, rim=rim)
            if v2 > v1:
                cw, rw, v1, name = cw2, rw2, v2, f"{raw[1]} (as placed)"
        return cw, rw, v1, name

    def _revive(self, n, cw, rw, v1, name):
        """Balls that add nothing (buried, or shrunk to nothing: their gradient is zero, so the
        refinement cannot bring them back) are born again under the largest surface errors
        (:func:`~msm.fitting.methods.place_on_errors`) and the fit refined again, while that helps.

        Few balls: born large, the others shrunk a little, or else moved to the largest uncovered
        regions.  More than ``MANY``: born small (a tenth of the median radius) and settled with the
        others held (a newborn refined with the rest is soon buried again), then all refined on
        smoothed rims; and a long final refinement (the exact IoU of many balls climbs for hundreds
        of steps).  Returns world centres, radii and the name.
        """
        from .methods import place_on_errors, relocate_weakest

        g, cols = self.grid, self.columns(fine=True)
        many = n > MANY
        rim = 0.5 if many else 0.0
        for _ in range(self.revive_rounds):
            con = cols.contributions(cw, rw)
            dead = np.flatnonzero(con <= 1e-5 * v1)
            if len(dead) == 0:
                break
            cv, rv = g.to_voxels(cw, rw)
            if many:
                cb, rb = g.to_world(*place_on_errors(g, cv, rv, dead, shrink=1.0, rho_frac=0.1))
                moves = (lambda: cols.refine(cb, rb, iters=40, free=dead, rim=rim)[:2],)
            else:
                moves = (lambda: g.to_world(*place_on_errors(g, cv, rv, dead)),
                         lambda: g.to_world(*relocate_weakest(g, cv, rv, con, k=min(len(dead), max(1, n // 4)))))
            for move in moves:
                cw2, rw2, v2 = cols.refine(*move(), iters=self.fine_iters, rim=rim)
                if v2 > v1:
                    break
            if v2 <= v1:
                break
            cw, rw, v1 = cw2, rw2, v2
            if " + revived" not in name:
                name += " + revived"
        if many:
            cw2, rw2, v2 = cols.refine(cw, rw, iters=self.polish_iters, rim=rim, memory=50,  # 12: slower to climb
                                       ftol=self.polish_ftol)
            if v2 > v1:
                cw, rw = cw2, rw2
        return cw, rw, name


def _park_buried(cols, cw, rw):
    """Move balls that add nothing to the centre of the ball reaching deepest around them, at half its radius.

    A ball inside the union adds no volume, but one just under the surface
    still touches what the body hits once the contact overlap exceeds its
    depth, doubling the contact stiffness (a multi-sphere artefact).  Parked
    deep inside, it cannot touch anything.  Balls that each add less than
    1e-5 of IoU are parked, least first, until 2e-5 in all would be lost.
    Returns centres, radii and the number parked.
    """
    cw = np.array(cw, float).reshape(-1, 3)
    rw = np.array(rw, float).reshape(-1)
    if len(rw) > 1 and cols.fits(cw, rw):  # one kernel, which sweeps again only the rows a move touches
        from . import _kernels as K

        cw, rw, parked = K.park_buried(cols.start, cols.z, cols.x0, cols.y0, cols.h, cols.nx, cols.ny, cw, rw,
                                       1e-5, 2e-5)
        return cw, rw, int(parked)
    parked = np.zeros(len(rw), bool)  # balls off the columns: contributions by the solid's own columns
    lost = 0.0
    while len(rw) > 1:
        con = cols.contributions(cw, rw)  # again after each move: two coincident balls bury each other
        todo = np.flatnonzero((con <= 1e-5) & ~parked)  # less than 1e-5 of IoU: nothing
        if len(todo) == 0:
            break
        s = todo[int(np.argmin(con[todo]))]
        lost += max(float(con[s]), 0.0)
        if lost > 2e-5:  # many balls that each add little still add up (a dense row of them)
            break
        others = np.flatnonzero(np.arange(len(rw)) != s)
        # the ball reaching deepest around it (inside that one, half its radius adds nothing either)
        j = others[int(np.argmax(rw[others] - np.linalg.norm(cw[others] - cw[s], axis=1)))]
        cw[s] = cw[j]
        rw[s] = 0.5 * rw[j]
        parked[s] = True
    parked = int(parked.sum())
    return cw, rw, parked


def _iou(solid, cw, rw, columns):
    vs, vu, vi = solid.overlap(cw, rw, columns=columns)
    return float(vi / (vs + vu - vi))


def _error(solid, cw, rw, metric):
    from . import metrics as M

    if metric == "iou":
        return 1.0 - _iou(solid, cw, rw, 300)
    if metric == "volume":
        vs, vu, _ = solid.overlap(cw, rw, columns=300)
        return abs(vu / vs - 1.0)
    if metric in ("mean_distance", "hausdorff"):
        mean, haus = M.surface_distances(solid, cw, rw, count=3000)
        return (mean if metric == "mean_distance" else haus) / (2.0 * solid.eq_radius)
    if metric == "inertia":
        return M.inertia_error(solid, cw, rw)
    raise ValueError(f"unknown metric {metric!r}; choose one of {', '.join(METRICS)}")


def _search(fitter, tol, metric, n_max):
    """Smallest n with error <= tol: doubling, then bisection. Returns (n, tried)."""
    tried = {}

    def err(n):
        if n not in tried:
            cw, rw, _ = fitter.fit(n)
            tried[n] = _error(fitter.solid, cw, rw, metric)
        return tried[n]

    lo, n = 0, 1
    while True:
        if err(n) <= tol:
            hi = n
            break
        lo = n
        if n >= n_max:
            best = min(tried, key=lambda k: (tried[k], k))
            return best, False, tried
        n = min(n_max, max(n + 1, int(round(n * 1.6))))
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if err(mid) <= tol:
            hi = mid
        else:
            lo = mid
    return hi, True, tried


def check_n(n=None, n_max=None):
    """ValueError unless ``n`` (spheres) and ``n_max`` (a search's largest n) are whole numbers in 1..N_LIMIT."""
    for label, v, flag in (("n", n, "--n"), ("n_max", n_max, "--n-max")):
        if v is None:
            continue
        if (isinstance(v, bool) or not isinstance(v, (int, np.integer, float, np.floating))
                or not np.isfinite(v) or int(v) != v or v < 1):
            raise ValueError(f"{label} must be a whole number >= 1 (CLI {flag}), got {v!r}")
        if v > N_LIMIT:
            raise ValueError(f"{label} = {int(v)} spheres (CLI {flag}) is more than msm fits ({N_LIMIT}: the "
                             f"fit grows with n and would run for hours); use n <= {N_LIMIT}, or a tolerance "
                             f"(tol=, --tol), or raise msm.fitting.N_LIMIT in Python at your own risk")


def _scaled(shape, scale):
    """The unit-less ``shape`` in metres (``scale`` metres per shape unit), or ValueError."""
    if shape.units == "unitless":
        if scale is None:
            raise ValueError(f"{shape.source or 'the shape'} is unit-less (captured without a scale reference: "
                             "its lengths are pixels), so it cannot be fitted or dropped as if in metres; give "
                             "its scale: msm.fit(..., scale=METRES_PER_UNIT), or capture it with one (CLI "
                             "--diameter-mm D for the fruit's measured diameter, or --px-mm P for the pixel "
                             "size; shape_capture's scale=Scale(...))")
        if not (isinstance(scale, (int, float, np.floating)) and np.isfinite(scale) and scale > 0):
            raise ValueError(f"scale must be a positive number of metres per shape unit, got {scale!r}")
        return shape.scaled(float(scale))
    if scale is not None:
        raise ValueError(f"scale= is for unit-less shapes; {shape.source or 'this shape'} is already in metres "
                         "(give a mesh's unit with units=)")
    return shape


def fit(shape_or_mesh, *, n=None, tol=None, method="auto", metric="iou", density=None, mass=None,
        mass_from="shape", n_max=100, units=None, name=None, target_voxels=160_000, scale=None):
    """Fit a solid with overlapping spheres.

    Parameters
    ----------
    shape_or_mesh : Shape, trimesh.Trimesh or path
        The solid (a mesh file is loaded with :func:`msm.meshfile.load_mesh`).
    n : int, optional
        Exactly this many spheres.
    tol : float, optional
        Allowed error on ``metric`` (see the module docstring); the smallest
        ``n <= n_max`` meeting it is returned, or, with a warning, the best
        one found.
    method : "auto", "axial", "greedy" or "optimize"
    metric : "iou", "volume", "mean_distance", "hausdorff" or "inertia"
    density : float, kg/m^3, optional
    mass : float, kg, optional (overrides ``density``: density = mass / shape volume)
    mass_from : "shape" or "spheres"
        Mass properties of the source solid (default) or of the union of spheres.
    n_max : int, the largest n a tolerance search may use
    units : "m", "mm", "cm", "in", optional, for a mesh given without a Shape
    scale : float, m per shape unit, optional
        The scale of a unit-less shape (a capture without a scale reference),
        which is refused without it.
    name : str, optional, the model's name
    target_voxels : int, fitting grid size (about this many voxels)

    Returns
    -------
    model : MultiSphere
        Spheres in the principal frame (metres; shape units when unit-less),
        ``model.metadata["fit"]`` holds the report.
    report : FitReport
    """
    from ..body import MultiSphere
    from ..massprops import MassProperties
    from . import metrics as M

    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    if metric not in METRICS:
        raise ValueError(f"unknown metric {metric!r}; choose one of {', '.join(METRICS)}")
    if mass_from not in ("shape", "spheres"):
        raise ValueError(f"mass_from must be 'shape' or 'spheres', got {mass_from!r}")
    if (n is None) == (tol is None):
        raise ValueError("give exactly one of n (number of spheres) or tol (allowed error)")
    check_n(n, n_max)
    if n is not None:
        n = int(n)
    if tol is not None and not (np.isfinite(tol) and tol > 0):
        raise ValueError(f"tol must be a positive number (e.g. 0.02 for IoU >= 0.98), got {tol!r}")
    for label, val in (("density", density), ("mass", mass)):
        if val is not None and not (np.isfinite(val) and val > 0):
            raise ValueError(f"{label} must be positive and finite, got {val!r}")

    t0 = time.perf_counter()
    shape = _scaled(_as_shape(shape_or_mesh, units=units), scale)
    solid = _solid_of(shape)
    # finer grids for many spheres: about 100 voxels per sphere volume at least
    n_grid = n if n is not None else min(int(n_max), 40)
    fitter = _Fitter(solid, method, target_voxels=int(target_voxels * max(1.0, n_grid / 20.0) ** GRID_GROWTH),
                     n_hint=n_grid)
    warn = list(shape.metadata.get("warnings", []))
    notes = []
    met = None
    tried = []
    if n is not None:
        cw, rw, label = fitter.fit(n)
    else:
        n_best, met, tried_d = _search(fitter, float(tol), metric, int(n_max))
        cw, rw, label = fitter.fit(n_best)
        tried = sorted((int(k), float(v)) for k, v in tried_d.items())
        if not met:
            msg = (f"tolerance {tol:g} on {metric} not met with up to {n_max} spheres; returning the best "
                   f"found (n={n_best}, error {tried_d[n_best]:.4g}); raise n_max or loosen tol")
            warnings.warn(msg, stacklevel=2)
            warn.append(msg)
    seconds = time.perf_counter() - t0

    t1 = time.perf_counter()
    iou, vratio, vs, vu, vi = M.iou_volumes(solid, cw, rw, columns=400)
    mean_d, haus = M.surface_distances(solid, cw, rw)
    ierr = M.inertia_error(solid, cw, rw)
    eval_s = time.perf_counter() - t1

    # mass properties
    if mass is not None:
        rho = mass / (solid.volume if mass_from == "shape" else vu)
        if density is not None:
            notes.append("both mass and density given: the mass wins")
    elif density is not None:
        rho = float(density)
    else:
        rho = DEFAULT_DENSITY
        notes.append(f"no density or mass given: used {DEFAULT_DENSITY:g} kg/m^3 (apple flesh, "
                     "msm.materials.LIBRARY['apple'])")
    if scale is not None:
        notes.append(f"the unit-less shape was scaled by scale={scale:g} m per unit (not measured by msm)")
    if mass_from == "shape":
        mp = MassProperties(rho * solid.volume, solid.com, rho * solid.inertia_unit, solid.volume)
        model = MultiSphere(cw, rw, mass_properties=mp, name=name or _name_of(shape))
        model.mass_source = "shape"
    else:
        model = MultiSphere(cw, rw, density=rho, name=name or _name_of(shape))
        model.mass_source = "spheres"
    scale = 1000.0 if shape.units == "m" else 1.0
    report = FitReport(n=len(rw), volume_ratio=float(vratio), iou=float(iou),
                       mean_surface_distance_mm=mean_d * scale, hausdorff_mm=haus * scale,
                       inertia_error_pct=100.0 * ierr, method=label, seconds=seconds,
                       units=shape.units, metric=metric, tol=None if tol is None else float(tol), met=met,
                       density=float(model.mass / model.volume) if model.volume else rho,
                       mass=float(model.mass), mass_source=mass_from, eval_seconds=eval_s, tried=tried,
                       warnings=warn, notes=notes)
    vb = (np.asarray(solid.mesh.vertices, float) - model.frame_offset) @ model.frame_rotation
    model.metadata = {"fit": report.to_dict(), "source": shape.source, "units": shape.units,
                      "shape_volume": solid.volume, "fit_pitch": fitter.grid.pitch,
                      "shape_bounds_body": [vb.min(axis=0).tolist(), vb.max(axis=0).tolist()]}
    try:  # the shape's hull: the multi-sphere correction of every later drop (msm.dem.curvature)
        model.metadata["shape_hull_body"] = _shape_hull_body(shape, model)
    except Exception as exc:  # pragma: no cover - a shape without a mesh: the model drops uncorrected
        notes.append(f"no shape hull stored ({exc}); drops use the spheres alone")
    return model, report


def _shape_hull_body(shape, model):
    """:func:`msm.dem.curvature.shape_reference` of ``shape`` for ``model``, the same list, from scipy's hull.

    ``shape_reference`` keeps the vertices of trimesh's convex hull, which
    are qhull's (trimesh's options) in index order less those referenced
    only by zero-area triangles and those merged as duplicates (to
    ``trimesh.tol.merge``); when qhull's hull has neither, they are qhull's
    vertices in index order, taken here without building the hull's
    Trimesh (fix_normals, caches: 1/3 of the 20 to 45 ms on a 16k-face
    scan).  Any other hull goes to ``shape_reference`` itself.
    """
    import trimesh
    from scipy.spatial import ConvexHull

    from ..dem.curvature import shape_reference

    try:
        v = np.asarray(shape.to_mesh().vertices, float)
        hull = ConvexHull(v, qhull_options=str(trimesh.convex.QHULL_DEFAULT))
        vid = np.sort(hull.vertices)
        hv = hull.points[vid]
        tri = hull.points[hull.simplices]
        _, valid = trimesh.util.unitize(trimesh.triangles.cross(tri), check_valid=True)
        key = (hv * (10 ** trimesh.util.decimal_to_digits(trimesh.tol.merge))).round().astype(np.int64)
        plain = bool(valid.all()) and len(np.unique(key, axis=0)) == len(key)
    except Exception:  # noqa: BLE001  # pragma: no cover - qhull refused (trimesh retries with QJ): trimesh's own way
        plain = False
    if not plain:  # pragma: no cover - a degenerate or near-duplicate hull vertex: trimesh's own way
        return shape_reference(shape, model)
    return np.round((hv - model.frame_offset) @ model.frame_rotation, 7).tolist()


def _name_of(shape):
    src = shape.source or "body"
    return Path(src).stem if ("/" in src or "." in src) else src
