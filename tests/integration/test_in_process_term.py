"""`castsim run --in-process` stopped by SIGTERM (as a sweep stops its running casts)
finalizes what it recorded: the signal is acted on between two windows, never inside a
write to the file. Several signals, at several moments of the cast, each a real process."""
from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest

from castsim.recorder.reader import Recording
from proc_helpers import reaped, wait_for_bytes

pytestmark = pytest.mark.timeout(240)


@pytest.mark.parametrize("after_bytes", [30_000, 300_000])
def test_sigterm_to_an_in_process_run_finalizes_its_recording(tmp_path, after_bytes):
    out = tmp_path / "t.mcap"
    env = {k: v for k, v in os.environ.items() if not k.startswith("CASTSIM_")}
    p = subprocess.Popen([sys.executable, "-m", "castsim", "run", "rigid", "--in-process", "--duration", "60",
                          "--quiet", "-o", str(out)], cwd=tmp_path, env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    with reaped(p):
        wait_for_bytes(p, out, after_bytes, 120)
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=60)
    assert p.returncode != 0, err  # stopped, not completed
    rec = Recording.open(out)
    assert rec.finalized, (rec.recovery, err[-2000:])
    assert rec.ending != "completed" and len(rec.tip()["t"]) > 10
