"""``castsim validate``: a recorded cast against the measured one (Løvoll & Borger's Cast #1).

    castsim validate RECORDING [--tolerance [KEY=VALUE,...]] [--json] [--plot FILE] [-f]
        [--chord-base M] [--t0 S]

Finds the events in the recording — RSP (rod straight after the stroke's largest bend), MCL
(minimum chord), MCF (largest counter-flex), MAV (peak butt angular velocity), MAV/2 — and
prints them against the article's (times relative to RSP, rod-tip speeds), the chord curve's
RMS error and the checks of issue 19's goals. Definitions in
`castsim.services.analysis.events`, the data in `castsim.services.analysis.measured_cast`.
"""
from __future__ import annotations

import argparse
import json
import math
import sys

from castsim.services.analysis.measured_cast import CHORD_BASE_S

__all__ = ["add_arguments", "main", "HELP", "EPILOG"]

HELP = "a recorded cast against the measured Cast #1: events RSP/MCL/MCF/MAV, tip speeds, chord, pass/fail"
EPILOG = ("--tolerance keys (the issue's goals are the defaults): rsp-speed=0.15 (relative tip-speed "
          "error at RSP), speed=0.25 (at MAV, MCL, MAV/2), time=0.015 (s, MCL and MCF), chord=0.07 "
          "(m, MCL's chord), chord-rms (m, the chord curve; not checked unless given). "
          "Exit code: 0 done (with --tolerance: every check passed), 1 a check failed or no RSP "
          "in the recording, 2 a missing or unusable recording (no rod shapes ...) or a bad argument.")


def _tolerance(spec: str):
    from castsim.services.analysis.validate import parse_tolerances

    try:
        return parse_tolerances(spec)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("--tolerance: ")) from None


def _non_negative(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"needs a number >= 0, got {text!r}")
    return v


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="RECORDING", help="a castsim MCAP recording (castsim run -o FILE)")
    p.add_argument("--tolerance", nargs="?", const="", type=_tolerance, default=None, metavar="KEY=VALUE,...",
                   help="turn the report into pass/fail (exit 1 when a check fails); given keys replace "
                        "the issue's goals (below), bare --tolerance keeps them")
    p.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")
    p.add_argument("--plot", "-o", "--out", dest="plot", default=None, metavar="FILE",
                   help="write the figure (measured points over the simulated tip speed, chord, butt angle)")
    p.add_argument("-f", "--force", action="store_true", help="overwrite the --plot file")
    p.add_argument("--chord-base", type=_non_negative, default=CHORD_BASE_S, metavar="M",
                   help=f"m of arc along the rod from the butt where the chord starts (the film's handle; "
                        f"default {CHORD_BASE_S:g} m, the rod's length less the measured chord at RSP)")
    p.add_argument("--t0", type=_non_negative, default=None, metavar="S",
                   help="s: the run time the scenario puts the film's t = 0 at (cast1: 0.45); the report "
                        "says how far the simulated RSP is from it")


def _resolution(rec) -> str:
    from castsim.services.analysis.converge import resolution_note
    from castsim.services.scenario import loads_scenario

    if rec.scenario_toml is None:
        return "unknown: the recording holds no scenario"
    try:
        return resolution_note(loads_scenario(rec.scenario_toml, f"{rec.path} (recorded scenario)"))[1]
    except Exception as exc:  # noqa: BLE001 - a recorded scenario this version does not read
        return f"unknown: the recorded scenario does not load here ({str(exc)[:120]})"


def main(args: argparse.Namespace) -> int:
    """`_validate`, with what a recording's content makes fail unforeseen said in one line, exit 1."""
    from castsim.views.cli import guarded

    return guarded("validate", _validate)(args)


def _validate(args: argparse.Namespace) -> int:
    from castsim.errors import CastsimError
    from castsim.outputs import OutputRefused
    from castsim.recorder.errors import RecorderError
    from castsim.services.analysis import events as evs
    from castsim.services.analysis import validate as va
    from castsim.services.analysis.summary import json_safe, print_failure
    from castsim.views.cli import check_image, open_recording, problem, say

    def fail(message: str, code: int) -> int:
        print_failure("validate", message, as_json=args.json)
        return code

    try:
        if args.plot is not None:
            check_image(args.plot, args.force, flag="--plot")
        rec = open_recording(args.file)
        why = problem(rec, "validate")
        if why is not None:
            return fail(why, 2)
        track = evs.track_from_recording(rec, args.chord_base)
    except OutputRefused as exc:
        return fail(str(exc), 2)
    except (RecorderError, evs.MissingData, CastsimError) as exc:
        return fail(str(exc), 2)
    found = evs.find_events(track)
    if not math.isfinite(found.RSP):
        return fail(f"{rec.path}: no RSP: the rod's tip deflection does not cross zero after its largest bend "
                    f"(at t = {found.bend:.4f} s; shapes from {track.t[0]:.4f} to {track.t[-1]:.4f} s)", 1)
    tol = args.tolerance if isinstance(args.tolerance, va.Tolerances) else va.Tolerances()  # bare: const ""
    rep = va.compare(track, found, tol, t0=args.t0)
    if rec.scenario_name != "cast1":
        rep.notes.append(f"the recording is of scenario {rec.scenario_name!r}, not cast1: another rig and stroke "
                         "than the filmed cast")
    resolution = _resolution(rec)
    if args.plot is not None:
        from castsim.views.validate_plot import plot_validation

        path = plot_validation(track, rep, args.plot)
        if not args.json:
            say(f"castsim validate: wrote {path}", file=sys.stderr)
    if args.json:
        print(json.dumps(json_safe({"ok": True, "recording": str(rec.path), "scenario": rec.scenario_name,
                                    "resolution": resolution, "chord_base_m": args.chord_base,
                                    **rep.to_dict()})), flush=True)
    else:
        say(va.format_report(rep, title=f"castsim validate: {rec.path} (scenario {rec.scenario_name}) "
                                        "against the measured Cast #1", convergence=resolution))
    return (0 if rep.ok else 1) if args.tolerance is not None else 0
