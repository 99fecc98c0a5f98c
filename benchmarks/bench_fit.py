"""Multi-sphere fitting benchmark: IoU, surface distances, inertia error and time per shape and N.

Run ``python benchmarks/bench_fit.py [--quick]``.  Prints one table with the
best peer tool's IoU at the same N beside ours (peers: CLUMP, MSS, MorphIt,
from the issue and ``shared/benchmarks/fitting-peers.md``), then the issue's
targets, each met or missed.  ``IoU`` is the report's (exact in z);
``vox IoU`` counts 6 million voxel centres, the way the peer figures were
measured.  Times are fit times (mesh loading included, metrics excluded) on
this machine: noisy when shared, so ``--repeat 3`` prints medians.
"""
from __future__ import annotations

import argparse
import glob
import os
import sys
import time

import numpy as np

import msm
from msm.fitting import _as_shape, _solid_of, shapes
from msm.fitting.metrics import voxel_iou

PEERS = {  # best IoU of CLUMP / MSS / MorphIt at N (issue 3 and fitting-peers.md)
    "prolate": {5: 0.975, 10: 0.992, 20: 0.998, 50: 1.000, 100: 1.000},
    "oblate": {5: 0.907, 10: 0.943, 20: 0.958, 50: 0.98, 100: 0.993},
    "apple": {5: 0.946, 10: 0.950, 20: 0.962, 50: 0.98, 100: 0.99},
    "banana": {5: 0.52, 10: 0.85, 20: 0.959, 50: 0.95, 100: 0.971},
    "ycb_013_apple": {5: 0.907, 10: 0.917, 20: 0.932},
    "ycb_014_lemon": {5: 0.958, 10: 0.957, 20: 0.964},
    "ycb_017_orange": {5: 0.963, 10: 0.969, 20: 0.959},
    "ycb_012_strawberry": {5: 0.907, 10: 0.933, 20: 0.943},
    "ycb_011_banana": {5: 0.693, 10: 0.842, 20: 0.904},
}
HERE = os.path.dirname(os.path.abspath(__file__))
MESHES = os.path.join(HERE, "..", "..", "shared", "data", "meshes")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="N = 5, 10, 20 only")
    ap.add_argument("--only", default=None, help="comma-separated shape names")
    ap.add_argument("--repeat", type=int, default=1, help="fit each case this many times; the median time is shown")
    a = ap.parse_args(argv)
    ns_an = [5, 10, 20] if a.quick else [5, 10, 20, 50, 100]
    jobs = [(nm, (lambda nm=nm: shapes.by_name(nm)), ns_an) for nm in ("prolate", "oblate", "apple", "banana")]
    mesh_dir = os.environ.get("MSM_MESHES", MESHES)
    for p in sorted(glob.glob(os.path.join(mesh_dir, "*.ply"))):
        nm = os.path.splitext(os.path.basename(p))[0]
        jobs.append((nm, (lambda p=p: p), [5, 10, 20]))
    if a.only:
        keep = set(a.only.split(","))
        jobs = [j for j in jobs if j[0] in keep]
    msm.fit(shapes.by_name("sphere"), n=1, units="m")  # compile the kernels first
    hdr = (f"{'shape':<20} {'N':>4} {'IoU':>7} {'vox IoU':>7} {'peer':>6} {'V/V0':>6} {'mean mm':>8} "
           f"{'Haus mm':>8} {'I err %':>8} {'fit s':>6}  method")
    print(hdr)
    print("-" * len(hdr))
    rows = {}
    for nm, make, ns in jobs:
        src = make()
        for n in ns:
            times = []
            for _ in range(max(1, a.repeat)):
                model, r = msm.fit(src, n=n, units="m")
                times.append(r.seconds)
            r.seconds = float(np.median(times))
            solid = _solid_of(_as_shape(src, units="m"))
            c = model.centers @ model.frame_rotation.T + model.frame_offset
            vox = voxel_iou(solid, c, model.radii)
            rows[nm, n] = (r.iou, r.seconds)
            peer = PEERS.get(nm, {}).get(n)
            ps = f"{peer:.3f}" if peer is not None else "  -  "
            print(f"{nm:<20} {r.n:>4} {r.iou:>7.4f} {vox:>7.4f} {ps:>6} {r.volume_ratio:>6.3f} "
                  f"{r.mean_surface_distance_mm:>8.3f} {r.hausdorff_mm:>8.2f} {r.inertia_error_pct:>8.2f} "
                  f"{r.seconds:>6.2f}  {r.method}", flush=True)
    print()
    for line in targets(rows):
        print(line)
    return 0


def targets(rows):
    """The issue's targets against the measured rows ({(shape, n): (iou, seconds)})."""
    out = []

    def check(label, ok):
        out.append(f"{'met   ' if ok else 'MISSED'}  {label}")

    behind = [f"{nm} N={n} {v:.4f} < {PEERS[nm][n]:.3f}" for (nm, n), (v, _) in rows.items()
              if n in PEERS.get(nm, {}) and round(v, 3) < PEERS[nm][n]]
    check("at every N at least the best peer (to the peers' 3 decimals)"
          + (": " + "; ".join(behind) if behind else ""), not behind)
    for nm, n, goal in (("oblate", 10, 0.97), ("apple", 10, 0.97), ("banana", 20, 0.96), ("banana", 100, 0.99)):
        if (nm, n) in rows:
            check(f"{nm} N={n}: {rows[nm, n][0]:.4f} >= {goal}", rows[nm, n][0] >= goal)
    scans = sorted({nm for nm, _ in rows if nm.startswith("ycb_") and "banana" not in nm})
    for nm in scans:
        best = max((v for (m, n), (v, _) in rows.items() if m == nm and n <= 10), default=float("nan"))
        check(f"{nm}: best IoU with at most 10 spheres {best:.4f} >= 0.95", best >= 0.95)
    slow = [(nm, n, s) for (nm, n), (_, s) in rows.items() if nm.startswith("ycb_") and n <= 20]
    if slow:
        worst = max(slow, key=lambda t: t[2])
        check(f"fit time at N <= 20 on the 16k-face scans: worst {worst[2]:.2f} s ({worst[0]} N={worst[1]}) <= 2 s",
              worst[2] <= 2.0)
    return out


if __name__ == "__main__":
    sys.exit(main())
