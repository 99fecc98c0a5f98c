"""Synthetic but physically consistent ``DropResult`` objects for tests.

``make_drop_result`` drops a five-sphere body (a core and four lower lobes)
from ``height`` onto the plane z = 0 with a linear spring-dashpot contact
(Kelvin-Voigt, gravity included), solved in closed form:

    m d'' = m g - k d - c d',   d(0) = 0,  d'(0) = v0 = sqrt(2 g h)

so the deformation, force, rebound speed and the energy split are exact, and
``kinetic + potential + elastic + dissipated`` is constant.  The body spins
about the vertical at a constant rate, which leaves every sub-sphere's height
unchanged, so the contacts per sub-sphere are exact too.  The series stop at
the apex after the rebound (one impact).  No DEM code is used.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

from msm.body import MultiSphere
from msm.dem.results import DropResult, Impact
from msm.massprops import MassProperties

G = 9.81


def make_body(mass=0.2, name="apple") -> MultiSphere:
    centers = [[0.0, 0.0, 0.0], [0.02, 0.0, -0.0105], [-0.02, 0.0, -0.0105],
               [0.0, 0.02, -0.0105], [0.0, -0.02, -0.0105]]
    radii = [0.03, 0.02, 0.02, 0.02, 0.02]
    inertia = np.diag([6.0e-5, 6.5e-5, 7.0e-5]) * (mass / 0.2)
    return MultiSphere(centers, radii, mass_properties=MassProperties(mass, np.zeros(3), inertia,
                                                                      1.5e-4), name=name)


def make_drop_result(*, height=0.2, stiffness=2.0e5, restitution=0.6, record_every=1e-4,
                     spin=2.0, tangential_ratio=0.1, contacts=True, body=None,
                     x0=(0.01, -0.005)) -> DropResult:
    """A one-impact drop with exact contact mechanics (see the module docstring).

    Parameters
    ----------
    height : float, m      drop height of the lowest point
    stiffness : float, N/m linear contact stiffness
    restitution : float    coefficient of restitution of the dashpot (0 < e < 1)
    record_every : float, s  frame stride
    spin : float, rad/s    constant spin about +z
    tangential_ratio : float  tangential / normal force per contact (along +x)
    contacts : bool        include the per-sub-sphere CSR contact table
    """
    body = body or make_body()
    m, k = body.mass, stiffness
    ln_e = np.log(restitution)
    zeta = -ln_e / np.sqrt(np.pi ** 2 + ln_e ** 2)
    wn = np.sqrt(k / m)
    wd = wn * np.sqrt(1 - zeta ** 2)
    c = 2 * zeta * np.sqrt(k * m)
    ds = m * G / k
    v0 = np.sqrt(2 * G * height)
    A = -ds
    B = (v0 + zeta * wn * A) / wd

    def d(tau):
        return ds + np.exp(-zeta * wn * tau) * (A * np.cos(wd * tau) + B * np.sin(wd * tau))

    def dd(tau):
        ex = np.exp(-zeta * wn * tau)
        return ex * ((-zeta * wn * A + wd * B) * np.cos(wd * tau)
                     + (-zeta * wn * B - wd * A) * np.sin(wd * tau))

    tc = brentq(d, 0.5 * np.pi / wd, 1.5 * np.pi / wd)  # contact ends when d returns to 0
    vr = -dd(tc)
    t0 = np.sqrt(2 * height / G)
    t_end = t0 + tc + vr / G
    time = np.arange(0.0, t_end, record_every)
    n = time.size

    R = body.lowest_point()  # support distance below the COM (spin about z keeps it)
    z = np.empty(n)
    vz = np.empty(n)
    delta = np.zeros(n)
    ddelta = np.zeros(n)
    fall = time < t0
    z[fall] = R + height - 0.5 * G * time[fall] ** 2
    vz[fall] = -G * time[fall]
    inc = (time >= t0) & (time < t0 + tc)
    tau = time[inc] - t0
    delta[inc], ddelta[inc] = d(tau), dd(tau)
    z[inc], vz[inc] = R - delta[inc], -ddelta[inc]
    up = time >= t0 + tc
    s = time[up] - (t0 + tc)
    z[up] = R + vr * s - 0.5 * G * s ** 2
    vz[up] = vr - G * s

    xy = np.asarray(x0, float)
    position = np.column_stack([np.full(n, xy[0]), np.full(n, xy[1]), z])
    half = 0.5 * spin * time
    orientation = np.column_stack([np.zeros(n), np.zeros(n), np.sin(half), np.cos(half)])
    velocity = np.column_stack([np.zeros(n), np.zeros(n), vz])
    angular_velocity = np.column_stack([np.zeros(n), np.zeros(n), np.full(n, spin)])

    fn = np.where(inc, k * delta + c * ddelta, 0.0)
    fn = np.maximum(fn, 0.0)  # the dashpot cannot pull (last instants of the contact)
    ke = 0.5 * m * vz ** 2 + 0.5 * body.inertia_principal[2] * spin ** 2  # spin about a principal z
    pe = m * G * (z - z[0])
    el = 0.5 * k * delta ** 2
    dissipated = (ke[0] + pe[0] + el[0]) - (ke + pe + el)
    dissipated = np.maximum.accumulate(np.maximum(dissipated, 0.0))

    offsets = sphere = point = force = None
    tangential = np.zeros(n)
    deformation = delta.copy()
    if contacts:
        cz = body.centers[:, 2]
        rows_s, rows_p, rows_f, counts = [], [], [], np.zeros(n, np.int64)
        for i in np.flatnonzero(inc):
            ov = body.radii - (z[i] + cz)
            touching = np.flatnonzero(ov > 0)
            if touching.size == 0 or fn[i] == 0:
                continue
            w = ov[touching] / ov[touching].sum()
            ang = spin * time[i]
            rot = np.array([[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1]])
            cw = body.centers[touching] @ rot.T + position[i]
            p = cw.copy()
            p[:, 2] = 0.0
            f = np.column_stack([tangential_ratio * fn[i] * w, np.zeros(touching.size), fn[i] * w])
            rows_s.append(touching)
            rows_p.append(p)
            rows_f.append(f)
            counts[i] = touching.size
            tangential[i] = tangential_ratio * fn[i]
            deformation[i] = ov.max()
        offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        sphere = np.concatenate(rows_s).astype(np.int64)
        point = np.concatenate(rows_p)
        force = np.concatenate(rows_f)

    first = int(np.argmax(inc))
    impact = Impact(index=0, t_start=float(t0), t_end=float(t0 + tc),
                    peak_normal_force=float(fn.max()), contact_time=float(tc),
                    max_deformation=float(deformation.max()), impact_speed=float(v0),
                    rebound_speed=float(vr), restitution=float(vr / v0),
                    absorbed_energy=float(dissipated[-1]),
                    impact_point_body=[0.0, 0.0, float(-R)],
                    peak_tangential_force=float(tangential.max()))
    assert first > 0
    return DropResult(body=body, time=time, position=position, orientation=orientation,
                      velocity=velocity, angular_velocity=angular_velocity, normal_force=fn,
                      tangential_force=tangential, deformation=deformation, kinetic_energy=ke,
                      elastic_energy=el, dissipated_energy=dissipated, potential_energy=pe,
                      impacts=[impact], contact_offsets=offsets, contact_sphere=sphere,
                      contact_point=point, contact_force=force,
                      params={"material": "synthetic", "surface": "rigid plane", "height": height,
                              "contact": "linear spring-dashpot", "dt": record_every})
