"""castsim recover: a finalized copy of what a killed recorder left behind."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader, breakup_chunk

from castsim.protocol import codec, schemas
from castsim.views.cli import main
from castsim.recorder.reader import Recording
from castsim.recorder.recover import NothingRecoveredError, recover, salvage
from castsim.recorder.synthetic import fake_cast
from castsim.recorder.writer import McapRecorder

# Writes the fake cast's messages on their keys in order; after FLUSHED messages an explicit
# flush (chunk closed), then 7 more that stay in the open chunk; then SIGKILL.
_KILLED = textwrap.dedent("""
    import os, signal, sys
    from castsim.protocol import codec
    from castsim.recorder.synthetic import fake_cast
    from castsim.recorder.writer import McapRecorder
    path, flushed = sys.argv[1], int(sys.argv[2])
    msgs = [(f"castsim/k/{s}", codec.encode(m)) for s, m in fake_cast(windows=40, shape_every=10)]
    rec = McapRecorder(path, run="k", flush_interval=None, chunk_size=4096)
    rec.add_scenario('name = "killed"\\n', "killed")
    for key, data in msgs[:flushed]:
        rec.write(key, data)
    rec.flush()
    for key, data in msgs[flushed:flushed + 7]:
        rec.write(key, data)
    os.kill(os.getpid(), signal.SIGKILL)
""")


def originals():
    """(key, payload) in the order the killed writer wrote them (same generator, same args)."""
    return [(f"castsim/k/{s}", codec.encode(m)) for s, m in fake_cast(windows=40, shape_every=10)]


def run_killed(path, flushed):
    proc = subprocess.run([sys.executable, "-c", _KILLED, str(path), str(flushed)], timeout=60,
                          capture_output=True, cwd=os.getcwd())
    assert proc.returncode == -9, proc.stderr.decode()


def file_order(path):
    """(topic, payload, log time, publish time, sequence) in file order, via mcap's reader;
    also the summary (None when the file is not finalized)."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        msgs = [(c.topic, m.data, m.log_time, m.publish_time, m.sequence)
                for _, c, m in reader.iter_messages(log_time_order=False)]
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    return msgs, summary, meta


def test_sigkilled_recording_is_recovered_to_a_finalized_prefix(tmp_path, capsys):
    killed, out = tmp_path / "killed.mcap", tmp_path / "recovered.mcap"
    run_killed(killed, 150)
    with open(killed, "rb") as f:  # the killed file really is unfinalized: no footer to read
        with pytest.raises(McapError):
            make_reader(f).get_summary()
    assert main(["recover", str(killed), "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "recovered 150 messages" in printed

    msgs, summary, meta = file_order(out)
    assert summary is not None and summary.statistics.message_count == 150
    want = originals()[:150]
    assert [(t, d) for t, d, *_ in msgs] == want  # byte for byte, in order, right channels
    # times and sequence numbers are kept: sequence counts per key from 0
    seq: dict[str, int] = {}
    for topic, _, log_time, publish_time, sequence in msgs:
        assert sequence == seq.get(topic, 0) and publish_time > 0
        seq[topic] = sequence + 1
    assert [m[2] for m in msgs] == [round(codec.decode(d).t * 1e9) for _, d in want]
    # schemas, metadata and the dropped-byte count agree with the reader's own recovery
    with open(out, "rb") as f:
        summ = make_reader(f).get_summary()
    for s in summ.schemas.values():
        assert s.encoding == "jsonschema" and json.loads(s.data) == schemas.json_schema(s.name)
    assert meta["castsim"]["run"] == "k" and meta["scenario"]["name"] == "killed"
    seen = Recording.open(killed).recovery
    assert seen.messages == 150
    assert f"dropped {seen.dropped_bytes} bytes" in printed
    rec = Recording.open(out)
    assert rec.finalized and rec.recovery is None and rec.message_count == 150


def complete_chunk_messages(path, cut):
    """Payloads of the chunks lying wholly before byte ``cut`` of a finalized file, from its
    summary's chunk indexes (independent of the linear scan under test)."""
    out = []
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            if ci.chunk_start_offset + ci.chunk_length > cut:
                break
            f.seek(ci.chunk_start_offset)
            chunk = next(StreamReader(f, skip_magic=True, emit_chunks=True).records)
            out += [r.data for r in breakup_chunk(chunk) if isinstance(r, McapMessage)]
    return out, summary


def write_full(path):
    sent = []
    with McapRecorder(path, run="k", chunk_size=4096, compression="none") as rec:
        for key, data in originals():
            rec.write(key, data)
            sent.append((key, data))
    return sent


@pytest.mark.parametrize("fraction", [0.3, 0.7, 1.0])
def test_truncated_file_gives_its_complete_chunks(tmp_path, fraction):
    full, cut, out = tmp_path / "full.mcap", tmp_path / "cut.mcap", tmp_path / "out.mcap"
    sent = write_full(full)
    data = full.read_bytes()
    n = int(len(data) * fraction)
    cut.write_bytes(data[:n])
    expected, _ = complete_chunk_messages(full, n)
    res = recover(cut, out)
    assert res.messages == len(expected) > 0 and res.input_finalized == (fraction == 1.0)
    msgs, summary, _ = file_order(out)
    assert summary is not None
    assert [(t, d) for t, d, *_ in msgs] == sent[: len(expected)]
    if fraction < 1.0:
        assert res.dropped_bytes == Recording.open(cut).recovery.dropped_bytes > 0
    else:
        assert res.dropped_bytes == 0 and len(expected) == len(sent)


# chunk 2 holds the Channel records of keys first written in it (their later messages are
# orphaned); chunk 4 declares nothing new
@pytest.mark.parametrize("victim_index", [2, 4])
def test_damaged_chunk_is_skipped(tmp_path, victim_index):
    full, bad, out = tmp_path / "full.mcap", tmp_path / "bad.mcap", tmp_path / "out.mcap"
    sent = write_full(full)
    data = bytearray(full.read_bytes())
    _, summary = complete_chunk_messages(full, len(data))
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) > 6
    victim = chunks[victim_index]
    data[victim.chunk_start_offset + victim.chunk_length - 30] ^= 0xFF  # CRC no longer matches
    cut_at = chunks[-1].chunk_start_offset + 10  # and the file unfinalized
    bad.write_bytes(bytes(data[:cut_at]))
    n_before = len(complete_chunk_messages(full, victim.chunk_start_offset)[0])
    n_upto = len(complete_chunk_messages(full, victim.chunk_start_offset + victim.chunk_length)[0])
    n_kept = len(complete_chunk_messages(full, chunks[-1].chunk_start_offset)[0])
    first_seen = {}
    for i, (key, _) in enumerate(sent):
        first_seen.setdefault(key, i)
    lost_keys = {k for k, i in first_seen.items() if n_before <= i < n_upto}
    assert bool(lost_keys) == (victim_index == 2)
    after = sent[n_upto:n_kept]
    res = recover(bad, out)
    assert res.bad_chunks == 1 and res.dropped_bytes == victim.chunk_length + 10
    assert res.orphaned == sum(k in lost_keys for k, _ in after)
    msgs, summary, _ = file_order(out)
    assert summary is not None
    expect = sent[:n_before] + [(k, d) for k, d in after if k not in lost_keys]
    assert [(t, d) for t, d, *_ in msgs] == expect


def test_nothing_to_recover_and_usage_errors(tmp_path, capsys):
    full = tmp_path / "full.mcap"
    write_full(full)
    sv = salvage(full)
    assert sv.finalized and sv.message_count == len(originals())
    # a file cut before its first chunk ends holds no message: exit 1, nothing written
    _, summary = complete_chunk_messages(full, 0)
    first = min(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    head = tmp_path / "head.mcap"
    head.write_bytes(full.read_bytes()[: first.chunk_start_offset + 50])
    out = tmp_path / "out.mcap"
    assert main(["recover", str(head), "-o", str(out)]) == 1
    assert "no complete message" in capsys.readouterr().err and not out.exists()
    with pytest.raises(NothingRecoveredError):
        recover(head, out)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"definitely not an mcap file")
    assert main(["recover", str(junk), "-o", str(out)]) == 1
    assert "not an MCAP" in capsys.readouterr().err
    assert main(["recover", str(tmp_path / "none.mcap"), "-o", str(out)]) == 2  # a missing input: usage error
    assert main(["recover", str(full), "-o", str(full)]) == 2  # would overwrite the input
    for argv in (["recover"], ["recover", str(full)], ["recover", str(full), "-o", str(out), "--compression", "xz"]):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
    assert not out.exists()
