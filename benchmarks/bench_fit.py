"""Multi-sphere fitting benchmark: IoU, surface distances, inertia error and time per shape and N.

Run ``python benchmarks/bench_fit.py [--quick]``.  Prints one table with the
best peer tool's IoU at the same N beside ours (peers: CLUMP, MSS, MorphIt,
from the issue and ``shared/benchmarks/fitting-peers.md``), then the issue's
targets, each met or missed.  ``IoU`` is the report's (exact in z);
``vox IoU`` counts 6 million voxel centres, the way the peer figures were
measured.  Times are fit times (mesh loading included, metrics excluded) on
this machine: noisy when shared, so ``--repeat 3`` prints medians.

``python benchmarks/bench_fit.py --speed [--repeat 3]`` is issue 17's
fitting-speed check: for the YCB apple, lemon and orange (16 384-face scans)
at N = 5, 10, 20, 50, 100 it prints the CPU seconds (process time) of one
``msm.fit`` call in a warm process (numba's compile excluded: the kernels are
compiled first and that time printed apart), wall seconds and the load
average, the report's IoU and the voxel IoU beside the stored peer figures of
``shared/benchmarks/fitting-peers.md`` (MorphIt-B, the best peer at N <= 20;
CLUMP, MSS and MorphIt are not installed here, so no peer is run and every
peer figure is a stored one), and whether each target is met.

How the N = 50 and 100 targets are read: ``fitting-peers.md`` stores no
peer IoU or time per scan at N = 50 or 100 (only MorphIt-B at N <= 20, IoU
0.907 to 0.969 in 0.18 to 0.55 s, and "Ferellec-McDowell or MSS do better
near N = 100" without figures), and no stored peer figure reaches msm's IoU
at any N, so the target is msm's IoU (above every stored peer IoU) within
the slowest peer time the issue gives at N = 100, 3 CPU s.

Session 8 figures (built kernels on both sides, this branch and main 4b0c546 alternated run by
run, two sittings of three runs, load 2.3-3.9; the same spheres and report values bit for bit in
the 20 scan fits at N = 5-100, JIT and built): N = 100 medians apple 3.67 / 2.88, lemon 2.88 / 2.32,
orange 2.95 / 2.41, strawberry 2.81 / 2.28 CPU s (main 4.04 / 3.54, 3.30 / 2.53, 3.34 / 2.95, 3.16 /
2.73; summed 0.89x and 0.84x), single runs 2.06-3.69 (main 2.42-4.25); a third sitting with the
final parking (main first, load 2.7-4.0): 2.84 / 2.25 / 2.20 / 2.00 (main 3.65 / 2.29 / 2.50 / 2.31;
0.86x), runs 1.82-3.15 (main 2.14-3.76), N = 50 worst 2.02, N <= 20 worst 0.82: every run under 3 s
is not met at this load (11 of 12, the apple 3.15 once).  What changed: the exact-IoU refinement's L-BFGS loop is one kernel
(column_refine; the same steps, its dot products BLAS ddot as numpy's @), which takes the Python
loop's 0.12 CPU s out of the apple's six N = 100 refinements (1.79 against 1.91, JIT both, load
3.1): those are now nearly all column_iou_grad; the parking is one kernel (park_buried) that after
each move sweeps again only the columns the ball left and splits, on those it entered, the gaps
of the ball it is parked in, in place, and sums again from the first row a move touched (0.25-0.34
against 0.49-0.61 CPU s on the orange's N = 100 parking; its cost now the re-sum of the kept gaps,
~465,000 at first, in column_unique's order, from that row on, and the split columns, ~2,900 a
move inside the big balls).  Left: the apple's N = 100 time is the 681 exact-IoU
gradients (~1.7 CPU s at load 3) and the soft loss (~0.5); only a cheaper gradient or fewer steps
(which so far cost IoU) would bring its every run under 3 s on a busy machine.

Session 7 figures (JIT on both sides, this branch and main c48745c alternated run by run, two
sittings of three runs, load 4.7-6.6 and 3.7-4.2; the same spheres and report values bit for bit in
the 20 scan fits at N = 5-100; README table): N = 100 medians of 6 runs 2.60 to 3.26 CPU s (main 2.69
to 3.24; 11.64 against 12.22 s summed over the four scans, the lemon 2.60 against 3.08), single runs
2.31 to 3.86 (main 2.33 to 3.88): every run under 3 s is not met at these loads; a third sitting
(main first, load 1.8-3.0) 2.58 to 3.44 (main 2.59 to 3.25), a fourth (this branch first, load
1.0-2.1) 2.03 to 2.61, every run 2.02 to 2.99 (main 2.55 to 2.79, runs to 3.23).  What changed: the
exact-IoU gradient's row unions skip the balls held in another ball with 1e-6 r to spare, over the
whole grid (|c_s - c_t| + r_s < r_t) or row by row (the ball's disc in the row's plane inside the
row's widest disc or the one that last held it): their chords change no column's union, nor which
ball owns its ends (N = 100: a sixth of the lemon's (ball, column) pairs are whole-grid held, a
third row by row; the apple's balls hardly nest, 12% of its pairs); the soft loss leaves held balls
out of each block's candidates (never the nearest, the others' order kept; up to 90 of 100 balls in
the soft stages).  Per call on the layouts the N = 100 fits pass (old and new kernels alternated in
one process, load 5.9-8): column_iou_grad lemon 1.49 -> 1.19 ms, orange 1.21 -> 1.10, apple 2.25 ->
2.20; min_union_loss apple 2.48 -> 2.14 ms, orange 2.47 -> 1.96.  Where an N = 100 fit's CPU goes
(apple, load 3.7, 3.2 s, first fit of its process): column_iou_grad 1.45 s (681 calls: 6 refines,
the polish 423 of them; about one evaluation a step: a 60-step refine makes 62 to 70), the
refinement's Python (the L-BFGS two-loop over 50 pairs a step, numpy calls) 0.24, min_union_loss
0.55 (216 calls), greedy orders 0.17, mesh load and report metrics ~0.35; the parking's column_unique 0.03 s for
the apple but 0.32 (lemon, 49 calls) and 0.44 (orange, 57 calls): it is recomputed after each of
~50 moves.  Tried and not kept: the columns' state in _row_unions updated branch-free in the half
chords' loop (separate arrays, or interleaved in one), which LLVM (znver5) left scalar, 1.5x slower;
the balls taken by decreasing radius (ties to the lower index, same bits), 1.19x slower on the apple;
ball_uncovered's count branch-free, the same time.  Left: an incremental parking (contributions
kept per row, only the rows a move touches redone) changes the rounding of the contributions, and the
two-loop as a numba kernel needs a new built kernel (msm/dem/aot.py ENTRIES and the signature file).

Session 6 figures (one sitting per group, load average 4.8 to 5.6 at N <= 20 and 4.5 to 6.0 at N =
50 and 100; the code before (e416137) and after alternated process by process, medians of 10 fits at
N <= 20 and of 3 at N = 50 and 100; the same spheres, report values and stored hull bit for bit in
all 43 fits of this benchmark's table and --speed; README table): N = 5 to 20 0.46 to 0.87 CPU s
(were 0.51 to 0.93), N = 50 1.20 to 1.98 s (were 1.47 to 2.88), N = 100 2.67 to 3.62 s (were 3.66 to
4.35), strawberry included.  The soft loss's nearest-ball search runs candidate by candidate over a
block's points (vectorised, the same tests per point in the same order), the parking's contributions
(column_unique) visit only the balls over a column, and the report, the BLAS limit, the stored hull
and the inside distance transforms lost set-up done again per call (the report's surface distances,
lemon, load 5: N = 100 0.23 -> 0.11 s, N = 20 0.081 -> 0.059 s).  Run to run, a fit's CPU time
varies by +-15% on this machine when shared (the lemon at N = 20: 0.67 to 1.00 s).

Session 5 figures (one sitting, load average 5.8 to 7.3, medians of 3, the
code before (799eafe) and after run in turn; the same spheres bit for bit in
all 41 fits of this benchmark's table and --speed; README table): N = 5 to
20 0.60 to 1.08 CPU s (were 0.72 to 2.54), N = 50 1.63 to 2.62 s (were 4.25
to 11.05), N = 100 3.64 to 4.40 s (were 11.74 to 18.29), strawberry
included.  The column kernels find a column's union by comparisons where its
chords chain (column_iou_grad 21 -> 2.4 ms at the apple's N = 100 polish
layout), the soft loss reads contiguous candidates, the greedy cover counts
line by line.  Where an N = 100 fit's CPU goes now (apple, load 7, 4.1 s):
exact-IoU refinement 1.96 s (681 gradients, 2.5 ms each; 1.9 of it in the
revival rounds and the polish), soft voxel loss 0.92 (216 evaluations;
coarse stage 0.80, fine stage 0.66 with their refinements), greedy orders
0.35, report metrics 0.35 (surface distances 0.25), one-pass contributions
0.13, k-means 0.11, voxel grids 0.10.  The L-BFGS line search takes about
one evaluation a step (the apple's polish: 423 evaluations; the orange's at
N = 50: 643 for its 600 steps), so fewer evaluations means fewer steps.
Tried and not kept (session 5, load 7, single runs): the polish's first
300 steps on the 100-column grid and the other 300 on the fine one (coarse
to fine) lost IoU in 7 of the 16 N = 50 / 100 cases (up to 0.0016, the
orange at N = 100; the scans' four largest losses) for 3.5% less CPU in all
(within the noise); the one-pass contributions
(column_unique) binned by row were no faster (its end sort dominates; session 6 keeps each row's
end orders from column to column instead, 2x).  Session 6, apple N = 100 (JIT, load 1.9): the 681
exact-IoU gradients are about 1.8 ms each at the polish layout, 1.6 of it _row_unions; computing its
rim quadratic only on the rim columns (no divisions elsewhere), or updating each column's extreme ends
and chain by selects instead of branches, was no faster (load 1.5 to 1.9, medians of 3 passes over 56
recorded layouts).

Session 4 figures (2-core machine shared with other work, load average 4.8
to 8.1; medians of 3, the code before and after interleaved in one sitting;
the fits are the same bit for bit): N = 5 to 20 0.5 to 1.0 CPU s (were 0.6
to 1.4), N = 50 1.9 to 3.3 s (were 3.0 to 5.3), N = 100 5.0 to 6.0 s (were
7.8 to 12.0); held out, the strawberry 0.7 to 1.0, 3.1 and 4.6 s (were 0.9
to 1.2, 4.4 and 7.0).  Where an N = 100 fit's CPU goes now (apple, load 3
to 4, 6.9 s): starts 0.25 s, coarse stage 1.0, fine stage 0.9 (0.4 of it
the 60-step exact-IoU refinement), revival rounds 1.3 and the 600-step
polish 2.7 (both exact-IoU refinement on 130 columns), parking 0.08, report
metrics 0.38.  What the late stages buy at N = 100 (apple, lemon, orange):
the polish 0.0017 / 0.0030 / 0.0073 of IoU, the revival rounds 0.0019 /
0.0033 / 0.0026.  Tried and not kept (single runs, old kernels, load 3.5
to 5.5): polishing on 100 columns saved 8 to 16% of the fit for 0.0003 to
0.0005 less IoU, 200 polish steps instead of 600 19 to 39% (N = 50 and 100)
for 0.0008 to 0.0046 less, holding buried balls out of the polish 0 to 15%
for up to 0.0025 less (they come back to life in it), fewer k-means points
lost 0.008 on the orange at N = 50 (another start won).  At N <= 20 one start
kept for the narrow stage, 20 wide steps or 40 fine steps saved under 10%
(within the noise of a shared machine) for up to 0.007 less IoU (strawberry).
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
# stored peer figures (shared/benchmarks/fitting-peers.md): the best tool by IoU at N, its IoU and CPU s;
# none are stored at N = 50 or 100 per scan (the issue: "0.1 to 3 CPU-s for the peers" at N = 100)
PEER_CPU = {
    "ycb_013_apple": {5: ("MorphIt-B", 0.907, 0.26), 10: ("MorphIt-B", 0.917, 0.35), 20: ("MorphIt-B", 0.932, 0.51)},
    "ycb_014_lemon": {5: ("MorphIt-B", 0.958, 0.20), 10: ("MorphIt-B", 0.957, 0.30), 20: ("MorphIt-B", 0.964, 0.54)},
    "ycb_017_orange": {5: ("MorphIt-B", 0.963, 0.18), 10: ("MorphIt-B", 0.969, 0.35), 20: ("MorphIt-B", 0.959, 0.51)},
    "ycb_012_strawberry": {5: ("MorphIt-B", 0.907, 0.25), 10: ("MorphIt-B", 0.933, 0.35),
                           20: ("MorphIt-B", 0.943, 0.55)},
    "ycb_011_banana": {5: ("MorphIt-Obj", 0.693, 0.24), 10: ("MorphIt-B", 0.842, 0.27), 20: ("MorphIt-B", 0.904, 0.44)},
}
PEER_N100_CPU = 3.0  # the slowest of the "0.1 to 3 CPU-s for the peers" at N = 100 (IoU not stored)
SPEED_SCANS = ("ycb_013_apple", "ycb_014_lemon", "ycb_017_orange")
SPEED_NS = (5, 10, 20, 50, 100)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="N = 5, 10, 20 only")
    ap.add_argument("--only", default=None, help="comma-separated shape names")
    ap.add_argument("--repeat", type=int, default=1, help="fit each case this many times; the median time is shown")
    ap.add_argument("--speed", action="store_true", help="issue 17: CPU s and IoU per N on the YCB scans vs the peers")
    ap.add_argument("--ns", default=None, help="with --speed: comma-separated N (default 5,10,20,50,100)")
    a = ap.parse_args(argv)
    if a.speed:
        return speed(a)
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


def speed(a):
    """Issue 17's fitting targets: CPU s and IoU per N against the fastest stored peer figure reaching that IoU."""
    mesh_dir = os.environ.get("MSM_MESHES", MESHES)
    scans = [nm for nm in (a.only.split(",") if a.only else SPEED_SCANS)]
    ns = [int(x) for x in a.ns.split(",")] if a.ns else ((5, 10, 20) if a.quick else SPEED_NS)
    c0, w0 = time.process_time(), time.perf_counter()
    msm.fit(shapes.by_name("sphere"), n=1, units="m")  # numba: compile (or load the cache) first
    print(f"warm-up (numba compile or cache load, imports): {time.process_time() - c0:.2f} CPU s, "
          f"{time.perf_counter() - w0:.2f} s wall")
    print("peer figures are stored ones (shared/benchmarks/fitting-peers.md): CLUMP, MSS and MorphIt are not "
          "installed here")
    from msm.dem.aot import why_not

    why = why_not()
    print("timed: one msm.fit(path, n=N) call in this warm process (mesh load, fit, report metrics, the stored "
          "hull), CPU s = process time; fitting kernels: "
          + ("built ahead of time" if why is None else f"numba JIT ({why}; compiled or cache-loaded in the warm-up)"))
    hdr = (f"{'scan':<16} {'N':>4} {'CPU s':>6} {'wall s':>6} {'load':>5} {'IoU':>7} {'vox IoU':>7}  "
           f"{'fastest peer with IoU >= ours (stored)':<40} {'peer at this N (stored)':<28}")
    print(hdr)
    print("-" * len(hdr))
    rows = {}
    for nm in scans:
        path = os.path.join(mesh_dir, nm + ".ply")
        peers = PEER_CPU.get(nm, {})
        for n in ns:
            runs = []
            for _ in range(max(1, a.repeat)):
                c1, w1 = time.process_time(), time.perf_counter()
                model, r = msm.fit(path, n=n, units="m")
                runs.append((time.process_time() - c1, time.perf_counter() - w1))
            cpu = float(np.median([x[0] for x in runs]))
            wall = float(np.median([x[1] for x in runs]))
            solid = _solid_of(_as_shape(path, units="m"))
            c = model.centers @ model.frame_rotation.T + model.frame_offset
            vox = voxel_iou(solid, c, model.radii)
            reach = [(t, tool, m, v) for m, (tool, v, t) in peers.items() if v >= round(r.iou, 3)]
            fast = (f"{min(reach)[1]} N={min(reach)[2]} IoU {min(reach)[3]:.3f} {min(reach)[0]:.2f} s" if reach
                    else "none reaches it")
            same = (f"{peers[n][0]} IoU {peers[n][1]:.3f} {peers[n][2]:.2f} s" if n in peers
                    else (f"N=100: 0.1 to {PEER_N100_CPU:g} s (IoU ?)" if n == 100 else "-"))
            rows[nm, n] = (r.iou, cpu, vox, min(reach)[0] if reach else None)
            print(f"{nm:<16} {n:>4} {cpu:>6.2f} {wall:>6.2f} {os.getloadavg()[0]:>5.2f} {r.iou:>7.4f} {vox:>7.4f}  "
                  f"{fast:<40} {same:<28}", flush=True)
    print()
    for line in speed_targets(rows):
        print(line)
    return 0


def speed_targets(rows):
    """Issue 17's fitting targets against {(scan, n): (iou, cpu_s, vox_iou, fastest peer s reaching it or None)}."""
    out = []

    def check(label, ok):
        out.append(f"{'met   ' if ok else 'MISSED'}  {label}")

    small = [(nm, n, cpu) for (nm, n), (_, cpu, _, _) in rows.items() if n <= 20]
    if small:
        worst = max(small, key=lambda t: t[2])
        check(f"N <= 20 on a 16k-face scan in at most 1 CPU s: worst {worst[2]:.2f} s ({worst[0]} N={worst[1]})",
              worst[2] <= 1.0)
    for n in (50, 100):
        got = [(nm, v, cpu, peer) for (nm, m), (v, cpu, _, peer) in rows.items() if m == n]
        if not got:
            continue
        # the peers' time at N = 100 is the issue's (0.1 to 3 CPU s, IoU not stored); none is stored at N = 50,
        # where the N = 100 bound is used (a peer asked for fewer spheres is presumably no slower)
        bound = PEER_N100_CPU
        worst = max(got, key=lambda t: t[2])
        beaten = all(peer is None for *_, peer in got)
        check(f"N = {n}: worst {worst[2]:.2f} CPU s ({worst[0]}, IoU {worst[1]:.4f}) within {bound:g} s "
              f"(no stored peer reaches these IoUs at any N: {'yes' if beaten else 'NO'}; the peers' own N = {n} "
              f"IoU is not stored, so this compares with their time only)", worst[2] <= bound and beaten)
    return out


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
