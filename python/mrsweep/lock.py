"""The advisory lock of an output directory: one writer at a time.

``DIR/.mrsweep.lock`` is locked with :func:`fcntl.flock` for the whole of a
run, a resume or an overwrite, and holds the writer's pid. The kernel drops the
lock when its holder exits, however it exits (SIGKILL included), so a stale
lock file never blocks anyone: only a live writer does. A second writer is
refused with a :class:`ConfigError` naming the holder's pid (exit 2).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

from mrsweep.errors import ConfigError

LOCK_NAME = ".mrsweep.lock"

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: no advisory locks, run unguarded
    fcntl = None  # type: ignore[assignment]


def lock_path(root: Path) -> Path:
    return Path(root) / LOCK_NAME


def holder_pid(root: Path) -> int | None:
    """The pid written by the process that holds (or last held) the lock."""
    try:
        text = lock_path(root).read_text(encoding="ascii").strip()
        return int(text) if text else None
    except (OSError, ValueError):
        return None


@contextlib.contextmanager
def output_lock(root: Path, key: str = "run.output") -> Iterator[None]:
    """Hold the lock of ``root`` (which must exist) for the ``with`` block."""
    if fcntl is None:  # pragma: no cover
        yield
        return
    path = lock_path(root)
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = holder_pid(root)
            who = f"pid {pid}" if pid is not None else "another process"
            raise ConfigError(
                key,
                f"{str(root)!r} is being written by another mrsweep ({who}); wait for it to "
                "finish or stop it, or use -o for another directory",
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        yield
    finally:
        os.close(fd)  # releases the flock
