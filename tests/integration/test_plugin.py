"""The pytest plugin (`castsim.services.pytest_plugin`): its fixtures used by our own integration
tests, checked against closed-form rod kinematics, and its teardown checked from outside
(a pytest run in a subprocess must leave no service process behind).

Tolerances: the rigid rod's tip is closed form (`RigidRod`), computed by the service
and here in the same float64 formulas: 1e-12 m (the service samples at linspace times).
The example line's interface work, integrated by the orchestrator from the tip samples
and the force at window ends (trapezoid per window) and by the line per 0.1 ms sub-step:
within 2 % (measured below 0.5 %).
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

from castsim.protocol.messages import Ack, Configure, ErrorReply, Step, TipKinematics
from castsim.services.pytest_plugin import (  # noqa: F401  (the fixtures, for this module)
    CastFailed, ServiceNotReady, castsim_cast, castsim_network, castsim_recording, castsim_service,
)
from castsim.services.rigid_rod.kinematics import RigidRod
from castsim.services.scenario import load_scenario

pytestmark = pytest.mark.timeout(120)

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = f"{sys.executable} {REPO / 'examples' / 'spring_line' / 'spring_line.py'}"


def test_network_is_a_loopback_peer(castsim_network):
    assert re.fullmatch(r"tcp/127\.0\.0\.1:\d+", castsim_network.endpoint)
    env = castsim_network.env("r1")
    assert env["CASTSIM_ZENOH_CONNECT"] == castsim_network.endpoint and env["CASTSIM_RUN"] == "r1"
    assert castsim_network.args("r1") == ["--run", "r1", "--mode", "peer", "--connect", castsim_network.endpoint]
    assert castsim_network.new_run("x") != castsim_network.new_run("x")


def test_builtin_service_driven_by_its_proxy(castsim_service):
    svc = castsim_service("rigid-rod")
    assert svc.name == "rod" and svc.poll() is None
    sc = load_scenario("rigid")
    proxy = svc.proxy("rod", timeout=10.0)
    assert proxy.configure(sc.configure(svc.run, "rod")).request == "configure"
    rod = RigidRod(2.69, sc.drive)
    dt = sc.coupling.window
    for k in range(3):
        tip = next(m for m in proxy.step(Step(window=k, iteration=0, t0=k * dt, dt=dt))
                   if isinstance(m, TipKinematics))
        pos, vel, acc = rod.samples(tip.sample_t)
        np.testing.assert_allclose(tip.sample_pos, pos, rtol=0, atol=1e-12)
        np.testing.assert_allclose(tip.sample_vel, vel, rtol=1e-12, atol=1e-12)
        assert tip.t == pytest.approx((k + 1) * dt, abs=1e-15)
    assert proxy.finish().request == "finish"
    assert svc.wait(10.0) == 0


def test_user_command_service_and_requests(castsim_service):
    svc = castsim_service(EXAMPLE, name="line")
    cfg = load_scenario("flexible").configure(svc.run, "line")
    bad = svc.request(Configure(run=svc.run, participant="rod", t0=0.0, window=1e-3,
                                section=cfg.section, common=cfg.common))
    assert isinstance(bad, ErrorReply) and bad.field == "Configure.participant"
    ack = svc.request(cfg)
    assert isinstance(ack, Ack) and ack.participant == "line" and ack.request == "configure"
    # the line's mass as the example reports it is the [line] section's: ρ π r² over the taper
    assert 0.005 < ack.info["mass"] < 0.012


def test_service_that_dies_is_reported_with_its_log(castsim_service):
    with pytest.raises(ServiceNotReady, match="(?s)exited with code 3.*boom"):
        castsim_service([sys.executable, "-c", "print('boom'); raise SystemExit(3)"], name="line",
                        ready_timeout=10.0)
    with pytest.raises(ValueError, match="name="):
        castsim_service("some-command")


def test_short_cast_read_back_as_arrays(castsim_cast, castsim_recording):
    res = castsim_cast("rigid", duration=0.03)
    assert res.ok and res.summary["windows"] == 30 and res.mcap.exists()
    rec = castsim_recording(res)
    tip = rec.tip()
    sc = load_scenario("rigid")
    pos, vel, _ = RigidRod(2.69, sc.drive).samples(tip["t"])
    np.testing.assert_allclose(tip["pos"], pos, rtol=0, atol=1e-12)
    np.testing.assert_allclose(tip["t"], 1e-3 * np.arange(1, 31), rtol=0, atol=1e-12)
    assert rec.tip_force()["force"].shape == (30, 2)
    with pytest.raises(CastFailed, match="duration|window"):
        castsim_cast("rigid", duration=0.0305)  # not a whole number of windows


def test_example_line_in_a_real_cast(castsim_cast, castsim_recording):
    # the rod by command too (our rigid rod, started as a third party would be)
    res = castsim_cast("rigid", duration=0.1, line_command=EXAMPLE, overrides={"line.n_elements": 120},
                       rod_command=f"{sys.executable} -m castsim rigid-rod")   # 960 springs: its sub-step diverges
    assert res.ok, res.summary
    rec = castsim_recording(res)
    force = rec.tip_force()
    diag = rec.line_diagnostics()
    assert force["force"].shape == (100, 2) and np.all(np.isfinite(force["force"]))
    np.testing.assert_allclose(force["jacobian"][:, 0, 0], force["jacobian"][:, 1, 1])
    assert np.all(force["jacobian"][:, 0, 0] < 0)
    # rod-side interface work (orchestrator) vs the line's own account of it
    w_line = float(diag["work_tip"][-1])
    assert w_line > 0.05
    assert res.summary["interface_work"] == pytest.approx(w_line, rel=0.02)


def _entry_point_installed() -> bool:
    return any(ep.value.startswith("castsim.services.pytest_plugin")
               for ep in metadata.entry_points(group="pytest11"))


def test_plugin_teardown_stops_and_reaps_services(tmp_path):
    """A user's test suite: the plugin's fixtures start the example and our line; after
    pytest ends, neither process is left."""
    pids = tmp_path / "pids.txt"
    (tmp_path / "test_user.py").write_text(textwrap.dedent(f"""
        def test_uses_fixtures(castsim_service):
            a = castsim_service({EXAMPLE!r}, name="line")
            b = castsim_service("rigid-rod")
            assert a.poll() is None and b.poll() is None
            open({str(pids)!r}, "w").write(f"{{a.pid}} {{b.pid}}")
    """))
    args = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(tmp_path / "test_user.py")]
    if not _entry_point_installed():
        args[3:3] = ["-p", "castsim.services.pytest_plugin"]
    done = subprocess.run(args, capture_output=True, text=True, timeout=90, cwd=tmp_path,
                          env={**os.environ, "PYTHONPATH": str(REPO)})
    assert done.returncode == 0, done.stdout + done.stderr
    for pid in map(int, pids.read_text().split()):
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)  # no such process: stopped at teardown, not left running


def test_cast_with_a_broken_line_fails_naming_it(castsim_cast):
    never_acks = f"{sys.executable} {REPO / 'examples' / 'broken' / 'never_acks.py'}"
    with pytest.raises(CastFailed, match="participant 'line'") as info:
        castsim_cast("rigid", duration=0.01, line_command=never_acks)
    res = info.value.result
    assert not res.ok and res.summary["participant"] == "line"
