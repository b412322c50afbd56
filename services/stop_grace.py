"""How long a stopping cast waits for its processes (s): the launcher's, and a sweep's above it.

A launcher stops its services with SIGTERM, each given `TERM_GRACE` before SIGKILL, then
the recorder, given `FINALIZE_GRACE` to finalize its file; a sweep (or an ensemble) that
stops a case's launcher gives it `CASE_STOP_GRACE`: both of those and `CASE_MARGIN`.
"""
from __future__ import annotations

import faulthandler
import sys

__all__ = ["TERM_GRACE", "FINALIZE_GRACE", "CASE_MARGIN", "CASE_STOP_GRACE", "exit_if_stuck"]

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
