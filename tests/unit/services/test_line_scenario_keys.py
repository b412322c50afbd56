"""The opt-in [line] keys of issue 12 (EI, eta, leader, fly, implicit integrators):
scenario → adapter → the same `FlyLine` as direct construction; shipped scenarios
unchanged; nonsense refused naming the key; a real cast whose line books close."""
from __future__ import annotations

import json
import subprocess
import sys

import msgspec
import numpy as np
import pytest

from castsim.protocol import codec
from castsim.protocol.messages import LineDiagnostics
from castsim.services.adapter import AdapterError
from castsim.services.fly_line.adapter import FlyLineAdapter
from castsim.services.fly_line.solver import FlyLine, LineParams, LineState, bending_line, presets
from castsim.services.scenario import ScenarioError, load_scenario, shipped_scenarios

OLD_KEYS = ("length", "n_elements", "level_length", "r_level", "r_end", "density", "rho_air",
            "Cs", "rotational_inertia", "air")
BENDING = {"line.EI": presets.LINE_EI, "line.eta": presets.LINE_ETA,
           "line.leader_length": presets.LEADER_LENGTH, "line.leader_diameter": presets.LEADER_DIAMETER,
           "line.leader_density": presets.LEADER_DENSITY, "line.leader_EI": presets.LEADER_EI,
           "line.fly_mass": presets.FLY_MASS, "line.fly_drag_area": presets.FLY_DRAG_AREA}


def _adapter(sc) -> FlyLineAdapter:
    a = FlyLineAdapter()
    a.configure(sc.configure("test", "line"))
    return a


def _random_accelerations(line: FlyLine, seed: int = 7) -> np.ndarray:
    rng = np.random.default_rng(seed)
    n = line.params.n
    st = LineState(0.0, np.pi + 0.3 * rng.standard_normal(n), 2.0 * rng.standard_normal(n))
    return line.accelerations(st, np.array([0.3, 2.5]), np.array([4.0, -1.5]), np.array([30.0, 12.0]))


def _direct_args(sc) -> dict:
    return {k: sc.line[k] for k in OLD_KEYS} | {"g": sc.gravity}


def test_scenario_keys_build_the_bending_line_of_direct_construction():
    sc = load_scenario("rigid-paper").with_overrides(BENDING | {"line.integrator": "sdirk2"})
    a = _adapter(sc)
    direct = bending_line(**{k: v for k, v in _direct_args(sc).items() if k != "n_elements"},
                          n_elements=sc.line["n_elements"])
    assert a.line.params.n == direct.n > sc.line["n_elements"]   # the leader adds elements
    assert a.line.integrator == "sdirk2"
    np.testing.assert_array_equal(a.line.params.EI, direct.EI)
    assert (a.line.params.eta, a.line.params.fly_mass, a.line.params.fly_drag_area) == \
        (direct.eta, direct.fly_mass, direct.fly_drag_area)
    np.testing.assert_array_equal(_random_accelerations(a.line), _random_accelerations(FlyLine(direct)))


def test_leader_defaults_are_the_documented_nylon_leader():
    sc = load_scenario("rigid-paper").with_overrides({"line.leader_length": 2.7})
    direct = LineParams.tapered(**_direct_args(sc), leader_length=2.7,
                                leader_diameter=presets.LEADER_DIAMETER,
                                leader_density=presets.LEADER_DENSITY, leader_EI=presets.LEADER_EI)
    np.testing.assert_array_equal(_random_accelerations(_adapter(sc).line), _random_accelerations(FlyLine(direct)))


CONVERGED = ("flexible-regularised",)  # the shipped regularised converged line (README, Convergence)
OWN_LINE = ("cast1",)  # the filmed cast's WF5 line by stations (tests/unit/services/test_cast1.py)
PHYSICAL = ("flexible", "rigid")  # the physical η and EI (tests/unit/services/test_flexible_damping.py,
                                  # test_scenario.py: rigid's line is flexible's)


@pytest.mark.parametrize("name", CONVERGED)
def test_shipped_converged_scenarios_run_the_documented_line(name):
    sc = load_scenario(name)
    want = {"EI": presets.LINE_EI, "eta": presets.LINE_ETA, "leader_length": presets.LEADER_LENGTH,
            "leader_diameter": presets.LEADER_DIAMETER, "leader_density": presets.LEADER_DENSITY,
            "fly_mass": presets.FLY_MASS, "fly_drag_area": presets.FLY_DRAG_AREA}
    assert {k: sc.line[k] for k in want} == pytest.approx(want)
    assert sc.line["leader_EI"] == pytest.approx(presets.LEADER_EI, rel=1e-4)  # rounded in the file
    assert (sc.line["n_elements"], sc.line["integrator"]) == (120, "sdirk2")
    assert sc.line["dt"] == pytest.approx(1 / 3000)
    line = _adapter(sc).line
    preset = bending_line(120, leader_EI=sc.line["leader_EI"])
    np.testing.assert_array_equal(line.params.EI, preset.EI)
    np.testing.assert_allclose(_random_accelerations(line), _random_accelerations(FlyLine(preset)), rtol=1e-12)


@pytest.mark.parametrize("name", sorted(set(shipped_scenarios()) - set(CONVERGED) - set(OWN_LINE)
                                                 - set(PHYSICAL)))
def test_shipped_paper_scenarios_keep_robson_s_chain_bit_for_bit(name):
    sc = load_scenario(name)
    assert not set(sc.line) & {k.split(".")[1] for k in BENDING}   # the section travels as before
    line = _adapter(sc).line
    default = LineParams.tapered(**_direct_args(sc))
    assert not np.any(default.EI) and default.eta == default.fly_mass == 0.0
    assert line.integrator == sc.line["integrator"]
    np.testing.assert_array_equal(line.params.EI, default.EI)
    np.testing.assert_array_equal(_random_accelerations(line), _random_accelerations(FlyLine(default)))


BAD = [
    ({"line.EI": -1e-3}, "line.EI"),
    ({"line.EI": 100.0}, "line.EI"),
    ({"line.eta": 2.0, "line.EI": 1e-3}, "line.eta"),
    ({"line.eta": 5e-3}, "line.eta"),                       # damping without stiffness
    ({"line.leader_length": 0.0}, "line.leader_length"),
    ({"line.leader_diameter": 3e-4}, "line.leader_diameter"),   # without leader_length
    ({"line.leader_density": 1140.0}, "line.leader_density"),
    ({"line.leader_EI": 1e-6}, "line.leader_EI"),
    ({"line.leader_eta": 1e-3}, "line.leader_eta"),            # without leader_length
    ({"line.leader_length": 2.7, "line.leader_eta": -1e-3}, "line.leader_eta"),
    ({"line.leader_length": 2.7, "line.leader_eta": float("nan")}, "line.leader_eta"),
    ({"line.leader_length": 2.7, "line.leader_eta": "1 ms"}, "line.leader_eta"),
    # the damping of a leader that does not bend (its EI 0): it would do nothing
    ({"line.EI": 1e-3, "line.leader_length": 2.7, "line.leader_EI": 0.0, "line.leader_eta": 1e-3}, "line.leader_eta"),
    ({"line.leader_length": 2.7, "line.leader_diameter": 0.0}, "line.leader_diameter"),
    ({"line.fly_drag_area": 2e-5}, "line.fly_drag_area"),    # without fly_mass
    ({"line.fly_mass": -1e-4}, "line.fly_mass"),
    ({"line.fly_mass": "heavy"}, "line.fly_mass"),
    ({"line.integrator": "euler"}, "line.integrator"),
    ({"line.integrator": "sdirk3", "line.dt": 3e-4}, "line.dt"),   # does not divide the window
]


@pytest.mark.parametrize("overrides,key", BAD)
def test_check_refuses_nonsense_naming_the_key(overrides, key):
    with pytest.raises(ScenarioError) as e:
        load_scenario("rigid-paper").with_overrides(overrides)
    assert key in str(e.value)


@pytest.mark.parametrize("overrides,key", [b for b in BAD if b[1] != "line.dt"])
def test_configure_refuses_nonsense_naming_the_field(overrides, key):
    msg = load_scenario("rigid-paper").configure("test", "line")
    section = dict(msg.section) | {k.split(".")[1]: v for k, v in overrides.items()}
    with pytest.raises(AdapterError) as e:
        FlyLineAdapter().configure(msgspec.structs.replace(msg, section=section))
    assert e.value.field == "section." + key.split(".")[1]
    assert e.value.code == "validation"


def test_a_leader_eta_on_the_default_leader_is_taken():
    """Without line.leader_EI the leader bends at the documented nylon's EI, so its own η
    damps it (scenario and Configure both take it; the refusal above is for EI 0 only)."""
    sc = load_scenario("rigid-paper").with_overrides({"line.leader_length": 2.7, "line.leader_eta": 1e-3,
                                                      "line.integrator": "sdirk2"})
    p = _adapter(sc).line.params
    assert p.leader_eta == 1e-3 and p.EI[-1] > 0.0 and p.hinge_damping[-1] > 0.0


def test_work_bend_is_left_off_the_wire_at_zero():
    v = np.zeros(2)
    d = LineDiagnostics(window=0, t=1e-3, first_vel=v, last_vel=v, fly_vel=v, kinetic=1.0,
                        potential=0.5, work_tip=1.5, work_air=0.0)
    assert "work_bend" not in codec.to_wire(d)
    bent = msgspec.structs.replace(d, work_bend=-0.25)
    assert codec.to_wire(bent)["work_bend"] == -0.25
    assert codec.decode(codec.encode(bent)).work_bend == -0.25
    assert codec.decode(codec.encode(d)).work_bend == 0.0


def test_a_short_bending_cast_closes_its_line_books(tmp_path):
    out = tmp_path / "bend.mcap"
    sets = ["line.EI=1e-3", "line.eta=5e-3", "line.leader_length=2.7", "line.fly_mass=1e-4",
            "line.fly_drag_area=2e-5"]
    cmd = [sys.executable, "-m", "castsim", "run", "rigid-paper", "--in-process", "--duration", "0.2",
           "-o", str(out), "--json"] + [a for s in sets for a in ("--set", s)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    books = d["line_energy_change"] - d["air_work"] - d["bend_work"]
    assert d["bend_work"] < 0.0 and books > 1.0
    assert abs(d["line_work_tip"] - books) <= 5e-3 * abs(books), (d["line_work_tip"], books)
    assert abs(d["energy_balance_rel"]) <= 5e-3, d["energy_balance_rel"]


def test_exported_state_keeps_the_bending_work():
    a = _adapter(load_scenario("rigid-paper").with_overrides(BENDING))
    n = a.line.params.n
    a.state = LineState(0.01, np.full(n, np.pi), np.zeros(n), 0.5, -0.1, -0.02)
    saved = a.save_state()
    assert saved["work_bend"] == -0.02
    a.state = LineState(0.0, np.zeros(n), np.zeros(n))
    a.load_state(saved)
    assert a.state.work_bend == -0.02 and a.state.work_tip == 0.5
    plain = _adapter(load_scenario("rigid-paper"))   # Robson's chain: the state has no work_bend entry
    assert "work_bend" not in plain.save_state()


def test_the_run_header_names_the_opt_in_line_physics():
    from castsim.services.analysis.summary import describe_scenario
    assert "EI" not in describe_scenario(load_scenario("rigid-paper"))
    text = describe_scenario(load_scenario("rigid-paper").with_overrides(BENDING))
    assert "EI 0.001 N·m²" in text and "leader 2.7 m" in text and "fly 0.0001 kg" in text
