"""Sphere-surface contacts, the kernel side: one sub-sphere against a plane or mesh face
(:func:`_surface_contact`, with the bookkeeping helpers it shares with the step kernel), and the
curvature-corrected contact of a body with a plane, all its sub-sphere contacts merged into one
Hertz contact of the true shape's radius (:func:`_merged_plane`, :mod:`msm.dem.curvature`).
Inline helpers and kernels called by :func:`msm.dem.engine._body_range`."""
from __future__ import annotations

import math

from .._jit import njit
from .event_kernels import _ev_add
from .kernels import (curvature_at, curvature_cell, curvature_lookup, normal_force, rolling_torque,
                      tangential_force)
from .layout import (MESH_OVERFLOW, O_D, O_DDEEP, O_DISS, O_EL, O_FN, O_FRAC, O_FTX, O_FTY, O_FTZ, O_RDIS,
                     O_RWS, O_TOUCH, OK, P_ESTAR, P_GSTAR, P_KKA, P_KLIN, P_MU, P_MUR, P_PY, P_SHARE, P_ZETA, PK_PLANE)
from .meshsurface import sphere_contacts_scratch


@njit(inline="always")
def _add_contact(fx, fy, fz, mx, my, mz, fn, nx, ny, nz, ftx, fty, ftz, rx, ry, rz):
    """A sub-sphere's force and moment sums with one more surface contact: the force
    ``fn n + ft``, the moment ``r x ft`` about the sphere's centre (``r`` centre -> contact point)."""
    return (fx + (fn * nx + ftx), fy + (fn * ny + fty), fz + (fn * nz + ftz),
            mx + (ry * ftz - rz * fty), my + (rz * ftx - rx * ftz), mz + (rx * fty - ry * ftx))


@njit(inline="always")
def _resistance(params, mi, mj, fn, rad, d, wx, wy, wz, nx, ny, nz):
    """The rolling and twisting resistance of one surface contact (:func:`rolling_torque`) with the
    material pair's coefficients: rolling ``mu_r fn R``, twisting ``(3 pi / 16) mu fn a``,
    ``a = sqrt(R d)``; ``w`` the spin relative to the surface."""
    return rolling_torque(params[mi, mj, P_MUR] * fn * rad,
                          0.1875 * math.pi * params[mi, mj, P_MU] * fn * math.sqrt(rad * d), wx, wy, wz, nx, ny, nz)


@njit(inline="always")
def _inverse_mass(b, ax, ay, az, nx, ny, nz, Rm, inv_mass, inv_inertia):
    """Body ``b``'s share of a contact's inverse effective mass along ``n``:
    ``1/m + (a x n) . I^-1 (a x n)``, ``a`` from its centre of mass to the contact point (world;
    ``I`` principal, body frame)."""
    ux = ay * nz - az * ny
    uy = az * nx - ax * nz
    uz = ax * ny - ay * nx
    ubx = Rm[b, 0, 0] * ux + Rm[b, 1, 0] * uy + Rm[b, 2, 0] * uz
    uby = Rm[b, 0, 1] * ux + Rm[b, 1, 1] * uy + Rm[b, 2, 1] * uz
    ubz = Rm[b, 0, 2] * ux + Rm[b, 1, 2] * uy + Rm[b, 2, 2] * uz
    return (inv_mass[b] + ubx * ubx * inv_inertia[b, 0] + uby * uby * inv_inertia[b, 1]
            + ubz * ubz * inv_inertia[b, 2])


@njit(inline="always")
def _surface_contact(law, b, s, d, nx, ny, nz, rx, ry, rz, dx, dy, dz, vel, w, Rm, inv_mass,
                     inv_inertia, rad, params, mi, mj, sx, sy, sz, hd, dt, svx, svy, svz):
    """One sphere-surface contact (normal ``n`` from the surface to the centre).

    ``r`` sphere centre -> contact point, ``d_`` centre of mass -> sphere centre (world);
    ``s`` the tangential spring and ``hd`` the deepest overlap so far (history);
    ``sv`` the velocity of the surface point (m/s, world; 0 for a surface at rest): the
    contact sees the body's velocity relative to it.
    Returns (fn, fe, ftx, fty, ftz, sx, sy, sz, elastic, dissipated, dd, hd).
    """
    ax, ay, az = dx + rx, dy + ry, dz + rz
    vx = vel[b, 0] + w[b, 1] * az - w[b, 2] * ay - svx
    vy = vel[b, 1] + w[b, 2] * ax - w[b, 0] * az - svy
    vz = vel[b, 2] + w[b, 0] * ay - w[b, 1] * ax - svz
    vn = vx * nx + vy * ny + vz * nz
    dd = -vn
    meff = 1.0 / _inverse_mass(b, ax, ay, az, nx, ny, nz, Rm, inv_mass, inv_inertia)
    zeta = params[mi, mj, P_ZETA]
    klin = params[mi, mj, P_KLIN]
    fn, fe, _, en, wp, hd = normal_force(law, d, dd, rad, meff, params[mi, mj, P_ESTAR], zeta, klin,
                                         params[mi, mj, P_PY], hd, params[mi, mj, P_KKA])
    ftx, fty, ftz, sx, sy, sz, et, dt_diss = tangential_force(
        law, sx, sy, sz, vx - vn * nx, vy - vn * ny, vz - vn * nz, nx, ny, nz, fn,
        params[mi, mj, P_MU], zeta, meff, params[mi, mj, P_GSTAR], klin, rad, d, dt, dd)
    el = en + et
    diss = (fn - fe) * dd * dt + wp + dt_diss
    return fn, fe, ftx, fty, ftz, sx, sy, sz, el, diss, dd, hd


@njit(inline="always")
def _accumulate(bout, b, fn, ftx, fty, ftz, d, rad, el, diss, dd):
    bout[b, O_FN] += fn
    bout[b, O_FTX] += ftx
    bout[b, O_FTY] += fty
    bout[b, O_FTZ] += ftz
    if d > bout[b, O_D]:
        bout[b, O_D] = d
        bout[b, O_DDEEP] = dd
    if d / rad > bout[b, O_FRAC]:
        bout[b, O_FRAC] = d / rad
    bout[b, O_EL] += el
    bout[b, O_DISS] += diss
    bout[b, O_TOUCH] = 1.0


@njit(inline="always")
def _resistance_power(bout, b, share, qx, qy, qz, wx, wy, wz, wsx, wsy, wsz):
    """Book the power of one contact's rolling and twisting resistance torque ``q`` on body ``b``
    spinning at ``w`` against a surface spinning at ``w_s`` (uncapped; the step kernel scales it as
    :func:`cap_resistance` scales the body's sum): the body's ``share`` of the dissipated
    -q . (w - w_s) and the surface's input q . w_s."""
    bout[b, O_RDIS] -= share * (qx * (wx - wsx) + qy * (wy - wsy) + qz * (wz - wsz))
    bout[b, O_RWS] += qx * wsx + qy * wsy + qz * wsz


@njit(inline="always")
def _field_velocity(tab, row, x, y, z):
    """Velocity (m/s, world) of the surface point at ``x`` in the linear field ``tab[row]``:
    ``V + W x x`` (``tab`` (N, >= 6): V in columns 0:3, W in 3:6; msm.dem.surface_motion)."""
    return (tab[row, 0] + tab[row, 4] * z - tab[row, 5] * y,
            tab[row, 1] + tab[row, 5] * x - tab[row, 3] * z,
            tab[row, 2] + tab[row, 3] * y - tab[row, 4] * x)


@njit(_nrt=False)  # (allocates nothing: no reference counts of the views it takes)
def _merged_plane(law, b, p, dt, pos, vpred, wpred, Rm, inv_mass, inv_inertia, sph_first, sph_d, sph_x,
                  sph_rad, pl_point, pl_normal, params, mi, mj, shear_pl, grid, K, curv_state, bout,
                  has_motion, pl_vel, work_total):
    """The curvature-corrected contact of body ``b`` with plane ``p`` (msm.dem.curvature).

    All sub-sphere contacts of the body with the plane are merged into one Hertz
    contact: overlap = the deepest sub-sphere overlap, at that sphere's contact point
    (so that the merged force derives from the potential of the deepest overlap: an
    elastic bounce conserves energy; a centroid would not), radius =
    ``curvature_lookup(grid[0], u)`` with ``u`` the body-frame outward normal of the
    contact (-n).  ``grid`` (4, n_theta, n_phi): the radius, and with ``K`` = 4 also the
    true shape's support point (body frame, m) in ``grid[1:4]``: then the overlap is
    that point's depth below the plane and the force acts there, so the plane contact
    is the true shape's (the spheres only book the force).  The tangential spring lives
    in ``shear_pl[sph_first[b], p]``.  The radius is looked up when the contact opens
    and held in ``curv_state[b, p]`` (m; 0 = no contact) until it closes, so the
    contact is one Hertz spring for the whole impact (a radius following the rotation
    would make the force non-conservative).

    Returns (sdeep, fx, fy, fz, ax, ay, az, px, py, pz, rx, ry, rz, fn, d, dd, R): the sphere
    that books the force (-1: no contact), the force, the lever from the centre of mass, the
    contact point (world) and the uncapped rolling and twisting torque; the normal force, the
    overlap, its rate and the radius of the contact (for the contact events).
    """
    nx, ny, nz = pl_normal[p, 0], pl_normal[p, 1], pl_normal[p, 2]
    s0 = sph_first[b]
    dmax = 0.0
    sdeep = -1
    px = py = pz = 0.0
    for s in range(s0, sph_first[b + 1]):
        cx, cy, cz = sph_x[s, 0], sph_x[s, 1], sph_x[s, 2]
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
        # with the true shape's support point (K = 4) the spheres do not touch the plane;
        # a fitted sphere that protrudes past the true surface must not trip the overlap check
        if K < 4 and d / sph_rad[s] > bout[b, O_FRAC]:
            bout[b, O_FRAC] = d / sph_rad[s]
    # outward normal of the body at the contact, body frame: R^T (-n)
    ubn0 = -(Rm[b, 0, 0] * nx + Rm[b, 1, 0] * ny + Rm[b, 2, 0] * nz)
    ubn1 = -(Rm[b, 0, 1] * nx + Rm[b, 1, 1] * ny + Rm[b, 2, 1] * nz)
    ubn2 = -(Rm[b, 0, 2] * nx + Rm[b, 1, 2] * ny + Rm[b, 2, 2] * nz)
    if K >= 4:
        # the true shape's support point at this normal (body frame): its gap is the
        # overlap and the force acts there (the force then derives from a potential)
        # (one cell for the three tables: the angles of one direction, not three acos and atan2)
        i0, j0, j1, ft, fp = curvature_cell(grid.shape[1], grid.shape[2], ubn0, ubn1, ubn2)
        qx = curvature_at(grid[1], i0, j0, j1, ft, fp)
        qy = curvature_at(grid[2], i0, j0, j1, ft, fp)
        qz = curvature_at(grid[3], i0, j0, j1, ft, fp)
        px = pos[b, 0] + Rm[b, 0, 0] * qx + Rm[b, 0, 1] * qy + Rm[b, 0, 2] * qz
        py = pos[b, 1] + Rm[b, 1, 0] * qx + Rm[b, 1, 1] * qy + Rm[b, 1, 2] * qz
        pz = pos[b, 2] + Rm[b, 2, 0] * qx + Rm[b, 2, 1] * qy + Rm[b, 2, 2] * qz
        gq = (px - pl_point[p, 0]) * nx + (py - pl_point[p, 1]) * ny + (pz - pl_point[p, 2]) * nz
        dmax = -gq
        px -= gq * nx
        py -= gq * ny
        pz -= gq * nz
        if sdeep < 0:
            sdeep = s0
    if dmax <= 0.0:
        curv_state[b, p] = 0.0
        shear_pl[s0, p, 0] = 0.0
        shear_pl[s0, p, 1] = 0.0
        shear_pl[s0, p, 2] = 0.0
        shear_pl[s0, p, 3] = 0.0
        return -1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, px, py, pz, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    ax, ay, az = px - pos[b, 0], py - pos[b, 1], pz - pos[b, 2]  # centre of mass -> contact point
    rad = curv_state[b, p]
    if rad <= 0.0:
        rad = curvature_lookup(grid[0], ubn0, ubn1, ubn2)
        curv_state[b, p] = rad
    svx = svy = svz = wsx = wsy = wsz = 0.0
    if has_motion:  # the plane's surface point under the contact (msm.dem.surface_motion)
        svx, svy, svz = _field_velocity(pl_vel, p, px, py, pz)
        wsx, wsy, wsz = pl_vel[p, 3], pl_vel[p, 4], pl_vel[p, 5]
    fn, fe, ftx, fty, ftz, sx, sy, sz, el, diss, dd, hd = _surface_contact(
        law, b, s0, dmax, nx, ny, nz, 0.0, 0.0, 0.0, ax, ay, az, vpred, wpred, Rm, inv_mass,
        inv_inertia, rad, params, mi, mj, shear_pl[s0, p, 0], shear_pl[s0, p, 1], shear_pl[s0, p, 2],
        shear_pl[s0, p, 3], dt, svx, svy, svz)
    if has_motion:
        work_total[b] += dt * ((fn * nx + ftx) * svx + (fn * ny + fty) * svy + (fn * nz + ftz) * svz)
    shear_pl[s0, p, 0] = sx
    shear_pl[s0, p, 1] = sy
    shear_pl[s0, p, 2] = sz
    shear_pl[s0, p, 3] = hd
    share = params[mi, mj, P_SHARE]
    _accumulate(bout, b, fn, ftx, fty, ftz, dmax, rad, share * el, share * diss, dd)
    qx = qy = qz = 0.0
    if fn > 0.0:
        qx, qy, qz = _resistance(params, mi, mj, fn, rad, dmax, wpred[b, 0] - wsx, wpred[b, 1] - wsy,
                                 wpred[b, 2] - wsz, nx, ny, nz)
        _resistance_power(bout, b, share, qx, qy, qz, wpred[b, 0], wpred[b, 1], wpred[b, 2], wsx, wsy, wsz)
    return (sdeep, fn * nx + ftx, fn * ny + fty, fn * nz + ftz, ax, ay, az, px, py, pz, qx, qy, qz,
            fn, dmax, dd, rad)


@njit(_nrt=False)  # (allocates nothing: no reference counts of the views it takes)
def _merged_planes(law, b, dt, pos, vpred, wpred, Rm, inv_mass, inv_inertia, sph_first, sph_d, sph_x,
                   sph_rad, pl_point, pl_normal, pl_mat, params, mi, shear_pl, grid, K, curv_state, bout,
                   sph_force, sph_point, fx, fy, fz, tx, ty, tz, rtx, rty, rtz, has_motion, pl_vel, work_total,
                   book, ev_key, ev_slot, ev_lost, ev_nopen, reach_pl):
    """:func:`_merged_plane` of body ``b`` with every plane, added to the body's running sums
    (fx, fy, fz, tx, ty, tz, rtx, rty, rtz: force, torque about the centre of mass, uncapped
    rolling and twisting torque, world), which it returns; the force is booked on the sphere
    that carries it (``sph_force``, ``sph_point``) and, with ``book``, into the body's contact
    events (``ev_*``).  ``reach_pl``: bit ``p`` set when the body's bounding box (of its
    spheres and its true shape's support points) reaches plane ``p``; a plane it clears has
    no contact (what :func:`_merged_plane` finds, without its look-ups)."""
    for p in range(pl_point.shape[0]):
        if (reach_pl >> p) & 1 == 0:
            s0 = sph_first[b]
            curv_state[b, p] = 0.0
            shear_pl[s0, p, 0] = 0.0
            shear_pl[s0, p, 1] = 0.0
            shear_pl[s0, p, 2] = 0.0
            shear_pl[s0, p, 3] = 0.0
            continue
        q0 = bout[b, O_DISS] + dt * bout[b, O_RDIS]  # the events take the resistance's work uncapped
        sd, cfx, cfy, cfz, ax, ay, az, px, py, pz, qx, qy, qz, cfn, cd, cdd, crad = _merged_plane(
            law, b, p, dt, pos, vpred, wpred, Rm, inv_mass, inv_inertia, sph_first, sph_d, sph_x, sph_rad,
            pl_point, pl_normal, params, mi, pl_mat[p], shear_pl, grid, K, curv_state, bout, has_motion,
            pl_vel, work_total)
        if sd < 0:
            continue
        if book:
            mj = pl_mat[p]
            _ev_add(b, PK_PLANE, p, mj, params[mi, mj, P_ESTAR], params[mi, mj, P_PY], cfn, cd,
                    bout[b, O_DISS] + dt * bout[b, O_RDIS] - q0, cdd, crad, px, py, pz, ev_key, ev_slot, ev_lost,
                    ev_nopen)
        fx += cfx
        fy += cfy
        fz += cfz
        rtx += qx
        rty += qy
        rtz += qz
        tx += ay * cfz - az * cfy
        ty += az * cfx - ax * cfz
        tz += ax * cfy - ay * cfx
        sph_force[sd, 0] += cfx
        sph_force[sd, 1] += cfy
        sph_force[sd, 2] += cfz
        sph_point[sd, 0] = px
        sph_point[sd, 1] = py
        sph_point[sd, 2] = pz
    return fx, fy, fz, tx, ty, tz, rtx, rty, rtz


@njit
def _mesh_sphere(law, b, s, cx, cy, cz, dx, dy, dz, sph_x, sph_rad, vel, w, Rm, inv_mass, inv_inertia,
                 params, mi, mesh, feat_mat, cand_counts, cand_tris, msh_key, msh_shear, dt, bout,
                 scr_wk, scr_s, scr_f, scr_d, scr_n, scr_p, scr_sh, has_motion, msh_vel, feat_surf,
                 work_total, msh_moving, msh_pose):
    """Contacts of sphere ``s`` with its mesh candidates (no allocation: ``scr_*`` are one
    thread's scratch rows, at least as many as the sphere has candidates).

    ``has_motion``: a surface moves; then a feature's mesh ``feat_surf[kind, idx]`` has the
    velocity field ``msh_vel`` (M, 6), whose part tangential to the contact the contact
    sees, and the work of the force on the body against it goes to ``work_total[b]``.
    ``msh_moving``: the mesh moves rigidly (``msh_pose``, :func:`_body_range`); ``sph_x``
    then holds the mesh-frame centres, and the contacts are turned back to the world.

    Returns (status, fx, fy, fz, mx, my, mz, px, py, pz, rx, ry, rz): the summed force and
    tangential torque about the sphere centre, the last contact point, and the summed
    (uncapped) rolling and twisting resistance torque; status MESH_OVERFLOW when the sphere
    has more contacts than history slots.
    """
    (vertices, faces, face_normals, face_edges, edge_nfaces, vertex_nfaces, tri_tol,
     grid_lo, grid_pitch, grid_n, cell_start, cell_tris, tri_cell_lo, tri_cell_hi) = mesh
    nslot = msh_key.shape[1]
    c0 = cand_counts[s]
    c1 = cand_counts[s + 1]
    m = 0
    if c1 > c0:
        m = sphere_contacts_scratch(s, sph_x, sph_rad, cand_tris[c0:c1], vertices, faces,
                                    face_normals, face_edges, edge_nfaces, vertex_nfaces, tri_tol, 0,
                                    True, scr_s, scr_f, scr_d, scr_n, scr_p, scr_wk)
    fx = fy = fz = mx = my = mz = px = py = pz = 0.0
    rrx = rry = rrz = 0.0
    if m == 0:
        for q in range(nslot):
            msh_key[s, q, 0] = -1
        return OK, fx, fy, fz, mx, my, mz, px, py, pz, rrx, rry, rrz
    if m > nslot:
        return MESH_OVERFLOW, fx, fy, fz, mx, my, mz, px, py, pz, rrx, rry, rrz
    rad = sph_rad[s]
    for c in range(m):
        kind = scr_f[c, 0]
        idx = scr_f[c, 1]
        sx = sy = sz = hd = 0.0
        for q in range(nslot):  # history of the same feature
            if msh_key[s, q, 0] == kind and msh_key[s, q, 1] == idx:
                sx, sy, sz, hd = msh_shear[s, q, 0], msh_shear[s, q, 1], msh_shear[s, q, 2], msh_shear[s, q, 3]
                break
        if msh_moving:  # the mesh frame's contact (normal, point) in the world
            a0, a1, a2 = scr_n[c, 0], scr_n[c, 1], scr_n[c, 2]
            for q in range(3):
                scr_n[c, q] = msh_pose[3 * q] * a0 + msh_pose[3 * q + 1] * a1 + msh_pose[3 * q + 2] * a2
            a0, a1, a2 = scr_p[c, 0] - sph_x[s, 0], scr_p[c, 1] - sph_x[s, 1], scr_p[c, 2] - sph_x[s, 2]
            for q in range(3):  # the point relative to the sphere centre, turned, + the world centre
                scr_p[c, q] = (msh_pose[3 * q] * a0 + msh_pose[3 * q + 1] * a1 + msh_pose[3 * q + 2] * a2
                               + (cx if q == 0 else (cy if q == 1 else cz)))
        nx, ny, nz = scr_n[c, 0], scr_n[c, 1], scr_n[c, 2]
        rx, ry, rz = scr_p[c, 0] - cx, scr_p[c, 1] - cy, scr_p[c, 2] - cz
        mj = feat_mat[kind, idx]
        svx = svy = svz = wsx = wsy = wsz = 0.0
        if msh_moving:  # the rigid motion's velocity at the contact point
            wsx, wsy, wsz = msh_pose[15], msh_pose[16], msh_pose[17]
            px_, py_, pz_ = scr_p[c, 0], scr_p[c, 1], scr_p[c, 2]
            svx = msh_pose[12] + wsy * pz_ - wsz * py_
            svy = msh_pose[13] + wsz * px_ - wsx * pz_
            svz = msh_pose[14] + wsx * py_ - wsy * px_
        elif has_motion:
            fm = feat_surf[kind, idx]
            svx, svy, svz = _field_velocity(msh_vel, fm, scr_p[c, 0], scr_p[c, 1], scr_p[c, 2])
            svn = svx * nx + svy * ny + svz * nz  # a belt or roller: the tangential part
            svx -= svn * nx
            svy -= svn * ny
            svz -= svn * nz
            wsx, wsy, wsz = msh_vel[fm, 3], msh_vel[fm, 4], msh_vel[fm, 5]
        fn, fe, ftx, fty, ftz, sx, sy, sz, el, diss, dd, hd = _surface_contact(
            law, b, s, scr_d[c], nx, ny, nz, rx, ry, rz, dx, dy, dz, vel, w, Rm, inv_mass,
            inv_inertia, rad, params, mi, mj, sx, sy, sz, hd, dt, svx, svy, svz)
        if has_motion:
            work_total[b] += dt * ((fn * nx + ftx) * svx + (fn * ny + fty) * svy + (fn * nz + ftz) * svz)
        scr_sh[c, 0] = sx
        scr_sh[c, 1] = sy
        scr_sh[c, 2] = sz
        scr_sh[c, 3] = hd
        share = params[mi, mj, P_SHARE]
        _accumulate(bout, b, fn, ftx, fty, ftz, scr_d[c], rad, share * el, share * diss, dd)
        fx, fy, fz, mx, my, mz = _add_contact(fx, fy, fz, mx, my, mz, fn, nx, ny, nz, ftx, fty, ftz, rx, ry, rz)
        if fn > 0.0:
            qx, qy, qz = _resistance(params, mi, mj, fn, rad, scr_d[c], w[b, 0] - wsx, w[b, 1] - wsy,
                                     w[b, 2] - wsz, nx, ny, nz)
            _resistance_power(bout, b, share, qx, qy, qz, w[b, 0], w[b, 1], w[b, 2], wsx, wsy, wsz)
            rrx += qx
            rry += qy
            rrz += qz
        px = scr_p[c, 0]
        py = scr_p[c, 1]
        pz = scr_p[c, 2]
    for q in range(nslot):
        if q < m:
            msh_key[s, q, 0] = scr_f[q, 0]
            msh_key[s, q, 1] = scr_f[q, 1]
            msh_shear[s, q, 0] = scr_sh[q, 0]
            msh_shear[s, q, 1] = scr_sh[q, 1]
            msh_shear[s, q, 2] = scr_sh[q, 2]
            msh_shear[s, q, 3] = scr_sh[q, 3]
        else:
            msh_key[s, q, 0] = -1
    return OK, fx, fy, fz, mx, my, mz, px, py, pz, rrx, rry, rrz
