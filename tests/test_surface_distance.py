"""The fit report's surface distances: the fast exact point-to-mesh distance against trimesh.

:meth:`msm.fitting.solid.Solid.distance` (nearest vertex as a bound, then the
triangles of the grid cells within it) must give the distance of the
closest point over *every* triangle (trimesh's vectorised Ericson routine,
an independent implementation), on closed shapes of several kinds and for
points near, on and far from the surface.  ``trimesh.proximity.closest_point``
(what the report used before) is itself approximate by up to a few percent of a
triangle's size; the report's figures must stay within that of it.
"""
import numpy as np
import pytest
import trimesh
from trimesh.triangles import closest_point

from msm.fitting import metrics as M
from msm.fitting.solid import Solid

SHAPES = {
    "icosphere": lambda: trimesh.creation.icosphere(subdivisions=3, radius=0.03),
    "box": lambda: trimesh.creation.box(extents=(0.08, 0.03, 0.02)),
    "capsule": lambda: trimesh.creation.capsule(height=0.06, radius=0.015, count=(24, 24)),
    "torus": lambda: trimesh.creation.torus(major_radius=0.03, minor_radius=0.01,
                                            major_sections=32, minor_sections=16),
}


def brute_distance(mesh, pts):
    tri = mesh.triangles
    out = np.empty(len(pts))
    for k, p in enumerate(pts):
        q = closest_point(tri, np.repeat(p[None], len(tri), axis=0))
        out[k] = np.linalg.norm(q - p, axis=1).min()
    return out


def probe_points(mesh, rng, n=300):
    """On the surface, just off it (both sides), and far out."""
    on, face = trimesh.sample.sample_surface(mesh, n, seed=1)
    nrm = mesh.face_normals[face]
    size = float(np.max(mesh.extents))
    off = rng.uniform(-0.05, 0.3, size=(n, 1)) * size
    far = mesh.centroid + rng.normal(size=(n // 3, 3)) * size
    return np.vstack([on, on + nrm * off, far, mesh.vertices[:10]])


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_distance_is_the_closest_point_over_all_triangles(name):
    mesh = SHAPES[name]()
    assert mesh.is_watertight
    rng = np.random.default_rng(0)
    pts = probe_points(mesh, rng)
    got = Solid(mesh).distance(pts)
    want = brute_distance(mesh, pts)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 + 1e-9 * float(np.max(mesh.extents)))
    # and never farther than trimesh.proximity's answer (a candidate search that can miss the nearest)
    _, prox, _ = trimesh.proximity.closest_point(mesh, pts)
    assert np.all(got <= prox + 1e-12)


def test_report_distances_match_trimesh_proximity():
    """The report's mean and Hausdorff distances of a few unions, against the same computed with
    trimesh.proximity (the method used before) for the union-to-mesh half."""
    mesh = SHAPES["capsule"]()
    edge = float(np.median(mesh.edges_unique_length))
    fast = Solid(mesh)
    old = Solid(mesh)
    old.distance = lambda p: trimesh.proximity.closest_point(mesh, p)[1]
    cases = [(np.array([[0.0, 0.0, 0.0]]), np.array([0.03])),
             (np.array([[0.0, 0.0, -0.025], [0.0, 0.0, 0.025]]), np.array([0.016, 0.016])),
             (np.c_[np.zeros(5), np.zeros(5), np.linspace(-0.03, 0.03, 5)], np.full(5, 0.014))]
    for c, r in cases:
        mean, haus = M.surface_distances(fast, c, r, count=2000)
        mean_old, haus_old = M.surface_distances(old, c, r, count=2000)
        assert mean <= mean_old + 1e-12 and haus <= haus_old + 1e-12
        assert mean == pytest.approx(mean_old, abs=0.02 * edge)
        assert haus == pytest.approx(haus_old, abs=0.05 * edge)


def _samples_every_ball(c, r, count):
    """union_surface_samples as first written: every sphere's points against every ball."""
    area = r ** 2
    ks = np.maximum((count * area / area.sum()).astype(int), 12)
    pts = []
    for ci, ri, k in zip(c, r, ks):
        p = ci + ri * M._fibonacci(int(k))
        d = np.linalg.norm(p[:, None, :] - c[None], axis=2) - r[None]
        pts.append(p[(d >= -1e-9 * ri).all(axis=1)])
    return np.concatenate(pts)


def test_union_surface_samples_are_those_of_testing_every_ball():
    rng = np.random.default_rng(3)
    for n in (1, 2, 7, 40):
        c = rng.normal(size=(n, 3)) * 0.02
        r = rng.uniform(0.004, 0.02, n)
        assert np.array_equal(M.union_surface_samples(c, r, count=6000), _samples_every_ball(c, r, 6000))
    # touching balls, a ball inside another, a repeated ball, a ball of radius zero
    c = np.array([[0.0, 0, 0], [0.02, 0, 0], [0.001, 0, 0], [0.02, 0, 0], [0.05, 0, 0]])
    r = np.array([0.01, 0.01, 0.003, 0.01, 0.0])
    assert np.array_equal(M.union_surface_samples(c, r, count=3000), _samples_every_ball(c, r, 3000))
    p = rng.normal(size=(500, 3)) * 0.02
    assert np.array_equal(M._ball_distances(p, c, r), np.linalg.norm(p[:, None] - c[None], axis=2) - r[None])


@pytest.mark.parametrize("name", ["capsule", "torus"])
def test_distance_and_depth_are_those_of_the_mesh_surface_grid_and_trimesh_points(name):
    """Solid.distance with its own cell grid gives the distances of MeshSurface's grid (the cells
    decide only which triangles are visited), bit for bit; Solid.depth those of trimesh's points."""
    from scipy.spatial import cKDTree

    from msm.dem.meshsurface import MeshSurface
    from msm.fitting import _kernels as K

    mesh = SHAPES[name]()
    pts = probe_points(mesh, np.random.default_rng(0))
    solid = Solid(mesh)
    edge = float(np.median(mesh.edges_unique_length))
    surf = MeshSurface(mesh.vertices, mesh.faces, cell_size=max(edge, solid.extent / 40.0))
    bound = cKDTree(surf.vertices[np.unique(surf.faces)]).query(pts)[0]
    want = K.mesh_distances(pts, bound, surf.vertices, surf.faces, surf.face_normals, surf.grid_lo,
                            float(surf.grid_pitch), surf.grid_n, surf.cell_start, surf.cell_tris)
    assert np.array_equal(solid.distance(pts), want)
    ref = np.vstack([mesh.vertices, mesh.triangles_center, mesh.vertices[mesh.edges_unique].mean(axis=1)])
    deep = mesh.centroid + 0.3 * (pts - mesh.centroid)
    assert np.array_equal(solid.depth(deep), cKDTree(ref).query(deep)[0])
