"""What a process and its children are, read from Linux /proc (root, or the process's own
user): its descendants, its listening TCP sockets (any address, IPv4 and IPv6) and unix
sockets (their paths); and a wait for a condition while a process runs."""
from __future__ import annotations

import os
import time
from pathlib import Path

__all__ = ["descendants", "tcp_listeners", "unix_listeners", "wait_while_running"]

_TCP_LISTEN = "0A"              # st of a listening socket in /proc/net/tcp{,6}
_UNIX_ACCEPTCON = 0x10000       # __SO_ACCEPTCON in the Flags of /proc/net/unix


def _socket_inodes(pid: int) -> set[str]:
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    return inodes


def tcp_listeners(pid: int) -> set[tuple[str, int]]:
    """(``/proc/net/tcp`` or ``tcp6``, port) of every TCP socket ``pid`` listens on."""
    inodes, out = _socket_inodes(pid), set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not Path(table).exists():
            continue
        for line in Path(table).read_text().splitlines()[1:]:
            f = line.split()
            if f[3] == _TCP_LISTEN and f[9] in inodes:
                out.add((table, int(f[1].rsplit(":", 1)[1], 16)))
    return out


def unix_listeners(pid: int) -> set[str]:
    """Paths of the unix sockets ``pid`` listens on (``@name`` for an abstract one)."""
    inodes, out = _socket_inodes(pid), set()
    for line in Path("/proc/net/unix").read_text().splitlines()[1:]:
        f = line.split()
        if len(f) >= 8 and int(f[3], 16) & _UNIX_ACCEPTCON and f[6] in inodes:
            out.add(f[7])
    return out


def descendants(pid: int) -> set[int]:
    """Every process below ``pid`` (children, their children, …), not ``pid`` itself."""
    kids: dict[int, list[int]] = {}
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                ppid = int((p / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            kids.setdefault(ppid, []).append(int(p.name))
    out, todo = set(), [pid]
    while todo:
        for k in kids.get(todo.pop(), []):
            if k not in out:
                out.add(k)
                todo.append(k)
    return out


def wait_while_running(cond, timeout: float, what: str, proc, poll: float = 0.05):
    """``cond()``'s first true value within ``timeout`` s; AssertionError when ``proc``
    (a Popen) ends first or the time runs out."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = cond()
        if value:
            return value
        assert proc.poll() is None, f"the run ended before {what}: {proc.communicate()[1][-3000:]}"
        time.sleep(poll)
    raise AssertionError(f"timed out waiting for {what}")
