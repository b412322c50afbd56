"""castsim.recorder.provenance: descriptions of what ran, the record's bounds, and the
record every McapRecorder file ends with (read with mcap's own reader)."""
from __future__ import annotations

import json
import socket

import pytest
from mcap.reader import make_reader

from castsim.recorder import provenance as prov
from castsim.recorder.conventions import software_version
from castsim.recorder.writer import McapRecorder
from castsim.services.scenario import load_scenario


def test_time_steps_read_as_people_write_them():
    assert prov.format_dt(1e-3) == "1 ms"
    assert prov.format_dt(1e-4) == "0.1 ms"
    assert prov.format_dt(2.5e-4) == "0.25 ms"
    assert prov.format_dt(1e-3 / 3) == "1/3 ms"
    assert prov.format_dt(2e-3 / 3) == "2/3 ms"


def test_builtin_participants_and_coupling_are_described():
    flex = load_scenario("flexible")
    assert prov.describe_builtin(flex, "rod") == "rod_fe, 30 elements, generalized-alpha rho_inf 0.9 dt 1/3 ms"
    assert prov.describe_builtin(load_scenario("rigid"), "rod") == "rigid_rod, analytic, length 2.69 m"
    assert prov.describe_builtin(flex, "line") == \
        "fly_line, 960 elements, 10 m, sdirk2 dt 1/3 ms, EI 0.0001 N·m², eta 0.005 s, leader 2.7 m, " \
        "leader eta 0.001 s, fly 0.0001 kg"
    assert prov.describe_builtin(load_scenario("flexible-regularised"), "line") == \
        "fly_line, 120 elements, 10 m, sdirk2 dt 1/3 ms, EI 0.001 N·m², eta 0.05 s, leader 2.7 m, fly 0.0001 kg"
    assert prov.describe_builtin(load_scenario("rigid-paper"), "line") == \
        "fly_line, 30 elements, 10 m, rk4 dt 1 ms, Robson chain"
    implicit = flex.with_overrides({"coupling.scheme": "implicit", "coupling.relaxation": "iqn-ils"})
    text = prov.describe_coupling(implicit.coupling)
    assert text.startswith("implicit, window 1 ms, interface Jacobian on, relaxation iqn-ils")
    fields = prov.run_provenance(implicit, line_command="my-line --fast", command="castsim run x")
    assert fields["line"] == "third-party: my-line --fast" and fields["line_command"] == "my-line --fast"
    assert fields["line_version"] == prov.NOT_REPORTED
    assert fields["rod_version"] == f"castsim {software_version()} (built-in)"
    assert fields["command"] == "castsim run x"
    assert json.loads(fields["coupling_json"])["relaxation"] == "iqn-ils"
    with pytest.raises(ValueError, match="role"):
        prov.describe_builtin(flex, "reel")


def test_ack_fields_keep_the_version_and_drop_bulk():
    f = prov.ack_fields("line", {"version": "spring 2.1", "state": "x" * 10_000, "elements": 3,
                                 "bad": float("nan")})
    assert f["line_version"] == "spring 2.1"
    ack = json.loads(f["line_ack"])
    assert ack == {"version": "spring 2.1", "elements": 3, "bad": "nan"}
    assert "line_version" not in prov.ack_fields("line", {})


def test_validate_bounds_what_arrives_over_the_network():
    assert prov.validate({"a": "b", "n": 3}) == {"a": "b", "n": "3"}
    assert len(prov.validate({"long": "x" * 10_000})["long"]) == prov.MAX_VALUE
    for bad, what in ((42, "map"), ({"a": {"b": 1}}, "a: expected str"),
                      ({str(i): "" for i in range(prov.MAX_KEYS + 1)}, "keys"), ({"": "x"}, "key")):
        with pytest.raises(ValueError, match=what):
            prov.validate(bad)


def test_every_recording_ends_with_provenance(tmp_path, monkeypatch):
    monkeypatch.setenv(prov.COMMAND_ENV, "castsim run rigid --duration 0.05")
    path = tmp_path / "a.mcap"
    rec = McapRecorder(path, run="r")
    rec.update_provenance({"rod": "rigid_rod, analytic, length 2.69 m"})
    rec.close(ending="failed: diverged")
    with open(path, "rb") as f:
        records = [m.metadata for m in make_reader(f).iter_metadata() if m.name == "provenance"]
    assert len(records) == 1
    p = records[0]
    assert p["command"] == "castsim run rigid --duration 0.05" and p["host"] == socket.gethostname()
    assert p["ending"] == "failed: diverged" and p["end_utc"] >= p["start_utc"]
    assert p["rod"] == "rigid_rod, analytic, length 2.69 m" and p["castsim"] == software_version()
