"""A cast's progress line and its summary: `Progress` (stderr while it runs),
`build_summary` (the figures as one JSON-ready dict) and `format_summary` (the human text);
`json_safe` makes a dict JSON-safe (non-finite floats become null)."""
from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path
from typing import Any, Mapping, TextIO

from castsim.services.analysis.converge import ABS_FLOOR

__all__ = ["Progress", "build_summary", "format_summary", "describe_scenario", "json_safe", "num",
           "print_failure", "run_warnings", "COMPRESSION_FRACTION", "COMPRESSION_TIME", "BOOKS_TOL",
           "INTERFACE_TOL", "ENERGY_FLOOR"]

#: The run summary warns (``warnings``) when more than this share of the hinges of a line
#: without bending stiffness is in compression (a hinged chain wrinkles at the element
#: scale: its shape is not converged; a line with EI carries compression by bending, so
#: its compressed time is reported, not warned about) ...
COMPRESSION_FRACTION = 0.10
#: ... at the ends of windows adding up to more than this (s).
COMPRESSION_TIME = 0.010
#: ... or when the line's or the rod's own energy books are off by more than this share
#: of their size ...
BOOKS_TOL = 0.01
#: ... or the interface audit (the rod tip's ∫F·v against the line's ΔE − W_air − W_bend)
#: by more than this: it takes the line's force at window ends only (linear in between),
#: a quadrature first order in the window — measured −1.1 % on the default one-way
#: flexible cast while the line's own books close to 0.02 %.
INTERFACE_TOL = 0.02
#: ... and, for each of them, by more than this (J) too. No solver tolerance bounds these books
#: (the line's Newton stops at 1e-9 rad, the implicit coupling at 1e-6 of the force: far below
#: them); their error is the steppers' time discretisation, measured: a two-way 0.05 s cast of
#: flexible-regularised, its line barely loaded (1.3e-5 J), closes to 2.5e-6 J (+18 %), 8× less
#: at half the line step; 0.1 s to 1.2e-4 J (+7 %). So the floor is the energy resolution the
#: convergence check judges energies by, `castsim converge`'s ABS_FLOOR["J"] (1 mJ).
ENERGY_FLOOR = ABS_FLOOR["J"]


# ------------------------------------------------------------------------- progress
class Progress:
    """Progress of a cast on ``stream``: one updating line on a TTY, else a line every
    ``every`` s of wall time; nothing when ``quiet``."""

    def __init__(self, windows: int, window: float, *, stream: TextIO | None = None,
                 quiet: bool = False, every: float = 5.0) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.quiet = quiet
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.windows = windows
        self.window = window
        self.every = every
        self.start = time.monotonic()
        self._last = -math.inf
        self._its: list[int] = []
        self._shown = False

    def update(self, window: int, t: float, iterations: int, wall: float | None = None) -> None:
        self._its.append(int(iterations))
        if self.quiet:
            return
        now = time.monotonic()
        if not (self.tty or now - self._last >= self.every or window + 1 >= self.windows):
            return
        if self.tty and now - self._last < 0.1 and window + 1 < self.windows:
            return
        self._last = now
        elapsed = wall if wall is not None and wall > 0 else now - self.start
        rate = (window + 1) / elapsed if elapsed > 0 else math.nan
        its = self._its[-200:]
        text = (f"t = {t:7.4f} s  window {window + 1}/{self.windows}  {rate:7.0f} windows/s  "
                f"iterations {iterations} (mean {sum(its) / len(its):.2f}, max {max(its)})")
        if self.tty:
            self.stream.write("\r\x1b[K" + text)
            self._shown = True
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def done(self) -> None:
        if self._shown and not self.quiet:
            self.stream.write("\n")
            self.stream.flush()
            self._shown = False


# -------------------------------------------------------------------------- summary
def num(v: Any) -> float:
    """``float(v)``, NaN when ``v`` is not a number."""
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _rel(balance: float, ref: float) -> float:
    return balance / abs(ref) if ref and math.isfinite(ref) else math.nan


def run_warnings(s: Mapping[str, Any], *, compression_time: float = COMPRESSION_TIME,
                 books_tol: float = BOOKS_TOL, interface_tol: float = INTERFACE_TOL,
                 energy_floor: float = ENERGY_FLOOR) -> list[str]:
    """What in `build_summary`'s figures ``s`` makes the run's results doubtful (one
    sentence each): a line without bending stiffness (``s["line_bending"]`` false) in
    compression over more than `COMPRESSION_FRACTION` of its hinges at window ends adding
    up to more than ``compression_time`` s (``s["compressed_time"]``), the line's or the rod's books off by more than
    ``books_tol`` of their size, or the interface audit by more than ``interface_tol`` — each
    also by more than ``energy_floor`` J."""
    out = []
    t_c = num(s.get("compressed_time"))
    if t_c > compression_time and not s.get("line_bending"):
        out.append(f"the line is in compression over more than {100 * COMPRESSION_FRACTION:g} % of its hinges "
                   f"for {t_c * 1e3:.0f} ms (at most {100 * num(s.get('compressed_fraction_max')):.0f} %): "
                   f"a hinged chain wrinkles at the element scale, its shape and speeds are not converged")
    books = (("interface audit", "energy_balance", "energy_balance_rel", interface_tol),
             ("line energy books", "line_balance", "line_balance_rel", books_tol))
    for label, key, rel_key, tol in books:
        rel = num(s.get(rel_key))
        if abs(rel) > tol and not abs(num(s.get(key))) <= energy_floor:
            out.append(f"{label} off by {num(s.get(key)):+.3g} J ({100 * rel:+.2f} %, tolerance {100 * tol:g} %)")
    rod = s.get("rod_energy")
    if (isinstance(rod, Mapping) and abs(num(rod.get("residual_rel"))) > books_tol
            and not abs(num(rod.get("residual"))) <= energy_floor):
        out.append(f"rod energy books off by {num(rod.get('residual')):+.3g} J "
                   f"({100 * num(rod.get('residual_rel')):+.2f} %, tolerance {100 * books_tol:g} %)")
    return out


def build_summary(scenario, result: Mapping[str, Any], *, mode: str, run: str, out: Path,
                  wall_total: float, books_tol: float = BOOKS_TOL,
                  interface_tol: float = INTERFACE_TOL, energy_floor: float = ENERGY_FLOOR) -> dict[str, Any]:
    """The run's figures as one JSON-ready dict (from ``CastResult.to_dict()``), with
    ``warnings`` (a list of sentences: the scenario's plausibility warnings, then
    `run_warnings` with these tolerances)."""
    from castsim.services.scenario import bends
    its = result.get("iterations")
    it_mean = result.get("iterations_mean")
    it_max = result.get("iterations_max")
    if it_mean is None and isinstance(its, list) and its:
        it_mean, it_max = sum(its) / len(its), max(its)
    w = num(result.get("interface_work"))
    de = num(result.get("line_energy_change"))
    wa = num(result.get("air_work"))
    wb = num(result.get("bend_work", 0.0))  # the line's bending dampers (0 without them)
    wd = num(result.get("damp_work", 0.0))  # its other internal dampers (a third party's axial ones)
    balance = w - (de - wa - wb - wd)
    ref = de - wa - wb - wd
    size = out.stat().st_size if out.exists() else 0
    wtip = num(result.get("line_work_tip"))
    comp = [num(x) for x in (result.get("compressed_fraction") or [])]
    window = scenario.coupling.window
    rod_energy = result.get("rod_energy")
    summary = {
        "ok": True,
        "scenario": scenario.name,
        "line_elements": scenario.line.get("n_elements"),
        "fly_mass": float(scenario.line.get("fly_mass") or 0.0),
        "run": run,
        "mode": mode,
        "rod": scenario.rod["model"],
        "scheme": result.get("scheme", scenario.coupling.scheme),
        "relaxation": result.get("relaxation", ""),
        "interface_jacobian": bool(result.get("interface_jacobian", scenario.coupling.interface_jacobian)),
        "windows": int(result.get("windows", scenario.n_windows)),
        "window": scenario.coupling.window,
        "sim_time": num(result.get("sim_time")),
        "wall_time": wall_total,
        "cast_wall_time": num(result.get("wall_time")),
        "real_time_factor": num(result.get("real_time_factor")),
        "peak_fly_speed": num(result.get("peak_fly_speed")),
        "peak_fly_time": num(result.get("peak_fly_time")),
        "iterations_mean": num(it_mean),
        "iterations_max": int(it_max) if it_max is not None else None,
        "iterations_total": result.get("iterations_total"),
        "unconverged_windows": result.get("unconverged_windows", 0),
        "fallback_windows": result.get("fallback_windows", 0),  # a stalled IQN-ILS fell back (orchestrator/stall.py)
        "restarts": result.get("restarts", 0),
        "interface_work": w,
        "line_energy_change": de,
        "air_work": wa,
        "bend_work": wb,
        "damp_work": wd,
        "line_work_tip": num(result.get("line_work_tip")),
        "energy_balance": balance,
        "energy_balance_rel": _rel(balance, ref),
        # the line's own books: its tip work against its ΔE − W_air − W_bend − W_damp
        "line_balance": wtip - ref,
        "line_balance_rel": _rel(wtip - ref, ref),
        "rod_energy": dict(rod_energy) if isinstance(rod_energy, Mapping) else None,
        "line_bending": bends(scenario.line, leader=False),  # the line (not only its leader) has EI
        "compressed_fraction_max": max(comp) if comp else 0.0,
        "compressed_time": window * sum(1 for c in comp if c > COMPRESSION_FRACTION),
        "out": str(out),
        "out_bytes": size,
        "warnings": list(getattr(scenario, "warnings", ())),   # plausibility (services/scenario.py)
    }
    summary["warnings"] += run_warnings(summary, books_tol=books_tol, interface_tol=interface_tol,
                                         energy_floor=energy_floor)
    return summary


def _rod_words(s: Mapping[str, Any]) -> str:
    """"fe rod", or "third-party rod" when ``--rod-command`` ran instead of the built-in."""
    rod = (s.get("participants") or {}).get("rod", "")
    return "third-party rod" if rod.startswith("third-party") else f"{s['rod']} rod"


def format_summary(s: Mapping[str, Any]) -> str:
    """Human-readable summary of `build_summary`'s dict."""
    lines = [
        f"castsim run: {s['scenario']} ({_rod_words(s)}, {s['scheme']}"
        + (f", {s['relaxation']}" if s.get("relaxation") else "")
        + (", interface Jacobian" if s.get("interface_jacobian") and s["scheme"] != "one-way" else "")
        + f", {s['mode']}): {s['windows']} windows of {s['window'] * 1e3:g} ms = {s['sim_time']:.3f} s simulated",
        f"  wall time         {s['wall_time']:.2f} s (cast {s['cast_wall_time']:.2f} s)",
        f"  real-time factor  {s['real_time_factor']:.3f} (simulated / wall time of the cast)",
        f"  iterations        mean {s['iterations_mean']:.2f}, max {s['iterations_max']} per window"
        + (f"; {s['fallback_windows']} windows stalled and fell back" if s.get("fallback_windows") else ""),
        f"  interface energy  rod tip work {s['interface_work']:.4f} J vs line ΔE − W_air"
        + (" − W_bend" if s.get("bend_work") else "") + (" − W_damp" if s.get("damp_work") else "") + " "
        f"{s['line_energy_change'] - s['air_work'] - s.get('bend_work', 0.0) - s.get('damp_work', 0.0):.4f} J: "
        f"balance {s['energy_balance']:+.2e} J "
        f"({100 * s['energy_balance_rel']:+.3f} %)",
        _rod_books_line(s),
        f"  recording         {s['out']} ({s['out_bytes'] / 1e6:.2f} MB, finalized)",
    ]
    results = _metric_lines(s["metrics"], s.get("convergence") or {}, s.get("sim_time")) if s.get("metrics") else []
    if s.get("fly_mass"):  # the raw free-end peak means something only with a fly's mass
        raw = num((s.get("metrics") or {}).get("fly_speed_raw_peak"))
        if not math.isfinite(raw):
            raw = num(s.get("peak_fly_speed"))
        where = (f"mesh-dependent: {s.get('line_elements')} line elements" if "line" not in (s.get("third_party") or {})
                 else f"the third-party line at its own resolution: {s.get('line_resolution') or 'not reported'}")
        results.append(f"  peak fly speed    {raw:.2f} m/s, the raw free end at the line's steps "
                       f"({where}; not a result)")
    lines[3:3] = results
    lines += [f"  warning           {w}" for w in s.get("warnings") or ()]
    if s.get("participants"):  # what ran (a third-party rod/line is named, not described)
        lines.insert(1, "  participants      " + "; ".join(f"{k}: {v}" for k, v in s["participants"].items()))
    return "\n".join(lines)


def _rod_books_line(s: Mapping[str, Any]) -> str:
    """The rod's energy books as one summary line ("n/a" when the rod reports none)."""
    e = s.get("rod_energy")
    if not isinstance(e, Mapping):
        why = ("not reported by the third-party rod: its energy books are not known"
               if "rod" in (s.get("third_party") or {}) else
               "massless, prescribed motion" if s.get("rod") == "rigid" else "not reported by the rod")
        return f"  rod energy        n/a ({why})"
    frame = num(e.get("frame_work"))
    worst = ""
    if "window_residual_max" in e:
        worst = f"; worst window {int(num(e.get('window_residual_window')))}: {num(e['window_residual_max']):+.2e} J"
    return (f"  rod energy        drive work {num(e.get('drive_work')):.4f} J"
            + (f" (frame {frame:.4f} J)" if frame else "")
            + f" = ΔE {num(e.get('energy_change')):.4f} + damping {num(e.get('damping_work')):.4f}"
            f" + to the line {num(e.get('line_work')):.4f} J: residual {num(e.get('residual')):+.2e} J "
            f"({100 * num(e.get('residual_rel')):+.3f} %){worst}")


def _metric_lines(metrics: Mapping[str, float], convergence: Mapping[str, Any], sim_time: Any = None) -> list[str]:
    """The metrics block (`castsim.services.analysis.metrics`), headed by whether they are
    converged; a cast that ends before the loop turns over says so (its loop metrics are missing)."""
    from castsim.services.analysis.metrics import METRICS

    out = [f"  metrics           {convergence.get('note', 'not checked for convergence')}"]
    for m in METRICS:
        v = num(metrics.get(m.name))
        if not m.converged or not math.isfinite(v):
            continue
        out.append(f"    {m.label.strip():36s} {v:10.4g} {m.unit}")
    if not math.isfinite(num(metrics.get("turnover_time"))):
        within = f" within the {num(sim_time):.3f} s simulated" if math.isfinite(num(sim_time)) else ""
        out.append(f"    {'turn-over':36s} not reached{within}: cut short before the loop turned over "
                   "(or none formed); no loop metrics")
    return out


def json_safe(obj: Any) -> Any:
    """``obj`` with every non-finite float (in dicts, lists, tuples) replaced by None."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


def _line_physics(line) -> str:
    """The opt-in line physics given (issue 12), e.g. ", EI 0.001 N·m², leader 2.7 m"; "" for Robson's chain."""
    parts = [f"{label} {line[k]:g} {unit}" for k, label, unit in (
        ("EI", "EI", "N·m²"), ("eta", "η", "s"), ("leader_length", "leader", "m"),
        ("leader_eta", "leader η", "s"), ("fly_mass", "fly", "kg"))
        if k in line]
    if "stations" in line:   # a line by stations (services/designer/line_stations.py)
        parts.insert(0, f"{len(line['stations'])} stations" + (f", AFTM {line['aftm']}" if "aftm" in line else ""))
    elif "aftm" in line:   # a line by AFTM weight (services/designer/aftm.py)
        parts.insert(0, f"AFTM {line['aftm']} {line.get('taper', 'WF')}")
    return "".join(", " + p for p in parts)


def describe_scenario(sc) -> str:
    """One line: the scenario's duration, windows, rod, line and coupling."""
    rod = sc.rod
    rod_txt = (f"FE rod, {rod['n_elements']} elements, dt {rod['dt']:g} s, {rod['integrator']}"
               if rod["model"] == "fe" else f"rigid rod, {rod['length']:g} m")
    c = sc.coupling
    return (f"{sc.name}: {sc.duration:g} s = {sc.n_windows} windows of {c.window:g} s; {rod_txt}; "
            f"line {sc.line['length']:g} m, {sc.line['n_elements']} elements, {sc.line['integrator']} "
            f"dt {sc.line['dt']:g} s{_line_physics(sc.line)}; coupling {c.scheme}"
            + (f" ({c.relaxation})" if c.scheme == "implicit" else "")
            + (f", interface Jacobian {'on' if c.interface_jacobian else 'off'}" if c.scheme != "one-way" else ""))


def print_failure(command: str, message: str, *, as_json: bool, **info: Any) -> None:
    """Say why ``castsim <command>`` failed: one JSON object ``{"ok": false, "error": ...,
    **info}`` on stdout when ``as_json``, else ``castsim <command>: error: <message>`` on stderr."""
    if as_json:
        print(json.dumps(json_safe({"ok": False, "error": message, **info})), flush=True)
    else:
        print(f"castsim {command}: error: {message}", file=sys.stderr, flush=True)
