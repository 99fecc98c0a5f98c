"""Start-up of the command line, compile cost, and the two-core gain of the parallel kernels (issue 17).

Prints, each with wall and CPU seconds (CPU = user + system of the child
process, all its threads) and the load average beside it:

1. a warm ``msm drop --sphere 0.07`` process, median of 5 (numba cache warm),
   against LIGGGHTS 3.8 running the same drop (one 7 cm sphere, 10 cm onto a
   plane, 0.6 s) measured now when ``liggghts`` is on the PATH, otherwise
   the stored 0.8 s of ``shared/benchmarks/`` (said so);
2. a first ``msm drop`` with a fresh ``NUMBA_CACHE_DIR`` (target <= 3 s), and
   which kernels it compiled, with the time of each top-level compile (the step kernel is
   not among them when its ahead-of-time build is installed, msm/dem/aot.py: the header
   says which; ``MSM_JIT=1 python benchmarks/bench_startup.py`` measures the JIT path);
3. a fresh ``msm demo`` (empty cache, target <= 15 s) and a warm one, and
   the number of functions each compiled (the warm one must compile none);
4. the ``prange`` kernels as msm builds them against a ``parallel=True``
   twin of the same source on 1 and 2 numba threads (wall speed-up, CPU
   cost) and the compile time of either build; a kernel that does not gain
   runs serial.  Also the scene's step kernel, serial against parallel.

Run: python benchmarks/bench_startup.py [--quick] [--skip-demo] [--skip-parallel] [--only SECTION] [--against CHECKOUT]
(``--quick``: 3 repeats instead of 5, no demo.)  Run it from a checkout:
the processes it starts use this interpreter and ``PYTHONPATH``.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

LIGGGHTS_STORED_S = 0.8  # shared/benchmarks: LIGGGHTS start-up on this machine kind (wall)

LIGGGHTS_DROP = """\
atom_style      granular
atom_modify     map array
boundary        f f f
newton          off
communicate     single vel yes
units           si
region          reg block -0.1 0.1 -0.1 0.1 -0.01 0.3 units box
create_box      1 reg
neighbor        0.005 bin
neigh_modify    delay 0
fix m1 all property/global youngsModulus peratomtype 5.e6
fix m2 all property/global poissonsRatio peratomtype 0.35
fix m3 all property/global coefficientRestitution peratomtypepair 1 0.6
fix m4 all property/global coefficientFriction peratomtypepair 1 0.5
pair_style gran model hertz tangential history
pair_coeff * *
timestep 2e-5
fix gravi all gravity 9.81 vector 0.0 0.0 -1.0
fix zwall all wall/gran model hertz tangential history primitive type 1 zplane 0.0
create_atoms 1 single 0.0 0.0 0.135 units box
set atom 1 diameter 0.07 density 801
fix integr all nve/sphere
thermo 10000
run 30000
"""

# a CLI run inside a recorder of numba's compile events (outermost compiles timed in CPU seconds)
_PROBE = textwrap.dedent("""
    import json, sys, time
    from numba.core import event
    comp, stack = [], []
    class L(event.Listener):
        def on_start(self, ev):
            stack.append(time.process_time())
        def on_end(self, ev):
            t0 = stack.pop()
            if not stack:
                f = ev.data["dispatcher"].py_func
                comp.append((f.__module__ + "." + f.__qualname__, time.process_time() - t0))
    event.register("numba:compile", L())
    from msm.cli import main
    try:
        rc = main(sys.argv[1:])
    except SystemExit as e:
        rc = e.code
    sys.stderr.write("\\nPROBE " + json.dumps(comp) + "\\n")
    sys.exit(rc or 0)
""")


# where a warm `msm drop --sphere 0.07` spends its CPU, in one process (CPU s per phase)
_PHASES = textwrap.dedent("""
    import time
    t = [time.process_time()]
    import numpy
    t.append(time.process_time())
    import msm.cli, msm.cli.drop, msm.dem.drop, msm.accuracy
    t.append(time.process_time())
    msm.accuracy.read_map()
    t.append(time.process_time())
    import contextlib, io
    with contextlib.redirect_stdout(io.StringIO()):
        msm.cli.main(["drop", "--sphere", "0.07"])
    t.append(time.process_time())
    import sys
    print(" ".join(f"{b - a:.4f}" for a, b in zip(t, t[1:])), t[0], int("numba" in sys.modules))
""")
# (a warm drop with the kernels built at install calls no numba dispatcher, so it no longer pays numba's
# first-dispatch set-up, ~0.45 s, and imports no numba (msm._jit's kernels are made on first use), ~0.2 s;
# without the build, the drop's phase holds both)
PHASE_NAMES = ["numpy", "msm modules", "accuracy map",
               "the drop (built kernels or the numba cache, run, summary)"]


def load():
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def timed(cmd, env=None, cwd=None):
    """(wall s, CPU s of the child, CompletedProcess).

    Run in a neutral folder (``python -c`` and ``-m`` put the working folder first on the
    path, which would shadow ``PYTHONPATH``'s msm when run from another checkout).
    """
    cwd = tempfile.gettempdir() if cwd is None else cwd
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    p = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True)
    wall = time.perf_counter() - t
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, cmd))} failed:\n{p.stderr[-2000:]}")
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime), p


def medians(runs):
    return statistics.median(w for w, _, _ in runs), statistics.median(c for _, c, _ in runs)


def probe(args, env):
    wall, cpu, p = timed([sys.executable, "-c", _PROBE, *args], env=env)
    line = [x for x in p.stderr.splitlines() if x.startswith("PROBE ")][-1]
    return wall, cpu, json.loads(line[6:])


def show_compiles(comp, top=8):
    comp = sorted(comp, key=lambda x: -x[1])
    total = sum(t for _, t in comp)
    print(f"    {len(comp)} top-level compiles, {total:.1f} CPU-s in all; the longest:")
    for name, t in comp[:top]:
        print(f"      {t:6.2f} s  {name}")


def bench_drop(repeats, env, against=None):
    print(f"\n1. warm `msm drop --sphere 0.07` ({load()})")
    cmd = [sys.executable, "-m", "msm", "drop", "--sphere", "0.07"]
    timed(cmd, env=env)  # warm the caches
    if against is None:
        runs = [timed(cmd, env=env) for _ in range(repeats)]
    else:  # interleaved with another checkout (its own numba cache), A B A B
        other = {**env, "PYTHONPATH": str(against), "NUMBA_CACHE_DIR": str(Path(against, ".numba_cache"))}
        timed(cmd, env=other)
        runs, theirs = [], []
        for _ in range(repeats):
            runs.append(timed(cmd, env=env))
            theirs.append(timed(cmd, env=other))
        w, c = medians(theirs)
        print(f"   {against}: wall {w:.2f} s, CPU {c:.2f} s (median of {repeats}, interleaved with this checkout)")
    w, c = medians(runs)
    print(f"   msm drop: wall {w:.2f} s, CPU {c:.2f} s (median of {repeats}; "
          f"wall {min(r[0] for r in runs):.2f} to {max(r[0] for r in runs):.2f} s; {load()})")
    imp = [sys.executable, "-c", "import msm.cli, msm.dem.drop"]
    wi, ci = medians([timed(imp, env=env) for _ in range(repeats)])
    print(f"   of which Python + imports (msm.cli, msm.dem.drop): wall {wi:.2f} s, CPU {ci:.2f} s")
    ph = [timed([sys.executable, "-c", _PHASES], env=env)[2].stdout.split() for _ in range(repeats)]
    med = [statistics.median(float(p[k]) for p in ph) for k in range(len(PHASE_NAMES) + 1)]
    numba_in = sorted({p[-1] for p in ph}) != ["0"]
    print("   its CPU by phase (median of " + str(repeats) + "): interpreter start " + f"{med[-1]:.2f} s, "
          + ", ".join(f"{n} {m:.2f} s" for n, m in zip(PHASE_NAMES, med))
          + f"; numba imported: {'yes' if numba_in else 'no'}")
    exe = shutil.which("liggghts")
    if exe:
        with tempfile.TemporaryDirectory() as d:
            Path(d, "in.drop").write_text(LIGGGHTS_DROP)
            lig = [exe, "-in", "in.drop", "-log", "none", "-screen", "none"]
            timed(lig, cwd=d)
            lr = [timed(lig, cwd=d) for _ in range(repeats)]
        lw, lc = medians(lr)
        print(f"   LIGGGHTS 3.8, the same drop, measured now: wall {lw:.2f} s, CPU {lc:.2f} s "
              f"(median of {repeats})")
    else:
        lw, lc = LIGGGHTS_STORED_S, float("nan")
        print(f"   LIGGGHTS not installed: its stored start-up {lw} s wall (shared/benchmarks/), "
              "not measured now")
    print(f"   msm / LIGGGHTS: wall {w / lw:.2f}x" + (f", CPU {c / lc:.1f}x" if lc == lc else "")
          + "  (target: wall <= 1x)")


def bench_first_drop(env):
    print(f"\n2. first `msm drop --sphere 0.07` with a fresh NUMBA_CACHE_DIR ({load()})")
    with tempfile.TemporaryDirectory() as cache:
        e = {**env, "NUMBA_CACHE_DIR": cache}
        w, c, comp = probe(["drop", "--sphere", "0.07"], e)
        w2, c2, comp2 = probe(["drop", "--sphere", "0.07"], e)
    print(f"   fresh cache: wall {w:.1f} s, CPU {c:.1f} s (target <= 3 s); "
          f"then warm: wall {w2:.2f} s, CPU {c2:.2f} s, {len(comp2)} compiles")
    show_compiles(comp)


def bench_demo(env):
    print(f"\n3. `msm demo` ({load()})")
    e = {**env, "MPLBACKEND": "Agg"}
    with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as out:
        e["NUMBA_CACHE_DIR"] = cache
        args = ["demo", "--quiet", "--force", "-o", out]
        w, c, comp = probe(args, e)
        print(f"   fresh cache: wall {w:.1f} s, CPU {c:.1f} s (target <= 15 s)")
        show_compiles(comp)
        runs = [probe(args, e) for _ in range(2)]
        print(f"   warm ({load()}): wall {statistics.median(r[0] for r in runs):.1f} s, "
              f"CPU {statistics.median(r[1] for r in runs):.1f} s (median of 2), "
              f"compiles {[len(r[2]) for r in runs]} (must be 0)")
        s = json.loads(Path(out, "summary.json").read_text())["seconds"]
        print("   stages of the last warm run (wall s): "
              + ", ".join(f"{k} {v:.1f}" for k, v in s.items()))


# ------------------------------------------------------------------ two cores
def _kernel_cases():
    """(name, module, attribute, setup): setup() returns a callable that runs the kernel once
    through its public caller, which looks ``module.attribute`` up at each call (so a parallel
    twin can stand in for it)."""
    import numpy as np

    def pairs():
        from msm.dem.neighbors import find_pairs

        rng = np.random.default_rng(0)
        x = rng.uniform(0, 1.0, size=(40_000, 3))
        r = np.full(len(x), 0.01)
        b = np.arange(len(x))
        return lambda: find_pairs(x, r, b, 0.002)

    def mesh(which):
        def setup():
            import trimesh

            from msm.dem.meshsurface import MeshSurface

            m = trimesh.creation.icosphere(subdivisions=5, radius=0.2)
            surf = MeshSurface(m.vertices, m.faces)
            rng = np.random.default_rng(1)
            d = rng.normal(size=(20_000, 3))
            c = 0.2 * d / np.linalg.norm(d, axis=1)[:, None] * rng.uniform(0.97, 1.03, size=(len(d), 1))
            r = np.full(len(c), 0.01)
            if which == "contacts":
                return lambda: surf.contacts(c, r)
            if which == "candidates":
                return lambda: surf.candidates(c, r, 0.002)
            cand = surf.candidates(c, r, 0.002)
            return lambda: surf.contacts(c, r, candidates=cand)
        return setup

    def carve():
        from shape_capture.hull import carve as carve_fn

        n, h = 24, 160
        yy, xx = np.mgrid[:h, :h]
        disk = (((xx - h / 2) ** 2 + (yy - h / 2) ** 2) < (0.4 * h) ** 2).astype(np.float32)
        alphas = np.repeat(disk[None], n, axis=0)
        P = np.zeros((n, 2, 3))
        t = np.full((n, 2), h / 2)
        for k, a in enumerate(np.linspace(0, np.pi, n, endpoint=False)):
            P[k, 0] = [np.cos(a) * h, np.sin(a) * h, 0.0]
            P[k, 1] = [0.0, 0.0, -h]
        return lambda: carve_fn(alphas, P, t, np.full(3, -0.5), 1.0 / 96, (96, 96, 96))

    return [("neighbors.pair_kernel (find_pairs, 40k spheres)", "msm.dem.neighbors", "pair_kernel", pairs),
            ("meshsurface.mesh_contacts_kernel (20k spheres, 20k faces)", "msm.dem.meshsurface",
             "mesh_contacts_kernel", mesh("contacts")),
            ("meshsurface.mesh_candidates_kernel", "msm.dem.meshsurface", "mesh_candidates_kernel",
             mesh("candidates")),
            ("meshsurface.mesh_contacts_from_candidates_kernel", "msm.dem.meshsurface",
             "mesh_contacts_from_candidates_kernel", mesh("from")),
            ("shape_capture.hull._carve_kernel (24 views, 96^3)", "shape_capture.hull", "_carve_kernel", carve)]


def _scene_case():
    import numpy as np

    import msm
    from msm.dem.scene import Scene

    x = np.linspace(-0.045, 0.045, 10)
    clump = msm.MultiSphere(np.c_[x, np.zeros(10), np.zeros(10)], np.full(10, 0.03), mass=0.2)

    def run():
        sc = Scene(contact="hertz_tsuji")
        sc.add_plane(material="rigid")
        for k in range(100):
            i, j = divmod(k, 10)
            sc.add_body(clump, (0.25 * i, 0.25 * j, 0.04), velocity=(0.0, 0.0, -1.981), material="rubber_adrub")
        sc.run(0.02, dt=5e-6, threads=int(os.environ["_MSM_THREADS"]))
    return run


def _timed_runs(fn, repeats):
    fn()  # warm
    ws, cs = [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        fn()
        ws.append(time.perf_counter() - t)
        cs.append(time.process_time() - c)
    return statistics.median(ws), statistics.median(cs)


def _first_call(fn):
    """CPU seconds of the first call (the compile, for an uncached dispatcher) and of a second."""
    c = time.process_time()
    fn()
    first = time.process_time() - c
    c = time.process_time()
    fn()
    return first - (time.process_time() - c)


def bench_parallel(repeats):
    """Each kernel as msm compiles it against a parallel twin (``parallel=True``, same source, not
    cached) on 1 and 2 threads, and the compile time of each build; the scene's step kernel
    (``steps_serial`` against ``steps_parallel``) through ``Scene.run(threads=)``."""
    import importlib

    import numba
    import numpy as np

    print(f"\n4. parallel kernels: msm's build against a parallel=True twin on 1 and 2 numba threads "
          f"({load()}; {os.cpu_count()} CPUs)")
    if numba.config.NUMBA_NUM_THREADS < 2:
        print("   numba has one thread only here; skipped")
        return
    from numba import prange

    from msm._jit import real

    def _warm(x):  # numba's one-off start of each pipeline, before any compile is timed
        s = 0.0
        for i in prange(x.shape[0]):
            s += x[i]
        return s

    for flag in (False, True):
        numba.njit(cache=False, parallel=flag)(_warm)(np.ones(4))
    saved = 0.0
    for name, modname, attr, setup in _kernel_cases():
        mod = importlib.import_module(modname)
        ours = real(getattr(mod, attr))  # numba's dispatcher (msm._jit makes its kernels on first use)
        parallel = bool(ours.targetoptions.get("parallel"))
        fn = setup()
        try:
            compile_s = {}
            for flag in (True, False):  # uncached builds of the same source, compile timed
                build = numba.njit(cache=False, nogil=True, error_model="numpy", parallel=flag)
                setattr(mod, attr, build(ours.py_func))
                compile_s[flag] = _first_call(fn)
                if flag:
                    twin = getattr(mod, attr)
            setattr(mod, attr, ours)
            numba.set_num_threads(1)
            w0, c0 = _timed_runs(fn, repeats)  # msm's own (cached) build
            setattr(mod, attr, twin)
            res = {}
            for threads in (1, 2):
                numba.set_num_threads(threads)
                res[threads] = _timed_runs(fn, repeats)
        finally:
            setattr(mod, attr, ours)
            numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        (w1, c1), (w2, c2) = res[1], res[2]
        gain = w0 / w2
        verdict = "gains: worth a parallel build" if gain >= 1.3 else "does not gain: serial"
        if not parallel:
            saved += compile_s[True] - compile_s[False]
        print(f"   {name}: msm builds it {'parallel' if parallel else 'serial'}; msm's build on 1 thread wall "
              f"{w0 * 1e3:.1f} ms (CPU {c0 * 1e3:.1f}); parallel twin 1 thread wall {w1 * 1e3:.1f} ms "
              f"(CPU {c1 * 1e3:.1f}), 2 threads wall {w2 * 1e3:.1f} ms (CPU {c2 * 1e3:.1f}); speed-up of 2 "
              f"threads over msm's build on 1 {gain:.2f}x -> {verdict}; compile CPU serial "
              f"{compile_s[False]:.1f} s, parallel {compile_s[True]:.1f} s")
    print(f"   compile CPU saved by the serial builds: {saved:.1f} s (a fresh cache compiles each once)")
    fn = _scene_case()
    res = {}
    for threads in (1, 2):
        os.environ["_MSM_THREADS"] = str(threads)
        numba.set_num_threads(threads)
        res[threads] = _timed_runs(fn, repeats)
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    (w1, c1), (w2, c2) = res[1], res[2]
    print(f"   engine steps (100 clumps, 4000 steps): steps_serial wall {w1 * 1e3:.1f} ms (CPU {c1 * 1e3:.1f}), "
          f"steps_parallel on 2 threads wall {w2 * 1e3:.1f} ms (CPU {c2 * 1e3:.1f}): speed-up {w1 / w2:.2f}x")
    print(f"   threading layer: {numba.threading_layer()} ({load()})")
    if os.getloadavg()[0] > (os.cpu_count() or 1) - 1:
        print("   note: other work holds the cores (load average near or above the CPU count), so a "
              "second thread finds no free core; the CPU columns (cost) stay meaningful, the wall "
              "speed-ups understate what an idle machine gives")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="3 repeats, no demo")
    ap.add_argument("--skip-demo", action="store_true")
    ap.add_argument("--skip-parallel", action="store_true")
    ap.add_argument("--only", choices=["drop", "first", "demo", "parallel"])
    ap.add_argument("--against", metavar="CHECKOUT", help="section 1: also another checkout (its numba cache "
                    "in CHECKOUT/.numba_cache), interleaved")
    a = ap.parse_args(argv)
    repeats = 3 if a.quick else 5
    # "warm" as a user's machine is warm: numba's cache and Python's bytecode cache (this
    # environment may set PYTHONDONTWRITEBYTECODE, which compiles every module's source at each
    # start); the bytecode goes to a folder of its own, not into the checkout
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPYCACHEPREFIX"] = os.path.join(tempfile.gettempdir(), "msm-bench-pycache")
    if "PYTHONDONTWRITEBYTECODE" in os.environ:
        print("note: PYTHONDONTWRITEBYTECODE is set here; the processes started below write bytecode to "
              f"{env['PYTHONPYCACHEPREFIX']} (a warm start as a user has it)")
    import msm

    print(f"msm from {Path(msm.__file__).parent}; {sys.executable}; {load()}")
    why = subprocess.run([sys.executable, "-c", "from msm.dem.aot import why_not; print(why_not())"], env=env,
                         capture_output=True, text=True, cwd=tempfile.gettempdir()).stdout.strip()
    print("engine step kernel (serial): " + ("built ahead of time (msm/dem/aot.py)" if why == "None"
                                             else f"numba JIT on first use: {why}") + "; MSM_JIT=1 forces the JIT")
    if a.only in (None, "drop"):
        bench_drop(repeats, env, a.against)
    if a.only in (None, "first"):
        bench_first_drop(env)
    if a.only == "demo" or (a.only is None and not (a.quick or a.skip_demo)):
        bench_demo(env)
    if a.only == "parallel" or (a.only is None and not a.skip_parallel):
        bench_parallel(repeats)
        # once seen here: TBB's finalize and a worker both spinning in sched_yield at exit after
        # the thread-count switches, so the process never ended; the figures are printed by now
        sys.stdout.flush()
        os._exit(0)


if __name__ == "__main__":
    main()
