"""The embedded launcher: one call runs a whole co-simulated cast as processes over Zenoh
(`launch`), or in this process (`launch_in_process`). ``castsim run`` is its command
(`castsim.services.cli.run`).

1. Zenoh topology (peer mode, multicast scouting off, no network port): the launcher
   itself opens a peer session listening on a unix socket ``unixsock-stream/<dir>/hub.sock``
   (the hub); every child connects to it and also listens on its own socket
   ``<dir>/<name>.sock``, so gossip lets the peers reach each other directly. ``<dir>`` is
   the run's private directory (mode 0700, the secret's, `castsim.protocol.auth`): no
   other user can even connect to a socket in it, so no idle-connection flood can take a
   listener's pending slots; the run's secret is still required on every link. The hub
   lives as long as the launcher, so a child dying does not cut the others off.
   ``listen`` adds an endpoint of the hub's (e.g. ``tcp/127.0.0.1:7447``, to attach
   ``castsim inspect``-style tools or a test); the children still use the sockets.
2. Spawns, with the same Python (``sys.executable -m castsim ...``): ``record --out
   FILE``, ``rod`` (or ``rigid-rod``), ``line`` and ``orchestrator --progress-json``
   with the effective scenario written to a TOML file, each a
   `castsim.services.process.ChildProcess` (it dies with the launcher, SIGKILL included:
   the recorder and the orchestrator get SIGTERM, so the recording is finalized; rod and
   line, which keep nothing once their run is gone, get SIGKILL, so one inside a long
   zenoh or solver call cannot outlive the launcher).
   Child stdout/stderr go to ``<name>.log`` in ``log_dir``, which also holds
   ``<name>.pid`` and the effective scenario as ``<scenario name>.toml``; the tail of a
   failed child's log is in the error.
3. Reports the orchestrator's status lines to ``on_status`` and returns its summary.
4. Stops every child on return and on any exception: SIGTERM, then SIGKILL after a
   grace period — rod, line and orchestrator first, then the recorder, with a longer
   grace (``FINALIZE_GRACE``) to finalize what it has. If a child dies mid-run, the orchestrator gets a moment to report it
   (naming the participant, window and sim time), then the run is ended. With
   ``on_failure="restart"`` a rod or line child that dies (non-zero exit, e.g. SIGKILL)
   is started again with the same command (its log appended, its ``.pid`` rewritten), up
   to ``max_restarts`` times, and the orchestrator (run with ``--on-failure restart``)
   restores both participants from its last exported checkpoint and re-runs from there;
   the committed result equals an undisturbed run's.

``launch_in_process`` runs the same coupling code with both adapters in this process
(`castsim.services.orchestrator.inprocess.run_in_process`) and writes the same messages
with `castsim.recorder.writer.McapRecorder` directly (no Zenoh), so the two can be compared.
"""
from __future__ import annotations

import json
import os
import queue
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, BinaryIO, Callable, Mapping

from castsim.errors import SetupError, SimulationError
from castsim.protocol import keys
from castsim.services.process import ChildProcess, stop_all
from castsim.services.stop_grace import FINALIZE_GRACE, TERM_GRACE

__all__ = ["launch", "launch_in_process", "LaunchFailed", "LaunchRefused", "check_command",
           "check_listen", "is_finalized", "socket_dir", "MCAP_MAGIC"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
REPORT_GRACE = 0.6      # s the orchestrator gets to report a child that died
FINISH_WAIT = 10.0      # s the children get to exit on their own after a completed run


class LaunchFailed(SimulationError):
    """The run did not complete; ``info``: participant, window, t (when known) and extras."""

    def __init__(self, message: str, **info: Any) -> None:
        super().__init__(message, participant=info.get("participant"), window=info.get("window"),
                         t=info.get("t"))
        self.info = info


class LaunchRefused(SetupError):
    """The launch cannot start (a bad ``--listen`` endpoint, a command that does not exist):
    found before any process starts; exit 2. ``flag``: the option at fault."""

    def __init__(self, flag: str, message: str) -> None:
        super().__init__(f"{flag}: {message}")
        self.flag = flag


def check_listen(endpoint: str, flag: str = "--listen") -> str:
    """``endpoint`` if it can be the hub's listen endpoint, else `LaunchRefused`: a zenoh
    endpoint (`castsim.protocol.session.endpoint_problem`) with a fixed port — port 0 would
    leave the services no port to connect to."""
    from castsim.protocol.session import endpoint_problem

    reason = endpoint_problem(endpoint or "")
    if reason is None and endpoint.split("?", 1)[0].split("#", 1)[0].rpartition(":")[2] == "0":
        reason = "port 0 is not a fixed port (the services must know where the hub listens)"
    if reason:
        raise LaunchRefused(flag, f"{endpoint!r}: {reason}")
    return endpoint


def check_command(command: str, flag: str) -> list[str]:
    """``command`` split like a shell, if its program exists and is executable (found on
    PATH when it has no ``/``), else `LaunchRefused`."""
    try:
        argv = shlex.split(command)
    except ValueError as exc:
        raise LaunchRefused(flag, f"{command!r} cannot be split like a shell: {exc}") from None
    if not argv:
        raise LaunchRefused(flag, "empty command")
    prog = argv[0]
    if "/" in prog:
        path = Path(prog)
        if not path.exists():
            raise LaunchRefused(flag, f"{prog}: no such file")
        if path.is_dir() or not os.access(path, os.X_OK):
            raise LaunchRefused(flag, f"{prog}: not an executable file")
    elif shutil.which(prog) is None:
        raise LaunchRefused(flag, f"{prog}: command not found on PATH")
    return argv


def _zenoh_text(exc: BaseException) -> str:
    """A zenoh error without the Rust source locations it carries."""
    return re.sub(r"\s+at \S+\.rs:\d+\.?", "", str(exc)).strip()


def is_finalized(path: Path) -> bool:
    """True when ``path`` ends with the MCAP footer magic (the writer closed it)."""
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            if f.tell() < 2 * len(MCAP_MAGIC):
                return False
            f.seek(-len(MCAP_MAGIC), os.SEEK_END)
            return f.read() == MCAP_MAGIC
    except OSError:
        return False


# ---------------------------------------------------------------------- in-process
def launch_in_process(scenario, *, run: str, out: Path | BinaryIO,
                      on_status: Callable[[Any], None] | None = None, overwrite: bool = False) -> dict[str, Any]:
    """Run ``scenario`` in this process, recording with McapRecorder to ``out`` (a path, or
    a binary stream such as ``io.BytesIO``); return the ``CastResult.to_dict()``. Raises
    LaunchFailed (the file is still finalized). ``overwrite``: an existing ``out`` file is
    removed first (the caller checked it may be)."""
    from castsim.recorder.writer import McapRecorder
    from castsim.services.orchestrator.inprocess import run_in_process

    from castsim.recorder.errors import RecorderError
    from castsim.recorder.provenance import keep_configure_info, own_command_line, run_provenance
    from castsim.services.orchestrator.inprocess import build_adapters

    if overwrite and isinstance(out, Path) and out.exists():
        out.unlink()
    try:
        rec = McapRecorder(out, run=run)
    except RecorderError as exc:  # cannot create or start the file (disk full ...)
        raise LaunchFailed(str(exc), participant="recorder") from exc
    rec.update_provenance(run_provenance(scenario, command=own_command_line()))
    from castsim.services.analysis.metrics_stream import MetricsStream

    stream = MetricsStream(run)  # the metrics from what was written, as it is written
    rec.observe(stream.add)
    ended = "error"
    try:
        rec.add_scenario(scenario.source, scenario.name)

        def record(key: str, msg) -> None:
            rec.write_message(key, msg, publish_time_ns=time.time_ns())

        try:
            rod_a, line_a = build_adapters(scenario)  # their Configure info goes to the provenance
            result = run_in_process(scenario, run=run, record=record, on_status=on_status,
                                    rod_adapter=keep_configure_info(rod_a, "rod", rec.update_provenance),
                                    line_adapter=keep_configure_info(line_a, "line", rec.update_provenance))
            ended = "finish: completed"
        except Exception as exc:  # CouplingError, ParticipantFailed, solver errors
            ended = f"finish: failed: {exc}"
            where = exc.where() if isinstance(exc, SimulationError) else {}
            raise LaunchFailed(str(exc), **where, error_type=type(exc).__name__) from exc
    finally:
        # the same record the recording service leaves, so both kinds of file read alike
        rec.add_metadata("recording", {"messages": rec.message_count, "undecodable": rec.undecodable,
                                       "ended_by": ended, "mode": "in-process"})
        try:
            rec.close(ending=ended.removeprefix("finish: "))
        except RecorderError as exc:  # e.g. disk full: one line naming the file, exit 1
            raise LaunchFailed(str(exc), participant="recorder") from exc
    out_dict = result.to_dict()
    out_dict["recorded_metrics"] = stream.metrics()
    return out_dict


# ---------------------------------------------------------------------- processes
def _child_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CASTSIM_ZENOH_")}
    env.pop("CASTSIM_RUN", None)
    env["PYTHONUNBUFFERED"] = "1"
    return env


# bytes of a unix socket's path: sun_path holds 108 on Linux, 104 on macOS/BSD (with the NUL)
SUN_PATH_MAX = 107 if sys.platform.startswith("linux") else 103


def _socket_problem(path: Path) -> str | None:
    """Why ``path`` cannot be a socket of the embedded network, or None."""
    size = len(os.fsencode(path))
    if size > SUN_PATH_MAX:
        return f"is {size} bytes, longer than the {SUN_PATH_MAX} a unix socket allows"
    bad = sorted(set("?#,") & set(str(path)))  # zenoh's endpoint syntax; the CASTSIM_ZENOH_* lists
    return f"holds {' '.join(bad)}, which a zenoh endpoint cannot" if bad else None


def socket_dir(secret, names) -> tuple[Path, bool]:
    """A private (0700) directory for the sockets ``<name>.sock``: (it, made here). The
    secret's own when the launcher made it, else a new ``castsim-net-*`` under TMPDIR, else
    under /tmp when TMPDIR's paths are too long for a socket; `LaunchRefused` (TMPDIR) if none fits."""
    def fits(d: Path) -> str | None:
        return next((why for why in map(_socket_problem, (d / f"{n}.sock" for n in names)) if why), None)

    if secret.private_dir is not None and fits(secret.private_dir) is None:
        return secret.private_dir, False
    for parent in (None, "/tmp"):
        if parent is not None and not os.path.isdir(parent):
            continue
        d = Path(tempfile.mkdtemp(prefix="castsim-net-", dir=parent))   # mode 0700
        why = fits(d)
        if why is None:
            return d, True
        shutil.rmtree(d, ignore_errors=True)
    raise LaunchRefused("TMPDIR", f"no directory for the run's unix sockets: {str(d / names[-1])!r} {why}; "
                                  f"set TMPDIR to a short directory")


def _open_hub(socket_ep: str, listen: str | None = None, secret=None):
    """A peer session listening on the unix socket ``socket_ep`` (and on ``listen`` when
    given): (session, the endpoint to report: ``listen`` or ``socket_ep``). ``secret``
    (`castsim.protocol.auth.RunSecret`): required of every link."""
    from castsim.protocol.session import ZenohSettings, open_session

    try:
        return open_session(ZenohSettings(mode="peer", listen=(socket_ep,) + ((listen,) if listen else ()),
                                          **(secret.settings() if secret else {}))), listen or socket_ep
    except Exception as exc:
        if listen:
            raise LaunchRefused("--listen", f"cannot listen on {listen}: {_zenoh_text(exc)}") from None
        raise LaunchFailed(f"cannot open the Zenoh hub session on {socket_ep}: {_zenoh_text(exc)}") from None


def launch(scenario, *, run: str, out: Path, log_dir: Path,
           on_status: Callable[[Mapping[str, Any]], None] | None = None,
           timeout: float | None = None, listen: str | None = None,
           on_hub: Callable[[str], None] | None = None,
           network=None, rod_command: str | None = None,
           line_command: str | None = None, on_failure: str = "abort",
           max_restarts: int = 3, overwrite: bool = False) -> dict[str, Any]:
    """Run ``scenario`` as separate processes over Zenoh (see the module doc); return the
    orchestrator's summary (``CastResult.to_dict()``). Raises LaunchFailed.

    ``network`` (a `castsim.protocol.session.ZenohSettings`, e.g. client mode connecting to a
    router, TLS/auth included): the children join that network instead of the
    launcher's own peer hub (no hub is opened; ``listen``/``on_hub`` are unused).
    ``rod_command``/``line_command``: a third-party service's command line in place of the
    built-in one (the zenoh flags appended, CASTSIM_RUN / CASTSIM_ZENOH_* set).
    ``on_failure="restart"``: respawn a rod or line that dies, up to ``max_restarts``
    times (the orchestrator restores them from its last checkpoint). ``overwrite``: an
    existing ``out`` is removed just before the recorder starts (the caller checked it may be).

    Raises `LaunchRefused` (a SetupError) before any process starts for a bad ``listen``
    or a command that does not exist, LaunchFailed when the run fails. An orchestrator
    that stops reporting (frozen, e.g. SIGSTOP) for `stall_limit` s ends the run naming it."""
    if on_failure not in ("abort", "restart"):
        raise ValueError(f"on_failure = {on_failure!r}: must be abort or restart")
    if listen is not None and network is None:
        check_listen(listen)
    rod_argv = check_command(rod_command, "--rod-command") if rod_command is not None else None
    line_argv = check_command(line_command, "--line-command") if line_command is not None else None
    restart = on_failure == "restart"
    restart_args = ["--on-failure", "restart", "--max-restarts", str(int(max_restarts))] if restart else []
    # named after the scenario: the recorder takes the file's stem as the name until
    # the orchestrator's Configure supplies it
    scen_file = log_dir / (re.sub(r"[^A-Za-z0-9_.-]", "_", scenario.name)[:100] or "scenario")  # a file name <= 255 bytes
    scen_file = scen_file.with_name(scen_file.name + ".toml")
    from castsim import log_files
    log_files.check_dir(log_dir)  # refused (UnsafeFile, exit 2) before anything is written
    for name in ("recorder", "rod", "line", "orchestrator"):  # a planted link: refused before anything starts
        for suffix in (".log", ".pid"):
            log_files.check_new(log_dir / f"{name}{suffix}")
    log_files.write_new(scen_file, scenario.source)
    py = [sys.executable, "-m", "castsim"]
    rod_cmd = "rod" if scenario.rod["model"] == "fe" else "rigid-rod"
    argvs = {
        "recorder": py + ["record", "--out", str(out), "--scenario", str(scen_file)],
        "rod": rod_argv or py + [rod_cmd],
        "line": line_argv or py + ["line"],
        "orchestrator": py + ["orchestrator", str(scen_file), "--progress-json"] + restart_args,
    }
    secret = None
    net_dir: Path | None = None   # a private directory made here for the sockets (removed at the end)
    from castsim import stale_dirs
    stale_dirs.remove_stale()  # what a SIGKILLed launcher left (castsim-secret-*, castsim-run-*, castsim-net-*)
    if network is None:
        from castsim.protocol.auth import embedded_secret
        try:  # the per-run secret that closes the embedded network
            secret = embedded_secret()
            if secret.private_dir is not None:
                stale_dirs.mark(secret.private_dir)
        except (ValueError, OSError) as exc:
            if secret is not None:
                secret.cleanup()
            raise LaunchFailed(str(exc)) from None
        try:
            sock_dir, made = socket_dir(secret, ["hub", *argvs])
            net_dir = sock_dir if made else None
            if net_dir is not None:
                stale_dirs.mark(net_dir)
            socks = {name: f"unixsock-stream/{sock_dir / name}.sock" for name in ["hub", *argvs]}
            hub, endpoint = _open_hub(socks["hub"], listen, secret=secret)
        except BaseException:
            secret.cleanup()
            if net_dir is not None:
                shutil.rmtree(net_dir, ignore_errors=True)
            raise
        if on_hub is not None:
            on_hub(endpoint)
        zargs = {name: ["--run", run, "--mode", "peer", "--connect", socks["hub"], "--listen", socks[name]]
                 for name in argvs}
    else:
        hub = None
        _check_run_free(network, run)
        zargs = {name: ["--run", run] + network.to_args() for name in argvs}
    children = [ChildProcess(name, argv + zargs[name], log_dir / f"{name}.log", pid_path=log_dir / f"{name}.pid",
                             death_signal=signal.SIGKILL if name in ("rod", "line") else signal.SIGTERM)
                for name, argv in argvs.items()]
    orch = children[-1]
    env = _child_env()
    # the same settings in the environment, for services that read CASTSIM_* (flags win)
    env["CASTSIM_RUN"] = run
    # provenance (castsim.recorder.provenance): the command line and what runs rod and line
    from castsim.recorder.provenance import own_command_line
    env.update({"CASTSIM_COMMAND_LINE": own_command_line(), "CASTSIM_ROD_COMMAND": rod_command or "",
                "CASTSIM_LINE_COMMAND": line_command or ""})
    if network is None:
        env.update({"CASTSIM_ZENOH_MODE": "peer", "CASTSIM_ZENOH_CONNECT": socks["hub"]})
        env.update(secret.env())  # the secret file's name; its content never on a command line
    if network is not None and network.password is not None:
        env["CASTSIM_ZENOH_PASSWORD"] = network.password  # never on a command line
    # each child listens on its own socket (the same on a restart: zenoh takes over a dead
    # process's socket, its lock file being free)
    envs = {c.name: {**env, "CASTSIM_ZENOH_LISTEN": socks[c.name]} if network is None else env for c in children}
    lines: queue.SimpleQueue = queue.SimpleQueue()
    summary: dict[str, Any] | None = None
    error: dict[str, Any] | None = None
    start = time.monotonic()
    stall = stall_limit(scenario, restart)
    # before its first status the orchestrator waits for the tokens (its --wait-timeout,
    # 30 s) and configures three participants (a step_timeout each): silent that long at most
    start_stall = ORCH_WAIT + 3 * float(scenario.coupling.step_timeout) + stall
    try:
        if overwrite and out.exists():
            out.unlink()
        for c in children:
            try:
                c.start(envs[c.name], stdout=subprocess.PIPE if c is orch else None)
            except OSError as exc:  # e.g. a script without a #! line (checked commands exist)
                raise LaunchFailed(f"cannot start the {c.name} process {c.argv[0]}: {exc}",
                                   participant=c.name) from None

        def pump() -> None:
            assert orch.proc is not None and orch.proc.stdout is not None
            for raw in orch.proc.stdout:
                lines.put(raw)
            lines.put(None)

        threading.Thread(target=pump, name="orchestrator-stdout", daemon=True).start()
        dead: tuple[ChildProcess, float] | None = None
        respawned = 0
        summary_at: float | None = None
        last_status: tuple[float, Mapping[str, Any]] | None = None  # (when, what)
        eof = False
        while True:
            try:
                raw = lines.get(timeout=0.05)
            except queue.Empty:
                raw = b""
            if raw is None:
                eof = True
            elif raw:
                try:
                    obj = json.loads(raw)
                except ValueError:
                    obj = None
                if isinstance(obj, dict):
                    kind = obj.get("type")
                    if kind == "status":
                        last_status = (time.monotonic(), obj)
                        if on_status is not None:
                            on_status(obj)
                    elif kind == "summary":
                        summary = obj
                    elif kind == "error":
                        error = obj
            if eof and orch.proc.poll() is not None:
                break
            if error is not None and dead is None:
                dead = (orch, time.monotonic())  # it said why; let it exit on its own
            now = time.monotonic()
            if dead is None and summary is None:
                for c in children[:-1]:
                    if (restart and c.name in ("rod", "line") and c.returncode not in (None, 0)
                            and respawned < max_restarts):
                        respawned += 1
                        print(f"castsim run: the {c.name} process {c.describe_exit()}; starting it again "
                              f"(restart {respawned} of {max_restarts})", file=sys.stderr, flush=True)
                        c.write_log(f"\n--- castsim run: {c.describe_exit()}, restarted ---\n")
                        c.start(envs[c.name], append=True)
                        continue
                    # a crash or a kill; a clean exit (0) follows a Finish or a signal,
                    # which the orchestrator reports itself (lost liveliness)
                    if c.returncode not in (None, 0):
                        dead = (c, now)
                        break
            if summary is not None:
                summary_at = summary_at or now
                if now - summary_at > FINISH_WAIT:
                    break  # the orchestrator hangs on its way out: the result is in
            if dead is not None and now - dead[1] > REPORT_GRACE and orch.proc.poll() is None:
                if error is None:
                    break  # the orchestrator did not notice in time: end the run ourselves
                if now - dead[1] > REPORT_GRACE + TERM_GRACE:
                    break
            if (last_status is None and summary is None and error is None and dead is None
                    and now - start > start_stall and orch.proc.poll() is None):
                raise LaunchFailed(
                    f"the orchestrator did not start the run: no status for {now - start:.0f} s"
                    f"{_process_state(orch.pid)}; the run is ended", participant="orchestrator")
            if (last_status is not None and summary is None and error is None and dead is None
                    and now - last_status[0] > stall and orch.proc.poll() is None):
                st = last_status[1]
                raise LaunchFailed(
                    f"the orchestrator stopped reporting: no progress for {now - last_status[0]:.0f} s "
                    f"after window {st.get('window')} (t = {st.get('t')} s){_process_state(orch.pid)}; "
                    f"the run is ended", participant="orchestrator", window=st.get("window"), t=st.get("t"))
            if timeout is not None and now - start > timeout:
                raise LaunchFailed(f"no result after --timeout {timeout:g} s of wall time")
        if error is not None and error.get("participant") == "recorder":
            why = _recorder_error(children[0])  # e.g. disk full: the recorder's own line says it best
            if why:
                raise LaunchFailed(why, participant="recorder")
        if error is not None:
            raise LaunchFailed(str(error.get("message") or error), participant=error.get("participant"),
                               window=error.get("window"), t=error.get("t"), error_type=error.get("error"),
                               granted=error.get("granted"))
        if summary is None:
            if dead is not None and dead[0] is not orch:
                c = dead[0]
                why = _recorder_error(c) if c.name == "recorder" else None
                if why:
                    raise LaunchFailed(why, participant="recorder")
                raise LaunchFailed(f"the {c.name} process {c.describe_exit()} before the run "
                                   f"completed:\n{_indent(c.tail())}", participant=c.name)
            raise LaunchFailed(f"the orchestrator {orch.describe_exit()} without a result:\n"
                               f"{_indent(orch.tail())}", participant="orchestrator")
        if orch.returncode not in (0, None):
            raise LaunchFailed(f"the orchestrator {orch.describe_exit()} after its summary:\n"
                               f"{_indent(orch.tail())}", participant="orchestrator")
        # completed: the participants got Finish and exit on their own
        deadline = time.monotonic() + FINISH_WAIT
        for c in children:
            c.wait(max(0.0, deadline - time.monotonic()))
        rec = children[0]
        if rec.returncode != 0:
            raise LaunchFailed(f"the recorder {rec.describe_exit()} (file not finalized):\n"
                               f"{_indent(rec.tail())}", participant="recorder")
        for c in children[1:-1]:
            if c.returncode not in (0, None):
                raise LaunchFailed(f"the {c.name} process {c.describe_exit()} at the end of the run:\n"
                                   f"{_indent(c.tail())}", participant=c.name)
        return summary
    finally:
        stop_all(children[1:], TERM_GRACE)  # first what publishes: nothing more to record
        stop_all(children[:1], FINALIZE_GRACE)  # then the recorder, given time to finalize the file
        try:
            if hub is not None:
                hub.close()
        except Exception:
            pass
        if secret is not None:
            secret.cleanup()
        if net_dir is not None:
            shutil.rmtree(net_dir, ignore_errors=True)


def _check_run_free(network, run: str, timeout: float = 1.0) -> None:
    """Before any child starts on a shared network: `LaunchFailed` ("duplicate run id")
    when a session already holds a token of ``run`` (``castsim/<run>/@alive/*``), so a
    second run with the same id exits without its participants ever answering the first
    run's keys (the first run goes on untouched). Two runs started at the same instant
    both pass; then the orchestrators' own checks end both (docs/README-deploy.md)."""
    from castsim.protocol.session import open_session

    try:
        with open_session(network) as session:
            held = sorted({str(r.ok.key_expr) for r in session.liveliness().get(keys.alive_all(run), timeout=timeout)
                           if r.ok is not None})
    except ConnectionError as exc:
        raise LaunchFailed(str(exc)) from None
    if held:
        raise LaunchFailed(f"duplicate run id {run!r}: another run already holds {', '.join(held)} on this "
                           f"network; choose another --run (nothing was started)", participant="orchestrator")


STALL_MARGIN = 10.0     # s beyond the orchestrator's own timeouts before it counts as frozen
ORCH_WAIT = 30.0        # s the orchestrator waits for the participants' tokens (its --wait-timeout default)


def stall_limit(scenario, restart: bool = False) -> float:
    """Seconds without a status line from a running orchestrator after which it counts as
    frozen: two of its per-request timeouts (``coupling.step_timeout``; it reports a slow
    participant itself after one) plus `STALL_MARGIN`, plus its restart wait in restart mode."""
    from castsim.services.orchestrator.coupling import RESTART_TIMEOUT

    return 2 * float(scenario.coupling.step_timeout) + STALL_MARGIN + (RESTART_TIMEOUT if restart else 0.0)


def _process_state(pid: int | None) -> str:
    """", its process is stopped (SIGSTOP)" and the like, from /proc (Linux); "" elsewhere."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as f:
            state = f.read().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError, TypeError):
        return ""
    return {"T": ", its process is stopped (SIGSTOP)", "t": ", its process is stopped by a debugger",
            "D": ", its process is blocked in the kernel (state D)",
            "Z": ", its process has exited"}.get(state, "")


def _recorder_error(rec: ChildProcess, wait: float = 2.0) -> str | None:
    """The recorder's own "castsim record: error: ..." line (after it exited), or None."""
    if rec.proc is not None:
        try:
            rec.proc.wait(timeout=wait)
        except subprocess.TimeoutExpired:
            return None
    for ln in reversed(rec.tail(40).splitlines()):
        if ln.startswith("castsim record: error: "):
            return ln[len("castsim record: error: "):]
    return None


def _indent(text: str) -> str:
    return "\n".join("    | " + ln for ln in text.splitlines()) if text else "    | (empty log)"
