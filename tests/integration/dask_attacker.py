"""The attacker of `test_sweep_dask_security` (run as another local user): for each
address, a Dask client connects — over plain TCP, over TLS without a certificate, and
over TLS with its own temporary certificate (the server's certificate not checked) —
runs ``os.system("touch MARKER")`` on every worker (``Client.run``) and submits it as a
task. Prints one JSON object: per attempt, whether it connected, whether the command
ran, or the error (its text; "refused": an OSError, i.e. the link failed)."""
from __future__ import annotations

import asyncio
import json
import os
import ssl
import sys

from distributed import Client
from distributed.security import Security


class _Unverified(Security):
    """An attacker's TLS: its own certificate (or none), any server certificate accepted."""

    def __init__(self, own: Security | None):
        super().__init__(require_encryption=True)
        self._own = own

    def get_connection_args(self, role):
        ctx = ssl.create_default_context(ssl.Purpose.SERVER_AUTH)
        ctx.check_hostname = False
        ctx.verify_mode = ssl.CERT_NONE
        if self._own is not None:
            args = self._own.get_connection_args(role)
            own_ctx = args["ssl_context"]  # the attacker's key/cert, loaded from memory by dask
            ctx = own_ctx
            ctx.check_hostname = False
            ctx.verify_mode = ssl.CERT_NONE
        return {"ssl_context": ctx, "require_encryption": True, "extra_conn_args": {}}


async def _attempt(address: str, security, cmd: str, timeout: float) -> dict:
    connected = False
    try:
        async with Client(address, asynchronous=True, timeout=timeout, security=security) as c:
            connected = True
            codes = await asyncio.wait_for(c.run(os.system, cmd), timeout)  # on every worker, busy or not
            fut = c.submit(os.system, cmd, pure=False)  # a task (queued behind a busy worker's)
            await asyncio.wait([asyncio.ensure_future(fut.result())], timeout=2.0)
        return {"address": address, "connected": True, "ran": True, "codes": codes}
    except BaseException as exc:  # noqa: BLE001 - the report names it
        return {"address": address, "connected": connected, "ran": False,
                "error": f"{type(exc).__name__}: {exc}"[:300], "refused": isinstance(exc, OSError)}


async def main(ports: list[int], marker: str, timeout: float) -> list[dict]:
    own = Security.temporary()
    cmd = f"touch {marker}"
    tries = []
    for port in ports:
        tries.append(_attempt(f"tcp://127.0.0.1:{port}", None, cmd, timeout))
        tries.append(_attempt(f"tls://127.0.0.1:{port}", _Unverified(None), cmd, timeout))
        tries.append(_attempt(f"tls://127.0.0.1:{port}", _Unverified(own), cmd, timeout))
    return await asyncio.gather(*tries)


if __name__ == "__main__":
    args = json.loads(sys.argv[1])
    out = asyncio.run(main(args["ports"], args["marker"], args["timeout"]))
    print(json.dumps({"uid": os.getuid(), "attempts": out}))
