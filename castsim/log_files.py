"""Files a run writes into a log directory (``castsim run --logs DIR``: the children's
``.log`` and ``.pid`` files, the effective scenario) without following another user's
links: `check_dir` refuses a directory another user could plant files in, `open_new`
creates a file with ``O_CREAT | O_EXCL | O_NOFOLLOW`` (a symlink or a file planted
there is refused, never opened), `open_append` reopens only a regular file of this user
with one link. Each refusal is an `UnsafeFile` (a `SetupError`, exit 2) naming the path.
"""
from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import BinaryIO

from castsim.errors import SetupError

__all__ = ["UnsafeFile", "check_dir", "check_new", "open_new", "open_append", "write_new"]

MODE = 0o600


class UnsafeFile(SetupError):
    """A log directory or file another user controls: refused."""


def check_dir(path: str | os.PathLike, flag: str = "--logs") -> Path:
    """``path`` if it is a directory only this user can add files to: owned by this user
    (or by root with the sticky bit, like /tmp) and not writable by group or others unless
    sticky. `UnsafeFile` otherwise (also for a path that is not a directory)."""
    p = Path(path)
    try:
        link = os.lstat(p)
        if stat.S_ISLNK(link.st_mode) and link.st_uid != os.getuid():
            raise UnsafeFile(f"{flag} {p}: a symbolic link of another user (uid {link.st_uid}); refused")
        st = os.stat(p)
    except OSError as exc:
        raise UnsafeFile(f"{flag} {p}: {exc.strerror or exc}") from None
    if not stat.S_ISDIR(st.st_mode):
        raise UnsafeFile(f"{flag} {p}: not a directory")
    sticky = bool(st.st_mode & stat.S_ISVTX)
    uid = os.getuid()
    if st.st_uid != uid and not (st.st_uid == 0 and sticky):
        raise UnsafeFile(f"{flag} {p}: owned by another user (uid {st.st_uid}); use a directory of your own")
    if st.st_mode & 0o022 and not sticky:
        raise UnsafeFile(f"{flag} {p}: writable by other users (mode {stat.S_IMODE(st.st_mode):04o}) without "
                         f"the sticky bit: they could plant links to files it would overwrite")
    return p


def check_new(path: str | os.PathLike) -> None:
    """`UnsafeFile` unless `open_new` can create ``path`` (nothing there, or an old regular
    file of this user, which stays until `open_new`)."""
    _refuse_existing(Path(path), remove=False)


def _refuse_existing(p: Path, remove: bool = True) -> None:
    """Remove a previous file of this user at ``p`` (a run's old log); `UnsafeFile` for
    anything else there (a symlink, another user's file, a hard link, a directory)."""
    try:
        st = os.lstat(p)
    except FileNotFoundError:
        return
    except OSError as exc:
        raise UnsafeFile(f"{p}: {exc.strerror or exc}") from None
    if stat.S_ISLNK(st.st_mode):
        raise UnsafeFile(f"{p}: is a symbolic link (to {os.readlink(p)!r}); refused, nothing written")
    if not stat.S_ISREG(st.st_mode) or st.st_uid != os.getuid() or st.st_nlink != 1:
        raise UnsafeFile(f"{p}: exists and is not a file of this user with one link; refused, nothing written")
    if remove:
        os.unlink(p)


def open_new(path: str | os.PathLike) -> BinaryIO:
    """A new file at ``path`` (mode 0600) for writing; an old regular file of this user is
    replaced, anything else refused (`UnsafeFile`)."""
    p = Path(path)
    _refuse_existing(p)
    try:
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, MODE)
    except FileExistsError:  # planted between the check and the open
        raise UnsafeFile(f"{p}: appeared while it was being created; refused, nothing written") from None
    except OSError as exc:
        raise UnsafeFile(f"{p}: cannot create: {exc.strerror or exc}") from None
    return os.fdopen(fd, "wb")


def open_append(path: str | os.PathLike) -> BinaryIO:
    """``path`` opened for appending if it is a regular file of this user with one link
    (created if missing); `UnsafeFile` otherwise."""
    p = Path(path)
    try:
        fd = os.open(p, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC,
                     MODE)
    except OSError as exc:
        raise UnsafeFile(f"{p}: cannot open: {exc.strerror or exc} (a symbolic link is refused)") from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode) or st.st_uid != os.getuid() or st.st_nlink != 1:
        os.close(fd)
        raise UnsafeFile(f"{p}: not a file of this user with one link; refused, nothing written")
    return os.fdopen(fd, "ab")


def write_new(path: str | os.PathLike, text: str) -> None:
    """`open_new` and write ``text`` (UTF-8)."""
    with open_new(path) as f:
        f.write(text.encode("utf-8"))
