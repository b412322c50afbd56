"""A run's private temporary directories (``castsim-run-*`` logs, ``castsim-secret-*``, ``castsim-net-*``) that
outlive a killed launcher are removed by the next run.

`mark` records in such a directory who owns it: the file `OWNER` holds the launcher's
pid and its start time (``/proc/<pid>/stat`` field 22, so a recycled pid is no owner).
The launcher removes its directories itself on every exit it sees; only SIGKILL (or a
crash of the interpreter) leaves them, marked. `unmark` drops the mark of a directory
kept on purpose (the logs of a failed run, named to the user). `remove_stale` removes
the marked directories whose owner is gone, and only those that are safe to remove: a
real directory (a symlink is never followed), owned by this user, private (mode 0700),
with a regular `OWNER` file of this user in it; `shutil.rmtree` does not follow symlinks
inside either.
"""
from __future__ import annotations

import os
import shutil
import stat
import tempfile
from pathlib import Path

__all__ = ["OWNER", "PREFIXES", "mark", "unmark", "remove_stale"]

OWNER = ".castsim-owner"
PREFIXES = ("castsim-run-", "castsim-secret-", "castsim-net-")
_MAX_OWNER_BYTES = 64


def _start_time(pid: int) -> str:
    """The process's start time in clock ticks since boot ("" where /proc has none)."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            return f.read().rsplit(b")", 1)[1].split()[19].decode()
    except (OSError, IndexError):
        return ""


def _alive(pid: int, start: str) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True   # someone's process: not ours to judge
    return not start or _start_time(pid) in ("", start)


def mark(directory: str | os.PathLike) -> None:
    """Record this process as the owner of ``directory`` (its `OWNER` file, mode 0600)."""
    pid = os.getpid()
    fd = os.open(Path(directory) / OWNER, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
    with os.fdopen(fd, "w", encoding="ascii") as f:
        f.write(f"{pid} {_start_time(pid)}\n")


def unmark(directory: str | os.PathLike) -> None:
    """Drop the mark: ``directory`` is kept on purpose and never removed by `remove_stale`."""
    try:
        os.unlink(Path(directory) / OWNER)
    except OSError:
        pass


def _owner(directory: Path) -> tuple[int, str] | None:
    """(pid, start time) from ``directory``'s `OWNER` file, if it is a sound one of ours."""
    try:
        fd = os.open(directory / OWNER, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except OSError:
        return None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_uid != os.getuid() or st.st_size > _MAX_OWNER_BYTES:
            return None
        words = os.read(fd, _MAX_OWNER_BYTES).decode("ascii", "replace").split()
    finally:
        os.close(fd)
    if not words or not words[0].isdigit() or int(words[0]) <= 0:
        return None
    return int(words[0]), (words[1] if len(words) > 1 else "")


def remove_stale(parent: str | os.PathLike | None = None) -> list[Path]:
    """Remove the stale marked directories under ``parent`` (default: the temporary
    directory); return those removed. Never raises for what it finds there."""
    base = Path(parent if parent is not None else tempfile.gettempdir())
    removed: list[Path] = []
    try:
        entries = list(os.scandir(base))
    except OSError:
        return removed
    uid = os.getuid()
    for entry in entries:
        if not entry.name.startswith(PREFIXES):
            continue
        try:
            st = entry.stat(follow_symlinks=False)
        except OSError:
            continue
        if not stat.S_ISDIR(st.st_mode) or st.st_uid != uid or stat.S_IMODE(st.st_mode) & 0o077:
            continue   # a symlink, another user's, or not a private directory: not ours to remove
        path = Path(entry.path)
        owner = _owner(path)
        if owner is None or _alive(*owner):
            continue
        shutil.rmtree(path, ignore_errors=True)
        if not os.path.lexists(path):
            removed.append(path)
    return removed
