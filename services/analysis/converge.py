"""Convergence check of a scenario: run it and its refinements, compare (issue 12 item 6, issue 21 item 5).

A refinement level k doubles the elements and halves the time steps k times: of the line
(line.n_elements, line.dt; the leader's elements follow the line's) and of the FE rod
(rod.n_elements, rod.dt); a rigid rod has no mesh. Two levels compare h with h/2; three
add h/4, the observed order p = log2(|m1 − m2| / |m2 − m3|) of each metric and, in the
asymptotic range (`castsim.services.analysis.richardson`), a Richardson estimate of the
base's remaining error. One at a time (`FACTORS`) refines the rod's elements, the line's
elements or the time steps alone, to say which moves each metric most. Every cast runs
in this process (the same coupling code as over Zenoh), records its line every
`SHAPE_DT` (the turn-over time from 1 ms snapshots; coarser only where the finest level's
line would pass the recorder's `MAX_SHAPE_NODES`, and the report's notes say so), and
`castsim.services.analysis.metrics` reads the metrics from the recordings; line shapes
are compared at equal relative arc length.

Verdict: converged when every converged metric moves by less than ``metric_tol`` (relative,
or less than its absolute floor `ABS_FLOOR` for values near zero) at each refinement — with
three levels in the asymptotic range, when the base's Richardson error is below it — and
the line shape by less than ``shape_tol`` at each check time.
"""
from __future__ import annotations

import dataclasses
import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

from castsim.services.analysis.richardson import ORDER_BAND, Richardson, richardson

__all__ = ["refinement", "ConvergenceReport", "MetricChange", "check_convergence", "compare_recordings",
           "format_report", "shape_every", "ABS_FLOOR", "ORDER_FLOOR_REL", "METRIC_TOL", "SHAPE_TOL", "CHECK_TIMES",
           "FACTORS", "SHAPE_DT"]

METRIC_TOL = 0.02       # relative change of a metric under refinement
SHAPE_TOL = 0.05        # m, line-shape distance at each check time
CHECK_TIMES = (0.3, 0.5)  # s
SHAPE_DT = 1e-3         # s, line snapshots of the converge casts (or every window, when longer)
#: Changes below these count as unchanged whatever the relative change (values near zero:
#: a rigid rod's dip and counter-flex are 0).
ABS_FLOOR = {"s": 1e-3, "m/s": 0.05, "m": 5e-3, "J": 1e-3, "deg": 0.1}
#: The observed order needs changes that are resolved: above the smaller of the metric's
#: `ABS_FLOOR` and this share of its value (a 20th of `METRIC_TOL`; times come from 1 ms
#: snapshots and 0.5–1 ms samples, 0.1 % of a 0.6 s turn-over).
ORDER_FLOOR_REL = 1e-3
#: What one-at-a-time refinement refines alone: name -> (keys doubled, keys halved).
FACTORS = {"rod": (("rod.n_elements",), ()), "line": (("line.n_elements",), ()),
           "steps": ((), ("line.dt", "rod.dt"))}
_RECORDINGS = ("base.mcap", "refined.mcap", "refined2.mcap")


def refinement(scenario, level: int = 1, only: str | None = None) -> tuple[Any, dict[str, tuple[Any, Any]]]:
    """The scenario refined ``level`` times (elements × 2, steps ÷ 2 each time; ``only``: a
    `FACTORS` name refined alone) and the changed keys {key: (base, refined)}."""
    line, rod = scenario.line, scenario.rod
    doubled, halved = FACTORS[only] if only else (("line.n_elements", "rod.n_elements"), ("line.dt", "rod.dt"))
    f = 2 ** level
    changes: dict[str, tuple[Any, Any]] = {}
    for key in doubled + halved:
        table, name = key.split(".")
        if table == "rod" and rod["model"] != "fe":
            continue
        base = (line if table == "line" else rod)[name]
        changes[key] = (base, f * base if key in doubled else base / f)
    return scenario.with_overrides({k: v[1] for k, v in changes.items()}), changes


@dataclass(frozen=True)
class MetricChange:
    """One metric under refinement: values at h (base), h/2 (refined) and h/4 (finer, NaN
    with two levels), relative change (refined vs base), Richardson estimate, verdict."""

    name: str
    unit: str
    label: str
    base: float
    refined: float
    converged_metric: bool  # False: a mesh-dependent figure, shown but not judged
    finer: float | None = None   # None: two levels

    @property
    def rel_change(self) -> float:
        return _rel(self.base, self.refined)

    @property
    def rel_change_fine(self) -> float:
        """Relative change from h/2 to h/4 (NaN with two levels)."""
        return math.nan if self.finer is None else _rel(self.refined, self.finer)

    @property
    def richardson(self) -> Richardson:
        """Observed order and Richardson estimate of the three levels (`richardson`)."""
        finer = math.nan if self.finer is None else self.finer
        floor = ABS_FLOOR.get(self.unit, 0.0)
        if math.isfinite(self.base):
            floor = min(floor, ORDER_FLOOR_REL * abs(self.base))
        return richardson(self.base, self.refined, finer, floor=floor)

    def within(self, tol: float) -> bool:
        """Within ``tol`` at each refinement, and by the base's Richardson error when asymptotic."""
        if not _pair_within(self.base, self.refined, self.unit, tol):
            return False
        if self.finer is None:
            return True
        if not _pair_within(self.refined, self.finer, self.unit, tol):
            return False
        r = self.richardson
        if not r.asymptotic:
            return True
        return abs(r.error_base) <= ABS_FLOOR.get(self.unit, 0.0) or abs(r.rel_error_base) < tol


def _rel(a: float, b: float) -> float:
    if not (math.isfinite(a) and math.isfinite(b)):
        return math.nan
    scale = max(abs(a), abs(b))
    return 0.0 if scale == 0 else (b - a) / scale


def _pair_within(a: float, b: float, unit: str, tol: float) -> bool:
    if math.isnan(a) and math.isnan(b):
        return True  # undefined in both (no loop in a short run, say)
    if not (math.isfinite(a) and math.isfinite(b)):
        return False
    return abs(b - a) <= ABS_FLOOR.get(unit, 0.0) or abs(_rel(a, b)) < tol


@dataclass(frozen=True)
class ConvergenceReport:
    """Every level's metrics, the shape distances {t: m} of base vs refined (and refined vs
    finer with three levels), the one-at-a-time refinements and the verdict."""

    scenario: str
    changes: dict[str, tuple[Any, ...]]   # key -> its value at each level
    metrics: list[MetricChange]
    shape_distance: dict[float, float]   # check time (s) -> m, base vs refined
    shape_distance_max: float            # m, over every common snapshot
    shape_distance_max_t: float          # s
    metric_tol: float = METRIC_TOL
    shape_tol: float = SHAPE_TOL
    recordings: tuple[str, ...] = ("", "")
    notes: list[str] = field(default_factory=list)
    shape_distance_fine: dict[float, float] = field(default_factory=dict)   # t -> m, refined vs finer
    alone: dict[str, dict[str, Any]] = field(default_factory=dict)
    """One at a time: factor -> {"changes": {key: (base, refined)}, "metrics": {name: value},
    "shape_distance": {t: m}}."""

    @property
    def levels(self) -> int:
        return len(next(iter(self.changes.values()), (0, 0)))

    @property
    def converged(self) -> bool:
        ok_m = all(m.within(self.metric_tol) for m in self.metrics if m.converged_metric)
        shapes = list(self.shape_distance.values()) + list(self.shape_distance_fine.values())
        ok_s = all(math.isfinite(d) and d < self.shape_tol for d in shapes)
        return ok_m and ok_s and bool(self.shape_distance)

    def alone_change(self, factor: str, m: MetricChange) -> float:
        """Relative change of metric ``m`` when only ``factor`` is refined."""
        return _rel(m.base, self.alone[factor]["metrics"][m.name])

    def dominant(self, m: MetricChange) -> str:
        """The `FACTORS` name whose refinement alone moves ``m`` most ("" when none moves it,
        or without one-at-a-time casts)."""
        best, size = "", 0.0
        for factor, doc in self.alone.items():
            v = doc["metrics"][m.name]
            d = abs(v - m.base) if math.isfinite(v) and math.isfinite(m.base) else math.nan
            if math.isfinite(d) and d > size:
                best, size = factor, d
        return best

    def to_dict(self) -> dict[str, Any]:
        names = ("base", "refined", "finer")
        out = {
            "scenario": self.scenario,
            "verdict": "converged" if self.converged else "not converged",
            "converged": self.converged,
            "levels": self.levels,
            "refinement": {k: {**dict(zip(names, v)), "levels": list(v)} for k, v in self.changes.items()},
            "metrics": [self._metric_dict(m) for m in self.metrics],
            "shape_distance": {f"{t:g}": d for t, d in self.shape_distance.items()},
            "shape_distance_fine": {f"{t:g}": d for t, d in self.shape_distance_fine.items()},
            "shape_distance_max": self.shape_distance_max,
            "shape_distance_max_t": self.shape_distance_max_t,
            "tolerances": {"metric_rel": self.metric_tol, "shape_m": self.shape_tol, "abs_floor": ABS_FLOOR,
                           "order_band": list(ORDER_BAND)},
            "recordings": list(self.recordings),
            "notes": list(self.notes),
        }
        if self.alone:
            out["one_at_a_time"] = {
                factor: {"refinement": {k: {"base": a, "refined": b} for k, (a, b) in doc["changes"].items()},
                         "rel_change": {m.name: self.alone_change(factor, m) for m in self.metrics},
                         "metrics": dict(doc["metrics"]),
                         "shape_distance": {f"{t:g}": d for t, d in doc["shape_distance"].items()}}
                for factor, doc in self.alone.items()}
            out["dominant"] = {m.name: self.dominant(m) or None for m in self.metrics}
        return out

    def _metric_dict(self, m: MetricChange) -> dict[str, Any]:
        d = {"name": m.name, "unit": m.unit, "label": m.label, "base": m.base, "refined": m.refined,
             "rel_change": m.rel_change, "judged": m.converged_metric, "within": m.within(self.metric_tol)}
        if self.levels >= 3:
            r = m.richardson
            d.update(finer=m.finer, values=[m.base, m.refined, m.finer], rel_change_fine=m.rel_change_fine,
                     observed_order=r.order, asymptotic=r.asymptotic, extrapolated=r.extrapolated,
                     error_base=r.error_base, rel_error_base=r.rel_error_base, order_note=r.note)
        return d


def _nearest(ts, t: float, tol: float = 1e-9):
    import numpy as np
    if len(ts) == 0:
        return None
    i = int(np.argmin(np.abs(np.asarray(ts) - t)))
    return i if abs(ts[i] - t) <= tol + 1e-6 else None


def _shapes(ra, rb, check_times: Sequence[float], notes: list[str]) -> tuple[dict[float, float], float, float]:
    """Shape distances of two recordings at the check times, and the largest over every
    common snapshot with its time."""
    import numpy as np

    from castsim.services.analysis.metrics import shape_distance

    dist: dict[float, float] = {}
    if not (ra.has("line/shape") and rb.has("line/shape")):
        notes.append("no line shapes recorded (coupling.shape_every = 0): the shape is not compared")
        return dist, math.nan, math.nan
    ta, pa = ra.shapes("line")
    tb, pb = rb.shapes("line")
    for t in check_times:
        i, j = _nearest(ta, t), _nearest(tb, t)
        if i is None or j is None:
            notes.append(f"no line snapshot at t = {t:g} s in both recordings (duration or coupling.shape_every)")
            continue
        dist[t] = shape_distance(pa[i], pb[j])
    common = [(i, j) for i, t in enumerate(ta) if (j := _nearest(tb, float(t))) is not None]
    if not common:
        return dist, math.nan, math.nan
    ds = [shape_distance(pa[i], pb[j]) for i, j in common]
    k = int(np.argmax(ds))
    return dist, float(ds[k]), float(ta[common[k][0]])


def compare_recordings(base_path: Path, fine_path: Path, *more: Path, scenario: str = "",
                       changes: dict[str, tuple[Any, ...]] | None = None,
                       check_times: Sequence[float] = CHECK_TIMES, metric_tol: float = METRIC_TOL,
                       shape_tol: float = SHAPE_TOL) -> ConvergenceReport:
    """The report of recordings of the same cast at two resolutions (h, h/2) or three
    (``more``: the h/4 one)."""
    from castsim.recorder.reader import Recording
    from castsim.services.analysis.metrics import METRICS, recording_metrics

    recs = [Recording.open(p) for p in (base_path, fine_path, *more[:1])]
    values = [recording_metrics(r) for r in recs]
    finer = values[2] if len(values) > 2 else None
    metrics = [MetricChange(m.name, m.unit, m.label, values[0][m.name], values[1][m.name], m.converged,
                            None if finer is None else finer[m.name]) for m in METRICS]
    notes: list[str] = []
    dist, dmax, dmax_t = _shapes(recs[0], recs[1], check_times, notes)
    fine_dist = _shapes(recs[1], recs[2], check_times, [])[0] if len(recs) > 2 else {}
    return ConvergenceReport(scenario=scenario, changes=dict(changes or {}), metrics=metrics, shape_distance=dist,
                             shape_distance_max=dmax, shape_distance_max_t=dmax_t, metric_tol=metric_tol,
                             shape_tol=shape_tol, recordings=tuple(str(p) for p in (base_path, fine_path, *more[:1])),
                             notes=notes, shape_distance_fine=fine_dist)


def _alone(base_path: Path, path: Path, changes, check_times) -> dict[str, Any]:
    from castsim.recorder.reader import Recording
    from castsim.services.analysis.metrics import recording_metrics

    ra, rb = Recording.open(base_path), Recording.open(path)
    return {"changes": changes, "metrics": recording_metrics(rb),
            "shape_distance": _shapes(ra, rb, check_times, [])[0]}


def _line_nodes(scenario, level: int) -> int:
    """An upper estimate of the line's nodes at refinement ``level``: the leader's elements are
    about as long as the line's (5 % and 2 nodes of margin)."""
    line = scenario.line
    share = 1.0 + float(line.get("leader_length") or 0.0) / float(line["length"])
    return int(math.ceil(1.05 * line["n_elements"] * 2 ** level * share)) + 2


def shape_every(scenario, levels: int = 1, check_times: Sequence[float] = CHECK_TIMES) -> int:
    """Windows between line snapshots for `SHAPE_DT` (at least 1: every window), coarsened to
    the least spacing whose finest level (``levels`` − 1 refinements) keeps the line's Shapes
    within the recorder's `MAX_SHAPE_NODES` (a 960-element line refined to 1920 would pass it
    at 1 ms snapshots) and that still has a snapshot at each check time (s) of the cast."""
    from castsim.recorder.bounds import MAX_SHAPE_NODES

    every = max(1, int(math.floor(SHAPE_DT / scenario.coupling.window + 1e-9)))
    snapshots = MAX_SHAPE_NODES // _line_nodes(scenario, levels - 1)   # at most, counting the one at t = 0
    least = max(every, math.ceil(scenario.n_windows / max(1, snapshots - 1)))
    if least == every:
        return every
    marks = [round(t / scenario.coupling.window) for t in check_times if 0.0 < t <= scenario.duration]
    return next((k for k in range(least, scenario.n_windows + 1) if all(m % k == 0 for m in marks)), least)


def default_levels(scenario) -> tuple[int, str | None]:
    """The levels `castsim converge` runs when not told: 3, or 2 and the reason when the h/4
    cast would pass a scenario bound (a 960-element line's 3840 > line.n_elements' 2000)."""
    from castsim.errors import ScenarioError

    try:
        refinement(scenario, 2)
    except ScenarioError as exc:
        return 2, f"two levels (h, h/2): at h/4 {exc.key} {exc.reason}"
    return 3, None


def check_convergence(scenario, *, out_dir: Path | None = None, force: bool = False, levels: int = 2,
                      one_at_a_time: bool = False, check_times: Sequence[float] = CHECK_TIMES,
                      metric_tol: float = METRIC_TOL, shape_tol: float = SHAPE_TOL,
                      on_progress: Callable[[str], None] | None = None) -> ConvergenceReport:
    """Run ``scenario`` at ``levels`` (2 or 3) resolutions, and each `FACTORS` refinement
    alone with ``one_at_a_time``, in this process, recorded to ``out_dir`` (base.mcap,
    refined.mcap, refined2.mcap, alone-<factor>.mcap; a temporary folder, removed, when
    None), and compare them."""
    from castsim.errors import SimulationError
    from castsim.outputs import check_output
    from castsim.services.launcher import launch_in_process

    if levels not in (2, 3):
        raise ValueError(f"levels must be 2 or 3, not {levels!r}")
    every = shape_every(scenario, levels, check_times)
    scenario = scenario.with_overrides({"coupling.shape_every": every})
    at_level = [(scenario, {})] + [refinement(scenario, k) for k in range(1, levels)]
    casts = [(sc, f"refined h/{2 ** k}" if k else "base", ch, _RECORDINGS[k]) for k, (sc, ch) in enumerate(at_level)]
    alone = {f: refinement(scenario, 1, f) for f in FACTORS} if one_at_a_time else {}
    alone = {f: v for f, v in alone.items() if v[1]}   # a rigid rod: no rod factor
    casts += [(sc, f"{f} alone", ch, f"alone-{f}.mcap") for f, (sc, ch) in alone.items()]
    changes = {key: (a, *(ch[key][1] for _, ch in at_level[1:])) for key, (a, _) in at_level[1][1].items()}
    tmp = None
    if out_dir is None:
        tmp = tempfile.TemporaryDirectory(prefix="castsim-converge-")
        out_dir = Path(tmp.name)
    out_dir.mkdir(parents=True, exist_ok=True)
    for *_, name in casts:
        check_output(out_dir / name, force=force, flag="--force")
    try:
        for k, (sc, what, ch, name) in enumerate(casts):
            keys = ", ".join(f"{key} {v[1]:g}" for key, v in ch.items()) or "as given"
            if on_progress:
                on_progress(f"cast {k + 1}/{len(casts)} ({what}: {keys}) -> {out_dir / name}")
            try:
                launch_in_process(sc, run=f"converge{k}", out=out_dir / name, overwrite=force)
            except SimulationError as exc:   # say which cast: a finer level may fail where the base runs
                raise SimulationError(f"cast {k + 1}/{len(casts)} ({what}: {keys}) failed: {exc}",
                                      participant=exc.participant, window=exc.window, t=exc.t) from exc
        paths = [out_dir / n for n in _RECORDINGS[:levels]]
        rep = compare_recordings(*paths, scenario=scenario.name, changes=changes, check_times=check_times,
                                 metric_tol=metric_tol, shape_tol=shape_tol)
        notes = rep.notes + [f"line snapshots every {every * scenario.coupling.window * 1e3:g} ms "
                             f"(coupling.shape_every = {every}) in every cast"]
        rep = dataclasses.replace(rep, notes=notes, alone={
            f: _alone(paths[0], out_dir / f"alone-{f}.mcap", ch, check_times) for f, (_, ch) in alone.items()})
        if tmp is not None:  # the recordings go with the folder: do not name them
            rep = dataclasses.replace(rep, recordings=tuple("" for _ in rep.recordings))
        return rep
    finally:
        if tmp is not None:
            tmp.cleanup()


def format_report(rep: ConvergenceReport) -> str:
    """The human table: per metric the values at each level and the change (with three
    levels the observed order and the base's Richardson error); shape distances; the
    one-at-a-time changes and which factor moves each metric most; verdict."""
    def fmt(v: float) -> str:
        return "n/a" if not math.isfinite(v) else f"{v:.4g}"

    def pct(v: float) -> str:
        return "" if not math.isfinite(v) else f"{100 * v:+.2f}%"

    three = rep.levels >= 3
    names = ("base", "refined", "h/4")[:rep.levels]
    lines = [f"castsim converge: {rep.scenario}: {' vs '.join(names)} ("
             + ", ".join(f"{k} " + " -> ".join(f"{x:g}" for x in v) for k, v in rep.changes.items()) + ")",
             f"  {'metric':40s} " + " ".join(f"{n:>10s}" for n in names) + f" {'change':>8s}"
             + (f" {'change2':>8s} {'order':>6s} {'error':>8s}" if three else "")]
    for m in rep.metrics:
        mark = "" if not m.converged_metric else ("  ok" if m.within(rep.metric_tol) else "  MOVES")
        unit = f" ({m.unit})" if m.unit else ""
        vals = (m.base, m.refined, math.nan if m.finer is None else m.finer)[:rep.levels]
        row = (f"  {(m.label.strip() + unit):40s} " + " ".join(f"{fmt(v):>10s}" for v in vals)
               + f" {pct(m.rel_change):>8s}")
        if three:
            r = m.richardson
            order = "-" if not math.isfinite(r.order) else f"{r.order:.2f}" + ("" if r.asymptotic else "*")
            row += f" {pct(m.rel_change_fine):>8s} {order:>6s} {pct(-r.rel_error_base) if r.asymptotic else '-':>8s}"
        lines.append(row + mark)
    if three:
        lines.append("  (change: base -> refined, change2: refined -> h/4; order: observed p, * when outside "
                     f"[{ORDER_BAND[0]:g}, {ORDER_BAND[1]:g}]; error: the base's Richardson error m* - m1, only "
                     "in the asymptotic range (monotone changes, p in the band), '-' otherwise: none claimed)")
    for t, d in rep.shape_distance.items():
        fine = rep.shape_distance_fine.get(t)
        lines.append(f"  line-shape distance at t = {t:g} s: {100 * d:.1f} cm"
                     + ("" if fine is None else f", refined vs h/4 {100 * fine:.1f} cm")
                     + ("  ok" if d < rep.shape_tol and (fine is None or fine < rep.shape_tol) else "  MOVES"))
    if math.isfinite(rep.shape_distance_max):
        lines.append(f"  largest line-shape distance: {100 * rep.shape_distance_max:.1f} cm at t = "
                     f"{rep.shape_distance_max_t:g} s")
    if rep.alone:
        lines.append("  one at a time (change of the base when only that is refined):")
        lines.append(f"  {'metric':40s} " + " ".join(f"{f:>8s}" for f in rep.alone) + f" {'together':>8s}  moves most")
        for m in rep.metrics:
            lines.append(f"  {m.label.strip():40s} " + " ".join(f"{pct(rep.alone_change(f, m)):>8s}" for f in rep.alone)
                         + f" {pct(m.rel_change):>8s}  {rep.dominant(m) or '-'}")
        for t in rep.shape_distance:
            lines.append(f"  {f'line-shape distance at t = {t:g} s (cm)':40s} " + " ".join(
                f"{100 * doc['shape_distance'].get(t, math.nan):>8.1f}" for doc in rep.alone.values())
                + f" {100 * rep.shape_distance[t]:>8.1f}")
    lines.extend(f"  note: {n}" for n in rep.notes)
    verdict = "CONVERGED" if rep.converged else "NOT CONVERGED"
    lines.append(f"  verdict: {verdict} (metrics < {100 * rep.metric_tol:g} %, shape < {100 * rep.shape_tol:g} cm "
                 f"at t = {', '.join(f'{t:g}' for t in rep.shape_distance) or 'no check time'} s)")
    return "\n".join(lines)


#: The keys that set a cast's resolution and line model: a scenario that has the values of
#: a shipped, checked scenario for all of them is at a resolution `castsim converge`
#: found converged (for that scenario's design).
RESOLUTION_KEYS = ("line.n_elements", "line.dt", "line.integrator", "line.EI", "line.eta", "line.leader_length",
                   "line.leader_EI", "line.leader_eta", "line.fly_mass", "rod.model", "rod.n_elements", "rod.dt",
                   "rod.integrator", "coupling.window", "coupling.scheme")
#: The shipped scenarios and coupling schemes whose convergence is checked (README, "Convergence").
CHECKED = (("flexible", "one-way"), ("flexible-regularised", "one-way"), ("flexible-regularised", "implicit"),
           ("rigid", "one-way"), ("cast1", "implicit"))


def _resolution(sc) -> dict[str, Any]:
    out = {}
    for key in RESOLUTION_KEYS:
        table, name = key.split(".")
        src = {"line": sc.line, "rod": sc.rod}.get(table)
        out[key] = getattr(sc.coupling, name) if table == "coupling" else (src or {}).get(name)
    if out["rod.model"] != "fe":
        for k in ("rod.n_elements", "rod.dt", "rod.integrator"):
            out[k] = None
    return out


def check_args(shipped, scheme: str) -> str:
    """What `castsim converge NAME` needs beyond the name to check ``shipped`` as it was
    checked under ``scheme``: its `default_levels` when two (h/4 past a bound), the scheme."""
    sc = shipped.with_overrides({"coupling.scheme": scheme})
    levels = "" if default_levels(sc)[0] == 3 else " --levels 2"
    return levels + ("" if scheme == shipped.coupling.scheme else f" --set coupling.scheme={scheme}")


def resolution_note(scenario) -> tuple[bool, str]:
    """(checked, one line): whether ``scenario`` runs at the resolution and line model of a
    shipped scenario found converged, and what the summary says about its metrics."""
    from castsim.services.scenario import load_scenario

    mine = _resolution(scenario)
    for name, scheme in CHECKED:
        shipped = load_scenario(name)
        if _resolution(shipped.with_overrides({"coupling.scheme": scheme})) == mine:
            how = check_args(shipped, scheme)
            return True, (f"at the resolution of the shipped `{name}` ({scheme}), converged there "
                          f"(`castsim converge {name}{how}`; README, Convergence)")
    from castsim.services.scenario import bends
    if not bends(scenario.line):
        return False, ("NOT converged: Robson's chain (no bending stiffness) moves with its element count "
                       "(README, Convergence); the metrics are not results")
    return False, "not checked for convergence at this resolution: `castsim converge SCENARIO` checks it"
