"""A fly line or leader from stations: diameter, mass per length and EI along it.

``[[line.stations]]`` (s from the rod tip, the last at ``line.length``) and
``[[line.leader_stations]]`` (s from the leader's start, the line's free end; the last
station is the leader's length) give at each station ``d`` (m), optionally ``mass``
(kg/m) or, for the line, ``mass_shape`` (a factor × the mean, scaled so that the last
30 ft, the fly end's head the AFTMA standard weighs, weigh ``line.aftm``'s grains), and
optionally ``EI`` (N·m²). Each is linear in s between stations.

Per chain element [a, b] (exact for the piecewise-linear profile):

* radius r = ½ · mean diameter ∫d ds/(b − a) (the drag sees the mean diameter);
* mass ∫ m ds; without ``mass``/``mass_shape`` it is ρ π r² (b − a), as `LineParams.tapered`;
* EI mean ∫ EI ds/(b − a) from the stations' EI, or E π (2r)⁴/64 from a modulus E
  (``line.E`` / ``line.leader_E``: a solid round filament; nylon 6,6 monofilament
  E ≈ 2–4 GPa, `NYLON_E`).

Pure Python (no numpy): the scenario check uses it. Every error is a ValueError naming
the station, ``"<key>[i].<field>: <reason>"``.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

from castsim.services.designer.aftm import AFTM_GRAINS, GRAIN, HEAD_LENGTH

__all__ = ["FIELDS", "MAX_STATIONS", "MAX_E", "NYLON_E", "StationError", "check", "check_line", "bends", "elements",
           "head_mass_scale", "mass", "linear_densities"]

#: a station's fields and their (lo, lo open?, hi) ranges, SI
FIELDS: dict[str, tuple[float, bool, float]] = {
    "s": (0.0, False, 100.0), "d": (0.0, True, 0.05), "mass": (0.0, True, 1.0),
    "mass_shape": (0.0, True, 100.0), "EI": (0.0, False, 10.0)}
MAX_STATIONS = 201
MAX_E = 1e12   # Pa, line.E / line.leader_E at most
MAX_LEADER = 20.0   # m, line.leader_length's range
#: Pa, Young's modulus of nylon 6,6 monofilament, dry to wet (manufacturers' data sheets;
#: the leader of measured-cast.md: EI = E π d⁴/64 ≈ 1e-5 N·m² at 0.5 mm)
NYLON_E = (2.0e9, 4.0e9)
_REL = 1e-9   # the last station must be at the length to this (relative)


def check(rows: Any, length: float | None, key: str, *, shape_ok: bool) -> list[dict[str, float]]:
    """The validated stations (a list of {field: float}); ``length`` (m) where the last
    must be (None: anywhere > 0). ``shape_ok``: ``mass_shape`` allowed (the line)."""
    if not isinstance(rows, (list, tuple)) or not 2 <= len(rows) <= MAX_STATIONS:
        n = len(rows) if isinstance(rows, (list, tuple)) else type(rows).__name__
        raise ValueError(f"{key}: must be 2 to {MAX_STATIONS} stations, got {n}")
    out = []
    for i, row in enumerate(rows):
        where = f"{key}[{i}]"
        if not isinstance(row, Mapping):
            raise ValueError(f"{where}: must be a table, got {type(row).__name__}")
        for f in row:
            if f not in FIELDS or (f == "mass_shape" and not shape_ok):
                known = [k for k in FIELDS if shape_ok or k != "mass_shape"]
                raise ValueError(f"{where}.{f}: unknown (known: {', '.join(known)})"[:200])
        st = {}
        for f, v in row.items():
            lo, lo_open, hi = FIELDS[f]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{where}.{f}: must be a finite number, got {v!r}"[:200])
            if not ((lo < v) if lo_open else (lo <= v)) or v > hi:
                raise ValueError(f"{where}.{f}: must be in {'(' if lo_open else '['}{lo:g}, {hi:g}], got {v!r}")
            st[f] = float(v)
        for f in ("s", "d"):
            if f not in st:
                raise ValueError(f"{where}.{f}: missing (required)")
        if "mass" in st and "mass_shape" in st:
            raise ValueError(f"{where}.mass_shape: give mass (kg/m) or mass_shape, not both")
        out.append(st)
    for f in ("mass", "mass_shape", "EI"):
        have = [f in st for st in out]
        if any(have) and not all(have):
            i = have.index(False)
            raise ValueError(f"{key}[{i}].{f}: missing (another station has it: all or none)")
    if out[0]["s"] != 0.0:
        raise ValueError(f"{key}[0].s: the first station must be at 0, got {out[0]['s']!r}")
    for i in range(1, len(out)):
        if out[i]["s"] <= out[i - 1]["s"]:
            raise ValueError(f"{key}[{i}].s: must be > the previous station's {out[i - 1]['s']:g} m, "
                             f"got {out[i]['s']:g}")
    last = out[-1]["s"]
    if length is not None and abs(last - length) > _REL * length:
        raise ValueError(f"{key}[{len(out) - 1}].s: the last station must be at the length "
                         f"{length:g} m, got {last:g}")
    return out


class StationError(ValueError):
    """A profile error: ``key`` (e.g. "line.stations[2].s") and ``reason``."""

    def __init__(self, key: str, reason: str) -> None:
        super().__init__(f"{key}: {reason}")
        self.key, self.reason = key, reason


def check_line(line: dict[str, Any], prefix: str = "line.") -> None:
    """Check the profiles of a ``[line]`` (plain data, SI) in place: each station list
    validated (`check`) and nothing beside it that it replaces; the leader's stations set
    ``leader_length``. `StationError` names the key as ``prefix`` + key."""
    def fail(key: str, why: str) -> StationError:
        return StationError(f"{prefix}{key}", why)

    def stations(key: str, length: float | None, shape_ok: bool) -> list[dict[str, float]]:
        try:
            return check(line[key], length, f"{prefix}{key}", shape_ok=shape_ok)
        except ValueError as e:
            where, _, why = str(e).partition(": ")
            raise StationError(where, why) from None

    for key, modulus in (("stations", "E"), ("leader_stations", "leader_E")):
        if modulus not in line:
            continue
        if key not in line:
            raise fail(modulus, f"needs [[line.{key}]] (the diameters it applies to)")
        v = line[modulus]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 < v <= MAX_E:
            raise fail(modulus, f"must be a number in (0, {MAX_E:g}] Pa, got {v!r}"[:200])
    if "stations" in line:
        st = stations("stations", line["length"], True)
        for k in ("taper", "EI"):
            if k in line:
                raise fail(k, "replaced by [[line.stations]]" + (" (give EI per station or line.E)" if k == "EI" else ""))
        if "E" in line and "EI" in st[0]:
            raise fail("E", "the stations give EI: give EI per station or line.E, not both")
        shaped = "mass_shape" in st[0]
        if shaped != ("aftm" in line):
            raise fail("aftm", "with [[line.stations]], line.aftm scales the stations' mass_shape: give both or neither")
        if shaped and line["length"] < HEAD_LENGTH:
            raise fail("length", f"{line['length']:g} m: mass_shape needs the 30 ft head ({HEAD_LENGTH:g} m) "
                                 f"the AFTM weight is defined on")
        line["stations"] = st
    if "leader_stations" in line:
        st = stations("leader_stations", line.get("leader_length"), False)
        for k in ("leader_diameter", "leader_EI"):
            if k in line:
                raise fail(k, "replaced by [[line.leader_stations]]")
        if "leader_E" in line and "EI" in st[0]:
            raise fail("leader_E", "the stations give EI: give EI per station or line.leader_E, not both")
        if st[-1]["s"] > MAX_LEADER:
            raise StationError(f"{prefix}leader_stations[{len(st) - 1}].s",
                               f"a leader is at most {MAX_LEADER:g} m (line.leader_length), got {st[-1]['s']:g}")
        line["leader_stations"] = st
        line["leader_length"] = st[-1]["s"]


def _profile_bends(line: Mapping[str, Any], key: str, modulus: str) -> bool:
    st = line.get(key)
    return modulus in line or bool(st and any(x.get("EI", 0.0) > 0.0 for x in st))


def bends(line: Mapping[str, Any], leader: bool = True) -> bool:
    """Whether a checked ``[line]`` has bending stiffness: the line itself, or (``leader``) its leader."""
    own = line.get("EI", 0.0) > 0.0 or _profile_bends(line, "stations", "E")
    return own or leader and (line.get("leader_EI", 0.0) > 0.0 or _profile_bends(line, "leader_stations", "leader_E"))


def leader_bends(line: Mapping[str, Any]) -> bool:
    """Whether a checked ``[line]``'s leader (leader_length given) has bending stiffness: by
    its stations (EI or leader_E), else its leader_EI (absent: the documented nylon leader's,
    > 0, as the line adapter builds it)."""
    if "leader_stations" in line:
        return _profile_bends(line, "leader_stations", "leader_E")
    return "leader_EI" not in line or line["leader_EI"] > 0.0


def _integral(stations: Sequence[Mapping[str, float]], f: str, a: float, b: float) -> float:
    """∫_a^b f(s) ds of the piecewise-linear field ``f`` (constant beyond the ends)."""
    cuts = [a, *(st["s"] for st in stations if a < st["s"] < b), b]
    return sum(0.5 * (_at(stations, f, x) + _at(stations, f, y)) * (y - x) for x, y in zip(cuts, cuts[1:]))


def _at(stations: Sequence[Mapping[str, float]], f: str, x: float) -> float:
    """Field ``f`` at s = ``x`` m, linear between stations, constant beyond the ends."""
    if x <= stations[0]["s"]:
        return stations[0][f]
    for p, q in zip(stations, stations[1:]):
        if x <= q["s"]:
            return p[f] + (q[f] - p[f]) * (x - p["s"]) / (q["s"] - p["s"])
    return stations[-1][f]


def head_mass_scale(stations: Sequence[Mapping[str, float]], aftm: int) -> float:
    """kg/m per unit ``mass_shape``: the last 30 ft (9.144 m) weigh ``AFTM_GRAINS[aftm]`` grains."""
    end = stations[-1]["s"]
    return AFTM_GRAINS[aftm] * GRAIN / _integral(stations, "mass_shape", end - HEAD_LENGTH, end)


def elements(stations: Sequence[Mapping[str, float]], edges: Sequence[float], *, E: float | None = None,
             aftm: int | None = None) -> dict[str, list[float] | None]:
    """Per element between ``edges`` (m, increasing, along the stations' s): ``radii`` (m),
    ``masses`` (kg, None: ρ π r² L of the caller's density), ``EI`` (N·m², None: none given)."""
    spans = list(zip(edges, edges[1:]))
    radii = [0.5 * _integral(stations, "d", a, b) / (b - a) for a, b in spans]
    masses = None
    if "mass" in stations[0]:
        masses = [_integral(stations, "mass", a, b) for a, b in spans]
    elif "mass_shape" in stations[0]:
        if aftm is None:
            raise ValueError("mass_shape needs line.aftm (the weight the shape factors are scaled to)")
        c = head_mass_scale(stations, aftm)
        masses = [c * _integral(stations, "mass_shape", a, b) for a, b in spans]
    ei = None
    if "EI" in stations[0]:
        ei = [_integral(stations, "EI", a, b) / (b - a) for a, b in spans]
    elif E is not None:
        ei = [E * math.pi * (2.0 * r) ** 4 / 64.0 for r in radii]
    return {"radii": radii, "masses": masses, "EI": ei}


def mass(stations: Sequence[Mapping[str, float]], a: float, b: float, *, density: float,
         aftm: int | None = None) -> float:
    """The profile's exact mass (kg) over s in [a, b] m: ∫ mass ds, c ∫ mass_shape ds, or
    without either ρ π/4 ∫ d² ds (``density`` kg/m³)."""
    if "mass" in stations[0]:
        return _integral(stations, "mass", a, b)
    if "mass_shape" in stations[0]:
        return head_mass_scale(stations, aftm) * _integral(stations, "mass_shape", a, b)
    cuts = [a, *(st["s"] for st in stations if a < st["s"] < b), b]
    d = [_at(stations, "d", x) for x in cuts]
    return density * math.pi / 4.0 * sum((y - x) * (p * p + p * q + q * q) / 3.0
                                         for x, y, p, q in zip(cuts, cuts[1:], d, d[1:]))


def linear_densities(stations: Sequence[Mapping[str, float]], *, density: float,
                     aftm: int | None = None) -> list[float]:
    """Mass per length (kg/m) at each station (see `mass`)."""
    if "mass" in stations[0]:
        return [st["mass"] for st in stations]
    if "mass_shape" in stations[0]:
        c = head_mass_scale(stations, aftm)
        return [c * st["mass_shape"] for st in stations]
    return [density * math.pi / 4.0 * st["d"] ** 2 for st in stations]
