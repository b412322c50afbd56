"""The embedded run's secret: Zenoh user/password authentication on every loopback link.

A default ``castsim run`` (no ``--connect``) is a private peer network on unix sockets:
the launcher's hub and every child listen on a socket in the directory below (0700), so
no other user can even connect (`castsim.services.launcher`). So that no other process
(of the same user, too) can join it, the launcher creates a per-run secret
(`RunSecret.create`): a file ``castsim-secret-*/secret`` in a private temporary directory
(mode 0700), the file mode 0600, holding one line::

    castsim:<64 hex digits>

That is a zenoh ``usrpwd`` dictionary line (``user:password``), so the one file is both
what a session presents (``transport/auth/usrpwd/user``/``password``) and what its
listener accepts (``transport/auth/usrpwd/dictionary_file``). The children find it
through the environment variable ``CASTSIM_ZENOH_SECRET_FILE`` (never on a command
line); `castsim.protocol.session.settings_from_args` applies it. Zenoh 1.10 enforces it
on every link: a session without the password cannot open a link to the hub or to any
child's own listener (gossip links included), so it gets no replies and its
publications reach nobody (``tests/integration/test_security.py``).

To attach a tool of your own to an embedded run (a monitor, a test), create such a file
yourself (owner-only permissions), export ``CASTSIM_ZENOH_SECRET_FILE`` before
``castsim run`` and join with ``ZenohSettings(..., **RunSecret.load(path).settings())``;
the launcher then uses that file instead of making one (and does not delete it).
"""
from __future__ import annotations

import os
import secrets
import shutil
import stat
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

__all__ = ["SECRET_ENV", "USER", "RunSecret", "embedded_secret"]

SECRET_ENV = "CASTSIM_ZENOH_SECRET_FILE"
USER = "castsim"
_MAX_BYTES = 4096


@dataclass(frozen=True)
class RunSecret:
    """One run's credentials. ``path``: the 0600 file (``user:password``);
    ``private_dir``: the 0700 directory `create` made for it (None for a loaded file)."""

    path: Path
    user: str
    password: str = field(repr=False)
    private_dir: Path | None = None

    @classmethod
    def create(cls, user: str = USER) -> "RunSecret":
        """A fresh random secret in a new private directory (0700) and file (0600)."""
        private = Path(tempfile.mkdtemp(prefix="castsim-secret-"))  # mkdtemp: mode 0700
        os.chmod(private, 0o700)
        path = private / "secret"
        password = secrets.token_hex(32)
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w", encoding="ascii") as f:
            f.write(f"{user}:{password}\n")
        return cls(path=path, user=user, password=password, private_dir=private)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "RunSecret":
        """Read a secret file; ValueError (naming the variable and the file) unless it is
        a regular file of this user, readable by nobody else, holding one
        ``user:password`` line."""
        p = Path(path)
        where = f"{SECRET_ENV} {str(p)!r}"
        try:
            st = os.stat(p)
        except OSError as exc:
            raise ValueError(f"{where}: cannot read: {exc.strerror or exc}") from None
        if not stat.S_ISREG(st.st_mode):
            raise ValueError(f"{where}: not a regular file")
        if hasattr(os, "getuid") and st.st_uid != os.getuid():
            raise ValueError(f"{where}: owned by another user")
        if st.st_mode & 0o077:
            raise ValueError(f"{where}: readable by others (mode {stat.S_IMODE(st.st_mode):04o}); "
                             f"it must be private to its owner (chmod 600)")
        if st.st_size > _MAX_BYTES:
            raise ValueError(f"{where}: larger than {_MAX_BYTES} bytes")
        try:
            lines = [ln for ln in p.read_text(encoding="utf-8").splitlines() if ln.strip()]
        except (OSError, UnicodeDecodeError) as exc:
            raise ValueError(f"{where}: cannot read: {exc}") from None
        user, sep, password = (lines[0] if len(lines) == 1 else "").partition(":")
        if len(lines) != 1 or not sep or not user or not password or any(c.isspace() for c in lines[0]):
            raise ValueError(f"{where}: expected one line user:password (no spaces)")
        return cls(path=p, user=user, password=password)

    def settings(self) -> dict[str, str]:
        """The `ZenohSettings` fields that present and require this secret."""
        return {"user": self.user, "password": self.password, "auth_dictionary": str(self.path)}

    def env(self) -> dict[str, str]:
        """The environment that hands the secret to a child (the file's name only)."""
        return {SECRET_ENV: str(self.path)}

    def cleanup(self) -> None:
        """Remove the file and its private directory if `create` made them."""
        if self.private_dir is not None:
            shutil.rmtree(self.private_dir, ignore_errors=True)


def embedded_secret(environ: Mapping[str, str] | None = None) -> RunSecret:
    """The secret of an embedded run: the file named by ``CASTSIM_ZENOH_SECRET_FILE`` if
    that is set (validated, kept), else a fresh one (removed by ``cleanup()``)."""
    env = os.environ if environ is None else environ
    given = env.get(SECRET_ENV)
    return RunSecret.load(given) if given else RunSecret.create()
