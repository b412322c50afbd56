"""castsim.services.analysis.converge without casts: the refinement, the verdict's rules, and which
scenarios the run summary calls converged."""
from __future__ import annotations

import math

import pytest

from castsim.services.analysis.converge import CHECKED, MetricChange, check_args, default_levels, refinement, resolution_note
from castsim.services.scenario import load_scenario


def test_refinement_doubles_elements_and_halves_steps_of_line_and_fe_rod():
    sc = load_scenario("flexible-regularised")   # its h/4 is within the bounds (the default's 3840 elements are not)
    fine, changes = refinement(sc)
    assert fine.line["n_elements"] == 2 * sc.line["n_elements"] and fine.line["dt"] == sc.line["dt"] / 2
    assert fine.rod["n_elements"] == 2 * sc.rod["n_elements"] and fine.rod["dt"] == sc.rod["dt"] / 2
    assert set(changes) == {"line.n_elements", "line.dt", "rod.n_elements", "rod.dt"}
    _, rigid = refinement(load_scenario("rigid"))
    assert set(rigid) == {"line.n_elements", "line.dt"}  # a rigid rod has no mesh
    quarter, changes = refinement(sc, 2)
    assert quarter.line["n_elements"] == 4 * sc.line["n_elements"] and quarter.rod["dt"] == sc.rod["dt"] / 4
    for only, keys in [("rod", {"rod.n_elements"}), ("line", {"line.n_elements"}), ("steps", {"line.dt", "rod.dt"})]:
        alone, changes = refinement(sc, 1, only)
        assert set(changes) == keys
        for key in {"line.n_elements", "line.dt", "rod.n_elements", "rod.dt"} - keys:   # the rest as given
            table, name = key.split(".")
            assert getattr(alone, table)[name] == getattr(sc, table)[name]
    assert refinement(load_scenario("rigid"), 1, "rod")[1] == {}


def test_metric_change_rules():
    m = lambda a, b, unit="m/s": MetricChange("x", unit, "x", a, b, True)
    assert m(100.0, 101.9).within(0.02) and not m(100.0, 102.1).within(0.02)
    assert m(0.0, 0.04).within(0.02)                # below the absolute floor (0.05 m/s)
    assert m(math.nan, math.nan).within(0.02)       # undefined in both
    assert not m(1.0, math.nan).within(0.02)        # defined in one only
    assert m(100.0, 102.0).rel_change == pytest.approx(2.0 / 102.0)


def test_three_levels_judge_each_refinement_and_the_richardson_error():
    m = lambda a, b, c: MetricChange("x", "m/s", "x", a, b, True, c)
    assert m(100.0, 101.2, 101.5).within(0.02)      # p = 2, error of the base 1.6 %
    assert not m(100.0, 101.8, 102.25).within(0.02)  # moves 1.8 % but the base's error is 2.4 %
    assert m(100.0, 101.8, 100.9).within(0.02)      # not monotone: no estimate, each change < 2 %
    assert not m(100.0, 101.0, 103.5).within(0.02)   # the finer change moves more than tol
    assert not m(100.0, 101.0, math.nan).within(0.02)   # undefined at h/4 only


@pytest.mark.parametrize("name, over, checked, words", [
    ("flexible", {}, True, "converged there"),
    ("flexible", {"coupling.scheme": "implicit"}, False, "not checked"),
    ("flexible-regularised", {}, True, "converged there"),
    ("flexible-regularised", {"coupling.scheme": "implicit"}, True, "coupling.scheme=implicit"),
    ("rigid", {}, True, "converged there"),
    ("flexible", {"coupling.scheme": "explicit"}, False, "not checked"),
    ("flexible", {"line.n_elements": 60}, False, "not checked"),
    ("flexible", {"rod.sections[2].od_top": 1.9e-3}, True, "converged there"),  # a design change: same resolution
    ("flexible-paper", {}, False, "NOT converged"),
    ("rigid-paper", {}, False, "NOT converged"),
])
def test_the_summary_says_whether_the_metrics_are_converged(name, over, checked, words):
    ok, note = resolution_note(load_scenario(name).with_overrides(over))
    assert ok is checked and words in note, note


def test_the_printed_check_command_is_derived_from_the_scenario_s_levels():
    """`--levels 2` where `castsim converge` takes two levels by itself (h/4 past a bound),
    from the scenario's own resolution, not from a table of names."""
    reg = load_scenario("flexible-regularised")
    assert check_args(reg, "one-way") == "" and check_args(reg, "implicit") == " --set coupling.scheme=implicit"
    fine = reg.with_overrides({"line.n_elements": 600})   # 4 x 600 > the 2000-element bound
    assert check_args(fine, "one-way") == " --levels 2"
    for name, scheme in CHECKED:
        sc = load_scenario(name)
        ok, note = resolution_note(sc.with_overrides({"coupling.scheme": scheme}))
        two = default_levels(sc.with_overrides({"coupling.scheme": scheme}))[0] == 2
        assert ok and (f"`castsim converge {name} --levels 2" in note) == two, (name, scheme, note)
