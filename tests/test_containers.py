"""Planes, open boxes and random insertion into a bin."""
import numpy as np
import pytest

from msm.body import MultiSphere
from msm.dem.containers import (OpenBox, Plane, planes_arrays, random_insertion,
                                random_quaternions)
from msm.dem.meshsurface import EDGE, FACE
from msm.dem.neighbors import brute_force_pairs
from msm.quaternion import rotate


def test_plane_normalises_and_measures():
    pl = Plane((0, 0, 1.0), (0, 0, 2.0), "foam_pad")
    np.testing.assert_allclose(pl.normal, [0, 0, 1])
    np.testing.assert_allclose(pl.signed_distance([[3, 4, 1.5], [0, 0, 0.0]]), [0.5, -1.0])
    pts, nrm, idx, mats = planes_arrays([pl, Plane(), Plane(material="foam_pad")])
    assert pts.shape == nrm.shape == (3, 3) and pts.dtype == np.float64
    assert list(idx) == [0, 1, 0] and mats == ["foam_pad", "steel"]
    with pytest.raises(ValueError, match="non-zero"):
        Plane(normal=(0, 0, 0))
    with pytest.raises(ValueError, match="3 finite"):
        Plane(point=(0, np.nan, 0))


def test_open_box_walls_touch_only_within_their_extent():
    box = OpenBox((0.4, 0.3, 0.2), floor_center=(1.0, 0.0, 0.5))
    m = box.mesh
    assert m.n_faces == 10
    assert int(np.sum(m.edge_nfaces == 1)) == 4  # the rim: four edges with one face
    r = 0.03
    # inside, resting on the floor 1 cm deep
    c_floor = [1.1, -0.05, 0.5 + r - 0.01]  # off the floor's diagonal edge
    # outside the box beside a wall, above the rim height: an infinite wall plane would push it
    c_out = [1.0 + 0.2 + 0.02, 0.0, 0.5 + 0.25]
    # on the rim of the x1 wall, 1 cm deep
    c_rim = [1.2, 0.05, 0.7 + r - 0.01]
    # inside the floor corner: three faces
    c_corner = [0.8 + 0.02, -0.15 + 0.02, 0.5 + 0.02]
    out = m.contacts([c_floor, c_out, c_rim, c_corner], [r] * 4)
    np.testing.assert_array_equal(np.diff(out["counts"]), [1, 0, 1, 3])
    assert out["kind"][0] == FACE and out["kind"][1] == EDGE
    np.testing.assert_allclose(out["depth"][:2], 0.01, atol=1e-12)
    np.testing.assert_allclose(out["normal"][0], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(out["normal"][1], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(out["depth"][2:], r - 0.02, atol=1e-12)
    # the five infinite planes push the outside sphere (the documented difference)
    planes = box.planes()
    d_out = np.array([p.signed_distance(c_out)[0] for p in planes])
    assert np.any(np.abs(d_out) < r) and np.any(d_out < 0)
    d_in = np.array([p.signed_distance(c_corner)[0] for p in planes])
    np.testing.assert_allclose(np.sort(d_in)[:3], 0.02)  # inside: all distances positive
    assert np.all(d_in > 0)


def test_random_quaternions_uniform():
    q = random_quaternions(20000, np.random.default_rng(0))
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0)
    # for a uniform rotation, a rotated axis is uniform on the sphere: mean 0, <z^2> = 1/3
    z = rotate(q, [0, 0, 1.0])
    assert np.all(np.abs(z.mean(axis=0)) < 0.02)
    np.testing.assert_allclose((z ** 2).mean(axis=0), 1 / 3, atol=0.01)


def _clump():
    x = np.linspace(-0.02, 0.02, 5)
    return MultiSphere(np.column_stack([x, np.zeros(5), np.zeros(5)]), np.full(5, 0.015),
                       density=800.0)


def test_insertion_has_no_overlap_and_stays_inside():
    box = OpenBox((0.4, 0.4, 0.25))
    apple = MultiSphere.sphere(0.035, mass=0.19)
    clump = _clump()
    ins = random_insertion([clump, apple], 60, box, seed=7)
    pos, quat, tid = ins
    assert pos.shape == (60, 3) and quat.shape == (60, 4) and list(tid[:4]) == [0, 1, 0, 1]
    np.testing.assert_allclose(np.linalg.norm(quat, axis=1), 1.0)
    temps = [clump, apple]
    xs, rs, bs = [], [], []
    for b, (p, q, t) in enumerate(zip(pos, quat, tid)):
        xs.append(p + rotate(q, temps[t].centers))
        rs.append(temps[t].radii)
        bs.append(np.full(temps[t].n, b))
    xs, rs, bs = np.vstack(xs), np.concatenate(rs), np.concatenate(bs)
    assert len(brute_force_pairs(xs, rs, bs, 0.0)) == 0  # no two bodies overlap
    assert np.all(xs - rs[:, None] >= box.lower - 1e-12)
    assert np.all(xs + rs[:, None] <= box.upper + 1e-12)
    # seeded: same seed, same bed; another seed, another
    again = random_insertion([clump, apple], 60, box, seed=7)
    np.testing.assert_array_equal(again.positions, pos)
    np.testing.assert_array_equal(again.orientations, quat)
    other = random_insertion([clump, apple], 60, box, seed=8)
    assert not np.allclose(other.positions, pos)


def test_insertion_with_radii_gap_and_fill_height():
    box = OpenBox((0.2, 0.2, 0.1))
    pos, quat, tid = random_insertion(0.02, 20, box, seed=1, gap=0.005, fill_height=0.5)
    d = np.linalg.norm(pos[:, None] - pos[None], axis=-1) + np.eye(20)
    assert d.min() >= 0.045
    assert pos[:, 2].max() > box.upper[2]  # above the rim: filled loosely from above
    assert pos[:, 2].max() <= 0.5 - 0.02 + 1e-12


def test_insertion_errors_when_it_cannot_fit():
    box = OpenBox((0.1, 0.1, 0.1))
    with pytest.raises(ValueError, match="cannot fit"):  # solid volume check
        random_insertion(0.03, 100, box, seed=0)
    with pytest.raises(ValueError, match="placed .* of 40 bodies"):  # jams
        random_insertion(0.015, 40, box, seed=0, max_attempts=200)
    with pytest.raises(ValueError, match="as large as the bin"):
        random_insertion(0.012, 1, OpenBox((0.2, 0.2, 0.02)), seed=0, max_attempts=10)
    with pytest.raises(ValueError, match="corners"):
        random_insertion(0.01, 1, [[0, 0, 0], [-1, 1, 1]], seed=0)
