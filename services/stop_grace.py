"""How long a stopping cast waits for its processes (s): the launcher's, and a sweep's above it.

A launcher stops its services with SIGTERM, each given `TERM_GRACE` before SIGKILL, then
the recorder, given `FINALIZE_GRACE` to finalize its file; a sweep (or an ensemble) that
stops a case's launcher gives it `CASE_STOP_GRACE`: both of those and `CASE_MARGIN`.
A service's own stop is bounded by `exit_if_stuck`, and its signal handler is wrapped in
`first_signal`, so a second signal cannot deadlock the first one's stop.
"""
from __future__ import annotations

import faulthandler
import sys
from typing import Any, Callable

__all__ = ["TERM_GRACE", "FINALIZE_GRACE", "CASE_MARGIN", "CASE_STOP_GRACE", "exit_if_stuck", "first_signal"]

TERM_GRACE = 3.0        # s between SIGTERM and SIGKILL
FINALIZE_GRACE = 10.0   # s the recorder gets, after the others have stopped, to finalize its file
CASE_MARGIN = 3.0       # s for a case's launcher to act on its SIGTERM and to exit after its children
CASE_STOP_GRACE = TERM_GRACE + FINALIZE_GRACE + CASE_MARGIN
"""s a sweep's case gets to stop its own services before its process group is killed."""


def exit_if_stuck(grace: float) -> None:
    """After a stop signal: if the process has not ended ``grace`` s later (a zenoh call
    that does not return, a solver call that runs on), write every thread's traceback to
    stderr and exit 1 — from faulthandler's own thread, which needs no interpreter lock.
    `faulthandler.cancel_dump_traceback_later` disarms it."""
    try:
        faulthandler.dump_traceback_later(grace, exit=True, file=sys.__stderr__)
    except (AttributeError, ValueError, OSError):  # no usable stderr (an embedding host)
        pass


def first_signal(handler: Callable[[int, Any], None]) -> Callable[[int, Any], None]:
    """A signal handler that runs ``handler(signum, frame)`` for the first signal only; every
    later one returns at once. Python runs a handler in the main thread between two
    bytecodes, so a second signal (Ctrl-C twice; pdeathsig's SIGTERM, which the kernel sends
    again each time the child is handed on to another thread of its dying parent) can
    land *inside* the first handler — in `threading.Event.set`, say, holding its
    non-reentrant lock, which the nested call would then wait for for ever. The flag is
    set before ``handler`` takes any lock, so the nested call never reaches one."""
    seen: list[int] = []

    def on_signal(signum: int, frame: Any) -> None:
        if seen:
            return
        seen.append(signum)
        handler(signum, frame)
    return on_signal
