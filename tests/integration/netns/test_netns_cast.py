"""A cast spread over five hosts: router, recorder, rod, line and orchestrator each in
its own network namespace on a private bridge (`netns_harness.Lan`), every service a
client of the router over TLS with mutual TLS and user/password authentication. The
recording equals the same cast run on loopback (`castsim run`, embedded network) to
rtol 1e-9 (measured: bit for bit; the solvers do not depend on the transport).

Run: ``python -m pytest -m netns tests/integration/netns`` as root (skipped otherwise).
"""
from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest

from castsim.recorder.reader import Recording

from netns_harness import ROUTER_PORT, lan, loopback, pki, report, start_cast, wait_for  # noqa: F401 (fixtures)

pytestmark = [pytest.mark.netns, pytest.mark.timeout(120)]

DURATION = 0.1  # s of flexible-regularised (the default cast with the 120-element line: transport, not physics): 100 windows


def assert_same_cast(got: Recording, want: Recording, rtol: float = 1e-9) -> None:
    """The rod-tip samples, the interface force and the line diagnostics (committed: the
    last message of every window) of two recordings agree to ``rtol``."""
    a, b = got.tip(), want.tip()
    np.testing.assert_array_equal(a["window"], b["window"])
    for k in ("sample_t", "sample_pos", "sample_vel", "sample_acc"):
        np.testing.assert_allclose(a[k], b[k], rtol=rtol, atol=1e-12, err_msg=k)
    np.testing.assert_allclose(got.tip_force()["force"], want.tip_force()["force"], rtol=rtol, atol=1e-12)
    da, db = got.line_diagnostics(), want.line_diagnostics()
    for k, v in db.items():
        if isinstance(v, np.ndarray) and v.dtype.kind == "f":
            np.testing.assert_allclose(da[k], v, rtol=rtol, atol=1e-12, err_msg=f"diagnostics.{k}")


def test_a_cast_over_five_hosts_with_tls_and_auth_equals_the_loopback_cast(lan, pki, tmp_path, report, loopback):
    out = tmp_path / "hosts.mcap"
    t0 = time.monotonic()
    procs = start_cast(lan, pki, "hosts", "flexible-regularised", out=out, duration=DURATION)
    orch = procs["orchestrator"]
    # each service is a client of the router from its own host's address
    clients = {lan.addr[h] for h in ("recorder", "rod", "line", "orchestrator")}
    wait_for(lambda: clients <= lan.peers("router", ROUTER_PORT), 60, "every host connected to the router",
             [orch])
    rc = orch.wait(90)
    wall = time.monotonic() - t0
    assert rc == 0, orch.log()[-3000:]
    summary = [d for d in (json.loads(ln) for ln in orch.log().splitlines() if ln.startswith("{"))
               if d.get("type") == "summary"][-1]
    for host in ("recorder", "rod", "line"):  # Finish ends every service cleanly
        assert procs[host].wait(30) == 0, procs[host].log()[-3000:]
    rec = Recording.open(out)
    assert rec.finalized and rec.runs == ["hosts"]
    assert rec.count(rec.key("rod/tip")) == 100 and rec.count(rec.key("line/tip_force")) == 100
    ref_doc, ref = loopback("flexible-regularised", DURATION)
    assert_same_cast(rec, ref)
    assert summary["peak_fly_speed"] == pytest.approx(ref_doc["peak_fly_speed"], rel=1e-9)
    report(f"flexible-regularised {DURATION} s over 5 namespaces, TLS+mTLS+usrpwd: real-time factor "
           f"{summary['real_time_factor']:.3f} (loopback embedded {ref_doc['real_time_factor']:.3f}), "
           f"{wall:.1f} s from the services' start to the orchestrator's exit")


def test_the_namespaces_are_isolated_hosts(lan, pki):
    """The services cannot reach each other except through the bridge: a host's loopback is
    its own (nothing listens on the router host's 127.0.0.1 from elsewhere) and the
    addresses on the bridge answer."""
    from netns_harness import start_router_on

    start_router_on(lan, pki)
    probe = ("import socket,sys\ns=socket.socket(); s.settimeout(2)\n"
             "print(s.connect_ex((sys.argv[1], 7447)))")
    ns = lan.ns["rod"]
    on_bridge = subprocess.run(["ip", "netns", "exec", ns, sys.executable, "-c", probe, lan.addr["router"]],
                               capture_output=True, text=True, timeout=20)
    on_loop = subprocess.run(["ip", "netns", "exec", ns, sys.executable, "-c", probe, "127.0.0.1"],
                             capture_output=True, text=True, timeout=20)
    assert on_bridge.stdout.strip() == "0", on_bridge
    assert on_loop.stdout.strip() != "0", on_loop
