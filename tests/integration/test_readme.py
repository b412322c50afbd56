"""The README's commands run as shown: its quick start with "Then:", and the "Running a cast"
block (docs/README-running.md) after them, line by line, in one
fresh folder (each command as a shell would run it, with this environment's `castsim`
on PATH), every one exiting 0 and leaving the files it names."""
from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
RUNNING, RUNNING_HEADING = REPO / "docs" / "README-running.md", "# Running a cast"


def _block(markdown: str, heading: str) -> list[str]:
    """The commands of the first ```bash block after ``heading`` (comments dropped)."""
    text = markdown[markdown.index(heading):]
    body = re.search(r"```bash\n(.*?)```", text, re.S).group(1)
    cmds = []
    for line in body.splitlines():
        cmd = line.split("  #", 1)[0].strip()
        if cmd:
            cmds.append(cmd)
    return cmds


def test_the_running_a_cast_block_is_what_the_tests_run():
    cmds = _block(RUNNING.read_text(), RUNNING_HEADING)
    assert cmds[0] == "castsim run" and all(c.startswith("castsim ") for c in cmds), cmds
    assert len(cmds) >= 10


def _then(markdown: str) -> list[str]:
    """The README's first command's cast, then the commands of its "Then:" paragraph."""
    first = re.search(r"&& (castsim run[^\n]*)", markdown).group(1)
    para = markdown[markdown.index("\nThen: "):]
    para = para[:para.index("\n\n")]
    cmds = [first]
    for code in re.findall(r"`(castsim [^`]*)`", para):
        if code != "castsim --help":
            cmds += [c.strip() for c in code.split("&&")]
    return cmds + ["castsim --help"]


def _run_all(cmds: list[str], cwd: Path) -> None:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CASTSIM_")}
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    for cmd in cmds:
        r = subprocess.run(["sh", "-c", cmd], cwd=cwd, env=env, capture_output=True, text=True,
                           timeout=300)
        assert r.returncode == 0, f"{cmd!r} exited {r.returncode}:\n{r.stderr[-3000:]}"
        assert "Traceback" not in r.stderr, (cmd, r.stderr[-3000:])
        words = shlex.split(cmd.split(">")[0])
        for flag in ("-o", "--out"):
            if flag in words:
                out = cwd / words[words.index(flag) + 1]
                assert out.stat().st_size > 1000, (cmd, out)
        if ">" in cmd:  # what each printing command's output is
            target = cwd / cmd.split(">", 1)[1].strip()
            if words[:3] == ["castsim", "scenarios", "schema"]:
                assert json.loads(target.read_text())["title"] == "castsim scenario", cmd
            else:
                assert target.read_text().startswith("# castsim run: scenario OK"), cmd


def _default_out() -> str:
    """``castsim run``'s --out when none is given, as its parser has it."""
    from castsim.services.cli import build_parser
    return build_parser(["run"]).parse_args(["run"]).out


@pytest.mark.slow
def test_the_first_command_then_and_running_a_cast_run_as_shown(tmp_path):
    """The quick start and "Then:", then every command of "Running a cast" in the same
    folder, as a reader goes on. The block's first command, ``castsim run``, is the quick
    start's first (``--out cast.mcap`` is its default): its default cast is cast once."""
    cmds = _then((REPO / "README.md").read_text())
    assert cmds[0] == "castsim run --out cast.mcap" and len(cmds) >= 6, cmds
    _run_all(cmds, tmp_path)
    for f in ("cast.mcap", "cast.png", "rigid.mcap", "cast-foxglove.mcap"):
        assert (tmp_path / f).stat().st_size > 1000, f
    running = _block(RUNNING.read_text(), RUNNING_HEADING)
    assert running[0] == "castsim run" and _default_out() == "cast.mcap", running[0]
    _run_all(running[1:], tmp_path)
    assert (tmp_path / "cast.mcap").exists() and (tmp_path / "my_rigid.toml").exists()


def _outputs(cmds: list[str]) -> set[str]:
    outs = set()
    for cmd in cmds:
        for part in cmd.split("&&"):
            words = shlex.split(part.split(">")[0])
            outs.update(words[i + 1] for i, w in enumerate(words[:-1]) if w in ("-o", "--out"))
    return outs


def test_then_and_running_a_cast_do_not_write_the_same_files():
    """A user who runs "Then:" and goes on with "Running a cast" in the same folder: no
    command of the second is refused for a file the first wrote (the quick start's
    cast.mcap aside: the block's second command shows that -f overwrites it)."""
    readme = (REPO / "README.md").read_text()
    then = _outputs(_then(readme)[1:])
    running = _outputs(_block(RUNNING.read_text(), RUNNING_HEADING))
    assert then and running and not (then & running) - {"cast.mcap"}, then & running
