"""The fly line as a co-simulation participant (role "line").

Configure builds `FlyLine` + `LineState.straight` (the line lies straight behind the rod
tip, at rest, ``initial_angle_deg`` from the horizontal, negative below; absent: 0,
horizontal) from the scenario's ``[line]`` section and ``common["gravity"]``
(`initial_tip_force`: that line's pull on a tip held still at t0). Each Step takes the window's `TipKinematics` (``inputs[0]``),
builds a `TipTrajectory` from its sub-step samples (or, without samples, from the
previous and this window's end values; for the very first window a backward Taylor
extrapolation of the end values stands in for the start), advances over the window and
returns [TipForce, LineDiagnostics] (+ Shape of the hinges every ``shape_every``
windows, at the windows whose end is a multiple of shape_every·Δt). The diagnostics'
``compressed_fraction`` is the share of hinges in compression at the window end
(`FlyLine.compressed_fraction`) for a line without bending stiffness (no ``EI``: Robson's
chain, which wrinkles under compression); a line with EI carries compression by bending
and sends 0. The window's outputs come from one call, `FlyLine.window_outputs`.

RK4 and the rod's samples: the line is built with ``tip_tol`` = `TIP_TOL` (section key
``tip_tol`` overrides it, a number in m/s or None for off), so an RK4 step of ``dt``
is split at the rod's sample times when its three tip samples miss the tip's velocity
change by more than that (see `FlyLine`). Two-way coupling with the paper's rod (the
trapezoidal rule, no numerical damping) makes the tip acceleration ring at the rod's
sub-step; a 1 ms RK4 step that only samples it then breaks the line's energy theorem
(measured: ΔE − W_air 9.05 J against W_tip 7.15 J, and the fly twice as fast, in 0.5 s
of explicit coupling; benchmarks/bench_twoway.py). How often a step is split depends on
the rod: with the paper's (Newmark, 0.1 ms) ≈ 80 % of the steps in every scheme, one-way
included (its unloaded tip rings too); with the default generalized-α rod 0-20 %.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping, Sequence

import numpy as np

from castsim.protocol.messages import Configure, LineDiagnostics, Message, Shape, Step, TipForce, TipKinematics
from castsim.protocol.state import StateField, StateSchema, bounded
from castsim.recorder.provenance import builtin_identity
from castsim.services.adapter import AdapterError, SolverAdapter, section_choice, section_number
from castsim.services.fly_line.solver import FlyLine, LineError, LineParams, LineState, TipTrajectory
from castsim.services.fly_line.solver import presets
from castsim.services.designer import aftm, line_stations
from castsim.services.scenario import MAX_LINE_EI, MAX_LINE_ELEMENTS, MAX_SUBSTEPS

_T_TOL = 1e-9  # s, tolerance on window times

TIP_TOL = 1e-3  # m/s: RK4 tip-sampling tolerance on the velocity change per step (see the module doc)

LINE_KEYS = ("length", "n_elements", "level_length", "r_level", "r_end", "density", "rho_air",
             "Cs", "rotational_inertia", "air", "integrator", "dt", "EI", "eta", "leader_length",
             "leader_diameter", "leader_density", "leader_EI", "leader_eta", "fly_mass", "fly_drag_area", "aftm",
             "taper",
             "stations", "E", "leader_stations", "leader_E", "initial_angle_deg")
#: The opt-in physics keys (issue 12), absent = Robson's chain: (lower bound, open?, upper
#: bound) each, the ranges of the scenario's key table (services/scenario.py).
PHYSICS_KEYS = {"EI": (0.0, False, MAX_LINE_EI), "eta": (0.0, False, 1.0), "leader_length": (0.0, True, 20.0),
                "leader_diameter": (0.0, True, 0.01), "leader_density": (0.0, True, 1e5),
                "leader_EI": (0.0, False, MAX_LINE_EI), "leader_eta": (0.0, False, 1.0), "fly_mass": (0.0, False, 1.0),
                "fly_drag_area": (0.0, False, 1.0)}
INTEGRATORS = ("rk4", "adaptive", "sdirk2", "sdirk3", "midpoint")
MAX_ELEMENTS = MAX_LINE_ELEMENTS  # the scenario's range, enforced again: a Configure comes from the network

#: The exported state: the `LineState` (n = elements) and the previous window's tip
#: (the start of a trajectory without samples; absent before the first window).
STATE_SCHEMA = StateSchema("castsim.fly_line/1", {
    "t": StateField("float"), "phi": bounded("array", ("n",)), "dphi": bounded("array", ("n",)),
    "work_tip": bounded("float"), "work_air": bounded("float"),
    "work_bend": bounded("float", optional=True),  # only with bending dampers (eta > 0)
    "prev_t": bounded("float", optional=True), "prev_pos": bounded("array", (2,), optional=True),
    "prev_vel": bounded("array", (2,), optional=True), "prev_acc": bounded("array", (2,), optional=True),
})
_PREV = ("prev_t", "prev_pos", "prev_vel", "prev_acc")


def _section_values(s: Mapping[str, Any]) -> dict[str, Any]:
    """The [line] section's keys, type- and range-checked (field "section.<key>")."""
    num = section_number
    v = {"length": num(s, "length", gt=0.0), "n_elements": num(s, "n_elements", integer=True, minimum=1,
                                                               maximum=MAX_ELEMENTS),
         "level_length": num(s, "level_length", minimum=0.0), "r_level": num(s, "r_level", gt=0.0),
         "r_end": num(s, "r_end", gt=0.0), "density": num(s, "density", gt=0.0),
         "rho_air": num(s, "rho_air", minimum=0.0), "Cs": num(s, "Cs", minimum=0.0),
         "dt": num(s, "dt", gt=0.0)}
    for key in ("rotational_inertia", "air"):
        v[key] = section_choice(s, key, (True, False))
    v["integrator"] = section_choice(s, "integrator", INTEGRATORS)
    v["initial_angle_deg"] = num(s, "initial_angle_deg", minimum=-90.0, maximum=90.0) \
        if "initial_angle_deg" in s else 0.0
    if "aftm" in s:  # a line by AFTM weight (castsim.services.designer.aftm): its profile sets the radii
        v["aftm"] = num(s, "aftm", integer=True, minimum=1, maximum=12)
        if "taper" in s or "stations" not in s:   # with stations, aftm scales their mass_shape
            v["taper"] = section_choice(s, "taper", aftm.TAPERS) if "taper" in s else "WF"
    for key, (lo, open_, hi) in PHYSICS_KEYS.items():
        if key in s:
            v[key] = num(s, key, gt=lo, maximum=hi) if open_ else num(s, key, minimum=lo, maximum=hi)
    _station_values(s, v)
    _check_physics(v)
    return v


def _station_values(s: Mapping[str, Any], v: dict[str, Any]) -> None:
    """The profiles ([[line.stations]], [[line.leader_stations]]) and their moduli, checked
    as the scenario checks them (field "section.<key>[i].<field>")."""
    for key in ("stations", "E", "leader_stations", "leader_E"):
        if key in s:
            v[key] = s[key]
    try:
        line_stations.check_line(v, "section.")
    except line_stations.StationError as e:
        raise AdapterError(str(e), field=e.key.partition(":")[0], code="validation") from None


def _check_physics(v: Mapping[str, Any]) -> None:
    """The opt-in keys must make sense together (as the scenario's --check refuses)."""
    def bad(key: str, why: str) -> AdapterError:
        return AdapterError(f"section.{key}: {why}", field=f"section.{key}", code="validation")
    if "leader_length" not in v:
        for k in ("leader_diameter", "leader_density", "leader_EI", "leader_eta"):
            if k in v:
                raise bad(k, "needs leader_length (there is no leader without it)")
    if v.get("fly_drag_area", 0.0) > 0.0 and v.get("fly_mass", 0.0) <= 0.0:
        raise bad("fly_drag_area", "> 0 needs fly_mass > 0 (a fly with drag has mass)")
    if v.get("eta", 0.0) > 0.0 and not line_stations.bends(v):
        raise bad("eta", "> 0 needs EI > 0 or leader_EI > 0 (it damps the bending)")
    if v.get("leader_eta", 0.0) > 0.0 and not line_stations.leader_bends(v):
        raise bad("leader_eta", "> 0 needs a leader that bends (leader_EI > 0, or leader stations with EI "
                                "or leader_E): it damps the leader's bending")


def physics_kwargs(v: Mapping[str, Any]) -> dict[str, Any]:
    """`LineParams.tapered` keywords for the opt-in keys present in ``v`` (none = Robson's
    chain, exactly). A leader without diameter/density/EI gets the documented nylon
    leader's (`presets.LEADER_*`); without leader_eta, the line's eta."""
    kw = {k: v[k] for k in ("EI", "eta", "fly_mass", "fly_drag_area") if k in v}
    if "leader_length" in v:
        kw.update(leader_length=v["leader_length"],
                  leader_diameter=v.get("leader_diameter", presets.LEADER_DIAMETER),
                  leader_density=v.get("leader_density", presets.LEADER_DENSITY),
                  leader_EI=v.get("leader_EI", presets.LEADER_EI))
        if "leader_eta" in v:
            kw["leader_eta"] = v["leader_eta"]
    return kw


def aftm_params(params: LineParams, v: Mapping[str, Any]) -> LineParams:
    """``params`` (built by `LineParams.tapered` for the layout: element lengths, leader,
    fly) with the line's own elements' radii from the AFTM profile (mass-exact per
    element) and their EI ∝ r⁴ from the belly value ``v["EI"]``."""
    n = v["n_elements"]
    prof = aftm.aftm_profile(v["aftm"], v["taper"], v["density"])
    radii = np.array(params.radii, dtype=float)
    radii[:n] = prof.element_radii(v["length"], n)
    kw: dict[str, Any] = {"radii": radii}
    if v.get("EI", 0.0) > 0.0:
        EI = np.array(params.EI, dtype=float)
        EI[:n] = v["EI"] * (radii[:n] / radii[:n].max()) ** 4
        kw["EI"] = EI
    return dataclasses.replace(params, **kw)


def station_params(params: LineParams, v: Mapping[str, Any]) -> LineParams:
    """``params`` (built by `LineParams.tapered` for the layout: element lengths, leader,
    fly) with the elements of each profile given by stations (line: the first n, leader:
    the rest) taking its radii, masses (as densities) and EI (`castsim.services.designer.line_stations`)."""
    n = v["n_elements"]
    radii, EI = np.array(params.radii, dtype=float), np.array(params.EI, dtype=float)
    rho = np.full(params.n, params.density) if params.densities is None else np.array(params.densities)
    parts = (("stations", "E", slice(0, n)), ("leader_stations", "leader_E", slice(n, params.n)))
    for key, modulus, part in parts:
        if key not in v:
            continue
        L = params.lengths[part]
        edges = np.concatenate(([0.0], np.cumsum(L)))
        edges[-1] = v[key][-1]["s"]   # the layout's last edge is the length up to roundoff
        e = line_stations.elements(v[key], edges.tolist(), E=v.get(modulus), aftm=v.get("aftm"))
        radii[part] = e["radii"]
        if e["masses"] is not None:
            rho[part] = np.asarray(e["masses"]) / (math.pi * radii[part] ** 2 * L)
        EI[part] = e["EI"] if e["EI"] is not None else 0.0
    kw: dict[str, Any] = {"radii": radii, "EI": EI}
    if params.densities is not None or not np.all(rho == params.density):
        kw["densities"] = rho
    return dataclasses.replace(params, **kw)


def line_params(v: Mapping[str, Any], g: float) -> LineParams:
    """The `LineParams` of checked section values ``v`` (`_section_values`) under gravity g (m/s²)."""
    params = LineParams.tapered(
        length=v["length"], n_elements=v["n_elements"], level_length=v["level_length"],
        r_level=v["r_level"], r_end=v["r_end"], density=v["density"],
        rho_air=v["rho_air"], Cs=v["Cs"], g=g,
        rotational_inertia=v["rotational_inertia"], air=v["air"], **physics_kwargs(v))
    if "aftm" in v and "stations" not in v:
        params = aftm_params(params, v)
    if "stations" in v or "leader_stations" in v:
        params = station_params(params, v)
    return params


def initial_state(v: Mapping[str, Any], n: int, t: float) -> LineState:
    """The line at rest, straight behind the tip at ``v["initial_angle_deg"]`` (deg from the
    horizontal, negative below): element angle φ = π − angle (φ from +x)."""
    return LineState.straight(n, angle=math.pi - math.radians(v["initial_angle_deg"]), t=t)


def initial_tip_force(section: Mapping[str, Any], gravity: float) -> np.ndarray:
    """(2,) N: the pull of the line of ``section`` at t0, at rest in its initial shape, on a tip
    held still (tip velocity and acceleration 0): the first force a two-way coupling delivers.
    AdapterError (field "section.<key>") for a bad section."""
    v = _section_values(section)
    try:
        params = line_params(v, gravity)
        line = FlyLine(params, integrator=v["integrator"], dt=v["dt"])
        return np.asarray(line.tip_force(initial_state(v, params.n, 0.0), np.zeros(2), np.zeros(2),
                                         np.zeros(2)), dtype=float)
    except (LineError, ValueError) as e:
        raise AdapterError(str(e), field="section", code="validation") from e


def common_values(c: Mapping[str, Any]) -> tuple[float, bool, int]:
    """(gravity m/s², interface_jacobian, shape_every) from ``Configure.common``."""
    g = section_number(c, "gravity", where="common") if "gravity" in c else 9.81
    jac = section_choice(c, "interface_jacobian", (True, False), where="common") \
        if "interface_jacobian" in c else True
    every = section_number(c, "shape_every", integer=True, minimum=0, where="common") \
        if "shape_every" in c else 0
    return g, jac, every


class FlyLineAdapter(SolverAdapter):
    """`SolverAdapter` around `castsim.services.fly_line.solver.FlyLine`."""

    role = "line"
    state_schema = STATE_SCHEMA

    def __init__(self) -> None:
        self.line: FlyLine | None = None
        self.state: LineState | None = None
        self._prev_tip: tuple[float, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._jacobian = True
        self._shape_every = 0
        self._window = 0.0
        self._compression = True

    # ------------------------------------------------------------------ lifecycle
    def configure(self, msg: Configure) -> Mapping[str, Any]:
        s = msg.section
        v = _section_values(s)
        g, jacobian, shape_every = common_values(msg.common)
        if v["integrator"] != "adaptive" and round(msg.window / v["dt"]) > MAX_SUBSTEPS:
            raise AdapterError(f"section.dt: {v['dt']} s is more than {MAX_SUBSTEPS} steps per window",
                               field="section.dt", code="validation")
        try:
            params = line_params(v, g)
            tip_tol = s.get("tip_tol", TIP_TOL)
            if tip_tol is not None and (isinstance(tip_tol, bool) or not isinstance(tip_tol, (int, float))):
                raise AdapterError(f"line tip_tol must be a number in m/s or None, got {tip_tol!r}",
                                   field="section.tip_tol", code="validation")
            self.line = FlyLine(params, integrator=v["integrator"], dt=v["dt"], tip_tol=tip_tol)
            self.state = initial_state(v, params.n, float(msg.t0))
        except (LineError, ValueError) as e:
            raise AdapterError(str(e), field="section", code="validation") from e
        self._jacobian = jacobian
        self._shape_every = shape_every
        self._window = float(msg.window)
        self._compression = not line_stations.bends(v, leader=False)  # report compression for a hinged chain only
        self._prev_tip = None
        return {"elements": params.n, "mass": params.total_mass, "length": params.total_length,
                "method": self.line.method, "integrator": self.line.integrator,
                "tip_tol": self.line.tip_tol, **builtin_identity("castsim.fly_line")}

    def _need(self) -> tuple[FlyLine, LineState]:
        if self.line is None or self.state is None:
            raise AdapterError("line is not configured (Configure first)", code="state")
        return self.line, self.state

    # ----------------------------------------------------------------------- step
    def trajectory(self, msg: Step, tip: TipKinematics) -> TipTrajectory:
        """The tip motion over the window: the rod's samples, else the window ends."""
        t0, t1 = float(msg.t0), float(msg.t0 + msg.dt)
        if np.size(tip.sample_t) >= 2:
            ts = np.asarray(tip.sample_t, dtype=float)
            if abs(ts[0] - t0) > _T_TOL or abs(ts[-1] - t1) > _T_TOL:
                raise AdapterError(
                    f"tip samples span [{ts[0]}, {ts[-1]}] s, the window is [{t0}, {t1}] s",
                    field="sample_t", code="validation")
            return TipTrajectory.from_samples(ts, tip.sample_pos, tip.sample_vel, tip.sample_acc)
        p1, v1, a1 = (np.asarray(x, dtype=float) for x in (tip.pos, tip.vel, tip.acc))
        prev = self._prev_tip
        if prev is not None and abs(prev[0] - t0) <= _T_TOL:
            _, p0, v0, a0 = prev
        else:  # first window: extrapolate the start back from the end values
            h = t1 - t0
            p0, v0, a0 = p1 - v1 * h + 0.5 * a1 * h * h, v1 - a1 * h, a1
        return TipTrajectory.from_samples([t0, t1], np.stack([p0, p1]), np.stack([v0, v1]),
                                          np.stack([a0, a1]))

    @staticmethod
    def _advance(line, state, t1: float, traj) -> tuple[Any, float]:
        """Advance to t1 and the largest fly speed (m/s) at the solver's step ends. The
        implicit integrators report each step (``advance(..., on_step)``); fixed-step RK4 is
        advanced one step at a time (the same steps as in one call, to rounding); the
        adaptive integrator in one call, its peak taken at t1."""
        if line.integrator in ("sdirk2", "sdirk3", "midpoint"):
            return line.advance_peak(state, t1, traj)
        peak = 0.0
        steps = 1 if line.integrator == "adaptive" else max(1, round((t1 - state.t) / line.dt))
        t0, new = state.t, state
        for k in range(1, steps + 1):
            t = t1 if k == steps else t0 + k * (t1 - t0) / steps
            new = line.advance(new, t, traj)
            peak = max(peak, line.fly_speed(new, traj(t)[1]))
        return new, peak

    def step(self, msg: Step, inputs: Sequence[Message]) -> list[Message]:
        line, state = self._need()
        tips = [m for m in inputs if isinstance(m, TipKinematics)]
        if not tips:
            raise AdapterError("line step needs the window's TipKinematics as input",
                               field="inputs", code="state")
        tip = tips[0]
        if msg.iteration == 0:
            # the halvings the line keeps for a window serve a coupling iteration's re-run of
            # it; a first pass (a new window, a restart, an imported state) decides afresh
            line.forget_history()
        t0, t1 = float(msg.t0), float(msg.t0 + msg.dt)
        if abs(state.t - t0) > _T_TOL:
            raise AdapterError(f"line is at t = {state.t} s, asked to step from t0 = {t0} s",
                               field="t0", code="state")
        if tip.window != msg.window:
            raise AdapterError(f"tip kinematics are for window {tip.window}, the step is window {msg.window}",
                               field="window", code="validation")
        if abs(float(tip.t) - t1) > _T_TOL:
            raise AdapterError(f"tip kinematics are for t = {tip.t} s, the window ends at {t1} s",
                               field="t", code="validation")
        try:
            traj = self.trajectory(msg, tip)
            new, fly_max = self._advance(line, state, t1, traj)
            pos, vel, acc = tip.pos, tip.vel, tip.acc
            want_shape = self._shape_every > 0 and (msg.window + 1) % self._shape_every == 0
            o = line.window_outputs(new, pos, vel, acc, self._jacobian, self._compression, want_shape)
            compressed = line.compressed_share(o.tensions) if self._compression else 0.0
            shape = Shape(body="line", window=msg.window, t=t1, positions=o.nodes) if want_shape else None
        except LineError as e:
            raise AdapterError(f"line solver failed in window {msg.window}: {e}",
                               field="state", code="solver") from e
        self.state = new
        self._prev_tip = (t1, np.array(tip.pos, float), np.array(tip.vel, float),
                          np.array(tip.acc, float))
        out: list[Message] = [
            TipForce(window=msg.window, iteration=msg.iteration, t=t1, force=o.force,
                     acc_ref=np.array(acc, dtype=float), jacobian=o.jacobian),
            LineDiagnostics(window=msg.window, t=t1, first_vel=o.first_vel, last_vel=o.last_vel,
                            fly_vel=o.fly_vel, kinetic=o.kinetic, potential=o.potential,
                            work_tip=new.work_tip, work_air=new.work_air, work_bend=new.work_bend,
                            compressed_fraction=compressed, fly_speed_max=fly_max),
        ]
        if shape is not None:
            out.append(shape)
        return out

    # ---------------------------------------------------------------------- state
    def save_state(self) -> dict[str, Any]:
        _, st = self._need()  # LineState and the tip tuple are immutable: no copies needed
        prev = self._prev_tip
        out: dict[str, Any] = {"t": st.t, "phi": st.phi, "dphi": st.dphi,
                               "work_tip": st.work_tip, "work_air": st.work_air}
        if st.work_bend != 0.0:
            out["work_bend"] = st.work_bend
        if prev is not None:
            out.update(prev_t=prev[0], prev_pos=prev[1], prev_vel=prev[2], prev_acc=prev[3])
        return out

    def load_state(self, state: Mapping[str, Any]) -> None:
        self._need()
        given = [k for k in _PREV if state.get(k) is not None]
        if given and len(given) < len(_PREV):
            missing = next(k for k in _PREV if state.get(k) is None)
            raise AdapterError(f"Restore.state.{missing}: the previous tip needs prev_t, prev_pos, prev_vel and "
                               "prev_acc together", field=f"Restore.state.{missing}", code="validation")
        self.state = LineState(state["t"], state["phi"], state["dphi"], state["work_tip"], state["work_air"],
                               state.get("work_bend") or 0.0)
        if state.get("prev_t") is None:
            self._prev_tip = None
        else:
            self._prev_tip = tuple([float(state["prev_t"])] + [
                np.array(state[k], dtype=float) for k in ("prev_pos", "prev_vel", "prev_acc")])

    def state_dims(self) -> Mapping[str, int]:
        return {} if self.line is None else {"n": self.line.params.n}

    def finish(self) -> Mapping[str, Any]:
        if self.state is None:
            return {}
        return {"t": self.state.t, "work_tip": self.state.work_tip,
                "work_air": self.state.work_air, "work_bend": self.state.work_bend,
                "rk4_steps_split": self.line.n_split,
                "newton_halved": self.line.n_halved, "newton_rescued": self.line.n_rescued,
                "finite": bool(math.isfinite(self.state.work_tip))}
