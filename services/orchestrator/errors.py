"""The coupling's run errors (all `castsim.errors.SimulationError`: exit 1).

`ParticipantFailed` (a participant died, timed out or answered with an error) lives with
the proxy interface (`castsim.services.orchestrator.proxy`); these are the coupling's own.
"""
from __future__ import annotations

import math

import numpy as np

from castsim.errors import SimulationError

__all__ = ["CouplingError", "CouplingDiverged", "NotConverged", "ForeignPublisher", "DuplicateRun",
           "DataLoss", "BadData"]


class CouplingError(SimulationError):
    """Base of the coupling errors (``window`` and ``t`` say where)."""


class CouplingDiverged(CouplingError):
    """The interface force became non-finite or exceeded ``max_force`` (N)."""

    def __init__(self, window: int, t: float, force: np.ndarray, limit: float) -> None:
        self.force = np.asarray(force, dtype=float).copy()
        self.limit = float(limit)
        norm = float(np.linalg.norm(self.force)) if np.all(np.isfinite(self.force)) else math.nan
        what = (f"|F| = {norm:.4g} N exceeds max_force = {self.limit:g} N"
                if math.isfinite(norm) else "the force is not finite")
        super().__init__(
            f"coupling diverged at window {int(window)} (t = {float(t):.4f} s): line force on the "
            f"rod tip F = [{self.force[0]:.4g}, {self.force[1]:.4g}] N, {what}",
            window=int(window), t=float(t))


class NotConverged(CouplingError):
    """Implicit iteration hit ``max_iterations`` without reaching ``tol``."""

    def __init__(self, window: int, t: float, iterations: int, residual: float, tol: float) -> None:
        self.iterations = int(iterations)
        self.residual = float(residual)
        self.tol = float(tol)
        super().__init__(
            f"implicit coupling did not converge at window {int(window)} (t = {float(t):.4f} s): "
            f"residual {self.residual:.3g} > tol {self.tol:g} after {self.iterations} iterations "
            f"(coupling.max_iterations = {self.iterations})",
            window=int(window), t=float(t))




class ForeignPublisher(SimulationError):
    """A session other than the key's owner published on one of the run's keys (or sent
    control to the recorder). ``key``: the key; ``source``: the foreign session id (hex,
    "" when the sample carried none); ``owner``: the owner's session id."""

    def __init__(self, key: str, source: str, owner: str, participant: str, *,
                 window: int | None = None, t: float | None = None, count: int = 1) -> None:
        self.key, self.source, self.owner, self.count = key, source, owner, int(count)
        if owner:
            who = f"session {source}" if source else "a session without a timestamp id"
            text = (f"foreign publisher on {key}: {count} message(s) from {who}, which is not the run's "
                    f"{participant} (session {owner}); only the run's participants may publish on its keys")
        else:  # reported by the recorder, which refused them
            text = (f"foreign publisher on {key}: the {participant} refused {count} message(s) from a "
                    f"session that is not the run's (a foreign publisher or a duplicate run id)")
        super().__init__(text, participant=participant, window=window, t=t)


class DuplicateRun(SimulationError):
    """Two sessions answer one participant's control key: another run uses this run id."""

    def __init__(self, run: str, key: str, sessions: list[str], participant: str, *,
                 window: int | None = None, t: float | None = None) -> None:
        self.run, self.key, self.sessions = run, key, list(sessions)
        super().__init__(
            f"duplicate run id {run!r}: {len(self.sessions)} sessions ({', '.join(self.sessions)}) "
            f"answer {key} — two runs with the same --run share this network",
            participant=participant, window=window, t=t)


class DataLoss(SimulationError):
    """The recorder wrote fewer messages on a key than were published (exit 1)."""

    def __init__(self, shortfalls: dict[str, tuple[int, int]], window: int | None = None,
                 t: float | None = None) -> None:
        self.shortfalls = dict(shortfalls)  # key -> (written, published)
        parts = [f"{key}: {w} of {p} written ({p - w} lost)" for key, (w, p) in sorted(self.shortfalls.items())]
        super().__init__("the recorder lost messages: " + "; ".join(parts),
                         participant="recorder", window=window, t=t)


class BadData(SimulationError):
    """A participant sent a message that breaks the protocol: a data message that is not
    valid against its schema (NaN/inf, shape, type, a key that is not the run's; see
    `castsim.protocol.dataplane`), or a second reply to one query. ``reason`` starts with
    the key and the field ("castsim/r/line/shape: Shape.positions: non-finite value ...");
    ``window``/``t``: the bad message's (None when it does not say); ``found_by``: who
    found it ("recorder"; "" for the orchestrator itself). Not a restartable failure: the
    same participant would send it again."""

    def __init__(self, participant: str, reason: str, *, window: int | None = None,
                 t: float | None = None, found_by: str = "") -> None:
        at = (f" at window {int(window)}" if window is not None and int(window) >= 0 else " (window unknown)")
        when = f" (t = {float(t):.4f} s)" if t is not None and math.isfinite(float(t)) else ""
        by = f" (found by the {found_by})" if found_by else ""
        super().__init__(f"participant '{participant}' sent bad data{at}{when}: {reason}{by}",
                         participant=participant, window=window, t=t)
        self.reason = reason
