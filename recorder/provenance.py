"""Provenance of a recording: how it was made, as the MCAP metadata record "provenance".

Every recording (the recording service's and ``castsim run --in-process``'s) ends with a
"provenance" metadata record (MCAP metadata: a str -> str map). Its keys:

========================  ====================================================================
``command``               the run's full command line (``castsim run ...`` as typed: the
                          launcher passes it to its children in ``CASTSIM_COMMAND_LINE``;
                          without a launcher the orchestrator's, else the recorder's own)
``recorder_command``      the recorder's own command line
``start_utc``             recording opened, UTC, ISO 8601 (``2026-12-17T02:50:00.123456Z``)
``end_utc``               recording finalized, UTC, ISO 8601
``ending``                how the run ended: ``completed``, ``failed: <why>``, ``signal``,
                          ``error: <why>`` (the recorder's own failure)
``host``                  host name of the recorder
``python``/``numpy``/     versions of the recorder's interpreter and libraries, and of castsim
``zenoh``/``castsim``
``platform``              ``platform.platform()``
``scenario``              scenario name
``coupling``              scheme and its options, one line (``implicit, window 1 ms, ...``)
``coupling_json``         the same as a JSON object (every `CouplingSettings` field)
``rod``/``line``          what ran: a built-in model with its resolution (``rod_fe, 30
                          elements, generalized-alpha dt 1/3 ms``) or ``third-party: <cmd>``
``rod_command``/          the ``--rod-command``/``--line-command`` given ("" = built-in)
``line_command``
``rod_version``/          the version the participant reported in its Configure Ack
``line_version``          (``info["version"]``); without one: ``castsim X (built-in)`` for a
                          built-in, ``not reported`` for a third party
``rod_ack``/``line_ack``  the participant's Configure Ack ``info`` as JSON (bounded; in-process:
                          what the adapter's ``configure`` returned, the Ack's info)
========================  ====================================================================

Contract between the parts: the launcher sets ``CASTSIM_COMMAND_LINE``,
``CASTSIM_ROD_COMMAND`` and ``CASTSIM_LINE_COMMAND`` in its children's environment; the
orchestrator (`attach`) adds ``section["provenance"]`` (a flat str -> str map) to the
recorder's Configure, with what the participants' Configure Acks reported (the
orchestrator configures the recorder after rod and line); the recorder merges these into its own (`environment`) and writes the record at close with
``end_utc`` and ``ending``. A recorder that is killed keeps the record it wrote at the
first Configure (``ending = "running"``); readers take the last record of the name.
"""
from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
import shlex
import socket
import sys
from fractions import Fraction
from typing import Any, Callable, Mapping

from .conventions import software_version

COMMAND_ENV = "CASTSIM_COMMAND_LINE"
ROD_COMMAND_ENV = "CASTSIM_ROD_COMMAND"
LINE_COMMAND_ENV = "CASTSIM_LINE_COMMAND"
RECORD_NAME = "provenance"

MAX_KEYS = 64
MAX_VALUE = 4096  # characters of one value (a longer one is cut, marked with "...")
NOT_REPORTED = "not reported"
# Ack info keys that are not about what ran (bulky or per-request)
_ACK_SKIP = ("state", "published", "solve_time")


def utc_now() -> str:
    """Now, UTC, ISO 8601 with microseconds and a ``Z``."""
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def _version(module: str, dist: str) -> str:
    from importlib import metadata

    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        pass
    try:
        mod = __import__(module)
    except Exception:  # noqa: BLE001 - a missing library is a fact to record, not an error
        return "not installed"
    return str(getattr(mod, "__version__", "unknown"))


def own_command_line() -> str:
    """This process's command line as typed: ``castsim run ...`` for the console script
    and for ``python -m castsim``, ``python -m pkg ...`` for another ``__main__.py``."""
    argv0 = sys.argv[0] if sys.argv and sys.argv[0] else "python"
    base = os.path.basename(argv0)
    if base == "__main__.py":
        pkg = os.path.basename(os.path.dirname(os.path.abspath(argv0)))
        if pkg != "castsim":  # `python -m castsim` is `castsim`
            return " ".join([f"python -m {pkg}", shlex.join(sys.argv[1:])]).strip()
        base = "castsim"
    return shlex.join([base, *sys.argv[1:]])


def environment(command: str | None = None) -> dict[str, str]:
    """What the recording process knows by itself: command line (``CASTSIM_COMMAND_LINE``
    or this process's argv), start time, host, interpreter and library versions."""
    if command is None:
        command = os.environ.get(COMMAND_ENV) or own_command_line()
    return {
        "command": command,
        "recorder_command": own_command_line(),
        "start_utc": utc_now(),
        "host": socket.gethostname(),
        "python": platform.python_version(),
        "numpy": _version("numpy", "numpy"),
        "zenoh": _version("zenoh", "eclipse-zenoh"),
        "castsim": software_version(),
        "platform": platform.platform(),
    }


def format_dt(dt: float) -> str:
    """A time step in ms the way people write it: ``1 ms``, ``0.1 ms``, ``1/3 ms``."""
    ms = float(dt) * 1e3
    if not math.isfinite(ms) or ms <= 0:
        return f"{dt!r} s"
    frac = Fraction(ms).limit_denominator(1000)
    d = frac.denominator
    while d % 2 == 0:
        d //= 2
    while d % 5 == 0:
        d //= 5
    # a repeating decimal (1/3 ms) reads better as the fraction; 0.1 ms stays decimal
    if abs(float(frac) - ms) <= 1e-9 * ms and d != 1:
        return f"{frac.numerator}/{frac.denominator} ms"
    return f"{ms:.6g} ms"


def describe_builtin(scenario: Any, role: str) -> str:
    """The built-in model that runs ``role`` ("rod" | "line") of ``scenario`` and its
    resolution, e.g. ``rod_fe, 30 elements, generalized-alpha dt 1/3 ms``."""
    if role == "rod":
        r = scenario.rod
        if r.get("model") == "rigid":
            return f"rigid_rod, analytic, length {float(r['length']):g} m"
        integ = str(r.get("integrator", "?"))
        extra = f" rho_inf {r['rho_inf']:g}" if integ == "generalized-alpha" and "rho_inf" in r else ""
        return f"rod_fe, {r.get('n_elements')} elements, {integ}{extra} dt {format_dt(r.get('dt', 0))}"
    if role == "line":
        ln = scenario.line
        physics = "".join(f", {label} {float(ln[k]):g} {unit}" for k, label, unit in (
            ("EI", "EI", "N·m²"), ("eta", "eta", "s"), ("leader_length", "leader", "m"),
            ("leader_eta", "leader eta", "s"), ("fly_mass", "fly", "kg"))
            if ln.get(k))
        return (f"fly_line, {ln.get('n_elements')} elements, {float(ln.get('length', 0)):g} m, "
                f"{ln.get('integrator')} dt {format_dt(ln.get('dt', 0))}{physics or ', Robson chain'}")
    raise ValueError(f"role must be 'rod' or 'line', got {role!r}")


#: the Configure Ack ``info["name"]`` of castsim's own solvers (with `builtin_version`)
BUILTIN_NAMES = ("castsim.fly_line", "castsim.rod_fe", "castsim.rigid_rod")


def builtin_version() -> str:
    """The ``version`` castsim's own solvers report: ``castsim <version> (built-in)``."""
    return f"castsim {software_version()} (built-in)"


def builtin_identity(name: str) -> dict[str, str]:
    """The Configure Ack ``info`` keys naming built-in solver ``name`` (`BUILTIN_NAMES`)."""
    return {"name": name, "version": builtin_version()}


def is_builtin(info: Mapping[str, Any] | None) -> bool:
    """A Configure Ack's ``info`` names one of castsim's own solvers, of this version."""
    return isinstance(info, Mapping) and info.get("name") in BUILTIN_NAMES and info.get("version") == builtin_version()


def describe_participant(scenario: Any, role: str, command: str | None) -> str:
    """``third-party: <command>`` when one was given, else `describe_builtin`."""
    return f"third-party: {command}" if command else describe_builtin(scenario, role)


def participants_summary(scenario: Any, rod_command: str | None, line_command: str | None) -> dict[str, str]:
    """``{"rod": ..., "line": ...}``: what runs each (for the run summary)."""
    return {"rod": describe_participant(scenario, "rod", rod_command),
            "line": describe_participant(scenario, "line", line_command)}


def describe_coupling(c: Any) -> str:
    """The coupling scheme and the options that matter for it, one line."""
    parts = [str(c.scheme), f"window {format_dt(c.window)}"]
    if c.scheme != "one-way":
        parts.append(f"interface Jacobian {'on' if c.interface_jacobian else 'off'}")
    if c.scheme == "implicit":
        parts += [f"relaxation {c.relaxation}", f"omega {c.omega:g}", f"tol {c.tol:g}",
                  f"max {c.max_iterations} iterations ({c.on_max_iterations})"]
    parts += [f"max force {c.max_force:g} N", f"step timeout {c.step_timeout:g} s"]
    return ", ".join(parts)


def _plain(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    if isinstance(v, Mapping):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if v is None or isinstance(v, (str, int, float, bool)):
        return v
    return str(v)


def bounded(text: str) -> str:
    return text if len(text) <= MAX_VALUE else text[: MAX_VALUE - 3] + "..."


def ack_fields(role: str, info: Mapping[str, Any] | None) -> dict[str, str]:
    """``<role>_version`` and ``<role>_ack`` from a participant's Configure Ack info."""
    info = dict(info or {})
    version = info.get("version")
    kept = {k: v for k, v in info.items() if k not in _ACK_SKIP}
    out = {f"{role}_ack": bounded(json.dumps(_plain(kept), sort_keys=True))}
    if version not in (None, ""):
        out[f"{role}_version"] = bounded(str(version))
    return out


def run_provenance(scenario: Any, *, rod_command: str | None = None, line_command: str | None = None,
                   command: str | None = None) -> dict[str, str]:
    """What the orchestrator (or the in-process launcher) knows before the participants
    answer: scenario, coupling, what runs each participant, and the command line when
    given (else ``CASTSIM_COMMAND_LINE`` when set)."""
    import dataclasses

    c = scenario.coupling
    out = {
        "scenario": str(scenario.name),
        "coupling": describe_coupling(c),
        "coupling_json": json.dumps(_plain(dataclasses.asdict(c)), sort_keys=True),
        "rod": describe_participant(scenario, "rod", rod_command),
        "line": describe_participant(scenario, "line", line_command),
        "rod_command": rod_command or "",
        "line_command": line_command or "",
    }
    for role, cmd in (("rod", rod_command), ("line", line_command)):
        # a built-in is castsim's own code; a third party's version comes from its Ack only
        out[f"{role}_version"] = NOT_REPORTED if cmd else builtin_version()
    command = command or os.environ.get(COMMAND_ENV)
    if command:
        out["command"] = command
    return out


def from_environment(scenario: Any) -> dict[str, str]:
    """`run_provenance` with the commands the launcher put in the environment (the
    orchestrator's own command line when no launcher started it, e.g. under compose)."""
    return run_provenance(scenario, rod_command=os.environ.get(ROD_COMMAND_ENV) or None,
                          line_command=os.environ.get(LINE_COMMAND_ENV) or None,
                          command=os.environ.get(COMMAND_ENV) or own_command_line())


def validate(section_value: Any) -> dict[str, str]:
    """A Configure's ``section["provenance"]`` as a str -> str map; raises ValueError
    naming what is wrong (not a map, too many keys, a value that is not plain data)."""
    if not isinstance(section_value, Mapping):
        raise ValueError(f"expected a map of str -> str, got {type(section_value).__name__}")
    if len(section_value) > MAX_KEYS:
        raise ValueError(f"{len(section_value)} keys; at most {MAX_KEYS}")
    out = {}
    for k, v in section_value.items():
        if not isinstance(k, str) or not k or len(k) > 64:
            raise ValueError(f"key {str(k)[:40]!r}: must be a non-empty str of at most 64 characters")
        if not isinstance(v, (str, int, float, bool)):
            raise ValueError(f"{k}: expected str, got {type(v).__name__}")
        out[k] = bounded(str(v))
    return out


def keep_configure_info(adapter: Any, role: str, sink: Callable[[Mapping[str, str]], None]) -> Any:
    """Wrap an in-process adapter's ``configure`` so that what it returns (its Ack info)
    reaches ``sink`` as `ack_fields` (``castsim run --in-process``); returns the adapter."""
    inner: Callable[..., Any] = adapter.configure

    def configure(msg, *a, **kw):
        info = inner(msg, *a, **kw)
        sink(ack_fields(role, info))
        return info
    adapter.configure = configure
    return adapter


def attach(scenario: Any, rod: Any, line: Any, recorder: Any | None) -> None:
    """Make the orchestrator's proxies carry provenance to the recorder (see the module
    doc): the rod's and line's Configure Acks are kept, and the recorder's Configure —
    sent after theirs, and again after a restart — gets ``section["provenance"]`` with
    what they reported. Wraps the proxies' ``configure`` in place."""
    if recorder is None:
        return
    prov = from_environment(scenario)
    acks: dict[str, dict[str, str]] = {}

    def keep_ack(proxy: Any, role: str) -> None:
        inner: Callable[..., Any] = proxy.configure

        def configure(msg, *a, **kw):
            ack = inner(msg, *a, **kw)
            acks[role] = ack_fields(role, getattr(ack, "info", None))
            return ack
        proxy.configure = configure

    keep_ack(rod, "rod")
    keep_ack(line, "line")
    rec_configure: Callable[..., Any] = recorder.configure

    def configure(msg, *a, **kw):
        import msgspec

        extra = {k: v for fields in acks.values() for k, v in fields.items()}
        section = {**(msg.section or {}), RECORD_NAME: {**prov, **extra}}
        return rec_configure(msgspec.structs.replace(msg, section=section), *a, **kw)

    recorder.configure = configure
