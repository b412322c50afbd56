"""Test helpers on processes (importable from every test: tests/ is on sys.path, it holds conftest.py).

- `exited(pid)`: the process has ended — no such pid, or a zombie waiting for its reaper
  (``/proc/PID/stat`` state ``Z``; the kernel asked when /proc cannot be read).
- `wait_exited(pid, timeout)`: `exited` within ``timeout`` s.
- `wait_for_bytes(p, path, more_than, timeout)`: a started command's output file past a
  size (its work under way: a fixed sleep would be a speed), the command still running.
- `reaped(p)`: a context in which a started command runs; killed and waited for at its end
  if it is still running then (a failed assertion leaves no process behind).
"""
from __future__ import annotations

import contextlib
import os
import subprocess
import time
from pathlib import Path

__all__ = ["exited", "wait_exited", "wait_for_bytes", "reaped"]


def exited(pid: int) -> bool:
    """True once ``pid`` has ended (a zombie counts as ended)."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True
    except (OSError, IndexError):  # unreadable or cut short: ask the kernel
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        except PermissionError:
            return False
        return False


def wait_exited(pid: int, timeout: float, poll: float = 0.05) -> bool:
    """`exited(pid)` within ``timeout`` s (checked at least once)."""
    deadline = time.monotonic() + timeout
    while not exited(pid):
        if time.monotonic() >= deadline:
            return False
        time.sleep(poll)
    return True


def wait_for_bytes(p: subprocess.Popen, path: Path, more_than: int, timeout: float, poll: float = 0.02) -> None:
    """Wait until ``path`` holds more than ``more_than`` bytes; AssertionError when ``p`` ends
    first (with the end of its stderr, when piped) or after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not (path.exists() and path.stat().st_size > more_than):
        if p.poll() is not None:
            err = p.communicate()[1] if p.stderr is not None else ""
            raise AssertionError(f"{p.args[:4]} ended early ({p.returncode}): {str(err)[-2000:]}")
        assert time.monotonic() < deadline, f"{path} did not pass {more_than} bytes in {timeout:g} s"
        time.sleep(poll)


@contextlib.contextmanager
def reaped(p: subprocess.Popen):
    """Run the block; then SIGKILL ``p`` and wait for it if it is still running."""
    try:
        yield p
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
