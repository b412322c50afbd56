"""``castsim inspect`` / ``plot`` / ``compare`` / ``export-foxglove`` / ``recover`` /
``animate`` / ``export-csv`` (registered by `add_parsers`; each sets ``func=handler``
with ``handler(args) -> int``).

Exit codes: 0 success; 1 a file they cannot trust or use — unreadable, not MCAP, not
finalized, damaged (any CRC or record), without messages or cast data, a Foxglove export
given to plot/compare/export-foxglove, nothing recovered — named with what is wrong in
one line on stderr (`problem`); 2 usage errors and refused outputs (an existing file
without ``-f/--force``, an unwritable path, an image type matplotlib cannot write),
checked before any work. A finalized recording of a failed run is used and marked.
A file past a cap of `castsim.recorder.bounds` (sizes, records, channels, TOML depth) is
refused naming the cap (exit 1); anything else a file's content makes a view fail on is
one line naming the file (`guarded`); what is printed from a file has its control
characters escaped (`say`).
"""
from __future__ import annotations

import argparse
import builtins
import json
import logging
import math
import os
import sys
import warnings
from pathlib import Path
from typing import Any, Callable

from castsim.outputs import OutputRefused, check_output
from castsim.services.argtypes import add_output, float_in, outputs
from castsim.services.argtypes import positive_int as _positive_int

from castsim.recorder.bounds import printable
from castsim.recorder.errors import RecorderError
from castsim.recorder.reader import Recording

from .compare_table import compare_values, format_compare, split_labels
from .framing import FOLLOW, FOLLOW_BEHIND, ZOOM_MAX
from .inspect import catalogue, format_inspect


def say(*args: Any, file: Any = None, **kw: Any) -> None:
    """`print` with control characters escaped (`bounds.printable`): names, metadata and
    messages come from a file, whose ANSI escapes must not reach the terminal."""
    builtins.print(*(printable(str(a)) for a in args), file=file, **kw)


def guarded(command: str, handler: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """``handler`` answering any failure on a file's content with one line, exit 1.

    A recording is data from anywhere: what the views did not foresee in it (a
    RecursionError, an overflow, an array of an odd shape) names the file and the
    problem instead of ending in a traceback. Numeric warnings on such data are
    silenced: the figures show what there is."""
    def run(args: argparse.Namespace) -> int:
        outputs(args)  # a missing output is a usage error before a missing input is looked for
        files = getattr(args, "files", None) or [getattr(args, "file", "?")]
        # compare --ensemble takes scenario names too: its own loader names a missing one
        missing = None if getattr(args, "ensemble", None) is not None else \
            next((f for f in files if not os.path.lexists(f)), None)
        if missing is not None:  # a usage error (exit 2), not a bad file
            say(f"castsim {command}: error: {missing}: no such file", file=sys.stderr)
            return 2
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                warnings.simplefilter("ignore", UserWarning)
                return handler(args)
        except RecorderError as exc:
            say(f"castsim {command}: error: {exc}", file=sys.stderr)
        except (KeyboardInterrupt, SystemExit, BrokenPipeError, SyntaxError, ImportError):
            raise  # not the file's doing
        except Exception as exc:  # noqa: BLE001 - see the docstring
            why = f"{type(exc).__name__}: {exc}"[:300]
            say(f"castsim {command}: error: {', '.join(map(str, files))}: cannot be used ({why})",
                file=sys.stderr)
        return 1

    run.__doc__ = handler.__doc__
    return run


def open_recording(path: str, run: str | None = None) -> Recording:
    """`Recording.open` for the commands: they print one clear line per problem, so the
    reader's log warnings (which would repeat it) go nowhere."""
    logging.getLogger("castsim.recorder").addHandler(logging.NullHandler())
    return Recording.open(path, run=run)


CAST_SUFFIXES = ("rod/tip", "line/diagnostics", "line/shape", "rod/shape", "line/tip_force")


def problem(rec: Recording, command: str) -> str | None:
    """Why ``castsim <command>`` cannot use ``rec`` (one line naming the file), or None.

    Refused: a Foxglove export; a file that is not finalized or is damaged (`castsim
    recover` writes its intact part to a new file, which can be used); a recording
    without any castsim message of its run or (plot/compare/export-foxglove) without
    cast data. A finalized recording of a failed run is usable (marked as failed)."""
    p = rec.path
    if rec.kind == "foxglove":
        return (f"{p} is a Foxglove export (JSON channels written by castsim export-foxglove), not a "
                f"castsim recording; give castsim {command} the recording it was made from")
    if rec.recovery is not None:
        why = "damaged" if rec.recovery.damaged else "not finalized (recorder killed, or its disk full)"
        return (f"{p} is {why}: {rec.recovery.describe()}; `castsim recover {p} -o FIXED.mcap` writes "
                f"its intact messages to a finalized copy")
    if rec.message_count == 0:
        return f"{p} holds no messages ({len(rec.keys())} channels, all empty)"
    if command == "inspect":
        return None
    if rec.run is None or not any(k.startswith(f"castsim/{rec.run}/") and rec.count(k) for k in rec.keys()):
        return f"{p} holds no castsim messages (keys: {', '.join(rec.keys()[:5]) or '-'})"
    if not any(rec.has(sfx) and rec.count(rec.key(sfx)) > rec.undecodable(rec.key(sfx)) for sfx in CAST_SUFFIXES):
        return (f"{p} holds no cast data of run {rec.run!r} (none of {', '.join(CAST_SUFFIXES)}); "
                f"nothing to {command}")
    return None


def check_image(out: str, force: bool, flag: str = "--out") -> None:
    """`check_output` plus a file type matplotlib writes (by the suffix), before any work."""
    check_output(out, force=force, flag=flag)
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    kinds = FigureCanvasAgg.get_supported_filetypes()
    suffix = Path(out).suffix.lower().lstrip(".")
    if suffix not in kinds:
        raise OutputRefused(out, flag, f"unknown image type {('.' + suffix) if suffix else '(no suffix)'}; "
                                       f"use one of {', '.join('.' + k for k in sorted(kinds))}")


def _failure_note(command: str, rec: Recording) -> None:
    if rec.failure:
        say(f"castsim {command}: note: {rec.path} records a run that did not complete ({rec.failure}); "
              f"its figures are marked as such", file=sys.stderr)


def inspect_handler(args: argparse.Namespace) -> int:
    try:
        rec = open_recording(args.file)
    except RecorderError as exc:
        say(f"castsim inspect: {exc}", file=sys.stderr)
        return 1
    why = problem(rec, "inspect")
    if args.json:
        doc: dict[str, Any] = catalogue(rec)
        for ch in doc["channels"]:
            ch["undecodable"] = rec.undecodable(ch["key"]) if ch["encoding"] == "msgpack" else None
        doc["scenario"] = {"name": rec.scenario_name, "toml": rec.scenario_toml}
        doc["problem"] = why if rec.kind != "foxglove" else None
        say(json.dumps(doc, indent=2))
    else:
        say(format_inspect(rec, scenario=args.scenario))
    # A Foxglove export is a sound file to list; what cannot be trusted complete is an error.
    if why is not None and rec.kind != "foxglove":
        say(f"castsim inspect: error: {why}", file=sys.stderr)
        return 1
    return 0


def plot_handler(args: argparse.Namespace) -> int:
    from .plots import parse_times, plot_cast

    out = args.out if args.out is not None else str(Path(args.file).with_suffix(".png"))
    try:
        if args.times:
            parse_times(args.times)
        check_image(out, args.force)
    except OutputRefused as exc:
        say(f"castsim plot: error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        say(f"castsim plot: error: {exc}", file=sys.stderr)
        return 1
    try:
        times = parse_times(args.times) if args.times else None
        rec = open_recording(args.file)
        why = problem(rec, "plot")
        if why is not None:
            raise RecorderError(why)
        _failure_note("plot", rec)
        path = plot_cast(rec, out, times)
    except (RecorderError, ValueError) as exc:
        say(f"castsim plot: error: {exc}", file=sys.stderr)
        return 1
    say(f"wrote {path}")
    return 0


def compare_problem(rec: Recording) -> str | None:
    """Why compare cannot show ``rec``; a failed run without cast data is still shown
    (as failed, its metrics empty), unlike plot."""
    if rec.failure and rec.kind == "castsim" and rec.recovery is None and rec.message_count:
        return None
    return problem(rec, "compare")


def ensemble_options(args: argparse.Namespace) -> list[str]:
    from castsim.services.cli.ensemble import given_without_ensemble
    return given_without_ensemble(args.parser, args) if getattr(args, "parser", None) else []


def compare_handler(args: argparse.Namespace) -> int:
    from .plots import plot_compare
    from .scenario_diff import format_diff, parse_scenario, run_labels, scenario_diff

    if args.ensemble is not None:  # the FILEs are scenarios: castsim.services.cli.ensemble
        from castsim.services.cli import ensemble
        return ensemble.main(args)
    extra = ensemble_options(args)
    if extra:
        say(f"castsim compare: error: {', '.join(extra)} need --ensemble N (the FILEs are then scenarios)",
            file=sys.stderr)
        return 2
    if args.out is None:  # a picture only when asked (a second compare is not refused for it)
        args.out = ""
    files = list(args.files)
    if args.out != "":
        try:
            check_image(args.out, args.force)
        except OutputRefused as exc:
            say(f"castsim compare: error: {exc}", file=sys.stderr)
            return 2
    try:
        given = split_labels(args.labels, len(files)) if args.labels is not None else None
    except ValueError as exc:
        say(f"castsim compare: error: {exc}", file=sys.stderr)
        return 2
    try:
        recs = [open_recording(f) for f in files]
        for r in recs:
            why = compare_problem(r)
            if why is not None:
                raise RecorderError(why)
    except RecorderError as exc:
        say(f"castsim compare: error: {exc}", file=sys.stderr)
        return 1
    names = [r.path.stem for r in recs]
    if len(set(names)) != len(names):
        names = [str(r.path) for r in recs]
    diff = scenario_diff([parse_scenario(r.scenario_toml) for r in recs])
    labels = given if given is not None else run_labels(diff, names)
    # a failed run's figures are marked in every output: column label, JSON, plot legend
    failed = [r.failure is not None for r in recs]
    marked = [f"{lab} (FAILED)" if bad else lab for lab, bad in zip(labels, failed)]
    for r in recs:
        _failure_note("compare", r)
    figs = [compare_values(r) for r in recs]
    if args.json:
        from .scenario_diff import format_value

        doc = {"runs": [{"label": lab, "file": str(r.path), "ending": r.ending, "failed": bad,
                         "metrics": {k: (v if math.isfinite(v) else None) for k, v in f.items()}}
                        for lab, r, bad, f in zip(labels, recs, failed, figs)],
               "scenario_diff": {k: [format_value(v) for v in vals] for k, vals in diff.items()}}
        say(json.dumps(doc, indent=2))
    else:
        missing = [lab for lab, r in zip(labels, recs) if r.scenario_toml is None]
        for line in format_diff(diff, labels):
            say(line)
        if missing:
            say(f"  (no scenario recorded in: {', '.join(missing)})")
        say()
        say(format_compare(labels, figs, failed=failed))
        for lab, r in zip(marked, recs):
            if r.failure:
                say(f"{lab}: the run did not complete ({r.failure}); its figures cover what was recorded")
    if args.out != "":
        path = plot_compare(recs, marked, args.out)
        if not args.json:
            say(f"wrote {path}")
    return 0


def _refuse_copy_out(command: str, args: argparse.Namespace) -> int:
    """2 (the reason printed) when OUT.mcap may not be written —
    IN.mcap itself, or refused by `check_output` — else 0."""
    outputs(args)
    src, out = Path(args.file), Path(args.out)
    if src.exists() and out.exists() and src.samefile(out):
        say(f"castsim {command}: error: --out must differ from IN.mcap ({out})", file=sys.stderr)
        return 2
    try:
        check_output(args.out, force=args.force, flag="--out")
    except OutputRefused as exc:
        say(f"castsim {command}: error: {exc}", file=sys.stderr)
        return 2
    return 0


def export_foxglove_handler(args: argparse.Namespace) -> int:
    from .foxglove import export_foxglove

    from .foxglove_layout import layout_path, write_layout

    refused = _refuse_copy_out("export-foxglove", args)
    if refused:
        return refused
    layout = None if args.no_layout else (args.layout or str(layout_path(args.out)))
    if layout is not None:
        try:
            check_output(layout, force=args.force, flag="--layout")
        except OutputRefused as exc:
            say(f"castsim export-foxglove: error: {exc}", file=sys.stderr)
            return 2
    try:
        rec = open_recording(args.file, run=args.run)
        why = problem(rec, "export-foxglove")
        if why is not None:
            raise RecorderError(why)
        _failure_note("export-foxglove", rec)
        result = export_foxglove(rec, args.out, every=args.every, run=args.run)
        written = write_layout(layout) if layout is not None else None
    except RecorderError as exc:
        say(f"castsim export-foxglove: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        say(f"castsim export-foxglove: error: --layout: cannot write {layout}: {exc}", file=sys.stderr)
        return 1
    say(result.describe())
    if written is not None:
        say(f"wrote {written}: a Foxglove layout (3D scene, line speeds, tip force); "
              f"import it in Foxglove: Layouts -> Import from file")
    return 0


def animate_handler(args: argparse.Namespace) -> int:
    from .animate import FORMATS, AnimateError, animate, default_suffix, ffmpeg_available

    out = args.out if args.out is not None else str(Path(args.file).with_suffix(default_suffix()))
    try:
        check_output(out, force=args.force, flag="--out")
        suffix = Path(out).suffix.lower()
        if suffix not in FORMATS:
            raise OutputRefused(out, "--out", f"must end in {' or '.join(FORMATS)} (animated GIF or MP4)")
        if suffix == ".mp4" and not ffmpeg_available():
            raise OutputRefused(out, "--out", "MP4 needs ffmpeg on PATH (not found); write a .gif instead")
    except OutputRefused as exc:
        say(f"castsim animate: error: {exc}", file=sys.stderr)
        return 2
    try:
        rec = open_recording(args.file)
        why = problem(rec, "animate")
        if why is not None:
            raise RecorderError(why)
        _failure_note("animate", rec)
        tty = sys.stderr.isatty() and not args.quiet

        def progress(i: int, n: int) -> None:
            if tty and (i == n or i % 10 == 0):
                builtins.print(f"\rcastsim animate: frame {i}/{n}", end="\n" if i == n else "", file=sys.stderr, flush=True)

        from .plots import run_title

        path, n = animate(rec, out, fps=args.fps, every=args.every, dpi=args.dpi, title=run_title(rec),
                          progress=progress, follow=args.follow, zoom=args.zoom)
    except (RecorderError, AnimateError) as exc:
        say(f"castsim animate: error: {exc}", file=sys.stderr)
        return 1
    say(f"wrote {path}: {n} frames at {args.fps:g} fps")
    return 0


def export_csv_handler(args: argparse.Namespace) -> int:
    from .export_csv import check_targets, export_csv

    outputs(args)
    try:
        rec = open_recording(args.file, run=args.run)
        why = problem(rec, "export-csv")
        if why is not None:
            raise RecorderError(why)
    except RecorderError as exc:
        say(f"castsim export-csv: error: {exc}", file=sys.stderr)
        return 1
    try:
        check_targets(rec, args.dir, args.force)
    except OutputRefused as exc:
        say(f"castsim export-csv: error: {exc}", file=sys.stderr)
        return 2
    _failure_note("export-csv", rec)
    try:
        result = export_csv(rec, args.dir, force=args.force)
    except RecorderError as exc:
        say(f"castsim export-csv: error: {exc}", file=sys.stderr)
        return 1
    say(result.describe())
    return 0


def recover_handler(args: argparse.Namespace) -> int:
    from castsim.recorder.recover import recover

    refused = _refuse_copy_out("recover", args)
    if refused:
        return refused
    try:
        result = recover(args.file, args.out, compression=args.compression)
    except RecorderError as exc:  # NothingRecoveredError included
        say(f"castsim recover: {exc}", file=sys.stderr)
        return 1
    say(result.describe())
    return 0


COMMAND_NAMES = ("inspect", "plot", "compare", "export-foxglove", "recover", "animate", "export-csv")


def add_parsers(subparsers: Any) -> None:
    """Register inspect, plot, compare, export-foxglove and recover on an argparse
    subparsers object. A name that is already registered there (e.g. a lazy
    placeholder) is left alone."""
    taken = set(getattr(subparsers, "choices", None) or ())
    adders = (_add_inspect, _add_plot, _add_compare, _add_export_foxglove, _add_recover, _add_animate,
              _add_export_csv)
    for name, add in zip(COMMAND_NAMES, adders):
        if name not in taken:
            add(subparsers)


def _add_inspect(subparsers: Any) -> None:
    p = subparsers.add_parser("inspect", help="list a recording's channels, counts, time span, metadata, scenario")
    p.add_argument("file", metavar="FILE.mcap")
    p.add_argument("--json", action="store_true", help="one JSON object instead of text")
    p.add_argument("--scenario", action="store_true",
                   help="also print the recorded scenario TOML, the rest as TOML comments: the output is a scenario file")
    p.set_defaults(func=guarded("inspect", inspect_handler))


def _add_plot(subparsers: Any) -> None:
    p = subparsers.add_parser("plot", help="plot a recorded cast to PNG")
    p.add_argument("file", metavar="FILE.mcap")
    p.add_argument("-o", "--out", default=None, metavar="PNG", help="output image (default: FILE.png)")
    p.add_argument("--times", default=None, metavar="T1,T2,...",
                   help="snapshot sim times in s (default: six spread over the recorded shapes)")
    _add_force(p)
    p.set_defaults(func=guarded("plot", plot_handler))


class _AtLeastTwo(argparse.Action):
    """nargs="+" with a minimum of two (a usage error, exit 2, for one)."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        if len(values) < 2:
            parser.error(f"compare needs at least two recordings or scenarios (got {len(values)})")
        setattr(namespace, self.dest, values)


def _add_compare(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "compare", help="compare recorded casts (two or more): scenario diff, metrics table, plot (--out)",
        description="Compare two or more recordings: the keys in which their scenarios differ "
                    "(printed first; each run is labelled by its differing values, or by file "
                    "name when the scenarios are the same), a table of the cast's metrics (one "
                    "column per recording, with the change against the first: relative, a time's in ms) and, with --out, an "
                    "overlay figure. A recording of a failed run is shown, marked FAILED. With "
                    "--ensemble N the FILEs are scenarios, each cast under the same N input sets: "
                    "bands, paired differences and verdicts.")
    p.add_argument("files", nargs="+", action=_AtLeastTwo, metavar="FILE",
                   help="two or more recordings (with --ensemble: scenarios, names or TOML files); the first "
                        "is the reference for the relative changes")
    p.add_argument("-o", "--out", default=None, metavar="PNG",
                   help="write the overlay figure of the recordings to PNG (default: none)")
    p.add_argument("--labels", default=None, metavar="A,B,...",
                   help="one label per recording, comma-separated (default: from the scenario diff)")
    p.add_argument("--json", action="store_true",
                   help="print the runs (label, file, ending, metrics) and the scenario diff as JSON")
    _add_force(p)
    from castsim.services.cli import ensemble
    ensemble.add_arguments(p)
    p.set_defaults(func=guarded("compare", compare_handler), parser=p)


def _add_force(p: argparse.ArgumentParser) -> None:
    p.add_argument("-f", "--force", action="store_true",
                   help="overwrite the output file if it exists (default: refuse, exit 2)")


def _add_export_foxglove(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "export-foxglove", help="write a Foxglove-ready MCAP (JSON channels, foxglove.SceneUpdate)",
        description="Write a new MCAP with JSON-encoded channels for Foxglove: /castsim/scene "
                    "(foxglove.SceneUpdate: rod and line as line strips; castsim x forward, "
                    "y up -> Foxglove x, z) and numeric series for the Plot panel "
                    "(e.g. /castsim/rod/tip.vel.x). Log time = sim time.")
    p.add_argument("file", metavar="IN.mcap")
    add_output(p, "OUT.mcap", "the Foxglove MCAP to write (required; the older positional OUT.mcap "
                              "still works, deprecated)")
    p.add_argument("--every", type=_positive_int, default=1, metavar="N",
                   help="keep every Nth shape snapshot in the scene (default 1: all)")
    p.add_argument("--run", default=None, help="run id of a multi-run recording")
    p.add_argument("--layout", default=None, metavar="LAYOUT.json",
                   help="where to write the Foxglove layout (3D scene, line speeds, tip force; "
                        "default: OUT.layout.json next to --out)")
    p.add_argument("--no-layout", action="store_true", help="write no layout file")
    _add_force(p)
    p.set_defaults(func=guarded("export-foxglove", export_foxglove_handler))


_fps = float_in(0.0, 120.0, "frames/s")


def _dpi(text: str) -> int:
    n = _positive_int(text)
    if not 10 <= n <= 600:
        raise argparse.ArgumentTypeError(f"{n} must be in [10, 600]")
    return n


def _add_animate(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "animate", help="animate a recorded cast to GIF or MP4 (rod, line, time stamp, fly trail)",
        description="Animate a recording: the rod and line of each recorded shape snapshot at equal "
                    "aspect, the sim time, the fly's trail and the ground (environment.ground of the recorded "
                    "scenario), in fixed axes or following the loop (--follow loop), magnified by --zoom. MP4 needs ffmpeg on PATH; "
                    "GIF is written with Pillow (a matplotlib dependency). Frames: one per line "
                    "snapshot, every Nth with --every.")
    p.add_argument("file", metavar="FILE.mcap")
    p.add_argument("-o", "--out", default=None, metavar="OUT.gif|OUT.mp4",
                   help="output (default: FILE.mp4 when ffmpeg is on PATH, else FILE.gif)")
    p.add_argument("--fps", type=_fps, default=20.0, help="frames per second of the output (default 20)")
    p.add_argument("--every", type=_positive_int, default=1, metavar="N",
                   help="use every Nth recorded snapshot as a frame (default 1: all)")
    p.add_argument("--dpi", type=_dpi, default=80, help="resolution, dots per inch of a 10-inch-wide frame "
                                                        "(default 80: 800 px wide)")
    p.add_argument("--follow", choices=FOLLOW, default="none",
                   help="none (default): fixed axes over the whole cast, the ground in view; loop: axes that "
                        f"follow the line's front each frame (the nodes within {FOLLOW_BEHIND:g} m behind it, as castsim view's "
                        "loop panel)")
    p.add_argument("--zoom", type=float_in(0.0, ZOOM_MAX, "times"), default=1.0, metavar="Z",
                   help=f"magnify the view Z times about its centre (default 1; in (0, {ZOOM_MAX:g}]: below 1 zooms out)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress line")
    _add_force(p)
    p.set_defaults(func=guarded("animate", animate_handler))


def _add_export_csv(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "export-csv", help="write a recording's tip, tip force, line diagnostics and shapes as tidy CSV",
        description="Write tidy CSV files into -o DIR (created when missing): tip.csv, tip_force.csv, "
                    "line_diagnostics.csv, status.csv, rod_shape.csv, line_shape.csv (shapes in long "
                    "format: t_s, window, node, x_m, y_m). One header row, SI units in the column "
                    "names, committed windows only. Existing files are refused without -f.")
    p.add_argument("file", metavar="FILE.mcap")
    add_output(p, "DIR", "the directory to write the CSV files into (required; created when missing; the "
                         "older positional DIR still works, deprecated)", dest="dir", directory=True)
    p.add_argument("--run", default=None, help="run id of a multi-run recording")
    _add_force(p)
    p.set_defaults(func=guarded("export-csv", export_csv_handler))


def _add_recover(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "recover", help="write a finalized copy of an unfinalized (killed) recording",
        description="Read a recording that was never finalized (recorder killed) and write "
                    "a finalized copy of every complete chunk's messages, channels, schemas "
                    "and metadata. Exit 0 when something was recovered, 1 when nothing.")
    p.add_argument("file", metavar="IN.mcap")
    add_output(p, "OUT.mcap", "the finalized copy to write (required; the older positional OUT.mcap "
                              "still works, deprecated)")
    p.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd",
                   help="chunk compression of the copy (default zstd)")
    _add_force(p)
    p.set_defaults(func=guarded("recover", recover_handler))


def main(argv: list[str] | None = None) -> int:
    """``python -m castsim.recorder [record|inspect|plot|compare|export-foxglove|recover] ...``
    (default: record)."""
    from castsim.recorder import service

    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="python -m castsim.recorder", description="castsim recorder")
    sub = parser.add_subparsers(dest="command")
    service.add_parser(sub)
    add_parsers(sub)
    if not argv or argv[0] not in ("record", *COMMAND_NAMES, "-h", "--help"):
        argv = ["record", *argv]
    args = parser.parse_args(argv)
    return int(args.func(args))
