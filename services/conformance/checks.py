"""The conformance checks, in order (`CHECKS`), and `run_conformance`, which starts the
service under test (a `castsim.services.process.ChildProcess` in its own process group) on
a private loopback network and runs them (the list is in the package doc)."""
from __future__ import annotations

import math
import os
import shlex
import shutil
import signal
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import msgpack
import msgspec
import numpy as np

from castsim.protocol import batch, codec, keys
from castsim.protocol.messages import (
    PROTOCOL_VERSION, Ack, Checkpoint, ErrorReply, Finish, Message, Restore, Step, TipKinematics,
)
from castsim.services.conformance import features, traffic
from castsim.services.conformance.auth_join import AuthenticatedNetwork
from castsim.services.conformance.driver import Driver, Reply, service_argv, service_env
from castsim.services.conformance.report import CheckResult, ConformanceError, ConformanceReport
from castsim.services.orchestrator.runahead import batched, max_windows, reads_batches
from castsim.services.process import ChildProcess, stop_all

__all__ = ["CHECKS", "run_conformance"]

_FEATURES = ("credit", "step-checkpoint", "state-export")  # `features`
_TRAFFIC = ("one-reply", "own-keys", "finite-data", "shape-cadence")  # `traffic`
CHECKS = {
    "rod": ("launch", "liveliness", "version", "state", "configure-mismatch", "configure",
            "malformed-not-msgpack", "malformed-unknown-type", "malformed-wrong-type",
            "malformed-missing-field", "malformed-wrong-shape", "malformed-nan",
            "step", "two-way-step", "restore-determinism", "restore-unknown", "batch", *_FEATURES,
            "latency", "finish", "exit", *_TRAFFIC, "authenticated-join", "sigterm"),
    "line": ("launch", "liveliness", "version", "state", "configure-mismatch", "configure",
             "malformed-not-msgpack", "malformed-unknown-type", "malformed-wrong-type",
             "malformed-missing-field", "malformed-wrong-shape", "malformed-nan", "malformed-sample",
             "step", "pipelined-step", "restore-determinism", "restore-unknown", "batch", *_FEATURES,
             "latency", "finish", "exit", *_TRAFFIC, "authenticated-join", "sigterm"),
}
_BATCH_WINDOWS = 3  # windows the batch check grants in one Step
_REQUIRED_DATA = {"rod": ("tip_kinematics",), "line": ("tip_force", "line_diagnostics")}
_LOG_TAIL = 15

def _raw(msg: Message, **changes: Any) -> bytes:
    """msgpack of ``msg``'s wire map with fields changed (``None``: removed)."""
    wire = codec.to_wire(msg)
    for k, v in changes.items():
        if v is None:
            wire.pop(k, None)
        else:
            wire[k] = v
    return msgpack.packb(wire, use_bin_type=True)


def _nan_array(n: int = 2) -> dict:
    a = np.zeros(n)
    a[0] = math.nan
    return {"dtype": "<f8", "shape": [n], "data": a.astype("<f8").tobytes()}


def _same(a: Message, b: Message) -> bool:
    """Bit-identical apart from the iteration counter."""
    if hasattr(a, "iteration"):
        a = msgspec.structs.replace(a, iteration=0)
        b = msgspec.structs.replace(b, iteration=0)
    return codec.encode(a) == codec.encode(b)


def _first_difference(a: Message, b: Message) -> str:
    for f in msgspec.structs.fields(a):
        if f.name == "iteration":
            continue
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            if x.shape != y.shape or x.tobytes() != np.asarray(y).tobytes():
                d = (np.max(np.abs(x - y)) if x.shape == np.shape(y) and x.size else math.nan)
                return f"{type(a).__name__}.{f.name} differs (max |Δ| = {d:.3g})"
        elif not (x == y or (x != x and y != y)):
            return f"{type(a).__name__}.{f.name}: {x!r} vs {y!r}"
    return "equal"


class _Suite:
    def __init__(self, role: str, scenario, driver: Driver, service: ChildProcess, *,
                 windows: int, timeout: float) -> None:
        self.role = role
        self.sc = scenario
        self.d = driver
        self.svc = service
        self.windows = windows
        self.timeout = timeout
        self.results: list[CheckResult] = []
        self.latencies: list[float] = []
        self.dt = float(scenario.coupling.window)
        self.k = 0          # next window
        self.configure_ack: Ack | None = None  # check_configure's, when it succeeded
        self.required = _REQUIRED_DATA[role]  # the data every Step publishes
        from castsim.services.rigid_rod.kinematics import RigidRod

        length = float(scenario.rod.get("length", 2.69)) if scenario.rod.get("model") == "rigid" else 2.69
        self.rigid = RigidRod(length, scenario.drive)
        rod_dt = float(scenario.rod.get("dt", self.dt / 10))
        self.n_sub = max(1, round(self.dt / rod_dt))

    # -- bookkeeping
    def add(self, name: str, ok: bool, expected: str, got: str) -> bool:
        self.results.append(CheckResult(name, "PASS" if ok else "FAIL", expected, got))
        return ok

    def skip(self, name: str, expected: str, why: str) -> None:
        self.results.append(CheckResult(name, "SKIP", expected, f"not run: {why}"))

    def dead(self) -> str | None:
        if self.svc.poll() is not None:
            return f"the service {self.svc.describe_exit()}"
        return None

    def _explain(self, reply: Reply) -> str:
        text = reply.describe()
        why = self.dead()
        return f"{text}; {why}" if why and reply.msg is None else text

    # -- messages
    def tip_for(self, window: int, iteration: int) -> TipKinematics:
        t0 = window * self.dt
        ts = t0 + self.dt * np.arange(self.n_sub + 1) / self.n_sub
        pos, vel, acc = self.rigid.samples(ts)
        return TipKinematics(window=window, iteration=iteration, t=float(ts[-1]), pos=pos[-1].copy(),
                             vel=vel[-1].copy(), acc=acc[-1].copy(),
                             butt_angle=float(self.sc.drive(float(ts[-1]))[0]), sample_t=ts,
                             sample_pos=pos, sample_vel=vel, sample_acc=acc)

    def step_msg(self, window: int, iteration: int = 0, load: bool = False) -> Step:
        t0 = window * self.dt
        if not load:
            return Step(window=window, iteration=iteration, t0=t0, dt=self.dt, use_jacobian=False)
        # a pull of the kind a line exerts: a mass's weight and inertia at the tip (10 % of
        # the 9 g line's, so that any rod stays well-behaved), with its Jacobian
        _, _, a0 = self.rigid.tip(t0)
        _, _, a1 = self.rigid.tip(t0 + self.dt)
        m = 0.009
        g = np.array([0.0, -self.sc.gravity])
        return Step(window=window, iteration=iteration, t0=t0, dt=self.dt, use_jacobian=True,
                    force0=m * (g - a0) * 0.1, force1=m * (g - a1) * 0.1, acc0=a0, acc1=a1,
                    jacobian=-0.002 * np.eye(2))

    def do_step(self, step: Step, *, tip_delay: float | None = 0.0) -> tuple[bool, str, dict[str, Message]]:
        """Send one Step (for a line: publish its tip first, or ``tip_delay`` s after it);
        check the Ack and the published data. Returns (ok, description, data by type)."""
        d = self.d
        d.clear()
        tip = self.tip_for(step.window, step.iteration) if self.role == "line" else None
        start = time.perf_counter()
        timer = None
        if tip is not None:
            data = codec.encode(tip)
            if tip_delay == 0.0:
                d.tip_pub.put(data)
            else:
                timer = threading.Timer(tip_delay, d.tip_pub.put, args=(data,))
                timer.start()
        reply = d.send(step)
        if timer is not None:
            timer.join()
        if not isinstance(reply.msg, Ack):
            return False, f"window {step.window}: {self._explain(reply)}", {}
        ack = reply.msg
        problems = []
        if (ack.request, ack.window, ack.iteration) != ("step", step.window, step.iteration):
            problems.append(f"Ack({ack.request}, window {ack.window}, iteration {ack.iteration})")
        t1 = step.t0 + step.dt
        if not abs(ack.t - t1) <= 1e-9:
            problems.append(f"Ack.t = {ack.t!r}, expected {t1!r}")
        published = ack.info.get("published")
        if not isinstance(published, list) or not all(isinstance(p, str) for p in published):
            return False, f"window {step.window}: Ack.info['published'] missing or not a list of type tags ({published!r})", {}
        missing = [t for t in _REQUIRED_DATA[self.role] if t not in published]
        if missing:
            problems.append(f"Ack.info['published'] = {published} lacks {missing}")
        got, last = d.wait_data(step.window, step.iteration, published, self.timeout)
        if any(t not in got for t in published):
            problems.append(f"published {published} but only {sorted(got)} arrived")
        elif tip_delay == 0.0:
            self.latencies.append(max(last, start + reply.elapsed) - start)
        for m in got.values():
            if hasattr(m, "t") and abs(m.t - t1) > 1e-9:
                problems.append(f"{type(m).__name__}.t = {m.t!r}, expected {t1!r}")
        tk = got.get("tip_kinematics")
        if self.role == "rod" and tk is not None:
            st = tk.sample_t
            if st.shape[0] < 2:
                problems.append("TipKinematics has no sub-step samples (sample_t empty)")
            elif not (abs(st[0] - step.t0) <= 1e-9 and abs(st[-1] - t1) <= 1e-9 and np.all(np.diff(st) > 0)):
                problems.append(f"TipKinematics.sample_t spans [{st[0]!r}, {st[-1]!r}], expected "
                                f"[{step.t0!r}, {t1!r}] increasing")
        if problems:  # an invalid sample is the finite-data check's (`traffic`)
            return False, f"window {step.window}: " + "; ".join(problems), got
        return True, "", got

    # -- the checks
    def check_launch(self) -> bool:
        time.sleep(0.05)
        why = self.dead()
        return self.add("launch", why is None, "the process keeps running",
                        why or f"pid {self.svc.proc.pid} running")

    def check_liveliness(self) -> bool:
        key = keys.alive(self.d.run, self.role)
        deadline = time.monotonic() + self.timeout
        while time.monotonic() < deadline:
            if self.d.monitor.wait_for([self.role], 0.1) == set():
                return self.add("liveliness", True, f"token {key}", f"present after "
                                f"{self.timeout - (deadline - time.monotonic()):.2f} s")
            if self.dead():
                break
        others = sorted(self.d.monitor.alive())
        why = self.dead() or "no token"
        return self.add("liveliness", False, f"token {key} within {self.timeout:g} s",
                        f"{why} (tokens present: {', '.join(others) or 'none'})")

    def _expect_error(self, name: str, payload: bytes, code: str, fld: str | None,
                      expected: str | None = None) -> bool:
        reply = self.d.query(payload)
        exp = expected or (f"ErrorReply code {code!r}" + (f", field {fld!r}" if fld else ""))
        m = reply.msg
        ok = (isinstance(m, ErrorReply) and m.code == code and (fld is None or m.field == fld)
              and m.participant == self.role)
        got = self._explain(reply)
        if isinstance(m, ErrorReply) and m.participant != self.role:
            got += f" from participant {m.participant!r}"
        if ok:
            time.sleep(0.02)
            why = self.dead()
            if why:
                ok, got = False, f"{got}, then {why}"
        return self.add(name, ok, exp + ", keeps running", got)

    def check_version(self) -> bool:
        # Probed with a Checkpoint before Configure: a service that ignores the version
        # answers "state" instead, and nothing is configured by the probe.
        wire = codec.to_wire(Checkpoint(window=0))
        outcomes = []
        ok = True
        for label, v in ((f"v = {PROTOCOL_VERSION + 1}", PROTOCOL_VERSION + 1), ("v missing", None)):
            w = dict(wire)
            if v is None:
                w.pop("v")
            else:
                w["v"] = v
            reply = self.d.query(msgpack.packb(w, use_bin_type=True))
            m = reply.msg
            good = isinstance(m, ErrorReply) and m.code == "version"
            ok = ok and good
            outcomes.append(f"{label}: {self._explain(reply)}")
        return self.add("version", ok, f"a message with v = {PROTOCOL_VERSION + 1} and one without v: "
                        "ErrorReply code 'version'", "; ".join(outcomes))

    def check_state(self) -> bool:
        return self._expect_error("state", codec.encode(self.step_msg(0)), "state", None,
                                  "Step before Configure: ErrorReply code 'state'")

    def check_configure_mismatch(self) -> bool:
        cfg = self.sc.configure(self.d.run, self.role)
        other = "rod" if self.role == "line" else "line"
        wrong = msgspec.structs.replace(cfg, participant=other)
        return self._expect_error("configure-mismatch", codec.encode(wrong), "validation", None,
                                  f"Configure addressed to participant {other!r}: ErrorReply code 'validation'")

    def check_configure(self) -> bool:
        cfg = self.sc.configure(self.d.run, self.role)
        # as `castsim run` configures a one-way cast: a credit's data may come as batches;
        # Shapes every `traffic.SHAPE_EVERY` windows, so that the suite's windows see some
        cfg = batched(msgspec.structs.replace(cfg, common={**cfg.common, "shape_every": traffic.SHAPE_EVERY}))
        reply = self.d.send(cfg)
        m = reply.msg
        ok = isinstance(m, Ack) and m.request == "configure" and m.participant == self.role
        self.configure_ack = m if ok else None
        got = self._explain(reply)
        if isinstance(m, Ack) and m.participant != self.role:
            got += f" from participant {m.participant!r}"
        return self.add("configure", ok, f"Ack(configure) for scenario {self.sc.name!r} "
                        f"(window {self.dt:g} s)", got)

    def check_malformed(self) -> None:
        step = self.step_msg(0)
        cases = [
            ("malformed-not-msgpack", b"\xc1\xff not msgpack", "decode", None),
            ("malformed-unknown-type", _raw(step, type="bogus"), "validation", "type"),
            ("malformed-wrong-type", _raw(step, window="3"), "validation", "Step.window"),
            ("malformed-missing-field", _raw(step, dt=None), "validation", "Step.dt"),
            ("malformed-wrong-shape", _raw(step, force0={"dtype": "<f8", "shape": [3],
                                                         "data": np.zeros(3).tobytes()}),
             "validation", "Step.force0"),
            ("malformed-nan", _raw(step, force0=_nan_array()), "validation", "Step.force0"),
        ]
        for name, payload, code, fld in cases:
            if self.dead():
                self.add(name, False, f"ErrorReply code {code!r}", self.dead())
                continue
            self._expect_error(name, payload, code, fld)
        if self.role == "line":
            name = "malformed-sample"
            exp = "garbage and a wrong-version TipKinematics on the tip key are ignored"
            if self.dead():
                self.add(name, False, exp, self.dead())
                return
            self.d.tip_pub.put(b"\xc1 garbage")
            self.d.tip_pub.put(_raw(self.tip_for(0, 0), v=PROTOCOL_VERSION + 1))
            time.sleep(0.2)
            why = self.dead()
            self.add(name, why is None, exp + ", keeps running", why or "still running")

    def check_steps(self) -> bool:
        exp = (f"{self.windows} windows of {self.dt:g} s: Ack(step) + published "
               f"{'/'.join(_REQUIRED_DATA[self.role])} with window, iteration, t"
               + (" and sub-step samples" if self.role == "rod" else ""))
        for _ in range(self.windows):
            ok, text, got = self.do_step(self.step_msg(self.k))
            self.k += 1
            if not ok:
                return self.add("step", False, exp, text)
            self.last_data = got
        extra = ""
        if self.role == "rod":
            m = self.last_data["tip_kinematics"].sample_t.shape[0]
            extra = f", {m} samples per window"
        return self.add("step", True, exp, f"{self.windows} windows acknowledged{extra}")

    def check_pipelined(self) -> bool:
        exp = "Step sent first, its TipKinematics 50 ms later: the line waits for it"
        for _ in range(3):
            ok, text, _ = self.do_step(self.step_msg(self.k), tip_delay=0.05)
            self.k += 1
            if not ok:
                return self.add("pipelined-step", False, exp, text)
        return self.add("pipelined-step", True, exp, "3 windows acknowledged")

    def check_two_way(self) -> bool:
        exp = "Step with force0/force1/acc0/acc1/jacobian: Ack + finite TipKinematics"
        ok, text, got = self.do_step(self.step_msg(self.k, load=True))
        self.k += 1
        if ok:
            tk = got["tip_kinematics"]
            finite = all(np.all(np.isfinite(a)) for a in (tk.pos, tk.vel, tk.acc))
            return self.add("two-way-step", finite, exp, "finite" if finite else f"non-finite tip {tk.pos}")
        return self.add("two-way-step", False, exp, text)

    def check_determinism(self) -> bool:
        name = "restore-determinism"
        k = self.k
        exp = (f"Checkpoint({k}), Step({k}, it 0), Restore({k}), Step({k}, it 1), Restore({k}), "
               f"Step({k}, it 2): bit-identical outputs; then Step({k + 1}) goes on")
        reply = self.d.send(Checkpoint(window=k))
        if not (isinstance(reply.msg, Ack) and reply.msg.request == "checkpoint"):
            return self.add(name, False, exp, f"Checkpoint: {self._explain(reply)}")
        runs = []
        for it in range(3):
            if it:
                reply = self.d.send(Restore(window=k))
                if not (isinstance(reply.msg, Ack) and reply.msg.request == "restore"):
                    return self.add(name, False, exp, f"Restore (iteration {it}): {self._explain(reply)}")
                if abs(reply.msg.t - k * self.dt) > 1e-9:
                    return self.add(name, False, exp, f"Ack(restore).t = {reply.msg.t!r}, "
                                    f"expected {k * self.dt!r}")
            # a rod gets an interface load, as in implicit coupling (the same each time)
            ok, text, got = self.do_step(self.step_msg(k, it, load=self.role == "rod"))
            if not ok:
                return self.add(name, False, exp, f"iteration {it}: {text}")
            runs.append(got)
        for it in (1, 2):
            if sorted(runs[it]) != sorted(runs[0]):
                return self.add(name, False, exp, f"iteration {it} published {sorted(runs[it])}, "
                                f"iteration 0 {sorted(runs[0])}")
            for tag, m in runs[0].items():
                if not _same(m, runs[it][tag]):
                    return self.add(name, False, exp, f"iteration {it}: {_first_difference(m, runs[it][tag])}")
        self.k = k + 1
        ok, text, _ = self.do_step(self.step_msg(self.k))
        self.k += 1
        if not ok:
            return self.add(name, False, exp, f"after the restores: {text}")
        return self.add(name, True, exp, f"{len(runs[0])} messages bit-identical 3 times")

    def check_restore_unknown(self) -> bool:
        return self._expect_error("restore-unknown", codec.encode(Restore(window=10**6)), "state", None,
                                  "Restore of a window never checkpointed: ErrorReply code 'state'")

    def check_batch(self) -> bool:
        """A one-way Step granting `_BATCH_WINDOWS` windows to a participant whose Configure
        Ack says ``info["batch"] == 1``: its data arrive as batches of those windows
        (`castsim.protocol.batch`; a line gets its tips as one batch too), listed in the
        Ack as ``batch:<type>``; a line then refuses a malformed batch at once, naming
        the field. One that does not say it is not sent batches (PASS, not offered)."""
        name, n, d = "batch", _BATCH_WINDOWS, self.d
        exp = (f"Step(windows={n}): one batch per data key holding windows k … k+{n - 1} "
               "(castsim.protocol.batch), Ack info['published'] naming batch:<type>"
               + ("; a malformed tip batch fails its Step at once naming batch.data" if self.role == "line" else ""))
        if not reads_batches(self.configure_ack) or max_windows(self.configure_ack) < n:
            return self.add(name, True, exp, "not offered (no info['batch'] = 1 with max_windows >= "
                            f"{n} in the Configure Ack): one message per window")
        k = self.k
        d.clear()
        if self.role == "line":
            d.tip_pub.put(batch.pack([self.tip_for(k + j, 0) for j in range(n)]))
        reply = d.send(Step(window=k, iteration=0, t0=k * self.dt, dt=self.dt, use_jacobian=False, windows=n))
        if not isinstance(reply.msg, Ack) or reply.msg.request != "step":
            return self.add(name, False, exp, f"Step(windows={n}): {self._explain(reply)}")
        self.k = k + n
        published = reply.msg.info.get("published")
        want = [f"{batch.TYPE}:{t}" for t in _REQUIRED_DATA[self.role]]
        if not isinstance(published, list) or not all(w in published for w in want):
            return self.add(name, False, exp, f"Ack info['published'] = {published!r}, lacks {want}")
        deadline = time.monotonic() + self.timeout
        while True:
            got = {b.of: b for _, b in list(d.batches)}
            if all(t in got for t in _REQUIRED_DATA[self.role]) or time.monotonic() > deadline:
                break
            time.sleep(0.02)
        for tag in _REQUIRED_DATA[self.role]:
            b = got.get(tag)
            if b is None:
                return self.add(name, False, exp, f"no batch of {tag} within {self.timeout:g} s"
                                + (f"; {d.bad_samples[0]}" if d.bad_samples else ""))
            ends = [m.t for m in b.messages()]
            if (b.window, b.count) != (k, n) or any(abs(t - (k + 1 + j) * self.dt) > 1e-9 for j, t in enumerate(ends)):
                return self.add(name, False, exp, f"the batch of {tag} holds windows {b.window} … "
                                f"{b.window + b.count - 1} ending at {ends}")
        if self.role == "line":
            wire = msgpack.unpackb(batch.pack([self.tip_for(self.k, 0)]))
            wire["data"] = wire["data"][:-8]  # one float64 short
            d.tip_pub.put(msgpack.packb(wire, use_bin_type=True))
            reply = d.send(self.step_msg(self.k))
            m = reply.msg
            if not (isinstance(m, ErrorReply) and m.code == "validation" and "batch.data" in m.message):
                return self.add(name, False, exp, f"a tip batch one float64 short: {self._explain(reply)}")
        return self.add(name, True, exp, f"{len(got)} batch(es) of {n} windows"
                        + ("; the malformed one refused naming batch.data" if self.role == "line" else ""))

    def check_latency(self) -> bool:
        lat = np.asarray(self.latencies)
        if lat.size == 0:
            return self.add("latency", False, "step round trips measured", "no step completed")
        med, p95 = float(np.median(lat)), float(np.percentile(lat, 95))
        self.latency = {"median": med, "p95": p95, "n": int(lat.size)}
        return self.add("latency", p95 < self.timeout, f"p95 of the step round trip < {self.timeout:g} s",
                        f"median {med * 1e3:.2f} ms, p95 {p95 * 1e3:.2f} ms over {lat.size} steps")

    def check_finish(self) -> bool:
        reply = self.d.send(Finish(reason="completed"))
        m = reply.msg
        ok = isinstance(m, Ack) and m.request == "finish"
        self.add("finish", ok, "Ack(finish)", self._explain(reply))
        rc = self.svc.wait(self.timeout)
        deadline = time.monotonic() + 2.0
        while self.d.monitor.is_alive(self.role) and time.monotonic() < deadline:
            time.sleep(0.02)
        gone = not self.d.monitor.is_alive(self.role)
        exit_ok = rc == 0 and gone
        got = (f"{self.svc.describe_exit()}" if rc is not None else f"still running {self.timeout:g} s after Finish")
        got += ", token gone" if gone else ", token still present"
        return self.add("exit", exit_ok, f"exit code 0 within {self.timeout:g} s of Finish, token gone", got) and ok


def _sigterm_check(session, run: str, role: str, svc: ChildProcess, timeout: float) -> CheckResult:
    from castsim.services.orchestrator.zenoh_proxy import LivelinessMonitor

    exp = f"after its token appears, SIGTERM: exit (code 0 or SIGTERM) within {timeout:g} s, token gone"
    mon = LivelinessMonitor(session, run)
    try:
        if mon.wait_for([role], timeout):
            return CheckResult("sigterm", "FAIL", exp, f"token never appeared ({svc.describe_exit()})")
        svc.send_signal(signal.SIGTERM, group=False)
        rc = svc.wait(timeout)
        deadline = time.monotonic() + 2.0
        while mon.is_alive(role) and time.monotonic() < deadline:
            time.sleep(0.02)
        ok = rc in (0, -signal.SIGTERM) and not mon.is_alive(role)
        got = svc.describe_exit() if rc is not None else f"still running {timeout:g} s after SIGTERM"
        got += ", token gone" if not mon.is_alive(role) else ", token still present"
        return CheckResult("sigterm", "PASS" if ok else "FAIL", exp, got)
    finally:
        mon.close()


def _load_scenario(scenario, role: str):
    from castsim.services.scenario import load_scenario

    if scenario is None:
        return load_scenario("flexible-regularised")   # the protocol, not the physics: 120 line elements
    if isinstance(scenario, (str, os.PathLike)):
        return load_scenario(scenario)
    return scenario


def run_conformance(role: str, command: str | Sequence[str], *, run: str = "conformance",
                    timeout: float = 10.0, scenario: Any = None, windows: int = 20,
                    env_only: bool = False, endpoint: str | None = None,
                    on_result: Callable[[CheckResult], None] | None = None) -> ConformanceReport:
    """Run the suite against ``command`` in role "rod" | "line". ``scenario``: a shipped name,
    a TOML path or a `castsim.services.scenario.Scenario` (default "flexible-regularised":
    the default cast's sections with a 120-element line, which a plug-in's simple solver can step;
    a rigid-rod service needs "rigid"). ``timeout`` (s): for the token, each reply and each exit. ``endpoint``:
    the private network's listen endpoint (default: a free loopback port). ``on_result``
    gets each check as it completes. Raises ConformanceError on bad arguments only."""
    from castsim.protocol.session import ZenohSettings, free_tcp_port, open_session

    if role not in CHECKS:
        raise ConformanceError(f"--role {role!r} is invalid: must be 'rod' or 'line'", "role")
    try:
        keys.validate_run(run)
    except ValueError as exc:
        raise ConformanceError(f"--run: {exc}", "run") from None
    if not (timeout > 0 and math.isfinite(timeout)):
        raise ConformanceError(f"--timeout {timeout!r} is invalid: must be a finite number > 0 s", "timeout")
    if windows < 1:
        raise ConformanceError(f"--windows {windows!r} is invalid: must be >= 1", "windows")
    try:
        sc = _load_scenario(scenario, role)
    except Exception as exc:
        raise ConformanceError(f"--scenario: {exc}", "scenario") from None
    argv = shlex.split(command) if isinstance(command, str) else list(command)
    report = ConformanceReport(role=role, command=argv, run=run)

    def emit(res: CheckResult) -> None:
        report.results.append(res)
        if on_result is not None:
            on_result(res)

    session = None
    for _ in range(1 if endpoint else 5):
        ep = endpoint or f"tcp/127.0.0.1:{free_tcp_port()}"
        try:
            session = open_session(ZenohSettings(mode="peer", listen=(ep,)))
            break
        except ConnectionError as exc:
            last = exc
    if session is None:
        raise ConformanceError(f"cannot open the private zenoh network: {last}", "endpoint")
    tmp = Path(tempfile.mkdtemp(prefix="castsim-conformance-"))
    term_run = f"{run}-sigterm"
    services: list[ChildProcess] = []
    driver = None
    auth = None
    try:
        try:
            svc = ChildProcess(role, service_argv(argv, run=run, endpoint=ep, env_only=env_only),
                               tmp / "service.log", own_group=True).start(service_env(run=run, endpoint=ep))
        except OSError as exc:
            emit(CheckResult("launch", "FAIL", "the process starts", f"{type(exc).__name__}: {exc}"))
            for name in CHECKS[role][1:]:
                emit(CheckResult(name, "SKIP", "", "not run: the command did not start"))
            return report
        services.append(svc)
        driver = Driver(session, run, role, timeout)
        suite = _Suite(role, sc, driver, svc, windows=windows, timeout=timeout)
        suite.results = _Tee(emit)
        # the SIGTERM instance starts now and waits: its start-up overlaps the main checks
        try:
            term = ChildProcess(role, service_argv(argv, run=term_run, endpoint=ep, env_only=env_only),
                                tmp / "sigterm.log", own_group=True).start(service_env(run=term_run, endpoint=ep))
            services.append(term)
        except OSError as exc:
            term = None
            term_err = f"{type(exc).__name__}: {exc}"

        auth = AuthenticatedNetwork(f"{run}-auth", role, timeout)
        auth_svc = auth.start(argv, tmp / "authenticated.log", env_only=env_only)
        if auth_svc is not None:
            services.append(auth_svc)

        def rest_skipped(after: str, why: str) -> None:
            names = CHECKS[role]
            for name in names[names.index(after) + 1:]:
                if name in ("sigterm", "authenticated-join"):
                    continue
                suite.skip(name, "", why)

        if not suite.check_launch():
            rest_skipped("launch", f"the service {svc.describe_exit()}")
        elif not suite.check_liveliness():
            rest_skipped("liveliness", "the service is not up")
        else:
            suite.check_version()
            suite.check_state()
            suite.check_configure_mismatch()
            configured = suite.check_configure()
            suite.check_malformed()
            stepped = configured and suite.check_steps()
            names = CHECKS[role]
            after_step = names[names.index("step") + 1:names.index("latency")]
            if not stepped:
                for name in (() if configured else ("step",)) + after_step:
                    suite.skip(name, "", "step failed" if configured else "configure failed")
            else:
                extra = [suite.check_pipelined] if role == "line" else [suite.check_two_way]
                for fn in extra + [suite.check_determinism, suite.check_restore_unknown, suite.check_batch]:
                    fn()
                for check in (features.check_credit, features.check_step_flags, features.check_state_export):
                    check(suite)
            if configured:
                suite.check_latency()
                report.latency = getattr(suite, "latency", {})
            else:
                suite.skip("latency", "", "configure failed")
            if suite.dead():
                suite.add("finish", False, "Ack(finish)", suite.dead())
                suite.add("exit", False, "exit code 0 after Finish", suite.dead())
            else:
                suite.check_finish()
            for check in (traffic.check_one_reply, traffic.check_own_keys, traffic.check_finite_data,
                          traffic.check_shape_cadence):
                if configured or check is not traffic.check_shape_cadence:
                    check(suite)
                else:
                    suite.skip("shape-cadence", "", "configure failed")
        emit(auth.check())
        if term is None:
            emit(CheckResult("sigterm", "FAIL", "the process starts", term_err))
        else:
            emit(_sigterm_check(session, term_run, role, term, timeout))
        if not report.ok:
            report.log_tail = svc.tail(_LOG_TAIL)
        return report
    finally:
        if driver is not None:
            driver.close()
        stop_all(services)
        if auth is not None:
            auth.close()
        session.close()
        shutil.rmtree(tmp, ignore_errors=True)


class _Tee(list):
    """A results list that also reports each appended check."""

    def __init__(self, emit: Callable[[CheckResult], None]) -> None:
        super().__init__()
        self._emit = emit

    def append(self, item: CheckResult) -> None:  # type: ignore[override]
        super().append(item)
        self._emit(item)
