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

Parallel over spheres with ``prange``, race free: pass 1 counts the contacts
of each sphere, a prefix sum gives each its rows, pass 2 writes them.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from numba import prange

from msm._jit import njit, pnjit

__all__ = ["MeshSurface", "closest_point_triangle", "mesh_contacts_kernel",
           "FACE", "EDGE", "VERTEX", "surface_distance"]

FACE, EDGE, VERTEX = 0, 1, 2
_MAX_CELLS = 1 << 21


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
    ab = b - a
    ac = c - a
    ap = p - a
    d1 = ab[0] * ap[0] + ab[1] * ap[1] + ab[2] * ap[2]
    d2 = ac[0] * ap[0] + ac[1] * ap[1] + ac[2] * ap[2]
    if d1 <= 0.0 and d2 <= 0.0:
        return a.copy(), 1
    bp = p - b
    d3 = ab[0] * bp[0] + ab[1] * bp[1] + ab[2] * bp[2]
    d4 = ac[0] * bp[0] + ac[1] * bp[1] + ac[2] * bp[2]
    if d3 >= 0.0 and d4 <= d3:
        return b.copy(), 2
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return a + v * ab, 4
    cp = p - c
    d5 = ab[0] * cp[0] + ab[1] * cp[1] + ab[2] * cp[2]
    d6 = ac[0] * cp[0] + ac[1] * cp[1] + ac[2] * cp[2]
    if d6 >= 0.0 and d5 <= d6:
        return c.copy(), 3
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return a + w * ac, 6
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return b + w * (c - b), 5
    denom = 1.0 / (va + vb + vc)
    v = vb * denom
    w = vc * denom
    return a + ab * v + ac * w, 0


@njit
def _dist2(a, b):
    dx = a[0] - b[0]
    dy = a[1] - b[1]
    dz = a[2] - b[2]
    return dx * dx + dy * dy + dz * dz


@njit
def _snap(q, region, a, b, c, tol):
    """Snap ``q`` onto a vertex or edge of ``abc`` when within ``tol``."""
    tol2 = tol * tol
    if region >= 1 and region <= 3:
        return q, region
    if _dist2(q, a) <= tol2:
        return a.copy(), 1
    if _dist2(q, b) <= tol2:
        return b.copy(), 2
    if _dist2(q, c) <= tol2:
        return c.copy(), 3
    if region >= 4:
        return q, region
    for k in range(3):  # face interior close to an edge: project onto it
        if k == 0:
            e0 = a
            e1 = b
        elif k == 1:
            e0 = b
            e1 = c
        else:
            e0 = c
            e1 = a
        d = e1 - e0
        t = ((q[0] - e0[0]) * d[0] + (q[1] - e0[1]) * d[1] + (q[2] - e0[2]) * d[2]) / (
            d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        if t < 0.0:
            t = 0.0
        elif t > 1.0:
            t = 1.0
        qe = e0 + t * d
        if _dist2(q, qe) <= tol2:
            return qe, 4 + k
    return q, 0


@njit
def _sphere_contacts(s, centers, radii, vertices, faces, face_normals, face_edges,
                     edge_nfaces, vertex_nfaces, tri_tol, grid_lo, grid_pitch, grid_n,
                     cell_start, cell_tris, tri_cell_lo, tri_cell_hi,
                     w, write, out_sphere, out_feature, out_depth, out_normal, out_point):
    """Contacts of sphere ``s``; count them, and with ``write`` store from row ``w``."""
    cx = centers[s]
    r = radii[s]
    r2 = r * r
    lo = np.empty(3, np.int64)
    hi = np.empty(3, np.int64)
    for k in range(3):
        a = np.int64(np.floor((cx[k] - r - grid_lo[k]) / grid_pitch))
        b = np.int64(np.floor((cx[k] + r - grid_lo[k]) / grid_pitch))
        if b < 0 or a >= grid_n[k]:
            return 0
        lo[k] = max(a, 0)
        hi[k] = min(b, grid_n[k] - 1)
    nx = grid_n[0]
    ny = grid_n[1]
    ncand = 0
    for iz in range(lo[2], hi[2] + 1):
        for iy in range(lo[1], hi[1] + 1):
            for ix in range(lo[0], hi[0] + 1):
                cid = ix + nx * (iy + ny * iz)
                ncand += cell_start[cid + 1] - cell_start[cid]
    if ncand == 0:
        return 0
    kind = np.empty(ncand, np.int64)
    index = np.empty(ncand, np.int64)
    tri = np.empty(ncand, np.int64)
    dist = np.empty(ncand)
    pts = np.empty((ncand, 3))
    m = 0
    for iz in range(lo[2], hi[2] + 1):
        for iy in range(lo[1], hi[1] + 1):
            for ix in range(lo[0], hi[0] + 1):
                cid = ix + nx * (iy + ny * iz)
                for p in range(cell_start[cid], cell_start[cid + 1]):
                    t = cell_tris[p]
                    # visit t once: in the lowest cell shared by t and the sphere box
                    if (ix != max(lo[0], tri_cell_lo[t, 0]) or iy != max(lo[1], tri_cell_lo[t, 1])
                            or iz != max(lo[2], tri_cell_lo[t, 2])):
                        continue
                    va = vertices[faces[t, 0]]
                    vb = vertices[faces[t, 1]]
                    vc = vertices[faces[t, 2]]
                    q, reg = closest_point_triangle(cx, va, vb, vc)
                    d2 = _dist2(cx, q)
                    if d2 >= r2:
                        continue
                    q, reg = _snap(q, reg, va, vb, vc, tri_tol[t])
                    tri[m] = t
                    pts[m] = q
                    dist[m] = np.sqrt(_dist2(cx, q))
                    if reg == 0:
                        kind[m] = 0
                        index[m] = t
                    elif reg <= 3:
                        kind[m] = 2
                        index[m] = faces[t, reg - 1]
                    else:
                        kind[m] = 1
                        index[m] = face_edges[t, reg - 4]
                    m += 1
    # sort the results by (kind, index, triangle): deterministic, groups features
    for i in range(1, m):
        kk = kind[i]
        ii = index[i]
        tt = tri[i]
        dd = dist[i]
        q0 = pts[i, 0]
        q1 = pts[i, 1]
        q2 = pts[i, 2]
        j = i - 1
        while j >= 0 and (kind[j] > kk or (kind[j] == kk and (index[j] > ii or (
                index[j] == ii and tri[j] > tt)))):
            kind[j + 1] = kind[j]
            index[j + 1] = index[j]
            tri[j + 1] = tri[j]
            dist[j + 1] = dist[j]
            pts[j + 1] = pts[j]
            j -= 1
        kind[j + 1] = kk
        index[j + 1] = ii
        tri[j + 1] = tt
        dist[j + 1] = dd
        pts[j + 1, 0] = q0
        pts[j + 1, 1] = q1
        pts[j + 1, 2] = q2
    keep = np.zeros(m, np.bool_)
    i = 0
    while i < m:
        j = i + 1
        while j < m and kind[j] == kind[i] and index[j] == index[i]:
            j += 1
        if kind[i] == 0:
            keep[i] = True
        elif kind[i] == 1:
            keep[i] = (j - i) == edge_nfaces[index[i]]
        else:
            keep[i] = (j - i) == vertex_nfaces[index[i]]
        i = j
    c = 0
    for i in range(m):
        if not keep[i]:
            continue
        dup = False
        for j in range(i):  # safety net: same point already kept
            if keep[j] and _dist2(pts[i], pts[j]) <= tri_tol[tri[i]] ** 2:
                dup = True
                break
        if dup:
            keep[i] = False
            continue
        if write:
            row = w + c
            out_sphere[row] = s
            out_feature[row, 0] = kind[i]
            out_feature[row, 1] = index[i]
            out_depth[row] = r - dist[i]
            out_point[row] = pts[i]
            if dist[i] > 1e-12 * r:
                for k in range(3):
                    out_normal[row, k] = (cx[k] - pts[i, k]) / dist[i]
            else:  # centre on the surface: face normal towards where it came from
                fn = face_normals[tri[i]]
                for k in range(3):
                    out_normal[row, k] = fn[k]
        c += 1
    return c


@pnjit
def mesh_contacts_kernel(centers, radii, mesh, counts, out_sphere, out_feature, out_depth,
                         out_normal, out_point):
    """Contacts of many spheres with one triangle-mesh surface.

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
        counts[s + 1] = _sphere_contacts(
            s, centers, radii, vertices, faces, face_normals, face_edges, edge_nfaces,
            vertex_nfaces, tri_tol, grid_lo, grid_pitch, grid_n, cell_start, cell_tris,
            tri_cell_lo, tri_cell_hi, 0, False, out_sphere, out_feature, out_depth,
            out_normal, out_point)
    for s in range(s_n):
        counts[s + 1] += counts[s]
    total = counts[s_n]
    if total > out_sphere.shape[0]:
        return total
    for s in prange(s_n):
        _sphere_contacts(
            s, centers, radii, vertices, faces, face_normals, face_edges, edge_nfaces,
            vertex_nfaces, tri_tol, grid_lo, grid_pitch, grid_n, cell_start, cell_tris,
            tri_cell_lo, tri_cell_hi, counts[s], True, out_sphere, out_feature, out_depth,
            out_normal, out_point)
    return total


@njit
def _grid_fill(tri_cell_lo, tri_cell_hi, grid_n, cell_start, cell_tris, fill):
    """CSR of the triangles overlapping each cell (two passes: count, then fill)."""
    nx = grid_n[0]
    ny = grid_n[1]
    for t in range(tri_cell_lo.shape[0]):
        for iz in range(tri_cell_lo[t, 2], tri_cell_hi[t, 2] + 1):
            for iy in range(tri_cell_lo[t, 1], tri_cell_hi[t, 1] + 1):
                for ix in range(tri_cell_lo[t, 0], tri_cell_hi[t, 0] + 1):
                    cid = ix + nx * (iy + ny * iz)
                    if fill:
                        cell_tris[cell_start[cid + 1]] = t
                        cell_start[cid + 1] += 1
                    else:
                        cell_start[cid + 1] += 1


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

    Attributes
    ----------
    vertices (V, 3) float64; faces (F, 3) int64; face_normals (F, 3) float64 (unit,
    right-hand rule); edges (E, 2) int64 (sorted vertex pairs); face_edges (F, 3)
    int64; edge_faces (E, 2) int64 (the first two incident faces, -1 if none);
    edge_nfaces (E,) int64; vertex_nfaces (V,) int64.
    """

    def __init__(self, vertices, faces, *, material="steel", cell_size=None, name="mesh"):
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
        self.faces = f
        self.face_normals = cross / area2[:, None]
        self.tri_tol = 1e-9 * size
        # unique edges and adjacency
        fe = np.sort(np.stack([f, f[:, [1, 2, 0]]], axis=2), axis=2).reshape(-1, 2)
        edges, inverse = np.unique(fe, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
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
        h = float(cell_size) if cell_size is not None else float(np.median(size))
        if not (np.isfinite(h) and h > 0):
            raise ValueError(f"cell_size must be a positive length in metres, got {cell_size!r}")
        while np.prod(np.floor(ext / h) + 1) > _MAX_CELLS:
            h *= 1.5
        n = (np.floor(ext / h) + 1).astype(np.int64)
        clo = np.clip(np.floor((tmin - lo) / h).astype(np.int64), 0, n - 1)
        chi = np.clip(np.floor((tmax - lo) / h).astype(np.int64), 0, n - 1)
        ncell = int(np.prod(n))
        start = np.zeros(ncell + 1, np.int64)
        _grid_fill(clo, chi, n, start, np.empty(0, np.int64), False)
        start = np.cumsum(start)  # start[c + 1] = end of cell c
        tris = np.empty(int(start[-1]), np.int64)
        cursor = np.concatenate([[0], start[:-1]])  # cursor[c + 1] = start of cell c
        _grid_fill(clo, chi, n, cursor, tris, True)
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
        """Load any mesh file trimesh reads (PLY, STL, OBJ, GLB, ...)."""
        import trimesh

        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"mesh file {str(path)!r} does not exist")
        mesh = trimesh.load(path, force="mesh", process=True)
        if len(mesh.faces) == 0:
            raise ValueError(f"{path}: no triangles in this file")
        kwargs.setdefault("name", path.stem)
        return cls.from_trimesh(mesh, units=units, **kwargs)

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
    def contacts(self, centers, radii, *, capacity=None) -> dict:
        """Contacts of spheres with this surface (grows the buffers on overflow).

        Parameters
        ----------
        centers : (S, 3) float, m;  radii : (S,) float, m

        Returns
        -------
        dict with ``sphere (n,) int32``, ``kind (n,) int64`` (0 face, 1 edge,
        2 vertex), ``index (n,) int64``, ``depth (n,)`` m, ``normal (n, 3)``,
        ``point (n, 3)`` m, and ``counts (S + 1,)`` (CSR by sphere).
        """
        c = np.ascontiguousarray(np.atleast_2d(centers), dtype=np.float64)
        r = np.ascontiguousarray(np.atleast_1d(radii), dtype=np.float64)
        if c.shape[1:] != (3,) or r.shape != (c.shape[0],):
            raise ValueError(f"centers (S, 3) and radii (S,) expected, got {c.shape} and {r.shape}")
        if not (np.all(np.isfinite(c)) and np.all(r > 0)):
            raise ValueError("sphere centres must be finite and radii positive")
        cap = int(capacity) if capacity is not None else max(8, 2 * c.shape[0])
        counts = np.zeros(c.shape[0] + 1, np.int64)
        while True:
            bufs = (np.empty(cap, np.int32), np.empty((cap, 2), np.int64), np.empty(cap),
                    np.empty((cap, 3)), np.empty((cap, 3)))
            n = int(mesh_contacts_kernel(c, r, self.arrays, counts, *bufs))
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
