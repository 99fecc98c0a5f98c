"""Output files of the CLI: checked before any work, written whole or not at all.

Every command that writes calls :func:`check_output` (a file) or
:func:`check_out_dir` (a folder) *before* it simulates or fits, so a typo in
a path or a read-only folder costs nothing, and writes through
:func:`atomic_output`: the data go to a hidden temporary file beside the
target (``.NAME.msmPID.XXXX.tmp``) that is renamed onto it (``os.replace``,
atomic on one file system) only once it is complete.  A run killed half-way
leaves at most such a temporary (or a ``.msm-KIND.msmPID.XXXX`` staging
folder, :func:`staging_dir`), which :func:`remove_stale_temporaries` sweeps
on the next run: the writer's process id is in the name, so a temporary of a
run still going is left alone.
"""
from __future__ import annotations

import contextlib
import os
import re
import time
from pathlib import Path

__all__ = ["check_output", "check_out_dir", "atomic_output", "staging_dir", "temp_prefix",
           "remove_stale_temporaries", "STALE_AFTER_S"]

#: A temporary without a process id in its name, older than this (s), is stale.
STALE_AFTER_S = 600.0
_OWNER = re.compile(r"\.msm(\d+)\.")


def temp_prefix(name: str) -> str:
    """Prefix of a temporary for ``name`` written by this process: ``.NAME.msmPID.``."""
    return f".{name}.msm{os.getpid()}."


def staging_dir(parent, kind: str) -> Path:
    """A new hidden staging folder ``.msm-KIND.msmPID.XXXX`` inside ``parent``."""
    import tempfile  # here: with shutil and random, ~5 ms of every command's start-up

    return Path(tempfile.mkdtemp(prefix=f".msm-{kind}.msm{os.getpid()}.", dir=parent))


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    except OSError:
        return True
    return True


def _writable_dir(folder: Path, what: str) -> None:
    if not folder.exists():
        raise FileNotFoundError(f"{what}: the folder {folder} does not exist; create it first "
                                "(mkdir -p) or write elsewhere")
    if not folder.is_dir():
        raise NotADirectoryError(f"{what}: {folder} is not a folder; write elsewhere")
    try:  # a real write: permission bits do not stop root, a read-only mount does
        import tempfile

        fd, probe = tempfile.mkstemp(prefix=temp_prefix("probe"), suffix=".tmp", dir=folder)
    except OSError as exc:
        raise PermissionError(f"{what}: cannot write in the folder {folder} "
                              f"({exc.strerror or exc}); write elsewhere") from None
    os.close(fd)
    os.unlink(probe)


def check_output(path, *, force: bool = False, what: str | None = None) -> Path:
    """Refuse an output file that cannot be written, or that exists without ``force``.

    Raises ``FileExistsError`` (pass ``--force``), ``FileNotFoundError`` (no such
    folder), ``NotADirectoryError`` or ``PermissionError`` (read-only folder),
    each naming the path and the fix.
    """
    path = Path(path)
    what = what or str(path)
    if path.is_dir():
        raise IsADirectoryError(f"{what}: {path} is a folder; give a file name")
    _writable_dir(path.parent if str(path.parent) else Path("."), what)
    if path.exists() and not force:
        raise FileExistsError(f"{path} exists; pass --force to overwrite it (or write elsewhere)")
    return path


def check_out_dir(path, *, what: str | None = None) -> Path:
    """Refuse an output folder that is a file or that cannot be created or written.

    A folder that does not exist yet is fine when its nearest existing parent
    is writable (it is created by the command).
    """
    path = Path(path)
    what = what or str(path)
    if path.exists():
        if not path.is_dir():
            raise NotADirectoryError(f"{what}: {path} exists and is not a folder; give another -o DIR")
        _writable_dir(path, what)
        return path
    parent = path.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise NotADirectoryError(f"{what}: {parent} is not a folder; give another -o DIR")
    _writable_dir(parent, f"{what}: cannot create {path}")
    return path


@contextlib.contextmanager
def atomic_output(path, *, force: bool = False):
    """Yield a temporary path beside ``path``; on success it replaces ``path``.

    The temporary keeps ``path``'s suffix (writers that choose the format
    from it still work).  On any error the temporary is removed and ``path``
    is untouched.  Without ``force`` an existing ``path`` is refused (checked
    again here, as the file may have appeared since :func:`check_output`).
    """
    path = Path(path)
    check_output(path, force=force)
    import tempfile

    fd, tmp = tempfile.mkstemp(prefix=temp_prefix(path.name), suffix=f".tmp{path.suffix}",
                               dir=path.parent if str(path.parent) else ".")
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        if not force and path.exists():
            raise FileExistsError(f"{path} appeared while it was being written; "
                                  "pass --force to overwrite it")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def remove_stale_temporaries(folder, patterns=(".*.tmp*", ".msm-*"), *,
                             older_than_s: float = STALE_AFTER_S) -> list[Path]:
    """Delete temporaries and staging folders that a killed run left in ``folder``.

    Only hidden names that msm makes (``.NAME.msmPID.XXXX.tmp*`` files,
    ``.msm-KIND.msmPID.XXXX`` folders) whose writing process is gone (or,
    for names without a process id, not touched for ``older_than_s``
    seconds); returns what was removed.
    """
    import shutil

    folder = Path(folder)
    if not folder.is_dir():
        return []
    now = time.time()
    gone = []
    for pattern in patterns:
        for p in folder.glob(pattern):
            try:
                m = _OWNER.search(p.name)
                if m is not None:
                    if _alive(int(m.group(1))):
                        continue
                elif now - p.stat().st_mtime < older_than_s:
                    continue
                if p.is_dir() and not p.is_symlink():
                    shutil.rmtree(p)
                else:
                    p.unlink()
                gone.append(p)
            except OSError:
                continue
    return gone
