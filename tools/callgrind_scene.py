"""Simulated instructions and cache misses per clump-step of the scene benchmark's lattice (issue 17).

No hardware counters here (KVM: ``perf stat`` reports "not supported"); callgrind counts the
instructions and simulates the caches deterministically.  Instrumentation is on only for the
window of steps ``K0 .. K0 + K`` of the drop (a client request from a two-line C shim, as in
``tools/callgrind_vibration.py``)::

    NUMBA_CPU_NAME=x86-64 NUMBA_CPU_FEATURES=+sse,+sse2,+cx16 NUMBA_CACHE_DIR=/tmp/msm_cache_generic \\
      python tools/callgrind_scene.py 100 10 0              # fill a cache valgrind's CPU can use
    NUMBA_CPU_NAME=x86-64 NUMBA_CPU_FEATURES=+sse,+sse2,+cx16 NUMBA_CACHE_DIR=/tmp/msm_cache_generic \\
      valgrind --tool=callgrind --instr-atstart=no --cache-sim=yes --D1=49152,12,64 \\
      --LL=1048576,16,64 python tools/callgrind_scene.py 10000 400 300
    callgrind_annotate callgrind.out.<pid>.1

(``--LL`` is this machine's 1 MB per-core L2; ``--LL=33554432,16,64`` its 32 MB L3.)  The window
runs as one ``Scene.run`` (its list build, its kernel chunks, its recording of 5 frames).
"""
import argparse
import sys
from pathlib import Path

from callgrind_vibration import shim  # the client-request shim (tools/ is the script's folder)

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("clumps", type=int)
    ap.add_argument("steps", type=int, help="steps of the instrumented window")
    ap.add_argument("start", type=int, help="steps run before it (300: the window holds the impact)")
    ap.add_argument("--impact-capacity", type=int, help="impact rows per body (scene_run.IMPACT_CAPACITY)")
    a = ap.parse_args()
    from bench_scene import DT, lattice_scene

    if a.impact_capacity:
        from msm.dem import scene_run

        scene_run.IMPACT_CAPACITY = a.impact_capacity

    lib = shim()
    lattice_scene(2).run(10 * DT, dt=DT, threads=1)  # load the kernels
    sc = lattice_scene(a.clumps)
    if a.start:
        sc.run(a.start * DT, dt=DT, record_every=a.start * DT / 5, threads=1)
    lib.cg_on()
    tr = sc.run(a.steps * DT, dt=DT, record_every=a.steps * DT / 5, threads=1)
    lib.cg_off()
    st = sc._state
    print(f"{a.clumps} clumps, steps {a.start}..{a.start + a.steps}: {tr.params['neighbour_builds']} neighbour "
          f"builds in all, {int(st['active'].sum())} active at the end, {sum(1 for i in tr.impacts if i)} bodies "
          f"with an impact in the window")


if __name__ == "__main__":
    main()
