"""The start of a real forward cast (issue 19 item 4) and the shipped `cast1` rig (item 5).

The rig's numbers are checked against ../shared/reference/measured-cast.md's tables (typed
here), not against castsim's own output.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from castsim.protocol.messages import Step
from castsim.services.fly_line.adapter import FlyLineAdapter, line_params, _section_values
from castsim.services.rod_fe.adapter import RodFEAdapter
from castsim.services.designer.uncertainty import RANGES
from castsim.services.scenario import ScenarioError, load_scenario

GRAIN = 64.79891e-6   # kg
FT = 0.3048           # m
# measured-cast.md, "The rig": the T&T Paradigm 9 ft 5-wt as the peer models it
REF_S = [0.000, 0.685, 1.370, 2.055, 2.740]
REF_MASS = [0.070, 0.052, 0.038, 0.027, 0.020]
REF_EI = [54.0, 28.5, 15.0, 8.4, 5.4]
REF_OD = [0.0120, 0.0100, 0.0080, 0.0060, 0.0040]
# the butt-angle table, degrees from the forward horizontal, and the haul
REF_T = [-0.400, -0.300, -0.200, -0.148, -0.093, -0.060, -0.020, 0.000, 0.030, 0.060, 0.100, 0.130]
REF_ANGLE = [128, 122, 112, 104, 88, 72, 56, 50, 46, 44, 43, 43]
AFTM5_GRAINS = (134.0, 142.0)   # the AFTM 5 weight's range, first 30 ft
T_RSP = 0.45                    # s: cast1's instant of the reference's t = 0 (its header says so)


@pytest.fixture(scope="module")
def cast1():
    return load_scenario("cast1")


def _window(k: int, force: np.ndarray, dt: float = 1e-3) -> Step:
    z = np.zeros(2)
    return Step(window=k, iteration=0, t0=k * dt, dt=dt, force0=force, force1=force, acc0=z, acc1=z,
                jacobian=np.zeros((0, 0)))


def _tip_drift(sc, windows: int) -> tuple[float, float, float]:
    """The rod of ``sc`` stepped ``windows`` ms under the line's constant pull at t0: (largest tip
    displacement from its start over every sub-step (m), the static deflection from straight (m),
    the Newton tolerance)."""
    rod = RodFEAdapter()
    tip0 = np.array(rod.configure(sc.configure("t", "rod"))["tip0"])
    sag = float(np.abs(rod.dyn.state.q.reshape(-1, 3)[:, :2]).max())   # the DOFs: displacements from straight
    force = np.array(load_scenario("cast1").initial_tip_force())
    drift = 0.0
    for k in range(windows):
        tip = rod.step(_window(k, force), [])[0]
        drift = max(drift, float(np.abs(np.asarray(tip.sample_pos) - tip0).max()))
    return drift, sag, rod.dyn.tol


def test_the_rod_starts_in_static_equilibrium_under_the_lines_pull(cast1):
    # the drive holds the butt for the first 50 ms (the table's first two rows are equal):
    # 20 ms under the line's pull at t0 must not move the tip beyond what the Newton
    # tolerance allows (a residual ≤ tol × the loads moves the tip ≤ tol × the static deflection)
    assert cast1.rod["initial"] == "static-line"
    th, w, a = cast1.drive(0.02)
    assert (w, a) == (0.0, 0.0) and th == pytest.approx(math.radians(52.0))
    force = cast1.initial_tip_force()
    assert 0.0 < math.hypot(*force) < 0.1 * 9.81   # the line (≈ 12 g) pulls less than its weight at rest
    drift, sag, tol = _tip_drift(cast1, 20)
    assert sag > 0.01                      # it does sag (cm), so the bound below is not vacuous
    assert drift <= tol * sag, (drift, tol * sag)
    # the same rod in equilibrium under gravity alone moves under that pull: the test can fail
    drift_g, sag_g, _ = _tip_drift(cast1.with_overrides({"rod.initial": "static"}), 20)
    assert drift_g > 100 * tol * sag_g, drift_g


def test_the_line_lies_straight_behind_the_tip_at_the_given_angle_at_rest(cast1):
    assert cast1.line["initial_angle_deg"] == -15.0
    line = FlyLineAdapter()
    line.configure(cast1.configure("t", "line"))
    st = line.state
    assert st.t == 0.0 and np.all(st.dphi == 0.0)
    tip = np.array([0.3, -0.2])
    hinges = line.line.hinge_positions(st, tip)          # (n+1, 2), hinge 0 at the tip
    d = hinges[1:] - tip
    angle = np.degrees(np.arctan2(d[:, 1], -d[:, 0]))    # from the horizontal behind the tip, + up
    np.testing.assert_allclose(angle, -15.0, atol=1e-9)
    assert np.all(d[:, 0] < 0.0) and np.all(np.diff(np.hypot(*d.T)) > 0.0)   # going back, one ray
    # the default stays the horizontal line of every other scenario
    flat = FlyLineAdapter()
    flat.configure(load_scenario("flexible").configure("t", "line"))
    assert np.all(flat.state.phi == math.pi)


def test_cast1_rig_is_the_references(cast1):
    p = cast1.rod["profile"]
    assert p["s"] == REF_S and p["mass"] == REF_MASS and p["EI"] == REF_EI and p["od"] == REF_OD
    assert abs(p["s"][-1] - 9 * FT) < 0.005                 # 9 ft (2.7432 m) to the reference's 2.74 m
    # the line: WF5, 10 m, its first 30 ft (the fly end of the head) within the AFTM 5 range
    v = _section_values(cast1.line)
    params = line_params(v, 9.81)
    n = v["n_elements"]
    edges = np.concatenate(([0.0], np.cumsum(params.lengths[:n])))
    assert edges[-1] == pytest.approx(10.0)
    start = edges[-1] - 30 * FT
    share = np.clip((edges[1:] - start) / params.lengths[:n], 0.0, 1.0)   # each element's part in the 30 ft
    grains = float(share @ params.masses[:n]) / GRAIN
    assert AFTM5_GRAINS[0] <= grains <= AFTM5_GRAINS[1], grains
    # the 9 ft leader, 0.50 -> 0.20 mm, 2.2e-4 -> 3.5e-5 kg/m
    leader = cast1.line["leader_stations"]
    assert leader[-1]["s"] == pytest.approx(9 * FT) and params.lengths[n:].sum() == pytest.approx(9 * FT)
    assert [(x["d"], x["mass"]) for x in leader] == [(0.50e-3, 2.2e-4), (0.20e-3, 3.5e-5)]
    # the drive: the reference's table at t + T_RSP, castsim's angle = 180° − the reference's
    for t, deg in zip(REF_T, REF_ANGLE):
        assert math.degrees(cast1.drive(t + T_RSP)[0]) == pytest.approx(180.0 - deg, abs=1e-9), t
    h = cast1.drive.hand
    np.testing.assert_allclose(h(T_RSP - 0.40)[0], [-0.30, 0.0])
    np.testing.assert_allclose(h(T_RSP)[0], [0.12, 0.10])
    np.testing.assert_allclose(h(T_RSP - 0.20)[0], [-0.09, 0.05])   # smoothstep's midpoint
    assert cast1.coupling.scheme in ("explicit", "implicit")         # two-way


def test_static_line_needs_the_fe_rod_coupled_two_way(cast1):
    with pytest.raises(ScenarioError, match=r"rod\.initial.*two-way"):
        cast1.with_overrides({"coupling.scheme": "one-way"})
    with pytest.raises(ScenarioError, match=r"line\.initial_angle_deg"):
        cast1.with_overrides({"line.initial_angle_deg": -95.0})


E_LINE = 1.7e9   # Pa: the default's coated line (1e-4 N·m² at its 1.04 mm belly), docs/README-solvers.md
DESIGNER = Path(__file__).resolve().parents[3] / "examples" / "designer"


@pytest.mark.parametrize("name", ["cast1", "taper-9ft-5wt-physical", "taper-9ft-5wt-physical-stiff-tip"])
def test_the_physical_lines_are_material_data_inside_their_ranges(name):
    """cast1's line and the designer's physical variants (which share it): every station's EI
    is E π d⁴/64 at the default's E (to the 3 figures written), inside RANGES' coated-line band,
    and η the default's, inside RANGES' η band: no regulariser."""
    sc = load_scenario(name if name == "cast1" else DESIGNER / f"{name}.toml")
    stations = sc.line["stations"]
    assert len(stations) >= 5
    lo, hi = RANGES["line.EI"].lo, RANGES["line.EI"].hi
    for st in stations:
        assert st["EI"] == pytest.approx(E_LINE * math.pi * st["d"] ** 4 / 64.0, rel=5e-3), st
        assert lo <= st["EI"] <= hi, st
    eta = RANGES["line.eta"]
    assert sc.line["eta"] == load_scenario("flexible").line["eta"] and eta.lo <= sc.line["eta"] <= eta.hi
    assert [(s["s"], s["d"], s["EI"]) for s in stations] == \
        [(s["s"], s["d"], s["EI"]) for s in load_scenario("cast1").line["stations"]]
