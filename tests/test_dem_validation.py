"""The DEM core against analytic solutions and the Chung & Ooi (2011) benchmarks.

Reference values: /work/shared/literature.md section 1 (Hertz formulas, Chung & Ooi inputs)
and the issue text (Lichtensteiger ADRUB ball).
"""
import math

import numpy as np
import pytest

import msm
from msm import Material, MultiSphere
from msm.dem.contact import hertz_peak


def sphere_drop(E, nu, rho, R, v, *, e=1.0, mu=0.0, contact="hertz", angle=0.0, spin=None, dt=None,
                duration=None, **kw):
    """A sphere hitting a rigid plane at speed ``v`` (m/s), ``angle`` from the normal (rad)."""
    mat = Material("m", E, nu, rho, restitution=e, friction=mu)
    body = MultiSphere.sphere(R, density=rho)
    vel = np.array([v * math.sin(angle), 0.0, -v * math.cos(angle)])
    return msm.drop(body, 0.0, velocity=vel, gravity=0.0, surface="rigid", material=mat,
                    contact=contact, dt=dt, angular_velocity=spin, restitution=e, friction=mu,
                    duration=duration, **kw), body


def test_adrub_ball_elastic_hertz_matches_analytic():
    v = math.sqrt(2 * 9.81 * 0.1)
    r, body = sphere_drop(3.0e6, 0.31, 1043.84, 0.0352, v, duration=0.012)
    F, d, tc = hertz_peak(body.mass, v, 3.0e6 / (1 - 0.31 ** 2), 0.0352)
    assert F == pytest.approx(147.8, abs=0.1) and tc == pytest.approx(6.65e-3, rel=1e-3)
    imp = r.first
    assert imp.peak_normal_force == pytest.approx(F, rel=5e-3)
    assert imp.max_deformation == pytest.approx(d, rel=5e-3)
    assert imp.contact_time == pytest.approx(tc, rel=5e-3)


def test_adrub_ball_with_gravity_in_contact():
    ball = MultiSphere.sphere(0.0352, mass=0.1907)
    r = msm.drop(ball, 0.10, surface="rigid", material="rubber_adrub", contact="hertz", duration=0.16)
    assert r.first.peak_normal_force == pytest.approx(150.6, rel=5e-3)


@pytest.mark.parametrize("metal, E, nu, rho, F_kN, d_um, tc_us", [
    ("Al alloy", 70e9, 0.30, 2699.0, 11.37, 49.7, 732.0),
    ("Mg alloy", 40e9, 0.35, 1800.0, 7.23, 52.1, 767.0),
])
def test_chung_ooi_test2_elastic_normal_impact(metal, E, nu, rho, F_kN, d_um, tc_us):
    r, _ = sphere_drop(E, nu, rho, 0.10, 0.2, duration=1.2e-3)
    imp = r.first
    assert imp.peak_normal_force == pytest.approx(F_kN * 1e3, rel=1e-2)
    assert imp.max_deformation == pytest.approx(d_um * 1e-6, rel=1e-2)
    assert imp.contact_time == pytest.approx(tc_us * 1e-6, rel=1e-2)


@pytest.mark.parametrize("law", ["hertz_calibrated", "hertz_tsuji"])
@pytest.mark.parametrize("e", [0.1, 0.3, 0.5, 0.7, 0.9])
def test_restitution_out_equals_in(law, e):
    # Chung & Ooi Test 3 (aluminium oxide sphere, 3.9 m/s) for both damped Hertz laws
    r, _ = sphere_drop(3.8e11, 0.23, 4000.0, 0.0025, 3.9, e=e, contact=law, duration=2e-5)
    # the issue asks 0.5% of the calibrated law; Chung & Ooi's 1% for the others
    assert r.first.restitution == pytest.approx(e, rel=5e-3 if law == "hertz_calibrated" else 1e-2)
    if law == "hertz_calibrated":
        assert r.normal_force.min() >= 0.0          # never pulls
    assert r.kinetic_energy.min() >= 0 and r.elastic_energy.min() >= 0


@pytest.mark.parametrize("angle_deg", [45, 60, 75, 85])
def test_chung_ooi_test4_oblique_sliding_regime(angle_deg):
    """Gross sliding: v_t' = v_t - mu (1+e) v_n and w' = -(5/2) mu (1+e) v_n / R.

    The theory takes the normal impulse as (1+e) m v_n; a law that pulls at the end of the
    rebound (hertz_tsuji) pushes harder before it pulls, so the no-pull law is the one to test.
    """
    mu, e, R, v = 0.092, 0.98, 0.0025, 3.9
    th = math.radians(angle_deg)
    r, _ = sphere_drop(3.8e11, 0.23, 4000.0, R, v, e=e, mu=mu, contact="hertz_calibrated", angle=th,
                       duration=2e-5)
    vn, vt = v * math.cos(th), v * math.sin(th)
    assert r.velocity[-1, 0] == pytest.approx(vt - mu * (1 + e) * vn, rel=1e-2)
    # spin about -y: the friction on the contact point (below the centre) opposes +x sliding
    assert r.angular_velocity[-1, 1] == pytest.approx(2.5 * mu * (1 + e) * vn / R, rel=1e-2)
    assert r.velocity[-1, 2] == pytest.approx(e * vn, rel=1e-2)
    # rebound angle of the contact patch, atan((v_t' - R w') / v_n'); the digitised Chung & Ooi
    # curve (Kratos) gives 47.79 deg at 60 and 84.52 deg at 85 degrees
    patch = r.velocity[-1, 0] - R * r.angular_velocity[-1, 1]
    angle = math.degrees(math.atan2(patch, r.velocity[-1, 2]))
    theory = math.degrees(math.atan2(vt - 3.5 * mu * (1 + e) * vn, e * vn))
    assert angle == pytest.approx(theory, rel=1e-2)
    digitised = {60: 47.79, 85: 84.52}
    if angle_deg in digitised:
        assert angle == pytest.approx(digitised[angle_deg], rel=1e-2)


def test_chung_ooi_test4_small_angle_sticks_like_the_reference():
    """At 10 degrees the contact sticks: tangential restitution well below the sliding value.

    Digitised Chung & Ooi reference (Kratos): e_t = 0.687 at about 10 degrees; the sliding formula
    would give 1 - mu (1+e) / tan(10 deg) = -0.03 (impossible), rigid rolling gives 5/7.
    """
    mu, e, R, v = 0.092, 0.98, 0.0025, 3.9
    th = math.radians(10)
    r, _ = sphere_drop(3.8e11, 0.23, 4000.0, R, v, e=e, mu=mu, contact="hertz_tsuji", angle=th,
                       duration=2e-5)
    et = r.velocity[-1, 0] / (v * math.sin(th))
    assert 0.55 < et < 0.80


def test_chung_ooi_test6_spinning_sphere():
    """Al alloy sphere, v_n = 0.2 m/s, spinning; friction 0.4, restitution 0.5 (gross sliding)."""
    mu, e, R, vn = 0.4, 0.5, 0.10, 0.2
    w0 = 20.0  # rad/s about +y: slip 2 m/s, far beyond 3.5 mu (1+e) v_n = 0.42 m/s
    r, _ = sphere_drop(7.0e10, 0.33, 2700.0, R, vn, e=e, mu=mu, contact="hertz_calibrated",
                       spin=[0.0, w0, 0.0], duration=2e-3)
    # contact point velocity: (w0 y) x (-R z) = -w0 R x ; friction pushes the centre along +x
    assert r.velocity[-1, 0] == pytest.approx(mu * (1 + e) * vn, rel=1e-2)
    assert r.angular_velocity[-1, 1] == pytest.approx(w0 - 2.5 * mu * (1 + e) * vn / R, rel=1e-2)


def test_free_fall_follows_g_t2_over_2():
    body = MultiSphere.sphere(0.035, density=801.0)
    r = msm.drop(body, 1.0, duration=0.3, record_every=1e-3)
    z0 = r.position[0, 2]
    t = r.time
    assert np.allclose(r.position[:, 2], z0 - 0.5 * 9.81 * t ** 2, rtol=0, atol=1e-9)
    assert r.impacts == []


def test_elastic_frictionless_multisphere_conserves_energy_over_five_bounces():
    x = np.linspace(-0.03, 0.03, 4)
    body = MultiSphere(np.c_[x, 0.01 * x, np.zeros(4)], [0.02, 0.025, 0.022, 0.018], density=801.0)
    r = msm.drop(body, 0.05, orientation=[10.0, 25.0, 0.0], contact="hertz", friction=0.0, rolling_friction=0.0,
                 duration=1.2, record_every=2e-4)
    assert len(r.impacts) >= 5
    total = r.kinetic_energy + r.elastic_energy + r.potential_energy
    in_play = body.mass * 9.81 * 0.05
    assert np.abs(total - total[0]).max() < 1e-3 * in_play


def test_body_at_rest_carries_its_weight_and_does_not_creep():
    x = np.linspace(-0.02, 0.02, 3)
    body = MultiSphere(np.c_[x, np.zeros(3), np.zeros(3)], [0.02, 0.022, 0.02], density=801.0)
    r = msm.drop(body, 0.002, duration=1.5, record_every=1e-3)
    late = r.time > 1.0
    assert r.normal_force[late] == pytest.approx(body.mass * 9.81, rel=1e-3)
    drift = np.linalg.norm(r.position[late] - r.position[late][0], axis=1).max()
    assert drift < 1e-7


def test_off_centre_impact_rebounds_with_requested_restitution_at_contact_point():
    """Effective mass m* = 1/(1/m + (r x n) I^-1 (r x n)) in the damping: e holds at the contact."""
    from msm.massprops import MassProperties
    e, a, rs = 0.6, 0.03, 0.02
    mp = MassProperties(0.15, np.array([-a, 0, 0]), np.diag([2e-5, 4e-5, 4e-5]))
    body = MultiSphere([[0.0, 0, 0]], [rs], mass_properties=mp)    # sphere 3 cm beside the centre of mass
    v = 1.0
    r = msm.drop(body, 0.0, velocity=v, gravity=0.0, surface="rigid", material="rubber_adrub",
                 contact="hertz_tsuji", restitution=e, friction=0.0, duration=0.02)
    i = np.flatnonzero((r.time > r.first.t_start) & (r.normal_force == 0.0))[0]   # separated
    R = msm.quaternion.to_matrix(r.orientation[i])
    arm = R @ body.centers[0] + np.array([0, 0, -rs])
    vc = r.velocity[i] + np.cross(r.angular_velocity[i], arm)
    # within 2%: the body turns by about 0.06 rad during the contact, so m* drifts a little.
    # The whole-body mass in the damping (LIGGGHTS) would overdamp this contact by sqrt(m/m*) = 2.1.
    assert vc[2] / v == pytest.approx(e, rel=2e-2)


def test_time_step_above_stable_limit_is_refused_then_detected():
    ball = MultiSphere.sphere(0.0352, mass=0.1907)
    auto = msm.drop(ball, 0.1, surface="rigid", material="rubber_adrub", duration=0.01)
    crit = auto.params["dt_critical"]
    with pytest.raises(ValueError, match="stable limit"):
        msm.drop(ball, 0.1, surface="rigid", material="rubber_adrub", dt=3 * crit)
    with pytest.raises(msm.dem.drop.SimulationError):
        msm.drop(ball, 0.1, surface="rigid", material="rubber_adrub", contact="hertz", friction=0.0,
                 dt=3 * crit, allow_unstable_dt=True, duration=0.3)


def test_bad_drop_inputs_name_the_problem():
    ball = MultiSphere.sphere(0.035, density=801.0)
    with pytest.raises(ValueError, match="height"):
        msm.drop(ball, -0.1)
    with pytest.raises(ValueError, match="unknown contact law"):
        msm.drop(ball, 0.1, contact="magic")
    with pytest.raises(ValueError, match="unknown material"):
        msm.drop(ball, 0.1, surface="unobtainium")
    with pytest.raises(TypeError, match="MultiSphere"):
        msm.drop("ball", 0.1)
