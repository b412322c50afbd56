"""Transport over real processes on loopback: stand-in services hosted by
`castsim.services.participant.serve`, driven by `ZenohProxy`; and `castsim router`."""
from __future__ import annotations

import signal
import sys
import threading
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest

from castsim.protocol import codec, keys
from castsim.protocol.messages import (
    Ack, Configure, ErrorReply, LineDiagnostics, Shape, Step, TipForce, TipKinematics,
)
from castsim.protocol.session import ZenohSettings, open_session
from castsim.services.orchestrator.proxy import ParticipantFailed
from castsim.services.orchestrator.zenoh_proxy import (
    LivelinessMonitor, MissingParticipants, ZenohProxy, wait_for_participants,
)

pytestmark = pytest.mark.timeout(60)

STANDIN = str(Path(__file__).parent / "standins" / "analytic.py")
sys.path.insert(0, str(Path(__file__).parent))
from standins.analytic import rod_tip  # noqa: E402

L, OMEGA, THETA0, DT = 2.5, 8.0, 0.4, 0.001


def start(spawn, hub, run, kind, *extra):
    return spawn([sys.executable, STANDIN, kind, "--run", run, *hub.args(), *extra], name=kind)


def configure_msg(run, who, **section):
    sec = {"length": L, "omega": OMEGA, "theta0": THETA0, **section}
    return Configure(run=run, participant=who, t0=0.0, window=DT, section=sec, common={"shape_every": 2})


def query(session, key, payload: bytes, timeout=5.0):
    replies = list(session.get(key, payload=payload, timeout=timeout))
    assert len(replies) == 1
    return codec.decode(replies[0].ok.payload.to_bytes())


@pytest.fixture
def rod(spawn, zenoh_hub, run_name):
    proc = start(spawn, zenoh_hub, run_name, "rod")
    wait_for_participants(zenoh_hub.session, run_name, ["rod"], timeout=15.0)
    with ZenohProxy(zenoh_hub.session, run_name, "rod", "rod", timeout=5.0, shapes=True) as proxy:
        yield proc, proxy


def test_lifecycle_data_and_checkpoint(rod, run_name):
    proc, proxy = rod
    ack = proxy.configure(configure_msg(run_name, "rod"))
    assert isinstance(ack, Ack) and ack.request == "configure" and ack.info["length"] == L
    t = 0.0
    for k in range(4):
        out = proxy.step(Step(window=k, iteration=0, t0=t, dt=DT))
        t += DT
        types = [m.TYPE for m in out]
        assert types == (["tip_kinematics", "shape"] if k % 2 == 0 else ["tip_kinematics"])
        tip = out[0]
        pos, vel, acc = rod_tip(t, L, OMEGA, THETA0)
        assert (tip.window, tip.iteration) == (k, 0)
        assert tip.t == pytest.approx(t, abs=1e-15)
        np.testing.assert_allclose(tip.pos, pos, rtol=0, atol=1e-14)
        np.testing.assert_allclose(tip.vel, vel, rtol=0, atol=1e-13)
        np.testing.assert_allclose(tip.acc, acc, rtol=0, atol=1e-12)
        assert tip.sample_pos.shape == (3, 2) and tip.sample_t[0] == pytest.approx(t - DT)
        if k % 2 == 0:
            np.testing.assert_allclose(out[1].positions[1], pos, atol=1e-14)
    # implicit-style iteration: checkpoint at window 4, step, restore, re-step (iteration 1)
    assert proxy.checkpoint(4).request == "checkpoint"
    first = proxy.step(Step(window=4, iteration=0, t0=t, dt=DT))[0]
    ack = proxy.restore(4)
    assert ack.request == "restore" and ack.t == pytest.approx(t)
    second = proxy.step(Step(window=4, iteration=1, t0=t, dt=DT))[0]
    assert second.iteration == 1
    np.testing.assert_array_equal(first.pos, second.pos)
    ack = proxy.finish()
    assert ack.request == "finish" and ack.info["steps"] == 5  # restore rewinds the count
    assert proc.wait(10) == 0
    assert "finish" in proc.log()


def test_line_receives_tip_by_subscription(spawn, zenoh_hub, run_name):
    start(spawn, zenoh_hub, run_name, "rod")
    start(spawn, zenoh_hub, run_name, "line")
    wait_for_participants(zenoh_hub.session, run_name, ["rod", "line"], timeout=15.0)
    with (LivelinessMonitor(zenoh_hub.session, run_name) as monitor,
          ZenohProxy(zenoh_hub.session, run_name, "rod", "rod", timeout=5.0, monitor=monitor) as rod,
          ZenohProxy(zenoh_hub.session, run_name, "line", "line", timeout=5.0, monitor=monitor) as line):
        rod.configure(configure_msg(run_name, "rod"))
        line.configure(Configure(run=run_name, participant="line", t0=0.0, window=DT,
                                 section={"mass": 0.01}, common={}))
        t = 0.0
        for k in range(3):
            step = Step(window=k, iteration=0, t0=t, dt=DT)
            # the line's Step goes out first: it must wait for the tip published later
            result: dict = {}
            th = threading.Thread(target=lambda: result.update(out=line.step(step)))
            th.start()
            time.sleep(0.05)
            tip = rod.step(step)[0]
            th.join(10)
            force, diag = result["out"]
            t += DT
            assert isinstance(force, TipForce) and isinstance(diag, LineDiagnostics)
            _, vel, acc = rod_tip(t, L, OMEGA, THETA0)
            np.testing.assert_allclose(force.force, -0.01 * acc, rtol=1e-13)
            np.testing.assert_allclose(force.jacobian, -0.01 * np.eye(2))
            assert diag.kinetic == pytest.approx(0.5 * 0.01 * (L * OMEGA) ** 2, rel=1e-12)
            np.testing.assert_array_equal(force.acc_ref, tip.acc)
        assert line.finish().info["steps"] == 3
        rod.finish()


def test_malformed_control_payloads_get_error_replies(rod, run_name, zenoh_hub):
    proc, proxy = rod
    s = zenoh_hub.session
    ctl = keys.ctl(run_name, "rod")
    assert query(s, ctl, b"\xc1").code == "decode"
    good = codec.to_wire(Step(window=0, iteration=0, t0=0.0, dt=DT))
    bad_shape = dict(good, force0={"dtype": "<f8", "shape": [3], "data": bytes(24)})
    reply = query(s, ctl, msgpack.packb(bad_shape))
    assert isinstance(reply, ErrorReply)
    assert (reply.code, reply.field) == ("validation", "Step.force0")
    assert "(3,)" in reply.message
    reply = query(s, ctl, msgpack.packb(dict(good, v=7)))
    assert (reply.code, reply.field) == ("version", "v")
    reply = query(s, ctl, codec.encode(Step(window=0, iteration=0, t0=0.0, dt=DT)))
    assert reply.code == "state"  # step before configure
    reply = query(s, ctl, codec.encode(configure_msg("other-run", "rod")))
    assert (reply.code, reply.field) == ("validation", "Configure.run")
    # a data message on ctl is not a control message
    tip = TipKinematics(window=0, iteration=0, t=0.0, pos=np.zeros(2), vel=np.zeros(2), acc=np.zeros(2))
    assert query(s, ctl, codec.encode(tip)).field == "type"
    # ... and the service still works, and reports its solver errors with code "solver"
    proxy.configure(configure_msg(run_name, "rod", fail_window=1))
    proxy.step(Step(window=0, iteration=0, t0=0.0, dt=DT))
    with pytest.raises(ParticipantFailed) as info:
        proxy.step(Step(window=1, iteration=0, t0=DT, dt=DT))
    assert info.value.participant == "rod" and info.value.window == 1
    assert "solver" in str(info.value) and "diverged" in str(info.value)
    assert "Step.force0" in proc.log()
    assert proc.poll() is None


def test_sigterm_exits_cleanly(rod, run_name, zenoh_hub):
    proc, proxy = rod
    proxy.configure(configure_msg(run_name, "rod"))
    proc.signal(signal.SIGTERM)
    assert proc.wait(10) == 0
    assert "stopping on SIGTERM" in proc.log()
    # the token is gone (undeclared on exit)
    deadline = time.monotonic() + 10  # ends as soon as it is gone
    while proxy.monitor.is_alive("rod") and time.monotonic() < deadline:
        time.sleep(0.02)
    assert not proxy.monitor.is_alive("rod")


def test_sigkill_during_step_fails_by_the_lost_token_not_the_timeout(rod, run_name):
    """A participant killed mid-Step: the Step fails with "liveliness token lost", before
    the step timeout (5 s) would have ended it (how soon depends on the machine's load:
    the cause in the message, not a speed, is what the design promises)."""
    proc, proxy = rod
    proxy.configure(configure_msg(run_name, "rod", sleep=3.0))
    errors: list = []

    def do_step():
        try:
            proxy.step(Step(window=0, iteration=0, t0=0.0, dt=DT))
        except ParticipantFailed as exc:
            errors.append((time.monotonic(), exc))

    th = threading.Thread(target=do_step)
    th.start()
    time.sleep(0.3)
    killed = time.monotonic()
    proc.kill()
    th.join(5)
    assert errors, "step did not fail"
    when, exc = errors[0]
    assert when - killed < proxy.timeout - 0.3  # the step timeout runs from the Step's start
    assert exc.participant == "rod" and exc.window == 0 and "liveliness token lost" in str(exc)
    # and the next call fails at once
    t0 = time.monotonic()
    with pytest.raises(ParticipantFailed, match="liveliness token lost"):
        proxy.checkpoint(1)
    assert time.monotonic() - t0 < proxy.timeout  # failed without waiting for a reply


def test_step_timeout(rod, run_name):
    proc, proxy = rod
    proxy.timeout = 0.5
    proxy.configure(configure_msg(run_name, "rod", sleep=1.5))
    with pytest.raises(ParticipantFailed, match="step timeout") as info:
        proxy.step(Step(window=0, iteration=0, t0=0.0, dt=DT))
    assert info.value.window == 0 and info.value.t == 0.0


def test_wait_for_participants_names_the_missing(spawn, zenoh_hub, run_name):
    start(spawn, zenoh_hub, run_name, "rod")
    wait_for_participants(zenoh_hub.session, run_name, ["rod"], timeout=15.0)
    with pytest.raises(MissingParticipants) as info:
        wait_for_participants(zenoh_hub.session, run_name, ["rod", "line"], timeout=0.5)
    assert info.value.missing == ("line",) and info.value.run == run_name
    assert "'line'" in str(info.value) and run_name in str(info.value) and "present: rod" in str(info.value)


def test_router_relays_between_clients(zenoh_router, run_name):
    settings = ZenohSettings(mode="client", connect=(zenoh_router,))
    with open_session(settings) as a, open_session(settings) as b:
        got: list[bytes] = []
        event = threading.Event()
        with (b.declare_subscriber(keys.tip(run_name), lambda s: (got.append(s.payload.to_bytes()), event.set())),
              b.declare_queryable(keys.ctl(run_name, "rod"),
                                  lambda q: q.reply(q.key_expr, b"pong:" + q.payload.to_bytes()))):
            tip = TipKinematics(window=0, iteration=0, t=0.5, pos=np.array([1.0, 2.0]), vel=np.zeros(2), acc=np.zeros(2))
            deadline = time.monotonic() + 30  # ends at the first delivery
            while not event.is_set() and time.monotonic() < deadline:
                a.put(keys.tip(run_name), codec.encode(tip))
                event.wait(0.1)
            assert got and codec.decode(got[0]).pos.tolist() == [1.0, 2.0]
            replies: list = []
            while not replies and time.monotonic() < deadline + 5:  # the queryable may still be propagating
                replies = list(a.get(keys.ctl(run_name, "rod"), payload=b"ping", timeout=5.0))
            assert [r.ok.payload.to_bytes() for r in replies] == [b"pong:ping"]
            assert a.info.routers_zid() and not a.info.peers_zid()


def test_malformed_tip_samples_are_ignored_by_the_line(spawn, zenoh_hub, run_name):
    line_proc = start(spawn, zenoh_hub, run_name, "line", "--input-timeout", "5")
    wait_for_participants(zenoh_hub.session, run_name, ["line"], timeout=15.0)
    with ZenohProxy(zenoh_hub.session, run_name, "line", "line", timeout=5.0) as line:
        line.configure(Configure(run=run_name, participant="line", t0=0.0, window=DT, section={"mass": 0.5}, common={}))
        with zenoh_hub.session.declare_publisher(keys.tip(run_name)) as pub:
            bad = codec.to_wire(TipKinematics(window=0, iteration=0, t=DT, pos=np.zeros(2), vel=np.zeros(2),
                                              acc=np.array([1.0, 2.0])))
            bad["acc"] = {"dtype": "<f8", "shape": [2], "data": np.array([np.nan, 0.0]).tobytes()}
            pub.put(msgpack.packb(bad))
            pub.put(b"garbage")
            good = TipKinematics(window=0, iteration=0, t=DT, pos=np.zeros(2), vel=np.zeros(2), acc=np.array([2.0, -4.0]))
            result: dict = {}
            th = threading.Thread(target=lambda: result.update(out=line.step(Step(window=0, iteration=0, t0=0.0, dt=DT))))
            th.start()
            time.sleep(0.2)
            pub.put(codec.encode(good))
            th.join(10)
            force = result["out"][0]
            np.testing.assert_array_equal(force.force, [-1.0, 2.0])
            log = line_proc.log()
            assert "TipKinematics.acc" in log and "ignored a malformed sample" in log


def test_line_input_timeout_is_an_error_reply(spawn, zenoh_hub, run_name):
    start(spawn, zenoh_hub, run_name, "line", "--input-timeout", "0.3")
    wait_for_participants(zenoh_hub.session, run_name, ["line"], timeout=15.0)
    with ZenohProxy(zenoh_hub.session, run_name, "line", "line", timeout=5.0) as line:
        line.configure(Configure(run=run_name, participant="line", t0=0.0, window=DT, section={}, common={}))
        with pytest.raises(ParticipantFailed) as info:
            line.step(Step(window=0, iteration=1, t0=0.0, dt=DT))  # the next window: served, its tip never comes
        assert "timeout" in str(info.value) and "window 0, iteration 1" in str(info.value)
        assert info.value.participant == "line" and info.value.window == 0


def test_sigint_exits_cleanly(spawn, zenoh_hub, run_name):
    proc = start(spawn, zenoh_hub, run_name, "line")
    wait_for_participants(zenoh_hub.session, run_name, ["line"], timeout=15.0)
    proc.signal(signal.SIGINT)
    assert proc.wait(10) == 0
    assert "stopping on SIGINT" in proc.log() and "Traceback" not in proc.log()


def test_services_in_client_mode_through_castsim_router(spawn, run_name):
    """`castsim router` (via `python -m castsim router`), a rod in client mode, the
    orchestrator side in client mode: the whole control and data path through the router."""
    from conftest import wait_for_port
    from castsim.protocol.session import free_tcp_port

    port = free_tcp_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = spawn([sys.executable, "-m", "castsim", "router", "--listen", endpoint], name="router")
    wait_for_port("127.0.0.1", port, proc=router)
    spawn([sys.executable, STANDIN, "rod", "--run", run_name, "--mode", "client", "--connect", endpoint], name="rod")
    with open_session(ZenohSettings(mode="client", connect=(endpoint,))) as session:
        wait_for_participants(session, run_name, ["rod"], timeout=15.0)
        with ZenohProxy(session, run_name, "rod", "rod", timeout=5.0) as proxy:
            proxy.configure(configure_msg(run_name, "rod"))
            tip = proxy.step(Step(window=0, iteration=0, t0=0.0, dt=DT))[0]
            np.testing.assert_allclose(tip.pos, rod_tip(DT, L, OMEGA, THETA0)[0], atol=1e-14)
            proxy.finish()
    assert router.terminate() == 0
    assert "stopping on SIGTERM" in router.log()


def test_shapes_not_collected_unless_asked(spawn, zenoh_hub, run_name):
    """The coupling's proxy does not subscribe to (nor wait for, nor decode) Shape
    messages; they are still counted for the delivery barrier."""
    start(spawn, zenoh_hub, run_name, "rod")
    wait_for_participants(zenoh_hub.session, run_name, ["rod"], timeout=15.0)
    with ZenohProxy(zenoh_hub.session, run_name, "rod", "rod", timeout=5.0) as proxy:
        proxy.configure(configure_msg(run_name, "rod"))
        out = proxy.step(Step(window=0, iteration=0, t0=0.0, dt=DT))  # shape_every 2: window 0 has one
        assert [m.TYPE for m in out] == ["tip_kinematics"]
        assert proxy.published_counts() == {keys.tip(run_name): 1, keys.shape(run_name, "rod"): 1}
        proxy.finish()
