"""The recorder's watchdog: after a stop signal a recorder that cannot finish gets
`FINALIZE_GRACE` s, then exits 1 with every thread's traceback in its log
(`stop_grace.exit_if_stuck`, armed by its signal handler).

What cannot finish here is real: the output is a FIFO nobody reads, so the recorder's open of
its file blocks in the kernel (as on a hung mount) and the SIGTERM's stop can never complete.
"""
from __future__ import annotations

import os
import signal
import sys
import time

import pytest

from castsim.services.stop_grace import FINALIZE_GRACE

pytestmark = pytest.mark.skipif(not hasattr(os, "mkfifo") or not os.path.isdir("/proc/self"),
                                reason="needs a FIFO and /proc (Linux)")


def _catches(pid: int, sig: int) -> bool:
    """Whether process ``pid`` has a handler installed for ``sig`` (/proc/PID/status SigCgt)."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as fh:
            mask = next(int(ln.split()[1], 16) for ln in fh if ln.startswith("SigCgt:"))
    except (OSError, StopIteration):
        return False
    return bool(mask & (1 << (sig - 1)))


def test_a_recorder_that_cannot_finish_exits_1_with_its_threads_tracebacks(spawn, zenoh_hub, run_name, tmp_path):
    out = tmp_path / "hung.mcap"
    os.mkfifo(out)
    rec = spawn([sys.executable, "-m", "castsim", "record", "--out", str(out), "--run", run_name,
                 *zenoh_hub.args()], name="recorder")
    deadline = time.monotonic() + 60
    while not _catches(rec.pid, signal.SIGTERM) and rec.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert _catches(rec.pid, signal.SIGTERM), rec.log()   # its stop handler is in place
    sent = time.monotonic()
    rec.signal(signal.SIGTERM)
    code = rec.wait(FINALIZE_GRACE + 60)
    elapsed = time.monotonic() - sent
    log = rec.log()
    assert code == 1, (code, log)
    assert elapsed >= FINALIZE_GRACE, (elapsed, log)   # not before its grace
    assert "most recent call first" in log and "writer.py" in log, log   # where it hung, from faulthandler
