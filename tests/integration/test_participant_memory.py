"""A participant's memory is bounded in bytes (real line processes on loopback, Zenoh peer mode).

Each test starts a line with small caps (``CAPS``: request 1 MiB, held requests 4 MiB,
tip 256 KiB, tip buffer 2 MiB; its zenoh session then takes messages of at most
2 × 1 MiB), sends an oversize or flood pattern a bit above the caps, and reads the
line's peak resident memory (VmHWM, /proc/<pid>/status) before and after. The bound
on the rise is what the caps let it hold plus ``SLACK``:

- an oversize request: nothing is read; zenoh reassembles at most one message of
  ``2 × request`` (its rx limit): rise < 2 × 2 MiB + SLACK. A 48 MiB one (over zenoh's
  limit) is dropped by zenoh unread: without that limit it alone raises the peak 48 MiB.
- 60 requests of 0.9 MiB behind a Step that waits for its tip: at most 4 MiB are held,
  the rest refused at once: rise < 4 MiB + 2 × 2 MiB + SLACK (54 MiB unbounded).
- 200 valid 250 KB tips: at most 2 MiB buffered, raw or decoded (each copy made in
  another thread's allocator arena, so up to twice that resident): rise < 2 × 2 MiB +
  2 × 2 MiB + SLACK (50 MB raw, 100 MB with the decoded copies, unbounded). The
  baseline is taken after 5 such tips: the first large samples cost a fixed ≈ 20 MiB
  (measured the same after 5 and after 800), which no cap is about.

``SLACK`` (16 MiB) covers the allocator's arenas and one decoded request; the
unbounded figures are several times the bounds, so each test fails without its cap.
Every refusal is an ErrorReply naming its cap; afterwards the line answers a valid
request.
"""
from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import zenoh

from castsim.protocol import codec, keys
from castsim.protocol.messages import Ack, Checkpoint, ErrorReply, Restore, Step, TipKinematics
from castsim.services.adapter import make_adapter
from castsim.services.inbox import QUERY_OVERHEAD
from castsim.services.scenario import load_scenario

MIB = 1 << 20
REQUEST, QUEUED, TIP, TIP_BUFFER = 1 * MIB, 4 * MIB, 256 * 1024, 2 * MIB
ZENOH_LIMIT = 2 * max(REQUEST, TIP)
SLACK = 16 * MIB
CAPS = ("--max-request-bytes", "1MiB", "--max-queued-bytes", "4MiB",
        "--max-tip-bytes", "256KiB", "--max-tip-buffer-bytes", "2MiB")
SC = load_scenario("rigid")
W = SC.coupling.window


def _hwm(pid: int) -> int:
    """Peak resident memory of ``pid`` (bytes)."""
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    raise AssertionError(f"no VmHWM for pid {pid}")


def _line(castsim_service, extra=()):
    svc = castsim_service("line", name="line", extra_args=CAPS + tuple(extra))
    assert isinstance(svc.request(SC.configure(svc.run, "line"), timeout=30), Ack)
    return svc


def _decoded(handler):
    """The decoded first reply of a pending get (blocks until its end)."""
    ok = [r.ok for r in handler if r.ok is not None]
    return codec.decode(ok[0].payload.to_bytes()) if ok else None


def _true_tip(run: str, window: int = 0) -> TipKinematics:
    """The rigid rod's real TipKinematics of ``window`` (iteration 0)."""
    rod = make_adapter("rigid-rod")
    rod.configure(SC.configure(run, "rod"))
    for k in range(window + 1):
        out = rod.step(Step(window=k, iteration=0, t0=k * W, dt=W), ())
    return next(m for m in out if isinstance(m, TipKinematics))


def _tip(window: int, m: int) -> TipKinematics:
    """A valid tip with ``m`` sub-step samples (56 m bytes of arrays)."""
    z2 = np.zeros((m, 2))
    return TipKinematics(window=window, iteration=0, t=(window + 1) * W, pos=np.zeros(2), vel=np.zeros(2),
                         acc=np.zeros(2), sample_t=np.linspace(window * W, (window + 1) * W, m),
                         sample_pos=z2, sample_vel=z2, sample_acc=z2)


def test_an_oversize_request_is_refused_unread_and_zenoh_drops_a_huge_one(castsim_service):
    svc = _line(castsim_service)
    key = keys.ctl(svc.run, svc.name)
    base = _hwm(svc.pid)
    # a legal Restore a little over the cap: refused unread, naming the cap
    err = svc.request(Restore(window=0, state=b"\0" * (REQUEST + 64 * 1024)), timeout=30)
    assert isinstance(err, ErrorReply), err
    assert (err.code, err.field) == ("validation", "request"), err
    assert "--max-request-bytes" in err.message and str(REQUEST) in err.message, err.message
    # 48 MiB, far over the session's zenoh limit: dropped by zenoh, unread, no reply
    huge = svc.net.session.get(key, payload=b"\0" * (48 * MIB), timeout=60)
    # queries on one link arrive in order: once this is answered the huge one has been seen
    ack = svc.request(Checkpoint(window=0), timeout=60)
    assert isinstance(ack, Ack), ack
    rise = _hwm(svc.pid) - base
    assert rise < 2 * ZENOH_LIMIT + SLACK, f"peak rose by {rise / MIB:.1f} MiB"
    assert huge.try_recv() is None  # a reply would have come before the Checkpoint's
    assert svc.poll() is None, svc.log()


def test_queued_requests_are_bounded_in_bytes_and_the_rest_refused_at_once(castsim_service):
    svc = _line(castsim_service, extra=("--input-timeout", "120"))
    key = keys.ctl(svc.run, svc.name)
    # a Step for window 0 waits for its tip, which the test holds back: the line is busy
    step = codec.encode(Step(window=0, iteration=0, t0=0.0, dt=W))
    blocked = svc.net.session.get(key, payload=step, timeout=180)
    base = _hwm(svc.pid)
    size = REQUEST * 9 // 10
    fit = (QUEUED - len(step) - QUERY_OVERHEAD) // (size + QUERY_OVERHEAD)  # 4 (held with the Step)
    flood = [svc.net.session.get(key, payload=b"\x01" * size, timeout=180) for _ in range(60)]
    queued, refused = flood[:fit], flood[fit:]  # one link: they arrive in order
    for h in refused:  # answered at once, while the Step still waits
        err = _decoded(h)
        assert isinstance(err, ErrorReply) and (err.code, err.field) == ("state", "request"), err
        assert "--max-queued-bytes" in err.message and str(QUEUED) in err.message, err.message
    assert blocked.try_recv() is None and all(h.try_recv() is None for h in queued)
    rise = _hwm(svc.pid) - base
    assert rise < QUEUED + 2 * ZENOH_LIMIT + SLACK, f"peak rose by {rise / MIB:.1f} MiB"
    # its tip comes: the Step is answered, then the queued junk (decode errors), then a valid request
    with svc.net.session.declare_publisher(keys.tip(svc.run), congestion_control=zenoh.CongestionControl.BLOCK,
                                           reliability=zenoh.Reliability.RELIABLE) as pub:
        pub.put(codec.encode(_true_tip(svc.run)))
        ack = _decoded(blocked)
        assert isinstance(ack, Ack) and ack.window == 0, ack
        for h in queued:
            err = _decoded(h)
            assert isinstance(err, ErrorReply) and err.code == "decode", err
    ack = svc.request(Checkpoint(window=1), timeout=60)
    assert isinstance(ack, Ack), ack


def test_tips_are_bounded_in_bytes_and_an_oversize_one_fails_its_step_at_once(castsim_service):
    svc = _line(castsim_service, extra=("--input-timeout", "120"))
    valid = codec.encode(_tip(1000, 4400))  # 246 KB: under the 256 KiB cap
    assert len(valid) < TIP
    with svc.net.session.declare_publisher(keys.tip(svc.run), congestion_control=zenoh.CongestionControl.BLOCK,
                                           reliability=zenoh.Reliability.RELIABLE) as pub:
        # warm-up: the first large samples cost a fixed ≈ 20 MiB (see the module doc)
        for k in range(5):
            pub.put(codec.encode(_tip(900 + k, 4400)))
        assert isinstance(svc.request(Checkpoint(window=0), timeout=60), Ack)  # the samples are in
        base = _hwm(svc.pid)
        for k in range(200):  # windows the line never reaches
            pub.put(codec.encode(_tip(1000 + k, 4400)))
        pub.put(codec.encode(_tip(0, 5000)))  # 280 KB, over the cap: window 0's tip
        t = time.monotonic()
        err = svc.request(Step(window=0, iteration=0, t0=0.0, dt=W), timeout=180)
        took = time.monotonic() - t
        assert isinstance(err, ErrorReply), err
        assert (err.code, err.field) == ("validation", "TipKinematics"), err
        assert "--max-tip-bytes" in err.message and str(TIP) in err.message, err.message
        assert took < 60, took  # at once, not after --input-timeout (120 s)
        rise = _hwm(svc.pid) - base
        assert rise < 2 * TIP_BUFFER + 2 * ZENOH_LIMIT + SLACK, f"peak rose by {rise / MIB:.1f} MiB"
        log = svc.log()
        assert "dropped a TipKinematics" in log and "window 0, iteration 0" in log, log[-2000:]
        # the rod's real tip for window 0: the Step goes through
        pub.put(codec.encode(_true_tip(svc.run)))
        ack = svc.request(Step(window=0, iteration=0, t0=0.0, dt=W), timeout=120)
    assert isinstance(ack, Ack) and ack.window == 0, ack


def test_caps_that_do_not_fit_together_are_a_usage_error():
    for args, named in ((("--max-request-bytes", "8MiB", "--max-queued-bytes", "4MiB"), "--max-queued-bytes"),
                        (("--max-tip-bytes", "lots"), "--max-tip-bytes"),
                        (("--max-tip-bytes", "4MiB", "--max-tip-buffer-bytes", "1MiB"), "--max-tip-buffer-bytes")):
        p = subprocess.run([sys.executable, "-m", "castsim", "line", *args], capture_output=True, text=True,
                           timeout=60)
        assert p.returncode == 2, (args, p.returncode, p.stderr)
        lines = p.stderr.strip().splitlines()
        assert named in lines[-1] and "Traceback" not in p.stderr, p.stderr
