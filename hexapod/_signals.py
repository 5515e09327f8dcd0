"""Ctrl-C and SIGTERM during start-up: deferred to safe points, so never a traceback.

A KeyboardInterrupt raised at an arbitrary moment of start-up (while modules import, inside
a finalizer, in the middle of compiling the kernels) can be swallowed ("Exception ignored
in ...") or leave a half-imported module. The ``hexapod`` command therefore starts with
:func:`defer`: a first signal is only noted, and acted on at :func:`checkpoint` (before a
run claims its folder) or :func:`immediate` (the end of start-up: from then on a signal
raises KeyboardInterrupt at once, and the run loop catches it between its chunks). A second
signal while deferred stops at once. Outside the command (library use, workers) these calls
do nothing.
"""

from __future__ import annotations

import signal
import threading

_pending: list[int] = []
_deferring = False


def _note(signum, frame):
    if _pending:  # a second signal: stop now
        raise KeyboardInterrupt
    _pending.append(signum)


def _raise(signum, frame):
    raise KeyboardInterrupt


def defer() -> None:
    """Note SIGINT and SIGTERM instead of raising (the main thread of the command only)."""
    global _deferring
    if threading.current_thread() is not threading.main_thread():
        return
    signal.signal(signal.SIGINT, _note)
    signal.signal(signal.SIGTERM, _note)
    _deferring = True


def deferring() -> bool:
    return _deferring


def checkpoint() -> None:
    """Raise KeyboardInterrupt if a signal came while deferred (and stay deferred)."""
    if _deferring and _pending:
        _pending.clear()
        raise KeyboardInterrupt


def immediate() -> None:
    """End of start-up: signals raise KeyboardInterrupt again; one that came meanwhile
    raises now."""
    global _deferring
    if not _deferring:
        return
    _deferring = False
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _raise)
    if _pending:
        _pending.clear()
        raise KeyboardInterrupt
