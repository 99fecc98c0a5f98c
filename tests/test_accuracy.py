"""Accuracy as an input (issue 14): ``accuracy=`` meets its tolerance on cases the map never saw,
at a cost near the cheapest configuration that meets it; errors and the fallback are never silent.

The acceptance cases differ from the map's (``benchmarks/build_accuracy_map.py``) in shape (a
1.35 prolate and a 1.16 oblate spheroid, a dimpled apple, a 5 cm sphere, fits by other N), height
(8 to 45 cm, the map has 5 and 50), surface (wood and rubber_pad; the map has steel and foam_pad),
material (rubber_adrub beside apple), restitution (the pair's own or 0.35 to 0.85; the map has
0.3, 0.6, 0.9) and orientation seeds.  Each case's truth is its own converged run (s = S_REF, for a
shape the 20-sphere optimize fit, corrected); its candidates are every measured step of the grid
(and, for a shape, every sphere count and method), run and compared with the truth.  Cost is the
machine-independent count of sub-sphere steps (integration steps x sub-spheres over the same
simulated time).  The chooser confirms the map's choice by step doubling on the case's own first
impact (``msm.accuracy.probe_first_impact``); the chosen run's cost excludes that probe, as the
issue's wording does, and the printout gives the probe's cost beside it.
"""
import math
import warnings

import numpy as np
import pytest

import msm
from msm import accuracy as A
from msm.accuracy import probe

TOLS = (0.005, 0.01, 0.02, 0.05)
LAWS = ("hertz_tsuji", "hertz_tsuji", "hertz_calibrated", "hertz", "linear")
SURFACES = ("wood", "rubber_pad", "steel")


@pytest.fixture(scope="module")
def lab():
    """Test shapes and their fits, made once (fitting is the slow part)."""
    from msm.fitting import fit, shapes

    meshes = {"prolate1.35": shapes.spheroid(0.02, 0.0148, 0.0148),
              "oblate1.16": shapes.spheroid(0.016, 0.0185, 0.0185),
              "dimpled": shapes.dimpled_apple(0.03)}
    fits = {}

    def get(name, method, n):
        if (name, method, n) not in fits:
            fits[name, method, n] = fit(meshes[name], n=n, method=method, density=801.0)[0]
        return fits[name, method, n]

    return meshes, get


def _case(i):
    rng = np.random.default_rng(1000 + i)
    c = {"seed": 100 + i, "height": float(rng.uniform(0.08, 0.45)), "surface": SURFACES[rng.integers(3)],
         "contact": LAWS[rng.integers(len(LAWS))], "tol": float(TOLS[rng.integers(len(TOLS))]),
         "material": "rubber_adrub" if rng.random() < 0.2 else "apple",
         "restitution": float(rng.uniform(0.35, 0.85)) if rng.random() < 0.4 else None,
         "shape": ("prolate1.35", "oblate1.16", "dimpled")[rng.integers(3)]}
    u = rng.random()
    c["kind"] = "shape" if u < 0.25 else "sphere" if u < 0.4 else "raw" if u < 0.55 else "fit"
    c["n"], c["method"] = int(rng.choice([2, 4, 7, 10])), ("greedy", "optimize")[rng.integers(2)]
    if rng.random() < 0.25:  # a mapping: restitution too
        c["tol"] = {"peak_force": c["tol"], "restitution": float(TOLS[rng.integers(2, len(TOLS))])}
    if c["kind"] == "shape":
        c["contact"], c["material"] = "hertz_tsuji", "apple"  # the shape rows are hertz_tsuji on apple
    return c


def _errors(m, ref, tol):
    return {o: A.rel_err(m[o], ref[o]) for o in tol} if not m["failed"] else None


def _meets(err, tol):
    return err is not None and all(err[o] <= tol[o] for o in tol)


def run_case(c, lab):
    """(chosen error met?, chosen cost / cheapest meeting candidate's cost, details)."""
    meshes, get = lab
    tol = A.parse_accuracy(c["tol"])
    v = math.sqrt(2 * A.G * c["height"])
    kw = dict(surface=c["surface"], material=c["material"], contact=c["contact"], restitution=c["restitution"],
              orientation="random", seed=c["seed"])
    if c["kind"] == "sphere":
        target = msm.MultiSphere.sphere(0.025, density=msm.materials.get(c["material"]).density)
    elif c["kind"] == "fit":
        target = get(c["shape"], c["method"], c["n"])
    elif c["kind"] == "raw":  # the spheres alone, no shape behind them: the raw multi-sphere contact
        b = get(c["shape"], c["method"], c["n"])
        target = msm.MultiSphere(b.centers, b.radii, density=801.0, name="raw spheres")
    else:
        target = meshes[c["shape"]]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a fallback is counted below
        ch = A.choose(target, 0.0, accuracy=tol, velocity=v, **kw)
    if c["kind"] == "shape":
        ref_body = get(c["shape"], "optimize", A.N_REF)
        bodies = [(m, n, get(c["shape"], m, n)) for m in A.METHODS for n in A.N_GRID]
    else:
        ref_body = target
        bodies = [(None, target.n, target)]
    ref = A.first_impact(ref_body, v, s=A.S_REF, **kw)
    assert not ref["failed"], ref["failure"]
    dur = ref["duration"]
    chosen = A.first_impact(ch.body, v, dt=ch.model_choice["dt"], duration=dur, **kw)
    ok = _meets(_errors(chosen, ref, tol), tol)
    cheapest = math.inf
    for _, _, body in bodies:  # per body, the coarsest step that meets it (and holds at every finer step)
        runs = [A.first_impact(body, v, s=s, duration=dur, **kw) for s in A.S_GRID]
        meets = [_meets(_errors(m, ref, tol), tol) and m["dt_fraction"] <= 1.0 for m in runs]
        for k in range(len(runs)):
            if all(meets[k:]):
                cheapest = min(cheapest, runs[k]["sphere_steps"])
                break
    ratio = chosen["sphere_steps"] / cheapest if math.isfinite(cheapest) else math.inf
    if not ch.in_map:
        ratio = math.nan  # the converged fallback: its cost is not a choice from the map
    return ok, ratio, {"case": c, "chosen_err": _errors(chosen, ref, tol), "choice": ch.model_choice,
                       "estimate": ch.error_estimate, "chosen_steps": chosen["sphere_steps"]}


def _acceptance(indices, lab):
    indices = list(indices)
    n_cases = len(indices)
    results = [run_case(_case(i), lab) for i in indices]
    met = [r[0] for r in results]
    ratios = np.array([r[1] for r in results])
    frac = float(np.mean(met))
    fallback = int(np.sum(np.isnan(ratios)))
    ratios = ratios[~np.isnan(ratios)]
    print(f"\naccuracy acceptance: {n_cases} cases, {frac:.1%} within tolerance, {fallback} outside the map "
          f"(converged fallback); cost / cheapest meeting: median {np.median(ratios):.2f}, max {ratios.max():.2f}, "
          f"over 1.5: {int(np.sum(ratios > 1.5))} of {len(ratios)}")
    probes = [d["choice"].get("probe") or {} for _, _, d in results]
    by_probe = sum(d["choice"].get("basis") == "probe" for _, _, d in results)
    rel = [pb["sphere_steps"] / d["chosen_steps"] for pb, (_, _, d) in zip(probes, results) if pb.get("sphere_steps")]
    print(f"  step chosen by the probe in {by_probe} of {n_cases} cases (else the map's); the probe (not in the cost "
          f"above): median {np.median(rel):.3g}x the chosen first impact's sub-sphere steps (max {max(rel):.3g}x), "
          f"{sum(pb.get('cpu_s', 0.0) for pb in probes):.2f} CPU-s in all, fitting the candidate shapes "
          f"{sum(pb.get('fit_cpu_s', 0.0) for pb in probes):.2f} CPU-s")
    for ok, ratio, d in results:
        if not ok or ratio > 1.5 or math.isnan(ratio):
            print("  ", "MISS" if not ok else "FALLBACK" if math.isnan(ratio) else "COST", f"{ratio:.2f}", d)
    return frac, ratios, results, fallback


@pytest.fixture(scope="module")
def forty(lab):
    return _acceptance(range(40), lab)


@pytest.mark.slow
def test_accuracy_meets_tolerance_on_40_unseen_cases(forty):
    """The issue's acceptance: within the tolerance in >= 95% of 40 seeded unseen cases (measured:
    40 of 40; 39 with the map alone), and at a cost near the cheapest candidate that meets it
    (median measured 1.00; 1.13 with the map alone)."""
    frac, ratios, results, fallback = forty
    assert frac >= 0.95
    assert fallback <= 4
    assert np.median(ratios) <= 1.5


@pytest.mark.slow
def test_accuracy_costs_at_most_1_5x_the_cheapest_meeting_candidate_in_every_case(forty):
    """The issue's cost bound, per case: at most 1.5x the cheapest candidate measured to meet the
    tolerance for that very case (with the map alone 11 of 40 were over, at most 4.7x; with the probe
    measured: none, at most 1.23x, median 1.00)."""
    frac, ratios, results, fallback = forty
    assert np.all(ratios <= 1.5)


def test_accuracy_meets_tolerance_on_8_unseen_cases(lab):
    """The fast version: 8 of the seeded cases (7 bodies, 1 shape), all within the tolerance."""
    body_cases = [i for i in range(40) if _case(i)["kind"] != "shape"][:7]
    shape_case = next(i for i in range(40) if _case(i)["kind"] == "shape" and _case(i)["shape"] != "dimpled")
    frac, ratios, results, fallback = _acceptance(body_cases + [shape_case], lab)
    assert frac == 1.0
    assert fallback == 0
    assert np.median(ratios) <= 1.5


@pytest.mark.parametrize("order", [1.0, 1.5, 2.0])
def test_step_doubling_extrapolates_a_power_law_exactly(order):
    """Q(s) = Q* + C s^-p at s, s/2, s/4: the measured order is p and the extrapolation Q* (analytic)."""
    q_star, c, s = 3.0, 0.7, 64.0
    q = [q_star + c * x ** -order for x in (s, s / 2, s / 4)]
    ref, p, u = probe._richardson(*q)
    assert p == pytest.approx(order, rel=1e-9)
    assert ref == pytest.approx(q_star, rel=1e-12)
    assert u >= abs(q[0] / ref - 1)  # the uncertainty is at least the finest level's own error


def test_probe_confirms_the_step_on_the_case_and_says_what_it_cost():
    """The probe's estimate at its chosen step bounds the error against a converged run of the case
    (s = S_REF); ``probe=False`` keeps the map's choice; a spinning start is not probed."""
    body = msm.MultiSphere.sphere(0.03, density=801.0)
    kw = dict(surface="wood", contact="hertz_tsuji", orientation="random", seed=3, velocity=1.8)
    tol = {"peak_force": 0.01, "restitution": 0.03}
    ch = A.choose(body, 0.0, accuracy=tol, **kw)
    mc, est = ch.model_choice, ch.error_estimate
    assert mc["basis"] == "probe" and est["basis"].startswith("step doubling on this case's first impact")
    pb = mc["probe"]
    assert pb["sphere_steps"] > 0 and pb["cpu_s"] > 0 and pb["runs"] >= len(pb["levels"]) > 0
    assert mc["steps_per_contact"] in {s for _, s, met in pb["levels"] if met}
    v = 1.8
    fkw = {k: v_ for k, v_ in kw.items() if k != "velocity"}
    truth = A.first_impact(body, v, s=A.S_REF, **fkw)
    run = A.first_impact(body, v, dt=mc["dt"], duration=truth["duration"], **fkw)
    for o in tol:
        assert A.rel_err(run[o], truth[o]) <= est[o] <= tol[o]
    plain = A.choose(body, 0.0, accuracy=tol, probe=False, **kw)
    assert plain.model_choice["basis"] == "map" and "probe" not in plain.model_choice
    assert "accuracy_map.csv rows" in plain.error_estimate["basis"]
    assert plain.model_choice["steps_per_contact"] == pytest.approx(mc["map_steps_per_contact"])
    spun = A.choose(body, 0.0, accuracy=tol, angular_velocity=[0.0, 20.0, 0.0], **kw)
    assert spun.model_choice["basis"] == "map" and "angular_velocity" in spun.model_choice["probe"]["note"]


# ----------------------------------------------------------------------------- inputs and fallbacks
BAD = [0, 0.0, -0.01, 1, 1.5, float("nan"), float("inf"), True, "0.02", {"peak_force": 0.02, "bogus": 0.1}, {}]


@pytest.mark.parametrize("bad", BAD)
def test_bad_accuracy_is_refused_by_the_api(bad):
    body = msm.MultiSphere.sphere(0.035, density=801.0)
    with pytest.raises(ValueError, match="accuracy"):
        msm.drop(body, 0.1, accuracy=bad)


def test_bad_accuracy_names_the_known_outputs():
    with pytest.raises(ValueError, match="unknown output.*'bogus'.*peak_force"):
        A.parse_accuracy({"bogus": 0.1})
    with pytest.raises(ValueError, match="between 0 and 1"):
        A.parse_accuracy({"restitution": float("nan")})


def test_dt_and_accuracy_together_are_refused():
    body = msm.MultiSphere.sphere(0.035, density=801.0)
    with pytest.raises(ValueError, match="dt or accuracy"):
        msm.drop(body, 0.1, accuracy=0.02, dt=1e-5)


@pytest.mark.parametrize("text, msg", [("0", "between 0 and 1"), ("nan", "between 0 and 1"),
                                       ("1", "between 0 and 1"), ("abc", "relative error"),
                                       ("bogus=0.1", "unknown output"), ("peak_force=x", "NAME=NUMBER")])
def test_bad_accuracy_is_refused_by_the_cli(text, msg, capsys, tmp_path):
    from msm.cli import main

    assert main(["drop", "--sphere", "0.07", "--accuracy", text]) == 2
    assert msg in capsys.readouterr().err
    assert main(["sweep", "--heights", "0.1", "--accuracy", text, "-o", str(tmp_path / "out"), "--dry-run"]) == 2
    assert msg in capsys.readouterr().err


@pytest.mark.parametrize("kw, why", [({"contact": "thornton"}, "not in the map"),
                                     ({"height": 20.0}, "strain"),
                                     ({"restitution": 0.1}, "restitution 0.1"),
                                     ({"accuracy": 1e-5}, "no measured time step")])
def test_outside_the_map_warns_and_runs_the_converged_choice(kw, why):
    body = msm.MultiSphere.sphere(0.035, density=801.0)
    kw = {"height": 0.1, "accuracy": 0.02, "duration": 0.05, **kw}
    with pytest.warns(RuntimeWarning, match="cannot promise"):
        r = msm.drop(body, kw.pop("height"), **kw)
    mc = r.model_choice
    assert mc["in_map"] is False and why in mc["outside_map"]
    assert mc["steps_per_contact"] >= A.S_CONVERGED * (1 - 1e-9)  # the finest step (or finer, at the stable limit)
    assert all(v is None for k, v in r.error_estimate.items() if k != "basis")
    assert "outside" in r.summary() and any("accuracy: outside" in w for w in r.warnings)


# ----------------------------------------------------------------------------- results carry their estimate
def test_user_configured_drop_carries_an_estimate_that_bounds_its_error(tmp_path):
    """No accuracy=: the estimate from the map for the automatic step, checked against a converged run."""
    body = msm.MultiSphere.sphere(0.03, density=801.0)
    r = msm.drop(body, 0.0, velocity=1.7, surface="wood", duration=0.03, orientation="random", seed=5)
    est = r.error_estimate
    assert r.model_choice["chosen_by"] == "user" and r.model_choice["in_map"]
    assert est["peak_force"] is not None and "accuracy_map.csv rows" in est["basis"]
    fine = msm.drop(body, 0.0, velocity=1.7, surface="wood", duration=0.03, orientation="random", seed=5,
                    dt=r.params["dt_critical"] / 400)
    err = abs(r.first.peak_normal_force / fine.first.peak_normal_force - 1)
    assert err <= est["peak_force"]
    text = r.summary()
    assert "error estimate: peak_force" in text and "chosen by user" in text
    back = msm.DropResult.from_json(r.to_json(tmp_path / "r.json"))
    assert back.model_choice["dt"] == r.model_choice["dt"] and back.model_choice["chosen_by"] == "user"
    assert back.error_estimate["peak_force"] == est["peak_force"] and back.error_estimate["basis"] == est["basis"]


def test_accuracy_drop_reports_choice_and_meets_it():
    body = msm.MultiSphere.sphere(0.03, density=801.0)
    r = msm.drop(body, 0.0, velocity=2.0, surface="rubber_pad",
                 accuracy={"peak_force": 0.01, "restitution": 0.03}, duration=0.04)
    mc, est = r.model_choice, r.error_estimate
    assert mc["chosen_by"] == "accuracy" and mc["in_map"] and mc["accuracy"] == {"peak_force": 0.01,
                                                                              "restitution": 0.03}
    assert est["peak_force"] <= 0.01 and est["restitution"] <= 0.03
    auto = msm.drop(body, 0.0, velocity=2.0, surface="rubber_pad", duration=0.04)
    assert mc["dt"] > auto.params["dt"]  # cheaper than the automatic step
    fine = msm.drop(body, 0.0, velocity=2.0, surface="rubber_pad", duration=0.04, dt=auto.params["dt"] / 10)
    assert abs(r.first.peak_normal_force / fine.first.peak_normal_force - 1) <= 0.01
    assert abs(r.first.restitution / fine.first.restitution - 1) <= 0.03


def test_scene_run_accuracy_picks_the_step_and_the_trajectory_says_so(tmp_path):
    import json

    def scene():
        s = msm.Scene()
        s.add_body(msm.MultiSphere.sphere(0.03, density=801.0), [0, 0, 0.031], velocity=[0, 0, -1.5])
        s.add_plane(material="wood")
        return s

    t = scene().run(0.01, accuracy=0.02)
    assert t.model_choice["chosen_by"] == "accuracy" and t.error_estimate["peak_force"] <= 0.02
    fine = scene().run(0.01, dt=t.model_choice["dt"] / 20)
    peak, ref = t.impacts[0][0].peak_normal_force, fine.impacts[0][0].peak_normal_force
    assert abs(peak / ref - 1) <= 0.02
    assert fine.model_choice["chosen_by"] == "user" and fine.error_estimate["peak_force"] is not None
    assert "error estimate" in t.summary()
    d = json.loads(t.to_json(tmp_path / "t.json").read_text())
    assert d["model_choice"]["dt"] == t.model_choice["dt"]
    with pytest.raises(ValueError, match="dt or accuracy"):
        scene().run(0.01, dt=1e-5, accuracy=0.02)
    with pytest.raises(ValueError, match="accuracy"):
        scene().run(0.01, accuracy=2)


def test_sweep_case_and_cli_with_accuracy(tmp_path, capsys):
    from msm import sweep
    from msm.cli import main

    row = sweep.run_case({"body": "sphere:0.06", "height": 0.1, "accuracy": "peak_force=0.02,restitution=0.05",
                          "duration": 0.2})
    assert row["model_in_map"] and row["error_estimate_peak_force"] <= 0.02
    assert row["error_estimate_restitution"] <= 0.05
    out = tmp_path / "r.json"
    assert main(["drop", "--sphere", "0.06", "--height", "0.1", "--duration", "0.2", "--accuracy", "0.02",
                 "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "chosen by accuracy" in text and "error estimate: peak_force" in text
    import json

    d = json.loads(out.read_text())
    assert d["model_choice"]["accuracy"] == {"peak_force": 0.02} and d["error_estimate"]["peak_force"] <= 0.02


def test_the_shipped_map_is_measured_and_reproducible():
    """One row of the shipped map, measured again: the same error (the map is data, not numbers typed in)."""
    amap = A.read_map()
    assert len(amap.dt_rows) > 1000 and len(amap.shape_rows) > 300
    row = next(r for r in amap.dt_rows if r["body"] == "sphere7cm" and r["law"] == "hertz_tsuji"
               and r["e"] == 0.6 and r["s"] == 8 and r["height"] == 0.5 and r["surface"] == "steel")
    body = msm.MultiSphere.sphere(0.035, density=801.0, name="sphere 7 cm")
    v = math.sqrt(2 * A.G * 0.5)
    kw = dict(surface="steel", material="apple", contact="hertz_tsuji", restitution=0.6, orientation=[0, 30, 0])
    ref = A.first_impact(body, v, s=A.S_REF, **kw)
    m = A.first_impact(body, v, s=8, **kw)
    assert A.rel_err(m["peak_force"], ref["peak_force"]) == pytest.approx(row["peak_force_err"], rel=1e-3)


def test_cli_drop_of_a_mesh_chooses_the_fit(capsys):
    from pathlib import Path

    from msm.cli import main

    mesh = str(Path(msm.__file__).parent / "samples" / "meshes" / "ycb_013_apple.ply")
    assert main(["drop", mesh, "--height", "0.2"]) == 2  # a mesh needs --accuracy (or msm fit first)
    assert "give --accuracy" in capsys.readouterr().err
    assert main(["drop", mesh, "--height", "0.2", "--duration", "0.25", "--accuracy", "0.05"]) == 0
    out = capsys.readouterr().out
    assert "fitting greedy" in out and "chosen by accuracy" in out and "error estimate: peak_force" in out


def _typed(rows):
    return [[(k, type(v), "nan" if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()] for r in rows]


def test_map_parse_is_the_field_by_field_one(tmp_path):
    """The column-wise parse of the map (msm drop's start-up) gives the field-by-field values
    (None, bool, int, float or text per field), on the shipped map and on odd fields."""
    from msm.accuracy import map as M

    path = M.map_path()
    import csv

    with open(path, newline="") as fh:
        rows = csv.reader(fh)
        head = next(rows)
        slow = [dict(zip(head, map(M._conv, r))) for r in rows]
    assert _typed(M.read_rows(path)) == _typed(slow)
    odd = tmp_path / "odd.csv"
    odd.write_text("a,b,c,d\n1,-2, 3,x\n-0,2.5,nan,\n007,1e3,-4,True\n")
    got = M.read_rows(odd)
    assert _typed(got) == _typed([{"a": 1, "b": -2, "c": 3.0, "d": "x"}, {"a": 0, "b": 2.5, "c": float("nan"), "d": None},
                                  {"a": 7, "b": 1000.0, "c": -4, "d": True}])


def test_map_rows_are_kept_and_follow_the_csv(tmp_path, monkeypatch):
    """The parsed rows are kept beside the CSV (Python's bytecode rule) and read back the same;
    a changed CSV is parsed again."""
    import shutil
    import sys

    from msm.accuracy import map as M

    monkeypatch.setattr(sys, "dont_write_bytecode", False)
    monkeypatch.setattr(sys, "pycache_prefix", None)
    csv_path = tmp_path / "accuracy_map.csv"
    shutil.copy(M.map_path(), csv_path)
    first = M.cached_rows(csv_path)
    cache = M._cache_path(csv_path)
    assert __import__("os").path.isfile(cache)
    calls = []
    monkeypatch.setattr(M, "read_rows", lambda p: calls.append(p) or [])
    assert _typed(M.cached_rows(csv_path)) == _typed(first) and not calls
    csv_path.write_text(csv_path.read_text().replace("hertz_tsuji", "hertz_tsujj", 1))
    assert M.cached_rows(csv_path) == [] and calls
