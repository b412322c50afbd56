"""The "A measured cast: `castsim validate`" commands (docs/README-outputs.md) run as shown on a real (short,
in-process) cast of the default scenario: each exits as its comment says, and the events
found in the real recording are in the order a forward cast has them."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
HEADING = "## A measured cast: `castsim validate`"


def _commands() -> list[tuple[str, int]]:
    """(command, expected exit) of the block: exit 1 where its comment says "exit 1 here"."""
    text = (REPO / "docs" / "README-outputs.md").read_text()
    body = re.search(r"```bash\n(.*?)```", text[text.index(HEADING):], re.S).group(1)
    out = []
    for line in body.splitlines():
        cmd, _, comment = line.partition("  #")
        if cmd.strip():
            out.append((cmd.strip(), 1 if "exit 1 here" in comment else 0))
    return out


def test_the_readme_validate_block_runs_as_shown_on_a_real_cast(tmp_path):
    cmds = _commands()
    assert cmds[0][0].startswith("castsim run") and all(c.startswith("castsim ") for c, _ in cmds), cmds
    env = {k: v for k, v in os.environ.items() if not k.startswith("CASTSIM_")}
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    outs = {}
    for cmd, expect in cmds:
        r = subprocess.run(["sh", "-c", cmd], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
        assert r.returncode == expect, f"{cmd!r} exited {r.returncode}, not {expect}:\n{r.stderr[-3000:]}"
        assert "Traceback" not in r.stderr, (cmd, r.stderr[-3000:])
        outs[cmd] = r.stdout
    doc = json.loads(next(o for c, o in outs.items() if "--json" in c))
    assert (tmp_path / "validate.png").stat().st_size > 10_000
    t = {name: e["t_simulated_s"] for name, e in doc["events"].items()}
    # a forward stroke: the butt's peak rate, then the least chord, the rod straight, the counter-flex
    assert t["MAV"] < t["MAV/2"] < t["RSP"] == 0.0 < t["MCF"] and t["MCL"] < 0.0, t
    assert doc["scenario"] == "flexible" and "not cast1" in " ".join(doc["notes"])
    assert "converged there" in doc["resolution"]
    text = next(o for c, o in outs.items() if c.split()[1] == "validate" and "--" not in c)
    assert "verdict" in text and "MCL time" in text


HOSTILE = ("ragged_shapes", "deep_toml", "zstd_declares_1gib", "lz4_inflates", "control_chars", "t_1e300")


def test_hostile_recordings_are_one_line_exit_2(tmp_path, capsys):
    """Files of the hostile corpus (tests/integration/hostile_recordings.py): one line naming
    the file (control characters escaped), exit 2, no traceback; `castsim validate` in this
    process (the reader's caps are what bound it, tested with every view in test_hostile_recordings)."""
    sys.path.insert(0, str(Path(__file__).parent))
    import hostile_recordings

    from castsim.services import cli

    for name in HOSTILE:
        path = hostile_recordings.BUILDERS[name](tmp_path)
        assert cli.main(["validate", str(path)]) == 2, name
        cap = capsys.readouterr()
        err = cap.err.strip().splitlines()
        assert len(err) == 1 and f"{name}.mcap" in err[0] and "\x1b" not in cap.err + cap.out, (name, cap.err)
