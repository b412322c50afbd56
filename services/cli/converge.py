"""``castsim converge``: is a scenario's result converged? Run it and its refinements, compare.

    castsim converge [SCENARIO] [--set KEY=VALUE] [--duration S] [--levels {2,3}]
        [--one-at-a-time] [--out-dir DIR] [-f] [--metric-tol F] [--shape-tol M] [--at T ...]
        [--json] [--quiet]

Runs the scenario at h, h/2 and h/4 (line and FE-rod elements × 2, their time steps ÷ 2
per level; ``--levels 2``: h and h/2 only, also the default where the h/4 cast would pass a
scenario bound, as the default scenario's 960 line elements do) in this process, records each (to ``--out-dir``
as base.mcap, refined.mcap, refined2.mcap, else to a temporary folder that is removed),
with line snapshots every 1 ms, and prints per metric the values, the relative changes,
the observed order p = log2(|m1 − m2| / |m2 − m3|) and — only in the asymptotic range,
p in [1, 4] with monotone changes — the base's Richardson error; the line-shape distance at
each check time (default 0.3 and 0.5 s) and the largest one; and a verdict: converged when
every converged metric moves by less than ``--metric-tol`` (default 2 %) at each
refinement (and its Richardson error is below it, where there is one) and the shape by
less than ``--shape-tol`` (default 5 cm). ``--one-at-a-time`` also refines the rod's
elements, the line's elements and the time steps alone (alone-rod.mcap, alone-line.mcap,
alone-steps.mcap) and says which moves each metric most. The metrics are defined in
`castsim.services.analysis.metrics`; the thresholds, the absolute floors for values near
zero and the order band in `castsim.services.analysis.converge` and `.richardson`.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from castsim.errors import CastsimError, ScenarioError, exit_code
from castsim.services.argtypes import key_value as _key_value
from castsim.services.argtypes import positive_seconds as _positive_float

__all__ = ["add_arguments", "main", "HELP", "EPILOG"]

HELP = ("check a scenario's convergence: run it at h, h/2, h/4 (elements ×2, steps ÷2), compare, "
        "with observed order and Richardson error")
EPILOG = ("Exit code: 0 converged, 1 not converged or a cast failed, 2 invalid scenario/arguments, "
          "130 interrupted.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", nargs="?", default=None, metavar="SCENARIO",
                   help="a shipped scenario name or a TOML file (default: flexible)")
    p.add_argument("--set", dest="overrides", action="append", type=_key_value, default=[],
                   metavar="KEY=VALUE", help="any dotted scenario key, applied to every cast (repeatable)")
    p.add_argument("--duration", type=_positive_float, default=None, metavar="S",
                   help="simulated time in s (run.duration), for a quicker, partial check")
    p.add_argument("--levels", type=int, choices=(2, 3), default=None,
                   help="resolutions: 3 = h, h/2, h/4 with the observed order and the Richardson error "
                        "(default, or 2 when the h/4 cast would pass a scenario bound, as the default "
                        "flexible's 960 line elements do), 2 = h and h/2 only (skips the h/4 cast, the dearest)")
    p.add_argument("--one-at-a-time", action="store_true",
                   help="also refine the rod's elements, the line's elements and the time steps alone, "
                        "and say which moves each metric most")
    p.add_argument("--out-dir", default=None, metavar="DIR",
                   help="keep the recordings there (base.mcap, refined.mcap, refined2.mcap, alone-*.mcap; "
                        "default: not kept)")
    p.add_argument("-f", "--force", action="store_true", help="overwrite recordings in --out-dir")
    p.add_argument("--metric-tol", type=float, default=None, metavar="F",
                   help="largest relative change of a converged metric at each refinement, and largest "
                        "Richardson error of the base where there is one (default 0.02)")
    p.add_argument("--shape-tol", type=float, default=None, metavar="M",
                   help="largest line-shape distance at a check time, m (default 0.05)")
    p.add_argument("--at", dest="times", type=float, nargs="+", default=None, metavar="T",
                   help="check times of the line shape, s (default 0.3 0.5)")
    p.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")


def main(args: argparse.Namespace) -> int:
    from castsim.services.analysis import converge as cv
    from castsim.services.scenario import load_scenario
    from castsim.services.analysis.summary import json_safe, print_failure
    from castsim.recorder.errors import RecordingError

    try:
        over = dict(args.overrides)
        if args.duration is not None:
            over["run.duration"] = args.duration
        scenario = load_scenario(args.scenario).with_overrides(over)
        progress = None if args.quiet else (lambda text: print(f"castsim converge: {text}", file=sys.stderr, flush=True))
        levels, why = (args.levels, None) if args.levels else cv.default_levels(scenario)
        if why and progress:
            progress(why)
        rep = cv.check_convergence(
            scenario, out_dir=Path(args.out_dir) if args.out_dir else None, force=args.force,
            levels=levels, one_at_a_time=args.one_at_a_time,
            check_times=tuple(args.times) if args.times else cv.CHECK_TIMES,
            metric_tol=cv.METRIC_TOL if args.metric_tol is None else args.metric_tol,
            shape_tol=cv.SHAPE_TOL if args.shape_tol is None else args.shape_tol, on_progress=progress)
    except ScenarioError as exc:
        print_failure("converge", str(exc), as_json=args.json, file=exc.path, key=exc.key)
        return exit_code(exc)
    except CastsimError as exc:
        print_failure("converge", str(exc), as_json=args.json)
        return exit_code(exc)
    except RecordingError as exc:  # a level's own recording past a reader's cap (recorder.bounds)
        print_failure("converge", f"reading a level's recording: {exc}", as_json=args.json)
        return 1
    except KeyboardInterrupt:
        print_failure("converge", "interrupted", as_json=args.json)
        return 130
    if why:
        rep.notes.append(why)
    if args.json:
        print(json.dumps(json_safe({"ok": True, **rep.to_dict()})), flush=True)
    else:
        print(cv.format_report(rep), flush=True)
    return 0 if rep.converged else 1
