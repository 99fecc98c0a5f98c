"""The pass order a step with sphere pairs runs in (msm.dem.scene_run.schedule), which the
serial kernel follows for every step of a chunk in one call: each pair after the pass 1 of
both its bodies, each body's pass 3 after every pair it is in, every body and pair once; and
the kernel's steps the same whether a run is one call or many (a chunk cut to single steps)."""
import numpy as np

import msm
from msm.dem import scene_run as R
from msm.dem.containers import OpenBox
from msm.dem.scene import fill_bin

CLUMP = msm.MultiSphere([[-0.006, 0.0, 0.0], [0.006, 0.0, 0.0], [0.0, 0.007, 0.0]], [0.01, 0.01, 0.009],
                        mass=0.01, name="clump")


def _random_lists(seed=1, B=200):
    rng = np.random.default_rng(seed)
    sph_first = np.concatenate([[0], np.cumsum(rng.integers(1, 6, B))]).astype(np.int64)
    S = int(sph_first[-1])
    sph_body = np.repeat(np.arange(B), np.diff(sph_first))
    i = rng.integers(0, S, 900)
    j = rng.integers(0, S, 900)
    keep = sph_body[i] < sph_body[j]
    pairs = np.unique(np.stack([i[keep], j[keep]], 1), axis=0).astype(np.int32)
    pair_body = np.zeros(B, np.int8)
    pair_body[sph_body[pairs.reshape(-1)]] = 1
    return {"pos": rng.random((B, 3)), "pairs": pairs, "sph_first": sph_first, "sph_body": sph_body,
            "pair_body": pair_body}


def test_schedule_orders_every_pass_after_what_it_reads():
    st = _random_lists()
    B, pairs, sph_body, pair_body = len(st["pos"]), st["pairs"], st["sph_body"], st["pair_body"]
    assert 0 < pair_body.sum() < B  # bodies with and without pairs
    body_id, pair_id, seq_body, seq_phase, seq_pairs = R.schedule(st)
    assert sorted(body_id) == list(range(B)) and sorted(pair_id) == list(range(len(pairs)))
    bi, bj = sph_body[pairs[:, 0]], sph_body[pairs[:, 1]]
    p1 = np.zeros(B, bool)
    p3 = np.zeros(B, np.int64)
    pk = 0
    for b, ph, upto in zip(seq_body, seq_phase, seq_pairs):
        while pk < upto:  # as the kernel: the pairs this entry waits for
            k = pair_id[pk]
            assert p1[bi[k]] and p1[bj[k]], "a pair before the pass 1 of one of its bodies"
            pk += 1
        if ph == 0:
            assert not p1[b]
            p1[b] = True
        else:
            assert p1[b] and p3[b] == 0
            done = np.zeros(len(pairs), bool)
            done[pair_id[:pk]] = True
            assert done[(bi == b) | (bj == b)].all(), "a pass 3 before one of its pairs"
            p3[b] += 1
    assert p1.all() and pk == len(pairs)
    np.testing.assert_array_equal(p3, pair_body)  # every body with pairs: one pass 3


def _pile(monkeypatch=None, chunk=None):
    box = OpenBox((0.09, 0.09, 0.12), material="wood")
    sc = fill_bin(CLUMP, 20, box, seed=5, material="apple", fill_height=0.2, walls="planes")
    if chunk is not None:  # every kernel call one step (the Python layer's chunk cut to 1)
        real = R.advance
        monkeypatch.setattr(R, "advance", lambda st, n, *a, **k: real(st, min(n, chunk), *a, **k))
    return sc.run(0.12, threads=1, sleep=True, record_every=2e-3, skin=1e-3)


def test_one_call_per_chunk_equals_one_call_per_step(monkeypatch):
    """The steps a call runs in its own loop (booking each step's end) are those of one call per
    step, bit for bit, with sleep and contact events on (the times to rounding: a chunk's steps
    count from its start)."""
    a = _pile()
    b = _pile(monkeypatch, chunk=1)
    assert sum(len(i) for i in a.impacts) > 10 and len(a.contact_events) > 10
    # the time of a step is the chunk's start plus its steps: the same to rounding
    np.testing.assert_allclose(a.time, b.time, rtol=1e-12, atol=0)
    for name in ("position", "orientation", "velocity", "angular_velocity", "normal_force",
                 "dissipated_energy", "elastic_energy"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    for name in a.contact_events.rows.dtype.names:
        x, y = a.contact_events.rows[name], b.contact_events.rows[name]
        if name in ("t_start", "t_end"):
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=0, err_msg=name)
        else:
            np.testing.assert_array_equal(x, y, err_msg=name)
