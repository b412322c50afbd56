"""Network faults between the hosts of `netns_harness.Lan` (TLS + mTLS + user/password
on, every node's zenoh link lease set to `LEASE_MS` by a config file):

- a participant's link cut for less than the lease, then restored: the run completes
  and equals the loopback cast;
- cut for longer than the lease: the run fails within a bounded time naming the
  participant, its window and sim time;
- the router killed and restarted: the run fails naming a participant, window, time;
- cut for longer than the lease with ``--on-failure restart``: the orchestrator waits
  for the participant's token to come back, restores rod and line from the last
  checkpoint and completes; the committed recording equals an undisturbed run.

Each test reports its measured detection time (fault to the orchestrator's error) in the
terminal output (``report`` fixture) and in $CASTSIM_NETNS_REPORT when set.
"""
from __future__ import annotations

import time

import pytest

from castsim.recorder.reader import Recording

from netns_harness import (  # noqa: F401 (fixtures)
    json_lines, last_window, lan, lease_config, loopback, pki, report, start_cast, start_router_on, wait_for,
)
from test_netns_cast import assert_same_cast

pytestmark = [pytest.mark.netns, pytest.mark.timeout(150)]

LEASE_MS = 3000   # zenoh link lease (default 10 000 ms): a dead link is noticed after ~this
SCENARIO, ROD = "rigid", "rigid-rod"
DURATION = 0.3    # s of sim time: 300 windows; a cut link stalls the run, so it need not be long


def _error(orch) -> dict:
    errors = [d for d in json_lines(orch.log()) if d.get("type") == "error"]
    assert errors, orch.log()[-3000:]
    return errors[-1]


def _summary(orch) -> dict:
    done = [d for d in json_lines(orch.log()) if d.get("type") == "summary"]
    assert done, orch.log()[-3000:]
    return done[-1]


@pytest.fixture
def lease(tmp_path):
    return lease_config(tmp_path / "lease.json5", LEASE_MS)


def _start(lan, pki, tmp_path, lease, run, *orchestrator_args):
    out = tmp_path / f"{run}.mcap"
    procs = start_cast(lan, pki, run, SCENARIO, rod=ROD, out=out, duration=DURATION, lease=lease,
                       orchestrator_args=orchestrator_args)
    orch = procs["orchestrator"]
    wait_for(lambda: last_window(orch) >= 100, 60, "the run past window 100", [orch])
    return procs, orch, out


def test_a_link_cut_shorter_than_the_lease_heals_and_the_run_completes(lan, pki, tmp_path, lease, report,
                                                                       loopback):
    procs, orch, out = _start(lan, pki, tmp_path, lease, "short-cut")
    cut = LEASE_MS / 1000 / 4  # + TCP retransmission backoff after the restore: see the docs
    lan.cut("line")
    before = last_window(orch)
    time.sleep(cut)
    lan.restore("line")
    stalled = last_window(orch)
    resumed = wait_for(lambda: last_window(orch) > stalled + 10, 30, "progress after the restore", [orch])
    assert orch.wait(90) == 0, orch.log()[-3000:]
    for host in ("recorder", "rod", "line"):
        assert procs[host].wait(30) == 0, procs[host].log()[-3000:]
    _, ref = loopback(SCENARIO, DURATION)
    rec = Recording.open(out)
    assert rec.finalized
    assert_same_cast(rec, ref)
    # the run waited for the line while its link was down: it can commit no window beyond
    # those the line was granted before the cut (one-way run-ahead: at most CREDIT_AHEAD
    # Steps of CREDIT windows beyond the one being committed, plus the Step under way)
    from castsim.services.orchestrator.coupling import CREDIT, CREDIT_AHEAD
    assert stalled - before <= (CREDIT_AHEAD + 1) * CREDIT
    report(f"line link cut {cut:.1f} s (< lease {LEASE_MS} ms) at window {before}: completed, equal to loopback; "
           f"10 windows further {resumed:.2f} s after the restore")


@pytest.mark.parametrize("victim", ["line", "rod"])
def test_a_link_cut_longer_than_the_lease_fails_the_run_naming_the_participant(victim, lan, pki, tmp_path,
                                                                               lease, report):
    procs, orch, out = _start(lan, pki, tmp_path, lease, f"long-cut-{victim}")
    lan.cut(victim)
    t_cut = time.monotonic()
    detected = wait_for(lambda: any(d.get("type") == "error" for d in json_lines(orch.log())),
                        LEASE_MS / 1000 + 10, "the orchestrator's error")
    lan.restore(victim)
    assert orch.wait(30) == 1
    err = _error(orch)
    assert err["participant"] == victim, err
    assert "liveliness token lost" in err["message"], err
    assert err["window"] >= 100 and err["t"] == pytest.approx((err["window"] + 1) * 1e-3, abs=2e-3), err
    assert LEASE_MS / 1000 * 0.5 < detected < LEASE_MS / 1000 + 5
    # abort: the recorder gets Finish and finalizes the file; so does the rod when the line
    # is cut. When the rod is cut, the line is not sent Finish: it is still waiting (one-way
    # run-ahead) for the lost rod's tip and a Finish would queue behind its input timeout
    # (coupling.run_cast); it stays up, like the services of a compose run whose
    # orchestrator failed (the fixture stops it)
    assert procs["recorder"].wait(30) == 0, procs["recorder"].log()[-3000:]
    if victim == "line":
        assert procs["rod"].wait(30) == 0, procs["rod"].log()[-3000:]
    else:
        assert procs["line"].poll() is None, procs["line"].log()[-3000:]
    assert Recording.open(out).finalized
    report(f"{victim} link cut (> lease {LEASE_MS} ms): detected after {detected:.2f} s "
           f"({time.monotonic() - t_cut:.2f} s to the orchestrator's exit): {err['message']}")


def test_the_router_killed_and_restarted_fails_the_run_naming_a_participant(lan, pki, tmp_path, lease, report):
    procs, orch, out = _start(lan, pki, tmp_path, lease, "router-restart")
    procs["router"].popen.kill()
    t_kill = time.monotonic()
    router2 = start_router_on(lan, pki, lease, name="router2", wait=False)  # at once, as a supervisor would
    wait_for(lambda: any(d.get("type") == "error" for d in json_lines(orch.log())), 20, "the orchestrator's error")
    detected = time.monotonic() - t_kill
    wait_for(lambda: "listening" in router2.log(), 30, "router2 listening", [router2])
    listening = time.monotonic() - t_kill
    assert orch.wait(30) == 1
    err = _error(orch)
    assert err["participant"] in ("rod", "line", "recorder") and err["window"] >= 100, err
    assert "liveliness token lost" in err["message"], err
    assert detected < 10
    report(f"router SIGKILLed and restarted: detected after {detected:.2f} s "
           f"(the restarted router was listening after {listening:.2f} s): "
           f"{err['message']}")


@pytest.mark.parametrize("victim", ["rod", "line"])
def test_a_host_cut_longer_than_the_lease_recovers_with_restart(victim, lan, pki, tmp_path, lease, report,
                                                               loopback):
    procs, orch, out = _start(lan, pki, tmp_path, lease, f"restart-{victim}", "--on-failure", "restart",
                              "--max-restarts", "2", "--restart-timeout", "30")
    lan.cut(victim)
    t_cut = time.monotonic()
    detected = wait_for(lambda: "restart 1 of 2" in orch.log(), LEASE_MS / 1000 + 10, "the failure noticed", [orch])
    lan.restore(victim)
    restored = time.monotonic()
    recovered = wait_for(lambda: "restored the exported state" in procs[victim].log(), 40,
                         f"the {victim} restored", [orch])
    assert orch.wait(90) == 0, orch.log()[-3000:]
    completed = time.monotonic() - restored
    done = _summary(orch)
    assert done["restarts"] == 1, done
    for host in ("recorder", "rod", "line"):
        assert procs[host].wait(30) == 0, procs[host].log()[-3000:]
    _, ref = loopback(SCENARIO, DURATION)
    other = "line" if victim == "rod" else "rod"
    assert "restored the exported state" in procs[other].log()  # both rewound to the checkpoint
    rec = Recording.open(out)
    assert rec.finalized
    assert len(rec.tip(committed=False)["window"]) > len(rec.tip()["window"])  # re-run windows recorded again
    assert_same_cast(rec, ref, rtol=1e-12)
    report(f"{victim} host cut (> lease {LEASE_MS} ms), --on-failure restart: detected after {detected:.2f} s, "
           f"cut {restored - t_cut:.2f} s; {victim} reconnected and restored {recovered:.2f} s after the link "
           f"came back, run completed {completed:.2f} s after it; committed result equal to the undisturbed "
           f"loopback run")
