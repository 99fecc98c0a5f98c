"""How good can N balls get? A random multi-start search on the exact IoU, to compare ``msm.fit`` against.

Run ``python benchmarks/bench_fit_search.py [--n 10] [--starts 300] [--only oblate,apple]``.
For each shape: ``starts`` random layouts (a third each: inscribed balls at
random inside points, equal balls of the volume-equivalent size, inscribed
balls at points drawn towards the medial region), each refined by L-BFGS on
the exact column IoU (:meth:`msm.fitting.methods.ColumnGrid.refine`, 90
columns, smoothed rims), the best few again on 200 columns, the winner
polished; prints the best IoU found
(exact, 400 columns) beside what ``msm.fit`` returns.  It is the evidence
behind the claim that IoU 0.97 at N = 10 on the oblate and the dimpled
apple, and 0.95 on the YCB apple, are out of reach of any 10 balls.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

import msm
from msm.fitting import _as_shape, _iou, _solid_of, shapes
from msm.fitting.methods import ColumnGrid, FitGrid

HERE = os.path.dirname(os.path.abspath(__file__))
MESHES = os.path.join(HERE, "..", "..", "shared", "data", "meshes")
SOURCES = {"oblate": lambda: shapes.by_name("oblate"), "apple": lambda: shapes.by_name("apple"),
           "ycb_013_apple": lambda: os.path.join(os.environ.get("MSM_MESHES", MESHES), "ycb_013_apple.ply")}


def search(solid, n, starts, seed=0, rim=0.5):
    """Best (IoU, centres, radii) over ``starts`` random layouts of ``n`` balls.

    ``rim``: the refinement's smoothed rims (0: exact chords, whose noisy
    derivative can stop the steps early; see ``ColumnGrid``).
    """
    coarse, fine = ColumnGrid(solid, columns=90), ColumnGrid(solid, columns=200)
    g = FitGrid(solid, 200_000)
    iv = np.argwhere(g.inside)
    pts = g.origin + iv * g.pitch
    depth = -g.sd[tuple(iv.T)] * g.pitch
    w = np.maximum(depth, 0.0) ** 3
    rng = np.random.default_rng(seed)
    best = (0.0, None, None)
    for k in range(starts):
        if k % 3 == 2:  # towards the medial region
            idx = rng.choice(len(pts), n, replace=False, p=w / w.sum())
            c, r = pts[idx], depth[idx] * rng.uniform(1.0, 1.3)
        else:
            idx = rng.choice(len(pts), n, replace=False)
            c = pts[idx]
            r = (np.maximum(depth[idx], 2 * g.pitch) if k % 3 == 0
                 else np.full(n, solid.eq_radius * n ** (-1 / 3) * rng.uniform(1.0, 1.6)))
        c1, r1, v = coarse.refine(c, r, iters=300, rim=rim)
        if v > best[0] - 0.003:
            c2, r2, v2 = fine.refine(c1, r1, iters=150, rim=rim)
            if v2 > best[0]:
                best = (v2, c2, r2)
    c, r, v = fine.refine(best[1], best[2], iters=600, rim=rim)  # the winner polished
    return (v, c, r) if v > best[0] else best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=10)
    ap.add_argument("--starts", type=int, default=300)
    ap.add_argument("--only", default=",".join(SOURCES))
    ap.add_argument("--rim", type=float, default=0.5, help="smoothed rims for the refinement (0: exact chords)")
    a = ap.parse_args(argv)
    print(f"{'shape':<16} {'N':>3} {'starts':>6} {'best found':>10} {'msm.fit':>8} {'search s':>8}")
    for name in a.only.split(","):
        src = SOURCES[name]()
        solid = _solid_of(_as_shape(src, units="m"))
        t0 = time.perf_counter()
        v, c, r = search(solid, a.n, a.starts, rim=a.rim)
        secs = time.perf_counter() - t0
        _, rep = msm.fit(src, n=a.n, units="m")
        print(f"{name:<16} {a.n:>3} {a.starts:>6} {_iou(solid, c, r, 400):>10.4f} {rep.iou:>8.4f} {secs:>8.1f}",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
