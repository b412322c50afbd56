"""Issue 14 items 4 and 6 on real short casts (`castsim run rigid --duration 0.05
--in-process`, three designs differing in one key and a failed run): `castsim compare`
of three and more recordings (labels from the scenario diff, the table's values equal
to the recordings' own figures), `castsim animate` (the GIF's frame count),
`castsim export-csv` (columns and values equal the recorded messages) and the Foxglove
layout written beside `castsim export-foxglove`."""
from __future__ import annotations

import contextlib
import io
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from castsim.recorder.reader import Recording

pytestmark = pytest.mark.timeout(300)

CASTSIM = [sys.executable, "-m", "castsim"]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
LENGTHS = {"a": None, "b": "9", "c": "8"}  # line.length of b and c (a: the scenario's 10.0)


def run_cast(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    """A real `castsim run` process."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("CASTSIM_")}
    return subprocess.run(CASTSIM + list(args), cwd=cwd, capture_output=True, text=True, env=env, timeout=180)


def castsim(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    """A recording tool through `castsim.services.cli.main`, in this process (the tools
    read files only; this saves an interpreter start per call)."""
    from castsim.services import cli

    out, err = io.StringIO(), io.StringIO()
    old = os.getcwd()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = cli.main(list(args))
            except SystemExit as exc:  # argparse usage errors
                code = int(exc.code or 0)
    finally:
        os.chdir(old)
    return subprocess.CompletedProcess(args, code, out.getvalue(), err.getvalue())


@pytest.fixture(scope="module")
def casts(tmp_path_factory):
    d = tmp_path_factory.mktemp("designs")
    for name, length in LENGTHS.items():
        extra = ["--set", f"line.length={length}"] if length else []
        r = run_cast(d, "run", "rigid", "--duration", "0.05", "--in-process", "--quiet", "-o", f"{name}.mcap", *extra)
        assert r.returncode == 0, r.stderr
    r = run_cast(d, "run", "rigid", "--duration", "0.05", "--in-process", "--quiet", "--coupling", "explicit",
                "--set", "coupling.max_force=0.05", "-o", "failed.mcap")
    assert r.returncode == 1 and "diverged" in r.stderr, r.stderr
    return d


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def _committed(rec: Recording, suffix: str) -> list:
    """The last message of each window of ``suffix``, by window (read here, not by the
    tools under test)."""
    last = {}
    for m in rec.messages(rec.key(suffix)):
        last[m.window] = m
    return [last[w] for w in sorted(last)]


def test_compare_three_labels_from_the_scenario_diff(casts):
    r = castsim(casts, "compare", "a.mcap", "b.mcap", "c.mcap", "--out", "cmp.png")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    # the diff above the table: the one key that differs, with each run's value
    assert lines[0].startswith("scenarios differ in 1 key")
    row = next(ln for ln in lines if ln.strip().startswith("line.length"))
    assert row.split()[1:] == ["10.0", "|", "9", "|", "8"]
    head = _cells(next(ln for ln in lines if ln.startswith("| metric")))
    assert head[1:] == ["line.length=10.0", "line.length=9", "line.length=8"]
    assert lines.index(row) < lines.index(next(ln for ln in lines if ln.startswith("| metric")))
    # the table's values are the recordings' own, read here from the committed messages:
    # the line's peak kinetic energy, the rod tip's work on it, the raw fly-speed peak
    recs = [Recording.open(casts / f"{n}.mcap") for n in LENGTHS]
    diags = [_committed(rec, "line/diagnostics") for rec in recs]
    own = {"line kinetic energy, peak (J)": [max(m.kinetic for m in d) for d in diags],
           "energy delivered to the line (J)": [d[-1].work_tip for d in diags],
           "fly speed, raw peak (mesh-dependent) (m/s)": [max(math.hypot(*m.fly_vel) for m in d) for d in diags]}
    for label, want in own.items():
        cells = _cells(next(ln for ln in lines if ln.startswith(f"| {label} ")))
        assert [float(c.split()[0]) for c in cells[1:]] == pytest.approx(want, rel=5e-4), label  # 4 digits
        for cell, v in zip(cells[2:], want[1:]):  # ... with the relative change against the first
            assert cell.split()[1] == f"({100 * (v - want[0]) / abs(want[0]):+.1f}%)", label
    assert (casts / "cmp.png").read_bytes()[:8] == PNG_MAGIC
    # JSON: every metric at full precision, equal to recording_metrics of each file
    from castsim.services.analysis.metrics import METRICS, recording_metrics

    r = castsim(casts, "compare", "a.mcap", "b.mcap", "c.mcap", "--out", "", "--json")
    doc = json.loads(r.stdout)
    assert [run["label"] for run in doc["runs"]] == head[1:]
    for run, rec in zip(doc["runs"], recs):
        want = recording_metrics(rec)
        for m in METRICS:
            got = run["metrics"][m.name]
            assert (got is None and math.isnan(want[m.name])) or got == want[m.name], m.name
    assert sum(run["metrics"]["line_kinetic_peak"] is not None for run in doc["runs"]) == 3
    assert doc["scenario_diff"] == {"line.length": ["10.0", "9", "8"]}


def test_compare_labels_override_and_a_failed_run(casts):
    r = castsim(casts, "compare", "a.mcap", "b.mcap", "c.mcap", "--labels", "ten,nine,eight", "--out", "")
    assert r.returncode == 0, r.stderr
    assert _cells(next(ln for ln in r.stdout.splitlines() if ln.startswith("| metric")))[1:] == \
        ["ten", "nine", "eight"]
    r = castsim(casts, "compare", "a.mcap", "b.mcap", "--labels", "one", "--out", "")
    assert r.returncode == 2 and "--labels: 1 label for 2 recordings" in r.stderr
    # four recordings, one of a run that failed at its second window: a FAILED column, no crash
    r = castsim(casts, "compare", "a.mcap", "b.mcap", "c.mcap", "failed.mcap", "--out", "cmp4.png")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    head = _cells(next(ln for ln in lines if ln.startswith("| metric")))
    assert len(head) == 5 and head[4].endswith("(FAILED)") and "failed" in head[4]
    assert _cells(next(ln for ln in lines if ln.startswith("| run ")))[1:] == ["completed"] * 3 + ["FAILED"]
    assert (casts / "cmp4.png").read_bytes()[:8] == PNG_MAGIC
    # one recording is a usage error
    r = castsim(casts, "compare", "a.mcap", "--out", "")
    assert r.returncode == 2 and "at least two recordings" in r.stderr


def test_animate_gif_frame_count(casts):
    from PIL import Image

    rec = Recording.open(casts / "a.mcap")
    snapshots = len({m.window for m in rec.messages(rec.key("line/shape"))})
    assert snapshots >= 4
    for every in (1, 2):
        out = f"a-{every}.gif"
        r = castsim(casts, "animate", "a.mcap", "--out", out, "--every", str(every), "--fps", "10", "--dpi", "40")
        assert r.returncode == 0, r.stderr
        with Image.open(casts / out) as im:
            assert im.format == "GIF" and im.n_frames == math.ceil(snapshots / every)
            assert im.size[0] == 400  # 10 in at 40 dpi
            assert im.info["duration"] == 100  # ms per frame at 10 fps
        assert f"{math.ceil(snapshots / every)} frames" in r.stdout
    r = castsim(casts, "animate", "a.mcap", "--out", "a-1.gif")
    assert r.returncode == 2 and "--force" in r.stderr
    r = castsim(casts, "animate", "a.mcap", "--out", "a.mp4")
    if shutil.which("ffmpeg") is None:
        assert r.returncode == 2 and "ffmpeg" in r.stderr and not (casts / "a.mp4").exists()
    else:
        assert r.returncode == 0 and (casts / "a.mp4").stat().st_size > 0


def test_export_csv_equals_the_recorded_messages(casts):
    from castsim.views.export_csv import CSV_FILES, read_csv

    r = castsim(casts, "export-csv", "b.mcap", "-o", "csv")
    assert r.returncode == 0, r.stderr
    d = casts / "csv"
    assert sorted(p.name for p in d.iterdir()) == sorted(CSV_FILES)
    rec = Recording.open(casts / "b.mcap")

    def committed(suffix):
        return _committed(rec, suffix)

    head, rows = read_csv(d / "tip.csv")
    assert head == ["t_s", "window", "x_m", "y_m", "vx_m_s", "vy_m_s", "ax_m_s2", "ay_m_s2", "butt_angle_rad"]
    msgs = committed("rod/tip")
    assert len(rows) == len(msgs)
    for row, m in zip(rows, msgs):  # exact: floats are written in round-trip form
        assert [float(v) for v in row[1:]] == [m.window, *m.pos, *m.vel, *m.acc, m.butt_angle]
        # times rounded to the window: window multiples summed up differ by a few ulp
        assert abs(float(row[0]) - m.t) <= 1e-12 and len(row[0]) <= 6, (row[0], m.t)
    head, rows = read_csv(d / "line_diagnostics.csv")
    i_speed, i_kin = head.index("fly_speed_m_s"), head.index("kinetic_J")
    msgs = committed("line/diagnostics")
    assert [float(r[i_speed]) for r in rows] == [math.hypot(*m.fly_vel) for m in msgs]
    assert [float(r[i_kin]) for r in rows] == [m.kinetic for m in msgs]
    head, rows = read_csv(d / "tip_force.csv")
    assert head == ["t_s", "window", "source", "fx_N", "fy_N"] and {r[2] for r in rows} == {"line"}
    assert [[float(r[3]), float(r[4])] for r in rows] == [list(m.force) for m in committed("line/tip_force")]
    # shapes in long format: one row per snapshot and node
    head, rows = read_csv(d / "line_shape.csv")
    assert head == ["t_s", "window", "node", "x_m", "y_m"]
    shapes = committed("line/shape")
    n = shapes[0].positions.shape[0]
    assert len(rows) == len(shapes) * n
    got = np.array([[float(v) for v in r[3:]] for r in rows]).reshape(len(shapes), n, 2)
    assert np.array_equal(got, np.stack([s.positions for s in shapes]))
    assert [int(r[2]) for r in rows[:n]] == list(range(n))
    # existing files are refused without -f, untouched; -f overwrites
    before = (d / "tip.csv").read_bytes()
    (d / "tip.csv").write_text("mine\n")
    r = castsim(casts, "export-csv", "b.mcap", "-o", "csv")
    assert r.returncode == 2 and "--force" in r.stderr and (d / "tip.csv").read_text() == "mine\n"
    r = castsim(casts, "export-csv", "b.mcap", "-o", "csv", "-f")
    assert r.returncode == 0 and (d / "tip.csv").read_bytes() == before


def test_foxglove_layout_beside_the_export(casts):
    from castsim.views.foxglove_layout import panel_ids, plot_paths

    r = castsim(casts, "export-foxglove", "a.mcap", "-o", "fox.mcap")
    assert r.returncode == 0, r.stderr
    layout = json.loads((casts / "fox.layout.json").read_text())
    ids = list(panel_ids(layout["layout"]))
    assert sorted(ids) == sorted(layout["configById"]) and len(ids) == 3
    fox = Recording.open(casts / "fox.mcap")
    first = {k: json.loads(fox.raw(k)[0].data) for k in fox.keys()}
    # the 3D panel shows the exported scene; every Plot path names a field the export has
    view = next(cfg for pid, cfg in layout["configById"].items() if pid.startswith("3D!"))
    assert [t for t, v in view["topics"].items() if v["visible"]] == ["/castsim/scene"]
    assert "/castsim/scene" in first
    paths = plot_paths(layout)
    assert "/castsim/line/diagnostics.fly_speed" in paths and "/castsim/line/tip_force.magnitude" in paths
    for path in paths:
        topic, _, field = path.partition(".")
        value = first[topic]
        for part in field.split("."):
            value = value[part]
        assert isinstance(value, float), path
    # refused without -f next time (the layout too), none with --no-layout
    r = castsim(casts, "export-foxglove", "a.mcap", "-o", "fox2.mcap", "--layout", "fox.layout.json")
    assert r.returncode == 2 and "--layout" in r.stderr and not (casts / "fox2.mcap").exists()
    r = castsim(casts, "export-foxglove", "a.mcap", "-o", "fox3.mcap", "--no-layout")
    assert r.returncode == 0 and not (casts / "fox3.layout.json").exists()
