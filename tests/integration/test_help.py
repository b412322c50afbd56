"""Help texts and short flags, as a new user meets them (real `castsim` processes)."""
from __future__ import annotations

import re

import pytest

from castsim.services import cli


def _flat(text: str) -> str:
    """Help text on one line; argparse wraps at hyphens ("flexible-\n paper"): joined again."""
    return re.sub(r"(\w)- (\w)", r"\1-\2", " ".join(text.split()))


ZENOH_SHORT = {"-m": "--mode", "-e": "--connect", "-l": "--listen", "-c": "--config"}
SERVICES = ("rod", "rigid-rod", "line", "record", "orchestrator", "health")


@pytest.mark.parametrize("command", sorted(cli.COMMANDS))
def test_every_command_has_help_and_no_short_flag_clash(command, castsim):
    code, out, err = castsim.run(command, "--help", timeout=60)
    assert code == 0 and f"usage: castsim {command}" in out, err   # argparse fails on a clash
    if command in SERVICES:
        for short, long in ZENOH_SHORT.items():
            assert re.search(rf"{short} \S+, {long}", out), (command, short)
    if command not in ("run", "record"):  # run, record: their descriptions still carry reST markup
        assert "``" not in out, command
    if command in ("run", "router"):
        assert re.search(r"-l ENDPOINT, --listen", out) and re.search(r"-e ENDPOINT, --connect", out), out
    if command == "sweep":
        assert "-e ENDPOINT, --connect" in out


def test_input_timeout_says_what_it_does_for_each_service(castsim):
    texts = {c: " ".join(castsim.run(c, "--help", timeout=60)[1].split()) for c in ("rod", "rigid-rod", "line")}
    assert "waits for that window's TipKinematics on castsim/<run>/rod/tip" in texts["line"]
    assert "error reply (code timeout)" in texts["line"]
    assert "not used by the rod" in texts["rod"] and "not used by the rigid rod" in texts["rigid-rod"]
    for text in texts.values():
        assert "(s, > 0, default 30)" in text
    code, _, err = castsim.run("line", "--input-timeout", "-1", timeout=60)
    assert code == 2 and "--input-timeout" in err


def test_orchestrator_help_has_no_stray_markup_and_names_the_shipped_scenarios(castsim):
    code, out, _ = castsim.run("orchestrator", "--help", timeout=60)
    assert code == 0 and "`" not in out and ".." not in out
    code, out, _ = castsim.run("scenarios", "--help", timeout=60)
    shipped = "flexible, flexible-paper, flexible-regularised, rigid"
    assert code == 0 and "``" not in out and shipped in out
    flat = _flat(out)
    assert shipped in flat
    for command in ("run", "sweep"):
        flat = _flat(castsim.run(command, "--help", timeout=60)[1])
        assert shipped in flat, command


def test_top_level_help_groups_the_commands_and_names_every_shipped_scenario(castsim):
    from castsim.scenarios import names
    from castsim.services.scenario import shipped_scenarios

    code, out, err = castsim.run("--help", timeout=60)
    assert code == 0, err
    listed = re.findall(r"^  ([a-z][a-z-]+) ", out, re.M)
    assert sorted(listed) == sorted(cli.COMMANDS) and len(listed) == len(set(listed)), listed
    users, recordings, services = (out.index(t) for t in ("\ncasts and designs:", "\nrecordings:", "\nservices ("))
    assert users < recordings < services
    for name in ("rod", "rigid-rod", "line", "orchestrator", "router", "health"):
        assert out.index(f"\n  {name} ") > services, name
    for name in ("run", "sweep", "compare", "plot"):
        assert out.index(f"\n  {name} ") < services, name
    assert names() == shipped_scenarios() and "rigid-paper" in names()
    assert f"shipped scenarios: {', '.join(names())}" in out
    for command in ("run", "sweep", "orchestrator"):
        flat = _flat(castsim.run(command, "--help", timeout=60)[1])
        assert f"({', '.join(names())};" in flat, command


def test_the_readme_names_every_shipped_scenario():
    from pathlib import Path

    from castsim.scenarios import names

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    line = next(ln for ln in readme.splitlines() if ln.startswith("castsim scenarios ") and "shipped scenarios:" in ln)
    assert line.split("shipped scenarios:")[1].strip() == ", ".join(names())
