"""A rod by taper stations with per-joint ferrules and an AFTM line, cast over Zenoh by the
real processes: the per-joint overlap list and the line's profile travel in the Configure,
the plausibility warning reaches the summary, the recording keeps the file as written."""
from __future__ import annotations

import math
from pathlib import Path

import pytest

from castsim.services.designer import aftm
from castsim.services.scenario import load_scenario, loads_scenario

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "designer" / "taper-9ft-5wt.toml"


def test_station_rod_and_aftm_line_cast_over_zenoh(castsim_cast, castsim_recording):
    over = {"rod.stations[0].od": "31 mm"}   # a butt no fly rod has: a warning, not an error
    sc = load_scenario(EXAMPLE).with_overrides(over)
    assert isinstance(sc.rod["overlap"], list) and len(sc.rod["overlap"]) == len(sc.rod["sections"]) - 1
    res = castsim_cast(EXAMPLE, duration=0.01, overrides=over)
    s = res.summary
    assert s["ok"] and s["windows"] == 10
    # the scenario's warnings lead; a two-way 10 ms cast moves ~1e-10 J, so the energy audits'
    # relative tolerances may add theirs after them
    assert s["warnings"][:len(sc.warnings)] == list(sc.warnings)
    assert s["warnings"][0].startswith("rod.stations[0].od: 31 mm")
    rec = castsim_recording(res)
    again = loads_scenario(rec.scenario_toml)   # the stored TOML still has its units and stations
    assert again.rod == sc.rod and again.line["aftm"] == 5
    assert math.isfinite(s["peak_fly_speed"])
    assert aftm.head_grains(aftm.aftm_profile(5, "WF", again.line["density"])) == pytest.approx(140.0)
