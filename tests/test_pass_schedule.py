"""The blocked pass schedule of scenes with sphere pairs (msm.dem.scene_run.schedule).

The step kernel takes the bodies in blocks (pass 1, the block's pairs, then the pass 3 of
the bodies whose partners are all done) so that a block's rows stay in the cache.  Every
pass reads what the unblocked order (all pass 1, all pass 2, all pass 3) had written when
it read it, so the results are the same bit for bit: checked here against one block, with
sleeping bodies and contact events on, for each body order and many small blocks.
"""
import numpy as np
import pytest

import msm
from msm.dem import scene_run as R
from msm.dem.containers import OpenBox
from msm.dem.scene import fill_bin

CLUMP = msm.MultiSphere([[-0.006, 0.0, 0.0], [0.006, 0.0, 0.0], [0.0, 0.007, 0.0]], [0.01, 0.01, 0.009],
                        mass=0.01, name="clump")


def _run(block_spheres, order, monkeypatch):
    monkeypatch.setattr(R, "BLOCK_SPHERES", block_spheres)
    monkeypatch.setattr(R, "BLOCK_ORDER", order)
    box = OpenBox((0.09, 0.09, 0.12), material="wood")
    sc = fill_bin(CLUMP, 30, box, seed=5, material="apple", fill_height=0.2, walls="planes")
    tr = sc.run(0.12, threads=1, sleep=True, record_every=2e-3, contact_events=True, skin=1e-3)
    return sc, tr


def _flat(tr):
    d = tr.to_dict(series=True)
    out = {}

    def walk(prefix, v):
        if isinstance(v, dict):
            for k, x in v.items():
                walk(f"{prefix}.{k}", x)
        elif isinstance(v, (list, tuple)):
            for k, x in enumerate(v):
                walk(f"{prefix}[{k}]", x)
        else:
            out[prefix] = v

    walk("", d)
    return out


@pytest.fixture(scope="module")
def one_block():
    mp = pytest.MonkeyPatch()
    try:
        return _run(0, "index", mp)
    finally:
        mp.undo()


@pytest.mark.parametrize("order", ["morton", "slab", "index"])
def test_blocked_schedule_is_bit_identical(order, one_block, monkeypatch):
    _, tr0 = one_block
    sc, tr = _run(6, order, monkeypatch)  # two clumps a block: many blocks, partners across them
    seq_pairs = sc._state["blk"][4]
    assert len(np.unique(seq_pairs)) >= 8, "the scene should run in many blocks"
    assert tr.params["neighbour_builds"] > 1 and tr0.params["asleep_end"] == tr.params["asleep_end"]
    assert sum(len(i) for i in tr.impacts) > 10
    a, b = _flat(tr0), _flat(tr)
    assert a.keys() == b.keys()
    for k in a:
        if k.startswith(".params.") and k.split(".")[-1] in ("cpu_seconds", "wall_seconds"):
            continue
        np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b[k]), err_msg=k)
    e0, e1 = tr0.contact_events, tr.contact_events
    assert len(e0) == len(e1) > 0
    for name in e0.rows.dtype.names:
        np.testing.assert_array_equal(e0.rows[name], e1.rows[name], err_msg=name)


def test_schedule_orders_every_pass_after_what_it_reads():
    """Each pair comes after the pass 1 of both its bodies, each body's pass 3 after all its
    pairs and its own pass 1, every body and pair exactly once (a random scene's lists)."""
    rng = np.random.default_rng(1)
    B = 200
    sph_first = np.concatenate([[0], np.cumsum(rng.integers(1, 6, B))]).astype(np.int64)
    S = int(sph_first[-1])
    sph_body = np.repeat(np.arange(B), np.diff(sph_first))
    i = rng.integers(0, S, 900)
    j = rng.integers(0, S, 900)
    keep = sph_body[i] < sph_body[j]
    pairs = np.unique(np.stack([i[keep], j[keep]], 1), axis=0).astype(np.int32)
    pair_body = np.zeros(B, np.int8)
    pair_body[sph_body[pairs.reshape(-1)]] = 1
    st = {"pos": rng.random((B, 3)), "reach": np.full(B, 0.02), "pairs": pairs, "sph_first": sph_first,
          "sph_body": sph_body, "pair_body": pair_body}
    bi, bj = sph_body[pairs[:, 0]], sph_body[pairs[:, 1]]
    for order in ("morton", "slab", "index"):
        body_id, pair_id, seq_body, seq_phase, seq_pairs = R.schedule(st, block_spheres=20, order=order)
        assert sorted(body_id) == list(range(B)) and sorted(pair_id) == list(range(len(pairs)))
        assert len(np.unique(seq_pairs)) > 5  # blocks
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
                mine = np.flatnonzero((bi == b) | (bj == b))
                done = np.zeros(len(pairs), bool)
                done[pair_id[:pk]] = True
                assert done[mine].all(), "a pass 3 before one of its pairs"
                p3[b] += 1
        assert p1.all() and pk == len(pairs)
        np.testing.assert_array_equal(p3, pair_body)  # every body with pairs: one pass 3
