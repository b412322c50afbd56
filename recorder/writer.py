"""MCAP writer for castsim messages.

One channel per Zenoh key (topic = the key), message encoding ``msgpack``, one schema
record per message type (name = the type tag, encoding ``jsonschema``, data =
``castsim.protocol.schemas.json_schema(type)``); payloads are written verbatim. A key whose
first payload cannot be read as a castsim message gets a schema-less channel. A key's
batches (`castsim.protocol.batch`, the one-way wire) go on a second channel of the same
topic with the batch schema, as received (the reader unpacks them).

Times: log time = the message's sim time ``t`` (``t0`` for Configure/Step) in ns,
clamped at 0 (MCAP times are unsigned); a message without one, or whose time cannot be
read, gets the latest sim time seen so far. Publish time = wall-clock ns at receipt.
A time that cannot be a log time (above `MAX_LOG_TIME_NS`, ~292 years; e.g. one odd
sample with ``t = 1e11``) is not trusted: the message is still recorded verbatim, with the
latest sim time seen as its log time, it does not move that time on, and it is counted
in ``odd_times`` (the "recording" metadata record). The recorder never dies on input.

Bounds: at most `MAX_CHANNELS` keys (MCAP channel ids are 16 bit); a message on a key
beyond that, or larger than `castsim.recorder.bounds.MAX_PAYLOAD_BYTES` (16 MiB: what the
reader reads), is not recorded and is counted in ``rejected``; ``chunk_size`` is at most
`MAX_CHUNK_SIZE` (16 MiB), so that every chunk written is one the reader reads.

Write failures: an OSError from the file (disk full, quota, I/O error) raises
`RecorderWriteError` naming the file ("no space left on device"); the recorder then
stops writing (nothing is appended after a partial record), ``close()`` only closes the
file, and the complete chunks before it stay recoverable (`castsim recover`).

Crash safety: records go straight to the OS file (no user-space buffer), and a chunk
that has been open for ``flush_interval`` s of wall time is closed early, so a recorder
killed with SIGKILL loses at most about that much data; `castsim.recorder.reader` recovers the
complete chunks of such an unfinalized file.
"""
from __future__ import annotations

import errno
import json
import logging
import math
import os
import time
from pathlib import Path
from typing import Any, BinaryIO, Mapping

from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from castsim.protocol import batch, codec, dataplane, schemas
from castsim.protocol.messages import MESSAGE_TYPES, PROTOCOL_VERSION

from . import bounds as _bounds
from .conventions import MAX_LOG_TIME_NS, sim_time_ns, software_version
from .errors import RecorderClosedError, RecorderError, RecorderWriteError

log = logging.getLogger(__name__)

MESSAGE_ENCODING = "msgpack"
SCHEMA_ENCODING = "jsonschema"

_COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


# Keys one recording holds at most (a castsim run uses about ten); payloads larger than the
# reader reads are not recorded either (`castsim.recorder.bounds`).
MAX_CHANNELS = _bounds.MAX_CHANNELS
MAX_CHUNK_SIZE = 16 << 20
"""Largest ``chunk_size``: the reader refuses a chunk above `castsim.recorder.bounds.MAX_CHUNK_BYTES`
(32 MiB), and a chunk may exceed ``chunk_size`` by its last message."""


def _finite(t: Any) -> float | None:
    """``t`` (a number that is not a bool) as a float, ``inf`` when it is not finite or beyond
    any float (a time no log time can hold); None when it is not a number."""
    if isinstance(t, bool) or not isinstance(t, (int, float)):
        return None
    try:
        t = float(t)
    except OverflowError:  # an int beyond any float
        return math.inf
    return t if math.isfinite(t) else math.inf


def _log_time(t: float | None) -> int | None:
    """``sim_time_ns(t)`` when it is a usable log time, else None."""
    if t is None or not math.isfinite(t):
        return None
    ns = sim_time_ns(t)
    return ns if ns <= MAX_LOG_TIME_NS else None


class _RawFile:
    """Unbuffered file for the mcap Writer: each record group reaches the OS at once.

    (The mcap Writer wraps a ``RawIOBase`` in a BufferedWriter, so this deliberately
    is not one.)
    """

    def __init__(self, path: Path) -> None:
        self._f = open(path, "wb", buffering=0)

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            n = self._f.write(view)
            view = view[n:]
        return len(data)

    def tell(self) -> int:
        return self._f.tell()

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self._f.close()


class _Stream(_RawFile):
    """A caller's binary stream (``io.BytesIO``: a recording held in memory); left open at
    close, so the caller can read what was written."""

    def __init__(self, stream: BinaryIO) -> None:
        self._f = stream

    def close(self) -> None:
        self._f.flush()


class McapRecorder:
    """Write castsim payloads to an MCAP file (``path``), or to a writable binary stream
    (e.g. ``io.BytesIO``; left open at `close`).

    ``compression``: "zstd" | "lz4" | "none"; ``chunk_size``: bytes of uncompressed
    records per chunk; ``profile``: MCAP header profile; ``flush_interval``: wall seconds
    after which an open chunk is closed (None: only by size). ``run``: run id stored in
    the "castsim" metadata record (written when the file is opened). ``validate``:
    check every payload with ``codec.decode`` (what counts as undecodable); False only
    reads its type tag and time (``codec.peek``, ~10x cheaper) — for writers whose
    payloads come from ``codec.encode`` anyway. ``provenance``: write the "provenance"
    metadata record at close (`castsim.recorder.provenance`: command line, start/end time,
    host, versions, and what `update_provenance` added), with ``close(ending=...)``.
    """

    def __init__(
        self,
        path: str | os.PathLike[str] | BinaryIO,
        *,
        compression: str = "zstd",
        chunk_size: int = 1 << 20,
        profile: str = "",
        run: str = "",
        flush_interval: float | None = 1.0,
        validate: bool = True,
        provenance: bool = True,
    ) -> None:
        if compression not in _COMPRESSIONS:
            raise RecorderError(
                f"compression: {compression!r} is not one of {sorted(_COMPRESSIONS)}"
            )
        if not 0 < chunk_size <= MAX_CHUNK_SIZE:
            raise RecorderError(f"chunk_size: {chunk_size} must be in (0, {MAX_CHUNK_SIZE}] bytes")
        if flush_interval is not None and not flush_interval > 0:
            raise RecorderError(f"flush_interval: {flush_interval} must be > 0 s or None")
        stream = path if hasattr(path, "write") else None
        self.path = Path(getattr(stream, "name", "<memory>") if stream is not None else path)  # type: ignore[arg-type]
        self.compression = compression
        self.flush_interval = flush_interval
        self.validate = validate
        try:
            self._file = _Stream(stream) if stream is not None else _RawFile(self.path)
        except OSError as exc:
            raise RecorderError(f"path: cannot create {self.path}: {exc}") from exc
        self._writer = Writer(
            self._file,  # type: ignore[arg-type]
            chunk_size=chunk_size,
            compression=_COMPRESSIONS[compression],
            enable_data_crcs=True,  # a flipped byte anywhere in the data section is detected
        )
        self.failed: RecorderWriteError | None = None
        """The write failure that stopped this recorder (None while it works)."""
        self._counts: dict[str, int] = {}  # messages per key (the failure message counts them)
        try:
            self._guard(lambda: self._writer.start(profile=profile,
                                                   library=f"castsim {software_version()}; {LIBRARY_IDENTIFIER}"))
        except RecorderWriteError:
            self._file.close()
            raise
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, bool], int] = {}  # (key, batch) -> channel: a batch has its own
        self._chunk_opened: float | None = None  # monotonic time of the open chunk's first message
        self._last_t_ns = 0
        self.undecodable = 0
        """Payloads that castsim.protocol.codec rejects (still written verbatim)."""
        self.odd_times = 0
        """Payloads whose time cannot be a log time (recorded at the latest sim time)."""
        self.rejected = 0
        """Payloads not recorded (a key beyond MAX_CHANNELS, a payload above MAX_PAYLOAD_BYTES)."""
        self.run = run
        self._observers: list = []  # fn(key, msg) for every decoded message written (`observe`)
        self._closed = False
        self.provenance: dict[str, str] | None = None
        if provenance:
            from .provenance import environment

            self.provenance = environment()
        try:
            self.add_metadata(
                "castsim",
                {"version": software_version(), "protocol_version": str(PROTOCOL_VERSION), "run": run},
            )
        except RecorderWriteError:
            self._file.close()
            raise

    # ------------------------------------------------------------------ properties
    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def message_count(self) -> int:
        """Messages written so far (all channels)."""
        return sum(self._counts.values())

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per key."""
        return dict(self._counts)

    @property
    def last_sim_time_ns(self) -> int:
        """Latest sim time seen in a payload (ns); 0 before any."""
        return self._last_t_ns

    # ---------------------------------------------------------------------- writing
    def _schema_id(self, type_tag: str | None) -> int:
        if type_tag is None:
            return 0
        sid = self._schemas.get(type_tag)
        if sid is None:
            schema = batch.json_schema() if type_tag == batch.TYPE else schemas.json_schema(type_tag)
            data = json.dumps(schema, sort_keys=True).encode()
            sid = self._writer.register_schema(name=type_tag, encoding=SCHEMA_ENCODING, data=data)
            self._schemas[type_tag] = sid
        return sid

    def classify(self, payload: bytes) -> tuple[str | None, float | None, bool]:
        """(type tag, sim time s, valid) of a payload.

        valid: ``castsim.protocol.codec.decode`` accepts it (``validate``), or ``codec.peek``
        finds a known type tag (not ``validate``). For an invalid payload the tag and
        time are still read when the bytes are a msgpack map, else None.
        """
        return self._classify(payload)[:3]

    def _classify(self, payload: bytes):
        """`classify` and the decoded message (None unless ``validate`` and valid)."""
        try:
            if not self.validate:
                raise ValueError("peek only")
            msg = dataplane.decode(payload)
        except Exception:  # noqa: BLE001 - any garbage must be recordable, never fatal
            try:
                type_tag, t = codec.peek(payload)
            except Exception:  # noqa: BLE001
                return None, None, False, None
            if type_tag not in MESSAGE_TYPES and type_tag != batch.TYPE:
                type_tag = None
            # a time that is not a number reads as none; an infinite one is odd (write())
            return type_tag, _finite(t), (not self.validate and type_tag is not None), None
        t = getattr(msg, "t", None)
        if t is None:
            t = getattr(msg, "t0", None)
        return msg.TYPE, _finite(t), True, msg

    def observe(self, fn) -> None:
        """From now on call ``fn(key, msg)`` with every message written whose payload decodes
        (`write` with ``validate``) or that `write_message` wrote, in written order — e.g.
        `castsim.services.analysis.metrics_stream.MetricsStream.add`, the run's metrics without
        keeping the messages. ``fn`` must not raise (it runs in the writer's thread)."""
        self._observers.append(fn)

    def write(
        self,
        key: str,
        payload: bytes,
        *,
        log_time_ns: int | None = None,
        publish_time_ns: int | None = None,
        decoded=None,
    ) -> None:
        """Write ``payload`` verbatim on the channel of ``key``.

        ``log_time_ns`` defaults to the payload's sim time (or the latest seen);
        ``publish_time_ns`` to the wall clock now. ``decoded``: the message ``codec.decode``
        made of ``payload``, when the caller decoded it already (it is not decoded again).
        """
        self._check_open()
        payload = bytes(payload)
        if decoded is not None:
            t = getattr(decoded, "t", None)
            type_tag, t, valid, msg = decoded.TYPE, _finite(getattr(decoded, "t0", None) if t is None else t), True, decoded
        else:
            type_tag, t, valid, msg = self._classify(payload)
        written = self._write(key, payload, type_tag, t, valid, log_time_ns, publish_time_ns)
        if written and msg is not None:
            for fn in self._observers:
                fn(key, msg)

    def write_message(self, key: str, msg, *, publish_time_ns: int | None = None) -> None:
        """Encode ``msg`` (a `castsim.protocol.messages` message this process made, e.g. an
        in-process cast's) and write it on the channel of ``key``: `write` without
        decoding the bytes again to learn their type and time."""
        self._check_open()
        t = getattr(msg, "t", None)
        if t is None:
            t = getattr(msg, "t0", None)
        written = self._write(key, codec.encode(msg), msg.TYPE, _finite(t), True, None, publish_time_ns)
        if written:
            for fn in self._observers:
                fn(key, msg)

    def _check_open(self) -> None:
        if self._closed:
            raise RecorderClosedError(f"write: recorder for {self.path} is closed")
        if self.failed is not None:
            raise self.failed

    def _write(self, key: str, payload: bytes, type_tag: str | None, t: float | None, valid: bool,
               log_time_ns: int | None, publish_time_ns: int | None) -> bool:
        """Write one payload; False when its key is not recorded (beyond MAX_CHANNELS)."""
        if not valid:
            self.undecodable += 1
            if self.undecodable <= 10 or self.undecodable % 1000 == 0:  # a flood is not a log flood
                log.warning("undecodable payload on %s (%d bytes, starts %r) recorded verbatim (%d such)",
                            key[:200], len(payload), payload[:16], self.undecodable)
        ns = _log_time(t)
        if t is not None and ns is None:
            self.odd_times += 1
            if self.odd_times <= 10 or self.odd_times % 1000 == 0:
                log.warning("payload on %s has time %r s, not a log time; recorded at t = %.6f s "
                            "(%d such)", key[:200], t, self._last_t_ns * 1e-9, self.odd_times)
        if log_time_ns is None:
            log_time_ns = ns if ns is not None else self._last_t_ns
        log_time_ns = min(max(0, int(log_time_ns)), MAX_LOG_TIME_NS)
        if ns is not None:
            self._last_t_ns = ns
        if publish_time_ns is None:
            publish_time_ns = time.time_ns()
        publish_time_ns = min(max(0, int(publish_time_ns)), MAX_LOG_TIME_NS)
        if len(payload) > _bounds.MAX_PAYLOAD_BYTES:
            self.rejected += 1
            if self.rejected <= 10 or self.rejected % 1000 == 0:
                log.warning("payload on %s not recorded: %d bytes, above MAX_PAYLOAD_BYTES = %d (%d rejected)",
                            key[:200], len(payload), _bounds.MAX_PAYLOAD_BYTES, self.rejected)
            return False
        ckey = (key, type_tag == batch.TYPE)  # batches on a channel of their own, same topic, batch schema
        cid = self._channels.get(ckey)
        if cid is None:
            if len(self._channels) >= MAX_CHANNELS:
                self.rejected += 1
                if self.rejected <= 10 or self.rejected % 1000 == 0:
                    log.warning("key %s not recorded: already %d keys (at most %d); %d rejected",
                                key[:200], len(self._channels), MAX_CHANNELS, self.rejected)
                return False
            cid = self._guard(lambda: self._writer.register_channel(
                topic=key, message_encoding=MESSAGE_ENCODING, schema_id=self._schema_id(type_tag)))
            self._channels[ckey] = cid
            self._counts.setdefault(key, 0)
        seq = self._counts[key]
        self._guard(lambda: self._writer.add_message(
            channel_id=cid, log_time=log_time_ns, data=payload,
            publish_time=publish_time_ns, sequence=seq & 0xFFFFFFFF,
        ))
        self._counts[key] = seq + 1
        if self._chunk_opened is None:
            self._chunk_opened = time.monotonic()
        self.maybe_flush()
        return True

    def _guard(self, op):
        """Run a writer operation; an OSError from the file stops the recorder for good
        (`RecorderWriteError`): nothing is appended after a record cut short."""
        if self.failed is not None:
            raise self.failed
        try:
            return op()
        except OSError as exc:
            why = exc.strerror or str(exc)
            if exc.errno == errno.ENOSPC:
                why = "no space left on device"
            self.failed = RecorderWriteError(
                f"cannot write {self.path}: {why} ({self.message_count} messages written; the complete "
                f"chunks are recoverable: castsim recover {self.path} -o FIXED.mcap)")
            self.failed.errno = exc.errno
            raise self.failed from exc

    def maybe_flush(self) -> bool:
        """Close the open chunk if it is older than ``flush_interval``; True if it did."""
        if (
            self._closed
            or self.flush_interval is None
            or self._chunk_opened is None
            or time.monotonic() - self._chunk_opened < self.flush_interval
        ):
            return False
        self.flush()
        return True

    def flush(self) -> None:
        """Close the open chunk (if any) and hand everything written to the OS."""
        if self._closed or self.failed is not None:
            return
        self._guard(self._writer.flush)
        self._chunk_opened = None

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        """A metadata record ``name`` (values converted with str())."""
        if self._closed:
            raise RecorderClosedError(f"add_metadata: recorder for {self.path} is closed")
        if self.failed is not None:  # the file cannot take it; the failure was raised already
            log.debug("%s: metadata %r not written (%s)", self.path, name, self.failed)
            return
        self._guard(lambda: self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()}))

    def add_scenario(self, toml_text: str, name: str = "") -> None:
        """The "scenario" metadata record: the scenario's TOML text and name."""
        self.add_metadata("scenario", {"name": name, "toml": toml_text})

    def update_provenance(self, fields: Mapping[str, Any]) -> None:
        """Add to (or replace in) the provenance record written at close."""
        if self.provenance is not None:
            self.provenance.update({str(k): str(v) for k, v in fields.items()})

    def write_provenance(self, ending: str) -> None:
        """Write the "provenance" record now (readers take the last one of the name)."""
        if self.provenance is None or self._closed or self.failed is not None:
            return
        from .provenance import utc_now

        self.add_metadata("provenance", {**self.provenance, "end_utc": utc_now() if ending != "running" else "",
                                         "ending": ending})

    def close(self, ending: str = "closed") -> None:
        """Finalize the file (the provenance record with ``ending``, summary, indexes,
        footer). Idempotent."""
        if self._closed:
            return
        try:
            if self.failed is None:
                try:
                    self.write_provenance(ending)
                except RecorderWriteError:
                    raise  # the file cannot be finalized either: say so
                except Exception as exc:  # noqa: BLE001 - never lose the footer for the metadata
                    log.warning("%s: provenance record not written: %s", self.path, exc)
            self._closed = True
            if self.failed is None:
                self._guard(self._writer.finish)
        finally:
            self._closed = True
            self._file.close()

    def __enter__(self) -> "McapRecorder":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
