"""Issue 12 items 6-8 through the services: the rod adapter's energy books and
rod.braking_reference, the orchestrator's CastResult, the summary's lines and warnings."""
from __future__ import annotations

import math
from pathlib import Path

import msgspec
import numpy as np
import pytest

from castsim.protocol.messages import Step
from castsim.protocol.state import pack_state, unpack_state
from castsim.services.adapter import AdapterError
from castsim.services.orchestrator.energy import rod_books
from castsim.services.orchestrator.inprocess import run_in_process
from castsim.services.rod_fe.adapter import STATE_SCHEMA, RodFEAdapter
from castsim.services.scenario import ScenarioError, load_scenario
from castsim.services.analysis.summary import (BOOKS_TOL, ENERGY_FLOOR, INTERFACE_TOL, build_summary,
                                               format_summary, run_warnings)

W = 1e-3


def _steps(a, k0, k1, force=None):
    for k in range(k0, k1):
        kw = {} if force is None else {"force0": force, "force1": force}
        a.step(Step(window=k, iteration=0, t0=k * W, dt=W, **kw), [])


def _rod(**over):
    sc = load_scenario().with_overrides({"rod.n_elements": 8, "run.duration": 0.01, **over})
    a = RodFEAdapter()
    info = a.configure(sc.configure("c", "rod"))
    return a, info


def test_braking_reference_key_reaches_the_rod_and_is_checked():
    a, info = _rod()
    assert info["braking_reference"] == "relative" and a.dyn.braking_reference == "relative"
    assert "braking_reference" not in load_scenario().rod  # absent: shipped scenarios configure as before
    a, info = _rod(**{"rod.braking_reference": "absolute"})
    assert info["braking_reference"] == "absolute" and a.dyn.braking_reference == "absolute"
    with pytest.raises(ScenarioError, match="rod.braking_reference"):
        load_scenario().with_overrides({"rod.braking_reference": "sideways"})
    sc = load_scenario().with_overrides({"rod.n_elements": 8, "run.duration": 0.01})
    cfg = sc.configure("c", "rod")
    bad = msgspec.structs.replace(cfg, section={**cfg.section, "braking_reference": "up"})
    with pytest.raises(AdapterError) as e:
        RodFEAdapter().configure(bad)
    assert e.value.field == "section.braking_reference"


def test_rod_adapter_reports_its_books_at_finish_and_keeps_them_in_its_state():
    a, _ = _rod()
    _steps(a, 0, 5, force=np.array([0.2, -0.1]))
    saved = unpack_state(pack_state(STATE_SCHEMA, a.save_state(), a.state_dims()), STATE_SCHEMA, a.state_dims())
    _steps(a, 5, 10, force=np.array([0.2, -0.1]))
    first = a.finish()["energy"]
    assert first["drive_work"] > 0 and first["line_work"] != 0.0
    assert abs(first["residual_rel"]) < 1e-3
    assert 0 <= first["window_residual_window"] < 10
    a.load_state(saved)  # books restored with the state: the replay ends with the same books
    _steps(a, 5, 10, force=np.array([0.2, -0.1]))
    again = a.finish()["energy"]
    for k in ("drive_work", "damping_work", "line_work", "kinetic", "strain"):
        assert again[k] == first[k], k
    books = rod_books({"energy": again})
    assert books["residual"] == pytest.approx(again["residual"], rel=1e-9, abs=1e-15)
    assert rod_books({"energy": {"drive_work": "x"}}) is None and rod_books({}) is None


@pytest.mark.timeout(120)
def test_an_in_process_cast_carries_rod_books_and_compression_to_the_summary(tmp_path):
    """The rigid cast with Robson's chain at 30 elements (flexible-paper's line) goes into
    compression at the stop (t2 = 0.149 s) over all its hinges and later (turn-over) over
    more than 10 % of them: the summary warns. The FE cast's books close."""
    rigid = load_scenario("flexible-paper").with_overrides({"rod.model": "rigid"})  # 1 s: ≈ 2 s of wall time
    r = run_in_process(rigid).to_dict()
    assert r["rod_energy"] is None  # the rigid rod reports none: "n/a"
    assert max(r["compressed_fraction"]) > 0.5
    out = tmp_path / "r.mcap"
    s = build_summary(rigid, r, mode="in-process", run="r", out=out, wall_total=1.0)
    assert s["compressed_time"] > 0.010 and any("compression" in w for w in s["warnings"])
    assert not s["line_bending"]
    # the same compression on a line with bending stiffness is reported, not warned about
    stiff = build_summary(rigid.with_overrides({"line.EI": 1e-3}), r, mode="in-process", run="r", out=out,
                          wall_total=1.0)
    assert stiff["line_bending"] and stiff["compressed_time"] == s["compressed_time"]
    assert not any("compression" in w for w in stiff["warnings"])
    text = format_summary(s)
    assert "rod energy        n/a (massless, prescribed motion)" in text
    assert "warning           the line is in compression" in text

    fe = load_scenario("flexible-paper").with_overrides({"run.duration": 0.05, "rod.n_elements": 8,
                                                         "rod.dt": 2.5e-4, "coupling.scheme": "explicit"})
    r = run_in_process(fe).to_dict()
    e = r["rod_energy"]
    assert e is not None and abs(e["residual_rel"]) < 1e-4 and e["line_work"] > 0
    assert max(r["compressed_fraction"]) > 0.1  # Robson's chain as the flexible rod loads (≈ 4-16 ms)
    # a line with EI (the shipped flexible) carries compression by bending: not computed, 0
    stiff = run_in_process(load_scenario().with_overrides({"run.duration": 0.02, "rod.n_elements": 8}))
    assert not np.any(stiff.compressed_fraction)
    # the rod's work on the line (its books) and the orchestrator's interface audit agree
    assert e["line_work"] == pytest.approx(r["interface_work"], rel=0.05)
    s = build_summary(fe, r, mode="in-process", run="f", out=out, wall_total=1.0)
    assert not [w for w in s["warnings"] if "rod energy" in w]
    assert "rod energy        drive work" in format_summary(s)
    # books "off" by a test-only tolerance: every book warns
    tight = build_summary(fe, r, mode="in-process", run="f", out=out, wall_total=1.0, books_tol=1e-15,
                          interface_tol=1e-15, energy_floor=0.0)
    assert sum("off by" in w for w in tight["warnings"]) == 3, tight["warnings"]


def test_warnings_thresholds():
    s = {"compressed_time": 0.011, "compressed_fraction_max": 0.4, "energy_balance": 0.02,
         "energy_balance_rel": 0.02, "line_balance": 0.0, "line_balance_rel": 0.0,
         "rod_energy": {"residual": 1e-3, "residual_rel": 0.005}}
    w = run_warnings(s, interface_tol=0.01)
    assert len(w) == 2 and "11 ms" in w[0] and "interface audit off by +0.02 J (+2.00 %, tolerance 1 %)" in w[1]
    assert run_warnings({**s, "compressed_time": 0.010, "energy_balance_rel": INTERFACE_TOL}) == []
    assert len(run_warnings(s)) == 1  # 2 % is within the interface audit's default tolerance
    w = run_warnings({**s, "line_balance": 2 * ENERGY_FLOOR, "line_balance_rel": 1.01 * BOOKS_TOL})
    assert len(w) == 2 and w[1].startswith("line energy books off")
    # off by more than the relative tolerance, but by less than the absolute floor: no warning
    assert len(run_warnings({**s, "line_balance": 0.9 * ENERGY_FLOOR, "line_balance_rel": 0.5})) == 1
    assert len(run_warnings({**s, "energy_balance": 0.9 * ENERGY_FLOOR}, interface_tol=0.01)) == 1
    assert len(run_warnings({**s, "rod_energy": {"residual": 0.9 * ENERGY_FLOOR, "residual_rel": 0.5}})) == 1
    w = run_warnings({**s, "rod_energy": {"residual": 1.0, "residual_rel": 0.5}})
    assert len(w) == 2 and w[1].startswith("rod energy books off by +1 J (+50.00 %")
    assert run_warnings({"energy_balance_rel": math.nan}) == []


def test_cast_result_balance_counts_the_bending_dampers():
    """The interface audit with bending dampers: ∫F·v = ΔE − W_air − W_bend (as the summary)."""
    from castsim.services.orchestrator.result import CastResult

    r = CastResult(scheme="one-way", windows=1, sim_time=1.0, wall_time=1.0, real_time_factor=1.0,
                   iterations=np.ones(1), peak_fly_speed=0.0, peak_fly_time=0.0, interface_work=10.0,
                   line_energy_change=1.0, air_work=-8.0, bend_work=-1.0)
    assert r.energy_balance == pytest.approx(0.0, abs=1e-12) and r.energy_balance_rel == pytest.approx(0.0, abs=1e-12)
    s = build_summary(load_scenario(), r.to_dict(), mode="in-process", run="x", out=Path("/nonexistent.mcap"),
                      wall_total=1.0)
    assert s["energy_balance"] == pytest.approx(r.energy_balance, abs=1e-12)
