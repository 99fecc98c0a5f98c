"""Chung & Ooi (2011) benchmark tests between two spheres (Tests 1, 7, 8), in msm.Scene.

Reference values: shared/literature.md section 1 (Hertz analytic, cross-checked against the
digitised curves); Tests 7 and 8 against the rigid-body gross-sliding theory:
normal impulse J = m* (1 + e) v_rel, tangential impulse mu J, so each sphere's spin changes
by mu J R / I and its tangential velocity by mu J / m.
"""
import math

import numpy as np
import pytest

import msm
from msm.dem.scene import Scene


def _sphere(R, rho, name="sphere"):
    return msm.MultiSphere.sphere(R, density=rho, name=name)


def test_chung_ooi_test1_glass_spheres_head_on():
    glass = msm.Material("glass", 4.8e10, 0.20, 2800.0, restitution=1.0, friction=0.35)
    s = _sphere(0.010, 2800.0)
    sc = Scene(gravity=0.0, contact="hertz")
    sc.add_body(s, (-0.0101, 0, 0), velocity=(10.0, 0, 0), material=glass)
    sc.add_body(s, (0.0101, 0, 0), velocity=(-10.0, 0, 0), material=glass)
    tr = sc.run(1.0e-4)
    for b in (0, 1):
        (imp,) = tr.impacts[b]
        assert imp.peak_normal_force == pytest.approx(10.70e3, rel=0.01)
        assert imp.max_deformation == pytest.approx(274e-6, rel=0.01)
        assert imp.contact_time == pytest.approx(40.3e-6, rel=0.01)
        assert imp.restitution == pytest.approx(1.0, abs=0.01)
    # the analytic Hertz values to 0.5% as well (independent of the rounded paper figures)
    m = s.mass
    Es = 1.0 / (2 * (1 - 0.2 ** 2) / 4.8e10)
    F, d, tc = msm.dem.contact.hertz_peak(m / 2, 20.0, Es, 0.005)
    assert tr.impacts[0][0].peak_normal_force == pytest.approx(F, rel=5e-3)
    assert tr.impacts[0][0].contact_time == pytest.approx(tc, rel=5e-3)
    # equal and opposite: the pair stays symmetric about the origin
    np.testing.assert_allclose(tr.position[-1, 0], -tr.position[-1, 1], atol=1e-12)


AL = msm.Material("al_alloy", 7.0e10, 0.33, 2700.0, restitution=0.5, friction=0.4)


def _spin_pair(R1, R2, rho2, w1, w2, vn=0.2):
    """Sphere 1 at -x moving +x at vn with spin w1 about z; sphere 2 at rest (or moving -x
    at vn when equal) with spin w2; returns (trajectory, sphere 1, sphere 2)."""
    s1 = _sphere(R1, 2700.0, "s1")
    s2 = _sphere(R2, rho2, "s2")
    sc = Scene(gravity=0.0, contact="hertz_calibrated")
    v2 = -vn if R1 == R2 else 0.0
    sc.add_body(s1, (-R1 - 1e-5, 0, 0), velocity=(vn, 0, 0), angular_velocity=(0, 0, w1), material=AL)
    sc.add_body(s2, (R2 + 1e-5, 0, 0), velocity=(v2, 0, 0), angular_velocity=(0, 0, w2), material=AL)
    tr = sc.run(3e-3)
    return tr, s1, s2


@pytest.mark.parametrize("w", [10.0, 22.0])
def test_chung_ooi_test7_equal_spheres_with_spin(w):
    R, vn, e, mu = 0.1, 0.2, 0.5, 0.4
    tr, s1, s2 = _spin_pair(R, R, 2700.0, w, w, vn)
    m = s1.mass
    # relative normal speed 2 vn: restitution of the pair
    v_rel_after = tr.velocity[-1, 1, 0] - tr.velocity[-1, 0, 0]
    assert v_rel_after == pytest.approx(e * 2 * vn, rel=0.01)
    # gross sliding (2 w R > 7 mu (1 + e) vn): J = m/2 (1 + e) 2 vn
    J = 0.5 * m * (1 + e) * 2 * vn
    dw = mu * J * R / (0.4 * m * R * R)
    assert 2 * w * R > 7 * mu * (1 + e) * vn
    np.testing.assert_allclose(tr.angular_velocity[-1, :, 2], [w - dw, w - dw], rtol=0.01)
    # tangential velocities: equal and opposite, mu J / m
    vt = mu * J / m
    np.testing.assert_allclose(tr.velocity[-1, :, 1], [-vt, vt], rtol=0.01)
    # total momentum is still zero
    assert abs(tr.velocity[-1, :, :].sum(axis=0)).max() < 1e-12


@pytest.mark.parametrize("rho2", [2700.0, 2700.0e3])
def test_chung_ooi_test8_different_sizes_with_spin(rho2):
    """R2 = 0.5 m at rest; equal density, and the 'near-infinite mass' variant (rho x 1000)."""
    R1, R2, vn, e, mu, w = 0.1, 0.5, 0.2, 0.5, 0.4, 15.0
    tr, s1, s2 = _spin_pair(R1, R2, rho2, w, 0.0, vn)
    m1, m2 = s1.mass, s2.mass
    ms = m1 * m2 / (m1 + m2)
    J = ms * (1 + e) * vn
    assert tr.velocity[-1, 1, 0] - tr.velocity[-1, 0, 0] == pytest.approx(e * vn, rel=0.01)
    # sliding throughout: the slip speed w R1 exceeds what the impulse can stop
    stop = mu * J * (1 / m1 + R1 ** 2 / (0.4 * m1 * R1 ** 2) + 1 / m2 + R2 ** 2 / (0.4 * m2 * R2 ** 2))
    assert w * R1 > stop
    w1 = w - mu * J * R1 / (0.4 * m1 * R1 ** 2)
    w2 = -mu * J * R2 / (0.4 * m2 * R2 ** 2)
    assert tr.angular_velocity[-1, 0, 2] == pytest.approx(w1, rel=0.01)
    assert tr.angular_velocity[-1, 1, 2] == pytest.approx(w2, rel=0.01)
    assert tr.velocity[-1, 0, 1] == pytest.approx(-mu * J / m1, rel=0.01)
    if rho2 > 1e5:  # the sphere-plane limit of Test 6: w' = w - (5/2) mu (1 + e) vn / R1
        assert tr.angular_velocity[-1, 0, 2] == pytest.approx(w - 2.5 * mu * (1 + e) * vn / R1, rel=0.01)
