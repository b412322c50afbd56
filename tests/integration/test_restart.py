"""Restart policy end to end (real processes on loopback): `castsim run --on-failure
restart`, the line SIGKILLed mid-run, is started again and restored from the
orchestrator's last exported checkpoint; the run exits 0 and its committed recording
(last message per window) equals an undisturbed run's.

Tolerance: the solvers continue bit-identically from a restored state and both runs
execute the same code over Zenoh, so the comparison is at rtol 1e-12 (measured: equal
bit for bit); the undisturbed run uses the default policy (abort, one-way run-ahead),
so this also shows the lock-step restart mode gives the run-ahead's result.
"""
from __future__ import annotations

import json
import os
import signal
import time

import numpy as np
import pytest

from castsim.protocol.session import free_tcp_port
from castsim.recorder.reader import Recording

from conftest import join_run, wait_status
from test_cast import _gone

# the restart's plumbing, not the physics: rigid's cheaper line (120 elements, not its 960)
ARGS = ("rigid", "--duration", "1", "--set", "line.n_elements=120", "--json", "--quiet")


def _arrays(rec: Recording) -> dict[str, np.ndarray]:
    out = {}
    for what, data in (("tip", rec.tip()), ("diag", rec.line_diagnostics())):
        for k, v in data.items():
            if isinstance(v, np.ndarray) and v.dtype.kind in "fi":
                out[f"{what}.{k}"] = v
    return out


@pytest.mark.timeout(600)
@pytest.mark.parametrize("victim", ["line", "rod"])
def test_killed_participant_is_restarted_and_the_run_equals_an_undisturbed_one(victim, castsim, tmp_path, run_secret):
    ref = castsim.start("run", *ARGS, "--run", "undisturbed", "--out", "ref.mcap")
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    logs = tmp_path / "logs"
    p = castsim.start("run", *ARGS, "--run", "restart", "--listen", ep, "--logs", str(logs),
                      "--out", "restart.mcap", "--on-failure", "restart", "--max-restarts", "2",
                      env=run_secret.env())
    with join_run(ep, run_secret) as s:
        wait_status(s, "restart", 120)  # past the first exported checkpoint (window 100)
    first = int((logs / f"{victim}.pid").read_text())
    os.kill(first, signal.SIGKILL)
    out, err = p.communicate(timeout=240)  # a restart is a new process's start-up: load decides
    assert p.returncode == 0, (p.returncode, out, err[-3000:])
    doc = json.loads(out)
    assert doc["ok"] is True and doc["restarts"] == 1, doc
    assert "starting it again" in err
    second = int((logs / f"{victim}.pid").read_text())
    assert second != first and _gone(second)
    for who in ("rod", "line"):  # both rewound to the checkpoint
        assert "restored the exported state" in (logs / f"{who}.log").read_text(), who

    ref_out, ref_err = ref.communicate(timeout=240)
    assert ref.returncode == 0, ref_err[-3000:]
    assert json.loads(ref_out)["restarts"] == 0

    got = Recording.open(tmp_path / "restart.mcap")
    want = Recording.open(tmp_path / "ref.mcap")
    assert len(got.tip(committed=False)["window"]) > 1000  # re-run windows are recorded again
    a, b = _arrays(got), _arrays(want)
    assert a.keys() == b.keys() and "tip.sample_pos" in a and "diag.fly_vel" in a
    assert len(a["tip.window"]) == 1000
    np.testing.assert_array_equal(a["tip.window"], np.arange(1000))
    for k in a:
        np.testing.assert_allclose(a[k], b[k], rtol=1e-12, atol=0, err_msg=k)
    for key in ("peak_fly_speed", "interface_work", "line_energy_change", "air_work"):
        assert doc[key] == json.loads(ref_out)[key], key


def test_restart_budget_exhausted_fails_like_abort(castsim, tmp_path, run_secret):
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    logs = tmp_path / "logs"
    p = castsim.start("run", *ARGS, "--run", "budget", "--listen", ep, "--logs", str(logs),
                      "--out", "budget.mcap", "--on-failure", "restart", "--max-restarts", "0",
                      env=run_secret.env())
    with join_run(ep, run_secret) as s:
        wait_status(s, "budget", 60)
    os.kill(int((logs / "line.pid").read_text()), signal.SIGKILL)
    t_kill = time.monotonic()
    out, err = p.communicate(timeout=60)
    assert p.returncode == 1, (p.returncode, err[-3000:])
    # ended by the lost token, not by the default 30 s step timeout (the promise; how
    # soon depends on the machine's load)
    assert time.monotonic() - t_kill < 15.0
    doc = json.loads(out)
    assert doc["ok"] is False and doc.get("participant") == "line", doc
    assert "liveliness token lost" in doc["error"], doc
