"""A run's temporary directories (issue 20, item 7).

- A launcher killed with SIGKILL cannot remove its ``castsim-run-*`` (logs) and
  ``castsim-secret-*`` (the run's secret) directories; the next run removes them (their
  recorded owner is dead) and nothing else: not a symlink named like one (nor what it
  points to), not a directory of another user, not the kept logs of a failed run.
- SIGINT/SIGTERM end a run with exit 130 and name the log directory they keep.

Each run gets its own TMPDIR (so other runs on the machine are not involved).
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from castsim import stale_dirs
from proc_helpers import exited

PY = [sys.executable, "-m", "castsim"]
REPO = Path(__file__).resolve().parents[2]
START = 120.0   # s: generous for four processes to start on a loaded 2-core machine


def _env(tmpdir: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CASTSIM_")}
    env["TMPDIR"] = str(tmpdir)
    return env


def _start(tmpdir: Path, out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(PY + ["run", "rigid", "--duration", "60", "-o", str(out), *extra],
                            cwd=REPO, env=_env(tmpdir), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)


def _running(tmpdir: Path, p: subprocess.Popen) -> tuple[Path, Path, list[int]]:
    """Wait until the launcher's four children run: (log dir, secret dir, child pids)."""
    deadline = time.monotonic() + START
    while time.monotonic() < deadline:
        assert p.poll() is None, p.communicate()
        runs, secrets = sorted(tmpdir.glob("castsim-run-*")), sorted(tmpdir.glob("castsim-secret-*"))
        if len(runs) == 1 and len(secrets) == 1:
            try:
                pids = [int((runs[0] / f"{n}.pid").read_text()) for n in ("recorder", "rod", "line", "orchestrator")]
            except (OSError, ValueError):   # not all started yet
                pids = []
            if pids:
                return runs[0], secrets[0], pids
        time.sleep(0.1)
    raise AssertionError("the run did not start its children")


def _alive(pid: int) -> bool:
    return not exited(pid)


def _kill_group(p: subprocess.Popen) -> None:
    try:
        os.killpg(p.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    p.communicate(timeout=30)


@pytest.fixture
def tmpdir_(tmp_path):
    d = tmp_path / "tmp"
    d.mkdir(mode=0o700)
    yield d
    shutil.rmtree(d, ignore_errors=True)


def test_a_sigkilled_runs_directories_are_removed_by_the_next_run(tmpdir_, tmp_path):
    a = _start(tmpdir_, tmp_path / "a.mcap", "--quiet")
    try:
        run_dir, secret_dir, pids = _running(tmpdir_, a)
        os.kill(a.pid, signal.SIGKILL)   # only the launcher: its children die with it (PDEATHSIG)
        a.wait(30)
        deadline = time.monotonic() + 60
        while any(_alive(pid) for pid in pids) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(_alive(pid) for pid in pids), "the children outlived the launcher"
    finally:
        _kill_group(a)
    assert run_dir.is_dir() and (secret_dir / "secret").is_file()   # what SIGKILL leaves behind
    # what the next run must not remove: a symlink named like a run directory (to a marked
    # directory of ours), another user's directory, the kept (unmarked) logs of a failed run
    victim = tmp_path / "victim"
    victim.mkdir(mode=0o700)
    shutil.copy(run_dir / stale_dirs.OWNER, victim / stale_dirs.OWNER)   # the dead owner's mark
    (tmpdir_ / "castsim-run-link").symlink_to(victim)
    kept = tmpdir_ / "castsim-run-kept"
    kept.mkdir(mode=0o700)
    (kept / "recorder.log").write_text("a failed run's log\n")
    others = []
    if os.geteuid() == 0:
        other = tmpdir_ / "castsim-secret-other"
        other.mkdir(mode=0o700)
        shutil.copy(run_dir / stale_dirs.OWNER, other / stale_dirs.OWNER)
        os.chown(other / stale_dirs.OWNER, 65534, 65534)
        os.chown(other, 65534, 65534)
        others.append(other)
    b = subprocess.run(PY + ["run", "rigid", "--duration", "0.02", "-o", str(tmp_path / "b.mcap"), "--quiet"],
                       cwd=REPO, env=_env(tmpdir_), capture_output=True, text=True, timeout=300)
    assert b.returncode == 0, b.stderr[-3000:]
    assert not run_dir.exists() and not secret_dir.exists(), sorted(os.listdir(tmpdir_))
    assert (tmpdir_ / "castsim-run-link").is_symlink() and (victim / stale_dirs.OWNER).is_file()
    assert (kept / "recorder.log").is_file()
    assert all(o.is_dir() for o in others)
    # and b's own directories went at its end
    assert sorted(p.name for p in tmpdir_.iterdir()) == sorted(
        ["castsim-run-link", "castsim-run-kept"] + [o.name for o in others])


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("as_json", [False, True], ids=["text", "json"])
def test_an_interrupted_run_names_the_log_directory_it_keeps(sig, as_json, tmpdir_, tmp_path):
    p = _start(tmpdir_, tmp_path / "i.mcap", *(["--json"] if as_json else []))
    try:
        run_dir, _secret, _pids = _running(tmpdir_, p)
        os.kill(p.pid, sig)
        out, err = p.communicate(timeout=120)
    finally:
        _kill_group(p)
    assert p.returncode == 130, (p.returncode, err[-3000:])
    if as_json:
        doc = json.loads(out)
        assert doc["ok"] is False and doc["error"] == "interrupted" and doc["logs"] == str(run_dir), doc
    else:
        assert f"castsim run: error: interrupted (child logs kept in {run_dir})" in err, err[-3000:]
    assert (run_dir / "recorder.log").is_file()        # kept, as named
    assert not (run_dir / stale_dirs.OWNER).exists()   # and never removed by the next run
    assert not list(tmpdir_.glob("castsim-secret-*"))  # the secret does go
