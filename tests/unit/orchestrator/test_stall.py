"""The implicit window below the solvers' floor (issue 21 item 6): the FE rod's Newton tied
to coupling.tol, the tolerance floored at the participants' own, and a stalled IQN-ILS
falling back (`castsim.services.orchestrator.stall`).

The stall, as measured on the flexible cast: with the rod's Newton at 1e-6 of its
reference force (up to 29× the line's pull) the interface residual had a noise floor of up
to 3e-5; IQN-ILS without the interface Jacobian stalled at 2e-3 in window 129. Asked for
1e-12, every relaxation's residual wanders at 1e-11 … 1e-10 and the window hits
max_iterations."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

from castsim.services.orchestrator.errors import CouplingError, NotConverged
from castsim.services.orchestrator.inprocess import run_in_process
from castsim.services.orchestrator.relaxation import AitkenRelaxation, IQNILSRelaxation
from castsim.services.orchestrator.stall import STALL, StallGuard, solver_floor
from castsim.services.rod_fe.adapter import RodFEAdapter
from castsim.services.scenario import load_scenario

TIGHT = 1e-12  # below the solvers' noise (1e-11 here) and the rod's Newton (at most 1e-10)


def tight(duration: float, **coupling):
    """The default cast, implicit IQN-ILS, asking for TIGHT."""
    ov = {"run.duration": duration, "coupling.scheme": "implicit", "coupling.relaxation": "iqn-ils",
          "coupling.tol": TIGHT, "coupling.shape_every": 0}
    ov.update({f"coupling.{k}": v for k, v in coupling.items()})
    return load_scenario("flexible-regularised").with_overrides(ov)


@pytest.mark.timeout(120)
def test_a_tolerance_below_the_rods_own_converges_at_the_rods_and_says_so():
    sc = tight(0.01)
    with pytest.warns(RuntimeWarning, match=r"coupling.tol = 1e-12 is below the rod's own tolerance 1e-10"):
        res = run_in_process(sc)  # the rod's Newton: 1 % of coupling.tol, not below 1e-10
    assert res.windows == 10 and res.unconverged_windows == 0
    assert res.residuals.max() <= 1e-10 and res.iterations.max() < sc.coupling.max_iterations
    with warnings.catch_warnings(record=True) as got:  # without the floor: held to 1e-12, nothing said
        warnings.simplefilter("always")
        run_in_process(tight(0.001, on_max_iterations="continue"), solver_floor_on=False)
    assert not [w for w in got if "own tolerance" in str(w.message)]


@pytest.mark.timeout(180)
def test_iqn_without_the_jacobian_converges_through_the_stop_with_the_rods_newton_tied(monkeypatch):
    """The stall at the noise of the rod's Newton: without the interface Jacobian, IQN-ILS
    at 1e-6 stalled at 2e-3 in window 129 (t = 0.13 s) with the rod at 1e-6; with the rod at
    1 % of coupling.tol it goes through."""
    import castsim.services.rod_fe.adapter as rod_fe

    sc = tight(0.135, tol=1e-6, interface_jacobian=False)
    res = run_in_process(sc)
    assert res.windows == 135 and res.residuals.max() <= 1e-6 and res.iterations.max() <= 10
    monkeypatch.setattr(rod_fe, "NEWTON_TIE", 1.0)  # the rod's Newton at 1e-6, as before
    with pytest.raises(NotConverged, match="window 129 "), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        run_in_process(sc)


@pytest.mark.timeout(120)
def test_a_stalled_iqn_window_restarts_and_logs_it():
    """Held to 1e-12 (no floor), window 0's IQN-ILS stalls at the solvers' noise (1e-11):
    it drops its columns and restarts (then, stalled again, would go on with Aitken)."""
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        res = run_in_process(tight(0.002, on_max_iterations="continue", max_iterations=60), solver_floor_on=False)
    said = [str(w.message) for w in got if "stalled" in str(w.message)]
    assert said and said[0].startswith("implicit coupling: IQN-ILS stalled at window 0 (t = 0.0010 s)"), said
    assert "restarted from the current iterate" in said[0]
    assert all("restarted" in m or "falling back to Aitken" in m for m in said)
    windows = {m.split("window ")[1].split(" ")[0] for m in said}
    assert res.fallback_windows == len(windows) and res.to_dict()["fallback_windows"] == len(windows)


class _BadTol(RodFEAdapter):
    """The real FE rod, whose Configure Ack claims a bad interface_tol."""

    def __init__(self, value):
        super().__init__()
        self.value = value

    def configure(self, msg):
        return {**super().configure(msg), "interface_tol": self.value}


@pytest.mark.parametrize("value", ["1e-6", float("nan"), 0.5])
def test_a_bad_interface_tol_fails_the_run_naming_participant_and_field(value):
    with pytest.raises(CouplingError,
                       match=r"^rod: Configure Ack info.interface_tol = .*must be a number in \[0, 0.01\]"):
        run_in_process(tight(0.001), rod_adapter=_BadTol(value))


def test_the_floor_is_the_largest_participants_tolerance():
    assert solver_floor({"rod": {"interface_tol": 1e-6}, "line": {"interface_tol": 1e-8}}) == (1e-6, "rod")
    assert solver_floor({"rod": {}, "line": None}) == (0.0, "")


def test_the_guard_restarts_iqn_then_switches_to_aitken_after_stall_iterations():
    iqn = IQNILSRelaxation(0.5, reuse=4)
    A, b = np.array([[-3.0, 1.0], [0.5, 0.4]]), np.array([0.2, -1.0])
    iqn.start_window()
    x = np.zeros(2)
    for _ in range(3):
        x = iqn.update(x, A @ x + b)
    iqn.end_window()  # an older window's columns are kept ...
    iqn.start_window()
    g = StallGuard(iqn, 0.5, window=7, t=0.008)
    g.observe(1e-3, 1)
    for i in range(STALL - 1):  # ... until STALL iterations without halving the best residual
        g.observe(0.9e-3, 2 + i)
    assert g.current is iqn and iqn._old and not g.fell_back
    with pytest.warns(RuntimeWarning, match="window 7 .*restarted"):
        g.observe(0.9e-3, STALL + 1)
    assert g.current is iqn and not iqn._old and g.fell_back
    x = np.array([1.0, 2.0])
    np.testing.assert_allclose(iqn.update(x, A @ x + b), x + 0.5 * (A @ x + b - x))  # no column: ω step
    g.observe(1e-4, STALL + 2)  # progress resets the count
    for i in range(STALL - 1):
        g.observe(1e-4, STALL + 3 + i)
    assert g.current is iqn
    with pytest.warns(RuntimeWarning, match="falling back to Aitken"):
        g.observe(1e-4, 2 * STALL + 3)
    assert isinstance(g.current, AitkenRelaxation) and g.current.omega == 0.5


def test_the_summary_counts_the_windows_that_fell_back(tmp_path):
    from castsim.services.analysis.summary import build_summary, format_summary

    out = tmp_path / "x.mcap"
    out.write_bytes(b"0")
    result = {"windows": 2, "sim_time": 0.002, "wall_time": 0.5, "real_time_factor": 0.004, "scheme": "implicit",
              "peak_fly_speed": 1.5, "peak_fly_time": 0.002, "iterations": [30, 4], "fallback_windows": 1,
              "interface_work": 1.0, "line_energy_change": 0.9, "air_work": -0.1}
    s = build_summary(tight(0.002), result, mode="in-process", run="r", out=out, wall_total=1.0)
    assert s["fallback_windows"] == 1
    assert "max 30 per window; 1 windows stalled and fell back" in format_summary(s)
    result["fallback_windows"] = 0
    assert "fell back" not in format_summary(build_summary(tight(0.002), result, mode="in-process", run="r",
                                                           out=out, wall_total=1.0))


def test_the_rods_newton_follows_the_implicit_tolerance():
    from castsim.services.adapter import AdapterError
    from castsim.services.rod_fe.adapter import newton_tol

    assert newton_tol({"scheme": "implicit", "tol": 1e-6}) == pytest.approx(1e-8)
    assert newton_tol({"scheme": "implicit", "tol": 1e-12}) == 1e-10  # not below the roundoff's reach
    assert newton_tol({"scheme": "implicit", "tol": 1e-2}) == 1e-6  # never looser than its own
    assert newton_tol({"scheme": "explicit", "tol": 1e-12}) == newton_tol({}) == 1e-6
    with pytest.raises(AdapterError, match=r"^common.tol: "):
        newton_tol({"scheme": "implicit", "tol": "1e-6"})
