"""``castsim sensitivity``: which unmeasured input matters, per metric (Morris method, SALib).

    castsim sensitivity [SCENARIO] [--trajectories R] [--levels L] [--seed S]
        [--inputs NAME,...|all] [--set KEY=VALUE] [--duration S] [--parallel N]
        [--out-dir DIR] [-f] [--timeout S] [--json] [--quiet]

Casts the scenario at the (inputs + 1) × R points of SALib's Morris design over the inputs'
plausible ranges (`castsim.services.designer.sensitivity`; the inputs and their application
as ``castsim compare --ensemble``'s, `castsim.services.designer.ensemble`), each one ``castsim
run --in-process`` child, and prints per metric the inputs ranked by μ* (the mean |change of
the metric| across an input's whole range) with σ, then an overall ranking: what to measure
first. Needs SALib (``pip install 'castsim[uq]'``). Exit code 0, 1 when a cast failed, 2 for
invalid arguments (SALib missing included).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import tempfile
import time
from pathlib import Path
from typing import Any

from castsim.errors import CastsimError, ScenarioError, SetupError, exit_code
from castsim.services.argtypes import positive_int as _positive_int

__all__ = ["add_arguments", "main", "HELP", "EPILOG"]

HELP = "rank the unmeasured inputs per metric (Morris elementary effects over their plausible ranges)"
EPILOG = "Exit code: 0 done, 1 a cast failed, 2 invalid scenario/arguments (or SALib missing), 130 interrupted."


def _levels(text: str) -> int:
    n = _positive_int(text)
    if n < 2 or n % 2:
        raise argparse.ArgumentTypeError(f"--levels must be an even number >= 2, got {n}")
    return n


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", nargs="?", default=None, metavar="SCENARIO",
                   help="a shipped scenario name or a TOML file (default: flexible)")
    p.add_argument("--trajectories", type=_positive_int, default=4, metavar="R",
                   help="Morris trajectories (default 4): (inputs + 1) x R casts")
    p.add_argument("--levels", type=_levels, default=4, metavar="L", help="grid levels per input (even; default 4)")
    p.add_argument("--seed", type=int, default=0, help="the design's seed (default 0; in the JSON)")
    p.add_argument("--inputs", default=None, metavar="NAME,...",
                   help="the inputs (default: every input with a scenario key but the regularisers and "
                        "line.leader_eta, as ensembles; 'all' adds them)")
    from castsim.services.cli.ensemble import add_cast_options
    add_cast_options(p, "cast")
    p.add_argument("-f", "--force", action="store_true", help="overwrite recordings in --out-dir")
    p.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")


def main(args: argparse.Namespace) -> int:
    from castsim.services.analysis.converge import resolution_note
    from castsim.services.analysis.metrics import METRICS
    from castsim.services.analysis.summary import json_safe
    from castsim.services.cli.ensemble import _inputs, reporting, run_casts, set_overrides
    from castsim.services.designer import ensemble as ens
    from castsim.services.designer import sensitivity as sa
    from castsim.services.scenario import load_scenario
    from castsim.services.sweep.cases import Case, check_outputs

    fail, say, common = reporting("sensitivity", args)
    try:
        try:
            sa.require_salib()
        except ImportError as exc:
            raise SetupError(str(exc)) from None
        names = _inputs(args.inputs)
        sc = load_scenario(args.scenario).with_overrides(common)
        u = sa.design(names, args.trajectories, levels=args.levels, seed=args.seed)
        points = ens.to_ranges(names, u)
        sets, held = set_overrides(sc, names, points, "point")
    except ScenarioError as exc:
        return fail(str(exc), exit_code(exc), file=exc.path, key=exc.key)
    except CastsimError as exc:
        return fail(str(exc), exit_code(exc))
    tmp = tempfile.TemporaryDirectory(prefix="castsim-sensitivity-") if args.out_dir is None else None
    out_dir = Path(tmp.name if tmp is not None else args.out_dir)
    prefix = f"sensitivity-{os.getpid()}"
    cases = [Case(i, {**common, **ov}, f"{prefix}-{i}", out_dir / f"point-{i}.mcap", f"point {i}")
             for i, ov in enumerate(sets)]
    start = time.monotonic()
    try:
        check_outputs(out_dir, [c.out for c in cases], force=args.force)
        out_dir.mkdir(parents=True, exist_ok=True)
        say(f"Morris, {args.trajectories} trajectories x {len(names) + 1} points ({', '.join(names)}): "
            f"{len(cases)} casts, {args.parallel} at once")
        args.engine, args.scheduler = "local", None
        scenario = args.scenario or "flexible"
        run_casts(cases, [scenario] * len(cases), [sc] * len(cases), args, say)
    except KeyboardInterrupt:
        return fail("interrupted (the running casts were stopped)", 130)
    except CastsimError as exc:
        return fail(str(exc), exit_code(exc))
    except OSError as exc:
        return fail(f"--out-dir {out_dir}: {exc}", 2)
    finally:
        if tmp is not None:
            tmp.cleanup()
    failed = [c.name for c in cases if c.meta.get("metrics") is None]
    by_metric: dict[str, Any] = {}
    for m in METRICS:
        y = [math.nan if c.meta.get("metrics") is None or c.meta["metrics"].get(m.name) is None
             else float(c.meta["metrics"][m.name]) for c in cases]
        by_metric[m.name] = sa.indices(names, u, y, levels=args.levels, seed=args.seed)
    ranking = {k: (None if v is None else sorted(v, key=lambda n: -v[n]["mu_star"])) for k, v in by_metric.items()}
    doc = {"ok": not failed, "scenario": sc.name, "method": "morris", "trajectories": args.trajectories,
           "levels": args.levels, "seed": args.seed, "inputs": names,
           "held": held, "points": [[float(v) for v in row] for row in points], "failed": failed,
           "indices": by_metric, "ranking": ranking, "overall": [n for n, _ in sa.overall(by_metric)],
           "convergence": "at its nominal inputs, " + resolution_note(sc)[1], "wall_time": time.monotonic() - start}
    if args.json:
        print(json.dumps(json_safe(doc)), flush=True)
    else:
        print(_format(doc), flush=True)
    return 0 if not failed else 1


def _format(doc: dict[str, Any]) -> str:
    from castsim.services.analysis.metrics import METRICS

    lines = [f"sensitivity of {doc['scenario']}: Morris, {doc['trajectories']} trajectories, {doc['levels']} levels, "
             f"seed {doc['seed']}; mu* = mean |change| across an input's whole plausible range (sigma: its spread)"]
    for m in METRICS:
        idx = doc["indices"][m.name]
        unit = f" ({m.unit})" if m.unit else ""
        if idx is None:
            lines.append(f"  {m.label.strip()}{unit}: undefined in a cast (not reached in the run, or a failed cast)")
            continue
        ranked = ", ".join(f"{n} {idx[n]['mu_star']:.3g} (sigma {idx[n]['sigma']:.2g})" for n in doc["ranking"][m.name])
        lines.append(f"  {m.label.strip()}{unit}: {ranked}")
    lines.append(f"measure first (mean of mu* / the metric's largest): {', '.join(doc['overall'])}")
    if doc["held"]:
        lines.append(f"held at the scenario's value (does not apply): {', '.join(doc['held'])}")
    lines.append(doc["convergence"])
    if doc["failed"]:
        lines.append(f"FAILED casts: {', '.join(doc['failed'])}")
    return "\n".join(lines)
