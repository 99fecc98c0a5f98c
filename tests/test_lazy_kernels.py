"""msm._jit's kernels are made lazily (issue 17: a warm `msm drop` imports no numba): importing the
kernels' modules imports no numba; the first use makes every kernel's dispatcher, binds numba's
own names (prange, get_thread_id) and puts the dispatchers in the modules' globals, so numba
compiles what it compiled when the decorators made the dispatchers at import."""
import subprocess
import sys
import textwrap


def _run(code):
    r = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return r.stdout


def test_importing_the_kernels_imports_no_numba():
    out = _run("""
        import sys
        import msm.body, msm.massprops, msm.dem.engine, msm.dem.drop, msm.dem.scene, msm.fitting._kernels
        import msm.dem.neighbors, msm.dem.meshsurface
        from msm._jit import LazyKernel
        from msm.dem import engine as E, kernels as K
        assert isinstance(E.steps_serial, LazyKernel) and isinstance(E.steps_parallel, LazyKernel)
        assert E.steps_serial.py_func.__name__ == "steps_serial" and E.steps_serial.__doc__
        # the Python layer runs kernels' own source without numba
        import numpy as np
        assert K.kinetic_energy.py_func is K.kinetic_energy.__wrapped__
        assert list(E.prange(3)) == [0, 1, 2]
        print("NUMBA", "numba" in sys.modules)
    """)
    assert "NUMBA False" in out, out


def test_first_use_makes_every_kernel():
    out = _run("""
        import sys
        import numpy as np
        import msm.dem.engine as E, msm.dem.kernels as K, msm.dem.neighbors as N
        from msm._jit import LazyKernel, materialize
        lazy = K.quat_to_matrix
        assert isinstance(lazy, LazyKernel) and "numba" not in sys.modules
        sigs = lazy.signatures  # a dispatcher attribute makes them all
        import numba
        from numba.core.registry import CPUDispatcher
        assert sigs == []
        for mod in (E, K, N):
            left = [k for k, v in vars(mod).items() if isinstance(v, LazyKernel)]
            assert not left, (mod.__name__, left)
        assert isinstance(E.steps_serial, CPUDispatcher) and isinstance(E.steps_parallel, CPUDispatcher)
        assert E.kick_b is K.kick_b and E.prange is numba.prange and N.prange is numba.prange
        assert E.get_thread_id is numba.get_thread_id
        loop = dict(zip(E.steps_parallel.py_func.__code__.co_freevars, E.steps_parallel.py_func.__closure__))["loop"]
        assert loop.cell_contents is numba.prange
        # a held proxy calls its dispatcher; numba meets it as its dispatcher in other code
        q = np.array([0.6, 0.0, 0.0, 0.8])
        R1, R2, R3 = np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3))
        lazy(q, R1)
        lazy.py_func(q, R2)
        assert np.array_equal(R1, R2)
        @numba.njit
        def outside(q, R):
            lazy(q, R)
        outside(q, R3)
        assert np.array_equal(R3, R1)
        materialize()  # idempotent
        import pickle
        assert pickle.loads(pickle.dumps(lazy)) is K.quat_to_matrix
        print("OK")
    """)
    assert "OK" in out, out


def test_pool_size_without_numba_is_numbas():
    """The mesh scratch's rows per thread (scene_run.numba_pool_size, numba unimported) are numba's
    NUMBA_NUM_THREADS, by default and when the variable is set."""
    import os

    code = """
        import sys
        from msm.dem.scene_run import numba_pool_size
        n = numba_pool_size()
        assert "numba" not in sys.modules
        import numba
        assert n == numba.config.NUMBA_NUM_THREADS == numba_pool_size(), (n, numba.config.NUMBA_NUM_THREADS)
        print("OK", n)
    """
    assert "OK" in _run(code)
    env = {k: v for k, v in os.environ.items()}
    env["NUMBA_NUM_THREADS"] = "1"
    r = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, env=env,
                       timeout=600, check=False)
    assert r.returncode == 0 and "OK 1" in r.stdout, r.stderr[-2000:]


def test_jit_drop_from_numbas_cache_in_a_fresh_process():
    """MSM_JIT=1 (numba's kernels, loaded from the suite's cache, filled by tests/test_aot.py's JIT
    runs or compiled here): a drop in a new process runs.  A kernel loaded from numba's cache
    that calls get_thread_id crashed (SIGSEGV) when numba's threads were not started first, as
    the serial run no longer starts them for the built kernel."""
    import os

    env = dict(os.environ, MSM_JIT="1")
    code = textwrap.dedent("""
        import msm
        r = msm.drop(msm.MultiSphere.sphere(0.035, mass=0.2), 0.05, duration=0.2)
        print("IMPACTS", len(r.impacts))
    """)
    for _ in range(2):  # the second from numba's cache whatever the first found
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=900,
                           check=False)
        assert r.returncode == 0, (r.returncode, r.stderr[-2000:])
        assert int(r.stdout.split("IMPACTS")[-1]) > 0, r.stdout
