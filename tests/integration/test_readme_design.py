"""The README's "Design a rod" walk-through and "Sweeps" block run as shown, line by line,
in one fresh folder (each command through ``sh -c`` with this environment's ``castsim``
on PATH, the shipped ``examples/designer`` copied in), and leave what they promise.

The walk-through runs as shown (``--ensemble 8``: 16 casts, about a minute on a quiet 2-core
machine) in the default suite, `test_design_a_rod_walkthrough_as_shown`; ``-m walkthrough``
selects it alone.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from castsim.recorder.reader import Recording
from castsim.services.sweep.table import read_csv

REPO = Path(__file__).resolve().parents[2]
DESIGNER = REPO / "examples" / "designer"
BASE, STIFF = "taper-9ft-5wt", "taper-9ft-5wt-stiff-tip"
VERDICTS = {"higher", "lower", "not distinguishable"}
WALKTHROUGH_LIMIT = 300.0   # s: the README's "under 5 minutes of commands"

pytestmark = pytest.mark.timeout(600)


def _block(heading: str, doc: str = "README.md") -> list[str]:
    """The commands of the first ```bash block after ``heading`` (comments dropped)."""
    text = (REPO / doc).read_text()
    text = text[text.index(heading):]
    body = re.search(r"```bash\n(.*?)```", text, re.S).group(1)
    return [c.strip() for c in (line.partition("  #")[0] for line in body.splitlines()) if c.strip()]


def _run(cmds: list[str], cwd: Path) -> list[tuple[str, float, str]]:
    """Run every command; (command, wall time s, stdout) of each."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("CASTSIM_")}
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    out = []
    for cmd in cmds:
        t0 = time.monotonic()
        r = subprocess.run(["sh", "-c", cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=500)
        assert r.returncode == 0, f"{cmd!r} exited {r.returncode}:\n{r.stderr[-3000:]}"
        assert "Traceback" not in r.stderr, (cmd, r.stderr[-3000:])
        out.append((cmd, time.monotonic() - t0, r.stdout))
    return out


def _walkthrough(tmp_path: Path) -> list[str]:
    cmds = _block("## Design a rod")
    assert [c.split()[1] for c in cmds] == ["rod-info", "rod-info", "run", "compare"], cmds
    assert all(f"examples/designer/{BASE}" in c for c in cmds)
    assert "--ensemble 8 " in cmds[-1] and f"{BASE}.converge.json" in cmds[-1]
    assert "--duration" not in " ".join(cmds)   # the whole cast: the turn-over metrics need it
    shutil.copytree(DESIGNER, tmp_path / "examples" / "designer")
    return cmds


def _check_first_three(runs, tmp_path: Path) -> None:
    assert "taper-9ft-5wt — FE rod, 4 sections" in runs[0][2] and "2.20" in runs[1][2]
    rec = Recording.open(tmp_path / "taper.mcap")
    assert rec.ending == "completed"
    summary = runs[2][2]
    assert "implicit" in summary and "turn-over time" in summary and "warning" not in summary


def test_the_stiff_tip_differs_only_in_its_tip_top_diameter():
    """The variant is the base file but for the tip-top OD (and its run's name and description):
    the comparison's one change; both two-way; the converge file the walk-through reads is the
    base's, three levels."""
    a, b = (tomllib.loads((DESIGNER / f"{n}.toml").read_text()) for n in (BASE, STIFF))
    assert (a["rod"]["stations"][-1]["od"], b["rod"]["stations"][-1]["od"]) == ("1.9 mm", "2.2 mm")
    for doc in (a, b):
        del doc["rod"]["stations"][-1]["od"], doc["run"]["name"], doc["run"]["description"]
    assert a == b and a["coupling"]["scheme"] == "implicit"
    doc = json.loads((DESIGNER / f"{BASE}.converge.json").read_text())
    assert doc["ok"] and doc["scenario"] == BASE and doc["levels"] == 3


PHYSICAL = "taper-9ft-5wt-physical"


def test_the_physical_variants_are_the_pair_with_only_the_line_changed():
    """taper-9ft-5wt-physical(-stiff-tip) are the walk-through's pair with the line's physical
    damping and stiffness (η, the leader's η, the stations' EI) at more elements, and nothing
    else changed; their shipped converge file is of that resolution and says what it found."""
    docs = {n: tomllib.loads((DESIGNER / f"{n}.toml").read_text())
            for n in (BASE, STIFF, PHYSICAL, f"{PHYSICAL}-stiff-tip")}
    for reg, phys in ((BASE, PHYSICAL), (STIFF, f"{PHYSICAL}-stiff-tip")):
        a, b = docs[reg], docs[phys]
        assert (a["line"]["eta"], b["line"]["eta"], b["line"]["leader_eta"]) == (0.05, 0.005, 1e-3)
        assert b["line"]["n_elements"] > a["line"]["n_elements"]
        for doc in (a, b):
            for k in ("eta", "leader_eta", "n_elements"):
                doc["line"].pop(k, None)
            for st in doc["line"]["stations"]:
                del st["EI"]
            del doc["run"]["name"], doc["run"]["description"]
        assert a == b, (reg, phys)
    doc = json.loads((DESIGNER / f"{PHYSICAL}.converge.json").read_text())
    assert doc["ok"] and doc["scenario"] == PHYSICAL and doc["levels"] == 2
    assert doc["refinement"]["line.n_elements"]["base"] == 480
    header = (DESIGNER / f"{PHYSICAL}.toml").read_text().split("[run]")[0]
    assert ("NOT CONVERGED" in header) == (doc["verdict"] == "not converged"), doc["verdict"]


@pytest.mark.walkthrough
def test_design_a_rod_walkthrough_as_shown(tmp_path):
    """The walk-through exactly as shown, in under 5 minutes of commands; the printed table
    gives every metric a band per design and a paired difference with a band and a verdict."""
    runs = _run(_walkthrough(tmp_path), tmp_path)
    for cmd, wall, _ in runs:
        print(f"{wall:7.1f} s  {cmd}")
    total = sum(w for _, w, _ in runs)
    print(f"{total:7.1f} s  in all")
    assert total < WALKTHROUGH_LIMIT
    _check_first_three(runs, tmp_path)
    text = runs[-1][2]
    cell = r"-?[\d.e+-]+ \[-?[\d.e+-]+, -?[\d.e+-]+\]"
    bands = re.findall(rf"^\| [^|]+\| ({cell}) +\| ({cell}) +\|$", text, re.M)
    diffs = re.findall(rf"^\| [^|]+\| ({cell}) +\| ±[\d.e+-]+ +\| (higher|lower|not distinguishable) +\|$", text, re.M)
    assert len(bands) >= 10 and len(diffs) == len(bands), text
    assert (tmp_path / "stiff-tip.png").read_bytes()[:4] == b"\x89PNG"


def test_the_sweeps_block_runs_as_shown(tmp_path):
    cmds = _block("# Sweeps (`castsim sweep`)", "docs/README-sweeps.md")
    assert all(c.startswith("castsim sweep ") for c in cmds) and len(cmds) >= 3
    try:
        import distributed  # noqa: F401
    except ImportError:
        cmds = [c for c in cmds if "--engine dask" not in c]  # the extra is not installed
    _run(cmds, tmp_path)
    assert sorted(p.name for p in (tmp_path / "sweep").iterdir()) == [
        "length=10.mcap", "length=8.mcap", "sweep.csv", "sweep.png"]
    rows = read_csv(tmp_path / "sweep" / "sweep.csv")
    assert [r["line.length"] for r in rows] == ["8", "10"] and all(r["ok"] == "true" for r in rows)
    if any("--engine dask" in c for c in cmds):  # the same sweep on Dask: the same metrics
        dask_rows = read_csv(tmp_path / "on-dask" / "sweep.csv")
        assert [{k: v for k, v in r.items() if k != "recording"} for r in dask_rows] == \
            [{k: v for k, v in r.items() if k != "recording"} for r in rows]
