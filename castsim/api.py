"""The Python API: `run`, `open`, `compare`, `sweep` (re-exported by ``castsim``; docs/README-api.md).

`run` uses the launcher of ``castsim run`` (``--in-process`` by default: rod and line in
this process, the same coupling code, no Zenoh); the recording stays in memory unless
``out`` names a file. Errors are the CLI's: `castsim.errors.ScenarioError` (an invalid
scenario or override, naming the key), `castsim.services.launcher.LaunchFailed` (the cast
failed, naming the participant; over Zenoh its ``logs`` names the kept child logs), `castsim.outputs.OutputRefused` (``out`` exists).

`compare` and `sweep` return tables: a pandas DataFrame when pandas is installed (the
``pandas`` extra), else a list of dicts (one per cast, the same columns) — ``table=`` forces one.
"""
from __future__ import annotations

import io
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from castsim.cast import Cast

__all__ = ["run", "open", "compare", "sweep"]

_open = open  # the builtin, before `open` below shadows it


def run(scenario: str | os.PathLike[str] = "flexible", set: Mapping[str, Any] | None = None, *,
        coupling: str | None = None, duration: float | None = None, in_process: bool = True,
        out: str | os.PathLike[str] | None = None, force: bool = False, run_id: str = "cast",
        timeout: float | None = None) -> Cast:
    """Run one cast and return it.

    ``scenario``: a shipped name (``castsim scenarios``) or a TOML file; ``set``: dotted
    overrides as ``castsim run --set`` takes them (``{"line.length": 10.0}``); ``coupling``:
    "one-way" | "explicit" | "implicit" (coupling.scheme); ``duration``: simulated s
    (run.duration). ``in_process=False`` runs the services as processes over Zenoh on
    loopback. ``out``: the MCAP file to write (refused if it exists, unless ``force``);
    None keeps the recording in memory (`Cast.save` writes it later). ``timeout``: wall s
    (Zenoh launch only).
    """
    from castsim.services.scenario import load_scenario

    overrides = dict(set or {})
    overrides.update({k: v for k, v in (("coupling.scheme", coupling), ("run.duration", duration)) if v is not None})
    sc = load_scenario(scenario).with_overrides(overrides)
    target = None
    if out is not None:
        from castsim.outputs import check_output

        target = check_output(out, force=force, flag="out")
    if in_process:
        return _run_in_process(sc, run_id, target, force)
    return _run_launched(sc, run_id, target, force, timeout)


def _run_in_process(sc: Any, run_id: str, target: Path | None, force: bool) -> Cast:
    from castsim.recorder.reader import Recording
    from castsim.services.launcher import launch_in_process

    if target is not None:
        result = launch_in_process(sc, run=run_id, out=target, overwrite=force)
        return Cast(Recording.open(target, run=run_id), path=target, scenario=sc,
                    metrics=result.get("recorded_metrics"))
    buf = io.BytesIO()
    result = launch_in_process(sc, run=run_id, out=buf)
    data = buf.getvalue()
    return Cast(Recording(f"<{sc.name} in memory>", run_id, data=data), data=data,
                scenario=sc, metrics=result.get("recorded_metrics"))


def _run_launched(sc: Any, run_id: str, target: Path | None, force: bool, timeout: float | None) -> Cast:
    from castsim.recorder.reader import Recording
    from castsim.services.launcher import LaunchFailed, launch

    work = Path(tempfile.mkdtemp(prefix="castsim-api-"))  # 0700: the child logs, the recording
    keep = False
    try:
        out = target if target is not None else work / "cast.mcap"
        try:
            result = launch(sc, run=run_id, out=out, log_dir=work, timeout=timeout, overwrite=force)
        except LaunchFailed as exc:  # the child logs say why: kept, and named (``exc.logs``)
            keep = True
            exc.logs = str(work)  # type: ignore[attr-defined]
            raise
        if target is not None:
            return Cast(Recording.open(out, run=run_id), path=out, scenario=sc,
                        metrics=result.get("recorded_metrics"))
        data = out.read_bytes()
        return Cast(Recording(f"<{sc.name} in memory>", run_id, data=data), data=data,
                    scenario=sc, metrics=result.get("recorded_metrics"))
    finally:
        if not keep:
            shutil.rmtree(work, ignore_errors=True)


def open(path: str | os.PathLike[str], *, run: str | None = None) -> Cast:  # noqa: A001 - castsim.open
    """The recorded cast at ``path`` (str or Path; finalized or not). ``run``: the run id
    when the file holds several."""
    return Cast.open(path, run=run)


def _table(rows: list[dict[str, Any]], table: str | None) -> Any:
    """``rows`` as a DataFrame (pandas installed, or ``table="pandas"``) or as they are
    (``table="records"``, or no pandas)."""
    if table not in (None, "pandas", "records"):
        raise ValueError(f"table: {table!r} is not 'pandas' or 'records'")
    if table == "records":
        return rows
    try:
        import pandas as pd
    except ImportError:
        if table == "pandas":
            from castsim.cast import require_pandas

            require_pandas("table='pandas'")
        return rows
    return pd.DataFrame(rows)


def _as_cast(c: Cast | str | os.PathLike[str]) -> Cast:
    return c if isinstance(c, Cast) else Cast.open(c)


def compare(casts: Iterable[Cast | str | os.PathLike[str]], labels: Sequence[str] | None = None, *,
            table: str | None = None) -> Any:
    """One row per cast (Casts or recording paths): ``label`` (the differing scenario values,
    as ``castsim compare`` labels them, unless ``labels``), ``file``, ``failed``, then every
    metric named with its unit (``turnover_time_s`` ...; NaN where undefined). The first
    cast is the reference: ``<metric>_change`` columns hold (v - v0) / |v0|, and a time's
    (unit s) ``<metric>_change_ms`` column (v - v0) in ms."""
    from castsim.services.analysis.metrics import METRICS
    from castsim.views.compare_table import difference_unit
    from castsim.views.scenario_diff import parse_scenario, run_labels, scenario_diff

    cs = [_as_cast(c) for c in casts]
    if len(cs) < 2:
        raise ValueError(f"casts: compare needs at least two (got {len(cs)})")
    if labels is not None and len(labels) != len(cs):
        raise ValueError(f"labels: {len(labels)} labels for {len(cs)} casts")
    names = [c.name for c in cs]
    if len(set(names)) != len(names):
        names = [f"{n} #{i}" for i, n in enumerate(names)]
    diff = scenario_diff([parse_scenario(c.recording.scenario_toml) for c in cs])
    labels = list(labels) if labels is not None else run_labels(diff, names)
    ref = cs[0].metrics.with_units()
    unit = {m.column: m.unit for m in METRICS}
    rows = []
    for lab, c in zip(labels, cs):
        m = c.metrics.with_units()
        row: dict[str, Any] = {"label": lab, "file": str(c.path) if c.path else None, "failed": c.failed, **m}
        for k, v in m.items():
            v0 = ref[k]
            scale, shown = difference_unit(unit.get(k, ""))
            if shown == "ms":  # a time: its difference in ms (a time's percentage depends on its clock's start)
                row[f"{k}_change_ms"] = scale * (v - v0)
            else:
                row[f"{k}_change"] = (v - v0) / abs(v0) if math.isfinite(v0) and v0 != 0 else math.nan
        rows.append(row)
    return _table(rows, table)


def sweep(scenario: str | os.PathLike[str] = "flexible", set: Mapping[str, Sequence[Any]] | None = None, *,
          coupling: str | None = None, duration: float | None = None, out_dir: str | os.PathLike[str] | None = None,
          force: bool = False, table: str | None = None) -> Any:
    """Run the Cartesian product of ``set`` (dotted key -> list of values, the last key
    varying fastest) in this process, one cast after another, and return one row per case:
    ``case``, ``name``, each swept key (its value as given) and, for a key whose values are
    lengths (``"1.6 mm"``), ``<key>_m`` in metres; ``ok``, every metric with its unit,
    ``recording`` (the file in ``out_dir``, named as ``castsim sweep`` names it; None when
    ``out_dir`` is None and the recordings are not kept) and ``error`` (a failed case's
    one-line reason). A scenario error in any case raises before the first cast runs."""
    from castsim.services.scenario import load_scenario
    from castsim.services.sweep.cases import case_names, expand_cases

    grid = {k: list(v) for k, v in (set or {}).items()}
    for k, v in grid.items():
        if isinstance(v, (str, bytes)) or not v:
            raise ValueError(f"set: {k}: give a non-empty list of values")
    fixed = {k: v for k, v in (("coupling.scheme", coupling),) if v is not None}
    cases = expand_cases(list(grid.items()), duration)
    base = load_scenario(scenario)
    for c in cases:  # every case is checked before any runs
        base.with_overrides({**fixed, **c})
    from castsim.services.sweep.table import length_keys, si_values

    names = case_names(cases, list(grid))
    lengths = length_keys(cases, list(grid))
    folder = Path(out_dir) if out_dir is not None else None
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
    rows = []
    for i, (c, name) in enumerate(zip(cases, names)):
        row: dict[str, Any] = {"case": i, "name": name, **{k: c[k] for k in grid}, **si_values(c, lengths)}
        out = folder / f"{name}.mcap" if folder is not None else None
        try:
            with run(scenario, {**fixed, **c}, out=out, force=force, run_id=f"sweep-{i}") as cast:
                row.update(ok=not cast.failed, **cast.metrics.with_units(),
                           recording=str(out) if out else None, error="")
        except Exception as exc:  # noqa: BLE001 - a failed case is a row, the sweep goes on
            from castsim.services.analysis.metrics import METRICS

            row.update(ok=False, **{m.column: math.nan for m in METRICS}, recording=str(out) if out else None,
                       error=str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
        rows.append(row)
    return _table(rows, table)

