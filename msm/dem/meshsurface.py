"""Triangle-mesh surfaces (a crate, a chute, a conveyor transfer) and sphere contact.

A :class:`MeshSurface` flattens a mesh into plain arrays (vertices, faces,
face normals, the unique edges and their adjacency, and a uniform grid of
triangles for the broad phase); :func:`mesh_contacts_kernel` finds, for many
spheres at once, their contacts with the surface.

Narrow phase: the closest point of a triangle to the sphere centre (Ericson,
*Real-Time Collision Detection*, 2005, section 5.1.5), with the Voronoi region
it falls in: the face interior, one of the three edges or one of the three
vertices.  A closest point within ``tol`` of a vertex or an edge is snapped to
it, so that every triangle sharing that feature reports the very same feature
and point.

No double counting at shared edges and vertices.  A face-region result is a
local minimum of the distance to the surface and is always a contact.  An
edge (vertex) result is a contact only if *every* triangle incident to that
edge (vertex) reports that same edge (vertex) as its closest feature: then the
centre lies in the feature's Voronoi region of the whole surface, i.e. the
feature is a convex edge or corner seen from the centre.  It is then reported
once.  On a flat mesh of many triangles this gives exactly one contact
wherever the sphere is (face interior, shared edge, shared vertex); at a
convex box edge or corner, one edge or vertex contact; in a concave corner,
one face contact per face the sphere touches (legitimately several).  A last
safety net drops a contact whose point coincides (within ``tol``) with one
already kept.

The surface is two-sided: the normal points from the contact point to the
sphere centre (the face normal, oriented towards the centre, when the centre
lies on the face).  A sphere whose centre crosses a wall is therefore pushed
out on the far side: overlaps must stay small against the radius (the
engine's overlap guard), as everywhere in DEM.  Units: metres, world frame.

Two passes over spheres, race free: pass 1 counts the contacts of each
sphere, a prefix sum gives each its rows, pass 2 writes them.  The loops are
``prange`` loops, but the kernels are compiled serial (``njit``, where
``prange`` is ``range``): on two cores their parallel builds did not gain
(``benchmarks/bench_startup.py`` section 4 compiles parallel twins to measure
it again) and compiled slower.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from msm._jit import njit, numba_names

prange, = numba_names(globals(), "prange")  # numba's, bound lazily

__all__ = ["MeshSurface", "closest_point_triangle", "mesh_contacts_kernel",
           "mesh_candidates_kernel", "mesh_contacts_from_candidates_kernel",
           "FACE", "EDGE", "VERTEX", "surface_distance"]

FACE, EDGE, VERTEX = 0, 1, 2
_MAX_CELLS = 1 << 21


def _median(x):
    """``np.median`` of a 1-d array of finite floats by numpy's own steps (the middle one or two of
    a partition, their mean), without its NaN check, which imports ``numpy.ma`` (~12 ms of a warm
    ``msm drop``: its placeholder mesh's grid)."""
    a = np.asarray(x)
    sz = a.size
    i = sz // 2
    kth = [i - 1, i] if sz % 2 == 0 else [i]
    part = np.partition(a, kth + [-1])
    if np.isnan(part[-1]):
        return np.float64(np.nan)
    return np.mean(part[i:i + 1] if sz % 2 else part[i - 1:i + 1])


@njit
def _cpt(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Scalar core of :func:`closest_point_triangle`: returns ``qx, qy, qz, region``."""
    abx = bx - ax
    aby = by - ay
    abz = bz - az
    acx = cx - ax
    acy = cy - ay
    acz = cz - az
    apx = px - ax
    apy = py - ay
    apz = pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az, 1
    bpx = px - bx
    bpy = py - by
    bpz = pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz, 2
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return ax + v * abx, ay + v * aby, az + v * abz, 4
    cpx = px - cx
    cpy = py - cy
    cpz = pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz, 3
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return ax + w * acx, ay + w * acy, az + w * acz, 6
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz), 5
    denom = 1.0 / (va + vb + vc)
    v = vb * denom
    w = vc * denom
    return ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w, 0


@njit
def closest_point_triangle(p, a, b, c):
    """Closest point of triangle ``abc`` to point ``p`` and its Voronoi region.

    Ericson (2005), *Real-Time Collision Detection*, section 5.1.5.

    Parameters
    ----------
    p, a, b, c : (3,) float64, m

    Returns
    -------
    q : (3,) float64
        Closest point of the triangle.
    region : int
        0 face interior; 1, 2, 3 vertex ``a``, ``b``, ``c``; 4, 5, 6 edge
        ``ab``, ``bc``, ``ca`` (local edge 0, 1, 2).
    """
    qx, qy, qz, reg = _cpt(p[0], p[1], p[2], a[0], a[1], a[2], b[0], b[1], b[2],
                           c[0], c[1], c[2])
    q = np.empty(3)
    q[0] = qx
    q[1] = qy
    q[2] = qz
    return q, reg


@njit
def _d2(ax, ay, az, bx, by, bz):
    dx = ax - bx
    dy = ay - by
    dz = az - bz
    return dx * dx + dy * dy + dz * dz


@njit
def _on_edge(qx, qy, qz, ex, ey, ez, fx, fy, fz, tol2):
    """Projection of q on segment e-f and whether it lies within ``sqrt(tol2)``."""
    dx = fx - ex
    dy = fy - ey
    dz = fz - ez
    t = ((qx - ex) * dx + (qy - ey) * dy + (qz - ez) * dz) / (dx * dx + dy * dy + dz * dz)
    t = min(max(t, 0.0), 1.0)
    rx = ex + t * dx
    ry = ey + t * dy
    rz = ez + t * dz
    return rx, ry, rz, _d2(qx, qy, qz, rx, ry, rz) <= tol2


@njit
def _snap(qx, qy, qz, region, v, ia, ib, ic, tol):
    """Snap ``q`` onto a vertex or edge of triangle (ia, ib, ic) of ``v`` when within ``tol``."""
    if region >= 1 and region <= 3:
        return qx, qy, qz, region
    tol2 = tol * tol
    if _d2(qx, qy, qz, v[ia, 0], v[ia, 1], v[ia, 2]) <= tol2:
        return v[ia, 0], v[ia, 1], v[ia, 2], 1
    if _d2(qx, qy, qz, v[ib, 0], v[ib, 1], v[ib, 2]) <= tol2:
        return v[ib, 0], v[ib, 1], v[ib, 2], 2
    if _d2(qx, qy, qz, v[ic, 0], v[ic, 1], v[ic, 2]) <= tol2:
        return v[ic, 0], v[ic, 1], v[ic, 2], 3
    if region >= 4:
        return qx, qy, qz, region
    for k in range(3):  # face interior close to an edge: project onto it
        e = ia if k == 0 else (ib if k == 1 else ic)
        f = ib if k == 0 else (ic if k == 1 else ia)
        rx, ry, rz, near = _on_edge(qx, qy, qz, v[e, 0], v[e, 1], v[e, 2],
                                    v[f, 0], v[f, 1], v[f, 2], tol2)
        if near:
            return rx, ry, rz, 4 + k
    return qx, qy, qz, 0


# columns of the per-sphere scratch table
_K, _I, _T, _D, _PX, _PY, _PZ, _KEEP = 0, 1, 2, 3, 4, 5, 6, 7


@njit
def _tri_d2(px, py, pz, vertices, faces, face_normals, t, lim2):
    """Squared distance from p to triangle t, or ``lim2`` when its plane is already that far."""
    ia = faces[t, 0]
    hn = ((px - vertices[ia, 0]) * face_normals[t, 0] + (py - vertices[ia, 1]) * face_normals[t, 1]
          + (pz - vertices[ia, 2]) * face_normals[t, 2])
    if hn * hn >= lim2:
        return lim2
    ib = faces[t, 1]
    ic = faces[t, 2]
    qx, qy, qz, reg = _cpt(px, py, pz, vertices[ia, 0], vertices[ia, 1], vertices[ia, 2],
                           vertices[ib, 0], vertices[ib, 1], vertices[ib, 2],
                           vertices[ic, 0], vertices[ic, 1], vertices[ic, 2])
    return _d2(px, py, pz, qx, qy, qz)


@njit
def _gather(px, py, pz, reach, vertices, faces, face_normals, grid_lo, grid_pitch, grid_n,
            cell_start, cell_tris, tri_cell_lo, out, w0, write):
    """Triangles closer than ``reach`` to p, each once; count, and with ``write`` store them."""
    lo0 = np.int64(np.floor((px - reach - grid_lo[0]) / grid_pitch))
    lo1 = np.int64(np.floor((py - reach - grid_lo[1]) / grid_pitch))
    lo2 = np.int64(np.floor((pz - reach - grid_lo[2]) / grid_pitch))
    hi0 = np.int64(np.floor((px + reach - grid_lo[0]) / grid_pitch))
    hi1 = np.int64(np.floor((py + reach - grid_lo[1]) / grid_pitch))
    hi2 = np.int64(np.floor((pz + reach - grid_lo[2]) / grid_pitch))
    if (hi0 < 0 or hi1 < 0 or hi2 < 0 or lo0 >= grid_n[0] or lo1 >= grid_n[1]
            or lo2 >= grid_n[2]):
        return 0
    lo0 = max(lo0, 0)
    lo1 = max(lo1, 0)
    lo2 = max(lo2, 0)
    hi0 = min(hi0, grid_n[0] - 1)
    hi1 = min(hi1, grid_n[1] - 1)
    hi2 = min(hi2, grid_n[2] - 1)
    nx = grid_n[0]
    ny = grid_n[1]
    lim2 = reach * reach
    m = 0
    for iz in range(lo2, hi2 + 1):
        for iy in range(lo1, hi1 + 1):
            for ix in range(lo0, hi0 + 1):
                cid = ix + nx * (iy + ny * iz)
                for p in range(cell_start[cid], cell_start[cid + 1]):
                    t = cell_tris[p]
                    # visit t once: in the lowest cell shared by t and the sphere box
                    if (ix != max(lo0, tri_cell_lo[t, 0]) or iy != max(lo1, tri_cell_lo[t, 1])
                            or iz != max(lo2, tri_cell_lo[t, 2])):
                        continue
                    if _tri_d2(px, py, pz, vertices, faces, face_normals, t, lim2) >= lim2:
                        continue
                    if write and w0 + m < out.shape[0]:  # (past the end: counted only)
                        out[w0 + m] = t
                    m += 1
    if write:  # ascending triangle ids: the same list whatever the grid
        for i in range(w0 + 1, min(w0 + m, out.shape[0])):
            v = out[i]
            j = i - 1
            while j >= w0 and out[j] > v:
                out[j + 1] = out[j]
                j -= 1
            out[j + 1] = v
    return m


@njit
def _sphere_contacts(s, centers, radii, tris, vertices, faces, face_normals, face_edges,
                     edge_nfaces, vertex_nfaces, tri_tol,
                     w0, write, out_sphere, out_feature, out_depth, out_normal, out_point):
    """Contacts of sphere ``s`` with the candidate triangles ``tris`` (1-D int array).

    Counts them, and with ``write`` stores them from row ``w0``.
    """
    px = centers[s, 0]
    py = centers[s, 1]
    pz = centers[s, 2]
    r = radii[s]
    r2 = r * r
    m = 0
    for q in range(tris.shape[0]):
        if _tri_d2(px, py, pz, vertices, faces, face_normals, tris[q], r2) < r2:
            m += 1
    if m == 0:
        return 0
    wk = np.empty((m, 8))  # scratch rows, only for a sphere in contact
    return sphere_contacts_scratch(s, centers, radii, tris, vertices, faces, face_normals,
                                   face_edges, edge_nfaces, vertex_nfaces, tri_tol, w0, write,
                                   out_sphere, out_feature, out_depth, out_normal, out_point, wk)


@njit
def sphere_contacts_scratch(s, centers, radii, tris, vertices, faces, face_normals, face_edges,
                            edge_nfaces, vertex_nfaces, tri_tol, w0, write, out_sphere,
                            out_feature, out_depth, out_normal, out_point, wk):
    """:func:`_sphere_contacts` without allocations: ``wk`` (>= len(tris), 8) float64 scratch.

    Returns the number of contacts (stored from row ``w0`` with ``write``).
    """
    px = centers[s, 0]
    py = centers[s, 1]
    pz = centers[s, 2]
    r = radii[s]
    r2 = r * r
    m = 0
    for q in range(tris.shape[0]):
        t = tris[q]
        ia = faces[t, 0]
        ib = faces[t, 1]
        ic = faces[t, 2]
        if _tri_d2(px, py, pz, vertices, faces, face_normals, t, r2) >= r2:
            continue
        qx, qy, qz, reg = _cpt(px, py, pz, vertices[ia, 0], vertices[ia, 1], vertices[ia, 2],
                               vertices[ib, 0], vertices[ib, 1], vertices[ib, 2],
                               vertices[ic, 0], vertices[ic, 1], vertices[ic, 2])
        qx, qy, qz, reg = _snap(qx, qy, qz, reg, vertices, ia, ib, ic, tri_tol[t])
        if reg == 0:
            wk[m, _K] = 0
            wk[m, _I] = t
        elif reg <= 3:
            wk[m, _K] = 2
            wk[m, _I] = faces[t, reg - 1]
        else:
            wk[m, _K] = 1
            wk[m, _I] = face_edges[t, reg - 4]
        wk[m, _T] = t
        wk[m, _D] = np.sqrt(_d2(px, py, pz, qx, qy, qz))
        wk[m, _PX] = qx
        wk[m, _PY] = qy
        wk[m, _PZ] = qz
        wk[m, _KEEP] = 0.0
        m += 1
    # sort rows by (kind, index, triangle): deterministic, groups features
    if m == 0:
        return 0
    for i in range(1, m):
        r0, r1, r2_, r3, r4, r5, r6, r7 = (wk[i, 0], wk[i, 1], wk[i, 2], wk[i, 3], wk[i, 4],
                                           wk[i, 5], wk[i, 6], wk[i, 7])
        j = i - 1
        while j >= 0 and (wk[j, _K] > r0 or (wk[j, _K] == r0 and (
                wk[j, _I] > r1 or (wk[j, _I] == r1 and wk[j, _T] > r2_)))):
            for k in range(8):
                wk[j + 1, k] = wk[j, k]
            j -= 1
        wk[j + 1, 0] = r0
        wk[j + 1, 1] = r1
        wk[j + 1, 2] = r2_
        wk[j + 1, 3] = r3
        wk[j + 1, 4] = r4
        wk[j + 1, 5] = r5
        wk[j + 1, 6] = r6
        wk[j + 1, 7] = r7
    i = 0
    while i < m:
        j = i + 1
        while j < m and wk[j, _K] == wk[i, _K] and wk[j, _I] == wk[i, _I]:
            j += 1
        kind = np.int64(wk[i, _K])
        idx = np.int64(wk[i, _I])
        if kind == 0:
            ok = True
        elif kind == 1:
            ok = (j - i) == edge_nfaces[idx]
        else:
            ok = (j - i) == vertex_nfaces[idx]
        if ok:
            wk[i, _KEEP] = 1.0
        i = j
    c = 0
    for i in range(m):
        if wk[i, _KEEP] == 0.0:
            continue
        tol = tri_tol[np.int64(wk[i, _T])]
        dup = False
        for j in range(i):  # safety net: the same point already kept
            if wk[j, _KEEP] != 0.0 and _d2(wk[i, _PX], wk[i, _PY], wk[i, _PZ],
                                          wk[j, _PX], wk[j, _PY], wk[j, _PZ]) <= tol * tol:
                dup = True
                break
        if dup:
            wk[i, _KEEP] = 0.0
            continue
        if write:
            o = w0 + c
            d = wk[i, _D]
            out_sphere[o] = s
            out_feature[o, 0] = np.int64(wk[i, _K])
            out_feature[o, 1] = np.int64(wk[i, _I])
            out_depth[o] = r - d
            out_point[o, 0] = wk[i, _PX]
            out_point[o, 1] = wk[i, _PY]
            out_point[o, 2] = wk[i, _PZ]
            if d > 1e-12 * r:
                out_normal[o, 0] = (px - wk[i, _PX]) / d
                out_normal[o, 1] = (py - wk[i, _PY]) / d
                out_normal[o, 2] = (pz - wk[i, _PZ]) / d
            else:  # centre on the surface: the face normal
                t = np.int64(wk[i, _T])
                out_normal[o, 0] = face_normals[t, 0]
                out_normal[o, 1] = face_normals[t, 1]
                out_normal[o, 2] = face_normals[t, 2]
        c += 1
    return c


@njit
def _grid_contacts(s, centers, radii, vertices, faces, face_normals, face_edges, edge_nfaces,
                   vertex_nfaces, tri_tol, grid_lo, grid_pitch, grid_n, cell_start, cell_tris,
                   tri_cell_lo, w0, write, out_sphere, out_feature, out_depth, out_normal,
                   out_point):
    px = centers[s, 0]
    py = centers[s, 1]
    pz = centers[s, 2]
    r = radii[s]
    dummy = np.empty(0, np.int64)
    m = _gather(px, py, pz, r, vertices, faces, face_normals, grid_lo, grid_pitch, grid_n,
                cell_start, cell_tris, tri_cell_lo, dummy, 0, False)
    if m == 0:
        return 0
    tris = np.empty(m, np.int64)
    _gather(px, py, pz, r, vertices, faces, face_normals, grid_lo, grid_pitch, grid_n,
            cell_start, cell_tris, tri_cell_lo, tris, 0, True)
    return _sphere_contacts(s, centers, radii, tris, vertices, faces, face_normals, face_edges,
                            edge_nfaces, vertex_nfaces, tri_tol, w0, write, out_sphere,
                            out_feature, out_depth, out_normal, out_point)


@njit
def mesh_contacts_kernel(centers, radii, mesh, counts, out_sphere, out_feature, out_depth,
                         out_normal, out_point):
    """Contacts of many spheres with one triangle-mesh surface (grid broad phase).

    Parameters
    ----------
    centers : (S, 3) float64, m, world frame
    radii : (S,) float64, m
    mesh : tuple
        :attr:`MeshSurface.arrays`, in that order: ``vertices (V, 3) float64``,
        ``faces (F, 3) int64``, ``face_normals (F, 3) float64``,
        ``face_edges (F, 3) int64`` (edge id of local edge ``k`` = vertices
        ``k, k+1``), ``edge_nfaces (E,) int64``, ``vertex_nfaces (V,) int64``,
        ``tri_tol (F,) float64`` (snapping tolerance, m), ``grid_lo (3,) float64``,
        ``grid_pitch float``, ``grid_n (3,) int64``, ``cell_start (C + 1,) int64``,
        ``cell_tris (M,) int64``, ``tri_cell_lo (F, 3) int64``, ``tri_cell_hi (F, 3) int64``.
    counts : (S + 1,) int64, output
        CSR index: sphere ``i`` owns contact rows ``counts[i]:counts[i + 1]``.
    out_sphere : (cap,) int32, output — sphere index of each contact
    out_feature : (cap, 2) int64, output — ``(kind, index)``: kind 0 face (index =
        face), 1 edge (index = edge id), 2 vertex (index = vertex id)
    out_depth : (cap,) float64, output, m — overlap ``r - distance`` (> 0)
    out_normal : (cap, 3) float64, output — unit normal from surface to centre
    out_point : (cap, 3) float64, output, m — closest point on the surface

    Returns
    -------
    n : int
        Number of contacts; ``n > cap`` is the overflow flag (nothing written).
        Rows are ordered by sphere, then by ``(kind, index)``.
    """
    (vertices, faces, face_normals, face_edges, edge_nfaces, vertex_nfaces, tri_tol,
     grid_lo, grid_pitch, grid_n, cell_start, cell_tris, tri_cell_lo, tri_cell_hi) = mesh
    s_n = centers.shape[0]
    counts[0] = 0
    for s in prange(s_n):
        counts[s + 1] = _grid_contacts(
            s, centers, radii, vertices, faces, face_normals, face_edges, edge_nfaces,
            vertex_nfaces, tri_tol, grid_lo, grid_pitch, grid_n, cell_start, cell_tris,
            tri_cell_lo, 0, False, out_sphere, out_feature, out_depth, out_normal, out_point)
    for s in range(s_n):
        counts[s + 1] += counts[s]
    total = counts[s_n]
    if total > out_sphere.shape[0]:
        return total
    for s in prange(s_n):
        _grid_contacts(
            s, centers, radii, vertices, faces, face_normals, face_edges, edge_nfaces,
            vertex_nfaces, tri_tol, grid_lo, grid_pitch, grid_n, cell_start, cell_tris,
            tri_cell_lo, counts[s], True, out_sphere, out_feature, out_depth, out_normal,
            out_point)
    return total


@njit
def mesh_candidates_kernel(centers, radii, skin, mesh, cand_counts, cand_tris):
    """Verlet list of sphere-triangle candidates: triangles within ``r + skin``.

    Parameters
    ----------
    centers : (S, 3) float64, m;  radii : (S,) float64, m;  skin : float, m
    mesh : tuple, :attr:`MeshSurface.arrays`
    cand_counts : (S + 1,) int64, output — CSR: sphere ``i`` owns
        ``cand_tris[cand_counts[i]:cand_counts[i + 1]]`` (ascending triangle ids)
    cand_tris : (cap,) int64, output

    Returns
    -------
    n : int
        Number of candidates; ``n > cap`` is the overflow flag (the rows then are not the list).

    Notes
    -----
    The mesh is static, so the list holds every contact as long as no sphere
    has moved ``skin`` (use :func:`msm.dem.neighbors.needs_rebuild_kernel`,
    which asks for ``skin / 2``, to share one rebuild rule with the pair list).
    """
    (vertices, faces, face_normals, face_edges, edge_nfaces, vertex_nfaces, tri_tol,
     grid_lo, grid_pitch, grid_n, cell_start, cell_tris, tri_cell_lo, tri_cell_hi) = mesh
    s_n = centers.shape[0]
    cand_counts[0] = 0
    total = 0
    for s in range(s_n):  # one pass, written while they fit (a count pass first did the work twice)
        total += _gather(centers[s, 0], centers[s, 1], centers[s, 2], radii[s] + skin, vertices, faces,
                         face_normals, grid_lo, grid_pitch, grid_n, cell_start, cell_tris, tri_cell_lo,
                         cand_tris, total, True)
        cand_counts[s + 1] = total
    return total


@njit
def mesh_contacts_from_candidates_kernel(centers, radii, mesh, cand_counts, cand_tris, counts,
                                         out_sphere, out_feature, out_depth, out_normal,
                                         out_point):
    """As :func:`mesh_contacts_kernel`, but testing only the candidates of a Verlet list.

    ``cand_counts (S + 1,)`` and ``cand_tris`` come from :func:`mesh_candidates_kernel`;
    the other arguments and the return value are those of :func:`mesh_contacts_kernel`.
    """
    (vertices, faces, face_normals, face_edges, edge_nfaces, vertex_nfaces, tri_tol,
     grid_lo, grid_pitch, grid_n, cell_start, cell_tris, tri_cell_lo, tri_cell_hi) = mesh
    s_n = centers.shape[0]
    counts[0] = 0
    for s in prange(s_n):
        counts[s + 1] = _sphere_contacts(
            s, centers, radii, cand_tris[cand_counts[s]:cand_counts[s + 1]], vertices, faces,
            face_normals, face_edges, edge_nfaces, vertex_nfaces, tri_tol, 0, False,
            out_sphere, out_feature, out_depth, out_normal, out_point)
    for s in range(s_n):
        counts[s + 1] += counts[s]
    total = counts[s_n]
    if total > out_sphere.shape[0]:
        return total
    for s in prange(s_n):
        _sphere_contacts(
            s, centers, radii, cand_tris[cand_counts[s]:cand_counts[s + 1]], vertices, faces,
            face_normals, face_edges, edge_nfaces, vertex_nfaces, tri_tol, counts[s], True,
            out_sphere, out_feature, out_depth, out_normal, out_point)
    return total


def _grid_csr(tri_cell_lo, tri_cell_hi, grid_n):
    """CSR of the triangles overlapping each cell: ``start`` (ncell + 1,), ``start[c]:start[c + 1]``
    of ``tris`` the triangles of cell ``c`` in increasing order (numpy: set-up, not a time step, and
    a numba kernel here would cost every process its first dispatch, ~0.45 s)."""
    span = tri_cell_hi - tri_cell_lo + 1  # (F, 3) cells per axis
    count = np.prod(span, axis=1)
    tri = np.repeat(np.arange(len(count), dtype=np.int64), count)
    k = np.arange(int(count.sum()), dtype=np.int64) - np.repeat(np.cumsum(count) - count, count)
    sx, sy = span[tri, 0], span[tri, 1]
    ix = tri_cell_lo[tri, 0] + k % sx
    iy = tri_cell_lo[tri, 1] + (k // sx) % sy
    iz = tri_cell_lo[tri, 2] + k // (sx * sy)
    cell = ix + grid_n[0] * (iy + grid_n[1] * iz)
    order = np.argsort(cell, kind="stable")  # within a cell, triangles stay in increasing order
    start = np.zeros(int(np.prod(grid_n)) + 1, np.int64)
    start[1:] = np.cumsum(np.bincount(cell, minlength=int(np.prod(grid_n))))
    return start, tri[order]


class MeshSurface:
    """A triangle-mesh surface as flat arrays for the contact kernels.

    Parameters
    ----------
    vertices : (V, 3) float, m, world frame
    faces : (F, 3) int
        Triangles as vertex indices; shared vertices must be shared indices
        (welded), as ``trimesh`` gives them.  Degenerate triangles are dropped.
    material : str or msm.Material
    cell_size : float, m, optional
        Pitch of the broad-phase grid (default: the median triangle size,
        enlarged to keep at most about two million cells).
    name : str
    velocity : msm.dem.motion.Belt or Spin, optional
        A surface velocity (a conveyor, a roller): each face sees its tangential part;
        the geometry stays.
    motion : msm.dem.motion rigid motion, optional
        A prescribed rigid motion about ``center`` (a box on a vibration table); a
        scene's moving meshes share one motion.
    center : (3,) float, m, optional
        The reference point of ``motion`` (default: the centre of the vertices' bounds).

    Attributes
    ----------
    vertices (V, 3) float64; faces (F, 3) int64; face_normals (F, 3) float64 (unit,
    right-hand rule); edges (E, 2) int64 (sorted vertex pairs); face_edges (F, 3)
    int64; edge_faces (E, 2) int64 (the first two incident faces, -1 if none);
    edge_nfaces (E,) int64; vertex_nfaces (V,) int64.
    """

    def __init__(self, vertices, faces, *, material="steel", cell_size=None, name="mesh", velocity=None,
                 motion=None, center=None):
        from .surface_motion import check_motion, check_velocity

        self.velocity = check_velocity(velocity, "MeshSurface velocity")
        self.motion = check_motion(motion, "MeshSurface motion")
        v = np.ascontiguousarray(vertices, dtype=np.float64)
        f = np.asarray(faces)
        if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] < 3:
            raise ValueError(f"vertices must have shape (V >= 3, 3), got {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] == 0:
            raise ValueError(f"faces must have shape (F >= 1, 3), got {f.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError("mesh vertices contain NaN or infinity")
        f = f.astype(np.int64)
        if f.min() < 0 or f.max() >= v.shape[0]:
            raise ValueError(f"faces index vertices 0..{v.shape[0] - 1}, got {f.min()}..{f.max()}")
        cross = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        area2 = np.linalg.norm(cross, axis=1)
        size = np.max(np.linalg.norm(v[f] - v[f[:, [1, 2, 0]]], axis=2), axis=1)
        good = area2 > 1e-12 * size ** 2
        if not np.any(good):
            raise ValueError("every triangle of the mesh is degenerate (zero area)")
        f, cross, area2, size = f[good], cross[good], area2[good], size[good]
        self.name = str(name)
        self.material = material
        self.vertices = v
        self.center = (0.5 * (v.min(axis=0) + v.max(axis=0)) if center is None
                       else np.asarray(center, float).reshape(3))
        self.faces = f
        self.face_normals = cross / area2[:, None]
        self.tri_tol = 1e-9 * size
        # unique edges and adjacency
        fe = np.sort(np.stack([f, f[:, [1, 2, 0]]], axis=2), axis=2).reshape(-1, 2)
        # the sorted unique rows, as np.unique(fe, axis=0) gives them, from 1-D keys (v0 V + v1
        # orders as (v0, v1) does: v1 < V): 10x faster at 16k faces
        nv = np.int64(v.shape[0])
        keys, inverse = np.unique(fe[:, 0] * nv + fe[:, 1], return_inverse=True)
        inverse = inverse.reshape(-1)
        edges = np.stack([keys // nv, keys % nv], axis=1)
        self.edges = edges.astype(np.int64)
        self.face_edges = inverse.reshape(-1, 3).astype(np.int64)
        self.edge_nfaces = np.bincount(inverse, minlength=len(edges)).astype(np.int64)
        self.vertex_nfaces = np.bincount(f.reshape(-1), minlength=v.shape[0]).astype(np.int64)
        owner = np.repeat(np.arange(len(f)), 3)
        order = np.argsort(inverse, kind="stable")
        first = np.searchsorted(inverse[order], np.arange(len(edges)))
        self.edge_faces = np.full((len(edges), 2), -1, np.int64)
        self.edge_faces[:, 0] = owner[order[first]]
        two = self.edge_nfaces >= 2
        self.edge_faces[two, 1] = owner[order[first[two] + 1]]
        self._build_grid(cell_size, size)

    # ------------------------------------------------------------ broad phase
    def _build_grid(self, cell_size, size):
        tri = self.vertices[self.faces]  # (F, 3, 3)
        tmin = tri.min(axis=1)
        tmax = tri.max(axis=1)
        lo = tmin.min(axis=0)
        ext = tmax.max(axis=0) - lo
        h = float(cell_size) if cell_size is not None else float(_median(size))
        if not (np.isfinite(h) and h > 0):
            raise ValueError(f"cell_size must be a positive length in metres, got {cell_size!r}")
        while np.prod(np.floor(ext / h) + 1) > _MAX_CELLS:
            h *= 1.5
        n = (np.floor(ext / h) + 1).astype(np.int64)
        clo = np.clip(np.floor((tmin - lo) / h).astype(np.int64), 0, n - 1)
        chi = np.clip(np.floor((tmax - lo) / h).astype(np.int64), 0, n - 1)
        start, tris = _grid_csr(clo, chi, n)
        self.grid_lo, self.grid_pitch, self.grid_n = lo, h, n
        self.cell_start, self.cell_tris = start, tris
        self.tri_cell_lo, self.tri_cell_hi = clo, chi

    @property
    def arrays(self) -> tuple:
        """The tuple :func:`mesh_contacts_kernel` takes as ``mesh``."""
        return (self.vertices, self.faces, self.face_normals, self.face_edges, self.edge_nfaces,
                self.vertex_nfaces, self.tri_tol, self.grid_lo, float(self.grid_pitch),
                self.grid_n, self.cell_start, self.cell_tris, self.tri_cell_lo,
                self.tri_cell_hi)

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) float, m: lower and upper corner."""
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    # ----------------------------------------------------------- constructors
    @classmethod
    def from_trimesh(cls, mesh, *, units="m", **kwargs) -> "MeshSurface":
        """From a ``trimesh.Trimesh`` (``units="mm"`` scales millimetres to metres)."""
        scale = {"m": 1.0, "mm": 1e-3, "cm": 1e-2}.get(units)
        if scale is None:
            raise ValueError(f"units {units!r}: give 'm', 'cm' or 'mm'")
        kwargs.setdefault("name", str(mesh.metadata.get("file_name", "mesh")))
        return cls(np.asarray(mesh.vertices) * scale, np.asarray(mesh.faces), **kwargs)

    @classmethod
    def load(cls, path, *, units="m", **kwargs) -> "MeshSurface":
        """Load any mesh file trimesh reads (PLY, STL, OBJ, GLB, ...).

        Read by msm's one mesh reader (:func:`msm.meshfile.read_mesh`) and
        scaled by its unit rule (:func:`msm.meshfile.to_metres`): ``units``
        "m" (default), "cm", "mm", "in", or None to infer it from the size; a
        surface whose largest extent is not 1 cm to 20 m in those units gets
        a :class:`~msm.meshfile.MeshUnitsWarning`.  Coincident vertices are
        welded (a surface's contacts need its edge neighbours; an STL file
        stores a triangle soup).
        """
        import trimesh

        from ..meshfile import SURFACE_SIZE_M, read_mesh, to_metres, warn_units

        path = Path(path)
        mesh, _ = read_mesh(path)
        ext = float(np.max(np.ptp(np.asarray(mesh.vertices, float), axis=0)))
        factor, _, _, notes = to_metres(ext, units, size=SURFACE_SIZE_M, what=path.name)
        for msg in notes:
            warn_units(msg)
        mesh = trimesh.Trimesh(np.asarray(mesh.vertices, float) * factor, np.asarray(mesh.faces), process=True)
        kwargs.setdefault("name", path.stem)
        return cls.from_trimesh(mesh, units="m", **kwargs)

    @classmethod
    def coerce(cls, surface, **kwargs) -> "MeshSurface":
        """A MeshSurface from a MeshSurface, a Trimesh or a path."""
        if isinstance(surface, cls):
            return surface
        if isinstance(surface, (str, Path)):
            return cls.load(surface, **kwargs)
        if hasattr(surface, "vertices") and hasattr(surface, "faces"):
            return cls.from_trimesh(surface, **kwargs)
        raise TypeError(f"cannot make a mesh surface from {type(surface).__name__}; give a "
                        "path, a trimesh.Trimesh or a MeshSurface")

    def to_trimesh(self):
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    # ----------------------------------------------------------------- query
    @staticmethod
    def _spheres(centers, radii):
        c = np.ascontiguousarray(np.atleast_2d(centers), dtype=np.float64)
        r = np.ascontiguousarray(np.atleast_1d(radii), dtype=np.float64)
        if c.shape[1:] != (3,) or r.shape != (c.shape[0],):
            raise ValueError(f"centers (S, 3) and radii (S,) expected, got {c.shape} and {r.shape}")
        if not (np.all(np.isfinite(c)) and np.all(r > 0)):
            raise ValueError("sphere centres must be finite and radii positive")
        return c, r

    def candidates(self, centers, radii, skin: float, *, capacity=None):
        """Verlet list of the triangles within ``r + skin`` of each sphere.

        Returns
        -------
        cand_counts : (S + 1,) int64;  cand_tris : (n,) int64 (CSR, ascending per sphere)
        """
        c, r = self._spheres(centers, radii)
        if not (np.isfinite(skin) and skin >= 0):
            raise ValueError(f"skin must be a finite distance >= 0 m, got {skin!r}")
        cap = int(capacity) if capacity is not None else max(16, 8 * c.shape[0])
        cc = np.zeros(c.shape[0] + 1, np.int64)
        while True:
            tris = np.empty(cap, np.int64)
            n = int(mesh_candidates_kernel(c, r, float(skin), self.arrays, cc, tris))
            if n <= cap:
                return cc, tris[:n]
            cap = int(1.25 * n) + 16

    def contacts(self, centers, radii, *, candidates=None, capacity=None) -> dict:
        """Contacts of spheres with this surface (grows the buffers on overflow).

        Parameters
        ----------
        centers : (S, 3) float, m;  radii : (S,) float, m
        candidates : (cand_counts, cand_tris), optional
            A Verlet list from :meth:`candidates`; default: the grid broad phase.

        Returns
        -------
        dict with ``sphere (n,) int32``, ``kind (n,) int64`` (0 face, 1 edge,
        2 vertex), ``index (n,) int64``, ``depth (n,)`` m, ``normal (n, 3)``,
        ``point (n, 3)`` m, and ``counts (S + 1,)`` (CSR by sphere).
        """
        c, r = self._spheres(centers, radii)
        cap = int(capacity) if capacity is not None else max(8, 2 * c.shape[0])
        counts = np.zeros(c.shape[0] + 1, np.int64)
        while True:
            bufs = (np.empty(cap, np.int32), np.empty((cap, 2), np.int64), np.empty(cap),
                    np.empty((cap, 3)), np.empty((cap, 3)))
            if candidates is None:
                n = int(mesh_contacts_kernel(c, r, self.arrays, counts, *bufs))
            else:
                cc, ct = candidates
                if len(cc) != c.shape[0] + 1:
                    raise ValueError("candidates were built for another number of spheres")
                n = int(mesh_contacts_from_candidates_kernel(c, r, self.arrays, cc, ct, counts,
                                                             *bufs))
            if n <= cap:
                break
            cap = int(1.25 * n) + 8
        sphere, feature, depth, normal, point = (b[:n] for b in bufs)
        return {"sphere": sphere, "kind": feature[:, 0], "index": feature[:, 1], "depth": depth,
                "normal": normal, "point": point, "counts": counts}

    def __repr__(self):
        return (f"MeshSurface({self.name!r}, {self.n_faces} faces, {len(self.edges)} edges, "
                f"grid {tuple(int(k) for k in self.grid_n)} of {self.grid_pitch:.4g} m)")


def surface_distance(surface: MeshSurface, points) -> tuple[np.ndarray, np.ndarray]:
    """Slow reference: distance from points to the whole surface, over all triangles.

    Uses trimesh's own closest-point routine (``trimesh.triangles.closest_point``),
    independent of :func:`closest_point_triangle`.

    Parameters
    ----------
    points : (P, 3) float, m

    Returns
    -------
    distance : (P,) float, m;  closest : (P, 3) float, m
    """
    from trimesh.triangles import closest_point

    pts = np.atleast_2d(np.asarray(points, float))
    tri = surface.vertices[surface.faces]
    dist = np.empty(len(pts))
    best = np.empty((len(pts), 3))
    for k, p in enumerate(pts):
        q = closest_point(tri, np.repeat(p[None], len(tri), axis=0))
        d = np.linalg.norm(q - p, axis=1)
        j = int(np.argmin(d))
        dist[k], best[k] = d[j], q[j]
    return dist, best
