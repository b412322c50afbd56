"""How long a stopping cast waits for its processes (s): the launcher's, and a sweep's above it.

A launcher stops its services with SIGTERM, each given `TERM_GRACE` before SIGKILL, then
the recorder, given `FINALIZE_GRACE` to finalize its file; a sweep (or an ensemble) that
stops a case's launcher gives it `CASE_STOP_GRACE`: both of those and `CASE_MARGIN`.
"""
from __future__ import annotations

__all__ = ["TERM_GRACE", "FINALIZE_GRACE", "CASE_MARGIN", "CASE_STOP_GRACE"]

TERM_GRACE = 3.0        # s between SIGTERM and SIGKILL
FINALIZE_GRACE = 10.0   # s the recorder gets, after the others have stopped, to finalize its file
CASE_MARGIN = 3.0       # s for a case's launcher to act on its SIGTERM and to exit after its children
CASE_STOP_GRACE = TERM_GRACE + FINALIZE_GRACE + CASE_MARGIN
"""s a sweep's case gets to stop its own services before its process group is killed."""
