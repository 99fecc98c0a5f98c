"""Simulated cache misses of the vibration benchmark's step kernel (issue 13), per box size.

This machine has no hardware counters; callgrind simulates the caches deterministically.
Run it under valgrind with instrumentation off until the kernel run (a client request from
a two-line C shim, built here with gcc and valgrind's headers)::

    python tools/callgrind_vibration.py --prepare 100           # settle, pickle (natively)
    NUMBA_CPU_NAME=x86-64 NUMBA_CPU_FEATURES=+sse,+sse2,+cx16 NUMBA_CACHE_DIR=.numba_cache_generic \\
      python tools/callgrind_vibration.py 100 50                 # fill a cache valgrind's CPU can use
    NUMBA_CPU_NAME=x86-64 NUMBA_CPU_FEATURES=+sse,+sse2,+cx16 NUMBA_CACHE_DIR=.numba_cache_generic \\
      valgrind --tool=callgrind --instr-atstart=no --cache-sim=yes --D1=49152,12,64 \\
      --LL=1048576,16,64 python tools/callgrind_vibration.py 100 400
    callgrind_annotate callgrind.out.<pid>.1

(the generic CPU: under valgrind numba sees other CPU features and would recompile everything,
~50x slower; ``--LL`` is this machine's 1 MB per-core L2).  ``--prepare K --tiled`` (and ``K STEPS --tiled`` to run it) pickles
the settled 100-apple box tiled 2 x 2 as size ``K``.  Measured: README, the vibration section.
"""
import argparse
import ctypes
import pickle
import subprocess
import sys
import tempfile
from pathlib import Path

DT = 30.9e-6  # the benchmark's step at impact_speed=1 m/s
HERE = Path(tempfile.gettempdir())


def shim():
    so = HERE / "msm_cgctl.so"
    if not so.exists():
        c = HERE / "msm_cgctl.c"
        c.write_text("#include <valgrind/callgrind.h>\n"
                     "void cg_on(void) { CALLGRIND_ZERO_STATS; CALLGRIND_START_INSTRUMENTATION; }\n"
                     "void cg_off(void) { CALLGRIND_STOP_INSTRUMENTATION; CALLGRIND_DUMP_STATS; }\n")
        subprocess.run(["gcc", "-O1", "-shared", "-fPIC", "-o", str(so), str(c)], check=True)
    return ctypes.CDLL(str(so))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("apples", type=int)
    ap.add_argument("steps", type=int, nargs="?", default=400)
    ap.add_argument("--prepare", action="store_true", help="settle the box 0.6 s and pickle it")
    ap.add_argument("--tiled", action="store_true", help="with --prepare: the 100-apple box tiled 2 x 2")
    a = ap.parse_args()
    path = HERE / f"msm_cg_box{a.apples}{'t' if a.tiled else ''}.pkl"
    if a.prepare:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
        import bench_vibration as bv

        if a.tiled:
            sc = bv.tiled(pickle.loads((HERE / "msm_cg_box100.pkl").read_bytes()), 100)
        else:
            sc, _ = bv.vibrating_box(bv.apple20(), a.apples, 0.6, "hertz_tsuji")
        path.write_bytes(pickle.dumps(sc))
        print("wrote", path)
        return
    lib = shim()
    sc = pickle.loads(path.read_bytes())
    if sc._state is not None:  # (a box pickled before the kernel took its pass order)
        from msm.dem import scene_run

        sc._state["blk"] = scene_run.schedule(sc._state)
    sc.run(200 * DT, record_every=100 * DT, impact_speed=1.0)  # load the kernels, first rebuilds
    lib.cg_on()
    tr = sc.run(a.steps * DT, record_every=a.steps * DT / 2, impact_speed=1.0)
    lib.cg_off()
    print(f"{a.apples} apples, {a.steps} steps: {tr.params['neighbour_builds']} neighbour builds, "
          f"{sc._state['pairs'].shape[0]} listed pairs")


if __name__ == "__main__":
    main()
