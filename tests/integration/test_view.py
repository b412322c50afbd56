"""`castsim view` on two real short in-process casts (the shipped cast1 to 0.5 s, flexible
with a 9 m line to 0.1 s): the page's builder (frames at --fps, both casts overlaid, frame
data equal to the recorded shapes, compare's metrics table with the run's ending, the
measured Cast #1 points on cast1 and any through the hook), the command's refusals, the
documented commands, and the written page in a real headless Chromium (selenium): it loads
offline with no console error, a click on the slider changes the plotted line to that
frame's recorded shape, and the screenshot is not blank."""
from __future__ import annotations

import contextlib
import io
import math
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from castsim.recorder.reader import Recording
from proc_helpers import wait_exited

pytestmark = pytest.mark.timeout(300)
plotly = pytest.importorskip("plotly", reason="castsim view needs plotly (pip install 'castsim[view]')")

DURATIONS = {"cast1": 0.5, "nine": 0.1}  # s: cast1 past its RSP (≈ 0.47 s); 5 ms line snapshots
CHROMIUM, CHROMEDRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"


@pytest.fixture(scope="module")
def casts(tmp_path_factory) -> list[Path]:
    """Two real in-process casts: the shipped ``cast1`` (two-way) to 0.5 s, past its RSP,
    and `flexible` with a 9 m line, 0.1 s."""
    from castsim.services.launcher import launch_in_process
    from castsim.services.scenario import load_scenario

    folder = tmp_path_factory.mktemp("view")
    out = []
    for name, source, over in (("cast1", "cast1", {}), ("nine", "flexible-regularised", {"line.length": 9.0})):
        sc = load_scenario(source).with_overrides({"run.duration": DURATIONS[name], **over})
        path = folder / f"{name}.mcap"
        launch_in_process(sc, run=f"view{name}", out=path)
        out.append(path)
    yield out
    shutil.rmtree(folder, ignore_errors=True)


def _view(*args: str) -> tuple[int, str, str]:
    from castsim.services import cli

    o, e = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(o), contextlib.redirect_stderr(e):
        rc = cli.main(["view", *args])
    return rc, o.getvalue(), e.getvalue()


def _data(paths, **kw):
    from castsim.views import html_view

    recs = [Recording.open(p) for p in paths]
    return recs, [html_view.cast_data(r, r.path.stem, **kw) for r in recs]


def test_frames_follow_the_fps_and_show_each_recorded_shape(casts):
    from castsim.views import html_view

    recs, data = _data(casts)
    fig = html_view.build_figure(data, fps=100.0)
    t_line = [r.shapes("line")[0] for r in recs]
    t0, t1 = min(t[0] for t in t_line), max(t[-1] for t in t_line)
    assert len(fig.frames) == math.floor((t1 - t0) * 100.0 + 1e-9) + 1
    names = {tr.name for tr in fig.data}
    assert {"cast1: line", "nine: line", "cast1: rod", "nine: rod"} <= names  # both overlaid
    k = len(fig.frames) // 2
    frame, t = fig.frames[k], t0 + k / 100.0
    for rec, label in zip(recs, ("cast1", "nine")):
        ts, pos = rec.shapes("line")
        want = pos[np.searchsorted(ts, t + 1e-12, side="right") - 1]
        shown = [d for d, i in zip(frame.data, frame.traces) if fig.data[i].name == f"{label}: line"]
        assert len(shown) == 2  # the fixed view and the one that follows the loop
        for d in shown:
            np.testing.assert_array_equal(np.asarray(d.x), want[:, 0])
            np.testing.assert_array_equal(np.asarray(d.y), want[:, 1])
    # the ground (no environment.ground recorded: the default) in both cast panels, in the fixed view
    from castsim.services.scenario_model import GROUND

    ground = [s for s in fig.layout.shapes if s.name == "ground"]
    assert {(s.xref, s.y0, s.y1) for s in ground} == {("x domain", GROUND, GROUND), ("x2 domain", GROUND, GROUND)}
    assert fig.layout.yaxis.range[0] < GROUND
    # the follow view holds each line's front, and moves with it
    ranges = [(f.layout.xaxis2.range, f.layout.yaxis2.range) for f in fig.frames]
    assert ranges[0] != ranges[-1]
    fronts = [pos[-1][np.argmax(pos[-1][:, 0])] for _, pos in (r.shapes("line") for r in recs)]
    (x0, x1), (y0, y1) = ranges[-1]
    assert all(x0 <= fx <= x1 and y0 <= fy <= y1 for fx, fy in fronts)


def test_the_table_is_compares_metrics_with_the_ending(casts):
    from castsim.services.analysis.converge import resolution_note
    from castsim.services.analysis.metrics import METRICS, recording_metrics
    from castsim.services.scenario import loads_scenario
    from castsim.views import html_view

    recs, data = _data(casts)
    header, cols = html_view.metrics_table(data)
    assert header == ["metric", "cast1", "nine"]
    names = cols[0]
    assert names[:2] == ["run", "metrics"]
    for rec, col in zip(recs, cols[1:]):  # 0.5 and 0.1 s: the loop has not turned over
        assert col[0].startswith("cut short before turn-over")
        note = resolution_note(loads_scenario(rec.scenario_toml))[1]  # the run summary's words
        assert col[1] == html_view.page_text(note)
    assert "turn-over time (s)" not in names  # no run has it
    for rec, col in zip(recs, cols[1:]):
        want = recording_metrics(rec)
        for m in METRICS:
            label = f"{m.label.strip()} ({m.unit})"
            if math.isfinite(want[m.name]):
                assert col[names.index(label)] == f"{want[m.name]:.4g}", label


def test_the_measured_cast1_points_sit_at_the_simulated_events(casts):
    from castsim.services.analysis import events as ev
    from castsim.services.analysis import measured_cast as mc
    from castsim.views import html_view

    recs, data = _data(casts)
    rsp = ev.find_events(ev.track_from_recording(recs[0], mc.CHORD_BASE_S)).RSP
    assert math.isfinite(rsp), "no RSP in 0.5 s: the test proves nothing"
    pts = html_view.cast1_points(recs[0])
    assert [(p.name, p.speed) for p in pts] == [(e.name, e.tip_speed) for e in mc.EVENTS]
    np.testing.assert_allclose([p.t for p in pts], [rsp + e.t for e in mc.EVENTS], rtol=0, atol=1e-12)
    assert html_view.cast1_points(recs[1]) == []  # a flexible recording: no measured points
    fig = html_view.build_figure(data)
    marks = [tr for tr in fig.data if "measured" in (tr.name or "")]
    assert len(marks) == 1 and marks[0].name.startswith("cast1:")
    assert list(marks[0].x) == [p.t for p in pts] and list(marks[0].y) == [p.speed for p in pts]
    mine = [html_view.MeasuredPoint("X", 0.05, 3.0)]  # the hook takes any measured points
    _, other = _data(casts[1:], measured=lambda rec: mine)
    marks = [tr for tr in html_view.build_figure(other).data if "measured" in (tr.name or "")]
    assert len(marks) == 1 and list(marks[0].x) == [0.05] and list(marks[0].y) == [3.0]


def test_names_from_a_file_are_shown_as_text(casts):
    """A recorded name is data: Plotly's tags in it (a link) are escaped, not rendered."""
    from castsim.views import html_view

    rec = Recording.open(casts[1])
    evil = '<a href="https://example.invalid">click</a>\x1b[31m'
    data = [html_view.cast_data(rec, evil)]
    fig = html_view.build_figure(data)
    names = [tr.name for tr in fig.data if tr.name]
    assert names and all("<a" not in n and "\x1b" not in n for n in names)
    assert any("&lt;a href" in n for n in names)
    assert "<a" not in fig.layout.title.text


def test_too_many_frames_are_refused_naming_fps_and_no_shapes_make_no_frames():
    from castsim.errors import SetupError
    from castsim.views import html_view

    c = html_view.CastData("x", np.array([0.0, 10.0]), np.zeros((2, 3, 2)), np.zeros(0), np.zeros((0, 0, 2)),
                           np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), {}, "completed", "")
    assert len(html_view.frame_times([c], 30.0)) == 301
    with pytest.raises(SetupError, match="--fps"):
        html_view.frame_times([c], 1000.0)
    e = np.zeros(0)  # a failed run's recording without shapes: a page without frames, said so
    empty = html_view.CastData("failed", e, np.zeros((0, 0, 2)), e, np.zeros((0, 0, 2)), e, e, e, e, {},
                               "FAILED (failed: rod diverged)", "")
    fig = html_view.build_figure([empty])
    assert not fig.frames and not fig.layout.sliders
    assert any("no rod or line shapes" in a.text for a in fig.layout.annotations)


def test_the_command_refuses_bad_outputs_and_a_missing_plotly(casts, tmp_path, monkeypatch):
    out = tmp_path / "v.html"
    out.write_text("keep")
    rc, _, err = _view(str(casts[0]), "-o", str(out))
    assert rc == 2 and "--force" in err and out.read_text() == "keep"
    rc, _, err = _view(str(casts[0]), "-o", str(tmp_path / "v.png"))
    assert rc == 2 and ".html" in err
    rc, _, err = _view(str(tmp_path / "none.mcap"), "-o", str(tmp_path / "n.html"))
    assert rc in (1, 2) and "none.mcap" in err and "Traceback" not in err
    monkeypatch.setitem(sys.modules, "plotly", None)  # as if not installed: import fails
    rc, _, err = _view(str(casts[0]), "-o", str(tmp_path / "p.html"))
    assert rc == 2 and "castsim[view]" in err and len(err.strip().splitlines()) == 1


@pytest.fixture(scope="module")
def page(casts, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("page") / "cast.html"
    rc, text, err = _view(*map(str, casts), "-o", str(out))
    assert rc == 0, err
    assert "wrote" in text and "frames" in text
    yield out
    shutil.rmtree(out.parent, ignore_errors=True)


def test_the_page_is_self_contained(page):
    html = page.read_text()
    assert "<script src=\"http" not in html and "cdn.plot.ly" not in html.split("/*")[0]
    assert len(html) < 6_000_000  # plotly.js (≈ 4.8 MB) and two 0.1 s casts


def _wait_for_the_browser_install(limit: float = 600.0) -> None:
    """`.ci/run` installs Chromium in the background while the tests run and names its
    process in CASTSIM_BROWSER_INSTALL_PID: wait for it (at most ``limit`` s)."""
    pid = os.environ.get("CASTSIM_BROWSER_INSTALL_PID", "")
    if pid.isdigit():
        wait_exited(int(pid), limit, poll=0.5)


def _browser(profile: Path):
    webdriver = pytest.importorskip("selenium.webdriver", reason="the browser test needs selenium")
    from selenium.webdriver.chrome.service import Service

    _wait_for_the_browser_install()
    missing = [p for p in (CHROMIUM, CHROMEDRIVER) if not Path(p).exists()]
    if missing:
        pytest.skip(f"no {' and '.join(missing)} (Debian: apt-get install chromium chromium-driver)")
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    # without the background-networking flags Chromium waits on the closed network
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--window-size=1400,1200", f"--user-data-dir={profile}"):
        opts.add_argument(flag)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    driver.set_page_load_timeout(120)
    return driver


def _until(driver, script: str, timeout: float = 60.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = driver.execute_script(script)
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"not true within {timeout} s: {script}")


LINE_X = "const g = document.getElementById('castsim-view'); return Array.from(g._fullData[1].x);"
LINE_X_CHANGED = "const x = Array.from(document.getElementById('castsim-view')._fullData[1].x);"


def test_the_page_in_headless_chromium(page, casts, tmp_path):
    from PIL import Image
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    from castsim.views import html_view

    driver = _browser(tmp_path / "profile")
    try:
        driver.get(page.as_uri())
        _until(driver, "const g = document.getElementById('castsim-view');"
                       "return !!(window.Plotly && g && g._fullLayout && g._fullData.length);")
        # offline: nothing but the file itself was fetched
        fetched = driver.execute_script("return performance.getEntriesByType('resource').map(e => e.name);")
        assert all(u.startswith(("file:", "data:")) for u in fetched), fetched
        before = driver.execute_script(LINE_X)
        assert driver.execute_script("return document.getElementById('castsim-view')._fullLayout.sliders[0].active") == 0
        rail = driver.find_element(By.CSS_SELECTOR, ".slider-rail-rect")
        ActionChains(driver).move_to_element_with_offset(rail, int(rail.size["width"] * 0.3), 0).click().perform()
        active = _until(driver, "return document.getElementById('castsim-view')._fullLayout.sliders[0].active")
        after = _until(driver, f"{LINE_X_CHANGED} const b = {before}; return x.some((v, i) => v !== b[i]) ? x : null;")
        # the plotted line is the recorded snapshot of the slider's frame
        recs, data = _data(casts)
        times = html_view.frame_times(data, html_view.FPS)
        ts, pos = recs[0].shapes("line")
        want = pos[np.searchsorted(ts, times[active] + 1e-12, side="right") - 1][:, 0]
        np.testing.assert_allclose(after, want, rtol=0, atol=0)
        shot = tmp_path / "shot.png"
        assert driver.save_screenshot(str(shot))
        colours = Image.open(shot).convert("RGB").getcolors(maxcolors=1 << 20)
        assert colours is not None and len(colours) > 50, f"{len(colours or [])} colours: blank page?"
        errors = [e for e in driver.get_log("browser") if e.get("level") == "SEVERE"]
        assert not errors, errors
    finally:
        driver.quit()


REPO = Path(__file__).resolve().parents[2]
DOC_BLOCKS = (("docs/README-outputs.md", "## An interactive page: `castsim view`"),
              ("docs/README-views.md", "## The interactive page: `castsim view`"))


def _bash_block(path: Path, heading: str) -> list[str]:
    """The commands of the first ```bash block after ``heading``."""
    import re

    text = path.read_text()
    body = re.search(r"```bash\n(.*?)```", text[text.index(heading):], re.S).group(1)
    return [c.split("  #", 1)[0].strip() for c in body.splitlines() if c.strip()]


@pytest.mark.parametrize("doc,heading", DOC_BLOCKS, ids=[d for d, _ in DOC_BLOCKS])
def test_the_documented_view_commands_run_as_shown(doc, heading, casts, tmp_path):
    """Each command of the block, on copies of the two casts under the names it reads."""
    import shlex

    cmds = _bash_block(REPO / doc, heading)
    assert cmds and all(c.startswith("castsim view ") for c in cmds), cmds
    for cmd in cmds:
        words = shlex.split(cmd)
        for i, name in enumerate(w for w in words if w.endswith(".mcap")):
            shutil.copy(casts[i % len(casts)], tmp_path / name)
        out = tmp_path / words[words.index("-o") + 1]
        rc, text, err = _view(*[str(tmp_path / w) if w.endswith((".mcap", ".html")) else w for w in words[2:]])
        assert rc == 0, (cmd, err)
        assert out.stat().st_size > 1_000_000 and "wrote" in text, cmd
