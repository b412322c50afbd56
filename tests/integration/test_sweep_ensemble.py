"""``castsim sweep --ensemble N`` (issue 21, item 3) as a real ensemble sweep: the rigid rod's
line length swept over 10 m (the reference), 9 m (an input that matters) and 10.01 m (a 0.1 %
change), each value cast under the same 2 input sets plus its set 0 refined for the numerical
error — 9 ``castsim run`` children on a cheap configuration (0.2 s, 40 line elements with the
line's regularisers η = 50 ms and EI = 1e-3, the leader's own η kept: at 40 elements the
physical line's numerical error hides the 9 m line's change).

The paired difference of 9 m against 10 m is beyond the numerical error in every set
(distinguishable), that of 10.01 m is within it (not distinguishable).
"""
from __future__ import annotations

import json

import pytest

SWEEP = ("sweep", "rigid", "--set", "line.length=10,9,10.01", "--ensemble", "2", "--duration", "0.2",
         "--set", "line.n_elements=40", "--set", "line.eta=0.05", "--set", "line.EI=1e-3", "--seed", "3",
         "--parallel", "2")


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    import subprocess
    import sys

    d = tmp_path_factory.mktemp("sweep-ensemble")
    p = subprocess.run([sys.executable, "-m", "castsim", *SWEEP, "-o", "recs", "--plot", "line_work_tip",
                        "--json"], cwd=d, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    return d, json.loads(p.stdout)


def test_a_longer_line_is_distinguishable_and_a_tenth_of_a_percent_is_not(swept):
    _, doc = swept
    assert doc["ok"] and doc["labels"] == ["length=10", "length=9", "length=10.01"]
    for metric, way in (("line_work_tip", "lower"), ("fly_speed_10ms", "higher")):
        short, tiny = (doc["differences"][metric][lab] for lab in ("length=9", "length=10.01"))
        assert short["verdict"] == way and tiny["verdict"] == "not distinguishable", (metric, short, tiny)
        v = doc["values"][metric]
        for i in range(2):   # paired: each set's own difference, beyond / within the numerical error
            assert abs(v["length=9"][i] - v["length=10"][i]) > short["error"] > 0.0
            assert abs(v["length=10.01"][i] - v["length=10"][i]) < tiny["error"]
        b = doc["metrics"][metric]["length=9"]
        assert b["lo"] <= b["median"] <= b["hi"]


def test_every_value_ran_the_same_input_sets_and_the_plot_shows_bands(swept):
    from castsim.recorder.bounds import load_toml
    from castsim.recorder.reader import Recording

    d, doc = swept
    s = doc["sampling"]
    assert s["seed"] == 3 and s["n"] == 2 and doc["swept"] == ["line.length", "line.n_elements", "line.eta", "line.EI"]
    assert [c["overrides"]["line.length"] for c in doc["cases"]] == [10, 9, 10.01]
    j = s["inputs"].index("line.Cs")
    for i, row in enumerate(s["sets"]):
        for lab, file in (("length=10", "length_10"), ("length=9", "length_9"), ("length=10.01", "length_10.01")):
            toml = load_toml(Recording.open(d / "recs" / f"{file}-{i}.mcap").scenario_toml)
            assert toml["line"]["Cs"] == pytest.approx(row[j], rel=1e-12), (lab, i)
            assert toml["line"]["length"] == doc["cases"][doc["labels"].index(lab)]["overrides"]["line.length"]
    assert (d / "recs" / "length_9-0-refined.mcap").exists()
    assert doc["plot"] == "recs/sweep.png" and (d / "recs" / "sweep.png").stat().st_size > 10_000
    from castsim.services.cli.sweep_ensemble import _text   # the table without --json, from the same object
    table = _text(doc)
    assert table.startswith("ensemble: 3 sweep values x 2 input sets (lhs, seed 3)")
    assert "length=9 - length=10, paired" in table and "length=10.01 - length=10, paired" in table


@pytest.mark.parametrize("args, words", [
    (("--set", "line.length=9,10", "--seed", "2"), "--seed need --ensemble N"),
    (("--set", "line.length=9,10", "--ensemble", "2", "--resume"), "--resume: not with --ensemble"),
    (("--set", "line.length=9,10", "--ensemble", "2", "--zenoh"), "--zenoh: not with --ensemble"),
    (("--set", "line.length=9,10", "--ensemble", "2", "--inputs", "rod.nope"), "--inputs: 'rod.nope' is not"),
])
def test_bad_ensemble_arguments_exit_2_with_one_line(castsim, args, words):
    rc, out, err = castsim.run("sweep", "rigid", *args, "-o", "never", timeout=60)
    assert rc == 2, (out, err)
    assert words in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (castsim.cwd / "never").exists()
