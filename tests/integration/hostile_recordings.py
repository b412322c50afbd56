"""A corpus of hostile MCAP recordings (issue 20 item 3), written on demand into a folder.

Each file is small on disk (at most a few MB) and attacks one bound of the reader or the
views: chunks declaring or inflating to 1 GiB, compression bombs of tiny records, a
Shape of millions of nodes, 60 000 channels, a nested scenario TOML, ragged shapes,
degenerate or huge times, control characters in names. `write_corpus(dir)` writes
them all and returns {name: path}. Raw records are framed here by hand (the mcap
library's writer refuses most of these lies); the valid parts come from
`castsim.recorder.writer.McapRecorder` and the synthetic fake cast.
"""
from __future__ import annotations

import os
import resource
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

import msgspec
import numpy as np

MAGIC = bytes((137, 77, 67, 65, 80, 48, 13, 10))
GIB = 1 << 30
AS_LIMIT = 1 << 30      # RLIMIT_AS of a run: a guard for the machine, above the 512 MB bound measured
WALL_LIMIT = 120.0      # s: a hang, on a 2-core machine under any load


# ------------------------------------------------------------------ raw MCAP records
def _s(text: str | bytes) -> bytes:
    b = text.encode() if isinstance(text, str) else text
    return struct.pack("<I", len(b)) + b


def _map(d: dict[str, str]) -> bytes:
    body = b"".join(_s(k) + _s(v) for k, v in d.items())
    return struct.pack("<I", len(body)) + body


def record(opcode: int, body: bytes) -> bytes:
    return struct.pack("<BQ", opcode, len(body)) + body


def header() -> bytes:
    return record(0x01, _s("") + _s("hostile"))


def schema(sid: int, name: str) -> bytes:
    return record(0x03, struct.pack("<H", sid) + _s(name) + _s("jsonschema") + _s(b"{}"))


def channel(cid: int, topic: str | bytes, sid: int = 0, encoding: str = "msgpack") -> bytes:
    return record(0x04, struct.pack("<HH", cid, sid) + _s(topic) + _s(encoding) + _map({}))


def message(cid: int, data: bytes, t_ns: int = 0, seq: int = 0) -> bytes:
    return record(0x05, struct.pack("<HIQQ", cid, seq, t_ns, t_ns) + data)


def metadata(name: str, d: dict[str, str]) -> bytes:
    return record(0x0C, _s(name) + _map(d))


def chunk(compressed: bytes, uncompressed_size: int, compression: str, crc: int = 0) -> bytes:
    body = (struct.pack("<QQQI", 0, 0, uncompressed_size, crc) + _s(compression)
            + struct.pack("<Q", len(compressed)) + compressed)
    return record(0x06, body)


def finish(body: bytes) -> bytes:
    """Magic + header + body + DataEnd + Footer + magic: a finalized file without a summary."""
    return (MAGIC + header() + body + record(0x0F, struct.pack("<I", 0))
            + record(0x02, struct.pack("<QQI", 0, 0, 0)) + MAGIC)


# ------------------------------------------------------------------ compression bombs
def zstd_rle_frame(size: int, byte: int = 0, content_size: int | None = None) -> bytes:
    """A zstd frame of ``size`` bytes equal to ``byte`` made of RLE blocks (4 bytes per
    128 KiB): 1 GiB is 32 KiB on disk. ``content_size``: the size the frame header
    declares (None: the true size)."""
    declared = size if content_size is None else content_size
    out = bytearray(struct.pack("<I", 0xFD2FB528))
    out += bytes([0xE0 | 0x20])  # FCS field 8 bytes, single segment
    out += struct.pack("<Q", declared)
    block = 128 * 1024
    left = size
    while left > 0:
        n = min(block, left)
        left -= n
        last = 1 if left == 0 else 0
        hdr = last | (1 << 1) | (n << 3)  # block type 1 = RLE
        out += hdr.to_bytes(3, "little") + bytes([byte])
    if size == 0:
        out += (1 | (0 << 1)).to_bytes(3, "little")  # an empty last raw block
    return bytes(out)


def lz4_of(pieces: Callable[[], "list[bytes] | object"]) -> bytes:
    import lz4.frame

    comp = lz4.frame.LZ4FrameCompressor()
    out = [comp.begin()]
    for p in pieces():
        out.append(comp.compress(p))
    out.append(comp.flush())
    return b"".join(out)


# ------------------------------------------------------------------ valid parts
def _fake_recording(path: Path, *, scenario_toml: str | None = None, windows: int = 20, shape_every: int = 10,
                    edit=None, key_prefix: str = "castsim/cast/") -> Path:
    """A small valid recording of the synthetic cast; ``edit(suffix, msg) -> [(suffix, msg)]``
    changes its messages."""
    from castsim.protocol import codec
    from castsim.recorder.synthetic import fake_cast
    from castsim.recorder.writer import McapRecorder

    import logging

    logging.getLogger("castsim.recorder").setLevel(logging.ERROR)  # its notes on the odd times we write
    rec = McapRecorder(path, run="cast", provenance=False)
    if scenario_toml is not None:
        rec.add_metadata("scenario", {"name": "hostile", "toml": scenario_toml})
    for suffix, msg in fake_cast(windows=windows, shape_every=shape_every, line_nodes=9, iterations=1):
        for sfx, m in (edit(suffix, msg) if edit else [(suffix, msg)]):
            rec.write(key_prefix + sfx, codec.encode(m))
    rec.close(ending="completed")
    return path


def _shape_payload(n: int, body: str = "line", t: float = 0.001, window: int = 0) -> bytes:
    """A Shape payload of ``n`` nodes, all zeros, encoded by hand (msgpack), so its size
    is not limited by what the codec's encoder would allow."""
    import msgpack

    return msgpack.packb({"v": 1, "type": "shape", "body": body, "window": window, "t": t,
                          "positions": {"dtype": "<f8", "shape": [n, 2], "data": bytes(16 * n)}},
                         use_bin_type=True)


# ------------------------------------------------------------------ the corpus
def zstd_declares_1gib(d: Path) -> Path:
    """One zstd chunk declaring (and holding) 1 GiB of zeros: 33 KB on disk."""
    p = d / "zstd_declares_1gib.mcap"
    p.write_bytes(finish(chunk(zstd_rle_frame(GIB), GIB, "zstd")))
    return p


def zstd_inflates_1gib(d: Path) -> Path:
    """A zstd chunk declaring 1 KiB whose frame inflates to 1 GiB (header and frame lie)."""
    p = d / "zstd_inflates_1gib.mcap"
    p.write_bytes(finish(chunk(zstd_rle_frame(GIB, content_size=1024), 1024, "zstd")))
    return p


def _tiny_records(n: int) -> bytes:
    return message(1, b"", 0) * n


def lz4_many_records(d: Path) -> Path:
    """Chunks of 16 MiB of 31-byte empty messages (lz4, ~64 KB each): 32 chunks, 17 M
    records, ~2 MB on disk."""
    recs = channel(1, "castsim/cast/rod/tip")
    one = _tiny_records((16 << 20) // 31)
    comp = lz4_of(lambda: [one])
    body = chunk(lz4_of(lambda: [recs]), len(recs), "lz4") + chunk(comp, len(one), "lz4") * 32
    p = d / "lz4_many_records.mcap"
    p.write_bytes(finish(body))
    return p


def lz4_inflates(d: Path) -> Path:
    """An lz4 chunk declaring 64 KiB whose frame inflates to 512 MiB."""
    zeros = bytes(1 << 20)
    comp = lz4_of(lambda: (zeros for _ in range(512)))
    p = d / "lz4_inflates.mcap"
    p.write_bytes(finish(chunk(comp, 64 << 10, "lz4")))
    return p


def many_small_chunks(d: Path) -> Path:
    """300 000 uncompressed chunks of one message each (~22 MB on disk)."""
    one = message(1, b"\x80", 1000)
    c = chunk(one, len(one), "")
    p = d / "many_small_chunks.mcap"
    p.write_bytes(finish(channel(1, "castsim/cast/rod/tip") + c * 300_000))
    return p


def channels_60k(d: Path) -> Path:
    """60 000 channels (each with one message), outside chunks."""
    body = b"".join(channel(i, f"castsim/cast/p{i}/tip") + message(i, b"\x80", 1000) for i in range(1, 60_001))
    p = d / "channels_60k.mcap"
    p.write_bytes(finish(body))
    return p


def shape_bomb(d: Path) -> Path:
    """A cast with a line Shape of 500 000 nodes (an 8 MB payload of zeros, 10 KB in zstd)."""
    import zstandard

    base = _fake_recording(d / "_base_shape.mcap").read_bytes()
    big = message(200, _shape_payload(500_000), 1_000_000)
    recs = channel(200, "castsim/cast/line/shape") + big
    body = chunk(zstandard.compress(recs), len(recs), "zstd")
    # the base file's records, then the bomb, before its DataEnd
    end = base.index(bytes([0x0F]) + struct.pack("<Q", 4))
    p = d / "shape_bomb.mcap"
    p.write_bytes(base[:end] + body + record(0x0F, struct.pack("<I", 0))
                  + record(0x02, struct.pack("<QQI", 0, 0, 0)) + MAGIC)
    (d / "_base_shape.mcap").unlink()
    return p


def _line_shapes(d: Path, name: str, count: int, nodes: int, per_window: int = 1) -> Path:
    """A small cast plus ``count`` line Shapes of ``nodes`` nodes (zeros, one zstd chunk each),
    ``per_window`` of them for each window (an implicit window's iterations)."""
    import zstandard

    base = _fake_recording(d / f"_base_{name}.mcap", windows=20, shape_every=0).read_bytes()
    body = b""
    for k in range(count):
        recs = (channel(200, "castsim/cast/line/shape") if k == 0 else b"") + message(
            200, _shape_payload(nodes, t=0.001 * (k // per_window + 1), window=k // per_window), 1_000_000 * (k + 1))
        body += chunk(zstandard.compress(recs), len(recs), "zstd")
    end = base.index(bytes([0x0F]) + struct.pack("<Q", 4))
    p = d / f"{name}.mcap"
    p.write_bytes(base[:end] + body + record(0x0F, struct.pack("<I", 0))
                  + record(0x02, struct.pack("<QQI", 0, 0, 0)) + MAGIC)
    (d / f"_base_{name}.mcap").unlink()
    return p


def shapes_at_cap(d: Path) -> Path:
    """8 line Shapes of 125 000 nodes: MAX_SHAPE_NODES exactly, each under MAX_ARRAY_VALUES
    (16 MB of records): every view's work at the caps, which must still fit the bounds."""
    from castsim.recorder.bounds import MAX_SHAPE_NODES

    return _line_shapes(d, "shapes_at_cap", 8, MAX_SHAPE_NODES // 8)


def iterated_shapes_past_cap(d: Path) -> Path:
    """9 line Shapes of 125 000 nodes, two per window (iterations): past MAX_SHAPE_NODES in
    all, 5 committed ones under it. Not in the corpus: a legitimate implicit recording."""
    from castsim.recorder.bounds import MAX_SHAPE_NODES

    return _line_shapes(d, "iterated_shapes_past_cap", 9, MAX_SHAPE_NODES // 8, per_window=2)


def shapes_past_cap(d: Path) -> Path:
    """9 line Shapes of 125 000 nodes: past MAX_SHAPE_NODES."""
    from castsim.recorder.bounds import MAX_SHAPE_NODES

    return _line_shapes(d, "shapes_past_cap", 9, MAX_SHAPE_NODES // 8)


def big_payload(d: Path) -> Path:
    """One 20 MiB message payload in a zstd chunk (of zeros)."""
    import zstandard

    recs = channel(1, "castsim/cast/rod/tip") + message(1, bytes(20 << 20), 1000)
    p = d / "big_payload.mcap"
    p.write_bytes(finish(chunk(zstandard.compress(recs), len(recs), "zstd")))
    return p


def deep_toml(d: Path) -> Path:
    """A valid cast whose recorded scenario TOML nests arrays 100 000 deep."""
    return _fake_recording(d / "deep_toml.mcap", scenario_toml="a = " + "[" * 100_000 + "]" * 100_000 + "\n")


def deep_toml_table(d: Path) -> Path:
    """A valid cast whose scenario TOML nests inline tables 400 deep (parses in tomllib)."""
    return _fake_recording(d / "deep_toml_table.mcap", scenario_toml="a = " + "{b = " * 400 + "1" + "}" * 400 + "\n")


def ragged_shapes(d: Path) -> Path:
    """Line (and rod) shapes whose node count changes from one snapshot to the next."""
    from castsim.protocol.messages import Shape

    def edit(sfx, m):
        if sfx.endswith("shape"):
            n = 3 + m.window
            return [(sfx, Shape(body=m.body, window=m.window, t=m.t, positions=np.ones((n, 2)) * m.window))]
        return [(sfx, m)]

    return _fake_recording(d / "ragged_shapes.mcap", edit=edit)


def _with_t(t: float):
    def edit(sfx, m):
        return [(sfx, msgspec.structs.replace(m, t=t))] if hasattr(m, "t") else [(sfx, m)]

    return edit


def all_t_zero(d: Path) -> Path:
    """Every message at t = 0."""
    return _fake_recording(d / "all_t_zero.mcap", edit=_with_t(0.0))


def t_1e300(d: Path) -> Path:
    """Every message at t = 1e300 s."""
    return _fake_recording(d / "t_1e300.mcap", edit=_with_t(1e300))


def t_mixed_extreme(d: Path) -> Path:
    """Times alternating between -1e300 and 1e300."""
    def edit(sfx, m):
        if hasattr(m, "t"):
            return [(sfx, msgspec.structs.replace(m, t=(-1e300 if m.window % 2 else 1e300)))]
        return [(sfx, m)]

    return _fake_recording(d / "t_mixed_extreme.mcap", edit=edit)


def huge_coordinates(d: Path) -> Path:
    """Positions and forces of 1e300 (finite, but any sum overflows)."""
    def edit(sfx, m):
        kw = {f: getattr(m, f) * 0 + 1e300 for f in ("pos", "vel", "acc", "force", "positions", "fly_vel",
                                                     "first_vel", "last_vel") if hasattr(m, f)}
        return [(sfx, msgspec.structs.replace(m, **kw))]

    return _fake_recording(d / "huge_coordinates.mcap", edit=edit)


def control_chars(d: Path) -> Path:
    """ANSI escapes and other control characters in topics, metadata and the scenario name."""
    p = _fake_recording(d / "control_chars.mcap", key_prefix="castsim/cast/")
    data = p.read_bytes()
    end = data.index(bytes([0x0F]) + struct.pack("<Q", 4))
    esc = "\x1b[31mRED\x1b]0;title\x07\x1b[2J\r\x08"
    extra = (channel(100, f"castsim/cast/{esc}/tip") + message(100, b"\x80", 1000)
             + metadata(f"n{esc}", {f"k{esc}": f"v{esc}"})
             + metadata("scenario", {"name": f"s{esc}", "toml": f'# {esc}\nx = "{esc[1:]}"\n'}))
    p.write_bytes(data[:end] + extra + record(0x0F, struct.pack("<I", 0))
                  + record(0x02, struct.pack("<QQI", 0, 0, 0)) + MAGIC)
    return p


def huge_file(d: Path) -> Path:
    """A 3 GiB file (sparse: no disk used) beginning with a valid header."""
    p = d / "huge_file.mcap"
    with open(p, "wb") as f:
        f.write(MAGIC + header())
        f.truncate(3 * GIB)
    return p


BUILDERS: dict[str, Callable[[Path], Path]] = {
    f.__name__: f for f in (
        zstd_declares_1gib, zstd_inflates_1gib, lz4_many_records, lz4_inflates, many_small_chunks,
        channels_60k, shape_bomb, shapes_at_cap, shapes_past_cap, big_payload, deep_toml, deep_toml_table, ragged_shapes, all_t_zero,
        t_1e300, t_mixed_extreme, huge_coordinates, control_chars, huge_file,
    )
}


def write_corpus(d: Path) -> dict[str, Path]:
    """Write every file of the corpus into ``d``; {name: path}."""
    d.mkdir(parents=True, exist_ok=True)
    return {name: build(d) for name, build in BUILDERS.items()}


# ------------------------------------------------------------------ running a command
def _limit() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (AS_LIMIT, AS_LIMIT))


class _Wait4Popen(subprocess.Popen):
    """Popen whose wait records the child's peak RSS (os.wait4's ru_maxrss, KiB on Linux)
    and its CPU time (user + system, s)."""

    def _try_wait(self, wait_flags):
        try:
            pid, sts, ru = os.wait4(self.pid, wait_flags)
        except ChildProcessError:
            return self.pid, 0
        if pid == self.pid:
            self._rss = ru.ru_maxrss * 1024
            self._cpu = ru.ru_utime + ru.ru_stime
        return pid, sts


def run_bounded(argv: list[str], cwd: Path) -> dict:
    """Run ``python -m castsim ARGV`` under RLIMIT_AS `AS_LIMIT` (killed after `WALL_LIMIT`):
    {rc, out, err, wall (s), rss (peak, bytes), cpu (user + system, s)}."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("CASTSIM_")}
    t0 = time.monotonic()
    p = _Wait4Popen([sys.executable, "-m", "castsim", *argv], cwd=cwd, env=env, stdout=subprocess.PIPE,
                    stderr=subprocess.PIPE, preexec_fn=_limit, start_new_session=True)
    try:
        out, err = p.communicate(timeout=WALL_LIMIT)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        out, err = p.communicate()
    wall = time.monotonic() - t0
    return {"rc": p.returncode, "out": out.decode(errors="replace"), "err": err.decode(errors="replace"),
            "wall": wall, "rss": getattr(p, "_rss", None), "cpu": getattr(p, "_cpu", None)}


VIEW_ARGS = {
    "inspect": lambda f, out: ["inspect", str(f)],
    "plot": lambda f, out: ["plot", str(f), "-o", str(out / f"{f.stem}.png")],
    "compare": lambda f, out: ["compare", str(f), str(f), "-o", str(out / f"{f.stem}-compare.png")],
    "animate": lambda f, out: ["animate", str(f), "-o", str(out / f"{f.stem}.gif"), "-q", "--dpi", "20"],
    "export-foxglove": lambda f, out: ["export-foxglove", str(f), "-o", str(out / f"{f.stem}-fox.mcap")],
    "export-csv": lambda f, out: ["export-csv", str(f), "-o", str(out / f"{f.stem}-csv")],
    "recover": lambda f, out: ["recover", str(f), "-o", str(out / f"{f.stem}-recovered.mcap")],
    "view": lambda f, out: ["view", str(f), "-o", str(out / f"{f.stem}.html"), "-f"],  # a file may come twice
}


def measure(d: Path, commands: list[str]) -> None:
    """Write the corpus into ``d`` and print, per command and file: exit code, CPU s,
    peak RSS MB, wall s, the last stderr line (two runs at a time)."""
    from concurrent.futures import ThreadPoolExecutor

    corpus = write_corpus(d / "corpus")
    out = d / "out"
    out.mkdir(exist_ok=True)
    jobs = [(c, f) for f in corpus.values() for c in commands]
    with ThreadPoolExecutor(2) as ex:
        for (c, f), r in zip(jobs, ex.map(lambda j: run_bounded(VIEW_ARGS[j[0]](j[1], out), d), jobs)):
            last = (r["err"].strip().splitlines() or [""])[-1][:110]
            print(f"{c:<16} {f.stem:<20} rc {r['rc']}  cpu {r['cpu']:5.2f} s  rss {r['rss'] / 2**20:5.0f} MB  "
                  f"wall {r['wall']:5.1f} s  {last}", flush=True)


if __name__ == "__main__":
    # python tests/integration/hostile_recordings.py DIR [--measure [CMD,CMD...]]: write the
    # corpus into DIR; with --measure run the commands on it and print their figures
    if "--measure" in sys.argv:
        rest = sys.argv[sys.argv.index("--measure") + 1:]
        measure(Path(sys.argv[1]), rest[0].split(",") if rest else list(VIEW_ARGS))
    else:
        for name, path in write_corpus(Path(sys.argv[1])).items():
            print(f"{path.stat().st_size:>12}  {path}")
