"""The ``authenticated-join`` check: the service joins a network closed as ``castsim run``
closes its embedded one (`castsim.protocol.auth`, `castsim.services.launcher`): a hub
listening on a unix socket in a private 0700 directory, zenoh usrpwd authentication on
every link with the run's secret, the file named by ``CASTSIM_ZENOH_SECRET_FILE`` in the
service's environment (never on its command line). A service that ignores that file
cannot open a link, so its token never appears and it gets no query: the error a real
run gives ("not alive after 30 s") is told here with its cause.

`AuthenticatedNetwork.start` opens the hub and starts one more instance of the service on
it at once (its start-up overlaps the other checks); `check` runs at the end."""
from __future__ import annotations

import shutil
import time
from pathlib import Path
from typing import Sequence

from castsim.protocol import codec, keys
from castsim.protocol.auth import SECRET_ENV, RunSecret
from castsim.protocol.messages import Ack, Checkpoint, ErrorReply
from castsim.services.conformance.driver import service_argv, service_env
from castsim.services.conformance.report import CheckResult
from castsim.services.process import ChildProcess

__all__ = ["AuthenticatedNetwork"]

NAME = "authenticated-join"


class AuthenticatedNetwork:
    """A private authenticated network (hub session + secret) and the instance on it."""

    def __init__(self, run: str, role: str, timeout: float) -> None:
        self.run, self.role, self.timeout = run, role, timeout
        self.secret: RunSecret | None = None
        self.session = None
        self.svc: ChildProcess | None = None
        self.started = 0.0
        self.problem = ""
        self.socket_dir: Path | None = None  # made for the sockets (not the secret's own)

    def start(self, argv: Sequence[str], log: Path, *, env_only: bool = False) -> ChildProcess | None:
        """Open the hub and start the instance (None, with `problem` set, if it cannot)."""
        from castsim.protocol.session import ZenohSettings, open_session

        from castsim.errors import CastsimError
        from castsim.services.launcher import socket_dir  # the launcher's own choice of directory

        self.secret = RunSecret.create()
        try:
            where, made = socket_dir(self.secret, ["hub", self.role])
        except CastsimError as exc:  # TMPDIR too long for a socket path
            self.problem = str(exc)
            return None
        self.socket_dir = where if made else None
        hub = f"unixsock-stream/{where / 'hub.sock'}"
        own = f"unixsock-stream/{where / (self.role + '.sock')}"
        try:
            self.session = open_session(ZenohSettings(mode="peer", listen=(hub,), **self.secret.settings()))
        except Exception as exc:  # noqa: BLE001 — reported as the check's outcome
            self.problem = f"cannot open the authenticated hub: {exc}"
            return None
        cmd = service_argv(argv, run=self.run, endpoint=hub, env_only=env_only)
        if not env_only:
            cmd += ["--listen", own]
        env = service_env(run=self.run, endpoint=hub)
        env.update({"CASTSIM_ZENOH_LISTEN": own, **self.secret.env()})
        try:
            self.svc = ChildProcess(self.role, cmd, log, own_group=True).start(env)
        except OSError as exc:
            self.problem = f"{type(exc).__name__}: {exc}"
            return None
        self.started = time.monotonic()
        return self.svc

    def check(self) -> CheckResult:
        """Its token appears (within ``timeout`` of its start) and a query gets its reply."""
        from castsim.services.orchestrator.zenoh_proxy import LivelinessMonitor

        exp = (f"started with {SECRET_ENV} (zenoh usrpwd, unix sockets, as castsim run's embedded "
               f"network): token and a reply within {self.timeout:g} s")
        if self.svc is None or self.session is None:
            return CheckResult(NAME, "FAIL", exp, self.problem)
        mon = LivelinessMonitor(self.session, self.run)
        try:
            left = max(0.5, self.timeout - (time.monotonic() - self.started))
            if mon.wait_for([self.role], left):
                why = (f"the service {self.svc.describe_exit()}" if self.svc.poll() is not None
                       else f"no token after {self.timeout:g} s")
                return CheckResult(NAME, "FAIL", exp, f"{why}: a participant must join with the user and "
                                   f"password of the file {SECRET_ENV} names (one line user:password; zenoh "
                                   "transport/auth/usrpwd; protocol/README.md, Authentication)")
            # before Configure, a Checkpoint gets ErrorReply "state": any reply proves the link
            replies = list(self.session.get(keys.ctl(self.run, self.role),
                                            payload=codec.encode(Checkpoint(window=0)), timeout=self.timeout))
            got = [r.ok.payload.to_bytes() for r in replies if r.ok is not None]
            try:
                msg = codec.decode(got[0]) if got else None
            except Exception as exc:  # noqa: BLE001
                return CheckResult(NAME, "FAIL", exp, f"undecodable reply: {exc}")
            if not isinstance(msg, (Ack, ErrorReply)):
                return CheckResult(NAME, "FAIL", exp, "token present but no reply to a query "
                                   "(the control queryable is not reachable over the authenticated links)")
            return CheckResult(NAME, "PASS", exp, f"token and a reply ({type(msg).__name__}) over usrpwd links")
        finally:
            mon.close()

    def close(self) -> None:
        if self.session is not None:
            try:
                self.session.close()
            except Exception:  # noqa: BLE001
                pass
        if self.secret is not None:
            self.secret.cleanup()
        if self.socket_dir is not None:
            shutil.rmtree(self.socket_dir, ignore_errors=True)
