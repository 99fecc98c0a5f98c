"""The one place that sets the numba flags every kernel uses.

Kernels are module-level functions of arrays and scalars.  They compile on
first call (never at import) and are cached on disk (``cache=True``) so the
command line starts fast the second time.
"""
from __future__ import annotations

import functools

__all__ = ["njit", "pnjit"]


def njit(*args, **kwargs):
    """``numba.njit`` with the project defaults (``cache=True``), imported lazily."""
    def wrap(fn):
        import numba

        opts = {"cache": True, "nogil": True, "error_model": "numpy"}
        opts.update(kwargs)
        return numba.njit(**opts)(fn)

    if args and callable(args[0]) and not kwargs:
        return wrap(args[0])
    return wrap


def pnjit(fn=None, **kwargs):
    """Parallel variant: ``numba.njit(parallel=True, cache=True)``."""
    kwargs.setdefault("parallel", True)
    if fn is None:
        return functools.partial(pnjit, **kwargs)
    return njit(**kwargs)(fn)
