"""The vibration benchmark of issue 13: a box of apples on a vibration table.

The shipped YCB apple scan fitted with 20 sub-spheres (``msm.fit(..., n=20)``; the model is
cached as JSON in ``$MSM_BENCH_CACHE`` or the temp folder), ``K`` copies inserted at random
into an open box whose floor grows with ``K`` (0.5 m x 0.5 m per 100 apples: the same
depth of fruit, about 2.5 layers, at every size; five inward planes), settled with the
box still (``fill_bin`` + ``Scene.settle``), then the box vibrated by a vertical sine
(10 Hz, 1.0 g peak) for ``--seconds`` of simulated time, recorded every 0.1 s.

The time step: the scene's automatic one at a stated impact speed (``Scene.run(impact_speed=)``,
default ``--impact-speed 1.0`` m/s: 6.4x the table's peak speed of 0.156 m/s; the fastest
contact approach a run meets is printed beside it, and the run warns if it is exceeded).  The
scene's own estimate for a settled pile is the free fall of its top apple to the floor plus the
table's speed (2.5 m/s, twice that between apples), which no apple of a gently shaken pile
reaches; ``--impact-speed 0`` runs with it.

Prints, per size: CPU seconds (process time) and wall seconds of the vibration, the time step
and its basis, sub-sphere steps per CPU-second (bodies x sub-spheres x steps / CPU-s, as
benchmarks/bench_scene.py), the Verlet pairs per sub-sphere, neighbour builds, contact events,
peak memory (``ru_maxrss``) and the recording's bytes; then the per-apple cost ratio across
sizes (linearity), the 10 s figure of 100 apples against the target, the accuracy of the step
(the outputs at the step against half of it) and, on the middle size, what the features cost
(the automatic step, contact events off, two threads, other skins).

Linearity: with ``--repeats N`` each size is vibrated N times from copies of its settled box and
the per-apple cost ratio is printed per repeat and from the medians.  ``--tiled`` adds a control:
the settled middle box tiled 2 x 2 in a box twice as wide (four copies of the same piles side by
side: about the same work per apple, a little less, as the seams have no wall), whose per-apple
cost against the box itself is what the size of the arrays alone costs.  Measured (README): the
step kernel is ~87-90% of the CPU at every size and its cost per apple-step steps up from 100 to
400 apples, then stays flat (tiles of 900 and 1600 apples cost what 400 do).  The cause, simulated
by callgrind (tools/callgrind_vibration.py; no hardware counters here): the tiles run 0.90x the
instructions per apple of the 100-apple box and 4x its misses of the 1 MB per-core L2 per apple
(a step's data, ~0.8 MB at 100 apples and ~3 MB at 400, evicts a body's rows between its pass 1
and its pass 3).  The 400-apple box also keeps more kinetic energy per apple after the same
settling, lists 9% more pairs per sphere and rebuilds its list 2x as often per step; the bodies'
order (a Morton sort) makes no difference.

Target (issue 13): 10 s of vibration of 100 apples in under 60 CPU-s, cost linear in apples.

Run: python benchmarks/bench_vibration.py [--quick] [--seconds S] [--apples 25 100 400]
     [--settle S] [--impact-speed V] [--accuracy-seconds S] [--no-ab] [--contact hertz_tsuji]
     [--repeats N] [--tiled]
"""
import argparse
import copy
import dataclasses
import math
import os
import resource
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

import msm
from msm.dem.containers import OpenBox
from msm.dem.motion import Sine
from msm.dem.scene import fill_bin
from msm.studies.vibration import settle_then_vibrate

FREQ, PEAK_G = 10.0, 1.0
TARGET_CPU = 60.0


def apple20():
    cache = Path(os.environ.get("MSM_BENCH_CACHE", tempfile.gettempdir())) / "msm_bench_apple20.json"
    if cache.exists():
        return msm.MultiSphere.load(cache)
    from msm.demo import samples_dir

    model, _ = msm.fit(samples_dir() / "meshes" / "ycb_013_apple.ply", n=20)
    model.save(cache)
    return model


def recording_bytes(tr):
    n = 0
    for v in vars(tr).values():
        if isinstance(v, np.ndarray):
            n += v.nbytes
    return n


def maxrss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def load():
    return "load {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


def vibrating_box(apple, k, settle, contact, skin=None):
    side = 0.5 * math.sqrt(k / 100.0)
    box = OpenBox((side, side, 0.3), material="wood")
    sc = fill_bin(apple, k, box, seed=1, material="apple", fill_height=0.55, walls="planes", contact=contact)
    c0, w0 = time.process_time(), time.perf_counter()
    tr = sc.settle(max_time=settle, record_every=settle, skin=skin)
    settle_cpu, settle_wall = time.process_time() - c0, time.perf_counter() - w0
    ke = float(np.sum(tr.kinetic_energy[-1]))
    settle_then_vibrate(sc, box, Sine(FREQ, peak_acceleration=PEAK_G, phase=-2 * math.pi * FREQ * sc.time))
    return sc, (sc.time, settle_cpu, settle_wall, ke)


def tiled(sc0, k, n=2):
    """The settled ``k``-apple box ``sc0`` (vibrating, from :func:`vibrating_box`) tiled ``n`` x ``n``
    in a box ``n`` times as wide: the same piles side by side, the same table motion."""
    from msm.dem.scene import Scene

    side = 0.5 * math.sqrt(k / 100.0)
    sc = Scene(gravity=sc0.gravity, contact=sc0.contact, name=f"{n}x{n} tiles")
    sc.time = sc0.time
    sc.add_surface(OpenBox((n * side, n * side, 0.3), material="wood"), walls="planes",
                   motion=Sine(FREQ, peak_acceleration=PEAK_G, phase=-2 * math.pi * FREQ * sc0.time))
    for ix in range(n):
        for iy in range(n):
            off = np.array([(ix - (n - 1) / 2) * side, (iy - (n - 1) / 2) * side, 0.0])
            for inst in sc0.instances:
                sc.instances.append(dataclasses.replace(inst, position=inst.position + off))
    return sc


def vibrate(sc, seconds, **kw):
    c0, w0 = time.process_time(), time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        tr = sc.run(seconds, record_every=min(0.1, seconds / 2), **kw)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    for w in caught:
        print(f"  (warning: {w.message})")
    return tr, cpu, wall


def basis_text(tr):
    b = tr.params["impact_speed_basis"]
    if b["source"] == "free fall":
        return (f"automatic, impact speed {b['surface']:.2f} m/s ({b['body_speed']:.2f} fastest apple + free fall "
                f"{b['drop_height'] * 100:.1f} cm + table {b['surface_speed']:.3f}; x2 between apples)")
    return f"impact_speed={b['surface']:g} m/s stated"


def outputs(tr):
    """The vibration's outputs compared across time steps: per-apple means and event figures."""
    from msm.damage import damage_record

    ev = tr.contact_events.rows
    body = ev["partner_kind"] == "body"
    out = {"events": float(len(ev)),
           "mean peak force apple-apple (N)": float(np.mean(ev["peak_normal_force"][body])),
           "mean peak force apple-box (N)": float(np.mean(ev["peak_normal_force"][~body])),
           "99th pct peak force (N)": float(np.percentile(ev["peak_normal_force"], 99)),
           "absorbed energy per apple (mJ)": 1e3 * float(np.mean(damage_record(tr, "energy").rows["absorbed_energy"]))}
    for model in ("energy", "threshold"):
        out[f"bruise per apple, {model} (mm^3)"] = 1e9 * float(np.nanmean(
            damage_record(tr, model).rows["total_bruise_volume"]))
    out["final kinetic energy (mJ)"] = 1e3 * float(np.sum(tr.kinetic_energy[-1]))
    return out


def accuracy(sc0, seconds, impact_speed, skin):
    """The outputs at the step of ``impact_speed`` and at the automatic step, each against a run
    at half that step, from copies of the same settled, vibrating box."""
    print(f"accuracy: {len(sc0.instances)} apples, {seconds:g} s of vibration from the same settled state; "
          f"relative difference of each output against the run at half the step ({load()})")
    rows = {}
    cases = [("automatic", None)] + ([(f"impact_speed={impact_speed:g}", impact_speed)] if impact_speed else [])
    for label, v in cases:
        tr, cpu, _ = vibrate(copy.deepcopy(sc0), seconds, impact_speed=v, skin=skin)
        dt = tr.params["dt"]
        half, cpu2, _ = vibrate(copy.deepcopy(sc0), seconds, dt=0.5 * dt, skin=skin)
        rows[label] = (dt, outputs(tr), outputs(half), cpu, cpu2)
    names = list(next(iter(rows.values()))[1])
    head = "".join(f" | {lab} dt {r[0] * 1e6:.1f} us: value, vs dt/2" for lab, r in rows.items())
    print(f"  {'output':38s}{head}")
    for n in names:
        line = f"  {n:38s}"
        for lab, (dt, a, b, _, _) in rows.items():
            rel = (a[n] - b[n]) / abs(b[n]) if b[n] else float("nan")
            line += f" | {a[n]:12.4g} {rel:+8.2%}"
        print(line)
    for lab, (dt, a, b, cpu, cpu2) in rows.items():
        print(f"  {lab}: {cpu:.1f} CPU-s at dt {dt * 1e6:.1f} us, {cpu2:.1f} CPU-s at dt/2")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="1 s simulated, 25 and 100 apples")
    ap.add_argument("--seconds", type=float, default=None, help="simulated seconds of vibration (default 10)")
    ap.add_argument("--apples", type=int, nargs="+", default=None, help="box sizes (default 25 100 400)")
    ap.add_argument("--settle", type=float, default=0.8, help="most simulated seconds to settle (default 0.8)")
    ap.add_argument("--contact", default="hertz_tsuji", help="contact law (default hertz_tsuji)")
    ap.add_argument("--skin", type=float, default=None,
                    help="Verlet skin, m (default the scene's: a quarter of the smallest sub-sphere radius)")
    ap.add_argument("--impact-speed", type=float, default=1.0,
                    help="the impact speed the step resolves, m/s (default 1.0; 0: the scene's free-fall estimate)")
    ap.add_argument("--accuracy-seconds", type=float, default=0.5,
                    help="simulated seconds of the accuracy check on the middle size (default 0.5; 0: skip)")
    ap.add_argument("--no-ab", action="store_true", help="skip the automatic-step, events-off, thread and skin runs")
    ap.add_argument("--repeats", type=int, default=1,
                    help="vibrate each size this many times from copies of its settled box (default 1)")
    ap.add_argument("--tiled", action="store_true",
                    help="also the middle box tiled 2 x 2: the same work per apple (the cost of size alone)")
    a = ap.parse_args()
    seconds = a.seconds if a.seconds is not None else (1.0 if a.quick else 10.0)
    sizes = a.apples or ([25, 100] if a.quick else [25, 100, 400])
    v_imp = a.impact_speed if a.impact_speed > 0 else None
    print(f"{load()}; {os.cpu_count()} CPUs")
    apple = apple20()
    print(f"apple: {apple.n} sub-spheres, radii {apple.radii.min() * 1e3:.1f}-{apple.radii.max() * 1e3:.1f} mm, "
          f"{apple.mass * 1e3:.0f} g; table {FREQ:g} Hz, {PEAK_G:g} g peak "
          f"({PEAK_G * 9.81 / (2 * math.pi * FREQ):.3f} m/s peak speed); {seconds:g} s simulated; contact {a.contact}")
    # compile / load the numba cache on a small box first
    sc, _ = vibrating_box(apple, 4, 0.01, a.contact, a.skin)
    vibrate(sc, 0.01, skin=a.skin, impact_speed=v_imp)
    if not a.no_ab:
        vibrate(sc, 0.01, threads=2, skin=a.skin, impact_speed=v_imp)
    res, boxes, reps = {}, {}, {}
    for k in sizes:
        sc, (t_set, s_cpu, s_wall, ke) = vibrating_box(apple, k, a.settle, a.contact, a.skin)
        boxes[k] = copy.deepcopy(sc)
        reps[k] = []
        for r in range(max(1, a.repeats) - 1):  # the repeats first, from copies; the reported run last
            _, cpu_r, _ = vibrate(copy.deepcopy(boxes[k]), seconds, skin=a.skin, impact_speed=v_imp)
            reps[k].append(cpu_r)
        tr, cpu, wall = vibrate(sc, seconds, skin=a.skin, impact_speed=v_imp)
        reps[k].append(cpu)
        if len(reps[k]) > 1:
            print(f"  {k} apples: CPU-s of the {len(reps[k])} repeats {', '.join(f'{c:.2f}' for c in reps[k])} "
                  f"({load()}); the median below", flush=True)
            cpu = float(np.median(reps[k]))
        dt = tr.params["dt"]
        steps = int(round(seconds / dt))
        S = k * apple.n
        sps = S * steps / cpu
        pairs = sc._state["pairs"].shape[0]
        seen = tr.params["impact_speed_seen"]
        res[k] = cpu
        print(f"{k:4d} apples ({S} sub-spheres): settle {t_set:.2f} s simulated in {s_cpu:.1f} CPU-s "
              f"({s_wall:.1f} wall-s, kinetic energy left {ke * 1e3:.2f} mJ); vibration {seconds:g} s = {steps} "
              f"steps of {dt * 1e6:.1f} us [{basis_text(tr)}; fastest approach met: {seen['surface']:.2f} m/s "
              f"apple-box, {seen['pair']:.2f} m/s apple-apple]: {cpu:.1f} CPU-s, {wall:.1f} wall-s ({load()}), "
              f"{sps / 1e6:.2f} M sub-sphere steps/CPU-s, {cpu / seconds:.2f} CPU-s per simulated s; Verlet pairs "
              f"{pairs} ({pairs / S:.1f} per sub-sphere), {tr.params['neighbour_builds']} neighbour builds, "
              f"{len(tr.contact_events.rows)} contact events; peak RSS {maxrss_mb():.0f} MB, recording "
              f"{recording_bytes(tr) / 1e6:.2f} MB ({tr.n_frames} frames)", flush=True)
    ks = sorted(res)
    for lo, hi in zip(ks, ks[1:]):
        each = (f"; per repeat {', '.join(f'{h / l * lo / hi:.2f}' for l, h in zip(reps[lo], reps[hi]))}"
                if len(reps[lo]) > 1 else "")
        print(f"{hi}/{lo} apples: {res[hi] / res[lo]:.2f}x the CPU for {hi / lo:.0f}x the apples "
              f"(per-apple cost ratio {res[hi] / res[lo] * lo / hi:.2f}{each}; 1 = linear)")
    if a.tiled:
        k = 100 if 100 in res else ks[len(ks) // 2]
        cpus = []
        for r in range(max(1, a.repeats)):
            sc4 = tiled(boxes[k], k)
            _, cpu4, _ = vibrate(sc4, seconds, skin=a.skin, impact_speed=v_imp)
            cpus.append(cpu4)
        c4 = float(np.median(cpus))
        print(f"tiled control: the settled {k}-apple box 2 x 2 ({4 * k} apples, the same piles side by side): "
              f"{c4:.2f} CPU-s (median of {len(cpus)}: {', '.join(f'{c:.2f}' for c in cpus)}; {load()}), "
              f"per-apple cost ratio {c4 / res[k] / 4:.2f} against the {k}-apple box: the cost of size alone",
              flush=True)
    if 100 in res:
        per10 = res[100] / seconds * 10.0
        how = "measured" if seconds >= 10.0 else f"scaled from {seconds:g} s"
        print(f"100 apples, 10 s of vibration: {per10:.0f} CPU-s ({how}) against the target "
              f"{TARGET_CPU:.0f} CPU-s: {'met' if per10 <= TARGET_CPU else f'missed by {per10 / TARGET_CPU:.1f}x'}")
    k = 100 if 100 in res else ks[len(ks) // 2]
    if a.accuracy_seconds > 0:
        accuracy(boxes[k], a.accuracy_seconds, v_imp, a.skin)
    if not a.no_ab:
        short = min(seconds, 0.2)
        rmax = float(apple.radii.max())
        print(f"what the features cost: {k} apples, {short:g} s from the settled box ({load()})")
        for label, kw in (("as above", {}), ("automatic step", {"impact_speed": None}),
                          ("contact events off", {"contact_events": False}), ("2 threads", {"threads": 2}),
                          (f"skin {0.5 * rmax * 1e3:.1f} mm (the old default)", {"skin": 0.5 * rmax}),
                          ("skin 8 mm", {"skin": 0.008}), ("skin 2 mm", {"skin": 0.002})):
            kw.setdefault("skin", a.skin)
            kw.setdefault("impact_speed", v_imp)
            sc = copy.deepcopy(boxes[k])
            span = min(short, 0.05) if "threads" in kw else short  # (two threads on a shared 2-core machine spin)
            tr, cpu, wall = vibrate(sc, span, **kw)
            S = k * apple.n
            print(f"  {label}: {span:g} s, dt {tr.params['dt'] * 1e6:.1f} us, {cpu:.2f} CPU-s, {wall:.2f} wall-s, "
                  f"{S * span / tr.params['dt'] / cpu / 1e6:.2f} M sub-sphere steps/CPU-s, "
                  f"{cpu / span:.2f} CPU-s per simulated s, {sc._state['pairs'].shape[0] / S:.1f} Verlet pairs "
                  f"per sub-sphere, {tr.params['neighbour_builds']} neighbour builds", flush=True)


if __name__ == "__main__":
    main()
