"""``castsim``: the command line (console script; also ``python -m castsim``).

Subcommands: ``run`` (the embedded launcher), the services ``rod``, ``rigid-rod``,
``line``, ``orchestrator``, ``record``, the recording tools ``inspect``, ``plot``,
``compare``, and ``router``. Only the module of the subcommand being run is imported
(so a service starts fast and one missing piece does not break the others); the other
subcommands are listed with their help. Every handler returns the exit code; a wrong
argument prints the usage and exits 2.

The commands that are not a service or a view of their own are this package's modules
(as ``ros2 bag``'s verbs): ``add_arguments(parser)`` and ``main(args) -> exit code`` over a
library call, plus ``HELP`` (one line) and ``EPILOG``: `run` (over `castsim.services.launcher`),
`sweep` (`castsim.services.sweep`), `conformance` (`castsim.services.conformance`), `converge`,
`rod_info`, `line_info`, `validate`; `scenarios` registers its own parser. A service's parser lives with
its service, the recording views' with the views (`castsim.views.cli`). Exit codes come from
the error family (`castsim.errors.exit_code`): 0 done, 1 a `SimulationError` (the run
failed), 2 a `SetupError` (nothing started), 130 interrupted.
"""
from __future__ import annotations

import os

# The solvers' matrices are small (banded, ~100 unknowns): multi-threaded BLAS only adds
# overhead (measured ≈ 20 % extra CPU in benchmarks/bench_rod.py) and makes the services
# of one cast fight for the cores. Set before numpy loads; an explicit setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import sys
from typing import Callable, Sequence

__all__ = ["main", "console_main", "build_parser", "version", "COMMANDS"]


def version() -> str:
    from importlib import metadata  # only for --version: importlib.metadata costs ≈ 30 ms

    try:
        return metadata.version("castsim")
    except metadata.PackageNotFoundError:  # running from a checkout that is not installed
        return "0+unknown"


class _VersionAction(argparse.Action):
    """``--version``: looks the version up only when asked (importlib.metadata ≈ 30 ms)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS,
                 help="show program's version number and exit") -> None:
        super().__init__(option_strings=option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        parser._print_message(f"castsim {version()}\n", sys.stdout)
        parser.exit()


def _verb(command: str, module: str) -> Callable[[object], None]:
    """Register a verb module of this package (``add_arguments`` + ``main``)."""
    def add(sub) -> None:
        import importlib
        verb = importlib.import_module(module)
        p = sub.add_parser(command, help=verb.HELP, description=verb.__doc__.split("\n\n")[0].replace("``", ""),
                           epilog=verb.EPILOG)
        verb.add_arguments(p)
        p.set_defaults(func=verb.main)
    return add


def _service(command: str, module: str) -> Callable[[object], None]:
    def add(sub) -> None:
        import importlib
        importlib.import_module(module).add_parser(sub)
    return add


def _orchestrator(sub) -> None:
    from castsim.services.orchestrator import service
    service.add_parser(sub)


def _record(sub) -> None:
    from castsim.recorder import service
    service.add_parser(sub)


def _recorder_tool(sub) -> None:
    from castsim.views import cli
    cli.add_parsers(sub)


def _router(sub) -> None:
    from castsim.services import router
    router.add_parser(sub)


# name -> (one-line help, registers the real parser; the recorder tools register all three)
COMMANDS: dict[str, tuple[str, Callable[[object], None]]] = {
    "run": ("run a cast: spawn the services on loopback, record it to MCAP, print a summary",
            _verb("run", "castsim.services.cli.run")),
    "rod": ("the finite-element rod service", _service("rod", "castsim.services.rod_fe.service")),
    "rigid-rod": ("the rigid-rod service", _service("rigid-rod", "castsim.services.rigid_rod.service")),
    "line": ("the fly-line service", _service("line", "castsim.services.fly_line.service")),
    "orchestrator": ("step rod and line in lock-step over Zenoh (the coupling schemes)", _orchestrator),
    "record": ("record a run's messages to MCAP", _record),
    "inspect": ("list a recording's channels, counts, time span and scenario", _recorder_tool),
    "plot": ("plot a recorded cast to PNG", _recorder_tool),
    "compare": ("compare recorded casts (two or more): scenario diff, metrics table, plot (--out)", _recorder_tool),
    "export-foxglove": ("write a Foxglove-ready MCAP (JSON channels, foxglove.SceneUpdate)", _recorder_tool),
    "recover": ("write a finalized copy of an unfinalized (killed) recording", _recorder_tool),
    "animate": ("animate a recorded cast to GIF or MP4", _recorder_tool),
    "export-csv": ("write a recording's tip, line diagnostics and shapes as tidy CSV", _recorder_tool),
    "view": ("recorded casts as one interactive HTML page (Plotly, offline): slider, loop view, speeds, metrics",
             _verb("view", "castsim.services.cli.view")),
    "router": ("run a Zenoh router (for services in client mode)", _router),
    "sweep": ("a parameter sweep: N casts in parallel, one MCAP each, one summary table", _verb("sweep", "castsim.services.cli.sweep")),
    "health": ("exit 0 when a run's participants hold their liveliness tokens (health checks)", _service("health", "castsim.services.health")),
    "rod-info": ("a scenario's FE rod without a cast: mass, balance, swing weight, frequencies, deflection, action",
                 _verb("rod-info", "castsim.services.cli.rod_info")),
    "line-info": ("a scenario's fly line: profile (diameter, g/m), AFTM head weight, mass",
                  _verb("line-info", "castsim.services.cli.line_info")),
    "validate": ("a recorded cast against the measured Cast #1: events, tip speeds, chord; --tolerance pass/fail",
                 _verb("validate", "castsim.services.cli.validate")),
    "conformance": ("check that a rod or line service speaks the castsim protocol",
                    _verb("conformance", "castsim.services.cli.conformance")),
    "converge": ("check a scenario's convergence: run it and its refinement, compare the metrics",
                 _verb("converge", "castsim.services.cli.converge")),
    "sensitivity": ("rank the unmeasured inputs per metric (Morris elementary effects over their plausible ranges)",
                    _verb("sensitivity", "castsim.services.cli.sensitivity")),
    "scenarios": ("list, show or copy the shipped scenarios, or print their JSON Schema",
                  _service("scenarios", "castsim.services.cli.scenarios")),
}

# `castsim --help` lists the commands in these groups: what a user runs, then what a
# deployment starts (the services `castsim run` starts by itself). A command of COMMANDS
# that no group names is listed with the first.
GROUPS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("casts and designs", ("run", "sweep", "converge", "sensitivity", "scenarios", "rod-info", "line-info")),
    ("recordings", ("inspect", "plot", "view", "compare", "validate", "animate", "export-csv", "export-foxglove",
                    "recover")),
    ("services (`castsim run` starts them; for deployments and your own solvers)",
     ("rod", "rigid-rod", "line", "orchestrator", "record", "router", "health", "conformance")),
)


def _grouped_commands() -> str:
    """The epilog of `castsim --help`: `GROUPS` with each command's help line, and the
    shipped scenarios."""
    import textwrap

    from castsim.scenarios import names

    grouped = {n for _, names_ in GROUPS for n in names_}
    lines = []
    for i, (title, commands) in enumerate(GROUPS):
        lines.append(f"{title}:")
        rest = [n for n in COMMANDS if n not in grouped] if i == 0 else []
        for name in (*(n for n in commands if n in COMMANDS), *rest):
            text = textwrap.wrap(COMMANDS[name][0], 59)
            lines.append(f"  {name:<17}{text[0]}")
            lines += [" " * 19 + t for t in text[1:]]
        lines.append("")
    lines.append(f"shipped scenarios: {', '.join(names())}")
    return "\n".join(lines)


def _unavailable(name: str, exc: BaseException) -> Callable[[argparse.Namespace], int]:
    def handler(_args: argparse.Namespace) -> int:
        print(f"castsim {name}: not available in this installation: {type(exc).__name__}: {exc}",
              file=sys.stderr)
        return 1
    return handler


def _selected(argv: Sequence[str]) -> str | None:
    for a in argv:
        if a in COMMANDS:
            return a
        if not a.startswith("-"):
            return None
    return None


def build_parser(argv: Sequence[str] = ()) -> argparse.ArgumentParser:
    """The parser. Only the command named in ``argv`` gets its real subparser (its module
    is imported then); the others are placeholders that carry their help line."""
    parser = argparse.ArgumentParser(
        prog="castsim", usage="castsim [-h] [--version] COMMAND ...",
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=_grouped_commands(),
        description="Co-simulation of a fly cast: FE rod + fly line (a chain of cylinders with\n"
                    "drag, bending stiffness, leader and fly) over Eclipse Zenoh, recorded to MCAP.\n"
                    "`castsim run` runs the paper's flexible cast with the converged, physically damped line;\n"
                    "`castsim COMMAND --help` tells more of each command. A command that writes\n"
                    "a file takes it as -o/--out FILE (one that writes a directory: -o/--out-dir DIR).")
    parser.add_argument("--version", action=_VersionAction)
    # the commands are listed by group in the epilog (argparse lists subcommands in one list)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", help=argparse.SUPPRESS, prog="castsim")
    chosen = _selected(argv)
    done: set[Callable[[object], None]] = set()
    for name, (help_text, register) in COMMANDS.items():
        if name == chosen and register not in done:
            try:
                register(sub)
                done.add(register)
                continue
            except Exception as exc:  # a missing or broken piece: say so, keep the rest
                p = sub.add_parser(name, help=help_text, description=help_text)
                p.add_argument("rest", nargs=argparse.REMAINDER)
                p.set_defaults(func=_unavailable(name, exc))
                continue
        if name in sub.choices:
            continue
        p = sub.add_parser(name, help=help_text, description=help_text, add_help=False)
        p.add_argument("rest", nargs=argparse.REMAINDER)
        p.set_defaults(func=None)
    return parser


def console_main() -> None:
    """The ``castsim`` console script and ``python -m castsim``: `main`, then end the
    process at once (`castsim._exit.exit_now`: the interpreter's teardown of zenoh and
    numpy took ~0.2 s after a `castsim run` had finished). Library callers use `main`."""
    from castsim import _profile
    from castsim._exit import exit_now

    _profile.start_from_env()  # CASTSIM_PROFILE=DIR: profiles for benchmarks/report_profile.py
    exit_now(main())


def run_command(command: str, argv: Sequence[str] | None = None) -> int:
    """``python -m castsim.services.<x>`` = ``castsim <command>`` (the same parser and help);
    ``argv`` defaults to this process's arguments."""
    return main([command, *(sys.argv[1:] if argv is None else argv)])


def main(argv: Sequence[str] | None = None) -> int:
    """``castsim ...``: the exit code of the command (`EXIT_BROKEN_PIPE` when its output
    went to a pipe that was closed, e.g. ``castsim --help | head -1``)."""
    try:
        return _main(argv)
    except BrokenPipeError:
        return _broken_pipe()
    except SystemExit as exc:  # argparse's exit (--help, usage error): keep its code
        if isinstance(exc.__context__, BrokenPipeError):
            return _broken_pipe()
        raise


EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE, what a shell reports for a tool stopped by a closed pipe


def _broken_pipe() -> int:
    # The reader went away (`| head`): no traceback, and none at interpreter exit either,
    # when Python flushes what is left of stdout into the closed pipe.
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass
    return EXIT_BROKEN_PIPE


def _main(argv: Sequence[str] | None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    try:
        args = parser.parse_args(argv)
    except SystemExit:  # --help, --version, usage errors: flush here, inside the guard
        sys.stdout.flush()
        raise
    func = getattr(args, "func", None)
    if args.command is None:
        parser.print_usage(sys.stderr)
        print("castsim: error: a COMMAND is required (try `castsim run` or `castsim --help`)",
              file=sys.stderr)
        return 2
    if func is None:  # a placeholder: should not happen, the chosen command is real
        parser.error(f"cannot run {args.command!r}")
    from castsim.errors import CastsimError, exit_code

    try:
        code = int(func(args) or 0)
    except KeyboardInterrupt:
        print(f"castsim {args.command}: interrupted", file=sys.stderr)
        return 130
    except CastsimError as exc:  # a command that let its error through: the family decides
        print(f"castsim {args.command}: error: {exc}", file=sys.stderr)
        return exit_code(exc)
    sys.stdout.flush()  # a closed pipe shows here, inside the guard, not at interpreter exit
    return code


if __name__ == "__main__":
    sys.exit(main())
