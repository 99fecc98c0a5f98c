"""The shipped, measured accuracy map and its error envelopes (:mod:`msm.accuracy`)."""
from __future__ import annotations

import functools
import itertools
import math
import operator
from pathlib import Path

import numpy as np

from .impact import QUANTILE, S_GRID


def map_path() -> Path:
    return Path(__file__).parent.parent / "samples" / "accuracy" / "accuracy_map.csv"



# ----------------------------------------------------------------------------- the map
def _conv(v):
    """One CSV field as a Python value: None (empty), a bool, an int, a float, else the text."""
    if v == "":
        return None
    if v == "True" or v == "False":
        return v == "True"
    if v.isdigit() or (v[:1] == "-" and v[1:].isdigit()):  # no exception raised per float:
        try:                                               # the map's parse is on msm drop's start-up
            return int(v)
        except ValueError:
            pass
    try:
        return float(v)
    except ValueError:
        return v


def _conv_column(col):
    """:func:`_conv` of every field of a column (msm drop's start-up reads the map: 93 000
    fields): a column of numbers at C speed, any other through its distinct values."""
    try:
        out = list(map(float, col))  # raises on "", True / False or text
    except ValueError:
        memo = {v: _conv(v) for v in set(col)}
        return list(map(memo.__getitem__, col))
    # every field reads as a float (so has at most one leading "-"): _conv gives an int where
    # the field is digits after an optional "-"
    idx = list(itertools.compress(range(len(col)), map(str.isdigit, map(operator.methodcaller("lstrip", "-"), col))))
    if idx:
        try:
            ints = list(map(int, map(col.__getitem__, idx)))
        except ValueError:
            ints = [_conv(col[i]) for i in idx]
        if len(idx) == len(col):
            return ints
        for i, v in zip(idx, ints):
            out[i] = v
    return out


def read_rows(path):
    """The map's CSV back as rows of Python values (numbers, booleans, None for empty): a dict a
    row, the header's names as keys."""
    import csv

    with open(path, newline="") as fh:
        rows = csv.reader(fh)
        head = next(rows, [])
        body = list(rows)
    if any(len(r) != len(head) for r in body):  # ragged: field by field (zip's truncation)
        return [dict(zip(head, map(_conv, r))) for r in body]
    if not body:
        return []
    cols = [_conv_column(c) for c in zip(*body)]
    return [dict(zip(head, vals)) for vals in zip(*cols)]


#: bump when :func:`read_rows`' values change: a cache of another version is not read
_ROWS_VERSION = 1


def _cache_path(path):
    """Where the parsed rows of the map ``path`` are kept: Python's rule for bytecode (a
    ``__pycache__`` folder beside it, or under ``sys.pycache_prefix``)."""
    import os
    import sys

    path = os.path.abspath(path)
    folder, name = os.path.split(path)
    if sys.pycache_prefix:
        folder = os.path.join(sys.pycache_prefix, folder.lstrip(os.sep))
    else:
        folder = os.path.join(folder, "__pycache__")
    return os.path.join(folder, f"{name}.rows-{_ROWS_VERSION}.marshal")


def cached_rows(path):
    """:func:`read_rows` of ``path``, kept after the first parse as a ``marshal`` file keyed by a
    checksum of the CSV's bytes (a warm ``msm drop`` read the 4 000-row map in ~50 ms; the kept
    rows load in ~10 ms, the same values).  Written as Python writes bytecode (not with
    ``PYTHONDONTWRITEBYTECODE``; nothing when the folder is not writable)."""
    import marshal
    import os
    import sys
    import zlib

    with open(path, "rb") as fh:
        data = fh.read()
    key = (_ROWS_VERSION, len(data), zlib.crc32(data))
    cache = _cache_path(path)
    try:
        with open(cache, "rb") as fh:
            got = marshal.loads(fh.read())
        if type(got) is tuple and len(got) == 2 and got[0] == key:
            return got[1]
    except (OSError, EOFError, ValueError, TypeError):
        pass
    rows = read_rows(path)
    if not sys.dont_write_bytecode:
        tmp = f"{cache}.{os.getpid()}.tmp"
        try:
            os.makedirs(os.path.dirname(cache), exist_ok=True)
            with open(tmp, "wb") as fh:
                fh.write(marshal.dumps((key, rows)))
            os.replace(tmp, cache)
        except OSError:
            try:
                os.unlink(tmp)
            except OSError:
                pass
    return rows


@functools.lru_cache(maxsize=4)
def _read(path, mtime_ns):
    return AccuracyMap(cached_rows(path), str(path))


def read_map(path=None) -> "AccuracyMap":
    """The shipped (or given) accuracy map."""
    p = Path(path) if path is not None else map_path()
    if not p.is_file():
        raise FileNotFoundError(f"the accuracy map {p} is missing; build it with "
                                "python benchmarks/build_accuracy_map.py")
    return _read(str(p), p.stat().st_mtime_ns)


class AccuracyMap:
    """The measured rows and their envelopes (see the module docstring)."""

    def __init__(self, rows, path=""):
        self.rows = rows
        self.path = path
        self.dt_rows = [r for r in rows if r["kind"] == "dt" and not r["failed"]]
        self.shape_rows = [r for r in rows if r["kind"] == "shape" and not r["failed"]]
        self.failed_dt = [r for r in rows if r["kind"] == "dt" and r["failed"]]
        self.laws = sorted({r["law"] for r in self.dt_rows})
        self.es = sorted({r["e"] for r in self.dt_rows})
        st = [r["strain"] for r in rows if r["kind"] == "dt" and r["strain"] is not None]
        self.strain_range = (min(st), max(st))
        asp = [r["aspect"] for r in rows if r["kind"] == "shape"]
        self.aspect_range = (min(asp), max(asp)) if asp else (1.0, 1.0)

    @functools.lru_cache(maxsize=256)
    def dt_envelope(self, law, treatment, e, output):
        """(s values, the ``QUANTILE`` error at each (a measured row's value: the lowest row at or
        above that quantile), row ids): non-increasing in s; s where any case failed is left out of
        the usable range (errors inf)."""
        rows = [r for r in self.dt_rows if r["law"] == law and r["treatment"] == treatment and r["e"] == e]
        bad = {r["s"] for r in self.failed_dt if r["law"] == law and r["treatment"] == treatment and r["e"] == e}
        ss = sorted({r["s"] for r in rows})
        worst, ids = [], []
        for s in ss:
            sub = sorted((r for r in rows if r["s"] == s), key=lambda r: r[f"{output}_err"])
            w = sub[min(len(sub) - 1, int(math.ceil(QUANTILE * (len(sub) - 1))))]
            worst.append(math.inf if s in bad else w[f"{output}_err"])
            ids.append(w["id"])
        for i in range(len(ss) - 2, -1, -1):  # a coarser step is never promised better than a finer one
            worst[i] = max(worst[i], worst[i + 1])
        return tuple(ss), tuple(worst), tuple(ids)

    def dt_error(self, law, treatment, e, s, output):
        """Predicted error of ``output`` at ``s`` steps per contact time and its basis (row ids)."""
        lo = max([x for x in self.es if x <= e + 1e-9], default=None)
        hi = min([x for x in self.es if x >= e - 1e-9], default=None)
        errs, basis = {}, []
        for ee in {lo, hi} - {None}:
            ss, worst, ids = self.dt_envelope(law, treatment, ee, output)
            errs[ee], b = _interp_loglog(ss, worst, ids, s)
            basis += b
        if len(errs) == 1 or not all(math.isfinite(v) and v > 0 for v in errs.values()):
            return max(errs.values()), basis
        f = (e - lo) / (hi - lo)  # log-linear in e between the two measured restitutions
        return math.exp((1 - f) * math.log(errs[lo]) + f * math.log(errs[hi])), basis

    def min_s(self, law, treatment, e, tol, outputs):
        """The smallest s whose predicted error is within ``tol[output]`` for every output,
        searched on a fine log grid between the measured s; None if none is."""
        grid = np.exp(np.linspace(math.log(S_GRID[0]), math.log(S_GRID[-1]), 241))
        for s in grid:
            if all(self.dt_error(law, treatment, e, s, o)[0] <= tol[o] for o in outputs):
                return float(s)
        return None

    @functools.lru_cache(maxsize=256)
    def shape_error(self, method, n, corrected, output, aspect=None):
        """Worst measured error of an n-sphere ``method`` fit (corrected or not) against the converged
        model, and its row ids; None where not measured.  ``aspect``: the shape's aspect ratio; the
        worst is then over the measured shapes nearest it on either side (the nearest at or below
        and the nearest at or above), not over every measured shape."""
        sub = [r for r in self.shape_rows if r["method"] == method and r["n"] == n
               and bool(r["corrected"]) == bool(corrected)]
        if aspect is not None and sub:
            asp = sorted({r["aspect"] for r in sub})
            below = [a for a in asp if a <= aspect * 1.02]
            above = [a for a in asp if a >= aspect / 1.02]
            keep = {below[-1] if below else asp[0], above[0] if above else asp[-1]}
            sub = [r for r in sub if r["aspect"] in keep]
        if not sub:
            return None, ()
        w = max(sub, key=lambda r: r[f"{output}_err"])
        return w[f"{output}_err"], (w["id"],)


def _interp_loglog(ss, worst, ids, s):
    if not ss:
        return math.inf, []
    if s >= ss[-1]:
        return worst[-1], [ids[-1]]
    if s < ss[0]:
        return math.inf, []
    j = int(np.searchsorted(ss, s, side="right"))
    s0, s1, e0, e1 = ss[j - 1], ss[j], worst[j - 1], worst[j]
    if not (math.isfinite(e0) and math.isfinite(e1)):
        return math.inf, [ids[j - 1], ids[j]]
    if e0 <= 0 or e1 <= 0:
        return max(e0, e1), [ids[j - 1], ids[j]]
    f = math.log(s / s0) / math.log(s1 / s0)
    return math.exp((1 - f) * math.log(e0) + f * math.log(e1)), [ids[j - 1], ids[j]]
