"""The many-body benchmark of issue 7 (the peer scenario of shared/benchmarks/dem-peers.md).

1000 copies of the 10-sphere clump (radius 3 cm, centres 1 cm apart along x, 0.2 kg, mass
properties of the union), tilted 30 degrees about y, on a 0.25 m lattice, each with its
lowest point 5 mm above a rigid plane moving down at 1.981 m/s; Hertz with Tsuji damping for
e = 0.62 (rubber_adrub), dt 5 us, 20,000 steps, clump-clump detection on (the two-level
Verlet list; no clump-clump contact happens).  LIGGGHTS 3.8: 12.6 CPU-s (16 M sub-sphere
steps per CPU-s); YADE 2023: 30.5 CPU-s.

Prints CPU seconds (process time, all threads) and wall seconds, compile excluded, with 1
thread and with numba's default thread count; the cost and memory for 100 against 1000
clumps (linearity); and a settling estimate for a bin of 1000 apples from a short run.

Also: the one-off compile of the scene kernels (a fresh numba cache in a subprocess: two
clumps on a plane, then in a meshed bin), with one thread and with two (the serial and the
prange kernel).

Run: python benchmarks/bench_scene.py [--quick]
"""
import os
import subprocess
import sys
import tempfile
import time

import numba
import numpy as np

import msm
from msm.dem.containers import OpenBox
from msm.dem.scene import Scene, fill_bin

LIGGGHTS_CPU, YADE_CPU = 12.6, 30.5


def clump():
    x = np.linspace(-0.045, 0.045, 10)
    return msm.MultiSphere(np.c_[x, np.zeros(10), np.zeros(10)], np.full(10, 0.03), mass=0.2,
                           name="clump10")


def lattice_scene(n_bodies):
    body = clump()
    q = msm.quaternion.as_quaternion([0.0, 30.0, 0.0])
    R = msm.quaternion.to_matrix(q)
    low = body.lowest_point(R)
    nx = int(np.ceil(np.sqrt(n_bodies)))
    sc = Scene(contact="hertz_tsuji", name=f"lattice{n_bodies}")
    sc.add_plane(material="rigid")
    sc.set_pair("rubber_adrub", "rigid", restitution=0.62)
    for k in range(n_bodies):
        i, j = divmod(k, nx)
        sc.add_body(body, (0.25 * i, 0.25 * j, 0.005 + low), orientation=q,
                    velocity=(0.0, 0.0, -1.981), material="rubber_adrub")
    return sc


def state_bytes(sc):
    return sum(v.nbytes for v in sc._state.values() if isinstance(v, np.ndarray))


def timed(n_bodies, steps, threads):
    sc = lattice_scene(n_bodies)
    c0, w0 = time.process_time(), time.perf_counter()
    tr = sc.run(steps * 5e-6, dt=5e-6, record_every=steps * 5e-6 / 10, threads=threads)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    return cpu, wall, tr, sc


COMPILE = """
import time, numpy as np, msm
from msm.dem.scene import Scene
from msm.dem.containers import OpenBox
b = msm.MultiSphere([[0, 0, 0], [0.01, 0, 0]], [0.02, 0.02], mass=0.05)
t = time.perf_counter()
for surf in ("plane", "bin"):
    sc = Scene()
    if surf == "plane":
        sc.add_plane(material="steel")
    else:
        sc.add_surface(OpenBox((0.3, 0.3, 0.2)))
    sc.add_body(b, (0, 0, 0.05)); sc.add_body(b, (0.0, 0.0, 0.1))
    sc.run(0.002, threads=THREADS)
print(time.perf_counter() - t)
"""


def compile_seconds(threads):
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        code = COMPILE.replace("THREADS", str(threads))
        run = lambda: float(subprocess.run([sys.executable, "-c", code], env=env,  # noqa: E731
                                           capture_output=True, text=True, check=True).stdout)
        return run(), run()


def main():
    quick = "--quick" in sys.argv
    for th in (1, 2):
        cold, warm = compile_seconds(th)
        print(f"compile, {th} thread(s): {cold:.1f} s with a fresh cache (first scene run, plane and "
              f"meshed bin), {warm:.2f} s with the cache warm")
    steps = 2000 if quick else 20_000
    timed(10, 50, 1)  # compile / load the cache
    nthreads = numba.config.NUMBA_NUM_THREADS
    print(f"peer scenario: clumps of 10 spheres, {steps} steps of 5 us, rigid plane, pair detection on")
    results = {}
    for n in (100, 1000):
        for th in sorted({1, nthreads}) if n == 100 else [1]:
            runs = [timed(n, steps, th) for _ in range(3)]  # the median of 3 (a shared machine)
            cpu, wall, tr, sc = sorted(runs, key=lambda r: r[0])[1]
            sps = n * 10 * steps / cpu
            results[n, th] = (cpu, wall, state_bytes(sc))
            peak = np.mean([i[0].peak_normal_force for i in tr.impacts if i])
            print(f"  {n:5d} clumps, {th} thread(s): {cpu:7.2f} CPU-s (median of 3), {wall:7.2f} wall-s, "
                  f"{sps / 1e6:6.1f} M sub-sphere steps/CPU-s, neighbour builds "
                  f"{tr.params['neighbour_builds']}, first-impact peak (mean) {peak:.1f} N, "
                  f"state {state_bytes(sc) / 1e6:.2f} MB")
    scale = steps / 20_000
    cpu1 = results[1000, 1][0] / scale
    print(f"1000 clumps, 1 thread, per 20,000 steps: {cpu1:.2f} CPU-s = "
          f"{1000 * 10 * 20_000 / cpu1 / 1e6:.1f} M sub-sphere steps/CPU-s; LIGGGHTS 12.6 CPU-s "
          f"-> {LIGGGHTS_CPU / cpu1:.1f}x LIGGGHTS per CPU-second (target >= 3x), "
          f"{YADE_CPU / cpu1:.1f}x YADE")
    r = results[1000, 1][0] / results[100, 1][0]
    m = results[1000, 1][2] / results[100, 1][2]
    print(f"linearity: 10x the bodies cost {r:.1f}x the time (target <= 12x) and {m:.1f}x the memory")

    # a bin of 1000 apples: a short run, extrapolated
    apple = msm.MultiSphere([[0, 0, 0], [0, 0, 0.012], [0, 0, -0.012], [0.012, 0, 0], [-0.012, 0, 0]],
                            [0.035, 0.03, 0.03, 0.03, 0.03], density=801.0, name="apple")
    k = 1000
    box = OpenBox((1.2, 1.0, 0.6), material="wood")
    t0 = time.perf_counter()
    sc = fill_bin(apple, k, box, seed=1, material="apple", fill_height=0.9)
    t_fill = time.perf_counter() - t0
    sim = 0.01 if quick else 0.05
    c0, w0 = time.process_time(), time.perf_counter()
    tr = sc.run(sim, record_every=sim / 5, threads=1)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    settle_s = 1.5  # simulated seconds to rest: the small-pile test settles in ~0.7 s from 0.25 m
    print(f"bin of {k} apples ({k * apple.n} spheres, dt {tr.params['dt'] * 1e6:.1f} us): insertion "
          f"{t_fill:.1f} s; {sim} s simulated in {wall:.1f} wall-s ({cpu:.1f} CPU-s), "
          f"{tr.params['neighbour_builds']} neighbour builds; settling ~{settle_s} s of simulated "
          f"time (a 0.9 m fall) -> about {wall / sim * settle_s / 60:.0f} minutes wall "
          "(estimated: the cost per simulated second grows once the pile forms)")


if __name__ == "__main__":
    main()
