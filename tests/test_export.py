"""Exports to LIGGGHTS, YADE and DEM-Engine parse back to the same spheres and mass properties."""
from __future__ import annotations

import numpy as np
import pytest

from msm import export as ex
from msm.body import MultiSphere


@pytest.fixture
def model():
    return MultiSphere([[0, 0, 0], [0.02, 0.001, 0], [-0.015, 0, 0.003]], [0.02, 0.012, 0.01],
                       density=801.0, name="pear")


@pytest.mark.parametrize("fmt", ex.FORMATS)
def test_roundtrip(model, fmt, tmp_path):
    path = ex.export(model, fmt, tmp_path / f"m{ex._EXT[fmt]}")
    assert not list(tmp_path.glob("*.tmp"))
    c, r, info = ex.READERS[fmt](path)
    np.testing.assert_allclose(c, model.centers, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(r, model.radii, rtol=1e-8)
    assert info["mass"] == pytest.approx(model.mass, rel=1e-8)
    np.testing.assert_allclose(info["inertia_principal"], model.inertia_principal, rtol=1e-8)


def test_formats_are_plain(model, tmp_path):
    lig = ex.export(model, "liggghts", tmp_path / "a.multisphere").read_text().splitlines()
    data = [ln for ln in lig if not ln.startswith("#")]
    assert len(data) == 3 and all(len(ln.split()) == 4 for ln in data)
    assert any("particletemplate/multisphere" in ln and "nspheres 3" in ln for ln in lig)
    csv = ex.export(model, "demengine", tmp_path / "a.csv").read_text().splitlines()
    assert csv[0] == "x,y,z,r" and len(csv) == 4
    assert (tmp_path / "a.massprops.csv").read_text().startswith("mass,Ixx,Iyy,Izz")


def test_json_roundtrip(model, tmp_path):
    p = model.save(tmp_path / "m.json")
    assert MultiSphere.load(p) == model


def test_bad_inputs(model, tmp_path):
    with pytest.raises(ValueError, match="unknown export format"):
        ex.export(model, "pfc", tmp_path / "x")
    with pytest.raises(FileNotFoundError):
        ex.read_yade(tmp_path / "missing.txt")
    (tmp_path / "bad.txt").write_text("# nothing\n")
    with pytest.raises(ValueError, match="no spheres"):
        ex.read_yade(tmp_path / "bad.txt")
    (tmp_path / "bad2.txt").write_text("0 0 0 1\n1 2\n")
    with pytest.raises(ValueError, match="4 numbers"):
        ex.read_yade(tmp_path / "bad2.txt")
