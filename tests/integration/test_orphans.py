"""No orphans: `castsim run` SIGKILLed (nothing of its own cleanup runs) in every phase —
right after spawning, during start-up before the orchestrator runs the cast, and mid-run —
takes every child along (Linux PR_SET_PDEATHSIG: SIGKILL for rod and line, SIGTERM for the others; within `GONE_WITHIN`), and the
recorder finalizes what it has on that SIGTERM. Real processes on loopback."""
from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path

import pytest

from castsim.recorder.reader import Recording
from castsim.services.process import PDEATHSIG
from castsim.services.stop_grace import FINALIZE_GRACE
from proc_helpers import exited

pytestmark = [pytest.mark.timeout(180),
              pytest.mark.skipif(not PDEATHSIG, reason="children die with their parent on Linux only")]

NAMES = ("recorder", "rod", "line", "orchestrator")


def _pids(logs: Path, p, timeout: float = 60.0) -> dict[str, int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            return {n: int((logs / f"{n}.pid").read_text()) for n in NAMES}
        except (OSError, ValueError):
            assert p.poll() is None, f"castsim run ended early: {p.communicate()[1][-2000:]}"
            time.sleep(0.01)
    raise AssertionError("the children were not started")


def _wait(cond, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, what
        time.sleep(0.05)


#: s the children get after the launcher's death: the recorder may take FINALIZE_GRACE to
#: finalize on its SIGTERM (then it exits, or its watchdog ends it with its tracebacks logged)
GONE_WITHIN = FINALIZE_GRACE + 5.0


def _logs_of(logs: Path | None, names) -> str:
    if logs is None:
        return ""
    out = []
    for n in names:
        try:
            out.append(f"--- {n}.log\n" + (logs / f"{n}.log").read_text(errors="replace")[-3000:])
        except OSError:
            pass
    return "\n".join(out)


def _kill_and_check(p, pids: dict[str, int], logs: Path | None = None) -> float:
    for n, pid in pids.items():
        assert not exited(pid), f"the {n} died before the launcher was killed"
    os.kill(p.pid, signal.SIGKILL)  # the launcher alone: no handler, no finally runs
    p.wait(10)
    t0 = time.monotonic()
    deadline = t0 + GONE_WITHIN
    while any(not exited(pid) for pid in pids.values()) and time.monotonic() < deadline:
        time.sleep(0.05)
    alive = [n for n, pid in pids.items() if not exited(pid)]
    assert not alive, f"{alive} outlived the SIGKILLed launcher\n{_logs_of(logs, alive)}"
    return time.monotonic() - t0


def test_sigkill_right_after_spawning(castsim, tmp_path):
    """Children still importing: they go (their default SIGTERM action if no handler yet);
    a recording that exists is readable."""
    logs = tmp_path / "logs"
    p = castsim.start("run", "rigid-paper", "--duration", "30", "--logs", str(logs), "--out", "a.mcap")
    pids = _pids(logs, p)
    _kill_and_check(p, pids, logs)
    if (tmp_path / "a.mcap").exists() and (tmp_path / "a.mcap").stat().st_size:
        rec = Recording.open(tmp_path / "a.mcap")
        assert rec.finalized or rec.recovery is not None


def test_sigkill_during_start_up_before_the_orchestrator_runs(castsim, tmp_path):
    """The rod never comes up (a command that only sleeps), so the orchestrator waits for
    its token: the launcher killed in that phase leaves nothing running, and the recorder
    (up, waiting for Configure) finalizes an empty recording."""
    logs = tmp_path / "logs"
    slow_rod = f"{sys.executable} -c 'import time; time.sleep(120)'"
    p = castsim.start("run", "rigid-paper", "--duration", "30", "--logs", str(logs), "--out", "b.mcap",
                      "--rod-command", slow_rod)
    pids = _pids(logs, p)
    _wait(lambda: "recording castsim/" in (logs / "recorder.log").read_text(errors="replace"), 60,
          "the recorder did not come up")
    time.sleep(1.0)  # the orchestrator is up too, waiting for the rod
    assert "window" not in (logs / "orchestrator.log").read_text(errors="replace")
    _kill_and_check(p, pids, logs)
    rec = Recording.open(tmp_path / "b.mcap")
    assert rec.finalized, f"{rec.recovery}\n{_logs_of(logs, ['recorder'])}"


def test_sigkill_mid_run_finalizes_what_was_recorded(castsim, tmp_path):
    logs = tmp_path / "logs"
    out = tmp_path / "c.mcap"
    p = castsim.start("run", "rigid-paper", "--duration", "30", "--logs", str(logs), "--out", str(out))
    pids = _pids(logs, p)
    _wait(lambda: out.exists() and out.stat().st_size > 20_000, 90, "the cast did not get under way")
    _kill_and_check(p, pids, logs)
    rec = Recording.open(out)
    assert rec.finalized, f"{rec.recovery}\n{_logs_of(logs, ['recorder'])}"
    assert len(rec.tip()["t"]) > 10  # what was recorded before the kill is in the file


def _with_run(prefix: str) -> dict[int, str]:
    """pid -> command line of every live process whose command line names a run ``prefix-*``."""
    found = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if f"{prefix}-" in cmd and not exited(int(d.name)):
            found[int(d.name)] = cmd
    return found


def test_sigkilled_sweep_takes_its_casts_and_their_services_along(castsim, tmp_path):
    prefix = f"orph{os.getpid()}"
    p = castsim.start("sweep", "rigid", "--set", "line.length=8,10", "--duration", "30", "--parallel", "2",
                      "--run-prefix", prefix, "-o", "sw", "--json", "--zenoh")
    # two casts: each a `castsim run` and its recorder, rod, line and orchestrator
    _wait(lambda: sum(" record " in c for c in _with_run(prefix).values()) == 2
          and len(_with_run(prefix)) >= 10, 90, f"the casts did not start: {_with_run(prefix)}")
    time.sleep(1.0)
    procs = _with_run(prefix)
    os.kill(p.pid, signal.SIGKILL)
    p.wait(10)
    _wait(lambda: not _with_run(prefix), 10, f"outlived the SIGKILLed sweep: {_with_run(prefix)}")
    for f in (tmp_path / "sw").glob("*.mcap"):
        assert Recording.open(f).finalized, f
    assert len(procs) >= 10
