"""``castsim run --logs DIR`` does not follow another user's links (issue 20, item 7).

A second local user, created by the test (``useradd``; removed after), plants symbolic
links in a shared sticky directory (like /tmp) under the names a run writes there
(``recorder.log``, ``orchestrator.pid``, the scenario's ``rigid.toml``), pointing at a
root-only file. The run used to overwrite that file; now it refuses the link before any
process starts (exit 2, one line naming the file) and the file is unchanged. A directory
the user owns, a world-writable one without the sticky bit and the user's symlink to a
directory are refused too; the same shared directory without the links runs (exit 0).
Needs root (useradd, a second user); skipped otherwise.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import uuid
from pathlib import Path

import pytest

PY = [sys.executable, "-m", "castsim"]
REPO = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.skipif(
    not hasattr(os, "geteuid") or os.geteuid() != 0 or not shutil.which("useradd") or not shutil.which("runuser"),
    reason="needs root with useradd/runuser: the attack is a second local user's")


@pytest.fixture
def intruder():
    """A local user created for the test: (name, uid); removed with its files after."""
    name = f"csi20-{uuid.uuid4().hex[:8]}"
    subprocess.run(["useradd", "--no-create-home", "--shell", "/usr/sbin/nologin", name], check=True,
                   capture_output=True)
    try:
        import pwd

        yield name, pwd.getpwnam(name).pw_uid
    finally:
        subprocess.run(["userdel", name], capture_output=True)


@pytest.fixture
def shared():
    """A directory the intruder can reach: /tmp/<private 0755>/shared (1777, root's, like /tmp)."""
    base = Path(tempfile.mkdtemp(prefix="castsim-test-logs-"))
    os.chmod(base, 0o755)
    d = base / "shared"
    d.mkdir()
    os.chmod(d, 0o1777)
    try:
        yield d
    finally:
        shutil.rmtree(base, ignore_errors=True)


def _as(user: str, *argv: str) -> None:
    subprocess.run(["runuser", "-u", user, "--", *argv], check=True, capture_output=True, timeout=30)


def _run(logs: Path, out: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CASTSIM_")}
    return subprocess.run(PY + ["run", "rigid", "--duration", "0.02", "--logs", str(logs), "-o", str(out), "--quiet"],
                          capture_output=True, text=True, timeout=timeout, cwd=REPO, env=env)


def _refused(p: subprocess.CompletedProcess, *words: str) -> None:
    assert p.returncode == 2, (p.returncode, p.stderr[-3000:])
    assert "Traceback" not in p.stderr, p.stderr[-3000:]
    errors = [ln for ln in p.stderr.splitlines() if "error:" in ln]
    assert len(errors) == 1, p.stderr
    for w in words:
        assert w in errors[0], (w, errors[0])


@pytest.mark.parametrize("planted", ["recorder.log", "orchestrator.pid", "rigid.toml"])
def test_a_link_planted_by_another_user_is_refused_and_the_target_untouched(planted, intruder, shared, tmp_path):
    user, _uid = intruder
    victim = shared.parent / "root-only"
    victim.write_text("root's own\n")
    os.chmod(victim, 0o600)
    _as(user, "ln", "-s", str(victim), str(shared / planted))
    assert (shared / planted).is_symlink() and os.lstat(shared / planted).st_uid == _uid   # the attack is set
    out = tmp_path / "c.mcap"
    _refused(_run(shared, out), str(shared / planted), "symbolic link")
    assert victim.read_text() == "root's own\n" and os.stat(victim).st_mode & 0o777 == 0o600
    assert not out.exists(), "a process ran"
    assert (shared / planted).is_symlink()   # left as it was, not followed, not removed


def test_the_same_shared_directory_without_links_runs(intruder, shared, tmp_path):
    p = _run(shared, tmp_path / "ok.mcap")
    assert p.returncode == 0, p.stderr[-3000:]
    assert (shared / "recorder.log").is_file() and not (shared / "recorder.log").is_symlink()
    assert os.stat(shared / "recorder.log").st_mode & 0o077 == 0   # the logs are private


def test_a_directory_another_user_owns_or_others_can_write_is_refused(intruder, shared, tmp_path):
    user, uid = intruder
    theirs = shared / "theirs"
    _as(user, "mkdir", "-m", "0755", str(theirs))
    _refused(_run(theirs, tmp_path / "a.mcap"), str(theirs), "owned by another user")
    open_dir = shared.parent / "open"
    open_dir.mkdir()
    os.chmod(open_dir, 0o777)   # no sticky bit: anyone may plant and replace files
    _refused(_run(open_dir, tmp_path / "b.mcap"), str(open_dir), "writable by other users")
    link = shared / "logs"
    _as(user, "ln", "-s", str(shared.parent / "root-dir"), str(link))
    (shared.parent / "root-dir").mkdir()
    _refused(_run(link, tmp_path / "c.mcap"), str(link), "symbolic link of another user")
    assert list((shared.parent / "root-dir").iterdir()) == [] and list(open_dir.iterdir()) == []
    assert not any((tmp_path / n).exists() for n in ("a.mcap", "b.mcap", "c.mcap"))
