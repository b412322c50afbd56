"""Only the run's participants speak for it (issue 11 item 3), with real processes on
loopback: a second publisher on a participant's data key, a foreign Configure/Finish to
the recorder, each end the run with exit 1 and a message naming the key ("foreign publisher"),
a second run with the same run id on one router is refused before it starts anything
("duplicate run id"), and a forged result never becomes the run's result.

The check (docs/README-deploy.md, "Who may speak for a run"): every session stamps its
samples with its own id (zenoh timestamping); the orchestrator pins each participant's
session from its control replies and compares every sample on its keys with it; the
recorder gets those sessions in its Configure and accepts control only from the
orchestrator that configured it.
"""
from __future__ import annotations

import json
import sys
import time

import numpy as np
import pytest

from conftest import join_run, wait_reachable, wait_status
from castsim.protocol import codec, keys
from castsim.protocol.messages import Configure, ErrorReply, Finish, LineDiagnostics, TipKinematics
from castsim.protocol.session import free_tcp_port
from castsim.recorder.reader import Recording


def _doc(p, timeout=120):
    out, err = p.communicate(timeout=timeout)
    lines = [ln for ln in out.splitlines() if ln.strip()]
    assert lines, err[-3000:]
    doc = json.loads(lines[-1])
    return p.returncode, doc, err


def _numbers(doc) -> list[float]:
    """Every number anywhere in a JSON document."""
    if isinstance(doc, dict):
        return [x for v in doc.values() for x in _numbers(v)]
    if isinstance(doc, list):
        return [x for v in doc for x in _numbers(v)]
    if isinstance(doc, (int, float)) and not isinstance(doc, bool):
        return [float(doc)]
    return []


def _forged(run: str, kind: str):
    if kind == "tip":
        z = np.zeros(2)
        return keys.tip(run), TipKinematics(window=2000, iteration=0, t=2.001, pos=z, vel=z, acc=z)
    # a forged result: a 499 m/s fly, for a window the run has not reached yet
    fly = np.array([499.0, 0.0])
    return keys.line_diagnostics(run), LineDiagnostics(
        window=2000, t=2.001, first_vel=fly, last_vel=fly, fly_vel=fly, kinetic=1e3, potential=0.0,
        work_tip=0.0, work_air=0.0)


@pytest.mark.parametrize("kind", ["tip", "diagnostics"])
def test_a_second_publisher_on_a_participants_key_ends_the_run(castsim, tmp_path, kind, run_secret):
    run = f"fp{kind}"
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    p = castsim.start("run", "rigid-paper", "--duration", "3", "--run", run, "--listen", ep,
                      "--out", "fp.mcap", "--json", "--quiet", env=run_secret.env())
    key, msg = _forged(run, kind)
    with join_run(ep, run_secret) as s:
        wait_status(s, run, 50)
        wait_reachable(s, run, {"orchestrator", "recorder"})  # the forgery must reach them
        s.put(key, codec.encode(msg))
    rc, doc, err = _doc(p)
    assert rc == 1, (rc, doc, err[-2000:])
    assert doc["ok"] is False and "foreign publisher" in doc["error"] and key in doc["error"], doc
    assert 499.0 not in _numbers(doc)  # not as a number: ids and paths may hold the digits
    rec = Recording.open(tmp_path / "fp.mcap")
    if kind == "diagnostics":  # the recorder refused the forged sample: not in the file
        diag = rec.line_diagnostics(committed=False)
        assert len(diag["t"]) > 0
        assert not np.any(np.isclose(diag["fly_vel"][:, 0], 499.0)), "the forged fly speed was written"
        assert not np.any(np.isclose(diag["t"], 2.001)), "a sample for the forged instant was written"
    else:
        assert 2000 not in set(rec.tip()["window"].tolist())


def test_foreign_configure_and_finish_to_the_recorder_are_refused_and_end_the_run(castsim, tmp_path, run_secret):
    run = "fctl"
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    p = castsim.start("run", "rigid-paper", "--duration", "3", "--run", run, "--listen", ep,
                      "--out", "fctl.mcap", "--json", "--quiet", env=run_secret.env())
    with join_run(ep, run_secret) as s:
        wait_status(s, run, 50)
        wait_reachable(s, run, {"recorder"})
        forged = Configure(run=run, participant="recorder", t0=0.0, window=1e-3,
                           section={"toml": "name = 'forged'\n", "name": "forged"}, common={})
        for msg in (forged, Finish(reason="forged")):
            replies = list(s.get(keys.ctl(run, "recorder"), payload=codec.encode(msg), timeout=10.0))
            assert len(replies) == 1 and replies[0].ok is not None
            answer = codec.decode(replies[0].ok.payload.to_bytes())
            assert isinstance(answer, ErrorReply) and "foreign" in answer.message, answer
    rc, doc, err = _doc(p)
    assert rc == 1, (rc, doc, err[-2000:])
    assert "foreign publisher" in doc["error"] and keys.ctl(run, "recorder") in doc["error"], doc
    rec = Recording.open(tmp_path / "fctl.mcap")  # the recording went on and was finalized
    assert rec.scenario_name != "forged"
    assert len(rec.tip()["window"]) == 3000
    # the provenance says the run failed and why (it said "ending completed")
    assert rec.ending.startswith("failed: foreign publisher on " + keys.ctl(run, "recorder")), rec.ending
    assert rec.provenance["ending"] == rec.ending and "refused 2 message(s)" in rec.ending, rec.provenance


def test_a_second_run_with_the_same_run_id_on_one_router_is_refused_and_the_first_goes_on(castsim, tmp_path):
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = castsim.start("router", "--listen", ep)
    try:
        # long enough that run a is still going when b starts, however fast the machine
        common = ("run", "rigid-paper", "--duration", "6", "--run", "dup", "--connect", ep, "--json", "--quiet")
        a = castsim.start(*common, "--out", "a.mcap")
        with join_run(ep, mode="client") as s:
            wait_status(s, "dup", 50)
            b = castsim.start(*common, "--out", "b.mcap")
            rc_b, doc_b, err_b = _doc(b)
            a_running = a.poll() is None
        rc_a, doc_a, err_a = _doc(a)
    finally:
        router.terminate()
        router.wait(10)
    assert a_running, "run a ended before b was refused: the test proves nothing"
    assert rc_b == 1 and "duplicate run id" in doc_b["error"], (doc_b, err_b[-2000:], "run a:", rc_a, doc_a)
    assert "castsim/dup/@alive/" in doc_b["error"], doc_b
    assert not (tmp_path / "b.mcap").exists(), "b started a recorder"
    # b never started a participant, so nothing of it reached a: a completes, exit 0
    assert rc_a == 0 and doc_a["ok"] is True, (doc_a, err_a[-2000:])
    assert len(Recording.open(tmp_path / "a.mcap").tip()["window"]) == 6000


# -- the orchestrator's proxy alone, against stand-in participants on the test's hub
from pathlib import Path  # noqa: E402

from castsim.protocol.messages import Step  # noqa: E402
from castsim.services.orchestrator.errors import DuplicateRun, ForeignPublisher  # noqa: E402
from castsim.services.orchestrator.zenoh_proxy import ZenohProxy, wait_for_participants  # noqa: E402

STANDIN = str(Path(__file__).parent / "standins" / "analytic.py")


def _rod_configure(run):
    return Configure(run=run, participant="rod", t0=0.0, window=1e-3,
                     section={"length": 2.5, "omega": 8.0, "theta0": 0.4}, common={})


def test_the_proxy_pins_the_rods_session_and_names_a_foreign_sample(spawn, zenoh_hub, run_name):
    spawn([sys.executable, STANDIN, "rod", "--run", run_name, *zenoh_hub.args()], name="rod")
    wait_for_participants(zenoh_hub.session, run_name, ["rod"], timeout=15.0)
    with ZenohProxy(zenoh_hub.session, run_name, "rod", "rod", timeout=5.0) as rod:
        rod.configure(_rod_configure(run_name))
        assert rod.owner and rod.owner != str(zenoh_hub.session.zid())
        out = rod.step(Step(window=0, iteration=0, t0=0.0, dt=1e-3))
        rod.check(0, 1e-3)  # the rod's own tip: fine
        z = np.zeros(2)
        forged = TipKinematics(window=1, iteration=0, t=2e-3, pos=z, vel=z, acc=z)
        with join_run(zenoh_hub.endpoint) as other:
            other.put(keys.tip(run_name), codec.encode(forged))
            deadline = time.monotonic() + 30  # ends as soon as it is seen: load decides when
            with pytest.raises(ForeignPublisher) as ei:
                while time.monotonic() < deadline:
                    rod.check(0, 1e-3)
                    time.sleep(0.02)
            assert ei.value.source == str(other.zid()) and ei.value.owner == rod.owner
            assert keys.tip(run_name) in str(ei.value)
            # the forged tip was never collected: the next step gets the rod's own
            out = rod.step(Step(window=1, iteration=0, t0=1e-3, dt=1e-3))
            assert np.linalg.norm(out[0].pos) > 1.0
        assert out[0].TYPE == "tip_kinematics"


def test_a_second_rod_of_the_same_run_is_a_duplicate_run_id(spawn, zenoh_hub, run_name):
    for i in range(2):
        spawn([sys.executable, STANDIN, "rod", "--run", run_name, *zenoh_hub.args()], name=f"rod{i}")
    wait_for_participants(zenoh_hub.session, run_name, ["rod"], timeout=15.0)
    time.sleep(1.0)  # both queryables known
    with ZenohProxy(zenoh_hub.session, run_name, "rod", "rod", timeout=5.0) as rod:
        rod.configure(_rod_configure(run_name))
        deadline = time.monotonic() + 30  # the second replier is seen when zenoh routes to it: load decides when
        with pytest.raises(DuplicateRun) as ei:
            while time.monotonic() < deadline:
                rod.check(0, 0.0)
                time.sleep(0.02)
        assert len(ei.value.sessions) == 2 and keys.ctl(run_name, "rod") in str(ei.value)
