"""``castsim compare --ensemble N A.toml B.toml [C.toml ...]``: paired ensembles of designs.

    castsim compare --ensemble N SCENARIO SCENARIO [...] [--seed S] [--sampler lhs|sobol]
        [--inputs NAME,...|all] [--set KEY=VALUE] [--duration S] [--parallel N]
        [--numerical refine|none|FILE.json] [--out-dir DIR] [-f] [--labels A,B,...]
        [--plot FILE] [--json] [--quiet] [--engine local|dask [--scheduler tls://ADDR [--insecure]]]

Draws N input sets over the unmeasured inputs' ranges (`castsim.services.designer.uncertainty`;
``--inputs``, default every scenario key but the regularisers and line.leader_eta) and runs
every scenario under the same N sets: N casts per design, each one ``castsim run --in-process``
with the set as ``--set`` keys, on the sweep's engines (`castsim.services.sweep`). Per metric
it prints each design's median and 90 % band, the paired difference against the first design
with its band, and a verdict (`castsim.services.designer.ensemble.verdict`) against the
numerical error:
``--numerical refine`` (default) also runs each design's input set 0 at converge's refinement
(elements × 2, steps ÷ 2) and takes the change per metric (floored at converge's absolute
floors) as that design's error, a difference's being the sum of its two designs'; ``FILE``
reads one error for every design from ``castsim converge --json``; ``none`` judges the sign
alone. The seed, the sampler and every input set are in the JSON; each recording's scenario
and command line hold its set. Exit code 0, 1 when a cast failed, 2 for invalid arguments.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from castsim.errors import CastsimError, ScenarioError, SetupError, exit_code
from castsim.services.argtypes import key_value as _key_value
from castsim.services.argtypes import positive_int as _positive_int
from castsim.services.argtypes import positive_seconds as _positive_float

__all__ = ["add_arguments", "given_without_ensemble", "main", "run_ensemble", "add_sampling_arguments", "add_cast_options", "ensemble_size", "reporting", "set_overrides", "run_casts",
           "MAX_NUMERICAL_BYTES"]

MAX_NUMERICAL_BYTES = 1 << 20   # bytes of a --numerical converge JSON


def ensemble_size(text: str) -> int:
    n = _positive_int(text)
    if n < 2:
        raise argparse.ArgumentTypeError(f"--ensemble needs at least 2 input sets for a band, got {n}")
    return n


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ensemble options of ``castsim compare`` (they need ``--ensemble``)."""
    g = p.add_argument_group("ensemble (--ensemble N: the FILEs are scenarios, each run under the same N input sets)")
    g.add_argument("--ensemble", type=ensemble_size, default=None, metavar="N",
                   help="compare scenarios (names or TOML files) under N input sets drawn from the unmeasured "
                        "inputs' plausible ranges (`castsim scenarios show NAME` lists them): bands and verdicts")
    add_sampling_arguments(g)
    add_cast_options(g, "design")
    g.add_argument("--plot", default=None, metavar="FILE", help="draw every metric's bands and differences")
    g.add_argument("--quiet", action="store_true", help="no progress on stderr")
    g.add_argument("--engine", choices=("local", "dask"), default="local",
                   help="local (default): child processes here; dask: one task per cast (castsim sweep's engine)")
    g.add_argument("--scheduler", default=None, metavar="ADDR", help="with --engine dask: a tls:// scheduler")
    g.add_argument("--insecure", action="store_true", help="with --scheduler: allow tcp:// (warns)")


def add_sampling_arguments(g) -> None:
    """The input-set options shared by ``castsim compare --ensemble`` and ``castsim sweep --ensemble``."""
    g.add_argument("--seed", type=int, default=0, help="the sampler's seed (default 0; recorded in the JSON)")
    g.add_argument("--sampler", choices=("lhs", "sobol"), default="lhs",
                   help="lhs: Latin hypercube (default); sobol: scrambled Sobol (balanced at a power of two)")
    g.add_argument("--inputs", default=None, metavar="NAME,...",
                   help="the inputs to sample (default: every input with a scenario key but the regularisers "
                        "line.EI and line.eta and the leader's line.leader_eta, whose plausible values the shipped "
                        "resolution does not all converge; 'all' adds them)")
    g.add_argument("--numerical", default="refine", metavar="refine|none|FILE",
                   help="the numerical error a difference must exceed: refine (default: each design's input set 0 "
                        "also run refined as castsim converge does), a `castsim converge --json` FILE, or none")


def add_cast_options(g, what: str) -> None:
    """The cast options shared by ``castsim compare --ensemble`` and ``castsim sensitivity``:
    --set (applied to every ``what``), --duration, --parallel, --out-dir and --timeout."""
    g.add_argument("--set", dest="common", action="append", type=_key_value, default=[], metavar="KEY=VALUE",
                   help=f"a dotted scenario key applied to every {what} (repeatable)")
    g.add_argument("--duration", type=_positive_float, default=None, metavar="S", help="run.duration of every cast (s)")
    g.add_argument("--parallel", type=_positive_int, default=os.cpu_count() or 1, metavar="N",
                   help="casts at once (default: the CPU count)")
    g.add_argument("--out-dir", default=None, metavar="DIR", help="keep the recordings there (default: not kept)")
    g.add_argument("--timeout", type=_positive_float, default=None, metavar="S", help="wall-clock limit per cast (s)")


def given_without_ensemble(p: argparse.ArgumentParser, args: argparse.Namespace) -> list[str]:
    """The ensemble options given a value other than their default (they need --ensemble)."""
    return [a.option_strings[0] for g in p._action_groups if g.title and g.title.startswith("ensemble")
            for a in g._group_actions if a.dest != "ensemble" and getattr(args, a.dest, a.default) != a.default]


def _inputs(text: str | None) -> list[str]:
    from castsim.services.designer.ensemble import default_inputs, sampleable

    if text is None:
        return default_inputs()
    if text.strip() == "all":
        return sampleable()
    names = [s.strip() for s in text.split(",") if s.strip()]
    for n in names:
        if n not in sampleable():
            raise SetupError(f"--inputs: {n!r} is not a sampled input; known: {', '.join(sampleable())}")
    if not names or len(set(names)) != len(names):
        raise SetupError(f"--inputs: give distinct input names, comma-separated ({text!r})")
    return names


def _labels(args: argparse.Namespace) -> list[str]:
    files = list(args.files)
    if args.labels is not None:
        from castsim.views.compare_table import split_labels
        try:
            return split_labels(args.labels, len(files))
        except ValueError as exc:
            raise SetupError(str(exc)) from None
    stems = [Path(f).stem for f in files]
    return stems if len(set(stems)) == len(stems) else [f"{i}:{s}" for i, s in enumerate(stems)]


def _numerical_file(path: str) -> dict[str, float]:
    from castsim.services.designer.ensemble import numerical_errors

    try:
        with open(path, "rb") as fh:
            raw = fh.read(MAX_NUMERICAL_BYTES + 1)
    except OSError as exc:
        raise SetupError(f"--numerical {path}: {exc.strerror or exc}") from None
    if len(raw) > MAX_NUMERICAL_BYTES:
        raise SetupError(f"--numerical {path}: larger than {MAX_NUMERICAL_BYTES} bytes")
    try:
        return numerical_errors(json.loads(raw))
    except (ValueError, UnicodeDecodeError) as exc:
        raise SetupError(f"--numerical {path}: {exc}") from None


def _check(args: argparse.Namespace) -> None:
    if args.out not in (None, ""):
        raise SetupError("-o/--out is the recordings' overlay; with --ensemble give --plot FILE")
    if args.engine != "dask" and args.scheduler:
        raise SetupError("--scheduler needs --engine dask")
    if args.insecure and not args.scheduler:
        raise SetupError("--insecure is for a --scheduler without TLS")
    if args.engine == "dask":
        from castsim.services.sweep.dask_engine import check_scheduler, require_dask
        require_dask()
        if args.scheduler:
            warning = check_scheduler(args.scheduler, args.insecure)
            if warning:
                print(f"castsim compare: {warning}", file=sys.stderr, flush=True)
    if args.plot is not None:
        from castsim.views.cli import check_image
        check_image(args.plot, args.force, flag="--plot")


def _safe(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]", "_", label) or "_"


def reporting(command: str, args: argparse.Namespace):
    """(fail(message, code, **info) -> code, say(text), the --set/--duration keys of every cast)."""
    from castsim.services.analysis.summary import print_failure

    def fail(message: str, code: int, **info: Any) -> int:
        print_failure(command, message, as_json=args.json, **info)
        return code

    def say(text: str) -> None:
        if not args.quiet:
            print(f"castsim {command}: {text}", file=sys.stderr, flush=True)

    common = dict(args.common)
    if args.duration is not None:
        common["run.duration"] = args.duration
    return fail, say, common


def set_overrides(sc, names, rows, what: str = "input set") -> tuple[list[dict[str, float]], list[str]]:
    """Each row's ``--set`` keys on the scenario ``sc`` (`ensemble.overrides`, checked valid:
    ScenarioError naming the row) and the inputs held at the scenario's value."""
    from castsim.services.designer import ensemble as ens

    eta = ens.critical_eta(sc.rod) if "rod.braking" in names and sc.rod["model"] == "fe" \
        and sc.rod.get("braking") == "critical" else None
    per, held = [], list(names)
    for i, row in enumerate(rows):
        ov, held = ens.overrides(sc, names, row, eta)
        try:
            sc.with_overrides(ov)
        except ScenarioError as exc:
            raise ScenarioError(f"{exc} ({what} {i})", path=exc.path, key=exc.key) from None
        per.append(ov)
    return per, held


def main(args: argparse.Namespace) -> int:
    """``castsim compare --ensemble``; returns the exit code (module doc)."""
    from castsim.services.scenario import load_scenario

    fail, _, common = reporting("compare", args)
    try:
        _check(args)
        labels = _labels(args)
        designs = [load_scenario(f).with_overrides(common) for f in args.files]
    except ScenarioError as exc:
        return fail(str(exc), exit_code(exc), file=exc.path, key=exc.key)
    except CastsimError as exc:
        return fail(str(exc), exit_code(exc))

    def plot(doc: dict[str, Any]) -> str | None:
        if args.plot is None:
            return None
        from castsim.services.designer.ensemble_report import plot_bands
        return str(plot_bands(doc, args.plot))

    return run_ensemble("compare", args, labels, list(args.files), designs, [{} for _ in labels],
                        out_dir=args.out_dir, plot=plot)


def run_ensemble(command: str, args: argparse.Namespace, labels: list[str], files: list[str], designs: list,
                 fixed: list[dict[str, Any]], *, out_dir: str | None, plot, extra: dict[str, Any] | None = None,
                 text=None) -> int:
    """Run every design (``designs[d]``: scenario ``files[d]`` with ``fixed[d]`` and the common
    ``--set`` keys applied) under the same ``args.ensemble`` input sets, plus each one's set 0
    refined (``--numerical refine``); print the bands and verdicts (``--json``: the JSON object,
    else ``text(doc)`` or `format_ensemble`). ``plot(doc)`` draws them (returns the file or None);
    ``extra`` joins the JSON object. Recordings go to ``out_dir`` (None: a temporary directory).
    Returns the exit code."""
    from castsim.services.analysis.summary import json_safe
    from castsim.services.designer import ensemble as ens
    from castsim.services.sweep.cases import Case, check_outputs

    fail, say, common = reporting(command, args)
    try:
        names = _inputs(args.inputs)
        errors = None if args.numerical in ("none", "refine") else _numerical_file(args.numerical)
        sample = ens.draw(names, args.ensemble, seed=args.seed, sampler=args.sampler)
        sets, held = [], {}
        for lab, sc in zip(labels, designs):
            per, held[lab] = set_overrides(sc, names, sample)
            sets.append(per)
    except ScenarioError as exc:
        return fail(str(exc), exit_code(exc), file=exc.path, key=exc.key)
    except CastsimError as exc:
        return fail(str(exc), exit_code(exc))
    tmp = None
    if out_dir is None:
        tmp = tempfile.TemporaryDirectory(prefix="castsim-ensemble-")
        out = Path(tmp.name)
    else:
        out = Path(out_dir)
    prefix = f"ensemble-{os.getpid()}"
    cases: list[Case] = []
    design_of: list[int] = []
    for d, (lab, per) in enumerate(zip(labels, sets)):
        for i, ov in enumerate(per):
            k = len(cases)
            cases.append(Case(k, {**common, **fixed[d], **ov}, f"{prefix}-{k}", out / f"{_safe(lab)}-{i}.mcap",
                              f"{lab} set {i}"))
            design_of.append(d)
    refine_cases: list[Case] = []   # per design: input set 0 at converge's refinement
    if args.numerical == "refine":
        from castsim.services.analysis.converge import refinement
        for d, (lab, sc) in enumerate(zip(labels, designs)):
            _, changes = refinement(sc)
            k = len(cases)
            refine_cases.append(Case(k, {**common, **fixed[d], **sets[d][0], **{key: v[1] for key, v in changes.items()}},
                                     f"{prefix}-{k}", out / f"{_safe(lab)}-0-refined.mcap",
                                     f"{lab} set 0 refined (numerical error)"))
            cases.append(refine_cases[-1])
            design_of.append(d)
    try:
        check_outputs(out, [c.out for c in cases], force=args.force)
        out.mkdir(parents=True, exist_ok=True)
    except CastsimError as exc:
        return fail(str(exc), exit_code(exc))
    except OSError as exc:
        return fail(f"--out-dir {out}: {exc}", 2)
    start = time.monotonic()
    try:
        say(f"{len(labels)} designs x {args.ensemble} input sets ({args.sampler}, seed {args.seed}; "
            f"{', '.join(names)})" + (f" + {len(refine_cases)} refined for the numerical error" if refine_cases else "")
            + f": {len(cases)} casts, {args.parallel} at once")
        order = sorted(range(len(cases)), key=lambda k: cases[k] not in refine_cases)  # the longest first
        run_casts([cases[k] for k in order], [files[design_of[k]] for k in order],
                  [designs[design_of[k]] for k in order], args, say)
        values, failed = _values(cases, design_of, labels, args.ensemble)
        if refine_cases:
            errors = {}
            for d, c in enumerate(refine_cases):
                base = next(x for x, dd in zip(cases, design_of) if dd == d)  # the design's set 0
                errors[labels[d]] = _refined_errors(base, c)
                if errors[labels[d]] is None:
                    failed.append(c.name)
        elif errors is not None:  # one converge file: every design's error
            errors = {lab: errors for lab in labels}
    except KeyboardInterrupt:
        return fail("interrupted (the running casts were stopped)", 130)
    except CastsimError as exc:
        return fail(str(exc), exit_code(exc))
    finally:
        if tmp is not None:
            tmp.cleanup()
    result = ens.summarise(labels, values, errors)
    from castsim.services.analysis.converge import resolution_note
    doc = {"ok": not failed, "labels": labels, "files": files, "failed": failed,
           "sampling": {"n": args.ensemble, "seed": args.seed, "sampler": args.sampler, "inputs": names,
                        "ranges": {n: ens.RANGES[n]._asdict() for n in names},
                        "sets": [[float(v) for v in row] for row in sample],
                        "held": held, "overrides": {lab: per for lab, per in zip(labels, sets)}},
           "numerical": {"how": _how(args.numerical), "errors": errors},
           "convergence": {lab: "at its nominal inputs, " + resolution_note(sc)[1] for lab, sc in zip(labels, designs)},
           **result, "values": {name: {lab: values[lab][name] for lab in labels} for name in values[labels[0]]},
           **(extra or {}), "wall_time": time.monotonic() - start}
    try:
        drawn = plot(doc)
    except OSError as exc:
        return fail(f"--plot: cannot write {exc.filename or 'the plot'}: {exc.strerror or exc}", 1)
    if drawn is not None:
        doc["plot"] = drawn
    if args.json:
        print(json.dumps(json_safe(doc)), flush=True)
    else:
        from castsim.services.designer.ensemble_report import format_ensemble
        print((text or format_ensemble)(doc), flush=True)
    return 0 if not failed else 1


def _how(numerical: str) -> str:
    if numerical == "none":
        return "none: the verdicts are on the sign of the difference alone"
    if numerical == "refine":
        return ("refine: per design |refined - base| at input set 0 (castsim converge's refinement: elements "
                "x 2, steps / 2), at least converge's absolute floor per unit; a difference's error is the sum of "
                "both designs'")
    return (f"from {numerical} (castsim converge --json): |error_base| (Richardson, where asymptotic) or "
            f"|refined - base|, at least the floor, taken for every design; a difference's error is twice it")


def run_casts(cases, files, designs, args, say) -> None:
    """Run every case on the chosen engine; each case's ``meta["metrics"]`` is its metrics or None."""
    from castsim.services.sweep.cases import run_cases
    from castsim.services.sweep.table import case_metrics

    done = [0]

    def on_done(c) -> None:
        done[0] += 1
        ok = bool(c.result.get("ok")) and c.returncode == 0
        wall = c.meta.get("wall_time") or time.monotonic() - c.started
        why = "" if ok else ": " + str(c.result.get("error", "")).splitlines()[0][:200] if c.result.get("error") else ""
        say(f"[{done[0]}/{len(cases)}] {c.name} {'ok' if ok else 'FAILED'} after {wall:.1f} s{why}")

    env = {k: v for k, v in os.environ.items() if not k.startswith("CASTSIM_ZENOH_") and k != "CASTSIM_RUN"}
    env["PYTHONUNBUFFERED"] = "1"
    extra = ["--force"] if args.force else []

    stopping = []

    def on_term(signum, _frame):  # as Ctrl-C: the engines stop the running casts, the caller cleans up
        if args.engine == "dask":
            raise KeyboardInterrupt
        stopping.append(signum)  # the local pool raises it between two starts: none is left untracked

    old = signal.signal(signal.SIGTERM, on_term)
    try:
        if args.engine == "dask":
            from castsim.services.scenario import scenario_file
            from castsim.services.sweep.dask_engine import MAX_RECORDING_BYTES, run_cases_dask
            specs = [{"run": c.run, "args": c.run_args(in_process=True) + extra, "scenario_text": sc.source,
                      "scenario_file": scenario_file(f).name, "out": str(c.out.resolve()), "return_recording": False,
                      "timeout": args.timeout, "max_bytes": MAX_RECORDING_BYTES}
                     for c, f, sc in zip(cases, files, designs)]
            run_cases_dask(cases, specs, scheduler=args.scheduler, parallel=args.parallel, on_done=on_done,
                           on_cluster=lambda d: say(f"Dask: {d}"))
        else:
            argv = {c.index: c.argv(f, in_process=True, extra=extra) for c, f in zip(cases, files)}
            run_cases(cases, lambda c: argv[c.index], parallel=args.parallel, env=env, on_done=on_done,
                      timeout=args.timeout, stop=lambda: bool(stopping))
    finally:
        signal.signal(signal.SIGTERM, old)
    for c in cases:
        ok = bool(c.result.get("ok")) and c.returncode == 0
        metrics = None
        if ok:  # from the recording this machine can read (a Dask worker's report is not taken for one)
            try:
                metrics = case_metrics(c.out)
            except Exception as exc:  # a recording that cannot be read back: the case failed
                c.result = {"ok": False, "error": f"cannot read the metrics of {c.out}: {exc}"}
        c.meta["metrics"] = metrics


def _values(cases, design_of, labels, n) -> tuple[dict[str, dict[str, list[float]]], list[str]]:
    """values[label][metric] = one value per input set (NaN for a failed cast), and the failed casts."""
    from castsim.services.analysis.metrics import METRICS

    values = {lab: {m.name: [math.nan] * n for m in METRICS} for lab in labels}
    failed = []
    seen = {lab: 0 for lab in labels}
    for c, d in zip(cases, design_of):
        lab = labels[d]
        if " (numerical error)" in c.name:
            continue
        i = seen[lab]
        seen[lab] += 1
        got = c.meta.get("metrics")
        if got is None:
            failed.append(c.name)
            continue
        for m in METRICS:
            v = got.get(m.name)
            values[lab][m.name][i] = math.nan if v is None else float(v)
    return values, failed


def _refined_errors(base_case, fine_case) -> dict[str, float] | None:
    """{metric: error} of one design from its set-0 cast and that cast refined; None when one failed."""
    from castsim.services.analysis.metrics import METRICS
    from castsim.services.designer.ensemble import numerical_errors

    base, fine = base_case.meta.get("metrics"), fine_case.meta.get("metrics")
    if base is None or fine is None:
        return None
    rows = [{"name": m.name, "unit": m.unit, "base": _finite(base.get(m.name)), "refined": _finite(fine.get(m.name))}
            for m in METRICS]
    return numerical_errors({"metrics": rows})


def _finite(v: Any) -> float | None:
    return float(v) if v is not None and math.isfinite(float(v)) else None
