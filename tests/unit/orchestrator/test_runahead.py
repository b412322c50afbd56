"""One-way run-ahead (`run_cast` with proxies that keep several steps in flight): the
rod is stepped ahead of the line, the two solve concurrently, and the cast is the
lock-step one exactly. The participants are the analytic stand-ins, each served by its
own thread (a stand-in for its process), the line taking the tip from a mailbox the
rod's thread fills (a stand-in for the subscription)."""
from __future__ import annotations

import queue
import threading
import time
from concurrent.futures import Future

import pytest

from orch_standins import MassSpringLine, Params, SpringRod, scenario
from castsim.services.adapter import AdapterError
from castsim.services.orchestrator.coupling import RUN_AHEAD, CouplingError, run_cast
from castsim.services.orchestrator.inprocess import InProcessProxy
from castsim.services.orchestrator.proxy import ParticipantFailed

P = Params()
pytestmark = pytest.mark.timeout(60)


class Mailbox:
    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.tips: dict = {}

    def post(self, m) -> None:
        if m.TYPE == "tip_kinematics":
            with self.cond:
                self.tips[(m.window, m.iteration)] = m
                self.cond.notify_all()

    def take(self, key, timeout):
        with self.cond:
            if not self.cond.wait_for(lambda: key in self.tips, timeout):
                raise AdapterError(f"no tip for {key}", field="TipKinematics", code="timeout")
            return self.tips.pop(key)


class AsyncProxy(InProcessProxy):
    """Serves its adapter on a thread of its own, requests answered in order; the line
    waits for its tip in the mailbox. Records when each window's solve ran."""

    needs_inputs = False
    supports_run_ahead = True

    def __init__(self, name, adapter, box: Mailbox, *, delay=0.0, fail_at=-1, tip_timeout=5.0):
        super().__init__(name, adapter, on_message=box.post if adapter.role == "rod" else None)
        self.box = box
        self.delay = delay
        self.fail_at = fail_at
        self.tip_timeout = tip_timeout
        self.spans: dict[int, tuple[float, float]] = {}
        self.started: list[int] = []
        self.max_in_flight = 0
        self._in_flight = 0
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while True:
            msg, fut = self._q.get()
            try:
                inputs = [self.box.take((msg.window, msg.iteration), self.tip_timeout)] \
                    if self.adapter.role == "line" else []
                t0 = time.perf_counter()
                if msg.window == self.fail_at:
                    raise self._fail(AdapterError("Newton diverged", field="RodState.q"), msg.window, msg.t0)
                time.sleep(self.delay)
                out = InProcessProxy.step(self, msg, inputs)
                self.spans[msg.window] = (t0, time.perf_counter())
                fut.set_result(out)
            except BaseException as exc:
                fut.set_exception(exc)

    def start_step(self, msg):
        self.started.append(msg.window)
        self._in_flight += 1
        self.max_in_flight = max(self.max_in_flight, self._in_flight)
        fut: Future = Future()
        self._q.put((msg, fut))
        return fut

    def finish_step(self, fut):
        try:
            return fut.result(timeout=10)
        finally:
            self.cancel_step(fut)

    def cancel_step(self, fut):
        if not getattr(fut, "released", False):
            fut.released = True
            self._in_flight -= 1

    def step_done(self, fut):
        return fut.done()

    def step(self, msg, inputs=()):
        return self.finish_step(self.start_step(msg))


def lock_step(duration, **coupling):
    return run_cast(scenario(duration, **coupling), InProcessProxy("rod", SpringRod(P)),
                    InProcessProxy("line", MassSpringLine(P)))


def pair(**rod_kw):
    box = Mailbox()
    return (AsyncProxy("rod", SpringRod(P), box, **rod_kw),
            AsyncProxy("line", MassSpringLine(P), box, delay=0.001), box)


def test_run_ahead_gives_the_lock_step_cast_with_rod_and_line_overlapping():
    ref = lock_step(0.05, scheme="one-way")
    rod, line, _ = pair(delay=0.001)
    res = run_cast(scenario(0.05, scheme="one-way"), rod, line)
    assert res.iterations.tolist() == ref.iterations.tolist()
    assert (res.interface_work, res.peak_fly_speed, res.peak_fly_time) == \
        (ref.interface_work, ref.peak_fly_speed, ref.peak_fly_time)
    assert res.line_energy_change == ref.line_energy_change and res.air_work == ref.air_work
    assert rod.started == line.started == list(range(50))  # every window once, in order
    # really concurrent: the rod solved a later window while the line solved an earlier one
    # (any later window of the rod's: how far ahead it runs depends on the scheduling)
    overlaps = sum(1 for k in range(49)
                   if any(rod.spans[j][0] < line.spans[k][1] and line.spans[k][0] < rod.spans[j][1]
                          for j in range(k + 1, 50)))
    assert overlaps > 10, overlaps
    # and the lead is bounded by run_ahead
    assert 1 < rod.max_in_flight <= RUN_AHEAD + 1 and line.max_in_flight <= RUN_AHEAD


def test_run_ahead_off_is_lock_step():
    rod, line, _ = pair()
    res = run_cast(scenario(0.02, scheme="one-way"), rod, line, run_ahead=0)
    assert res.windows == 20
    # the older pipelining (line request sent beside the rod's) still runs: one each
    assert rod.max_in_flight == 1 and line.max_in_flight == 1
    assert all(rod.spans[k + 1][0] >= line.spans[k][1] for k in range(19))  # no rod step ahead


@pytest.mark.parametrize("scheme", ["explicit", "implicit"])
def test_two_way_schemes_do_not_run_ahead_and_stay_exact(scheme):
    ref = lock_step(0.02, scheme=scheme, tol=1e-9)
    rod, line, _ = pair()
    res = run_cast(scenario(0.02, scheme=scheme, tol=1e-9), rod, line)
    assert res.iterations.tolist() == ref.iterations.tolist()
    assert res.interface_work == ref.interface_work
    assert rod.max_in_flight == 1  # the rod needs the line's force: never ahead


def test_rod_failure_while_ahead_fails_fast_and_spares_the_waiting_line():
    log = []

    class Recorder(InProcessProxy):
        def finish(self, reason="completed"):
            log.append(("recorder", reason))
            return super().finish(reason)

    rod, line, _ = pair(fail_at=7)
    line.tip_timeout = 10.0
    t0 = time.monotonic()
    with pytest.raises(ParticipantFailed) as ei:
        run_cast(scenario(0.05, scheme="one-way"), rod, line, recorder=Recorder("recorder", MassSpringLine(P)))
    assert ei.value.participant == "rod" and ei.value.window == 7
    assert "Newton diverged" in str(ei.value)
    assert time.monotonic() - t0 < 5.0  # did not sit out the line's 10 s wait for tip 7
    assert [x[0] for x in log] == ["recorder"] and log[0][1].startswith("failed")
    assert max(line.spans) == 6  # the line committed all the rod produced


def test_line_failure_while_the_rod_is_ahead_names_the_line():
    box = Mailbox()
    rod = AsyncProxy("rod", SpringRod(P), box)
    line = AsyncProxy("line", MassSpringLine(P), box, fail_at=4)
    with pytest.raises(ParticipantFailed) as ei:
        run_cast(scenario(0.05, scheme="one-way"), rod, line)
    assert ei.value.participant == "line" and ei.value.window == 4


def test_run_ahead_needs_capable_proxies():
    with pytest.raises(CouplingError, match="start_step"):
        run_cast(scenario(0.01, scheme="one-way"), InProcessProxy("rod", SpringRod(P)),
                 InProcessProxy("line", MassSpringLine(P)), run_ahead=3)
    with pytest.raises(CouplingError, match=">= 0"):
        run_cast(scenario(0.01, scheme="one-way"), *pair()[:2], run_ahead=-1)
