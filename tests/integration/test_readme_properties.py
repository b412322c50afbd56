"""The "Rod and line properties" commands (docs/README-designer.md) run as shown (in a fresh folder holding
a copy of examples/designer/), each exiting 0, printing its figures, writing what it names."""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def _commands() -> list[str]:
    text = (REPO / "docs" / "README-designer.md").read_text()
    text = text[text.index("## Rod and line properties"):]
    body = re.search(r"```bash\n(.*?)```", text, re.S).group(1)
    return [ln.split("  #", 1)[0].strip() for ln in body.splitlines() if ln.split("  #", 1)[0].strip()]


def test_rod_and_line_properties_block_runs_as_shown(tmp_path):
    cmds = _commands()
    assert len(cmds) >= 4 and all(c.startswith(("castsim rod-info", "castsim line-info")) for c in cmds), cmds
    shutil.copytree(REPO / "examples" / "designer", tmp_path / "examples" / "designer")
    env = {k: v for k, v in os.environ.items() if not k.startswith("CASTSIM_")}
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    outs = []
    for cmd in cmds:
        r = subprocess.run(["sh", "-c", cmd], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0 and "Traceback" not in r.stderr, (cmd, r.stderr[-2000:])
        outs.append(r.stdout)
    assert "64.2 g" in outs[0] and "3.19, " in outs[0]
    assert (tmp_path / "rod.png").read_bytes()[:4] == b"\x89PNG"
    d = json.loads(outs[2])
    assert d["ok"] and d["scenario"] == "taper-9ft-5wt" and len(d["sections"]) == 4
    assert "140.0 grains" in outs[3] and "leader" in outs[3]


def test_rod_info_gives_the_swing_weight_in_g_m2_too():
    """kg·m² and g·m² (the unit rod makers quote) side by side, the same number."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("CASTSIM_")}
    run = [sys.executable, "-m", "castsim", "rod-info", "flexible"]
    text = subprocess.run(run, env=env, capture_output=True, text=True, timeout=120, check=True).stdout
    sw = json.loads(subprocess.run(run + ["--json"], env=env, capture_output=True, text=True, timeout=120,
                                   check=True).stdout)["swing_weight"]
    line = next(ln for ln in text.splitlines() if ln.strip().startswith("swing weight"))
    pairs = re.findall(r"([\d.]+) kg·m² \(([\d.]+) g·m²\)", line)
    assert len(pairs) == 2, line
    for (kg, g), want in zip(pairs, (sw["butt"], sw["grip"])):
        assert float(kg) == round(want, 4) and float(g) == round(want * 1e3, 1), (line, want)
