"""Issue 12, units and bad inputs: one mesh loader for every entry point, named errors for bad models.

Each test here failed on the code before the issue: the same millimetre file
was 250 mm across through ``shape_capture.from_mesh`` and a 75 m apple in the
demo; a watertight scan broke on loading; overlapping shells counted their
overlap twice; a curvature mesh of another size was used; NaN and zero
masses, inertias and velocities ended in unrelated messages.
"""
from __future__ import annotations

import contextlib
import json
import math
import time

import numpy as np
import pytest
import trimesh

import msm
import shape_capture
from msm import meshfile
from msm.cli import main
from msm.dem.curvature import ContactCurvature
from msm.fitting import shapes
from msm.meshfile import MeshUnitsWarning

A, B = 0.0125, 0.009  # a 25 x 18 x 18 mm spheroid (a small fruit), semi-axes in m


def _write_mm(tmp_path, name="fruit_mm.ply", scale=1000.0):
    m = shapes.spheroid(A, B, B)
    m.apply_scale(scale)
    p = tmp_path / name
    m.export(p)
    return p


# ------------------------------------------------------------------ one loader, one unit rule
def test_every_mesh_entry_point_reads_a_millimetre_file_as_millimetres(tmp_path):
    from msm.cli.fit import _shape_from_input
    from msm.demo import _load_scan
    from msm.dem.meshsurface import MeshSurface
    from msm.studies import _load_shape

    p = _write_mm(tmp_path)
    ext = 2 * A
    got = {}
    with pytest.warns(MeshUnitsWarning, match="taken as millimetres"):
        got["Shape.from_mesh"] = msm.Shape.from_mesh(p)
    with pytest.warns(MeshUnitsWarning, match="taken as millimetres"):
        got["shape_capture.from_mesh"] = shape_capture.from_mesh(p)   # was 250 mm (taken as cm)
    with pytest.warns(MeshUnitsWarning, match="taken as millimetres"):
        got["msm fit"] = _shape_from_input(p, None)
    said = []
    got["msm demo --mesh"] = _load_scan(p, said.append)               # was 25 m (units="m")
    assert any("taken as millimetres" in s for s in said)
    with pytest.warns(MeshUnitsWarning, match="taken as millimetres"):
        got["msm study --meshes"] = _load_shape(str(p), tmp_path)[0]   # was raw millimetres
    for where, shape in got.items():
        assert shape.units == "m", where
        assert np.max(shape.bounds[1] - shape.bounds[0]) == pytest.approx(ext, rel=1e-9), where
    # the same warning text everywhere
    texts = {s.metadata["warnings"][0] for s in got.values()}
    assert len(texts) == 1
    # a surface: default metres (its contract), with the size warning; units=None infers the same way
    with pytest.warns(MeshUnitsWarning, match="not a plausible size"):
        MeshSurface.load(p)
    with pytest.warns(MeshUnitsWarning, match="taken as millimetres"):
        surf = MeshSurface.load(p, units=None)
    assert np.max(np.ptp(surf.vertices, axis=0)) == pytest.approx(ext, rel=1e-9)
    # the demo's apple keeps the mass of an apple (was 197,522,908 kg through `msm demo --mesh apple_mm.ply`)
    apple = got["msm demo --mesh"]
    assert 801.0 * apple.volume == pytest.approx(801.0 * 4 / 3 * math.pi * A * B * B, rel=0.02)


def test_sizes_that_are_no_fruit_are_refused_unless_units_are_given(tmp_path):
    big = _write_mm(tmp_path, "big.ply", scale=2e5)      # 5000 units: no fruit in m (5 km) or mm (5 m)
    tiny = _write_mm(tmp_path, "tiny.ply", scale=0.04)   # 0.001 units: 1 mm in m, 1 um in mm
    for p in (big, tiny):
        with pytest.raises(ValueError, match=r"not a plausible size .*units="):
            msm.Shape.from_mesh(p)
        with pytest.raises(ValueError, match=r"units="):
            shape_capture.from_mesh(p)
    with pytest.warns(MeshUnitsWarning, match="5 m is not a plausible size"):
        s = msm.Shape.from_mesh(big, units="mm")          # given: used, with the warning
    assert np.max(s.bounds[1] - s.bounds[0]) == pytest.approx(5.0, rel=1e-9)
    assert main(["fit", str(big), "--n", "1", "-o", str(tmp_path / "x.json")]) == 2
    with pytest.raises(ValueError, match="unknown units"):
        msm.Shape.from_mesh(big, units="furlong")
    unitless = msm.Shape.from_mesh(big, units="unitless")
    assert unitless.units == "unitless"


def test_meshfile_replaces_meshio():
    from pathlib import Path

    assert not (Path(msm.__file__).parent / "meshio.py").exists()  # no module named like the meshio package
    assert meshfile.load_mesh is not None


# ------------------------------------------------------------------ loading keeps a good mesh
def test_coincident_vertices_on_different_sheets_stay_apart(tmp_path):
    """Two boxes that touch along an edge: watertight as stored, not once coincident vertices merge."""
    a = trimesh.creation.box((0.04, 0.04, 0.04))
    b = a.copy()
    b.apply_translation([0.04, 0.04, 0.0])
    pinched = trimesh.util.concatenate([a, b])
    p = tmp_path / "pinched.ply"
    pinched.export(p)
    assert trimesh.load(p, process=False).is_watertight
    assert not trimesh.load(p).is_watertight   # trimesh's default merge joins the two sheets
    for load in (shape_capture.from_mesh, msm.Shape.from_mesh):
        s = load(p)
        assert s.mesh.is_watertight and s.metadata["repairs"] == []
        assert s.volume == pytest.approx(2 * 0.04 ** 3, rel=1e-6)  # PLY stores float32
        assert len(s.mesh.vertices) == 16


# ------------------------------------------------------------------ self-intersection
def test_overlapping_shells_are_united(tmp_path):
    R, d = 0.02, 0.02
    s1 = trimesh.creation.icosphere(subdivisions=4, radius=R)
    s2 = s1.copy()
    s2.apply_translation([d, 0.0, 0.0])
    p = tmp_path / "two.ply"
    trimesh.util.concatenate([s1, s2]).export(p)
    ball = 4.0 / 3.0 * math.pi * R ** 3
    lens = math.pi * (4 * R + d) * (2 * R - d) ** 2 / 12.0   # the overlap of two balls
    union = (2 * ball - lens) * s1.volume / ball               # the icosphere's facets, not the ball's
    assert 2 * s1.volume / union - 1 > 0.15                    # what the mass counted before
    s = msm.Shape.from_mesh(p, units="m")
    assert s.mesh.is_watertight
    assert s.volume == pytest.approx(union, rel=2e-3)
    assert any("united 2 overlapping" in r for r in s.metadata["repairs"])
    model, _ = msm.fit(s, n=2, method="axial", density=1000.0)
    assert model.mass == pytest.approx(1000.0 * union, rel=2e-3)


def test_a_shell_through_itself_is_refused():
    s = trimesh.creation.icosphere(subdivisions=3, radius=0.03)
    v = s.vertices.copy()
    v[v[:, 0] > 0.01, 0] -= 0.05                               # a cap pushed through the far side
    folded = trimesh.Trimesh(v, s.faces, process=False)
    assert folded.is_watertight
    with pytest.raises(ValueError, match="intersects itself"):
        msm.Shape.from_mesh(folded, units="m")


# ------------------------------------------------------------------ curvature mesh must be the model's
@pytest.fixture(scope="module")
def spheroid_model():
    return msm.fit(shapes.spheroid(A, B, B), n=3, method="axial", density=801.0)[0]


def test_curvature_mesh_that_is_not_the_model_is_refused(tmp_path, spheroid_model):
    body = spheroid_model
    kw = dict(duration=0.01, surface="rigid", velocity=1.0)
    ok = msm.drop(body, 0.0, curvature=shapes.spheroid(A, B, B), **kw)
    assert ok.params["curvature_correction"]
    mm = shapes.spheroid(A, B, B)
    mm.apply_scale(1000.0)                                     # a trimesh in millimetres
    other = shapes.spheroid(1.3 * A, B, B)                     # another fruit, 30 % longer
    shifted = shapes.spheroid(A, B, B)
    shifted.apply_translation([0.0, 0.0, 0.01])                # another frame
    for wrong in (mm, other, shifted):
        with pytest.raises(ValueError, match="does not match the model"):
            msm.drop(body, 0.0, curvature=wrong, **kw)
    with pytest.raises(ValueError, match="does not match the model"):
        msm.drop(body, 0.0, curvature=ContactCurvature.from_ellipsoid(2 * A, B, B), **kw)
    # a file in millimetres is read by the loader's unit rule: the same shape, accepted
    p = tmp_path / "spheroid_mm.ply"
    mm.export(p)
    with pytest.warns(MeshUnitsWarning):
        r = msm.drop(body, 0.0, curvature=str(p), **kw)
    assert r.first.peak_normal_force == pytest.approx(ok.first.peak_normal_force, rel=1e-6)


# ------------------------------------------------------------------ unit-less captures
def test_unitless_frames_are_not_fitted_without_a_scale(tmp_path, capsys):
    from msm.demo import samples_dir

    frames = samples_dir() / "images" / "fruits360_apple_braeburn_axis1"
    if not frames.is_dir():
        pytest.skip("samples/ not present")
    out = tmp_path / "m.json"
    with pytest.warns(UserWarning):
        assert main(["fit", str(frames), "--n", "1", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "unit-less" in err and "--diameter-mm" in err and "--px-mm" in err and "scale=" in err
    assert not out.exists()
    with pytest.warns(UserWarning):
        assert main(["fit", str(frames), "--n", "1", "--diameter-mm", "75", "-o", str(out)]) == 0
    body = msm.MultiSphere.load(out)
    assert 0.03 < body.radii[0] < 0.045                        # about a 75 mm apple, in metres


def test_a_unitless_capture_saved_as_ply_stays_unitless(tmp_path, capsys):
    """A capture without a scale, saved and read back: its size (100 px here) must not pass for
    100 mm; the PLY header says it is unit-less, and msm fit refuses it as it refuses the frames."""
    import trimesh

    p = tmp_path / "capture.ply"
    shape = msm.Shape(mesh=trimesh.creation.icosphere(subdivisions=3, radius=50.0), units="unitless")
    shape.save_mesh(p)
    back = msm.Shape.from_mesh(p)
    assert back.units == "unitless"
    assert np.allclose(back.mesh.vertices, shape.mesh.vertices)        # kept as written, no mm
    out = tmp_path / "m.json"
    assert main(["fit", str(p), "--n", "1", "-o", str(out)]) == 2
    assert "unit-less" in capsys.readouterr().err and not out.exists()
    assert msm.Shape.from_mesh(p, units="mm").units == "m"              # an explicit unit still wins


def test_a_model_fitted_to_a_unitless_shape_is_not_dropped():
    b = msm.MultiSphere.sphere(20.0, mass=1.0)
    d = b.to_dict()
    d["metadata"] = {"units": "unitless"}
    with pytest.raises(ValueError, match="unit-less.*scale"):
        msm.MultiSphere.from_dict(d)


# ------------------------------------------------------------------ models and materials
def _model(**changes):
    d = msm.MultiSphere.sphere(0.03, mass=0.1).to_dict()
    d.update(changes)
    return d


NAN = float("nan")


@pytest.mark.parametrize("data, match", [
    (_model(mass=NAN), "mass must be positive and finite"),
    (_model(mass=0.0), "mass must be positive and finite"),
    (_model(mass=-1.0), "mass must be positive and finite"),
    (_model(mass="heavy"), "mass must be a number"),
    (_model(inertia_principal=[0.0, 0.0, 0.0]), "inertia_principal must be positive"),
    (_model(inertia_principal=[NAN, 1e-5, 1e-5]), "inertia_principal must be finite"),
    (_model(inertia_principal=[1e-5, 1e-5, 5e-5]), "triangle inequality"),
    (_model(inertia_principal=[1e-5, 1e-5]), "three principal moments"),
    (_model(frame_rotation=[[2, 0, 0], [0, 1, 0], [0, 0, 1]]), "frame_rotation must be a 3x3 orthonormal"),
    (_model(frame_offset=[0, NAN, 0]), "frame_offset must be a finite"),
    (_model(metadata=[1, 2]), "metadata must be a JSON object"),
    ({k: v for k, v in _model().items() if k != "mass"}, "lacks 'mass'"),
    ({k: v for k, v in _model().items() if k != "centers"}, "lacks 'centers'"),
    ([1, 2, 3], "is a JSON object.*got a list"),
    ("model", "is a JSON object.*got a str"),
])
def test_bad_model_json_is_a_named_error(tmp_path, data, match):
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=match):
        msm.MultiSphere.load(p)
    assert main(["drop", str(p), "--height", "0.1"]) == 2


def test_bad_bodies_in_python_are_named_errors():
    from msm.massprops import MassProperties

    with pytest.raises(ValueError, match="principal moments of inertia must be positive"):
        msm.MultiSphere([[0, 0, 0]], [0.03], mass_properties=MassProperties(0.1, np.zeros(3), np.zeros((3, 3))))
    with pytest.raises(ValueError, match="triangle inequality"):
        msm.MultiSphere([[0, 0, 0]], [0.03],
                        mass_properties=MassProperties(0.1, np.zeros(3), np.diag([1e-5, 1e-5, 5e-5])))
    with pytest.raises(ValueError, match="density must be positive"):
        msm.MultiSphere.sphere(0.03, density=NAN)
    with pytest.raises(ValueError, match="mass must be positive"):
        msm.MultiSphere.sphere(0.03, mass=0.0)
    b = msm.MultiSphere.sphere(0.03, mass=0.1)
    with pytest.raises(ValueError, match="mass must be positive"):
        b.mass = NAN                                           # was caught later as "record_every ... inf"
    with pytest.raises(ValueError, match="inertia_principal must be positive"):
        b.inertia_principal = [0.0, 0.0, 0.0]
    assert b.mass == 0.1                                       # a refused value leaves the body as it was
    # a flat plate's moments meet the triangle inequality with equality: accepted
    msm.body.check_inertia([1.0, 2.0, 3.0])


@pytest.mark.parametrize("kw, match", [
    (dict(velocity=NAN), "velocity must be a finite"),
    (dict(velocity=[0.0, 0.0, NAN]), "velocity must be"),
    (dict(angular_velocity=[0.0, NAN, 0.0]), "angular_velocity must be a finite"),
    (dict(friction=NAN), "friction override must be a finite"),
    (dict(friction=math.inf), "friction override must be a finite"),
    (dict(friction=-0.1), "friction override must be a finite"),
    (dict(rolling_friction=NAN), "rolling_friction override"),
    (dict(restitution=NAN), "restitution override must lie in"),
    (dict(restitution=1.5), "restitution override must lie in"),
])
def test_bad_drop_arguments_name_the_argument(kw, match):
    with pytest.raises(ValueError, match=match):
        msm.drop(msm.MultiSphere.sphere(0.03, mass=0.1), 0.1, duration=0.01, **kw)


@pytest.mark.parametrize("field, value, match", [
    ("friction", NAN, "friction must be a finite coefficient"),
    ("friction", math.inf, "friction must be a finite coefficient"),
    ("rolling_friction", -1.0, "rolling_friction must be a finite coefficient"),
    ("restitution", NAN, "restitution must lie in"),
    ("youngs_modulus", NAN, "Young's modulus must be positive"),
    ("youngs_modulus", -1.0, "Young's modulus must be positive"),
    ("density", NAN, "density must be positive and finite"),
    ("density", math.inf, "density must be positive and finite"),
    ("density", 0.0, "density must be positive and finite"),
    ("poisson_ratio", NAN, "Poisson's ratio"),
    ("bruise_susceptibility", math.inf, "bruise susceptibility must be finite"),
    ("friction", "high", "friction must be a number"),
])
def test_bad_materials_name_the_field(field, value, match):
    apple = msm.materials.LIBRARY["apple"]
    with pytest.raises(ValueError, match=match):
        apple.with_(**{field: value})
    assert msm.materials.LIBRARY["rigid"].youngs_modulus == math.inf  # a rigid surface stays allowed


# ------------------------------------------------------------------ bounded n
def test_n_is_bounded_before_any_work(tmp_path, capsys):
    p = _write_mm(tmp_path)
    t0 = time.process_time()
    assert main(["fit", str(p), "--n", "10000", "-o", str(tmp_path / "x.json")]) == 2
    assert "n = 10000 spheres (CLI --n)" in capsys.readouterr().err
    assert time.process_time() - t0 < 5.0                     # ran 420 s with no output before
    with pytest.raises(ValueError, match=r"n = 10000 spheres \(CLI --n\).*n <= 500"):
        msm.fit(shapes.spheroid(A, B, B), n=10000)
    with pytest.raises(ValueError, match=r"n_max = 5000 spheres \(CLI --n-max\)"):
        msm.fit(shapes.spheroid(A, B, B), tol=0.01, n_max=5000)
    with pytest.raises(ValueError, match="whole number"):
        msm.fit(shapes.spheroid(A, B, B), n=NAN)


# ------------------------------------------------------------------ BLAS threads (issue 15)
def test_single_thread_blas_goes_through_threadpoolctl(monkeypatch):
    """One BLAS thread inside, restored after, for every BLAS threadpoolctl knows (MKL, BLIS, OpenBLAS...):
    the old code looked for OpenBLAS's own symbols in /proc/self/maps and left any other BLAS alone."""
    import scipy.optimize  # noqa: F401  (loads scipy's BLAS too)
    import threadpoolctl
    from threadpoolctl import threadpool_info, threadpool_limits

    from msm.fitting import methods

    with threadpool_limits(limits=2, user_api="blas"):
        before = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
        with methods.single_thread_blas():
            inside = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
        after = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
    assert inside and all(k == 1 for k in inside)
    assert after == before
    calls = []

    class Controller:  # stands for a BLAS the old ctypes code did not know
        def limit(self, **kw):
            calls.append(kw)
            return contextlib.nullcontext()

    monkeypatch.setattr(threadpoolctl, "ThreadpoolController", Controller)
    monkeypatch.setattr(methods, "_BLAS", {})  # the controller it keeps between calls: made anew
    with methods.single_thread_blas():
        pass
    assert calls == [{"limits": 1, "user_api": "blas"}]
