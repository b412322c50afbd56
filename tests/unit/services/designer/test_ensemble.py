"""The ensemble's numerics (services/designer/ensemble.py; issue 21, item 3): the sample, its
application to a scenario, the bands and the verdict, against hand-computed cases."""
from __future__ import annotations

import math

import numpy as np
import pytest

from castsim.services.designer import ensemble as ens
from castsim.services.designer.uncertainty import RANGES
from castsim.services.scenario import load_scenario


def test_band_is_the_median_and_the_5th_and_95th_percentiles_by_hand():
    # [1..5]: the 5th percentile sits at 0.05·4 = 0.2 of the first gap: 1.2; the 95th at 4.8
    assert ens.band([5, 1, 3, 2, 4]) == pytest.approx({"median": 3.0, "lo": 1.2, "hi": 4.8})
    assert ens.band([2.0, math.nan, 4.0]) == pytest.approx({"median": 3.0, "lo": 2.1, "hi": 3.9})
    assert all(math.isnan(v) for v in ens.band([math.nan]).values())


def test_verdict_needs_the_sign_in_95_percent_of_the_sets():
    d = np.ones(20)
    assert ens.verdict(d) == "higher" and ens.verdict(-d) == "lower"
    d[0] = -1.0   # 19 of 20 = 95 %: still higher
    assert ens.verdict(d) == "higher"
    d[1] = -1.0   # 18 of 20 = 90 %
    assert ens.verdict(d) == "not distinguishable"
    assert ens.verdict([1.0, 2.0, math.nan]) == "not distinguishable"   # a NaN counts for neither
    assert ens.verdict([math.nan, math.nan]) == "undefined"


def test_a_difference_inside_the_numerical_error_is_not_distinguishable():
    d = [0.5, 0.6, 0.7]
    assert ens.verdict(d, 0.0) == "higher"
    assert ens.verdict(d, 0.55) == "not distinguishable"   # 0.5 is within ±0.55
    assert ens.verdict([-x for x in d], 0.4) == "lower"
    assert ens.verdict(d, math.inf) == "not distinguishable"


def test_summarise_pairs_by_input_set_and_adds_both_designs_errors():
    values = {"A": {"m": [1.0, 2.0, 3.0]}, "B": {"m": [1.5, 2.5, 3.4]}}   # B - A = 0.5, 0.5, 0.4
    out = ens.summarise(["A", "B"], values, {"A": {"m": 0.1}, "B": {"m": 0.2}})
    assert out["metrics"]["m"]["A"]["median"] == 2.0
    d = out["differences"]["m"]["B"]
    assert d["median"] == pytest.approx(0.5) and d["lo"] == pytest.approx(0.41) and d["error"] == pytest.approx(0.3)
    assert d["verdict"] == "higher"
    d = ens.summarise(["A", "B"], values, {"A": {"m": 0.2}, "B": {"m": 0.2}})["differences"]["m"]["B"]
    assert d["verdict"] == "not distinguishable"   # 0.4 < 0.2 + 0.2 is not beyond it
    assert ens.summarise(["A", "B"], values)["differences"]["m"]["B"]["error"] is None


@pytest.mark.parametrize("sampler", ["lhs", "sobol"])
def test_same_seed_same_sets_in_the_ranges(sampler):
    names = ens.sampleable()
    a = ens.draw(names, 8, seed=3, sampler=sampler)
    assert a.shape == (8, len(names))
    assert np.array_equal(a, ens.draw(names, 8, seed=3, sampler=sampler))
    assert not np.array_equal(a, ens.draw(names, 8, seed=4, sampler=sampler))
    for j, n in enumerate(names):
        assert np.all((a[:, j] >= RANGES[n].lo) & (a[:, j] <= RANGES[n].hi)), n


def test_latin_hypercube_fills_each_stratum_once_in_the_value_or_its_log():
    names = ["line.rho_air", "line.fly_drag_area"]   # linear, log
    assert [RANGES[n].scale for n in names] == ["linear", "log"]
    n = 10
    a = ens.draw(names, n, seed=0)
    for j, name in enumerate(names):
        r = RANGES[name]
        u = (np.log(a[:, j] / r.lo) / math.log(r.hi / r.lo)) if r.scale == "log" else (a[:, j] - r.lo) / (r.hi - r.lo)
        assert sorted(np.floor(u * n).astype(int)) == list(range(n)), name


def test_default_inputs_leave_out_the_regularisers_and_the_fixed():
    d = ens.default_inputs()
    assert "line.EI" not in d and "line.eta" not in d and "line.drag_scale" not in d
    assert {"line.Cs", "line.rho_air", "line.fly_mass", "line.fly_drag_area", "rod.braking"} <= set(d)
    # physical, but its soft end (0.25 ms) is not converged at the default's 960 elements: held
    assert "line.leader_eta" not in d and "line.leader_eta" in ens.sampleable()


def test_the_leaders_eta_is_drawn_where_the_scenario_sets_it_and_held_at_line_eta_where_not():
    """A scenario without line.leader_eta damps its leader at line.eta; an ensemble keeps it
    so (held, as any key the scenario leaves out) instead of moving a regularised leader to
    nylon's unconverged values; with the key, the draw sets it."""
    names = ["line.leader_eta", "line.Cs"]
    u = ens.draw(names, 4, seed=3)
    assert np.all((u[:, 0] >= 2.5e-4) & (u[:, 0] <= 3.34e-3))
    sc = load_scenario("flexible-regularised")
    assert "leader_eta" not in sc.line
    ov, held = ens.overrides(sc, names, u[0])
    assert held == ["line.leader_eta"] and ov == {"line.Cs": u[0, 1]}
    ov, held = ens.overrides(sc.with_overrides({"line.leader_eta": 1e-3}), names, u[0])
    assert held == [] and ov == {"line.leader_eta": u[0, 0], "line.Cs": u[0, 1]}


def test_overrides_put_a_set_on_a_scenario_braking_as_zeta_times_critical():
    names = ["line.Cs", "rod.braking"]
    fe = load_scenario("flexible")
    eta_c = ens.critical_eta(fe.rod)
    assert 10.0 < eta_c < 500.0   # 2ω₁ of a 2.7 m rod's first mode (a few Hz)
    ov, held = ens.overrides(fe, names, [0.01, 0.5], eta_c)
    assert ov == {"line.Cs": 0.01, "rod.braking": pytest.approx(0.5 * eta_c)} and held == []
    fe.with_overrides(ov)   # a valid scenario
    ov, held = ens.overrides(load_scenario("rigid"), names, [0.01, 0.5])
    assert ov == {"line.Cs": 0.01} and held == ["rod.braking"]
    ov, held = ens.overrides(fe.with_overrides({"rod.braking": "none"}), names, [0.01, 0.5], eta_c)
    assert held == ["rod.braking"]


def test_numerical_errors_from_converge_json_floor_and_bad_fields():
    doc = {"metrics": [{"name": "loop_height", "unit": "m", "base": 1.0, "refined": 1.02},
                       {"name": "turnover_time", "unit": "s", "base": 0.6, "refined": 0.6001},
                       {"name": "fly_speed_10ms", "unit": "m/s", "base": None, "refined": 3.0},
                       {"name": "counter_flex", "unit": "deg", "base": 1, "refined": 1.1, "asymptotic": True,
                        "error_base": -0.3},
                       {"name": "tip_speed_peak", "unit": "m/s", "base": 40, "refined": 41, "asymptotic": False,
                        "error_base": 9.0}]}
    e = ens.numerical_errors(doc)
    # |refined - base|, the floor (1 ms), Richardson's where asymptotic, else the change again
    assert e == pytest.approx({"loop_height": 0.02, "turnover_time": 1e-3, "counter_flex": 0.3, "tip_speed_peak": 1.0})
    for bad, field in (({"metrics": {}}, "metrics"), ({"metrics": [{"name": 3}]}, "metrics[0].name"),
                       ({"metrics": [{"name": "x", "base": "1", "refined": 2}]}, "metrics[0]"),
                       ({"metrics": [{"name": "x", "asymptotic": True, "error_base": "1"}]}, "metrics[0].error_base")):
        with pytest.raises(ValueError, match=field.replace("[", r"\[").replace("]", r"\]")):
            ens.numerical_errors(bad)


def test_the_report_reads_the_commands_json_back(tmp_path):
    """format_ensemble / plot_bands of a JSON round trip (NaN as null): a metric no design has is left out."""
    import json

    from castsim.services.analysis.summary import json_safe
    from castsim.services.designer.ensemble_report import format_ensemble, plot_bands

    values = {"A": {"loop_height": [1.0, 1.1, 1.2], "turnover_time": [math.nan] * 3},
              "B": {"loop_height": [1.5, 1.6, 1.8], "turnover_time": [math.nan] * 3}}
    doc = {"labels": ["A", "B"], "numerical": {"how": "none"}, "failed": [],
           "sampling": {"n": 3, "seed": 0, "sampler": "lhs", "inputs": ["line.Cs"], "held": {"A": [], "B": []}},
           **ens.summarise(["A", "B"], values)}
    doc = json.loads(json.dumps(json_safe(doc)))
    text = format_ensemble(doc)
    # B - A = 0.5, 0.5, 0.6: median 0.5, 5th percentile 0.5, 95th 0.5 + 0.9·0.1
    assert "| loop height (1 m behind the front) (m) | 0.5 [0.5, 0.59]" in text and "higher" in text
    assert "turn-over" not in text
    assert plot_bands(doc, tmp_path / "b.png").stat().st_size > 5000


def test_the_report_shows_a_time_difference_in_ms(tmp_path):
    """A paired difference of the turn-over time (s) is shown in ms, its numerical error too;
    a length's stays in m. The JSON keeps SI (s)."""
    from castsim.services.designer.ensemble_report import format_ensemble, plot_bands

    values = {"A": {"turnover_time": [0.50, 0.51, 0.52], "loop_height": [1.0, 1.1, 1.2]},
              "B": {"turnover_time": [0.52, 0.53, 0.545], "loop_height": [1.5, 1.6, 1.8]}}
    doc = {"labels": ["A", "B"], "numerical": {"how": "a file"}, "failed": [],
           "sampling": {"n": 3, "seed": 0, "sampler": "lhs", "inputs": ["line.Cs"], "held": {"A": [], "B": []}},
           **ens.summarise(["A", "B"], values, errors={"A": {"turnover_time": 0.001}, "B": {"turnover_time": 0.002}})}
    assert doc["differences"]["turnover_time"]["B"]["median"] == pytest.approx(0.02)  # s in the JSON
    text = format_ensemble(doc)
    row = next(ln for ln in text.splitlines() if ln.startswith("| turn-over time (ms)"))
    # B - A = 20, 20, 25 ms: median 20, 95th percentile 20 + 0.9 * 5
    assert "| 20 [20, 24.5]" in row and "±3 " in row, row
    assert "| turn-over time (s)" in text  # the bands themselves stay in s
    assert "| loop height (1 m behind the front) (m) | 0.5 [0.5, 0.59]" in text
    assert plot_bands(doc, tmp_path / "b.png").stat().st_size > 5000
