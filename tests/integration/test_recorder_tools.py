"""Every castsim command reads what castsim writes (issue 10 item 4): inspect, plot,
compare and export-foxglove on real recordings of `castsim run` — complete, failed,
cut short, damaged by flipped bytes, a Foxglove export — answer with one clear line
(which file, what is wrong) and exit 1, never a traceback, an empty figure or
"0 messages" with exit 0."""
from __future__ import annotations

import contextlib
import io
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from castsim.views.cli import main

pytestmark = pytest.mark.timeout(300)

CASTSIM = [sys.executable, "-m", "castsim"]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def castsim(cwd: Path, *args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CASTSIM_")}
    p = subprocess.Popen(CASTSIM + list(args), cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, env=env, start_new_session=True)
    try:
        out, err = p.communicate(timeout=timeout)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    return subprocess.CompletedProcess(p.args, p.returncode, out, err)


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """Real files: a completed run, a failed run (diverged), its Foxglove export."""
    d = tmp_path_factory.mktemp("tools")
    r = castsim(d, "run", "rigid-paper", "--duration", "0.05", "--out", "ok.mcap", "--quiet")
    assert r.returncode == 0, r.stderr
    r = castsim(d, "run", "rigid-paper", "--duration", "0.05", "--coupling", "explicit",
                "--set", "coupling.max_force=0.05", "--out", "failed.mcap", "--quiet")
    assert r.returncode == 1 and "diverged" in r.stderr, r.stderr
    r = castsim(d, "export-foxglove", "ok.mcap", "-o", "fox.mcap")
    assert r.returncode == 0, r.stderr
    return d


def data_end(data: bytes) -> int:
    """Offset of the DataEnd record (opcode 0x0F): where the data section ends."""
    pos = 8
    while data[pos] != 0x0F:
        pos += 9 + int.from_bytes(data[pos + 1:pos + 9], "little")
    return pos


def run_main(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


def test_foxglove_export_is_named_as_such(made):
    fox = made / "fox.mcap"
    r = castsim(made, "inspect", "fox.mcap")
    assert r.returncode == 0 and "kind:      Foxglove export" in r.stdout
    assert "Traceback" not in r.stderr
    for argv in (["plot", "fox.mcap", "-o", "fox.png"], ["compare", "ok.mcap", "fox.mcap", "-o", "c.png"],
                 ["export-foxglove", "fox.mcap", "-o", "fox2.mcap"]):
        r = castsim(made, *argv)
        assert r.returncode == 1, (argv, r.stdout, r.stderr)
        assert "fox.mcap is a Foxglove export" in r.stderr and "Traceback" not in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (made / "fox.png").exists() and not (made / "c.png").exists() and not (made / "fox2.mcap").exists()
    assert fox.exists()


def test_failed_run_is_marked(made):
    r = castsim(made, "inspect", "failed.mcap")
    assert r.returncode == 0 and "run:       did not complete (failed: coupling diverged" in r.stdout
    r = castsim(made, "compare", "ok.mcap", "failed.mcap", "-o", "cmp.png")
    assert r.returncode == 0, r.stderr
    head = next(ln for ln in r.stdout.splitlines() if ln.startswith("| metric"))
    bad = "coupling.max_force=0.05, coupling.scheme=explicit"  # labelled by what differs
    assert f"{bad} (FAILED)" in head and "coupling.max_force=50.0, coupling.scheme=one-way |" in head
    assert "FAILED" in next(ln for ln in r.stdout.splitlines() if ln.startswith("| run "))
    assert f"{bad} (FAILED): the run did not complete (failed: coupling diverged" in r.stdout
    assert "note: failed.mcap records a run that did not complete" in r.stderr
    assert (made / "cmp.png").read_bytes()[:8] == PNG_MAGIC
    r = castsim(made, "compare", "ok.mcap", "failed.mcap", "--json", "--out", "", "--labels", "ok,failed")
    import json

    doc = json.loads(r.stdout)
    runs = {run["label"]: run for run in doc["runs"]}
    assert runs["failed"]["failed"] is True and runs["ok"]["failed"] is False
    assert runs["failed"]["ending"].startswith("failed: coupling diverged")
    r = castsim(made, "plot", "failed.mcap", "-o", "failed.png")
    assert r.returncode == 0 and "did not complete" in r.stderr


def test_cut_short_and_empty_recordings(made, tmp_path):
    data = (made / "ok.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: data_end(data) + 3])  # as a killed recorder leaves it: no summary, no footer
    headonly = tmp_path / "head.mcap"
    headonly.write_bytes(data[:8])
    for f, what in ((cut, "is not finalized"), (headonly, "holds no complete MCAP record")):
        for argv in (["inspect", str(f)], ["plot", str(f), "-o", str(tmp_path / "x.png")],
                     ["compare", str(made / "ok.mcap"), str(f), "-o", str(tmp_path / "c.png")],
                     ["export-foxglove", str(f), str(tmp_path / "x.mcap")]):
            rc, out, err = run_main(argv)
            assert rc == 1, (argv, err)
            assert str(f) in err and what in err, err
        assert not (tmp_path / "x.png").exists() and not (tmp_path / "x.mcap").exists()
    # what recover writes from the cut file is usable again
    fixed = tmp_path / "fixed.mcap"
    assert run_main(["recover", str(cut), "-o", str(fixed)])[0] == 0
    assert run_main(["plot", str(fixed), "-o", str(tmp_path / "fixed.png")])[0] == 0


def test_recording_without_messages_is_not_ok(tmp_path):
    from castsim.recorder.writer import McapRecorder

    empty = tmp_path / "empty.mcap"
    McapRecorder(empty, run="r").close()
    for argv in (["inspect", str(empty)], ["plot", str(empty), "-o", str(tmp_path / "e.png")],
                 ["export-foxglove", str(empty), str(tmp_path / "e2.mcap")]):
        rc, out, err = run_main(argv)
        assert rc == 1 and "holds no messages" in err and str(empty) in err, (argv, err)
    assert not (tmp_path / "e.png").exists()


def test_flipped_bytes_at_many_offsets(made, tmp_path):
    data = (made / "ok.mcap").read_bytes()
    n = len(data)
    offsets = sorted({0, 9, 40, 200, n // 50, n // 20, n // 8, n // 4, n // 3, n // 2, 2 * n // 3,
                      3 * n // 4, n - 300, n - 120, n - 40, n - 20, n - 9, n - 1})
    bad = tmp_path / "bad.mcap"
    seen_tracebacks = []
    for off in offsets:
        b = bytearray(data)
        b[off] ^= 0xFF
        bad.write_bytes(bytes(b))
        for argv in (["inspect", str(bad)], ["plot", str(bad), "-o", str(tmp_path / "b.png")],
                     ["export-foxglove", str(bad), str(tmp_path / "b.mcap")]):
            try:
                rc, out, err = run_main(argv)
            except Exception as exc:  # what the issue forbids: a traceback
                seen_tracebacks.append((off, argv[0], repr(exc)))
                continue
            # every single flipped byte is detected (CRCs of chunks, data section, summary)
            assert rc == 1, (off, argv[0], out[-300:], err)
            assert str(bad) in err and ("damaged" in err or "not finalized" in err
                                        or "not an MCAP file" in err), (off, err)
        assert not (tmp_path / "b.png").exists() and not (tmp_path / "b.mcap").exists()
    assert not seen_tracebacks
    # and as a user sees it: one command, no traceback (a zstd error inside a chunk)
    b = bytearray(data)
    b[n // 3] ^= 0xFF
    bad.write_bytes(bytes(b))
    r = castsim(tmp_path, "plot", str(bad), "-o", "x.png")
    assert r.returncode == 1 and "Traceback" not in r.stderr and "damaged" in r.stderr
