"""`castsim.recorder.bounds`: chunks inflate at most to their declared size, records and
payloads are counted against their caps, a deep TOML is refused without recursing, and
control characters are shown, not sent (issue 20 item 3)."""
from __future__ import annotations

import struct
import sys
import tracemalloc
from pathlib import Path

import lz4.frame
import pytest
import zstandard
from mcap.records import Chunk

from castsim.recorder import bounds

sys.path.insert(0, str(Path(__file__).parents[2] / "integration"))
import hostile_recordings  # noqa: E402


def _chunk(data: bytes, size: int, compression: str) -> Chunk:
    return Chunk(compression=compression, data=data, message_end_time=0, message_start_time=0,
                 uncompressed_crc=0, uncompressed_size=size)


@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_a_frame_inflating_past_its_declared_size_stops_there(compression):
    """A 1 KiB chunk whose frame holds 256 MiB is refused having inflated ~1 KiB, not 256 MiB."""
    big = 256 << 20
    zeros = bytes(1 << 20)
    if compression == "zstd":  # streamed: no content size in the frame header, a small window
        comp = zstandard.ZstdCompressor(level=1).compressobj()
        frame = b"".join(comp.compress(zeros) for _ in range(256)) + comp.flush()
    else:
        comp = lz4.frame.LZ4FrameCompressor()
        frame = comp.begin() + b"".join(comp.compress(zeros) for _ in range(256)) + comp.flush()
    tracemalloc.start()
    try:
        with pytest.raises(ValueError, match="inflates to more than the 1024 bytes"):
            bounds.decompress(_chunk(frame, 1024, compression))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 16 << 20, peak


def test_a_zstd_frame_asking_for_a_huge_window_is_damage():
    """A frame declaring 256 MiB in one segment: zstd refuses to decode it at all."""
    with pytest.raises(zstandard.ZstdError):
        bounds.decompress(_chunk(hostile_recordings.zstd_rle_frame(256 << 20), 1024, "zstd"))


def test_a_chunk_declaring_more_than_the_cap_is_refused_before_inflating():
    frame = hostile_recordings.zstd_rle_frame(1 << 30)
    with pytest.raises(bounds.LimitError, match="MAX_CHUNK_BYTES"):
        bounds.read_chunk(_chunk(frame, 1 << 30, "zstd"))


def test_a_frame_shorter_than_declared_is_damage():
    with pytest.raises(ValueError, match="inflates to 3, not"):
        bounds.decompress(_chunk(zstandard.compress(b"abc"), 10, "zstd"))
    with pytest.raises(ValueError, match="unknown chunk compression"):
        bounds.decompress(_chunk(b"", 0, "brotli"))


def test_records_and_payloads_are_counted():
    one = hostile_recordings.message(1, b"x", 5)
    recs = bounds.chunk_records(one * 3)
    assert [r.data for r in recs] == [b"x"] * 3 and recs[0].log_time == 5
    with pytest.raises(bounds.LimitError, match="MAX_CHUNK_RECORDS"):
        bounds.chunk_records(hostile_recordings.message(1, b"", 0) * (bounds.MAX_CHUNK_RECORDS + 1))
    # a record claiming a payload past the cap is refused from its length alone
    head = struct.pack("<BQ", 0x05, 22 + bounds.MAX_PAYLOAD_BYTES + 1) + struct.pack("<HIQQ", 1, 0, 0, 0)
    with pytest.raises(ValueError, match="runs past the chunk"):
        bounds.chunk_records(head)


def test_parse_chunk_matches_the_mcap_library():
    raw = hostile_recordings.chunk(b"abc", 3, "", crc=7)
    c = bounds.parse_chunk(raw)
    assert (c.compression, c.data, c.uncompressed_size, c.uncompressed_crc) == ("", b"abc", 3, 7)
    with pytest.raises(ValueError):
        bounds.parse_chunk(raw[:-1])


def test_load_toml_refuses_deep_nesting_without_recursing():
    assert bounds.load_toml("a = [[1]]\n[b]\nc = {d = 2}\n") == {"a": [[1]], "b": {"c": {"d": 2}}}
    with pytest.raises(ValueError, match="MAX_TOML_DEPTH"):
        bounds.load_toml("a = " + "[" * 100_000 + "]" * 100_000)  # tomllib's RecursionError
    with pytest.raises(ValueError, match="MAX_TOML_DEPTH"):
        bounds.load_toml("a = " + "{b = " * 40 + "1" + "}" * 40)  # parses, but deeper than the cap


def test_printable_escapes_control_characters():
    assert bounds.printable("a\x1b[31mb\x07\r\u202ec\td\ne") == "a\\x1b[31mb\\x07\\x0d\\u202ec\td\ne"
    assert bounds.printable("x\ny", newlines=False) == "x\\ny"


def test_the_recorder_writes_only_what_the_reader_reads(tmp_path):
    """A payload above MAX_PAYLOAD_BYTES is not recorded (counted as rejected), a chunk
    size above MAX_CHUNK_SIZE is refused: castsim never writes a file its reader refuses."""
    from castsim.protocol import codec
    from castsim.recorder.errors import RecorderError
    from castsim.recorder.reader import Recording
    from castsim.recorder.synthetic import one_of_each
    from castsim.recorder.writer import MAX_CHUNK_SIZE, McapRecorder

    with pytest.raises(RecorderError, match="chunk_size"):
        McapRecorder(tmp_path / "x.mcap", chunk_size=MAX_CHUNK_SIZE + 1)
    path = tmp_path / "big.mcap"
    rec = McapRecorder(path, run="r", provenance=False)
    rec.write("castsim/r/rod/blob", bytes(bounds.MAX_PAYLOAD_BYTES + 1))
    rec.write("castsim/r/rod/tip", codec.encode(one_of_each()[8]))
    rec.close()
    assert rec.rejected == 1
    got = Recording.open(path)
    assert got.count("castsim/r/rod/tip") == 1 and "castsim/r/rod/blob" not in got.keys()
