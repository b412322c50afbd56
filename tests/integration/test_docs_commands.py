"""Every command shown in the docs is run by a test, or says why not.

Each ```bash / ```sh / ```console / ```shell block of README.md, protocol/README.md and
docs/**/*.md is either registered in ``RUN_BY`` (the doc file and the heading it stands
under -> for each of its blocks, in order, the tests that run it as shown) or marked by an
HTML comment as the last line above it, ``<!-- not run by the tests: REASON -->``. A new
block that is neither fails ``test_every_command_block_is_run_by_a_test_or_marked``. The
cheap blocks nobody else runs are run here, in one fresh folder each."""
from __future__ import annotations

import ast
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path


REPO = Path(__file__).resolve().parents[2]
LANGS = ("bash", "sh", "console", "shell")
MARK = re.compile(r"<!-- not run by the tests: (\S[^>]*?) -->")
FENCE = re.compile(r"^( *)(```+|~~~+)\s*([\w-]*)")
HERE = "tests/integration/test_docs_commands.py"

#: (doc, heading) -> one tuple of test node ids per command block under that heading, in order
RUN_BY: dict[tuple[str, str], list[tuple[str, ...]]] = {
    ("README.md", "## Quick start"): [(
        "tests/integration/test_readme.py::test_the_first_command_then_and_running_a_cast_run_as_shown",
        f"{HERE}::test_the_quick_start_is_what_ci_runs")],
    ("README.md", "## Design a rod"): [("tests/integration/test_readme_design.py::test_design_a_rod_walkthrough_as_shown",)],
    ("README.md", "## Scenarios in brief"): [(f"{HERE}::test_the_scenarios_in_brief_block_runs_as_shown",)],
    ("docs/README-running.md", "# Running a cast"): [
        ("tests/integration/test_readme.py::test_the_first_command_then_and_running_a_cast_run_as_shown",)],
    ("docs/README-designer.md", "## Rod and line properties"): [
        ("tests/integration/test_readme_properties.py::test_rod_and_line_properties_block_runs_as_shown",)],
    ("docs/README-outputs.md", "# Looking at casts: compare, plot, animate, CSV"): [
        (f"{HERE}::test_the_looking_at_casts_block_runs_as_shown",)],
    ("docs/README-outputs.md", "## A measured cast: `castsim validate`"): [
        ("tests/integration/test_validate_cast.py::test_the_readme_validate_block_runs_as_shown_on_a_real_cast",)],
    ("docs/README-outputs.md", "## An interactive page: `castsim view`"): [
        ("tests/integration/test_view.py::test_the_documented_view_commands_run_as_shown",)],
    ("docs/README-views.md", "## The interactive page: `castsim view`"): [
        ("tests/integration/test_view.py::test_the_documented_view_commands_run_as_shown",)],
    ("docs/README-sweeps.md", "# Sweeps (`castsim sweep`)"): [
        ("tests/integration/test_readme_design.py::test_the_sweeps_block_runs_as_shown",)],
}


def doc_files() -> list[str]:
    """The user docs, as paths relative to the repository."""
    return ["README.md", "protocol/README.md"] + sorted(
        str(p.relative_to(REPO)) for p in (REPO / "docs").rglob("*.md"))


def command_blocks(markdown: str) -> list[dict]:
    """Every shell block: heading (the last one above it), body, mark (the reason or None)."""
    blocks, heading, lines, i = [], "", markdown.splitlines(), 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            if lines[i].startswith("#"):
                heading = lines[i].strip()
            i += 1
            continue
        end = next((j for j in range(i + 1, len(lines)) if lines[j].strip().startswith(m.group(2))), len(lines))
        if m.group(3) in LANGS:
            above = next((ln for ln in reversed(lines[:i]) if ln.strip()), "")
            mark = MARK.search(above)
            blocks.append({"heading": heading, "body": "\n".join(lines[i + 1:end]), "line": i + 1,
                           "mark": mark.group(1) if mark else None})
        i = end + 1
    return blocks


def unaccounted(doc: str, markdown: str, run_by=RUN_BY) -> list[str]:
    """The blocks of ``doc`` neither registered nor marked, as "doc:line under heading"."""
    seen: dict[str, int] = {}
    out = []
    for b in command_blocks(markdown):
        if b["mark"]:
            continue
        k = seen[b["heading"]] = seen.get(b["heading"], -1) + 1
        if k >= len(run_by.get((doc, b["heading"]), [])):
            out.append(f"{doc}:{b['line']} under {b['heading']!r}")
    return out


def _commands(doc: str, heading: str) -> list[str]:
    """The commands of the first block under ``heading`` (comments after two spaces dropped)."""
    b = next(b for b in command_blocks((REPO / doc).read_text()) if b["heading"] == heading)
    return [c for c in (ln.split("  #", 1)[0].strip() for ln in b["body"].splitlines()) if c]


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CASTSIM_")}
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    return env


def _check(cmd: str, r: subprocess.CompletedProcess, cwd: Path) -> None:
    """Exit 0, no traceback, and the file each ``-o/--out`` or ``>`` names is written."""
    assert r.returncode == 0, f"{cmd!r} exited {r.returncode}:\n{r.stderr[-3000:]}"
    assert "Traceback" not in r.stderr, (cmd, r.stderr[-3000:])
    words = shlex.split(cmd.split(">")[0])
    outs = [words[i + 1] for i, w in enumerate(words[:-1]) if w in ("-o", "--out") and words[i + 1]]
    outs += [cmd.split(">", 1)[1].strip()] if ">" in cmd else []
    for out in outs:
        assert (cwd / out).stat().st_size > 100, (cmd, out)


def _run(cmds: list[str], cwd: Path) -> list[subprocess.CompletedProcess]:
    """Each command in turn as a shell runs it, with this environment's castsim on PATH."""
    done = []
    for cmd in cmds:
        done.append(subprocess.run(["sh", "-c", cmd], cwd=cwd, env=_env(), capture_output=True, text=True,
                                   timeout=300))
        _check(cmd, done[-1], cwd)
    return done


def _run_at_once(cmds: list[str], cwd: Path) -> list[subprocess.CompletedProcess]:
    """The commands started together (none reads what another writes), each checked."""
    procs = [subprocess.Popen(["sh", "-c", c], cwd=cwd, env=_env(), stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for c in cmds]
    done = []
    try:
        for cmd, p in zip(cmds, procs):
            out, err = p.communicate(timeout=300)
            done.append(subprocess.CompletedProcess(cmd, p.returncode, out, err))
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    for cmd, r in zip(cmds, done):
        _check(cmd, r, cwd)
    return done


def test_every_command_block_is_run_by_a_test_or_marked():
    missing = [u for doc in doc_files() for u in unaccounted(doc, (REPO / doc).read_text())]
    assert not missing, ("command blocks neither in RUN_BY (tests/integration/test_docs_commands.py) nor marked "
                         "'<!-- not run by the tests: REASON -->' right above them: " + "; ".join(missing))


def test_every_registered_block_is_in_its_doc():
    """No stale entry: each (doc, heading) has exactly as many unmarked blocks as it lists."""
    for (doc, heading), tests in RUN_BY.items():
        blocks = [b for b in command_blocks((REPO / doc).read_text()) if b["heading"] == heading and not b["mark"]]
        assert len(blocks) == len(tests), (doc, heading, len(blocks), len(tests))


def test_the_registered_tests_exist():
    for doc_tests in RUN_BY.values():
        for node in (n for block in doc_tests for n in block):
            path, name = node.split("::")
            tree = ast.parse((REPO / path).read_text())
            names = {f.name for f in ast.walk(tree) if isinstance(f, ast.FunctionDef)}
            assert name in names, f"{node}: no such test"


def test_an_unregistered_unmarked_block_is_caught():
    doc = "## Somewhere\n\ntext\n\n```bash\ncastsim run\n```\n\n<!-- not run by the tests: needs two machines -->\n" \
          "\n```console\n$ castsim router\n```\n\n```python\nprint()\n```\n"
    assert unaccounted("new.md", doc) == ["new.md:5 under '## Somewhere'"]
    assert unaccounted("new.md", doc, {("new.md", "## Somewhere"): [("t",)]}) == []
    assert [b["mark"] for b in command_blocks(doc)] == [None, "needs two machines"]


def test_the_quick_start_is_what_ci_runs():
    """.ci/run installs what the quick start installs and runs the README's test command."""
    body = next(b for b in command_blocks((REPO / "README.md").read_text()) if b["heading"] == "## Quick start")["body"]
    setup, tests = body.splitlines()
    ci = (REPO / ".ci" / "run").read_text()
    assert re.search(r'pip install -e "\.\[test\]"', setup) and 'pip install -q -e ".[test]"' in ci
    assert setup.startswith("python3 -m venv .venv && . .venv/bin/activate") and "python3 -m venv .venv" in ci
    assert ci.rstrip().splitlines()[-1] == tests and tests.startswith("python -m pytest -q")


def test_the_scenarios_in_brief_block_runs_as_shown(tmp_path):
    from castsim.scenarios import names

    cmds = _commands("README.md", "## Scenarios in brief")
    assert cmds and all(c.startswith("castsim ") for c in cmds), cmds
    runs = _run(cmds, tmp_path)
    assert runs[0].stdout.split()[0] in names() and all(n in runs[0].stdout for n in names())
    assert (tmp_path / "mine9.toml").read_text().startswith("# castsim run: scenario OK")
    assert "length = 9" in (tmp_path / "mine9.toml").read_text()


def test_the_looking_at_casts_block_runs_as_shown(tmp_path):
    """Its casts shortened to 0.05 s (every other option as shown), run side by side, then
    every command that reads them, side by side: the block's whole cast is 20 s of animation
    here, and what is tested is that each command, with its options, works on them."""
    import json

    from castsim.recorder.reader import Recording

    cmds = _commands("docs/README-outputs.md", "# Looking at casts: compare, plot, animate, CSV")
    casts = [c for c in cmds if c.startswith("castsim run ")]
    assert len(cmds) >= 8 and casts == cmds[:3] and all(c.startswith("castsim ") for c in cmds), cmds
    assert all("--duration 0.6 " in c for c in casts), casts
    _run_at_once([c.replace("--duration 0.6 ", "--duration 0.05 ") for c in casts], tmp_path)
    runs = dict(zip(cmds[3:], _run_at_once(cmds[3:], tmp_path)))
    doc = json.loads(next(r.stdout for c, r in runs.items() if "--json" in c))
    assert [r["label"] for r in doc["runs"]] == ["1.68 mm", "2.1 mm", "2.5 mm"]
    assert [float(v) for v in doc["scenario_diff"]["rod.sections.2.od_top"][1:]] == [0.0021, 0.0025]
    assert Recording.open(tmp_path / "tip250.mcap").ending == "completed"
    assert (tmp_path / "tip210.gif").read_bytes()[:3] == b"GIF"
    assert (tmp_path / "tip210-csv" / "tip.csv").read_text().startswith("t_s,window,x_m")
    assert (tmp_path / "tip210-foxglove.layout.json").exists()


def test_marked_blocks_give_a_reason():
    for doc in doc_files():
        for b in command_blocks((REPO / doc).read_text()):
            assert b["mark"] is None or len(b["mark"].split()) >= 2, (doc, b["line"], b["mark"])
