"""Scenario model: a TOML cast description -> a validated, frozen `Scenario`.

A scenario file has the tables ``[run]``, ``[drive]``, ``[environment]`` (optional),
``[rod]`` (with ``[[rod.sections]]``, or ``[[rod.stations]]`` and ``[[rod.joints]]``, for
the FE rod), ``[line]`` and ``[coupling]`` (optional). SI units throughout; angles in
degrees only where the key says ``_deg``; a length key (kind ``"length"``) also takes a
string with a unit (``"6.10 mm"``, ``"9 ft"``; `castsim.services.designer.units`), converted to
metres here (`Scenario.conversions`). A taper given by stations becomes sections here
(`castsim.services.designer.rod_stations`); ``line.aftm`` names an AFTM line
(`castsim.services.designer.aftm`). Values no fly rod or line has but physics allows
are `Scenario.warnings`, not errors.
Every key is documented, with its unit and default, in the shipped files
``scenarios/flexible.toml``, ``flexible-paper.toml`` and ``rigid.toml``, and in the msgspec
model `castsim.services.scenario_model` (`KEYS`; `castsim scenarios schema` prints its JSON
Schema); every numeric key has a sane range (docs/README-scenarios.md's key table), refused outside it.

Validation happens here, before any process starts: the model checks unknown keys, wrong
types, non-finite numbers, ranges and missing keys and tables; this module checks OD ≤ ID, a solver step larger than (or not
dividing) the coupling window, a window not dividing the duration, missing tables —
each raises `ScenarioError` whose message is ``"<file>: <dotted.key>: <reason>"``.

The validated ``rod`` and ``line`` sections are plain data (dicts, lists, numbers,
strings, bools) with every default filled in, so they travel as they are in the
``Configure`` message to the participants.
"""
from __future__ import annotations

import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import msgspec

from castsim.protocol.messages import Configure
from castsim.errors import ScenarioError
from castsim.services import scenario_model, toml_depth
from castsim.services.drive import DriveError, RobsonDrive
from castsim.services.scenario_model import (  # noqa: F401  (the limits' public home stays here)
    KEYS, LINE_INTEGRATORS, MAX_DURATION, MAX_LINE_EI, MAX_LINE_ELEMENTS, MAX_NAME, MAX_ROD_ELEMENTS,
    MAX_SECTIONS, MAX_SUBSTEPS, MAX_WINDOWS, RELAXATIONS, REQUIRED, SCHEMES, ScenarioFile,
)

DEFAULT_SCENARIO = "flexible"

__all__ = [
    "ScenarioError", "CouplingSettings", "Scenario", "load_scenario", "loads_scenario",
    "shipped_scenarios", "scenario_file", "KEYS", "DEFAULT_SCENARIO",
]


_COUPLING = scenario_model.Coupling()   # the defaults' one home: the model's [coupling]


@dataclass(frozen=True)
class CouplingSettings:
    """How the orchestrator couples rod and line (see `castsim.services.orchestrator`)."""

    scheme: str = _COUPLING.scheme                          # one-way | explicit | implicit
    window: float = _COUPLING.window                        # s, the coupling window Δt
    interface_jacobian: bool = _COUPLING.interface_jacobian  # line returns dF/da_tip, rod folds it in
    relaxation: str = _COUPLING.relaxation                  # constant | aitken | iqn-ils (implicit only)
    omega: float = _COUPLING.omega                          # constant factor / Aitken's first factor
    tol: float = _COUPLING.tol                              # implicit tolerance (relative, interface force)
    max_iterations: int = _COUPLING.max_iterations
    on_max_iterations: str = _COUPLING.on_max_iterations    # fail | continue
    max_force: float = _COUPLING.max_force                  # N: |F| above this, or non-finite, = diverged
    shape_every: int = _COUPLING.shape_every                # windows between Shape messages (0 = never)
    step_timeout: float = _COUPLING.step_timeout            # s, per control request


# ----------------------------------------------------------------------- the checks
# The tables, their types, ranges and defaults are `castsim.services.scenario_model`'s
# msgspec Structs; what is checked here is what one key cannot say alone.

#: the fixed-step integrators (line.dt must divide the window)
LINE_FIXED_STEP = ("rk4", "sdirk2", "sdirk3", "midpoint")
TABLES = tuple(f.name for f in msgspec.structs.fields(ScenarioFile))


def _run_name(v: str) -> str | None:
    if not v.strip() or any(not c.isprintable() for c in v):
        return "must be one line of printable characters, not empty"
    return None


class _Findings:
    """The file's name for errors, and the warnings found on the way."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.warnings: list[str] = []

    def warn(self, key: str, reason: str) -> None:
        self.warnings.append(f"{key}: {reason}")

    def fail(self, key: str, reason: str) -> ScenarioError:
        return ScenarioError(self.path, key, reason)


_ROBSON_KEYS = ("theta1_deg", "theta2_deg", "Tw", "alpha_deg_s3")
_TABLE_KEYS = ("t", "angle_deg", "angle", "hand")


def _check_drive_keys(val: _Findings, d: dict[str, Any], given: Mapping[str, Any]) -> None:
    """The keys of the other drive model are errors (the file says which it means); a table drive
    is built here, so its row errors come with the file's name."""
    table = d["model"] == "table"
    for k in (_ROBSON_KEYS if table else _TABLE_KEYS):
        if k in given:
            raise val.fail(f"drive.{k}", f"not a key of drive.model = {d['model']!r} "
                                         f"(keys: model, {', '.join(_TABLE_KEYS if table else _ROBSON_KEYS)})")
    if table:
        from castsim.services.drive_table import DriveTableError, TableDrive  # numpy, scipy: only for a table

        for k in _ROBSON_KEYS:
            d.pop(k, None)
        try:
            d["built"] = TableDrive.from_mapping({k: v for k, v in d.items() if k in _TABLE_KEYS})
        except DriveTableError as e:
            raise val.fail(e.key, e.reason) from None


def _divides(step: float, span: float) -> bool:
    n = span / step
    return abs(n - round(n)) <= 1e-9 * max(1.0, n) and round(n) >= 1


def _check_substeps(val: _Findings, key: str, dt: float, window: float) -> None:
    if window / dt > MAX_SUBSTEPS * (1 + 1e-9):
        raise val.fail(key, f"{dt} s is {window / dt:.6g} steps per coupling.window = {window} s: "
                            f"at most {MAX_SUBSTEPS}")


_STATIONS_ONLY = "only with [[rod.stations]] (sections carry their own E and overlap)"


def _validate(data: Mapping[str, Any], path: str, stem: str) -> dict[str, Any]:
    """Validate parsed TOML; return {"run", "drive", "environment", "rod", "line", "coupling"}."""
    val = _Findings(path)
    rod = data.get("rod")
    if isinstance(rod, dict):   # which arrays the rod has: before their tables' own checks
        given = [k for k in ("sections", "stations", "profile") if k in rod]
        if len(given) > 1:
            raise val.fail(f"rod.{given[1]}", "give the rod as one of [[rod.sections]], [[rod.stations]] or "
                                              f"[rod.profile], not both rod.{given[0]} and rod.{given[1]}")
        if "joints" in rod and "stations" not in rod:
            raise val.fail("rod.joints", _STATIONS_ONLY)
    out, conversions = scenario_model.convert(dict(data), path)
    run = out["run"]
    if "name" in run and (reason := _run_name(run["name"])) is not None:
        raise val.fail("run.name", reason)
    run.setdefault("name", stem)
    cp = out["coupling"]
    window, duration = cp["window"], run["duration"]
    if window > duration:
        raise val.fail("coupling.window", f"{window} s exceeds run.duration = {duration} s")
    if not _divides(window, duration):
        raise val.fail("coupling.window",
                       f"{window} s does not divide run.duration = {duration} s "
                       f"(ratio {duration / window:.6g})")
    if round(duration / window) > MAX_WINDOWS:
        raise val.fail("run.duration", f"{duration} s is {round(duration / window)} windows of "
                                       f"coupling.window = {window} s: at most {MAX_WINDOWS} per run")

    d = out["drive"]
    _check_drive_keys(val, d, data.get("drive") or {})
    if d["model"] == "robson" and d["theta2_deg"] <= d["theta1_deg"]:
        raise val.fail("drive.theta2_deg",
                       f"must exceed drive.theta1_deg = {d['theta1_deg']}, got {d['theta2_deg']}")

    out["rod"] = _validate_rod(val, out["rod"], window)

    line = out["line"]
    if line["level_length"] > line["length"]:
        raise val.fail("line.level_length",
                       f"{line['level_length']} m exceeds line.length = {line['length']} m")
    if line["dt"] > window:
        raise val.fail("line.dt", f"{line['dt']} s exceeds coupling.window = {window} s")
    if line["integrator"] in LINE_FIXED_STEP and not _divides(line["dt"], window):
        raise val.fail("line.dt", f"{line['dt']} s does not divide coupling.window = {window} s")
    _check_substeps(val, "line.dt", line["dt"], window)
    _check_line_stations(val, data.get("line", {}), line)
    _check_line_physics(val, line)
    _check_line_profile(val, data.get("line", {}), line)
    rod = out["rod"]
    if rod.get("initial") == "static-line" and (rod["model"] != "fe" or cp["scheme"] == "one-way"):
        raise val.fail("rod.initial", "\"static-line\" needs rod.model = \"fe\" and a two-way coupling.scheme "
                                      "(explicit or implicit): a one-way rod does not carry the line")
    if rod["model"] == "fe":
        from castsim.services.designer.rod_stations import tube_mass
        m_rod = (tube_mass(rod["sections"], rod["density"]) if "sections" in rod
                 else _profile_mass(rod["profile"]))
        m_line = line_mass(line)
        if m_line > m_rod:
            val.warn("line", f"the line ({m_line * 1e3:.1f} g) is heavier than the rod ({m_rod * 1e3:.1f} g): "
                             f"no fly rod casts that (a diameter in the wrong unit?)")
    out["warnings"], out["conversions"] = tuple(val.warnings), tuple(conversions)
    return out


def _check_line_stations(val: _Findings, raw: Mapping[str, Any], line: dict[str, Any]) -> None:
    """[[line.stations]] / [[line.leader_stations]] (`castsim.services.designer.line_stations.check_line`)."""
    from castsim.services.designer import line_stations
    try:
        line_stations.check_line(line)
    except line_stations.StationError as e:
        raise val.fail(e.key, e.reason) from None
    if "stations" in line:
        for k in ("level_length", "r_level", "r_end"):
            if k in raw and line[k] != KEYS[f"line.{k}"].default:
                val.warn(f"line.{k}", "ignored: [[line.stations]] set the line's diameters")


def bends(line: Mapping[str, Any], leader: bool = True) -> bool:
    """Whether the validated ``[line]`` bends (`castsim.services.designer.line_stations.bends`)."""
    from castsim.services.designer import line_stations
    return line_stations.bends(line, leader)


def _check_line_profile(val: _Findings, raw: Mapping[str, Any], line: dict[str, Any]) -> None:
    """line.aftm replaces the tapered line's radii; line.taper needs it; a DT line is 90 ft."""
    if "stations" in line:
        return   # line.aftm scales the stations' mass_shape (_check_line_stations)
    if "taper" in line and "aftm" not in line:
        raise val.fail("line.taper", "needs line.aftm (the taper type of an AFTM line)")
    if "aftm" in line:
        for k in ("level_length", "r_level", "r_end"):
            if k in raw and line[k] != KEYS[f"line.{k}"].default:   # the shipped files spell the defaults out
                val.warn(f"line.{k}", f"ignored: line.aftm = {line['aftm']} sets the line's diameters")
        line.setdefault("taper", "WF")
        from castsim.services.designer import aftm
        if line["taper"] == "DT" and line["length"] > aftm.DT_LENGTH:
            raise val.fail("line.length", f"{line['length']:g} m: a double-taper line is 90 ft "
                                          f"({aftm.DT_LENGTH:g} m) long")


def _check_line_physics(val: _Findings, line: Mapping[str, Any]) -> None:
    """The opt-in line keys must make sense together (each given key must do something)."""
    from castsim.services.designer import line_stations
    if "leader_length" not in line:
        for k in ("leader_diameter", "leader_density", "leader_EI", "leader_eta"):
            if k in line:
                raise val.fail(f"line.{k}", "needs line.leader_length (there is no leader without it)")
    if line.get("fly_drag_area", 0.0) > 0.0 and line.get("fly_mass", 0.0) <= 0.0:
        raise val.fail("line.fly_drag_area", "> 0 needs line.fly_mass > 0 (a fly with drag has mass)")
    if line.get("eta", 0.0) > 0.0 and not line_stations.bends(line):
        raise val.fail("line.eta", "> 0 needs line.EI > 0 or line.leader_EI > 0 (it damps the bending)")
    if line.get("leader_eta", 0.0) > 0.0 and not line_stations.leader_bends(line):
        raise val.fail("line.leader_eta", "> 0 needs a leader that bends (line.leader_EI > 0, or leader "
                                          "stations with EI or line.leader_E): it damps the leader's bending")


def _validate_rod(val: _Findings, rod: dict[str, Any], window: float) -> dict[str, Any]:
    """The validated [rod] (its arrays of tables in it) -> the rod's Configure section."""
    sections = None
    overlaps: list[float] = []
    secs, stations, joints = (rod.pop(k, None) for k in ("sections", "stations", "joints"))
    profile = rod.pop("profile", None)
    if "E" in rod and stations is None:
        raise val.fail("rod.E", _STATIONS_ONLY)
    if profile is not None:
        return _validate_profile(val, rod, profile, window)
    if secs is not None:
        every_overlap = all("overlap" in s for s in secs[1:])
        sections = []
        for i, sec in enumerate(secs):
            prefix = f"rod.sections[{i}]"
            sec.setdefault("name", f"section{i}")
            for end in ("bottom", "top"):
                od, id_ = sec[f"od_{end}"], sec[f"id_{end}"]
                if od <= id_:
                    raise val.fail(f"{prefix}.id_{end}",
                                   f"inner diameter {id_} m must be smaller than od_{end} = {od} m")
            if "ferrule_od" in sec and sec["ferrule_od"] <= 0:
                raise val.fail(f"{prefix}.ferrule_od", "must be > 0")
            if "overlap" in sec:
                if i == 0:
                    raise val.fail(f"{prefix}.overlap", "the first (butt) section has no joint below it")
                o = sec.pop("overlap")
                if o >= min(sec["length"], sections[-1]["length"]):
                    raise val.fail(f"{prefix}.overlap", f"{o} m must be shorter than this section "
                                                        f"({sec['length']} m) and the one below "
                                                        f"({sections[-1]['length']} m)")
                overlaps.append(o)
            elif i > 0:
                overlaps.append(rod["overlap"])
            sections.append(sec)
        overlap = rod["overlap"]
        if (overlap >= min(s["length"] for s in sections) and len(sections) > 1
                and not every_overlap):
            raise val.fail("rod.overlap",
                           f"{overlap} m must be shorter than every section "
                           f"(shortest {min(s['length'] for s in sections)} m)")
    elif stations is not None:
        sections, overlaps = _sections_from_stations(val, stations, joints or [], rod)

    if sections is not None:
        for i, s in enumerate(sections):
            for k in ("od_bottom", "od_top", "ferrule_od"):
                if s.get(k, 0.0) > PLAUSIBLE_OD:
                    val.warn(f"rod.sections[{i}].{k}" if secs is not None else f"rod (section {s['name']}).{k}",
                             f"{s[k] * 1e3:g} mm: no fly rod is over {PLAUSIBLE_OD * 1e3:g} mm "
                             "(diameters are in metres: write e.g. \"6.1 mm\" or 6.1e-3)")
    if rod["model"] == "rigid":
        length = rod.get("length")
        if length is None:
            if sections is None:
                raise val.fail("rod.length", "missing (required for rod.model = \"rigid\" "
                                             "when there are no [[rod.sections]])")
            length = sum(s["length"] for s in sections) - sum(overlaps)
        _check_rod_length(val, "rod.length", length)
        return {"model": "rigid", "length": length}

    if sections is None:
        raise val.fail("rod.sections", "missing (rod.model = \"fe\" needs [[rod.sections]], [[rod.stations]] "
                                       "or [rod.profile])")
    fe = _fe_section(val, rod, window)
    fe["sections"] = sections
    if overlaps and any(o != overlaps[0] for o in overlaps):
        fe["overlap"] = overlaps   # one per joint (the Configure carries the list)
    elif overlaps:
        fe["overlap"] = overlaps[0]
    fe["assembled_length"] = sum(s["length"] for s in sections) - sum(overlaps)
    _check_rod_length(val, "rod", fe["assembled_length"])
    return fe


def _fe_section(val: _Findings, rod: dict[str, Any], window: float) -> dict[str, Any]:
    """The FE rod's step checked against the window; its Configure section without the geometry."""
    if rod["dt"] > window:
        raise val.fail("rod.dt", f"{rod['dt']} s exceeds coupling.window = {window} s")
    if not _divides(rod["dt"], window):
        raise val.fail("rod.dt", f"{rod['dt']} s does not divide coupling.window = {window} s")
    _check_substeps(val, "rod.dt", rod["dt"], window)
    return {k: v for k, v in rod.items() if k not in ("length", "E")}


def _validate_profile(val: _Findings, rod: dict[str, Any], p: dict[str, list[float]],
                      window: float) -> dict[str, Any]:
    """[rod.profile] (ranges checked by the model) -> the rod's Configure section: the
    stations in order, one value of each column per station, reaching the rod's length."""
    s = p["s"]
    for k in ("EI", "mass", "od"):
        if len(p[k]) != len(s):
            raise val.fail(f"rod.profile.{k}", f"{len(p[k])} values for {len(s)} stations (rod.profile.s): "
                                               "one per station")
    if s[0] != 0.0:
        raise val.fail("rod.profile.s[0]", f"station 0 is the butt: must be 0, got {s[0]:g} m")
    for i in range(1, len(s)):
        if s[i] <= s[i - 1]:
            raise val.fail(f"rod.profile.s[{i}]", f"station {i} at {s[i]:g} m must be beyond station {i - 1} "
                                                  f"at {s[i - 1]:g} m (increasing from the butt)")
    length = rod.get("length", s[-1])
    for i, x in enumerate(s):
        if x > length * (1 + 1e-12):
            raise val.fail(f"rod.profile.s[{i}]", f"station {i} at {x:g} m is beyond the rod's length "
                                                  f"rod.length = {length:g} m")
    if s[-1] < length * (1 - 1e-12):
        raise val.fail(f"rod.profile.s[{len(s) - 1}]", f"the last station at {s[-1]:g} m must be the tip, "
                                                       f"rod.length = {length:g} m")
    for i, od in enumerate(p["od"]):
        if od > PLAUSIBLE_OD:
            val.warn(f"rod.profile.od[{i}]", f"{od * 1e3:g} mm: no fly rod is over {PLAUSIBLE_OD * 1e3:g} mm "
                                             "(diameters are in metres: write e.g. \"6.1 mm\" or 6.1e-3)")
    _check_rod_length(val, "rod.profile.s", s[-1])
    if rod["model"] == "rigid":
        return {"model": "rigid", "length": s[-1]}
    fe = _fe_section(val, rod, window)
    fe["profile"] = p
    fe["assembled_length"] = s[-1]
    return fe


def _profile_mass(p: Mapping[str, list[float]]) -> float:
    """Mass (kg) of a profile rod: m linear between stations (the trapezoid rule is exact)."""
    s, m = p["s"], p["mass"]
    return sum(0.5 * (b - a) * (ma + mb) for a, b, ma, mb in zip(s, s[1:], m, m[1:]))


#: Plausibility limits (warnings: values no fly rod or line has, but physics allows)
PLAUSIBLE_OD = 0.030           # m, outer diameter
PLAUSIBLE_ROD_LENGTH = (1.0, 6.0)  # m


def _check_rod_length(val: _Findings, key: str, length: float) -> None:
    lo, hi = PLAUSIBLE_ROD_LENGTH
    if not lo <= length <= hi:
        val.warn(key, f"assembled length {length:g} m: fly rods are {lo:g}–{hi:g} m long")


def _sections_from_stations(val: _Findings, raw_st: list[dict[str, Any]], raw_j: list[dict[str, Any]],
                            rod: dict[str, Any]) -> tuple[list[dict[str, Any]], list[float]]:
    """[[rod.stations]] + [[rod.joints]] (validated tables) -> sections and per-joint overlaps
    (services/designer/rod_stations.py)."""
    from castsim.services.designer.rod_stations import sections_from_stations
    if "E" not in rod:
        raise val.fail("rod.E", "missing (required with [[rod.stations]]: Young's modulus of the butt piece, Pa)")
    stations = []
    for i, st in enumerate(raw_st):
        prefix = f"rod.stations[{i}]"
        if i == 0 and st["position"] != 0.0:
            raise val.fail(f"{prefix}.position", f"the first station is the butt: must be 0, got {st['position']} m")
        if i > 0 and st["position"] <= stations[-1]["position"]:
            raise val.fail(f"{prefix}.position", f"{st['position']} m must exceed the previous station's "
                                                 f"{stations[-1]['position']} m")
        if st["wall"] > 0.5 * st["od"] * (1 + 1e-12):
            raise val.fail(f"{prefix}.wall", f"{st['wall'] * 1e3:g} mm is thicker than the radius "
                                             f"({0.5 * st['od'] * 1e3:g} mm of od = {st['od'] * 1e3:g} mm): impossible")
        if st["od"] > PLAUSIBLE_OD:
            val.warn(f"{prefix}.od", f"{st['od'] * 1e3:g} mm: no fly rod is over {PLAUSIBLE_OD * 1e3:g} mm "
                                     "(diameters are in metres: write e.g. \"6.1 mm\" or 6.1e-3)")
        stations.append(st)
    L = stations[-1]["position"]
    joints: list[dict[str, Any]] = []
    prev_end = 0.0
    for i, jt in enumerate(raw_j):
        prefix = f"rod.joints[{i}]"
        jt.setdefault("overlap", rod["overlap"])
        lo, hi = jt["position"] - 0.5 * jt["overlap"], jt["position"] + 0.5 * jt["overlap"]
        if lo <= prev_end or hi >= L:
            raise val.fail(f"{prefix}.position",
                           f"the overlap [{lo:g}, {hi:g}] m must lie inside the rod (0, {L:g}) m "
                           f"after the previous joint's (ends {prev_end:g} m)")
        prev_end = hi
        joints.append(jt)
    try:
        return sections_from_stations(stations, joints, rod["E"])
    except ValueError as e:
        raise val.fail("rod.stations", str(e)) from e


def line_mass(line: Mapping[str, Any]) -> float:
    """Line mass (kg): the profile over line.length, the leader and the fly."""
    from castsim.services.designer import aftm, line_stations
    m = line.get("fly_mass", 0.0)
    for key, rho in (("stations", line["density"]), ("leader_stations", line.get("leader_density",
                                                                              aftm.LEADER_DENSITY))):
        if key in line:
            st = line[key]
            m += line_stations.mass(st, 0.0, st[-1]["s"], density=rho, aftm=line.get("aftm"))
    if "stations" not in line:
        m += line_profile(line).mass(0.0, line["length"])
    if "leader_length" in line and "leader_stations" not in line:
        d = line.get("leader_diameter", aftm.LEADER_DIAMETER)
        rho = line.get("leader_density", aftm.LEADER_DENSITY)
        m += rho * math.pi / 4 * d * d * line["leader_length"]
    return m


def line_profile(line: Mapping[str, Any]):
    """The validated ``[line]``'s `castsim.services.designer.aftm.LineProfile` (AFTM or tapered)."""
    from castsim.services.designer import aftm
    if "aftm" in line:
        return aftm.aftm_profile(line["aftm"], line.get("taper", "WF"), line["density"])
    return aftm.level_profile(line["length"], line["level_length"], line["r_level"], line["r_end"],
                              line["density"])


# --------------------------------------------------------------------- the scenario
@dataclass(frozen=True)
class Scenario:
    """A validated cast. ``rod`` and ``line``: plain-data sections with defaults filled in;
    ``source``: the TOML text it was read from (with overrides, the TOML that reproduces it)."""

    name: str
    duration: float                  # s
    gravity: float                   # m/s², along −y
    drive: RobsonDrive | Any         # RobsonDrive or drive_table.TableDrive
    rod: Mapping[str, Any]
    line: Mapping[str, Any]
    coupling: CouplingSettings
    source: str
    path: Path | None = field(default=None, compare=False)
    description: str = ""            # run.description: one line
    #: plausibility warnings ("<dotted.key>: <reason>"): values no fly rod or line has
    warnings: tuple[str, ...] = field(default=(), compare=False)
    #: the keys written with a unit: (dotted key, as written, value in m)
    conversions: tuple[tuple[str, str, float], ...] = field(default=(), compare=False)

    def effective(self) -> dict[str, Any]:
        """The validated scenario in SI units (plain data): what the participants get,
        stations converted to sections, units to metres, defaults filled in."""
        c = self.coupling
        return {"run": {"name": self.name, "duration": self.duration, "description": self.description},
                "drive": self.common()["drive"], "environment": {"gravity": self.gravity},
                "rod": json.loads(json.dumps(self.rod)), "line": json.loads(json.dumps(self.line)),
                "coupling": {f.name: getattr(c, f.name) for f in msgspec.structs.fields(scenario_model.Coupling)}}

    def check_notes(self) -> list[str]:
        """Comment lines for ``castsim run --check``: each warning, each key written with
        a unit (in m), and, for a rod given by stations, the sections it became (SI)."""
        out = [f"# warning: {w}" for w in self.warnings]
        out += [f"# {k} = {json.dumps(text, ensure_ascii=False)} -> {m:.6g} m" for k, text, m in self.conversions]
        if "stations" in toml_depth.loads(self.source).get("rod", {}) and self.rod.get("model") == "fe":
            ov = self.rod["overlap"]
            out.append(f"# [[rod.stations]] -> {len(self.rod['sections'])} sections (SI), overlaps {ov} m:")
            for s in self.rod["sections"]:
                out.append("#   " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in s.items()))
        return out

    @property
    def n_windows(self) -> int:
        return round(self.duration / self.coupling.window)

    def common(self) -> dict[str, Any]:
        """Run-wide values for ``Configure.common`` (plain data)."""
        d = self.drive
        c = self.coupling
        return {
            "name": self.name,
            "duration": self.duration,
            "n_windows": self.n_windows,
            "gravity": self.gravity,
            "drive": ({"theta1_deg": d.theta1_deg, "theta2_deg": d.theta2_deg,
                       "Tw_s": d.Tw_s, "alpha_deg_s3": d.alpha_deg_s3}
                      if isinstance(d, RobsonDrive) else d.as_mapping()),
            "window": c.window,
            "scheme": c.scheme,
            "shape_every": c.shape_every,
            "interface_jacobian": c.interface_jacobian,
            "tol": c.tol,  # implicit: the FE rod's Newton follows it (rod_fe.adapter.newton_tol)
        }

    def configure(self, run: str, participant: str) -> Configure:
        """The Configure message for participant "rod" | "line" | "recorder"."""
        if participant == "rod":
            section: dict[str, Any] = json.loads(json.dumps(self.rod))
            if section.get("initial") == "static-line":
                section.update(initial="static", initial_tip_force=self.initial_tip_force())
        elif participant == "line":
            section = json.loads(json.dumps(self.line))
        elif participant == "recorder":
            section = {"toml": self.source, "name": self.name}
        else:
            raise ValueError(f"participant must be 'rod', 'line' or 'recorder', got {participant!r}")
        return Configure(run=run, participant=participant, t0=0.0, window=self.coupling.window,
                         section=section, common=self.common())

    def initial_tip_force(self) -> list[float]:
        """[Fx, Fy] N: the line's pull on the rod tip at t0 (the line at rest in its initial
        shape, the tip held still), the load ``rod.initial = "static-line"`` puts on the rod's
        initial static equilibrium (`castsim.services.fly_line.adapter.initial_tip_force`)."""
        from castsim.services.adapter import AdapterError
        from castsim.services.fly_line.adapter import initial_tip_force
        try:
            return [float(x) for x in initial_tip_force(self.line, self.gravity)]
        except AdapterError as e:
            raise ScenarioError(str(self.path or "<scenario>"), "line", str(e)) from None

    def with_overrides(self, overrides: Mapping[str, Any]) -> "Scenario":
        """A re-validated copy with dotted keys replaced, e.g. {"coupling.scheme": "implicit",
        "rod.model": "rigid", "run.duration": 0.2, "rod.sections[2].E": 1.4e11}."""
        if not overrides:
            return self
        where = str(self.path) if self.path is not None else "<string>"
        data = toml_depth.loads(self.source)
        for key, value in overrides.items():
            _set_dotted(data, key, value, where)
        applied = ", ".join(f"{k} = {_toml_value(v)}" for k, v in overrides.items())
        header = (f"# castsim scenario {self.name!r} ({where}) with overrides: {applied}\n")
        text = header + dumps_toml(data)
        return _build(data, text, where, self.path, self.path.stem if self.path else self.name)


def _set_dotted(data: dict[str, Any], key: str, value: Any, where: str) -> None:
    parts = [p for p in re.split(r"\.|\[(\d+)\]", key) if p]
    if len(parts) < 2 or parts[0] not in TABLES:
        raise ScenarioError(where, key, f"override: not a scenario key (tables: {', '.join(TABLES)})")
    node: Any = data
    for i, p in enumerate(parts[:-1]):
        nxt = parts[i + 1]
        if isinstance(node, list):
            idx = int(p) if p.isdigit() else -1
            if not 0 <= idx < len(node):
                raise ScenarioError(where, key, f"override: no element {p} (length {len(node)})")
            node = node[idx]
        else:
            if p not in node:
                if nxt.isdigit():
                    raise ScenarioError(where, key, f"override: {p} is not an array here")
                node[p] = {}
            node = node[p]
    last = parts[-1]
    if isinstance(node, list) or not isinstance(node, dict):
        raise ScenarioError(where, key, "override: must name a key inside a table")
    node[last] = value


def _build(data: Mapping[str, Any], text: str, where: str, path: Path | None, stem: str) -> Scenario:
    v = _validate(data, where, stem)
    d = v["drive"]
    try:
        drive = d.pop("built") if "built" in d else RobsonDrive(theta1_deg=d["theta1_deg"], theta2_deg=d["theta2_deg"],
                            Tw_s=d["Tw"], alpha_deg_s3=d["alpha_deg_s3"])
    except DriveError as e:  # the checks above should make this unreachable
        raise ScenarioError(where, "drive", str(e)) from e
    return Scenario(name=v["run"]["name"], duration=v["run"]["duration"],
                    gravity=v["environment"]["gravity"], drive=drive, rod=v["rod"],
                    line=v["line"], coupling=CouplingSettings(**v["coupling"]),
                    source=text, path=path, description=v["run"].get("description", ""),
                    warnings=v["warnings"], conversions=v["conversions"])


def loads_scenario(text: str, path: str = "<string>") -> Scenario:
    """Parse and validate scenario TOML ``text``; ``path`` names it in error messages."""
    try:
        data = toml_depth.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(path, "(toml)", f"not valid TOML: {e}") from e
    p = None if path.startswith("<") else Path(path)
    return _build(data, text, path, p, p.stem if p else "scenario")


def shipped_scenarios() -> list[str]:
    """Names of the scenarios shipped as package data (``scenarios/*.toml``)."""
    from castsim.scenarios import names

    return names()


def scenario_file(path_or_name: str | Path | None = None) -> Path:
    """Resolve a scenario argument to a file: None -> the default, a bare name (no
    separator, no .toml) -> the shipped ``scenarios/<name>.toml``, else a path."""
    if path_or_name is None:
        path_or_name = DEFAULT_SCENARIO
    s = str(path_or_name)
    if isinstance(path_or_name, str) and "/" not in s and "\\" not in s and not s.endswith(".toml"):
        shipped = resources.files("castsim.scenarios") / f"{s}.toml"
        if shipped.is_file():
            return Path(str(shipped))
        if Path(s).is_file():
            return Path(s)
        raise ScenarioError(s, "(file)", f"no shipped scenario of that name "
                                         f"(shipped: {', '.join(shipped_scenarios())})")
    p = Path(s)
    if not p.is_file():
        raise ScenarioError(s, "(file)", "no such file")
    return p


def load_scenario(path_or_name: str | Path | None = None) -> Scenario:
    """Load and validate a scenario: None -> the default (the paper's flexible cast),
    a bare name -> the shipped ``scenarios/<name>.toml``, otherwise a file path."""
    p = scenario_file(path_or_name)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(p, "(file)", f"cannot read: {e}") from e
    return loads_scenario(text, str(p))


# ------------------------------------------------------------------- TOML writing
def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def _toml_key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def dumps_toml(data: Mapping[str, Any], _prefix: str = "") -> str:
    """Write nested plain data as TOML (tables, arrays of tables, scalars, arrays)."""
    lines: list[str] = []
    tables: list[tuple[str, Any]] = []
    for k, v in data.items():
        if isinstance(v, dict) or (isinstance(v, list) and v and all(isinstance(x, dict) for x in v)):
            tables.append((k, v))
        else:
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for k, v in tables:
        name = f"{_prefix}{_toml_key(k)}"
        if isinstance(v, dict):
            out += f"\n[{name}]\n" + dumps_toml(v, name + ".")
        else:
            for item in v:
                out += f"\n[[{name}]]\n" + dumps_toml(item, name + ".")
    return out
