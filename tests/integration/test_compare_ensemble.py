"""``castsim compare --ensemble`` (issue 21, item 3), as real ensembles: three designs — the
flexible default, the rigid rod, and the default with its tip's top diameter 0.1 % larger —
cast under the same 2 input sets (each cast a ``castsim run`` child) plus each design's set 0
refined for the numerical error: 9 casts, the fewest that show both verdicts (a cast here costs
mostly its process start, so fewer casts is what makes it cheaper).

The verdicts are on a cheap configuration, not the shipped one: 0.5 s, 40 line and 10 rod
elements (`COARSE`); its numerical error is what `--numerical refine` measures there. On it,
the rigid rod's loop is higher than the flexible rod's in every set, beyond that error, and the
0.1 % tip change moves every metric by less than the error: not distinguishable, although its
sign alone is the same in every set (the verdict is the numerical error's doing).
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from castsim.services.designer.ensemble import verdict

def _arr(values) -> np.ndarray:
    return np.array([math.nan if v is None else v for v in values], dtype=float)


# every design ships the default's physical line: only the rod differs
COARSE = ("--duration", "0.5", "--set", "line.n_elements=40", "--set", "rod.n_elements=10")
N = 2   # input sets: "higher" needs the difference beyond the error in both


@pytest.fixture(scope="module")
def ensemble(tmp_path_factory):
    import subprocess
    import sys

    from castsim.services.scenario import load_scenario

    d = tmp_path_factory.mktemp("ensemble")
    src = load_scenario("flexible").source
    assert src.count("od_top = 1.68e-3") == 1
    (d / "tip.toml").write_text(src.replace("od_top = 1.68e-3", "od_top = 1.68168e-3"))  # +0.1 %
    p = subprocess.run([sys.executable, "-m", "castsim", "compare", "--ensemble", str(N), "flexible", "rigid",
                        "tip.toml", *COARSE, "--seed", "7", "--parallel", "2", "--out-dir", "recs", "--json",
                        "--plot", "bands.png"], cwd=d, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    doc = json.loads(p.stdout)
    assert doc["ok"] and doc["labels"] == ["flexible", "rigid", "tip"]
    return d, doc, p.stderr


def test_rigid_against_flexible_rod_gives_a_distinguishable_loop_height(ensemble):
    _, doc, _ = ensemble
    diff = doc["differences"]["loop_height"]["rigid"]
    flex, rigid = (_arr(doc["values"]["loop_height"][k]) for k in ("flexible", "rigid"))
    assert np.all(np.isfinite(flex)) and np.all(np.isfinite(rigid))
    err = diff["error"]
    assert err is not None and err > 0.0
    assert np.all(rigid - flex > err), (rigid, flex, err)   # every set, beyond the numerical error
    assert diff["verdict"] == "higher"
    b = doc["metrics"]["loop_height"]["rigid"]
    assert b["lo"] <= b["median"] <= b["hi"] and b["median"] == pytest.approx(float(np.median(rigid)))


def test_a_tenth_of_a_percent_on_the_tip_diameter_is_not_distinguishable(ensemble):
    _, doc, _ = ensemble
    decided_by_the_sign = []
    for name, by in doc["differences"].items():
        d = by["tip"]
        assert d["verdict"] in ("not distinguishable", "undefined"), (name, d)
        x = _arr(doc["values"][name]["tip"]) - _arr(doc["values"][name]["flexible"])
        if verdict(x, 0.0) in ("higher", "lower"):
            decided_by_the_sign.append(name)
    # the paired difference keeps its sign in every set for most metrics: without the numerical
    # error they would be called distinguishable
    assert len(decided_by_the_sign) >= 3, decided_by_the_sign


def test_the_sample_and_seed_are_recorded_and_every_design_ran_the_same_sets(ensemble):
    from castsim.recorder.bounds import load_toml
    from castsim.recorder.reader import Recording

    d, doc, err = ensemble
    s = doc["sampling"]
    assert s["seed"] == 7 and s["sampler"] == "lhs" and s["n"] == N and len(s["sets"]) == N
    assert "line.EI" not in s["inputs"] and "rod.braking" in s["inputs"]
    assert s["held"]["rigid"] == ["rod.braking"]
    j = s["inputs"].index("line.Cs")
    for i, row in enumerate(s["sets"]):
        for lab in doc["labels"]:   # the recorded scenario holds the set's value: paired
            toml = load_toml(Recording.open(d / "recs" / f"{lab}-{i}.mcap").scenario_toml)
            assert toml["line"]["Cs"] == pytest.approx(row[j], rel=1e-12), (lab, i)
    # braking sampled as ζ, set as ζ·η_critical: the rod service's own "critical" η of this rod
    from castsim.services.designer.ensemble import critical_eta
    from castsim.services.scenario import load_scenario
    eta_c = critical_eta(load_scenario("flexible").with_overrides({"rod.n_elements": 10}).rod)
    b = s["inputs"].index("rod.braking")
    for i, row in enumerate(s["sets"]):
        ack = json.loads(Recording.open(d / "recs" / f"flexible-{i}.mcap").provenance["rod_ack"])
        assert ack["braking_eta"] == pytest.approx(row[b] * eta_c, rel=1e-12)
    assert (d / "recs" / "flexible-0-refined.mcap").exists() and (d / "bands.png").stat().st_size > 10_000
    assert f"[{3 * N + 3}/{3 * N + 3}]" in err   # progress on stderr
    assert all(not math.isnan(v) for v in doc["numerical"]["errors"]["flexible"].values())


@pytest.mark.parametrize("args, words", [
    (("--inputs", "line.nope"), "--inputs: 'line.nope' is not a sampled input"),
    (("-o", "x.png"), "with --ensemble give --plot FILE"),
    (("--numerical", "missing.json"), "--numerical missing.json"),
    (("--set", "line.length=-1"), "line.length"),
])
def test_bad_arguments_exit_2_with_one_line(castsim, args, words):
    rc, out, err = castsim.run("compare", "--ensemble", "2", "flexible", "rigid", *args, timeout=60)
    assert rc == 2, (out, err)
    assert words in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_critical_eta_is_the_rod_services_critical_braking(castsim):
    """The η of ``braking = "critical"`` the FE rod reports when it is configured (a 1 ms cast)."""
    from castsim.recorder.reader import Recording
    from castsim.services.designer.ensemble import critical_eta
    from castsim.services.scenario import load_scenario

    rc, out, err = castsim.run("run", "flexible", "--in-process", "--duration", "0.001", "--quiet", "-o", "c.mcap",
                               timeout=120)
    assert rc == 0, err
    ack = json.loads(Recording.open(castsim.cwd / "c.mcap").provenance["rod_ack"])
    assert ack["braking_eta"] == pytest.approx(critical_eta(load_scenario("flexible").rod), rel=1e-12)


def test_ensemble_options_without_ensemble_exit_2(castsim):
    for name in ("a.mcap", "b.mcap"):   # they exist: a missing recording is refused first
        (castsim.cwd / name).write_bytes(b"")
    rc, out, err = castsim.run("compare", "a.mcap", "b.mcap", "--seed", "3", timeout=60)
    assert rc == 2 and "--seed need --ensemble N" in err and len(err.strip().splitlines()) == 1


def test_dask_engine_gives_the_local_engines_values(castsim):
    """--engine dask (a TLS LocalCluster, castsim sweep's engine) runs the same casts: equal metrics."""
    pytest.importorskip("distributed", reason="--engine dask needs the cluster extra")
    from castsim.services.scenario import load_scenario

    src = load_scenario("rigid").source
    assert src.count("\nlength = 10.0 ") == 1
    (castsim.cwd / "rigid9.toml").write_text(src.replace("\nlength = 10.0 ", "\nlength = 9.0 "))
    # both at once: the Dask half is mostly the cluster's start-up, which the local casts overlap
    procs = [castsim.start("compare", "--ensemble", "2", "rigid", "rigid9.toml", "--duration", "0.05",
                           "--numerical", "none", "--engine", engine, "--parallel", "2", "--json")
             for engine in ("dask", "local")]
    docs = []
    for p in procs[::-1]:
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, err[-2000:]
        docs.append(json.loads(out))
    assert docs[0]["sampling"]["sets"] == docs[1]["sampling"]["sets"]
    assert docs[0]["values"] == docs[1]["values"]
    assert docs[0]["values"]["line_work_tip"]["rigid"] != docs[0]["values"]["line_work_tip"]["rigid9"]


def _running(tag: str) -> list[int]:
    """Pids whose command line holds ``tag``."""
    import os
    pids = []
    for p in os.listdir("/proc"):
        if p.isdigit():
            try:
                with open(f"/proc/{p}/cmdline", "rb") as fh:
                    if tag.encode() in fh.read():
                        pids.append(int(p))
            except OSError:
                continue
    return pids


def test_sigterm_stops_every_running_cast_and_exits_130(castsim):
    import signal
    import time

    p = castsim.start("compare", "--ensemble", "2", "rigid", "flexible", "--duration", "1.0", "--numerical", "none",
                      "--parallel", "2", "--out-dir", "recs")
    tag = f"ensemble-{p.pid}-"
    deadline = time.monotonic() + 120
    while not _running(tag) and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _running(tag), "no cast started"
    p.send_signal(signal.SIGTERM)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert err.strip().splitlines()[-1] == "castsim compare: error: interrupted (the running casts were stopped)"
    left = {pid: open(f"/proc/{pid}/status").read().split("\n")[:8] for pid in _running(tag)}
    assert not left, (left, err)   # each cast's process group was stopped


def test_failed_casts_are_named_and_exit_1(castsim):
    rc, out, err = castsim.run("compare", "--ensemble", "2", "rigid", "rigid", "--labels", "a,b", "--duration", "0.05",
                               "--numerical", "none", "--timeout", "0.01", "--json", timeout=120)
    assert rc == 1 and "Traceback" not in err
    doc = json.loads(out)
    assert doc["ok"] is False and sorted(doc["failed"]) == ["a set 0", "a set 1", "b set 0", "b set 1"]
    assert doc["differences"]["line_work_tip"]["b"]["verdict"] == "undefined"
