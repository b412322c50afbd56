"""The one-way wire end to end (issue 22 item 3, `castsim.protocol.batch`): a real one-way
cast over Zenoh (rod, line, orchestrator, recorder as processes) puts each credit's tips,
forces and diagnostics as one batch per key; the recording holds the batches verbatim and
reads back as one message per window, bit for bit those of the same cast in one process
(no Zenoh, no batches), and the recorder's streamed metrics are the file's."""
from __future__ import annotations

import math

from castsim.protocol import batch, codec, keys
from castsim.recorder.reader import Recording
from castsim.services.launcher import launch, launch_in_process
from castsim.services.analysis.metrics import recording_metrics
from castsim.services.orchestrator.coupling import CREDIT
from castsim.services.scenario import load_scenario


def test_a_one_way_cast_over_zenoh_is_batched_and_recorded_losslessly(tmp_path):
    sc = load_scenario("flexible-regularised").with_overrides({"run.duration": 0.2})
    n = int(sc.n_windows)
    assert sc.coupling.scheme == "one-way" and n == 200
    z = launch(sc, run="wirez", out=tmp_path / "z.mcap", log_dir=tmp_path)
    i = launch_in_process(sc, run="wirez", out=tmp_path / "i.mcap")
    rz, ri = Recording.open(tmp_path / "z.mcap"), Recording.open(tmp_path / "i.mcap")
    assert rz.ending == "completed" and rz.metadata["recording"]["invalid"] == "0"
    for suffix in ("rod/tip", "line/tip_force", "line/diagnostics"):
        key = keys.tip("wirez") if suffix == "rod/tip" else f"castsim/wirez/{suffix}"
        raw = rz.raw(key)
        batches = [batch.decode(m.data) for m in raw if batch.is_batch(m.data)]
        # the credit's ramp (1, 1, 2, 4, …) then CREDIT windows a put: far fewer puts than windows
        assert batches and len(raw) <= 2 + math.ceil(n / CREDIT) + 4, (suffix, len(raw))
        assert sum(b.count for b in batches) + (len(raw) - len(batches)) == n
        got, want = rz.messages(key), ri.messages(key)
        assert rz.count(key) == n and [m.window for m in got] == list(range(n))
        assert [codec.encode(m) for m in got] == [codec.encode(m) for m in want], suffix
    metrics = recording_metrics(rz)
    for name, value in metrics.items():  # the recorder's stream (it read the batches) = the file's = in one process
        for other in (z["recorded_metrics"][name], i["recorded_metrics"][name]):
            assert (math.isnan(value) and math.isnan(other)) or value == other, name
