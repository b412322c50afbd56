"""The Python API (docs/README-api.md): `castsim.run` / `open` / `compare` / `sweep`, `Cast`,
the mcap DecoderFactory. Real in-process casts (the path of ``castsim run --in-process``),
short ones; the first runs past turn-over so every line metric is defined."""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import castsim
from castsim.errors import ScenarioError
from castsim.recorder.reader import Recording
from castsim.services.analysis.metrics import METRICS, recording_metrics

DURATION = 0.7  # s: past flexible-regularised's turn-over (0.61 s)


def _same(a, b) -> None:
    assert set(a) == set(b)
    for k in a:
        assert (math.isnan(a[k]) and math.isnan(b[k])) or a[k] == b[k], (k, a[k], b[k])


@pytest.fixture(scope="module")
def cast(tmp_path_factory):
    """One cast kept in memory, run with TMPDIR and the working directory in an empty folder."""
    folder = tmp_path_factory.mktemp("api-memory")
    mp = pytest.MonkeyPatch()
    mp.chdir(folder)
    mp.setenv("TMPDIR", str(folder))
    mp.setattr("tempfile.tempdir", None)
    try:
        c = castsim.run("flexible-regularised", duration=DURATION)   # the API, not the line's damping
        left = sorted(p.name for p in folder.iterdir())
    finally:
        mp.undo()
    yield c, left
    c.close()


def test_run_keeps_the_recording_in_memory(cast):
    c, left = cast
    assert left == [], f"castsim.run(out=None) wrote files: {left}"
    assert c.path is None and c.ending == "completed" and not c.failed
    # the metrics the recorder streamed are those of the recording it wrote, to the bit
    _same(dict(c.metrics), recording_metrics(c.recording))
    assert all(isinstance(v, float) for v in c.metrics.values())
    assert math.isfinite(c.metrics["turnover_time"]) and 0 < c.metrics["turnover_time"] < DURATION
    assert c.metrics.units["turnover_time"] == "s" and c.metrics.units["fly_speed_10ms"] == "m/s"
    assert set(c.metrics.with_units()) == {m.column for m in METRICS}
    checked, note = c.convergence
    assert checked, note


def test_cast_arrays_have_the_documented_shapes(cast):
    c, _ = cast
    windows = round(DURATION / c.scenario.coupling.window)
    tip = c.tip
    assert tip["t"].shape == (windows,) and tip["butt_angle"].shape == (windows,)
    for k in ("pos", "vel", "acc"):
        assert tip[k].shape == (windows, 2), k
    assert np.all(np.diff(tip["t"]) > 0)
    d = c.diagnostics
    assert d["t"].shape == (windows,) and d["fly_vel"].shape == (windows, 2) and d["kinetic"].shape == (windows,)
    t, pos = c.line_shapes()
    assert pos.ndim == 3 and pos.shape[0] == t.shape[0] >= 2 and pos.shape[2] == 2
    # node 0 is the line's end at the rod tip: it follows the tip
    i = np.searchsorted(tip["t"], t[-1])
    assert np.allclose(pos[-1, 0], tip["pos"][i], atol=1e-9)
    rt, rpos = c.rod_shapes()
    assert rpos.shape[0] == rt.shape[0] and np.allclose(rpos[:, 0], 0.0, atol=1e-12)  # the butt at the origin


def test_save_then_open_by_str_and_path(cast, tmp_path):
    c, _ = cast
    out = c.save(tmp_path / "saved.mcap")
    with pytest.raises(Exception, match="exists"):
        c.save(out)
    for given in (str(out), out):
        with castsim.open(given) as again:
            assert again.path == out
            _same(dict(again.metrics), dict(c.metrics))
    assert Recording(str(out)).path == out  # the reader takes a str too


def test_run_to_a_file_and_refuses_to_overwrite(tmp_path):
    out = tmp_path / "f.mcap"
    c = castsim.run("rigid", duration=0.05, out=str(out))
    assert c.path == out and out.stat().st_size > 0
    _same(dict(c.metrics), recording_metrics(Recording.open(out)))
    before = out.read_bytes()
    with pytest.raises(Exception, match="exists"):
        castsim.run("rigid", duration=0.05, out=out)
    assert out.read_bytes() == before


def test_a_bad_override_names_the_key_and_runs_nothing(tmp_path):
    out = tmp_path / "never.mcap"
    with pytest.raises(ScenarioError, match="line.length"):
        castsim.run("flexible", {"line.length": -1.0}, out=out)
    assert not out.exists()


def test_to_dataframe_every_kind(cast):
    pytest.importorskip("pandas")
    c, _ = cast
    windows = len(c.tip["t"])
    m = c.to_dataframe("metrics")
    assert list(m["name"]) == [x.name for x in METRICS]
    assert m.set_index("name").loc["turnover_time", "value"] == c.metrics["turnover_time"]
    tip = c.to_dataframe("tip")
    assert len(tip) == windows and tip["t_s"].dtype.kind == "f" and tip["window"].dtype.kind == "i"
    assert np.array_equal(tip[["x_m", "y_m"]].to_numpy(), c.tip["pos"])
    t, pos = c.line_shapes()
    shape = c.to_dataframe("line_shape")
    assert len(shape) == pos.shape[0] * pos.shape[1]
    assert np.array_equal(shape[["x_m", "y_m"]].to_numpy(), pos.reshape(-1, 2))
    assert c.to_dataframe("status")["scheme"].iloc[0] == "one-way"
    with pytest.raises(ValueError, match="kind: 'nope'"):
        c.to_dataframe("nope")


def test_to_dataframe_without_pandas_says_which_extra(cast, monkeypatch):
    c, _ = cast
    monkeypatch.setitem(sys.modules, "pandas", None)  # as if not installed
    with pytest.raises(ImportError, match=r"castsim\[pandas\]"):
        c.to_dataframe("tip")
    rows = castsim.compare([c, c], labels=["a", "b"])  # no pandas: a list of dicts
    assert isinstance(rows, list) and rows[1]["label"] == "b"


def test_plot_draws_the_cast(cast):
    from matplotlib.figure import Figure

    c, _ = cast
    fig = c.plot(title="my cast")
    assert isinstance(fig, Figure) and len(fig.axes) >= 6 and fig.get_suptitle() == "my cast"
    drawn = [ln for ax in fig.axes for ln in ax.get_lines() if len(ln.get_xdata()) > 1]
    assert len(drawn) >= 10  # rod and line snapshots, speeds, tip path ... (rendering: `castsim plot`'s tests)


def test_compare_rows_label_by_difference():
    c = castsim.run("rigid", duration=0.1)
    other = castsim.run("rigid", {"line.length": 9.0}, duration=0.1)
    rows = castsim.compare([c, other], table="records")
    assert [r["label"] for r in rows] == ["line.length=10.0", "line.length=9.0"]
    v0, v1 = rows[0]["line_kinetic_peak_J"], rows[1]["line_kinetic_peak_J"]
    assert v0 == c.metrics["line_kinetic_peak"] and v1 == other.metrics["line_kinetic_peak"] and v0 != v1
    assert rows[0]["line_kinetic_peak_J_change"] == 0.0
    assert rows[1]["line_kinetic_peak_J_change"] == pytest.approx((v1 - v0) / abs(v0), rel=1e-12)
    t0, t1 = rows[0]["fly_speed_10ms_time_s"], rows[1]["fly_speed_10ms_time_s"]  # a time: its change in ms
    assert rows[1]["fly_speed_10ms_time_s_change_ms"] == pytest.approx(1e3 * (t1 - t0), rel=1e-12, abs=1e-12)
    assert "fly_speed_10ms_time_s_change" not in rows[1] and "fly_speed_10ms_m_s_change" in rows[1]
    with pytest.raises(ValueError, match="at least two"):
        castsim.compare([c])


def test_sweep_table_with_si_columns(tmp_path):
    pd = pytest.importorskip("pandas")
    df = castsim.sweep("rigid", {"line.r_end": ["0.30 mm", "0.25 mm"]}, duration=0.05, out_dir=tmp_path)
    assert isinstance(df, pd.DataFrame) and len(df) == 2 and df["ok"].all()
    assert df["line.r_end_m"].tolist() == [pytest.approx(3.0e-4, rel=1e-15), pytest.approx(2.5e-4, rel=1e-15)]
    assert df["line.r_end_m"].dtype.kind == "f" and list(df["line.r_end"]) == ["0.30 mm", "0.25 mm"]
    for rec in df["recording"]:
        assert Path(rec).parent == tmp_path and Path(rec).exists()
    _same({k: df.loc[1, m.column] for k, m in ((m.name, m) for m in METRICS)},
          recording_metrics(Recording.open(df.loc[1, "recording"])))
    with pytest.raises(ScenarioError):  # every case is checked before the first runs
        castsim.sweep("rigid", {"line.length": [9.0, -1.0]}, duration=0.05, out_dir=tmp_path / "bad")
    assert not (tmp_path / "bad").exists()


def test_mcap_decoder_factory_decodes_castsim_messages(cast, tmp_path):
    from mcap.reader import make_reader

    from castsim.protocol.messages import Message, TipKinematics

    c, _ = cast
    path = c.save(tmp_path / "d.mcap")
    counts: dict[str, int] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[castsim.DecoderFactory()])
        for _schema, channel, _message, msg in reader.iter_decoded_messages():
            assert isinstance(msg, Message), (channel.topic, type(msg))
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic.endswith("/rod/tip"):
                assert isinstance(msg, TipKinematics) and msg.pos.shape == (2,)
    rec = c.recording
    assert counts == {k: rec.count(k) for k in rec.keys() if rec.count(k)}


def test_mcap_decoder_factory_rejects_a_bad_payload(tmp_path):
    """A payload that is not a castsim message raises the protocol's error naming it."""
    from mcap.reader import make_reader

    from castsim.protocol.errors import ProtocolError
    from castsim.recorder.writer import McapRecorder

    path = tmp_path / "bad.mcap"
    with McapRecorder(path, run="bad") as rec:
        rec.write("castsim/bad/rod/tip", b"\x81\xa1v\x63")  # msgpack {"v": 99}: no castsim message
    with open(path, "rb") as f:
        it = make_reader(f, decoder_factories=[castsim.DecoderFactory()]).iter_decoded_messages()
        with pytest.raises(ProtocolError):
            list(it)


def test_import_castsim_stays_light():
    code = ("import sys, castsim; heavy = [m for m in ('numpy', 'zenoh', 'msgspec', 'mcap', 'matplotlib') "
            "if m in sys.modules]; print(heavy); assert not heavy; assert callable(castsim.run)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


def test_the_quickstart_notebook_runs(tmp_path, monkeypatch):
    """examples/quickstart.ipynb, every cell executed in a real kernel (nbclient; loopback
    TCP, its IPython and Jupyter files under tmp_path, not the user's home)."""
    nbformat = pytest.importorskip("nbformat", reason="the notebook test needs the test extra (nbformat)")
    nbclient = pytest.importorskip("nbclient", reason="the notebook test needs the test extra (nbclient)")
    pytest.importorskip("ipykernel", reason="the notebook test needs the test extra (ipykernel)")
    nb = nbformat.read(Path(__file__).resolve().parents[2] / "examples" / "quickstart.ipynb", as_version=4)
    assert not any(c.get("outputs") for c in nb.cells if c.cell_type == "code"), "commit the notebook without outputs"
    for var in ("IPYTHONDIR", "JUPYTER_RUNTIME_DIR", "JUPYTER_DATA_DIR", "MPLCONFIGDIR"):
        (tmp_path / "home" / var.lower()).mkdir(parents=True)
        monkeypatch.setenv(var, str(tmp_path / "home" / var.lower()))
    work = tmp_path / "work"
    work.mkdir()
    nbclient.NotebookClient(nb, timeout=300, kernel_name="python3",
                            resources={"metadata": {"path": str(work)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    text = "".join(o.get("text", "") for o in outputs)
    assert "turnover_time" in text and "converged" in text
    assert any("image/png" in o.get("data", {}) for o in outputs)  # the figure was shown
    assert list(work.iterdir()) == []  # nothing written: the recordings stayed in memory


def _python_blocks(markdown: str, heading: str | None = None) -> list[str]:
    text = markdown[markdown.index(heading):] if heading else markdown
    if heading:
        nxt = text.find("\n## ", 1)
        text = text if nxt < 0 else text[:nxt]
    import re

    return re.findall(r"```python\n(.*?)```", text, re.S)


def test_the_readme_and_api_page_snippets_run_as_shown(tmp_path):
    """The README's "From Python" block, then docs/README-api.md's python blocks (the mcap
    DecoderFactory over the cast.mcap the first saved), each a fresh interpreter in one folder."""
    repo = Path(__file__).resolve().parents[2]
    readme = _python_blocks((repo / "README.md").read_text(), "## From Python")
    api = _python_blocks((repo / "docs" / "README-api.md").read_text())
    assert len(readme) == 1 and api, (readme, api)
    outs = []
    for code in readme + api:
        r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, f"{code}\n{r.stderr[-3000:]}"
        outs.append(r.stdout)
    assert (tmp_path / "cast.mcap").exists()
    first = outs[0].split()
    assert 0 < float(first[0]) < 0.7 and first[1] == "s" and "line.length=9.0" in outs[0]
    rows = outs[1].splitlines()
    assert len(rows) == Recording.open(tmp_path / "cast.mcap").count("castsim/cast/rod/tip") > 10


def test_run_over_zenoh_gives_the_in_process_cast_and_a_failure_keeps_its_logs():
    """in_process=False: rod, line, orchestrator and recorder as processes over Zenoh on
    loopback (castsim run's launcher); one-way, the same numbers as in this process. A cast
    that fails at run time (RK4 at this step diverges, window 1) raises LaunchFailed naming the
    participant, and its child logs are kept and named."""
    import shutil

    from castsim.services.launcher import LaunchFailed

    zenoh = castsim.run("rigid", duration=0.02, in_process=False)
    local = castsim.run("rigid", duration=0.02)
    assert zenoh.ending == "completed" and zenoh.recording.metadata["recording"].get("mode") != "in-process"
    _same(dict(zenoh.metrics), dict(local.metrics))
    for in_process in (True, False):
        with pytest.raises(LaunchFailed) as exc:
            castsim.run("rigid", {"line.integrator": "rk4"}, duration=0.02, in_process=in_process)
        assert exc.value.participant == "line", exc.value
    logs = Path(exc.value.logs)  # the Zenoh launch's (the last raised)
    try:
        assert logs.is_dir() and any(p.suffix == ".log" for p in logs.iterdir()), list(logs.iterdir())
    finally:
        shutil.rmtree(logs)


def test_plots_and_animations_mark_a_cast_not_converged_or_cut_short(cast):
    """The figure's title (and each GIF frame's) says what the numbers are not: Robson's chain
    is not converged, a 0.05 s cast is cut short before turn-over; the 0.7 s flexible cast,
    converged and turned over, carries no mark."""
    from castsim.views.analysis import cast_marks
    from castsim.views.animate import animation_title

    c, _ = cast
    assert cast_marks(c.recording) == [] and "\n" not in c.plot().get_suptitle()
    short = castsim.run("rigid-paper", duration=0.05)
    marks = cast_marks(short.recording)
    assert marks[0].startswith("NOT converged: Robson's chain") and marks[1].startswith("cut short"), marks
    title = short.plot().get_suptitle()
    assert all(m in title for m in marks)
    assert animation_title(short.recording).splitlines() == ["rigid-paper", *marks]
    assert animation_title(c.recording) == "flexible-regularised"
