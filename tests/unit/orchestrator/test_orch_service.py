"""`castsim orchestrator` as a process, driving the stand-in participants (orch_serve.py)
over Zenoh on loopback; compared with the same cast run in-process."""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from orch_standins import MassSpringLine, Params, SpringRod
from castsim.services.orchestrator.inprocess import run_in_process
from castsim.services.orchestrator.service import build_parser, overrides_from_args
from castsim.services.scenario import load_scenario

pytestmark = pytest.mark.timeout(60)

SERVE = str(Path(__file__).parent / "orch_serve.py")


def start_participants(spawn, hub, run, *, line_sleep=0.0, recorder=True, out=None):
    """Stand-in rod and line; the real recorder (``castsim record --out out``): its
    Finish Ack reports the counts the orchestrator checks."""
    procs = {}
    for kind in ("rod", "line"):
        extra = ["--sleep", str(line_sleep)] if kind == "line" and line_sleep else []
        procs[kind] = spawn([sys.executable, SERVE, kind, "--run", run, *hub.args(), *extra], name=kind)
    if recorder:
        procs["recorder"] = spawn([sys.executable, "-m", "castsim", "record", "--out", str(out), "--run", run,
                                   *hub.args()], name="recorder")
    return procs


def orchestrator(spawn, hub, run, *args):
    return spawn([sys.executable, "-m", "castsim.services.orchestrator", "rigid", "--run", run,
                  "--progress-json", *hub.args(), *args], name="orchestrator")


def json_lines(text):
    out = []
    for line in text.splitlines():
        line = line.strip()
        if line.startswith("{"):
            out.append(json.loads(line))
    return out


def test_flags_become_overrides():
    args = build_parser().parse_args(["rigid", "--coupling", "implicit", "--duration", "0.1",
                                      "--interface-jacobian", "off", "--set", "coupling.tol=1e-9",
                                      "--set", "rod.model=\"rigid\"", "--relaxation", "iqn-ils"])
    ov = overrides_from_args(args)
    assert ov == {"coupling.scheme": "implicit", "run.duration": 0.1,
                  "coupling.interface_jacobian": False, "coupling.tol": 1e-9,
                  "rod.model": "rigid", "coupling.relaxation": "iqn-ils"}
    sc = load_scenario("rigid").with_overrides(ov)
    assert sc.coupling.scheme == "implicit" and sc.n_windows == 100 and not sc.coupling.interface_jacobian


def test_zenoh_run_matches_in_process(spawn, zenoh_hub, run_name, tmp_path):
    start_participants(spawn, zenoh_hub, run_name, out=tmp_path / "rec.mcap")
    orch = orchestrator(spawn, zenoh_hub, run_name, "--coupling", "implicit", "--duration", "0.05",
                        "--relaxation", "iqn-ils", "--tol", "1e-9")
    assert orch.wait(40) == 0, orch.log()
    lines = json_lines(orch.log())
    summary = lines[-1]
    assert summary["type"] == "summary", lines[-3:]
    assert summary["windows"] == 50 and summary["scheme"] == "implicit"
    statuses = [x for x in lines if x["type"] == "status"]
    assert statuses and statuses[-1]["window"] == 49
    sc = load_scenario("rigid").with_overrides({"coupling.scheme": "implicit", "run.duration": 0.05,
                                                "coupling.relaxation": "iqn-ils", "coupling.tol": 1e-9})
    local = run_in_process(sc, rod_adapter=SpringRod(Params()), line_adapter=MassSpringLine(Params()))
    # the same algorithm on the same numbers: equal to rounding (msgpack carries float64 exactly)
    assert summary["iterations"] == local.iterations.tolist()
    for k in ("interface_work", "line_energy_change", "air_work", "peak_fly_speed"):
        assert summary[k] == pytest.approx(getattr(local, k), rel=1e-12, abs=1e-15), k


def test_missing_participant_is_named(spawn, zenoh_hub, run_name, tmp_path):
    start_participants(spawn, zenoh_hub, run_name, recorder=False)
    orch = orchestrator(spawn, zenoh_hub, run_name, "--duration", "0.01", "--wait-timeout", "1.5")
    assert orch.wait(30) == 1
    err = json_lines(orch.log())[-1]
    assert err["type"] == "error" and "recorder" in err["participant"]


STEP_TIMEOUT = 30.0  # s: a failure noticed by the lost token comes long before it (the promise)


def test_killing_the_line_fails_the_run_by_its_lost_token(spawn, zenoh_hub, run_name, tmp_path):
    procs = start_participants(spawn, zenoh_hub, run_name, out=tmp_path / "rec.mcap", line_sleep=0.01)
    orch = orchestrator(spawn, zenoh_hub, run_name, "--coupling", "explicit", "--duration", "5",
                        "--step-timeout", f"{STEP_TIMEOUT:g}")
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not any(x["type"] == "status" for x in json_lines(orch.log())):
        time.sleep(0.05)
    time.sleep(0.3)
    procs["line"].kill()
    killed = time.monotonic()
    code = orch.wait(2 * STEP_TIMEOUT)
    elapsed = time.monotonic() - killed
    assert code == 1 and elapsed < STEP_TIMEOUT / 2, (elapsed, orch.log())
    assert "liveliness token lost" in json_lines(orch.log())[-1]["message"]
    err = json_lines(orch.log())[-1]
    assert err["type"] == "error" and err["participant"] == "line"
    assert err["window"] is not None and err["t"] is not None and "line" in err["message"]
    # the survivors were told and exit cleanly (the recorder last, so it finalizes)
    assert procs["rod"].wait(30) == 0 and procs["recorder"].wait(30) == 0


def test_killing_the_rod_fails_the_run_by_its_lost_token(spawn, zenoh_hub, run_name, tmp_path):
    # pipelined: the line is waiting for a tip that will never come when the rod dies
    procs = start_participants(spawn, zenoh_hub, run_name, out=tmp_path / "rec.mcap")
    orch = orchestrator(spawn, zenoh_hub, run_name, "--coupling", "implicit", "--duration", "20",
                        "--step-timeout", f"{STEP_TIMEOUT:g}")
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not any(x["type"] == "status" for x in json_lines(orch.log())):
        time.sleep(0.05)
    time.sleep(0.3)
    procs["rod"].kill()
    killed = time.monotonic()
    code = orch.wait(2 * STEP_TIMEOUT)
    assert code == 1 and time.monotonic() - killed < STEP_TIMEOUT / 2, orch.log()
    err = json_lines(orch.log())[-1]
    assert err["type"] == "error" and err["participant"] == "rod" and err["window"] is not None
    assert procs["recorder"].wait(30) == 0


def test_sigterm_ends_the_run_and_finishes_the_participants(spawn, zenoh_hub, run_name, tmp_path):
    import signal

    procs = start_participants(spawn, zenoh_hub, run_name, out=tmp_path / "rec.mcap", line_sleep=0.005)
    orch = orchestrator(spawn, zenoh_hub, run_name, "--coupling", "explicit", "--duration", "20")
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not any(x["type"] == "status" for x in json_lines(orch.log())):
        time.sleep(0.05)
    orch.signal(signal.SIGTERM)
    assert orch.wait(30) == 1
    err = json_lines(orch.log())[-1]
    assert err["type"] == "error" and "SIGTERM" in err["message"]
    assert all(p.wait(30) == 0 for p in procs.values())  # each got Finish and exited
    assert "finish: failed: interrupted by signal SIGTERM" in procs["recorder"].log()


def test_more_sigterms_while_it_stops_give_no_traceback_and_exit_1(spawn, zenoh_hub, run_name, tmp_path):
    """SIGTERM, then more every 0.5 ms until it has gone: those landing while the first one's
    stop unwinds (Finish to every participant, then the handlers) are a stop already under
    way — no traceback, the documented exit 1 (not killed by a signal), the participants told."""
    import signal

    procs = start_participants(spawn, zenoh_hub, run_name, out=tmp_path / "rec.mcap", line_sleep=0.005)
    orch = orchestrator(spawn, zenoh_hub, run_name, "--coupling", "explicit", "--duration", "20")
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not any(x["type"] == "status" for x in json_lines(orch.log())):
        time.sleep(0.05)
    sent, deadline = 0, time.monotonic() + 30
    while orch.poll() is None and time.monotonic() < deadline:
        orch.signal(signal.SIGTERM)
        sent += 1
        time.sleep(0.0005)
    assert orch.wait(30) == 1 and sent >= 2, (sent, orch.log())
    assert "Traceback" not in orch.log(), orch.log()
    err = json_lines(orch.log())[-1]
    assert err["type"] == "error" and "SIGTERM" in err["message"]
    assert all(p.wait(30) == 0 for p in procs.values())   # each got Finish and exited


def test_diverging_explicit_run_exits_1_naming_the_force(spawn, zenoh_hub, run_name, tmp_path):
    procs = start_participants(spawn, zenoh_hub, run_name, out=tmp_path / "rec.mcap")
    orch = orchestrator(spawn, zenoh_hub, run_name, "--coupling", "explicit", "--interface-jacobian", "off",
                        "--duration", "0.1")
    assert orch.wait(30) == 1
    err = json_lines(orch.log())[-1]
    assert err["type"] == "error" and err["error"] == "CouplingDiverged"
    assert f"window {err['window']}" in err["message"] and "max_force" in err["message"]
    assert all(p.wait(30) == 0 for p in procs.values())


def test_in_process_record_keys(run_name):
    sc = load_scenario("rigid").with_overrides({"coupling.scheme": "implicit", "run.duration": 0.005})
    got: list = []
    run_in_process(sc, run=run_name, record=lambda k, m: got.append((k, m.TYPE)),
                   rod_adapter=SpringRod(Params()), line_adapter=MassSpringLine(Params()))
    kinds = {k.rsplit("/", 2)[-2] + "/" + k.rsplit("/", 1)[-1]: t for k, t in got}
    assert kinds == {"rod/tip": "tip_kinematics", "line/tip_force": "tip_force",
                     "line/diagnostics": "line_diagnostics", "orchestrator/tip_force": "tip_force",
                     "orchestrator/status": "status"}
    assert sum(1 for k, t in got if t == "status") == 5
    assert np.all([k.startswith(f"castsim/{run_name}/") for k, _ in got])
