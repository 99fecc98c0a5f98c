"""The numba kernels of the multi-sphere DEM: B rigid bodies against P planes.

State is a struct of arrays (STYLE.md): bodies (position, quaternion,
velocity, body-frame angular momentum) and one flat table of all sub-spheres
indexed by body (``sph_first`` is a CSR offset array: body ``b`` owns spheres
``sph_first[b]:sph_first[b+1]``).

Per step, exactly as the founding thesis writes it:

* per contact c of sub-sphere s of body p: f_psc = f_n n + f_t;
* per sub-sphere: f_ps = sum_c f_psc, M_t,ps = sum_c r_psc x f_t,psc
  (r_psc from the sphere's centre to the contact point);
* per body: f_p = sum_s f_ps, M_p = sum_s (d_ps x f_ps + M_t,ps)
  (d_ps from the centre of mass to the sphere's centre);
* a_p = f_p / m_p + g; the angular momentum follows from M_p and the
  rotation from Euler's equations in the (principal) body frame.

Integration is a kick-drift-kick leapfrog (velocity Verlet), second order in
time: translation by the usual half kicks; rotation by half kicks of the
angular momentum and a free-rotation drift by the symplectic splitting of
Dullweber, Leimkuhler & McLachlan (1997, J. Chem. Phys. 107:5840), rotations
about the principal axes x(h/2) y(h/2) z(h) y(h/2) x(h/2), which keeps the
quaternion unit and conserves energy and angular momentum of a free body.
Velocity-dependent (damping) forces use the velocity predicted at the full step.

A body whose bounding sphere is clear of every plane skips its sub-spheres
(nothing to compute; results are unchanged).

With ``merge_planes`` (``msm.drop(..., curvature=...)``) the sub-sphere contacts
of a body with a plane are merged into one Hertz contact with the true shape's
equivalent radius (:func:`merged_body_forces`, :mod:`msm.dem.curvature`).
"""
from __future__ import annotations

import math

import numpy as np

from .._jit import njit

# columns of the per (body, plane) contact parameter table
P_ESTAR, P_GSTAR, P_ZETA, P_MU, P_KLIN, P_MUR = 0, 1, 2, 3, 4, 5
N_PARAMS = 6
# columns of the per-body impact table
(I_TSTART, I_TEND, I_PEAKF, I_PEAKFT, I_MAXDEF, I_VIN, I_VOUT, I_EIN, I_EOUT,
 I_PX, I_PY, I_PZ) = range(12)
N_IMPACT = 12
# status codes
OK, BLOWUP_NAN, BLOWUP_OVERLAP, IMPACT_OVERFLOW = 0, 1, 2, 3


@njit
def quat_to_matrix(q, R):
    x, y, z, w = q[0], q[1], q[2], q[3]
    R[0, 0] = 1 - 2 * (y * y + z * z)
    R[0, 1] = 2 * (x * y - z * w)
    R[0, 2] = 2 * (x * z + y * w)
    R[1, 0] = 2 * (x * y + z * w)
    R[1, 1] = 1 - 2 * (x * x + z * z)
    R[1, 2] = 2 * (y * z - x * w)
    R[2, 0] = 2 * (x * z - y * w)
    R[2, 1] = 2 * (y * z + x * w)
    R[2, 2] = 1 - 2 * (x * x + y * y)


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
def _rotate_axis(q, L, k, angle):
    """Free rotation of the body by ``angle`` about its principal axis ``k`` (0, 1, 2).

    q <- q * (axis k, angle); the body-frame angular momentum turns the other way.
    """
    c, s = _cos_sin(0.5 * angle)
    x, y, z, w = q[0], q[1], q[2], q[3]
    cf = c * c - s * s
    sf = 2.0 * s * c
    if k == 0:
        q[0] = w * s + x * c
        q[1] = y * c + z * s
        q[2] = z * c - y * s
        q[3] = w * c - x * s
        li, lj = L[1], L[2]
        L[1] = cf * li + sf * lj
        L[2] = -sf * li + cf * lj
    elif k == 1:
        q[0] = x * c - z * s
        q[1] = w * s + y * c
        q[2] = z * c + x * s
        q[3] = w * c - y * s
        li, lj = L[2], L[0]
        L[2] = cf * li + sf * lj
        L[0] = -sf * li + cf * lj
    else:
        q[0] = x * c + y * s
        q[1] = y * c - x * s
        q[2] = w * s + z * c
        q[3] = w * c - z * s
        li, lj = L[0], L[1]
        L[0] = cf * li + sf * lj
        L[1] = -sf * li + cf * lj


@njit
def free_rotation(q, L, inertia, h):
    """DLM splitting for one body over time ``h``: x(h/2) y(h/2) z(h) y(h/2) x(h/2)."""
    hx = 0.5 * h / inertia[0]
    hy = 0.5 * h / inertia[1]
    hz = h / inertia[2]
    _rotate_axis(q, L, 0, hx * L[0])
    _rotate_axis(q, L, 1, hy * L[1])
    _rotate_axis(q, L, 2, hz * L[2])
    _rotate_axis(q, L, 1, hy * L[1])
    _rotate_axis(q, L, 0, hx * L[0])
    inv = 1.0 / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    for a in range(4):
        q[a] *= inv


@njit(inline="always")
def normal_force(law, d, dd, R, meff, Estar, zeta, klin):
    """Normal force magnitude (N, > 0 repulsive) and the elastic part.

    d: overlap (m), dd: overlap rate (m/s, > 0 approaching), R: radius (m),
    meff: effective mass at the contact (kg).  Returns (F, F_elastic, k_tangent).
    """
    if law == 3:
        fe = klin * d
        c = 2.0 * zeta * math.sqrt(klin * meff)
        return fe + c * dd, fe, klin
    sq = math.sqrt(R * d)
    fe = 4.0 / 3.0 * Estar * sq * d
    kt = 2.0 * Estar * sq  # S_n = dF/dd
    if law == 0:
        return fe, fe, kt
    f = fe + 2.0 * zeta * math.sqrt(kt * meff) * dd
    if law == 2 and f < 0.0:
        f = 0.0
    return f, fe, kt


@njit(inline="always")
def tangential_force(law, sx, sy, sz, vtx, vty, vtz, nx, ny, nz, fn, mu, zeta, meff, Gstar, klin,
                     R, d, dt):
    """Mindlin tangential spring with history, damped, capped by Coulomb friction.

    ``(sx, sy, sz)`` is the spring's stretch (m, history), ``(vtx, vty, vtz)`` the
    tangential slip velocity (m/s) and ``n`` the contact normal.  The stretch is
    kept in the tangent plane, advanced by ``v_t dt``, and reset to what friction
    allows when the contact slides.  k_t = 8 G* sqrt(R d) (2/7 k for the linear law).
    Returns (ftx, fty, ftz, sx, sy, sz, stored elastic energy, energy dissipated in
    this step by damping and slip).  Used by the drop and the scene kernels alike.
    """
    sn = sx * nx + sy * ny + sz * nz  # keep the spring in the tangent plane
    sx = sx - sn * nx
    sy = sy - sn * ny
    sz = sz - sn * nz
    if mu <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    if law == 3:
        kt = 2.0 / 7.0 * klin
    else:
        kt = 8.0 * Gstar * math.sqrt(R * d)
    e_old = 0.5 * kt * (sx * sx + sy * sy + sz * sz)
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
def store_wrench(force, torque, b, fx, fy, fz, tx, ty, tz, out, wx, wy, wz, dt, i_min):
    """Write body ``b``'s force and torque, the torque plus its capped resistance (``out[8:11]``)."""
    mrx, mry, mrz = cap_resistance(out[8], out[9], out[10], wx, wy, wz, dt, i_min)
    force[b, 0] = fx
    force[b, 1] = fy
    force[b, 2] = fz
    torque[b, 0] = tx + mrx
    torque[b, 1] = ty + mry
    torque[b, 2] = tz + mrz


@njit(inline="always")
def contact_point_motion(b, ax, ay, az, nx, ny, nz, vel, wx, wy, wz, R, imass, iix, iiy, iiz):
    """Velocity of a body's contact point and its effective mass along the normal.

    ``a`` (world, m) runs from the centre of mass to the contact point, ``n`` is the
    contact normal, ``w`` the body's angular velocity (world).  Returns (vx, vy, vz, vn,
    m*) with m* = 1 / (1/m + u . I^-1 u), u = R^T (a x n) in the principal frame.
    """
    vx = vel[b, 0] + wy * az - wz * ay
    vy = vel[b, 1] + wz * ax - wx * az
    vz = vel[b, 2] + wx * ay - wy * ax
    vn = vx * nx + vy * ny + vz * nz
    ux = ay * nz - az * ny
    uy = az * nx - ax * nz
    uz = ax * ny - ay * nx
    ubx = R[0, 0] * ux + R[1, 0] * uy + R[2, 0] * uz
    uby = R[0, 1] * ux + R[1, 1] * uy + R[2, 1] * uz
    ubz = R[0, 2] * ux + R[1, 2] * uy + R[2, 2] * uz
    meff = 1.0 / (imass + ubx * ubx * iix + uby * uby * iiy + ubz * ubz * iiz)
    return vx, vy, vz, vn, meff


@njit
def body_forces(b, law, pos, quat, vel, Lb, mass, inertia, sph_first, sph_off, sph_rad,
                pl_point, pl_normal, params, shear, dt, R, force, torque, sph_force,
                sph_point, out):
    """Contact forces on body ``b`` from all planes; returns nothing, fills arrays.

    ``R`` (3, 3) must hold the rotation matrix of ``quat[b]`` (the caller has it).

    force, torque: (B, 3) world; sph_force, sph_point: (S, 3) per sub-sphere
    (force on the sphere and its last contact point); out: (8 + 2 P,) running
    per-body totals: [normal force, tangential x, y, z, max overlap, elastic
    energy, any contact, max overlap fraction, then the summed rolling and
    twisting resistance torque (x, y, z; N m)].
    """
    # angular velocity, world: R (L / I)
    iix = 1.0 / inertia[b, 0]
    iiy = 1.0 / inertia[b, 1]
    iiz = 1.0 / inertia[b, 2]
    imass = 1.0 / mass[b]
    i_min = min(inertia[b, 0], min(inertia[b, 1], inertia[b, 2]))
    wbx = Lb[b, 0] * iix
    wby = Lb[b, 1] * iiy
    wbz = Lb[b, 2] * iiz
    wx = R[0, 0] * wbx + R[0, 1] * wby + R[0, 2] * wbz
    wy = R[1, 0] * wbx + R[1, 1] * wby + R[1, 2] * wbz
    wz = R[2, 0] * wbx + R[2, 1] * wby + R[2, 2] * wbz
    fx = fy = fz = 0.0
    tx = ty = tz = 0.0
    P = pl_point.shape[0]
    for s in range(sph_first[b], sph_first[b + 1]):
        # d_ps: centre of mass -> sphere centre, world
        dx = R[0, 0] * sph_off[s, 0] + R[0, 1] * sph_off[s, 1] + R[0, 2] * sph_off[s, 2]
        dy = R[1, 0] * sph_off[s, 0] + R[1, 1] * sph_off[s, 1] + R[1, 2] * sph_off[s, 2]
        dz = R[2, 0] * sph_off[s, 0] + R[2, 1] * sph_off[s, 1] + R[2, 2] * sph_off[s, 2]
        cx = pos[b, 0] + dx
        cy = pos[b, 1] + dy
        cz = pos[b, 2] + dz
        rad = sph_rad[s]
        fsx = fsy = fsz = 0.0  # f_ps
        msx = msy = msz = 0.0  # M_t,ps
        for p in range(P):
            nx, ny, nz = pl_normal[p, 0], pl_normal[p, 1], pl_normal[p, 2]
            gap = (cx - pl_point[p, 0]) * nx + (cy - pl_point[p, 1]) * ny + (cz - pl_point[p, 2]) * nz
            d = rad - gap
            if d <= 0.0:
                shear[s, p, 0] = 0.0
                shear[s, p, 1] = 0.0
                shear[s, p, 2] = 0.0
                continue
            # r_psc: sphere centre -> contact point (on the plane)
            rc = -gap
            rx, ry, rz = rc * nx, rc * ny, rc * nz
            ax, ay, az = dx + rx, dy + ry, dz + rz  # centre of mass -> contact point
            # velocity of the contact point, effective mass at it
            vx, vy, vz, vn, meff = contact_point_motion(b, ax, ay, az, nx, ny, nz, vel, wx, wy, wz, R,
                                                        imass, iix, iiy, iiz)
            dd = -vn
            Estar = params[b, p, P_ESTAR]
            zeta = params[b, p, P_ZETA]
            fn, fe, kn = normal_force(law, d, dd, rad, meff, Estar, zeta, params[b, p, P_KLIN])
            # tangential: Mindlin spring with history, Coulomb cap
            ftx, fty, ftz, sx, sy, sz, et, _ = tangential_force(
                law, shear[s, p, 0], shear[s, p, 1], shear[s, p, 2], vx - vn * nx, vy - vn * ny,
                vz - vn * nz, nx, ny, nz, fn, params[b, p, P_MU], zeta, meff, params[b, p, P_GSTAR],
                params[b, p, P_KLIN], rad, d, dt)
            out[5] += et
            shear[s, p, 0] = sx
            shear[s, p, 1] = sy
            shear[s, p, 2] = sz
            fsx += fn * nx + ftx
            fsy += fn * ny + fty
            fsz += fn * nz + ftz
            msx += ry * ftz - rz * fty
            msy += rz * ftx - rx * ftz
            msz += rx * fty - ry * ftx
            if fn > 0.0:  # rolling and twisting resistance, summed over contacts (capped below)
                mrx, mry, mrz = rolling_torque(params[b, p, P_MUR] * fn * rad,
                                               0.1875 * math.pi * params[b, p, P_MU] * fn * math.sqrt(rad * d),
                                               wx, wy, wz, nx, ny, nz)
                out[8] += mrx
                out[9] += mry
                out[10] += mrz
            out[0] += fn
            out[1] += ftx
            out[2] += fty
            out[3] += ftz
            if d > out[4]:
                out[4] = d
            if d / rad > out[7]:
                out[7] = d / rad
            if law == 3:
                out[5] += 0.5 * fe * d
            else:
                out[5] += 0.4 * fe * d
            out[6] = 1.0
            sph_point[s, 0] = cx - gap * nx
            sph_point[s, 1] = cy - gap * ny
            sph_point[s, 2] = cz - gap * nz
        sph_force[s, 0] = fsx
        sph_force[s, 1] = fsy
        sph_force[s, 2] = fsz
        fx += fsx
        fy += fsy
        fz += fsz
        tx += dy * fsz - dz * fsy + msx
        ty += dz * fsx - dx * fsz + msy
        tz += dx * fsy - dy * fsx + msz
    store_wrench(force, torque, b, fx, fy, fz, tx, ty, tz, out, wx, wy, wz, dt, i_min)


@njit
def curvature_lookup(grid, ux, uy, uz):
    """Bilinear look-up of a (n_theta, n_phi) table over body-frame unit directions.

    Row ``i`` is the polar angle ``i pi / (n_theta - 1)`` from body z, column ``j``
    the azimuth ``j 2 pi / n_phi`` (periodic); see :mod:`msm.dem.curvature`.
    """
    nt = grid.shape[0]
    nph = grid.shape[1]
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
    return ((1.0 - ft) * ((1.0 - fp) * grid[i0, j0] + fp * grid[i0, j1])
            + ft * ((1.0 - fp) * grid[i0 + 1, j0] + fp * grid[i0 + 1, j1]))


@njit
def merged_body_forces(b, law, pos, quat, vel, Lb, mass, inertia, sph_first, sph_off, sph_rad,
                       pl_point, pl_normal, params, shear, dt, R, force, torque, sph_force,
                       sph_point, out, curv, curv_state):
    """Like :func:`body_forces`, with the curvature correction (msm.dem.curvature).

    All sub-sphere contacts of body ``b`` with plane ``p`` are merged into one
    Hertz contact: overlap = the deepest sub-sphere overlap, at that sphere's
    contact point (so that the merged force derives from the potential of the
    deepest overlap: an elastic bounce conserves energy; a centroid would not),
    radius = ``curvature_lookup(curv[b, 0], u)`` with ``u`` the body-frame outward
    normal of the contact (-n).  ``curv`` (B, K, n_theta, n_phi): K = 1, the
    radius only; K = 4, also the true shape's support point (body frame, m) in
    ``curv[b, 1:4]``: then the overlap is that point's depth below the plane and
    the force acts there, so the plane contact is the true shape's (the spheres
    only book the force), energy-conserving with a 5 degree table.  The tangential spring of that contact lives in
    ``shear[sph_first[b], p]``.  The radius is looked up when the contact opens and
    held in ``curv_state[b, p]`` (m; 0 = no contact) until it closes, so the
    contact is one Hertz spring for the whole impact (a radius following the
    rotation would make the force non-conservative).  The merged force is booked on the deepest
    sphere (``sph_force``, with the merged point in ``sph_point``).
    """
    iix = 1.0 / inertia[b, 0]
    iiy = 1.0 / inertia[b, 1]
    iiz = 1.0 / inertia[b, 2]
    imass = 1.0 / mass[b]
    i_min = min(inertia[b, 0], min(inertia[b, 1], inertia[b, 2]))
    wbx = Lb[b, 0] * iix
    wby = Lb[b, 1] * iiy
    wbz = Lb[b, 2] * iiz
    wx = R[0, 0] * wbx + R[0, 1] * wby + R[0, 2] * wbz
    wy = R[1, 0] * wbx + R[1, 1] * wby + R[1, 2] * wbz
    wz = R[2, 0] * wbx + R[2, 1] * wby + R[2, 2] * wbz
    for s in range(sph_first[b], sph_first[b + 1]):
        sph_force[s, 0] = 0.0
        sph_force[s, 1] = 0.0
        sph_force[s, 2] = 0.0
    fx = fy = fz = 0.0
    tx = ty = tz = 0.0
    s0 = sph_first[b]
    P = pl_point.shape[0]
    for p in range(P):
        nx, ny, nz = pl_normal[p, 0], pl_normal[p, 1], pl_normal[p, 2]
        dmax = 0.0
        sdeep = -1
        px = py = pz = 0.0
        for s in range(sph_first[b], sph_first[b + 1]):
            dx = R[0, 0] * sph_off[s, 0] + R[0, 1] * sph_off[s, 1] + R[0, 2] * sph_off[s, 2]
            dy = R[1, 0] * sph_off[s, 0] + R[1, 1] * sph_off[s, 1] + R[1, 2] * sph_off[s, 2]
            dz = R[2, 0] * sph_off[s, 0] + R[2, 1] * sph_off[s, 1] + R[2, 2] * sph_off[s, 2]
            cx = pos[b, 0] + dx
            cy = pos[b, 1] + dy
            cz = pos[b, 2] + dz
            gap = (cx - pl_point[p, 0]) * nx + (cy - pl_point[p, 1]) * ny + (cz - pl_point[p, 2]) * nz
            d = sph_rad[s] - gap
            if d <= 0.0:
                continue
            if d > dmax:
                dmax = d
                sdeep = s
                px = cx - gap * nx
                py = cy - gap * ny
                pz = cz - gap * nz
            # with the true shape's support point (K >= 4) the spheres do not touch the plane;
            # a fitted sphere that protrudes past the true surface must not trip the overlap check
            if curv.shape[1] < 4 and d / sph_rad[s] > out[7]:
                out[7] = d / sph_rad[s]
        # outward normal of the body at the contact, body frame: R^T (-n)
        ubn0 = -(R[0, 0] * nx + R[1, 0] * ny + R[2, 0] * nz)
        ubn1 = -(R[0, 1] * nx + R[1, 1] * ny + R[2, 1] * nz)
        ubn2 = -(R[0, 2] * nx + R[1, 2] * ny + R[2, 2] * nz)
        if curv.shape[1] >= 4:
            # the true shape's support point at this normal (body frame): its gap is the
            # overlap and the force acts there (the force then derives from a potential)
            qx = curvature_lookup(curv[b, 1], ubn0, ubn1, ubn2)
            qy = curvature_lookup(curv[b, 2], ubn0, ubn1, ubn2)
            qz = curvature_lookup(curv[b, 3], ubn0, ubn1, ubn2)
            px = pos[b, 0] + R[0, 0] * qx + R[0, 1] * qy + R[0, 2] * qz
            py = pos[b, 1] + R[1, 0] * qx + R[1, 1] * qy + R[1, 2] * qz
            pz = pos[b, 2] + R[2, 0] * qx + R[2, 1] * qy + R[2, 2] * qz
            gq = (px - pl_point[p, 0]) * nx + (py - pl_point[p, 1]) * ny + (pz - pl_point[p, 2]) * nz
            dmax = -gq
            px -= gq * nx
            py -= gq * ny
            pz -= gq * nz
            if sdeep < 0:
                sdeep = s0
        if dmax <= 0.0:
            curv_state[b, p] = 0.0
            shear[s0, p, 0] = 0.0
            shear[s0, p, 1] = 0.0
            shear[s0, p, 2] = 0.0
            continue
        ax, ay, az = px - pos[b, 0], py - pos[b, 1], pz - pos[b, 2]  # centre of mass -> contact point
        vx, vy, vz, vn, meff = contact_point_motion(b, ax, ay, az, nx, ny, nz, vel, wx, wy, wz, R,
                                                    imass, iix, iiy, iiz)
        dd = -vn
        rad = curv_state[b, p]
        if rad <= 0.0:
            rad = curvature_lookup(curv[b, 0], ubn0, ubn1, ubn2)
            curv_state[b, p] = rad
        if dmax / rad > out[7]:
            out[7] = dmax / rad
        Estar = params[b, p, P_ESTAR]
        zeta = params[b, p, P_ZETA]
        fn, fe, kn = normal_force(law, dmax, dd, rad, meff, Estar, zeta, params[b, p, P_KLIN])
        ftx, fty, ftz, sx, sy, sz, et, _ = tangential_force(
            law, shear[s0, p, 0], shear[s0, p, 1], shear[s0, p, 2], vx - vn * nx, vy - vn * ny,
            vz - vn * nz, nx, ny, nz, fn, params[b, p, P_MU], zeta, meff, params[b, p, P_GSTAR],
            params[b, p, P_KLIN], rad, dmax, dt)
        out[5] += et
        shear[s0, p, 0] = sx
        shear[s0, p, 1] = sy
        shear[s0, p, 2] = sz
        cfx = fn * nx + ftx
        cfy = fn * ny + fty
        cfz = fn * nz + ftz
        fx += cfx
        fy += cfy
        fz += cfz
        if fn > 0.0:
            mrx, mry, mrz = rolling_torque(params[b, p, P_MUR] * fn * rad,
                                           0.1875 * math.pi * params[b, p, P_MU] * fn * math.sqrt(rad * dmax),
                                           wx, wy, wz, nx, ny, nz)
            out[8] += mrx
            out[9] += mry
            out[10] += mrz
        tx += ay * cfz - az * cfy
        ty += az * cfx - ax * cfz
        tz += ax * cfy - ay * cfx
        sph_force[sdeep, 0] += cfx
        sph_force[sdeep, 1] += cfy
        sph_force[sdeep, 2] += cfz
        sph_point[sdeep, 0] = px
        sph_point[sdeep, 1] = py
        sph_point[sdeep, 2] = pz
        out[0] += fn
        out[1] += ftx
        out[2] += fty
        out[3] += ftz
        if dmax > out[4]:
            out[4] = dmax
        if law == 3:
            out[5] += 0.5 * fe * dmax
        else:
            out[5] += 0.4 * fe * dmax
        out[6] = 1.0
    store_wrench(force, torque, b, fx, fy, fz, tx, ty, tz, out, wx, wy, wz, dt, i_min)


@njit
def _clear_of_planes(b, pos, bound_r, pl_point, pl_normal):
    """True when the body's bounding sphere touches no plane: no sub-sphere can."""
    for p in range(pl_point.shape[0]):
        gap = ((pos[b, 0] - pl_point[p, 0]) * pl_normal[p, 0] + (pos[b, 1] - pl_point[p, 1]) * pl_normal[p, 1]
               + (pos[b, 2] - pl_point[p, 2]) * pl_normal[p, 2])
        if gap < bound_r[b]:
            return False
    return True


@njit
def _kick(b, h, vel, Lb, mass, force, torque, gravity, R):
    hm = h / mass[b]
    vel[b, 0] += hm * force[b, 0] + h * gravity[0]
    vel[b, 1] += hm * force[b, 1] + h * gravity[1]
    vel[b, 2] += hm * force[b, 2] + h * gravity[2]
    # torque into the body frame: R^T M
    Lb[b, 0] += h * (R[0, 0] * torque[b, 0] + R[1, 0] * torque[b, 1] + R[2, 0] * torque[b, 2])
    Lb[b, 1] += h * (R[0, 1] * torque[b, 0] + R[1, 1] * torque[b, 1] + R[2, 1] * torque[b, 2])
    Lb[b, 2] += h * (R[0, 2] * torque[b, 0] + R[1, 2] * torque[b, 1] + R[2, 2] * torque[b, 2])


@njit
def kinetic_energy(b, vel, Lb, mass, inertia):
    ke = 0.5 * mass[b] * (vel[b, 0] ** 2 + vel[b, 1] ** 2 + vel[b, 2] ** 2)
    for k in range(3):
        ke += 0.5 * Lb[b, k] * Lb[b, k] / inertia[b, k]
    return ke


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
def run_steps(n_steps, stride, t0, dt, law, gravity,
              pos, quat, vel, Lb, mass, inertia, bound_r,
              sph_first, sph_off, sph_rad, pl_point, pl_normal, params, shear,
              force, torque, sph_force, sph_point, max_overlap_frac, gap_steps,
              # impact tracking, carried between calls
              imp_state, impacts, n_impacts, pe_ref,
              # recording
              rec_time, rec_pos, rec_quat, rec_vel, rec_w, rec_fn, rec_ft, rec_def, rec_ke,
              rec_el, rec_pe, rec_sforce, rec_spoint, record_contacts, skip_far,
              merge_planes, curv, curv_state):
    """Advance all bodies ``n_steps`` steps of ``dt`` (s); record every ``stride`` steps.

    Recording row ``k`` holds the state after step ``(k + 1) * stride``.
    ``imp_state`` (B, 8), carried between calls: [impact open, free steps since the
    last touch, open impact index, t of last touch, v_n before contact, mechanical
    energy before contact, overlap of the previous step, normal force of the previous step];
    ``impacts`` (B, cap, N_IMPACT), ``n_impacts`` (B,).
    ``force``/``torque`` (B, 3) hold the forces of the current state on entry
    and on exit.  ``skip_far``: skip the sub-spheres of bodies whose bounding
    sphere touches no plane (exact; off only to measure what it saves).
    ``merge_planes``: use :func:`merged_body_forces` (the curvature correction)
    with the (B, n_theta, n_phi) radius tables ``curv`` and the (B, P) radii of the
    open contacts ``curv_state`` (carried between calls); otherwise both are unused.
    Returns (status, steps done).
    """
    B = pos.shape[0]
    R = np.empty((3, 3))
    out = np.zeros(11)
    v_half = np.empty(3)
    L_half = np.empty(3)
    nrec = 0
    countdown = stride  # steps until the next recorded frame
    for step in range(n_steps):
        t = t0 + (step + 1) * dt
        record = countdown == 1
        for b in range(B):
            quat_to_matrix(quat[b], R)
            _kick(b, 0.5 * dt, vel, Lb, mass, force, torque, gravity, R)
            pos[b, 0] += dt * vel[b, 0]
            pos[b, 1] += dt * vel[b, 1]
            pos[b, 2] += dt * vel[b, 2]
            free_rotation(quat[b], Lb[b], inertia[b], dt)
            quat_to_matrix(quat[b], R)  # the pose at the end of the step, for forces and kick
            for k in range(out.shape[0]):
                out[k] = 0.0
            if skip_far and _clear_of_planes(b, pos, bound_r, pl_point, pl_normal):
                for k in range(3):
                    force[b, k] = 0.0
                    torque[b, k] = 0.0
                for s in range(sph_first[b], sph_first[b + 1]):
                    for p in range(pl_point.shape[0]):
                        shear[s, p, 0] = 0.0
                        shear[s, p, 1] = 0.0
                        shear[s, p, 2] = 0.0
                    sph_force[s, 0] = 0.0
                    sph_force[s, 1] = 0.0
                    sph_force[s, 2] = 0.0
            else:
                # velocity-dependent forces see the velocity predicted at the full step
                # (half-step velocity plus half a kick of the previous forces), which keeps
                # the damped contact second order
                for k in range(3):
                    v_half[k] = vel[b, k]
                    L_half[k] = Lb[b, k]
                _kick(b, 0.5 * dt, vel, Lb, mass, force, torque, gravity, R)
                if merge_planes:
                    merged_body_forces(b, law, pos, quat, vel, Lb, mass, inertia, sph_first, sph_off,
                                       sph_rad, pl_point, pl_normal, params, shear, dt, R, force, torque,
                                       sph_force, sph_point, out, curv, curv_state)
                else:
                    body_forces(b, law, pos, quat, vel, Lb, mass, inertia, sph_first, sph_off, sph_rad,
                                pl_point, pl_normal, params, shear, dt, R, force, torque, sph_force,
                                sph_point, out)
                for k in range(3):
                    vel[b, k] = v_half[k]
                    Lb[b, k] = L_half[k]
            _kick(b, 0.5 * dt, vel, Lb, mass, force, torque, gravity, R)
            # ---- checks
            if not (math.isfinite(pos[b, 0]) and math.isfinite(pos[b, 1]) and math.isfinite(pos[b, 2])
                    and math.isfinite(vel[b, 2])):
                return BLOWUP_NAN, step + 1
            if out[7] > max_overlap_frac:
                return BLOWUP_OVERLAP, step + 1
            # ---- impact tracking (per step, so peaks are exact to the step)
            touching = out[6] > 0.0
            if touching:
                ft = math.sqrt(out[1] ** 2 + out[2] ** 2 + out[3] ** 2)
                if imp_state[b, 0] == 0.0:  # a new impact starts
                    k = int(n_impacts[b])
                    if k >= impacts.shape[1]:
                        return IMPACT_OVERFLOW, step + 1
                    n_impacts[b] += 1
                    imp_state[b, 0] = 1.0
                    imp_state[b, 2] = k
                    # the overlap crossed zero inside this step: interpolate with the approach speed
                    vin = -imp_state[b, 4]
                    frac = out[4] / (vin * dt) if vin > 0.0 else 1.0
                    impacts[b, k, I_TSTART] = t - dt * min(frac, 1.0)
                    impacts[b, k, I_PEAKF] = 0.0
                    impacts[b, k, I_PEAKFT] = 0.0
                    impacts[b, k, I_MAXDEF] = 0.0
                    # velocity and energy before this step's contact: from the recorded pre-step values
                    impacts[b, k, I_VIN] = imp_state[b, 4]
                    impacts[b, k, I_EIN] = imp_state[b, 5]
                k = int(imp_state[b, 2])
                imp_state[b, 1] = 0.0
                imp_state[b, 3] = t
                if out[0] > impacts[b, k, I_PEAKF]:
                    impacts[b, k, I_PEAKF] = out[0]
                    # impact point: mean contact point of the spheres in contact, body frame
                    wsum, px, py, pz = contact_centroid(sph_first[b], sph_first[b + 1], sph_force,
                                                        sph_point, pos[b, 0], pos[b, 1], pos[b, 2])
                    if wsum > 0.0:
                        impacts[b, k, I_PX] = R[0, 0] * px + R[1, 0] * py + R[2, 0] * pz
                        impacts[b, k, I_PY] = R[0, 1] * px + R[1, 1] * py + R[2, 1] * pz
                        impacts[b, k, I_PZ] = R[0, 2] * px + R[1, 2] * py + R[2, 2] * pz
                if ft > impacts[b, k, I_PEAKFT]:
                    impacts[b, k, I_PEAKFT] = ft
                if out[4] > impacts[b, k, I_MAXDEF]:
                    impacts[b, k, I_MAXDEF] = out[4]
            # mechanical energy and normal velocity now (for the next impact's start / this one's end)
            e_mech = (kinetic_energy(b, vel, Lb, mass, inertia)
                      - mass[b] * (gravity[0] * (pos[b, 0] - pe_ref[b, 0]) + gravity[1] * (pos[b, 1] - pe_ref[b, 1])
                                   + gravity[2] * (pos[b, 2] - pe_ref[b, 2])))
            vn_now = (vel[b, 0] * pl_normal[0, 0] + vel[b, 1] * pl_normal[0, 1] + vel[b, 2] * pl_normal[0, 2])
            # the contact time is the time the normal force is positive (what a force plate sees):
            # its end is interpolated where the force crosses zero
            if imp_state[b, 0] == 1.0:
                k = int(imp_state[b, 2])
                fprev = imp_state[b, 7]
                if out[0] > 0.0:
                    impacts[b, k, I_TEND] = t
                elif fprev > 0.0:
                    if touching:  # the force fell to zero inside the overlap: linear in F
                        impacts[b, k, I_TEND] = t - dt + dt * fprev / (fprev - out[0])
                    else:         # the overlap closed: interpolate it with the separation speed
                        frac = imp_state[b, 6] / (vn_now * dt) if vn_now > 0.0 else 1.0
                        impacts[b, k, I_TEND] = t - dt + dt * min(frac, 1.0)
            imp_state[b, 7] = out[0]
            imp_state[b, 6] = out[4]
            if not touching:
                if imp_state[b, 0] == 1.0:
                    imp_state[b, 1] += 1.0
                    k = int(imp_state[b, 2])
                    if imp_state[b, 1] >= gap_steps:
                        imp_state[b, 0] = 0.0
                imp_state[b, 4] = vn_now
                imp_state[b, 5] = e_mech
            elif out[0] != 0.0:  # the rebound is read where the last contact force acts
                impacts[b, int(imp_state[b, 2]), I_VOUT] = vn_now
                impacts[b, int(imp_state[b, 2]), I_EOUT] = e_mech
            # ---- recording
            if record:
                r = nrec
                rec_pos[r, b, 0] = pos[b, 0]
                rec_pos[r, b, 1] = pos[b, 1]
                rec_pos[r, b, 2] = pos[b, 2]
                for k in range(4):
                    rec_quat[r, b, k] = quat[b, k]
                for k in range(3):
                    rec_vel[r, b, k] = vel[b, k]
                wbx = Lb[b, 0] / inertia[b, 0]
                wby = Lb[b, 1] / inertia[b, 1]
                wbz = Lb[b, 2] / inertia[b, 2]
                for k in range(3):
                    rec_w[r, b, k] = R[k, 0] * wbx + R[k, 1] * wby + R[k, 2] * wbz
                rec_fn[r, b] = out[0]
                rec_ft[r, b] = math.sqrt(out[1] ** 2 + out[2] ** 2 + out[3] ** 2)
                rec_def[r, b] = out[4]
                rec_ke[r, b] = kinetic_energy(b, vel, Lb, mass, inertia)
                rec_el[r, b] = out[5]
                rec_pe[r, b] = -mass[b] * (gravity[0] * (pos[b, 0] - pe_ref[b, 0]) + gravity[1] * (pos[b, 1] - pe_ref[b, 1])
                                           + gravity[2] * (pos[b, 2] - pe_ref[b, 2]))
                if record_contacts:
                    for s in range(sph_first[b], sph_first[b + 1]):
                        for k in range(3):
                            rec_sforce[r, s, k] = sph_force[s, k]
                            rec_spoint[r, s, k] = sph_point[s, k]
        if record:
            rec_time[nrec] = t
            nrec += 1
            countdown = stride
        else:
            countdown -= 1
    return OK, n_steps


@njit
def compute_forces(law, pos, quat, vel, Lb, mass, inertia, sph_first, sph_off, sph_rad,
                   pl_point, pl_normal, params, shear, force, torque, sph_force, sph_point):
    """Forces of the current state (before the first step); the springs do not advance."""
    R = np.empty((3, 3))
    out = np.zeros(11)
    for b in range(pos.shape[0]):
        out[:] = 0.0
        quat_to_matrix(quat[b], R)
        body_forces(b, law, pos, quat, vel, Lb, mass, inertia, sph_first, sph_off, sph_rad,
                    pl_point, pl_normal, params, shear, 0.0, R, force, torque, sph_force,
                    sph_point, out)


@njit
def compute_forces_merged(law, pos, quat, vel, Lb, mass, inertia, sph_first, sph_off, sph_rad,
                          pl_point, pl_normal, params, shear, force, torque, sph_force, sph_point, curv,
                          curv_state):
    """:func:`compute_forces` with the curvature correction (:func:`merged_body_forces`)."""
    R = np.empty((3, 3))
    out = np.zeros(11)
    for b in range(pos.shape[0]):
        out[:] = 0.0
        quat_to_matrix(quat[b], R)
        merged_body_forces(b, law, pos, quat, vel, Lb, mass, inertia, sph_first, sph_off, sph_rad,
                           pl_point, pl_normal, params, shear, 0.0, R, force, torque, sph_force,
                           sph_point, out, curv, curv_state)
