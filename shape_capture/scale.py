"""Scale: metres per pixel from a reference in view, a given pixel size or a known dimension.

References: an ArUco marker of known side (S. Garrido-Jurado et al., "Automatic
generation and detection of highly reliable fiducial markers under occlusion",
Pattern Recognition 47(6), 2014; OpenCV's ``cv2.aruco.ArucoDetector``), or a
disc/coin of known diameter.  The reference must lie in the plane of the
fruit's silhouette, facing the camera (orthographic or long-focus camera).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Scale", "Marker", "find_marker", "find_disc", "marker_pixel_size", "disc_pixel_size",
           "as_scale"]


@dataclass(frozen=True)
class Scale:
    """How to give a capture its size (all lengths in metres).

    Exactly one of the fields may be set; none: unit-less.

    Attributes
    ----------
    pixel_size : float, optional
        Metres per pixel, given.
    marker_side : float, optional
        Side of the black square of an ArUco marker in view, metres.
    disc_diameter : float, optional
        Diameter of a disc or coin in view, metres.
    known_diameter : float, optional
        The fruit's measured diameter, metres: the largest width of the solid
        perpendicular to its axis (the revolution axis, the turntable axis
        or the slicing axis of orthogonal views).
    dictionary : str
        ArUco dictionary name in ``cv2.aruco`` (default ``"DICT_4X4_50"``).
    marker_id : int, optional
        Use only this marker id.
    """

    pixel_size: float | None = None
    marker_side: float | None = None
    disc_diameter: float | None = None
    known_diameter: float | None = None
    dictionary: str = "DICT_4X4_50"
    marker_id: int | None = None

    def __post_init__(self):
        given = [k for k in ("pixel_size", "marker_side", "disc_diameter", "known_diameter")
                 if getattr(self, k) is not None]
        if len(given) > 1:
            raise ValueError(f"give one scale reference, got {', '.join(given)}")
        for k in given:
            v = getattr(self, k)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{k} must be a positive length in metres, got {v!r}")
            if v > 10:
                raise ValueError(f"{k}={v} m looks like millimetres; scale lengths are in metres")

    @property
    def method(self) -> str:
        for k, name in (("pixel_size", "pixel_size"), ("marker_side", "aruco_marker"),
                        ("disc_diameter", "disc"), ("known_diameter", "known_diameter")):
            if getattr(self, k) is not None:
                return name
        return "none"

    @property
    def in_image(self) -> bool:
        """True when the reference must be found in the frames."""
        return self.marker_side is not None or self.disc_diameter is not None


def as_scale(scale=None, marker=None) -> Scale:
    """Normalise the ``scale=`` / ``marker=`` arguments of the capture functions.

    ``scale`` may be a :class:`Scale`, a float (metres per pixel), a dict of
    Scale fields, or None; ``marker`` a marker side in metres.
    """
    if isinstance(scale, Scale):
        if marker is not None:
            raise ValueError("give either scale= or marker=, not both")
        return scale
    if scale is None:
        return Scale(marker_side=marker) if marker is not None else Scale()
    if marker is not None:
        raise ValueError("give either scale= or marker=, not both")
    if isinstance(scale, dict):
        return Scale(**scale)
    if isinstance(scale, (int, float)):
        return Scale(pixel_size=float(scale))
    raise ValueError(f"scale must be a Scale, a pixel size in metres, a dict or None, got {scale!r}")


@dataclass(frozen=True)
class Marker:
    """A detected ArUco marker: ``corners`` (4, 2) float (x, y) px, clockwise from top-left."""

    corners: np.ndarray
    id: int

    @property
    def side_px(self) -> float:
        """Mean length of the four sides, px."""
        c = self.corners
        return float(np.mean(np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)))

    def region(self, grow: float = 0.35) -> np.ndarray:
        """(4, 2) polygon around the marker grown by ``grow`` of its side (its white quiet zone)."""
        c = self.corners
        m = c.mean(axis=0)
        return m + (c - m) * (1.0 + 2.0 * grow)


def _gray(image):
    import cv2

    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image


def find_marker(image, *, dictionary: str = "DICT_4X4_50", marker_id: int | None = None,
                name: str = "image") -> Marker:
    """Detect one ArUco marker with sub-pixel corner refinement.

    Raises ``ValueError`` naming the frame when none (or not the asked id) is found.
    """
    import cv2

    aruco = cv2.aruco
    if not hasattr(aruco, dictionary):
        raise ValueError(f"unknown ArUco dictionary {dictionary!r}; e.g. DICT_4X4_50, DICT_6X6_250")
    params = aruco.DetectorParameters()
    params.cornerRefinementMethod = aruco.CORNER_REFINE_SUBPIX
    params.cornerRefinementWinSize = 5
    params.cornerRefinementMinAccuracy = 0.01
    params.cornerRefinementMaxIterations = 50
    det = aruco.ArucoDetector(aruco.getPredefinedDictionary(getattr(aruco, dictionary)), params)
    corners, ids, _ = det.detectMarkers(_gray(image))
    if ids is None or len(ids) == 0:
        raise ValueError(f"{name}: no ArUco marker ({dictionary}) found; put the whole marker, "
                         f"with its white margin, in view or give the pixel size instead")
    ids = ids.ravel()
    if marker_id is not None:
        sel = np.nonzero(ids == marker_id)[0]
        if sel.size == 0:
            raise ValueError(f"{name}: ArUco marker id {marker_id} not found (found {sorted(ids.tolist())})")
        k = int(sel[0])
    else:
        k = int(np.argmax([cv2.contourArea(c.reshape(-1, 2)) for c in corners]))
    c = np.asarray(corners[k], float).reshape(4, 2)
    try:
        c = refine_square_edges(_gray(image), c)
    except ValueError:
        pass  # keep OpenCV's sub-pixel corners
    return Marker(c, int(ids[k]))


def refine_square_edges(gray: np.ndarray, corners: np.ndarray, *, n_samples: int = 24) -> np.ndarray:
    """Refine the outer corners of a dark square on a light margin by fitting its four edges.

    Along each side, grey profiles across the edge (inside: the marker's
    black border, one cell wide; outside: its white margin) give the
    position where the intensity crosses half-way between the two levels;
    a least-squares line through those points per side, and the corners as
    the intersections of adjacent lines.  Removes the ~0.1 px inward bias of
    corner-window refinement (a 0.1-0.4 % error of the marker side).

    Parameters
    ----------
    gray : (h, w) uint8
    corners : (4, 2) float (x, y), in order around the square
    """
    from scipy.ndimage import map_coordinates

    c = np.asarray(corners, float)
    ctr = c.mean(axis=0)
    side = float(np.mean(np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)))
    reach = min(max(side / 6 * 0.7, 1.5), 6.0)
    offs = np.linspace(-reach, reach, int(np.ceil(reach * 8)) * 2 + 1)
    g = gray.astype(float)
    lines = []
    for i in range(4):
        p, q = c[i], c[(i + 1) % 4]
        e = (q - p) / np.linalg.norm(q - p)
        nrm = np.array([e[1], -e[0]])
        if np.dot(nrm, (p + q) / 2 - ctr) < 0:
            nrm = -nrm
        f = np.linspace(0.2, 0.8, n_samples)
        base = p[None, :] + f[:, None] * (q - p)[None, :]
        pts = base[:, None, :] + offs[None, :, None] * nrm[None, None, :]
        prof = map_coordinates(g, [pts[..., 1].ravel(), pts[..., 0].ravel()], order=1,
                               mode="nearest").reshape(pts.shape[:2])
        lo = prof[:, : len(offs) // 4].mean(axis=1)     # inside: dark
        hi = prof[:, -(len(offs) // 4):].mean(axis=1)   # outside: light
        mid = 0.5 * (lo + hi)
        good = (hi - lo) > 20
        # edge position by the area of the dark fraction (robust to noise):
        # integral of the dark fraction over [-reach - dof/2, reach + dof/2] = edge + reach + dof/2
        frac = np.clip((hi[:, None] - prof) / np.maximum(hi - lo, 1e-9)[:, None], 0.0, 1.0)
        dof = offs[1] - offs[0]
        o = frac.sum(axis=1) * dof - reach - dof / 2  # samples stand for cells of width dof
        edge_pts = [base[r] + o[r] * nrm for r in np.nonzero(good)[0]]
        if len(edge_pts) < n_samples // 2:
            raise ValueError("marker edges not resolved")
        E = np.array(edge_pts)
        m = E.mean(axis=0)
        _, _, vt = np.linalg.svd(E - m)
        lines.append((m, vt[0]))
    out = np.zeros((4, 2))
    for i in range(4):
        (m1, d1), (m2, d2) = lines[i - 1], lines[i]
        A = np.column_stack([d1, -d2])
        s1, _ = np.linalg.solve(A, m2 - m1)
        out[i] = m1 + s1 * d1
    if np.max(np.linalg.norm(out - c, axis=1)) > 2.0:
        raise ValueError("edge refinement moved a corner by more than 2 px")
    return out


def marker_pixel_size(image, side_m: float, **kw) -> tuple[float, Marker]:
    """Metres per pixel from an ArUco marker of side ``side_m`` (m) in view."""
    mk = find_marker(image, **kw)
    return side_m / mk.side_px, mk


def find_disc(image, *, name: str = "image", min_circularity: float = 0.85):
    """Find a disc (coin) in view: the most circular object other than the largest (the fruit).

    Returns ``(diameter_px, polygon)`` where the diameter is the
    area-equivalent diameter from the sub-pixel silhouette of the disc.
    """
    import cv2

    from .segment import _components, _distance, silhouette

    d, _ = _distance(image, None, color=image.ndim == 3)
    thr, _ = cv2.threshold(d, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    mask = (d > thr).view(np.uint8)
    lab, areas, ids, _ = _components(mask)
    best = None
    for a, i in zip(areas[1:], ids[1:]):
        if a < 30:
            break
        comp = (lab == i).view(np.uint8)
        cs, _ = cv2.findContours(comp, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        c = max(cs, key=cv2.contourArea)
        per = cv2.arcLength(c, True)
        circ = 4 * np.pi * cv2.contourArea(c) / per ** 2 if per > 0 else 0
        if circ >= min_circularity and (best is None or a > best[0]):
            best = (a, c)
    if best is None:
        raise ValueError(f"{name}: no disc/coin found besides the fruit (an object with circularity "
                         f">= {min_circularity}); give the pixel size or a marker instead")
    c = best[1].reshape(-1, 2).astype(float)
    # sub-pixel area from the silhouette of the disc alone
    x0, y0 = np.maximum(c.min(axis=0).astype(int) - 4, 0)
    x1, y1 = c.max(axis=0).astype(int) + 5
    crop = image[y0:y1, x0:x1]
    s = silhouette(crop, name=name, warn=False)
    dpx = 2.0 * np.sqrt(s.area_px / np.pi)
    ctr = c.mean(axis=0)
    poly = ctr + (c - ctr) * 1.3
    return float(dpx), poly


def disc_pixel_size(image, diameter_m: float, **kw) -> tuple[float, np.ndarray]:
    """Metres per pixel from a disc of diameter ``diameter_m`` (m) in view."""
    dpx, poly = find_disc(image, **kw)
    return diameter_m / dpx, poly
