"""A tiny progress bar for the command line: ``with progress(total, "fitting") as bar: bar.update()``.

Shown only where a person is watching: when both standard output and the
stream it draws on (standard error by default) are terminals, and not with
``quiet=True`` (``--quiet``).  Piped or redirected output, CI logs and tests
therefore never see it.  It draws on one line, redrawn by a background thread
every ``interval`` seconds so that a long single step (a first numba compile,
one long simulation) still shows its elapsed time; it appears only after
``delay`` seconds, so quick steps print nothing, and the line is erased when
the bar closes.

No dependencies; ``import msm.progress`` is cheap.
"""
from __future__ import annotations

import sys
import threading
import time

__all__ = ["Progress", "progress", "enabled"]

_SPIN = "|/-\\"


def enabled(quiet: bool = False, stream=None) -> bool:
    """Whether a bar would be drawn: not quiet, stdout and ``stream`` both terminals."""
    if quiet:
        return False
    stream = sys.stderr if stream is None else stream
    for s in (sys.stdout, stream):
        try:
            if s is None or not s.isatty():
                return False
        except (AttributeError, ValueError):  # closed or not a real file
            return False
    return True


class Progress:
    """A one-line progress bar (or, with ``total=None``, a spinner with the elapsed time).

    Parameters
    ----------
    total : int, optional
        Number of steps; None for a step of unknown length.
    desc : str
        Label in front of the bar; change it with :meth:`update` / :meth:`describe`.
    quiet : bool
        Draw nothing (``--quiet``).
    stream : file, optional
        Where to draw, default ``sys.stderr``.
    delay : float, s
        Draw only once the bar has been open this long.
    interval : float, s
        Redraw period of the background thread.
    width : int
        Characters of the bar itself.
    """

    def __init__(self, total: int | None = None, desc: str = "", *, quiet: bool = False, stream=None,
                 delay: float = 0.5, interval: float = 0.1, width: int = 24):
        if total is not None and total < 0:
            raise ValueError(f"total must be >= 0 steps or None, got {total!r}")
        self.total = total
        self.desc = desc
        self.n = 0
        self.stream = sys.stderr if stream is None else stream
        self.active = enabled(quiet, self.stream)
        self.delay = float(delay)
        self.interval = float(interval)
        self.width = int(width)
        self.t0 = time.perf_counter()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._drawn = 0  # length of the line on screen
        self._thread = None
        if self.active:
            self._thread = threading.Thread(target=self._loop, name="msm-progress", daemon=True)
            self._thread.start()

    # ------------------------------------------------------------- public
    def update(self, n: int = 1, desc: str | None = None) -> None:
        """Advance by ``n`` steps (and optionally change the label)."""
        with self._lock:
            self.n += n
            if desc is not None:
                self.desc = desc
        self._draw()

    def describe(self, desc: str) -> None:
        """Change the label without advancing."""
        self.update(0, desc)

    def print(self, text: str, file=None) -> None:
        """Print a line (to stdout by default) above the bar without garbling it."""
        with self._lock:
            if self._drawn:
                self._write("\r" + " " * self._drawn + "\r")
                self._drawn = 0
            print(text, file=sys.stdout if file is None else file, flush=True)
        self._draw()

    def close(self) -> None:
        """Stop redrawing and erase the line."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        with self._lock:
            if self._drawn:
                self._write("\r" + " " * self._drawn + "\r")
                self._drawn = 0

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    # ------------------------------------------------------------- drawing
    def line(self, now: float | None = None) -> str:
        """The text of the bar as it would be drawn now."""
        el = (time.perf_counter() if now is None else now) - self.t0
        head = f"{self.desc} " if self.desc else ""
        if self.total:
            frac = min(max(self.n / self.total, 0.0), 1.0)
            full = int(round(frac * self.width))
            bar = "#" * full + "-" * (self.width - full)
            return f"{head}[{bar}] {min(self.n, self.total)}/{self.total} {el:5.1f} s"
        spin = _SPIN[int(el / max(self.interval, 1e-3)) % len(_SPIN)]
        return f"{head}{spin} {el:5.1f} s"

    def _loop(self):
        while not self._stop.wait(self.interval):
            self._draw()

    def _draw(self):
        if not self.active or time.perf_counter() - self.t0 < self.delay:
            return
        with self._lock:
            if self._stop.is_set():
                return
            text = self.line()
            pad = max(self._drawn - len(text), 0)
            self._write("\r" + text + " " * pad)
            self._drawn = len(text)

    def _write(self, s):
        try:
            self.stream.write(s)
            self.stream.flush()
        except (OSError, ValueError):  # terminal gone
            self.active = False


def progress(total: int | None = None, desc: str = "", *, quiet: bool = False, **kw) -> Progress:
    """A :class:`Progress` bar; use it as a context manager."""
    return Progress(total, desc, quiet=quiet, **kw)
