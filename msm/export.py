"""Multi-sphere models to other DEM codes, and back.

Our own format is :meth:`msm.MultiSphere.save` (JSON, metres).  Others:

``liggghts``
    A sphere file for LIGGGHTS ``fix particletemplate/multisphere ... spheres
    file NAME``: one ``x y z r`` per line (metres, body frame), ``#``
    comments with the suggested fix line, mass and principal inertia.
``yade``
    YADE clump text, one ``x y z r`` per line (``ymport.text`` /
    ``O.bodies.appendClumped``), ``#`` comments with mass and inertia.
``demengine``
    DEM-Engine's clump template CSV, header ``x,y,z,r`` (what
    ``DEMSolver.LoadClumpType(mass, moi, "file.csv", material)`` reads),
    plus a sidecar ``<stem>.massprops.csv`` with ``mass,Ixx,Iyy,Izz``
    (kg, kg m^2, principal frame) since DEM-Engine takes those as arguments.

Every writer writes to a temporary name and moves it; every reader returns
``(centers (n, 3) m, radii (n,) m, info dict)``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["FORMATS", "export", "write_liggghts", "read_liggghts", "write_yade", "read_yade",
           "write_demengine", "read_demengine"]

FORMATS = ("liggghts", "yade", "demengine")
_EXT = {"liggghts": ".multisphere", "yade": ".txt", "demengine": ".csv"}


def _atomic_write(path: Path, text: str):
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


def _header(model, fmt):
    I = model.inertia_principal
    return [f"# msm multi-sphere model '{model.name}' ({fmt}), {model.n} spheres",
            "# units: metres; body frame = principal axes, centre of mass at the origin",
            f"# mass_kg {model.mass:.9g}",
            f"# inertia_principal_kg_m2 {I[0]:.9g} {I[1]:.9g} {I[2]:.9g}",
            f"# mass_source {model.mass_source}"]


def _rows(model):
    return [f"{c[0]:.9g} {c[1]:.9g} {c[2]:.9g} {r:.9g}" for c, r in zip(model.centers, model.radii)]


def write_liggghts(model, path) -> Path:
    """LIGGGHTS ``particletemplate/multisphere`` sphere file (x y z r per line)."""
    path = Path(path)
    rho = model.mass / model.volume if model.volume else 1000.0
    lines = _header(model, "LIGGGHTS particletemplate/multisphere")
    lines.append(f"# fix pts all particletemplate/multisphere 15485863 atom_type 1 density constant {rho:.6g} "
                 f"nspheres {model.n} ntry 1000000 spheres file {path.name} scale 1.0 type 1")
    _atomic_write(path, "\n".join(lines + _rows(model)) + "\n")
    return path


def write_yade(model, path) -> Path:
    """YADE clump text: ``x y z r`` per line."""
    path = Path(path)
    _atomic_write(path, "\n".join(_header(model, "YADE clump") + _rows(model)) + "\n")
    return path


def _massprops_path(path: Path) -> Path:
    return path.with_name(path.stem + ".massprops.csv")


def write_demengine(model, path) -> Path:
    """DEM-Engine clump CSV (``x,y,z,r``) and ``<stem>.massprops.csv`` (``mass,Ixx,Iyy,Izz``)."""
    path = Path(path)
    rows = ["x,y,z,r"] + [f"{c[0]:.9g},{c[1]:.9g},{c[2]:.9g},{r:.9g}" for c, r in zip(model.centers, model.radii)]
    I = model.inertia_principal
    _atomic_write(_massprops_path(path), f"mass,Ixx,Iyy,Izz\n{model.mass:.9g},{I[0]:.9g},{I[1]:.9g},{I[2]:.9g}\n")
    _atomic_write(path, "\n".join(rows) + "\n")
    return path


def _read_xyzr(path: Path, sep=None):
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such sphere file")
    info = {}
    rows = []
    for k, line in enumerate(path.read_text().splitlines(), 1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            parts = s[1:].split()
            if parts and parts[0] == "mass_kg":
                info["mass"] = float(parts[1])
            elif parts and parts[0] == "inertia_principal_kg_m2":
                info["inertia_principal"] = np.array([float(v) for v in parts[1:4]])
            continue
        vals = s.split(sep) if sep else s.split()
        try:
            nums = [float(v) for v in vals[:4]]
        except ValueError:
            if k == 1 or not rows:  # a header line
                continue
            raise ValueError(f"{path}:{k}: expected x y z r numbers, got {s!r}") from None
        if len(nums) < 4:
            raise ValueError(f"{path}:{k}: expected 4 numbers (x y z r), got {len(nums)}")
        rows.append(nums)
    if not rows:
        raise ValueError(f"{path}: no spheres in the file")
    a = np.array(rows)
    return a[:, :3], a[:, 3], info


def read_liggghts(path):
    return _read_xyzr(Path(path))


def read_yade(path):
    return _read_xyzr(Path(path))


def read_demengine(path):
    path = Path(path)
    c, r, info = _read_xyzr(path, sep=",")
    mp = _massprops_path(path)
    if mp.is_file():
        lines = [ln for ln in mp.read_text().splitlines() if ln.strip()]
        vals = [float(v) for v in lines[1].split(",")]
        info["mass"] = vals[0]
        info["inertia_principal"] = np.array(vals[1:4])
    return c, r, info


_WRITERS = {"liggghts": write_liggghts, "yade": write_yade, "demengine": write_demengine}
READERS = {"liggghts": read_liggghts, "yade": read_yade, "demengine": read_demengine}


def export(model, fmt: str, path=None) -> Path:
    """Write ``model`` in ``fmt`` ("liggghts", "yade", "demengine"); default name ``<model.name><ext>``."""
    if fmt not in _WRITERS:
        raise ValueError(f"unknown export format {fmt!r}; choose one of {', '.join(FORMATS)}")
    path = Path(path) if path is not None else Path(model.name + _EXT[fmt])
    return _WRITERS[fmt](model, path)
