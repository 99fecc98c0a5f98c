"""Slow, obviously correct numpy versions of the fast kernels, for tests only."""
from __future__ import annotations

import numpy as np

from msm import quaternion as quat


def body_forces_reference(body, pos, q, vel, w_world, planes, E_star, G_star, zeta, mu, shear, law="hertz_tsuji",
                          mu_roll=0.0):
    """Force and torque on one body from sphere-plane contacts (numpy, per contact).

    planes: list of (point, unit normal). shear: (S, P, 3) spring history (projected, not advanced).
    Follows the founding thesis literally: f_psc per contact, f_ps and M_t,ps per sub-sphere,
    f_p and M_p = sum_s (d_ps x f_ps + M_t,ps) per body.
    """
    R = quat.to_matrix(q)
    Iinv_world = R @ np.diag(1.0 / body.inertia_principal) @ R.T
    f_p = np.zeros(3)
    M_p = np.zeros(3)
    for s in range(body.n):
        d_ps = R @ body.centers[s]
        c = pos + d_ps
        r = body.radii[s]
        f_ps = np.zeros(3)
        M_tps = np.zeros(3)
        for p, (pt, n) in enumerate(planes):
            n = np.asarray(n, float)
            gap = np.dot(c - pt, n)
            delta = r - gap
            if delta <= 0:
                continue
            r_psc = -gap * n
            a = d_ps + r_psc
            v_c = vel + np.cross(w_world, a)
            vn = np.dot(v_c, n)
            u = np.cross(a, n)
            meff = 1.0 / (1.0 / body.mass + u @ Iinv_world @ u)
            kn = 2 * E_star * np.sqrt(r * delta)
            fn = 4 / 3 * E_star * np.sqrt(r) * delta ** 1.5 + 2 * zeta * np.sqrt(kn * meff) * (-vn)
            if law == "hertz_calibrated":
                fn = max(fn, 0.0)
            v_t = v_c - vn * n
            xi = shear[s, p] - np.dot(shear[s, p], n) * n
            kt = 8 * G_star * np.sqrt(r * delta)
            ft = -kt * xi - 2 * zeta * np.sqrt(kt * meff) * v_t
            if np.linalg.norm(ft) > mu * max(fn, 0):
                ft = ft / np.linalg.norm(ft) * mu * max(fn, 0)
            f_psc = fn * n + ft
            f_ps += f_psc
            M_tps += np.cross(r_psc, ft)
            if fn > 0:  # rolling (constant torque) and twisting (Hertz patch, full slip) resistance
                w_n = np.dot(w_world, n) * n
                w_r = w_world - w_n
                if mu_roll > 0 and np.linalg.norm(w_r) > 0:
                    M_tps -= mu_roll * fn * r * w_r / np.linalg.norm(w_r)
                if mu > 0 and np.linalg.norm(w_n) > 0:
                    M_tps -= 3 * np.pi / 16 * mu * fn * np.sqrt(r * delta) * w_n / np.linalg.norm(w_n)
        f_p += f_ps
        M_p += np.cross(d_ps, f_ps) + M_tps
    return f_p, M_p


def union_moments_voxel(centers, radii, n=160):
    """Volume, centre of mass and second moments of a union of balls by voxel counting."""
    centers = np.asarray(centers, float)
    radii = np.asarray(radii, float)
    lo = (centers - radii[:, None]).min(0)
    hi = (centers + radii[:, None]).max(0)
    h = (hi - lo).max() / n
    axes = [lo[k] + h * (np.arange(int(np.ceil((hi[k] - lo[k]) / h))) + 0.5) for k in range(3)]
    X, Y, Z = np.meshgrid(*axes, indexing="ij")
    P = np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1)
    inside = np.zeros(len(P), bool)
    for c, r in zip(centers, radii):
        inside |= ((P - c) ** 2).sum(1) <= r * r
    Q = P[inside]
    V = inside.sum() * h ** 3
    com = Q.mean(0)
    D = Q - com
    I = (np.eye(3) * (D ** 2).sum() - D.T @ D) * h ** 3
    return V, com, I
