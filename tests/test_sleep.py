"""Sleeping bodies and adaptive recording in scenes (issue 14: "no more than a scene needs").

Against the same scene run awake (``sleep=False``, bit-identical to the engine without
sleeping: tests/test_engine_reference.py) and against the uniform recording of the same run.
"""
import numpy as np
import pytest

import msm
from msm.dem.motion import Table
from msm.dem.scene import Scene

BALL = msm.MultiSphere([[0.0, 0.0, 0.0]], [0.03], density=800.0, name="ball")
R = 0.03


def stack():
    """Four balls on the floor of a square box of planes, touching its walls and each other, one
    ball resting on them: a small pile."""
    sc = Scene(name="stack")
    sc.add_plane((0, 0, 0), (0, 0, 1), material="wood")
    for n in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        sc.add_plane((-2 * R * n[0], -2 * R * n[1], 0), (n[0], n[1], 0), material="wood")
    for x, y in ((-1, -1), (1, -1), (-1, 1), (1, 1)):
        sc.add_body(BALL, (x * R, y * R, R), material="apple")
    sc.add_body(BALL, (0.0, 0.0, R + np.sqrt(2) * R + 1e-3), material="apple")
    return sc


@pytest.fixture(scope="module")
def piles():
    out = {}
    for sleep in (False, True):
        sc = stack()
        out[sleep] = (sc, sc.run(0.4, sleep=sleep, threads=1))
    return out


def test_resting_pile_sleeps_frozen_and_agrees(piles):
    (_, off), (_, on) = piles[False], piles[True]
    assert off.params["asleep_end"] == 0 and not off.params["sleep"]
    assert on.params["asleep_end"] == 5  # every ball of the resting pile sleeps
    # a sleeper is frozen: where its kinetic energy is zero its position does not change
    for b in range(5):
        still = 1 + np.flatnonzero(on.kinetic_energy[1:, b] == 0.0)  # (frame 0: at rest before the fall)
        assert len(still) > 10
        assert np.all(on.position[still, b] == on.position[still[0], b])
    # the same rest as awake: positions within 20 um, potential energy within 1e-5 of the fall's
    dx = np.linalg.norm(on.position[-1] - off.position[-1], axis=1)
    assert dx.max() < 2e-5
    m = BALL.mass * 9.81
    fall = m * 1e-3  # the top ball's drop to its rest, J
    assert abs(m * (on.position[-1, :, 2].sum() - off.position[-1, :, 2].sum())) < 1e-2 * fall
    # the energy is accounted for: what sleeping took (tiny) is booked as dissipated
    e_on = on.kinetic_energy[-1] + on.potential_energy[-1] + on.elastic_energy[-1] + on.dissipated_energy[-1]
    e_off = off.kinetic_energy[-1] + off.potential_energy[-1] + off.elastic_energy[-1] + off.dissipated_energy[-1]
    assert np.allclose(e_on.sum(), e_off.sum(), rtol=0, atol=1e-2 * fall)


def test_dropped_body_wakes_the_pile(piles):
    res = {}
    for sleep in (False, True):
        sc, _ = piles[sleep]
        before = sc.body_positions().copy()
        sc.drop_body(BALL, 0.03, xy=(0.004, 0.0), material="apple")
        res[sleep] = (before, sc.run(0.7, sleep=sleep, threads=1))
    before, on = res[True]
    _, off = res[False]
    # the pile slept on (the old bodies keep sleeping after drop_body) until the new ball hit it
    assert np.all(on.kinetic_energy[1:5, :5] == 0.0)
    # and the top ball woke: it moved
    top = 4
    assert np.any(on.kinetic_energy[:, top] > 0)
    assert np.linalg.norm(on.position[-1, top] - before[top]) > 1e-5
    # the dropped ball rests on the pile (not through it) where it rests awake
    assert on.position[-1, 5, 2] > before[top, 2]
    assert np.linalg.norm(on.position[-1] - off.position[-1], axis=1).max() < 5e-4
    assert on.params["asleep_end"] == 6  # and the pile goes back to sleep


def test_moving_surface_wakes_and_forbids_sleep():
    # the plane holds still until 0.3 s, then slides 2 cm along x in 0.1 s
    slide = Table([0.0, 0.3, 0.4], positions=[[0, 0, 0], [0, 0, 0], [0.02, 0, 0]])
    res = {}
    for sleep in (False, True):
        sc = Scene()
        sc.add_plane((0, 0, 0), (0, 0, 1), material="wood", motion=slide)
        sc.add_body(BALL, (0.0, 0.0, R), material="apple")
        res[sleep] = sc.run(0.45, sleep=sleep, threads=1, record_every=1e-3)
    on, off = res[True], res[False]
    t = on.time
    assert np.any(on.kinetic_energy[(t > 0.1) & (t < 0.3), 0] == 0.0)  # asleep on the still plane
    moving = (t > 0.305) & (t < 0.4)
    assert np.all(on.kinetic_energy[moving, 0] > 0.0)  # awake while the plane moves under it
    assert on.position[-1, 0, 0] > 1e-3  # carried along by friction, as awake
    assert abs(on.position[-1, 0, 0] - off.position[-1, 0, 0]) < 2e-4


def test_sleep_arguments_are_checked():
    sc = Scene()
    sc.add_plane()
    sc.add_body(BALL, (0, 0, 0.1))
    with pytest.raises(ValueError, match="sleep_speed"):
        sc.run(0.01, sleep=True, sleep_speed=0.0)
    with pytest.raises(ValueError, match="record_every_free"):
        sc.run(0.01, record_every_free=-1.0)


def drop_scene():
    sc = Scene()
    sc.add_plane((0, 0, 0), (0, 0, 1), material="wood")
    sc.add_body(BALL, (0.0, 0.0, R + 0.02), material="apple", velocity=(0.0, 0.0, -0.5))
    return sc


def test_adaptive_recording_dense_at_impacts_sparse_elsewhere():
    ct = drop_scene().run(1e-4, threads=1).params["contact_time_hertz"]
    every = ct / 25
    uni = drop_scene().run(0.4, threads=1, record_every=every, record_every_free=every)
    ada = drop_scene().run(0.4, threads=1, record_every=every)
    assert ada.params["record_every_free"] == pytest.approx(1e-3, rel=0.05)
    # every uniform frame of a contact in motion is in the adaptive recording, unchanged
    fast = (uni.normal_force[:, 0] > 0) & (uni.kinetic_energy[:, 0] > 1e-5 * BALL.mass * 9.81 * R)
    assert fast.sum() > 3 * 25  # a few bounces, each at 25 frames per contact time
    idx = np.searchsorted(ada.time, uni.time[fast])
    assert np.array_equal(ada.time[idx], uni.time[fast])
    assert np.array_equal(ada.position[idx], uni.position[fast])
    assert np.array_equal(ada.normal_force[idx], uni.normal_force[fast])
    # the run is mostly flight and rest: far fewer frames, the end state kept
    n_free = 0.4 / ada.params["record_every_free"]
    assert ada.n_frames < 0.3 * uni.n_frames
    assert ada.n_frames <= np.sum(uni.normal_force[:, 0] > 0) + n_free + 2
    assert ada.time[-1] == pytest.approx(0.4, abs=uni.params["dt"])
    assert np.array_equal(ada.position[-1], uni.position[-1]) or ada.time[-1] > uni.time[-1]
    # the same physics: the impacts are the same
    assert [i.peak_normal_force for i in ada.impacts[0]] == [i.peak_normal_force for i in uni.impacts[0]]


@pytest.mark.slow
def test_sleep_same_on_two_threads():
    trs = [stack().run(0.3, sleep=True, threads=n) for n in (1, 2)]
    assert np.array_equal(trs[0].position, trs[1].position)
    assert trs[0].params["asleep_end"] == trs[1].params["asleep_end"]


def test_a_force_change_or_sleep_off_wakes_the_sleepers():
    sc = Scene()
    sc.add_plane((0, 0, 0), (0, 0, 1), material="wood")
    sc.add_body(BALL, (0.0, 0.0, R), material="apple")
    assert sc.run(0.2, sleep=True, threads=1).params["asleep_end"] == 1
    assert sc.run(0.02, sleep=True, threads=1).kinetic_energy[1:, 0].max() == 0.0  # sleeps on
    sc.gravity = np.array([2.0, 0.0, -9.81])  # the floor tilts under it, as it were
    tr = sc.run(0.05, sleep=True, threads=1)
    assert np.all(tr.kinetic_energy[1:, 0] > 0) and tr.position[-1, 0, 0] > 1e-4  # it woke and rolls
    sc.gravity = np.array([0.0, 0.0, -9.81])
    sc.run(0.2, sleep=True, threads=1)
    tr = sc.run(0.02, sleep=False, threads=1)
    assert tr.params["asleep_end"] == 0 and sc._state["asleep"].sum() == 0


def test_sleeping_pile_does_not_depend_on_the_skin():
    """The lists' skin changes only the cost (Scene.run docstring), with sleeping bodies too: a
    pair kept at a rebuild keeps its slots, so a body beside a moving one does not fall asleep
    at the first step after a rebuild (it did: the result depended on when the lists were
    rebuilt).  Fixed skins of 7.5 and 2 mm and the adaptive default, bit for bit."""
    from msm.dem.containers import OpenBox
    from msm.dem.scene import fill_bin

    apple = msm.MultiSphere([[0, 0, 0], [0, 0, 0.012], [0, 0, -0.012], [0.012, 0, 0], [-0.012, 0, 0]],
                            [0.035, 0.03, 0.03, 0.03, 0.03], density=801.0, name="apple")
    out = {}
    for skin in (7.5e-3, 2e-3, None):
        sc = fill_bin(apple, 30, OpenBox((0.3, 0.3, 0.3), material="wood"), seed=1, material="apple",
                      fill_height=0.35)
        tr = sc.run(1.1, sleep=True, record_every=0.01, skin=skin, threads=1)
        out[skin] = (sc._state["pos"].copy(), sc._state["quat"].copy(), sc._state["n_builds"],
                     tr.params["asleep_end"])
    ref = out[7.5e-3]
    assert ref[3] > 0  # bodies slept
    for skin in (2e-3, None):
        assert np.array_equal(out[skin][0], ref[0]) and np.array_equal(out[skin][1], ref[1]), skin
        assert out[skin][3] == ref[3]
    assert out[2e-3][2] > ref[2]  # (the small skin rebuilt more often)
