"""SIGINT, SIGTERM and SIGHUP as one clean interruption (the CLI installs this).

Each raises :class:`~mrsweep.errors.Interrupted` in the main thread, once: a
second signal while the first is handled (finished chunks saved, workers
stopped) is noted and otherwise ignored, so the clean-up is not cut short into
tracebacks. Inside :func:`critical` (a part renamed into place and counted in
the manifest) a signal waits for the section's end, so the manifest never
disagrees with the parts on disk.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Iterator
from typing import Any

from mrsweep.errors import Interrupted

#: Signals handled like Ctrl-C (exit 128 + the signal number).
STOP_SIGNALS = tuple(
    getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n)
)

_state: dict[str, Any] = {"installed": False, "hit": None, "pending": None, "depth": 0}


def _handler(signum: int, frame: Any) -> None:
    if _state["hit"] is not None:
        with contextlib.suppress(Exception):
            os.write(2, b"mrsweep: still stopping (saving what is finished)...\n")
        return
    if _state["depth"] > 0:
        _state["pending"] = signum
        return
    _state["hit"] = signum
    raise Interrupted(signum)


@contextlib.contextmanager
def stop_signals_as_interrupts(exiting: bool = False) -> Iterator[None]:
    """The handlers for the ``with`` block. ``exiting``: the process ends right
    after the block (the ``mrsweep`` command), so once interrupted it goes on
    ignoring stop signals — a second Ctrl-C that comes after the clean-up but
    before the interpreter is gone must not kill it with a traceback."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, _handler) for s in STOP_SIGNALS}
    _state.update(installed=True, hit=None, pending=None, depth=0)
    try:
        yield
    finally:
        interrupted = _state["hit"] is not None
        for s, h in old.items():
            signal.signal(s, signal.SIG_IGN if exiting and interrupted else h)
        _state.update(installed=False, hit=None, pending=None, depth=0)


@contextlib.contextmanager
def critical() -> Iterator[None]:
    """Defer a stop signal to the end of the block (when the handler is installed
    and this is the main thread; elsewhere a no-op)."""
    if not _state["installed"] or threading.current_thread() is not threading.main_thread():
        yield
        return
    _state["depth"] += 1
    try:
        yield
    finally:
        _state["depth"] -= 1
        signum = _state["pending"]
        if _state["depth"] == 0 and signum is not None and _state["hit"] is None:
            _state["pending"] = None
            _state["hit"] = signum
            raise Interrupted(signum)


def interruptible(fn: Any, *args: Any) -> Any:
    """``fn(*args)`` in a helper thread while the main thread waits in short
    steps, so Ctrl-C (or SIGTERM) stops the wait at once even when ``fn`` is a
    long call into the core that holds no GIL but cannot see signals. The
    abandoned call finishes in the background (its thread is a daemon)."""
    if threading.current_thread() is not threading.main_thread():
        return fn(*args)
    box: dict[str, Any] = {}

    def target() -> None:
        try:
            box["value"] = fn(*args)
        except BaseException as e:  # noqa: BLE001 - re-raised in the caller's thread
            box["error"] = e

    t = threading.Thread(target=target, name="mrsweep-core-call", daemon=True)
    t.start()
    while t.is_alive():
        t.join(0.05)
    if "error" in box:
        raise box["error"]
    return box["value"]
