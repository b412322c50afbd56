"""Parameter sweeps: N casts, one MCAP each, one table and one CSV (``castsim sweep``,
`castsim.services.cli.sweep`).

The cases are the Cartesian product of the ``--set`` lists (values are TOML, split at
top-level commas: ``--set line.length=8,10,12``, ``--set 'rod.model="fe","rigid"'``;
`split_values`, `expand_cases`; a key given twice is an error). Each case is named by its
values (`case_names`: ``length=8.mcap``, ``od_top=0.0021,length=9.mcap``) and is one
``castsim run`` child (a `castsim.services.process.ChildProcess` in its own process
group; in one process by default, ``--zenoh`` co-simulates) with its own run id
``<prefix>-<i>``; at most N run at once (`run_cases`; the Dask engine:
`castsim.services.sweep.dask_engine`). `resume_state` tells whether a recording already holds a
case (``--resume``). `format_table` prints the results; `castsim.services.sweep.table`
writes the CSV with every metric.
"""
from __future__ import annotations

import argparse
import itertools
import json
import math
import re
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from castsim.services.process import ChildProcess, stop_all
from castsim.services.stop_grace import CASE_STOP_GRACE

__all__ = ["split_values", "sweep_item", "expand_cases", "case_names", "varied_keys", "resume_state", "Case", "check_outputs",
           "run_cases", "format_table", "STOP_GRACE"]

STOP_GRACE = CASE_STOP_GRACE  # s a case gets to stop its own services before its group is killed


def split_values(text: str) -> list[str]:
    """Split ``text`` at commas outside brackets, braces and quotes."""
    out, depth, quote, cur = [], 0, "", []
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    out.append("".join(cur).strip())
    return out


def sweep_item(text: str) -> tuple[str, list[Any]]:
    """argparse type of ``--set KEY=V1,V2,...``: (key, [values])."""
    from castsim.services.argtypes import key_value as _key_value

    if "=" not in text:
        raise argparse.ArgumentTypeError(f"expected KEY=V1,V2,... (e.g. line.length=8,10), got {text!r}")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key:
        raise argparse.ArgumentTypeError(f"empty KEY in {text!r}")
    parts = split_values(raw)
    if any(p == "" for p in parts):
        raise argparse.ArgumentTypeError(f"{key}: empty value in {raw!r}")
    return key, [_key_value(f"{key}={p}")[1] for p in parts]


@dataclass
class Case:
    """One cast of the sweep: its overrides, run id, output file; filled in as it runs."""

    index: int
    overrides: dict[str, Any]
    run: str
    out: Path
    name: str = ""
    child: ChildProcess | None = None
    result: dict[str, Any] = field(default_factory=dict)
    started: float = 0.0
    meta: dict[str, Any] = field(default_factory=dict)   # engine's notes: exit_code, worker, wall_time

    @property
    def returncode(self) -> int | None:
        if self.child is not None:
            return self.child.returncode
        return self.meta.get("exit_code")

    def argv(self, scenario: str | None, *, timeout: float | None = None, in_process: bool = False,
             network=None, extra: Sequence[str] = ()) -> list[str]:
        """The ``castsim run`` command of this case; ``network``: the router's
        ZenohSettings (client mode; its password travels in the environment)."""
        cmd = [sys.executable, "-m", "castsim", "run"] + ([scenario] if scenario else [])
        return cmd + self.run_args(timeout=timeout, in_process=in_process, network=network) + \
            ["--out", str(self.out)] + list(extra)

    def run_args(self, *, timeout: float | None = None, in_process: bool = False, network=None) -> list[str]:
        """``castsim run`` flags of this case after the scenario, ``--out`` left out."""
        from castsim.services.scenario import _toml_value  # the scenario module's own TOML writer

        cmd: list[str] = []
        for k, v in self.overrides.items():
            cmd += ["--set", f"{k}={_toml_value(v)}"]
        cmd += ["--run", self.run, "--json", "--quiet"]
        if timeout is not None:
            cmd += ["--timeout", repr(timeout)]
        if in_process:
            cmd.append("--in-process")
        if network is not None:
            flags = network.to_args()
            cmd += flags[2:] if flags[:1] == ["--mode"] else flags  # castsim run --connect = client mode
        return cmd


def expand_cases(sets: Sequence[tuple[str, list[Any]]], duration: float | None) -> list[dict[str, Any]]:
    """The Cartesian product of the ``--set`` lists, in the order given (the last key
    varies fastest). `SetupError` (exit 2, naming the key) for a key given twice — give
    its values as one list, ``--set a=1,2`` — and for ``run.duration`` both swept and
    given by ``--duration``."""
    from castsim.errors import SetupError

    merged: dict[str, list[Any]] = {}
    for k, vals in sets:
        if k in merged:
            raise SetupError(f"--set {k} is given twice; give all its values in one --set "
                             f"({k}=V1,V2,...)")
        merged[k] = vals
    if duration is not None and "run.duration" in merged:
        raise SetupError("--set run.duration and --duration both set run.duration; give one")
    keys = list(merged)
    cases = []
    for combo in itertools.product(*(merged[k] for k in keys)):
        c = dict(zip(keys, combo))
        if duration is not None:
            c["run.duration"] = duration
        cases.append(c)
    return cases


MAX_NAME = 120  # characters of a case's file name (without .mcap); longer ones are cut


def _key_parts(key: str) -> list[str]:
    return [p for p in re.split(r"\.|\[(\d+)\]", key) if p]


def _value_text(v: Any) -> str:
    """A value as a file-name piece: ``0.0021``, ``2.1mm`` (``"2.1 mm"``), ``fe``, ``true``."""
    if isinstance(v, bool):
        text = "true" if v else "false"
    elif isinstance(v, float):
        text = repr(v)
    elif isinstance(v, str):
        text = v.replace(" ", "")
    else:
        from castsim.services.scenario import _toml_value
        text = _toml_value(v)
    return re.sub(r"[^A-Za-z0-9.+_-]", "_", text) or "_"


def varied_keys(cases: Sequence[Mapping[str, Any]], keys: Sequence[str]) -> list[str]:
    """The keys of ``keys`` that take more than one value over ``cases``."""
    return [k for k in keys if len({json.dumps(c.get(k), sort_keys=True, default=str) for c in cases}) > 1]


def case_names(cases: Sequence[Mapping[str, Any]], keys: Sequence[str]) -> list[str]:
    """A file-system safe, unique name per case from its values of ``keys`` (the varied
    keys; all of them when none varies): ``LABEL=VALUE`` joined by commas, LABEL the key's
    last part (more parts where two keys end alike: ``1.od_top``, ``2.od_top``).
    Names that still collide (values that differ only in unsafe characters) or are
    longer than `MAX_NAME` get ``-<case index>`` appended."""
    varied = varied_keys(cases, keys) or list(keys)
    parts = {k: _key_parts(k) for k in varied}
    labels: dict[str, str] = {}
    for k in varied:
        n = 1
        while n < len(parts[k]) and any(parts[o][-n:] == parts[k][-n:] for o in varied if o != k):
            n += 1
        labels[k] = re.sub(r"[^A-Za-z0-9._-]", "_", ".".join(parts[k][-n:]))
    names = [",".join(f"{labels[k]}={_value_text(c.get(k))}" for k in varied) or "case" for c in cases]
    counts: dict[str, int] = {}
    for n in names:
        counts[n] = counts.get(n, 0) + 1
    out = []
    for i, n in enumerate(names):
        if counts[n] > 1 or len(n) > MAX_NAME:
            n = f"{n[:MAX_NAME]}-{i}"
        out.append(n)
    return out


def _first_difference(recorded: Any, now: Any, key: str = "") -> str | None:
    """"KEY: A recorded, B now" for the first dotted key whose values differ; None if equal."""
    if isinstance(recorded, dict) and isinstance(now, dict):
        for k in list(recorded) + [k for k in now if k not in recorded]:
            d = _first_difference(recorded.get(k), now.get(k), f"{key}.{k}" if key else k)
            if d is not None:
                return d
        return None
    if isinstance(recorded, list) and isinstance(now, list) and len(recorded) == len(now):
        for i, (a, b) in enumerate(zip(recorded, now)):
            d = _first_difference(a, b, f"{key}.{i}")
            if d is not None:
                return d
        return None
    if recorded == now and type(recorded) is type(now):
        return None
    return f"{key}: {json.dumps(recorded, default=str)} recorded, {json.dumps(now, default=str)} now"


def resume_state(path: Path, scenario) -> tuple[str, str]:
    """Whether the recording at ``path`` already holds the case whose effective scenario is
    ``scenario``: ("done", "") — finalized, completed, and its recorded scenario TOML has
    the same content as ``scenario.source`` (comments aside); ("redo", why) — absent, or
    a failed/unfinished recording of the same scenario; ("other", why) — a recording of a
    different scenario or not a castsim recording (not overwritten without --force)."""
    from castsim.recorder.bounds import load_toml
    from castsim.recorder.reader import Recording

    if not path.exists():
        return "redo", "no recording"
    try:
        rec = Recording.open(path)
        recorded = rec.scenario_toml
        ending = rec.ending
        finalized = rec.finalized
    except Exception as exc:  # not an MCAP file, unreadable
        return "other", f"not a readable recording ({type(exc).__name__}: {str(exc)[:200]})"
    if recorded is None:
        return ("redo", "no scenario recorded (the run did not start)") if not finalized else \
            ("other", "holds no recorded scenario")
    try:
        diff = _first_difference(load_toml(recorded), load_toml(scenario.source))
    except ValueError as exc:  # TOMLDecodeError, or nested past MAX_TOML_DEPTH
        return "other", f"its recorded scenario is not valid TOML ({str(exc)[:200]})"
    if diff is not None:
        return "other", f"recorded with a different scenario ({diff})"
    if finalized and ending == "completed":
        return "done", ""
    return "redo", f"the recorded run did not complete ({ending or 'not finalized'})"


def check_outputs(out_dir: str | Path, outs: Sequence[Path], *, force: bool = False) -> None:
    """Raise `castsim.outputs.OutputRefused` unless ``out_dir`` can be created (or is a
    writable folder) and no file of ``outs`` exists there (unless ``force``). Creates nothing."""
    from castsim.outputs import check_output

    if str(out_dir).strip() == "":
        check_output("", flag="--out-dir", directory=True)
    out_dir = Path(out_dir)
    existing = out_dir
    while not existing.exists() and existing != existing.parent:  # the folder is created with parents
        existing = existing.parent
    check_output(existing if existing.exists() else Path("."), flag="--out-dir", directory=True)
    if out_dir.exists():
        for out in outs:
            check_output(out, force=force, flag="--out-dir")


def run_cases(cases: Sequence[Case], argv: Callable[[Case], list[str]], *, parallel: int,
              env: Mapping[str, str], on_done: Callable[[Case], None] | None = None,
              timeout: float | None = None, stop: Callable[[], bool] | None = None) -> None:
    """Run every case's ``argv(case)`` with at most ``parallel`` at once; each case's
    ``result`` is the JSON object its ``castsim run`` printed (or an error dict). A case
    still running ``timeout`` s (wall clock) after it started is stopped and fails (the
    in-process ``castsim run`` has no ``--timeout`` of its own). On any exception (Ctrl-C
    included) the running casts are stopped (SIGTERM, each stops its own services;
    SIGKILL to their groups after `STOP_GRACE` s) and the exception goes on; so when ``stop()``
    turns true (checked between starts, never inside one: a signal handler's flag), as
    KeyboardInterrupt."""
    pending = list(cases)
    running: list[Case] = []
    tmp = Path(tempfile.mkdtemp(prefix="castsim-sweep-"))
    outs: dict[int, Any] = {}
    try:
        while pending or running:
            if stop is not None and stop():
                raise KeyboardInterrupt
            while pending and len(running) < parallel:
                c = pending.pop(0)
                c.started = time.monotonic()
                c.child = ChildProcess(c.run, argv(c), tmp / f"{c.index}.err", own_group=True)
                outs[c.index] = open(tmp / f"{c.index}.out", "wb")
                c.child.start(env, stdout=outs[c.index])
                running.append(c)
            for c in list(running):
                late = timeout is not None and time.monotonic() - c.started > timeout
                if c.child.returncode is None and not late:
                    continue
                if c.child.returncode is None:  # over its wall-clock limit
                    c.child.stop(STOP_GRACE)
                    c.result = {"ok": False, "error": f"no result after --timeout {timeout:g} s of wall time"}
                else:
                    c.result = _parse_result(tmp / f"{c.index}.out", c.child.tail(10), c.child.returncode)
                outs.pop(c.index).close()
                c.child.close()
                running.remove(c)
                if on_done is not None:
                    on_done(c)
            time.sleep(0.05)
    finally:
        stop_all([c.child for c in running], STOP_GRACE)
        for f in outs.values():
            f.close()
        shutil.rmtree(tmp, ignore_errors=True)


def _parse_result(out: Path, err_tail: str, code: int) -> dict[str, Any]:
    try:
        text = out.read_text(errors="replace")
    except OSError:
        text = ""
    for line in reversed(text.splitlines()):
        try:
            obj = json.loads(line)
        except ValueError:
            continue
        if isinstance(obj, dict):
            return obj
    return {"ok": False, "error": f"castsim run exited with {code} without a result: {err_tail}"}


# the summary table: (header, key in the case's result, format)
# The table leads with the cast's headline metrics (from the recording: `castsim.services.
# analysis.metrics`, every one is in the CSV), then how the run went (from its summary). The
# raw free-end peak (mesh-dependent) is in the CSV only.
METRIC_COLUMNS = [("turn-over s", "turnover_time", "{:.3f}"), ("loop front m/s", "loop_front_speed", "{:.2f}"),
                  ("loop height m", "loop_height", "{:.3f}"), ("fly 10ms m/s", "fly_speed_10ms", "{:.2f}"),
                  ("tip peak m/s", "tip_speed_peak", "{:.2f}")]
COLUMNS = [("sim s", "sim_time", "{:.3f}"), ("iter mean", "iterations_mean", "{:.2f}"),
           ("energy bal %", "energy_balance_rel", "{:+.3f}"), ("wall s", "wall_time", "{:.2f}")]


def _fmt(fmt: str, v: Any, scale: float = 1.0) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    try:
        return fmt.format(v * scale if scale != 1.0 else v)
    except (ValueError, TypeError):
        return str(v)


def format_table(cases: Sequence[dict[str, Any]], swept: Sequence[str], plotted: Sequence[str] = ()) -> str:
    """Plain-text table of the case dicts of `run_sweep`'s JSON: the swept values, the
    headline metrics (`METRIC_COLUMNS`, and those of ``plotted``, the ``--plot`` metrics,
    that are not among them), then how each run went (`COLUMNS`)."""
    from castsim.services.analysis.metrics import metric

    shown = list(METRIC_COLUMNS)
    for name in plotted or ():
        if name not in {k for _, k, _ in shown}:
            m = metric(name)
            shown.append((f"{m.name} {m.unit}".strip(), m.name, "{:.4g}"))
    head = (["#", "run"] + list(swept) + ["ok"] + [h for h, _, _ in shown] + [h for h, _, _ in COLUMNS]
            + ["recording / error"])
    rows = []
    for c in cases:
        r = c.get("result", {})
        row = [str(c["case"]), c["run"]] + [json.dumps(c["overrides"].get(k)) for k in swept]
        row.append("yes" if c["ok"] else "NO")
        row += [_fmt(f, (c.get("metrics") or {}).get(k)) for _, k, f in shown]
        row += [_fmt(f, r.get(k), 100.0 if k == "energy_balance_rel" else 1.0) for _, k, f in COLUMNS]
        out = c["out"] + (" (resumed)" if c.get("resumed") else "")
        row.append(out if c["ok"] else str(c.get("error", "")).splitlines()[0][:100])
        rows.append(row)
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(head)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(head, widths))]
    lines += ["  ".join(v.ljust(w) for v, w in zip(r, widths)) for r in rows]
    return "\n".join(lines)
