"""Implicit windows driven by the tip (`castsim.services.tip_follow`, the orchestrator's
`castsim.services.orchestrator.follow`): the real rod and line services over Zenoh.

- The line that re-solves each window's later iterations on the rod's tip itself gives
  the cast of the orchestrated line (a Step per iteration) bit for bit, with one Step
  per window to the line.
- `castsim run` (recorder, rod, line, orchestrator as processes) records every
  iteration's messages: the recorder's delivery barrier passes and the counts per key
  are the iterations'.
- A followed iteration the line refuses fails the run at once with the line's
  ErrorReply naming the field (not a step timeout), and the line service lives on to
  answer a Finish.
- Tips forged by another session for the iterations a following line would step on
  its own fail the run as a foreign publisher on the tip key, naming that session.
"""
from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import join_run
from castsim.protocol import codec, keys
from castsim.protocol.messages import TipKinematics
from castsim.recorder.reader import Recording
from castsim.services.orchestrator.coupling import run_cast
from castsim.services.orchestrator.errors import ForeignPublisher
from castsim.services.orchestrator.proxy import ParticipantFailed
from castsim.services.orchestrator.zenoh_proxy import LivelinessMonitor, ZenohProxy, wait_for_participants
from castsim.services.scenario import load_scenario

pytestmark = pytest.mark.timeout(180)

STANDIN = Path(__file__).resolve().parent / "standins" / "refusing_line.py"
IMPLICIT = {"coupling.scheme": "implicit", "coupling.interface_jacobian": True, "coupling.shape_every": 0}


def _collect(session, run: str):
    got: list = []
    lock = threading.Lock()

    def on_sample(sample) -> None:
        with lock:
            got.append((str(sample.key_expr), sample.payload.to_bytes()))

    subs = [session.declare_subscriber(k, on_sample)
            for k in (keys.tip(run), keys.tip_force(run), keys.line_diagnostics(run))]
    return got, lock, subs


def test_following_line_same_cast_one_step_per_window(spawn, zenoh_hub, run_name):
    sc = load_scenario("flexible-regularised").with_overrides({"run.duration": 0.02, **IMPLICIT})
    for who in ("rod", "line"):
        spawn([sys.executable, "-m", "castsim", who, "--run", run_name, *zenoh_hub.args()], name=who)
    session = zenoh_hub.session
    wait_for_participants(session, run_name, ["rod", "line"], timeout=60.0)
    got, lock, subs = _collect(session, run_name)
    runs = {}
    with LivelinessMonitor(session, run_name) as monitor, \
            ZenohProxy(session, run_name, "rod", "rod", timeout=60.0, monitor=monitor) as rod, \
            ZenohProxy(session, run_name, "line", "line", timeout=60.0, monitor=monitor) as line:
        for follow in (False, True, False):  # and back: a followed run leaves the line as it was
            with lock:
                got.clear()
            before = {(p.name, t): p.sent[t] for p in (rod, line) for t in ("step", "restore", "checkpoint")}
            r = run_cast(sc, rod, line, run=run_name, finish=False, follow_tip=follow)
            sent = {k: (rod if k[0] == "rod" else line).sent[k[1]] - v for k, v in before.items()}
            its = int(r.iterations.sum())
            deadline = time.monotonic() + 30.0  # the subscription may lag the Acks a little
            while time.monotonic() < deadline:
                with lock:
                    if len(got) >= 3 * its:
                        break
                time.sleep(0.05)
            with lock:
                runs.setdefault(follow, []).append((r, sent, sorted(got)))
        rod.finish()
        line.finish()
    for s in subs:
        s.undeclare()
    (r0, sent0, data0), (r2, _, data2) = runs[False]
    (r1, sent1, data1), = runs[True]
    its, n = int(r0.iterations.sum()), r0.windows
    assert its > n  # re-solves happened
    assert sent0[("line", "step")] == its and sent0[("rod", "step")] == its
    assert sent1[("line", "step")] == n and sent1[("rod", "step")] == its  # one line Step per window
    assert all(v == 0 for k, v in sent1.items() if k[1] != "step")
    assert len(data0) == 3 * its and data1 == data0 and data2 == data0  # every message, bit for bit
    for r in (r1, r2):
        assert list(r.iterations) == list(r0.iterations) and list(r.residuals) == list(r0.residuals)
        assert r.interface_work == r0.interface_work and r.peak_fly_speed == r0.peak_fly_speed
        assert r.line_energy_change == r0.line_energy_change


def test_castsim_run_records_every_followed_iteration(castsim, tmp_path):
    rc, out, err = castsim.run("run", "flexible-regularised", "--coupling", "implicit", "--interface-jacobian", "on", "--duration", "0.02",
                               "--out", "imp.mcap", "--run", "follow", "--json", "--quiet", timeout=170.0)
    assert rc == 0, err[-3000:]
    rec = Recording.open(tmp_path / "imp.mcap")
    its = int(rec.status()["iterations"].sum())
    assert its > 20  # 20 windows, re-solved
    for key in (keys.tip("follow"), keys.tip_force("follow"), keys.line_diagnostics("follow"),
                keys.relaxed_force("follow")):
        assert rec.count(key) == its, key


def test_refused_followed_iteration_fails_at_once_naming_the_field(spawn, zenoh_hub, run_name):
    at = 3
    sc = load_scenario("flexible-regularised").with_overrides({"run.duration": 0.01, **IMPLICIT})
    spawn([sys.executable, "-m", "castsim", "rod", "--run", run_name, *zenoh_hub.args()], name="rod")
    line_proc = spawn([sys.executable, str(STANDIN), "--at", str(at), "--run", run_name, *zenoh_hub.args()],
                      name="line")
    session = zenoh_hub.session
    wait_for_participants(session, run_name, ["rod", "line"], timeout=60.0)
    timeout = 120.0  # the step timeout: the failure must not be one
    with LivelinessMonitor(session, run_name) as monitor, \
            ZenohProxy(session, run_name, "rod", "rod", timeout=timeout, monitor=monitor) as rod, \
            ZenohProxy(session, run_name, "line", "line", timeout=timeout, monitor=monitor) as line:
        t0 = time.monotonic()
        with pytest.raises(ParticipantFailed) as err:
            run_cast(sc, rod, line, run=run_name, follow_tip=True)
        elapsed = time.monotonic() - t0
        assert line.sent["step"] == at + 1  # it was following: one Step per window
        # the failed participant is not sent Finish by the run: the line service lives on and answers one
        assert line.finish("test").request == "finish"
    e = err.value
    assert e.participant == "line" and e.window == at, str(e)
    assert "TipKinematics.acc" in str(e) and "refused window 3, iteration 1" in str(e), str(e)
    assert elapsed < timeout, elapsed
    assert line_proc.wait(60.0) == 0  # and then exits cleanly


def test_forged_tips_for_followed_iterations_fail_the_run_as_a_foreign_publisher(spawn, zenoh_hub, run_name):
    sc = load_scenario("flexible-regularised").with_overrides({"run.duration": 0.01, **IMPLICIT})
    for who in ("rod", "line"):
        spawn([sys.executable, "-m", "castsim", who, "--run", run_name, *zenoh_hub.args()], name=who)
    session = zenoh_hub.session
    wait_for_participants(session, run_name, ["rod", "line"], timeout=60.0)
    z = np.zeros(2)
    # the forger joins after the orchestrator's subscribers exist: a session opening learns
    # the declarations already made, so its puts reach them (joined first, its early puts
    # could miss a subscriber declared after it, and the test raced)
    with LivelinessMonitor(session, run_name) as monitor, \
            ZenohProxy(session, run_name, "rod", "rod", timeout=60.0, monitor=monitor) as rod, \
            ZenohProxy(session, run_name, "line", "line", timeout=60.0, monitor=monitor) as line, \
            join_run(zenoh_hub.endpoint) as other:
        for k in range(int(sc.n_windows)):  # waiting in the line's tip buffer before the run starts
            other.put(keys.tip(run_name), codec.encode(
                TipKinematics(window=k, iteration=1, t=(k + 1) * 1e-3, pos=z, vel=z, acc=z)))
        with pytest.raises(ForeignPublisher) as err:
            run_cast(sc, rod, line, run=run_name, follow_tip=True)
        assert err.value.key == keys.tip(run_name) and err.value.source == str(other.zid()), str(err.value)
