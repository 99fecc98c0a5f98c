"""The small frozen numba helpers of the DEM engine (:mod:`msm.dem.engine`).

One implementation each, inlined into the step kernel: the quaternion to
rotation-matrix formula, the free rotation of a rigid body (DLM splitting),
the half kick, the contact laws (normal force, Mindlin tangential spring,
rolling and twisting resistance and its cap), the force-weighted contact
centroid, the kinetic energy and the bilinear curvature look-up.
Quaternions are scalar-last (x, y, z, w) and rotate body-frame vectors into
the world frame; angular momentum ``Lb`` is in the principal body frame.
"""
from __future__ import annotations

import math

from .._jit import njit


@njit(inline="always")
def rotation_matrix(x, y, z, w):
    """The nine entries (row major) of the rotation matrix of unit quaternion (x, y, z, w)."""
    return (1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y))


@njit(inline="always")
def matrix_b(b, quat, Rm):
    """Rotation matrix of body ``b`` (``quat`` (B, 4)) into ``Rm[b]`` ((B, 3, 3))."""
    (Rm[b, 0, 0], Rm[b, 0, 1], Rm[b, 0, 2], Rm[b, 1, 0], Rm[b, 1, 1], Rm[b, 1, 2], Rm[b, 2, 0], Rm[b, 2, 1],
     Rm[b, 2, 2]) = rotation_matrix(quat[b, 0], quat[b, 1], quat[b, 2], quat[b, 3])


@njit
def quat_to_matrix(q, R):
    """Rotation matrix of one quaternion ``q`` (4,) into ``R`` (3, 3)."""
    (R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2], R[2, 0], R[2, 1],
     R[2, 2]) = rotation_matrix(q[0], q[1], q[2], q[3])


@njit
def rotations(quat, Rm):
    """Rotation matrices ``Rm`` (B, 3, 3) of all bodies."""
    for b in range(quat.shape[0]):
        matrix_b(b, quat, Rm)


@njit
def _cos_sin(a):
    """cos and sin; Taylor series to double precision for the small angles of one step."""
    if abs(a) < 1e-3:  # the usual case; truncation below 1e-3^6 / 6! = 1.4e-21
        a2 = a * a
        return 1.0 - a2 * (0.5 - a2 * (1.0 / 24.0)), a * (1.0 - a2 * (1.0 / 6.0 - a2 * (1.0 / 120.0)))
    if abs(a) < 0.05:  # truncation below 0.05^10 / 10! = 3e-20
        a2 = a * a
        # multiplications by reciprocals: a division is slow and sits on the step's critical path
        c = 1.0 - a2 * 0.5 * (1.0 - a2 * (1.0 / 12.0) * (1.0 - a2 * (1.0 / 30.0) * (1.0 - a2 * (1.0 / 56.0))))
        s = a * (1.0 - a2 * (1.0 / 6.0) * (1.0 - a2 * 0.05 * (1.0 - a2 * (1.0 / 42.0) * (1.0 - a2 * (1.0 / 72.0)))))
        return c, s
    return math.cos(a), math.sin(a)


@njit
def _rot(k, angle, x, y, z, w, l0, l1, l2):
    """Free rotation by ``angle`` about principal axis ``k``: q <- q * (axis k, angle);
    the body-frame angular momentum turns the other way."""
    return _rot_half(k, 0.5 * angle, x, y, z, w, l0, l1, l2)


@njit
def _rot_half(k, half, x, y, z, w, l0, l1, l2):
    """:func:`_rot` by the angle ``2 half``."""
    c, s = _cos_sin(half)
    cf = c * c - s * s
    sf = 2.0 * s * c
    if k == 0:
        return (w * s + x * c, y * c + z * s, z * c - y * s, w * c - x * s,
                l0, cf * l1 + sf * l2, -sf * l1 + cf * l2)
    if k == 1:
        return (x * c - z * s, w * s + y * c, z * c + x * s, w * c - y * s,
                -sf * l2 + cf * l0, l1, cf * l2 + sf * l0)
    return (x * c + y * s, y * c - x * s, w * s + z * c, w * c - z * s,
            cf * l0 + sf * l1, -sf * l0 + cf * l1, l2)


@njit(inline="always")
def _exact_half(a, l):
    """Is ``a = (0.5 h) l`` the number ``0.5 (h l)``, bit for bit, given ``0.5 h`` exact?  Where ``l``
    is zero (both are zeros of the same sign) or ``a`` lies within [2^-1000, 2^1000] (not NaN):
    scaling by 0.5 is exact in the normal range and commutes with rounding there."""
    m = abs(a)
    return (l == 0.0) | ((m >= 2.0 ** -1000) & (m <= 2.0 ** 1000))


@njit(inline="always")
def free_rotation_q(x, y, z, w, l0, l1, l2, i0, i1, i2, h):
    """Torque-free rotation of a rigid body over time ``h``: the symplectic splitting of
    Dullweber, Leimkuhler & McLachlan (1997, J. Chem. Phys. 107:5840), rotations about the
    principal axes x(h/2) y(h/2) z(h) y(h/2) x(h/2), which keeps the quaternion unit and
    conserves energy and angular momentum.  ``i`` principal moments (kg m^2); returns the
    new (x, y, z, w, l0, l1, l2), the quaternion renormalised."""
    hx = 0.5 * h / i0
    hy = 0.5 * h / i1
    hz = h / i2
    # each turn's half angle 0.5 (h_k l) taken as (0.5 h_k) l: one multiplication fewer on the chain
    # from one turn's angular momentum to the next turn's angle (issue 17).  The same number where
    # halving is exact: h_k and the half angle (unless zero) within [2^-1000, 2^1000]; a turn
    # outside it (never, for a body's h and L) has the five redone as written
    qx, qy, qz = 0.5 * hx, 0.5 * hy, 0.5 * hz
    x_, y_, z_, w_, m0, m1, m2 = x, y, z, w, l0, l1, l2
    a = qx * l0
    ok = _exact_half(hx, 1.0) & _exact_half(hy, 1.0) & _exact_half(hz, 1.0) & _exact_half(a, l0)
    x, y, z, w, l0, l1, l2 = _rot_half(0, a, x, y, z, w, l0, l1, l2)
    a = qy * l1
    ok = ok & _exact_half(a, l1)
    x, y, z, w, l0, l1, l2 = _rot_half(1, a, x, y, z, w, l0, l1, l2)
    a = qz * l2
    ok = ok & _exact_half(a, l2)
    x, y, z, w, l0, l1, l2 = _rot_half(2, a, x, y, z, w, l0, l1, l2)
    a = qy * l1
    ok = ok & _exact_half(a, l1)
    x, y, z, w, l0, l1, l2 = _rot_half(1, a, x, y, z, w, l0, l1, l2)
    a = qx * l0
    ok = ok & _exact_half(a, l0)
    x, y, z, w, l0, l1, l2 = _rot_half(0, a, x, y, z, w, l0, l1, l2)
    if not ok:
        x, y, z, w, l0, l1, l2 = _rot(0, hx * m0, x_, y_, z_, w_, m0, m1, m2)
        x, y, z, w, l0, l1, l2 = _rot(1, hy * l1, x, y, z, w, l0, l1, l2)
        x, y, z, w, l0, l1, l2 = _rot(2, hz * l2, x, y, z, w, l0, l1, l2)
        x, y, z, w, l0, l1, l2 = _rot(1, hy * l1, x, y, z, w, l0, l1, l2)
        x, y, z, w, l0, l1, l2 = _rot(0, hx * l0, x, y, z, w, l0, l1, l2)
    inv = 1.0 / math.sqrt(x * x + y * y + z * z + w * w)
    return x * inv, y * inv, z * inv, w * inv, l0, l1, l2


@njit(inline="always")
def free_rotation_b(b, quat, Lb, inertia, h):
    """:func:`free_rotation_q` of body ``b`` in place (``quat`` (B, 4), ``Lb`` (B, 3))."""
    (quat[b, 0], quat[b, 1], quat[b, 2], quat[b, 3], Lb[b, 0], Lb[b, 1], Lb[b, 2]) = free_rotation_q(
        quat[b, 0], quat[b, 1], quat[b, 2], quat[b, 3], Lb[b, 0], Lb[b, 1], Lb[b, 2],
        inertia[b, 0], inertia[b, 1], inertia[b, 2], h)


@njit
def free_rotation(q, L, inertia, h):
    """:func:`free_rotation_q` of one body in place (``q`` (4,), ``L`` (3,), ``inertia`` (3,))."""
    q[0], q[1], q[2], q[3], L[0], L[1], L[2] = free_rotation_q(q[0], q[1], q[2], q[3], L[0], L[1], L[2],
                                                               inertia[0], inertia[1], inertia[2], h)


@njit(inline="always")
def kick_q(h, mass, fx, fy, fz, tx, ty, tz, gx, gy, gz, vx, vy, vz, l0, l1, l2,
           r00, r01, r02, r10, r11, r12, r20, r21, r22, turn):
    """Half kick over ``h`` of one body, on numbers: v += h (F / m + g) and, with ``turn``,
    L += h R^T M (``L`` body frame, ``R`` row-major); returns the new (v, L)."""
    hm = h / mass
    vx += hm * fx + h * gx
    vy += hm * fy + h * gy
    vz += hm * fz + h * gz
    if turn:
        l0 += h * (r00 * tx + r10 * ty + r20 * tz)
        l1 += h * (r01 * tx + r11 * ty + r21 * tz)
        l2 += h * (r02 * tx + r12 * ty + r22 * tz)
    return vx, vy, vz, l0, l1, l2


@njit(inline="always")
def kick_b(b, h, vel, Lb, mass, force, torque, gravity, Rm):
    """Half kick of body ``b`` over ``h``: v += h (F / m + g), Lb += h R^T M."""
    vel[b, 0], vel[b, 1], vel[b, 2], Lb[b, 0], Lb[b, 1], Lb[b, 2] = kick_q(
        h, mass[b], force[b, 0], force[b, 1], force[b, 2], torque[b, 0], torque[b, 1], torque[b, 2],
        gravity[0], gravity[1], gravity[2], vel[b, 0], vel[b, 1], vel[b, 2], Lb[b, 0], Lb[b, 1], Lb[b, 2],
        Rm[b, 0, 0], Rm[b, 0, 1], Rm[b, 0, 2], Rm[b, 1, 0], Rm[b, 1, 1], Rm[b, 1, 2], Rm[b, 2, 0], Rm[b, 2, 1],
        Rm[b, 2, 2], True)


@njit(inline="always")
def kinetic_energy(b, vel, Lb, mass, inertia):
    """Translational plus rotational kinetic energy of body ``b`` (J)."""
    ke = 0.5 * mass[b] * (vel[b, 0] ** 2 + vel[b, 1] ** 2 + vel[b, 2] ** 2)
    for k in range(3):
        ke += 0.5 * Lb[b, k] * Lb[b, k] / inertia[b, k]
    return ke


@njit(inline="always")
def normal_force(law, d, dd, R, meff, Estar, zeta, klin, py, hmax, A=0.0):
    """Normal force magnitude (N, > 0 repulsive) and the elastic part.

    d: overlap (m), dd: overlap rate (m/s, > 0 approaching), R: radius (m),
    meff: effective mass at the contact (kg), py: limiting contact pressure
    (Pa, the Thornton law only; inf: never yields), hmax: the contact's history,
    the deepest overlap it has reached (m; 0 for a new contact), A: the dissipative
    constant of the Kuwabara-Kono law (s).
    Returns (F, F_elastic, k_tangent, elastic energy (J), plastic work in this
    step (J), new hmax).
    """
    if law == 3:
        fe = klin * d
        c = 2.0 * zeta * math.sqrt(klin * meff)
        return fe + c * dd, fe, klin, 0.5 * fe * d, 0.0, hmax
    sq = math.sqrt(R * d)
    fe = 4.0 / 3.0 * Estar * sq * d
    kt = 2.0 * Estar * sq  # S_n = dF/dd
    if law == 0:
        return fe, fe, kt, 0.4 * fe * d, 0.0, hmax
    if law == 4:
        return thornton_force(d, R, Estar, py, hmax, fe, kt)
    if law == 5:  # Kuwabara & Kono (1987): (4/3) E* sqrt(R) (d^(3/2) + (3/2) A sqrt(d) dd), never pulling
        f = fe + kt * A * dd
        if f < 0.0:
            f = 0.0
        return f, fe, kt, 0.4 * fe * d, 0.0, hmax
    f = fe + 2.0 * zeta * math.sqrt(kt * meff) * dd
    if law == 2 and f < 0.0:
        f = 0.0
    return f, fe, kt, 0.4 * fe * d, 0.0, hmax


@njit(inline="always")
def _thornton_plastic_work(dm, R, Estar, py, dy, fy):
    """Energy dissipated plastically by a Thornton contact loaded to ``dm`` >= ``dy`` (J):
    the loading work minus what the elastic unloading from ``dm`` returns."""
    x = dm - dy
    fm = fy + math.pi * py * R * x
    u = 0.75 * fm / (Estar * math.sqrt(R * dm))  # dm - d_p
    return 0.4 * fy * dy + fy * x + 0.5 * math.pi * py * R * x * x - 0.4 * fm * u


@njit(inline="always")
def thornton_force(d, R, Estar, py, hmax, fe, kt):
    """Thornton (1997, J. Appl. Mech. 64:383) elastic-perfectly-plastic normal contact.

    Hertz (``fe``, ``kt``: its force and stiffness at ``d``) while the deepest overlap
    reached, ``hmax``, stays below the yield overlap d_y = R (pi p_y / (2 E*))^2, where
    the Hertz peak pressure reaches p_y; beyond it the loading path is linear,
    F = F_y + pi p_y R (d - d_y).  Unloading (and reloading below ``hmax``) is elastic
    Hertz with the enlarged radius R_p from the permanent overlap d_p:
    F = (4/3) E* sqrt(R_p) (d - d_p)^(3/2).  With the contact radius continuous at the
    turn, R_p (d* - d_p) = R d* (a*^2 = R d*, Thornton's eq. for R_p =
    (4 E* / 3 F*) ((2 F* + F_y) / (2 pi p_y))^(3/2)), so d* - d_p = 3 F* / (4 E* sqrt(R d*)).
    Returns what :func:`normal_force` returns.
    """
    hnew = d if d > hmax else hmax
    q = 0.5 * math.pi * py / Estar
    dy = R * q * q
    if hnew <= dy:  # never yielded: Hertz, to the last bit
        return fe, fe, kt, 0.4 * fe * d, 0.0, hnew
    fy = 4.0 / 3.0 * Estar * math.sqrt(R * dy) * dy
    fm = fy + math.pi * py * R * (hnew - dy)
    u = 0.75 * fm / (Estar * math.sqrt(R * hnew))  # d* - d_p
    wp = 0.0
    if hnew > hmax:  # the plastic work of deepening from max(hmax, d_y) to hnew
        wp = _thornton_plastic_work(hnew, R, Estar, py, dy, fy)
        if hmax > dy:
            wp -= _thornton_plastic_work(hmax, R, Estar, py, dy, fy)
    if d >= hnew:  # on the plastic loading line
        return fm, fm, 2.0 * Estar * math.sqrt(R * hnew), 0.4 * fm * u, wp, hnew
    x = d - (hnew - u)  # d - d_p
    if x <= 0.0:  # inside the permanent dent: no force
        return 0.0, 0.0, 0.0, 0.0, wp, hnew
    r = x / u
    f = fm * r * math.sqrt(r)
    return f, f, 2.0 * Estar * math.sqrt(R * hnew * r), 0.4 * f * x, wp, hnew


@njit(inline="always")
def tangential_force(law, sx, sy, sz, vtx, vty, vtz, nx, ny, nz, fn, mu, zeta, meff, Gstar, klin,
                     R, d, dt, dd):
    """Mindlin tangential spring with history, damped, capped by Coulomb friction.

    ``(sx, sy, sz)`` is the spring's stretch (m, history), ``(vtx, vty, vtz)`` the
    tangential slip velocity (m/s), ``n`` the contact normal and ``dd`` the overlap
    rate (m/s, > 0 approaching).  The stretch is kept in the tangent plane, advanced
    by ``v_t dt``, and reset to what friction allows when the contact slides.
    k_t = 8 G* sqrt(R d) (2/7 k for the linear law).

    Energy: the stored energy is 1/2 k_t |s|^2 and the dissipation of the step is the
    work the contact takes from the bodies, -F_t . v_t dt, less the change of the stored
    energy since the *previous* step, whose stiffness is k_t at the overlap d - dd dt
    (exact for the linear law).  With k_t following the overlap, 1/2 k_t |s|^2 changes
    at a fixed stretch; that change is no work of F_t, and booking it (the history's
    projection onto the new tangent plane likewise) keeps ``work = change of energy +
    dissipated``.  Measured against the stiffness of the step itself, the sum of
    1/2 (k_t,n - k_t,n-1) |s_n-1|^2 was lost from the books: in a slipping impact the
    damped normal force holds |s| = mu F_n / k_t ~ d^(-1/4) at first touch, so that sum
    grows like log(1/dt), and an apple dropped onto a belt at 2 m/s came out 8-13% high
    in dissipation, more as dt shrank.  The dissipation of one step may be negative (at
    a fixed stretch a stiffening spring stores energy no force worked for); over a
    contact it is the energy the contact took.  The force is not changed.
    Returns (ftx, fty, ftz, sx, sy, sz, stored elastic energy, energy dissipated in
    this step by damping and slip).
    """
    s2 = sx * sx + sy * sy + sz * sz  # the stretch as the previous step stored it
    sn = sx * nx + sy * ny + sz * nz  # keep the spring in the tangent plane
    sx = sx - sn * nx
    sy = sy - sn * ny
    sz = sz - sn * nz
    if mu <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    if law == 3:
        kt = 2.0 / 7.0 * klin
        kt_old = kt
    else:
        kt = 8.0 * Gstar * math.sqrt(R * d)
        d_old = d - dd * dt
        kt_old = 8.0 * Gstar * math.sqrt(R * d_old) if d_old > 0.0 else 0.0
    e_old = 0.5 * kt_old * s2
    sx += vtx * dt
    sy += vty * dt
    sz += vtz * dt
    ct = 2.0 * zeta * math.sqrt(kt * meff)
    ftx = -kt * sx - ct * vtx
    fty = -kt * sy - ct * vty
    ftz = -kt * sz - ct * vtz
    ft = math.sqrt(ftx * ftx + fty * fty + ftz * ftz)
    fmax = mu * (fn if fn > 0.0 else 0.0)
    if ft > fmax:
        scale = fmax / ft if ft > 0.0 else 0.0
        ftx *= scale
        fty *= scale
        ftz *= scale
        # the spring holds what friction allows
        sx = -ftx / kt
        sy = -fty / kt
        sz = -ftz / kt
    e_new = 0.5 * kt * (sx * sx + sy * sy + sz * sz)
    return ftx, fty, ftz, sx, sy, sz, e_new, -(ftx * vtx + fty * vty + ftz * vtz) * dt - (e_new - e_old)


@njit(inline="always")
def rolling_torque(m_roll, m_twist, wx, wy, wz, nx, ny, nz):
    """Rolling and twisting resistance of one contact with normal ``n``.

    Rolling: a constant torque ``m_roll`` = mu_r F_n R opposing the spin about
    axes in the tangent plane, w_r = w - (w . n) n (the directional
    constant-torque model, Ai et al. 2011, Powder Technol. 206:269, "model A").
    Twisting: ``m_twist`` = (3 pi / 16) mu F_n a, the full-slip torque of a
    Hertzian patch of radius a = sqrt(R d) against spin about the normal
    (Lubkin 1951; Johnson, Contact Mechanics, 1985, section 7.3); without it a
    point contact lets a fruit spin on its base for ever.  ``w`` is the spin of
    the body relative to the surface.  Returns the torque (mx, my, mz), world;
    the body's sum is capped by :func:`cap_resistance`.
    """
    wn = wx * nx + wy * ny + wz * nz
    rx = wx - wn * nx
    ry = wy - wn * ny
    rz = wz - wn * nz
    mx = my = mz = 0.0
    w = math.sqrt(rx * rx + ry * ry + rz * rz)
    if m_roll > 0.0 and w > 0.0:
        mx -= m_roll * rx / w
        my -= m_roll * ry / w
        mz -= m_roll * rz / w
    if m_twist > 0.0 and wn != 0.0:
        m = m_twist if wn > 0.0 else -m_twist
        mx -= m * nx
        my -= m * ny
        mz -= m * nz
    return mx, my, mz


@njit(inline="always")
def cap_resistance(mx, my, mz, wx, wy, wz, dt, i_min):
    """Scale a body's summed resistance torque so one step can at most stop its spin.

    |M| dt <= I_min |w| (a constant-torque model would otherwise reverse the
    spin and chatter at rest); ``dt = 0`` (a force evaluation without a step)
    is not capped.
    """
    m = math.sqrt(mx * mx + my * my + mz * mz)
    if m == 0.0 or dt <= 0.0:
        return mx, my, mz
    cap = i_min * math.sqrt(wx * wx + wy * wy + wz * wz) / dt
    if m > cap:
        f = cap / m
        return mx * f, my * f, mz * f
    return mx, my, mz


@njit(inline="always")
def contact_centroid(s0, s1, sph_force, sph_point, ox, oy, oz):
    """Force-weighted mean contact point of spheres ``s0:s1`` relative to ``(ox, oy, oz)``.

    Weights |f_x| + |f_y| + |f_z| of each sphere's contact force.  Returns (weight sum,
    px, py, pz), world frame; the point is (0, 0, 0) when nothing touches.
    """
    wsum = 0.0
    px = py = pz = 0.0
    for s in range(s0, s1):
        fs = abs(sph_force[s, 0]) + abs(sph_force[s, 1]) + abs(sph_force[s, 2])
        if fs > 0.0:
            wsum += fs
            px += fs * (sph_point[s, 0] - ox)
            py += fs * (sph_point[s, 1] - oy)
            pz += fs * (sph_point[s, 2] - oz)
    if wsum > 0.0:
        px /= wsum
        py /= wsum
        pz /= wsum
    return wsum, px, py, pz


@njit
def curvature_lookup(grid, ux, uy, uz):
    """Bilinear look-up of a (n_theta, n_phi) table over body-frame unit directions.

    Row ``i`` is the polar angle ``i pi / (n_theta - 1)`` from body z, column ``j``
    the azimuth ``j 2 pi / n_phi`` (periodic); see :mod:`msm.dem.curvature`.
    """
    i0, j0, j1, ft, fp = curvature_cell(grid.shape[0], grid.shape[1], ux, uy, uz)
    return curvature_at(grid, i0, j0, j1, ft, fp)


@njit(inline="always")
def curvature_at(grid, i0, j0, j1, ft, fp):
    """The bilinear value of ``grid`` in the cell of :func:`curvature_cell` (several tables of
    one grid at one direction share the cell and its angles)."""
    return ((1.0 - ft) * ((1.0 - fp) * grid[i0, j0] + fp * grid[i0, j1])
            + ft * ((1.0 - fp) * grid[i0 + 1, j0] + fp * grid[i0 + 1, j1]))


@njit(inline="always")
def curvature_cell(nt, nph, ux, uy, uz):
    """The cell of a body-frame unit direction on an (``nt``, ``nph``) grid of
    :func:`curvature_lookup`: rows ``i0``, ``i0 + 1``, columns ``j0``, ``j1`` and the fractions
    (ft, fp) along them."""
    c = uz
    if c > 1.0:
        c = 1.0
    elif c < -1.0:
        c = -1.0
    th = math.acos(c) * ((nt - 1) / math.pi)
    ph = math.atan2(uy, ux)
    if ph < 0.0:
        ph += 2.0 * math.pi
    ph *= nph / (2.0 * math.pi)
    i0 = int(th)
    if i0 > nt - 2:
        i0 = nt - 2
    ft = th - i0
    jf = int(ph)
    fp = ph - jf
    j0 = jf % nph
    j1 = (j0 + 1) % nph
    return i0, j0, j1, ft, fp
