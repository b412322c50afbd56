"""`castsim.services.process`: one child-process class — start, log and pid files, the
"exited with code N" / "killed by SIGx" wording, stop (SIGTERM, SIGKILL after the grace),
process groups, and children that die with their parent (Linux PDEATHSIG), also when
the thread that asked for the child has ended. Real processes, each one stopped."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from castsim.services.process import PDEATHSIG, ChildProcess, describe_returncode, stop_all
from proc_helpers import wait_exited

PY = sys.executable


def _wait_for(path: Path, timeout: float = 10.0) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and path.read_text().strip():
            return path.read_text()
        time.sleep(0.02)
    raise AssertionError(f"{path} never appeared")


def test_describe_returncode():
    assert describe_returncode(None) == "still running"
    assert describe_returncode(0) == "exited with code 0"
    assert describe_returncode(3) == "exited with code 3"
    assert describe_returncode(-signal.SIGKILL) == "killed by SIGKILL"
    assert describe_returncode(-signal.SIGTERM) == "killed by SIGTERM"
    assert describe_returncode(-200) == "killed by signal 200"


def test_log_pid_exit_code_and_append(tmp_path):
    log, pid = tmp_path / "c.log", tmp_path / "c.pid"
    c = ChildProcess("c", [PY, "-c", "import sys; print('out'); print('err', file=sys.stderr); sys.exit(3)"],
                     log, pid_path=pid)
    c.start()
    assert c.wait(30) == 3
    assert int(pid.read_text()) == c.pid
    assert c.describe_exit() == "exited with code 3"
    assert set(c.tail().splitlines()) == {"out", "err"}
    c.write_log("--- restarted ---\n")
    c.start(append=True)
    c.wait(30)
    c.close()
    assert log.read_text().count("out") == 2 and "--- restarted ---" in log.read_text()
    assert c.tail(1) in ("out", "err")


def test_stop_sigterm_then_sigkill_after_the_grace(tmp_path):
    polite = ChildProcess("polite", [PY, "-c", "import time; time.sleep(60)"], tmp_path / "p.log").start()
    stubborn = ChildProcess("stubborn", [PY, "-c", textwrap.dedent("""
        import signal, sys, time
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        print('ready', flush=True)
        time.sleep(60)""")], tmp_path / "s.log").start()
    _wait_for(tmp_path / "s.log")
    t0 = time.monotonic()
    stop_all([polite, stubborn], grace=1.0)
    took = time.monotonic() - t0
    assert polite.describe_exit() == "killed by SIGTERM"
    assert stubborn.describe_exit() == "killed by SIGKILL"
    assert 0.9 <= took < 10, took  # one deadline for both
    assert polite.log is None and stubborn.log is None  # logs closed


def test_stop_of_a_stopped_child_lets_it_handle_sigterm(tmp_path):
    """A SIGSTOPped child gets SIGCONT with its SIGTERM, so it can still clean up."""
    c = ChildProcess("c", [PY, "-c", textwrap.dedent("""
        import signal, sys, time
        signal.signal(signal.SIGTERM, lambda *a: (print('clean exit', flush=True), sys.exit(0)))
        print('ready', flush=True)
        time.sleep(60)""")], tmp_path / "c.log").start()
    _wait_for(tmp_path / "c.log")
    os.kill(c.pid, signal.SIGSTOP)
    assert c.stop(grace=5.0) == 0
    assert "clean exit" in (tmp_path / "c.log").read_text()


def test_own_group_stop_reaps_what_the_child_started(tmp_path):
    inner = tmp_path / "inner.pid"
    c = ChildProcess("wrapper", [PY, "-c", textwrap.dedent(f"""
        import subprocess, sys, time
        p = subprocess.Popen([sys.executable, '-c', 'import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); time.sleep(60)'])
        open({str(inner)!r}, 'w').write(str(p.pid))
        time.sleep(60)""")], tmp_path / "w.log", own_group=True).start()
    grandchild = int(_wait_for(inner))
    c.stop(grace=1.0)
    assert c.returncode is not None
    assert wait_exited(grandchild, 5.0), "the group's other process survived"


def test_a_command_that_does_not_exist_raises_and_closes_its_log(tmp_path):
    c = ChildProcess("x", [str(tmp_path / "nonexistent")], tmp_path / "x.log")
    with pytest.raises(FileNotFoundError):
        c.start()
    assert c.log is None and c.proc is None and c.describe_exit() == "still running"


@pytest.mark.skipif(not PDEATHSIG, reason="PR_SET_PDEATHSIG is Linux only")
def test_a_child_started_from_a_short_lived_thread_outlives_that_thread(tmp_path):
    """PDEATHSIG fires when the forking *thread* exits: children are forked by a spawner
    thread that lives as long as the process, so a worker thread ending changes nothing."""
    box = []
    t = threading.Thread(target=lambda: box.append(
        ChildProcess("c", [PY, "-c", "import time; time.sleep(60)"], tmp_path / "c.log").start()))
    t.start()
    t.join()
    c = box[0]
    try:
        time.sleep(1.0)
        assert c.returncode is None, f"the child {c.describe_exit()} when its starting thread ended"
    finally:
        c.stop(grace=1.0)
    assert c.describe_exit() == "killed by SIGTERM"


@pytest.mark.skipif(not PDEATHSIG, reason="PR_SET_PDEATHSIG is Linux only")
@pytest.mark.parametrize("from_thread", [False, True])
def test_children_die_with_a_sigkilled_parent(tmp_path, from_thread):
    """A parent SIGKILLed (no cleanup can run) takes its children along: they get SIGTERM."""
    pids = tmp_path / "pids"
    script = textwrap.dedent(f"""
        import sys, threading, time
        from pathlib import Path
        from castsim.services.process import ChildProcess
        kids = []
        def start():
            for i in range(2):
                kids.append(ChildProcess(f"k{{i}}", [sys.executable, "-c", "import time; time.sleep(120)"],
                                         Path({str(tmp_path)!r}) / f"k{{i}}.log").start())
        if {from_thread!r}:
            t = threading.Thread(target=start); t.start(); t.join()
        else:
            start()
        Path({str(pids)!r}).write_text(" ".join(str(k.pid) for k in kids))
        time.sleep(120)
    """)
    parent = subprocess.Popen([PY, "-c", script], start_new_session=True)
    try:
        kids = [int(p) for p in _wait_for(pids, 30).split()]
        time.sleep(0.3)
        for k in kids:
            assert not wait_exited(k, 0.0), "a child died before its parent"
        parent.kill()
        parent.wait(10)
        for k in kids:
            assert wait_exited(k, 5.0), f"child {k} outlived its SIGKILLed parent"
    finally:
        try:
            os.killpg(parent.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        parent.wait(10)


@pytest.mark.skipif(not PDEATHSIG, reason="PR_SET_PDEATHSIG is Linux only")
def test_a_child_given_sigkill_as_death_signal_dies_even_if_it_ignores_sigterm(tmp_path):
    """``death_signal=SIGKILL`` (the launcher's rod and line): the child goes with its parent
    although it ignores SIGTERM; with the default SIGTERM the same child stays."""
    pids = tmp_path / "pids"
    deaf = "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); time.sleep(120)"
    script = textwrap.dedent(f"""
        import signal, sys, time
        from pathlib import Path
        from castsim.services.process import ChildProcess
        kill = ChildProcess("kill", [sys.executable, "-c", {deaf!r}], death_signal=signal.SIGKILL).start()
        term = ChildProcess("term", [sys.executable, "-c", {deaf!r}]).start()
        Path({str(pids)!r}).write_text(f"{{kill.pid}} {{term.pid}}")
        time.sleep(120)
    """)
    parent = subprocess.Popen([PY, "-c", script], start_new_session=True)
    kill = term = None
    try:
        kill, term = (int(p) for p in _wait_for(pids, 30).split())
        time.sleep(0.5)  # both have set SIG_IGN by now (the deaf child's first statement)
        parent.kill()
        parent.wait(10)
        assert wait_exited(kill, 5.0), "the SIGKILL-on-parent-death child outlived its parent"
        assert not wait_exited(term, 0.5), "a child ignoring SIGTERM went with the default death signal"
    finally:
        for pid in (kill, term):
            if pid is not None:
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
        try:
            os.killpg(parent.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        parent.wait(10)


def test_a_participant_stuck_after_a_stop_signal_exits_1_with_its_tracebacks():
    """`stop_grace.exit_if_stuck` (participants and the recorder): a process whose stop does not complete within the grace
    is ended from faulthandler's thread, exit 1, every thread's traceback on stderr."""
    script = textwrap.dedent("""
        import signal, sys, time
        from castsim.services.stop_grace import exit_if_stuck
        signal.signal(signal.SIGTERM, lambda *_: exit_if_stuck(0.5))
        print("ready", flush=True)
        while True:  # a stop that never completes
            time.sleep(0.05)
    """)
    p = subprocess.Popen([PY, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "ready"
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=30)
        assert p.returncode == 1
        assert "Timeout" in err and "most recent call first" in err, err
    finally:
        p.kill()
        p.wait(10)
