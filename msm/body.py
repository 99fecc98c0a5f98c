"""The rigid multi-sphere body: ``msm.MultiSphere``.

A body is a template (DEM-Engine's word): sub-sphere centres in the body
frame and radii, with mass, centre of mass and inertia.  It is stored in its
principal frame with the centre of mass at the origin, so the inertia tensor
is diagonal and Euler's equations in the body frame take their simple form.
The rotation and offset from the frame the spheres were given in are kept
(``frame_rotation``, ``frame_offset``) so results can be mapped back:
``x_input = frame_rotation @ x_body + frame_offset``.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .massprops import MassProperties, union_mass_properties

__all__ = ["MultiSphere"]

FORMAT = "msm.multisphere"
VERSION = 1


def _check_spheres(centers, radii):
    try:
        c = np.array(centers, dtype=float)
        r = np.array(radii, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"sphere centres and radii must be numbers: {exc}") from None
    if r.ndim == 0:
        r = r.reshape(1)
    if c.ndim == 1 and c.size == 3:
        c = c.reshape(1, 3)
    if r.size == 0 or c.size == 0:
        raise ValueError("a MultiSphere needs at least one sphere (got none)")
    if c.ndim != 2 or c.shape[1] != 3:
        raise ValueError(f"centers must have shape (n, 3), got {c.shape}")
    if r.ndim != 1:
        raise ValueError(f"radii must have shape (n,), got {r.shape}")
    if c.shape[0] != r.shape[0]:
        raise ValueError(f"mismatched lengths: {c.shape[0]} centres but {r.shape[0]} radii")
    if not np.all(np.isfinite(c)):
        raise ValueError("centers contain NaN or infinity")
    if not np.all(np.isfinite(r)):
        raise ValueError("radii contain NaN or infinity")
    bad = np.flatnonzero(r <= 0)
    if bad.size:
        raise ValueError(f"radii must be positive: radius {r[bad[0]]!r} at index {bad[0]}"
                         f" ({bad.size} non-positive in all)")
    return c, r


class MultiSphere:
    """A rigid cluster of overlapping spheres.

    Parameters
    ----------
    centers : (n, 3) float, m
        Sub-sphere centres in any frame; they are moved to the principal frame.
    radii : (n,) float, m
    density : float, kg/m^3, optional
        Uniform density of the union of the spheres (overlaps counted once).
    mass : float, kg, optional
        Total mass; with ``density`` absent the union is scaled to this mass.
    mass_properties : MassProperties, optional
        Mass, centre of mass and inertia from the source shape (e.g. the mesh
        the spheres were fitted to), in the same frame as ``centers``.  When
        given, the union of spheres is not integrated.
    name : str

    Notes
    -----
    Without ``mass_properties`` the union is integrated numerically
    (:func:`msm.massprops.union_mass_properties`, error below 1e-4 relative).
    """

    def __init__(self, centers, radii, *, density=None, mass=None, mass_properties=None,
                 name: str = "body", _stored=None):
        c, r = _check_spheres(centers, radii)
        self.name = str(name)
        if _stored is not None:  # exact reload, already in the principal frame
            self.centers = c
            self.radii = r
            self.mass = float(_stored["mass"])
            self.inertia_principal = np.asarray(_stored["inertia_principal"], float)
            self.volume = _stored.get("volume")
            self.density = _stored.get("density")
            self.frame_rotation = np.asarray(_stored["frame_rotation"], float)
            self.frame_offset = np.asarray(_stored["frame_offset"], float)
            self.mass_source = _stored.get("mass_source", "stored")
            self.metadata = dict(_stored.get("metadata", {}))
            return
        for label, val in (("density", density), ("mass", mass)):
            if val is not None and not (np.isfinite(val) and val > 0):
                raise ValueError(f"{label} must be positive and finite, got {val!r}")
        if mass_properties is not None:
            mp = mass_properties
            if mass is not None:
                scale = mass / mp.mass
                mp = MassProperties(mass, mp.com, mp.inertia * scale,
                                    mp.volume)
            self.mass_source = "given"
            volume = mp.volume
        else:
            if density is None and mass is None:
                raise ValueError("give a density (kg/m^3), a mass (kg) or mass_properties")
            rho = density if density is not None else 1.0
            mp = union_mass_properties(c, r, rho)
            if density is None:
                scale = mass / mp.mass
                mp = MassProperties(mass, mp.com, mp.inertia * scale, mp.volume)
            self.mass_source = "union of spheres"
            volume = mp.volume
        moments, axes = mp.principal()
        self.mass = mp.mass
        self.volume = volume
        self.density = (self.mass / volume) if volume else density
        self.inertia_principal = moments
        self.frame_rotation = axes
        self.frame_offset = mp.com.copy()
        self.centers = (c - mp.com) @ axes
        self.radii = r
        self.metadata = {}

    # ------------------------------------------------------------------ sizes
    @property
    def n(self) -> int:
        return int(self.radii.shape[0])

    @property
    def inertia(self) -> np.ndarray:
        """Inertia tensor (3, 3), kg m^2, body (principal) frame."""
        return np.diag(self.inertia_principal)

    @property
    def bounding_radius(self) -> float:
        """Radius (m) of the smallest origin-centred sphere holding every sub-sphere."""
        return float(np.max(np.linalg.norm(self.centers, axis=1) + self.radii))

    def lowest_point(self, rotation_matrix=None, direction=(0.0, 0.0, -1.0)) -> float:
        """Support distance of the body along ``direction`` (world), for a pose."""
        d = np.asarray(direction, float)
        R = np.eye(3) if rotation_matrix is None else np.asarray(rotation_matrix, float)
        return float(np.max((self.centers @ R.T) @ d + self.radii))

    @classmethod
    def sphere(cls, radius: float, *, mass=None, density=None, name="sphere") -> "MultiSphere":
        """A single sphere with its exact mass properties."""
        if not (np.isfinite(radius) and radius > 0):
            raise ValueError(f"radius must be positive, got {radius!r}")
        vol = 4.0 / 3.0 * math.pi * radius ** 3
        if mass is None:
            if density is None:
                raise ValueError("give a mass (kg) or a density (kg/m^3)")
            mass = density * vol
        inertia = np.eye(3) * 0.4 * mass * radius ** 2
        return cls([[0.0, 0.0, 0.0]], [radius],
                   mass_properties=MassProperties(mass, np.zeros(3), inertia, vol), name=name)

    # --------------------------------------------------------------- saving
    def to_dict(self) -> dict:
        return {
            "format": FORMAT,
            "version": VERSION,
            "name": self.name,
            "units": {"length": "m", "mass": "kg", "inertia": "kg m^2", "density": "kg/m^3",
                      "volume": "m^3"},
            "frame": "principal axes, centre of mass at the origin",
            "centers": self.centers.tolist(),
            "radii": self.radii.tolist(),
            "mass": self.mass,
            "inertia_principal": self.inertia_principal.tolist(),
            "volume": self.volume,
            "density": self.density,
            "mass_source": self.mass_source,
            "frame_rotation": self.frame_rotation.tolist(),
            "frame_offset": self.frame_offset.tolist(),
            "metadata": self.metadata,
        }

    @classmethod
    def from_dict(cls, data: dict) -> "MultiSphere":
        if data.get("format") != FORMAT:
            raise ValueError(f"not an msm multi-sphere file (format {data.get('format')!r}); "
                             "export one with MultiSphere.save or `msm fit`")
        units = data.get("units", {})
        if units.get("length", "m") != "m":
            raise ValueError(f"length unit {units.get('length')!r}: msm files store metres")
        return cls(data["centers"], data["radii"], name=data.get("name", "body"), _stored=data)

    def save(self, path) -> Path:
        """Write JSON (metres, kilograms); written to a temporary file, then moved."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=1))
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path) -> "MultiSphere":
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no such model file; make one with `msm fit MESH -o {path.name}`")
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: not valid JSON ({exc})") from None
        return cls.from_dict(data)

    def __eq__(self, other):
        if not isinstance(other, MultiSphere):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    def __repr__(self):
        return (f"MultiSphere(name={self.name!r}, n={self.n}, mass={self.mass:.6g} kg, "
                f"inertia_principal={np.array2string(self.inertia_principal, precision=4)})")
