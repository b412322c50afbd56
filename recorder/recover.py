"""Recover a recording that was never finalized (``castsim recover IN.mcap -o OUT.mcap``).

A recorder killed with SIGKILL leaves an MCAP file without summary or footer, usually
ending inside a record. `recover` scans the file's top-level records from the start
and keeps every one that is complete and intact: the Header, Metadata and Attachment
records, and the Schema, Channel and Message records of every complete chunk whose CRC
matches (also un-chunked ones and, in a finalized file, the schemas and channels the
summary repeats). The scan stops at the first incomplete record (or at the Footer);
a chunk that is damaged (bad CRC, bad compression) is skipped and counted.

It then writes a new, finalized MCAP (chunked, indexed, summary and footer) holding
those records in their original order, each message's payload, log time, publish
time and sequence unchanged. Messages on a channel whose Channel record was lost with
a damaged chunk cannot be attributed and are dropped (counted as ``orphaned``).
The input is only read; the output is written to ``OUT.part`` and renamed.
"""
from __future__ import annotations

import io
import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from .bounds import MAX_CHANNELS, MAX_FILE_BYTES, MAX_RECORDS, LimitError, RawRecord, limit, parse_chunk, read_chunk
from .errors import RecordingError
from .conventions import software_version

__all__ = ["recover", "salvage", "RecoverResult", "Salvage", "NothingRecoveredError"]

MAGIC = bytes((137, 77, 67, 65, 80, 48, 13, 10))
_HEAD = 9  # opcode (u8) + record length (u64)
_COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


class NothingRecoveredError(RecordingError):
    """The input holds no complete message: nothing to recover (no output written)."""


@dataclass(frozen=True)
class Salvage:
    """The intact records of an MCAP file, in file order.

    ``items``: Metadata, Attachment and Message records as they occur; ``schemas`` /
    ``channels``: by id (first definition kept); ``header``: the Header (None if lost);
    ``chunks`` / ``bad_chunks``: complete chunks kept / skipped as damaged;
    ``bad_records``: other records that would not parse; ``damaged_bytes``: size of what
    was skipped; ``trailing_bytes``: bytes after the last complete record (the closing
    magic of a finalized file not counted); ``finalized``: Footer and closing magic found.
    """

    header: Header | None
    items: tuple[Any, ...]
    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    chunks: int
    bad_chunks: int
    bad_records: int
    damaged_bytes: int
    trailing_bytes: int
    finalized: bool

    @property
    def message_count(self) -> int:
        return sum(isinstance(r, (Message, RawRecord)) for r in self.items)


def _parse_one(record: bytes) -> Any:
    """One top-level record (opcode, length, body) -> its mcap record object (or None)."""
    reader = StreamReader(io.BytesIO(record), skip_magic=True, emit_chunks=True)
    return next(iter(reader.records), None)


def salvage(path: str | os.PathLike[str]) -> Salvage:
    """Scan ``path`` and collect its complete, intact records (see the module doc).
    Raises RecordingError when the file cannot be read or is not MCAP."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise limit("MAX_FILE_BYTES", MAX_FILE_BYTES, f"path: {path} has {size} bytes")
        data = path.read_bytes()
    except OSError as exc:
        raise RecordingError(f"path: cannot read {path}: {exc}") from exc
    if data[: len(MAGIC)] != MAGIC:
        raise RecordingError(f"path: {path} is not an MCAP file (bad magic)")
    header: Header | None = None
    items: list[Any] = []
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    chunks = bad_chunks = bad_records = damaged = 0
    finalized = False
    pos, n = len(MAGIC), len(data)

    def take(rec: Any) -> None:
        if isinstance(rec, (Message, RawRecord)):
            items.append(rec)
        elif isinstance(rec, Schema):
            schemas.setdefault(rec.id, rec)
        elif isinstance(rec, Channel):
            channels.setdefault(rec.id, rec)
        if len(channels) > MAX_CHANNELS or len(schemas) > MAX_CHANNELS:
            raise limit("MAX_CHANNELS", MAX_CHANNELS, f"{path}: more than {MAX_CHANNELS} channels or schemas")

    records = 0

    while pos + _HEAD <= n:
        opcode = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        end = pos + _HEAD + length
        if end > n:
            break  # the record the writer was in the middle of
        raw = data[pos:end]
        pos = end
        if opcode == Opcode.FOOTER:
            finalized = data[pos:pos + len(MAGIC)] == MAGIC
            break
        if opcode not in (Opcode.HEADER, Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE,
                          Opcode.CHUNK, Opcode.METADATA, Opcode.ATTACHMENT):
            continue  # indexes, statistics, data end ...: the writer makes new ones
        try:
            rec = parse_chunk(raw) if opcode == Opcode.CHUNK else _parse_one(raw)
            inner = read_chunk(rec) if isinstance(rec, Chunk) else None
        except LimitError as exc:
            raise LimitError(f"{path}: {exc} (byte {pos - len(raw)})") from None
        except Exception:  # noqa: BLE001 - bad CRC, bad compression (ZstdError ...), garbage
            if opcode == Opcode.CHUNK:
                bad_chunks += 1
            else:
                bad_records += 1
            damaged += len(raw)
            continue
        records += 1 + (len(inner) if inner is not None else 0)
        if records > MAX_RECORDS:
            raise limit("MAX_RECORDS", MAX_RECORDS, f"{path}: more than {MAX_RECORDS} records (byte {pos - len(raw)})")
        if inner is not None:
            chunks += 1
            for r in inner:
                take(r)
        elif isinstance(rec, Header):
            header = header or rec
        elif isinstance(rec, (Metadata, Attachment)):
            items.append(rec)
        else:
            take(rec)
    trailing = 0 if finalized else n - pos
    return Salvage(header, tuple(items), schemas, channels, chunks, bad_chunks, bad_records,
                   damaged, trailing, finalized)


@dataclass(frozen=True)
class RecoverResult:
    """What `recover` wrote: messages, channels, schemas, metadata and attachment records
    copied; complete chunks read and damaged ones skipped; messages dropped because their
    channel was lost (``orphaned``); bytes of the input dropped (``dropped_bytes`` =
    incomplete tail + damaged records); whether the input was finalized already."""

    path: Path
    messages: int
    channels: int
    schemas: int
    metadata: int
    attachments: int
    chunks: int
    bad_chunks: int
    orphaned: int
    dropped_bytes: int
    input_finalized: bool

    def describe(self) -> str:
        s = (f"recovered {self.messages} messages on {self.channels} channels "
             f"({self.schemas} schemas, {self.metadata} metadata records) from {self.chunks} "
             f"complete chunks; dropped {self.dropped_bytes} bytes")
        if self.bad_chunks:
            s += f"; skipped {self.bad_chunks} damaged chunks"
        if self.orphaned:
            s += f"; dropped {self.orphaned} messages whose channel was lost"
        if self.input_finalized:
            s += " (the input was already finalized)"
        return s + f"; wrote {self.path}"


def recover(
    src: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    compression: str = "zstd",
    chunk_size: int = 1 << 20,
) -> RecoverResult:
    """Write a finalized copy of the intact part of ``src`` to ``out``.

    Raises RecordingError (unreadable / not MCAP / ``out`` is ``src``) or
    NothingRecoveredError (no complete message; ``out`` is not written).
    """
    if compression not in _COMPRESSIONS:
        raise RecordingError(f"compression: {compression!r} is not one of {sorted(_COMPRESSIONS)}")
    if chunk_size <= 0:
        raise RecordingError(f"chunk_size: {chunk_size} must be > 0 bytes")
    src, out = Path(src), Path(out)
    if out.exists() and src.exists() and os.path.samefile(src, out):
        raise RecordingError(f"out: {out} is the input file; write the recovered copy elsewhere")
    sv = salvage(src)
    known = [m for m in sv.items if isinstance(m, (Message, RawRecord)) and m.channel_id in sv.channels]
    orphaned = sv.message_count - len(known)
    if not known:
        why = f"{sv.chunks} complete chunks, {sv.bad_chunks} damaged, {sv.trailing_bytes} trailing bytes"
        raise NothingRecoveredError(f"path: no complete message in {src} ({why}); nothing written")

    tmp = out.with_name(out.name + ".part")
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    n_meta = n_att = n_msg = 0
    try:
        with open(tmp, "wb") as f:
            w = Writer(f, chunk_size=chunk_size, compression=_COMPRESSIONS[compression])
            head = sv.header or Header(profile="", library="")
            lib = f"{head.library}; recovered by castsim {software_version()}".lstrip("; ")
            w.start(profile=head.profile, library=lib)

            def channel_id(old: int) -> int:
                cid = channel_ids.get(old)
                if cid is None:
                    ch = sv.channels[old]
                    sid = 0
                    if ch.schema_id in sv.schemas:
                        sid = schema_ids.get(ch.schema_id, 0)
                        if not sid:
                            s = sv.schemas[ch.schema_id]
                            sid = w.register_schema(name=s.name, encoding=s.encoding, data=s.data)
                            schema_ids[ch.schema_id] = sid
                    cid = w.register_channel(topic=ch.topic, message_encoding=ch.message_encoding,
                                             schema_id=sid, metadata=dict(ch.metadata))
                    channel_ids[old] = cid
                return cid

            for rec in sv.items:
                if isinstance(rec, (Message, RawRecord)):
                    if rec.channel_id not in sv.channels:
                        continue
                    w.add_message(channel_id=channel_id(rec.channel_id), log_time=rec.log_time,
                                  data=rec.data, publish_time=rec.publish_time, sequence=rec.sequence)
                    n_msg += 1
                elif isinstance(rec, Metadata):
                    w.add_metadata(rec.name, dict(rec.metadata))
                    n_meta += 1
                elif isinstance(rec, Attachment):
                    w.add_attachment(create_time=rec.create_time, log_time=rec.log_time,
                                     name=rec.name, media_type=rec.media_type, data=rec.data)
                    n_att += 1
            for old in sv.channels:  # channels that survived without a message
                channel_id(old)
            w.finish()
        os.replace(tmp, out)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise RecordingError(f"out: cannot write {out}: {exc}") from exc
    return RecoverResult(
        path=out, messages=n_msg, channels=len(channel_ids), schemas=len(schema_ids),
        metadata=n_meta, attachments=n_att, chunks=sv.chunks, bad_chunks=sv.bad_chunks,
        orphaned=orphaned, dropped_bytes=sv.trailing_bytes + sv.damaged_bytes,
        input_finalized=sv.finalized,
    )
