"""`castsim animate --follow loop --zoom Z` and the ground: the axes of each frame follow the
loop front (the synthetic cast's loop moves forward at 10 m/s), a zoom divides their sides,
and the ground of the recorded scenario (``environment.ground``) is drawn at its y."""
from __future__ import annotations

import numpy as np
import pytest

from castsim.protocol import codec
from castsim.recorder.reader import Recording
from castsim.recorder.synthetic import fake_cast
from castsim.recorder.writer import McapRecorder
from castsim.services.scenario_model import GROUND
from castsim.views.animate import build_animation, cast_frames, frame_boxes
from castsim.views.cli import main
from castsim.views.framing import follow_box, recorded_ground


def _record(path, scenario: str):
    with McapRecorder(path, run="c") as r:
        r.add_scenario(scenario, "fake")
        for suffix, msg in fake_cast(windows=200, shape_every=20):
            r.write(f"castsim/c/{suffix}", codec.encode(msg))
    return Recording.open(path)


def _ground(fig):
    (ax,) = fig.axes
    lines = [ln for ln in ax.get_lines() if ln.get_gid() == "ground"]
    assert len(lines) == 1, "no ground line drawn"
    return ax, lines[0]


def test_following_axes_move_with_the_loop_front_and_the_ground_is_drawn(tmp_path):
    rec = _record(tmp_path / "c.mcap", 'name = "fake"\n[environment]\nground = -2.0\n')
    frames = cast_frames(rec)
    fig, draw, n = build_animation(rec, follow="loop")
    ax, ground = _ground(fig)
    assert list(ground.get_ydata()) == [-2.0, -2.0]
    centres = []
    for i in range(n):
        draw(i)
        (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
        assert np.allclose([x0, x1, y0, y1], np.ravel(follow_box([frames.line[i]])), rtol=0, atol=1e-12)
        front = frames.line[i][np.argmax(frames.line[i][:, 0])]
        assert x0 < front[0] < x1 and y0 < front[1] < y1, (i, front, (x0, x1), (y0, y1))
        centres.append((x0 + x1) / 2)
    # the loop front moves forward, so do the axes: by at least the front's travel less a box side
    travel = frames.line[-1][:, 0].max() - frames.line[0][:, 0].max()
    assert travel > 1.0 and np.all(np.diff(centres) > 0)
    assert centres[-1] - centres[0] > travel - 2 * (x1 - x0)
    fixed = frame_boxes(frames, ground=-2.0)
    assert np.ptp(fixed, axis=0).max() == 0.0 and fixed[0, 1, 0] < -2.0  # still, the ground in view


def test_zoom_divides_the_sides_and_keeps_the_front_in_view(tmp_path):
    rec = _record(tmp_path / "c.mcap", 'name = "fake"\n')
    frames = cast_frames(rec)
    for follow in ("none", "loop"):
        one, two = frame_boxes(frames, follow=follow), frame_boxes(frames, follow=follow, zoom=2.0)
        assert np.allclose(np.diff(two, axis=2), np.diff(one, axis=2) / 2, rtol=1e-12, atol=0)
    two = frame_boxes(frames, follow="loop", zoom=4.0)
    for p, ((x0, x1), (y0, y1)) in zip(frames.line, two):
        front = p[np.argmax(p[:, 0])]
        assert x0 <= front[0] <= x1 and y0 <= front[1] <= y1
    fig, _, _ = build_animation(rec)
    ax, ground = _ground(fig)   # no environment.ground recorded: the default
    assert list(ground.get_ydata()) == [GROUND, GROUND] and ax.get_ylim()[0] < GROUND


def test_the_cli_writes_a_following_zoomed_gif_and_refuses_a_bad_zoom(tmp_path, capsys):
    _record(tmp_path / "c.mcap", 'name = "fake"\n')
    out = tmp_path / "c.gif"
    assert main(["animate", str(tmp_path / "c.mcap"), "-o", str(out), "--follow", "loop", "--zoom", "2",
                 "--every", "5", "--dpi", "20", "-q"]) == 0
    from PIL import Image

    assert Image.open(out).n_frames == 2
    for bad in (["--zoom", "0"], ["--zoom", "nan"], ["--follow", "fly"]):
        with pytest.raises(SystemExit) as exc:
            main(["animate", str(tmp_path / "c.mcap"), "-o", str(tmp_path / "d.gif"), *bad])
        assert exc.value.code == 2
    assert "--zoom" in capsys.readouterr().err and not (tmp_path / "d.gif").exists()


@pytest.mark.parametrize("scenario, ground", [
    ('name = "fake"\n[environment]\nground = -2.0\n', -2.0),
    ('name = "fake"\n', GROUND),                                   # absent: the model's default
    ('name = "fake"\n[environment]\nground = "low"\n', GROUND),    # not a number
    ('name = "fake"\n[environment]\nground = true\n', GROUND),
    ('name = "fake"\n[environment]\nground = -1e9\n', GROUND),     # outside the key's range
    ('name = "fake\n[environment', GROUND),                        # not TOML
])
def test_recorded_ground_reads_the_recording_s_scenario_and_distrusts_it(tmp_path, scenario, ground):
    """One place composes a recording's ground (animate and view call it with the recording)."""
    assert recorded_ground(_record(tmp_path / "c.mcap", scenario)) == ground
