"""One child process: start it, say how it ended, stop it (SIGTERM, then SIGKILL after a
grace period). Used by the launcher, the conformance suite, the pytest plugin and the sweep.

Children die with their parent. On Linux every child is started with
``prctl(PR_SET_PDEATHSIG, sig)`` (in ``preexec_fn``): when the process that started it
dies — SIGKILL included — the kernel sends the child ``sig``: SIGTERM by default, so a
castsim service exits cleanly (the recorder finalizes what it has); a child with nothing
to keep may be given SIGKILL (``death_signal``): a process inside a long native call acts
on SIGTERM only when the call returns. The kernel sends it when the *thread* that
forked the child exits, not the process, so every child is forked by one spawner thread
that lives as long as the process (`spawn`), whatever thread asks. Only the direct child
gets the signal: a command that wraps the real service (``sh -c ...``) should ``exec`` it.
On other platforms (macOS, Windows) there is no such signal: the children are stopped on
every exit the parent sees (normal end, failure, Ctrl-C, SIGTERM), but a parent killed with
SIGKILL leaves them running.
"""
from __future__ import annotations

import ctypes
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import IO, Any, Callable, Iterable, Mapping, Sequence

from castsim.services.stop_grace import TERM_GRACE

__all__ = ["ChildProcess", "describe_returncode", "stop_all", "spawn", "TERM_GRACE", "PDEATHSIG"]

LOG_TAIL = 25       # lines of a log shown by `ChildProcess.tail`
PR_SET_PDEATHSIG = 1
PDEATHSIG = sys.platform.startswith("linux")  # children die with their parent here


def describe_returncode(rc: int | None) -> str:
    """``"still running"``, ``"exited with code N"`` or ``"killed by SIGx"`` for a Popen returncode."""
    if rc is None:
        return "still running"
    if rc < 0:
        try:
            return f"killed by {signal.Signals(-rc).name}"
        except ValueError:
            return f"killed by signal {-rc}"
    return f"exited with code {rc}"


# ------------------------------------------------------------ die with the parent
def _libc_prctl() -> Callable[..., int] | None:
    if not PDEATHSIG:
        return None
    try:
        # the process's own symbols (libc is loaded): find_library would run ldconfig
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl
    except (OSError, AttributeError):
        return None


_PRCTL = _libc_prctl()  # loaded here: the forked child must not load libraries


def _die_with_parent(parent_pid: int, sig: int = signal.SIGTERM) -> Callable[[], None]:
    sig = int(sig)

    def preexec() -> None:  # runs in the child between fork and exec: keep it minimal
        _PRCTL(PR_SET_PDEATHSIG, sig, 0, 0, 0)
        if os.getppid() != parent_pid:  # the parent died before prctl took effect
            os.kill(os.getpid(), sig)
    return preexec


class _Spawner:
    """A daemon thread that forks every child, so that PDEATHSIG is tied to a thread that
    lives as long as the process (not to a caller's short-lived thread)."""

    def __init__(self) -> None:
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    def _loop(self) -> None:
        while True:
            fn, box, done = self._jobs.get()
            try:
                box.append((True, fn()))
            except BaseException as exc:  # handed back to the caller
                box.append((False, exc))
            done.set()

    def run(self, fn: Callable[[], Any]) -> Any:
        with self._lock:
            if self._thread is None:
                self._thread = threading.Thread(target=self._loop, name="castsim-spawner", daemon=True)
                self._thread.start()
        if threading.current_thread() is self._thread:
            return fn()
        box: list = []
        done = threading.Event()
        self._jobs.put((fn, box, done))
        done.wait()
        ok, value = box[0]
        if not ok:
            raise value
        return value


_SPAWNER = _Spawner()


def spawn(argv: Sequence[str], *, death_signal: int = signal.SIGTERM, **popen: Any) -> subprocess.Popen:
    """``subprocess.Popen(argv, **popen)``, on Linux with PDEATHSIG = ``death_signal`` and
    forked by the spawner thread (see the module doc). OSError when the command cannot start."""
    if _PRCTL is not None and "preexec_fn" not in popen:
        popen["preexec_fn"] = _die_with_parent(os.getpid(), death_signal)
    return _SPAWNER.run(lambda: subprocess.Popen(list(argv), **popen))


# ------------------------------------------------------------------ the process
class ChildProcess:
    """A child process: ``name``, ``argv``, its output in ``log_path`` (stdout and stderr,
    unless ``start`` is told otherwise), its pid in ``pid_path`` (both optional; created
    with `castsim.log_files`, which refuses a symlink or another user's file there).

    ``own_group``: start it in a new session (its own process group); then `stop` signals
    the whole group (a wrapper script and what it started) and reaps what is left of it.
    ``death_signal``: what the kernel sends it when this process dies (see the module doc).
    """

    def __init__(self, name: str, argv: Sequence[str], log_path: Path | None = None, *,
                 pid_path: Path | None = None, own_group: bool = False,
                 death_signal: int = signal.SIGTERM) -> None:
        self.name = name
        self.death_signal = death_signal
        self.argv = list(argv)
        self.log_path = Path(log_path) if log_path is not None else None
        self.pid_path = Path(pid_path) if pid_path is not None else None
        self.own_group = own_group
        self.proc: subprocess.Popen | None = None
        self.log: IO[bytes] | None = None

    def start(self, env: Mapping[str, str] | None = None, *, stdout: Any = None, stderr: Any = None,
              append: bool = False) -> "ChildProcess":
        """Start (or start again) the process. ``stdout``/``stderr``: a Popen target
        (e.g. ``subprocess.PIPE``, ``subprocess.STDOUT``) instead of the log file.
        ``append``: add to the log instead of truncating it. OSError when it cannot start."""
        from castsim.log_files import open_append, open_new, write_new

        self._close_log()
        if self.log_path is not None:  # never through a link another user planted (UnsafeFile)
            self.log = open_append(self.log_path) if append else open_new(self.log_path)
        sink = self.log if self.log is not None else subprocess.DEVNULL
        try:
            self.proc = spawn(self.argv, stdin=subprocess.DEVNULL,
                              stdout=sink if stdout is None else stdout,
                              stderr=sink if stderr is None else stderr,
                              env=None if env is None else dict(env), close_fds=True,
                              start_new_session=self.own_group, death_signal=self.death_signal)
        except OSError:
            self._close_log()
            raise
        if self.pid_path is not None:
            write_new(self.pid_path, f"{self.proc.pid}\n")
        return self

    # -- state
    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid

    @property
    def returncode(self) -> int | None:
        return None if self.proc is None else self.proc.poll()

    def poll(self) -> int | None:
        return self.returncode

    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def describe_exit(self) -> str:
        """``"still running"``, ``"exited with code N"`` or ``"killed by SIGx"``."""
        return describe_returncode(self.returncode)

    def wait(self, timeout: float | None = None) -> int | None:
        """The exit code, or None if still running after ``timeout`` s."""
        if self.proc is None:
            return None
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def tail(self, n: int = LOG_TAIL) -> str:
        """The last ``n`` lines of the log ("" without one)."""
        if self.log is not None:
            self.log.flush()
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-n:]) \
                if self.log_path is not None else ""
        except OSError:
            return ""

    def write_log(self, text: str) -> None:
        """Add a line of the parent's own to the log (e.g. why it was restarted)."""
        if self.log is not None:
            self.log.write(text.encode())
            self.log.flush()

    # -- stopping
    def send_signal(self, sig: int, group: bool | None = None) -> None:
        """Signal the process (its group when ``group``, default: ``own_group``)."""
        if self.proc is None:
            return
        try:
            if self.own_group if group is None else group:
                os.killpg(self.proc.pid, sig)
            elif self.proc.poll() is None:
                self.proc.send_signal(sig)
        except (ProcessLookupError, PermissionError):
            pass

    def stop(self, grace: float = TERM_GRACE) -> int | None:
        """SIGTERM, SIGKILL after ``grace`` s; the exit code. Closes the log."""
        stop_all([self], grace)
        return self.returncode

    def _close_log(self) -> None:
        if self.log is not None:
            self.log.close()
            self.log = None

    def close(self) -> None:
        """Release the pipes and the log (the process must have ended)."""
        if self.proc is not None:
            for s in (self.proc.stdout, self.proc.stderr):
                if s is not None:
                    try:
                        s.close()
                    except OSError:
                        pass
        self._close_log()


def stop_all(children: Iterable[ChildProcess], grace: float = TERM_GRACE) -> None:
    """Stop every child still running: SIGTERM (and SIGCONT) to all at once, then SIGKILL those alive
    after ``grace`` s (one deadline for all); a child with its own group has what is left
    of the group killed too. Reaps them and closes their logs."""
    children = list(children)
    alive = [c for c in children if c.running()]
    for c in alive:
        c.send_signal(signal.SIGTERM)
        c.send_signal(signal.SIGCONT)  # a stopped (SIGSTOP) child handles its SIGTERM too
    deadline = time.monotonic() + grace
    for c in alive:
        if c.wait(max(0.0, deadline - time.monotonic())) is None:
            c.send_signal(signal.SIGKILL)
            c.proc.wait()
    for c in children:
        if c.own_group and c.proc is not None:
            c.send_signal(signal.SIGKILL, group=True)  # helpers it may have left behind
        c.close()
