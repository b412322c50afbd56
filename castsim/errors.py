"""castsim's two error families, one per exit code (as mosaik's ScenarioError / SimulationError).

- `SetupError` (exit 2): nothing ran, or nothing could: a bad scenario, argument, drive or
  rod parameter, an output that may not be written. `ScenarioError` (path, key, reason)
  is the scenario file's kind.
- `SimulationError` (exit 1): a run started and did not complete. ``participant``,
  ``window`` and ``t`` (s) say where, when known (None otherwise).

The CLI maps an exception to its exit code with `exit_code` (by ``isinstance``); solver and
protocol errors keep their own hierarchies (``castsim.protocol.errors``, the solvers'
``errors.py``) and are wrapped into one of these where they cross into a run.
"""
from __future__ import annotations

import math
from pathlib import Path


class CastsimError(Exception):
    """Base of castsim's own setup and run errors."""


class SetupError(CastsimError, ValueError):
    """Invalid input found before (or instead of) running: exit 2."""


class ScenarioError(SetupError):
    """An invalid scenario. ``path``: the file (or "<string>"), ``key``: the dotted key."""

    def __init__(self, path: str | Path, key: str, reason: str) -> None:
        super().__init__(f"{path}: {key}: {reason}")
        self.path = str(path)
        self.key = key
        self.reason = reason


class SimulationError(CastsimError, RuntimeError):
    """A run failed: exit 1. Where: ``participant`` (name or None), ``window`` (index or
    None), ``t`` (sim time in s or None). ``granted``: in a one-way run-ahead, the last
    window granted to each participant by name when the run failed (else None)."""

    granted: dict[str, int] | None = None

    def __init__(self, message: str, *, participant: str | None = None, window: int | None = None,
                 t: float | None = None) -> None:
        super().__init__(message)
        self.participant = participant
        self.window = window
        self.t = t

    def where(self) -> dict:
        """participant/window/t as plain JSON values (a negative window or non-finite t is None)."""
        w, t = self.window, self.t
        return {"participant": self.participant,
                "window": None if w is None or int(w) < 0 else int(w),
                "t": None if t is None or not math.isfinite(float(t)) else float(t)}


def exit_code(exc: BaseException) -> int:
    """2 for setup errors, 1 for everything else that ended a command."""
    return 2 if isinstance(exc, SetupError) else 1
