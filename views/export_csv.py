"""Export a recording as tidy CSV files (``castsim export-csv FILE.mcap -o DIR``).

One file per kind of data, one header row, SI units in the column names, committed
windows only (of the messages of a window republished per coupling iteration, the
last), floats written in Python's shortest round-trip form:

- ``tip.csv``: t_s, window, x_m, y_m, vx_m_s, vy_m_s, ax_m_s2, ay_m_s2, butt_angle_rad
  (TipKinematics of ``rod/tip``)
- ``tip_force.csv``: t_s, window, source, fx_N, fy_N — source ``line`` (the line's pull)
  and ``orchestrator`` (the relaxed force handed to the rod, two-way coupling)
- ``line_diagnostics.csv``: t_s, window, first_vx_m_s, first_vy_m_s, last_vx_m_s,
  last_vy_m_s, fly_vx_m_s, fly_vy_m_s, fly_speed_m_s, kinetic_J, potential_J,
  work_tip_J, work_air_J, work_bend_J
- ``status.csv``: t_s, window, iterations, residual_m_s2, wall_time_s, scheme
- ``rod_shape.csv``, ``line_shape.csv``: long format, one row per node and snapshot:
  t_s, window, node, x_m, y_m (node 0 = the butt / the line's tip end)

A file is written only when the recording holds its channel; `CSV_FILES` lists them.
Times at window ends are rounded to the coupling window (`step_times`: ``0.009``, not the
``0.009000000000000001`` that summing windows gives).
"""
from __future__ import annotations

import csv
import itertools
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Sequence

import numpy as np

from castsim.outputs import check_output

from castsim.recorder.errors import RecorderError
from castsim.recorder.reader import Recording

__all__ = ["CSV_FILES", "table_rows", "CsvExport", "CsvExportError", "export_csv", "planned_files", "check_targets", "read_csv"]

CSV_FILES: dict[str, tuple[str, ...]] = {
    "tip.csv": ("t_s", "window", "x_m", "y_m", "vx_m_s", "vy_m_s", "ax_m_s2", "ay_m_s2", "butt_angle_rad"),
    "tip_force.csv": ("t_s", "window", "source", "fx_N", "fy_N"),
    "line_diagnostics.csv": ("t_s", "window", "first_vx_m_s", "first_vy_m_s", "last_vx_m_s", "last_vy_m_s",
                             "fly_vx_m_s", "fly_vy_m_s", "fly_speed_m_s", "kinetic_J", "potential_J",
                             "work_tip_J", "work_air_J", "work_bend_J"),
    "status.csv": ("t_s", "window", "iterations", "residual_m_s2", "wall_time_s", "scheme"),
    "rod_shape.csv": ("t_s", "window", "node", "x_m", "y_m"),
    "line_shape.csv": ("t_s", "window", "node", "x_m", "y_m"),
}
"""File name -> its columns."""

_SOURCES = {"tip.csv": ("rod/tip",), "tip_force.csv": ("line/tip_force", "orchestrator/tip_force"),
            "line_diagnostics.csv": ("line/diagnostics",), "status.csv": ("orchestrator/status",),
            "rod_shape.csv": ("rod/shape",), "line_shape.csv": ("line/shape",)}


class CsvExportError(RecorderError):
    """The recording cannot be exported as CSV (cannot write)."""


@dataclass(frozen=True)
class CsvExport:
    """What `export_csv` wrote: directory, rows per file."""

    directory: Path
    rows: dict[str, int]

    def describe(self) -> str:
        per = ", ".join(f"{name} {n} rows" for name, n in self.rows.items())
        return f"wrote {len(self.rows)} CSV files to {self.directory}: {per}"


def _num(v: object) -> str:
    x = float(v)  # type: ignore[arg-type]
    return repr(x) if np.isfinite(x) else ("nan" if np.isnan(x) else ("inf" if x > 0 else "-inf"))


def planned_files(rec: Recording) -> list[str]:
    """The CSV files ``rec`` has data for, in `CSV_FILES` order."""
    return [name for name, sources in _SOURCES.items()
            if any(rec.has(s) and rec.count(rec.key(s)) for s in sources)]


def step_times(rec: Recording) -> Callable[[float], str]:
    """``t`` (s) as the CSV writes it: a time within 1e-9 windows of a whole number of coupling
    windows (the recorded scenario's ``coupling.window``, or its default) is rounded to that multiple, written with the
    window's decimals (``0.009``, not ``0.009000000000000001``); other times as `_num`."""
    from .scenario_diff import parse_scenario

    scenario = parse_scenario(rec.scenario_toml)
    if scenario is None:
        return _num
    w = scenario.get("coupling.window")
    if w is None:  # the file left it at its default
        from castsim.services.scenario import KEYS

        w = KEYS["coupling.window"].default
    if isinstance(w, bool) or not isinstance(w, (int, float)) or not 0 < w < math.inf:
        return _num
    decimals = next((d for d in range(16) if abs(round(w, d) - w) <= 1e-12 * w), 15)

    def fmt(t: object) -> str:
        x = float(t)  # type: ignore[arg-type]
        q = x / w
        if not math.isfinite(q):  # an odd time in a recording (data from anywhere)
            return _num(x)
        k = round(q)
        return repr(round(k * w, decimals)) if abs(x - k * w) <= 1e-9 * w else _num(x)
    return fmt


def table_rows(rec: Recording, name: str) -> Iterator[Sequence[object]]:
    """The rows of the CSV file ``name`` (a `CSV_FILES` key) of ``rec``, its columns in order."""
    _t = step_times(rec)
    if name == "tip.csv":
        d = rec.tip()
        for i in range(len(d.get("t", ()))):
            yield (_t(d["t"][i]), int(d["window"][i]), *map(_num, d["pos"][i]), *map(_num, d["vel"][i]),
                   *map(_num, d["acc"][i]), _num(d["butt_angle"][i]))
    elif name == "tip_force.csv":
        for source in ("line", "orchestrator"):
            if not rec.has(f"{source}/tip_force"):
                continue
            d = rec.tip_force(source)
            for i in range(len(d.get("t", ()))):
                yield (_t(d["t"][i]), int(d["window"][i]), source, *map(_num, d["force"][i]))
    elif name == "line_diagnostics.csv":
        d = rec.line_diagnostics()
        for i in range(len(d.get("t", ()))):
            yield (_t(d["t"][i]), int(d["window"][i]), *map(_num, d["first_vel"][i]),
                   *map(_num, d["last_vel"][i]), *map(_num, d["fly_vel"][i]),
                   _num(math.hypot(*d["fly_vel"][i])), _num(d["kinetic"][i]), _num(d["potential"][i]),
                   _num(d["work_tip"][i]), _num(d["work_air"][i]), _num(d["work_bend"][i]))
    elif name == "status.csv":
        d = rec.status()
        for i in range(len(d.get("t", ()))):
            yield (_t(d["t"][i]), int(d["window"][i]), int(d["iterations"][i]), _num(d["residual"][i]),
                   _num(d["wall_time"][i]), str(d["scheme"][i]))
    else:
        body = name.split("_")[0]
        msgs = rec.messages(rec.key(f"{body}/shape"))
        last: dict[int, object] = {}
        for m in msgs:
            if getattr(m, "body", body) == body:
                last[m.window] = m  # type: ignore[attr-defined]
        for w in sorted(last):
            m = last[w]
            pos = np.asarray(m.positions).reshape(-1, 2)  # type: ignore[attr-defined]
            # the codec admits finite positions only: csv writes a float as repr, as _num does
            # (row by row through _num took 18 µs a node: 6 M nodes, 2 minutes)
            yield from zip(itertools.repeat(_t(m.t)), itertools.repeat(w), range(len(pos)),  # type: ignore[attr-defined]
                           pos[:, 0].tolist(), pos[:, 1].tolist())


def check_targets(rec: Recording, directory: str | os.PathLike[str], force: bool) -> list[Path]:
    """The files to write in ``directory`` (may not exist yet); `OutputRefused` (from
    `check_output`) for an existing one without ``force`` or an unusable directory."""
    d = check_output(directory, flag="DIR", directory=True)
    names = planned_files(rec)
    if d.exists():
        return [check_output(d / n, force=force, flag="DIR") for n in names]
    return [d / n for n in names]


def export_csv(rec: Recording, directory: str | os.PathLike[str], *, force: bool = False) -> CsvExport:
    """Write the CSV files of ``rec`` into ``directory`` (created when missing); every
    target is checked (`check_targets`) before the first is written."""
    targets = check_targets(rec, directory, force)
    d = Path(directory)
    rows: dict[str, int] = {}
    try:
        d.mkdir(parents=True, exist_ok=True)
        for path in targets:
            tmp = path.with_name(path.name + ".part")
            with open(tmp, "w", newline="", encoding="utf-8") as f:
                w = csv.writer(f, lineterminator="\n")
                w.writerow(CSV_FILES[path.name])
                counter = itertools.count()
                w.writerows(row for row, _ in zip(table_rows(rec, path.name), counter))
                n = next(counter)
            os.replace(tmp, path)
            rows[path.name] = n
    except OSError as exc:
        raise CsvExportError(f"DIR: cannot write {d}: {exc}") from exc
    return CsvExport(d, rows)


def read_csv(path: str | os.PathLike[str]) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of a CSV written here (for tests and scripts)."""
    with open(path, newline="", encoding="utf-8") as f:
        r = list(csv.reader(f))
    return r[0], r[1:]
