"""`castsim sweep`'s results (issue 14 item 5, issue 15 item 1), on real short casts.

One sweep of three rigid-rod casts over ``line.integrator`` = sdirk2, midpoint, rk4: RK4
is a valid choice but its 1/3 ms step is too long for the shipped 120-element line, so
that cast fails at run time (window 1) while the others complete. Checked: the recordings are named by value and
hold their case's scenario; the CSV has one row per case whose metric cells equal
`recording_metrics` of that case's recording (empty for the failed case, which carries its
error); the plot is written; ``--resume`` re-runs only the failed case and leaves the
CSV as it was; a changed scenario is refused on ``--resume``. The same sweep on the Dask
engine — on a TLS LocalCluster the test starts (``--scheduler tls://`` with Dask's TLS
settings in the environment), its workers writing to the shared folder or
streaming the recordings back — gives the same CSV values, and ``--resume`` works there
too; Ctrl-C stops a sweep's casts (either engine) and the LocalCluster it started (the README's
sweep block, `test_readme_design`, runs that path to completion); without dask.distributed ``--engine dask`` exits 2 saying what to install.
"""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from castsim.recorder.reader import Recording
from castsim.services.analysis.metrics import METRICS, recording_metrics
from castsim.services.sweep.table import columns, read_csv
from proc_helpers import exited, reaped, wait_for_bytes
from run_sockets import descendants

PY = [sys.executable, "-m", "castsim"]
SWEEP = ["sweep", "rigid", "--set", "line.integrator=sdirk2,midpoint,rk4", "--duration", "0.05"]
NAMES = ["integrator=sdirk2", "integrator=midpoint", "integrator=rk4"]
VALUES = ["sdirk2", "midpoint", "rk4"]

pytestmark = pytest.mark.timeout(180)


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CASTSIM_")}
    env["PYTHONUNBUFFERED"] = "1"
    return env


def sweep(cwd: Path, *args: str, env: dict[str, str] | None = None, timeout: float = 150) -> subprocess.CompletedProcess:
    return subprocess.run(PY + SWEEP + list(args), cwd=cwd, env=env or _env(), capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    """The sweep on the local engine (in one process per case), with a plot: (dir, result)."""
    d = tmp_path_factory.mktemp("sweep-local")
    r = sweep(d, "-o", "sw", "--plot", "fly_speed_10ms", "--json", "--parallel", "2")
    return d, r


def _metric_cells(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if k not in ("recording",)} for r in rows]


def test_csv_rows_are_the_recordings_metrics_and_the_failed_case_its_error(local):
    d, r = local
    assert r.returncode == 1, r.stdout + r.stderr  # one case failed
    doc = json.loads(r.stdout)
    assert [c["name"] for c in doc["cases"]] == NAMES and [c["ok"] for c in doc["cases"]] == [True, True, False]
    assert doc["network"] == "in-process" and doc["engine"] == "local"
    assert doc["csv"] == str(Path("sw") / "sweep.csv") and doc["columns"] == columns(["line.integrator"])
    for n in NAMES:  # progress per case on stderr
        assert any(ln.startswith("castsim sweep: [") and f"] {n} " in ln for ln in r.stderr.splitlines()), r.stderr
    assert "FAILED" in [ln for ln in r.stderr.splitlines() if "integrator=rk4" in ln][0]
    rows = read_csv(d / "sw" / "sweep.csv")
    assert list(rows[0]) == columns(["line.integrator"])
    assert [r_["name"] for r_ in rows] == NAMES and [r_["line.integrator"] for r_ in rows] == VALUES
    assert [r_["ok"] for r_ in rows] == ["true", "true", "false"]
    for row, n, integrator in zip(rows[:2], NAMES, VALUES):
        rec = Recording.open(d / "sw" / f"{n}.mcap")
        assert rec.finalized and rec.ending == "completed"
        assert tomllib.loads(rec.scenario_toml)["line"]["integrator"] == integrator  # the file holds its case
        m = recording_metrics(rec)
        for metric in METRICS:
            v = m[metric.name]
            cell = row[metric.column]
            assert (cell == "" and not math.isfinite(v)) or float(cell) == v, (n, metric.name, cell, v)
        assert float(row["fly_speed_10ms_m_s"]) > 1.0 and float(row["line_work_tip_J"]) > 0.0
    assert rows[0]["fly_speed_10ms_m_s"] != rows[1]["fly_speed_10ms_m_s"]  # the integrators differ (slightly)
    failed = rows[2]
    assert "non-finite" in failed["error"] and all(failed[m.column] == "" for m in METRICS)
    assert "non-finite" in doc["cases"][2]["error"]
    png = (d / "sw" / "sweep.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000


def test_resume_reruns_only_what_is_not_recorded(local):
    d, first = local
    assert first.returncode == 1
    csv_before = (d / "sw" / "sweep.csv").read_text()
    mtimes = {n: (d / "sw" / f"{n}.mcap").stat().st_mtime_ns for n in NAMES}
    r = sweep(d, "-o", "sw", "--plot", "fly_speed_10ms", "--json", "--resume")
    assert r.returncode == 1, r.stdout + r.stderr
    doc = json.loads(r.stdout)
    assert [c["resumed"] for c in doc["cases"]] == [True, True, False]
    assert r.stderr.count("already recorded (") == 2  # and "(2 already recorded)" in the first line
    assert (d / "sw" / "sweep.csv").read_text() == csv_before
    assert [(d / "sw" / f"{n}.mcap").stat().st_mtime_ns == mtimes[n] for n in NAMES] == [True, True, False]
    # a different effective scenario is not "already recorded": refused, naming what differs
    r = sweep(d, "-o", "sw", "--resume", "--set", "line.length=9.0")
    assert r.returncode == 2 and "line.length" in r.stderr and "--force" in r.stderr, r.stderr
    r = subprocess.run(PY + ["sweep", "rigid", "--set", "line.integrator=sdirk2,midpoint,rk4", "--duration", "0.06", "-o", "sw",
                             "--resume"], cwd=d, env=_env(), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "run.duration: 0.05 recorded, 0.06 now" in r.stderr, r.stderr
    assert [(d / "sw" / f"{n}.mcap").stat().st_mtime_ns == mtimes[n] for n in NAMES[:2]] == [True, True]


def test_a_key_given_twice_is_refused(tmp_path):
    r = subprocess.run(PY + ["sweep", "rigid", "--set", "line.length=8", "--set", "line.length=9", "-o", "x"],
                       cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--set line.length is given twice" in r.stderr, r.stderr
    assert not (tmp_path / "x").exists()


def test_swept_lengths_get_a_numeric_si_column(tmp_path):
    """Values given with a unit ("0.30 mm") stay as given, and a ``<key>_m`` column holds
    them in metres: pandas reads it as numbers."""
    pd = pytest.importorskip("pandas")
    r = subprocess.run(PY + ["sweep", "rigid", "--set", 'line.r_end="0.30 mm","0.25 mm"', "--duration", "0.02",
                             "-o", "sw", "--parallel", "2"],
                       cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=150)
    assert r.returncode == 0, r.stderr[-2000:]
    df = pd.read_csv(tmp_path / "sw" / "sweep.csv")
    assert list(df["line.r_end"]) == ["0.30 mm", "0.25 mm"]
    assert df["line.r_end_m"].dtype.kind == "f" and list(df["line.r_end_m"]) == [3.0e-4, 2.5e-4]
    header = list(df.columns)
    assert header.index("line.r_end") < header.index("line.r_end_m") < header.index("ok")


# ------------------------------------------------------------------------ Dask
def _have_dask() -> bool:
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


needs_dask = pytest.mark.skipif(not _have_dask(), reason="dask[distributed] is not installed "
                                                         "(pip install -e '.[cluster]'; the test extra has it)")


@pytest.fixture(scope="module")
def dask_scheduler(tmp_path_factory):
    """A LocalCluster started by the test (2 worker processes, TLS with temporary
    credentials): its tls:// scheduler address and the environment that gives a sweep
    the credentials (Dask's DASK_DISTRIBUTED__COMM__TLS__* settings, files 0600)."""
    if not _have_dask():
        pytest.skip("dask[distributed] is not installed")
    import logging

    from distributed import LocalCluster
    from distributed.security import Security

    sec = Security.temporary()
    d = tmp_path_factory.mktemp("dask-tls")
    cert, key = d / "cert.pem", d / "key.pem"
    for f, text in ((cert, sec.tls_client_cert), (key, sec.tls_client_key)):
        f.touch(mode=0o600)
        f.write_text(text)
    env = _env()
    env.update(DASK_DISTRIBUTED__COMM__TLS__CA_FILE=str(cert), DASK_DISTRIBUTED__COMM__TLS__CLIENT__CERT=str(cert),
               DASK_DISTRIBUTED__COMM__TLS__CLIENT__KEY=str(key))
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, protocol="tls", host="127.0.0.1",
                           security=sec, dashboard_address=None, silence_logs=logging.ERROR)
    try:
        assert cluster.scheduler_address.startswith("tls://")
        yield cluster.scheduler_address, env
    finally:
        cluster.close()


@needs_dask
def test_dask_workers_writing_to_the_shared_folder_give_the_local_results(local, dask_scheduler, tmp_path):
    d, _ = local
    address, env = dask_scheduler
    r = sweep(tmp_path, "-o", "dk", "--json", "--engine", "dask", "--scheduler", address, env=env)
    assert r.returncode == 1, r.stdout + r.stderr
    doc = json.loads(r.stdout)
    assert doc["engine"] == "dask" and [c["ok"] for c in doc["cases"]] == [True, True, False]
    assert all(c["worker"] for c in doc["cases"])
    assert _metric_cells(read_csv(tmp_path / "dk" / "sweep.csv")) == _metric_cells(read_csv(d / "sw" / "sweep.csv"))
    assert sorted(p.name for p in (tmp_path / "dk").iterdir()) == sorted(
        [f"{n}.mcap" for n in NAMES] + ["sweep.csv"])  # written by the workers to the shared folder


@needs_dask
def test_dask_scheduler_with_recordings_sent_back_and_resume(local, dask_scheduler, tmp_path):
    d, _ = local
    address, env = dask_scheduler
    r = sweep(tmp_path, "-o", "back", "--json", "--engine", "dask", "--scheduler", address,
              "--return-recordings", env=env)
    assert r.returncode == 1, r.stdout + r.stderr
    assert f"the Dask scheduler at {address}" in r.stderr
    rows = read_csv(tmp_path / "back" / "sweep.csv")
    assert _metric_cells(rows) == _metric_cells(read_csv(d / "sw" / "sweep.csv"))
    for n in NAMES[:2]:  # the client wrote what the workers sent back
        assert Recording.open(tmp_path / "back" / f"{n}.mcap").ending == "completed"
    mtimes = {n: (tmp_path / "back" / f"{n}.mcap").stat().st_mtime_ns for n in NAMES[:2]}
    r = sweep(tmp_path, "-o", "back", "--json", "--engine", "dask", "--scheduler", address, "--resume", env=env)
    assert r.returncode == 1, r.stdout + r.stderr
    assert [c["resumed"] for c in json.loads(r.stdout)["cases"]] == [True, True, False]
    assert {n: (tmp_path / "back" / f"{n}.mcap").stat().st_mtime_ns for n in NAMES[:2]} == mtimes
    assert _metric_cells(read_csv(tmp_path / "back" / "sweep.csv")) == _metric_cells(rows)


@needs_dask
def test_dask_task_co_simulates_over_its_own_zenoh_network(local, dask_scheduler, tmp_path):
    d, _ = local
    address, env = dask_scheduler
    r = subprocess.run(PY + ["sweep", "rigid", "--set", "line.integrator=sdirk2", "--duration", "0.05", "-o", "z",
                             "--json", "--engine", "dask", "--scheduler", address, "--zenoh"],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    doc = json.loads(r.stdout)
    case = doc["cases"][0]
    assert doc["network"] == "embedded" and case["result"]["mode"] == "zenoh" and case["name"] == NAMES[0]
    local_row = read_csv(d / "sw" / "sweep.csv")[0]
    for m in METRICS:  # the same cast over Zenoh: the same metrics (the same code on the same inputs)
        a, b = read_csv(tmp_path / "z" / "sweep.csv")[0][m.column], local_row[m.column]
        assert (a == b == "") or float(a) == pytest.approx(float(b), rel=1e-9, abs=1e-12), m.name


def _alive(pid: int) -> bool:
    return not exited(pid)


@pytest.mark.parametrize("engine", ["local", pytest.param("dask", marks=needs_dask)])
def test_ctrl_c_stops_a_sweep_its_casts_and_its_cluster(engine, tmp_path):
    prefix = f"int{engine}{os.getpid()}"
    p = subprocess.Popen(PY + ["sweep", "rigid", "--set", "line.length=8,10", "--duration", "60", "--engine", engine,
                               "--parallel", "1", "--run-prefix", prefix, "-o", "ci"],
                         cwd=tmp_path, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    with reaped(p):
        deadline = time.monotonic() + 90
        running = []
        while time.monotonic() < deadline and not running:
            running = [q for q in descendants(p.pid)
                       if f"{prefix}-" in Path(f"/proc/{q}/cmdline").read_bytes().decode(errors="replace")
                       if _alive(q)]
            time.sleep(0.3)
        assert running, "no cast started"
        # the cast under way (chunks recorded): a fixed sleep is a speed
        wait_for_bytes(p, tmp_path / "ci" / "length=8.mcap", 20_000, max(deadline - time.monotonic(), 0.0), poll=0.1)
        family = descendants(p.pid)
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert "interrupted" in err and "--resume" in err
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(q) for q in family):
        time.sleep(0.2)
    assert not [q for q in family if _alive(q)], "processes of the sweep outlived it"
    rec = Recording.open(tmp_path / "ci" / "length=8.mcap")  # the running cast was stopped, not killed
    assert rec.finalized and rec.ending != "completed", (rec.recovery, err[-3000:])


@needs_dask
def test_without_dask_the_engine_says_what_to_install(tmp_path):
    fake = tmp_path / "fake"
    (fake / "distributed").mkdir(parents=True)
    (fake / "distributed" / "__init__.py").write_text("raise ImportError(\"No module named 'distributed'\")\n")
    env = _env()
    env["PYTHONPATH"] = str(fake) + os.pathsep + env.get("PYTHONPATH", "")
    r = subprocess.run(PY + ["sweep", "rigid", "--set", "line.length=8", "--engine", "dask", "-o", "x"],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "castsim[cluster]" in r.stderr and "dask[distributed]" in r.stderr, r.stderr
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("flags, words", [
    (["--scheduler", "tls://127.0.0.1:1"], "--scheduler, --dashboard and --return-recordings need --engine dask"),
    (["--dashboard", "127.0.0.1:0"], "need --engine dask"),
    (["--return-recordings"], "need --engine dask"),
    (["--in-process", "--zenoh"], "exclude each other"),
    (["--plot-out", "p.png"], "--plot-out needs --plot METRIC"),
    (["--engine", "dask", "--connect", "tcp/127.0.0.1:7447"], "--connect is for the local engine"),
], ids=["scheduler", "dashboard", "return", "in-process-zenoh", "plot-out", "dask-connect"])
def test_flags_that_cannot_work_together_are_refused(flags, words, tmp_path, capsys):
    from castsim.services import cli

    assert cli.main(["sweep", "rigid", "--set", "line.length=8", "-o", str(tmp_path / "x"), *flags]) == 2
    assert words in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_an_unknown_plot_metric_is_a_usage_error_naming_the_known_ones(capsys):
    from castsim.services import cli

    with pytest.raises(SystemExit) as exc:
        cli.main(["sweep", "rigid", "--set", "line.length=8", "--plot", "speed"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "unknown metric 'speed'" in err and "turnover_time" in err and "fly_speed_10ms" in err
