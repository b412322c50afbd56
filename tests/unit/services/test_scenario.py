"""Scenario model: shipped files load, every bad-input class names file + key, overrides."""
import dataclasses
import math
import re
import tomllib
from pathlib import Path

import pytest

from castsim.protocol.messages import Configure
from castsim.services.drive import RobsonDrive
from castsim.services.scenario import (
    KEYS, CouplingSettings, ScenarioError, load_scenario, loads_scenario, scenario_file,
    shipped_scenarios,
)

FLEX = scenario_file("flexible").read_text()


def test_shipped_scenarios_load_with_the_papers_values():
    assert {"flexible", "rigid"} <= set(shipped_scenarios())
    flex = load_scenario()  # the default
    assert flex.name == "flexible" and flex.path == scenario_file("flexible")
    assert flex.rod["model"] == "fe"
    assert flex.drive == RobsonDrive()  # the paper's stroke
    assert flex.gravity == 9.81 and flex.duration == 1.0 and flex.n_windows == 1000
    # corrected Table 4: three tubes of 2.8147 m assemble to 2.69 m with 62.3 mm overlaps
    secs = flex.rod["sections"]
    assert [s["name"] for s in secs] == ["butt", "middle", "tip"]
    assert sum(s["length"] for s in secs) == pytest.approx(2.81466, abs=1e-6)
    assert flex.rod["assembled_length"] == pytest.approx(2.69, abs=1e-3)
    assert secs[2]["od_bottom"] == pytest.approx(6.10e-3)  # errata: printed 61.0
    for s in secs:
        assert s["od_bottom"] > s["id_bottom"] and s["od_top"] > s["id_top"]
    assert "ferrule_od" not in secs[0] and secs[1]["ferrule_od"] == pytest.approx(8.28e-3)
    # the default runs the rod at the accuracy-matched step: generalized-α, 3 sub-steps a window
    assert (flex.rod["n_elements"], flex.rod["integrator"], flex.rod["rho_inf"]) == (30, "generalized-alpha", 0.9)
    assert flex.rod["dt"] == pytest.approx(1e-3 / 3, rel=1e-12)
    assert flex.configure("c", "rod").section["dt"] == flex.rod["dt"]
    # the paper's numerics ship as flexible-paper: the same cast, Newmark at 0.1 ms
    paper = load_scenario("flexible-paper")
    assert paper.name == "flexible-paper" and (paper.rod["dt"], paper.rod["integrator"]) == (1e-4, "newmark")
    assert {k: v for k, v in paper.rod.items() if k not in ("dt", "integrator")} == \
        {k: v for k, v in flex.rod.items() if k not in ("dt", "integrator")}
    # the default runs the converged physical line (η 5 ms, EI 1e-4 at 960 elements; README,
    # Convergence), flexible-regularised the regularised 120-element one; flexible-paper keeps the
    # paper's Robson chain (30 elements, RK4 1 ms); everything else of the line is the paper's
    assert (paper.line["dt"], paper.line["n_elements"], paper.line["integrator"]) == (1e-3, 30, "rk4")
    assert not {"EI", "eta", "leader_length", "fly_mass"} & set(paper.line)
    assert (flex.line["n_elements"], flex.line["integrator"], flex.line["EI"], flex.line["eta"]) == \
        (960, "sdirk2", 1e-4, 5e-3)
    reg = load_scenario("flexible-regularised")
    assert (reg.line["n_elements"], reg.line["integrator"], reg.line["EI"], reg.line["eta"]) == \
        (120, "sdirk2", 1e-3, 0.05)
    assert (reg.rod, reg.drive, reg.coupling) == (flex.rod, flex.drive, flex.coupling)
    assert flex.line["dt"] == pytest.approx(1e-3 / 3, rel=1e-12)
    shared = ("length", "level_length", "r_level", "r_end", "density", "rho_air", "Cs", "rotational_inertia", "air")
    assert {k: paper.line[k] for k in shared} == {k: flex.line[k] for k in shared}
    assert (paper.drive, paper.coupling, paper.duration) == \
        (flex.drive, dataclasses.replace(flex.coupling, shape_every=10), flex.duration)
    assert flex.rod["shear_factor"] == 0.5 and flex.rod["poisson"] == 0.0
    assert flex.rod["braking"] == "critical"
    line = flex.line
    assert (line["length"], line["n_elements"], line["level_length"]) == (10.0, 960, 8.0)
    assert (line["r_level"], line["r_end"], line["density"]) == (0.52e-3, 0.30e-3, 1158.0)
    assert line["rotational_inertia"] is True and paper.line["rotational_inertia"] is True
    assert paper.coupling == CouplingSettings() and flex.coupling.shape_every == 5

    rigid = load_scenario("rigid")
    assert rigid.rod == {"model": "rigid", "length": 2.69}
    assert rigid.line == flex.line and rigid.drive == flex.drive   # rigid runs the default's physical line
    assert load_scenario("rigid-paper").line == paper.line


def test_every_shipped_key_is_documented_with_a_comment():
    for name in shipped_scenarios():
        table, seen = "", set()
        for line in scenario_file(name).read_text().splitlines():
            s = line.strip()
            if s.startswith("["):
                table = s.split("]")[0].strip("[")
            elif "=" in s and not s.startswith("#"):
                key = (table, s.split("=")[0].strip())
                if key not in seen:  # documented at its first occurrence
                    assert "#" in s, f"{name}.toml: undocumented key line {s!r}"
                seen.add(key)


def _bad(text: str, key: str, reason_part: str, path: str = "bad.toml") -> ScenarioError:
    with pytest.raises(ScenarioError) as ei:
        loads_scenario(text, path)
    e = ei.value
    assert e.key == key, str(e)
    assert e.path == path
    assert str(e).startswith(f"{path}: {key}: ")
    assert reason_part in e.reason, str(e)
    return e


def _edit(old: str, new: str) -> str:
    assert old in FLEX
    return FLEX.replace(old, new, 1)


@pytest.mark.parametrize("old,new,key,reason", [
    # unknown keys, at every level
    ("[run]\n", "[run]\nspeed = 3\n", "run.speed", "unknown key"),
    ("[line]", "[lines]\nx = 1\n[line]", "lines", "unknown table"),
    ('name = "tip"\n', 'name = "tip"\nwall = 1e-3\n', "rod.sections[2].wall", "unknown key"),
    ('scheme = "one-way"', 'scheme = "one-way"\nschema = 1', "coupling.schema", "unknown key"),
    # wrong types
    ("n_elements = 30          # beam", 'n_elements = 30.0 # beam', "rod.n_elements", "an integer"),
    ("duration = 1.0", 'duration = "1.0"', "run.duration", "a number"),
    ("rotational_inertia = true", "rotational_inertia = 1", "line.rotational_inertia", "true or false"),
    ("gravity = 9.81", "gravity = true", "environment.gravity", "a number"),
    # bad values
    ('scheme = "one-way"', 'scheme = "two-way"', "coupling.scheme", "one of"),
    ("braking = \"critical\"", "braking = \"hard\"", "rod.braking", "critical"),
    ("braking = \"critical\"", "braking = -2.0", "rod.braking", ">= 0"),
    ("Tw = 0.03", "Tw = 0.0", "drive.Tw", "> 0"),
    ("theta2_deg = 130.0", "theta2_deg = 70.0", "drive.theta2_deg", "must exceed"),
    ("duration = 1.0", "duration = inf", "run.duration", "finite"),
    ("duration = 1.0", "duration = nan", "run.duration", "finite"),
    # negative / zero lengths
    ("length = 0.93823", "length = -0.9", "rod.sections[1].length", "> 0"),
    ("length = 10.0 ", "length = 0.0 ", "line.length", "> 0"),
    ("r_end = 0.30e-3", "r_end = 0.0", "line.r_end", "> 0"),
    ("level_length = 8.0", "level_length = 12.0", "line.level_length", "exceeds line.length"),
    # OD <= ID
    ("id_bottom = 7.72e-3", "id_bottom = 9.20e-3", "rod.sections[1].id_bottom", "smaller than od_bottom"),
    ("id_top = 0.76e-3", "id_top = 2.0e-3", "rod.sections[2].id_top", "smaller than od_top"),
    # steps vs window vs duration
    ("dt = 3.3333333333333335e-4 ", "dt = 2.0e-3 ", "rod.dt", "exceeds coupling.window"),
    ("dt = 3.3333333333333335e-4 ", "dt = 3.0e-4 ", "rod.dt", "does not divide coupling.window"),
    ("dt = 3.3333333333333335e-4  # s, line", "dt = 2.0e-3  # s, line", "line.dt", "exceeds coupling.window"),
    ("window = 1.0e-3", "window = 3.0e-3", "coupling.window", "does not divide run.duration"),
    ("window = 1.0e-3", "window = 2.0", "coupling.window", "must be <= 1 s"),  # exceeds run.duration: the override case below
])
def test_bad_input_names_file_and_key(old, new, key, reason):
    _bad(_edit(old, new), key, reason)


def test_a_key_where_a_table_belongs():
    text = "environment = 3\n" + FLEX.replace("[environment]\n", "").replace("gravity = 9.81", "#", 1)
    _bad(text, "environment", "must be a table")


def test_missing_tables_and_required_keys():
    tables = tomllib.loads(FLEX)
    from castsim.services.scenario import dumps_toml
    for name in ("run", "drive", "rod", "line"):
        d = {k: v for k, v in tables.items() if k != name}
        _bad(dumps_toml(d), name, "missing table")
    d = {k: v for k, v in tables.items()}
    d["run"] = {"name": "x"}
    _bad(dumps_toml(d), "run.duration", "missing")
    d = dict(tables, rod={k: v for k, v in tables["rod"].items() if k != "sections"})
    _bad(dumps_toml(d), "rod.sections", "missing")
    d = dict(tables, rod={"model": "rigid"})
    _bad(dumps_toml(d), "rod.length", "missing")
    d = dict(tables, rod=dict(tables["rod"], sections=[{"length": 1.0}]))
    _bad(dumps_toml(d), "rod.sections[0].od_bottom", "missing")


def test_optional_tables_default_and_syntax_errors():
    d = tomllib.loads(FLEX)
    from castsim.services.scenario import dumps_toml
    del d["coupling"], d["environment"]
    s = loads_scenario(dumps_toml(d))
    assert s.coupling == CouplingSettings() and s.gravity == 9.81
    _bad("[run\nduration = 1", "(toml)", "not valid TOML")
    with pytest.raises(ScenarioError) as ei:
        load_scenario("no-such-scenario")
    assert "flexible" in str(ei.value) and ei.value.key == "(file)"
    with pytest.raises(ScenarioError):
        load_scenario("/nonexistent/x.toml")


def test_load_from_a_path_names_that_file(tmp_path):
    p = tmp_path / "mine.toml"
    p.write_text(_edit("window = 1.0e-3", "window = 7.0e-3"))
    with pytest.raises(ScenarioError) as ei:
        load_scenario(p)
    assert ei.value.path == str(p) and ei.value.key == "coupling.window"
    p.write_text(_edit('name = "flexible"', "duration = 0.5\n#").replace("duration = 1.0", "", 1))
    s = load_scenario(str(p))
    assert s.name == "mine" and s.duration == 0.5 and s.n_windows == 500  # name defaults to stem


def test_overrides_revalidate_and_round_trip():
    base = load_scenario()
    s = base.with_overrides({"coupling.scheme": "implicit", "rod.model": "rigid",
                             "run.duration": 0.2, "rod.sections[2].E": 1.5e11,
                             "line.dt": 5e-4})
    assert s.coupling.scheme == "implicit" and s.duration == 0.2 and s.n_windows == 200
    # the rigid rod inherits the assembled length of the FE tubes
    assert s.rod == {"model": "rigid", "length": pytest.approx(2.81466 - 2 * 0.0623)}
    assert s.line["dt"] == 5e-4
    assert base.coupling.scheme == "one-way" and base.rod["model"] == "fe"  # unchanged
    # the recorded source reproduces the overridden scenario exactly
    again = loads_scenario(s.source)
    assert (again.rod, again.line, again.coupling, again.duration, again.drive) == \
        (s.rod, s.line, s.coupling, s.duration, s.drive)
    assert "overrides" in s.source.splitlines()[0]
    fe = base.with_overrides({"rod.sections.2.E": 1.5e11})
    assert fe.rod["sections"][2]["E"] == 1.5e11
    assert base.with_overrides({}) is base


@pytest.mark.parametrize("ov,key,reason", [
    ({"coupling.scheme": "sideways"}, "coupling.scheme", "one of"),
    ({"run.duration": 0.0005}, "coupling.window", "exceeds run.duration"),
    ({"run.duration": 0.0105}, "coupling.window", "does not divide"),
    ({"coupling.shceme": "implicit"}, "coupling.shceme", "unknown key"),
    ({"nonsense.key": 1}, "nonsense.key", "not a scenario key"),
    ({"rod.sections[7].E": 1.0}, "rod.sections[7].E", "no element"),
    ({"rod.dt": 5e-3}, "rod.dt", "exceeds coupling.window"),
])
def test_bad_overrides_name_the_key(ov, key, reason):
    with pytest.raises(ScenarioError) as ei:
        load_scenario().with_overrides(ov)
    assert ei.value.key == key and reason in ei.value.reason, str(ei.value)
    assert ei.value.path == str(scenario_file("flexible"))


def test_configure_and_common():
    s = load_scenario("rigid-paper").with_overrides({"coupling.scheme": "explicit"})
    c = s.common()
    assert RobsonDrive(**c["drive"]) == s.drive
    assert (c["window"], c["scheme"], c["gravity"]) == (1e-3, "explicit", 9.81)
    assert c["shape_every"] == 10 and c["interface_jacobian"] is True and c["n_windows"] == 1000
    rod = s.configure("r1", "rod")
    assert isinstance(rod, Configure) and rod.participant == "rod" and rod.run == "r1"
    assert rod.section == {"model": "rigid", "length": 2.69} and rod.window == 1e-3 and rod.t0 == 0.0
    line = s.configure("r1", "line")
    assert line.section == dict(s.line)
    rec = s.configure("r1", "recorder")
    assert rec.section == {"toml": s.source, "name": "rigid-paper"}
    # sections are copies: mutating one does not touch the scenario
    line.section["length"] = -1.0
    assert s.line["length"] == 10.0
    with pytest.raises(ValueError):
        s.configure("r1", "tower")


def test_sections_are_plain_data_that_survives_the_codec():
    codec = pytest.importorskip("castsim.protocol.codec")
    s = load_scenario()
    for who in ("rod", "line", "recorder"):
        msg = s.configure("c", who)
        back = codec.decode(codec.encode(msg))
        assert back.section == msg.section and back.common == msg.common
        assert not any(isinstance(v, float) and math.isnan(v) for v in back.common.values())


def test_description_is_one_line():
    base = scenario_file("rigid").read_text()
    line = next(ln for ln in base.splitlines() if ln.startswith("description = "))
    for bad, reason in (('description = """two\nlines"""', "one non-empty line"),
                        ('description = "   "', "one non-empty line"),
                        (f'description = "{"x" * 201}"', "at most 200 characters"),
                        ("description = 3", "must be a string")):
        _bad(base.replace(line, bad), "run.description", reason)
    assert loads_scenario(base).description.startswith("the paper's forward cast")


def _readme_ranges() -> dict[str, str]:
    """The scenario-key table (docs/README-scenarios.md): dotted key -> its range cell."""
    text = (Path(__file__).resolve().parents[3] / "docs" / "README-scenarios.md").read_text()
    rows, out = [ln for ln in text.splitlines() if ln.startswith("| `")], {}
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split("|")]
        if len(cells) != 5:
            continue
        prefix = None
        for k in re.findall(r"`([^`]+)`", cells[0]):
            if "." in k:
                prefix = k.rsplit(".", 1)[0]
            else:
                k = f"{prefix}.{k}"
            out[k.replace("[i]", "[]")] = cells[3]
    return out


def test_every_numeric_key_has_a_bounded_range_documented_in_the_readme():
    documented = _readme_ranges()
    tables = {"rod.sections", "rod.stations", "rod.joints"}
    assert set(KEYS) - tables <= set(documented), set(KEYS) - tables - set(documented)
    for key, k in KEYS.items():
        if k.kind in ("float", "int", "length"):
            text = k.range
            assert text is not None, f"{key} has no range"
            bounds = re.match(r"[\[(][^\])]*[\])]", text).group(0)   # "(0, 3600] s" -> "(0, 3600]"
            assert bounds in documented[key], (key, bounds, documented[key])
    assert "[0, 1e6]" in documented["rod.braking"]
