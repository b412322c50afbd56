"""`castsim converge` and the converged-default claim (issue 12, items 4 and 6; issue 21, item 5),
at reduced duration: each shipped converged scenario and its refinement (elements × 2, steps ÷ 2,
`--levels 2`) are cast and recorded; the line-shape distance at 0.3 s, recomputed here from the two
recordings with an independent resampling, is < 5 cm and every converged metric moves by < 2 %.
Robson's chain at 30 elements (flexible-paper's line) is shown not converged, and its failing
h/4 cast is named. Three levels on a cheap rigid-rod cast give the observed order and the
Richardson error of the values, and the one-at-a-time refinements."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from castsim.recorder.reader import Recording
from castsim.services.analysis.metrics import METRICS, recording_metrics


def _resample(nodes: np.ndarray, m: int = 1000) -> np.ndarray:
    """Points at equal arc length (written apart from services.metrics.arc_points)."""
    d = np.sqrt((np.diff(nodes, axis=0) ** 2).sum(axis=1))
    s = np.r_[0.0, np.cumsum(d)] / d.sum()
    u = np.linspace(0.0, 1.0, m)
    return np.column_stack([np.interp(u, s, nodes[:, 0]), np.interp(u, s, nodes[:, 1])])


def _shape_at(rec: Recording, t: float) -> np.ndarray:
    ts, pos = rec.shapes("line")
    i = int(np.argmin(abs(ts - t)))
    assert abs(ts[i] - t) < 1e-9, (ts[i], t)
    return pos[i]


@pytest.mark.parametrize("name", ["flexible", "flexible-regularised", "rigid"])
def test_shipped_default_is_converged_at_reduced_duration(castsim, tmp_path, name):
    rc, out, err = castsim.run("converge", name, "--duration", "0.3", "--at", "0.3", "--out-dir", "cv", "--json",
                               "--quiet", "--levels", "2", timeout=600)
    doc = json.loads(out.splitlines()[-1])
    assert doc["ok"], (doc, err[-2000:])
    base, fine = Recording.open(tmp_path / "cv" / "base.mcap"), Recording.open(tmp_path / "cv" / "refined.mcap")
    # the refinement is what it says: twice the line elements (the leader's rounded to whole ones)
    nb, nf = base.shapes("line")[1].shape[1] - 1, fine.shapes("line")[1].shape[1] - 1
    assert abs(nf - 2 * nb) <= 1, (nb, nf)
    d = float(np.max(np.linalg.norm(_resample(_shape_at(base, 0.3)) - _resample(_shape_at(fine, 0.3)), axis=1)))
    assert d == pytest.approx(doc["shape_distance"]["0.3"], abs=2e-3)
    assert d < 0.05, f"{name}: the line shape at 0.3 s moves by {d:.3f} m under refinement"
    ma, mb = recording_metrics(base), recording_metrics(fine)
    by_name = {m["name"]: m for m in doc["metrics"]}
    for m in METRICS:
        a, b = ma[m.name], mb[m.name]
        got = by_name[m.name]
        assert (got["base"] is None and math.isnan(a)) or got["base"] == pytest.approx(a, rel=1e-12)
        if m.converged and math.isfinite(a):
            assert got["within"], (name, got)
    assert doc["converged"] and rc == 0, doc


def test_cast1_passes_converge_at_its_shipped_resolution_and_duration(castsim, tmp_path):
    """The filmed Cast #1 at the line's physical damping, two-way, whole (0.65 s: the film's
    −0.45 to +0.20 s): h → h/2 (`castsim converge cast1 --levels 2`, ≈ 45 s at a load of 6;
    three levels, ≈ 1 min, are in docs/README-convergence.md)."""
    rc, out, err = castsim.run("converge", "cast1", "--out-dir", "cv1", "--json", "--quiet", "--levels", "2",
                               timeout=900)
    doc = json.loads(out.splitlines()[-1])
    assert doc["ok"], (doc, err[-2000:])
    base, fine = Recording.open(tmp_path / "cv1" / "base.mcap"), Recording.open(tmp_path / "cv1" / "refined.mcap")
    assert base.scenario_name == "cast1" and base.tip()["t"][-1] == pytest.approx(0.65, abs=2e-3)
    for t in (0.3, 0.5):  # recomputed from the recordings
        d = float(np.max(np.linalg.norm(_resample(_shape_at(base, t)) - _resample(_shape_at(fine, t)), axis=1)))
        assert d == pytest.approx(doc["shape_distance"][f"{t:g}"], abs=2e-3) and d < 0.05, (t, d)
    ma, mb = recording_metrics(base), recording_metrics(fine)
    judged = 0
    for m in METRICS:
        a, b = ma[m.name], mb[m.name]
        if m.converged and math.isfinite(a) and abs(a) > 1e-9:
            judged += 1
            assert abs(b - a) <= 0.02 * abs(a), (m.name, a, b)
    assert judged >= 5 and doc["converged"] and rc == 0, doc


def test_robson_chain_is_reported_not_converged(castsim):
    rc, out, err = castsim.run("converge", "rigid-paper", "--duration", "0.3", "--at", "0.3", "--json",
                               "--quiet", "--levels", "2", timeout=300)
    doc = json.loads(out.splitlines()[-1])
    assert rc == 1 and doc["ok"] and doc["verdict"] == "not converged", (doc, err[-2000:])
    assert doc["shape_distance"]["0.3"] > 0.05
    rc, out, err = castsim.run("run", "rigid-paper", "--duration", "0.05", "--in-process", "--json",
                               "--quiet", "-o", "robson.mcap")
    doc = json.loads(out.splitlines()[-1])
    assert rc == 0 and doc["convergence"]["checked"] is False and "NOT converged" in doc["convergence"]["note"]


def test_converge_text_and_errors(castsim):
    rc, out, err = castsim.run("converge", "rigid", "--duration", "0.02", "--at", "0.02", "--quiet",
                               "--set", "line.n_elements=30", "--one-at-a-time")
    assert rc in (0, 1), err
    for words in ("base vs refined vs h/4", "line.n_elements 30 -> 60 -> 120", "turn-over time", "order", "error",
                  "line-shape distance at t = 0.02 s", "refined vs h/4", "one at a time", "moves most",
                  "verdict:"):
        assert words in out, out
    rc, out, err = castsim.run("converge", "rigid", "--set", "line.n_elements=0")
    assert rc == 2 and "line.n_elements" in err
    rc, out, err = castsim.run("converge", "rigid", "--levels", "4")
    assert rc == 2 and "--levels" in err


def test_three_levels_give_the_observed_order_and_richardson_error(castsim, tmp_path):
    """A real three-level converge (rigid rod, 10 line elements, 0.15 s) with one-at-a-time:
    the recordings are at 10/20/40 line elements with 1 ms line snapshots; each metric carries its
    three values, and its order and Richardson error are those of the values (recomputed
    here) or, outside the asymptotic range, absent with a reason."""
    rc, out, err = castsim.run("converge", "rigid", "--duration", "0.15", "--at", "0.1", "--set", "line.n_elements=10",
                               "--one-at-a-time", "--out-dir", "cv", "--json", "--quiet", timeout=300)
    doc = json.loads(out.splitlines()[-1])
    assert doc["ok"] and doc["levels"] == 3 and rc == (0 if doc["converged"] else 1), (doc, err[-2000:])
    assert doc["refinement"]["line.n_elements"]["levels"] == [10, 20, 40]
    assert doc["refinement"]["line.dt"]["levels"] == pytest.approx([1 / 3000, 1 / 6000, 1 / 12000], rel=1e-12)
    counts = []
    for name in ("base", "refined", "refined2"):
        ts, pos = Recording.open(tmp_path / "cv" / f"{name}.mcap").shapes("line")
        assert np.allclose(np.diff(ts), 1e-3), name   # turn-over and loop metrics from 1 ms snapshots
        counts.append(pos.shape[1] - 1)
    assert abs(counts[1] - 2 * counts[0]) <= 1 and abs(counts[2] - 2 * counts[1]) <= 1, counts   # leader's follow
    orders = 0
    for m in doc["metrics"]:
        v = m["values"]
        assert v == [m["base"], m["refined"], m["finer"]]
        if m["asymptotic"]:
            orders += 1
            d1, d2 = v[0] - v[1], v[1] - v[2]
            p = math.log2(d1 / d2)
            assert m["observed_order"] == pytest.approx(p, rel=1e-9) and 1.0 <= p <= 4.0
            assert m["extrapolated"] == pytest.approx(v[2] - d2 / (2 ** p - 1), rel=1e-12)
            assert m["error_base"] == pytest.approx(v[0] - m["extrapolated"], rel=1e-9, abs=1e-15)
        else:
            assert m["extrapolated"] is None and m["error_base"] is None and m["order_note"], m
    assert orders >= 1, doc["metrics"]   # the line's energies: monotone, p in [1, 4]
    assert doc["shape_distance_fine"]["0.1"] < doc["shape_distance"]["0.1"]   # the shape converges
    alone = doc["one_at_a_time"]
    assert set(alone) == {"line", "steps"}   # a rigid rod has no mesh and no step of its own
    assert alone["line"]["refinement"] == {"line.n_elements": {"base": 10, "refined": 20}}
    assert set(doc["dominant"]) == {m["name"] for m in doc["metrics"]}
    assert (tmp_path / "cv" / "alone-line.mcap").exists() and (tmp_path / "cv" / "alone-steps.mcap").exists()


def test_a_finer_level_that_fails_is_named(castsim):
    """Robson's chain (flexible-paper) runs at 30 and 60 elements but its RK4 step diverges
    at 120: converge fails with exit 1 and says which cast, without a traceback."""
    rc, out, err = castsim.run("converge", "flexible-paper", "--duration", "0.125", "--at", "0.1", "--json",
                               "--quiet", timeout=300)
    doc = json.loads(out.splitlines()[-1])
    assert rc == 1 and doc["ok"] is False, (doc, err[-2000:])
    assert "cast 3/3 (refined h/4: line.n_elements 120" in doc["error"] and "line" in doc["error"], doc
    assert "Traceback" not in err
