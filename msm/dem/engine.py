"""The DEM engine: B rigid multi-sphere bodies, sub-sphere pairs between bodies, planes and
one (merged) triangle-mesh surface.  ``msm.drop`` (one body, one plane) and ``msm.Scene``
run this same step kernel.

State is a struct of arrays (STYLE.md): bodies (position, quaternion (x, y, z, w),
velocity, body-frame angular momentum ``Lb`` in the principal frame) and one flat table
of all sub-spheres indexed by body (``sph_first`` is a CSR offset array: body ``b`` owns
spheres ``sph_first[b]:sph_first[b+1]``).  Per step, as the founding thesis writes it:

* per contact c of sub-sphere s of body p: f_psc = f_n n + f_t;
* per sub-sphere: f_ps = sum_c f_psc, M_t,ps = sum_c r_psc x f_t,psc
  (r_psc from the sphere's centre to the contact point);
* per body: f_p = sum_s f_ps, M_p = sum_s (d_ps x f_ps + M_t,ps)
  (d_ps from the centre of mass to the sphere's centre);
* a_p = f_p / m_p + g; the angular momentum follows from M_p and the
  rotation from Euler's equations in the (principal) body frame.

Integration is a kick-drift-kick leapfrog (velocity Verlet), second order in time, with
the free rotation of Dullweber, Leimkuhler & McLachlan (1997) (:mod:`msm.dem.kernels`,
where the small contact-law helpers live too).  Velocity-dependent (damping) forces use
the velocity predicted at the full step.  The step kernel's parts live beside it: the arrays'
column layout and status codes in :mod:`msm.dem.layout` (re-exported here), a sub-sphere's
contact with a plane or the mesh and the curvature-merged plane contact in
:mod:`msm.dem.surface_contact`, the contact-event bookkeeping in :mod:`msm.dem.event_kernels`.

One step is three passes over bodies / pairs, each writing only its own rows (no
shared ``+=``; the summation order is fixed, so results do not depend on the thread
count).  The step kernel exists twice from one source (:func:`_make_steps`):
``steps_serial`` with plain loops (one thread: no parallel region per pass) and
``steps_parallel`` with ``prange``.

1. over bodies: half kick, drift, free rotation; for a body near anything
   (a plane, the mesh's candidate list or the pair list) the predicted
   full-step velocities and its sub-sphere centres;
2. over sphere pairs of the Verlet list (skipped when there are none): the pair
   force into the pair's own slot (force on ``i``, torques on ``i`` and ``j``, energies);
3. over bodies: per sub-sphere, the plane and mesh contacts and the gather of
   its pair slots (rows where it is ``i``, then rows where it is ``j``, both
   in list order) into ``f_ps``, ``M_t,ps``; the merged plane contacts of a body
   with a curvature table; the body sums; the second half kick; checks, impacts
   and recording.

A body without sphere pairs does pass 3 right after its pass 1 (it reads no
other body's rows); only bodies with pairs wait for pass 2.  The serial kernel runs every
step of a chunk in one call (:func:`_body_range` with the order of
:func:`msm.dem.scene_run.schedule`): a call per pass and step cost ~1.5 us, 2-3x the
whole step of a five-ball pile.  The hot path
indexes the (B, ...) arrays directly (no array views, no calls with array
arguments: each would cost atomic reference counts per body and step).

The effective mass of a pair contact takes both bodies' rotation into account:
1/m* = 1/m_a + (a_a x n).I_a^-1(a_a x n) + 1/m_b + (a_b x n).I_b^-1(a_b x n),
``a`` from each centre of mass to the contact point.

Curvature correction (``msm.drop(..., curvature=...)``, ``Scene.add_body(...,
curvature=...)``): a body with a table (``curv_idx[b] >= 0``) has its sub-sphere
contacts with each plane merged into one Hertz contact with the true shape's
equivalent radius (:func:`_merged_plane`, :mod:`msm.dem.curvature`); its mesh and
pair contacts stay per sub-sphere.

A body with neither pairs nor mesh candidates whose body-frame bounding box
(of its spheres, or of its true shape) is clear of every plane skips its sub-spheres
(exact: no sphere can touch).  The Verlet lists stay valid while every sphere has moved
less than ``skin / 2`` since they were built; pass 3 bounds each body's sphere
displacement after the next drift and returns ``REBUILD`` at the end of a step
before that can be exceeded.

Moving surfaces (issue 13, :mod:`msm.dem.surface_motion`): with the ``has_motion`` flag of
``motd`` the planes take the pose of each step from a table the Python layer samples per
chunk, a rigidly moving mesh likewise (met in its own frame), and every surface contact
sees the body's contact-point velocity relative to the surface point's (``V + W x x``;
a mesh's belt or roller field by its tangential part), the rolling resistance the spin
relative to the surface's; the work of the contact force on the body against the surface
velocity, ``F . v_s dt`` per step (the same predicted velocities as the dissipation), and of
the rolling and twisting resistance's couple against the surface's spin, ``M . w_s dt``, is
summed in ``work_total`` (the couple's ``-M . (w - w_s) dt`` is dissipated, as on a surface
at rest).  Without the flag none of this runs (the static path is bit-identical).  The
first force evaluation (:func:`initial_forces`) sees the surfaces at rest.

Sleeping bodies (issue 14, ``Scene.run(sleep=True)``, the ``sld`` tuple of :func:`_body_range`):
a body that has touched something with its points slower than a sleep speed for a number of
steps, while every body it touches is as quiet and no moving surface is near, stops being
integrated (position, force and contact histories frozen; pass 1 and 3 skipped, and pass 2
skips the pairs of two sleepers); its pass 3 only looks for an awake body faster than the
sleep speed among its pair contacts or a moving surface within the skin, and it wakes from
rest at the next pass 1.  Off, nothing of it runs (bit-identical).  Adaptive recording
(:func:`_end_step`): frames are written at the dense stride and kept only on the sparse
stride or when a body's contact moves.

Impacts (one bookkeeping for every body): an impact is a contact episode of the body
with anything; per impact the table holds the start and end (interpolated inside the
step with the deepest contact's overlap rate, or where the force crosses zero), peak
normal and tangential force, deepest overlap, the normal speed of the deepest contact
point at the instants of touch and separation, the centre-of-mass velocity along
``ref_normal`` and the mechanical energy before and after (all taken from the free flight
on either side of the contact, exact for the leapfrog under constant gravity; see
:func:`_impact_update`), the body's dissipated energy, and the impact point
(force-weighted contact centroid at the peak, body frame).
"""
from __future__ import annotations

import math

import numpy as np

from .._jit import njit, numba_names
from .event_kernels import _ev_add, _ev_begin, _ev_end
from .kernels import (_rot, cap_resistance, contact_centroid, curvature_at, curvature_cell,  # noqa: F401
                      curvature_lookup, free_rotation, free_rotation_b, free_rotation_q, kick_b, kick_q,
                      kinetic_energy, matrix_b, normal_force, quat_to_matrix, rolling_torque, rotation_matrix,
                      rotations, tangential_force)
from .layout import (BLOWUP_NAN, BLOWUP_OVERLAP, EVENT_FULL, I_D0, I_D1, I_EIN, I_EOUT, I_MAXDEF, I_PEAKF,
                     I_PEAKFT, I_PX, I_PY, I_PZ, I_TEND, I_TSTART, I_VIN, I_VIN_COM, I_VOUT, I_VOUT_COM,
                     IMPACT_OVERFLOW, N_EVS, N_HIST, N_OUT, N_Q, O_D, O_DDEEP, O_DISS, O_EL,
                     O_FN, O_FRAC, O_FTX, O_FTY, O_FTZ, O_RDIS, O_RWS, O_TOUCH, OK, P_ESTAR, P_GSTAR, P_KKA,
                     P_KLIN, P_MU, P_PY, P_SHARE, P_ZETA, PK_BODY, PK_MESH, PK_PLANE, Q_D, Q_DD,
                     Q_DSI, Q_DSJ, Q_ELI, Q_ELJ, Q_FN, Q_FTX, Q_FTY, Q_FTZ, REBUILD, S_D, S_DD, S_EMECH,
                     S_FN, S_FN2, S_FREE, S_INDEX, S_OPEN, S_REL, S_VN_COM, S_VROT)
from .surface_contact import (_accumulate, _add_contact, _field_velocity, _inverse_mass, _merged_planes,
                              _mesh_sphere, _resistance, _resistance_power, _surface_contact)

get_thread_id, prange = numba_names(globals(), "get_thread_id", "prange")  # numba's, bound lazily


def __getattr__(name):
    """The column names of :mod:`msm.dem.layout` the kernels here do not use, read as
    ``engine.NAME`` by the Python layer (``E.E_T0``, ``E.N_IMPACT``)."""
    from . import layout

    try:
        return getattr(layout, name)
    except AttributeError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None


@njit(inline="always")
def _move_planes(k, pl_tab, pl_point, pl_normal, pl_vel):
    """The planes' pose and surface field after local step ``k`` of a chunk, from the sampled
    motion table ``pl_tab`` (P, K, 12): point, normal, V, W (msm.dem.surface_motion)."""
    for p in range(pl_point.shape[0]):
        for c in range(3):
            pl_point[p, c] = pl_tab[p, k, c]
            pl_normal[p, c] = pl_tab[p, k, 3 + c]
        for c in range(6):
            pl_vel[p, c] = pl_tab[p, k, 6 + c]


@njit(inline="always")
def _move_mesh(k, msh_tab, msh_pose):
    """The moving mesh's pose after local step ``k`` (R row-major, origin, V, W; (18,))."""
    for c in range(18):
        msh_pose[c] = msh_tab[k, c]


@njit
def world_spheres(pos, Rm, sph_body, sph_off, sph_x):
    """Sub-sphere centres in the world frame: x_s = p_b + R_b d_s (all spheres)."""
    for s in range(sph_body.shape[0]):
        b = sph_body[s]
        for k in range(3):
            sph_x[s, k] = pos[b, k] + (Rm[b, k, 0] * sph_off[s, 0] + Rm[b, k, 1] * sph_off[s, 1]
                                       + Rm[b, k, 2] * sph_off[s, 2])


@njit(inline="always")  # (a call per pair would pass ~20 array structs: ~3x the pair's own work)
def pair_forces(k, law, dt, pairs, sph_body, body_mat, sph_x, sph_rad, pos, vel, w, Rm, inv_mass,
                inv_inertia, params, pair_shear, pair_f, pair_mi, pair_mj, pair_q):
    """Force of sphere pair ``k`` into its own slots (``pair_f``: on sphere ``i``)."""
    i = pairs[k, 0]
    j = pairs[k, 1]
    ex = sph_x[j, 0] - sph_x[i, 0]
    ey = sph_x[j, 1] - sph_x[i, 1]
    ez = sph_x[j, 2] - sph_x[i, 2]
    ri = sph_rad[i]
    rj = sph_rad[j]
    dist2 = ex * ex + ey * ey + ez * ez
    cut = ri + rj
    if dist2 >= cut * cut:
        pair_shear[k, 0] = 0.0
        pair_shear[k, 1] = 0.0
        pair_shear[k, 2] = 0.0
        pair_shear[k, 3] = 0.0
        for c in range(N_Q):
            pair_q[k, c] = 0.0
        return
    dist = math.sqrt(dist2)
    nx, ny, nz = ex / dist, ey / dist, ez / dist  # from i to j
    d = cut - dist
    bi = sph_body[i]
    bj = sph_body[j]
    # contact point: the middle of the overlap, the same point for both spheres
    li = ri - 0.5 * d
    cx = sph_x[i, 0] + li * nx
    cy = sph_x[i, 1] + li * ny
    cz = sph_x[i, 2] + li * nz
    aix, aiy, aiz = cx - pos[bi, 0], cy - pos[bi, 1], cz - pos[bi, 2]
    ajx, ajy, ajz = cx - pos[bj, 0], cy - pos[bj, 1], cz - pos[bj, 2]
    vx = (vel[bi, 0] + w[bi, 1] * aiz - w[bi, 2] * aiy) - (vel[bj, 0] + w[bj, 1] * ajz - w[bj, 2] * ajy)
    vy = (vel[bi, 1] + w[bi, 2] * aix - w[bi, 0] * aiz) - (vel[bj, 1] + w[bj, 2] * ajx - w[bj, 0] * ajz)
    vz = (vel[bi, 2] + w[bi, 0] * aiy - w[bi, 1] * aix) - (vel[bj, 2] + w[bj, 0] * ajy - w[bj, 1] * ajx)
    vn = vx * nx + vy * ny + vz * nz  # > 0 approaching
    dd = vn
    inv = 0.0
    for side in range(2):
        if side == 0:
            b, ax, ay, az = bi, aix, aiy, aiz
        else:
            b, ax, ay, az = bj, ajx, ajy, ajz
        inv += _inverse_mass(b, ax, ay, az, nx, ny, nz, Rm, inv_mass, inv_inertia)
    meff = 1.0 / inv
    mi = body_mat[bi]
    mj = body_mat[bj]
    Rc = ri * rj / (ri + rj)
    zeta = params[mi, mj, P_ZETA]
    klin = params[mi, mj, P_KLIN]
    fn, fe, _, en, wp, hd = normal_force(law, d, dd, Rc, meff, params[mi, mj, P_ESTAR], zeta, klin,
                                         params[mi, mj, P_PY], pair_shear[k, 3], params[mi, mj, P_KKA])
    ftx, fty, ftz, sx, sy, sz, et, tdiss = tangential_force(
        law, pair_shear[k, 0], pair_shear[k, 1], pair_shear[k, 2], vx - vn * nx, vy - vn * ny,
        vz - vn * nz, nx, ny, nz, fn, params[mi, mj, P_MU], zeta, meff, params[mi, mj, P_GSTAR], klin,
        Rc, d, dt, dd)
    pair_shear[k, 0] = sx
    pair_shear[k, 1] = sy
    pair_shear[k, 2] = sz
    pair_shear[k, 3] = hd
    # force on i: pushed away from j
    pair_f[k, 0] = -fn * nx + ftx
    pair_f[k, 1] = -fn * ny + fty
    pair_f[k, 2] = -fn * nz + ftz
    # M_t on sphere i: r_i x ft, r_i = li n;  on j: r_j x (-ft), r_j = -(rj - d/2) n
    lj = rj - 0.5 * d
    pair_mi[k, 0] = li * (ny * ftz - nz * fty)
    pair_mi[k, 1] = li * (nz * ftx - nx * ftz)
    pair_mi[k, 2] = li * (nx * fty - ny * ftx)
    pair_mj[k, 0] = lj * (ny * ftz - nz * fty)
    pair_mj[k, 1] = lj * (nz * ftx - nx * ftz)
    pair_mj[k, 2] = lj * (nx * fty - ny * ftx)
    el = en + et
    diss = (fn - fe) * dd * dt + wp + tdiss
    share = params[mi, mj, P_SHARE]
    pair_q[k, Q_FN] = fn
    pair_q[k, Q_FTX] = ftx
    pair_q[k, Q_FTY] = fty
    pair_q[k, Q_FTZ] = ftz
    pair_q[k, Q_D] = d
    pair_q[k, Q_ELI] = share * el
    pair_q[k, Q_ELJ] = (1.0 - share) * el
    pair_q[k, Q_DSI] = share * diss
    pair_q[k, Q_DSJ] = (1.0 - share) * diss
    pair_q[k, Q_DD] = dd


BOX_MARGIN = 1e-9  # m: a body whose bounding box clears a plane by less still computes its spheres
LEAN_MARGIN = 1e-12  # a lean body's sphere clears a plane by more than this x the coordinates' size (pass 3)


@njit(inline="always")
def _place_sphere(b, s, pos, Rm, sph_off, sph_d, sph_x):
    """Sub-sphere ``s`` of body ``b`` in the world: d_ps (centre of mass -> sphere centre) into
    ``sph_d``, the centre into ``sph_x``; returns d_ps."""
    ox, oy, oz = sph_off[s, 0], sph_off[s, 1], sph_off[s, 2]
    dx = Rm[b, 0, 0] * ox + Rm[b, 0, 1] * oy + Rm[b, 0, 2] * oz
    dy = Rm[b, 1, 0] * ox + Rm[b, 1, 1] * oy + Rm[b, 1, 2] * oz
    dz = Rm[b, 2, 0] * ox + Rm[b, 2, 1] * oy + Rm[b, 2, 2] * oz
    sph_d[s, 0] = dx
    sph_d[s, 1] = dy
    sph_d[s, 2] = dz
    sph_x[s, 0] = pos[b, 0] + dx
    sph_x[s, 1] = pos[b, 1] + dy
    sph_x[s, 2] = pos[b, 2] + dz
    return dx, dy, dz


@njit(inline="always")
def _clear_sphere(s, P, reach_pl, shear_pl, sph_force):
    """What a contact-free step leaves of sub-sphere ``s``: no history with the planes it may reach
    (bit ``p`` of ``reach_pl``), no force."""
    for p in range(P):
        if (reach_pl >> p) & 1 != 0:
            shear_pl[s, p, 0] = 0.0
            shear_pl[s, p, 1] = 0.0
            shear_pl[s, p, 2] = 0.0
            shear_pl[s, p, 3] = 0.0
    sph_force[s, 0] = 0.0
    sph_force[s, 1] = 0.0
    sph_force[s, 2] = 0.0


@njit(inline="always")
def _add_sphere(fx, fy, fz, tx, ty, tz, fsx, fsy, fsz, msx, msy, msz, dx, dy, dz):
    """The body's sums with one more sub-sphere: f_p += f_ps, M_p += d_ps x f_ps + M_t,ps (``d``
    from the centre of mass to the sphere's centre, world)."""
    return (fx + fsx, fy + fsy, fz + fsz, tx + (dy * fsz - dz * fsy + msx), ty + (dz * fsx - dx * fsz + msy),
            tz + (dx * fsy - dy * fsx + msz))


@njit(inline="always")
def _mech_energy(b, vel, Lb, mass, inertia, gravity, pos, pe_ref):
    """Kinetic plus potential energy of body ``b`` (J; potential -m g . (x - x_ref))."""
    return (kinetic_energy(b, vel, Lb, mass, inertia)
            - mass[b] * (gravity[0] * (pos[b, 0] - pe_ref[b, 0]) + gravity[1] * (pos[b, 1] - pe_ref[b, 1])
                         + gravity[2] * (pos[b, 2] - pe_ref[b, 2])))


@njit(inline="always")
def _touch_state(b, imp_state, vpred, Lb, mass, inertia, gravity, pos, pe_ref, ref_normal):
    """At the end of a step whose contact opens an impact, before its force acts (pass 3,
    before the second half kick): the free-flight normal velocity and mechanical energy."""
    imp_state[b, S_VN_COM] = (vpred[b, 0] * ref_normal[0] + vpred[b, 1] * ref_normal[1]
                              + vpred[b, 2] * ref_normal[2])
    imp_state[b, S_EMECH] = _mech_energy(b, vpred, Lb, mass, inertia, gravity, pos, pe_ref)


@njit(inline="always")
def _impact_update(b, t, dt, bout, gap_steps, imp_state, impacts, n_impacts, diss_total, bstat,
                   sph_first, sph_force, sph_point, pos, Rm, vel, vpred, Lb, mass, inertia, gravity, pe_ref,
                   ref_normal):
    """Impact bookkeeping of body ``b`` for a step where it touches or an impact is open.

    Speeds are taken at the instants of touch and separation.  Before the touch and after
    the separation the body flies free, and the leapfrog is exact for constant gravity,
    so the free flight through the step's state is the body's own path: at touch, the
    deepest contact's overlap ``d`` and rate ``dd`` (predicted, no contact force yet) give
    the rate at zero overlap, ``dd_0^2 = dd^2 - 2 a d`` (``a = -g . n``, n = ``ref_normal``)
    and the time since, ``s = (dd - dd_0) / a``; at the first step without contact force,
    the centre of mass's normal velocity ``v`` and the overlap of the last step with force
    give the height of the zero-overlap level, ``h = -d_last + dt (v - g_n dt / 2)``, and
    the speed there, ``v_0^2 = v^2 - 2 g_n h``.  A body that stays inside the overlap band
    without force (a clipped law, the overlap not increasing) is released at the force's
    zero: its rebound is the free-flight velocity taken back to that instant, and a later
    contact force starts a new impact.  The contact point's normal speed at separation is
    the centre of mass's plus the rotational part of the last step with force.  The
    mechanical energy before and after is that of the free flight on either side (it is
    constant there)."""
    touching = bout[b, O_TOUCH] > 0.0
    fn = bout[b, O_FN]
    band = touching and fn == 0.0 and bout[b, O_DDEEP] <= 0.0  # in the overlap, no force, not pressing
    gn = gravity[0] * ref_normal[0] + gravity[1] * ref_normal[1] + gravity[2] * ref_normal[2]
    if imp_state[b, S_OPEN] == 1.0 and imp_state[b, S_REL] == 1.0 and touching and fn > 0.0:
        imp_state[b, S_OPEN] = 0.0  # the released body is pressed again: a new impact
    if touching:
        ft = math.sqrt(bout[b, O_FTX] ** 2 + bout[b, O_FTY] ** 2 + bout[b, O_FTZ] ** 2)
        if imp_state[b, S_OPEN] == 0.0 and not band:
            k = int(n_impacts[b])
            if k >= impacts.shape[0]:
                bstat[b] = IMPACT_OVERFLOW
            else:
                n_impacts[b] += 1
                imp_state[b, S_OPEN] = 1.0
                imp_state[b, S_INDEX] = k
                imp_state[b, S_REL] = 0.0
                imp_state[b, S_VROT] = 0.0
                d = bout[b, O_D]
                dd = bout[b, O_DDEEP]
                if imp_state[b, S_D] > 0.0 or dd <= 0.0:  # pressed again inside the band
                    s = 0.0
                    vin = max(dd, 0.0)
                else:  # the overlap crossed zero inside this step, in free flight
                    a = -gn
                    disc = dd * dd - 2.0 * a * d
                    vin = math.sqrt(disc) if disc > 0.0 else 0.0
                    s = (dd - vin) / a if a != 0.0 else d / dd
                    s = min(max(s, 0.0), dt)
                impacts[k, b, I_TSTART] = t - s
                impacts[k, b, I_TEND] = t
                impacts[k, b, I_PEAKF] = 0.0
                impacts[k, b, I_PEAKFT] = 0.0
                impacts[k, b, I_MAXDEF] = 0.0
                impacts[k, b, I_VIN] = vin
                impacts[k, b, I_VOUT] = 0.0
                impacts[k, b, I_D0] = diss_total[b] - bout[b, O_DISS]
                impacts[k, b, I_D1] = diss_total[b]
                impacts[k, b, I_VIN_COM] = imp_state[b, S_VN_COM] - gn * s
                impacts[k, b, I_EIN] = imp_state[b, S_EMECH]
                impacts[k, b, I_VOUT_COM] = 0.0
                impacts[k, b, I_EOUT] = imp_state[b, S_EMECH]
        if imp_state[b, S_OPEN] == 1.0:
            k = int(imp_state[b, S_INDEX])
            if bout[b, O_FN] > impacts[k, b, I_PEAKF]:
                impacts[k, b, I_PEAKF] = bout[b, O_FN]
                # impact point: mean contact point of the spheres in contact, body frame
                wsum, px, py, pz = contact_centroid(sph_first[b], sph_first[b + 1], sph_force, sph_point,
                                                    pos[b, 0], pos[b, 1], pos[b, 2])
                if wsum > 0.0:
                    impacts[k, b, I_PX] = Rm[b, 0, 0] * px + Rm[b, 1, 0] * py + Rm[b, 2, 0] * pz
                    impacts[k, b, I_PY] = Rm[b, 0, 1] * px + Rm[b, 1, 1] * py + Rm[b, 2, 1] * pz
                    impacts[k, b, I_PZ] = Rm[b, 0, 2] * px + Rm[b, 1, 2] * py + Rm[b, 2, 2] * pz
            if ft > impacts[k, b, I_PEAKFT]:
                impacts[k, b, I_PEAKFT] = ft
            if bout[b, O_D] > impacts[k, b, I_MAXDEF]:
                impacts[k, b, I_MAXDEF] = bout[b, O_D]
            impacts[k, b, I_D1] = diss_total[b]
            if fn != 0.0:  # the rotational part of the contact point's normal velocity
                imp_state[b, S_VROT] = -bout[b, O_DDEEP] - (vpred[b, 0] * ref_normal[0]
                                                            + vpred[b, 1] * ref_normal[1]
                                                            + vpred[b, 2] * ref_normal[2])
    # the contact time is the time the normal force is positive (what a force plate sees):
    # its end is interpolated where the force crosses zero
    if imp_state[b, S_OPEN] == 1.0:
        k = int(imp_state[b, S_INDEX])
        fprev = imp_state[b, S_FN]
        fprev2 = imp_state[b, S_FN2]
        imp_state[b, S_FN2] = fprev  # (the caller stores this step's force in S_FN)
        if fn > 0.0:
            impacts[k, b, I_TEND] = t
        elif fprev > 0.0:
            if touching and fn == 0.0 and fprev2 > fprev:
                # a clipped force: its zero extrapolated from the last two positive forces
                impacts[k, b, I_TEND] = t - dt + dt * min(fprev / (fprev2 - fprev), 1.0)
            elif touching:  # the force fell to zero inside the overlap: linear in F
                impacts[k, b, I_TEND] = t - dt + dt * fprev / (fprev - fn)
            else:         # the overlap closed: interpolate it with the separation speed
                vsep = -imp_state[b, S_DD]
                frac = imp_state[b, S_D] / (vsep * dt) if vsep > 0.0 else 1.0
                impacts[k, b, I_TEND] = t - dt + dt * min(frac, 1.0)
        if touching and not band:
            imp_state[b, S_FREE] = 0.0
        else:  # no contact force: free flight from here
            # the rebound: at the first such step, and again when a released body leaves the band
            if imp_state[b, S_FREE] == 0.0 or (not touching and imp_state[b, S_REL] == 1.0
                                               and imp_state[b, S_D] > 0.0):
                vn = vel[b, 0] * ref_normal[0] + vel[b, 1] * ref_normal[1] + vel[b, 2] * ref_normal[2]
                h = -imp_state[b, S_D] + dt * (vn - 0.5 * dt * gn)
                if not touching and vn > 0.0 and h >= 0.0:  # back to the zero-overlap level
                    vout = math.sqrt(vn * vn - 2.0 * gn * h)
                else:  # back to the force's zero
                    vout = vn - gn * (t - impacts[k, b, I_TEND])
                impacts[k, b, I_VOUT_COM] = vout
                impacts[k, b, I_VOUT] = vout + imp_state[b, S_VROT]
                impacts[k, b, I_EOUT] = _mech_energy(b, vel, Lb, mass, inertia, gravity, pos, pe_ref)
            if touching:
                imp_state[b, S_REL] = 1.0
            imp_state[b, S_FREE] += 1.0
            if imp_state[b, S_FREE] >= gap_steps and not touching:
                imp_state[b, S_OPEN] = 0.0


@njit
def _record(b, r, bout, pos, quat, vel, Lb, mass, inertia, inv_inertia, gravity, Rm, active,
            diss_total, pe_ref, sph_first, sph_force, sph_point, rec_pos, rec_quat, rec_vel, rec_w,
            rec_fn, rec_ft, rec_def, rec_ke, rec_el, rec_pe, rec_diss, rec_sforce, rec_spoint,
            record_contacts):
    for k in range(3):
        rec_pos[r, b, k] = pos[b, k]
        rec_vel[r, b, k] = vel[b, k]
    for k in range(4):
        rec_quat[r, b, k] = quat[b, k]
    wbx = Lb[b, 0] / inertia[b, 0]
    wby = Lb[b, 1] / inertia[b, 1]
    wbz = Lb[b, 2] / inertia[b, 2]
    for k in range(3):
        rec_w[r, b, k] = Rm[b, k, 0] * wbx + Rm[b, k, 1] * wby + Rm[b, k, 2] * wbz
    rec_fn[r, b] = bout[b, O_FN]
    rec_ft[r, b] = math.sqrt(bout[b, O_FTX] ** 2 + bout[b, O_FTY] ** 2 + bout[b, O_FTZ] ** 2)
    rec_def[r, b] = bout[b, O_D]
    rec_ke[r, b] = kinetic_energy(b, vel, Lb, mass, inertia)
    rec_el[r, b] = bout[b, O_EL]
    rec_diss[r, b] = diss_total[b]
    rec_pe[r, b] = -mass[b] * (gravity[0] * (pos[b, 0] - pe_ref[b, 0])
                               + gravity[1] * (pos[b, 1] - pe_ref[b, 1])
                               + gravity[2] * (pos[b, 2] - pe_ref[b, 2]))
    if record_contacts:
        for s in range(sph_first[b], sph_first[b + 1]):
            for k in range(3):
                rec_sforce[r, s, k] = sph_force[s, k] if active[b] != 0 else 0.0
                rec_spoint[r, s, k] = sph_point[s, k]


@njit(inline="always")
def _rebuild_due(b, dt, skin, pos, quat, vel, Lb, inv_mass, inv_inertia, reach, force, torque,
                 gravity, Rm, pos_build, quat_build, sph_first, sph_off):
    """Can a sphere of body ``b`` move ``skin / 2`` from the list build within the next drift?

    Bound: |dp| + 2 r_c sin(angle / 2) + dt (|v| + r_c |w|), with v, w after the next half
    kick and r_c the largest distance of a sub-sphere's centre from the body's (the lists
    hold sub-sphere pairs and a sub-sphere's mesh candidates by centre distance, so only the
    centres' motion matters).  A cheap squared test ((a + b + c)^2 <= 3 (a^2 + b^2 + c^2))
    with ``reach`` >= r_c settles most steps without square roots, then the exact bound with
    ``reach``; only a body that bound does not clear takes r_c (reach counts the radius
    too: 0.047 against 0.012 m for a five-sphere apple, whose turning then asked for 1.6-4x
    the rebuilds).
    """
    ex = pos[b, 0] - pos_build[b, 0]
    ey = pos[b, 1] - pos_build[b, 1]
    ez = pos[b, 2] - pos_build[b, 2]
    qd = (quat[b, 0] * quat_build[b, 0] + quat[b, 1] * quat_build[b, 1]
          + quat[b, 2] * quat_build[b, 2] + quat[b, 3] * quat_build[b, 3])
    rot2 = max(0.0, 1.0 - qd * qd)
    hm = 0.5 * dt * inv_mass[b]
    vv = 0.0
    for k in range(3):
        vk = vel[b, k] + hm * force[b, k] + 0.5 * dt * gravity[k]
        vv += vk * vk
    ll = 0.0
    for k in range(3):
        lk = Lb[b, k] + 0.5 * dt * (Rm[b, 0, k] * torque[b, 0] + Rm[b, 1, k] * torque[b, 1]
                                    + Rm[b, 2, k] * torque[b, 2])
        ll += lk * lk
    iimax = max(inv_inertia[b, 0], max(inv_inertia[b, 1], inv_inertia[b, 2]))
    h = 0.5 * skin
    rr = reach[b] * reach[b]
    dp2 = ex * ex + ey * ey + ez * ez
    dt2 = dt * dt
    # a = |dp|, b = 2 reach sqrt(rot2), c = dt |v| + dt reach |L| / I_min, c^2 <= 2 (dt^2 v^2 + ...)
    if 3.0 * (dp2 + 4.0 * rr * rot2 + 2.0 * dt2 * (vv + rr * ll * iimax * iimax)) <= h * h * 0.999999:
        return False
    disp = math.sqrt(dp2) + 2.0 * reach[b] * math.sqrt(rot2)
    disp += dt * (math.sqrt(vv) + reach[b] * math.sqrt(ll) * iimax)
    if disp <= h:
        return False
    rc2 = 0.0
    for s in range(sph_first[b], sph_first[b + 1]):
        rc2 = max(rc2, sph_off[s, 0] * sph_off[s, 0] + sph_off[s, 1] * sph_off[s, 1] + sph_off[s, 2] * sph_off[s, 2])
    rc = math.sqrt(rc2)
    disp = math.sqrt(dp2) + 2.0 * rc * math.sqrt(rot2)
    disp += dt * (math.sqrt(vv) + rc * math.sqrt(ll) * iimax)
    return disp > h


@njit(inline="always")
def _rest_speed2(b, vel, Lb, inertia, reach):
    """|v|^2 + (reach |w|)^2 of body ``b`` (m^2/s^2): the squared speed bound of its points
    (sleep and adaptive recording, issue 14)."""
    w2 = (Lb[b, 0] / inertia[b, 0]) ** 2 + (Lb[b, 1] / inertia[b, 1]) ** 2 + (Lb[b, 2] / inertia[b, 2]) ** 2
    return vel[b, 0] ** 2 + vel[b, 1] ** 2 + vel[b, 2] ** 2 + reach[b] * reach[b] * w2


@njit(inline="always")
def _near_moving(b, skin, pos, Rm, box_c, box_h, pl_point, pl_normal, pl_vel, has_mesh, msh_moving, msh_vel,
                 sph_first, cand_counts):
    """Is a moving surface within ``skin`` of body ``b``: a plane whose surface field (V, W) is
    not zero within ``skin`` of the body's bounding box, or a moving mesh (rigid, or a belt or
    roller field) with candidates of the body's spheres?  Such a body may not sleep, and a
    sleeping one wakes (issue 14)."""
    bx = pos[b, 0] + Rm[b, 0, 0] * box_c[b, 0] + Rm[b, 0, 1] * box_c[b, 1] + Rm[b, 0, 2] * box_c[b, 2]
    by = pos[b, 1] + Rm[b, 1, 0] * box_c[b, 0] + Rm[b, 1, 1] * box_c[b, 1] + Rm[b, 1, 2] * box_c[b, 2]
    bz = pos[b, 2] + Rm[b, 2, 0] * box_c[b, 0] + Rm[b, 2, 1] * box_c[b, 1] + Rm[b, 2, 2] * box_c[b, 2]
    for p in range(pl_point.shape[0]):
        moving = False
        for c in range(6):
            if pl_vel[p, c] != 0.0:
                moving = True
        if not moving:
            continue
        nx, ny, nz = pl_normal[p, 0], pl_normal[p, 1], pl_normal[p, 2]
        gap = (bx - pl_point[p, 0]) * nx + (by - pl_point[p, 1]) * ny + (bz - pl_point[p, 2]) * nz
        ext = (abs(Rm[b, 0, 0] * nx + Rm[b, 1, 0] * ny + Rm[b, 2, 0] * nz) * box_h[b, 0]
               + abs(Rm[b, 0, 1] * nx + Rm[b, 1, 1] * ny + Rm[b, 2, 1] * nz) * box_h[b, 1]
               + abs(Rm[b, 0, 2] * nx + Rm[b, 1, 2] * ny + Rm[b, 2, 2] * nz) * box_h[b, 2])
        if gap - ext < skin:
            return True
    if has_mesh and cand_counts[sph_first[b + 1]] > cand_counts[sph_first[b]]:
        if msh_moving:
            return True
        for r in range(msh_vel.shape[0]):
            for c in range(6):
                if msh_vel[r, c] != 0.0:
                    return True
    return False


@njit(inline="always")
def _partners_quiet(b, sl_n, sph_first, pcount, jcount, jlist, pairs, sph_body, pair_q, quiet):
    """Have all the bodies that body ``b`` touches (its pair slots of the last step) been quiet
    for ``sl_n`` steps (a sleeping body keeps its count)?"""
    for s in range(sph_first[b], sph_first[b + 1]):
        for k in range(pcount[s], pcount[s + 1]):
            if pair_q[k, Q_D] > 0.0 and quiet[sph_body[pairs[k, 1]]] < sl_n:
                return False
        for q in range(jcount[s], jcount[s + 1]):
            k = jlist[q]
            if pair_q[k, Q_D] > 0.0 and quiet[sph_body[pairs[k, 0]]] < sl_n:
                return False
    return True


@njit(inline="always")
def _wake_due(b, sph_first, pcount, jcount, jlist, pairs, sph_body, pair_q, asleep, vpred, wpred, reach,
              sleep_v2):
    """Does an awake body faster than its sleep speed touch the sleeping body ``b`` in this
    step (its pair slots, pass 2 done; the partners' predicted velocities of pass 1)?"""
    for s in range(sph_first[b], sph_first[b + 1]):
        for side in range(2):
            n0 = pcount[s] if side == 0 else jcount[s]
            n1 = pcount[s + 1] if side == 0 else jcount[s + 1]
            for q in range(n0, n1):
                k = q if side == 0 else jlist[q]
                if pair_q[k, Q_D] <= 0.0:
                    continue
                o = sph_body[pairs[k, 1 - side]]
                if asleep[o] != 0:
                    continue
                v2 = (vpred[o, 0] ** 2 + vpred[o, 1] ** 2 + vpred[o, 2] ** 2
                      + reach[o] * reach[o] * (wpred[o, 0] ** 2 + wpred[o, 1] ** 2 + wpred[o, 2] ** 2))
                if v2 > sleep_v2[o]:
                    return True
    return False


# a free-flight run (issue 17): at most this many steps at once, the rounding allowance of
# :func:`_free_run_steps` holding to it; a run shorter than FREE_RUN_MIN steps is not taken
FREE_RUN_MAX = 1_000_000
FREE_RUN_MIN = 8


@njit(inline="always")
def _lean_plane(b, p, pos, Rm, pl_point, pl_normal, reach):
    """Plane ``p`` as a lean body ``b``'s sphere test sees it (body frame): the centre of mass's
    height above it, its normal turned into the body (three numbers: a sphere's centre at offset
    ``o`` is ``h + o . n_b`` above it) and the margin a sphere must clear it by beyond its radius
    (LEAN_MARGIN of the coordinates' size: far above the rounding of either form of the test)."""
    px, py, pz = pos[b, 0], pos[b, 1], pos[b, 2]
    nx, ny, nz = pl_normal[p, 0], pl_normal[p, 1], pl_normal[p, 2]
    return ((px - pl_point[p, 0]) * nx + (py - pl_point[p, 1]) * ny + (pz - pl_point[p, 2]) * nz,
            Rm[b, 0, 0] * nx + Rm[b, 1, 0] * ny + Rm[b, 2, 0] * nz,
            Rm[b, 0, 1] * nx + Rm[b, 1, 1] * ny + Rm[b, 2, 1] * nz,
            Rm[b, 0, 2] * nx + Rm[b, 1, 2] * ny + Rm[b, 2, 2] * nz,
            LEAN_MARGIN * (abs(px) + abs(py) + abs(pz) + abs(pl_point[p, 0]) + abs(pl_point[p, 1])
                           + abs(pl_point[p, 2]) + reach[b]) * (abs(nx) + abs(ny) + abs(nz)))


@njit(inline="always")
def _lean_clear(b, reach_pl, pos, Rm, pl_point, pl_normal, reach, sph_first, sph_off, sph_rad):
    """Does every sphere of lean body ``b`` clear every plane of the bit mask ``reach_pl`` by
    more than its radius, as pass 3's lean test tests it?  (Then no sphere touches a plane.)"""
    for p in range(pl_point.shape[0]):
        if (reach_pl >> p) & 1 != 0:
            h, n0, n1, n2, m4 = _lean_plane(b, p, pos, Rm, pl_point, pl_normal, reach)
            for s in range(sph_first[b], sph_first[b + 1]):
                g = h + sph_off[s, 0] * n0 + sph_off[s, 1] * n1 + sph_off[s, 2] * n2
                if not (g - sph_rad[s] > m4):
                    return False
    return True


# (called once a run and compiled once, not inlined; without NRT: no reference counts of the views)
@njit(_nrt=False)
def _free_run_steps(b, n_max, dt, gravity, pos, vel, Lb, inertia, Rm, box_c, box_h, pl_point, pl_normal, lean,
                    reach, sph_first, sph_off, sph_rad, skin, quat, pos_build, quat_build):
    """How many of the next ``n_max`` steps body ``b`` surely flies clear of every plane, as pass 1
    tests it after each of them: its bounding box more than ``BOX_MARGIN`` from each plane, or,
    ``lean``, each sphere more than its radius and the lean margin (:func:`_lean_plane`).  In free
    flight, over ``k`` steps, the centre of mass moves at most ``k dt |v| + |g| (k dt)^2`` (twice
    the leapfrog's ``k dt |v| + |g| (k dt)^2 / 2``) and the body turns by at most ``k dt |L| /
    I_min``, which moves no point within ``rb`` of the centre (the box's ``|box_c| + |box_h|``, the
    spheres' centres' ``reach``) by more than that angle times ``rb``.  The allowance of 1 um plus
    1e-9 of the coordinates' size covers the rounding of either test, the growth of the lean
    margin and the rounding of a million drifts many times.  With lists (``skin`` > 0) also none
    of those steps' :func:`_rebuild_due`: the displacement since the build, ``|dp| + 2 reach
    sin(angle / 2)``, grows by at most the same motion (sin is 1-Lipschitz), and the drift term
    ``dt (|v| + reach |w|)`` by ``k dt^2 |g|``.  0 when that cannot be shown (or a number is not
    finite)."""
    if lean:
        rb = reach[b]
    else:
        rb = (math.sqrt(box_c[b, 0] ** 2 + box_c[b, 1] ** 2 + box_c[b, 2] ** 2)
              + math.sqrt(box_h[b, 0] ** 2 + box_h[b, 1] ** 2 + box_h[b, 2] ** 2))
    i_min = min(inertia[b, 0], min(inertia[b, 1], inertia[b, 2]))
    spin = math.sqrt(Lb[b, 0] ** 2 + Lb[b, 1] ** 2 + Lb[b, 2] ** 2) / i_min * (1.0 + 1e-6)
    a = math.sqrt(gravity[0] ** 2 + gravity[1] ** 2 + gravity[2] ** 2) * dt * dt
    v = (math.sqrt(vel[b, 0] ** 2 + vel[b, 1] ** 2 + vel[b, 2] ** 2) + spin * rb) * dt
    px, py, pz = pos[b, 0], pos[b, 1], pos[b, 2]
    bx = by = bz = 0.0
    if not lean:  # the box's centre (world)
        bx = px + Rm[b, 0, 0] * box_c[b, 0] + Rm[b, 0, 1] * box_c[b, 1] + Rm[b, 0, 2] * box_c[b, 2]
        by = py + Rm[b, 1, 0] * box_c[b, 0] + Rm[b, 1, 1] * box_c[b, 1] + Rm[b, 1, 2] * box_c[b, 2]
        bz = pz + Rm[b, 2, 0] * box_c[b, 0] + Rm[b, 2, 1] * box_c[b, 1] + Rm[b, 2, 2] * box_c[b, 2]
    kf = float(n_max)
    for p in range(pl_point.shape[0]):
        nx, ny, nz = pl_normal[p, 0], pl_normal[p, 1], pl_normal[p, 2]
        size = (abs(px) + abs(py) + abs(pz) + abs(pl_point[p, 0]) + abs(pl_point[p, 1]) + abs(pl_point[p, 2])
                + rb + abs(box_c[b, 0]) + abs(box_c[b, 1]) + abs(box_c[b, 2]))
        if lean:
            h, n0, n1, n2, m4 = _lean_plane(b, p, pos, Rm, pl_point, pl_normal, reach)
            room = math.inf
            for s in range(sph_first[b], sph_first[b + 1]):
                room = min(room, h + sph_off[s, 0] * n0 + sph_off[s, 1] * n1 + sph_off[s, 2] * n2 - sph_rad[s])
            room -= m4
        else:
            gap = (bx - pl_point[p, 0]) * nx + (by - pl_point[p, 1]) * ny + (bz - pl_point[p, 2]) * nz
            ext = (abs(Rm[b, 0, 0] * nx + Rm[b, 1, 0] * ny + Rm[b, 2, 0] * nz) * box_h[b, 0]
                   + abs(Rm[b, 0, 1] * nx + Rm[b, 1, 1] * ny + Rm[b, 2, 1] * nz) * box_h[b, 1]
                   + abs(Rm[b, 0, 2] * nx + Rm[b, 1, 2] * ny + Rm[b, 2, 2] * nz) * box_h[b, 2])
            room = gap - ext - BOX_MARGIN
        room -= 1e-6 + 1e-9 * size
        if not (room > 0.0):  # (NaN too)
            return 0
        if a > 0.0 or v > 0.0:  # the largest k with a k^2 + v k <= room
            kf = min(kf, 2.0 * room / (v + math.sqrt(v * v + 4.0 * a * room)))
    if skin > 0.0:  # a k^2 + (v + a) k <= h - (disp + dt (|v| + reach |w|) + a) - allowance
        w = spin * reach[b] * dt
        u = math.sqrt(vel[b, 0] ** 2 + vel[b, 1] ** 2 + vel[b, 2] ** 2) * dt
        ex, ey, ez = px - pos_build[b, 0], py - pos_build[b, 1], pz - pos_build[b, 2]
        qd = (quat[b, 0] * quat_build[b, 0] + quat[b, 1] * quat_build[b, 1]
              + quat[b, 2] * quat_build[b, 2] + quat[b, 3] * quat_build[b, 3])
        disp = math.sqrt(ex * ex + ey * ey + ez * ez) + 2.0 * reach[b] * math.sqrt(max(0.0, 1.0 - qd * qd))
        room = (0.5 * skin * (1.0 - 1e-9) - 1e-12 * (abs(px) + abs(py) + abs(pz) + reach[b])
                - (disp + u + w + a))
        if not (room > 0.0):
            return 0
        c = u + w + a
        if c > 0.0:  # (c >= a > 0 under gravity)
            kf = min(kf, 2.0 * room / (c + math.sqrt(c * c + 4.0 * a * room)))
    if not (kf >= 1.0):
        return 0
    return int(min(kf, float(n_max)))


# (called once a run from four places and compiled once, not inlined; without NRT as above)
@njit(_nrt=False)
def _free_run(b, k, dt, gravity, pos, vel, quat, Lb, mass, inertia, force, torque, Rm):
    """``k`` steps of body ``b`` in free flight, as numbers (no array between the steps): the kick,
    drift, turn and matrix of its pass 1 and the kick of its free-flight pass 3, the same helpers
    (kick_q, _turn_q, rotation_matrix) on the same values in the same order as those passes.
    Returns the steps done and whether the state stayed finite (:func:`_finite_state` after each;
    the run stops at the first step that leaves it not finite)."""
    m, h2 = mass[b], 0.5 * dt
    fx, fy, fz = force[b, 0], force[b, 1], force[b, 2]
    tx, ty, tz = torque[b, 0], torque[b, 1], torque[b, 2]
    gx, gy, gz = gravity[0], gravity[1], gravity[2]
    i0, i1, i2 = inertia[b, 0], inertia[b, 1], inertia[b, 2]
    px, py, pz = pos[b, 0], pos[b, 1], pos[b, 2]
    vx, vy, vz = vel[b, 0], vel[b, 1], vel[b, 2]
    qx, qy, qz, qw = quat[b, 0], quat[b, 1], quat[b, 2], quat[b, 3]
    l0, l1, l2 = Lb[b, 0], Lb[b, 1], Lb[b, 2]
    r00, r01, r02 = Rm[b, 0, 0], Rm[b, 0, 1], Rm[b, 0, 2]
    r10, r11, r12 = Rm[b, 1, 0], Rm[b, 1, 1], Rm[b, 1, 2]
    r20, r21, r22 = Rm[b, 2, 0], Rm[b, 2, 1], Rm[b, 2, 2]
    done = k
    finite = True
    for j in range(k):
        vx, vy, vz, l0, l1, l2 = kick_q(h2, m, fx, fy, fz, tx, ty, tz, gx, gy, gz, vx, vy, vz, l0, l1, l2,
                                        r00, r01, r02, r10, r11, r12, r20, r21, r22, _turns(tx, ty, tz, l0, l1, l2))
        px += dt * vx
        py += dt * vy
        pz += dt * vz
        qx, qy, qz, qw, l0, l1, l2 = _turn_q(qx, qy, qz, qw, l0, l1, l2, i0, i1, i2, dt)
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation_matrix(qx, qy, qz, qw)
        vx, vy, vz, l0, l1, l2 = kick_q(h2, m, fx, fy, fz, tx, ty, tz, gx, gy, gz, vx, vy, vz, l0, l1, l2,
                                        r00, r01, r02, r10, r11, r12, r20, r21, r22, _turns(tx, ty, tz, l0, l1, l2))
        if not ((px - px) + (py - py) + (pz - pz) + (vx - vx) + (vy - vy) + (vz - vz) == 0.0):  # (_finite_state)
            done = j + 1
            finite = False
            break
    pos[b, 0], pos[b, 1], pos[b, 2] = px, py, pz
    vel[b, 0], vel[b, 1], vel[b, 2] = vx, vy, vz
    quat[b, 0], quat[b, 1], quat[b, 2], quat[b, 3] = qx, qy, qz, qw
    Lb[b, 0], Lb[b, 1], Lb[b, 2] = l0, l1, l2
    Rm[b, 0, 0], Rm[b, 0, 1], Rm[b, 0, 2] = r00, r01, r02
    Rm[b, 1, 0], Rm[b, 1, 1], Rm[b, 1, 2] = r10, r11, r12
    Rm[b, 2, 0], Rm[b, 2, 1], Rm[b, 2, 2] = r20, r21, r22
    return done, finite


@njit(inline="always")
def _free_to_run(b, near_list, pair_body, was_active, imp_state, sl_on, asleep, quiet, force, torque, ev_n,
                 ev_key, ev_out):
    """Is body ``b`` (before a step) in the free flight a run takes: no pairs or mesh candidates,
    clear of everything at its last step and the one before, no impact open, awake and not
    quiet, no force or torque on it, room for its events (what the free-flight pass 3 asks)?"""
    return (near_list[b] == 0 and pair_body[b] == 0 and was_active[b] == 0 and imp_state[b, S_OPEN] != 1.0
            and (not sl_on or (asleep[b] == 0 and quiet[b] == 0))
            and force[b, 0] == 0.0 and force[b, 1] == 0.0 and force[b, 2] == 0.0
            and torque[b, 0] == 0.0 and torque[b, 1] == 0.0 and torque[b, 2] == 0.0
            and not (ev_n[b] + ev_key.shape[1] >= ev_out.shape[1] or ev_key.shape[1] < 2))


# (two call sites, compiled once; without NRT as above)
@njit(_nrt=False)
def _wake_lazy(upto, lazy, dt, gravity, pos, vel, quat, Lb, mass, inertia, force, torque, Rm, bstat):
    """Bring every lazy body (``lazy[b]`` = (first step, end step) of its run, ``end > first``)
    to the state before step ``upto``: its run of ``upto - first`` steps (no more than it was
    shown free for).  False when a run left a state not finite (``bstat`` BLOWUP_NAN)."""
    ok = True
    for b in range(lazy.shape[0]):
        if lazy[b, 1] > lazy[b, 0]:
            done, finite = _free_run(b, upto - lazy[b, 0], dt, gravity, pos, vel, quat, Lb, mass, inertia, force,
                                     torque, Rm)
            lazy[b, 0] = 0
            lazy[b, 1] = 0
            if not finite:
                bstat[b] = BLOWUP_NAN
                ok = False
    return ok


@njit(inline="always")
def _finite_state(b, pos, vel):
    """Are body ``b``'s position and velocity finite?  ``x - x`` is +0 for a finite ``x`` and NaN
    for an infinite or NaN one, and a sum of +0s is +0 while one NaN makes it NaN: one compare and
    branch, not six (issue 17)."""
    z = ((pos[b, 0] - pos[b, 0]) + (pos[b, 1] - pos[b, 1]) + (pos[b, 2] - pos[b, 2])
         + (vel[b, 0] - vel[b, 0]) + (vel[b, 1] - vel[b, 1]) + (vel[b, 2] - vel[b, 2]))
    return z == 0.0


@njit
def _worst(bstat):
    """The status of a step: the first failure in body order, else REBUILD, else OK."""
    worst = OK
    for b in range(bstat.shape[0]):
        if bstat[b] != OK and (worst == OK or worst == REBUILD):
            worst = bstat[b]
    return worst


@njit(inline="always")
def _kick_step(b, h, vel, Lb, mass, force, torque, gravity, Rm):
    """:func:`kick_b`, with the angular momentum left as it is when the torque is zero and
    ``Lb`` is not: ``Lb + h R^T 0`` is ``Lb`` bit for bit there (adding a signed zero changes
    no nonzero number), and the free flight's angular momentum then waits for no rotation
    matrix (the matrix of the step's turn: a chain of ~40 dependent operations a step)."""
    vel[b, 0], vel[b, 1], vel[b, 2], Lb[b, 0], Lb[b, 1], Lb[b, 2] = kick_q(
        h, mass[b], force[b, 0], force[b, 1], force[b, 2], torque[b, 0], torque[b, 1], torque[b, 2],
        gravity[0], gravity[1], gravity[2], vel[b, 0], vel[b, 1], vel[b, 2], Lb[b, 0], Lb[b, 1], Lb[b, 2],
        Rm[b, 0, 0], Rm[b, 0, 1], Rm[b, 0, 2], Rm[b, 1, 0], Rm[b, 1, 1], Rm[b, 1, 2], Rm[b, 2, 0], Rm[b, 2, 1],
        Rm[b, 2, 2], _turns(torque[b, 0], torque[b, 1], torque[b, 2], Lb[b, 0], Lb[b, 1], Lb[b, 2]))


@njit(inline="always")
def _turns(tx, ty, tz, l0, l1, l2):
    """Does a kick by the torque ``t`` change the angular momentum ``l``?  (No where the torque is
    zero and ``l`` is not: see :func:`_kick_step`.)"""
    return not (tx == 0.0 and ty == 0.0 and tz == 0.0 and l0 != 0.0 and l1 != 0.0 and l2 != 0.0)


@njit(inline="always")
def _turn_q(x, y, z, w, l0, l1, l2, i0, i1, i2, h):
    """:func:`free_rotation_q`; a body whose angular momentum is +0 (a drop without spin,
    until its first contact) makes its five turns by the angle +0 (``h / i * (+0)``) written
    as the literal: the same arithmetic on the same values bit for bit, with the cosines and
    sines folded (the quaternion then waits for no chain of trigonometric polynomials, ~60
    dependent operations a step)."""
    if (l0 == 0.0 and l1 == 0.0 and l2 == 0.0 and math.copysign(1.0, l0) > 0.0
            and math.copysign(1.0, l1) > 0.0 and math.copysign(1.0, l2) > 0.0
            and h > 0.0 and h < 1e300 * i0 and h < 1e300 * i1
            and h < 1e300 * i2):  # (then h / i is finite and positive: h / i * (+0) is +0)
        x, y, z, w, l0, l1, l2 = _rot(0, 0.0, x, y, z, w, 0.0, 0.0, 0.0)
        x, y, z, w, l0, l1, l2 = _rot(1, 0.0, x, y, z, w, l0, l1, l2)
        x, y, z, w, l0, l1, l2 = _rot(2, 0.0, x, y, z, w, l0, l1, l2)
        x, y, z, w, l0, l1, l2 = _rot(1, 0.0, x, y, z, w, l0, l1, l2)
        x, y, z, w, l0, l1, l2 = _rot(0, 0.0, x, y, z, w, l0, l1, l2)
        inv = 1.0 / math.sqrt(x * x + y * y + z * z + w * w)  # (free_rotation_q's normalisation)
        return x * inv, y * inv, z * inv, w * inv, l0, l1, l2
    return free_rotation_q(x, y, z, w, l0, l1, l2, i0, i1, i2, h)


@njit(inline="always")
def _turn_step(b, quat, Lb, inertia, h):
    """:func:`_turn_q` of body ``b`` in place."""
    quat[b, 0], quat[b, 1], quat[b, 2], quat[b, 3], Lb[b, 0], Lb[b, 1], Lb[b, 2] = _turn_q(
        quat[b, 0], quat[b, 1], quat[b, 2], quat[b, 3], Lb[b, 0], Lb[b, 1], Lb[b, 2],
        inertia[b, 0], inertia[b, 1], inertia[b, 2], h)


# without NRT: no atomic reference counts of the ~100 arrays it handles.  numba counts an
# array's references each time an inlined helper binds it as an argument, and where the
# helper branches (the impact bookkeeping) its pruning pass leaves the pairs in: two atomic
# calls per array, body and step, ~30 % of the 1000-clump scene.  The kernel allocates
# nothing (numba refuses to compile an allocation without NRT) and its callers own every
# array it sees, so the counts guard nothing here.
@njit(_nrt=False)
def _body_range(b0, b1, border, phase0, whole_step, own_end, t0, s0, n_inner, countdown, stride, rec_time, dt, law,
                gravity, skin, max_overlap_frac, gap_steps, nrec, bodies, spheres, params, planes, has_mesh, meshd,
                pairsd, books, recs, curvd, record_contacts, skip_far, ref_normal, motd, evd, sld, blk):
    """Pass 1 (``phase0`` 0) or pass 3 (1) of bodies ``border[b0:b1]`` (an index array): the
    bodies without pairs in phase 0 (pass 3 right after their pass 1), those with pairs in
    phase 1; or, ``whole_step``, the whole step of every body and pair in the order of the
    schedule ``blk`` (:func:`msm.dem.scene_run.schedule`: ``seq_body[i]`` takes its phase
    ``seq_phase[i]`` once the pairs ``pair_id[:seq_pairs[i]]`` are done; ``b0``, ``b1``,
    ``border`` and ``phase0`` unused).
    For step ``s0`` (time ``t0 + (s0 + 1) dt``), recording when ``countdown`` is 1, and
    ``n_inner`` steps in one call (the tuples are unpacked once per call, never per body
    or step: an unpacking costs about a whole step of one body).  ``own_end``: the moving
    surfaces' pose of each step and the end-of-step bookkeeping are done here (the serial
    kernel), else by the caller (the parallel kernel's chunks, ``n_inner`` 1).  Returns
    (status, steps done, frames recorded, countdown); without ``own_end`` only the frames
    count of the call's end matters.

    ``motd`` (has_motion, pl_tab, pl_vel, work_total, rec_work, msh_vel, feat_surf, msh_moving,
    msh_tab, msh_pose, msh_c, sph_xm): moving
    surfaces (msm.dem.surface_motion).  With ``has_motion`` the planes take their pose of
    the step from ``pl_tab`` (here with ``n_inner`` > 1, else the caller moves them), the
    contacts see the body's velocity relative to the surface point, and the work of the
    contact forces on the body against the surface velocity adds up in ``work_total``
    (B,) J, recorded in ``rec_work``.  With ``msh_moving`` the mesh moves rigidly: its pose
    of the step (``msh_pose`` (18,): R row-major, origin ``o = c + d``, V, W) from
    ``msh_tab`` (K, 18); a sphere meets it at its mesh-frame centre
    ``sph_xm[s] = c + R^T (x - o)`` (``c`` = ``msh_c``), the contacts turned back to the world.

    ``sld`` (sl_on, asleep, sl_wake, quiet, sleep_v2, sl_n, busy, rec_v2, rec_ctl, lazy): sleeping
    bodies and adaptive recording (issue 14).  With ``sl_on`` a body that has touched something
    with its points slower than ``sqrt(sleep_v2[b])`` (m/s; :func:`_rest_speed2`) for ``sl_n``
    steps (``quiet`` (B,) int64), with every body it touches as quiet and no moving surface
    near (:func:`_near_moving`), falls asleep at its next pass 1 (``asleep`` (B,) int8; its
    velocities are zeroed, the kinetic energy booked as dissipated): it is no longer
    integrated, its contacts (planes, mesh, pairs with other sleepers) are not evaluated, and
    its position, contact histories, force and recorded contact figures stay as they were.
    Its pass 3 only asks whether an awake body faster than its own sleep speed touches it
    (:func:`_wake_due`) or a moving surface comes near; then ``sl_wake`` is set and it wakes
    at its next pass 1 (from rest, with its last force), its neighbours in turn once it moves.
    ``asleep`` changes only in pass 1 and ``quiet`` only in pass 3, so what a body reads of
    another's is fixed during the pass that reads it.  ``busy`` (B,) int8, on recorded steps:
    the body touches something or has an impact open and moves faster than ``sqrt(rec_v2[b])``
    (:func:`_end_step` keeps the frame of such a step; ``rec_ctl`` the sparse stride)."""
    (pos, quat, vel, Lb, mass, inertia, inv_mass, inv_inertia, reach, box_c, box_h, body_mat,
     force, torque, Rm, vpred, wpred, active, was_active, pos_build, quat_build, near_list,
     pair_body) = bodies
    sph_first, sph_off, sph_rad, sph_x, sph_d, sph_force, sph_point = spheres
    pl_point, pl_normal, pl_mat, shear_pl, pl_near = planes
    mesh, feat_mat, cand_counts, cand_tris, msh_key, msh_shear, mscr = meshd
    pairs, pcount, jcount, jlist, pair_q, pair_f, pair_mi, pair_mj, pair_shear = pairsd
    bout, bstat, imp_state, impacts, n_impacts, diss_total, pe_ref = books
    (rec_pos, rec_quat, rec_vel, rec_w, rec_fn, rec_ft, rec_def, rec_ke, rec_el, rec_pe, rec_diss,
     rec_sforce, rec_spoint) = recs
    curv_idx, curv, curv_k, curv_state = curvd
    (has_motion, pl_tab, pl_vel, work_total, rec_work, msh_vel, feat_surf, msh_moving, msh_tab, msh_pose,
     msh_c, sph_xm) = motd
    ev_key, ev_slot, ev_out, ev_n, ev_lost, feat_owner, sph_body, ev_par, ev_nopen = evd
    ev_cycle = ev_par[0]
    sl_on, asleep, sl_wake, quiet, sleep_v2, sl_n, busy, rec_v2, rec_ctl, lazy = sld
    ev_on = ev_par[1] != 0.0  # contact events kept (msm.dem.events)
    P = pl_point.shape[0]
    pair_id, seq_body, seq_phase, seq_pairs = blk[1], blk[2], blk[3], blk[4]
    lo, hi = (0, seq_body.shape[0]) if whole_step else (b0, b1)
    # free-flight runs (issue 17): the serial kernel, surfaces at rest, no mesh.  The one body of a
    # call without pairs runs whole steps; with more bodies a body in a run is "lazy": skipped
    # while its run lasts and brought up to date when it ends, before a frame, at a return
    run_ok = own_end and not has_motion and not has_mesh and skip_far and not (0.0 > max_overlap_frac)
    free_ok = run_ok and not whole_step and phase0 == 0 and hi - lo == 1
    lazy_ok = run_ok and not free_ok and lazy.shape[0] == pos.shape[0]
    # a lean body (pass 3) whose sphere test pass 1 may run and a run may bound: with curv_idx < 0 and
    # no pairs, and at most 63 planes (a bit mask)
    lean_ok = not has_mesh and P <= min(63, mscr[0].shape[1])
    phase = phase0
    it = 0
    while it < n_inner:
        if (free_ok and countdown > FREE_RUN_MIN and n_inner - it > FREE_RUN_MIN):
            # ---- a free-flight run (issue 17): the one body of a call without pairs, mesh, moving
            # surfaces or lists, clear of everything this step and the last, no impact open, no
            # force on it, and its box shown clear of every plane for k steps (no frame due among
            # them): those k steps are the arithmetic its pass 1 and free-flight pass 3 would do
            # (the same helpers on the same numbers, in the same order), without the rest of the
            # step (flags, tests whose outcome is known, the end-of-step bookkeeping per step)
            b = border[lo]
            if _free_to_run(b, near_list, pair_body, was_active, imp_state, sl_on, asleep, quiet, force, torque,
                            ev_n, ev_key, ev_out):
                k = _free_run_steps(b, min(countdown - 1, n_inner - it, FREE_RUN_MAX), dt, gravity, pos, vel, Lb,
                                    inertia, Rm, box_c, box_h, pl_point, pl_normal, lean_ok and curv_idx[b] < 0
                                    and pair_body[b] == 0, reach, sph_first, sph_off, sph_rad, skin, quat,
                                    pos_build, quat_build)
                if k >= FREE_RUN_MIN:
                    active[b] = 0
                    bstat[b] = OK
                    if sl_on:
                        quiet[b] = 0
                    done, finite = _free_run(b, k, dt, gravity, pos, vel, quat, Lb, mass, inertia, force, torque, Rm)
                    for j in range(done):  # (_end_step of steps without a frame)
                        _sparse_tick(rec_ctl, stride)
                    countdown -= done
                    if not finite:
                        bstat[b] = BLOWUP_NAN
                        return BLOWUP_NAN, it + done, nrec, countdown
                    it += k
                    continue
        t = t0 + (s0 + it + 1) * dt
        record = countdown == 1
        if has_motion and own_end:
            _move_planes(s0 + it, pl_tab, pl_point, pl_normal, pl_vel)
            if msh_moving:
                _move_mesh(s0 + it, msh_tab, msh_pose)
        pk = 0
        for bi in range(lo, hi):
            if whole_step:
                b = seq_body[bi]
                phase = seq_phase[bi]
                while pk < seq_pairs[bi]:  # ---- pass 2 of the pairs this body's pass waits for
                    k = pair_id[pk]
                    pk += 1
                    if asleep[sph_body[pairs[k, 0]]] == 0 or asleep[sph_body[pairs[k, 1]]] == 0:
                        pair_forces(k, law, dt, pairs, sph_body, body_mat, sph_x, sph_rad, pos, vpred, wpred, Rm,
                                    inv_mass, inv_inertia, params, pair_shear, pair_f, pair_mi, pair_mj, pair_q)
            else:
                b = border[bi]
            if lazy_ok and phase == 0 and pair_body[b] == 0:  # ---- lazy bodies (see run_ok above)
                g = s0 + it
                if lazy[b, 1] > g:  # in its run: nothing of it is read or written until the run ends
                    continue
                if lazy[b, 1] > lazy[b, 0]:  # its run ends: its steps, then this one as usual
                    done, finite = _free_run(b, g - lazy[b, 0], dt, gravity, pos, vel, quat, Lb, mass, inertia,
                                             force, torque, Rm)
                    lazy[b, 0] = 0
                    lazy[b, 1] = 0
                    if not finite:
                        bstat[b] = BLOWUP_NAN
                        continue
                elif countdown > FREE_RUN_MIN and _free_to_run(b, near_list, pair_body, was_active, imp_state, sl_on,
                                                               asleep, quiet, force, torque, ev_n, ev_key, ev_out):
                    k = _free_run_steps(b, min(countdown - 1, FREE_RUN_MAX), dt, gravity, pos, vel, Lb, inertia, Rm,
                                        box_c, box_h, pl_point, pl_normal, lean_ok and curv_idx[b] < 0, reach,
                                        sph_first, sph_off, sph_rad, skin, quat, pos_build, quat_build)
                    if k >= FREE_RUN_MIN:  # lazy from this step for k steps (none of them has a frame)
                        lazy[b, 0] = g
                        lazy[b, 1] = g + k
                        active[b] = 0
                        bstat[b] = OK
                        if sl_on:
                            quiet[b] = 0
                        continue
            if sl_on:  # ---- sleeping bodies (issue 14; see above)
                if phase == 0:
                    if asleep[b] != 0 and sl_wake[b] != 0:
                        asleep[b] = 0
                        sl_wake[b] = 0
                    elif (asleep[b] == 0 and quiet[b] >= sl_n and _partners_quiet(
                            b, sl_n, sph_first, pcount, jcount, jlist, pairs, sph_body, pair_q, quiet)):
                        asleep[b] = 1
                        diss_total[b] += kinetic_energy(b, vel, Lb, mass, inertia)
                        for k in range(3):
                            vel[b, k] = 0.0
                            Lb[b, k] = 0.0
                            vpred[b, k] = 0.0
                            wpred[b, k] = 0.0
                if asleep[b] != 0:
                    if (pair_body[b] != 0) == (phase == 1):  # its pass 3: the wake-up check, the frame
                        bstat[b] = OK
                        busy[b] = 0
                        if (_wake_due(b, sph_first, pcount, jcount, jlist, pairs, sph_body, pair_q, asleep, vpred,
                                      wpred, reach, sleep_v2)
                                or (has_motion and _near_moving(b, skin, pos, Rm, box_c, box_h, pl_point, pl_normal,
                                                                pl_vel, has_mesh, msh_moving, msh_vel, sph_first,
                                                                cand_counts))):
                            sl_wake[b] = 1
                            quiet[b] = 0
                        if record:
                            rec_work[nrec, b] = work_total[b]
                            _record(b, nrec, bout, pos, quat, vel, Lb, mass, inertia, inv_inertia, gravity, Rm,
                                    active, diss_total, pe_ref, sph_first, sph_force, sph_point, rec_pos, rec_quat,
                                    rec_vel, rec_w, rec_fn, rec_ft, rec_def, rec_ke, rec_el, rec_pe, rec_diss,
                                    rec_sforce, rec_spoint, record_contacts)
                    continue
            if phase == 0:  # ---- pass 1
                _kick_step(b, 0.5 * dt, vel, Lb, mass, force, torque, gravity, Rm)
                pos[b, 0] += dt * vel[b, 0]
                pos[b, 1] += dt * vel[b, 1]
                pos[b, 2] += dt * vel[b, 2]
                _turn_step(b, quat, Lb, inertia, dt)
                matrix_b(b, quat, Rm)
                act = near_list[b] != 0 or not skip_far
                if not act:
                    bx = (pos[b, 0]
                          + Rm[b, 0, 0] * box_c[b, 0] + Rm[b, 0, 1] * box_c[b, 1] + Rm[b, 0, 2] * box_c[b, 2])
                    by = (pos[b, 1]
                          + Rm[b, 1, 0] * box_c[b, 0] + Rm[b, 1, 1] * box_c[b, 1] + Rm[b, 1, 2] * box_c[b, 2])
                    bz = (pos[b, 2]
                          + Rm[b, 2, 0] * box_c[b, 0] + Rm[b, 2, 1] * box_c[b, 1] + Rm[b, 2, 2] * box_c[b, 2])
                    for p in range(pl_point.shape[0]):
                        nx, ny, nz = pl_normal[p, 0], pl_normal[p, 1], pl_normal[p, 2]
                        gap = (bx - pl_point[p, 0]) * nx + (by - pl_point[p, 1]) * ny + (bz - pl_point[p, 2]) * nz
                        ext = (abs(Rm[b, 0, 0] * nx + Rm[b, 1, 0] * ny + Rm[b, 2, 0] * nz) * box_h[b, 0]
                               + abs(Rm[b, 0, 1] * nx + Rm[b, 1, 1] * ny + Rm[b, 2, 1] * nz) * box_h[b, 1]
                               + abs(Rm[b, 0, 2] * nx + Rm[b, 1, 2] * ny + Rm[b, 2, 2] * nz) * box_h[b, 2])
                        if gap - ext < BOX_MARGIN:
                            act = True
                            break
                    # a lean body (see pass 3) whose box reaches a plane but whose spheres all clear
                    # every plane, as its pass 3 would find (the same test on the same numbers: such a
                    # body meets every plane there), has no contact: it stays inactive.  The box of a
                    # rod turned across its fall dips below the plane long before an end sphere
                    # touches (issue 17: the clump of bench_drop.py spends half its flights so)
                    if (act and lean_ok and curv_idx[b] < 0 and pair_body[b] == 0
                            and _lean_clear(b, np.int64(-1), pos, Rm, pl_point, pl_normal, reach, sph_first, sph_off,
                                            sph_rad)):
                        act = False
                active[b] = 1 if act else 0
                if act:
                    # velocity-dependent forces see the velocity predicted at the full step (the
                    # half-step velocity plus half a kick of the previous forces, the arithmetic
                    # of kick_b), which keeps the damped contact second order
                    hm = 0.5 * dt / mass[b]
                    for k in range(3):
                        vpred[b, k] = vel[b, k] + (hm * force[b, k] + 0.5 * dt * gravity[k])
                    l0 = Lb[b, 0] + 0.5 * dt * (Rm[b, 0, 0] * torque[b, 0]
                                                + Rm[b, 1, 0] * torque[b, 1] + Rm[b, 2, 0] * torque[b, 2])
                    l1 = Lb[b, 1] + 0.5 * dt * (Rm[b, 0, 1] * torque[b, 0]
                                                + Rm[b, 1, 1] * torque[b, 1] + Rm[b, 2, 1] * torque[b, 2])
                    l2 = Lb[b, 2] + 0.5 * dt * (Rm[b, 0, 2] * torque[b, 0]
                                                + Rm[b, 1, 2] * torque[b, 1] + Rm[b, 2, 2] * torque[b, 2])
                    w0 = l0 * inv_inertia[b, 0]
                    w1 = l1 * inv_inertia[b, 1]
                    w2 = l2 * inv_inertia[b, 2]
                    for k in range(3):
                        wpred[b, k] = Rm[b, k, 0] * w0 + Rm[b, k, 1] * w1 + Rm[b, k, 2] * w2
                    # (a lean body's spheres are placed in its pass 3, only those that may touch)
                    lean = curv_idx[b] < 0 and not has_mesh and pair_body[b] == 0 and P <= mscr[0].shape[1]
                    for s in range(sph_first[b], sph_first[b] if lean else sph_first[b + 1]):
                        _place_sphere(b, s, pos, Rm, sph_off, sph_d, sph_x)
            if (pair_body[b] != 0) != (phase == 1):
                continue
            # ---- pass 3
            if active[b] == 0 and was_active[b] == 0 and imp_state[b, S_OPEN] != 1.0 and not record:
                # a body in free flight, clear of everything this step and the last, no impact open,
                # no frame to record: what the full pass 3 below does to it, without reading or
                # writing what it leaves as it is (issue 17).  Its step totals ``bout`` are zero
                # already (the last step's pass 3 cleared them and nothing touched them, as this
                # one's would not), and so are the impact state's copies of them (S_FN, S_D, S_DD)
                # and the sums added to ``diss_total`` (+0, which changes no sum of dissipations:
                # those start at +0 and never turn -0); no contact events are open or advance
                bstat[b] = OK
                force[b, 0] = 0.0
                force[b, 1] = 0.0
                force[b, 2] = 0.0
                torque[b, 0] = 0.0
                torque[b, 1] = 0.0
                torque[b, 2] = 0.0
                _kick_step(b, 0.5 * dt, vel, Lb, mass, force, torque, gravity, Rm)
                if not _finite_state(b, pos, vel):
                    bstat[b] = BLOWUP_NAN
                elif 0.0 > max_overlap_frac:
                    bstat[b] = BLOWUP_OVERLAP
                if sl_on:
                    quiet[b] = 0
                if skin > 0.0 and bstat[b] == OK and _rebuild_due(
                        b, dt, skin, pos, quat, vel, Lb, inv_mass, inv_inertia, reach, force, torque, gravity, Rm,
                        pos_build, quat_build, sph_first, sph_off):
                    bstat[b] = REBUILD
                if bstat[b] == OK and (ev_n[b] + ev_key.shape[1] >= ev_out.shape[1] or ev_key.shape[1] < 2):
                    bstat[b] = EVENT_FULL
                continue
            for c in range(N_OUT):
                bout[b, c] = 0.0
            bstat[b] = OK
            fx = fy = fz = 0.0
            tx = ty = tz = 0.0
            rtx = rty = rtz = 0.0  # rolling and twisting resistance against surfaces (capped below)
            ci = curv_idx[b]
            ev_b = ev_on and (active[b] != 0 or was_active[b] != 0)  # contact events to advance this step
            if ev_b:
                _ev_begin(b, ev_slot, ev_nopen)
            if active[b] != 0:
                mi = body_mat[b]
                # the planes the body's bounding box (of its spheres and true shape) reaches (bit p
                # of ``reach_pl``; every plane past 63): only those can touch it.  A plane it clears
                # leaves its contact histories zero, once cleared (``pl_near``; the merged contact
                # clears its own): the same state as testing every sphere (exact).  A body with
                # neither pairs nor mesh candidates is active because its box reaches a plane
                # (pass 1): it meets every plane, as a drop does
                reach_pl = np.int64(-1)
                if P <= 63 and (near_list[b] != 0 or not skip_far):
                    reach_pl = np.int64(0)
                    bx = (pos[b, 0]
                          + Rm[b, 0, 0] * box_c[b, 0] + Rm[b, 0, 1] * box_c[b, 1] + Rm[b, 0, 2] * box_c[b, 2])
                    by = (pos[b, 1]
                          + Rm[b, 1, 0] * box_c[b, 0] + Rm[b, 1, 1] * box_c[b, 1] + Rm[b, 1, 2] * box_c[b, 2])
                    bz = (pos[b, 2]
                          + Rm[b, 2, 0] * box_c[b, 0] + Rm[b, 2, 1] * box_c[b, 1] + Rm[b, 2, 2] * box_c[b, 2])
                    for p in range(P):
                        nx, ny, nz = pl_normal[p, 0], pl_normal[p, 1], pl_normal[p, 2]
                        gap = (bx - pl_point[p, 0]) * nx + (by - pl_point[p, 1]) * ny + (bz - pl_point[p, 2]) * nz
                        ext = (abs(Rm[b, 0, 0] * nx + Rm[b, 1, 0] * ny + Rm[b, 2, 0] * nz) * box_h[b, 0]
                               + abs(Rm[b, 0, 1] * nx + Rm[b, 1, 1] * ny + Rm[b, 2, 1] * nz) * box_h[b, 1]
                               + abs(Rm[b, 0, 2] * nx + Rm[b, 1, 2] * ny + Rm[b, 2, 2] * nz) * box_h[b, 2])
                        if gap - ext < BOX_MARGIN:
                            reach_pl |= np.int64(1) << p
                            pl_near[b, p] = 1
                        elif pl_near[b, p] != 0:
                            for s in range(sph_first[b], sph_first[b + 1] if ci < 0 else sph_first[b]):
                                shear_pl[s, p, 0] = 0.0
                                shear_pl[s, p, 1] = 0.0
                                shear_pl[s, p, 2] = 0.0
                                shear_pl[s, p, 3] = 0.0
                            pl_near[b, p] = 0
                else:
                    for p in range(P):  # every plane met (below): its histories may be set
                        pl_near[b, p] = 1
                # a lean body (no pairs, mesh or curvature table, few planes; its pass 3 right
                # after its pass 1): a sphere whose centre clears every plane it may reach by more
                # than its radius, tested in the body frame (the plane's normal turned into it once:
                # three products a sphere), is cleared as the full test below clears it, without
                # placing it; the rounding of either test is far below the margin, so a sphere
                # cleared here is one the full test clears.  The others are placed as pass 1 places
                # a body's spheres, the same arithmetic, and go on (their sph_x / sph_d: nothing else
                # reads those of a lean body's sphere before the next placement)
                lean = ci < 0 and not has_mesh and pair_body[b] == 0 and P <= mscr[0].shape[1]
                if lean:
                    lsc = mscr[0][get_thread_id()]
                    for p in range(P):
                        lsc[p, 0], lsc[p, 1], lsc[p, 2], lsc[p, 3], lsc[p, 4] = _lean_plane(b, p, pos, Rm, pl_point,
                                                                                          pl_normal, reach)
                for s in range(sph_first[b], sph_first[b + 1]):
                    if lean:
                        ox, oy, oz = sph_off[s, 0], sph_off[s, 1], sph_off[s, 2]
                        rad = sph_rad[s]
                        clear = True
                        for p in range(P):
                            if (reach_pl >> p) & 1 != 0:
                                g = lsc[p, 0] + ox * lsc[p, 1] + oy * lsc[p, 2] + oz * lsc[p, 3]
                                if not (g - rad > lsc[p, 4]):
                                    clear = False
                                    break
                        if clear:
                            _clear_sphere(s, P, reach_pl, shear_pl, sph_force)
                            continue
                        _place_sphere(b, s, pos, Rm, sph_off, sph_d, sph_x)
                    cx, cy, cz = sph_x[s, 0], sph_x[s, 1], sph_x[s, 2]
                    dx, dy, dz = sph_d[s, 0], sph_d[s, 1], sph_d[s, 2]
                    rad = sph_rad[s]
                    if ci < 0 and not has_mesh and (pair_body[b] == 0 or (pcount[s] == pcount[s + 1]
                                                             and jcount[s] == jcount[s + 1])):
                        # a sphere without pairs or mesh clear of every plane it may reach (most of a
                        # body's by a plane): what the full treatment below does to it (histories
                        # cleared, no force), without it (the same gaps, tested the same way).  A body
                        # without pairs (``pair_body``, from the same list) reads none of its spheres'
                        # pair counts: 160 bytes a step of a 10-sphere clump (issue 17, the lattice)
                        clear = True
                        for p in range(P):
                            if (reach_pl >> p) & 1 != 0:
                                nx, ny, nz = pl_normal[p, 0], pl_normal[p, 1], pl_normal[p, 2]
                                gap = ((cx - pl_point[p, 0]) * nx + (cy - pl_point[p, 1]) * ny
                                       + (cz - pl_point[p, 2]) * nz)
                                if not (rad - gap <= 0.0):
                                    clear = False
                                    break
                        if clear:
                            _clear_sphere(s, P, reach_pl, shear_pl, sph_force)
                            continue
                    fsx = fsy = fsz = 0.0
                    msx = msy = msz = 0.0
                    touched = False
                    for p in range(P if ci < 0 else 0):  # a body with a curvature table: merged below
                        if (reach_pl >> p) & 1 == 0:
                            if (reach_pl >> p) == 0:  # no reachable plane from p on
                                break
                            continue
                        nx, ny, nz = pl_normal[p, 0], pl_normal[p, 1], pl_normal[p, 2]
                        gap = (cx - pl_point[p, 0]) * nx + (cy - pl_point[p, 1]) * ny + (cz - pl_point[p, 2]) * nz
                        d = rad - gap
                        if d <= 0.0:
                            shear_pl[s, p, 0] = 0.0
                            shear_pl[s, p, 1] = 0.0
                            shear_pl[s, p, 2] = 0.0
                            shear_pl[s, p, 3] = 0.0
                            continue
                        # r_psc: sphere centre -> contact point (on the plane)
                        rx, ry, rz = -gap * nx, -gap * ny, -gap * nz
                        mj = pl_mat[p]
                        svx = svy = svz = wsx = wsy = wsz = 0.0
                        if has_motion:  # the surface point's velocity (msm.dem.surface_motion)
                            svx, svy, svz = _field_velocity(pl_vel, p, cx + rx, cy + ry, cz + rz)
                            wsx, wsy, wsz = pl_vel[p, 3], pl_vel[p, 4], pl_vel[p, 5]
                        fn, fe, ftx, fty, ftz, sx, sy, sz, el, diss, ddc, hd = _surface_contact(
                            law, b, s, d, nx, ny, nz, rx, ry, rz, dx, dy, dz, vpred, wpred, Rm, inv_mass,
                            inv_inertia, rad, params, mi, mj, shear_pl[s, p, 0], shear_pl[s, p, 1],
                            shear_pl[s, p, 2], shear_pl[s, p, 3], dt, svx, svy, svz)
                        if has_motion:
                            work_total[b] += dt * ((fn * nx + ftx) * svx + (fn * ny + fty) * svy
                                                   + (fn * nz + ftz) * svz)
                        shear_pl[s, p, 0] = sx
                        shear_pl[s, p, 1] = sy
                        shear_pl[s, p, 2] = sz
                        shear_pl[s, p, 3] = hd
                        share = params[mi, mj, P_SHARE]
                        _accumulate(bout, b, fn, ftx, fty, ftz, d, rad, share * el, share * diss, ddc)
                        fsx, fsy, fsz, msx, msy, msz = _add_contact(fsx, fsy, fsz, msx, msy, msz, fn, nx, ny, nz,
                                                                    ftx, fty, ftz, rx, ry, rz)
                        r0 = bout[b, O_RDIS]
                        if fn > 0.0:
                            qx, qy, qz = _resistance(params, mi, mj, fn, rad, d, wpred[b, 0] - wsx,
                                                     wpred[b, 1] - wsy, wpred[b, 2] - wsz, nx, ny, nz)
                            _resistance_power(bout, b, share, qx, qy, qz, wpred[b, 0], wpred[b, 1], wpred[b, 2],
                                              wsx, wsy, wsz)
                            rtx += qx
                            rty += qy
                            rtz += qz
                        sph_point[s, 0] = cx + rx
                        sph_point[s, 1] = cy + ry
                        sph_point[s, 2] = cz + rz
                        touched = True
                        if ev_on:
                            _ev_add(b, PK_PLANE, p, mj, params[mi, mj, P_ESTAR], params[mi, mj, P_PY], fn, d,
                                    share * diss + dt * (bout[b, O_RDIS] - r0), ddc, rad, cx + rx, cy + ry, cz + rz,
                                    ev_key, ev_slot, ev_lost, ev_nopen)
                    if has_mesh and cand_counts[s + 1] > cand_counts[s]:
                        tid = get_thread_id()
                        mfn0 = bout[b, O_FN]
                        mq0 = bout[b, O_DISS] + dt * bout[b, O_RDIS]
                        xsrc = sph_x
                        if msh_moving:  # the centre in the moving mesh's frame: c + R^T (x - o)
                            ex, ey, ez = cx - msh_pose[9], cy - msh_pose[10], cz - msh_pose[11]
                            for q in range(3):
                                sph_xm[s, q] = (msh_c[q] + msh_pose[q] * ex + msh_pose[3 + q] * ey
                                                + msh_pose[6 + q] * ez)
                            xsrc = sph_xm
                        st, rfx, rfy, rfz, rmx, rmy, rmz, rpx, rpy, rpz, qx, qy, qz = _mesh_sphere(
                            law, b, s, cx, cy, cz, dx, dy, dz, xsrc, sph_rad, vpred, wpred, Rm, inv_mass,
                            inv_inertia, params, mi, mesh, feat_mat, cand_counts, cand_tris, msh_key,
                            msh_shear, dt, bout, mscr[0][tid], mscr[1][tid], mscr[2][tid], mscr[3][tid],
                            mscr[4][tid], mscr[5][tid], mscr[6][tid], has_motion, msh_vel, feat_surf,
                            work_total, msh_moving, msh_pose)
                        if st != OK:
                            bstat[b] = st
                        elif ev_on and msh_key[s, 0, 0] >= 0:  # its mesh contacts, as one with the deepest's mesh
                            qd = 0
                            for q in range(1, msh_key.shape[1]):
                                if msh_key[s, q, 0] < 0:
                                    break
                                if mscr[3][tid, q] > mscr[3][tid, qd]:
                                    qd = q
                            fk, fi = msh_key[s, qd, 0], msh_key[s, qd, 1]
                            mpx, mpy, mpz = mscr[5][tid, qd, 0], mscr[5][tid, qd, 1], mscr[5][tid, qd, 2]
                            ax, ay, az = mpx - pos[b, 0], mpy - pos[b, 1], mpz - pos[b, 2]
                            svx = svy = svz = 0.0
                            if msh_moving:  # approach speed relative to the moving mesh (belts: tangential)
                                svx = msh_pose[12] + msh_pose[16] * mpz - msh_pose[17] * mpy
                                svy = msh_pose[13] + msh_pose[17] * mpx - msh_pose[15] * mpz
                                svz = msh_pose[14] + msh_pose[15] * mpy - msh_pose[16] * mpx
                            mdd = -((vpred[b, 0] + wpred[b, 1] * az - wpred[b, 2] * ay - svx) * mscr[4][tid, qd, 0]
                                    + (vpred[b, 1] + wpred[b, 2] * ax - wpred[b, 0] * az - svy) * mscr[4][tid, qd, 1]
                                    + (vpred[b, 2] + wpred[b, 0] * ay - wpred[b, 1] * ax - svz) * mscr[4][tid, qd, 2])
                            mj = feat_mat[fk, fi]
                            _ev_add(b, PK_MESH, feat_owner[fk, fi], mj, params[mi, mj, P_ESTAR], params[mi, mj, P_PY],
                                    bout[b, O_FN] - mfn0, mscr[3][tid, qd],
                                    bout[b, O_DISS] + dt * bout[b, O_RDIS] - mq0, mdd, rad,
                                    mpx, mpy, mpz, ev_key, ev_slot, ev_lost, ev_nopen)
                        rtx += qx
                        rty += qy
                        rtz += qz
                        if rfx != 0.0 or rfy != 0.0 or rfz != 0.0:
                            fsx += rfx
                            fsy += rfy
                            fsz += rfz
                            msx += rmx
                            msy += rmy
                            msz += rmz
                            sph_point[s, 0] = rpx
                            sph_point[s, 1] = rpy
                            sph_point[s, 2] = rpz
                            touched = True
                    elif has_mesh:
                        for q in range(msh_key.shape[1]):
                            msh_key[s, q, 0] = -1
                    # pair slots: as i (list order), then as j (list order)
                    for k in range(pcount[s], pcount[s + 1]):
                        if pair_q[k, Q_D] > 0.0:
                            fsx += pair_f[k, 0]
                            fsy += pair_f[k, 1]
                            fsz += pair_f[k, 2]
                            msx += pair_mi[k, 0]
                            msy += pair_mi[k, 1]
                            msz += pair_mi[k, 2]
                            _accumulate(bout, b, pair_q[k, Q_FN], pair_q[k, Q_FTX], pair_q[k, Q_FTY],
                                        pair_q[k, Q_FTZ], pair_q[k, Q_D], rad, pair_q[k, Q_ELI],
                                        pair_q[k, Q_DSI], pair_q[k, Q_DD])
                            li = rad - 0.5 * pair_q[k, Q_D]
                            j = pairs[k, 1]
                            e = 1.0 / math.sqrt((sph_x[j, 0] - cx) ** 2 + (sph_x[j, 1] - cy) ** 2
                                                + (sph_x[j, 2] - cz) ** 2)
                            sph_point[s, 0] = cx + li * e * (sph_x[j, 0] - cx)
                            sph_point[s, 1] = cy + li * e * (sph_x[j, 1] - cy)
                            sph_point[s, 2] = cz + li * e * (sph_x[j, 2] - cz)
                            touched = True
                            bj = sph_body[j]
                            mj = body_mat[bj]
                            if ev_on:
                                _ev_add(b, PK_BODY, bj, mj, params[mi, mj, P_ESTAR], params[mi, mj, P_PY],
                                        pair_q[k, Q_FN], pair_q[k, Q_D], pair_q[k, Q_DSI], pair_q[k, Q_DD],
                                        rad * sph_rad[j] / (rad + sph_rad[j]), sph_point[s, 0], sph_point[s, 1],
                                        sph_point[s, 2], ev_key, ev_slot, ev_lost, ev_nopen)
                    for q in range(jcount[s], jcount[s + 1]):
                        k = jlist[q]
                        if pair_q[k, Q_D] > 0.0:
                            fsx -= pair_f[k, 0]
                            fsy -= pair_f[k, 1]
                            fsz -= pair_f[k, 2]
                            msx += pair_mj[k, 0]
                            msy += pair_mj[k, 1]
                            msz += pair_mj[k, 2]
                            _accumulate(bout, b, pair_q[k, Q_FN], -pair_q[k, Q_FTX], -pair_q[k, Q_FTY],
                                        -pair_q[k, Q_FTZ], pair_q[k, Q_D], rad, pair_q[k, Q_ELJ],
                                        pair_q[k, Q_DSJ], pair_q[k, Q_DD])
                            i = pairs[k, 0]
                            lj = rad - 0.5 * pair_q[k, Q_D]
                            e = 1.0 / math.sqrt((sph_x[i, 0] - cx) ** 2 + (sph_x[i, 1] - cy) ** 2
                                                + (sph_x[i, 2] - cz) ** 2)
                            sph_point[s, 0] = cx + lj * e * (sph_x[i, 0] - cx)
                            sph_point[s, 1] = cy + lj * e * (sph_x[i, 1] - cy)
                            sph_point[s, 2] = cz + lj * e * (sph_x[i, 2] - cz)
                            touched = True
                            bi = sph_body[i]
                            mj = body_mat[bi]
                            if ev_on:
                                _ev_add(b, PK_BODY, bi, mj, params[mi, mj, P_ESTAR], params[mi, mj, P_PY],
                                        pair_q[k, Q_FN], pair_q[k, Q_D], pair_q[k, Q_DSJ], pair_q[k, Q_DD],
                                        rad * sph_rad[i] / (rad + sph_rad[i]), sph_point[s, 0], sph_point[s, 1],
                                        sph_point[s, 2], ev_key, ev_slot, ev_lost, ev_nopen)
                    if touched:
                        sph_force[s, 0] = fsx
                        sph_force[s, 1] = fsy
                        sph_force[s, 2] = fsz
                        fx, fy, fz, tx, ty, tz = _add_sphere(fx, fy, fz, tx, ty, tz, fsx, fsy, fsz, msx, msy, msz,
                                                             dx, dy, dz)
                    else:  # no force, nothing to add: the sums start at +0 and never turn -0, and
                        # adding +0 (what a zero force and moment add) changes no other number
                        sph_force[s, 0] = 0.0
                        sph_force[s, 1] = 0.0
                        sph_force[s, 2] = 0.0
                if ci >= 0:  # ---- the merged, curvature-corrected plane contacts
                    fx, fy, fz, tx, ty, tz, rtx, rty, rtz = _merged_planes(
                        law, b, dt, pos, vpred, wpred, Rm, inv_mass, inv_inertia, sph_first, sph_d, sph_x,
                        sph_rad, pl_point, pl_normal, pl_mat, params, mi, shear_pl, curv[ci], curv_k[ci],
                        curv_state, bout, sph_force, sph_point, fx, fy, fz, tx, ty, tz, rtx, rty, rtz,
                        has_motion, pl_vel, work_total, ev_on, ev_key, ev_slot, ev_lost, ev_nopen, reach_pl)
                was_active[b] = 1
            elif was_active[b] != 0:  # just left everything: clear the sphere slots once
                for s in range(sph_first[b], sph_first[b + 1]):
                    for p in range(P):
                        shear_pl[s, p, 0] = 0.0
                        shear_pl[s, p, 1] = 0.0
                        shear_pl[s, p, 2] = 0.0
                        shear_pl[s, p, 3] = 0.0
                    for q in range(msh_key.shape[1]):
                        msh_key[s, q, 0] = -1
                    sph_force[s, 0] = 0.0
                    sph_force[s, 1] = 0.0
                    sph_force[s, 2] = 0.0
                for p in range(curv_state.shape[1] if ci >= 0 else 0):
                    curv_state[b, p] = 0.0
                was_active[b] = 0
            if rtx != 0.0 or rty != 0.0 or rtz != 0.0:
                i_min = min(inertia[b, 0], min(inertia[b, 1], inertia[b, 2]))
                qx, qy, qz = cap_resistance(rtx, rty, rtz, wpred[b, 0], wpred[b, 1], wpred[b, 2], dt, i_min)
                # its work: each contact's power, scaled as the cap scales their sum
                fcap = dt * (qx * rtx + qy * rty + qz * rtz) / (rtx * rtx + rty * rty + rtz * rtz)
                bout[b, O_DISS] += fcap * bout[b, O_RDIS]
                if has_motion:
                    work_total[b] += fcap * bout[b, O_RWS]
                tx += qx
                ty += qy
                tz += qz
            if bout[b, O_TOUCH] > 0.0 and (imp_state[b, S_OPEN] == 0.0 or (
                    imp_state[b, S_REL] == 1.0 and bout[b, O_FN] > 0.0)):  # an impact opens
                _touch_state(b, imp_state, vpred, Lb, mass, inertia, gravity, pos, pe_ref, ref_normal)
            force[b, 0] = fx
            force[b, 1] = fy
            force[b, 2] = fz
            torque[b, 0] = tx
            torque[b, 1] = ty
            torque[b, 2] = tz
            _kick_step(b, 0.5 * dt, vel, Lb, mass, force, torque, gravity, Rm)
            diss_total[b] += bout[b, O_DISS]
            # ---- checks
            if not _finite_state(b, pos, vel):
                bstat[b] = BLOWUP_NAN
            elif bout[b, O_FRAC] > max_overlap_frac:
                bstat[b] = BLOWUP_OVERLAP
            # ---- impacts: a contact episode of the body with anything
            if bout[b, O_TOUCH] > 0.0 or imp_state[b, S_OPEN] == 1.0:
                _impact_update(b, t, dt, bout, gap_steps, imp_state, impacts, n_impacts, diss_total, bstat,
                               sph_first, sph_force, sph_point, pos, Rm, vel, vpred, Lb, mass, inertia,
                               gravity, pe_ref, ref_normal)
            imp_state[b, S_FN] = bout[b, O_FN]
            imp_state[b, S_D] = bout[b, O_D]
            imp_state[b, S_DD] = bout[b, O_DDEEP]
            if sl_on:  # ---- quiet steps towards sleep (issue 14)
                if (bout[b, O_TOUCH] > 0.0 and _rest_speed2(b, vel, Lb, inertia, reach) < sleep_v2[b]
                        and not (has_motion and _near_moving(b, skin, pos, Rm, box_c, box_h, pl_point, pl_normal,
                                                             pl_vel, has_mesh, msh_moving, msh_vel, sph_first,
                                                             cand_counts))):
                    quiet[b] += 1
                else:
                    quiet[b] = 0
            if record:  # does the frame show a contact in motion (adaptive recording)?
                busy[b] = 1 if ((bout[b, O_TOUCH] > 0.0 or imp_state[b, S_OPEN] == 1.0)
                                and _rest_speed2(b, vel, Lb, inertia, reach) >= rec_v2[b]) else 0
            ev_free = ev_key.shape[1]
            if ev_b:  # ---- contact events per partner
                ev_free = _ev_end(b, t, dt, ev_cycle, pos, Rm, ev_key, ev_slot, ev_out, ev_n, ev_lost, ev_nopen)
            # ---- will the next drift keep every sphere within skin / 2 of the list?
            if skin > 0.0 and bstat[b] == OK:
                if _rebuild_due(b, dt, skin, pos, quat, vel, Lb, inv_mass, inv_inertia, reach, force,
                                torque, gravity, Rm, pos_build, quat_build, sph_first, sph_off):
                    bstat[b] = REBUILD
            # the event buffer must hold the next step's (one per slot, with one to spare), and a new
            # partner find a slot
            if bstat[b] == OK and (ev_n[b] + ev_key.shape[1] >= ev_out.shape[1] or ev_free < 2):
                bstat[b] = EVENT_FULL
            if record:
                rec_work[nrec, b] = work_total[b]
                _record(b, nrec, bout, pos, quat, vel, Lb, mass, inertia, inv_inertia, gravity, Rm, active,
                        diss_total, pe_ref, sph_first, sph_force, sph_point, rec_pos, rec_quat, rec_vel,
                        rec_w, rec_fn, rec_ft, rec_def, rec_ke, rec_el, rec_pe, rec_diss, rec_sforce,
                        rec_spoint, record_contacts)
        if own_end:
            nrec, countdown, worst = _end_step(record, t, rec_time, nrec, countdown, stride, bstat, busy, rec_ctl)
            if worst != OK:
                if lazy_ok and not _wake_lazy(s0 + it + 1, lazy, dt, gravity, pos, vel, quat, Lb, mass, inertia,
                                              force, torque, Rm, bstat):
                    worst = BLOWUP_NAN
                return worst, it + 1, nrec, countdown
        it += 1
    if lazy_ok and not _wake_lazy(s0 + n_inner, lazy, dt, gravity, pos, vel, quat, Lb, mass, inertia, force, torque,
                                  Rm, bstat):
        return BLOWUP_NAN, n_inner, nrec, countdown
    return OK, n_inner, nrec, countdown


# without NRT, as _body_range: the reference counts of the arrays bound per pair cost more than
# the force of a pair out of contact (pass 2 of a pile of 20-sphere apples: 103 -> 13 ns per pair
# with pair_forces inlined, benchmarks/bench_vibration.py)
@njit(_nrt=False)
def _pair_range(k0, k1, porder, law, dt, pairs, sph_body, body_mat, sph_x, sph_rad, pos, vpred, wpred, Rm,
                inv_mass, inv_inertia, params, pair_shear, pair_f, pair_mi, pair_mj, pair_q, asleep):
    """Pass 2 for pairs ``porder[k0:k1]`` (an index array, the schedule's ``pair_id``; a pair
    of two sleeping bodies is not evaluated: its slots and spring keep their values)."""
    for kk in range(k0, k1):
        k = porder[kk]
        if asleep[sph_body[pairs[k, 0]]] != 0 and asleep[sph_body[pairs[k, 1]]] != 0:
            continue
        pair_forces(k, law, dt, pairs, sph_body, body_mat, sph_x, sph_rad, pos, vpred, wpred, Rm,
                    inv_mass, inv_inertia, params, pair_shear, pair_f, pair_mi, pair_mj, pair_q)


@njit(inline="always")
def _sparse_tick(rec_ctl, stride):
    """One step of the adaptive recording's sparse stride (``rec_ctl``, see :func:`_end_step`): does
    this step fall on it?"""
    if rec_ctl[0] <= stride:
        return True
    rec_ctl[1] -= 1
    if rec_ctl[1] <= 0:
        rec_ctl[1] = rec_ctl[0]
        return True
    return False


@njit(inline="always")
def _end_step(record, t, rec_time, nrec, countdown, stride, bstat, busy, rec_ctl):
    """After a step: the recorded frame's time, the countdown to the next; the step's status.

    Adaptive recording (``rec_ctl`` (2,) int64: the sparse stride, a multiple of ``stride``, and
    the steps to its next frame): a frame written at the dense ``stride`` is kept when it falls
    on the sparse stride or a body is ``busy`` (a contact in motion, :func:`_body_range`), else
    the next one overwrites it.  A sparse stride equal to ``stride`` keeps every frame."""
    keep = _sparse_tick(rec_ctl, stride)
    if record:
        if not keep:
            for b in range(busy.shape[0]):
                if busy[b] != 0:
                    keep = True
                    break
        if keep:
            rec_time[nrec] = t
            nrec += 1
        countdown = stride
    else:
        countdown -= 1
    return nrec, countdown, _worst(bstat)


def _make_steps(parallel):
    """The step kernel with ``prange`` over chunks of bodies and pairs (each writes only its
    own rows, so the results are the same for any thread count and chunking); the serial
    kernel :func:`steps_serial` calls the same :func:`_body_range` / :func:`_pair_range`."""
    loop = prange if parallel else range

    @njit(parallel=parallel)
    def steps(n_steps, step0, stride, t0, dt, law, gravity, skin, max_overlap_frac, gap_steps,
              n_chunks, skip_far, ref_normal,
              pos, quat, vel, Lb, mass, inertia, inv_mass, inv_inertia, reach, box_c, box_h,
              body_mat, force, torque, Rm, vpred, wpred, active, was_active, pos_build,
              quat_build, near_list, pair_body,
              sph_first, sph_body, sph_off, sph_rad, sph_x, sph_d, sph_force, sph_point, params,
              pl_point, pl_normal, pl_mat, shear_pl, pl_near,
              has_mesh, mesh, feat_mat, cand_counts, cand_tris, msh_key, msh_shear, mscr,
              pairs, pcount, jcount, jlist, pair_shear, pair_f, pair_mi, pair_mj, pair_q,
              bout, bstat, imp_state, impacts, n_impacts, diss_total, pe_ref,
              curv_idx, curv, curv_k, curv_state, ev,
              rec_time, rec_pos, rec_quat, rec_vel, rec_w, rec_fn, rec_ft, rec_def, rec_ke,
              rec_el, rec_pe, rec_diss, rec_sforce, rec_spoint, record_contacts, motd, sld, blk):
        """Advance the scene ``n_steps`` steps of ``dt`` (s) (see the module docstring).

        ``n_chunks``: chunks of bodies / pairs per parallel pass (unused serially).
        ``step0``: global steps done before this call; a frame is recorded after
        every global step that is a multiple of ``stride``.  ``force``/``torque``
        (B, 3) hold the forces of the current state on entry and on exit.
        ``near_list`` (B,) int8: the body has sphere pairs or mesh candidates;
        ``pair_body`` (B,) int8: it has sphere pairs (its pass 3 waits for pass 2;
        a body without pairs does pass 3 right after its pass 1).
        ``imp_state`` (B, N_IMP_STATE), carried between calls: [impact open, free
        steps, open impact index, overlap rate of the deepest contact, centre-of-mass
        velocity along ``ref_normal`` and mechanical energy at the start of the step,
        overlap and normal force of the previous step].  ``mscr``: per-thread scratch
        of the mesh contacts.  ``skip_far``: skip the sub-spheres of bodies clear of
        everything (exact; off only to measure what it saves).  ``curv_idx`` (B,):
        the body's curvature table in ``curv`` (C, 4, n_theta, n_phi), -1 for none;
        ``curv_k`` (C,): 1 (radius only) or 4 (radius and support point);
        ``curv_state`` (B, P): the radii of the open merged contacts (m).
        ``pl_near`` (B, P) int8: the body's bounding box reached plane ``p`` at its last
        evaluation (its spheres' histories with it may be nonzero; pass 3 meets a plane only
        with the spheres of bodies whose box reaches it).
        ``motd``: the moving surfaces (:func:`_body_range`); with motion the planes take
        the pose of each step from its table before the step's passes.  ``sld``: sleeping
        bodies and adaptive recording (:func:`_body_range`).
        Returns (status, steps done, frames recorded).
        """
        B = pos.shape[0]
        NPR = pairs.shape[0]
        (m_v, m_f, m_fn, m_fe, m_en, m_vn, m_tol, m_glo, m_gp, m_gn, m_cs, m_ct, m_tlo,
         m_thi) = mesh
        mscr0, mscr1, mscr2, mscr3, mscr4, mscr5, mscr6 = mscr
        (has_motion, pl_tab, pl_vel, work_total, rec_work, msh_vel, feat_surf, msh_moving, msh_tab, msh_pose,
         msh_c, sph_xm) = motd
        ev0, ev1, ev2, ev3, ev4, ev5, ev6, ev7, ev8 = ev
        blk0, blk1, blk2, blk3, blk4 = blk
        body_id, pair_id = blk0, blk1  # (the chunks take bodies and pairs in the schedule's order)
        off = B < 0  # chunks of one pass, the caller's end of step (a run-time boolean, as the serial call's)
        nch = n_chunks if parallel else 1
        nb = min(B, nch)
        npc = min(NPR, nch)
        nrec = 0
        countdown = stride - step0 % stride  # steps until the next recorded frame
        for step in range(n_steps):
            t = t0 + (step + 1) * dt
            record = countdown == 1
            if has_motion:
                _move_planes(step, pl_tab, pl_point, pl_normal, pl_vel)
                if msh_moving:
                    _move_mesh(step, msh_tab, msh_pose)
            # phase 0: pass 1 of every body and pass 3 of the bodies without pairs;
            # phase 1 (only with pairs): pass 2, then pass 3 of the bodies with pairs
            for phase in range(2 if NPR > 0 else 1):
                if phase == 1:
                    for c in loop(npc):
                        _pair_range(c * NPR // npc, (c + 1) * NPR // npc, pair_id, law, dt, pairs, sph_body,
                                    body_mat, sph_x, sph_rad, pos, vpred, wpred, Rm, inv_mass,
                                    inv_inertia, params, pair_shear, pair_f, pair_mi, pair_mj, pair_q, sld[1])
                for c in loop(nb):
                    # packed here: a parallel loop takes arrays, not tuples
                    bodies = (pos, quat, vel, Lb, mass, inertia, inv_mass, inv_inertia, reach, box_c, box_h,
                              body_mat, force, torque, Rm, vpred, wpred, active, was_active, pos_build,
                              quat_build, near_list, pair_body)
                    spheres = (sph_first, sph_off, sph_rad, sph_x, sph_d, sph_force, sph_point)
                    planes = (pl_point, pl_normal, pl_mat, shear_pl, pl_near)
                    meshd = ((m_v, m_f, m_fn, m_fe, m_en, m_vn, m_tol, m_glo, m_gp, m_gn, m_cs, m_ct, m_tlo,
                              m_thi), feat_mat, cand_counts, cand_tris, msh_key, msh_shear,
                             (mscr0, mscr1, mscr2, mscr3, mscr4, mscr5, mscr6))
                    pairsd = (pairs, pcount, jcount, jlist, pair_q, pair_f, pair_mi, pair_mj, pair_shear)
                    books = (bout, bstat, imp_state, impacts, n_impacts, diss_total, pe_ref)
                    recs = (rec_pos, rec_quat, rec_vel, rec_w, rec_fn, rec_ft, rec_def, rec_ke,
                            rec_el, rec_pe, rec_diss, rec_sforce, rec_spoint)
                    curvd = (curv_idx, curv, curv_k, curv_state)
                    motdd = (has_motion, pl_tab, pl_vel, work_total, rec_work, msh_vel, feat_surf, msh_moving,
                             msh_tab, msh_pose, msh_c, sph_xm)
                    evd = (ev0, ev1, ev2, ev3, ev4, ev5, ev6, ev7, ev8)
                    blkd = (blk0, blk1, blk2, blk3, blk4)
                    _body_range(c * B // nb, (c + 1) * B // nb, body_id, phase, off, off, t0, step,
                                np.int64(1), countdown, stride, rec_time, dt, law, gravity, skin, max_overlap_frac,
                                gap_steps, nrec, bodies, spheres, params, planes, has_mesh, meshd, pairsd, books,
                                recs, curvd, record_contacts, skip_far, ref_normal, motdd, evd, sld, blkd)
            nrec, countdown, worst = _end_step(record, t, rec_time, nrec, countdown, stride, bstat, sld[6], sld[8])
            if worst != OK:
                return worst, step + 1, nrec
        return OK, n_steps, nrec

    return steps


steps_parallel = _make_steps(True)


@njit
def steps_serial(n_steps, step0, stride, t0, dt, law, gravity, skin, max_overlap_frac, gap_steps,
                 n_chunks, skip_far, ref_normal,
                 pos, quat, vel, Lb, mass, inertia, inv_mass, inv_inertia, reach, box_c, box_h,
                 body_mat, force, torque, Rm, vpred, wpred, active, was_active, pos_build,
                 quat_build, near_list, pair_body,
                 sph_first, sph_body, sph_off, sph_rad, sph_x, sph_d, sph_force, sph_point, params,
                 pl_point, pl_normal, pl_mat, shear_pl, pl_near,
                 has_mesh, mesh, feat_mat, cand_counts, cand_tris, msh_key, msh_shear, mscr,
                 pairs, pcount, jcount, jlist, pair_shear, pair_f, pair_mi, pair_mj, pair_q,
                 bout, bstat, imp_state, impacts, n_impacts, diss_total, pe_ref,
                 curv_idx, curv, curv_k, curv_state, ev,
                 rec_time, rec_pos, rec_quat, rec_vel, rec_w, rec_fn, rec_ft, rec_def, rec_ke,
                 rec_el, rec_pe, rec_diss, rec_sforce, rec_spoint, record_contacts, motd, sld, blk):
    """:func:`steps_parallel` on one thread, the same arguments and results: plain loops
    (no parallel region per pass) and the state packed once per call, not per step (each
    packing costs a reference count per array: the cost of a whole step of one body);
    ``n_chunks`` is unused.  The pair pass is skipped when there are no pairs."""
    B = pos.shape[0]
    NPR = pairs.shape[0]
    bodies = (pos, quat, vel, Lb, mass, inertia, inv_mass, inv_inertia, reach, box_c, box_h,
              body_mat, force, torque, Rm, vpred, wpred, active, was_active, pos_build,
              quat_build, near_list, pair_body)
    spheres = (sph_first, sph_off, sph_rad, sph_x, sph_d, sph_force, sph_point)
    planes = (pl_point, pl_normal, pl_mat, shear_pl, pl_near)
    meshd = (mesh, feat_mat, cand_counts, cand_tris, msh_key, msh_shear, mscr)
    pairsd = (pairs, pcount, jcount, jlist, pair_q, pair_f, pair_mi, pair_mj, pair_shear)
    books = (bout, bstat, imp_state, impacts, n_impacts, diss_total, pe_ref)
    recs = (rec_pos, rec_quat, rec_vel, rec_w, rec_fn, rec_ft, rec_def, rec_ke,
            rec_el, rec_pe, rec_diss, rec_sforce, rec_spoint)
    curvd = (curv_idx, curv, curv_k, curv_state)
    # int64 (never a literal) at every call of _body_range: one compiled signature, not one per
    # constant (three copies of the engine's largest kernel, ~15 CPU-s of compiling each)
    zero = np.int64(0)
    countdown = stride - step0 % stride  # steps until the next recorded frame
    # every step in one call (one unpacking of the tuples); with pairs, in the schedule's order
    whole_step, own_end = NPR > 0, B >= 0  # (run-time booleans: one compiled signature with the parallel call's)
    status, done, nrec, countdown = _body_range(
        zero, B, blk[0], zero, whole_step, own_end, t0, zero, n_steps, countdown, stride, rec_time, dt, law, gravity,
        skin, max_overlap_frac, gap_steps, zero, bodies, spheres, params, planes, has_mesh, meshd, pairsd, books,
        recs, curvd, record_contacts, skip_far, ref_normal, motd, ev, sld, blk)
    return status, done, nrec


@njit
def initial_forces(law, pos, vel, Lb, mass, inertia, inv_mass, inv_inertia, body_mat, force,
                   torque, Rm, vpred, wpred, sph_first, sph_body, sph_off, sph_rad, sph_x, sph_d, params,
                   pl_point, pl_normal, pl_mat, shear_pl, pairs, pcount, jcount, jlist, curv_idx, curv,
                   curv_k, curv_state):
    """Forces of the current state before the first step (no step: the springs do not
    advance, the resistance torque is not capped; no mesh history).

    Used to start the leapfrog (with the bodies apart, the usual start, all are zero) and
    to test the force sums.  Fills ``force``/``torque`` (B, 3), ``sph_x``/``sph_d``.
    Serial: it runs once per run.
    """
    B = pos.shape[0]
    P = pl_point.shape[0]
    NPR = pairs.shape[0]
    for b in range(B):
        w0 = Lb[b, 0] * inv_inertia[b, 0]
        w1 = Lb[b, 1] * inv_inertia[b, 1]
        w2 = Lb[b, 2] * inv_inertia[b, 2]
        for k in range(3):
            vpred[b, k] = vel[b, k]
            wpred[b, k] = Rm[b, k, 0] * w0 + Rm[b, k, 1] * w1 + Rm[b, k, 2] * w2
        for s in range(sph_first[b], sph_first[b + 1]):
            for k in range(3):
                sph_d[s, k] = (Rm[b, k, 0] * sph_off[s, 0] + Rm[b, k, 1] * sph_off[s, 1]
                               + Rm[b, k, 2] * sph_off[s, 2])
                sph_x[s, k] = pos[b, k] + sph_d[s, k]
    pf = np.zeros((NPR, 3))
    pmi = np.zeros((NPR, 3))
    pmj = np.zeros((NPR, 3))
    pq = np.zeros((NPR, N_Q))
    psh = np.zeros((NPR, N_HIST))
    for k in range(NPR):
        pair_forces(k, law, 0.0, pairs, sph_body, body_mat, sph_x, sph_rad, pos, vpred, wpred, Rm,
                    inv_mass, inv_inertia, params, psh, pf, pmi, pmj, pq)
    bout = np.zeros((B, N_OUT))
    sph_force = np.zeros((sph_x.shape[0], 3))  # the merged contacts' booking, unused here
    sph_point = np.zeros((sph_x.shape[0], 3))
    ev_key0 = np.full((1, 1, 2), -1, np.int64)  # no contact events before the first step
    ev_slot0 = np.zeros((1, 1, N_EVS))
    ev_lost0 = np.zeros(1, np.int64)
    for b in range(B):
        fx = fy = fz = tx = ty = tz = 0.0
        rtx = rty = rtz = 0.0
        mi = body_mat[b]
        ci = curv_idx[b]
        for s in range(sph_first[b], sph_first[b + 1]):
            dx, dy, dz = sph_d[s, 0], sph_d[s, 1], sph_d[s, 2]
            rad = sph_rad[s]
            fsx = fsy = fsz = 0.0
            msx = msy = msz = 0.0
            for p in range(P if ci < 0 else 0):
                nx, ny, nz = pl_normal[p, 0], pl_normal[p, 1], pl_normal[p, 2]
                gap = ((sph_x[s, 0] - pl_point[p, 0]) * nx + (sph_x[s, 1] - pl_point[p, 1]) * ny
                       + (sph_x[s, 2] - pl_point[p, 2]) * nz)
                d = rad - gap
                if d <= 0.0:
                    continue
                rx, ry, rz = -gap * nx, -gap * ny, -gap * nz
                fn, fe, ftx, fty, ftz, sx, sy, sz, el, diss, ddc, hd = _surface_contact(
                    law, b, s, d, nx, ny, nz, rx, ry, rz, dx, dy, dz, vpred, wpred, Rm, inv_mass,
                    inv_inertia, rad, params, mi, pl_mat[p], shear_pl[s, p, 0], shear_pl[s, p, 1],
                    shear_pl[s, p, 2], shear_pl[s, p, 3], 0.0, 0.0, 0.0, 0.0)
                shear_pl[s, p, 0] = sx
                shear_pl[s, p, 1] = sy
                shear_pl[s, p, 2] = sz
                fsx, fsy, fsz, msx, msy, msz = _add_contact(fsx, fsy, fsz, msx, msy, msz, fn, nx, ny, nz, ftx, fty,
                                                            ftz, rx, ry, rz)
                if fn > 0.0:
                    qx, qy, qz = _resistance(params, mi, pl_mat[p], fn, rad, d, wpred[b, 0], wpred[b, 1], wpred[b, 2],
                                             nx, ny, nz)
                    rtx += qx
                    rty += qy
                    rtz += qz
            for k in range(pcount[s], pcount[s + 1]):
                fsx += pf[k, 0]
                fsy += pf[k, 1]
                fsz += pf[k, 2]
            for q in range(jcount[s], jcount[s + 1]):
                k = jlist[q]
                fsx -= pf[k, 0]
                fsy -= pf[k, 1]
                fsz -= pf[k, 2]
            fx, fy, fz, tx, ty, tz = _add_sphere(fx, fy, fz, tx, ty, tz, fsx, fsy, fsz, msx, msy, msz, dx, dy, dz)
        if ci >= 0:
            fx, fy, fz, tx, ty, tz, rtx, rty, rtz = _merged_planes(
                law, b, 0.0, pos, vpred, wpred, Rm, inv_mass, inv_inertia, sph_first, sph_d, sph_x, sph_rad,
                pl_point, pl_normal, pl_mat, params, mi, shear_pl, curv[ci], curv_k[ci], curv_state, bout,
                sph_force, sph_point, fx, fy, fz, tx, ty, tz, rtx, rty, rtz, False, np.zeros((P, 6)),
                np.zeros(B), False, ev_key0, ev_slot0, ev_lost0, ev_lost0, np.int64(-1))
        force[b, 0] = fx
        force[b, 1] = fy
        force[b, 2] = fz
        torque[b, 0] = tx + rtx
        torque[b, 1] = ty + rty
        torque[b, 2] = tz + rtz
