"""One-way credit (`Step.windows`, issue 13): the real rod and line services stepped over
Zenoh with a credit of several windows per Step give the line exactly the results of one
Step per window, with ≥ 10× fewer control round trips per simulated second, and (issue 22,
the lean wire) a credit's data in one batch per key (`castsim.protocol.batch`) that
unpacks to the lock-step run's messages, bit for bit."""
from __future__ import annotations

import sys
import threading

import pytest

from castsim.protocol import batch, codec, keys
from castsim.services.orchestrator.coupling import CREDIT, run_cast
from castsim.services.orchestrator.zenoh_proxy import LivelinessMonitor, ZenohProxy, wait_for_participants
from castsim.services.scenario import load_scenario

pytestmark = pytest.mark.timeout(120)

DURATION = 0.12  # s: 120 windows of 1 ms


def grants(n: int, credit: int) -> int:
    """Steps per participant for n windows: the grants ramp up 1, 1, 2, 4, … to ``credit``."""
    k = steps = 0
    while k < n:
        k += min(credit, n - k, max(1, k))
        steps += 1
    return steps


def per_window(samples: list[tuple[str, bytes]]) -> list[tuple[str, bytes]]:
    """(key, payload) with every batch replaced by its messages, each encoded on its own."""
    out = []
    for key, data in samples:
        if batch.is_batch(data):
            out.extend((key, codec.encode(m)) for m in batch.decode(data).messages())
        else:
            out.append((key, data))
    return out


def test_credit_same_line_results_fewer_round_trips(spawn, zenoh_hub, run_name):
    sc = load_scenario("flexible-regularised").with_overrides({"run.duration": DURATION})
    n = int(sc.n_windows)
    assert n == 120 and CREDIT >= 10
    for who, cmd in (("rod", "rod"), ("line", "line")):
        spawn([sys.executable, "-m", "castsim", cmd, "--run", run_name, *zenoh_hub.args()], name=who)
    session = zenoh_hub.session
    wait_for_participants(session, run_name, ["rod", "line"], timeout=60.0)
    got: list[bytes] = []
    lock = threading.Lock()

    def on_sample(sample) -> None:
        with lock:
            got.append((str(sample.key_expr), sample.payload.to_bytes()))

    subs = [session.declare_subscriber(k, on_sample)
            for k in (keys.tip_force(run_name), keys.line_diagnostics(run_name), keys.tip(run_name))]
    runs = {}
    with LivelinessMonitor(session, run_name) as monitor, \
            ZenohProxy(session, run_name, "rod", "rod", timeout=30.0, monitor=monitor) as rod, \
            ZenohProxy(session, run_name, "line", "line", timeout=30.0, monitor=monitor) as line:
        for credit in (1, None, 7):  # a Step per window; the default credit; one not dividing n
            with lock:
                got.clear()
            sent0 = rod.sent["step"] + line.sent["step"]
            r = run_cast(sc, rod, line, run=run_name, credit=credit, finish=False)
            steps = rod.sent["step"] + line.sent["step"] - sent0
            deadline = threading.Event()
            for _ in range(100):  # the subscription may lag the Acks a little
                with lock:
                    if len(per_window(got)) >= 3 * n:
                        break
                deadline.wait(0.05)
            with lock:
                data = sorted(per_window(got))
                puts = len(got)
            runs[credit] = (r, steps, data, puts)
        rod.finish()
        line.finish()
    for s in subs:
        s.undeclare()
    lock_step, credited, odd = runs[1], runs[None], runs[7]
    assert lock_step[1] == 2 * n  # one Step per window to each participant
    assert credited[1] == 2 * grants(n, CREDIT)  # one per credit
    assert lock_step[1] / credited[1] >= 10
    assert odd[1] == 2 * grants(n, 7)
    # every window's tip, line force and diagnostics, published bit-identically
    assert len(lock_step[2]) == 3 * n
    assert credited[2] == lock_step[2] and odd[2] == lock_step[2]
    # ... in one put per key and credit Step (the ramp's one-window Steps unbatched)
    assert lock_step[3] == 3 * n
    assert credited[3] == 3 * grants(n, CREDIT) and odd[3] == 3 * grants(n, 7)
    assert credited[0].peak_fly_speed == lock_step[0].peak_fly_speed
    assert credited[0].line_energy_change == lock_step[0].line_energy_change
    assert credited[0].interface_work == lock_step[0].interface_work


def test_restore_merged_into_step_same_result_fewer_requests(spawn, zenoh_hub, run_name):
    """Implicit coupling over Zenoh with the real services: Step(restore=True) instead of
    Restore + Step, and the window's first Step with checkpoint=True instead of
    Checkpoint + Step, give the same cast bit for bit, with no Restore or Checkpoint sent."""
    sc = load_scenario("flexible-regularised").with_overrides({
        "run.duration": 0.01, "coupling.scheme": "implicit", "coupling.interface_jacobian": True})
    for who, cmd in (("rod", "rod"), ("line", "line")):
        spawn([sys.executable, "-m", "castsim", cmd, "--run", run_name, *zenoh_hub.args()], name=who)
    session = zenoh_hub.session
    wait_for_participants(session, run_name, ["rod", "line"], timeout=60.0)
    got: list = []
    lock = threading.Lock()

    def on_sample(sample) -> None:
        with lock:
            got.append((str(sample.key_expr), sample.payload.to_bytes()))

    subs = [session.declare_subscriber(k, on_sample) for k in (keys.tip_force(run_name), keys.tip(run_name))]
    runs = {}
    with LivelinessMonitor(session, run_name) as monitor, \
            ZenohProxy(session, run_name, "rod", "rod", timeout=30.0, monitor=monitor) as rod, \
            ZenohProxy(session, run_name, "line", "line", timeout=30.0, monitor=monitor) as line:
        for merge in (False, True):
            with lock:
                got.clear()
            before = {t: rod.sent[t] + line.sent[t] for t in ("step", "restore", "checkpoint")}
            r = run_cast(sc, rod, line, run=run_name, merge_restore=merge, finish=False,
                         follow_tip=False)  # the line's Steps too (test_follow_tip: without them)
            sent = {t: rod.sent[t] + line.sent[t] - before[t] for t in before}
            its = int(r.iterations.sum())
            for _ in range(100):
                with lock:
                    if len(got) >= 2 * its:
                        break
                threading.Event().wait(0.05)
            with lock:
                runs[merge] = (r, sent, sorted(got))
        rod.finish()
        line.finish()
    for s in subs:
        s.undeclare()
    (r0, sent0, data0), (r1, sent1, data1) = runs[False], runs[True]
    its = int(r0.iterations.sum())
    assert its > r0.windows  # re-solves happened
    assert sent0 == {"step": 2 * its, "restore": 2 * (its - r0.windows), "checkpoint": 2 * r0.windows}
    assert sent1 == {"step": 2 * its, "restore": 0, "checkpoint": 0}
    assert data1 == data0 and len(data0) == 2 * its
    assert r1.interface_work == r0.interface_work and list(r1.iterations) == list(r0.iterations)
