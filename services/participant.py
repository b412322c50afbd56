"""The runtime that hosts any `SolverAdapter` as a Zenoh service.

A participant ``name`` in run ``run``:

- declares a queryable on ``castsim/<run>/<name>/ctl`` that takes Configure, Step,
  Checkpoint, Restore and Finish and answers Ack or ErrorReply (msgpack, see
  `castsim.protocol.codec`);
- publishes every data message the adapter returns on ``key_for(run, msg)`` *before*
  it replies; the Ack's ``info["published"]`` lists their type tags (in order), and
  ``info["solve_time"]`` is the adapter's wall time for the request (s);
- a "line" adapter (``adapter.role == "line"``) subscribes to ``castsim/<run>/rod/tip``
  and gets the TipKinematics with the Step's (window, iteration) as ``inputs``,
  waiting for it (it may arrive after the Step query) until ``input_timeout`` s after
  the Step *arrived* (requests queued together do not add up their waits);
- a line configured with ``common["follow_tip"]`` re-solves an implicit window's later
  iterations on the rod's tip itself, holding the window's Step query until its next
  request (`castsim.services.tip_follow`);
- declares the liveliness token ``castsim/<run>/@alive/<name>`` once it is ready;
- checks every request against where it is before acting or waiting: a Step for the
  next window only (the last stepped + 1, or the one just restored) at t0 = Configure.t0
  + window · Configure.window, dt = Configure.window; a Checkpoint for that window; an
  exported state (``Restore.state``) at that window's time — else an ErrorReply naming
  the field;
- keeps checkpoints through the adapter's base class (`SolverAdapter.checkpoint` ...,
  the msgpack state envelope of `castsim.protocol.state` for exports), a bounded set:
  a Checkpoint's Ack ``info["kept"]`` lists the windows still held (ascending).

The session, the queryable, the subscriber, the token and the publishers are context
managers (``with``): whatever ends `serve`, they are undeclared and closed in order.

Memory is bounded in bytes (`castsim.services.inbox`, flags ``--max-request-bytes``,
``--max-queued-bytes``, ``--max-tip-bytes``, ``--max-tip-buffer-bytes``): a request over
its cap, or one that does not fit in the queue, is answered at once unread with an
ErrorReply naming the cap; a tip over its cap is dropped, logged, and fails its Step.

Errors never kill the service: a control payload it cannot decode/validate gets
ErrorReply(code "decode" | "validation" | "version", field, message); an AdapterError
gets code ``err.code`` (normally "solver"); anything unexpected gets "internal"; an
ErrorReply always encodes (text truncated, a non-finite t sent as NaN). Queries
are handled one at a time on the main thread (adapters are not thread-safe). Finish
is acknowledged, then `serve` returns 0; SIGINT/SIGTERM also end it cleanly (token
undeclared, session closed, return 0) — or, not ended ``STOP_GRACE`` s later, with every
thread's traceback on stderr and exit 1. One line per lifecycle event goes to stderr.

Latency: replies go out ``express``; data publications do not (express cost 17–28 µs
CPU per put against 2–6 µs batched, and the implicit cast, where the line waits for
the rod's tip, ran no slower without it: docs/README-results.md). Queued Steps (the orchestrator's one-way run-ahead)
are answered in order. BLAS is switched to one thread (unless OPENBLAS_NUM_THREADS /
OMP_NUM_THREADS say otherwise): the solvers' matrices are small and each participant
is its own process, so BLAS threads only burn the cores the others need.
"""
from __future__ import annotations

import argparse
import contextlib
import ctypes
import dataclasses
import faulthandler
import math
import os
import queue
import signal
import sys
import threading
import time
import traceback
from typing import Any, Callable, Sequence

from castsim.protocol import batch, codec, keys
from castsim.protocol.codec import ERROR_CODES
from castsim.protocol.errors import DecodeError, ProtocolError, VersionError
from castsim.protocol.messages import (
    Ack, Checkpoint, Configure, ErrorReply, Finish, Message, Restore, Step,
)
from castsim.protocol.state import state_time
from castsim.protocol.session import (
    ZenohSettings, add_zenoh_arguments, exit_now, open_session, run_from_args, settings_from_args,
)
from castsim.services.adapter import AdapterError, SolverAdapter
from castsim.services.stop_grace import exit_if_stuck, first_signal
from castsim.services.tip_follow import TipFollower
from castsim.services.inbox import (
    QUERY_OVERHEAD, Limits, RequestQueue, TipDropped, TipInbox, add_limit_arguments, limits_from_args,
)

__all__ = ["serve", "add_service_parser", "service_main", "ControlHandler", "single_thread_blas"]

_STOP = object()
_NUDGE = object()  # a following line's wake-up: a tip has arrived (`tip_follow`)
_SWITCH_INTERVAL = 2e-4  # s, GIL hand-over to zenoh's callback threads (see serve)
STOP_GRACE = 10.0  # s after SIGINT/SIGTERM: a participant not ended by then exits 1 (exit_if_stuck)
MAX_CREDIT = 100  # windows one Step may grant (Step.windows), told in the Configure Ack's info["max_windows"]


def _log(name: str, run: str, text: str) -> None:
    print(f"castsim {name} [{run}]: {text}", file=sys.stderr, flush=True)


_BLAS_SETTERS = ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads",
                 "openblas_set_num_threads64_", "openblas_set_num_threads")


def single_thread_blas() -> int:
    """Set every OpenBLAS loaded in this process to one thread, unless the environment
    chose a thread count. Returns how many libraries were set (Linux; 0 elsewhere)."""
    if os.environ.get("OPENBLAS_NUM_THREADS") or os.environ.get("OMP_NUM_THREADS"):
        return 0
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as f:
            libs = sorted({line.split()[-1] for line in f if "openblas" in line.lower() and "/" in line})
    except OSError:
        return 0
    done = 0
    for path in libs:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for sym in _BLAS_SETTERS:
            fn = getattr(lib, sym, None)
            if fn is not None:
                fn.argtypes = [ctypes.c_int]
                fn(1)
                done += 1
                break
    return done


def _error_code(exc: ProtocolError) -> str:
    if isinstance(exc, DecodeError):
        return "decode"
    if isinstance(exc, VersionError):
        return "version"
    return "validation"


MAX_REPLY_TEXT = 2000  # characters of an ErrorReply message (a field name: 200)
_TIME_TOL = 1e-6  # of the window: how far a Step's t0 / a state's t may be off the window grid


def _clip(text: str, limit: int) -> str:
    text = str(text)
    return text if len(text) <= limit else text[: limit - 13] + " [truncated]"


class ControlHandler:
    """Transport-free dispatch of control payloads to an adapter.

    ``handle(payload) -> (reply_bytes, finished)``: decodes, checks the request against
    where the participant is (a Step is for the next window — the one after the last
    stepped, or the one just restored — with the Configure's window grid for t0 and dt;
    a Checkpoint for the start of that window), calls the adapter, hands the adapter's
    output to ``publish(msg, encoded)`` before building the Ack. ``inputs_for(step)``
    supplies a line's inputs (raise TimeoutError / AdapterError when they do not come).
    The reply always encodes: an ErrorReply's text is truncated and a non-finite ``t``
    becomes NaN.
    """

    def __init__(self, adapter: SolverAdapter, *, name: str, run: str,
                 publish: Callable[[Message, bytes], None],
                 inputs_for: Callable[[Step], Sequence[Message]] | None = None,
                 log: Callable[[str], None] | None = None) -> None:
        self.adapter = adapter
        self.name = name
        self.run = run
        self.publish = publish
        self.inputs_for = inputs_for or (lambda step: ())
        self.log = log or (lambda text: _log(name, run, text))
        self.configured = False
        self.t = float("nan")
        self.window = -1  # the last window stepped: the next Step is window + 1
        self._t0 = 0.0
        self._dt = float("nan")
        self._failed_window: int | None = None
        self.batch = False  # Configure.common["batch"] == 1: a credit's data go out as batches
        self.following = False  # a line re-solving implicit windows on the tip (`tip_follow`)
        self.last_ok = False  # the last request was acknowledged (not an ErrorReply) ...
        self.last_published: list[str] = []  # ... the type tags its Step published
        self.last_solve = 0.0  # ... and the adapter's time for it (s)
        self.opened = False  # the last request was the first Step of a window a follower holds

    # -- replies
    def _error(self, code: str, field: str, message: str, window: int = -1, log: bool = True) -> bytes:
        if code not in ERROR_CODES:
            code = "solver"
        field, message = _clip(field, 200), _clip(message, MAX_REPLY_TEXT)
        if log:
            self.log(f"error reply ({code}{', ' + field if field else ''}): {message}")
        t = self.t if math.isfinite(self.t) else float("nan")
        window = window if isinstance(window, int) and abs(window) < 2 ** 63 else -1
        try:
            return codec.encode(ErrorReply(participant=self.name, code=code, field=field,
                                           message=message, window=window, t=t))
        except ProtocolError:  # e.g. a lone surrogate in the text: still answer
            return codec.encode(ErrorReply(participant=self.name, code=code, field="",
                                           message="(error text not encodable)", window=-1))

    def refusal(self, code: str, field: str, message: str) -> bytes:
        """An encoded ErrorReply for a request refused unread (any thread; not logged)."""
        return self._error(code, field, message, log=False)

    def _ack(self, request: str, window: int, iteration: int, info: dict[str, Any]) -> bytes:
        self.last_ok = True
        t = self.t if math.isfinite(self.t) else 0.0
        return codec.encode(Ack(participant=self.name, request=request, window=window,
                                iteration=iteration, t=t, info=info))

    def _nominal_t(self, window: int) -> float:
        """The start of ``window`` on the Configure's grid (s)."""
        return self._t0 + window * self._dt

    nominal_t = _nominal_t

    @property
    def window_dt(self) -> float:
        """The configured window (s)."""
        return self._dt

    # -- dispatch
    def handle(self, payload: bytes) -> tuple[bytes, bool]:
        try:
            msg = codec.decode(payload)
        except ProtocolError as exc:
            return self._error(_error_code(exc), exc.field, str(exc)), False
        window = getattr(msg, "window", -1)
        window = window if isinstance(window, int) else -1
        self._failed_window = None
        self.last_ok = self.opened = False
        try:
            return self._dispatch(msg)
        except AdapterError as exc:
            return self._error(exc.code, exc.field, f"{type(msg).__name__}: {exc}", self._at(window)), False
        except ProtocolError as exc:  # the adapter produced a message the codec rejects
            return self._error("internal", exc.field, f"{type(msg).__name__}: adapter output invalid: {exc}",
                               self._at(window)), False
        except Exception as exc:  # keep serving: report, log the traceback
            traceback.print_exc(file=sys.stderr)
            return self._error("internal", "", f"{type(msg).__name__}: {type(exc).__name__}: {exc}",
                               self._at(window)), False

    def _at(self, window: int) -> int:
        """The window a failure happened in: inside a credit Step the one being stepped."""
        return self._failed_window if self._failed_window is not None else window

    def _check_step(self, msg: Step) -> None:
        nxt = self.window + 1
        if msg.window != nxt:
            raise AdapterError(
                f"Step.window is {msg.window}, but this participant is at the start of window {nxt} "
                "(a Step is for the next window, or the window just restored)", field="Step.window", code="state")
        if abs(msg.dt - self._dt) > _TIME_TOL * self._dt:
            raise AdapterError(f"Step.dt is {msg.dt!r} s, the configured window is {self._dt!r} s",
                               field="Step.dt", code="validation")
        want = self._nominal_t(msg.window)
        if abs(msg.t0 - want) > _TIME_TOL * self._dt:
            raise AdapterError(f"Step.t0 is {msg.t0!r} s, window {msg.window} starts at {want!r} s",
                               field="Step.t0", code="validation")

    def _credit(self, msg: Step) -> bytes:
        """A Step with a credit of ``msg.windows`` windows (one-way): each window stepped as
        its own Step (the same adapter calls and messages as one Step per window, published
        window by window as they are made; configured with ``common["batch"] == 1`` the
        TipKinematics, TipForce and LineDiagnostics go out at the end instead, as batches,
        `castsim.protocol.batch`), one Ack for all: ``info["published"]`` the type tags of
        what was put, in order (a batch: ``"batch:<type>"``), ``info["published_windows"]``
        the messages' tags per window, ``info["windows"]`` the count. A failure names the
        window it happened in."""
        if msg.windows > MAX_CREDIT:
            raise AdapterError(f"Step.windows is {msg.windows}, at most {MAX_CREDIT} (the Configure "
                               f"Ack's info['max_windows'])", field="Step.windows", code="validation")
        if msg.iteration != 0 or any(a.size for a in (msg.force0, msg.force1, msg.acc0, msg.acc1)):
            raise AdapterError("Step.windows > 1 is for one-way coupling only (iteration 0, no "
                               "interface load)", field="Step.windows", code="validation")
        tags: list[list[str]] = []
        put: list[str] = []  # the tags of what was put, in order (the delivery counts)
        held: dict[str, list[Message]] = {}  # batched types, held until the credit's end
        solve = 0.0
        for j in range(msg.windows):
            k = msg.window + j
            one = Step(window=k, iteration=0, t0=self._nominal_t(k), dt=msg.dt,
                       use_jacobian=msg.use_jacobian)
            self._failed_window = k
            inputs = self.inputs_for(one)
            t_start = time.perf_counter()
            out = self.adapter.step(one, inputs)
            solve += time.perf_counter() - t_start
            if self.batch:
                later = [m for m in out if m.TYPE in batch.BATCHED]
                out_now = [m for m in out if m.TYPE not in batch.BATCHED]
                for m in later:  # validated when packed (`batch.pack`)
                    held.setdefault(m.TYPE, []).append(m)
            else:
                out_now = out
            encoded = [(m, codec.encode(m)) for m in out_now]  # all valid before any is published
            for m, data in encoded:
                self.publish(m, data)
            put.extend(m.TYPE for m in out_now)
            self.t = one.t0 + one.dt
            self.window = k
            tags.append([m.TYPE for m in out])
        self._failed_window = None
        for tag, msgs in held.items():
            for data in batch.pack_all(msgs):
                self.publish(msgs[0], data)
                put.append(f"{batch.TYPE}:{tag}")
        return self._ack("step", msg.window, 0, {
            "published": put, "published_windows": tags,
            "windows": msg.windows, "solve_time": solve})

    def _dispatch(self, msg: Message) -> tuple[bytes, bool]:
        if isinstance(msg, Configure):
            if msg.run != self.run:
                return self._error("validation", "Configure.run",
                                   f"Configure.run: {msg.run!r} but this service serves run {self.run!r}"), False
            if msg.participant != self.name:
                return self._error("validation", "Configure.participant",
                                   f"Configure.participant: {msg.participant!r} but this service is {self.name!r}"), False
            t_start = time.perf_counter()
            self.configured = False
            info = dict(self.adapter.configure(msg) or {})
            info["solve_time"] = time.perf_counter() - t_start
            self.adapter.clear_checkpoints()
            self.configured = True
            self.t = msg.t0
            self._t0, self._dt = float(msg.t0), float(msg.window)
            self.window = -1
            self.batch = msg.common.get("batch") == 1
            info["batch"] = 1  # this runtime reads batches (`castsim.protocol.batch`), and sends them when asked
            self.following = self.adapter.role == "line" and msg.common.get("follow_tip") is True
            if self.following:
                info["follow_tip"] = True  # implicit re-solves on the rod's tip (`tip_follow`)
            info["max_windows"] = MAX_CREDIT  # this runtime takes Steps with a credit of windows
            info["step_restore"] = True  # ... and Steps that restore their window's checkpoint first
            info["step_checkpoint"] = True  # ... or save it first
            self.log(f"configured (t0 = {msg.t0} s, window = {msg.window} s)")
            return self._ack("configure", -1, 0, info), False
        if isinstance(msg, Finish):
            t_start = time.perf_counter()
            info = dict(self.adapter.finish() or {}) if self.configured else {}
            info["solve_time"] = time.perf_counter() - t_start
            self.log(f"finish ({msg.reason})")
            return self._ack("finish", self.window, 0, info), True
        if not isinstance(msg, (Step, Checkpoint, Restore)):
            return self._error("validation", "type",
                               f"type: {msg.TYPE!r} is not a control message (configure, step, checkpoint, restore, finish)"), False
        if not self.configured:
            return self._error("state", "type", f"{msg.TYPE} before configure", msg.window), False
        if isinstance(msg, Step):
            if msg.restore:  # "restore checkpoint `window` first" (Step.restore)
                if msg.windows != 1:
                    raise AdapterError("Step.restore is for one window (an implicit re-solve), not a credit",
                                       field="Step.restore", code="validation")
                self._restore(msg.window)
            if msg.checkpoint:  # "save the state at the start of `window` first" (Step.checkpoint)
                if msg.windows != 1:
                    raise AdapterError("Step.checkpoint is for one window (implicit coupling), not a credit",
                                       field="Step.checkpoint", code="validation")
                self._checkpoint(msg.window)
            self._check_step(msg)  # before waiting for any input
            if msg.windows != 1:
                return self._credit(msg), False
            inputs = self.inputs_for(msg)
            t_start = time.perf_counter()
            out = self.adapter.step(msg, inputs)
            solve = time.perf_counter() - t_start
            encoded = [(m, codec.encode(m)) for m in out]  # all valid before any is published
            for m, data in encoded:
                self.publish(m, data)
            self.t = msg.t0 + msg.dt
            self.window = msg.window
            self.last_published, self.last_solve = [m.TYPE for m in out], solve
            self.opened = self.following and msg.checkpoint and msg.iteration == 0
            return self._ack("step", msg.window, msg.iteration,
                             {"published": self.last_published, "solve_time": solve}), False
        if isinstance(msg, Checkpoint):
            self._checkpoint(msg.window, "Checkpoint.window")
            info: dict[str, Any] = {"kept": self.adapter.checkpoints()}  # bounded: see KEEP_CHECKPOINTS
            if msg.export:
                info["state"] = self.adapter.export_state(msg.window)
            return self._ack("checkpoint", msg.window, 0, info), False
        # Restore
        want = self._nominal_t(msg.window)
        if msg.state:
            t = state_time(msg.state)  # checked before anything is loaded
            if t is not None and not abs(t - want) <= _TIME_TOL * self._dt:
                raise AdapterError(f"Restore.state.t is {t!r} s, window {msg.window} starts at {want!r} s",
                                   field="Restore.state.t", code="validation")
            t = self.adapter.import_state(msg.window, msg.state)
            t = float(t) if isinstance(t, (int, float)) else want
            self.log(f"restored the exported state of window {msg.window} (t = {t} s)")
            self.t = t
            self.window = msg.window - 1
        else:
            self._restore(msg.window)
        return self._ack("restore", msg.window, 0, {}), False

    def _checkpoint(self, window: int, field: str = "Step.window") -> None:
        """Save the state at the start of ``window`` (a Checkpoint, or a Step with
        ``checkpoint``): only where this participant is."""
        if window != self.window + 1:
            raise AdapterError(f"{field} is {window}, but this participant is at the start of window "
                               f"{self.window + 1}", field=field, code="state")
        self.adapter.checkpoint(window)

    def _restore(self, window: int) -> None:
        """Return to the checkpoint of ``window`` (a Restore, or a Step with ``restore``)."""
        t = self.adapter.restore(window)
        self.t = float(t) if isinstance(t, (int, float)) else self._nominal_t(window)
        self.window = window - 1


def _query_bytes(query) -> int:
    """What a query holds: its payload and attachment (bytes), unread."""
    return sum(len(z) for z in (query.payload, query.attachment) if z is not None)


def serve(adapter: SolverAdapter, *, name: str, run: str, settings: ZenohSettings,
          input_timeout: float = 30.0, limits: Limits | None = None) -> int:
    """Host ``adapter`` as participant ``name`` of ``run`` until Finish or a signal.
    Returns the exit code (0 on Finish, SIGINT or SIGTERM).

    A request's deadline is ``input_timeout`` s after it *arrived*: a line waits for
    its tip until then, and requests queued behind a slow one do not add up.
    ``limits``: the byte caps on its input (`castsim.services.inbox.Limits`); the
    session's zenoh message size limit is set from them."""
    keys.validate_run(run)
    keys.validate_participant(name)
    limits = limits or Limits()
    settings = dataclasses.replace(settings, max_message_bytes=limits.message_bytes)
    stop = threading.Event()
    work = RequestQueue(limits.queued_bytes)
    inbox = TipInbox(limits, lambda text: _log(name, run, text), where=keys.tip(run))
    refused = [0]  # requests refused unread (logged one by one up to 10, then at powers of two)
    reason = "finish"
    deadline = math.inf  # of the request being handled (time.monotonic())

    @first_signal  # a second signal would land inside this one's locks
    def on_signal(signum, _frame):
        nonlocal reason
        exit_if_stuck(STOP_GRACE)  # first: a stop that blocks is still bounded
        reason = signal.Signals(signum).name
        stop.set()
        work.stop(_STOP)

    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, on_signal)
    try:
        try:
            session = open_session(settings)
        except ConnectionError as exc:
            _log(name, run, str(exc))
            return 1
        import zenoh  # only the runtime needs it; keeps `castsim.protocol.codec` users light

        with session, contextlib.ExitStack() as publishers_stack:
            publishers: dict[str, Any] = {}

            def publish(msg: Message, data: bytes) -> None:
                key = keys.key_for(run, msg)
                pub = publishers.get(key)
                if pub is None:
                    pub = publishers[key] = publishers_stack.enter_context(session.declare_publisher(
                        key, congestion_control=zenoh.CongestionControl.BLOCK, express=False,
                        reliability=zenoh.Reliability.RELIABLE))  # every message reaches the recorder
                pub.put(data)

            def inputs_for(step: Step) -> Sequence[Message]:
                if adapter.role != "line":
                    return ()
                try:
                    return (inbox.wait(step.window, step.iteration, deadline - time.monotonic(), stop),)
                except TipDropped as exc:
                    raise AdapterError(
                        f"the TipKinematics for window {step.window}, iteration {step.iteration} on "
                        f"{keys.tip(run)} was dropped: {exc}", field="TipKinematics", code="validation") from None
                except TimeoutError:
                    raise AdapterError(
                        f"no TipKinematics for window {step.window}, iteration {step.iteration} "
                        f"on {keys.tip(run)} within {input_timeout} s of the Step", field="TipKinematics",
                        code="timeout") from None

            handler = ControlHandler(adapter, name=name, run=run, publish=publish, inputs_for=inputs_for)
            single_thread_blas()
            # zenoh delivers queries and samples on its own threads, which need the GIL for
            # the callback while the solver computes on the main thread; Python hands the GIL
            # over only every switch interval (5 ms by default), and the link's receive
            # thread waits that long: a run-ahead Step or the line's tip would sit there.
            sys.setswitchinterval(min(sys.getswitchinterval(), _SWITCH_INTERVAL))

            def answer(query, data: bytes) -> None:
                try:
                    query.reply(query.key_expr, data, express=True)
                except Exception as exc:  # the querier may be gone
                    _log(name, run, f"could not answer a query: {type(exc).__name__}: {exc}")
                finally:
                    query.drop()

            def has_tip(window: int, iteration: int) -> bool:
                try:
                    inbox.wait(window, iteration, 0.0, stop)
                    return True
                except TimeoutError:
                    return False

            follower = TipFollower(handler, has_tip, answer)

            def on_tip(sample) -> None:
                inbox.put(str(sample.key_expr), sample.payload)
                if handler.following and follower.nudge():
                    work.offer((0.0, _NUDGE), 0)

            def refuse(query, code: str, text: str) -> None:
                refused[0] += 1
                n = refused[0]
                if n <= 10 or n & (n - 1) == 0:
                    _log(name, run, f"error reply ({code}, request): {text} ({n} refused so far)")
                answer(query, handler.refusal(code, "request", text))

            def on_query(query) -> None:
                # checked before anything is read or queued: zenoh's thread, the main one may be busy
                size = _query_bytes(query)
                if size > limits.request_bytes:
                    refuse(query, "validation", f"request of {size} bytes is over this participant's cap of "
                           f"{limits.request_bytes} bytes (--max-request-bytes, CASTSIM_MAX_REQUEST_BYTES)")
                elif not work.offer((time.monotonic(), query), size + QUERY_OVERHEAD):
                    refuse(query, "state", f"request of {size} bytes refused: {work.held} bytes of requests "
                           f"are held already, the cap is {limits.queued_bytes} bytes "
                           f"(--max-queued-bytes, CASTSIM_MAX_QUEUED_BYTES)")

            direct = zenoh.handlers.Callback  # indirect=False: trivial callbacks, no thread hop
            with contextlib.ExitStack() as declared:
                if adapter.role == "line":
                    declared.enter_context(session.declare_subscriber(keys.tip(run), direct(on_tip, indirect=False)))
                declared.enter_context(session.declare_queryable(keys.ctl(run, name), direct(on_query, indirect=False)))
                declared.enter_context(session.liveliness().declare_token(keys.alive(run, name)))
                _log(name, run, f"ready: role {adapter.role or '-'}, zenoh {settings.mode}, ctl {keys.ctl(run, name)}")
                finished = False
                blas_rechecked = False  # libraries a solver loads at Configure get one thread too
                while not finished and not stop.is_set():
                    try:
                        item, charge = work.get(timeout=0.5)
                    except queue.Empty:
                        continue
                    if item is _STOP:
                        break
                    arrived, query = item
                    if query is _NUDGE:  # step the open window's iterations whose tips are in
                        follower.woken()
                        deadline = time.monotonic() + input_timeout
                        try:
                            follower.advance()
                        except Exception as exc:  # never ends the service (handle() itself does not raise)
                            _log(name, run, f"could not step a followed iteration: {type(exc).__name__}: {exc}")
                        continue
                    deadline = arrived + input_timeout
                    held = False
                    try:
                        follower.close()  # a request after a followed window: answer its Step first
                        payload = query.payload.to_bytes() if query.payload is not None else b""
                        reply, finished = handler.handle(payload)
                        held = handler.opened
                        if held:
                            follower.hold(query)
                        else:
                            query.reply(query.key_expr, reply, express=True)
                        if handler.configured and not blas_rechecked:
                            blas_rechecked = True
                            single_thread_blas()
                    except Exception as exc:  # a broken query must not end the service
                        _log(name, run, f"could not answer a query: {type(exc).__name__}: {exc}")
                    finally:
                        if not held:
                            query.drop()
                        del query, item
                        work.release(charge)
                follower.close()
                if not finished:
                    _log(name, run, f"stopping on {reason}")
            # token, queryable and subscriber undeclared; publishers and session next
        _log(name, run, "stopped")
        return 0
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
        faulthandler.cancel_dump_traceback_later()


def _add_arguments(parser: argparse.ArgumentParser, name: str) -> None:
    add_zenoh_arguments(parser)
    parser.add_argument("--name", default=name, type=keys.validate_participant,
                        help=f"participant name, the key castsim/<run>/<name>/ctl (default: {name})")
    parser.add_argument("--input-timeout", type=float, default=30.0, metavar="S",
                        help="how long a line waits for the window's tip kinematics (s, default 30)")
    add_limit_arguments(parser)


def _limits(args: argparse.Namespace) -> Limits:
    try:
        return limits_from_args(args)
    except ValueError as exc:
        print(f"castsim {getattr(args, 'name', '')}: {exc}", file=sys.stderr)
        raise SystemExit(2) from None


def _run(args: argparse.Namespace, make_adapter: Callable[[], SolverAdapter]) -> int:
    limits = _limits(args)
    return serve(make_adapter(), name=args.name, run=run_from_args(args),
                 settings=settings_from_args(args), input_timeout=args.input_timeout, limits=limits)


def _run_and_exit(args: argparse.Namespace, make_adapter: Callable[[], SolverAdapter]) -> int:
    """`_run`, then end the process at once (`castsim.protocol.session.exit_now`): the
    built-in ``castsim rod|line|rigid-rod`` commands, whose work is done when serve returns."""
    exit_now(_run(args, make_adapter))
    return 1  # not reached


def add_service_parser(subparsers, command: str, *, name: str,
                       make_adapter: Callable[[], SolverAdapter], help: str,
                       input_timeout_help: str | None = None) -> argparse.ArgumentParser:
    """``castsim <command>``: sets ``func(args) -> exit code`` as the parser default.
    With ``input_timeout_help`` (a built-in service saying what ``--input-timeout`` means
    for it), a ValueError from reading the settings is one line and exit 1
    (`argtypes.report_value_errors`)."""
    parser = subparsers.add_parser(command, help=help, description=help)
    _add_arguments(parser, name)
    parser.set_defaults(func=lambda args: _run_and_exit(args, make_adapter))
    if input_timeout_help is not None:
        from castsim.services.argtypes import positive_seconds, report_value_errors, set_option

        set_option(parser, "--input-timeout", type=positive_seconds, help=input_timeout_help)
        report_value_errors(parser, f"castsim {command}")
    return parser


def service_main(command: str, *, name: str, make_adapter: Callable[..., SolverAdapter],
                 argv: Sequence[str] | None = None,
                 add_arguments: Callable[[argparse.ArgumentParser], None] | None = None,
                 description: str | None = None, prog: str | None = None) -> int:
    """Entry point of a service (``python -m castsim.services.<x>``, or your own
    ``python my_line.py``): parses the Zenoh flags (``--run``, ``--mode``, ``--connect``,
    ``--listen`` ... and ``CASTSIM_*``), ``--name`` and ``--input-timeout``, then serves
    ``make_adapter()`` until Finish or a signal; returns the exit code. With
    ``add_arguments(parser)`` (your own flags) the adapter is built as
    ``make_adapter(args)``."""
    parser = argparse.ArgumentParser(prog=command, description=description)
    _add_arguments(parser, name)
    if add_arguments is not None:
        add_arguments(parser)
    args = parser.parse_args(argv)
    if add_arguments is not None:
        factory = make_adapter
        return _run(args, lambda: factory(args))
    return _run(args, make_adapter)
