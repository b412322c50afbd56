"""``castsim view``: recorded casts as one interactive, self-contained HTML page.

    castsim view A.mcap [B.mcap ...] -o cast.html [--fps F] [--labels a,b] [-f]

Writes one HTML file (Plotly, plotly.js embedded: it opens offline) with rod and line of
every recording animated on a time slider (play/pause), a view that follows the loop, the
rod-tip and fly speeds against time (with the measured Cast #1's tip speeds for a ``cast1``
recording), and `castsim compare`'s metrics table, headed by how each run ended and
whether its metrics are converged. Frames are taken at ``--fps`` per simulated second
(default 30). The page is built by `castsim.views.html_view`; plotly is the ``view`` extra.
"""
from __future__ import annotations

import argparse
import sys

from castsim.errors import SetupError
from castsim.services.argtypes import float_in

__all__ = ["add_arguments", "main", "HELP", "EPILOG"]

HELP = "recorded casts as one interactive HTML page (Plotly, offline): slider, loop view, speeds, metrics"
EPILOG = ("The page: rod and line of every recording on a time slider (play/pause), a view that follows "
          "the loop, rod-tip and fly speed against time (the measured Cast #1 tip speeds on a cast1 recording), "
          "compare's metrics table headed by each run's ending and whether its metrics are converged. Only the "
          "shape frames are subsampled (--fps); curves and table use every recorded value. "
          "Needs plotly: pip install 'castsim[view]'. Exit code: 0 written, 1 a recording that cannot be "
          "used, 2 usage errors, an existing output without -f, plotly missing.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("files", nargs="+", metavar="FILE.mcap", help="one or more castsim recordings, overlaid")
    p.add_argument("-o", "--out", required=True, metavar="FILE.html", help="the HTML page to write")
    p.add_argument("--fps", type=float_in(0.0, 1000.0, "frames per simulated second"), default=30.0, metavar="F",
                   help="animation frames per simulated second (default 30; a 1 s cast: 30 frames, ≈ 5 MB)")
    p.add_argument("--labels", default=None, metavar="A,B,...",
                   help="one label per recording, comma-separated (default: file name, and scenario name)")
    p.add_argument("-f", "--force", action="store_true", help="overwrite the output")


def _labels(args: argparse.Namespace, recs) -> list[str]:
    if args.labels is not None:
        from castsim.views.compare_table import split_labels

        return split_labels(args.labels, len(recs))
    stems = [r.path.stem for r in recs]
    names = stems if len(set(stems)) == len(stems) else [str(r.path) for r in recs]
    return [f"{n} ({r.scenario_name})" if r.scenario_name and r.scenario_name != n else n
            for n, r in zip(names, recs)]


def main(args: argparse.Namespace) -> int:
    from castsim.outputs import OutputRefused, check_output
    from castsim.views.cli import guarded, say

    try:
        from castsim.views import html_view

        html_view.require_plotly()
        out = check_output(args.out, force=args.force, flag="--out")
        if out.suffix.lower() not in (".html", ".htm"):
            raise OutputRefused(out, "--out", "give a .html file name")
    except SetupError as exc:
        say(f"castsim view: error: {exc}", file=sys.stderr)
        return 2
    return guarded("view", lambda a: _write(a, out))(args)


def _write(args: argparse.Namespace, out) -> int:
    from castsim.recorder.errors import RecorderError
    from castsim.views import html_view
    from castsim.views.cli import compare_problem, open_recording, say

    recs = [open_recording(f) for f in args.files]
    for r in recs:
        why = compare_problem(r)
        if why is not None:
            raise RecorderError(why)
    try:
        labels = _labels(args, recs)
    except ValueError as exc:
        say(f"castsim view: error: {exc}", file=sys.stderr)
        return 2
    casts = [html_view.cast_data(r, lab) for r, lab in zip(recs, labels)]
    try:
        fig = html_view.build_figure(casts, fps=args.fps)
    except SetupError as exc:
        say(f"castsim view: error: {exc}", file=sys.stderr)
        return 2
    path = html_view.write_html(fig, out)
    frames = len(fig.frames)
    say(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB, {frames} frames at {args.fps:g} per simulated s, "
        f"{len(casts)} recording{'s' if len(casts) != 1 else ''})")
    return 0
