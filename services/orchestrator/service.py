"""``castsim orchestrator``: step the rod and line services of a run in lock-step over Zenoh.

    castsim orchestrator [SCENARIO] --run RUN [--coupling one-way|explicit|implicit]
        [--duration S] [--interface-jacobian on|off] [--relaxation ...] [--set KEY=VALUE]
        [--no-recorder] [--progress-json] [--on-failure abort|leave|restart]
        [--max-restarts N] [--checkpoint-every K] [--restart-timeout S] + zenoh flags

Waits for the liveliness tokens of rod, line (and recorder unless --no-recorder),
configures them (recorder first), runs the cast with `coupling.run_cast` through
`ZenohProxy`s, publishes a Status on ``keys.status(run)`` each window and the relaxed
TipForce (implicit) on ``keys.relaxed_force(run)``, and sends Finish to all, the
recorder last so its file is finalized.

Output: with --progress-json, one JSON object per line on stdout: ``{"type": "status",
...}`` about every 0.1 s of wall time (and for the last window), then either
``{"type": "summary", **CastResult.to_dict()}`` or ``{"type": "error", "message": ...,
"participant": ..., "window": ..., "t": ...}`` (a one-way run-ahead adds ``"granted"``:
the last window granted to each participant, by name: none steps beyond it); without it a human summary on stdout
and errors on stderr. Exit code 0 only when the run completed and the recorder (if any)
acknowledged Finish with no invalid message recorded; 1 on any failure (missing
participant, lost token, step timeout, error reply, diverged or unconverged coupling,
invalid scenario, bad data: an invalid data message — NaN/inf, shape, type, a key not
the run's — or a second reply to one request, named with participant, key, field and
window within 0.1 s of the orchestrator or recorder receiving it). SIGINT/SIGTERM stops the
run as a failure (exit 1, Finish to the participants); a signal arriving while that stop is
under way is ignored, so it runs to its end — within ``STOP_GRACE`` s (the launcher's
TERM_GRACE and the recorder's FINALIZE_GRACE), else its threads' tracebacks and exit 1.

--on-failure abort (default) sends Finish(reason="failed: ...") to the participants
still reachable when the run fails, so they exit and the recording is finalized;
``leave`` sends nothing (they keep running, e.g. to inspect them). ``restart``: both
participants export their state every --checkpoint-every committed windows; when rod or
line dies (or fails), the orchestrator waits up to --restart-timeout s for its liveliness
token to reappear (something — `castsim run --on-failure restart`, systemd, Docker's
restart policy — must start it again), re-configures it, restores both to the last
exported state and re-runs from there, up to --max-restarts times; then it aborts as
with ``abort``. The committed result equals an undisturbed run's (see
`coupling.run_cast`); restart mode runs lock-step, without the one-way run-ahead.
"""
from __future__ import annotations

import argparse
import contextlib
import faulthandler
import json
import math
import signal
import sys
import time
from typing import Any, Sequence

import zenoh

from castsim.protocol import codec, keys
from castsim.services.argtypes import key_value as _key_value, on_off as _on_off
from castsim.services.argtypes import nonneg_int as _nonneg_int, positive_int as _pos_int
from castsim.services.stop_grace import FINALIZE_GRACE, TERM_GRACE, exit_if_stuck
from castsim.protocol.messages import Message, Status, TipForce
from castsim.protocol.session import add_zenoh_arguments, exit_now, open_session, run_from_args, settings_from_args
from castsim.errors import SimulationError

__all__ = ["add_parser", "build_parser", "main", "run_service", "overrides_from_args"]


#: s a signalled orchestrator gets to send Finish to all (the recorder finalizing among them)
STOP_GRACE = TERM_GRACE + FINALIZE_GRACE


class _Interrupted(Exception):
    """SIGINT/SIGTERM during a run."""

    def __init__(self, signum: int) -> None:
        super().__init__(f"interrupted by signal {signal.Signals(signum).name}")
        self.participant = None




def _add_arguments(p: argparse.ArgumentParser) -> None:
    from castsim.scenarios import argument_help
    p.add_argument("scenario", nargs="?", default=None, help=argument_help())
    g = p.add_argument_group("scenario overrides")
    g.add_argument("--coupling", choices=("one-way", "explicit", "implicit"), default=None,
                   help="coupling scheme (coupling.scheme)")
    g.add_argument("--duration", type=float, default=None, metavar="S", help="run.duration (s)")
    g.add_argument("--window", type=float, default=None, metavar="S", help="coupling.window (s)")
    g.add_argument("--rod", choices=("fe", "rigid"), default=None,
                   help="rod.model sent to the rod participant")
    g.add_argument("--interface-jacobian", type=_on_off, default=None, metavar="on|off",
                   help="coupling.interface_jacobian (default from the scenario: on)")
    g.add_argument("--relaxation", choices=("constant", "aitken", "iqn-ils"), default=None,
                   help="coupling.relaxation (implicit)")
    g.add_argument("--omega", type=float, default=None, metavar="W",
                   help="coupling.omega: constant relaxation factor / Aitken's first, in (0, 1]")
    g.add_argument("--tol", type=float, default=None, metavar="TOL",
                   help="coupling.tol: implicit tolerance, relative on the interface force")
    g.add_argument("--max-iterations", type=int, default=None, metavar="N",
                   help="coupling.max_iterations: implicit iterations allowed per window")
    g.add_argument("--on-max-iterations", choices=("fail", "continue"), default=None,
                   help="coupling.on_max_iterations")
    g.add_argument("--max-force", type=float, default=None, metavar="N",
                   help="coupling.max_force (N): a larger interface force means the coupling diverged")
    g.add_argument("--step-timeout", type=float, default=None, metavar="S",
                   help="coupling.step_timeout (s): the longest wait for a reply to one control request")
    g.add_argument("--set", dest="overrides", action="append", type=_key_value, default=[],
                   metavar="KEY=VALUE", help="any dotted scenario key, e.g. --set line.n_elements=40 (repeatable)")
    o = p.add_argument_group("orchestration")
    o.add_argument("--no-recorder", action="store_true",
                   help="do not wait for, configure or finish a recorder")
    o.add_argument("--wait-timeout", type=float, default=30.0, metavar="S",
                   help="how long to wait for the participants' liveliness (s, default 30)")
    o.add_argument("--progress-json", action="store_true",
                   help="JSON lines on stdout: status ~every 0.1 s, then a summary or an error")
    o.add_argument("--on-failure", choices=("abort", "leave", "restart"), default="abort",
                   help="abort: send Finish to the participants when the run fails (default); leave: do not; "
                        "restart: wait for a dead rod/line to come back, restore the last checkpoint, go on")
    o.add_argument("--max-restarts", type=_nonneg_int, default=3, metavar="N",
                   help="with --on-failure restart: restarts allowed in one run (default 3)")
    o.add_argument("--checkpoint-every", type=_pos_int, default=None, metavar="K",
                   help="with --on-failure restart: committed windows between exported checkpoints (default 50)")
    o.add_argument("--restart-timeout", type=float, default=None, metavar="S",
                   help="with --on-failure restart: how long to wait for a restarted participant (s, default 30)")
    add_zenoh_arguments(p)




def overrides_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """Dotted scenario overrides from the flags (``--set`` first, named flags win)."""
    out: dict[str, Any] = dict(args.overrides or [])
    named = {
        "coupling.scheme": args.coupling, "run.duration": args.duration,
        "coupling.window": args.window, "rod.model": args.rod,
        "coupling.interface_jacobian": args.interface_jacobian,
        "coupling.relaxation": args.relaxation, "coupling.omega": args.omega,
        "coupling.tol": args.tol, "coupling.max_iterations": args.max_iterations,
        "coupling.on_max_iterations": args.on_max_iterations,
        "coupling.max_force": args.max_force, "coupling.step_timeout": args.step_timeout,
    }
    out.update({k: v for k, v in named.items() if v is not None})
    return out


_DESCRIPTION = ("Step the rod and line services of a run in lock-step over Zenoh: wait for their "
                "liveliness tokens (and the recorder's), configure them, run the cast and send Finish.")
_EPILOG = ("Start it last, after castsim record, castsim rod (or rigid-rod) and castsim line with the same "
           "--run and zenoh flags (castsim run does all of it). Exit code: 0 the run completed (and the "
           "recorder acknowledged Finish), 1 any failure, including an invalid scenario.")


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``castsim orchestrator``; its default ``func(args)`` returns the exit code."""
    text = "step rod and line in lock-step over Zenoh (one-way / explicit / implicit coupling)"
    p = subparsers.add_parser("orchestrator", help=text, description=_DESCRIPTION, epilog=_EPILOG)
    _add_arguments(p)
    p.set_defaults(func=lambda args: exit_now(run_service(args)))  # summary printed: no slow teardown
    return p


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="castsim orchestrator", description=_DESCRIPTION, epilog=_EPILOG)
    _add_arguments(p)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m castsim.services.orchestrator``."""
    return run_service(build_parser().parse_args(argv))


def _json_safe(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _emit(obj: dict[str, Any]) -> None:
    print(json.dumps({k: _json_safe(v) for k, v in obj.items()}), flush=True)


def _error_fields(exc: BaseException) -> dict[str, Any]:
    where = exc.where() if isinstance(exc, SimulationError) else {"participant": None, "window": None, "t": None}
    granted = getattr(exc, "granted", None)
    return {"type": "error", "error": type(exc).__name__, "message": str(exc), **where,
            **({"granted": granted} if granted else {})}


def _claim_run(session: zenoh.Session, run: str):
    """Declare this orchestrator's liveliness token ``castsim/<run>/@alive/orchestrator``;
    `DuplicateRun` when another orchestrator of the same run id already holds one."""
    from castsim.services.orchestrator.errors import DuplicateRun

    key = keys.alive(run, "orchestrator")
    others = sorted({str(r.replier_id.zid) if r.replier_id is not None else "?"
                     for r in session.liveliness().get(key, timeout=1.0) if r.ok is not None})
    if others:
        raise DuplicateRun(run, key, others + [str(session.zid())], "orchestrator")
    return session.liveliness().declare_token(key)


def run_service(args: argparse.Namespace) -> int:
    """Run one cast as the orchestrator; return the exit code (see the module doc)."""
    from castsim.services.scenario import ScenarioError, load_scenario

    progress = bool(args.progress_json)

    reported: list[BaseException] = []

    def report(exc: BaseException) -> None:
        if reported:
            return
        reported.append(exc)
        print(f"castsim orchestrator: error: {exc}", file=sys.stderr, flush=True)
        if progress:
            _emit(_error_fields(exc))

    def fail(exc: BaseException) -> int:
        report(exc)
        return 1

    try:
        run = run_from_args(args)
        scenario = load_scenario(args.scenario).with_overrides(overrides_from_args(args))
        settings = settings_from_args(args)
    except (ScenarioError, ValueError) as exc:
        return fail(exc)

    from castsim.services.orchestrator.coupling import CHECKPOINT_EVERY, RESTART_TIMEOUT, run_cast
    from castsim.services.orchestrator.zenoh_proxy import LivelinessMonitor, ZenohProxy, wait_for_participants
    from castsim.services.orchestrator.faults import FaultBoard

    ending: list[Any] = []   # the signal that stopped the run, "failed" or "done" once the run is over

    def on_signal(signum, _frame):
        if ending:   # a stop already under way: raising again would cut its unwinding (Finish to all)
            return
        ending.append(signum)
        exit_if_stuck(STOP_GRACE)  # a participant that never answers its Finish cannot hold it
        raise _Interrupted(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with contextlib.ExitStack() as stack:
            session = stack.enter_context(open_session(settings))
            stack.enter_context(_claim_run(session, run))
            names = ["rod", "line"] + ([] if args.no_recorder else ["recorder"])
            wait_for_participants(session, run, names, timeout=args.wait_timeout)
            monitor = stack.enter_context(LivelinessMonitor(session, run))
            timeout = scenario.coupling.step_timeout
            faults = FaultBoard()  # bad data found by any proxy (or the recorder) stops every one
            rod = stack.enter_context(ZenohProxy(session, run, "rod", "rod", timeout=timeout, monitor=monitor,
                                                 faults=faults))
            line = stack.enter_context(ZenohProxy(session, run, "line", "line", timeout=timeout, monitor=monitor,
                                                  faults=faults))
            recorder = None
            if not args.no_recorder:
                recorder = stack.enter_context(ZenohProxy(session, run, "recorder", "recorder", timeout=timeout,
                                                          monitor=monitor, faults=faults))
            # RELIABLE + BLOCK: the recorder must get every message (the delivery barrier
            # counts them); under load the default (drop) lost status messages
            pub_status = stack.enter_context(session.declare_publisher(
                keys.status(run), congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE))
            pub_force = stack.enter_context(session.declare_publisher(
                keys.relaxed_force(run), congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE))

            def publish(msg: Message) -> None:
                (pub_force if isinstance(msg, TipForce) else pub_status).put(codec.encode(msg))

            n = scenario.n_windows
            last = [-math.inf]
            restart: dict[str, Any] = {}
            if args.on_failure == "restart":
                restart = {"max_restarts": args.max_restarts,
                           "checkpoint_every": args.checkpoint_every or CHECKPOINT_EVERY,
                           "restart_timeout": (args.restart_timeout if args.restart_timeout is not None
                                               else RESTART_TIMEOUT)}

            def on_status(st: Status) -> None:
                now = time.perf_counter()
                if progress and (now - last[0] >= 0.1 or st.window == n - 1):
                    last[0] = now
                    _emit({"type": "status", "window": st.window, "windows": n, "t": st.t,
                           "iterations": st.iterations, "residual": st.residual,
                           "wall_time": st.wall_time, "scheme": st.scheme,
                           "windows_per_s": (st.window + 1) / st.wall_time if st.wall_time > 0 else None})

            from castsim.recorder.provenance import attach as _attach_provenance
            _attach_provenance(scenario, rod, line, recorder)  # provenance to the recording
            result = run_cast(scenario, rod, line, run=run, recorder=recorder, publish=publish,
                              on_status=on_status, finish_on_failure=(args.on_failure != "leave"),
                              orchestrator_source=str(session.zid()), on_error=report, **restart)
    except BaseException as exc:  # noqa: BLE001 - every failure is reported, then exit 1
        ending.append("failed")
        if isinstance(exc, (SystemExit,)):
            raise
        return fail(exc)
    finally:
        faulthandler.cancel_dump_traceback_later()  # the stop is over: an in-process caller goes on
        if not ending:   # completed: the caller's handlers back (after a failure on_signal stays: exit 1 follows)
            ending.append("done")
            for s, h in old.items():
                signal.signal(s, h)
    d = result.to_dict()
    if progress:
        _emit({"type": "summary", "run": run, **d})
    else:
        print(f"castsim orchestrator [{run}]: {d['scheme']} cast of {d['sim_time']:.3f} s in "
              f"{d['wall_time']:.2f} s (real-time factor {d['real_time_factor']:.2f}), "
              f"{d['windows']} windows, iterations mean {d['iterations_mean']:.2f} max {d['iterations_max']}, "
              f"peak fly speed {d['peak_fly_speed']:.2f} m/s at {d['peak_fly_time']:.3f} s, "
              f"interface energy balance {d['energy_balance']:.3g} J", flush=True)
    return 0
