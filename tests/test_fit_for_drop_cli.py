"""`msm fit --for-drop HEIGHT --tol TOL`: N chosen by the convergence of the drop results."""
import trimesh

from msm import MultiSphere
from msm.cli import main


def test_for_drop_on_a_sphere_stops_at_one_sphere(tmp_path, capsys):
    mesh = tmp_path / "ball.ply"
    trimesh.creation.icosphere(subdivisions=4, radius=0.035).export(mesh)
    out = tmp_path / "ball.json"
    rc = main(["fit", str(mesh), "--units", "m", "--for-drop", "0.1", "--tol", "0.02", "--n-max", "3",
               "-o", str(out)])
    text = capsys.readouterr().out
    assert rc == 0
    assert "N = 1 converged" in text         # one sphere is the exact model of a ball
    body = MultiSphere.load(out)
    assert body.n == 1 and abs(body.radii[0] - 0.035) < 0.035 * 0.01


def test_for_drop_needs_a_tolerance(tmp_path, capsys):
    mesh = tmp_path / "ball.ply"
    trimesh.creation.icosphere(subdivisions=2, radius=0.035).export(mesh)
    rc = main(["fit", str(mesh), "--units", "m", "--for-drop", "0.1", "--n", "3", "-o", str(tmp_path / "b.json")])
    assert rc == 2 and "--for-drop needs --tol" in capsys.readouterr().err
