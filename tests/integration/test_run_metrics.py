"""The run summary's metrics are those of the recording (issue 13: without reading the
file back). The recorder computes them from the decoded messages it wrote and returns
them in its Finish Ack (over Zenoh); the in-process recorder does the same. Both must
equal `recording_metrics` of the finished file, to the bit, NaN where undefined."""
from __future__ import annotations

import math

from castsim.recorder.reader import Recording
from castsim.services.launcher import launch, launch_in_process
from castsim.services.analysis.metrics import METRICS, recording_metrics
from castsim.services.scenario import load_scenario


def _same(a: dict, b: dict) -> None:
    assert set(a) == set(b) == {m.name for m in METRICS}
    for name in a:
        x, y = a[name], b[name]
        assert (math.isnan(x) and math.isnan(y)) or x == y, (name, x, y)


def test_the_recorders_metrics_over_zenoh_are_the_files(tmp_path):
    sc = load_scenario("flexible-regularised").with_overrides({"run.duration": 0.3})
    out = tmp_path / "z.mcap"
    res = launch(sc, run="metricsz", out=out, log_dir=tmp_path)
    assert res["recorded_metrics"] is not None, "the recorder's Finish Ack carried no metrics"
    want = recording_metrics(Recording.open(out))
    _same(res["recorded_metrics"], want)
    assert sum(not math.isnan(v) for v in want.values()) >= 5  # most are defined on this cast


def test_the_in_process_metrics_are_the_files(tmp_path):
    sc = load_scenario("flexible-regularised").with_overrides({"run.duration": 0.3})
    out = tmp_path / "i.mcap"
    res = launch_in_process(sc, run="metricsi", out=out)
    _same(res["recorded_metrics"], recording_metrics(Recording.open(out)))


def test_the_streamed_metrics_keep_the_last_iteration_of_each_window(tmp_path):
    """Implicit coupling republishes every window once per iteration: the stream commits
    the last message of a window when the next window starts, as the file's views do."""
    sc = load_scenario("rigid").with_overrides({"run.duration": 0.7, "coupling.scheme": "implicit",
                                                "coupling.shape_every": 1, "line.n_elements": 120})  # cheaper line
    out = tmp_path / "impl.mcap"
    res = launch_in_process(sc, run="metricsimpl", out=out)   # the same stream as the recorder's
    rec = Recording.open(out)
    tips = rec.messages(rec.key("rod/tip"))
    assert len(tips) > len(rec.tip()["t"]), "no window was republished: the test proves nothing"
    want = recording_metrics(rec)
    assert res["recorded_metrics"] is not None
    _same(res["recorded_metrics"], want)
    assert not math.isnan(want["turnover_time"]) and not math.isnan(want["counter_flex"])
