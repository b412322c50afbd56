"""Animate a recorded cast (``castsim animate``): rod and line from the recorded Shape
messages, at equal aspect, with the sim time, the fly's trail and the ground.

The axes are fixed over the whole cast, the ground in view, or follow the loop (``follow``),
either magnified by ``zoom`` (`frame_boxes`); the ground (``environment.ground`` of the
recorded scenario) is a line at its y. Frames are the committed shape windows (one per
Shape snapshot of the line, the rod drawn from its snapshot of the same window, or the
nearest one), every ``every``-th of
them: ``ceil(n_snapshots / every)`` frames. The fly is the line's last node; its trail
is its path through the frames shown so far. Written with matplotlib.animation: MP4 by
FFMpegWriter (needs ``ffmpeg`` on PATH), GIF by PillowWriter (Pillow is a dependency
of matplotlib). Headless (Agg canvas, no pyplot state).
"""
from __future__ import annotations

import math
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from castsim.recorder.errors import RecorderError
from castsim.recorder.reader import Recording

from .framing import FOLLOW, ZOOM_MAX

__all__ = ["AnimateError", "Frames", "FOLLOW", "cast_frames", "frame_boxes", "build_animation", "animate", "animation_title", "ffmpeg_available", "default_suffix", "FORMATS"]

FORMATS = (".gif", ".mp4")


class AnimateError(RecorderError):
    """The recording cannot be animated (no shapes, a bad argument, cannot write)."""


def ffmpeg_available() -> bool:
    return shutil.which("ffmpeg") is not None


def default_suffix() -> str:
    """".mp4" when ffmpeg is on PATH, else ".gif"."""
    return ".mp4" if ffmpeg_available() else ".gif"


@dataclass(frozen=True)
class Frames:
    """What is drawn: t (k,) s; line (k, n, 2) m or None; rod (k, r, 2) m or None."""

    t: np.ndarray
    line: np.ndarray | None
    rod: np.ndarray | None

    def __len__(self) -> int:
        return len(self.t)

    def limits(self, margin: float = 0.05) -> tuple[tuple[float, float], tuple[float, float]]:
        """(x, y) limits (m) holding every drawn point, widened by ``margin`` of the span."""
        pts = np.concatenate([a.reshape(-1, 2) for a in (self.line, self.rod) if a is not None])
        pts = pts[np.isfinite(pts).all(axis=1)]
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        pad = margin * max(float(np.max(hi - lo)), 0.1)
        return (float(lo[0] - pad), float(hi[0] + pad)), (float(lo[1] - pad), float(hi[1] + pad))


def cast_frames(rec: Recording, every: int = 1) -> Frames:
    """The frames of ``rec``: the line's snapshot times (the rod's when no line shape is
    recorded), every ``every``-th, the other body at its nearest snapshot."""
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise AnimateError(f"every: {every!r} must be an integer >= 1")
    got: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for body in ("line", "rod"):
        if rec.has(f"{body}/shape"):
            t, pos = rec.shapes(body)
            if len(t):
                got[body] = (t, pos)
    if not got:
        raise AnimateError(f"{rec.path} holds no rod or line shapes (rod/shape, line/shape): nothing to animate")
    lead = "line" if "line" in got else "rod"
    t = got[lead][0][::every]
    out: dict[str, np.ndarray | None] = {"line": None, "rod": None}
    for body, (tb, pos) in got.items():
        idx = np.abs(tb[None, :] - t[:, None]).argmin(axis=1)
        out[body] = pos[idx]
    return Frames(t=np.asarray(t, dtype=float), line=out["line"], rod=out["rod"])


def animation_title(rec: Recording, title: str | None = None) -> str:
    """Every frame's title: ``title`` (default the scenario's name) and, one line each, what
    its numbers are not (`castsim.views.analysis.cast_marks`: not converged, cut short)."""
    from .analysis import cast_marks

    return "\n".join([title or (rec.scenario_name or rec.path.stem), *cast_marks(rec)])


def frame_boxes(frames: Frames, *, follow: str = "none", zoom: float = 1.0,
                ground: float | None = None) -> np.ndarray:
    """(k, 2, 2) m: each frame's ([x0, x1], [y0, y1]) axis limits. Fixed (`Frames.limits`, down
    to ``ground`` when given), magnified ``zoom`` times about its centre; or, with
    ``follow="loop"``, the follow box of the frame's line, magnified about the line's front (its
    forward-most node stays in view; `castsim.views.framing.zoom`)."""
    from .framing import follow_box
    from .framing import zoom as zoomed

    if follow not in FOLLOW:
        raise AnimateError(f"follow: {follow!r} must be one of {', '.join(FOLLOW)}")
    if isinstance(zoom, bool) or not (isinstance(zoom, (int, float)) and math.isfinite(zoom) and 0 < zoom <= ZOOM_MAX):
        raise AnimateError(f"zoom: {zoom!r} must be in (0, {ZOOM_MAX:g}]")
    if follow == "loop":
        if frames.line is None:
            raise AnimateError("follow: 'loop' needs line shapes (line/shape); this recording has the rod's only")
        return np.array([zoomed(follow_box([p]), zoom, _front(p)) for p in frames.line], dtype=float)
    (x0, x1), (y0, y1) = frames.limits()
    if ground is not None and ground < y0:  # the ground in view, below the lowest point
        y0 = ground - 0.05 * (y1 - ground)
    return np.array([zoomed(([x0, x1], [y0, y1]), zoom)] * len(frames), dtype=float)


def _front(line: np.ndarray) -> tuple[float, float] | None:
    """m: the forward-most finite node of ``line`` (n, 2); None when it has none."""
    ok = np.isfinite(line).all(axis=1)
    if not ok.any():
        return None
    p = line[ok][int(np.argmax(line[ok][:, 0]))]
    return float(p[0]), float(p[1])


def build_animation(rec: Recording, *, every: int = 1, follow: str = "none", zoom: float = 1.0,
                    title: str | None = None):
    """(figure, draw, n): the animation's Agg figure and ``draw(i)`` that shows frame ``i`` of
    ``n`` (rod, line, fly and trail, time stamp, the axis limits of `frame_boxes`); the ground
    of the recorded scenario (`castsim.views.framing.recorded_ground`) is a line at its y."""
    from .framing import recorded_ground

    frames = cast_frames(rec, every)
    ground = recorded_ground(rec)
    boxes = frame_boxes(frames, follow=follow, zoom=zoom, ground=ground)
    (x0, x1), (y0, y1) = boxes[0]
    width = 10.0
    height = min(8.0, max(3.2, width * (y1 - y0) / max(x1 - x0, 1e-9) + 1.2))
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.set_aspect("equal", adjustable="box")
    ax.grid(True, color="0.88", lw=0.6)
    ax.set_axisbelow(True)
    ax.set(xlabel="x (m)", ylabel="y (m)")
    head = animation_title(rec, title)
    ax.set_title(head, fontsize=10, color="darkorange" if "\n" in head else "black")
    ax.axhline(ground, color="olivedrab", lw=1.5, label=f"ground (y = {ground:g} m)", gid="ground")
    rod_line, = ax.plot([], [], color="saddlebrown", lw=3.0, solid_capstyle="round", label="rod")
    fly_line, = ax.plot([], [], color="goldenrod", lw=1.4, label="line")
    trail, = ax.plot([], [], color="tab:blue", lw=0.8, alpha=0.6, label="fly trail")
    fly_dot, = ax.plot([], [], "o", color="tab:red", ms=4, label="fly")
    stamp = ax.text(0.01, 0.97, "", transform=ax.transAxes, va="top", family="monospace", fontsize=10)
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    fly = frames.line[:, -1, :] if frames.line is not None else None

    def draw(i: int):
        (bx0, bx1), (by0, by1) = boxes[i]
        ax.set_xlim(bx0, bx1)
        ax.set_ylim(by0, by1)
        if frames.rod is not None:
            rod_line.set_data(frames.rod[i, :, 0], frames.rod[i, :, 1])
        if frames.line is not None and fly is not None:
            fly_line.set_data(frames.line[i, :, 0], frames.line[i, :, 1])
            trail.set_data(fly[: i + 1, 0], fly[: i + 1, 1])
            fly_dot.set_data([fly[i, 0]], [fly[i, 1]])
        stamp.set_text(f"t = {frames.t[i]:.3f} s")
        return rod_line, fly_line, trail, fly_dot, stamp

    draw(0)
    return fig, draw, len(frames)


def animate(rec: Recording, out: str | Path, *, fps: float = 20.0, every: int = 1, dpi: int = 80,
            title: str | None = None, progress: Callable[[int, int], None] | None = None,
            follow: str = "none", zoom: float = 1.0) -> tuple[Path, int]:
    """Write the animation of ``rec`` to ``out`` (.gif or .mp4); returns (path, frames).
    ``follow`` and ``zoom``: the axes of `frame_boxes`. ``progress(i, n)`` is called after each frame."""
    from matplotlib import animation

    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in FORMATS:
        raise AnimateError(f"out: {out} must end in {' or '.join(FORMATS)}")
    if not (math.isfinite(fps) and 0 < fps <= 120):
        raise AnimateError(f"fps: {fps!r} must be in (0, 120]")
    if not (isinstance(dpi, int) and 10 <= dpi <= 600):
        raise AnimateError(f"dpi: {dpi!r} must be an integer in [10, 600]")
    if suffix == ".mp4" and not ffmpeg_available():
        raise AnimateError(f"out: {out}: MP4 needs ffmpeg on PATH (not found); write a .gif instead")
    fig, draw, n = build_animation(rec, every=every, follow=follow, zoom=zoom, title=title)

    anim = animation.FuncAnimation(fig, draw, frames=n, interval=1000.0 / fps, blit=False, repeat=False)
    writer = (animation.FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p"])
              if suffix == ".mp4" else animation.PillowWriter(fps=fps))
    tmp = out.with_name(out.stem + ".part" + suffix)
    try:
        anim.save(str(tmp), writer=writer, dpi=dpi,
                  progress_callback=(lambda i, total: progress(i + 1, total)) if progress else None)
        tmp.replace(out)
    except (OSError, RuntimeError, ValueError) as exc:
        tmp.unlink(missing_ok=True)
        raise AnimateError(f"out: cannot write {out}: {exc}") from exc
    return out, n
