"""The one place that sets the numba flags every kernel uses.

Kernels are module-level functions of arrays and scalars.  They compile on
first call (never at import) and are cached on disk (``cache=True``) so the
command line starts fast the second time.

Importing a module of kernels imports no numba (issue 17: a warm ``msm drop`` runs its step
kernel from the module built ahead of time and the Python layer runs kernels' ``.py_func``:
numba's import and its dispatchers were ~0.2 s of a 0.5 s process).  :func:`njit` returns a
:class:`LazyKernel`, which holds the function (``.py_func``) and makes numba's dispatcher on
first use (a call, or any other dispatcher attribute: ``.signatures``, ``.overloads`` ...).
Numba reads a kernel's globals and closure cells when it compiles, so the first use turns
*every* lazy kernel into its dispatcher at once (:func:`materialize`) and puts the dispatchers
in place of the proxies in the ``msm`` modules' globals; the numba names a module takes lazily
(:func:`numba_names`: ``prange``, ``get_thread_id``) are bound to numba's own objects in its
globals and in the kernels' closure cells at the same time.  Numba then sees exactly what it saw
when the decorators made the dispatchers at import (same compilation, same cache entries).
"""
from __future__ import annotations

import contextlib
import functools
import sys
import threading

__all__ = ["njit", "pnjit", "compiles", "numba_names", "materialize", "real", "is_kernel", "LazyKernel"]

_state = {"real": False}
_lock = threading.RLock()
_pending: list = []  # LazyKernels whose dispatcher is not made yet
_namespaces: list = []  # (module globals, names) bound by numba_names()


def _numba():
    import os

    import numba

    if os.environ.get("NUMBA_THREADING_LAYER_PRIORITY") in (None, "omp tbb workqueue"):
        # msm/__init__.py's preference also when numba was imported first (numba reads it at
        # its first parallel launch); a user's own setting wins
        numba.config.THREADING_LAYER_PRIORITY = ["omp", "tbb", "workqueue"]
    return numba


class _NumbaName:
    """Stands for ``numba.<name>`` until :func:`materialize` binds the real one; called from
    Python (a kernel's ``.py_func``) it behaves as numba's (``prange`` is ``range`` there)."""

    __slots__ = ("name",)

    def __init__(self, name):
        self.name = name

    def __call__(self, *args, **kwargs):
        if self.name == "prange":  # numba.prange outside numba: range
            return range(*args, **kwargs)
        return getattr(_numba(), self.name)(*args, **kwargs)

    def __repr__(self):
        return f"<numba.{self.name}, bound when the kernels compile>"


def numba_names(namespace, *names):
    """``from numba import <names>`` for a module of kernels without importing numba: returns
    stand-ins now and binds numba's objects into ``namespace`` (the module's globals) and the
    kernels' closure cells when the kernels are made.  Use as
    ``prange, = numba_names(globals(), "prange")``."""
    if _state["real"]:
        numba = _numba()
        return tuple(getattr(numba, n) for n in names)
    _namespaces.append((namespace, names))
    return tuple(_NumbaName(n) for n in names)


class LazyKernel:
    """A kernel whose numba dispatcher is made on first use (see the module docstring).
    ``py_func`` is the Python function; any other attribute is the dispatcher's."""

    def __init__(self, fn, opts):
        self.py_func = fn
        self._opts = opts
        self._disp = None
        functools.update_wrapper(self, fn)
        _pending.append(self)

    def _real(self):
        if self._disp is None:
            materialize()
        return self._disp

    def __call__(self, *args, **kwargs):
        d = self._disp
        if d is None:
            d = self._real()
        return d(*args, **kwargs)

    def __reduce__(self):  # pickled by reference: the module's attribute (proxy or dispatcher)
        if "<locals>" in self.__qualname__:
            return self._real().__reduce__()
        return _lookup, (self.__module__, self.__qualname__)

    def __getattr__(self, name):
        if name.startswith("__") or name in ("_disp", "_opts", "py_func"):
            raise AttributeError(name)
        return getattr(self._real(), name)

    def __repr__(self):
        state = "made" if self._disp is not None else "not made yet"
        return f"<msm lazy kernel {self.__module__}.{self.__qualname__} ({state})>"


def _lookup(module, qualname):
    import importlib

    obj = importlib.import_module(module)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    return obj


def materialize():
    """Make every lazy kernel's dispatcher (importing numba) and put the dispatchers in place of
    the proxies in the ``msm`` modules' globals.  Idempotent; returns nothing."""
    with _lock:
        _materialize()


def _materialize():
    numba = _numba()
    first = not _state["real"]
    _state["real"] = True
    bound = {}
    for ns, names in _namespaces:
        for n in names:
            if isinstance(ns.get(n), _NumbaName):
                ns[n] = bound.setdefault(n, getattr(numba, n))
    _namespaces.clear()
    made = {}
    while _pending:
        k = _pending.pop(0)
        for cell in k.py_func.__closure__ or ():
            try:
                v = cell.cell_contents
            except ValueError:  # an empty cell
                continue
            if isinstance(v, _NumbaName):
                cell.cell_contents = getattr(numba, v.name)
        made[id(k)] = (k, numba.njit(**k._opts)(k.py_func))
    if first:
        # a proxy numba meets elsewhere (a global of code outside msm) types as its dispatcher
        from numba.core.typing.typeof import typeof_impl

        @typeof_impl.register(LazyKernel)
        def _typeof_lazy(val, c):
            return typeof_impl(val._real(), c)
    if made:
        # the packages of the kernels made (msm, shape_capture): their modules' globals, also the
        # names they imported from each other's modules
        tops = {"msm"} | {str(k.py_func.__module__).split(".")[0] for k, _ in made.values()}
        for name, mod in list(sys.modules.items()):
            if mod is None or name.split(".")[0] not in tops:
                continue
            d = getattr(mod, "__dict__", None) or {}
            for key, v in list(d.items()):
                if isinstance(v, LazyKernel):
                    disp = v._disp if v._disp is not None else made.get(id(v), (None, None))[1]
                    if disp is not None:
                        d[key] = disp
    # last: another thread calls a proxy's dispatcher only once every global is in place (until
    # then it waits on the lock in materialize)
    for k, disp in made.values():
        k._disp = disp


def real(f):
    """``f``'s numba dispatcher when ``f`` is a :class:`LazyKernel` (made now), else ``f``."""
    return f._real() if isinstance(f, LazyKernel) else f


def is_kernel(f):
    """Whether ``f`` is a kernel of :func:`njit`: a :class:`LazyKernel` or a numba CPU dispatcher
    (without importing numba when it is not imported)."""
    if isinstance(f, LazyKernel):
        return True
    if "numba" not in sys.modules:
        return False
    from numba.core.registry import CPUDispatcher

    return isinstance(f, CPUDispatcher)


def njit(*args, **kwargs):
    """``numba.njit`` with the project defaults (``cache=True``), numba imported on first use."""
    def wrap(fn):
        opts = {"cache": True, "nogil": True, "error_model": "numpy"}
        opts.update(kwargs)
        if _state["real"]:  # numba is in use already: the dispatcher now
            return _numba().njit(**opts)(fn)
        return LazyKernel(fn, opts)

    if args and callable(args[0]) and not kwargs:
        return wrap(args[0])
    return wrap


def pnjit(fn=None, **kwargs):
    """Parallel variant: ``numba.njit(parallel=True, cache=True)``."""
    kwargs.setdefault("parallel", True)
    if fn is None:
        return functools.partial(pnjit, **kwargs)
    return njit(**kwargs)(fn)


@contextlib.contextmanager
def compiles(on_compile=None):
    """Record the numba compilations (on-disk cache misses) made inside the block.

    Yields a list that fills with ``"module.qualname"`` of each function numba
    compiles (numba's ``"numba:compile"`` event, sent only when a dispatcher
    really compiles: not for a signature loaded from the cache); numba's own
    helpers compiled along with a kernel are listed too.  ``on_compile(name)``,
    if given, is called at the start of each compilation.
    """
    from numba.core import event

    names: list[str] = []

    class _Listener(event.Listener):
        def on_start(self, ev):
            fn = ev.data["dispatcher"].py_func
            name = f"{fn.__module__}.{fn.__qualname__}"
            names.append(name)
            if on_compile is not None:
                on_compile(name)

        def on_end(self, ev):
            pass

    listener = _Listener()
    event.register("numba:compile", listener)
    try:
        yield names
    finally:
        event.unregister("numba:compile", listener)
