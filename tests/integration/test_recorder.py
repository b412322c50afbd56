"""The recording service as a real process on loopback (`python -m castsim.recorder`), fed by
this test's own Zenoh session, ended by a Finish query or by SIGTERM."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from castsim.protocol import codec, keys
from castsim.protocol.messages import Ack, Configure, ErrorReply, Finish, Step
from castsim.recorder.reader import Recording
from castsim.recorder.synthetic import fake_cast

pytestmark = pytest.mark.timeout(60)

SCENARIO = 'name = "loopback"\n[line]\nlength = 10.0\n'


PYTHON_M_RECORDER = [sys.executable, "-m", "recorder"]
CASTSIM_RECORD = [sys.executable, "-m", "castsim", "record"]  # = the `castsim record` console script


def start_recorder(spawn, hub, run, out, *extra, command=PYTHON_M_RECORDER):
    proc = spawn([*command, "--run", run, "--out", str(out), *hub.args(), *extra], name="recorder")
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"recorder exited with {proc.poll()}:\n{proc.log()}")
        if list(hub.session.liveliness().get(keys.alive(run, "recorder"), timeout=0.5)):
            return proc
        time.sleep(0.05)
    pytest.fail(f"recorder liveliness token never appeared:\n{proc.log()}")


def ask(session, run, msg, timeout=5.0):
    replies = list(session.get(keys.ctl(run, "recorder"), payload=codec.encode(msg), timeout=timeout))
    assert len(replies) == 1
    return codec.decode(replies[0].ok.payload.to_bytes())


def publish_cast(session, run, windows, bad_at=None):
    """Put a fake cast; returns {key: [payload, ...]} in publication order."""
    sent: dict[str, list[bytes]] = {}
    for i, (suffix, msg) in enumerate(fake_cast(windows=windows, shape_every=5, iterations=1)):
        key = f"castsim/{run}/{suffix}"
        data = codec.encode(msg)
        if i == bad_at:
            data = b"\x92\x01\xc1 malformed"  # not a castsim message
        session.put(key, data, congestion_control=zenoh.CongestionControl.BLOCK)
        sent.setdefault(key, []).append(data)
    return sent


def test_record_configure_malformed_finish(spawn, zenoh_hub, run_name, tmp_path):
    out = tmp_path / "rec.mcap"
    proc = start_recorder(spawn, zenoh_hub, run_name, out)
    s = zenoh_hub.session
    ack = ask(s, run_name, Configure(run=run_name, participant="recorder", t0=0.0, window=1e-3,
                                     section={"toml": SCENARIO, "name": "loopback"}, common={}))
    assert isinstance(ack, Ack) and ack.request == "configure"
    # a control message the recorder does not do, and a payload that is not a message
    err = ask(s, run_name, Step(window=0, iteration=0, t0=0.0, dt=1e-3))
    assert isinstance(err, ErrorReply) and err.participant == "recorder"
    bad = list(s.get(keys.ctl(run_name, "recorder"), payload=b"\xc1", timeout=5.0))
    err = codec.decode(bad[0].ok.payload.to_bytes())
    assert isinstance(err, ErrorReply) and err.code == "decode"
    err = ask(s, run_name, Configure(run=run_name, participant="recorder", t0=0.0, window=1e-3,
                                     section={"toml": 42}, common={}))
    assert isinstance(err, ErrorReply) and err.field == "Configure.section.toml"

    sent = publish_cast(s, run_name, windows=40, bad_at=57)  # the malformed one mid-recording
    total = sum(len(v) for v in sent.values())
    ack = ask(s, run_name, Finish())
    assert isinstance(ack, Ack) and ack.request == "finish"
    assert ack.info["messages"] == total and ack.info["undecodable"] == 1
    assert ack.info["path"] == str(out)
    assert proc.wait(10) == 0

    rec = Recording.open(out)
    assert rec.finalized
    assert rec.keys() == sorted(sent)
    for key, payloads in sent.items():
        assert [m.data for m in rec.raw(key)] == payloads  # verbatim, in order, nothing lost
    assert sum(rec.undecodable(k) for k in rec.keys()) == 1
    assert rec.scenario_toml == SCENARIO and rec.scenario_name == "loopback"
    assert rec.metadata["castsim"]["run"] == run_name
    assert rec.metadata["recording"]["ended_by"].startswith("finish")
    assert rec.tip()["t"][-1] == pytest.approx(0.040)

    # castsim inspect on the result names the channels and their counts
    res = subprocess.run([sys.executable, "-m", "recorder", "inspect", str(out)],
                         capture_output=True, text=True, timeout=30)
    assert res.returncode == 0, res.stderr
    for key, payloads in sent.items():
        row = next(ln for ln in res.stdout.splitlines() if ln.strip().startswith(key + " "))
        assert int(row.split()[2]) == len(payloads)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP])
def test_signal_finalizes(spawn, zenoh_hub, run_name, tmp_path, sig):
    out = tmp_path / "term.mcap"
    scen = tmp_path / "loopback.toml"
    scen.write_text(SCENARIO)
    proc = start_recorder(spawn, zenoh_hub, run_name, out, "--scenario", str(scen), "--compression", "lz4",
                          "--flush-interval", "0.2", command=CASTSIM_RECORD)
    sent = publish_cast(zenoh_hub.session, run_name, windows=20)
    total = sum(len(v) for v in sent.values())
    # wait until the recorder has written everything (chunks are closed every 0.2 s)
    deadline = time.monotonic() + 30.0  # ends as soon as all is written
    while time.monotonic() < deadline:
        try:
            if Recording.open(out).message_count >= total:
                break
        except Exception:  # noqa: BLE001 - file still being written
            pass
        time.sleep(0.1)
    proc.signal(sig)
    assert proc.wait(10) == 0, proc.log()
    rec = Recording.open(out)
    assert rec.finalized and rec.message_count == total
    assert rec.scenario_toml == SCENARIO and rec.scenario_name == "loopback"
    assert rec.metadata["recording"]["ended_by"] == "signal"
    # its liveliness token is gone
    assert not list(zenoh_hub.session.liveliness().get(keys.alive(run_name, "recorder"), timeout=1.0))


# ----------------------------------------------------------- the recorder never dies on input
def odd_sample(t: float = 1e11) -> bytes:
    """About 40 bytes of msgpack: a map with a type and a time that no log time can hold."""
    import msgpack

    data = msgpack.packb({"v": 1, "type": "tip_kinematics", "t": t, "window": 3})
    assert 30 <= len(data) <= 48
    return data


def test_odd_sample_does_not_destroy_the_recording(spawn, zenoh_hub, run_name, tmp_path):
    out = tmp_path / "odd.mcap"
    proc = start_recorder(spawn, zenoh_hub, run_name, out)
    s = zenoh_hub.session
    first = publish_cast(s, run_name, windows=10)
    odd = {f"castsim/{run_name}/odd/x": [odd_sample(1e11), odd_sample(float("inf")), odd_sample(-1e300)],
           f"castsim/{run_name}/rod/tip": []}
    for key, payloads in odd.items():
        for p in payloads:
            s.put(key, p, congestion_control=zenoh.CongestionControl.BLOCK)
    second = publish_cast(s, run_name, windows=10)
    ack = ask(s, run_name, Finish())
    assert isinstance(ack, Ack), ack
    assert proc.poll() is not None or proc.wait(10) == 0
    assert proc.wait(10) == 0, proc.log()
    # t = 1e11 and inf: not a log time (recorded at the latest sim time, counted);
    # t = -1e300 is a finite time before 0: clamped to 0 as every negative time
    assert ack.info["odd_times"] == 2 and ack.info["rejected"] == 0
    rec = Recording.open(out)
    assert rec.finalized and rec.recovery is None
    total = sum(map(len, first.values())) + sum(map(len, second.values())) + 3
    assert rec.message_count == total == ack.info["messages"]
    assert [m.data for m in rec.raw(f"castsim/{run_name}/odd/x")] == odd[f"castsim/{run_name}/odd/x"]
    times = [m.log_time_ns for m in rec.raw(f"castsim/{run_name}/odd/x")]
    assert times[0] == times[1] == round(0.010 * 1e9) and times[2] == 0  # the latest sim time then
    assert rec.metadata["recording"]["odd_times"] == "2"
    # the cast after the odd samples is recorded whole, with its own times
    assert rec.tip()["t"][-1] == pytest.approx(0.010)
    assert len(rec.raw(f"castsim/{run_name}/rod/tip")) == 20


# ----------------------------------------------------------------------- disk full
@pytest.fixture
def tmpfs(tmp_path):
    """``tmpfs(size)``: a mounted tmpfs of that size (needs root and mount); unmounted afterwards."""
    mounted = []
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")

    def make(size: str) -> Path:
        mnt = tmp_path / f"small{len(mounted)}"
        mnt.mkdir()
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mnt)],
                           capture_output=True, text=True)
        if r.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
        mounted.append(mnt)
        return mnt

    try:
        yield make
    finally:
        for mnt in mounted:
            subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


@pytest.fixture
def small_tmpfs(tmpfs):
    return tmpfs("512k")


def test_disk_full_is_one_clear_line_and_the_file_is_recoverable(spawn, zenoh_hub, run_name, tmp_path,
                                                                  small_tmpfs):
    import numpy as np

    from castsim.protocol.messages import Shape

    out = small_tmpfs / "full.mcap"
    proc = start_recorder(spawn, zenoh_hub, run_name, out, "--compression", "none", "--flush-interval", "0.05")
    s = zenoh_hub.session
    key = f"castsim/{run_name}/line/shape"
    rng = np.random.default_rng(1)
    sent = 0
    deadline = time.monotonic() + 30
    while proc.poll() is None and time.monotonic() < deadline:
        shape = Shape(body="line", window=sent, t=1e-3 * (sent + 1), positions=rng.standard_normal((1000, 2)))
        s.put(key, codec.encode(shape), congestion_control=zenoh.CongestionControl.BLOCK)
        sent += 1
        time.sleep(0.002)
    assert proc.wait(10) == 1, proc.log()
    lines = [ln for ln in proc.log().splitlines() if "castsim record: error" in ln]
    assert len(lines) == 1 and "Traceback" not in proc.log()
    assert str(out) in lines[0] and "no space left" in lines[0]
    # what was written before is recoverable, outside the full disk
    fixed = tmp_path / "fixed.mcap"
    r = subprocess.run([*CASTSIM_RECORD[:-1], "recover", str(out), str(fixed)], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    rec = Recording.open(fixed)
    assert rec.finalized and 0 < rec.count(key) < sent  # how many chunks were closed before the disk filled: load decides
    assert [m.window for m in rec.messages(key)] == list(range(rec.count(key)))  # a prefix, in order


# --------------------------------------------------------------------- bounded memory
def peak_rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    raise AssertionError("no VmHWM")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_queue_is_bounded_with_back_pressure(spawn, zenoh_hub, run_name, tmp_path):
    out = tmp_path / "bulk.mcap"
    proc = start_recorder(spawn, zenoh_hub, run_name, out, "--compression", "none", "--queue-bytes", str(8 << 20))
    s = zenoh_hub.session
    blob = b"\xc1" * 100_000
    peak = [0.0]
    stop = [False]

    def watch():
        while not stop[0]:
            try:
                peak[0] = max(peak[0], peak_rss_mb(proc.pid))
            except (OSError, AssertionError):
                return
            time.sleep(0.01)

    import threading

    w = threading.Thread(target=watch, daemon=True)
    w.start()
    with s.declare_publisher(f"castsim/{run_name}/bulk/x", congestion_control=zenoh.CongestionControl.BLOCK) as pub:
        t0 = time.monotonic()
        for _ in range(3000):
            pub.put(blob)
        took = time.monotonic() - t0
    ack = ask(s, run_name, Finish(), timeout=60)
    stop[0] = True
    w.join(2)
    assert proc.wait(30) == 0, proc.log()
    assert ack.info["messages"] == 3000  # back-pressure, not loss
    print(f"3000 x 100 kB in {took:.2f} s: recorder peak RSS {peak[0]:.0f} MB (queue bound 8 MiB)")
    # 300 MB went through; an unbounded queue peaked near that (293 MB measured)
    assert peak[0] < 150, peak[0]


@pytest.mark.parametrize("mode", ["zenoh", "in-process"])
def test_castsim_run_on_a_full_disk(tmpfs, tmp_path, mode):
    mnt = tmpfs("48k")
    out = mnt / "cast.mcap"
    env = {k: v for k, v in os.environ.items() if not k.startswith("CASTSIM_")}
    argv = [sys.executable, "-m", "castsim", "run", "rigid-paper", "--duration", "1.0", "--out", str(out), "--quiet"]
    r = subprocess.run(argv + (["--in-process"] if mode == "in-process" else []), capture_output=True,
                       text=True, timeout=120, env=env, cwd=tmp_path)
    assert r.returncode == 1, r.stderr
    first = r.stderr.strip().splitlines()[0]
    assert first.startswith("castsim run: error: cannot write") and str(out) in first
    assert "no space left" in first and "Traceback" not in r.stderr


def test_configure_provenance_is_validated_and_recorded(spawn, zenoh_hub, run_name, tmp_path):
    out = tmp_path / "prov.mcap"
    proc = start_recorder(spawn, zenoh_hub, run_name, out)
    s = zenoh_hub.session

    def configure(p):
        return ask(s, run_name, Configure(run=run_name, participant="recorder", t0=0.0, window=1e-3,
                                          section={"toml": SCENARIO, "name": "loopback", "provenance": p},
                                          common={}))

    for bad in (42, {"rod": {"nested": 1}}, {f"k{i}": "v" for i in range(100)}):
        err = configure(bad)
        assert isinstance(err, ErrorReply) and err.code == "validation"
        assert err.field == "Configure.section.provenance"
    assert isinstance(configure({"rod": "third-party: my-rod", "command": "castsim run x"}), Ack)
    assert isinstance(configure({"rod_version": "my-rod 1.2"}), Ack)  # merged, not replaced
    publish_cast(s, run_name, windows=5)
    assert isinstance(ask(s, run_name, Finish(reason="completed")), Ack)
    assert proc.wait(10) == 0, proc.log()
    from mcap.reader import make_reader

    with open(out, "rb") as f:
        records = [m.metadata for m in make_reader(f).iter_metadata() if m.name == "provenance"]
    assert [r["ending"] for r in records] == ["running", "completed"]  # a killed recorder keeps the first
    last = records[-1]
    assert last["rod"] == "third-party: my-rod" and last["rod_version"] == "my-rod 1.2"
    assert last["command"] == "castsim run x" and last["end_utc"] and last["start_utc"]
