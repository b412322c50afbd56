"""The scenario TOML's tables as msgspec Structs: types, ranges, defaults and units in one place.

`convert` checks parsed TOML against the model (unknown keys, types, ranges, missing
keys and tables; msgspec does the checking) and returns the tables as plain data with
defaults filled in (an optional key without a default stays out). A length (``"6.10 mm"``)
is converted to metres first (`castsim.services.designer.units`), so the range applies to metres.
`schema` is the JSON Schema (2020-12) of the file, for editors; `KEYS` lists every
dotted key with its kind, default, range and unit. The checks between keys (a step
dividing the window, OD > ID, ...) are `castsim.services.scenario`'s. The unmeasured
inputs' plausible ranges and sources are `castsim.services.designer.uncertainty.RANGES`.
"""
import functools
import re
import reprlib
from typing import Annotated, Any, Literal, NamedTuple

import msgspec
from msgspec import UNSET, Meta, Struct, UnsetType, inspect

from castsim.errors import ScenarioError
from castsim.services.designer.units import LENGTH_PATTERN, MAX_TEXT, UnitError, parse_length

__all__ = ["ScenarioFile", "convert", "schema", "KEYS", "Key", "REQUIRED", "range_text"]

# The upper limits keep a run within what one machine can do: the FE rod's set-up builds
# dense (3n+3)² matrices (1000 elements: ≈ 0.75 GB and 30 s before the first step), the
# line's two-way Jacobian a dense n² one (10 000 elements: 1.6 GB); at most MAX_SUBSTEPS
# solver steps per window and MAX_WINDOWS windows per run.
MAX_DURATION = 3600.0        # s
MAX_WINDOWS = 3_600_000      # an hour of 1 ms windows
MAX_SUBSTEPS = 10_000        # solver steps per coupling window (rod.dt, line.dt)
MAX_ROD_ELEMENTS = 1000
MAX_LINE_ELEMENTS = 2000
MAX_SECTIONS = 100
MAX_LINE_EI = 10.0           # N·m²: a fly line is ≈ 1e-3, a rod tip ≈ 1
MAX_NAME = 100   # characters of run.name: it names the run's log files (a file name: <= 255 bytes)
MAX_DESCRIPTION = 200        # characters of run.description

#: line.integrator: the explicit ones and the implicit ones for the stiff (bending) line
LINE_INTEGRATORS = ("rk4", "adaptive", "sdirk2", "sdirk3", "midpoint")
SCHEMES = ("one-way", "explicit", "implicit")
RELAXATIONS = ("constant", "aitken", "iqn-ils")
#: one line with something on it (run.description)
ONE_LINE = r"^[^\r\n]*\S[^\r\n]*$"
_PATTERN_TEXT = {ONE_LINE: "must be one non-empty line", LENGTH_PATTERN: "must be a length such as \"6.10 mm\""}


def _num(tp: type, lo: float, hi: float, unit: str, doc: str, lo_open: bool = False,
         hi_open: bool = False) -> Any:
    """``tp`` in ``[lo, hi]`` (open ends: ``lo_open``/``hi_open``), described with its unit."""
    bounds = {"gt" if lo_open else "ge": lo, "lt" if hi_open else "le": hi}
    return Annotated[tp, Meta(**bounds, description=f"{doc} [{unit}]" if unit else doc, extra={"unit": unit})]


def real(lo: float, hi: float, unit: str, doc: str, **kw: bool) -> Any:
    """A finite float in a range (see `_num`)."""
    return _num(float, lo, hi, unit, doc, **kw)


def integer(lo: int, hi: int, unit: str, doc: str) -> Any:
    return _num(int, lo, hi, unit, doc)


def metres(lo: float, hi: float, doc: str, **kw: bool) -> Any:
    """Metres in a range, or a string with a unit (``"6.10 mm"``, ``"9 ft"``), converted first."""
    text = Annotated[str, Meta(pattern=LENGTH_PATTERN, max_length=MAX_TEXT)]
    return Annotated[real(lo, hi, "m", doc, **kw) | text,
                     Meta(description=f"{doc} [m, or a string with a unit: \"6.10 mm\", \"9 ft 6 in\"]",
                          extra={"kind": "length"})]


def one_of(*options: str, doc: str) -> Any:
    # msgspec sorts a Literal's values: ``options`` keeps the order the docs give them in
    return Annotated[Literal[options], Meta(description=doc, extra={"options": options})]  # type: ignore[valid-type]


def text(doc: str, **meta: Any) -> Any:
    return Annotated[str, Meta(description=doc, **meta)]


def flag(doc: str) -> Any:
    return Annotated[bool, Meta(description=doc)]


_TABLE = {"forbid_unknown_fields": True, "kw_only": True}
_OD = "outer diameter"


class Run(Struct, **_TABLE):
    """[run]: the run's name and how long it lasts."""

    name: text("run label, recorded; default: the file's stem; one line of 1-100 printable characters",
               min_length=1, max_length=MAX_NAME) | UnsetType = UNSET
    description: text("one line, shown by `castsim scenarios`", max_length=MAX_DESCRIPTION,
                      pattern=ONE_LINE) | UnsetType = UNSET
    duration: real(0.0, MAX_DURATION, "s", "simulated time, a whole number of coupling windows", lo_open=True)


# ---- the drive from data (services/drive_table.py): the tables' rows are checked there
MAX_DRIVE_ROWS = 10_000


def rows(item: Any, doc: str) -> Any:
    """An array of 2 to MAX_DRIVE_ROWS numbers, each ``item`` (a `real`)."""
    return Annotated[list[item], Meta(min_length=2, max_length=MAX_DRIVE_ROWS, description=doc)]


_T_ROW = real(-MAX_DURATION, MAX_DURATION, "s", "a row's time")
_XY_ROW = real(-100.0, 100.0, "m", "a row's hand position")


class Hand(Struct, **_TABLE):
    """[drive.hand]: the butt's translation, a table (t, x, y) or a smoothstep haul (start, stop, t_start, t_stop)."""

    t: rows(_T_ROW, "hand table times, strictly increasing [s]") | UnsetType = UNSET
    x: rows(_XY_ROW, "hand x (forward) per row, PCHIP [m]") | UnsetType = UNSET
    y: rows(_XY_ROW, "hand y (up) per row, PCHIP [m]") | UnsetType = UNSET
    start: Annotated[list[_XY_ROW], Meta(min_length=2, max_length=2, description=(
        "haul start position (x, y) [m]"))] | UnsetType = UNSET
    stop: Annotated[list[_XY_ROW], Meta(min_length=2, max_length=2, description=(
        "haul stop position (x, y) [m]"))] | UnsetType = UNSET
    t_start: real(-MAX_DURATION, MAX_DURATION, "s", "haul start time") | UnsetType = UNSET
    t_stop: real(-MAX_DURATION, MAX_DURATION, "s", "haul stop time; > t_start") | UnsetType = UNSET


class Drive(Struct, **_TABLE):
    """[drive]: the butt motion: Robson's rotation (services/drive.py) or a table (services/drive_table.py);
    angles from the horizontal, back-cast side."""

    model: one_of("robson", "table", doc="Robson's stroke (the theta/Tw/alpha keys) or a table (t, angle)"
                  ) = "robson"
    t: rows(_T_ROW, "table drive: times, strictly increasing [s]") | UnsetType = UNSET
    angle_deg: rows(real(-360.0, 360.0, "deg", "a row's butt angle"),
                    "table drive: butt angle per row, PCHIP [deg]") | UnsetType = UNSET
    angle: rows(real(-7.0, 7.0, "rad", "a row's butt angle"),
                "table drive: butt angle per row, PCHIP [rad]") | UnsetType = UNSET
    hand: Annotated[Hand, Meta(description="the butt's translation (table drive only); absent: the butt stays at the "
                                           "origin")] | UnsetType = UNSET
    theta1_deg: real(0.0, 180.0, "deg", "butt angle at the start") = 75.0
    theta2_deg: real(0.0, 180.0, "deg", "attempted stop angle; must exceed theta1_deg") = 130.0
    Tw: real(0.0, 10.0, "s", "time constant of the stop", lo_open=True) = 0.03
    alpha_deg_s3: real(0.0, 1e9, "deg/s³", "rate of increase of the butt's angular acceleration",
                       lo_open=True) = 100_000.0


GROUND = -1.4
"""m: the default ground, 1.4 m below the butt: a standing caster's hand at about shoulder height
(50th-percentile adult shoulder height ≈ 1.3–1.45 m, Pheasant & Haslegrave, *Bodyspace*)."""
GROUND_RANGE = (-100.0, 0.0)
"""m: the values ``environment.ground`` takes (the views read a recorded one against it too)."""


class Environment(Struct, **_TABLE):
    """[environment]: the world."""

    gravity: real(0.0, 100.0, "m/s²", "gravitational acceleration, along −y") = 9.81
    # castsim animate / view draw the ground here; nothing touches it (no contact is modelled)
    ground: real(*GROUND_RANGE, "m", "y of the ground (the butt pivot starts at y = 0): drawn by the views, "
                                   "no contact modelled") = GROUND


class Section(Struct, **_TABLE):
    """[[rod.sections]]: one tapered tube of the FE rod, butt first."""

    name: text("label; default section<i>") | UnsetType = UNSET
    length: metres(0.0, 20.0, "tube length (overlap included)", lo_open=True)
    od_bottom: metres(0.0, 1.0, f"{_OD} at the butt end", lo_open=True)
    id_bottom: metres(0.0, 1.0, "inner diameter at the butt end; < od_bottom", hi_open=True)
    od_top: metres(0.0, 1.0, f"{_OD} at the tip end", lo_open=True)
    id_top: metres(0.0, 1.0, "inner diameter at the tip end; < od_top", hi_open=True)
    E: real(0.0, 1e13, "Pa", "Young's modulus", lo_open=True)
    ferrule_od: metres(0.0, 1.0, "ferrule outer diameter (recorded); absent: no ferrule",
                       lo_open=True) | UnsetType = UNSET
    overlap: metres(0.0, 1.0, "overlap with the section below (not on the first); default rod.overlap"
                    ) | UnsetType = UNSET


class Station(Struct, **_TABLE):
    """[[rod.stations]]: the taper along the assembled rod (services/designer/rod_stations.py)."""

    position: metres(0.0, 20.0, "from the butt along the assembled rod; the first 0, increasing")
    od: metres(0.0, 1.0, f"{_OD} at the station (linear between stations)", lo_open=True)
    wall: metres(0.0, 0.5, "wall thickness; at most od/2 (= od/2: solid)", lo_open=True)


class Joint(Struct, **_TABLE):
    """[[rod.joints]]: a ferrule of a rod given by stations."""

    position: metres(0.0, 20.0, "the middle of the overlap, from the butt", lo_open=True)
    overlap: metres(0.0, 1.0, "this joint's overlap; default rod.overlap") | UnsetType = UNSET
    ferrule_od: metres(0.0, 1.0, "ferrule outer diameter (recorded)", lo_open=True) | UnsetType = UNSET
    E: real(0.0, 1e13, "Pa", "Young's modulus of the piece above; default the one below's",
            lo_open=True) | UnsetType = UNSET


def _stations(item: Any, doc: str) -> Any:
    return Annotated[list[item], Meta(min_length=2, max_length=MAX_SECTIONS + 1, description=doc)]


class Profile(Struct, **_TABLE):
    """[rod.profile]: the FE rod by its stiffness profile (services/rod_fe/solver/profile.py):
    one value per station in each array, linear in s between stations."""

    s: _stations(metres(0.0, 20.0, "station, from the butt"),
                 "stations from the butt: the first 0, increasing, the last at the tip (= rod.length if given) "
                 "[m, or a string with a unit]")
    EI: _stations(real(0.0, 1e6, "N·m²", "bending stiffness", lo_open=True),
                  "bending stiffness EI at each station [N·m²]")
    mass: _stations(real(0.0, 100.0, "kg/m", "mass per length", lo_open=True),
                    "mass per length at each station [kg/m]")
    od: _stations(metres(0.0, 1.0, _OD, lo_open=True),
                  f"{_OD} at each station, for EA, GA and rotary inertia (a thin-walled tube) "
                  "[m, or a string with a unit]")


class Rod(Struct, **_TABLE):
    """[rod]: the FE rod (model "fe": [[rod.sections]], [[rod.stations]] or [rod.profile]) or a rigid one."""

    model: one_of("fe", "rigid", doc="the FE rod or a rigid, massless one")
    length: metres(0.0, 20.0, "rigid rod length, or a profile's (its last station); default: the sections' "
                   "assembled length or the profile's last station",
                   lo_open=True) | UnsetType = UNSET
    n_elements: integer(1, MAX_ROD_ELEMENTS, "", "FE elements") = 30
    dt: real(0.0, 1.0, "s", "rod step; divides coupling.window, at most 10 000 per window", lo_open=True) = 1e-4
    integrator: one_of("newmark", "generalized-alpha", doc="Newmark (β = ¼, γ = ½) or generalized-α") = "newmark"
    rho_inf: real(0.0, 1.0, "", "generalized-α spectral radius") = 0.9
    density: real(0.0, 1e5, "kg/m³", "blank density", lo_open=True) = 1600.0
    poisson: real(-1.0, 0.5, "", "Poisson's ratio ν (G = E / 2(1 + ν))", lo_open=True) = 0.0
    shear_factor: real(0.0, 1.0, "", "shear correction factor κ", lo_open=True) = 0.5
    braking: Annotated[Literal["critical", "none"] | real(0.0, 1e6, "1/s", "damping η"),
                       Meta(description="damping from t2: \"critical\" (ζ = 1 in the first bending mode), "
                                        "\"none\", or η [1/s]")] = "critical"
    braking_reference: one_of("relative", "absolute", doc="what the braking acts on; absent: relative to "
                              "the butt's rigid rotation") | UnsetType = UNSET
    initial: one_of("static", "straight", "static-line", doc="sag under gravity, or straight, or (two-way, FE) "
                    "static under gravity and the line's pull at t0") = "static"
    overlap: metres(0.0, 1.0, "ferrule overlap per joint (each joint's default)") = 0.0623
    E: real(0.0, 1e13, "Pa", "with [[rod.stations]]: Young's modulus of the butt piece",
            lo_open=True) | UnsetType = UNSET
    sections: Annotated[list[Section], Meta(min_length=1, max_length=MAX_SECTIONS, description=(
        "the FE rod's tubes, butt first (or [[rod.stations]])"))] | UnsetType = UNSET
    stations: Annotated[list[Station], Meta(min_length=2, max_length=MAX_SECTIONS + 1, description=(
        "the FE rod's taper, butt first (or [[rod.sections]])"))] | UnsetType = UNSET
    joints: Annotated[list[Joint], Meta(max_length=MAX_SECTIONS - 1, description=(
        "the ferrules of a rod given by [[rod.stations]]"))] | UnsetType = UNSET
    profile: Annotated[Profile, Meta(description=(
        "the FE rod by stations of EI, mass per length and OD (or [[rod.sections]] / [[rod.stations]])"
        ))] | UnsetType = UNSET


class LeaderStation(Struct, **_TABLE):
    """[[line.leader_stations]]: a leader profile (services/designer/line_stations.py)."""

    s: metres(0.0, 100.0, "from the rod tip (leader: from its start); the first 0, increasing, the last at the length")
    d: metres(0.0, 0.05, "diameter at the station (linear between stations)", lo_open=True)
    mass: real(0.0, 1.0, "kg/m", "mass per length; absent: density × area", lo_open=True) | UnsetType = UNSET
    EI: real(0.0, MAX_LINE_EI, "N·m²", "bending stiffness; absent: from line.E / line.leader_E") | UnsetType = UNSET


class LineStation(LeaderStation, **_TABLE):
    """[[line.stations]]: a line profile; mass_shape besides."""

    mass_shape: real(0.0, 100.0, "", "mass per length ÷ a constant that puts line.aftm's grains on the "
                     "last 30 ft", lo_open=True) | UnsetType = UNSET


class Line(Struct, **_TABLE):
    """[line]: the fly line (Robson's chain; opt-in bending, leader and fly)."""

    length: metres(0.0, 100.0, "line length", lo_open=True) = 10.0
    n_elements: integer(1, MAX_LINE_ELEMENTS, "", "chain elements") = 30
    level_length: metres(0.0, 100.0, "constant-radius part from the rod tip") = 8.0
    r_level: metres(0.0, 0.05, "radius of the level part", lo_open=True) = 0.52e-3
    r_end: metres(0.0, 0.05, "radius at the free end (linear taper)", lo_open=True) = 0.30e-3
    aftm: integer(1, 12, "", "a line by AFTM weight: replaces level_length, r_level, r_end") | UnsetType = UNSET
    taper: one_of("WF", "DT", doc="with aftm: weight-forward or double-taper; default WF") | UnsetType = UNSET
    density: real(0.0, 1e5, "kg/m³", "line density", lo_open=True) = 1158.0
    rho_air: real(0.0, 100.0, "kg/m³", "air density") = 1.2
    Cs: real(0.0, 10.0, "", "skin-friction coefficient") = 0.005
    rotational_inertia: flag("add each element's m L²/12") = True
    air: flag("air drag on/off") = True
    integrator: one_of(*LINE_INTEGRATORS, doc="rk4, adaptive, or implicit for the stiff (bending) line") = "rk4"
    dt: real(0.0, 1.0, "s", "line step; ≤ coupling.window (fixed-step: dividing it)", lo_open=True) = 1e-3
    EI: real(0.0, MAX_LINE_EI, "N·m²", "bending stiffness at the belly, ∝ r⁴ along the taper; "
             "absent: Robson's hinged chain") | UnsetType = UNSET
    eta: real(0.0, 1.0, "s", "Kelvin–Voigt retardation time; needs EI or leader_EI") | UnsetType = UNSET
    leader_length: metres(0.0, 20.0, "a level leader after the line", lo_open=True) | UnsetType = UNSET
    leader_diameter: metres(0.0, 0.01, "leader diameter; needs leader_length", lo_open=True) | UnsetType = UNSET
    leader_density: real(0.0, 1e5, "kg/m³", "leader density; needs leader_length",
                         lo_open=True) | UnsetType = UNSET
    leader_EI: real(0.0, MAX_LINE_EI, "N·m²", "leader bending stiffness; needs leader_length") | UnsetType = UNSET
    # the leader's own bending damping
    leader_eta: real(0.0, 1.0, "s", "the leader's Kelvin–Voigt retardation time; needs leader_length; "
                     "absent: line.eta") | UnsetType = UNSET
    fly_mass: real(0.0, 1.0, "kg", "a point-mass fly at the free end") | UnsetType = UNSET
    fly_drag_area: real(0.0, 1.0, "m²", "the fly's C_D·A; > 0 needs fly_mass > 0") | UnsetType = UNSET
    stations: Annotated[list[LineStation], Meta(min_length=2, max_length=MAX_SECTIONS + 1, description=(
        "the line's profile from the rod tip: replaces level_length, r_level, r_end"))] | UnsetType = UNSET
    E: real(0.0, 1e12, "Pa", "with stations: modulus, EI = E π d⁴/64 per element",
            lo_open=True) | UnsetType = UNSET
    leader_stations: Annotated[list[LeaderStation], Meta(min_length=2, max_length=MAX_SECTIONS + 1, description=(
        "the leader's profile: replaces leader_diameter, leader_density's area, leader_EI"))] | UnsetType = UNSET
    leader_E: real(0.0, 1e12, "Pa", "with leader_stations: modulus, EI = E π d⁴/64 (nylon 2e9-4e9)",
                   lo_open=True) | UnsetType = UNSET
    # the start of a cast (issue 19 item 4)
    initial_angle_deg: real(-90.0, 90.0, "deg", "the line at rest, straight behind the rod tip at this angle "
                            "from the horizontal, negative below; absent: 0 (horizontal)") | UnsetType = UNSET


class Coupling(Struct, **_TABLE):
    """[coupling]: how the orchestrator couples rod and line."""

    scheme: one_of(*SCHEMES, doc="one-way, or two-way explicit / implicit") = "one-way"
    window: real(1e-6, 1.0, "s", "coupling window Δt") = 1e-3
    interface_jacobian: flag("the line returns dF/da_tip, the rod folds it into its tip node") = True
    relaxation: one_of(*RELAXATIONS, doc="implicit only") = "iqn-ils"
    omega: real(0.0, 1.0, "", "constant factor / Aitken's first factor", lo_open=True) = 0.5
    tol: real(1e-15, 1.0, "", "implicit convergence tolerance, relative on the interface force") = 1e-6
    max_iterations: integer(1, 1000, "", "implicit iterations per window at most") = 30
    on_max_iterations: one_of("fail", "continue", doc="at max_iterations") = "fail"
    max_force: real(0.0, 1e6, "N", "a larger (or non-finite) interface force = diverged", lo_open=True) = 50.0
    shape_every: integer(0, MAX_WINDOWS, "windows", "windows between Shape messages (0 = never)") = 10
    step_timeout: real(0.0, 3600.0, "s", "per control request", lo_open=True) = 30.0


class ScenarioFile(Struct, **_TABLE):
    """A castsim scenario: a cast in SI units (lengths may carry units), docs/README-scenarios.md."""

    run: Run
    drive: Drive
    environment: Environment = msgspec.field(default_factory=Environment)
    rod: Rod
    line: Line
    coupling: Coupling = msgspec.field(default_factory=Coupling)


# ------------------------------------------------------------------ the keys' table
@functools.cache
def _info() -> inspect.StructType:
    """The model as msgspec sees it (built once: it takes milliseconds)."""
    return inspect.type_info(ScenarioFile)


REQUIRED = object()   # Key.default of a key without one


class Key(NamedTuple):
    kind: str          # float | int | bool | str | length | braking | sections
    default: Any       # REQUIRED, or None when an absent key stays out
    range: str | None  # "(0, 3600] s" for a numeric key (docs/README-scenarios.md's key table)
    description: str


def _bare(t: inspect.Type) -> tuple[inspect.Type, dict[str, Any]]:
    """``t`` without its metadata (type_info drops UNSET); the metadata's ``extra`` merged (outer first)."""
    extra: dict[str, Any] = {}
    while True:
        if isinstance(t, inspect.Metadata):
            extra = {**(t.extra or {}), **extra}
            extra.setdefault("description", (t.extra_json_schema or {}).get("description", ""))
            t = t.type
        else:
            return t, extra


def _num_text(v: float) -> str:
    """A bound as the docs write it: 3600, 1e-06 -> 1e-6, 1000000000.0 -> 1e9."""
    if float(v).is_integer() and abs(v) < 1e6:
        return str(int(v))
    m, e = f"{v:e}".split("e")
    m = m.rstrip("0").rstrip(".")
    return f"{m}e{int(e)}"


def _bounds(t: inspect.Type) -> tuple[float, bool, float, bool]:
    """(lo, lo_open, hi, hi_open) of a numeric type."""
    lo_open, hi_open = t.gt is not None, t.lt is not None
    return (t.gt if lo_open else t.ge), lo_open, (t.lt if hi_open else t.le), hi_open


def range_text(t: inspect.Type, unit: str = "") -> str:
    """The range as the key table of docs/README-scenarios.md writes it, e.g. ``(0, 3600] s``."""
    lo, lo_open, hi, hi_open = _bounds(t)
    return (f"{'(' if lo_open else '['}{_num_text(lo)}, {_num_text(hi)}{')' if hi_open else ']'}"
            + (f" {unit}" if unit else ""))


def _numeric(t: inspect.Type, extra: dict[str, Any]) -> tuple[inspect.Type | None, str]:
    """The numeric type of a field (a union's numeric member) and its unit."""
    for m, ex in [_bare(m) for m in t.types] if isinstance(t, inspect.UnionType) else [(t, extra)]:
        if isinstance(m, (inspect.FloatType, inspect.IntType)):
            return m, ex.get("unit", "")
    return None, ""


def _kind(t: inspect.Type, extra: dict[str, Any]) -> str:
    if "kind" in extra:
        return extra["kind"]
    names = {inspect.FloatType: "float", inspect.IntType: "int", inspect.BoolType: "bool",
             inspect.StrType: "str", inspect.LiteralType: "str", inspect.ListType: "sections",
             inspect.UnionType: "braking"}
    return names[type(t)]


def _keys() -> dict[str, Key]:
    out: dict[str, Key] = {}

    def walk(prefix: str, struct: inspect.StructType) -> None:
        for f in struct.fields:
            t, extra = _bare(f.type)
            default = REQUIRED if f.required else (None if f.default in (UNSET, msgspec.NODEFAULT) else f.default)
            item = _bare(t.item_type) if isinstance(t, inspect.ListType) else None
            array = item is not None and not isinstance(item[0], inspect.StructType)  # of numbers
            num, unit = _numeric(*item) if array else _numeric(t, extra)
            # an array of numbers has its items' kind (a column of lengths takes units), a
            # table in a table ([drive.hand], [rod.profile]) its own key and its keys
            kind = _kind(*item) if array else "table" if isinstance(t, inspect.StructType) else _kind(t, extra)
            out[f"{prefix}{f.name}"] = Key(kind, default,
                                           range_text(num, unit) if num else None, extra.get("description", ""))
            if isinstance(t, inspect.StructType):
                walk(f"{prefix}{f.name}.", t)
            elif item is not None and not array:
                walk(f"{prefix}{f.name}[].", item[0])

    for table in _info().fields:
        walk(f"{table.name}.", table.type)
    return out


KEYS: dict[str, Key] = _keys()


def schema() -> dict[str, Any]:
    """The JSON Schema (2020-12) of a scenario file, for editors (Taplo, VS Code's Even Better TOML)."""
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": "castsim scenario", **msgspec.json.schema(ScenarioFile)}


# ---------------------------------------------------------------------- converting
def convert(data: dict[str, Any], where: str) -> tuple[dict[str, dict[str, Any]], list[tuple[str, str, float]]]:
    """Parsed TOML -> (the tables as plain data, defaults filled in; the lengths written with a
    unit as (dotted key, text, metres)). `ScenarioError` "<where>: <dotted.key>: <reason>"."""
    conversions: list[tuple[str, str, float]] = []
    data = _metres(data, ScenarioFile, "", where, conversions)
    try:
        model = msgspec.convert(data, ScenarioFile, strict=True)
    except msgspec.ValidationError as e:
        raise _error(str(e), data, where) from None
    return msgspec.to_builtins(model), conversions


@functools.cache
def _plan(cls: type) -> tuple[tuple[str, str, type | None], ...]:
    """The fields of Struct ``cls`` that hold lengths: (name, "length" | "table" | "tables", table class)."""
    out = []
    for f in next(t for t in [_info(), *_tables()] if t.cls is cls).fields:
        t, extra = _bare(f.type)
        if extra.get("kind") == "length":
            out.append((f.name, "length", None))
        elif isinstance(t, inspect.StructType):
            out.append((f.name, "table", t.cls))
        elif isinstance(t, inspect.ListType) and _bare(t.item_type)[1].get("kind") == "length":
            out.append((f.name, "lengths", None))
        elif isinstance(t, inspect.ListType) and isinstance(_bare(t.item_type)[0], inspect.StructType):
            out.append((f.name, "tables", _bare(t.item_type)[0].cls))
    return tuple(out)


def _tables() -> list[inspect.StructType]:
    """Every table of the model below the file (as msgspec sees it)."""
    out, todo = [], [_info()]
    while todo:
        for f in todo.pop().fields:
            t = _bare(f.type)[0]
            t = _bare(t.item_type)[0] if isinstance(t, inspect.ListType) else t
            if isinstance(t, inspect.StructType):
                out.append(t)
                todo.append(t)
    return out


def _metres(data: Any, cls: type, prefix: str, where: str, conversions: list[tuple[str, str, float]]) -> Any:
    """A copy of ``data`` with every length string in metres (what is not a table is left to msgspec)."""
    if not isinstance(data, dict):
        return data
    out = dict(data)
    for name, kind, table in _plan(cls):
        if name not in out:
            continue
        key, v = f"{prefix}{name}", out[name]
        if kind == "length":
            out[name] = _metre(v, key, where, conversions)
        elif kind == "table":
            out[name] = _metres(v, table, f"{key}.", where, conversions)
        elif kind == "lengths" and isinstance(v, list):
            out[name] = [_metre(x, f"{key}[{i}]", where, conversions) for i, x in enumerate(v)]
        elif kind == "tables" and isinstance(v, list):
            out[name] = [_metres(x, table, f"{key}[{i}].", where, conversions) for i, x in enumerate(v)]
    return out


def _metre(v: Any, key: str, where: str, conversions: list[tuple[str, str, float]]) -> Any:
    """A length string in metres (anything else is left to msgspec)."""
    if not isinstance(v, str):
        return v
    try:
        m = parse_length(v)
    except UnitError as e:
        raise ScenarioError(where, key, str(e)) from None
    conversions.append((key, v, m))
    return m


def _error(message: str, data: Any, where: str) -> ScenarioError:
    """msgspec's error (``"Expected ... - at `$.rod.sections[2].length`"``) as the scenario's own:
    the dotted key, and a reason naming the value and the allowed range."""
    # the path is the last " - at `$...`" unless an unknown key's name holds that text: try each
    cuts = [m.start() for m in re.finditer(r" - at `\$", message)]
    for i in [*reversed(cuts), len(message)]:
        found = _locate(message[:i], message[i:], data)
        if found is not None:
            return ScenarioError(where, *found)
    return ScenarioError(where, "(scenario)", message)


def _locate(what: str, at: str, data: Any) -> tuple[str, str] | None:
    """(dotted key, reason) if ``at`` is a path in ``data`` and ``what`` an error there, else None."""
    if at and not re.fullmatch(r" - at `\$(?:\.\w+|\[\d+\])*`", at):
        return None
    parts = re.findall(r"\.(\w+)|\[(\d+)\]", at)
    path = "".join(f".{n}" if n else f"[{i}]" for n, i in parts).lstrip(".")
    t: inspect.Type = _info()
    for name, index in parts:
        t = _bare(t)[0]
        try:
            t = t.item_type if isinstance(t, inspect.ListType) else next(f.type for f in t.fields if f.name == name)
            data = data[int(index)] if index else data[name]
        except (AttributeError, StopIteration, LookupError, TypeError, ValueError):
            return None
    t, extra = _bare(t)
    if what.startswith("Object "):
        m = re.fullmatch(r"Object (missing required|contains unknown) field `(.*)`", what, re.DOTALL)
        if m is None or not isinstance(t, inspect.StructType) or not isinstance(data, dict):
            return None
        key, known = (f"{path}.{m[2]}" if path else m[2]), [f.name for f in t.fields]
        if m[1] == "missing required":
            return (key, "missing (required)" if path else f"missing table [{key}]") \
                if m[2] in known and m[2] not in data else None
        if m[2] in known or m[2] not in data:
            return None
        return key, f"unknown {'key' if path else 'table'} (known: {', '.join(known)})"
    return path, _explain(t, extra, data, path) or what


_short = reprlib.Repr()   # a value in a message: bounded
_short.maxstring = _short.maxother = 80
_NAMES = {inspect.FloatType: "a number", inspect.IntType: "an integer", inspect.BoolType: "true or false",
          inspect.StrType: "a string", inspect.StructType: "a table", inspect.ListType: "an array of tables"}


def _fits(t: inspect.Type, v: Any) -> bool:
    """Whether ``v`` has the Python type ``t`` takes (its range aside)."""
    if isinstance(v, bool):
        return isinstance(t, inspect.BoolType)
    kinds = {inspect.FloatType: (int, float), inspect.IntType: int, inspect.StrType: str,
             inspect.LiteralType: str, inspect.StructType: dict, inspect.ListType: list}
    return isinstance(v, kinds.get(type(t), ()))


def _name(t: inspect.Type, extra: dict[str, Any]) -> str:
    if isinstance(t, inspect.LiteralType):
        return f"one of {', '.join(extra.get('options', t.values))}"
    if isinstance(t, inspect.StrType) and t.pattern == LENGTH_PATTERN:
        return "a string with a unit"
    return _NAMES[type(t)]


def _explain(t: inspect.Type, extra: dict[str, Any], v: Any, key: str) -> str | None:
    """Why ``v`` is not a ``t`` (None if it is); ``extra``: the field's metadata (unit, options)."""
    got = f"{type(v).__name__} {_short.repr(v)}"
    if isinstance(t, inspect.UnionType):
        members = [_bare(m) for m in t.types]
        for m, ex in members:
            if _fits(m, v):
                return _explain(m, ex, v, key)
        return f"must be {' or '.join(_name(m, ex) for m, ex in members)}, got {got}"
    if not _fits(t, v):
        if isinstance(t, inspect.LiteralType):
            return f"must be {_name(t, extra)}; got {got}"
        if isinstance(t, inspect.ListType) and not _of_tables(t):
            return f"must be an array, each {_name(*_bare(t.item_type))}, got {got}"
        return f"must be {_name(t, extra)}" + (f" [[{key}]]" if isinstance(t, inspect.ListType) else "") + \
            f", got {got}"
    if isinstance(t, inspect.LiteralType) and v not in t.values:
        return f"must be {_name(t, extra)}; got {v!r}"
    if isinstance(t, (inspect.FloatType, inspect.IntType)):
        return _out_of_range(t, extra.get("unit", ""), _as_float(v) if isinstance(t, inspect.FloatType) else v)
    if isinstance(t, inspect.StrType):
        if t.max_length is not None and len(v) > t.max_length:
            return f"must be at most {t.max_length} characters, got {len(v)}"
        if t.min_length is not None and len(v) < t.min_length:
            return "must not be empty"
        if t.pattern is not None and not re.search(t.pattern, v):
            return _PATTERN_TEXT.get(t.pattern, f"must match {t.pattern}")
    if isinstance(t, inspect.ListType):
        name = key.rsplit(".", 1)[-1]
        if t.max_length is not None and len(v) > t.max_length:
            return f"{len(v)} {name}: at most {t.max_length}"
        if t.min_length is not None and len(v) < t.min_length:
            if not _of_tables(t):  # an array of numbers
                return f"must be an array of at least {t.min_length} values, got {len(v)}"
            return f"must be an array of at least {t.min_length} tables [[{key}]], got {len(v)}"
    return None


def _of_tables(t: inspect.ListType) -> bool:
    return isinstance(_bare(t.item_type)[0], inspect.StructType)


def _as_float(v: int | float) -> int | float:
    """``v`` as msgspec sees a float (an integer beyond floats compares as it is)."""
    try:
        return float(v)
    except OverflowError:
        return v


def _out_of_range(t: inspect.Type, unit: str, v: float) -> str | None:
    if isinstance(v, float) and v != v or v in (float("inf"), float("-inf")):
        return f"must be finite, got {v!r}"
    lo, lo_open, hi, hi_open = _bounds(t)
    u, text = (f" {unit}" if unit else ""), range_text(t, unit)
    if not (lo < v if lo_open else lo <= v):
        return f"must be {'>' if lo_open else '>='} {_num_text(lo)}{u} (range {text}), got {_short.repr(v)}"
    if not (v < hi if hi_open else v <= hi):
        return f"must be {'<' if hi_open else '<='} {_num_text(hi)}{u} (range {text}), got {_short.repr(v)}"
    return None
