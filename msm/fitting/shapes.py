"""Analytic reference solids for tests and benchmarks (meshes in metres).

The four shapes of the fitting issue: prolate and oblate spheroids, the
dimpled apple ``r(theta) = R (1 - 0.2 exp(-(theta/0.45)^2) - 0.2 exp(-((pi - theta)/0.45)^2))``
and the bent banana (a capsule of radius 10 mm swept on a 120 degree arc of
centre-line radius 60 mm); plus a sphere and a straight capsule.
"""
from __future__ import annotations

import numpy as np

__all__ = ["sphere", "spheroid", "dimpled_apple", "capsule", "bent_banana", "by_name"]


def _ico(subdivisions):
    import trimesh

    return trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)


def sphere(radius=0.035, subdivisions=5):
    m = _ico(subdivisions)
    m.vertices *= radius
    return m


def spheroid(a=0.045, b=0.030, c=0.030, subdivisions=5):
    """Ellipsoid with semi-axes ``a, b, c`` (m) along x, y, z."""
    m = _ico(subdivisions)
    m.vertices *= np.array([a, b, c])
    return m


def dimpled_apple(radius=0.035, depth=0.2, width=0.45, subdivisions=6):
    """The dimpled apple: star-shaped about its centre, dimples at both poles (z axis)."""
    m = _ico(subdivisions)
    v = m.vertices
    theta = np.arccos(np.clip(v[:, 2], -1, 1))
    r = radius * (1 - depth * np.exp(-(theta / width) ** 2) - depth * np.exp(-((np.pi - theta) / width) ** 2))
    m.vertices = v * r[:, None]
    return m


def capsule(radius=0.01, length=0.04):
    """A straight capsule along z: cylinder of ``length`` (m) between two hemispheres."""
    import trimesh

    return trimesh.creation.capsule(height=length, radius=radius, count=[48, 48])


def _arc_sdf(p, R, rt, half_angle):
    rho = np.hypot(p[..., 0], p[..., 1])
    phi = np.arctan2(p[..., 1], p[..., 0])
    d_arc = np.hypot(rho - R, p[..., 2])
    ends = []
    for s in (-1, 1):
        e = np.array([R * np.cos(s * half_angle), R * np.sin(s * half_angle), 0.0])
        ends.append(np.linalg.norm(p - e, axis=-1))
    d = np.where(np.abs(phi) <= half_angle, d_arc, np.minimum(*ends))
    return d - rt


def bent_banana(radius=0.010, centre_radius=0.060, angle_deg=120.0, pitch=0.0005):
    """Capsule of ``radius`` bent on an arc (marching cubes of the exact SDF at ``pitch``)."""
    from ..shape import Shape

    half = np.radians(angle_deg) / 2
    lo = np.array([centre_radius * np.cos(half) - radius, -centre_radius * np.sin(half) - radius, -radius])
    lo[0] = min(lo[0], centre_radius * np.cos(half) - radius) - 2 * pitch
    hi = np.array([centre_radius + radius, centre_radius * np.sin(half) + radius, radius]) + 2 * pitch
    lo = lo - 2.37 * pitch  # off round numbers: no SDF sample exactly on the surface
    axes = [np.arange(lo[k], hi[k] + pitch, pitch) for k in range(3)]
    P = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    sdf = _arc_sdf(P, centre_radius, radius, half)
    return Shape.from_grid(sdf, origin=lo, pitch=pitch, kind="sdf").to_mesh()


def by_name(name):
    """One of "sphere", "prolate", "oblate", "apple", "banana", "capsule".

    The spheroids and the apple are icospheres of 81,920 faces: their facets
    lie inside the analytic surface by a few micrometres, which costs a
    union of balls about 1e-4 of IoU (5e-4 at 20,480 faces), so IoU near 1
    measures the fit, not the mesh.
    """
    return {
        "sphere": lambda: sphere(),
        "prolate": lambda: spheroid(0.045, 0.030, 0.030, subdivisions=6),
        "oblate": lambda: spheroid(0.035, 0.035, 0.025, subdivisions=6),
        "apple": lambda: dimpled_apple(),
        "banana": lambda: bent_banana(),
        "capsule": lambda: capsule(),
    }[name]()
