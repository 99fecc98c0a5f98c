"""Model no more than a scene needs: what each skip saves, with the results unchanged (issue 6).

The issue-2 scenario (10-sphere clump, 20 cm onto a rigid plane, dt 5 us, 0.5 s):

1. far bodies: the sub-spheres of a body whose bounding sphere is clear of every plane are
   skipped (``msm.drop(..., skip_far=True)``, the default) against computing them every step;
2. pair search: a single body needs none (``msm.drop`` runs none); what the inter-body broad
   phase (msm.dem.neighbors.find_pairs) would cost if it ran every step on the body's spheres,
   and that it would find nothing to do (all spheres belong to one body);
3. output: frames decimated to the recording stride (1 ms) against recording every step.

Prints medians of 5 (noisy shared machine: compare the ratios), and whether the impacts are
identical.  Run: python benchmarks/bench_skip.py
"""
import statistics
import time

import numpy as np

import msm


def clump():
    x = np.linspace(-0.045, 0.045, 10)
    return msm.MultiSphere(np.c_[x, np.zeros(10), np.zeros(10)], np.full(10, 0.03), mass=0.2, name="clump10")


def run(body, **kw):
    kw.setdefault("record_every", 1e-3)
    return msm.drop(body, 0.20, surface="rigid", material="rubber_adrub", restitution=0.62,
                    orientation=[0.0, 30.0, 0.0], contact="hertz_tsuji", dt=5e-6, duration=0.5, **kw)


def timed(fn, repeats=5):
    fn()  # compile / warm
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), out


def same(a, b):
    return [i.peak_normal_force for i in a.impacts] == [i.peak_normal_force for i in b.impacts] and \
        [i.restitution for i in a.impacts] == [i.restitution for i in b.impacts]


def main():
    body = clump()
    steps = 100_000
    t_skip, r_skip = timed(lambda: run(body, skip_far=True))
    t_all, r_all = timed(lambda: run(body, skip_far=False))
    print(f"1. far-body skip:  on {t_skip:.4f} s, off {t_all:.4f} s: speed-up {t_all / t_skip:.2f}x; "
          f"impacts identical: {same(r_skip, r_all)}")
    # 2. a pair search per step on one body's spheres
    from msm.dem.neighbors import find_pairs

    pos = body.centers + np.array([0.0, 0.0, 0.1])
    ids = np.zeros(body.n, np.int64)
    pairs, buf = find_pairs(pos, body.radii, ids, 0.001)
    t0 = time.perf_counter()
    reps = 2000
    for _ in range(reps):
        pairs, buf = find_pairs(pos, body.radii, ids, 0.001, buffer=buf)
    per = (time.perf_counter() - t0) / reps
    print(f"2. pair search:    {per * 1e6:.1f} us per call, x {steps} steps = {per * steps:.3f} s against the "
          f"whole run's {t_skip:.4f} s ({per * steps / t_skip:.1f}x the run); pairs found for one body: "
          f"{len(pairs)} (nothing to compute, so drop runs none)")
    t_dec, r_dec = timed(lambda: run(body, record_every=1e-3))
    t_every, r_every = timed(lambda: run(body, record_every=5e-6))
    print(f"3. output stride:  1 ms {t_dec:.4f} s ({r_dec.n_frames} frames), every step {t_every:.4f} s "
          f"({r_every.n_frames} frames): speed-up {t_every / t_dec:.2f}x; impacts identical: {same(r_dec, r_every)}")
    # the curvature correction's cost on the same run
    from msm.dem.curvature import ContactCurvature

    curv = ContactCurvature.from_body(body)
    t_c, _ = timed(lambda: run(body, curvature=curv))
    print(f"(curvature correction on: {t_c:.4f} s, {t_c / t_skip:.2f}x the plain run)")


if __name__ == "__main__":
    main()
