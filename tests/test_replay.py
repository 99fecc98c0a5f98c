"""msm.replay and `msm replay`: read the .rrd back and check it against the run.

Values are compared with what was logged (float32 for transforms and
geometry, float64 for scalars), with independent checks where there is one:
the per-contact force arrows must sum to the logged total normal force, the
plane's top face must lie on the surface, and a real ``msm.drop`` run must
round-trip.  Byte identity is checked across two processes.
"""
from __future__ import annotations

import os
import signal
import socket
import struct
import subprocess
import sys
import time
import urllib.request
import warnings
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from fakes import make_body, make_drop_result  # noqa: E402

import msm  # noqa: E402
from msm import replay  # noqa: E402
from msm.cli import main  # noqa: E402
from msm.cli.replay import rerun_command, viewer_url  # noqa: E402

F32 = dict(rtol=2e-7, atol=1e-9)


@pytest.fixture(scope="module")
def result():
    return make_drop_result()


@pytest.fixture(scope="module")
def rrd(result, tmp_path_factory):
    return replay.save_rrd(result, tmp_path_factory.mktemp("rrd") / "drop.rrd")


def _chunks(path, static=None):
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return [c for c in RrdReader(str(path)).stream().to_chunks() if not c.is_empty
                and (static is None or c.is_static == static)]


def table(path, entity, *, static=False):
    """All rows of ``entity`` (temporal sorted by frame, or static)."""
    import pyarrow as pa

    entity = "/" + entity.lstrip("/")
    chunks = [c for c in _chunks(path, static) if c.entity_path == entity]
    assert chunks, f"no {'static' if static else 'temporal'} data at {entity}"
    t = pa.concat_tables([pa.Table.from_batches([c.to_record_batch()]) for c in chunks],
                         promote_options="default")
    return t if static else t.sort_by("frame")


def col(t, name):
    return t.column(name).to_pylist()


def rerun_cli(*args, **kw):
    return subprocess.run([*rerun_command(), *args], capture_output=True, text=True, timeout=120, **kw)


# ---------------------------------------------------------------- contents
def test_entity_paths(rrd):
    paths = {c.entity_path for c in _chunks(rrd)}
    want = {"/world", "/world/surfaces/0", "/world/bodies/apple", "/world/bodies/apple/spheres",
            "/world/bodies/apple/touching", "/world/trajectories/apple",
            "/world/contacts/apple/points", "/world/contacts/apple/forces",
            "/plots/normal_force/apple", "/plots/tangential_force/apple",
            "/plots/deformation/apple", "/plots/energy/apple/kinetic",
            "/plots/energy/apple/elastic", "/plots/energy/apple/dissipated"}
    assert want <= paths, want - paths


def test_pose_series_matches_result(rrd, result):
    t = table(rrd, "world/bodies/apple")
    n = result.n_frames
    assert t.num_rows == n
    assert col(t, "frame") == list(range(n))
    sim_ns = np.array(t.column("sim_time").cast("int64").to_pylist())
    np.testing.assert_allclose(sim_ns, result.time * 1e9, atol=1.0)
    pos = np.array([r[0] for r in col(t, "Transform3D:translation")])
    quat = np.array([r[0] for r in col(t, "Transform3D:quaternion")])
    np.testing.assert_allclose(pos, result.position, **F32)
    np.testing.assert_allclose(quat, result.orientation, rtol=0, atol=1e-7)
    assert not any("log_time" in c.timeline_names for c in _chunks(rrd))


def test_geometry_in_body_frame(rrd, result):
    s = table(rrd, "world/bodies/apple/spheres", static=True)
    assert s.num_rows == 1
    np.testing.assert_allclose(np.array(col(s, "Ellipsoids3D:centers")[0]), result.body.centers, **F32)
    half = np.array(col(s, "Ellipsoids3D:half_sizes")[0])
    np.testing.assert_allclose(half, np.repeat(result.body.radii[:, None], 3, 1), **F32)
    strip = table(rrd, "world/trajectories/apple", static=True)
    np.testing.assert_allclose(np.array(col(strip, "LineStrips3D:strips")[0][0]), result.position, **F32)
    # the plane slab's top face is the surface z = 0
    box = table(rrd, "world/surfaces/0", static=True)
    cz = col(box, "Boxes3D:centers")[0][0][2]
    hz = col(box, "Boxes3D:half_sizes")[0][0][2]
    assert abs(cz + hz) < 1e-9 and hz > 0


def test_plots_match_result(rrd, result):
    for field, ent in [("normal_force", "normal_force"), ("tangential_force", "tangential_force"),
                       ("deformation", "deformation"), ("kinetic_energy", "energy/apple/kinetic"),
                       ("elastic_energy", "energy/apple/elastic"),
                       ("dissipated_energy", "energy/apple/dissipated")]:
        path = f"plots/{ent}" if ent.startswith("energy") else f"plots/{ent}/apple"
        t = table(rrd, path)
        vals = np.array([v[0] for v in col(t, "Scalars:scalars")])
        np.testing.assert_array_equal(vals, getattr(result, field))  # Scalars are float64
    # the logged energies still close the balance (kinetic + potential + elastic + dissipated)
    ke = np.array([v[0] for v in col(table(rrd, "plots/energy/apple/kinetic"), "Scalars:scalars")])
    total = ke + result.potential_energy + result.elastic_energy + result.dissipated_energy
    assert np.ptp(total) < 1e-12


def test_contacts_ragged_and_consistent(rrd, result):
    counts = np.diff(result.contact_offsets)
    pts = table(rrd, "world/contacts/apple/points")
    arrows = table(rrd, "world/contacts/apple/forces")
    touch = table(rrd, "world/bodies/apple/touching")
    for t in (pts, arrows, touch):  # one row per frame, empty ones included (they clear)
        assert t.num_rows == result.n_frames
    lengths = [len(r) for r in col(pts, "Points3D:positions")]
    np.testing.assert_array_equal(lengths, counts)
    got = np.concatenate([np.array(r).reshape(-1, 3) for r in col(pts, "Points3D:positions")])
    np.testing.assert_allclose(got, result.contact_point, **F32)
    vec = [np.array(r).reshape(-1, 3) for r in col(arrows, "Arrows3D:vectors")]
    allv = np.concatenate(vec)
    # default scale: the largest force is drawn two body radii long
    assert np.max(np.linalg.norm(allv, axis=1)) == pytest.approx(2 * result.body.bounding_radius,
                                                                 rel=1e-6)
    scale = 2 * result.body.bounding_radius / np.max(np.linalg.norm(result.contact_force, axis=1))
    # independent check: per-contact normal components sum to the total normal force
    fz = np.array([v[:, 2].sum() / scale if len(v) else 0.0 for v in vec])
    np.testing.assert_allclose(fz, result.normal_force, rtol=1e-6, atol=1e-6 * result.normal_force.max())
    centres = np.concatenate([np.array(r).reshape(-1, 3) for r in col(touch, "Ellipsoids3D:centers")])
    np.testing.assert_allclose(centres, result.body.centers[result.contact_sphere], **F32)


def test_blueprint_and_recording_id(rrd, result, tmp_path):
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = RrdReader(str(rrd))
        recs, bps = r.recordings(), r.blueprints()
        assert len(recs) == 1 and len(bps) == 1
        bp_paths = {c.entity_path for c in r.stream(store=bps[0]).to_chunks()}
    assert "/time_panel" in bp_paths and "/viewport" in bp_paths
    assert sum(p.startswith("/view/") and p.count("/") == 2 for p in bp_paths) == 5  # 3D + 4 plots
    # the id follows the data: another run gets another id (the viewer merges equal ids)
    other = replay.save_rrd(make_drop_result(height=0.1), tmp_path / "other.rrd")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert RrdReader(str(other)).recordings()[0].recording_id != recs[0].recording_id


# ---------------------------------------------------------------- stride
def test_record_every_picks_frames(result, tmp_path):
    stride = float(np.median(np.diff(result.time)))
    p = replay.save_rrd(result, tmp_path / "d.rrd", record_every=10 * stride)
    t = table(p, "world/bodies/apple")
    frames = np.array(col(t, "frame"))
    expect = np.unique(np.append(np.arange(0, result.n_frames, 10), result.n_frames - 1))
    np.testing.assert_array_equal(frames, expect)
    pos = np.array([r[0] for r in col(t, "Transform3D:translation")])
    np.testing.assert_allclose(pos, result.position[expect], **F32)
    fn = np.array([v[0] for v in col(table(p, "plots/normal_force/apple"), "Scalars:scalars")])
    np.testing.assert_array_equal(fn, result.normal_force[expect])
    pts = table(p, "world/contacts/apple/points")
    lengths = [len(r) for r in col(pts, "Points3D:positions")]
    np.testing.assert_array_equal(lengths, np.diff(result.contact_offsets)[expect])


def test_select_frames_rules():
    t = np.arange(11) * 0.1
    np.testing.assert_array_equal(replay.select_frames(t), np.arange(11))
    np.testing.assert_array_equal(replay.select_frames(t, 0.3), [0, 3, 6, 9, 10])
    np.testing.assert_array_equal(replay.select_frames(t, 0.25), [0, 2, 5, 7, 10])  # nearest
    with pytest.raises(ValueError, match="finer than the result's own stride"):
        replay.select_frames(t, 0.05)
    with pytest.raises(ValueError, match="positive"):
        replay.select_frames(t, 0.0)


# ---------------------------------------------------------------- files
SAVE_IN_CHILD = """
import sys
sys.path.insert(0, {tests!r})
from fakes import make_drop_result
from msm import replay
replay.save_rrd(make_drop_result(), {out!r}{kw})
"""


def test_byte_identical_across_processes(rrd, tmp_path):
    # the default file (with a footer) and the footer-less one, each written in a fresh process
    for kw, ref in (("", rrd), (", footer=False", None)):
        out = tmp_path / f"again{len(kw)}.rrd"
        code = SAVE_IN_CHILD.format(tests=str(Path(__file__).parent), out=str(out), kw=kw)
        subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, timeout=120)
        if ref is None:
            ref = replay.save_rrd(make_drop_result(), tmp_path / "here.rrd", footer=False)
        assert out.read_bytes() == ref.read_bytes(), kw
    assert not list(tmp_path.glob(".*tmp"))  # no temporary left behind


def _footer_of(path):
    """The footer payload, from the trailer (start, length) at the end of the file."""
    data = path.read_bytes()
    assert data[-12:-4] == b"RRF2FOOT"
    start, length = struct.unpack_from("<QQ", data, len(data) - 32)
    return data[start:start + length]


def test_rrd_verify_and_footer_mode(rrd, result, tmp_path):
    from rerun.chunk import RrdReader

    r = rerun_cli("rrd", "verify", str(rrd))  # plain verify: the footer must be there
    assert r.returncode == 0, r.stdout + r.stderr
    assert "ERROR" not in r.stderr and "WARN" not in r.stderr, r.stderr  # verify logs, exit 0
    # the footer is usable: random access through it, with no "legacy format" warning, and its
    # schema lists exactly the columns of the chunks
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        store = RrdReader(str(rrd)).store()
        via_footer = store.stream().to_chunks()
    assert {c.id.lower() for c in via_footer if not c.is_empty} == {c.id.lower() for c in _chunks(rrd)}
    names = set(store.schema().column_names())
    cols = {(f"{c.entity_path}:{n}" if ":" in n else n).replace("/__properties:", "property:")
            for c in via_footer for n in c.to_record_batch().schema.names if n != "rerun.controls.RowId"}
    assert cols == names and len(cols) > 40
    # the SDK's checksum over the footer (xxh32, seed 7850921) holds after the rewrite
    data = rrd.read_bytes()
    assert struct.unpack_from("<I", data, len(data) - 16)[0] == replay._xxh32(_footer_of(rrd), 7850921)

    bare = replay.save_rrd(result, tmp_path / "bare.rrd", footer=False)
    assert rerun_cli("rrd", "verify", str(bare)).returncode != 0  # no footer: plain verify fails
    r = rerun_cli("rrd", "verify", "--check-footers=false", str(bare))
    assert r.returncode == 0, r.stdout + r.stderr
    assert bare.stat().st_size < rrd.stat().st_size
    # same data in both modes; and `compare` does tell different runs apart
    assert rerun_cli("rrd", "compare", str(rrd), str(bare)).returncode == 0
    other = replay.save_rrd(make_drop_result(restitution=0.5), tmp_path / "other.rrd")
    assert rerun_cli("rrd", "compare", str(rrd), str(other)).returncode != 0


def test_xxh32_reference_values():
    # published XXH32 test vectors
    assert replay._xxh32(b"") == 0x02CC5D05
    assert replay._xxh32(b"a") == 0x550D7456
    assert replay._xxh32(b"abc") == 0x32D153FF
    assert replay._xxh32(b"Nobody inspects the spammish repetition") == 0xE2293B2F


def test_bad_input(result, rrd, tmp_path):
    with pytest.raises(FileExistsError, match="overwrite=True"):
        replay.save_rrd(result, rrd)
    with pytest.raises(ValueError, match=r"\.rrd"):
        replay.save_rrd(result, tmp_path / "x.txt")
    with pytest.raises(FileNotFoundError, match="no such folder"):
        replay.save_rrd(result, tmp_path / "missing" / "x.rrd")
    with pytest.raises(ValueError, match="cannot replay"):
        replay.save_rrd(object(), tmp_path / "x.rrd")
    bad = make_drop_result()
    bad.position = bad.position[:-1]
    with pytest.raises(ValueError, match=r"position has shape"):
        replay.save_rrd(bad, tmp_path / "x.rrd")
    bad = make_drop_result()
    bad.time = bad.time[::-1].copy()
    with pytest.raises(ValueError, match="increase strictly"):
        replay.save_rrd(bad, tmp_path / "x.rrd")
    bad = make_drop_result()
    bad.contact_offsets = bad.contact_offsets.copy()
    bad.contact_offsets[-1] += 1
    with pytest.raises(ValueError, match="contact"):
        replay.save_rrd(bad, tmp_path / "x.rrd")
    bad = make_drop_result()
    bad.normal_force = bad.normal_force.copy()
    bad.normal_force[3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        replay.save_rrd(bad, tmp_path / "x.rrd")
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nothing half-written
    p = replay.save_rrd(result, rrd.parent / "over.rrd")
    before = p.stat().st_mtime_ns
    replay.save_rrd(result, p, overwrite=True)
    assert p.read_bytes() == rrd.read_bytes() and p.stat().st_mtime_ns >= before


def test_without_contacts(tmp_path):
    r = make_drop_result(contacts=False)
    p = replay.save_rrd(r, tmp_path / "nc.rrd")
    paths = {c.entity_path for c in _chunks(p)}
    assert "/world/bodies/apple" in paths and not any("/contacts/" in q for q in paths)


# ---------------------------------------------------------------- many bodies
def test_trajectory_with_two_bodies(tmp_path):
    a, b = make_drop_result(), make_drop_result(x0=(0.1, 0.0))
    n = a.n_frames
    stack = lambda f: np.stack([getattr(a, f), getattr(b, f)], axis=1)  # noqa: E731
    # one CSR table over frames with a body column, body 1 listed after body 0 in each frame
    ca, cb = np.diff(a.contact_offsets), np.diff(b.contact_offsets)
    rows, body = [], []
    for i in range(n):
        rows += [("a", j) for j in range(a.contact_offsets[i], a.contact_offsets[i + 1])]
        rows += [("b", j) for j in range(b.contact_offsets[i], b.contact_offsets[i + 1])]
    pick = lambda f: np.array([getattr(a if s == "a" else b, f)[j] for s, j in rows])  # noqa: E731
    traj = SimpleNamespace(
        bodies=[a.body, b.body], time=a.time, surfaces=[{"point": (0, 0, 0), "normal": (0, 0, 1)}],
        **{f: stack(f) for f in ("position", "orientation", "normal_force", "tangential_force",
                                 "deformation", "kinetic_energy", "elastic_energy",
                                 "dissipated_energy")},
        contact_offsets=np.concatenate([[0], np.cumsum(ca + cb)]),
        contact_sphere=pick("contact_sphere"), contact_point=pick("contact_point"),
        contact_force=pick("contact_force"),
        contact_body=np.array([0 if s == "a" else 1 for s, _ in rows]))
    p = replay.save_rrd(traj, tmp_path / "scene.rrd")
    for name, res in (("apple", a), ("apple_1", b)):
        t = table(p, f"world/bodies/{name}")
        pos = np.array([r[0] for r in col(t, "Transform3D:translation")])
        np.testing.assert_allclose(pos, res.position, **F32)
        pts = table(p, f"world/contacts/{name}/points")
        got = np.concatenate([np.array(r).reshape(-1, 3) for r in col(pts, "Points3D:positions")])
        np.testing.assert_allclose(got, res.contact_point, **F32)


# ---------------------------------------------------------------- a real drop
def test_real_drop_round_trip(tmp_path):
    res = msm.drop(make_body(), 0.05, surface="steel", record_contacts=True, duration=0.15)
    assert res.impacts, "the body should hit the plane within 0.15 s"
    p = replay.save_rrd(res, tmp_path / "real.rrd")
    t = table(p, "world/bodies/apple")
    assert t.num_rows == res.n_frames
    pos = np.array([r[0] for r in col(t, "Transform3D:translation")])
    np.testing.assert_allclose(pos, res.position, **F32)
    fn = np.array([v[0] for v in col(table(p, "plots/normal_force/apple"), "Scalars:scalars")])
    np.testing.assert_array_equal(fn, res.normal_force)
    lengths = [len(r) for r in col(table(p, "world/contacts/apple/points"), "Points3D:positions")]
    np.testing.assert_array_equal(lengths, np.diff(res.contact_offsets))
    assert max(lengths) >= 1


# ---------------------------------------------------------------- CLI
def test_cli_missing_and_wrong_file(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "nope.rrd")]) == 2
    assert "no such recording" in capsys.readouterr().err
    (tmp_path / "x.rrd").write_text("not a recording")
    assert main(["replay", str(tmp_path / "x.rrd")]) == 2
    assert "not a Rerun recording" in capsys.readouterr().err


def test_cli_without_display_prints_how_to_serve(rrd, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["replay", str(rrd), "--web-port", "9191", "--grpc-port", "9977"]) == 0
    out = capsys.readouterr().out
    assert "--serve-web --bind 127.0.0.1 --web-viewer-port 9191 --port 9977" in out
    assert viewer_url(9191, 9977) in out
    assert "http://127.0.0.1:9191/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9977%2Fproxy" in out


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_cli_serve_on_localhost(rrd):
    web, grpc = _free_port(), _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "msm", "replay", str(rrd), "--serve",
                             "--web-port", str(web), "--grpc-port", str(grpc)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline, page = time.time() + 60, None
        while time.time() < deadline and page is None:
            try:
                page = urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=2).read()
            except OSError:
                time.sleep(0.5)
        assert page is not None and b"<html" in page.lower()
        proc.send_signal(signal.SIGTERM)  # msm alone: it must stop the server it started
        assert proc.wait(timeout=20) == 0
        with pytest.raises(OSError):
            for _ in range(20):  # the port closes once the server has gone
                urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=1)
                time.sleep(0.5)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=20)
