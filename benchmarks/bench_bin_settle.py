"""Settle a bin of 1000 apples for real and print the CPU and wall time.

Issue 7: "settled in minutes"; issue 17: under a minute of CPU.

The bin scene: 1000 five-sphere apples (7 cm) inserted at random
(seeded) into an open 1.2 x 1.0 x 0.6 m wooden bin up to 0.9 m, then `Scene.settle` until the
total kinetic energy is below the rest threshold, or `--max-time` seconds of simulated time.
Prints wall and CPU time, simulated time, whether it came to rest, and the pile's height.

Run: python benchmarks/bench_bin_settle.py [--k 1000] [--max-time 3.0] [--sleep] [--no-events]
    [--dt-factor 1.0]
(--no-events: Scene.run(contact_events=False), the same motion without the per-partner contact
events, which cost about a third of the step of the settling pile.  --dt-factor F: F x the
automatic step (dt=; the automatic one resolves contacts at the estimated 4.1 m/s on the floor
and 8.3 m/s between apples, while the run meets 1.6 and 3.6 m/s: docs/performance.md, session 8,
compares the pile, the events' peak forces and the stop at F = 1.25 and 1.5 with F = 1 and 1.001).)
"""
import argparse
import time

import numpy as np

import msm
from msm.dem.containers import OpenBox
from msm.dem.scene import fill_bin


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--k", type=int, default=1000)
    ap.add_argument("--max-time", type=float, default=3.0)
    ap.add_argument("--sleep", action="store_true", help="let quiet apples sleep (Scene.run(sleep=True), issue 14)")
    ap.add_argument("--no-events", action="store_true",
                    help="without the contact events (contact_events=False: the same motion, no event table)")
    ap.add_argument("--dt-factor", type=float, default=1.0,
                    help="run at this multiple of the automatic time step (default 1: the automatic step)")
    a = ap.parse_args()
    if not (a.dt_factor > 0):
        raise SystemExit(f"--dt-factor must be positive, got {a.dt_factor}")
    apple = msm.MultiSphere([[0, 0, 0], [0, 0, 0.012], [0, 0, -0.012], [0.012, 0, 0], [-0.012, 0, 0]],
                            [0.035, 0.03, 0.03, 0.03, 0.03], density=801.0, name="apple")
    box = OpenBox((1.2, 1.0, 0.6), material="wood")
    t0 = time.perf_counter()
    sc = fill_bin(apple, a.k, box, seed=1, material="apple", fill_height=0.9)
    t_ins = time.perf_counter() - t0
    dt = None
    if a.dt_factor != 1.0:  # the automatic step of this scene (Scene.run's rule), scaled
        mats, body_mat, pl_mat, mesh_mat = sc._materials()
        dt = a.dt_factor * sc._limits(mats, body_mat, pl_mat, mesh_mat)[0].automatic
    w0, c0 = time.perf_counter(), time.process_time()
    tr = sc.settle(max_time=a.max_time, record_every=0.01, sleep=a.sleep, contact_events=not a.no_events, dt=dt)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    ke = tr.kinetic_energy[-1].sum()
    top = tr.position[-1, :, 2].max()
    print(f"bin of {a.k} apples ({a.k * apple.n} spheres): insertion {t_ins:.1f} s; settling "
          f"{tr.time[-1]:.2f} s simulated in {wall:.0f} s wall ({cpu:.0f} CPU-s), "
          f"at rest: {bool(tr.params.get('at_rest', False))}, final kinetic energy {ke:.2e} J, "
          f"highest centre {top:.3f} m, dt {tr.params['dt'] * 1e6:.1f} us ({a.dt_factor:g} x automatic), "
          f"asleep {tr.params['asleep_end']}, "
          f"{tr.params['neighbour_builds']} list builds")


if __name__ == "__main__":
    main()
