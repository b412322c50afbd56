"""Zenoh key expressions of a run. Everything lives under ``castsim/<run>/``.

Participants: "rod", "line", "recorder", "orchestrator" (any [A-Za-z0-9_-]+ name is
accepted, so third-party services can join).

    castsim/<run>/rod/tip                    TipKinematics (rod, fe or rigid)
    castsim/<run>/line/tip_force             TipForce: the line's raw force and Jacobian
    castsim/<run>/orchestrator/tip_force     TipForce handed to the rod (after relaxation)
    castsim/<run>/<body>/shape               Shape (body: rod | line)
    castsim/<run>/line/diagnostics           LineDiagnostics
    castsim/<run>/orchestrator/status        Status
    castsim/<run>/recorder/fault             ErrorReply: a data message the recorder found invalid
                                             (``participant``: who sent it; ``field``, ``window``)
    castsim/<run>/<participant>/ctl          control queryable (Configure/Step/...)
    castsim/<run>/@alive/<participant>       liveliness token
"""
from __future__ import annotations

import re

from castsim.protocol.messages import (
    ErrorReply, LineDiagnostics, Message, Shape, Status, TipForce, TipKinematics,
)

PREFIX = "castsim"
PARTICIPANTS = ("rod", "line", "recorder", "orchestrator")
_NAME_RE = re.compile(r"[A-Za-z0-9_-]+")


def _check(kind: str, value: str) -> str:
    if not isinstance(value, str) or not _NAME_RE.fullmatch(value):
        raise ValueError(f"{kind} name {value!r} is invalid: must match [A-Za-z0-9_-]+")
    return value


def validate_run(run: str) -> str:
    """Return ``run`` if it is a valid run name ([A-Za-z0-9_-]+), else ValueError."""
    return _check("run", run)


def validate_participant(name: str) -> str:
    return _check("participant", name)


def _base(run: str) -> str:
    return f"{PREFIX}/{validate_run(run)}"


def run_root(run: str) -> str:
    return f"{_base(run)}/**"


def tip(run: str) -> str:
    return f"{_base(run)}/rod/tip"


def tip_force(run: str) -> str:
    return f"{_base(run)}/line/tip_force"


def relaxed_force(run: str) -> str:
    return f"{_base(run)}/orchestrator/tip_force"


def shape(run: str, body: str) -> str:
    if body not in ("rod", "line"):
        raise ValueError(f"shape body {body!r} is invalid: must be 'rod' or 'line'")
    return f"{_base(run)}/{body}/shape"


def line_diagnostics(run: str) -> str:
    return f"{_base(run)}/line/diagnostics"


def status(run: str) -> str:
    return f"{_base(run)}/orchestrator/status"


def fault(run: str) -> str:
    return f"{_base(run)}/recorder/fault"


def data_types(run: str) -> dict[str, str]:
    """The run's data keys -> the type tag each one carries; a sample on any other key
    under ``castsim/<run>/`` (liveliness tokens aside) is on a wrong key."""
    return {
        tip(run): TipKinematics.TYPE, tip_force(run): TipForce.TYPE, relaxed_force(run): TipForce.TYPE,
        shape(run, "rod"): Shape.TYPE, shape(run, "line"): Shape.TYPE,
        line_diagnostics(run): LineDiagnostics.TYPE, status(run): Status.TYPE, fault(run): ErrorReply.TYPE,
    }


def ctl(run: str, participant: str) -> str:
    return f"{_base(run)}/{validate_participant(participant)}/ctl"


def alive(run: str, participant: str) -> str:
    return f"{_base(run)}/@alive/{validate_participant(participant)}"


def alive_all(run: str) -> str:
    return f"{_base(run)}/@alive/*"


def participant_of_alive(key: str) -> str:
    """``castsim/<run>/@alive/<name>`` -> ``<name>``."""
    return str(key).rsplit("/", 1)[-1]


def key_for(run: str, msg: Message) -> str:
    """The data key a participant publishes ``msg`` on. A TipForce maps to the line's
    key (``tip_force``); the orchestrator publishes its relaxed force on
    ``relaxed_force(run)`` explicitly. Control messages have no data key (TypeError)."""
    if isinstance(msg, TipKinematics):
        return tip(run)
    if isinstance(msg, TipForce):
        return tip_force(run)
    if isinstance(msg, Shape):
        return shape(run, msg.body)
    if isinstance(msg, LineDiagnostics):
        return line_diagnostics(run)
    if isinstance(msg, Status):
        return status(run)
    raise TypeError(f"{type(msg).__name__} is not a data message; it has no data key")
