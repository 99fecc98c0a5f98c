"""Skipping the sub-spheres of a body clear of every surface (``skip_far``, the default) is exact:
a drop gives the same results, bit for bit, as with every sub-sphere tested every step
(``skip_far=False``, the slow reference), its frames, impacts and contact events alike.
"""
import math

import numpy as np
import pytest

import msm

CLUMP = msm.MultiSphere(np.c_[np.linspace(-0.045, 0.045, 10), np.zeros(10), np.zeros(10)], np.full(10, 0.03),
                        mass=0.2, name="clump10")
APPLE = msm.MultiSphere([[0, 0, 0], [0, 0, 0.012], [0.012, 0, 0]], [0.035, 0.03, 0.03], density=801.0,
                        name="apple3")


def _same_rows(a, b):
    """Two event tables alike field by field (NaN equal to NaN)."""
    assert len(a) == len(b)
    for k in a.dtype.names:
        if a[k].dtype.kind == "f":
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
        else:
            assert np.array_equal(a[k], b[k]), k


def _same_drop(a, b):
    for k in ("time", "position", "orientation", "velocity", "angular_velocity", "normal_force"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
    assert len(a.impacts) == len(b.impacts) > 0
    for i, j in zip(a.impacts, b.impacts):
        for k, x in vars(i).items():  # (NaN equal to NaN)
            y = getattr(j, k)
            if x is None or isinstance(x, str):
                assert x == y, k
            else:
                np.testing.assert_array_equal(np.asarray(x, float), np.asarray(y, float), err_msg=k)
    _same_rows(a.contact_events.rows, b.contact_events.rows)


@pytest.mark.parametrize("kw", [
    dict(surface="rigid", material="rubber_adrub", orientation=[0.0, 30.0, 0.0], dt=5e-6, duration=0.5,
         record_every=1e-3, rolling_friction=0.03),                      # the benchmark's drop
    dict(surface="steel", orientation=[10.0, 40.0, 5.0], angular_velocity=[3.0, -5.0, 2.0], duration=0.4,
         record_every=0.05),                                            # spinning, sparse frames
    dict(surface="foam_pad", velocity=[0.4, 0.0, -1.0], duration=None),  # until rest
])
def test_skipping_far_spheres_is_exact(kw):
    body = CLUMP if kw.get("material") == "rubber_adrub" else APPLE
    _same_drop(msm.drop(body, 0.2, skip_far=True, **kw), msm.drop(body, 0.2, skip_far=False, **kw))


def _lattice(far_planes):
    """Three clumps falling onto a tilted floor, apart (no pairs), with ``far_planes`` planes 10 m
    off that no sphere comes near: more than six planes turns the lean sphere test off."""
    from msm.dem.scene import Scene

    sc = Scene(name="lean")
    sc.add_plane((0, 0, 0), (0.0, 0.2, 1.0), material="rigid")
    for k in range(far_planes):
        axis = np.zeros(3)
        axis[k % 3] = 1.0 if k % 2 == 0 else -1.0
        sc.add_plane(tuple(-10.0 * (1 + k // 6) * axis), tuple(axis), material="wood")
    for i, x in enumerate((-0.3, 0.0, 0.3)):
        sc.add_body(CLUMP, (x, 0.0, 0.12 + 0.02 * i), orientation=[10.0 * i, 30.0, 0.0],
                    velocity=(0.0, 0.0, -1.0), material="rubber_adrub")
    return sc


def test_lean_sphere_test_is_exact():
    """Bodies without pairs, mesh or curvature table skip placing the sub-spheres that clear every
    plane (tested in the body frame, ``msm.dem.engine``, pass 3): the same bits as the full test,
    which runs with seven planes (the six far ones add nothing)."""
    lean = _lattice(0).run(0.15, dt=5e-6, record_every=1e-3, threads=1)
    full = _lattice(6).run(0.15, dt=5e-6, record_every=1e-3, threads=1)
    assert len(lean.impacts[0]) > 0 and lean.normal_force.max() > 10.0
    for k in ("time", "position", "orientation", "velocity", "normal_force", "dissipated_energy"):
        assert np.array_equal(getattr(lean, k), getattr(full, k)), k
    _same_rows(lean.contact_events.rows, full.contact_events.rows)


def _lone_body(curvature=None):
    """One clump thrown spinning into a corner (a floor and a wall): long free flights, bounces
    off either plane, a rest on the floor."""
    from msm.dem.scene import Scene

    sc = Scene(name="lone")
    sc.add_plane((0, 0, 0), (0.0, 0.0, 1.0), material="rigid")
    sc.add_plane((0.25, 0, 0), (-1.0, 0.0, 0.0), material="wood")
    sc.add_body(CLUMP, (0.0, 0.0, 0.5), orientation=[10.0, 30.0, 0.0], velocity=(1.2, 0.0, 0.8),
                angular_velocity=(3.0, -5.0, 2.0), material="rubber_adrub", curvature=curvature)
    return sc


def _capsule():
    """The clump's true shape, a capsule along x (for the curvature-corrected plane contacts)."""
    import trimesh

    cap = trimesh.creation.capsule(height=0.09, radius=0.03)
    cap.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    return cap


@pytest.mark.parametrize("kw", [dict(), dict(sleep=True), dict(curvature="capsule")])
def test_free_flight_runs_are_exact(kw):
    """A lone body's free flight is stepped in runs (``msm.dem.engine``, issue 17) that do the
    arithmetic of its steps one by one without the rest of the step; a run needs 8 steps before
    the next frame.  Recorded every 4 steps (no run can start: the slow reference) the body
    passes through the same states, bit for bit, at the frames of a run recorded every 1 ms, and
    its impacts and contact events are the same."""
    kw = dict(kw)
    curvature = _capsule() if kw.pop("curvature", None) else None
    run = dict(dt=5e-6, threads=1, **kw)
    a = _lone_body(curvature).run(0.7, record_every=1e-3, **run)
    b = _lone_body(curvature).run(0.7, record_every=2e-5, **run)
    at = np.flatnonzero(np.isin(b.time, a.time))
    assert len(at) == len(a.time) > 600
    for k in ("position", "orientation", "velocity", "normal_force", "dissipated_energy"):
        assert np.array_equal(getattr(a, k), getattr(b, k)[at]), k
    assert len(a.impacts[0]) == len(b.impacts[0]) >= 2
    for i, j in zip(a.impacts[0], b.impacts[0]):
        np.testing.assert_array_equal([i.t_start, i.t_end, i.peak_normal_force], [j.t_start, j.t_end,
                                                                                   j.peak_normal_force])
    _same_rows(a.contact_events.rows, b.contact_events.rows)


def _many():
    """Clumps thrown across a floor and a wall: two collide in the air (pairs, lists), the others
    fly alone, bounce and settle."""
    from msm.dem.scene import Scene

    sc = Scene(name="many")
    sc.add_plane((0, 0, 0), (0.0, 0.0, 1.0), material="rigid")
    sc.add_plane((0.6, 0, 0), (-1.0, 0.0, 0.0), material="wood")
    sc.add_body(CLUMP, (-0.2, 0.0, 0.4), orientation=[0.0, 20.0, 0.0], velocity=(1.5, 0.0, 0.5),
                angular_velocity=(0.0, 4.0, 1.0), material="rubber_adrub")
    sc.add_body(CLUMP, (0.2, 0.0, 0.4), orientation=[0.0, -20.0, 0.0], velocity=(-1.5, 0.0, 0.5),
                angular_velocity=(1.0, -4.0, 0.0), material="rubber_adrub")
    for i in range(4):
        sc.add_body(CLUMP, (-0.3 + 0.25 * i, 0.5, 0.2 + 0.1 * i), orientation=[10.0 * i, 30.0, 0.0],
                    velocity=(0.8, 0.3, 1.0), angular_velocity=(3.0, -5.0, 2.0 * i), material="rubber_adrub")
    return sc


@pytest.mark.parametrize("kw", [dict(), dict(sleep=True), dict(skin=0.002)])
def test_lazy_bodies_are_exact(kw):
    """In a scene, a body in free flight is lazy (``msm.dem.engine``, issue 17): skipped while its
    run lasts and brought up to date when the run ends, before a frame, at a list rebuild and at
    the end of a call; a run needs 8 steps before the next frame.  Recorded every 4 steps (no body
    is ever lazy: the slow reference) the bodies pass through the same states, bit for bit, at the
    frames of a run recorded every 1 ms, with the same impacts and contact events."""
    run = dict(dt=5e-6, threads=1, **kw)
    a = _many().run(0.6, record_every=1e-3, **run)
    b = _many().run(0.6, record_every=2e-5, **run)
    at = np.flatnonzero(np.isin(b.time, a.time))
    assert len(at) == len(a.time) > 500
    for k in ("position", "orientation", "velocity", "normal_force", "dissipated_energy"):
        assert np.array_equal(getattr(a, k), getattr(b, k)[at]), k
    assert sum(len(i) for i in a.impacts) == sum(len(i) for i in b.impacts) >= 8
    assert (a.contact_events.rows["partner_kind"] == "body").any()  # (clump-clump contacts happen)
    _same_rows(a.contact_events.rows, b.contact_events.rows)


def test_free_run_horizon_is_safe_and_useful():
    """The run's bound (``engine._free_run_steps``) on a sphere falling from rest onto z = 0: never
    more steps than the leapfrog takes to bring it within the lean margin of the plane
    (``z_j = z_0 - g dt^2 j^2 / 2``, exact from rest, checked here by stepping), nor more than it
    takes to move half the skin from its list build; and not much fewer (the bound doubles only
    gravity's term: 1/sqrt(2) of the exact count)."""
    from msm.dem import engine as E

    dt, g, z0, r = 1e-4, 9.81, 0.5, 0.03
    pos, vel, Lb = np.array([[0.0, 0.0, z0]]), np.zeros((1, 3)), np.zeros((1, 3))
    inertia, Rm = np.full((1, 3), 1e-5), np.eye(3)[None].copy()
    box_c, box_h = np.zeros((1, 3)), np.full((1, 3), r)
    pl_point, pl_normal = np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]])
    reach, sph_first, sph_off, sph_rad = np.array([r]), np.array([0, 1]), np.zeros((1, 3)), np.array([r])
    quat = np.array([[0.0, 0.0, 0.0, 1.0]])
    gravity = np.array([0.0, 0.0, -g])

    def horizon(lean, skin):
        return E._free_run_steps(0, 10 ** 6, dt, gravity, pos, vel, Lb, inertia, Rm, box_c, box_h, pl_point,
                                 pl_normal, lean, reach, sph_first, sph_off, sph_rad, skin, quat, pos.copy(),
                                 quat.copy())

    z, v, j = z0, 0.0, 0  # the leapfrog, step by step, until the sphere is within 1e-9 m of the plane
    while z - r > 1e-9:
        v -= 0.5 * dt * g
        z += dt * v
        v -= 0.5 * dt * g
        j += 1
    true_free = j - 1
    assert abs(true_free - math.sqrt(2.0 * (z0 - r) / (g * dt * dt))) < 2
    for lean in (True, False):
        k = horizon(lean, 0.0)
        assert true_free / math.sqrt(2.0) - 2 <= k <= true_free
    skin = 0.004
    true_list = math.sqrt(skin / (g * dt * dt))  # z0 - z_j = skin / 2
    k = horizon(True, skin)
    assert 0.5 * true_list <= k <= true_list
