"""``msm fit`` command line."""
from __future__ import annotations

import json

import pytest

from msm.body import MultiSphere
from msm.cli import main
from msm.fitting import shapes


def test_fit_cli_writes_model_report_and_exports(tmp_path, capsys):
    mesh = tmp_path / "pear.stl"
    shapes.spheroid(45.0, 30.0, 30.0, subdivisions=3).export(mesh)  # millimetres, inferred
    out = tmp_path / "pear.json"
    rc = main(["fit", str(mesh), "--n", "4", "-o", str(out), "--report", str(tmp_path / "r.json"),
               "--export", "yade", "--export", "demengine", "--density", "900"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "IoU" in text and "spheres" in text and "wrote" in text
    model = MultiSphere.load(out)
    assert model.n == 4 and model.metadata["fit"]["n"] == 4
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["iou"] > 0.9 and rep["density"] == pytest.approx(900.0)
    assert any("millimetres" in w for w in rep["warnings"])
    assert (tmp_path / "pear.yade.txt").is_file() and (tmp_path / "pear.csv").is_file()


def test_fit_cli_errors(tmp_path, capsys):
    assert main(["fit", str(tmp_path / "none.ply"), "--n", "3", "-o", str(tmp_path / "m.json")]) == 2
    assert "no such" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["fit", "x.ply", "--n", "3", "--tol", "0.1", "-o", "m.json"])
    empty = tmp_path / "frames"
    empty.mkdir()
    assert main(["fit", str(empty), "--n", "3", "-o", str(tmp_path / "m.json")]) == 2
