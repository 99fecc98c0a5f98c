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
