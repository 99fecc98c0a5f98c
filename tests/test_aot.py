"""The kernels built ahead of time (msm.dem.aot, issue 17): the stored signatures of the step
kernel and of the fitting kernels still match the kernels and what the Python layer passes, and
they give the JIT kernels' results bit for bit.

The signature tests run the Python layer only (the kernel is intercepted before it runs).
The comparison runs a drop (curvature correction, recorded contacts) and a two-body scene
(the pair pass) through the ahead-of-time kernel and through numba's JIT kernel in this
process, and fits of each method through the fitting kernels' exports and their dispatchers;
they are skipped, with the reason, when the module was not built (``MSM_NO_AOT=1``,
a failed build, ``MSM_JIT=1``).
"""
import inspect

import numpy as np
import pytest

from msm.dem import aot, aot_signature


def test_signature_names_the_kernels_parameters():
    """An argument added, removed or renamed in engine.steps_serial fails here, not as a silent
    fall-back to the JIT: regenerate with `python -m msm.dem.aot --write-signature` and reinstall."""
    from msm.dem import engine as E
    from msm.dem._steps_signature import ARGS

    assert [n for n, _ in ARGS] == list(inspect.signature(E.steps_serial.py_func).parameters)


def test_signature_is_what_drop_and_scene_pass():
    from msm.dem._steps_signature import ARGS

    assert aot_signature.capture_types() == list(ARGS)
    assert len(aot.signature_types()) == len(ARGS)


def _runs():
    import trimesh

    import msm
    from msm.dem.curvature import ContactCurvature
    from msm.dem.scene import Scene
    from msm.shape import Shape

    ball = Shape.from_trimesh(trimesh.creation.icosphere(subdivisions=2, radius=0.03), units="m")
    body, _ = msm.fit(ball, n=3, target_voxels=2_000)
    d = msm.drop(body, 0.1, surface="steel", material="apple", record_contacts=True, duration=0.03,
                 curvature=ContactCurvature.from_mesh(ball, body), orientation=(0.1, 0.2, 0.3))
    sc = Scene(contact="hertz_tsuji")
    sc.add_plane(material="rigid")
    sph = msm.MultiSphere.sphere(0.03, mass=0.2)
    sc.add_body(sph, (0.0, 0.0, 0.035))
    sc.add_body(body, (0.002, 0.0, 0.1))
    t = sc.run(0.05, threads=1)
    return d, t


def _arrays(obj):
    return {k: v for k, v in vars(obj).items() if isinstance(v, np.ndarray)}


def test_aot_and_jit_give_the_same_bits(monkeypatch):
    if aot.aot_module() is None:
        pytest.skip(f"the ahead-of-time kernel is not used here: {aot.why_not()}")
    calls = aot._state.get("calls", 0)
    d_aot, t_aot = _runs()
    assert aot._state.get("calls", 0) > calls, f"the runs did not take the ahead-of-time kernel: {aot._state.get('miss')}"
    monkeypatch.setitem(aot._state, "mod", None)  # the JIT path from here on
    monkeypatch.setitem(aot._state, "why", "test")
    calls = aot._state.get("calls", 0)
    d_jit, t_jit = _runs()
    assert aot._state.get("calls", 0) == calls
    for a, b in ((d_aot, d_jit), (t_aot, t_jit)):
        aa, bb = _arrays(a), _arrays(b)
        assert aa.keys() == bb.keys() and aa
        for k in aa:
            assert np.array_equal(aa[k], bb[k], equal_nan=True), k
    assert d_aot.summary() == d_jit.summary()


def test_a_mismatched_argument_takes_the_jit_path(monkeypatch):
    """The per-call check: an argument of another type is not handed to the compiled module."""
    calls = []

    class Fake:
        def steps_serial(self, *a):
            calls.append("aot")

    checked = aot._Checked(Fake().steps_serial, lambda *a: calls.append("jit"))
    monkeypatch.setitem(aot._state, "types", aot.signature_types())
    monkeypatch.setitem(aot._state, "warned", False)
    with pytest.warns(RuntimeWarning, match="numba compiles it instead"):
        checked(*([0] * len(aot._state["types"])))
    assert calls == ["jit"] and aot._state["miss"]


def test_msm_jit_forces_the_jit_path(monkeypatch):
    monkeypatch.setitem(aot._state, "why", aot.why_not())  # restored with "mod" for the next tests
    monkeypatch.setenv("MSM_JIT", "1")
    monkeypatch.delitem(aot._state, "mod", raising=False)
    assert aot.aot_module() is None and aot.why_not() == "MSM_JIT is set"
    from msm.dem import engine as E

    assert aot.serial_kernel() is E.steps_serial
    monkeypatch.delitem(aot._state, "mod")  # found again by the next caller


def test_a_module_built_from_other_sources_is_not_used(monkeypatch):
    """An edited engine (or fitting kernel) must not run the old physics built into the module."""
    if aot.aot_module() is None:
        pytest.skip(f"the ahead-of-time module is not used here: {aot.why_not()}")
    assert len(tuple(aot.aot_module().info())) == 5
    monkeypatch.setitem(aot._state, "why", aot.why_not())  # restored with "mod" for the next tests
    monkeypatch.delitem(aot._state, "mod")
    code = aot._source_code()
    monkeypatch.setattr(aot, "_source_code", lambda: code ^ 1)
    assert aot.aot_module() is None and "sources" in aot.why_not()
    from msm.dem import engine as E

    assert aot.serial_kernel() is E.steps_serial
    monkeypatch.delitem(aot._state, "mod")  # found again by the next caller


def test_source_checksum_follows_the_engine_source(tmp_path, monkeypatch):
    """The checksum covers engine.py: the same tree with one byte of it changed reads differently."""
    import shutil

    import msm

    real = aot._source_code()
    root = tmp_path / "msm"
    src = __import__("os").path.dirname(msm.__file__)
    for rel in ("dem", "fitting"):
        shutil.copytree(f"{src}/{rel}", root / rel, ignore=shutil.ignore_patterns("*.so", "__pycache__"))
    for f in ("massprops.py", "quaternion.py", "_jit.py"):
        shutil.copy(f"{src}/{f}", root / f)
    monkeypatch.setattr(aot, "__file__", str(root / "dem" / "aot.py"))
    same = aot._source_code()
    assert same == real  # the same bytes under the same names, wherever the tree lies
    eng = root / "dem" / "engine.py"
    eng.write_bytes(eng.read_bytes() + b"\n")
    assert aot._source_code() != same


def _fitting_kernels():
    import importlib

    return [(importlib.import_module(m), k, aot._key(m, k)) for m, k in aot.ENTRIES]


def test_fitting_signature_names_the_kernels_parameters():
    """A parameter added, removed or renamed in a built fitting kernel fails here: regenerate with
    `python -m msm.dem.aot --write-signature` and reinstall."""
    from msm.dem._fitting_signature import KERNELS

    assert sorted(KERNELS) == sorted(key for _, _, key in _fitting_kernels())
    for mod, k, key in _fitting_kernels():
        params = list(inspect.signature(aot._dispatcher(mod, k).py_func).parameters)
        assert list(KERNELS[key][0]) == params, key
        assert all(len(sig) == len(params) for sig in KERNELS[key][1]), key


def test_fitting_signature_is_what_the_fits_pass():
    """The argument types each fitting kernel is called with (fits of every method, the demo's
    ones among them) are the stored ones: a changed argument type, a new signature or a kernel
    no longer called fails here, not as a silent JIT compile."""
    from msm.dem._fitting_signature import KERNELS

    got = aot_signature.capture_fitting_types()
    assert got == {k: (tuple(v[0]), tuple(v[1])) for k, v in KERNELS.items()}
    assert sum(len(v[1]) for v in got.values()) >= 10  # the demo's ten kernels at least


def _spheres(fits):
    return [(b.centers.copy(), b.radii.copy(), b.mass, r.n, r.method, r.iou, r.volume_ratio,
             r.mean_surface_distance_mm, r.hausdorff_mm, r.inertia_error_pct) for b, r in fits]


def test_fit_through_aot_and_jit_kernels_gives_the_same_spheres(monkeypatch):
    if aot.aot_module() is None:
        pytest.skip(f"the ahead-of-time kernels are not used here: {aot.why_not()}")
    kernels = [(mod, k, getattr(mod, k)) for mod, k, _ in _fitting_kernels()]
    built = [(mod, k, f) for mod, k, f in kernels if isinstance(f, aot._CheckedKernel)]
    assert len(built) >= 10, [k for _, k, f in kernels if not isinstance(f, aot._CheckedKernel)]
    before = {k: (f.calls, f.misses) for _, k, f in built}
    fits_aot = _spheres(aot_signature.fitting_workload())
    for mod, k, f in built:
        assert f.calls > before[k][0] and f.misses == before[k][1], (k, f.calls, f.misses)
        monkeypatch.setattr(mod, k, f.jit)  # the JIT path from here on
    after = [f.calls for _, _, f in built]
    fits_jit = _spheres(aot_signature.fitting_workload())
    assert [f.calls for _, _, f in built] == after
    assert len(fits_aot) == len(fits_jit) == 5
    for a, b in zip(fits_aot, fits_jit):
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and a[2:] == b[2:], (a, b)


def test_a_fitting_kernel_called_with_other_types_takes_the_jit_path():
    """The per-call check of a fitting export: other types (or a default left out and given
    another type) go to the dispatcher, with one warning; the built types to the export."""
    from msm.fitting import _kernels as K

    calls = []
    key = "msm.fitting._kernels.union_distance_grid"

    class Mod:
        pass

    mod = Mod()
    setattr(mod, aot._export_name(key, 0), lambda *a: calls.append("aot"))
    jit = aot._dispatcher(K, "union_distance_grid")

    class Jit:
        py_func = staticmethod(jit.py_func)

        def __call__(self, *a, **kw):
            calls.append("jit")

    checked = aot._CheckedKernel(key, mod, Jit())
    c, r = np.zeros((2, 3)), np.ones(2)
    checked(4, 4, 4, c, r)
    with pytest.warns(RuntimeWarning, match="numba compiles it instead"):
        checked(4, 4, 4, c.astype(np.float32), r)
    checked(4, 4, 4, c, r)
    assert calls == ["aot", "jit", "aot"] and (checked.calls, checked.misses) == (2, 1)


def _real_arguments():
    """The arguments the Python layer hands the step kernel in a drop (plain, and recording its
    contacts) and a two-body scene (the kernel is not run)."""
    import warnings

    import msm
    from msm.dem import engine as E
    from msm.dem.scene import Scene

    seen = []

    class _Stop(Exception):
        pass

    def fake(*args):
        seen.append(args)
        raise _Stop

    saved, E.steps_serial = E.steps_serial, fake
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            body = msm.MultiSphere.sphere(0.035, mass=0.2)
            for kw in ({"surface": "rigid"}, {"surface": "steel", "record_contacts": True}):
                with pytest.raises(_Stop):
                    msm.drop(body, 0.05, duration=0.05, **kw)
            sc = Scene(contact="hertz_tsuji")
            sc.add_plane(material="rigid")
            sc.add_body(body, (0.0, 0.0, 0.05))
            sc.add_body(body, np.array([0.0, 0.0, 0.12]))
            with pytest.raises(_Stop):
                sc.run(0.01, threads=1)
    finally:
        E.steps_serial = saved
    assert len(seen) == 3
    return seen


def _variants(a):
    """Values of another numba type than ``a``'s (a changed dtype, layout, writability, kind)."""
    if isinstance(a, np.ndarray):
        with np.errstate(all="ignore"):
            return _array_variants(a)
    return _other_variants(a)


def _array_variants(a):
    out = [a.astype(np.float32 if a.dtype != np.float32 else np.float64), a.astype(np.int32),
           a[None], np.array(a, order="F") if a.ndim > 1 and min(a.shape) > 1 else None,
           np.repeat(a, 2, axis=-1)[..., ::2] if a.shape[-1] > 0 and a.ndim > 0 else None,
           list(a[:2]) if a.ndim == 1 else None, float(a.flat[0]) if a.size else None]
    ro = a.copy()
    ro.flags.writeable = False
    out.append(ro)
    return [v for v in out if v is not None]


def _other_variants(a):
    if isinstance(a, tuple):
        return [a[:-1], a + (a[-1],), list(a)] + [a[:i] + (v,) + a[i + 1:] for i, x in enumerate(a)
                                                   for v in _variants(x)[:2]]
    if isinstance(a, (bool, np.bool_)):
        makers = (int, np.int8, float)
    elif isinstance(a, (int, np.integer)):
        makers = (float, np.int32, bool, lambda x: 2**63, lambda x: np.uint64(abs(x)))
    elif isinstance(a, (float, np.floating)):
        makers = (lambda x: int(x) if abs(x) < 1e18 else 0, np.float32, lambda x: np.int64(0))
    else:
        return []
    return [m(a) for m in makers]


def test_cheap_check_agrees_with_numbas_types():
    """The per-call check without numba (dtype, dimensions, layout, writability, scalar kinds,
    tuples): it accepts the arguments a drop and a scene pass, as numba's typeof does, and finds
    each changed argument another type, as numba does (then numba's typeof decides the call)."""
    from numba import typeof

    from msm.dem._steps_signature import ARGS

    want = aot.signature_types()
    cheap = aot._checkers(t for _, t in ARGS)
    assert cheap is not None and len(cheap) == len(want)
    n_changed = 0
    for args in _real_arguments():
        assert aot.cheap_match(args, cheap) is True
        assert all(typeof(a) == t for a, t in zip(args, want))
        for i, (a, t, c) in enumerate(zip(args, want, cheap)):
            assert c(a) is True, (i, ARGS[i])
            for v in _variants(a):
                try:
                    same = typeof(v) == t
                except ValueError:  # numba cannot type it (2**63): not the built type either
                    same = False
                r = c(v)
                assert r is not None and r == same, (i, ARGS[i], type(v), getattr(v, "dtype", None), r, same)
                n_changed += not same
        assert aot.cheap_match(args[:-1], cheap) is False
    assert n_changed > 300


def test_cheap_check_reads_every_built_signature():
    """Every stored type text (the step kernel's and the fitting kernels') has a numpy check: the
    warm paths need no numba to accept their arguments."""
    from numba import types

    from msm.dem._fitting_signature import KERNELS
    from msm.dem._steps_signature import ARGS

    texts = [t for _, t in ARGS] + [t for _, sigs in KERNELS.values() for sig in sigs for t in sig]
    for text in texts:
        assert aot._checker(text) is not None, text
    # examples of numba's values for a few types
    assert aot._checker("int64")(3) and aot._checker("int64")(np.int64(3)) and not aot._checker("int64")(True)
    assert aot._checker("boolean")(np.bool_(True)) and not aot._checker("boolean")(1)
    ro = np.zeros((2, 2, 2))
    ro.flags.writeable = False
    assert aot._checker("Array(float64, 3, 'C', readonly=True)")(ro)
    assert aot._checker("float64[:, :, ::1]")(ro) is False
    assert aot._checker("float64[::1]")(np.zeros(3).view(np.ndarray)) is True

    class Sub(np.ndarray):
        pass

    assert aot._checker("float64[::1]")(np.zeros(3).view(Sub)) is None  # numba's typeof decides
    assert aot._checker("float64[:, ::1]")(np.zeros((3, 3), order="F")) is False
    assert aot._checker("Tuple((int64, float64,))")((1, 2.0)) is True
    assert aot._checker("UniTuple(int64 x 2)") is None and types.int64 is not None


def test_numba_version_and_cpu_without_numba():
    """The build record's numba version is read from numba's _version.py (no import) as numba
    itself reports it; the OS's CPU description is read where there is one."""
    import sys

    import numba

    saved = sys.modules.pop("numba")
    try:
        assert aot._numba_version() == numba.__version__
    finally:
        sys.modules["numba"] = saved
    assert aot._numba_version() == numba.__version__
    assert aot._cpu_id_code() == aot._cpu_id_code()
    if sys.platform.startswith("linux"):
        assert aot._cpu_id_code() != 0


WARM_DROP = """
import contextlib, io, sys
from msm.cli import main
from msm.dem import aot
with contextlib.redirect_stdout(io.StringIO()):
    try:
        main(['drop', '--sphere', '0.07'])
    except SystemExit:
        pass
print('NUMBA', 'numba' in sys.modules, 'llvmlite' in sys.modules, aot._state.get('cheap_calls', 0))
"""


def test_warm_drop_imports_no_numba():
    """A warm `msm drop` with the built module in use runs its step kernel from the module (type
    checked with numpy) and its Python layer without numba: numba is never imported."""
    import os
    import subprocess
    import sys

    if aot.aot_module() is None:
        pytest.skip(f"the ahead-of-time kernel is not used here: {aot.why_not()}")
    r = subprocess.run([sys.executable, "-c", WARM_DROP], capture_output=True, text=True, env=dict(os.environ),
                       timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    line = [x for x in r.stdout.splitlines() if x.startswith("NUMBA ")][-1].split()
    assert line[1:3] == ["False", "False"], r.stdout
    assert int(line[3]) > 0, r.stdout


def test_source_files_are_globs():
    """The checksum's file list (os.listdir and fnmatch: no glob import on a warm drop) is glob's."""
    import glob
    import os

    root = os.path.dirname(os.path.dirname(os.path.abspath(aot.__file__)))
    want = sorted({os.path.relpath(f, root).replace(os.sep, "/") for pat in aot.SOURCES
                   for f in glob.glob(os.path.join(root, *pat.split("/")))})
    assert aot._source_files(root) == want and len(want) > 20


def test_another_cpu_description_asks_llvm(monkeypatch):
    """The OS's CPU description only stands for LLVM's host CPU when it is the build's: another one
    asks LLVM (the module is used when LLVM's CPU is the build's), and another LLVM CPU is refused."""
    if aot.aot_module() is None:
        pytest.skip(f"the ahead-of-time module is not used here: {aot.why_not()}")
    built = tuple(aot.aot_module().info())
    monkeypatch.setitem(aot._state, "why", aot.why_not())  # restored with "mod" for the next tests
    asked = []
    real_cpu = aot._cpu_code
    monkeypatch.setattr(aot, "_cpu_id_code", lambda: built[4] ^ 1)
    monkeypatch.setattr(aot, "_cpu_code", lambda: asked.append(1) or real_cpu())
    monkeypatch.delitem(aot._state, "mod")
    assert aot.aot_module() is not None and asked
    monkeypatch.setattr(aot, "_cpu_code", lambda: built[2] ^ 1)
    monkeypatch.delitem(aot._state, "mod")
    assert aot.aot_module() is None and "CPU" in aot.why_not()
    monkeypatch.delitem(aot._state, "mod")  # found again by the next caller
