"""The unmeasured inputs' plausible ranges, each with its source: one typed table (issue 21).

``RANGES[name]`` is a `Range`. ``name`` is a dotted scenario key
(`castsim.services.scenario_model.KEYS`), or, for an input the scenario has no key for yet,
a name whose `Range.fixed` is the value the model always uses. `value` reads an input from a
validated scenario as a number in the range's unit (``rod.braking = "critical"`` is ζ = 1).
`Range.scale` says how a sampler (``scipy.stats.qmc``) spreads draws: uniform in the value
or in its logarithm. An input with `Range.regulariser` has a shipped option whose value was
chosen for numerics, outside the physical range (`flexible-regularised`); a value outside is
shown as a *regulariser*, and ensembles do not sample it by default (the soft end of its range
is not converged at the shipped resolutions); nor one with `Range.resolved` False (its value
is physical, the soft end of its range not converged). docs/README-solvers.md, "Unmeasured inputs", has the table.
"""
from __future__ import annotations

import math
from typing import Any, Literal, Mapping, NamedTuple

__all__ = ["Range", "RANGES", "value", "range_line"]


class Range(NamedTuple):
    """A plausible range [lo, hi] in ``unit``, and where it comes from."""

    lo: float
    hi: float
    unit: str
    source: str
    scale: Literal["linear", "log"] = "linear"
    regulariser: bool = False    # a shipped option's value is chosen for numerics, outside [lo, hi]
    fixed: float | None = None   # not a scenario key: the value the model uses
    quantity: str = ""           # what the range measures when it is not the key's value itself
    resolved: bool = True        # False: the shipped resolution does not converge the range's soft end


# The line's bending rate in the loop: the viscous moment η·κ̇ is 1.4–4× the elastic one at
# η = 50 ms, so |κ̇/κ| ≈ 28–80 1/s: 30–80 1/s (docs/README-solvers.md, "The line's physical
# damping"). A Kelvin–Voigt η has the loss factor tan δ = ω·η, so η = tan δ / ω.
_RATE = (30.0, 80.0)  # 1/s
_TAN_PVC = (0.1, 0.5)      # plasticised PVC / polyurethane coatings near room temperature
_TAN_NYLON = (0.02, 0.1)   # nylon 6,6 monofilament, dry to humid


def _eta_range(tan: tuple[float, float]) -> tuple[float, float]:
    """η (s) of the loss factors ``tan`` (lo, hi) at the rates above: tan δ / ω."""
    return tan[0] / _RATE[1], tan[1] / _RATE[0]


def _leader_ei(E: float, d: float = 0.35e-3) -> float:
    """E π d⁴ / 64 (N·m²) of the shipped level leader (d m, E Pa)."""
    return E * math.pi * d**4 / 64.0


def _disc(cd: float, d: float) -> float:
    """C_D·A (m²) of a disc of diameter ``d`` m."""
    return cd * math.pi * d**2 / 4.0


RANGES: dict[str, Range] = {
    "line.EI": Range(
        1e-5, 3e-4, "N·m²", scale="log", regulariser=True, source=(
            "E π d⁴/64 of a coated braided line: lo E = 0.5 GPa (Gatti-Bono & Perkins 2004's "
            "yarn line) at the 0.9 mm tip (1.6e-5; a limp PVC coat less), hi E = 2 GPa (a "
            "polyester-core-dominated section) at the 1.3 mm belly (2.8e-4; measured-cast.md's "
            "diameters). The peer flycastsim's 0.02-0.06 would need E ≈ 4e11 Pa (unit in doubt). "
            "The default flexible ships 1e-4 (E ≈ 1.7 GPa at the 1.04 mm belly), converged at 960 "
            "elements; flexible-regularised's 1e-3 is a regulariser: the least belly EI whose line "
            "converges at 120 elements; 1e-4 still kinks there (line-literature.md)")),
    "line.leader_EI": Range(
        _leader_ei(2e9), _leader_ei(4e9), "N·m²", source=(
            "E π d⁴/64 at the shipped leader_diameter 0.35 mm with nylon monofilament E = 2-4 GPa "
            "(measured-cast.md)")),
    "line.eta": Range(
        *_eta_range(_TAN_PVC), "s", scale="log", regulariser=True, source=(
            "the line's η = tan δ / ω: typical loss factors tan δ 0.1-0.5 of plasticised PVC/polyurethane "
            "coats (Sepe, Dynamic Mechanical Analysis for Plastics Engineering, 1998; Menard, Dynamic "
            "Mechanical Analysis) at the loop's bending rates 30-80 1/s (viscous 1.4-4× elastic at "
            "50 ms); the leader's too where line.leader_eta is absent. The default flexible ships 5 ms "
            "(tan δ 0.25 at 50 1/s); flexible-regularised's 50 ms is a regulariser")),
    "line.leader_eta": Range(
        *_eta_range(_TAN_NYLON), "s", scale="log", source=(
            "the nylon leader's η = tan δ / ω: loss factors tan δ 0.02-0.1 of nylon 6,6 monofilament "
            "(dry ≈ 0.02-0.03, water-conditioned 0.05-0.1; Sepe 1998, Menard) at the loop's 30-80 1/s. "
            "The default flexible ships 1 ms (converged at 960 elements); the soft end 0.25 ms is not "
            "(fly speed -4.8 %, loop height +2.4 % at h/2), so ensembles hold it unless --inputs names it; "
            "a scenario without the key damps its leader at line.eta (tied to it)"), resolved=False),
    "line.Cs": Range(
        0.0025, 0.02, "", source=(
            "skin friction on the wetted area (F = Cs ρ π r L v²): the paper's 0.005 (errata.md); "
            "lo half of it (a smooth turbulent flat plate ~0.003), hi typical tangential "
            "coefficients of towed cables (~0.01-0.02; Hoerner, Fluid-Dynamic Drag, 1965)")),
    "line.drag_scale": Range(
        0.8, 1.3, "", fixed=1.0, quantity="factor on Robson's normal drag law C_D(Re)", source=(
            "the scatter of measured smooth-cylinder C_D about the standard curve (±10-20 %, e.g. White, "
            "Fluid Mechanics, ch. 7) and up to +30 % for a textured or vibrating line; no scenario "
            "key yet: the model uses Robson's law as it is (errata.md)")),
    "line.rho_air": Range(
        0.90, 1.30, "kg/m³", source=(
            "ideal gas ρ = p/(R T) over fishing conditions: ISA pressure at 0-2000 m (1013-795 hPa), "
            "0-35 °C (1.29 at sea level and 0 °C, 0.90 at 2000 m and 35 °C; ISA sea level 1.225)")),
    "line.fly_mass": Range(
        5e-5, 2e-4, "kg", source=(
            "estimate: a dressed dry fly on hook size 12-14 weighs 0.05-0.2 g (the hook wire alone "
            "~0.03-0.06 g); the shipped 0.1 g is its middle (flexible.toml)")),
    "line.fly_drag_area": Range(
        _disc(0.3, 5e-3), _disc(1.0, 14e-3), "m²", scale="log", source=(
            "estimate: the fly's hackle as a porous disc of 5-14 mm diameter with C_D 0.3-1 (a solid "
            "disc 1.1-1.2, screens less; Hoerner 1965); the shipped 2e-5 (a 5 mm solid disc) is "
            "near its low end")),
    "rod.damping_ratio": Range(
        0.0, 0.01, "", fixed=0.0, quantity="the rod's structural damping ratio ζ before t2", source=(
            "carbon-epoxy laminates: typical loss factors 0.2-2 % (ζ = tan δ / 2 ≤ 1 %; Adams & Bacon, "
            "J. Composite Materials 7, 1973); the model has none before t2 (the paper's), which "
            "loses < 2 % of the first mode's amplitude over the 0.15 s stroke")),
    "rod.braking": Range(
        0.5, 2.0, "", quantity="ζ of the first bending mode from t2 (\"critical\" = 1)", source=(
            "not measured: the paper's \"critical damping\" emulates the angler's stop (errata.md); "
            "Cast #1's tip counter-flexes once (MCF at +0.058 s) and is nearly still by +0.15 s "
            "(measured-cast.md): settling in about one half-cycle, ζ of order 1; judgement: "
            "half to twice critical")),
}


def value(name: str, scenario: Any) -> float | None:
    """The input ``name`` of a validated `Scenario` as a number in its range's unit; None when it
    does not apply (a key left out, a rigid rod) or cannot be put in that unit (braking as η 1/s)."""
    r = RANGES[name]
    table, key = name.split(".", 1)
    tab: Mapping[str, Any] = getattr(scenario, table)
    if table == "rod" and tab.get("model") != "fe":
        return None
    if r.fixed is not None:
        return r.fixed
    v = tab.get(key)
    if name == "rod.braking":
        return {"critical": 1.0, "none": 0.0}.get(v) if isinstance(v, str) else None
    return None if v is None or isinstance(v, bool) else float(v)


def _num(v: float) -> str:
    return f"{v:.3g}"


def _absent(name: str, scenario: Any) -> str:
    """What a key the scenario leaves out stands for where the scenario sets it otherwise."""
    line = scenario.line
    if name == "line.leader_eta" and "leader_length" in line:
        return f"absent (the leader at line.eta, {_num(line.get('eta', 0.0))} s)"
    if name == "line.EI" and "stations" in line:
        return "absent (EI by [[line.stations]])"
    if name == "line.leader_EI" and "leader_stations" in line:
        return "absent (EI by [[line.leader_stations]])"
    return "absent"


def range_line(name: str, scenario: Any) -> str:
    """One line for ``castsim scenarios show``: ``key = value unit (plausible lo–hi; source)``."""
    r = RANGES[name]
    unit = f" {r.unit}" if r.unit else ""
    raw = getattr(scenario, name.split(".", 1)[0]).get(name.split(".", 1)[1])
    v = value(name, scenario)
    if name.startswith("rod.") and scenario.rod.get("model") != "fe":
        shown = "n/a (rigid rod)"
    elif v is None:
        shown = f"{raw!r} (1/s; the range is in ζ = η/2ω₁)" if isinstance(raw, (int, float)) else _absent(name, scenario)
    else:
        shown = f"{_num(v)}{unit}" + (f" ({raw!r})" if isinstance(raw, str) else "")
        if r.fixed is not None:
            shown += " (no key: fixed)"
        if not r.lo <= v <= r.hi:
            shown += " [regulariser, outside]" if r.regulariser else " [outside]"
    what = f"{r.quantity}; " if r.quantity else ""
    return f"{name} = {shown}  ({what}plausible {_num(r.lo)}–{_num(r.hi)}{unit}, {r.scale}; {r.source})"
