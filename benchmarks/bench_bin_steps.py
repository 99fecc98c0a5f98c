"""Steps of the settling bin of ``bench_bin_settle.py`` from saved states: old code against new.

The full settle (1000 five-sphere apples, ``--sleep``) takes 1.5-3 minutes and its time follows
the machine's load; this times ``--steps`` steps from one saved state instead, the same state for
every checkout, interleaved A B A B in one sitting (CPU and wall time, medians, load average).

  make the states (once; the scene pickled after ``Scene.run(T, sleep=True, record_every=0.01)``
  of the filled bin, for each T of --at; the kinetic energy of every frame goes beside them):
    python benchmarks/bench_bin_steps.py make DIR [--at 0.3,0.9,1.3] [--force]
  time them (each run in a fresh process of that checkout: its PYTHONPATH and numba cache):
    python benchmarks/bench_bin_steps.py time DIR/bin_0.90.pkl [--steps 1500] [--repeats 5]
        [--old ../base] [--no-sleep]

Each run prints the sha1 of the final positions and quaternions: runs of the same state and
steps must agree bit for bit between checkouts unless the physics changed.  The pickle is of the
``Scene`` the making checkout built; a checkout whose kernel state differs must still read it.
"""
import argparse
import hashlib
import json
import os
import pickle
import statistics
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _apple():
    import msm

    return msm.MultiSphere([[0, 0, 0], [0, 0, 0.012], [0, 0, -0.012], [0.012, 0, 0], [-0.012, 0, 0]],
                           [0.035, 0.03, 0.03, 0.03, 0.03], density=801.0, name="apple")


def make(out, at, force):
    import numpy as np

    from msm.dem.containers import OpenBox
    from msm.dem.scene import fill_bin

    os.makedirs(out, exist_ok=True)
    paths = [os.path.join(out, f"bin_{t:.2f}.pkl") for t in at]
    for p in paths:
        if os.path.exists(p) and not force:
            raise SystemExit(f"{p} exists: give --force to overwrite it, or another DIR")
    sc = fill_bin(_apple(), 1000, OpenBox((1.2, 1.0, 0.6), material="wood"), seed=1, material="apple",
                  fill_height=0.9)
    ke_t, ke = [], []
    for t, p in zip(at, paths):
        c0 = time.process_time()
        tr = sc.run(t - sc.time, sleep=True, record_every=0.01)
        ke_t.append(tr.time)
        ke.append(tr.kinetic_energy.sum(axis=1))
        with open(p, "wb") as f:
            pickle.dump(sc, f)
        st = sc._state
        print(f"{p}: t = {sc.time:.4f} s, dt {tr.params['dt'] * 1e6:.2f} us, {int(st['asleep'].sum())} asleep, "
              f"{len(st['pairs'])} listed sphere pairs, {time.process_time() - c0:.1f} CPU-s")
    np.savez(os.path.join(out, "kinetic_energy.npz"), time=np.concatenate(ke_t), ke=np.concatenate(ke))


def worker(path, steps, sleep):
    """One timed run in this process (the checkout on PYTHONPATH); prints one JSON line."""
    import numpy as np

    with open(path, "rb") as f:
        sc = pickle.load(f)
    dt = sc._state["limits"].automatic
    warm = pickle.loads(pickle.dumps(sc))
    warm.run(3 * dt, sleep=sleep, record_every=0.01)  # numba loads (or compiles) the kernels: not timed
    nb0 = sc._state["n_builds"]
    w0, c0 = time.perf_counter(), time.process_time()
    tr = sc.run(steps * dt, sleep=sleep, record_every=0.01)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    st = sc._state
    h = hashlib.sha1(np.ascontiguousarray(st["pos"]).tobytes() + np.ascontiguousarray(st["quat"]).tobytes())
    print(json.dumps({"cpu": cpu, "wall": wall, "hash": h.hexdigest()[:16], "builds": st["n_builds"] - nb0,
                      "asleep": int(st["asleep"].sum()), "t": sc.time, "dt": tr.params["dt"],
                      "load": os.getloadavg()[0]}))


def _run(checkout, path, steps, sleep):
    env = dict(os.environ, PYTHONPATH=checkout, NUMBA_CACHE_DIR=os.path.join(checkout, ".numba_cache"))
    cmd = [sys.executable, os.path.join(HERE, "benchmarks", "bench_bin_steps.py"), "_worker", path,
           "--steps", str(steps)] + ([] if sleep else ["--no-sleep"])
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("mode", choices=["make", "time", "_worker"])
    ap.add_argument("path")
    ap.add_argument("--at", default="0.3,0.9,1.3")
    ap.add_argument("--force", action="store_true")
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--old", default=None, help="another checkout, run in turn with this one")
    ap.add_argument("--no-sleep", action="store_true")
    a = ap.parse_args()
    if a.mode == "make":
        return make(a.path, [float(x) for x in a.at.split(",")], a.force)
    if a.mode == "_worker":
        return worker(a.path, a.steps, not a.no_sleep)
    checkouts = [("new", HERE)] + ([("old", os.path.abspath(a.old))] if a.old else [])
    res = {k: [] for k, _ in checkouts}
    for r in range(a.repeats):
        for name, co in (checkouts if r % 2 == 0 else checkouts[::-1]):
            x = _run(co, os.path.abspath(a.path), a.steps, not a.no_sleep)
            res[name].append(x)
            print(f"{name} {r}: {x['cpu']:.2f} CPU-s {x['wall']:.2f} wall-s  load {x['load']:.2f}  "
                  f"{x['builds']} builds  {x['asleep']} asleep  t {x['t']:.4f}  {x['hash']}", flush=True)
    for name, xs in res.items():
        print(f"{name}: median {statistics.median(x['cpu'] for x in xs):.2f} CPU-s, "
              f"{statistics.median(x['wall'] for x in xs):.2f} wall-s over {len(xs)} runs of {a.steps} steps; "
              f"load {min(x['load'] for x in xs):.1f}-{max(x['load'] for x in xs):.1f}; "
              f"hashes {sorted({x['hash'] for x in xs})}")


if __name__ == "__main__":
    main()
