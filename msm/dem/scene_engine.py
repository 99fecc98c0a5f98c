"""The numba kernels of a many-body scene: B rigid multi-sphere bodies, sub-sphere
pairs between bodies, planes and one (merged) triangle-mesh surface.

The conventions are those of :mod:`msm.dem.engine` (whose small frozen
helpers it reuses): struct of arrays, body-frame angular momentum ``Lb`` in
the principal frame, kick-drift-kick leapfrog with the DLM free rotation,
damping forces from the velocity predicted at the full step, a Mindlin
tangential spring with history and a Coulomb cap, and the seed sums

    f_ps = sum_c f_psc,   M_t,ps = sum_c r_psc x f_t,psc,
    f_p = sum_s f_ps,     M_p = sum_s (d_ps x f_ps + M_t,ps).

One step is three parallel passes, each writing only its own rows (no shared
``+=``; the summation order is fixed, so results do not depend on the thread
count):

1. over bodies: half kick, drift, free rotation; for a body near anything
   (a plane, the mesh's candidate list or the pair list) the predicted
   full-step velocities and its sub-sphere centres;
2. over sphere pairs of the Verlet list: the pair force into the pair's own
   slot (force on ``i``, torques on ``i`` and ``j``, energies);
3. over bodies: per sub-sphere, the plane and mesh contacts and the gather of
   its pair slots (rows where it is ``i``, then rows where it is ``j``, both
   in list order) into ``f_ps``, ``M_t,ps``; the body sums; the second half
   kick; checks, impacts and recording.

The effective mass of a pair contact takes both bodies' rotation into account:
1/m* = 1/m_a + (a_a x n).I_a^-1(a_a x n) + 1/m_b + (a_b x n).I_b^-1(a_b x n),
``a`` from each centre of mass to the contact point.

A body whose bounding sphere is clear of every plane and which has neither
pairs nor mesh candidates skips its sub-spheres (exact).  The Verlet lists stay
valid while every sphere has moved less than ``skin / 2`` since they were
built; pass 3 bounds each body's sphere displacement after the next drift and
returns ``REBUILD`` at the end of a step before that can be exceeded.
"""
from __future__ import annotations

import math

import numpy as np
from numba import prange

from .._jit import pnjit, njit
from .engine import _kick, free_rotation, kinetic_energy, normal_force, quat_to_matrix
from .meshsurface import _sphere_contacts

# columns of the (M, M, N_PARAMS) material-pair table
P_ESTAR, P_GSTAR, P_ZETA, P_MU, P_KLIN, P_SHARE = range(6)
N_PARAMS = 6
# columns of the per-pair output slots
Q_FN, Q_FTX, Q_FTY, Q_FTZ, Q_D, Q_ELI, Q_ELJ, Q_DSI, Q_DSJ, Q_DD = range(10)
N_Q = 10
# per-body per-step totals
O_FN, O_FTX, O_FTY, O_FTZ, O_D, O_EL, O_TOUCH, O_FRAC, O_DISS, O_DDEEP = range(10)
N_OUT = 10
# impact table columns
(I_TSTART, I_TEND, I_PEAKF, I_PEAKFT, I_MAXDEF, I_VIN, I_VOUT, I_D0, I_D1,
 I_PX, I_PY, I_PZ) = range(12)
N_IMPACT = 12
# status codes
OK, BLOWUP_NAN, BLOWUP_OVERLAP, IMPACT_OVERFLOW, REBUILD, MESH_OVERFLOW = range(6)
MAX_MESH_CONTACTS = 6  # history slots per sub-sphere for mesh features


@njit(inline="always")
def _tangential(law, sx, sy, sz, vtx, vty, vtz, nx, ny, nz, dt, fn, d, Rc, meff, gstar, zeta,
                mu, klin):
    """Mindlin spring update and Coulomb cap.

    Returns (ftx, fty, ftz, sx, sy, sz, elastic energy, dissipated energy this step).
    The force opposes the relative tangential velocity ``vt`` of the sphere.
    """
    sn = sx * nx + sy * ny + sz * nz
    sx -= sn * nx
    sy -= sn * ny
    sz -= sn * nz
    if mu <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    if law == 3:
        kt = 2.0 / 7.0 * klin
    else:
        kt = 8.0 * gstar * math.sqrt(Rc * d)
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
        sx = -ftx / kt
        sy = -fty / kt
        sz = -ftz / kt
    e_new = 0.5 * kt * (sx * sx + sy * sy + sz * sz)
    diss = -(ftx * vtx + fty * vty + ftz * vtz) * dt - (e_new - e_old)
    return ftx, fty, ftz, sx, sy, sz, e_new, diss


@njit(inline="always")
def _surface_contact(law, b, s, d, nx, ny, nz, rx, ry, rz, dx, dy, dz, vel, w, Rb, mass, inertia,
                     rad, params, mi, mj, sx, sy, sz, dt):
    """One sphere-surface contact (normal ``n`` from the surface to the centre).

    ``r`` sphere centre -> contact point, ``d_`` centre of mass -> sphere centre (world).
    Returns (fn, fe, ftx, fty, ftz, sx, sy, sz, elastic, dissipated, dd).
    """
    ax, ay, az = dx + rx, dy + ry, dz + rz
    vx = vel[b, 0] + w[b, 1] * az - w[b, 2] * ay
    vy = vel[b, 1] + w[b, 2] * ax - w[b, 0] * az
    vz = vel[b, 2] + w[b, 0] * ay - w[b, 1] * ax
    vn = vx * nx + vy * ny + vz * nz
    dd = -vn
    ux = ay * nz - az * ny
    uy = az * nx - ax * nz
    uz = ax * ny - ay * nx
    ubx = Rb[0, 0] * ux + Rb[1, 0] * uy + Rb[2, 0] * uz
    uby = Rb[0, 1] * ux + Rb[1, 1] * uy + Rb[2, 1] * uz
    ubz = Rb[0, 2] * ux + Rb[1, 2] * uy + Rb[2, 2] * uz
    meff = 1.0 / (1.0 / mass[b] + ubx * ubx / inertia[b, 0] + uby * uby / inertia[b, 1]
                  + ubz * ubz / inertia[b, 2])
    zeta = params[mi, mj, P_ZETA]
    klin = params[mi, mj, P_KLIN]
    fn, fe, _ = normal_force(law, d, dd, rad, meff, params[mi, mj, P_ESTAR], zeta, klin)
    ftx, fty, ftz, sx, sy, sz, et, dt_diss = _tangential(
        law, sx, sy, sz, vx - vn * nx, vy - vn * ny, vz - vn * nz, nx, ny, nz, dt, fn, d, rad,
        meff, params[mi, mj, P_GSTAR], zeta, params[mi, mj, P_MU], klin)
    el = (0.5 * fe * d if law == 3 else 0.4 * fe * d) + et
    diss = (fn - fe) * dd * dt + dt_diss
    return fn, fe, ftx, fty, ftz, sx, sy, sz, el, diss, dd


@njit(inline="always")
def _accumulate(out, fn, ftx, fty, ftz, d, rad, el, diss, dd):
    out[O_FN] += fn
    out[O_FTX] += ftx
    out[O_FTY] += fty
    out[O_FTZ] += ftz
    if d > out[O_D]:
        out[O_D] = d
        out[O_DDEEP] = dd
    if d / rad > out[O_FRAC]:
        out[O_FRAC] = d / rad
    out[O_EL] += el
    out[O_DISS] += diss
    out[O_TOUCH] = 1.0


@njit
def world_spheres(pos, Rm, sph_body, sph_off, sph_x):
    """Sub-sphere centres in the world frame: x_s = p_b + R_b d_s (all spheres)."""
    for s in range(sph_body.shape[0]):
        b = sph_body[s]
        for k in range(3):
            sph_x[s, k] = pos[b, k] + (Rm[b, k, 0] * sph_off[s, 0] + Rm[b, k, 1] * sph_off[s, 1]
                                       + Rm[b, k, 2] * sph_off[s, 2])


@njit
def rotations(quat, Rm):
    for b in range(quat.shape[0]):
        quat_to_matrix(quat[b], Rm[b])


@njit
def pair_forces(k, law, dt, pairs, sph_body, body_mat, sph_x, sph_rad, pos, vel, w, Rm, mass,
                inertia, params, pair_shear, pair_f, pair_mi, pair_mj, pair_q):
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
        ux = ay * nz - az * ny
        uy = az * nx - ax * nz
        uz = ax * ny - ay * nx
        ubx = Rm[b, 0, 0] * ux + Rm[b, 1, 0] * uy + Rm[b, 2, 0] * uz
        uby = Rm[b, 0, 1] * ux + Rm[b, 1, 1] * uy + Rm[b, 2, 1] * uz
        ubz = Rm[b, 0, 2] * ux + Rm[b, 1, 2] * uy + Rm[b, 2, 2] * uz
        inv += (1.0 / mass[b] + ubx * ubx / inertia[b, 0] + uby * uby / inertia[b, 1]
                + ubz * ubz / inertia[b, 2])
    meff = 1.0 / inv
    mi = body_mat[bi]
    mj = body_mat[bj]
    Rc = ri * rj / (ri + rj)
    zeta = params[mi, mj, P_ZETA]
    klin = params[mi, mj, P_KLIN]
    fn, fe, _ = normal_force(law, d, dd, Rc, meff, params[mi, mj, P_ESTAR], zeta, klin)
    ftx, fty, ftz, sx, sy, sz, et, tdiss = _tangential(
        law, pair_shear[k, 0], pair_shear[k, 1], pair_shear[k, 2], vx - vn * nx, vy - vn * ny,
        vz - vn * nz, nx, ny, nz, dt, fn, d, Rc, meff, params[mi, mj, P_GSTAR], zeta,
        params[mi, mj, P_MU], klin)
    pair_shear[k, 0] = sx
    pair_shear[k, 1] = sy
    pair_shear[k, 2] = sz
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
    el = (0.5 * fe * d if law == 3 else 0.4 * fe * d) + et
    diss = (fn - fe) * dd * dt + tdiss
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


@njit
def _mesh_sphere(law, b, s, cx, cy, cz, dx, dy, dz, sph_x, sph_rad, vel, w, Rb, mass, inertia, params,
                 mi, mesh, feat_mat, cand_counts, cand_tris, msh_key, msh_shear, dt, out, res):
    """Contacts of sphere ``s`` with the mesh; adds force/torque to ``res`` (6,).

    Returns 0, or MESH_OVERFLOW when the sphere has more contacts than history slots.
    """
    (vertices, faces, face_normals, face_edges, edge_nfaces, vertex_nfaces, tri_tol,
     grid_lo, grid_pitch, grid_n, cell_start, cell_tris, tri_cell_lo, tri_cell_hi) = mesh
    tris = cand_tris[cand_counts[s]:cand_counts[s + 1]]
    nslot = msh_key.shape[1]
    dummy_i = np.empty(0, np.int32)
    dummy_f = np.empty((0, 2), np.int64)
    dummy_d = np.empty(0)
    dummy_v = np.empty((0, 3))
    m = 0
    if tris.shape[0] > 0:
        m = _sphere_contacts(s, sph_x, sph_rad, tris, vertices, faces, face_normals, face_edges,
                             edge_nfaces, vertex_nfaces, tri_tol, 0, False, dummy_i, dummy_f,
                             dummy_d, dummy_v, dummy_v)
    if m == 0:
        for q in range(nslot):
            msh_key[s, q, 0] = -1
        return 0
    if m > nslot:
        return MESH_OVERFLOW
    o_s = np.empty(m, np.int32)
    o_f = np.empty((m, 2), np.int64)
    o_d = np.empty(m)
    o_n = np.empty((m, 3))
    o_p = np.empty((m, 3))
    _sphere_contacts(s, sph_x, sph_rad, tris, vertices, faces, face_normals, face_edges, edge_nfaces,
                     vertex_nfaces, tri_tol, 0, True, o_s, o_f, o_d, o_n, o_p)
    new_shear = np.zeros((m, 3))
    rad = sph_rad[s]
    for c in range(m):
        kind = o_f[c, 0]
        idx = o_f[c, 1]
        sx = sy = sz = 0.0
        for q in range(nslot):  # history of the same feature
            if msh_key[s, q, 0] == kind and msh_key[s, q, 1] == idx:
                sx, sy, sz = msh_shear[s, q, 0], msh_shear[s, q, 1], msh_shear[s, q, 2]
                break
        nx, ny, nz = o_n[c, 0], o_n[c, 1], o_n[c, 2]
        rx, ry, rz = o_p[c, 0] - cx, o_p[c, 1] - cy, o_p[c, 2] - cz
        mj = feat_mat[kind, idx]
        fn, fe, ftx, fty, ftz, sx, sy, sz, el, diss, dd = _surface_contact(
            law, b, s, o_d[c], nx, ny, nz, rx, ry, rz, dx, dy, dz, vel, w, Rb, mass, inertia, rad,
            params, mi, mj, sx, sy, sz, dt)
        new_shear[c, 0] = sx
        new_shear[c, 1] = sy
        new_shear[c, 2] = sz
        share = params[mi, mj, P_SHARE]
        _accumulate(out, fn, ftx, fty, ftz, o_d[c], rad, share * el, share * diss, dd)
        res[0] += fn * nx + ftx
        res[1] += fn * ny + fty
        res[2] += fn * nz + ftz
        res[3] += ry * ftz - rz * fty
        res[4] += rz * ftx - rx * ftz
        res[5] += rx * fty - ry * ftx
        res[6] = o_p[c, 0]
        res[7] = o_p[c, 1]
        res[8] = o_p[c, 2]
    for q in range(nslot):
        if q < m:
            msh_key[s, q, 0] = o_f[q, 0]
            msh_key[s, q, 1] = o_f[q, 1]
            msh_shear[s, q, 0] = new_shear[q, 0]
            msh_shear[s, q, 1] = new_shear[q, 1]
            msh_shear[s, q, 2] = new_shear[q, 2]
        else:
            msh_key[s, q, 0] = -1
    return 0


@pnjit
def scene_steps(n_steps, step0, stride, t0, dt, law, gravity, skin, max_overlap_frac, gap_steps,
                # bodies
                pos, quat, vel, Lb, mass, inertia, reach, body_mat, force, torque, Rm,
                vpred, wpred, active, was_active, pos_build, quat_build, near_list,
                # sub-spheres
                sph_first, sph_body, sph_off, sph_rad, sph_x, sph_force, sph_point,
                params,
                # planes
                pl_point, pl_normal, pl_mat, shear_pl,
                # mesh
                has_mesh, mesh, feat_mat, cand_counts, cand_tris, msh_key, msh_shear,
                # pairs
                pairs, pcount, jcount, jlist, pair_shear, pair_f, pair_mi, pair_mj, pair_q,
                # per body bookkeeping
                bout, bstat, imp_state, impacts, n_impacts, diss_total, pe_ref,
                # recording
                rec_time, rec_pos, rec_quat, rec_vel, rec_w, rec_fn, rec_ft, rec_def, rec_ke,
                rec_el, rec_pe, rec_diss, rec_sforce, rec_spoint, record_contacts):
    """Advance the scene ``n_steps`` steps of ``dt`` (s) (see the module docstring).

    ``step0``: global steps done before this call; a frame is recorded after
    every global step that is a multiple of ``stride``.  ``force``/``torque``
    (B, 3) hold the forces of the current state on entry and on exit.
    ``near_list`` (B,) int8: the body has sphere pairs or mesh candidates.
    ``imp_state`` (B, 8), carried between calls: [impact open, free steps,
    open impact index, -, -, -, overlap of the previous step, normal force of
    the previous step].  Returns (status, steps done, frames recorded).
    """
    B = pos.shape[0]
    P = pl_point.shape[0]
    NPR = pairs.shape[0]
    nrec = 0
    for step in range(n_steps):
        t = t0 + (step + 1) * dt
        record = (step0 + step + 1) % stride == 0
        # ---- pass 1: half kick, drift, rotation, predicted velocities, sphere centres
        for b in prange(B):
            Rb = Rm[b]
            _kick(b, 0.5 * dt, vel, Lb, mass, force, torque, gravity, Rb)
            pos[b, 0] += dt * vel[b, 0]
            pos[b, 1] += dt * vel[b, 1]
            pos[b, 2] += dt * vel[b, 2]
            free_rotation(quat[b], Lb[b], inertia[b], dt)
            quat_to_matrix(quat[b], Rb)
            act = near_list[b] != 0
            if not act:
                for p in range(P):
                    gap = ((pos[b, 0] - pl_point[p, 0]) * pl_normal[p, 0]
                           + (pos[b, 1] - pl_point[p, 1]) * pl_normal[p, 1]
                           + (pos[b, 2] - pl_point[p, 2]) * pl_normal[p, 2])
                    if gap < reach[b]:
                        act = True
                        break
            active[b] = 1 if act else 0
            if act:
                hm = 0.5 * dt / mass[b]
                for k in range(3):
                    vpred[b, k] = vel[b, k] + hm * force[b, k] + 0.5 * dt * gravity[k]
                l0 = Lb[b, 0] + 0.5 * dt * (Rb[0, 0] * torque[b, 0] + Rb[1, 0] * torque[b, 1] + Rb[2, 0] * torque[b, 2])
                l1 = Lb[b, 1] + 0.5 * dt * (Rb[0, 1] * torque[b, 0] + Rb[1, 1] * torque[b, 1] + Rb[2, 1] * torque[b, 2])
                l2 = Lb[b, 2] + 0.5 * dt * (Rb[0, 2] * torque[b, 0] + Rb[1, 2] * torque[b, 1] + Rb[2, 2] * torque[b, 2])
                w0 = l0 / inertia[b, 0]
                w1 = l1 / inertia[b, 1]
                w2 = l2 / inertia[b, 2]
                for k in range(3):
                    wpred[b, k] = Rb[k, 0] * w0 + Rb[k, 1] * w1 + Rb[k, 2] * w2
                for s in range(sph_first[b], sph_first[b + 1]):
                    for k in range(3):
                        sph_x[s, k] = pos[b, k] + (Rb[k, 0] * sph_off[s, 0] + Rb[k, 1] * sph_off[s, 1]
                                                   + Rb[k, 2] * sph_off[s, 2])
        # ---- pass 2: sphere pairs, each into its own slot
        for k in prange(NPR):
            pair_forces(k, law, dt, pairs, sph_body, body_mat, sph_x, sph_rad, pos, vpred, wpred, Rm,
                        mass, inertia, params, pair_shear, pair_f, pair_mi, pair_mj, pair_q)
        # ---- pass 3: per sphere sums, body sums, second half kick, bookkeeping
        for b in prange(B):
            Rb = Rm[b]
            out = bout[b]
            for c in range(N_OUT):
                out[c] = 0.0
            bstat[b] = OK
            fx = fy = fz = 0.0
            tx = ty = tz = 0.0
            if active[b] != 0:
                mi = body_mat[b]
                res = np.zeros(9 if has_mesh else 1)
                for s in range(sph_first[b], sph_first[b + 1]):
                    dx = sph_x[s, 0] - pos[b, 0]
                    dy = sph_x[s, 1] - pos[b, 1]
                    dz = sph_x[s, 2] - pos[b, 2]
                    cx, cy, cz = sph_x[s, 0], sph_x[s, 1], sph_x[s, 2]
                    rad = sph_rad[s]
                    fsx = fsy = fsz = 0.0
                    msx = msy = msz = 0.0
                    touched = False
                    for p in range(P):
                        nx, ny, nz = pl_normal[p, 0], pl_normal[p, 1], pl_normal[p, 2]
                        gap = (cx - pl_point[p, 0]) * nx + (cy - pl_point[p, 1]) * ny + (cz - pl_point[p, 2]) * nz
                        d = rad - gap
                        if d <= 0.0:
                            shear_pl[s, p, 0] = 0.0
                            shear_pl[s, p, 1] = 0.0
                            shear_pl[s, p, 2] = 0.0
                            continue
                        rx, ry, rz = -gap * nx, -gap * ny, -gap * nz
                        mj = pl_mat[p]
                        fn, fe, ftx, fty, ftz, sx, sy, sz, el, diss, ddc = _surface_contact(
                            law, b, s, d, nx, ny, nz, rx, ry, rz, dx, dy, dz, vpred, wpred, Rb, mass,
                            inertia, rad, params, mi, mj, shear_pl[s, p, 0], shear_pl[s, p, 1],
                            shear_pl[s, p, 2], dt)
                        shear_pl[s, p, 0] = sx
                        shear_pl[s, p, 1] = sy
                        shear_pl[s, p, 2] = sz
                        share = params[mi, mj, P_SHARE]
                        _accumulate(out, fn, ftx, fty, ftz, d, rad, share * el, share * diss, ddc)
                        fsx += fn * nx + ftx
                        fsy += fn * ny + fty
                        fsz += fn * nz + ftz
                        msx += ry * ftz - rz * fty
                        msy += rz * ftx - rx * ftz
                        msz += rx * fty - ry * ftx
                        sph_point[s, 0] = cx + rx
                        sph_point[s, 1] = cy + ry
                        sph_point[s, 2] = cz + rz
                        touched = True
                    if has_mesh:
                        for c in range(9):
                            res[c] = 0.0
                        st = _mesh_sphere(law, b, s, cx, cy, cz, dx, dy, dz, sph_x, sph_rad, vpred,
                                          wpred, Rb, mass, inertia, params, mi, mesh, feat_mat,
                                          cand_counts, cand_tris, msh_key, msh_shear, dt, out, res)
                        if st != OK:
                            bstat[b] = st
                        if res[0] != 0.0 or res[1] != 0.0 or res[2] != 0.0:
                            fsx += res[0]
                            fsy += res[1]
                            fsz += res[2]
                            msx += res[3]
                            msy += res[4]
                            msz += res[5]
                            sph_point[s, 0] = res[6]
                            sph_point[s, 1] = res[7]
                            sph_point[s, 2] = res[8]
                            touched = True
                    # pair slots: as i (list order), then as j (list order)
                    for k in range(pcount[s], pcount[s + 1]):
                        if pair_q[k, Q_D] > 0.0:
                            fsx += pair_f[k, 0]
                            fsy += pair_f[k, 1]
                            fsz += pair_f[k, 2]
                            msx += pair_mi[k, 0]
                            msy += pair_mi[k, 1]
                            msz += pair_mi[k, 2]
                            _accumulate(out, pair_q[k, Q_FN], pair_q[k, Q_FTX], pair_q[k, Q_FTY],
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
                    for q in range(jcount[s], jcount[s + 1]):
                        k = jlist[q]
                        if pair_q[k, Q_D] > 0.0:
                            fsx -= pair_f[k, 0]
                            fsy -= pair_f[k, 1]
                            fsz -= pair_f[k, 2]
                            msx += pair_mj[k, 0]
                            msy += pair_mj[k, 1]
                            msz += pair_mj[k, 2]
                            _accumulate(out, pair_q[k, Q_FN], -pair_q[k, Q_FTX], -pair_q[k, Q_FTY],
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
                    if not touched:
                        fsx = fsy = fsz = 0.0
                    sph_force[s, 0] = fsx
                    sph_force[s, 1] = fsy
                    sph_force[s, 2] = fsz
                    fx += fsx
                    fy += fsy
                    fz += fsz
                    tx += dy * fsz - dz * fsy + msx
                    ty += dz * fsx - dx * fsz + msy
                    tz += dx * fsy - dy * fsx + msz
                was_active[b] = 1
            elif was_active[b] != 0:  # just left everything: clear the sphere slots once
                for s in range(sph_first[b], sph_first[b + 1]):
                    for p in range(P):
                        shear_pl[s, p, 0] = 0.0
                        shear_pl[s, p, 1] = 0.0
                        shear_pl[s, p, 2] = 0.0
                    for q in range(msh_key.shape[1]):
                        msh_key[s, q, 0] = -1
                    sph_force[s, 0] = 0.0
                    sph_force[s, 1] = 0.0
                    sph_force[s, 2] = 0.0
                was_active[b] = 0
            force[b, 0] = fx
            force[b, 1] = fy
            force[b, 2] = fz
            torque[b, 0] = tx
            torque[b, 1] = ty
            torque[b, 2] = tz
            _kick(b, 0.5 * dt, vel, Lb, mass, force, torque, gravity, Rb)
            diss_total[b] += out[O_DISS]
            # ---- checks
            if not (math.isfinite(pos[b, 0]) and math.isfinite(pos[b, 1]) and math.isfinite(pos[b, 2])
                    and math.isfinite(vel[b, 0]) and math.isfinite(vel[b, 1]) and math.isfinite(vel[b, 2])):
                bstat[b] = BLOWUP_NAN
            elif out[O_FRAC] > max_overlap_frac:
                bstat[b] = BLOWUP_OVERLAP
            # ---- impacts: a contact episode of the body with anything
            touching = out[O_TOUCH] > 0.0
            if touching:
                ft = math.sqrt(out[O_FTX] ** 2 + out[O_FTY] ** 2 + out[O_FTZ] ** 2)
                if imp_state[b, 0] == 0.0:
                    k = int(n_impacts[b])
                    if k >= impacts.shape[1]:
                        bstat[b] = IMPACT_OVERFLOW
                    else:
                        n_impacts[b] += 1
                        imp_state[b, 0] = 1.0
                        imp_state[b, 2] = k
                        vin = out[O_DDEEP]
                        frac = out[O_D] / (vin * dt) if vin > 0.0 else 1.0
                        impacts[b, k, I_TSTART] = t - dt * min(frac, 1.0)
                        impacts[b, k, I_TEND] = t
                        impacts[b, k, I_PEAKF] = 0.0
                        impacts[b, k, I_PEAKFT] = 0.0
                        impacts[b, k, I_MAXDEF] = 0.0
                        impacts[b, k, I_VIN] = vin
                        impacts[b, k, I_VOUT] = 0.0
                        impacts[b, k, I_D0] = diss_total[b] - out[O_DISS]
                        impacts[b, k, I_D1] = diss_total[b]
                if imp_state[b, 0] == 1.0:
                    k = int(imp_state[b, 2])
                    imp_state[b, 1] = 0.0
                    if out[O_FN] > impacts[b, k, I_PEAKF]:
                        impacts[b, k, I_PEAKF] = out[O_FN]
                        wsum = 0.0
                        px = py = pz = 0.0
                        for s in range(sph_first[b], sph_first[b + 1]):
                            fs = abs(sph_force[s, 0]) + abs(sph_force[s, 1]) + abs(sph_force[s, 2])
                            if fs > 0.0:
                                wsum += fs
                                px += fs * (sph_point[s, 0] - pos[b, 0])
                                py += fs * (sph_point[s, 1] - pos[b, 1])
                                pz += fs * (sph_point[s, 2] - pos[b, 2])
                        if wsum > 0.0:
                            px /= wsum
                            py /= wsum
                            pz /= wsum
                            impacts[b, k, I_PX] = Rb[0, 0] * px + Rb[1, 0] * py + Rb[2, 0] * pz
                            impacts[b, k, I_PY] = Rb[0, 1] * px + Rb[1, 1] * py + Rb[2, 1] * pz
                            impacts[b, k, I_PZ] = Rb[0, 2] * px + Rb[1, 2] * py + Rb[2, 2] * pz
                    if ft > impacts[b, k, I_PEAKFT]:
                        impacts[b, k, I_PEAKFT] = ft
                    if out[O_D] > impacts[b, k, I_MAXDEF]:
                        impacts[b, k, I_MAXDEF] = out[O_D]
                    impacts[b, k, I_D1] = diss_total[b]
            if imp_state[b, 0] == 1.0:
                k = int(imp_state[b, 2])
                fprev = imp_state[b, 7]
                if out[O_FN] > 0.0:
                    impacts[b, k, I_TEND] = t
                    impacts[b, k, I_VOUT] = -out[O_DDEEP]
                elif fprev > 0.0:
                    if touching:
                        impacts[b, k, I_TEND] = t - dt + dt * fprev / (fprev - out[O_FN])
                    else:
                        vsep = -imp_state[b, 3]
                        frac = imp_state[b, 6] / (vsep * dt) if vsep > 0.0 else 1.0
                        impacts[b, k, I_TEND] = t - dt + dt * min(frac, 1.0)
                if not touching:
                    imp_state[b, 1] += 1.0
                    if imp_state[b, 1] >= gap_steps:
                        imp_state[b, 0] = 0.0
            imp_state[b, 7] = out[O_FN]
            imp_state[b, 6] = out[O_D]
            imp_state[b, 3] = out[O_DDEEP]
            # ---- will the next drift keep every sphere within skin / 2 of the list?
            if skin > 0.0 and bstat[b] == OK:
                ex = pos[b, 0] - pos_build[b, 0]
                ey = pos[b, 1] - pos_build[b, 1]
                ez = pos[b, 2] - pos_build[b, 2]
                qd = (quat[b, 0] * quat_build[b, 0] + quat[b, 1] * quat_build[b, 1]
                      + quat[b, 2] * quat_build[b, 2] + quat[b, 3] * quat_build[b, 3])
                disp = math.sqrt(ex * ex + ey * ey + ez * ez) + 2.0 * reach[b] * math.sqrt(max(0.0, 1.0 - qd * qd))
                hm = 0.5 * dt / mass[b]
                vv = 0.0
                for k in range(3):
                    vk = vel[b, k] + hm * force[b, k] + 0.5 * dt * gravity[k]
                    vv += vk * vk
                ll = 0.0
                for k in range(3):
                    lk = Lb[b, k] + 0.5 * dt * (Rb[0, k] * torque[b, 0] + Rb[1, k] * torque[b, 1]
                                                + Rb[2, k] * torque[b, 2])
                    ll += lk * lk
                imin = min(inertia[b, 0], min(inertia[b, 1], inertia[b, 2]))
                disp += dt * (math.sqrt(vv) + reach[b] * math.sqrt(ll) / imin)
                if disp > 0.5 * skin:
                    bstat[b] = REBUILD
            # ---- recording
            if record:
                r = nrec
                for k in range(3):
                    rec_pos[r, b, k] = pos[b, k]
                    rec_vel[r, b, k] = vel[b, k]
                for k in range(4):
                    rec_quat[r, b, k] = quat[b, k]
                wbx = Lb[b, 0] / inertia[b, 0]
                wby = Lb[b, 1] / inertia[b, 1]
                wbz = Lb[b, 2] / inertia[b, 2]
                for k in range(3):
                    rec_w[r, b, k] = Rb[k, 0] * wbx + Rb[k, 1] * wby + Rb[k, 2] * wbz
                rec_fn[r, b] = out[O_FN]
                rec_ft[r, b] = math.sqrt(out[O_FTX] ** 2 + out[O_FTY] ** 2 + out[O_FTZ] ** 2)
                rec_def[r, b] = out[O_D]
                rec_ke[r, b] = kinetic_energy(b, vel, Lb, mass, inertia)
                rec_el[r, b] = out[O_EL]
                rec_diss[r, b] = diss_total[b]
                rec_pe[r, b] = -mass[b] * (gravity[0] * (pos[b, 0] - pe_ref[b, 0])
                                           + gravity[1] * (pos[b, 1] - pe_ref[b, 1])
                                           + gravity[2] * (pos[b, 2] - pe_ref[b, 2]))
                if record_contacts:
                    for s in range(sph_first[b], sph_first[b + 1]):
                        for k in range(3):
                            rec_sforce[r, s, k] = sph_force[s, k] if active[b] != 0 else 0.0
                            rec_spoint[r, s, k] = sph_point[s, k]
        if record:
            rec_time[nrec] = t
            nrec += 1
        worst = OK
        for b in range(B):
            if bstat[b] != OK and (worst == OK or worst == REBUILD):
                worst = bstat[b]
        if worst != OK:
            return worst, step + 1, nrec
    return OK, n_steps, nrec


@pnjit
def initial_forces(law, pos, vel, Lb, mass, inertia, reach, body_mat, force, torque, Rm, vpred, wpred,
                   sph_first, sph_body, sph_off, sph_rad, sph_x, params, pl_point, pl_normal, pl_mat,
                   pairs, pcount, jcount, jlist):
    """Forces of the current state before the first step (springs untouched, no mesh history).

    Used only to start the leapfrog; with the bodies apart (the usual start) all are zero.
    """
    B = pos.shape[0]
    P = pl_point.shape[0]
    NPR = pairs.shape[0]
    for b in prange(B):
        w0 = Lb[b, 0] / inertia[b, 0]
        w1 = Lb[b, 1] / inertia[b, 1]
        w2 = Lb[b, 2] / inertia[b, 2]
        for k in range(3):
            vpred[b, k] = vel[b, k]
            wpred[b, k] = Rm[b, k, 0] * w0 + Rm[b, k, 1] * w1 + Rm[b, k, 2] * w2
    pf = np.zeros((NPR, 3))
    pmi = np.zeros((NPR, 3))
    pmj = np.zeros((NPR, 3))
    pq = np.zeros((NPR, N_Q))
    psh = np.zeros((NPR, 3))
    for k in prange(NPR):
        pair_forces(k, law, 0.0, pairs, sph_body, body_mat, sph_x, sph_rad, pos, vpred, wpred, Rm,
                    mass, inertia, params, psh, pf, pmi, pmj, pq)
    for b in prange(B):
        fx = fy = fz = tx = ty = tz = 0.0
        out = np.zeros(N_OUT)
        mi = body_mat[b]
        for s in range(sph_first[b], sph_first[b + 1]):
            dx = sph_x[s, 0] - pos[b, 0]
            dy = sph_x[s, 1] - pos[b, 1]
            dz = sph_x[s, 2] - pos[b, 2]
            fsx = fsy = fsz = msx = msy = msz = 0.0
            for p in range(P):
                nx, ny, nz = pl_normal[p, 0], pl_normal[p, 1], pl_normal[p, 2]
                gap = ((sph_x[s, 0] - pl_point[p, 0]) * nx + (sph_x[s, 1] - pl_point[p, 1]) * ny
                       + (sph_x[s, 2] - pl_point[p, 2]) * nz)
                d = sph_rad[s] - gap
                if d <= 0.0:
                    continue
                fn, fe, ftx, fty, ftz, sx, sy, sz, el, diss, ddc = _surface_contact(
                    law, b, s, d, nx, ny, nz, -gap * nx, -gap * ny, -gap * nz, dx, dy, dz, vpred,
                    wpred, Rm[b], mass, inertia, sph_rad[s], params, mi, pl_mat[p], 0.0, 0.0, 0.0, 0.0)
                fsx += fn * nx
                fsy += fn * ny
                fsz += fn * nz
            for k in range(pcount[s], pcount[s + 1]):
                fsx += pf[k, 0]
                fsy += pf[k, 1]
                fsz += pf[k, 2]
            for q in range(jcount[s], jcount[s + 1]):
                k = jlist[q]
                fsx -= pf[k, 0]
                fsy -= pf[k, 1]
                fsz -= pf[k, 2]
            fx += fsx
            fy += fsy
            fz += fsz
            tx += dy * fsz - dz * fsy + msx
            ty += dz * fsx - dx * fsz + msy
            tz += dx * fsy - dy * fsx + msz
        force[b, 0] = fx
        force[b, 1] = fy
        force[b, 2] = fz
        torque[b, 0] = tx
        torque[b, 1] = ty
        torque[b, 2] = tz
