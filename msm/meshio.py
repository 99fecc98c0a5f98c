"""Loading and repairing triangle meshes for fitting.

:func:`load_mesh` reads STL, OBJ, PLY or GLB (through trimesh), converts to
metres (units given, or inferred from the size with a warning: a 70-unit
apple is millimetres) and repairs it with :func:`prepare_mesh`: duplicate
vertices merged, degenerate and duplicate faces dropped, zero-volume flaps
(pairs of back-to-back faces left by merged duplicate vertices, as in the
YCB pear) removed, small holes filled, winding made consistent and
outward.  A mesh that still is not closed raises ``ValueError`` naming the
problem and a fix.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

__all__ = ["UNITS", "load_mesh", "prepare_mesh", "infer_units"]

UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}


def infer_units(extent: float):
    """Guess the length unit of a fruit-sized mesh from its largest extent.

    Returns (unit, message or None).  Fruit are 5 mm to 1 m across: an
    extent up to 1 is taken as metres, 1 to 2000 as millimetres (a 70-unit
    apple is 70 mm, not 70 m); anything else is kept as metres with a
    warning.
    """
    if 0.002 <= extent <= 1.0:
        return "m", None
    if 1.0 < extent <= 2000.0:
        return "mm", (f"mesh units not given: largest extent {extent:.4g} units, taken as millimetres "
                      f"({extent:.4g} m would not be a fruit); pass units='m' (CLI --units m) to override")
    return "m", (f"mesh units not given and largest extent {extent:.4g} is not fruit-sized in m or mm; "
                 "kept as metres; pass units= to say what they are")


def _flap_faces(faces):
    """Indices of faces whose vertex set appears more than once (back-to-back flaps)."""
    key = np.sort(faces, axis=1)
    _, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    return np.flatnonzero(counts[inv.reshape(-1)] > 1)


def prepare_mesh(mesh, *, what="mesh"):
    """A watertight, outward-wound copy of ``mesh``, or ``ValueError``.

    Parameters
    ----------
    mesh : trimesh.Trimesh
    what : str, the name used in messages (a file name)
    """
    import trimesh

    if mesh is None or not hasattr(mesh, "faces") or len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise ValueError(f"{what}: the mesh is empty (no triangles); export the solid again with its faces")
    if not np.all(np.isfinite(mesh.vertices)):
        raise ValueError(f"{what}: the mesh has NaN or infinite vertex coordinates")
    m = trimesh.Trimesh(np.asarray(mesh.vertices, float), np.asarray(mesh.faces), process=False)
    fixes = []
    if m.is_watertight and m.is_winding_consistent:
        if m.volume < 0:
            m.invert()
        ext = float(np.max(m.extents))
        if not (m.volume > 1e-9 * ext ** 3):
            raise ValueError(f"{what}: the mesh encloses zero volume (a flat or self-cancelling surface); "
                             "fitting needs a solid")
        return m
    nv = len(m.vertices)
    m.merge_vertices()
    if len(m.vertices) < nv:
        fixes.append(f"merged {nv - len(m.vertices)} duplicate vertices")
    keep = m.nondegenerate_faces()
    if not keep.all():
        fixes.append(f"dropped {int((~keep).sum())} degenerate faces")
        m.update_faces(keep)
    flaps = _flap_faces(m.faces)
    if len(flaps):
        mask = np.ones(len(m.faces), bool)
        mask[flaps] = False
        m.update_faces(mask)
        fixes.append(f"removed {len(flaps)} duplicate or back-to-back (zero-volume) faces")
    m.remove_unreferenced_vertices()
    if len(m.faces) == 0:
        raise ValueError(f"{what}: nothing is left of the mesh after removing degenerate faces "
                         "(it has zero volume)")
    if not m.is_watertight:
        trimesh.repair.fill_holes(m)
        if m.is_watertight:
            fixes.append("filled small holes")
    if not m.is_watertight:
        parts = [p for p in m.split(only_watertight=True) if abs(p.volume) > 0]
        if parts:
            dropped = len(m.faces) - sum(len(p.faces) for p in parts)
            m = trimesh.util.concatenate(parts) if len(parts) > 1 else parts[0]
            fixes.append(f"dropped {dropped} faces of open fragments")
    if not m.is_watertight:
        edges = m.edges_sorted
        _, counts = np.unique(edges, axis=0, return_counts=True)
        open_edges = int((counts == 1).sum())
        raise ValueError(f"{what}: the mesh is not closed ({open_edges} open edges after repair) and cannot "
                         "be made watertight; close it first (e.g. trimesh.repair.fill_holes, MeshLab "
                         "'Close holes' or Poisson reconstruction) or give a grid solid")
    trimesh.repair.fix_winding(m)
    if m.volume < 0:
        m.invert()
    ext = float(np.max(m.extents))
    if not (m.volume > 1e-9 * ext ** 3):
        raise ValueError(f"{what}: the mesh encloses zero volume (a flat or self-cancelling surface); "
                         "fitting needs a solid")
    if fixes:
        m.metadata["repairs"] = fixes
    return m


def load_mesh(path_or_mesh, *, units=None):
    """Load (or take) a mesh, convert it to metres and repair it.

    Parameters
    ----------
    path_or_mesh : str, Path or trimesh.Trimesh
    units : "m", "cm", "mm", "in" or None (infer from the size, with a warning)

    Returns
    -------
    mesh : trimesh.Trimesh, metres, watertight
    info : dict with "units" (the unit read), "units_inferred" (bool),
        "warnings" (list of str), "repairs" (list of str), "source" (str)
    """
    import trimesh

    if isinstance(path_or_mesh, (str, Path)):
        path = Path(path_or_mesh)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no such mesh file")
        try:
            mesh = trimesh.load(str(path), force="mesh", process=False)
        except Exception as exc:  # trimesh raises many types for unreadable files
            raise ValueError(f"{path}: cannot read it as a mesh (STL, OBJ, PLY, GLB): {exc}") from None
        source = str(path)
    else:
        mesh = path_or_mesh
        source = "mesh"
    what = Path(source).name if source != "mesh" else "mesh"
    if mesh is None or not hasattr(mesh, "faces") or len(mesh.faces) == 0:
        raise ValueError(f"{what}: the mesh is empty (no triangles)")
    info = {"source": source, "warnings": [], "repairs": []}
    if units is None:
        ext = float(np.max(np.ptp(np.asarray(mesh.vertices, float), axis=0)))
        units, msg = infer_units(ext)
        info["units_inferred"] = True
        if msg:
            warnings.warn(msg, stacklevel=3)
            info["warnings"].append(msg)
    else:
        if units not in UNITS:
            raise ValueError(f"unknown units {units!r}; choose one of {', '.join(UNITS)}")
        info["units_inferred"] = False
    info["units"] = units
    m = prepare_mesh(mesh, what=what)
    if UNITS[units] != 1.0:
        m.apply_scale(UNITS[units])
    info["repairs"] = list(m.metadata.get("repairs", []))
    return m, info
