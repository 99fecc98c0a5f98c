"""The scene state's packed per-body arrays (msm.dem.scene_run.pack_bodies, issue 17): views of one
block with their own names and shapes, the kernels' C-contiguous wide views of the same memory, and
the same bits as separate arrays (runs that rebuild their lists, start in contact and keep their
pose across a change of skin)."""
import copy
from itertools import pairwise

import numpy as np
import pytest

import msm
from msm.dem import scene_run
from msm.dem.scene import Scene


def clump(n=3, r=0.02, step=0.012, mass=0.05):
    x = (np.arange(n) - (n - 1) / 2) * step
    return msm.MultiSphere(np.c_[x, 0.3 * x, np.zeros(n)], np.full(n, r), mass=mass, name="clump")


def _scene():
    """Three clumps falling onto a plane and onto each other, spinning, with friction."""
    sc = Scene(contact="hertz_tsuji")
    sc.add_plane(material="steel")
    b = clump()
    sc.add_body(b, (0.0, 0.0, 0.03), velocity=(0.2, 0.0, -0.5), angular_velocity=(0, 5, 20),
                orientation=[0, 0, 20], material="apple")
    sc.add_body(b, (0.01, 0.005, 0.075), velocity=(0.0, 0.0, -1.0), angular_velocity=(3, 0, -10),
                orientation=[30, 0, 0], material="apple")
    sc.add_body(clump(4, 0.015, 0.01, 0.03), (0.08, 0.0, 0.05), velocity=(-0.8, 0.0, -0.3),
                orientation=[0, 45, 0], material="rubber_adrub")
    return sc


def _runs(sc):
    a = sc.run(0.04, record_every=1e-3, skin=2e-3)
    b = sc.run(0.02, record_every=1e-3)  # another skin: a new state keeping the pose, in contact
    return a, b


def test_packed_arrays_are_views_of_one_block_and_the_kernels_views_alias_them():
    sc = _scene()
    sc.run(1e-4)
    st = sc._state
    blk = st["body_block"]
    B = len(sc.instances)
    assert blk.shape[0] == B and blk.shape[1] % 24 == 0 and blk.ctypes.data % 64 == 0
    shapes = {"Rm": (B, 3, 3), "quat": (B, 4), "quat_build": (B, 4), "bout": (B, scene_run_n_out()),
              "imp_state": (B, st["imp_state"].shape[1])}
    for k in scene_run.PACKED:
        v, w = st[k], st["wide"][k]
        assert v.shape == shapes.get(k, (B, 3)), k
        assert np.may_share_memory(v, blk) and np.may_share_memory(w, blk), k
        assert w.flags.c_contiguous and w.shape[0] == B, k
        cols = int(np.prod(v.shape[1:]))
        np.testing.assert_array_equal(w.reshape(B, -1)[:, :cols], v.reshape(B, cols))  # the same numbers
        w.reshape(B, -1)[0, 0] += 1.0  # and the same memory
        assert v.reshape(B, cols)[0, 0] == w.reshape(B, -1)[0, 0]
        w.reshape(B, -1)[0, 0] -= 1.0
    # the columns do not overlap
    starts = sorted((st[k].ctypes.data, int(np.prod(st[k].shape[1:])), k) for k in scene_run.PACKED)
    for (a, n, ka), (b, _, kb) in pairwise(starts):
        assert a + 8 * n <= b, (ka, kb)
    # the arrays the kernels get have the types of separate arrays (the built kernel's signature)
    assert all(scene_run.kernel_arg(st, k).flags.c_contiguous for k in scene_run.STATE_KEYS
               if isinstance(st[k], np.ndarray))


def scene_run_n_out():
    from msm.dem import engine as E

    return E.N_OUT


def test_packed_state_gives_the_bits_of_separate_arrays(monkeypatch):
    packed = _runs(_scene())
    assert packed[0].params["neighbour_builds"] > 1 and sum(len(i) for i in packed[0].impacts) >= 3
    monkeypatch.setattr(scene_run, "pack_bodies", lambda st: None)
    separate = _runs(_scene())
    for a, b in zip(packed, separate):
        for name in ("time", "position", "orientation", "velocity", "angular_velocity", "normal_force",
                     "dissipated_energy", "elastic_energy", "potential_energy", "kinetic_energy"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        assert [[i.peak_normal_force for i in x] for x in a.impacts] == \
               [[i.peak_normal_force for i in x] for x in b.impacts]


def test_a_copied_scene_runs_as_the_original():
    # copy.deepcopy (and pickling) copies each view on its own: the copy's kernels must still see
    # the arrays its Python layer holds (scene_run.check_packed packs them again)
    sc = _scene()
    sc.run(0.02, record_every=1e-3, skin=2e-3)
    twin = copy.deepcopy(sc)
    assert not np.may_share_memory(twin._state["pos"], twin._state["wide"]["pos"])
    a = sc.run(0.02, record_every=1e-3, skin=2e-3)
    b = twin.run(0.02, record_every=1e-3, skin=2e-3)
    assert np.may_share_memory(twin._state["pos"], twin._state["wide"]["pos"])
    assert np.abs(a.velocity[-1] - a.velocity[0]).max() > 0.01  # something happened
    for name in ("time", "position", "velocity", "angular_velocity", "normal_force"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_a_drop_packs_its_body_too():
    from msm.dem import engine as E

    body = clump()
    st = scene_run.engine_state([body], [(0.0, 0.0, 0.1)], [(0.0, 0.0, 0.0, 1.0)], [(0.0, 0.0, 0.0)],
                                [(0.0, 0.0, 0.0)], body_mat=[0], params=np.zeros((1, 1, E.N_PARAMS)),
                                planes=[((0, 0, 0), (0, 0, 1))], pl_mat=[0])
    assert all(np.may_share_memory(st[k], st["body_block"]) for k in scene_run.PACKED)
    r = msm.drop(body, 0.05, surface="steel", duration=0.2)
    assert r.impacts and r.impacts[0].peak_normal_force > 0


if __name__ == "__main__":
    pytest.main([__file__, "-q"])
