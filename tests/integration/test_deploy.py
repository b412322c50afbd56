"""Distributed deployment: the docker-compose topology run as local processes, `castsim
health`, a router restart during a run, and the recorder SIGKILLed mid-run.

There is no Docker engine here, so the compose test reads ``docker-compose.yml`` with
PyYAML (test_compose_spec.py validates it against the Compose Specification's schema),
checks the topology (router image pinned to the installed
eclipse-zenoh, every castsim service a client of the router, liveliness health checks,
the recording on the volume) and runs exactly the services' commands and environment
(compose's ``${VAR:-default}`` interpolation included) as local processes against
`castsim router` on a free loopback port, in compose's order: the orchestrator starts
when the others' health checks (the compose file's own ``healthcheck.test`` commands)
pass. Every process started is stopped by its fixture.
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest
import yaml

from castsim.protocol.session import free_tcp_port
from castsim.recorder.reader import Recording
from castsim.services.rigid_rod.kinematics import RigidRod
from castsim.services.scenario import load_scenario

REPO = Path(__file__).resolve().parents[2]
PY = [sys.executable, "-m", "castsim"]
COMPOSE_ROUTER = "tcp/router:7447"

pytestmark = pytest.mark.timeout(120)


def interpolate(value, variables: dict[str, str]):
    """Compose's ``${VAR:-default}`` / ``${VAR}`` interpolation."""
    if isinstance(value, list):
        return [interpolate(v, variables) for v in value]
    if isinstance(value, dict):
        return {k: interpolate(v, variables) for k, v in value.items()}
    if not isinstance(value, str):
        return value

    def sub(m):
        name, default = m.group(1), m.group(3)
        got = variables.get(name)
        return got if got else (default if default is not None else "")

    return re.sub(r"\$\{([A-Za-z_][A-Za-z0-9_]*)(:-([^}]*))?\}", sub, value)


@pytest.fixture(scope="module")
def compose() -> dict:
    return yaml.safe_load((REPO / "docker-compose.yml").read_text())


def _base_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CASTSIM_")}
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _local(value: str, router: str, data: Path) -> str:
    """A compose value on this machine: the router's address and the /data volume."""
    value = value.replace(COMPOSE_ROUTER, router)
    return str(data) + value[len("/data"):] if value.startswith("/data") else value


# ------------------------------------------------------------------- compose file
def test_compose_topology_is_the_documented_one(compose):
    services = compose["services"]
    assert set(services) == {"router", "recorder", "rod", "line", "orchestrator"}
    zenoh_version = metadata.version("eclipse-zenoh")
    assert services["router"]["image"] == f"eclipse/zenoh:{zenoh_version}"
    assert "--no-multicast-scouting" in services["router"]["command"]
    assert "tcp/0.0.0.0:7447" in services["router"]["command"]
    for name in ("recorder", "rod", "line", "orchestrator"):
        s = services[name]
        assert s["build"] == "." and s["image"].startswith("castsim:"), name
        assert s["environment"]["CASTSIM_ZENOH_MODE"] == "client", name
        assert s["environment"]["CASTSIM_ZENOH_CONNECT"] == COMPOSE_ROUTER, name
        assert "router" in s["depends_on"], name
    for name in ("recorder", "rod", "line"):
        assert services[name]["healthcheck"]["test"] == ["CMD", "castsim", "health", name]
        assert services["orchestrator"]["depends_on"][name] == {"condition": "service_healthy"}
    assert "./recordings:/data" in services["recorder"]["volumes"]
    assert services["recorder"]["command"][services["recorder"]["command"].index("--out") + 1].startswith("/data/")
    dockerfile = (REPO / "Dockerfile").read_text()
    assert 'ENTRYPOINT ["castsim"]' in dockerfile and "WORKDIR /data" in dockerfile


class ComposeLocal:
    """The compose services as local processes: ``start(name)`` runs the service's
    command with its environment (router address and /data volume made local)."""

    def __init__(self, compose: dict, variables: dict[str, str], router: str, data: Path, spawn) -> None:
        self.services = interpolate(compose["services"], variables)
        self.router, self.data, self._spawn = router, data, spawn

    def env(self, name: str) -> dict[str, str]:
        env = _base_env()
        env.update({k: _local(str(v), self.router, self.data)
                    for k, v in self.services[name]["environment"].items()})
        return env

    def argv(self, name: str) -> list[str]:
        return PY + [_local(a, self.router, self.data) for a in self.services[name]["command"]]

    def start(self, name: str):
        return self._spawn(self.argv(name), env=self.env(name), name=name)

    def healthy(self, name: str) -> bool:
        test = self.services[name]["healthcheck"]["test"]
        assert test[:2] == ["CMD", "castsim"]
        return subprocess.run(PY + test[2:], env=self.env(name), capture_output=True,
                              timeout=30).returncode == 0

    def up(self) -> dict:
        """Start recorder, rod, line; wait until their health checks pass (compose's
        ``depends_on: condition: service_healthy``); then start the orchestrator."""
        procs = {n: self.start(n) for n in ("recorder", "rod", "line")}
        deadline = time.monotonic() + 60
        waiting = set(procs)
        while waiting:
            assert time.monotonic() < deadline, f"not healthy: {waiting}"
            for n in sorted(waiting):
                assert procs[n].poll() is None, procs[n].log()
                if self.healthy(n):
                    waiting.discard(n)
        procs["orchestrator"] = self.start("orchestrator")
        return procs


def test_compose_services_run_as_local_processes_against_castsim_router(compose, zenoh_router, spawn,
                                                                        tmp_path, run_name):
    data = tmp_path / "recordings"
    data.mkdir()
    # the paper's flexible cast (the defaults), 50 ms of it
    procs = ComposeLocal(compose, {"CASTSIM_RUN": run_name, "CASTSIM_DURATION": "0.05"},
                         zenoh_router, data, spawn).up()
    orch = procs.pop("orchestrator")
    assert orch.wait(90) == 0, orch.log()
    for n, p in procs.items():  # Finish ends every service cleanly
        assert p.wait(30) == 0, f"{n}:\n{p.log()}"

    out = data / "cast.mcap"
    rec = Recording.open(out)
    assert rec.finalized
    assert rec.runs == [run_name]
    assert all(k.startswith(f"castsim/{run_name}/") for k in rec.keys())
    sc = load_scenario("flexible").with_overrides({"run.duration": 0.05})
    assert rec.scenario_name == "flexible"
    assert sc.n_windows == 50
    for suffix, count in (("rod/tip", 50), ("line/tip_force", 50), ("line/diagnostics", 50)):
        assert rec.count(rec.key(suffix)) == count, suffix
    # Status is published with zenoh's default congestion control (DROP) by the
    # orchestrator, so through a loaded router one can be dropped (reported): a subset
    assert set(_status_windows(rec)) <= set(range(50)) and rec.count(rec.key("orchestrator/status")) > 0
    tips = rec.tip()
    np.testing.assert_array_equal(tips["window"], np.arange(50))
    assert sum(rec.undecodable(k) for k in rec.keys()) == 0
    assert rec.time_span[1] == pytest.approx(0.05)
    # the same physics as the same scenario run in one process (no Zenoh)
    from castsim.services.launcher import launch_in_process
    launch_in_process(sc, run=run_name, out=tmp_path / "ref.mcap")
    ref = Recording.open(tmp_path / "ref.mcap").tip()
    for k in ("sample_t", "sample_pos", "sample_vel", "sample_acc"):
        np.testing.assert_allclose(tips[k], ref[k], rtol=1e-9, atol=1e-12, err_msg=k)
    np.testing.assert_allclose(rec.tip_force()["force"], Recording.open(tmp_path / "ref.mcap").tip_force()["force"],
                               rtol=1e-9, atol=1e-12)


def test_health_reports_missing_participants_and_unreachable_routers(zenoh_router, spawn, run_name):
    env = _base_env()
    env.update({"CASTSIM_ZENOH_MODE": "client", "CASTSIM_ZENOH_CONNECT": zenoh_router, "CASTSIM_RUN": run_name})
    line = spawn(PY + ["line"], env=env, name="line")
    deadline = time.monotonic() + 30
    while subprocess.run(PY + ["health", "line"], env=env, capture_output=True).returncode != 0:
        assert line.poll() is None and time.monotonic() < deadline, line.log()
        time.sleep(0.2)
    r = subprocess.run(PY + ["health", "line", "rod"], env=env, capture_output=True, text=True)
    assert r.returncode == 1 and "rod" in r.stderr and "alive: line" in r.stderr
    dead = dict(env, CASTSIM_ZENOH_CONNECT=f"tcp/127.0.0.1:{free_tcp_port()}")
    r = subprocess.run(PY + ["health", "line", "--timeout", "1"], env=dead, capture_output=True, text=True)
    assert r.returncode == 1 and "unhealthy" in r.stderr


# ------------------------------------------------------------------------ faults
def _wait_for(pred, timeout: float, what: str, proc=None) -> None:
    deadline = time.monotonic() + timeout
    while not pred():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"{what}: the launcher exited with {proc.poll()}:\n{proc.log()}")
        assert time.monotonic() < deadline, what
        time.sleep(0.05)


def _status_windows(rec: Recording) -> np.ndarray:
    return np.array([m.window for m in rec.messages(rec.key("orchestrator/status"))])


def _tip_windows(rec: Recording) -> np.ndarray:
    """Windows of the rod-tip messages in recorded order (published reliably, BLOCK)."""
    return np.array([m.window for m in rec.messages(rec.key("rod/tip"))])


def test_router_restart_mid_run_ends_the_run_with_a_clear_error(spawn, tmp_path):
    """Zenoh clients reconnect to a restarted router, but the run does not heal: the
    orchestrator sees the participants' liveliness tokens go and ends the run (exit 1,
    naming the participant, window and sim time); the recording is finalized with the
    windows before the restart; a new run through the restarted router completes."""
    port = free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    router_argv = PY + ["router", "--listen", ep]
    router = spawn(router_argv, env=_base_env(), name="router1")
    _wait_for(lambda: "listening" in router.log(), 20, "router up", router)
    logs = tmp_path / "logs"
    out = tmp_path / "cut.mcap"
    run = spawn(PY + ["run", "rigid-paper", "--duration", "5", "--run", "restart", "--connect", ep, "--json",
                      "--quiet", "--out", str(out), "--logs", str(logs)], env=_base_env(), name="run")
    _wait_for(lambda: (logs / "rod.log").exists() and "configured" in (logs / "rod.log").read_text(),
              30, "rod configured", run)
    # under way: some chunks recorded (a fixed sleep is a speed: a slow machine may not
    # have committed a window by then)
    _wait_for(lambda: out.exists() and out.stat().st_size > 20_000, 60, "the cast under way", run)
    router.kill()
    killed_at = time.monotonic()
    router2 = spawn(router_argv, env=_base_env(), name="router2")
    rc = run.wait(30)
    assert time.monotonic() - killed_at < 10
    assert rc == 1, run.log()
    doc = json.loads([ln for ln in run.log().splitlines() if ln.startswith("{")][-1])
    assert doc["ok"] is False and "liveliness token lost" in doc["error"]
    assert doc["participant"] in ("rod", "line", "recorder") and doc["window"] > 0
    rec = Recording.open(out)
    assert rec.finalized
    w = _tip_windows(rec)
    # the run up to the restart: from window 0, in order. How far the rod ran ahead of the
    # failure depends on the machine's speed; what the design promises is that it steps
    # (and publishes) no window the orchestrator did not grant it: its own record of the
    # Steps it sent, in the failure report. Messages put while the router was gone are
    # lost, so a gap at the restart is possible.
    granted = doc["granted"]
    # the failure names the window being worked on: the rod was granted it, or the loss was
    # seen while granting it (start_step raised: granted stays at the window before)
    assert set(granted) == {"rod", "line"} and granted["rod"] >= doc["window"] - 1
    assert len(w) > 0 and w[0] == 0 and np.all(np.diff(w) > 0) and w[-1] <= granted["rod"]
    for n in ("rod", "line", "recorder"):  # the launcher stopped every service
        pid = int((logs / f"{n}.pid").read_text())
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    _wait_for(lambda: "listening" in router2.log(), 20, "router restarted", router2)
    again = subprocess.run(PY + ["run", "rigid-paper", "--duration", "0.05", "--connect", ep, "--json", "--quiet",
                                 "--out", str(tmp_path / "after.mcap")], env=_base_env(),
                           capture_output=True, text=True, timeout=60)
    assert again.returncode == 0 and json.loads(again.stdout)["ok"], again.stderr


def test_router_restart_under_compose_fails_the_orchestrator_and_the_rest_stop_cleanly(compose, spawn, tmp_path):
    """The same restart with the compose services (no launcher): the orchestrator exits 1
    with the lost-token error; rod, line and recorder reconnect and stay up (they would
    serve a new orchestrator); compose's --abort-on-container-exit (SIGTERM) then stops
    them, and the recorder finalizes its file."""
    port = free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    router = spawn(PY + ["router", "--listen", ep], env=_base_env(), name="router1")
    _wait_for(lambda: "listening" in router.log(), 20, "router up", router)
    data = tmp_path / "recordings"
    data.mkdir()
    variables = {"CASTSIM_RUN": "compose-restart", "CASTSIM_SCENARIO": "rigid-paper",
                 "CASTSIM_ROD_SERVICE": "rigid-rod", "CASTSIM_DURATION": "5"}
    procs = ComposeLocal(compose, variables, ep, data, spawn).up()
    _wait_for(lambda: "configured" in procs["rod"].log(), 30, "rod configured", procs["orchestrator"])
    cast = data / "cast.mcap"
    _wait_for(lambda: cast.exists() and cast.stat().st_size > 20_000, 60, "the cast under way",
              procs["orchestrator"])
    router.kill()
    spawn(PY + ["router", "--listen", ep], env=_base_env(), name="router2")
    orch = procs.pop("orchestrator")
    assert orch.wait(30) == 1
    assert "liveliness token lost" in orch.log()
    time.sleep(1.0)
    assert all(p.poll() is None for p in procs.values()), {n: p.log() for n, p in procs.items()}
    for n, p in procs.items():
        assert p.terminate(10) == 0, f"{n}:\n{p.log()}"
    rec = Recording.open(data / "cast.mcap")
    assert rec.finalized and rec.runs == ["compose-restart"]
    w = _tip_windows(rec)
    assert 0 < len(w) <= 5000 and w[0] == 0 and np.all(np.diff(w) > 0)  # 5 s of 1 ms windows at most


def test_sigkilled_recorder_service_file_is_recovered(spawn, tmp_path):
    """SIGKILL the real recorder service mid-run: the launcher ends the run naming it;
    `castsim recover` turns the unfinalized file into a finalized one holding a clean
    prefix of the run, whose rod-tip samples are the closed-form rigid rod's."""
    logs = tmp_path / "logs"
    out = tmp_path / "killed.mcap"
    run = spawn(PY + ["run", "rigid-paper", "--duration", "5", "--run", "kill-rec", "--json", "--quiet",
                      "--out", str(out), "--logs", str(logs)], env=_base_env(), name="run")
    _wait_for(lambda: (logs / "rod.log").exists() and "configured" in (logs / "rod.log").read_text(),
              30, "rod configured", run)
    # complete chunks on disk: some written, then more than the recorder's 1 s flush interval
    # (how many windows that is depends on the machine's speed)
    _wait_for(lambda: out.exists() and out.stat().st_size > 20_000, 60, "chunks on disk", run)
    time.sleep(1.5)
    os.kill(int((logs / "recorder.pid").read_text()), signal.SIGKILL)
    assert run.wait(30) == 1, run.log()
    doc = json.loads([ln for ln in run.log().splitlines() if ln.startswith("{")][-1])
    assert doc["ok"] is False and doc["participant"] == "recorder"
    assert not Recording.open(out).finalized
    fixed = tmp_path / "recovered.mcap"
    r = subprocess.run(PY + ["recover", str(out), str(fixed)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    rec = Recording.open(fixed)
    assert rec.finalized
    w = _tip_windows(rec)
    assert 0 < len(w) < 5000
    np.testing.assert_array_equal(w, np.arange(len(w)))  # a clean prefix of the run
    tips = rec.tip()
    rod = RigidRod(2.69, load_scenario("rigid").drive)
    pos, vel, _ = rod.samples(tips["sample_t"].ravel())
    np.testing.assert_allclose(tips["sample_pos"].reshape(-1, 2), pos, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(tips["sample_vel"].reshape(-1, 2), vel, rtol=1e-12, atol=1e-12)
