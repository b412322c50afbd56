"""The README's "Design a rod" walk-through and "Sweeps" block run as shown, line by line,
in one fresh folder (each command through ``sh -c`` with this environment's ``castsim``
on PATH), and leave the files they name with the content they promise.

A command marked ``# (VERB: issue N item M)`` uses a verb another branch adds (rod-info,
N-way compare): when this installation does not have it yet — the command ends in an
argparse usage error (exit 2, "invalid choice" / "unrecognized arguments") — it is
listed and the test is skipped at the end, after every other command passed, naming them.
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from castsim.recorder.reader import Recording
from castsim.services.sweep.table import read_csv

REPO = Path(__file__).resolve().parents[2]
USAGE = re.compile(r"invalid choice|unrecognized arguments|the following arguments are required")

pytestmark = pytest.mark.timeout(300)


def _block(heading: str, doc: str = "README.md") -> list[tuple[str, str | None]]:
    """(command, marker) of the first ```bash block after ``heading``; marker: the
    ``(VERB: issue …)`` note of a command that depends on another branch, else None."""
    text = (REPO / doc).read_text()
    text = text[text.index(heading):]
    body = re.search(r"```bash\n(.*?)```", text, re.S).group(1)
    out = []
    for line in body.splitlines():
        cmd, _, comment = line.partition("  #")
        if cmd.strip():
            m = re.search(r"\(([^():]+): issue \d+ item \d+\)", comment)
            out.append((cmd.strip(), m.group(0) if m else None))
    return out


def _run(cmds: list[tuple[str, str | None]], cwd: Path) -> list[str]:
    """Run every command; the marked ones whose verb is missing, as "command (marker)"."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("CASTSIM_")}
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    missing = []
    for cmd, marker in cmds:
        r = subprocess.run(["sh", "-c", cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=240)
        if marker and r.returncode == 2 and USAGE.search(r.stderr):
            why = r.stderr.strip().splitlines()[-1].split(" (choose from")[0]
            missing.append(f"{cmd!r} {marker}: {why}")
            continue
        assert r.returncode == 0, f"{cmd!r} exited {r.returncode}:\n{r.stderr[-3000:]}"
        assert "Traceback" not in r.stderr, (cmd, r.stderr[-3000:])
    return missing


def test_design_a_rod_runs_as_shown(tmp_path):
    cmds = _block("## Design a rod")
    assert cmds[0][0] == "castsim scenarios copy flexible my_rod.toml" and len(cmds) >= 6
    assert all(c.startswith("castsim ") and "--duration" in c for c, _ in cmds if c.startswith(("castsim run", "castsim sweep"))
               and "--check" not in c)
    missing = _run(cmds, tmp_path)
    assert (tmp_path / "stiff_tip.toml").read_text().startswith("# castsim run: scenario OK")
    assert Recording.open(tmp_path / "stiff_tip.mcap").ending == "completed"
    rows = read_csv(tmp_path / "tips" / "sweep.csv")
    assert [r["rod.sections.2.od_top"] for r in rows] == ["0.0015", "0.00168", "0.002"]
    assert all(r["ok"] == "true" for r in rows)
    for r in rows:  # the files the walk-through names, and each holds its tip
        rec = Recording.open(tmp_path / r["recording"])
        assert rec.ending == "completed" and f"od_top = {r['rod.sections.2.od_top']}" in rec.scenario_toml
    speeds = [float(r["fly_speed_10ms_m_s"]) for r in rows]
    assert len(set(speeds)) == 3 and all(s > 1.0 for s in speeds)  # three different casts
    assert (tmp_path / "tips.png").read_bytes()[:4] == b"\x89PNG"
    if missing:
        pytest.skip("every other command ran; not in this installation yet: " + "; ".join(missing))
    assert (tmp_path / "tips-compare.png").stat().st_size > 1000
    assert (tmp_path / "stiff-tip-bands.png").stat().st_size > 10_000   # the ensemble's bands (issue 21 item 3)


def test_the_sweeps_block_runs_as_shown(tmp_path):
    cmds = _block("# Sweeps (`castsim sweep`)", "docs/README-sweeps.md")
    assert all(c.startswith("castsim sweep ") for c, _ in cmds) and len(cmds) >= 3
    try:
        import distributed  # noqa: F401
    except ImportError:
        cmds = [(c, m) for c, m in cmds if "--engine dask" not in c]  # the extra is not installed
    assert _run(cmds, tmp_path) == []
    assert sorted(p.name for p in (tmp_path / "sweep").iterdir()) == [
        "length=10.mcap", "length=8.mcap", "sweep.csv", "sweep.png"]
    rows = read_csv(tmp_path / "sweep" / "sweep.csv")
    assert [r["line.length"] for r in rows] == ["8", "10"] and all(r["ok"] == "true" for r in rows)
    if any("--engine dask" in c for c, _ in cmds):  # the same sweep on Dask: the same metrics
        dask_rows = read_csv(tmp_path / "on-dask" / "sweep.csv")
        assert [{k: v for k, v in r.items() if k != "recording"} for r in dask_rows] == \
            [{k: v for k, v in r.items() if k != "recording"} for r in rows]
