"""Atomic file writes: a reader sees the old file or the whole new one, never a half-written one.

The new content goes into a hidden temporary beside the target, ``.<name>.<pid>-<random>.tmp``,
which is renamed over the target once complete. Such a name cannot be mistaken for a result
(hidden, and ending in ``.tmp``), and it records its writer's process id, so a temporary that a
killed writer (SIGKILL, power loss) left behind is recognised and removed by the next write of
the same target.
"""

from __future__ import annotations

import os
import re
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

__all__ = ["atomic_write", "atomic_write_text", "remove_stale_temporaries"]

# Nothing this process writes is older than this: a temporary from before it is another's.
_STARTED = time.time()
# What follows ".<name>." in a temporary's name: "<pid>-" and mkstemp's 8 random characters
# (the pid is absent in the names of earlier versions).
_TEMPORARY = re.compile(r"(?:(?P<pid>\d+)-)?[a-z0-9_]{8}\.tmp")


def atomic_write(path: str | os.PathLike, write: Callable[[str], object]) -> Path:
    """Write ``path`` through ``write(tmp_path)`` into a temporary file beside it, then rename.

    Stale temporaries of the same target are removed first (see
    :func:`remove_stale_temporaries`). The temporary file is removed if ``write`` fails; the
    result is readable by everyone (``0o644``, as the committed experts and results must be;
    ``mkstemp`` creates ``0o600``). Returns the path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path)
    fd, tmp = tempfile.mkstemp(
        dir=path.parent, prefix=f".{path.name}.{os.getpid()}-", suffix=".tmp"
    )
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """:func:`atomic_write` of a UTF-8 text file."""
    return atomic_write(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))


def remove_stale_temporaries(path: str | os.PathLike) -> list[Path]:
    """Remove the temporaries that killed writers of ``path`` left beside it.

    A temporary of ``path`` is stale when its writer is not a live process on this machine and
    it is older than this process (so a write in progress in another process, or one of this
    process's own, is never touched). Files of other names are never touched: the name must be
    exactly ``.<name>.<pid>-<8 characters>.tmp``.

    Returns:
        The removed files.
    """
    path = Path(path)
    prefix = f".{path.name}."
    removed = []
    try:
        entries = list(os.scandir(path.parent))
    except FileNotFoundError:
        return removed
    for entry in entries:
        match = entry.name.startswith(prefix) and _TEMPORARY.fullmatch(entry.name[len(prefix) :])
        if not match or not entry.is_file(follow_symlinks=False):
            continue
        pid = match.group("pid")
        try:
            stale = entry.stat(follow_symlinks=False).st_mtime < _STARTED and not (
                pid is not None and _is_running(int(pid))
            )
            if stale:
                os.unlink(entry.path)
                removed.append(Path(entry.path))
        except FileNotFoundError:  # another writer removed it first
            continue
    return removed


def _is_running(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True  # someone else's live process (or a pid this system cannot have)
    return True
