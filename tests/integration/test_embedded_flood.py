"""Another local user cannot flood a default run's network (issue 20 item 5).

The attack that stopped every embedded run while it listened on loopback TCP ports: a
second user opens many idle connections to each listener. Now the run listens on unix
sockets only (the hub and each child, in the run's private 0700 directory). A user
created by this test (useradd; removed after) is handed every socket path the run's
processes listen on (found through /proc, as any user could read them from
/proc/net/unix) and every TCP port they listen on (there must be none), and tries to hold
150 idle connections on each, over and over, for the whole run. Every attempt fails with
EACCES (the directory lets no other user through; ENOENT once the run has removed it),
and the run completes with its result.
"""
from __future__ import annotations

import json
import os
import pwd
import re
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from run_sockets import tcp_listeners, unix_listeners, wait_while_running as _wait

pytestmark = [pytest.mark.timeout(240),
              pytest.mark.skipif(not Path("/proc/net/unix").exists(), reason="needs Linux /proc")]

CHILDREN = ("recorder", "rod", "line", "orchestrator")
IDLE = 150   # idle connections per listener, as in the attack

# Runs as root only until it drops to the test's user (so no interpreter of root's needs to
# be executable by that user); then, until its stdin closes, tries to hold IDLE idle
# connections on every target and counts each attempt's outcome (errno name or
# "connected"). Prints "ready" once every target had IDLE attempts, the counts at the end.
FLOODER = r'''
import errno, json, os, socket, sys, threading, time
uid, gid, per = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
targets = json.loads(sys.argv[4])
os.setgroups([]); os.setgid(gid); os.setuid(uid)
try:
    os.setuid(0)
    sys.exit("the flooder could become root again")
except PermissionError:
    pass
stop = threading.Event()
threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
held, counts, ready = [], {}, False
while not stop.is_set():
    for kind, addr in targets:
        c = counts.setdefault(f"{kind}:{addr}", {})
        if c.get("connected", 0) >= per:
            continue
        s = socket.socket(socket.AF_UNIX if kind == "unix" else socket.AF_INET, socket.SOCK_STREAM)
        try:
            s.connect(addr if kind == "unix" else ("127.0.0.1", addr))
            held.append(s)
            what = "connected"
        except OSError as exc:
            s.close()
            what = errno.errorcode.get(exc.errno, str(exc.errno))
        c[what] = c.get(what, 0) + 1
    if not ready and all(sum(c.values()) >= per for c in counts.values()):
        ready = True
        print("ready", flush=True)
    time.sleep(0.002)
print(json.dumps({"uid": os.getuid(), "counts": counts}), flush=True)
'''


@pytest.fixture
def other_user():
    """A local user created for the test (no home, no login shell), removed after."""
    if os.geteuid() != 0:
        pytest.skip("needs root: the flood comes from a second local user the test creates with useradd")
    if shutil.which("useradd") is None or shutil.which("userdel") is None:
        pytest.skip("needs useradd/userdel to create the second local user")
    name = f"csflood{os.getpid()}"
    made = subprocess.run(["useradd", "--system", "--no-create-home", "--shell", "/usr/sbin/nologin", name],
                          capture_output=True, text=True)
    if made.returncode != 0:
        pytest.skip(f"useradd {name} failed: {made.stderr.strip()}")
    try:
        yield pwd.getpwnam(name)
    finally:
        subprocess.run(["userdel", name], capture_output=True)


def test_another_users_idle_connection_flood_cannot_reach_or_stop_a_run(castsim, tmp_path, other_user):
    logs = tmp_path / "logs"
    p = castsim.start("run", "rigid-paper", "--duration", "6", "--logs", str(logs), "--json", "--quiet",
                      "--out", "flood.mcap")
    flooder = None
    try:
        pids = _wait(lambda: ({n: int((logs / f"{n}.pid").read_text()) for n in CHILDREN}
                              if all((logs / f"{n}.pid").is_file() for n in CHILDREN) else None),
                     60, "the children", p)
        procs = {"hub": p.pid, **pids}
        socks = _wait(lambda: ({n: unix_listeners(pid) for n, pid in procs.items()}
                               if all(unix_listeners(pid) for pid in procs.values()) else None),
                      60, "every process listening", p)
        paths = sorted(set().union(*socks.values()))
        assert len(paths) == 5 and not any(s.startswith("@") for s in paths), socks  # hub + 4, none abstract
        # the whole network in one private directory of the run's user
        (folder,) = {Path(s).parent for s in paths}
        st = folder.stat()
        assert stat.S_IMODE(st.st_mode) == 0o700 and st.st_uid == os.getuid(), oct(st.st_mode)
        tcp = {n: tcp_listeners(pid) for n, pid in procs.items()}
        assert not any(tcp.values()), f"the run listens on TCP: {tcp}"

        targets = [("unix", s) for s in paths] + [("tcp", port) for ports in tcp.values() for _, port in ports]
        flooder = subprocess.Popen([sys.executable, "-I", "-c", FLOODER, str(other_user.pw_uid),
                                    str(other_user.pw_gid), str(IDLE), json.dumps(targets)],
                                   cwd="/", stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE, text=True)
        assert flooder.stdout.readline().strip() == "ready", flooder.communicate(timeout=10)[1][-2000:]
        assert p.poll() is None, "the flood must reach every listener while the run goes on"

        out, err = p.communicate(timeout=180)
        report, ferr = flooder.communicate(input="", timeout=30)   # stdin closed: it stops and reports
    finally:
        for proc in (flooder, p):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
    assert flooder.returncode == 0, ferr[-2000:]
    flood = json.loads(report)
    assert flood["uid"] == other_user.pw_uid
    for target, counts in flood["counts"].items():
        # not one link; ENOENT only once the run has removed its directory, at its end
        assert set(counts) <= {"EACCES", "ENOENT"} and counts["EACCES"] >= IDLE, (target, counts)

    assert p.returncode == 0, err[-3000:]
    doc = json.loads(out)
    assert doc["ok"] and doc["windows"] == 6000, doc
    assert not folder.exists()   # removed with the run


def test_a_tmpdir_too_long_for_a_socket_path_still_runs(castsim, tmp_path):
    """A socket's path holds at most 107 bytes: under a longer TMPDIR the run's sockets go
    in a private directory under /tmp instead (removed at the end); nothing is left in either."""
    tmpdir = tmp_path / ("t" * max(1, 110 - len(str(tmp_path))))
    tmpdir.mkdir()
    code, out, err = castsim.run("run", "rigid-paper", "--duration", "0.05", "--json", "--out", "long.mcap",
                                 env={"TMPDIR": str(tmpdir)}, timeout=120)
    assert code == 0, err[-3000:]
    assert json.loads(out)["ok"]
    hub = re.search(r"zenoh hub unixsock-stream/(\S+)", err)
    assert hub and hub[1].startswith("/tmp/castsim-net-") and len(hub[1]) <= 107, err
    assert not Path(hub[1]).parent.exists() and not any(tmpdir.iterdir())
