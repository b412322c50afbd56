"""The unmeasured inputs' plausible ranges (services/designer/uncertainty.py; issue 21, item 2)."""
from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from castsim.services.designer.uncertainty import RANGES, value
from castsim.services.scenario import load_scenario
from castsim.services.scenario_model import KEYS

REPO = Path(__file__).resolve().parents[4]
#: issue 21 item 2's list: line and leader EI and damping, normal and tangential drag (scale),
#: air density, the fly's drag area and mass, rod damping and braking
LISTED = ("line.EI", "line.leader_EI", "line.eta", "line.leader_eta", "line.drag_scale", "line.Cs", "line.rho_air",
          "line.fly_drag_area", "line.fly_mass", "rod.damping_ratio", "rod.braking")


def test_every_listed_input_has_a_range_with_a_source_and_a_scenario_key_or_a_fixed_value():
    assert set(RANGES) == set(LISTED)
    for name, r in RANGES.items():
        assert math.isfinite(r.lo) and math.isfinite(r.hi) and r.lo < r.hi, name
        assert len(r.source) > 40 and r.scale in ("linear", "log"), name
        if r.scale == "log":
            assert r.lo > 0.0, name   # a log-uniform draw needs lo > 0
        if r.fixed is None:   # a scenario key, in the range's unit (braking: a ζ, its own quantity)
            assert name in KEYS, name
            assert r.quantity or (KEYS[name].range or "").endswith(r.unit), (name, KEYS[name].range)
        else:
            assert name not in KEYS and r.quantity, name


def test_the_shipped_values_lie_in_their_ranges_unless_flagged_regulariser():
    s = load_scenario("flexible-regularised")
    seen = 0
    for name, r in RANGES.items():
        v = value(name, s)
        if v is None:
            continue
        seen += 1
        inside = r.lo <= v <= r.hi
        assert inside != r.regulariser, (name, v, r.lo, r.hi, r.regulariser)   # the flag is true
    assert seen == len(RANGES) - ("leader_eta" not in s.line)
    assert RANGES["line.eta"].regulariser and value("line.eta", s) == 0.05


@pytest.mark.parametrize("scenario", ["flexible", "rigid"])
def test_every_value_of_the_default_lies_in_its_plausible_range(scenario):
    s = load_scenario(scenario)
    values = {name: value(name, s) for name in RANGES}
    if scenario == "rigid":   # no rod.* inputs: a rigid rod has neither damping nor braking
        values = {n: v for n, v in values.items() if not n.startswith("rod.")}
    assert None not in values.values() and values["line.eta"] == 5e-3 and values["line.EI"] == 1e-4
    assert values["line.leader_eta"] == 1e-3
    assert all(RANGES[n].lo <= v <= RANGES[n].hi for n, v in values.items()), values


def test_value_reads_braking_as_a_damping_ratio_and_skips_what_does_not_apply():
    flexible, paper, rigid = (load_scenario(n) for n in ("flexible", "flexible-paper", "rigid"))
    assert value("rod.braking", flexible) == 1.0            # "critical" is ζ = 1
    assert value("rod.braking", rigid) is None and value("rod.damping_ratio", rigid) is None
    assert value("line.EI", paper) is None                   # Robson's hinged chain: no key
    assert value("line.drag_scale", paper) == 1.0            # Robson's law as coded


def test_readme_solvers_tables_every_range_with_its_bounds():
    text = (REPO / "docs" / "README-solvers.md").read_text(encoding="utf-8")
    rows = {m[1]: m[2] for m in re.finditer(r"^\| `([\w.]+)` \|([^\n]*)$", text, re.MULTILINE)}
    for name, r in RANGES.items():
        assert name in rows, name
        assert f"{r.lo:.3g} – {r.hi:.3g}" in rows[name] and r.source in rows[name], (name, rows[name])
        assert ("regulariser" in rows[name]) == r.regulariser, name


def test_show_says_what_a_key_left_out_stands_for():
    """`castsim scenarios show`: a leader without line.leader_eta is damped at line.eta, a
    line or leader by stations has its EI there; plain "absent" where the key does nothing."""
    from castsim.services.designer.uncertainty import range_line
    reg, cast1, paper = (load_scenario(n) for n in ("flexible-regularised", "cast1", "flexible-paper"))
    assert range_line("line.leader_eta", reg).startswith("line.leader_eta = absent (the leader at line.eta, 0.05 s)")
    assert range_line("line.EI", cast1).startswith("line.EI = absent (EI by [[line.stations]])")
    assert range_line("line.leader_EI", cast1).startswith("line.leader_EI = absent (EI by [[line.leader_stations]])")
    assert range_line("line.leader_eta", paper).startswith("line.leader_eta = absent  (")
