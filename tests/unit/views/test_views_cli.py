"""castsim inspect / plot / compare, and the figures of merit behind compare."""
from __future__ import annotations

import json
import math
import tomllib

import numpy as np
import pytest

from castsim.protocol import codec
from castsim.views.analysis import cast_figures, loop_heights
from castsim.views.cli import main
from castsim.views.inspect import format_inspect
from castsim.views.plots import parse_times
from castsim.recorder.reader import Recording
from castsim.recorder.synthetic import fake_cast, u_loop
from castsim.recorder.conventions import software_version
from castsim.recorder.writer import McapRecorder

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
SCENARIO = 'name = "fake flexible"\n[rod]\nlength = 2.7\n'


def record(path, run="c", suffixes=None, **cast):
    counts: dict[str, int] = {}
    with McapRecorder(path, run=run) as rec:
        rec.add_scenario(SCENARIO, "fake flexible")
        for suffix, msg in fake_cast(**cast):
            if suffixes is not None and suffix not in suffixes:
                continue
            key = f"castsim/{run}/{suffix}"
            counts[key] = counts.get(key, 0) + 1
            rec.write(key, codec.encode(msg))
    return counts


def test_inspect_text_names_channels_counts_span_scenario(tmp_path, capsys):
    path = tmp_path / "a.mcap"
    counts = record(path, windows=50, shape_every=10)
    assert main(["inspect", str(path)]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    for key, n in counts.items():
        row = next(ln for ln in lines if ln.strip().startswith(key + " "))
        assert row.split()[1] in ("tip_kinematics", "tip_force", "shape", "line_diagnostics", "status")
        assert int(row.split()[2]) == n
    assert "time span: 0.001 .. 0.05 s" in out
    assert "scenario:  fake flexible" in out and "  | length = 2.7" not in out  # TOML with --scenario only
    assert f"version={software_version()}" in out and "state:     finalized" in out
    assert lines[0] == "provenance:" and lines.index("provenance:") < lines.index(f"file:      {path}")
    assert main(["inspect", "--scenario", str(path)]) == 0
    out = capsys.readouterr().out
    assert "\nlength = 2.7\n" in out and tomllib.loads(out) == tomllib.loads(SCENARIO)  # copyable TOML


def test_inspect_json_and_unfinalized(tmp_path, capsys):
    path = tmp_path / "a.mcap"
    counts = record(path, windows=50)
    assert main(["inspect", "--json", str(path)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert {c["key"]: c["count"] for c in doc["channels"]} == counts
    assert doc["finalized"] is True and doc["scenario"]["toml"] == SCENARIO
    assert doc["time_span"] == pytest.approx([0.001, 0.05])
    # an unfinalized copy says what was recovered
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:-200])
    text = format_inspect(Recording.open(cut))
    assert "not finalized: recovered" in text
    # ... and is not reported as fine: exit 1, the problem named, in text and JSON
    assert main(["inspect", "--json", str(cut)]) == 1
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert doc["finalized"] is False and "not finalized" in doc["problem"] and str(cut) in captured.err


def test_inspect_missing_file_fails_cleanly(tmp_path, capsys):
    assert main(["inspect", str(tmp_path / "none.mcap")]) == 2  # a usage error: exit 2
    assert capsys.readouterr().err.strip() == f"castsim inspect: error: {tmp_path / 'none.mcap'}: no such file"


def test_plot_renders_png(tmp_path, capsys):
    path = tmp_path / "cast.mcap"
    record(path, windows=120, shape_every=20)
    png = tmp_path / "cast.png"
    assert main(["plot", str(path), "--out", str(png), "--times", "0.02,0.06,0.1"]) == 0
    data = png.read_bytes()
    assert data[:8] == PNG_MAGIC and len(data) > 10_000
    # default output name and times, and a recording holding only the rod tip
    only_tip = tmp_path / "tip.mcap"
    record(only_tip, suffixes={"rod/tip"}, windows=30)
    assert main(["plot", str(only_tip)]) == 0
    assert (tmp_path / "tip.png").read_bytes()[:8] == PNG_MAGIC
    assert main(["plot", str(path), "--times", "a,b"]) == 1
    assert "--times" in capsys.readouterr().err


def test_loop_height_of_exact_u_shapes():
    for r in (0.1, 0.35, 1.0):
        p = u_loop(81, front_x=5.0, radius=r, lower_length=4.0, upper_length=3.0, y0=0.7)
        assert loop_heights(p[None])[0] == pytest.approx(2 * r, rel=1e-12)
    straight = np.column_stack([np.linspace(0, 10, 20), np.zeros(20)])
    assert math.isnan(loop_heights(straight[None])[0])  # not folded: no loop


def test_compare_table_and_plot(tmp_path, capsys):
    a, b = tmp_path / "rigid.mcap", tmp_path / "flex.mcap"
    record(a, windows=200, loop_radius=0.3, shape_every=25)
    record(b, windows=200, loop_radius=0.6, shape_every=25, iterations=1)
    fa, fb = cast_figures(Recording.open(a)), cast_figures(Recording.open(b))
    # fake fly speed 20 sin(pi t / 0.2): peak 20 m/s at t = 0.1 s (a sample point)
    assert fa.peak_fly_speed == pytest.approx(20.0, rel=1e-12) and fa.peak_fly_time == pytest.approx(0.1)
    assert fa.loop_height == pytest.approx(0.6) and fb.loop_height == pytest.approx(1.2)
    assert (fa.mean_iterations, fb.mean_iterations) == (2.0, 1.0)
    # rigid rod of 2.7 m: the tip stays on the circle; peak tip speed = L max(dθ/dt)
    tip = Recording.open(a).tip()
    assert np.allclose(np.linalg.norm(tip["pos"], axis=1), 2.7, atol=2e-3)
    png = tmp_path / "cmp.png"
    assert main(["compare", str(a), str(b), "--out", str(png)]) == 0
    out = capsys.readouterr().out
    row = next(ln for ln in out.splitlines() if ln.startswith("| coupling iterations / window (mean)"))
    assert [float(v.split()[0]) for v in row.strip("|").split("|")[1:]] == pytest.approx([2.0, 1.0])
    assert row.strip("|").split("|")[2].split()[1] == "(-50.0%)"  # the change against the first
    # fake fly speed 20 sin(pi t / 0.2): its raw peak, 20 m/s, in the metrics' row
    row = next(ln for ln in out.splitlines() if ln.startswith("| fly speed, raw peak"))
    assert float(row.strip("|").split("|")[1]) == pytest.approx(20.0)
    assert png.read_bytes()[:8] == PNG_MAGIC
    assert main(["compare", str(a), str(b), "--json", "--out", ""]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [r["label"] for r in doc["runs"]] == ["rigid", "flex"]  # identical scenarios: by file name
    assert doc["runs"][0]["metrics"]["fly_speed_raw_peak"] == pytest.approx(20.0) and doc["scenario_diff"] == {}


def test_parse_times():
    assert parse_times("0.1, 0.25,1") == [0.1, 0.25, 1.0]
    for bad in ("", "x", "0.1,nan"):
        with pytest.raises(ValueError, match="--times"):
            parse_times(bad)


def test_compare_writes_a_picture_only_when_asked(tmp_path, capsys, monkeypatch):
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    record(a, windows=50, shape_every=10)
    record(b, windows=50, shape_every=10, loop_radius=0.6)
    monkeypatch.chdir(tmp_path)
    for _ in range(2):  # a second compare works as the first (no compare.png in the way)
        assert main(["compare", str(a), str(b)]) == 0
        out = capsys.readouterr().out
        assert "| metric" in out and "wrote" not in out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.mcap", "b.mcap"]


@pytest.mark.parametrize("argv", [["inspect", "{m}"], ["plot", "{m}"], ["compare", "{ok}", "{m}"],
                                  ["export-foxglove", "{m}", "-o", "{d}/o.mcap"], ["recover", "{m}", "-o", "{d}/o.mcap"],
                                  ["animate", "{m}"], ["export-csv", "{m}", "-o", "{d}/csv"]])
def test_a_missing_input_file_is_a_usage_error(tmp_path, capsys, argv):
    ok = tmp_path / "ok.mcap"
    record(ok, windows=20, shape_every=10)
    missing = tmp_path / "missing.mcap"
    args = [a.format(m=missing, ok=ok, d=tmp_path) for a in argv]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"castsim {argv[0]}: error: {missing}: no such file", err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ok.mcap"]  # nothing written


def test_compare_shows_a_time_change_in_ms_and_a_speed_change_in_percent(tmp_path, capsys):
    """The recorded span (s) of a 0.2 s and a 0.15 s recording: -50.0 ms, not -25.0 %; the
    raw fly-speed peak (m/s) keeps its relative change."""
    a, b = tmp_path / "long.mcap", tmp_path / "short.mcap"
    record(a, windows=200, shape_every=25)
    record(b, windows=150, shape_every=25)
    assert main(["compare", str(a), str(b)]) == 0
    out = capsys.readouterr().out
    span = next(ln for ln in out.splitlines() if ln.startswith("| recorded span (s)"))
    cell = span.strip("|").split("|")[2].split()
    assert float(cell[0]) == pytest.approx(0.149) and cell[1:] == ["(-50.0", "ms)"], span  # windows 1..150 ms
    assert "%" not in span
    fly = next(ln for ln in out.splitlines() if ln.startswith("| fly speed, raw peak"))
    va, vb = (float(c.split()[0]) for c in fly.strip("|").split("|")[1:3])
    assert fly.strip("|").split("|")[2].split()[1] == f"({100 * (vb - va) / abs(va):+.1f}%)", fly


def test_change_text_of_a_time_is_its_difference_in_ms():
    from castsim.views.compare_table import change_text, difference_unit

    assert change_text(0.512, 0.5, "s") == " (+12.0 ms)" and change_text(0.5, 0.5, "s") == " (+0.0 ms)"
    assert change_text(21.0, 20.0, "m/s") == " (+5.0%)" and change_text(1.0, 0.0, "m") == ""
    assert change_text(math.nan, 0.5, "s") == "" and difference_unit("s") == (1e3, "ms")
    assert difference_unit("m/s") == (1.0, "m/s")
