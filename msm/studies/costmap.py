"""The cost-accuracy map (issue 14): error against cost for every knob that trades them.

One case, one converged reference, one knob varied at a time from a base model:

* **case** -- the prolate spheroid 45 x 30 x 30 mm (apple material, 801 kg/m^3)
  tilted 30 degrees about y, hitting steel at sqrt(2 g 0.2 m) (a 20 cm drop,
  the fall itself exact), gravity on, ``duration`` 20 ms: the first impact
  and the rebound flight;
* **reference** -- the largest-N ``optimize`` fit with the curvature
  correction (the true spheroid's Hertz contact, Johnson 1985 section 4.2),
  ``hertz_tsuji``, dt = 0.02 x the stable limit, recorded every step;
* **outputs** -- first-impact peak force, contact time, restitution and
  absorbed energy (from the impact table, exact at every step), and the peak
  of the *recorded* force curve (what a reader of the trajectory sees: it is
  where the recording density shows).  Error = |value / reference - 1|;
  ``error`` is the worst of the five;
* **knobs** -- ``spheres`` (N and fitting method, uncorrected and corrected:
  the curvature correction is the ``corrected`` column), ``dt`` (fraction of
  the stable limit, with the correction), ``law`` (``contact``; the reference
  law is ``hertz_tsuji``), ``record`` (``record_every``), ``skip_far``;
* **cost** -- CPU seconds of one ``msm.drop`` (``time.process_time``: each
  run repeated until at least ``min_cpu_s`` of CPU has accumulated, then
  divided; the median of ``repeats`` such batches) and the machine-independent
  ``sphere_steps`` = integration steps x sub-spheres (nominal: the sub-spheres
  that ``skip_far`` leaves out while the body is clear of the plane are
  counted too, so that knob shows in CPU seconds only).

A run the checks stop (``SimulationError``: blow-up, energy growth) is a row
with ``failed`` true and the message in ``failure``; its cost is the planned step count and
the CPU of the attempt.  Every row carries every knob's value, so the CSV
(:func:`msm.studies.charts.write_csv`) can be read back with
:func:`read_map` and queried.
"""
from __future__ import annotations

import math
import statistics
import time
import warnings

import numpy as np

__all__ = ["cost_map", "measure_cpu", "read_map", "pareto_rows", "OUTPUTS", "KNOBS", "QUICK", "FULL",
           "knob_label"]

G = 9.81
A, B = 0.0225, 0.015
OUTPUTS = ("peak_N", "contact_time_s", "restitution", "absorbed_J", "recorded_peak_N")
KNOBS = ("spheres", "dt", "law", "record", "skip_far")
BASE = {"method": "optimize", "n": 13, "corrected": True, "contact": "hertz_tsuji", "dt_fraction": None,
        "record_every_s": None, "skip_far": True}
QUICK = {"ns": (1, 3, 8, 20), "methods": ("axial", "optimize"), "n_ref": 20, "base_n": 8,
         "fractions": (0.05, 0.2, 0.5, 1.0, 1.6, 4.0), "records": ("step", 2e-5, 1e-4, 5e-4),
         "laws": ("hertz_tsuji", "hertz_calibrated", "hertz", "linear"), "repeats": 1, "min_cpu_s": 0.2}
FULL = {"ns": (1, 2, 3, 5, 8, 13, 20, 32, 50), "methods": ("axial", "greedy", "optimize"), "n_ref": 50,
        "base_n": 13, "fractions": (0.02, 0.05, 0.1, 0.2, 0.35, 0.5, 0.7, 1.0, 1.3, 1.6, 2.0, 3.0, 4.0),
        "records": ("step", 5e-6, 2e-5, 6.3e-5, 2e-4, 5e-4, 1e-3),
        "laws": ("hertz_tsuji", "hertz_calibrated", "hertz", "linear"), "repeats": 3, "min_cpu_s": 0.2}


def measure_cpu(fn, *, min_cpu_s=0.2, repeats=3):
    """CPU seconds of one call of ``fn()``, well above the timer's noise.

    Each batch calls ``fn`` until at least ``min_cpu_s`` of process time
    (``time.process_time``) has accumulated and divides by the number of
    calls; the median of ``repeats`` batches is returned, with the last
    call's value.  An exception in ``fn`` propagates (after one call).
    """
    if not (min_cpu_s > 0 and repeats >= 1):
        raise ValueError(f"min_cpu_s must be > 0 and repeats >= 1, got {min_cpu_s!r}, {repeats!r}")
    per_call, value = [], None
    for _ in range(int(repeats)):
        n, t0 = 0, time.process_time()
        while True:
            value = fn()
            n += 1
            spent = time.process_time() - t0
            if spent >= min_cpu_s:
                break
        per_call.append(spent / n)
    return statistics.median(per_call), value


def knob_label(row):
    """A short name of the model a row ran: 'optimize N=8 corr', 'dt 0.5x', 'linear', ..."""
    k = row["knob"]
    if k == "reference":
        return "reference"
    if k == "spheres":
        return f"{row['method']} N={row['n']}{' corr' if row['corrected'] else ''}"
    if k == "dt":
        return f"dt {row['dt_fraction']:g}x limit"
    if k == "law":
        return row["contact"]
    if k == "record":
        return "record every step" if row["record_label"] == "step" else f"record {row['record_every_s'] * 1e6:g} us"
    return f"skip_far {'on' if row['skip_far'] else 'off'}"


def _case(body, *, contact, dt_fraction, record, skip_far, curvature, height, duration):
    from ..dem.drop import drop, prepare_drop

    v = math.sqrt(2 * G * height)
    kw = dict(velocity=v, orientation=[0.0, 30.0, 0.0], surface="steel", material="apple", contact=contact,
              curvature=curvature)
    lim = prepare_drop(body, 0.0, **kw)["limits"]
    dt = lim.automatic if dt_fraction is None else dt_fraction * lim.critical
    rec = dt if record == "step" else record

    def run():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # coarse steps are the point here
            return drop(body, 0.0, dt=dt, duration=duration, record_every=rec, skip_far=skip_far,
                        allow_unstable_dt=True, **kw)

    return run, dt, lim


def _outputs(r):
    i = r.first
    return {"peak_N": i.peak_normal_force, "contact_time_s": i.contact_time, "restitution": i.restitution,
            "absorbed_J": i.absorbed_energy, "recorded_peak_N": float(np.max(r.normal_force))}


def cost_map(quick=True, *, height=0.20, duration=0.02, progress=None, **overrides):
    """Rows of the cost-accuracy map (see the module docstring); ``overrides`` replace
    entries of :data:`QUICK` / :data:`FULL` (``ns``, ``methods``, ``fractions``, ...)."""
    from ..dem.curvature import ContactCurvature
    from ..dem.drop import SimulationError
    from ..fitting import fit, shapes

    cfg = dict(QUICK if quick else FULL)
    unknown = set(overrides) - set(cfg)
    if unknown:
        raise ValueError(f"unknown cost_map option(s) {', '.join(sorted(unknown))}; known: {', '.join(cfg)}")
    cfg.update(overrides)
    mesh = shapes.spheroid(A, B, B)
    curv = ContactCurvature.from_ellipsoid(A, B, B)
    bodies = {}

    def body_of(method, n):
        if (method, n) not in bodies:
            t0 = time.process_time()
            bodies[method, n] = (fit(mesh, n=n, method=method, density=801.0)[0], time.process_time() - t0)
        return bodies[method, n]

    def one(knob, method, n, corrected, contact="hertz_tsuji", dt_fraction=None, record=None,
            skip_far=True, reps=None):
        body, fit_s = body_of(method, n)
        run, dt, lim = _case(body, contact=contact, dt_fraction=dt_fraction, record=record, skip_far=skip_far,
                             curvature=curv if corrected else False, height=height, duration=duration)
        steps = int(math.ceil(duration / dt - 1e-9))
        row = {"knob": knob, "method": method, "n": int(body.n), "corrected": bool(corrected), "contact": contact,
               "dt_fraction": dt / lim.critical, "dt_s": dt, "dt_critical_s": lim.critical,
               "automatic_dt": dt_fraction is None,
               "record_label": "default" if record is None else ("step" if record == "step" else "time"),
               "record_every_s": (lim.contact_time / 25.0 if record is None else dt if record == "step" else record),
               "skip_far": bool(skip_far), "fit_cpu_s": fit_s, "steps": steps,
               "sphere_steps": steps * int(body.n)}
        t0 = time.process_time()
        try:
            cpu, r = measure_cpu(run, min_cpu_s=cfg["min_cpu_s"], repeats=reps or cfg["repeats"])
            if r.first is None:
                raise SimulationError("no impact recorded")
        except (SimulationError, ValueError) as exc:
            row.update(failed=True, failure=str(exc).split(";")[0], cpu_s=time.process_time() - t0)
            return row
        row.update(failed=False, cpu_s=cpu, **_outputs(r))
        if progress:
            progress(f"map {knob:8s} {knob_label(row):28s} {cpu * 1e3:8.2f} ms CPU")
        return row

    ns = tuple(sorted(set(int(n) for n in cfg["ns"])))
    body_of(cfg["methods"][0], ns[0])  # compile and warm once, outside any measurement
    ref = one("reference", "optimize", cfg["n_ref"], True, dt_fraction=0.02, record="step", reps=1)
    if ref["failed"]:
        raise RuntimeError(f"the cost map's reference run failed: {ref['failure']}")
    rows = [ref]
    for method in cfg["methods"]:
        for n in ns:
            for corr in (False, True):
                try:
                    rows.append(one("spheres", method, n, corr))
                except Exception as exc:  # a method that cannot make n spheres: say so, go on
                    rows.append({"knob": "spheres", "method": method, "n": n, "corrected": corr, "failed": True,
                                 "failure": str(exc).split("\n")[0]})
    bn = cfg["base_n"]
    for f in cfg["fractions"]:
        rows.append(one("dt", "optimize", bn, True, dt_fraction=f))
    for law in cfg["laws"]:
        rows.append(one("law", "optimize", bn, True, contact=law))
    for rec in cfg["records"]:
        rows.append(one("record", "optimize", bn, True, record=rec))
    for sk in (True, False):
        rows.append(one("skip_far", "optimize", bn, True, skip_far=sk))
    for r in rows:
        r["label"] = knob_label(r)
        if r.get("failed"):
            continue
        for k in OUTPUTS:
            r[f"{k}_err"] = abs(r[k] / ref[k] - 1.0) if ref[k] else abs(r[k])
        r["error"] = max(r[f"{k}_err"] for k in OUTPUTS)
    for knob in KNOBS:
        mark_pareto([r for r in rows if r["knob"] == knob], "pareto")
    mark_pareto([r for r in rows if r["knob"] != "reference"], "pareto_all")
    return rows


def mark_pareto(rows, key, cost="cpu_s", err="error"):
    """Set ``row[key]`` True on the rows that no other (non-failed) row beats in both cost and error."""
    from . import pareto_front

    ok = [r for r in rows if not r.get("failed")]
    front = set(pareto_front([(r[cost], r[err]) for r in ok]))
    for i, r in enumerate(ok):
        r[key] = i in front
    for r in rows:
        if r.get("failed"):
            r[key] = False


def pareto_rows(rows, knob=None, cost="cpu_s"):
    """The Pareto rows (of ``knob``, or of the whole map), cheapest first."""
    key = "pareto" if knob else "pareto_all"
    sub = [r for r in rows if (knob is None or r["knob"] == knob) and _truthy(r.get(key))]
    return sorted(sub, key=lambda r: float(r[cost]))


def _truthy(v):
    return v is True or (isinstance(v, str) and v == "True")


def read_map(path):
    """The map's CSV back as rows of Python values (numbers, booleans, None for empty)."""
    from ..accuracy.map import read_rows

    return read_rows(path)


def pareto_table(rows):
    """Lines: per knob, the Pareto points (label, error, CPU ms, sub-sphere steps), cheapest first."""
    lines = []
    for knob in (None,) + KNOBS:
        front = pareto_rows(rows, knob)
        lines.append(f"{'combined' if knob is None else knob}: {len(front)} Pareto point(s)")
        for r in front:
            lines.append(f"  {r['label']:28s} error {100 * r['error']:8.3f}%  peak {100 * r['peak_N_err']:7.3f}%  "
                         f"CPU {1e3 * r['cpu_s']:8.3f} ms  {r['sphere_steps']:>10,d} sphere-steps")
    return lines
