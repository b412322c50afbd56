"""``castsim rod-info``: a scenario's FE rod without a cast — mass, balance, swing weight,
frequencies, tip deflection, action, per-section mass and EI.

    castsim rod-info [SCENARIO] [--set KEY=VALUE ...] [--load N ...] [--grip M]
        [--elements N] [--plot OUT.png [-f]] [--json]

Figures (definitions in `castsim.services.rod_fe.solver.properties`): mass; balance point
from the butt; swing weight = moment of inertia about the butt and about a grip point
``--grip`` m up (default 0.15 m); the first three bending frequencies clamped at the butt
(linear, at ``--elements``, default the scenario's rod.n_elements); the tip deflection of
the rod clamped horizontal under a downward tip force (default 1 N and the weight of the
scenario's line, leader and fly included), linear (Euler–Bernoulli) and nonlinear (FE);
the self-weight sag; the action (where the rod bends under a tip load: its curvature
centroid, 0 butt … 1 tip, "butt" < 0.45 ≤ "mid" < 0.55 ≤ "tip"); each section's place,
mass, OD/ID and EI at both ends (of a ``[rod.profile]``: each interval between stations,
OD and EI, no ID). ``--plot``: deflection curves, EI(s) and mass per length
along the rod. ``--json``: exactly one JSON object, SI units.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from castsim.errors import CastsimError, SetupError, exit_code
from castsim.services.argtypes import key_value as _key_value
from castsim.services.argtypes import positive_int as _positive_int

__all__ = ["add_arguments", "main", "HELP", "EPILOG", "tubes", "properties_dict", "format_properties"]

HELP = "a scenario's FE rod without a cast: mass, balance, swing weight, frequencies, deflection, action"
EPILOG = "Exit code: 0 printed, 1 the solver failed, 2 invalid scenario/arguments."


def _positive_newtons(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a force in N, got {text!r}") from None
    if not (math.isfinite(v) and 0 < v <= 1000):
        raise argparse.ArgumentTypeError(f"a tip force must be in (0, 1000] N, got {text!r}")
    return v


def _grip(text: str) -> float:
    from castsim.services.designer.units import UnitError, parse_length
    try:
        try:
            v = float(text)   # a bare number: metres
        except ValueError:
            v = parse_length(text)
    except UnitError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    if not (math.isfinite(v) and 0 <= v <= 2):
        raise argparse.ArgumentTypeError(f"the grip point must be in [0, 2] m, got {text!r}")
    return v


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", nargs="?", default=None, metavar="SCENARIO",
                   help="a shipped scenario name or a TOML file (default: flexible); its rod must be "
                        "rod.model = \"fe\" (sections, stations or a profile)")
    p.add_argument("--set", dest="overrides", action="append", type=_key_value, default=[],
                   metavar="KEY=VALUE", help="any dotted scenario key, e.g. --set 'rod.sections[2].od_top=\"2.1 mm\"'")
    p.add_argument("--load", dest="loads", action="append", type=_positive_newtons, default=None, metavar="N",
                   help="a downward tip force in N (repeatable; default: 1 N and the line's weight)")
    p.add_argument("--grip", type=_grip, default=0.15, metavar="M",
                   help="grip point of the swing weight, m from the butt or with a unit (default 0.15)")
    p.add_argument("--elements", type=_positive_int, default=None, metavar="N",
                   help="FE elements for frequencies and nonlinear statics (default: rod.n_elements)")
    p.add_argument("--plot", "-o", "--out", dest="plot", default=None, metavar="OUT.png",
                   help="write deflection curves, EI(s) and mass(s) along the rod (refused if it exists)")
    p.add_argument("-f", "--force", action="store_true", help="overwrite an existing --plot file")
    p.add_argument("--json", action="store_true", help="print exactly one JSON object (SI units)")


def tubes(rod: dict[str, Any]) -> tuple[Any, float | list[float]]:
    """The scenario rod's `TubeSection` list (or its `StiffnessProfile`) and its overlap
    (one value or one per joint)."""
    from castsim.services.rod_fe.solver import TubeSection
    if "profile" in rod:
        from castsim.services.rod_fe.solver.profile import StiffnessProfile
        return StiffnessProfile(**rod["profile"]), rod["overlap"]
    secs = [TubeSection(s["length"], s["od_bottom"], s["id_bottom"], s["od_top"], s["id_top"], s["E"],
                        s.get("ferrule_od"), s.get("name", "")) for s in rod["sections"]]
    return secs, rod["overlap"]


def properties_dict(sc, props, loads_info: list[dict[str, Any]]) -> dict[str, Any]:
    """The JSON object of ``castsim rod-info --json`` (SI units)."""
    m = props.mass
    return {
        "ok": True, "scenario": sc.name, "length": props.length, "elements": props.n_elements,
        "mass": m.mass, "balance_point": m.balance_point, "balance_fraction": m.balance_point / props.length,
        "swing_weight": {"butt": m.I_butt, "grip": m.I_grip, "grip_point": m.grip},
        "frequencies": list(props.frequencies),
        "tip_compliance": props.compliance, "self_weight_sag": props.sag,
        "action": {"class": props.action, "curvature_centroid": props.curvature_centroid,
                   "angle_ratio": props.angle_ratio},
        "deflections": [{"label": d.label, "force": d.force, "linear": d.linear, "nonlinear": d.nonlinear,
                         "tip_angle": d.angle, **info} for d, info in zip(props.deflections, loads_info)],
        "sections": [dict(vars(s)) for s in props.sections],
        "warnings": list(sc.warnings),
    }


def format_properties(d: dict[str, Any]) -> str:
    """Human text of `properties_dict` (lengths in m and mm, mass in g)."""
    L = d["length"]
    ft = L / 0.3048
    sw = d["swing_weight"]
    f = d["frequencies"]
    a = d["action"]
    out = [
        f"castsim rod-info: {d['scenario']} — FE rod, {_pieces(d['sections'])}, {d['elements']} elements",
        f"  length            {L:.3f} m ({int(ft)} ft {(ft - int(ft)) * 12:.1f} in)",
        f"  mass              {d['mass'] * 1e3:.1f} g",
        f"  balance point     {d['balance_point']:.3f} m from the butt ({100 * d['balance_fraction']:.1f} % of the length)",
        # g·m² as well: the unit rod makers and other tools (flycastsim) quote
        f"  swing weight      {sw['butt']:.4f} kg·m² ({sw['butt'] * 1e3:.1f} g·m²) about the butt, "
        f"{sw['grip']:.4f} kg·m² ({sw['grip'] * 1e3:.1f} g·m²) about the grip ({sw['grip_point']:.2f} m up)",
        f"  frequencies       {', '.join(f'{x:.2f}' for x in f)} Hz (first {len(f)} bending modes, clamped at the butt)",
        f"  action            {a['class']} (bends at {a['curvature_centroid']:.2f} of the length from the butt; "
        f"angle ratio {a['angle_ratio']:.2f})",
        f"  self-weight sag   {d['self_weight_sag'] * 1e3:.1f} mm at the tip (clamped horizontal at the butt)",
        "  tip deflection    clamped horizontal at the butt, downward tip force, no self-weight:",
        f"    {'load':<28} {'force':>9} {'linear':>10} {'nonlinear':>10} {'tip angle':>10}",
    ]
    for x in d["deflections"]:
        out.append(f"    {x['label']:<28} {x['force']:>7.4f} N {x['linear'] * 1e3:>7.1f} mm {x['nonlinear'] * 1e3:>7.1f} mm "
                   f"{math.degrees(x['tip_angle']):>8.1f}°")
    profile = d["sections"][0]["id_bottom"] is None
    out.append(f"  {'profile' if profile else 'sections':<17} from the butt; "
               f"{'OD' if profile else 'OD/ID'} in mm at the bottom → top; EI in N·m²:")
    out.append(f"    {'name':<12} {'from':>6} {'to':>6} {'length':>7} {'mass':>7}   {'OD':>13}   {'ID':>13}   {'EI':>15}")
    for s in d["sections"]:
        out.append(f"    {s['name'][:12]:<12} {s['start']:>6.3f} {s['end']:>6.3f} {s['length']:>5.3f} m "
                   f"{s['mass'] * 1e3:>5.1f} g   {s['od_bottom'] * 1e3:>5.2f} → {s['od_top'] * 1e3:<5.2f}   "
                   f"{_mm(s['id_bottom']):>5} → {_mm(s['id_top']):<5}   {s['EI_bottom']:>6.3g} → {s['EI_top']:<6.3g}")
    out += [f"  warning           {w}" for w in d["warnings"]]
    return "\n".join(out)


def _pieces(sections: list[dict[str, Any]]) -> str:
    n = len(sections)
    return f"a profile of {n + 1} stations" if sections[0]["id_bottom"] is None else f"{n} sections"


def _mm(v: float | None) -> str:
    return "—" if v is None else f"{v * 1e3:.2f}"


def plot(props, sections, overlap, density: float, out: Path) -> Path:
    """Deflection curves (nonlinear FE, linear dashed tip), EI(s) and ρA(s) along the rod."""
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from castsim.services.rod_fe.solver.properties import bending_stiffness, mass_per_length

    fig = Figure(figsize=(8, 9))
    ax1, ax2, ax3 = fig.subplots(3, 1)
    L = props.length
    ax1.plot([0, L], [0, 0], color="0.6", lw=1, label="unloaded")
    for d in props.deflections:
        p = d.positions
        name = d.label if d.label.endswith(" N") else f"{d.label}, {d.force:.3g} N"
        line, = ax1.plot(p[:, 0], p[:, 1], label=f"{name}: FE, nonlinear")
        ax1.plot([L], [-d.linear], "x", color=line.get_color(), label=f"{name}: linear (tip)")
    ax1.set_aspect("equal", adjustable="datalim")
    ax1.set_xlabel("x (m)")
    ax1.set_ylabel("y (m)")
    ax1.set_title("tip deflection, rod clamped horizontal at the butt")
    ax1.legend(fontsize=7)
    s = np.linspace(0.0, L, 2001)[1:-1]
    ax2.semilogy(s, bending_stiffness(s, sections, overlap))
    ax2.set_ylabel("EI (N·m²)")
    ax3.plot(s, 1e3 * mass_per_length(s, sections, overlap, density))
    ax3.set_ylabel("mass per length (g/m)")
    ax3.set_xlabel("s from the butt (m)")
    for ax in (ax1, ax2, ax3):
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    FigureCanvasAgg(fig)
    fig.savefig(out, dpi=110)
    return out


def main(args: argparse.Namespace) -> int:
    from castsim.services.scenario import line_mass, load_scenario
    from castsim.services.analysis.summary import json_safe, print_failure

    def fail(message: str, code: int) -> int:
        print_failure("rod-info", message, as_json=args.json)
        return code

    try:
        sc = load_scenario(args.scenario).with_overrides(dict(args.overrides))
        if sc.rod["model"] != "fe":
            raise SetupError(f"{sc.name}: rod.model = \"{sc.rod['model']}\": rod-info needs the FE rod's "
                             f"sections (rod.model = \"fe\" with [[rod.sections]], [[rod.stations]] or [rod.profile])")
        out = None
        if args.plot is not None:
            from castsim.views.cli import check_image
            check_image(args.plot, args.force, flag="--plot")
            out = Path(args.plot)
    except CastsimError as exc:
        return fail(str(exc), exit_code(exc))

    from castsim.services.rod_fe.solver import RodError
    from castsim.services.rod_fe.solver.properties import rod_properties

    g = sc.gravity
    if args.loads:
        loads = [(f"{P:g} N", P) for P in args.loads]
        info = [{} for _ in loads]
    else:
        m_line = line_mass(sc.line)
        loads = [("1 N", 1.0), (f"line weight ({m_line * 1e3:.1f} g)", m_line * (g or 9.81))]
        info = [{}, {"line_mass": m_line}]
    secs, overlap = tubes(sc.rod)
    r = sc.rod
    try:
        props = rod_properties(secs, overlap, density=r["density"], poisson=r["poisson"],
                               shear_factor=r["shear_factor"], n_elements=args.elements or r["n_elements"],
                               loads=loads, gravity=g, grip=args.grip)
    except (RodError, ValueError) as exc:
        return fail(f"rod solver: {exc}", 1)
    d = properties_dict(sc, props, info)
    if out is not None:
        plot(props, secs, overlap, r["density"], out)
        d["plot"] = str(out)
    if args.json:
        print(json.dumps(json_safe(d)), flush=True)
    else:
        print(format_properties(d), flush=True)
        if out is not None:
            print(f"  plot              {out}", flush=True)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit("use: castsim rod-info")
