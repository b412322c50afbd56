"""``castsim scenarios`` (list / show / copy the shipped scenarios), as real processes."""
from __future__ import annotations

import json
import tomllib
from pathlib import Path

from castsim.services.scenario import load_scenario, shipped_scenarios

REPO = Path(__file__).resolve().parents[2]
SHIPPED = ("cast1", "flexible", "flexible-paper", "flexible-regularised", "rigid", "rigid-paper")


def test_list_names_every_shipped_scenario_with_its_description(castsim):
    assert tuple(shipped_scenarios()) == SHIPPED
    code, out, err = castsim.run("scenarios", timeout=60)
    assert code == 0, err
    for name in SHIPPED:
        desc = tomllib.loads((REPO / "scenarios" / f"{name}.toml").read_text())["run"]["description"]
        assert desc and load_scenario(name).description == desc
        assert any(line.split()[:1] == [name] and desc in line for line in out.splitlines()), out
    code, out, _ = castsim.run("scenarios", "list", "--json", timeout=60)
    doc = json.loads(out)
    assert code == 0 and [d["name"] for d in doc] == list(SHIPPED)
    assert [d["name"] for d in doc if d["default"]] == ["flexible"]


def test_show_prints_the_shipped_toml(castsim):
    for name in SHIPPED:
        code, out, err = castsim.run("scenarios", "show", name, timeout=60)
        assert code == 0, err
        text = (REPO / "scenarios" / f"{name}.toml").read_text()
        assert out.startswith(text) and tomllib.loads(out) == tomllib.loads(text)
        assert all(line == "" or line.startswith("#") for line in out[len(text):].splitlines())
    code, out, err = castsim.run("scenarios", "show", "bamboo", timeout=60)
    assert code == 2 and out == "" and "bamboo" in err and "flexible, flexible-paper, flexible-regularised, rigid" in err


def test_copy_writes_an_editable_copy_and_never_overwrites_without_force(castsim, tmp_path):
    code, _, err = castsim.run("scenarios", "copy", "flexible-paper", "mine.toml", timeout=60)
    target = tmp_path / "mine.toml"
    assert code == 0, err
    assert target.read_text() == (REPO / "scenarios" / "flexible-paper.toml").read_text()
    code, out, err = castsim.run("run", "mine.toml", "--check", timeout=60)
    assert code == 0, err   # the copy is a valid scenario
    target.write_text("# my edits\n")
    code, _, err = castsim.run("scenarios", "copy", "rigid", "mine.toml", timeout=60)
    assert code == 2 and "mine.toml" in err and "--force" in err, err
    assert target.read_text() == "# my edits\n"   # untouched
    code, _, err = castsim.run("scenarios", "copy", "rigid", "mine.toml", "-f", timeout=60)
    assert code == 0 and target.read_text() == (REPO / "scenarios" / "rigid.toml").read_text(), err
    code, _, err = castsim.run("scenarios", "copy", "rigid", str(tmp_path / "no" / "x.toml"), timeout=60)
    assert code == 2 and "does not exist" in err


def test_show_prints_every_unmeasured_input_beside_its_value_range_and_source(castsim):
    from castsim.services.designer.uncertainty import RANGES
    code, out, err = castsim.run("scenarios", "show", "flexible-regularised", timeout=60)
    assert code == 0, err
    shown = {line.split(" = ", 1)[0][len("#   "):]: line for line in out.splitlines() if line.startswith("#   ")}
    assert set(shown) == set(RANGES)
    values = {"line.EI": "0.001 N·m²", "line.leader_EI": "1.84e-06 N·m²", "line.eta": "0.05 s",
              "line.leader_eta": "absent (the leader at line.eta, 0.05 s)",
              "line.Cs": "0.005", "line.drag_scale": "1 (no key: fixed)", "line.rho_air": "1.2 kg/m³",
              "line.fly_mass": "0.0001 kg", "line.fly_drag_area": "2e-05 m²",
              "rod.damping_ratio": "0 (no key: fixed)", "rod.braking": "1 ('critical')"}
    for name, r in RANGES.items():
        line = shown[name]
        assert line.startswith(f"#   {name} = {values[name]}"), line
        assert f"plausible {r.lo:.3g}–{r.hi:.3g}" in line and r.source in line, line
        assert ("[regulariser, outside]" in line) == r.regulariser, line
