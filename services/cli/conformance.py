"""``castsim conformance``: check that a rod or line service speaks the castsim protocol.

    castsim conformance --role rod|line --command "CMD ..." [--run ID] [--timeout S]
        [--scenario NAME|FILE] [--windows N] [--env-only] [--json]

Runs `castsim.services.conformance.run_conformance` and prints one line per check as it
completes, then the summary (``--json``: one JSON object). The checks and the command
contract are in `castsim.services.conformance`'s doc.
"""
from __future__ import annotations

import argparse
import json
import sys

from castsim.errors import CastsimError, exit_code
from castsim.services.conformance import CheckResult, run_conformance

__all__ = ["add_arguments", "main", "HELP", "EPILOG"]

HELP = "check that a rod or line service speaks the castsim protocol (the conformance suite)"
EPILOG = "Exit code: 0 all checks passed, 1 some failed, 2 bad arguments."


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--role", required=True, choices=("rod", "line"), help="the participant under test")
    p.add_argument("--command", required=True, metavar="CMD",
                   help="the service's command line (split like a shell); it gets "
                        "--run RUN --mode peer --connect ENDPOINT appended and CASTSIM_RUN / "
                        "CASTSIM_ZENOH_* in its environment")
    p.add_argument("--run", default="conformance", help="run name, castsim/<run>/ (default: conformance)")
    p.add_argument("--timeout", type=float, default=10.0, metavar="S",
                   help="seconds to wait for the token, each reply and each exit (default 10)")
    p.add_argument("--scenario", default=None, metavar="NAME|FILE",
                   help="scenario whose section configures the service (default: flexible-regularised, "
                        "the default cast with the regularised 120-element line; use rigid for a rigid rod)")
    p.add_argument("--windows", type=int, default=20, metavar="N",
                   help="coupling windows stepped in the step check (default 20)")
    p.add_argument("--env-only", action="store_true",
                   help="pass the run and zenoh settings in the environment only (no flags)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the lines")


def main(args: argparse.Namespace) -> int:
    """``castsim conformance``: 0 when every check passed, 1 otherwise, 2 on bad arguments."""
    stream = sys.stdout
    live = not args.json

    def on_result(res: CheckResult) -> None:
        if live:
            print(res.line(), file=stream, flush=True)

    if live:
        print(f"castsim conformance: role {args.role}, run {args.run}, command: {args.command}",
              file=stream, flush=True)
    try:
        report = run_conformance(args.role, args.command, run=args.run, timeout=args.timeout,
                                 scenario=args.scenario, windows=args.windows,
                                 env_only=args.env_only, on_result=on_result)
    except CastsimError as exc:
        print(f"castsim conformance: error: {exc}", file=sys.stderr)
        return exit_code(exc)
    if args.json:
        print(json.dumps(report.to_dict()), file=stream, flush=True)
    else:
        print(report.summary(), file=stream)
        if not report.ok and report.log_tail:
            print("service log (tail):\n" + "\n".join("    | " + ln for ln in report.log_tail.splitlines()),
                  file=stream)
    return 0 if report.ok else 1
