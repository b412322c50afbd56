"""The default `flexible` (issue 21 item 1): the flexible cast with the line's physical
bending damping and stiffness, at the resolution `castsim converge` needs; its regularised
option `flexible-regularised` differs only in the line's η, EI and element count."""
from __future__ import annotations

import pytest

from castsim.services.designer.uncertainty import RANGES, range_line, value
from castsim.services.fly_line.adapter import FlyLineAdapter
from castsim.services.scenario import load_scenario

PHYSICAL = ("line.EI", "line.eta", "line.leader_EI", "line.leader_eta")


def test_the_default_is_the_physical_line_and_the_regularised_option_differs_only_there():
    from castsim.services.scenario import DEFAULT_SCENARIO

    assert DEFAULT_SCENARIO == "flexible" and load_scenario(None).name == "flexible"
    phys, flex = load_scenario("flexible"), load_scenario("flexible-regularised")
    assert (phys.rod, phys.drive, phys.coupling, phys.duration) == (flex.rod, flex.drive, flex.coupling,
                                                                    flex.duration)
    changed = {k for k in flex.line.keys() | phys.line.keys() if flex.line.get(k) != phys.line.get(k)}
    assert changed == {"EI", "eta", "leader_eta", "n_elements"}
    assert (phys.line["EI"], phys.line["eta"], phys.line["leader_eta"], phys.line["n_elements"]) == \
        (1e-4, 5e-3, 1e-3, 960)
    assert "leader_eta" not in flex.line   # its leader at its line's regulariser


@pytest.mark.parametrize("name", PHYSICAL)
def test_its_damping_and_stiffness_lie_inside_the_physical_ranges_not_flagged(name):
    phys, flex = load_scenario("flexible"), load_scenario("flexible-regularised")
    r = RANGES[name]
    assert r.lo <= value(name, phys) <= r.hi, (name, value(name, phys), r)
    assert "[regulariser" not in range_line(name, phys) and "[outside" not in range_line(name, phys)
    if r.regulariser:   # flexible-regularised's value is the regulariser, and is shown as one
        assert not r.lo <= value(name, flex) <= r.hi and "[regulariser, outside]" in range_line(name, flex)


def test_the_line_it_builds_carries_that_damping_and_stiffness():
    sc = load_scenario("flexible")
    a = FlyLineAdapter()
    a.configure(sc.configure("test", "line"))
    p = a.line.params
    assert p.eta == 5e-3 and p.EI.max() == pytest.approx(1e-4) and p.leader_eta == 1e-3
    assert p.uniform_eta is None and p.element_eta[-1] == 1e-3 and p.element_eta[0] == 5e-3
    assert p.n > 960 and a.line.integrator == "sdirk2"   # the leader adds its own elements


def _nodes(sc) -> int:
    a = FlyLineAdapter()
    a.configure(sc.configure("test", "line"))
    return a.line.params.n + 1


@pytest.mark.parametrize("name,levels", [("flexible", 2), ("flexible-regularised", 2), ("flexible-regularised", 3)])
def test_converge_snapshots_keep_the_finest_line_within_the_recorder_bound_and_hit_the_check_times(name, levels):
    from castsim.recorder.bounds import MAX_SHAPE_NODES
    from castsim.services.analysis.converge import CHECK_TIMES, refinement, shape_every

    sc = load_scenario(name)
    every = shape_every(sc, levels)
    nodes = _nodes(refinement(sc, levels - 1)[0])
    marks = [round(t / sc.coupling.window) for t in CHECK_TIMES]

    def fits(k: int) -> bool:   # the finest level reads back, with a snapshot at each check time
        return (sc.n_windows // k + 1) * nodes <= MAX_SHAPE_NODES and all(m % k == 0 for m in marks)

    assert fits(every) and not any(fits(k) for k in range(1, every))   # the least such spacing
    assert (every == 1) == (name == "flexible-regularised")   # the 120-element line keeps 1 ms snapshots


def test_converge_runs_two_levels_by_default_where_h4_would_pass_the_element_bound():
    from castsim.services.analysis.converge import default_levels

    levels, why = default_levels(load_scenario("flexible"))
    assert levels == 2 and "line.n_elements" in why and "3840" in why
    assert default_levels(load_scenario("flexible-regularised")) == (3, None)
