"""The cost-accuracy map (issue 14): its cost measure, its rows and its readable CSV."""
import math
import time

import numpy as np
import pytest

import msm
from msm.studies import costmap
from msm.studies.charts import cost_map_charts, write_csv


def test_measure_cpu_accumulates_above_the_timer_noise():
    calls = []

    def burn():  # about 2 ms of CPU
        calls.append(1)
        t0 = time.process_time()
        while time.process_time() - t0 < 0.002:
            pass
        return len(calls)

    per_call, last = costmap.measure_cpu(burn, min_cpu_s=0.05, repeats=3)
    assert len(calls) >= 3 * 20 and last == len(calls)      # repeated until 0.05 s, three batches
    assert per_call == pytest.approx(0.002, rel=0.3)
    with pytest.raises(ValueError, match="min_cpu_s"):
        costmap.measure_cpu(burn, min_cpu_s=0)


@pytest.fixture(scope="module")
def small_map():
    return costmap.cost_map(True, ns=(1, 8), methods=("axial",), n_ref=8, base_n=8, fractions=(0.2, 1.0, 4.0),
                            records=("step", 1e-3), laws=("hertz_tsuji", "hertz"), min_cpu_s=0.02)


def test_cost_map_rows(small_map):
    rows = small_map
    ok = [r for r in rows if not r["failed"]]
    by = {r["label"]: r for r in rows}
    for r in ok:
        # the machine-independent cost: steps of dt over the 20 ms run, times the sub-spheres
        assert r["sphere_steps"] == math.ceil(0.02 / r["dt_s"] - 1e-9) * r["n"]
        assert r["cpu_s"] > 0 and r["error"] == max(r[f"{k}_err"] for k in costmap.OUTPUTS)
    # the curvature correction: a single corrected sphere has the true shape's contact (the
    # reference's), the uncorrected 8-sphere chain the multi-sphere artefact (over-damped when
    # several sub-spheres touch: its contact-point restitution is off by about 5%, ten times the
    # corrected chain's error)
    assert by["axial N=1 corr"]["error"] < 0.01
    assert by["axial N=8 corr"]["error"] < 0.01
    assert by["axial N=8"]["error"] > 0.03 and by["axial N=8"]["error"] > 10 * by["axial N=8 corr"]["error"]
    # time step: the error falls as dt does (second-order integrator); far beyond the
    # stable limit the checks stop the run, and the row says so
    assert by["dt 0.2x limit"]["peak_N_err"] < by["dt 1x limit"]["peak_N_err"]
    assert by["dt 4x limit"]["failed"] and by["dt 4x limit"]["failure"]
    # recording: the curve sampled every 1 ms (the contact lasts about 1.6 ms) misses its peak,
    # sampled every step it does not; the impact table's peak is exact either way
    fine, coarse = by["record every step"], by["record 1000 us"]
    assert fine["recorded_peak_N_err"] == pytest.approx(fine["peak_N_err"], abs=1e-3)
    assert coarse["recorded_peak_N_err"] > 10 * fine["recorded_peak_N_err"]
    assert coarse["peak_N_err"] == pytest.approx(fine["peak_N_err"], abs=1e-9)
    # the elastic law does not damp: it rebounds faster than the damped reference
    assert by["hertz"]["restitution"] > by["hertz_tsuji"]["restitution"] * 1.3
    # skipping far sub-spheres is exact
    assert by["skip_far off"]["error"] == pytest.approx(by["skip_far on"]["error"], abs=1e-9)


def test_cost_map_csv_reads_back_and_charts(small_map, tmp_path):
    path = write_csv(small_map, tmp_path / "map.csv")
    back = costmap.read_map(path)
    assert len(back) == len(small_map)
    for a, b in zip(small_map, back):
        for k in ("knob", "method", "n", "corrected", "contact", "dt_s", "record_every_s", "skip_far", "cpu_s",
                  "sphere_steps", "failed"):
            assert b[k] == (pytest.approx(a[k]) if isinstance(a[k], float) else a[k])
    front = costmap.pareto_rows(back)
    assert front and all(not r["failed"] for r in front)
    # no point of the map is both cheaper and more accurate than a Pareto point (the reference run,
    # error 0 by definition, is not a point of the map: its CPU time is a noisy measurement that a
    # loaded machine can put below a Pareto point's)
    for p in front:
        assert not any(r["cpu_s"] < p["cpu_s"] and r["error"] < p["error"]
                       for r in back if not r["failed"] and r["knob"] != "reference")
    files = cost_map_charts(back, tmp_path)
    assert {f.name for f in files} >= {"map_combined.png", "map_spheres.png", "map_dt.png"}
    lines = costmap.pareto_table(back)
    assert lines[0].startswith("combined")


def test_cost_map_rejects_unknown_options():
    with pytest.raises(ValueError, match="unknown cost_map option"):
        costmap.cost_map(True, nss=(1, 2))
