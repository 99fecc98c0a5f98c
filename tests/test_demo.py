"""`msm demo`: the whole pipeline into a temporary folder, every output read back and checked.

One run of the real command (subprocess, ``--quiet``) is shared by the
tests.  Independent checks: free fall (the impact speed is sqrt(2 g h)), the
energy bound (no impact absorbs more than the kinetic energy it brings), the
YCB mesh volume published with the data (246.6 cm^3) at the apple density
801 kg/m^3, the recording's sampled force never above the kernel's peak,
the soft pad's lower peak force (Hertz: F ~ E*^(2/5) at equal impact energy).
"""
from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import msm
from msm.demo import DEFAULTS, OUTPUTS, samples_dir

G = 9.81
SOURCES = ("photo_apple", "ycb_apple")
SURFACES = ("steel", "foam_pad")


def _msm(*args, **kw):
    return subprocess.run([sys.executable, "-m", "msm", *args], capture_output=True, text=True,
                          timeout=300, **kw)


#: the tests that share the one real demo run (about 30 s on 2 cores): `pytest -m "not slow"` skips them
slow_demo = pytest.mark.slow


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "msm-demo"
    env = {**os.environ, "MPLBACKEND": "Agg"}
    r = _msm("demo", "-o", str(out), "--quiet", env=env)
    assert r.returncode == 0, r.stderr
    return out, r


@pytest.fixture(scope="module")
def summary(demo):
    return json.loads((demo[0] / "summary.json").read_text())


@slow_demo
def test_every_output_written_and_nothing_left_over(demo):
    out, r = demo
    for name in OUTPUTS:
        f = out / name
        assert f.is_file() and f.stat().st_size > 0, name
    assert sorted(p.name for p in out.iterdir()) == sorted(OUTPUTS)  # no staging folder, no .tmp
    # --quiet prints the summary table and nothing else; no progress bar when not a terminal
    lines = r.stdout.strip().splitlines()
    assert lines[0].split()[:2] == ["drop", "N"] and len(lines) == 2 + 4
    assert "\r" not in r.stdout + r.stderr


@slow_demo
def test_summary_csv_four_drops(demo, summary):
    rows = list(csv.DictReader((demo[0] / "summary.csv").open()))
    assert [(r["source"], r["surface"]) for r in rows] == [(s, f) for s in SOURCES for f in SURFACES]
    for r, j in zip(rows, summary["drops"]):
        assert r["drop"] == j["drop"]
        assert float(r["peak_force_N"]) == pytest.approx(j["peak_force_N"])
        assert float(r["peak_force_N"]) > 0 and float(r["contact_time_ms"]) > 0
        assert 0 < float(r["restitution"]) < 1
        assert float(r["bruise_volume_mm3"]) > 0  # the apple has a bruise susceptibility
    by = {(r["source"], r["surface"]): r for r in rows}
    for s in SOURCES:  # the soft pad: lower peak force, longer contact
        steel, foam = by[s, "steel"], by[s, "foam_pad"]
        assert float(steel["peak_force_N"]) > float(foam["peak_force_N"])
        assert float(steel["contact_time_ms"]) < float(foam["contact_time_ms"])


@slow_demo
def test_drops_obey_free_fall_and_energy(summary):
    h = DEFAULTS["height"]
    v = np.sqrt(2 * G * h)
    for d in summary["drops"]:
        assert d["height_cm"] == pytest.approx(100 * h)
        assert d["impact_speed_m_s"] == pytest.approx(v, rel=0.01)
        ke_in_mJ = 0.5 * d["mass_g"] * 1e-3 * d["impact_speed_m_s"] ** 2 * 1e3
        assert 0 < d["absorbed_energy_mJ"] <= ke_in_mJ * 1.001
        # released at rest: what bounces back (at least the rebound translation) was not absorbed
        assert d["absorbed_energy_mJ"] <= ke_in_mJ * (1 - d["restitution"] ** 2) * 1.001 + 1e-9


@slow_demo
def test_models_adaptive_n_and_mass(demo, summary):
    target = DEFAULTS["iou_target"]
    for s in SOURCES:
        body = msm.MultiSphere.load(demo[0] / f"{s}.json")
        fits = [f for f in summary["fits"] if f["source"] == s]
        assert [f["n"] for f in fits] == list(DEFAULTS["ladder"][:len(fits)])
        # the model is the first count that reached the target (or the last tried)
        assert body.n == fits[-1]["n"] == summary["models"][s]["n"]
        assert all(f["iou"] < target for f in fits[:-1])
        assert fits[-1]["iou"] >= target or len(fits) == len(DEFAULTS["ladder"])
        assert all(f["fit_seconds"] > 0 for f in fits)
        assert {d["n_spheres"] for d in summary["drops"] if d["source"] == s} == {body.n}
        assert body.mass == pytest.approx(801.0 * summary["models"][s]["volume_m3"], rel=1e-6)
    # the YCB scan: volume as published with the data, apple flesh density
    assert summary["models"]["ycb_apple"]["volume_m3"] == pytest.approx(246.6e-6, rel=0.002)
    assert summary["models"]["ycb_apple"]["mass_kg"] == pytest.approx(0.1975, rel=0.003)
    assert any("75 mm" in n and "ASSUMED" in n for n in summary["notes"])


@slow_demo
def test_captured_solids_are_meshes_of_the_fitted_volume(demo, summary):
    import trimesh

    for s in SOURCES:
        m = trimesh.load(demo[0] / f"{s}.ply", force="mesh")
        assert m.is_watertight
        assert abs(m.volume) == pytest.approx(summary["models"][s]["volume_m3"], rel=0.01)
        assert 0.05 < m.extents.max() < 0.1  # an apple, in metres
    ycb = trimesh.load(samples_dir() / "meshes/ycb_013_apple.ply")  # package data
    np.testing.assert_allclose(trimesh.load(demo[0] / "ycb_apple.ply").extents, ycb.extents, rtol=1e-6)


@slow_demo
def test_chart_is_a_png(demo):
    import matplotlib.image

    img = matplotlib.image.imread(demo[0] / "accuracy_vs_time.png")
    assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 600
    assert img[..., :3].std() > 0.05  # not blank


@slow_demo
def test_recording_verifies_and_holds_the_four_drops(demo, summary):
    from msm.cli.replay import rerun_command

    rrd = demo[0] / "demo.rrd"
    r = subprocess.run([*rerun_command(), "rrd", "verify", str(rrd)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr

    import pyarrow as pa
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        chunks = [c for c in RrdReader(str(rrd)).stream().to_chunks() if not c.is_empty]
    paths = {c.entity_path for c in chunks}
    names = [d["drop"] for d in summary["drops"]]
    for k in range(len(names)):
        assert f"/world/surfaces/{k}" in paths
    for name, d in zip(names, summary["drops"]):
        for e in (f"/world/bodies/{name}", f"/world/bodies/{name}/spheres",
                  f"/world/contacts/{name}/forces", f"/plots/normal_force/{name}",
                  f"/plots/energy/{name}/dissipated"):
            assert e in paths, e
        sph = [c for c in chunks if c.entity_path == f"/world/bodies/{name}/spheres"]
        t = pa.Table.from_batches([sph[0].to_record_batch()])
        assert len(t.column("Ellipsoids3D:centers").to_pylist()[0]) == d["n_spheres"]
        fn = [c for c in chunks if c.entity_path == f"/plots/normal_force/{name}" and not c.is_static]
        t = pa.concat_tables([pa.Table.from_batches([c.to_record_batch()]) for c in fn])
        f = np.array([v[0] for v in t.column("Scalars:scalars").to_pylist()])
        # sampled every 0.2 ms: never above the kernel's per-step peak (the summary rounds it to
        # 1 mN), and close to it
        assert f.max() <= d["peak_force_N"] + 5e-4 + 1e-9 * d["peak_force_N"]
        assert f.max() >= 0.8 * d["peak_force_N"]
    # one time grid for all bodies, side by side (their x positions differ)
    xs = []
    for name in names:
        tr = [c for c in chunks if c.entity_path == f"/world/bodies/{name}" and not c.is_static]
        t = pa.concat_tables([pa.Table.from_batches([c.to_record_batch()]) for c in tr])
        xs.append(np.median([p[0][0] for p in t.column("Transform3D:translation").to_pylist()]))
    assert np.all(np.diff(xs) > 0.05)


@slow_demo
def test_refuses_to_overwrite_without_force(demo):
    out = demo[0]
    before = {f: (out / f).read_bytes() for f in OUTPUTS}
    r = _msm("demo", "-o", str(out), "--quiet")
    assert r.returncode == 2
    assert "demo.rrd exists" in r.stderr and "--force" in r.stderr
    assert "Traceback" not in r.stderr
    assert {f: (out / f).read_bytes() for f in OUTPUTS} == before
    assert sorted(p.name for p in out.iterdir()) == sorted(OUTPUTS)


def test_bad_inputs_are_clear(tmp_path):
    r = _msm("demo", "-o", str(tmp_path / "x"), "--quiet", "--mesh", str(tmp_path / "none.ply"))
    assert r.returncode == 2 and "none.ply: no such mesh file" in r.stderr
    with pytest.raises(ValueError, match="unknown demo option"):
        msm.demo.run_demo(tmp_path / "y", ladders=(1,))
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


# ---------------------------------------------------------------- the progress bar
class _Tty:
    def __init__(self, tty=True):
        self.tty, self.text = tty, ""

    def isatty(self):
        return self.tty

    def write(self, s):
        self.text += s

    def flush(self):
        pass


def test_progress_only_on_a_terminal(monkeypatch):
    from msm.progress import Progress

    for out_tty, quiet, shown in ((True, False, True), (False, False, False), (True, True, False)):
        monkeypatch.setattr(sys, "stdout", _Tty(out_tty))
        err = _Tty(True)
        with Progress(4, "fit", quiet=quiet, stream=err, delay=0.0, interval=60) as bar:
            bar.update(2)
        assert ("[############------------] 2/4" in err.text) is shown
        if shown:  # the line is erased at the end
            assert err.text.endswith("\r") and err.text.rstrip("\r").endswith(" ")
        else:
            assert err.text == ""


def test_progress_spinner_and_delay(monkeypatch):
    from msm.progress import Progress

    monkeypatch.setattr(sys, "stdout", _Tty(True))
    err = _Tty(True)
    with Progress(None, "drop", stream=err, delay=3600) as bar:  # a quick step: nothing drawn
        bar.update()
    assert err.text == ""
    bar = Progress(None, "drop", stream=err, delay=0.0, interval=60)
    assert bar.line(now=bar.t0 + 2.0).startswith("drop ") and bar.line(now=bar.t0 + 2.0).endswith("2.0 s")
    bar.close()
    with pytest.raises(ValueError, match="total"):
        Progress(-1)


def test_samples_ship_as_package_data():
    """The demo's inputs are inside the msm package (importlib.resources), so a wheel has them."""
    from importlib.resources import files

    root = files("msm") / "samples"
    photos = root / "images" / "fruits360_apple_braeburn_axis1"
    assert len([p for p in photos.iterdir() if p.name.endswith(".jpg")]) == 28
    assert (root / "meshes" / "ycb_013_apple.ply").is_file()
    assert Path(str(root)) == samples_dir()
    # and pyproject ships them: every sample file matches one of its package-data patterns
    import fnmatch
    import tomllib

    cfg = tomllib.loads((Path(msm.__file__).parents[1] / "pyproject.toml").read_text())
    patterns = cfg["tool"]["setuptools"]["package-data"]["msm"]
    base = Path(msm.__file__).parent
    files_ = [p.relative_to(base).as_posix() for p in (base / "samples").rglob("*")
              if p.is_file() and "__pycache__" not in p.parts]  # (the accuracy map's parsed copy: a cache)
    assert files_ and all(any(fnmatch.fnmatch(f, pat) and f.count("/") == pat.count("/")
                              for pat in patterns) for f in files_), files_
