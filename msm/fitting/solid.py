"""The solid as fitting sees it: a closed triangle mesh with exact column tests.

:class:`Solid` wraps a watertight mesh (a grid ``Shape`` is turned into one
by marching cubes) and answers the three questions fitting asks:

* inside fractions of the voxels of a grid (for the optimiser's target),
* exact-in-``z`` volumes of the shape, a union of balls and their
  intersection (for IoU and the volume ratio),
* mass properties at uniform density (trimesh's exact polyhedral integrals).

Lengths are in the shape's unit (metres, or arbitrary for a unit-less shape).
"""
from __future__ import annotations

import numpy as np

from . import _kernels as K

# columns sit this fraction of their spacing off the grid lines, so that they
# do not run exactly through mesh vertices and edges laid out on round numbers
_JX = 1.3247179572447460e-6
_JY = 0.7548776662466927e-6


class Solid:
    """A watertight triangle mesh prepared for fitting.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Watertight, outward normals, in the shape's length unit.
    """

    def __init__(self, mesh):
        self.mesh = mesh
        self.tris = np.ascontiguousarray(mesh.triangles, dtype=np.float64)
        self.bounds = np.asarray(mesh.bounds, float)
        self.volume = float(mesh.volume)
        mp = mesh.mass_properties
        self.com = np.asarray(mp.center_mass, float)
        self.inertia_unit = np.asarray(mp.inertia, float)  # density 1, about the COM
        self.extent = float(np.max(self.bounds[1] - self.bounds[0]))
        self.eq_radius = float((3.0 * self.volume / (4.0 * np.pi)) ** (1.0 / 3.0))

    # ------------------------------------------------------------ grids
    def grid(self, pitch, pad=3):
        """A voxel grid covering the shape: origin (3,), shape (nx, ny, nz)."""
        lo = self.bounds[0] - pad * pitch
        hi = self.bounds[1] + pad * pitch
        dims = np.maximum(np.ceil((hi - lo) / pitch).astype(int) + 1, 1)
        return lo, tuple(int(d) for d in dims)

    def fractions(self, origin, dims, pitch, sub=3):
        """(nx, ny, nz) float32: inside fraction of each voxel (voxel centres at origin + pitch*idx).

        Exact in ``z``; ``sub x sub`` sub-columns per voxel in ``x, y``.
        """
        nx, ny, nz = dims
        hs = pitch / sub
        x0 = origin[0] - 0.5 * pitch + 0.5 * hs + _JX * hs
        y0 = origin[1] - 0.5 * pitch + 0.5 * hs + _JY * hs
        start, z = K.column_hits(self.tris, x0, y0, hs, nx * sub, ny * sub)
        return K.voxel_fractions(start, z, nx, ny, sub, float(origin[2]), float(pitch), nz)

    def centre_occupancy(self, origin, dims, pitch):
        """(nx, ny, nz) bool: exact inside test of each voxel centre (ray parity)."""
        nx, ny, nz = dims
        start, z = K.column_hits(self.tris, float(origin[0]) + _JX * pitch, float(origin[1]) + _JY * pitch,
                                 float(pitch), nx, ny)
        occ = np.zeros(dims, bool)
        zc = origin[2] + pitch * np.arange(nz)
        for c in np.flatnonzero(np.diff(start) >= 2):
            hits = z[start[c]:start[c + 1]]
            i, j = divmod(int(c), ny)
            for p in range(len(hits) // 2):
                occ[i, j] |= (zc >= hits[2 * p]) & (zc <= hits[2 * p + 1])
        return occ

    def depth(self, points):
        """Distance from deep inside points to the surface ((m,) float).

        The nearest of the vertices, edge midpoints and face centroids (a
        k-d tree): for a point at distance ``d`` from facets of edge ``e`` it
        overestimates by at most about ``e^2 / (8 d)`` (0.02 mm at 25 mm deep
        on a 16k-face fruit scan), and it is hundreds of times faster than an
        exact closest-point query, which checks every facet within ``d``.
        """
        tree = getattr(self, "_surface_tree", None)
        if tree is None:
            from scipy.spatial import cKDTree

            m = self.mesh
            v = np.asarray(m.vertices, float)
            f = np.asarray(m.faces).astype(np.int64)
            # the unique edges as sorted vertex pairs (trimesh's edges_unique, from 1-D keys: v0 V + v1)
            fe = np.sort(np.stack([f, f[:, [1, 2, 0]]], axis=2), axis=2).reshape(-1, 2)
            keys = np.unique(fe[:, 0] * len(v) + fe[:, 1])
            edges = np.stack([keys // len(v), keys % len(v)], axis=1)
            pts = np.vstack([v, m.triangles_center, v[edges].mean(axis=1)])
            # the nearest point does not depend on the tree's layout: an unbalanced one builds faster
            tree = self._surface_tree = cKDTree(pts, balanced_tree=False, compact_nodes=False)
        return tree.query(np.asarray(points, float).reshape(-1, 3))[0]

    def distance(self, points):
        """Exact distance from points to the surface ((m,) float), as trimesh's closest point gives it.

        The nearest vertex (a k-d tree) bounds each distance; the triangles
        binned in the grid cells within that bound are tested exactly
        (:func:`~msm.fitting._kernels.mesh_distances`).  Tens of times faster
        than ``trimesh.proximity.closest_point`` for points far from the mesh.
        """
        pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        grid = getattr(self, "_distance_grid", None)
        if grid is None:
            grid = self._distance_grid = self._binned_triangles()
        tree, arrays = grid
        if len(pts) == 0:
            return np.zeros(0)
        bound = tree.query(pts)[0]
        return K.mesh_distances(pts, bound, *arrays)

    def _binned_triangles(self):
        """The k-d tree of the triangles' vertices and :func:`~msm.fitting._kernels.mesh_distances`'s mesh
        arrays: vertices, the non-degenerate faces with their unit normals as
        :class:`msm.dem.meshsurface.MeshSurface` makes them (the same test and arithmetic), and the
        triangles binned in cells of 1/20 of the size or a triangle's (each in every cell its box meets).

        Without the rest of a MeshSurface (edges, adjacency; 34 -> 15 ms on a 16k-face scan).  The
        distances do not depend on the cells: every triangle within a point's bound is visited.
        """
        from scipy.spatial import cKDTree

        from ..dem.meshsurface import _grid_csr

        v = np.ascontiguousarray(self.mesh.vertices, dtype=np.float64)
        f = np.asarray(self.mesh.faces).astype(np.int64)
        cross = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        area2 = np.linalg.norm(cross, axis=1)
        size = np.max(np.linalg.norm(v[f] - v[f[:, [1, 2, 0]]], axis=2), axis=1)
        good = area2 > 1e-12 * size ** 2
        f = f[good]
        normals = cross[good] / area2[good][:, None]
        tri = v[f]
        tmin, tmax = tri.min(axis=1), tri.max(axis=1)
        lo = tmin.min(axis=0)
        h = max(float(np.median(size[good])), self.extent / 20.0)
        n = (np.floor((tmax.max(axis=0) - lo) / h) + 1).astype(np.int64)
        clo = np.clip(np.floor((tmin - lo) / h).astype(np.int64), 0, n - 1)
        chi = np.clip(np.floor((tmax - lo) / h).astype(np.int64), 0, n - 1)
        start, tris = _grid_csr(clo, chi, n)
        # the nearest vertex bounds the distance (an unbalanced tree: quicker to build, the same answers)
        tree = cKDTree(v[np.unique(f)], balanced_tree=False, compact_nodes=False)
        return tree, (v, f, normals, lo, float(h), n, start, tris)

    # ------------------------------------------------------------ metrics
    def overlap(self, centers, radii, columns=400):
        """Shape, union and intersection volumes, exact in z, ``columns`` across in x, y.

        Returns (3,) float: ``V_shape, V_union, V_intersection`` (unit^3).
        """
        c = np.ascontiguousarray(centers, float).reshape(-1, 3)
        r = np.ascontiguousarray(radii, float).reshape(-1)
        blo, bhi = self.bounds
        h = float(max(bhi[0] - blo[0], bhi[1] - blo[1])) / columns
        excess = max(0.0, float(np.max(blo[:2] - (c[:, :2] - r[:, None]).min(axis=0))),
                     float(np.max((c[:, :2] + r[:, None]).max(axis=0) - bhi[:2])))
        pad = 16 * int(np.ceil((excess / h + 2) / 16))  # stable grid, so the mesh hits are reused
        # a fixed irrational sub-cell offset keeps columns off mesh vertices
        x0 = blo[0] - pad * h + 0.5 * h + _JX * h
        y0 = blo[1] - pad * h + 0.5 * h + _JY * h
        nx = int(np.ceil((bhi[0] - blo[0]) / h)) + 2 * pad
        ny = int(np.ceil((bhi[1] - blo[1]) / h)) + 2 * pad
        start, z = self._hits(x0, y0, h, nx, ny)
        return K.column_overlap(start, z, x0, y0, h, nx, ny, c, r)

    def _hits(self, x0, y0, h, nx, ny):
        key = (x0, y0, h, nx, ny)
        cache = getattr(self, "_hit_cache", None)
        if cache is None or cache[0] != key:
            self._hit_cache = (key, K.column_hits(self.tris, x0, y0, h, nx, ny))
        return self._hit_cache[1]

    def inertia_principal(self, density=1.0):
        sym = 0.5 * (self.inertia_unit + self.inertia_unit.T) * density
        return np.linalg.eigvalsh(sym)
