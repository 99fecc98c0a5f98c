"""Sphere against triangle-mesh contact: analytic depths, no double counting."""
import numpy as np
import pytest
import trimesh

from msm.dem.meshsurface import (EDGE, FACE, VERTEX, MeshSurface, closest_point_triangle,
                                 surface_distance)


def _flat_grid(n=10, size=0.1, jitter=0.0, seed=0):
    """A flat square of n x n cells, 2 triangles each (z = 0), optionally jittered in-plane."""
    xs = np.linspace(0.0, size, n + 1)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    v = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)
    if jitter:
        rng = np.random.default_rng(seed)
        inner = (X.ravel() > 0) & (X.ravel() < size) & (Y.ravel() > 0) & (Y.ravel() < size)
        v[inner, :2] += rng.uniform(-jitter, jitter, (inner.sum(), 2)) * size / n
    f = []
    for i in range(n):
        for j in range(n):
            a = i * (n + 1) + j
            b = a + n + 1
            f += [[a, b, b + 1], [a, b + 1, a + 1]]
    return v, np.array(f)


def test_closest_point_matches_trimesh():
    rng = np.random.default_rng(0)
    tri = rng.normal(size=(300, 3, 3))
    pts = rng.normal(size=(300, 3)) * 2
    ref = trimesh.triangles.closest_point(tri, pts)
    for t, p, q_ref in zip(tri, pts, ref):
        q, region = closest_point_triangle(p, t[0].copy(), t[1].copy(), t[2].copy())
        np.testing.assert_allclose(q, q_ref, atol=1e-12)
        if 1 <= region <= 3:
            np.testing.assert_allclose(q, t[region - 1], atol=1e-12)
        elif region >= 4:  # on the edge k: collinear with its end points
            a, b = t[region - 4], t[(region - 3) % 3]
            assert np.linalg.norm(np.cross(q - a, b - a)) < 1e-10
        else:  # interior: p - q along the face normal
            n = np.cross(t[1] - t[0], t[2] - t[0])
            assert np.linalg.norm(np.cross(p - q, n)) < 1e-9 * np.linalg.norm(n)


@pytest.mark.parametrize("where,kind", [((0.055, 0.052), FACE), ((0.05, 0.055), EDGE),
                                        ((0.053, 0.053), EDGE), ((0.05, 0.05), VERTEX)])
def test_flat_mesh_one_contact_at_face_edge_vertex(where, kind):
    surf = MeshSurface(*_flat_grid())
    r, h = 0.03, 0.021  # the sphere covers many triangles
    out = surf.contacts([[where[0], where[1], h]], [r])
    assert len(out["depth"]) == 1
    assert out["kind"][0] == kind
    assert out["depth"][0] == pytest.approx(r - h, abs=1e-15)
    np.testing.assert_allclose(out["normal"][0], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(out["point"][0], [where[0], where[1], 0], atol=1e-12)


def test_flat_tilted_mesh_agrees_with_infinite_plane():
    v, f = _flat_grid(n=12, jitter=0.3, seed=1)
    rot = trimesh.transformations.random_rotation_matrix(np.random.default_rng(2).random(3))[:3, :3]
    origin = np.array([0.3, -0.2, 0.1])
    surf = MeshSurface(v @ rot.T + origin, f)
    normal = rot @ [0, 0, 1.0]
    rng = np.random.default_rng(3)
    n = 400
    uv = rng.uniform(0.03, 0.07, (n, 2))
    height = rng.uniform(-0.02, 0.02, n)  # both sides: the surface is two-sided
    r = rng.uniform(0.005, 0.025, n)
    local = np.column_stack([uv, height])
    # add exact edge and vertex positions of the (un-jittered) boundary-free grid
    centers = local @ rot.T + origin
    out = surf.contacts(centers, r)
    touching = np.abs(height) < r
    counts = np.diff(out["counts"])
    np.testing.assert_array_equal(counts, touching.astype(int))  # exactly one, or none
    s = out["sphere"]
    np.testing.assert_allclose(out["depth"], r[s] - np.abs(height[s]), atol=1e-13)
    np.testing.assert_allclose(out["normal"], np.sign(height[s])[:, None] * normal, atol=1e-9)
    # plane formula for the contact point: centre minus signed distance times normal
    np.testing.assert_allclose(out["point"], centers[s] - height[s, None] * normal, atol=1e-13)


def test_flat_mesh_exactly_on_every_vertex_and_edge_midpoint():
    v, f = _flat_grid(n=6)
    surf = MeshSurface(v, f)
    inner = v[(v[:, 0] > 0) & (v[:, 0] < 0.1) & (v[:, 1] > 0) & (v[:, 1] < 0.1)]
    mids = 0.5 * (v[surf.edges[:, 0]] + v[surf.edges[:, 1]])
    pts = np.vstack([inner, mids[(surf.edge_nfaces == 2)]])
    centers = pts + [0, 0, 0.01]
    out = surf.contacts(centers, np.full(len(pts), 0.015))
    np.testing.assert_array_equal(np.diff(out["counts"]), 1)
    np.testing.assert_allclose(out["depth"], 0.005, atol=1e-15)
    assert set(out["kind"]) <= {EDGE, VERTEX}


def _subdivided_box(size=0.1, iterations=2):
    m = trimesh.creation.box((size, size, size))
    for _ in range(iterations):
        m = m.subdivide()
    return MeshSurface.from_trimesh(m)


def test_convex_edge_and_corner_of_box():
    surf = _subdivided_box()
    r, d = 0.02, 0.012
    c_edge = np.array([0.05, 0.01, 0.05])  # not on a mesh vertex of the edge
    c_edge = c_edge + d * np.array([1, 0, 1]) / np.sqrt(2)
    out = surf.contacts([c_edge], [r])
    assert list(out["kind"]) == [EDGE]
    assert out["depth"][0] == pytest.approx(r - d, rel=1e-12)
    np.testing.assert_allclose(out["normal"][0], np.array([1, 0, 1]) / np.sqrt(2), atol=1e-12)
    c_corner = np.full(3, 0.05) + d * np.ones(3) / np.sqrt(3)
    out = surf.contacts([c_corner], [r])
    assert list(out["kind"]) == [VERTEX]
    assert out["depth"][0] == pytest.approx(r - d, rel=1e-12)
    np.testing.assert_allclose(out["point"][0], np.full(3, 0.05), atol=1e-15)


def test_random_spheres_outside_convex_box_one_contact_trimesh_depth():
    surf = _subdivided_box(iterations=1)
    rng = np.random.default_rng(4)
    n = 300
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    centers = d * rng.uniform(0.05, 0.1, (n, 1))  # many near edges and corners
    centers = centers[np.all(np.abs(centers) > 1e-3, axis=1) & np.any(np.abs(centers) > 0.05, 1)]
    r = rng.uniform(0.005, 0.03, len(centers))
    dist, closest = surface_distance(surf, centers)
    out = surf.contacts(centers, r)
    np.testing.assert_array_equal(np.diff(out["counts"]), (dist < r).astype(int))
    s = out["sphere"]
    assert len(s) > 50
    np.testing.assert_allclose(out["depth"], r[s] - dist[s], atol=1e-12)
    np.testing.assert_allclose(out["point"], closest[s], atol=1e-12)
    assert {FACE, EDGE} <= set(out["kind"])


def test_concave_corner_inside_box_gives_one_contact_per_face():
    surf = _subdivided_box()
    r = 0.02
    # inside, near the floor-wall edge: two faces, two contacts, no edge contact
    out = surf.contacts([[0.05 - 0.01, 0.003, -0.05 + 0.015]], [r])
    assert list(out["kind"]) == [FACE, FACE]
    np.testing.assert_allclose(sorted(out["depth"]), [r - 0.015, r - 0.01], atol=1e-15)
    normals = {tuple(np.round(nv, 12)) for nv in out["normal"]}
    assert normals == {(-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)}
    # inside a corner: three faces (each contact may lie on a flat interior edge of
    # the subdivided face: then it is that edge, reported once)
    out = surf.contacts([[0.04, 0.04, -0.04]], [r])
    assert len(out["depth"]) == 3
    np.testing.assert_allclose(out["depth"], r - 0.01, atol=1e-15)
    normals = {tuple(np.round(nv, 12)) for nv in out["normal"]}
    assert normals == {(-1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, 1.0)}


def test_broad_phase_grid_does_not_change_results_and_overflow_grows():
    v, f = _flat_grid(n=8, jitter=0.3, seed=5)
    fine = MeshSurface(v, f, cell_size=0.004)
    coarse = MeshSurface(v, f, cell_size=1.0)  # one cell holds everything
    assert np.prod(fine.grid_n) > 100 and np.prod(coarse.grid_n) == 1
    rng = np.random.default_rng(6)
    c = np.column_stack([rng.uniform(-0.02, 0.12, (200, 2)), rng.uniform(-0.03, 0.03, 200)])
    r = rng.uniform(0.002, 0.03, 200)
    a = fine.contacts(c, r, capacity=1)  # overflow path: grows and retries
    b = coarse.contacts(c, r)
    for k in ("sphere", "kind", "index", "depth", "normal", "point", "counts"):
        np.testing.assert_array_equal(a[k], b[k])
    assert len(a["depth"]) > 50
    far = fine.contacts([[5.0, 5.0, 5.0]], [0.1])
    assert len(far["depth"]) == 0


def test_load_from_file_and_errors(tmp_path):
    m = trimesh.creation.box((0.2, 0.3, 0.1))
    path = tmp_path / "crate.stl"
    m.export(path)  # STL stores a triangle soup: loading must weld the vertices
    surf = MeshSurface.load(path, material="wood")
    assert surf.n_faces == 12 and len(surf.vertices) == 8
    np.testing.assert_array_equal(surf.edge_nfaces, 2)  # closed: every edge has two faces
    np.testing.assert_allclose(surf.bounds, m.bounds)
    mm = MeshSurface.from_trimesh(m, units="mm")
    np.testing.assert_allclose(mm.bounds, m.bounds * 1e-3)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        MeshSurface.load(tmp_path / "missing.ply")
    with pytest.raises(ValueError, match="faces index"):
        MeshSurface(np.zeros((3, 3)), [[0, 1, 5]])
    with pytest.raises(ValueError, match="degenerate"):
        MeshSurface(np.zeros((3, 3)), [[0, 1, 2]])


def test_verlet_candidates_give_the_same_contacts_until_a_sphere_moves_skin():
    from msm.dem.neighbors import needs_rebuild_kernel

    surf = _subdivided_box(iterations=2)
    rng = np.random.default_rng(7)
    n = 400
    c = rng.uniform(-0.08, 0.08, (n, 3))
    r = rng.uniform(0.004, 0.02, n)
    skin = 0.004
    cc, ct = surf.candidates(c, r, skin, capacity=3)  # overflow path too
    # independent check of the list: exactly the triangles within r + skin (trimesh distances)
    tri = surf.vertices[surf.faces]
    for s in rng.choice(n, 25, replace=False):
        q = trimesh.triangles.closest_point(tri, np.repeat(c[s][None], len(tri), 0))
        near = np.flatnonzero(np.linalg.norm(q - c[s], axis=1) < r[s] + skin)
        np.testing.assert_array_equal(ct[cc[s]:cc[s + 1]], near)
    step = rng.normal(size=c.shape)
    step *= 0.45 * skin / np.linalg.norm(step, axis=1, keepdims=True)
    moved = c + step
    assert not needs_rebuild_kernel(moved, c, skin)
    a = surf.contacts(moved, r, candidates=(cc, ct))
    b = surf.contacts(moved, r)
    assert len(b["depth"]) > 30
    for k in ("sphere", "kind", "index", "depth", "normal", "point", "counts"):
        np.testing.assert_array_equal(a[k], b[k])


def test_grid_csr_lists_every_triangle_of_every_cell_in_order():
    """The broad-phase grid against the plain loop over each triangle's cell box (count, then fill)."""
    from msm.dem.meshsurface import _grid_csr

    rng = np.random.default_rng(5)
    n = np.array([7, 5, 4], np.int64)
    lo = np.stack([rng.integers(0, k, 300) for k in n], axis=1)
    hi = np.minimum(lo + rng.integers(0, 3, (300, 3)), n - 1)
    cells = [[] for _ in range(int(np.prod(n)))]
    for t in range(len(lo)):
        for iz in range(lo[t, 2], hi[t, 2] + 1):
            for iy in range(lo[t, 1], hi[t, 1] + 1):
                for ix in range(lo[t, 0], hi[t, 0] + 1):
                    cells[ix + n[0] * (iy + n[1] * iz)].append(t)
    start, tris = _grid_csr(lo, hi, n)
    assert start[0] == 0 and start[-1] == len(tris) == sum(map(len, cells))
    for c, want in enumerate(cells):
        assert tris[start[c]:start[c + 1]].tolist() == want


def test_edge_tables_are_the_sorted_unique_edges():
    """The edges from 1-D keys are np.unique's sorted rows, with its inverse (face_edges)."""
    m = trimesh.creation.icosphere(subdivisions=3)
    rng = np.random.default_rng(2)
    perm = rng.permutation(len(m.vertices))  # vertices numbered at random
    inv = np.argsort(perm)
    s = MeshSurface(m.vertices[perm], inv[m.faces])
    f = s.faces
    fe = np.sort(np.stack([f, f[:, [1, 2, 0]]], axis=2), axis=2).reshape(-1, 2)
    edges, inverse = np.unique(fe, axis=0, return_inverse=True)
    np.testing.assert_array_equal(s.edges, edges)
    np.testing.assert_array_equal(s.face_edges, inverse.reshape(-1, 3))
    assert (s.edge_nfaces == 2).all() and len(s.edges) == 3 * len(f) // 2  # closed: two faces an edge
