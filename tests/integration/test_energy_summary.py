"""Issue 12 items 6-8 end to end: `castsim run` prints the rod's energy books with the
interface audit and a ``warnings`` list, over Zenoh (real processes) and in-process."""
from __future__ import annotations

import json


def _doc(out: str) -> dict:
    lines = [ln for ln in out.splitlines() if ln.strip()]
    assert len(lines) == 1, out
    return json.loads(lines[0])


def test_zenoh_run_reports_the_rod_books_for_absolute_braking(castsim, tmp_path):
    """0.2 s takes the cast past t2 = 0.149 s, where the braking (absolute here) starts."""
    rc, out, err = castsim.run("run", "flexible-paper", "--duration", "0.2", "--set",
                               "rod.braking_reference=absolute", "--set", "rod.n_elements=8", "--json", timeout=180)
    assert rc == 0, err
    doc = _doc(out)
    e = doc["rod_energy"]
    assert e["drive_work"] > 0 and e["damping_work"] > 0 and e["frame_work"] == 0.0  # absolute: no frame
    assert abs(e["residual_rel"]) < 1e-3
    assert isinstance(doc["warnings"], list)
    # the line's compressed fraction crossed the wire (Robson's chain compresses as the rod loads)
    assert doc["compressed_fraction_max"] > 0.5 and doc["compressed_time"] > 0.010
    assert not [w for w in doc["warnings"] if "rod energy" in w]
    # relative damping (the default) has a rotating reference that does work after t2
    rc, out, err = castsim.run("run", "flexible-paper", "--duration", "0.2", "--set", "rod.n_elements=8",
                               "--in-process", "--json", "-f", timeout=180)
    assert rc == 0, err
    rel = _doc(out)["rod_energy"]
    assert rel["frame_work"] != 0.0 and rel["damping_work"] < e["damping_work"]


def test_human_summary_prints_books_and_warnings(castsim, tmp_path):
    rc, out, err = castsim.run("run", "flexible-paper", "--set", "rod.model=rigid", "--in-process",
                               "--out", "w.mcap", timeout=180)  # Robson's chain behind a rigid rod
    assert rc == 0, err
    assert "rod energy        n/a (massless, prescribed motion)" in out, out
    assert "warning           the line is in compression over more than 10 % of its hinges" in out, out
    rc, out, err = castsim.run("run", "flexible-paper", "--duration", "0.05", "--set", "rod.n_elements=8",
                               "--in-process", "--out", "f.mcap", timeout=180)
    assert rc == 0, err
    line = next(ln for ln in out.splitlines() if ln.startswith("  rod energy"))
    assert "drive work" in line and "residual" in line and "worst window" in line, line


def test_a_short_two_way_cast_is_not_warned_about_and_a_real_imbalance_is(castsim):
    """0.05 s of two-way flexible-regularised: the line barely loaded, its books and the
    interface audit are off by more than their relative tolerances but by less than the
    absolute floor (the steppers' discretisation on a net 1e-5 J): no energy warning. The
    interface audit of 10 ms windows (the line's force sampled at window ends only) is off
    by about 1 J in 0.2 s of a rigid-rod cast: it warns."""
    from castsim.services.analysis.summary import BOOKS_TOL, ENERGY_FLOOR, INTERFACE_TOL

    rc, out, err = castsim.run("run", "flexible-regularised", "--coupling", "implicit", "--duration", "0.05",
                               "--in-process", "--json", "--quiet", "-o", "short.mcap", timeout=180)
    assert rc == 0, err
    doc = _doc(out)
    assert abs(doc["energy_balance_rel"]) > INTERFACE_TOL and abs(doc["line_balance_rel"]) > BOOKS_TOL, doc
    assert abs(doc["energy_balance"]) < ENERGY_FLOOR and abs(doc["line_balance"]) < ENERGY_FLOOR, doc
    assert not [w for w in doc["warnings"] if "off by" in w], doc["warnings"]
    rc, out, err = castsim.run("run", "flexible-paper", "--set", "rod.model=rigid", "--set", "coupling.window=0.01",
                               "--duration", "0.2", "--in-process", "-o", "coarse.mcap", timeout=180)
    assert rc == 0, err
    warned = [ln for ln in out.splitlines() if ln.startswith("  warning           interface audit off by")]
    assert len(warned) == 1, out
