"""``castsim record``: the Zenoh recording service.

Subscribes to ``castsim/<run>/**`` (liveliness keys skipped) and writes every sample
verbatim to an MCAP file (`castsim.recorder.writer.McapRecorder`). Declares the liveliness token
``castsim/<run>/@alive/recorder`` once it is subscribed, and answers control queries on
``castsim/<run>/recorder/ctl``:

- ``Configure``: ``section = {"toml": <scenario TOML text>, "name": <scenario name>}``
  is stored as the "scenario" metadata record; ``section["provenance"]`` (a str -> str
  map, see `castsim.recorder.provenance`) is merged into the "provenance" record; replies Ack.
- ``Finish``: drains (until the counts its attachment's ``expected`` names are written,
  at most ``DRAIN_EXPECTED_MAX`` s; without them until ``DRAIN_QUIET`` s without a
  sample, at most ``DRAIN_MAX`` s), finalizes the file, replies ``Ack(info={"messages":
  N, "path": P, "undecodable": U, "invalid": I, "written": {key: count}, "foreign":
  {key: refused}})`` (with ``"invalid_first"`` when I > 0) and exits 0.
- Data on a participant's key is accepted only from the session the Configure's
  ``section["sources"]`` names for it; Configure/Finish only with the token of the
  orchestrator that configured the recorder first (``castsim.protocol.attachment``;
  docs/README-deploy.md, "Who may speak for a run").
- anything else: ErrorReply (code "state": the recorder does not step).

Every sample is checked as it is written (`castsim.protocol.dataplane.check_sample`:
its schema, finite values, shapes, a key of the run carrying its type). One that fails
is still written verbatim on its key's channel (the evidence), counted (``invalid``)
and logged, and the first ones (`FAULTS_PUBLISHED`) are published at once on
``keys.fault(run)`` as an ErrorReply naming the participant that sent it (by its
session, else the key's), the field, the window and t; ``message`` starts with the
key. The orchestrator fails the run on it. A recording holding such a sample never
ends as "completed": its provenance ``ending`` says ``failed: <the first>``.

SIGINT/SIGTERM/SIGHUP finalize the file and exit 0. A payload the codec rejects is thus
written on its key's channel, counted and logged; one whose time cannot be a log time
is recorded at the latest sim time and counted (``odd_times``); the recorder keeps
running (see `castsim.recorder.writer`). The file cannot be written (disk full): one
line on stderr naming the file and "no space left on device", exit 1; the chunks
written before stay recoverable.
"""
from __future__ import annotations

import argparse
import collections
import contextlib
import faulthandler
import logging
import math
import queue
import signal
import sys
import threading
import time
import tomllib
from pathlib import Path
from typing import Any, Callable

import zenoh

from castsim.protocol import codec, dataplane, keys
from castsim.protocol.attachment import decode_attachment
from castsim.protocol.errors import DecodeError, ProtocolError, VersionError
from castsim.protocol.messages import Ack, Configure, ErrorReply, Finish, Message
from castsim.protocol.session import (
    ZenohSettings, add_zenoh_arguments, exit_now, open_session, run_from_args, settings_from_args,
)

from castsim.services.argtypes import byte_size, env_byte_size
from castsim.services.stop_grace import FINALIZE_GRACE, exit_if_stuck, first_signal

from . import provenance
from .errors import RecorderError
from .writer import McapRecorder

log = logging.getLogger("castsim.recorder")

PARTICIPANT = "recorder"
DRAIN_QUIET = 0.2  # s without a sample that ends the Finish drain
DRAIN_MAX = 2.0  # s: the drain never takes longer
DRAIN_EXPECTED_MAX = 10.0  # s: the longest wait for the counts a Finish names
FAULTS_PUBLISHED = 10  # invalid samples published on keys.fault(run) at most (the first matters)


def scenario_name(toml_text: str, fallback: str = "") -> str:
    """The scenario's name: top-level ``name`` (or ``[scenario] name``), else ``fallback``."""
    from castsim.services.toml_depth import loads  # nesting-bounded: no RecursionError

    try:
        doc = loads(toml_text)
    except tomllib.TOMLDecodeError:
        return fallback
    name = doc.get("name")
    if not isinstance(name, str):
        sc = doc.get("scenario")
        name = sc.get("name") if isinstance(sc, dict) else None
    return name if isinstance(name, str) and name else fallback


QUEUE_BYTES = 16 << 20  # payload bytes waiting for the writer at most (back-pressure above)


class _BoundedQueue:
    """FIFO of (key, payload, wall ns, source session) holding at most ``max_bytes`` payload bytes:
    ``put`` blocks the Zenoh callback thread while it is full, so a fast publisher
    (congestion control BLOCK) is slowed down to the writer's pace instead of the
    recorder's memory growing. One item larger than the bound is let through alone.
    ``release()`` ends all waiting (shutdown)."""

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = int(max_bytes)
        self._items: collections.deque[tuple[str, bytes, int, str]] = collections.deque()
        self._bytes = 0
        self.peak_bytes = 0
        self._cond = threading.Condition()
        self._released = False

    def put(self, item: tuple[str, bytes, int, str]) -> None:
        size = len(item[1])
        with self._cond:
            while (self._items and self._bytes + size > self.max_bytes and not self._released):
                self._cond.wait(0.1)
            self._items.append(item)
            self._bytes += size
            self.peak_bytes = max(self.peak_bytes, self._bytes)
            self._cond.notify_all()

    def get(self, timeout: float = 0.0) -> tuple[str, bytes, int, str]:
        """The oldest item; waits up to ``timeout`` s; raises queue.Empty."""
        with self._cond:
            if not self._items and timeout > 0:
                self._cond.wait_for(lambda: bool(self._items), timeout)
            if not self._items:
                raise queue.Empty
            item = self._items.popleft()
            self._bytes -= len(item[1])
            self._cond.notify_all()
            return item

    def get_nowait(self) -> tuple[str, bytes, int, str]:
        return self.get(0.0)

    def release(self) -> None:
        with self._cond:
            self._released = True
            self._cond.notify_all()


class RecorderService:
    """The recording service; ``run()`` blocks until Finish or ``stop()``; returns the
    exit code. Thread-safe ``stop()`` (used by the signal handlers)."""

    def __init__(
        self,
        run: str,
        out: str | Path,
        settings: ZenohSettings,
        *,
        scenario_toml: str | None = None,
        scenario_name: str = "",
        compression: str = "zstd",
        chunk_size: int = 1 << 20,
        flush_interval: float | None = 1.0,
        queue_bytes: int = QUEUE_BYTES,
    ) -> None:
        self.run_id = keys.validate_run(run)
        self.out = Path(out)
        self.settings = settings
        self._scenario = (scenario_toml, scenario_name)
        self._writer_args = dict(compression=compression, chunk_size=chunk_size, flush_interval=flush_interval)
        self._samples = _BoundedQueue(queue_bytes)
        self._stop = threading.Event()
        self._last_t = 0.0
        self.recorder: McapRecorder | None = None
        self.ended_by = ""
        self._provenance_written = False
        self._init_acceptance()
        self.invalid = 0  # samples that fail dataplane.check_sample
        self._first_invalid: ErrorReply | None = None
        self._fault_pub = None  # publisher on keys.fault(run), while the session is open

    def stop(self) -> None:
        self._stop.set()
        self._samples.release()  # a callback waiting for room must not hold up the shutdown

    # --------------------------------------------------------------------- zenoh side
    def _on_sample(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        key = str(sample.key_expr)
        if "/@alive/" in key:
            return
        if not self._accept_sample(key, sample):
            return
        ts = sample.timestamp
        self._samples.put((key, sample.payload.to_bytes(), time.time_ns(), str(ts.get_id()) if ts is not None else ""))

    # -------------------------------------------------------------------- main thread
    def _write_pending(self, timeout: float) -> int:
        """Write queued samples, waiting up to ``timeout`` s for the first; returns count."""
        assert self.recorder is not None
        n = 0
        try:
            item = self._samples.get(timeout=timeout) if timeout > 0 else self._samples.get_nowait()
        except queue.Empty:
            return 0
        while True:
            key, payload, wall_ns, source = item
            try:
                msg = self._check(key, payload, source)
                self.recorder.write(key, payload, publish_time_ns=wall_ns, decoded=msg)  # logs an undecodable one
            except RecorderError:
                raise  # the file cannot be written (disk full ...): the recording ends
            except Exception as exc:  # noqa: BLE001 - no input may end the recording
                self.recorder.rejected += 1
                log.warning("payload on %s not recorded (%s: %s)", key[:200], type(exc).__name__, exc)
            n += 1
            try:
                item = self._samples.get_nowait()
            except queue.Empty:
                return n

    def _check(self, key: str, payload: bytes, source: str) -> Message | None:
        """The decoded message when ``payload`` is valid on ``key``, else None (and the
        fault counted and published)."""
        try:
            # a batch is checked (header, sizes, finite values) but not unpacked: its bytes are
            # written as received; the metrics stream unpacks it (`castsim.protocol.batch`)
            msg = dataplane.decode(payload)
        except ProtocolError as exc:
            self._fault(key, payload, source, exc, None)
            return None
        try:
            dataplane.check_key(self.run_id, key, msg)
        except ProtocolError as exc:
            self._fault(key, payload, source, exc, msg)
        return msg

    def _fault(self, key: str, payload: bytes, source: str, exc: ProtocolError, msg: Message | None) -> None:
        window, t = dataplane.where(payload)
        code = ("decode" if isinstance(exc, DecodeError) else "version" if isinstance(exc, VersionError)
                else "validation")
        note = ErrorReply(participant=self._sender(source, key), code=code, field=exc.field,
                          message=f"{dataplane.printable(key)}: {dataplane.printable(exc, 800)}",
                          window=-1 if window is None else window, t=math.nan if t is None else t)
        self.invalid += 1
        if self._first_invalid is None:
            self._first_invalid = note
        if self.invalid <= FAULTS_PUBLISHED or self.invalid % 1000 == 0:  # a flood is not a log flood
            log.warning("invalid message from %s: %s (window %s; %d such)", note.participant, note.message,
                        note.window, self.invalid)
        if self.invalid <= FAULTS_PUBLISHED and self._fault_pub is not None:
            try:
                self._fault_pub.put(codec.encode(note))
            except Exception as exc2:  # noqa: BLE001 - the count still fails the run at Finish
                log.warning("could not publish the fault on %s: %s", keys.fault(self.run_id), exc2)

    def _sender(self, source: str, key: str) -> str:
        """The run participant whose session ``source`` is, else the participant part of ``key``."""
        for name, sid in self._sources.items():
            if sid == source:
                return name
        parts = key.split("/")
        name = parts[2] if len(parts) > 3 and parts[0] == keys.PREFIX and parts[1] == self.run_id else ""
        if name and not self._sources:
            return dataplane.printable(name, 64)
        return f"session {dataplane.printable(source, 64)}" if source else "a session without a timestamp id"

    def _drain(self) -> None:
        start = quiet_since = time.monotonic()
        while True:
            now = time.monotonic()
            if now - quiet_since >= DRAIN_QUIET or now - start >= DRAIN_MAX:
                return
            if self._write_pending(0.02):
                quiet_since = time.monotonic()

    def _reply(self, query: zenoh.Query, msg: Message) -> None:
        try:
            query.reply(query.key_expr, codec.encode(msg))
        except Exception as exc:  # noqa: BLE001 - the asker may be gone; never fatal
            log.warning("could not reply to %s: %s", query.key_expr, exc)

    def _error(self, query: zenoh.Query, code: str, field: str, message: str) -> None:
        log.warning("control query rejected (%s, %s): %s", code, field, message)
        self._reply(query, ErrorReply(participant=PARTICIPANT, code=code, field=field, message=message))

    def _handle_query(self, query: zenoh.Query) -> bool:
        """Answer one control query; True when it was Finish (the file is closed)."""
        assert self.recorder is not None
        payload = query.payload
        if payload is None:
            self._error(query, "decode", "", "control query without payload")
            return False
        try:
            msg = codec.decode(payload.to_bytes())
        except ProtocolError as exc:
            code = ("decode" if isinstance(exc, DecodeError) else
                    "version" if isinstance(exc, VersionError) else "validation")
            self._error(query, code, exc.field, str(exc))
            return False
        except Exception as exc:  # noqa: BLE001 - the codec's own bug: still an answer, never fatal
            self._error(query, "validation", "", str(exc))
            return False
        if isinstance(msg, (Configure, Finish)) and self._control_refused(query, msg):
            return False
        if isinstance(msg, Configure):
            section = msg.section or {}
            self._set_sources(section.get("sources"))
            toml_text = section.get("toml")
            if toml_text is not None and not isinstance(toml_text, str):
                self._error(query, "validation", "Configure.section.toml",
                            f"Configure.section.toml: expected the scenario TOML text (str), got "
                            f"{type(toml_text).__name__} {str(toml_text)[:40]!r}")
                return False
            prov = section.get("provenance")
            if prov is not None:
                try:
                    prov = provenance.validate(prov)
                except ValueError as exc:
                    self._error(query, "validation", "Configure.section.provenance",
                                f"Configure.section.provenance: {exc}")
                    return False
            if toml_text is not None:
                name = section.get("name")
                self._add_scenario(toml_text, str(name) if name else scenario_name(toml_text))
            if prov is not None:
                self.recorder.update_provenance(prov)
                if not self._provenance_written:  # once: what a killed recorder still keeps
                    self.recorder.write_provenance("running")  # (more Configures cannot bloat the file)
                    self._provenance_written = True
            self._reply(query, Ack(participant=PARTICIPANT, request="configure", window=-1,
                                   iteration=0, t=msg.t0, info={"path": str(self.out)}))
            return False
        if isinstance(msg, Finish):
            expected = self._expected_of(query)
            if expected is not None:
                self._drain_until(expected)
            else:
                self._drain()
            info = self._close(f"finish: {self._finish_reason(msg.reason)}")
            info.update(self._delivery_info())
            metrics = self._metrics()
            if metrics is not None:
                info["metrics"] = metrics
            self._reply(query, Ack(participant=PARTICIPANT, request="finish", window=-1, iteration=0,
                                   t=self._last_t_s(), info=info))
            return True
        self._error(query, "state", "type",
                    f"type: the recorder answers configure and finish only, got {msg.TYPE!r}")
        return False

    # ------------------------------------------- who may speak for the run (h2's part)
    # docs/README-deploy.md "Who may speak for a run": data on castsim/<run>/<p>/... is
    # accepted only from the session the orchestrator names as participant <p>'s in its
    # Configure (section["sources"], session ids from the participants' control
    # replies); control (Configure, Finish) only from the orchestrator that configured
    # the recorder first (the token in its queries' attachment). Anything else is
    # refused, counted per key and reported in the Finish Ack's info["foreign"].
    def _init_acceptance(self) -> None:
        self._sources: dict[str, str] = {}  # participant name -> session id (hex)
        self._token: str | None = None  # the configuring orchestrator's token (None: not yet)
        self._foreign: dict[str, int] = {}  # key -> refused messages
        self._foreign_lock = threading.Lock()

    def _count_foreign(self, key: str) -> bool:
        """Count a refused message on ``key``; True for the first on that key."""
        with self._foreign_lock:
            if key in self._foreign or len(self._foreign) < 1024:  # bounded
                self._foreign[key] = self._foreign.get(key, 0) + 1
                return self._foreign[key] == 1
            return False

    def _accept_sample(self, key: str, sample: zenoh.Sample) -> bool:
        parts = key.split("/")
        owner = self._sources.get(parts[2]) if len(parts) > 3 else None
        if owner is None:
            return True  # not a run participant's key, or no sources configured yet
        ts = sample.timestamp
        if ts is not None and str(ts.get_id()) == owner:
            return True
        if self._count_foreign(key):  # logged once per key: a flood must not fill the log
            log.warning("foreign publisher on %s: session %s is not the run's %s (%s); not recorded",
                        key, str(ts.get_id()) if ts is not None else "without a timestamp id", parts[2], owner)
        return False

    def _set_sources(self, sources: Any) -> None:
        if isinstance(sources, dict) and all(isinstance(k, str) and isinstance(v, str) and 0 < len(v) <= 64
                                             for k, v in sources.items()) and len(sources) <= 16:
            self._sources = dict(sources)

    def _control_refused(self, query: zenoh.Query, msg: Message) -> bool:
        """True (and an error reply sent) when ``msg`` does not come from the orchestrator
        that configured this recorder."""
        att = query.attachment
        token = decode_attachment(att.to_bytes() if att is not None else None).get("token", "")
        if self._token is None:
            if isinstance(msg, Configure):
                self._token = token  # the first to configure the recorder owns it ("" = no token)
            return False
        if token == self._token:
            return False
        key = keys.ctl(self.run_id, PARTICIPANT)
        self._count_foreign(key)
        why = ("another orchestrator configured this recorder" if token
               else "a control query without the token of the orchestrator that configured it")
        self._error(query, "state", "type", f"foreign {msg.TYPE} on {key} refused: {why} "
                    f"(foreign publisher or duplicate run id)")
        return True

    def _expected_of(self, query: zenoh.Query) -> dict[str, int] | None:
        att = query.attachment
        return decode_attachment(att.to_bytes() if att is not None else None).get("expected")

    def _drain_until(self, expected: dict[str, int]) -> None:
        """Write until every key has ``expected[key]`` messages (the end-of-run barrier),
        at most ``DRAIN_EXPECTED_MAX`` s, then what is still queued."""
        assert self.recorder is not None
        deadline = time.monotonic() + DRAIN_EXPECTED_MAX
        while time.monotonic() < deadline:
            counts = self.recorder.counts
            if all(counts.get(k, 0) >= n for k, n in expected.items()):
                break
            self._write_pending(0.02)
        self._write_pending(0)

    def _delivery_info(self) -> dict[str, Any]:
        assert self.recorder is not None
        with self._foreign_lock:
            foreign = dict(self._foreign)
        return {"written": self.recorder.counts, "foreign": foreign}

    def _finish_reason(self, reason: str) -> str:
        """The ending a Finish gives the file: ``reason``, or "failed: ..." when the recorder
        refused a foreign message (that ends the run, exit 1: the file must not say completed)."""
        with self._foreign_lock:
            foreign = dict(self._foreign)
        if not foreign:
            return reason
        key, count = max(foreign.items(), key=lambda kv: kv[1])
        return (f"failed: foreign publisher on {key}: the recorder refused {count} message(s) from a "
                f"session that is not the run's ({sum(foreign.values())} on {len(foreign)} key(s))")

    def _add_scenario(self, toml_text: str, name: str) -> None:
        # --scenario and the orchestrator's Configure usually carry the same scenario:
        # store it once (a different one is stored again; readers take the latest).
        if (toml_text, name) != self._scenario:
            assert self.recorder is not None
            self.recorder.add_scenario(toml_text, name)
            self._scenario = (toml_text, name)

    def _metrics(self) -> dict[str, float] | None:
        """`castsim.services.analysis.metrics.recording_metrics` of what was written, computed as it
        was written (`castsim.services.analysis.metrics_stream`: no message kept), None if the stream
        gave up or cannot be computed; the launcher then reads the file."""
        assert self.recorder is not None
        try:
            metrics = self._metrics_stream.metrics()
        except Exception as exc:  # noqa: BLE001 - metrics must not end a finished recording
            log.warning("metrics of the recording not computed (%s: %s); the reader computes them",
                        type(exc).__name__, exc)
            return None
        if metrics is None:
            log.info("metrics of the recording not computed as a stream (%s); the reader computes them",
                     self._metrics_stream.broken)
        return metrics

    def _last_t_s(self) -> float:
        assert self.recorder is not None
        return self.recorder.last_sim_time_ns * 1e-9

    def _close(self, reason: str) -> dict[str, Any]:
        assert self.recorder is not None
        rec = self.recorder
        if not rec.closed:
            if rec.failed is None:
                rec.add_metadata("recording", {"messages": rec.message_count, "undecodable": rec.undecodable,
                                               "invalid": self.invalid, "odd_times": rec.odd_times,
                                               "rejected": rec.rejected, "ended_by": reason})
            ending = reason.removeprefix("finish: ")
            first = self._first_invalid
            if ending == "completed" and first is not None:  # never "completed" with invalid messages in it
                ending = f"failed: {self.invalid} invalid message(s), the first from {first.participant}: {first.message}"
            rec.close(ending=ending)
            self.ended_by = reason
            log.info("recorded %d messages (%d undecodable) on %d channels to %s (%s)",
                     rec.message_count, rec.undecodable, len(rec.counts), self.out, reason)
        info: dict[str, Any] = {"messages": rec.message_count, "undecodable": rec.undecodable,
                                "invalid": self.invalid, "odd_times": rec.odd_times, "rejected": rec.rejected,
                                "path": str(self.out)}
        first = self._first_invalid
        if first is not None:
            info["invalid_first"] = {"participant": first.participant, "field": first.field,
                                     "message": first.message, "window": first.window, "t": first.t}
        return info

    def run(self) -> int:
        self.recorder = McapRecorder(self.out, run=self.run_id, **self._writer_args)  # type: ignore[arg-type]
        from castsim.services.analysis.metrics_stream import MetricsStream

        self._metrics_stream = MetricsStream(self.run_id)  # the run's metrics at Finish, no message kept
        self.recorder.observe(self._metrics_stream.add)
        toml_text, name = self._scenario
        self._scenario = (None, "")
        if toml_text is not None:
            self._add_scenario(toml_text, name)
        with open_session(self.settings) as session:
            try:
                with contextlib.ExitStack() as declared:
                    declared.enter_context(session.declare_subscriber(keys.run_root(self.run_id), self._on_sample))
                    qbl = declared.enter_context(session.declare_queryable(
                        keys.ctl(self.run_id, PARTICIPANT), zenoh.handlers.FifoChannel(64)))
                    # REMOTE: the recorder's own subscriber does not get (nor record) its notices
                    self._fault_pub = declared.enter_context(session.declare_publisher(
                        keys.fault(self.run_id), congestion_control=zenoh.CongestionControl.BLOCK,
                        express=True, allowed_destination=zenoh.Locality.REMOTE))
                    declared.callback(setattr, self, "_fault_pub", None)
                    declared.enter_context(session.liveliness().declare_token(keys.alive(self.run_id, PARTICIPANT)))
                    # released first on the way out, before the undeclares: nothing more is
                    # written, and a callback blocked on the full queue must not block them
                    declared.callback(self._samples.release)
                    log.info("recording castsim/%s/** to %s", self.run_id, self.out)
                    while not self._stop.is_set():
                        self._write_pending(0.02)
                        query = qbl.try_recv()
                        if query is not None:
                            with query:
                                if self._handle_query(query):
                                    return 0
                        self.recorder.maybe_flush()
                    # SIGINT/SIGTERM: what already arrived is written, then finalize.
                    self._write_pending(0)
                    self._close("signal")
                    return 0
            finally:
                if not self.recorder.closed:
                    self._close("error")


# --------------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="cast.mcap", metavar="FILE", help="MCAP file to write (default: cast.mcap)")
    parser.add_argument("--scenario", default=None, metavar="FILE.toml",
                        help="scenario TOML stored as metadata (a Configure query can also supply it)")
    parser.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd")
    parser.add_argument("--chunk-size", type=int, default=1 << 20, metavar="BYTES")
    parser.add_argument("--queue-bytes", type=byte_size, default=None, metavar="BYTES",
                        help="payload bytes waiting to be written at most (e.g. 4MiB); above, publishers are "
                             f"held back (default ${QUEUE_ENV} or {QUEUE_BYTES >> 20} MiB)")
    parser.add_argument("--flush-interval", type=float, default=1.0, metavar="S",
                        help="close a chunk after this many wall seconds, bounding what a crash loses (default 1)")
    parser.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    add_zenoh_arguments(parser)


QUEUE_ENV = "CASTSIM_RECORDER_QUEUE_BYTES"  # the --queue-bytes default (a launcher's children take it)


def _queue_bytes(args: argparse.Namespace) -> int:
    """--queue-bytes, else $CASTSIM_RECORDER_QUEUE_BYTES, else QUEUE_BYTES; ValueError naming the variable."""
    value = args.queue_bytes if args.queue_bytes is not None else env_byte_size(QUEUE_ENV)
    return QUEUE_BYTES if value is None else max(1, value)


def stop_handler(service: RecorderService) -> Callable[[int, Any], None]:
    """The recorder's SIGINT/SIGTERM/SIGHUP handler: the first signal arms the watchdog
    (finalized within `FINALIZE_GRACE`, or its threads' tracebacks in the log and exit 1),
    then stops ``service``; later ones, even one landing inside it, do nothing
    (`first_signal`)."""
    def on_signal(_signum: int, _frame: Any) -> None:
        exit_if_stuck(FINALIZE_GRACE)   # first: a stop that blocks is still bounded
        service.stop()
    return first_signal(on_signal)


def handler(args: argparse.Namespace) -> int:
    logging.basicConfig(level=getattr(logging, args.log_level, logging.INFO),
                        format="%(asctime)s recorder %(levelname)s %(message)s", stream=sys.stderr)
    toml_text = name = None
    if args.scenario:
        path = Path(args.scenario)
        try:
            toml_text = path.read_text(encoding="utf-8")
        except OSError as exc:
            print(f"castsim record: --scenario {path}: {exc}", file=sys.stderr)
            return 2
        name = scenario_name(toml_text, path.stem)
    try:
        run = run_from_args(args)
        settings = settings_from_args(args)
        queue_bytes = _queue_bytes(args)
    except ValueError as exc:
        print(f"castsim record: {exc}", file=sys.stderr)
        return 2
    service = RecorderService(
        run, args.out, settings, scenario_toml=toml_text, scenario_name=name or "",
        compression=args.compression, chunk_size=args.chunk_size,
        flush_interval=args.flush_interval if args.flush_interval > 0 else None,
        queue_bytes=queue_bytes,
    )
    on_signal = stop_handler(service)
    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):  # SIGHUP: a closed terminal finalizes too
        previous[sig] = signal.signal(sig, on_signal)
    try:
        return service.run()
    except RecorderError as exc:
        print(f"castsim record: error: {exc}", file=sys.stderr)
        return 1
    except zenoh.ZError as exc:
        print(f"castsim record: zenoh: {exc}", file=sys.stderr)
        return 1
    except Exception as exc:  # noqa: BLE001 - run() has finalized what it could; say why in one line
        log.debug("recorder failed", exc_info=True)
        print(f"castsim record: error: {type(exc).__name__}: {exc} ({args.out}: see castsim inspect)",
              file=sys.stderr)
        return 1
    finally:
        for sig, h in previous.items():
            signal.signal(sig, h)
        faulthandler.cancel_dump_traceback_later()


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``record`` on an argparse subparsers object (sets ``func=handler``)."""
    p = subparsers.add_parser("record", help="record a run's messages to MCAP",
                              description=__doc__.split("\n\n")[0] if __doc__ else None)
    add_arguments(p)
    p.set_defaults(func=lambda args: exit_now(handler(args)))  # the file is finalized: no slow teardown
    return p
