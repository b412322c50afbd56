"""Scenario input that used to end in a traceback (issue 20, item 7): a TOML value nested
thousands of levels deep (tomllib recurses per level: RecursionError), in the file or in
``--set``, and a ``run.name`` too long to name a file (it passed ``--check``, then the
launcher died writing ``<name>.toml``). Each is refused before anything runs: exit 2,
one line naming the file and key, no traceback; ``--logs`` is never created."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
RIGID = (REPO / "scenarios" / "rigid.toml").read_text()
PY = [sys.executable, "-m", "castsim"]
DEEP = 5000   # levels: far past tomllib's recursion (about 300) and MAX_DEPTH (32)


def _castsim(*argv: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(PY + list(argv), capture_output=True, text=True, timeout=timeout, cwd=REPO)


def _one_error_line(p: subprocess.CompletedProcess, *words: str) -> str:
    assert p.returncode == 2, (p.returncode, p.stderr[-2000:])
    assert "Traceback" not in p.stderr and "RecursionError" not in p.stderr, p.stderr[-2000:]
    errors = [ln for ln in p.stderr.splitlines() if "error:" in ln]
    assert len(errors) == 1, p.stderr
    for w in words:
        assert w in errors[0], (w, errors[0])
    return errors[0]


@pytest.mark.parametrize("value", ["[" * DEEP + "]" * DEEP, "{a = " * DEEP + "1" + "}" * DEEP],
                         ids=["array", "inline-table"])
def test_a_deeply_nested_toml_file_is_one_error_line(value, tmp_path):
    f = tmp_path / "deep.toml"
    f.write_text(RIGID.replace("[environment]", f"[environment]\nx = {value}", 1))
    logs = tmp_path / "logs"
    for argv in (["run", str(f), "--check"], ["run", str(f), "--logs", str(logs), "-o", str(tmp_path / "o.mcap")],
                 ["sweep", str(f), "--set", "line.n_elements=30,40", "--out-dir", str(tmp_path / "sw")]):
        line = _one_error_line(_castsim(*argv), str(f), "(toml)", "nested deeper than 32 levels")
        assert len(line) < 300
    assert not logs.exists() and not (tmp_path / "sw").exists() and not (tmp_path / "o.mcap").exists()


@pytest.mark.parametrize("value", ["[" * DEEP + "]" * DEEP, "{a = " * DEEP + "1" + "}" * DEEP,
                                   "[" * 40 + "]" * 40], ids=["array", "inline-table", "just-past-the-bound"])
def test_a_deeply_nested_set_value_is_a_usage_error_naming_the_key(value):
    _one_error_line(_castsim("run", "rigid", "--check", "--set", f"line.x={value}"),
                    "--set", "line.x", "nested deeper than 32 levels")


def test_a_nesting_within_the_bound_reaches_the_validation():
    p = _castsim("run", "rigid", "--check", "--set", "line.x=" + "[" * 30 + "]" * 30)
    _one_error_line(p, "line.x", "unknown key")   # parsed: validated like any value


@pytest.mark.parametrize("name,words", [("a" * 300, "at most 100 characters, got 300"),
                                        ("a" * 101, "at most 100 characters, got 101"),
                                        ("bad\x1b[31mname", "printable"), ("  ", "not empty")])
def test_a_run_name_out_of_its_range_is_refused_at_check(name, words, tmp_path):
    f = tmp_path / "named.toml"
    f.write_text(RIGID.replace('name = "rigid"', f"name = {name!r}".replace("'", '"'), 1)
                 if "\x1b" not in name else RIGID.replace('name = "rigid"', 'name = "bad\\u001b[31mname"', 1))
    for argv in (["run", str(f), "--check"], ["run", "rigid", "--check", "--set", f"run.name={name}"]):
        _one_error_line(_castsim(*argv), "run.name", words)


def test_a_100_character_run_name_runs(tmp_path):
    name = "n" * 100
    out = tmp_path / "n.mcap"
    p = _castsim("run", "rigid", "--duration", "0.01", "--set", f"run.name={name}", "-o", str(out),
                 "--logs", str(tmp_path / "logs"), "--quiet", timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    assert (tmp_path / "logs" / f"{name}.toml").is_file()


def test_the_recorder_reads_a_deep_scenario_text_as_no_name():
    """The recorder takes the scenario's name from the TOML a Configure (or --scenario)
    hands it: a deep one is no name, not a RecursionError that would end the recording."""
    from castsim.recorder.service import scenario_name

    assert scenario_name("name = 'x'\nv = " + "[" * DEEP + "]" * DEEP, "fallback") == "fallback"
    assert scenario_name("name = 'x'\n", "fallback") == "x"
