"""``castsim view``: recorded casts as one self-contained interactive HTML page (Plotly, offline).

The page holds plotly.js itself (no CDN: it opens with the network off) and:

- the cast: rod and line of every recording on one time slider (Plotly frames, play/pause),
  at equal aspect in fixed axes, one colour per recording, labelled by file (and scenario),
  with the ground (``environment.ground`` of each recorded scenario) as a line in both cast panels;
- following the loop: the same frames in axes that follow the line's front, the box around
  the nodes less than `FOLLOW_BEHIND` m behind each line's forward-most node;
- speeds against time: the rod tip's (every rod sub-step sample) and the fly's (the line's
  free end at window ends), with a marker of the slider's time, and measured points when
  given (`MeasuredPoint`: by default the measured Cast #1's for a ``cast1`` recording,
  `cast1_points`);
- the metrics table: `castsim compare`'s rows and values (`castsim.views.compare_table`), headed by
  how each run ended and whether its metrics are converged
  (`castsim.services.analysis.converge.resolution_note` of the recorded scenario).

Frames are taken at ``fps`` per simulated second (default `FPS`): frame k shows each
recording's last line and rod snapshot at or before t0 + k/fps; a recording that ended
earlier keeps its last snapshot. Times in s, positions in m, speeds in m/s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from castsim.errors import SetupError
from castsim.recorder.reader import Recording
from castsim.services.scenario_model import GROUND

from .framing import FOLLOW_BEHIND, follow_box, recorded_ground
from .framing import bounds as _bounds

__all__ = ["FPS", "MAX_FRAMES", "FOLLOW_BEHIND", "MeasuredPoint", "CastData", "cast_data", "cast1_points",
           "frame_times", "build_figure", "write_html", "require_plotly"]

FPS = 30.0
"""Default frames per simulated second (a 1 s cast: 30 frames)."""
MAX_FRAMES = 3000
"""Most frames one page holds (bounds its size; refused beyond, naming --fps)."""
def require_plotly() -> Any:
    """The plotly package; `SetupError` naming the extra when it is not installed."""
    try:
        import plotly  # noqa: F401
        import plotly.graph_objects as go
    except ImportError:
        raise SetupError("needs plotly, which is not installed: pip install 'castsim[view]'") from None
    return go


@dataclass(frozen=True)
class MeasuredPoint:
    """A measured rod-tip speed to plot: ``name`` (event), ``t`` s on the recording's time
    axis, ``speed`` m/s."""

    name: str
    t: float
    speed: float


@dataclass
class CastData:
    """One recording prepared for the page. Shapes: ``line_pos`` (m, n, 2), ``rod_pos``
    (m', n', 2) at ``line_t`` (m,), ``rod_t`` (m',); speeds (k,) at their times."""

    label: str
    line_t: np.ndarray
    line_pos: np.ndarray
    rod_t: np.ndarray
    rod_pos: np.ndarray
    tip_t: np.ndarray
    tip_speed: np.ndarray
    fly_t: np.ndarray
    fly_speed: np.ndarray
    values: dict[str, float]
    status: str
    convergence: str
    measured: list[MeasuredPoint] = field(default_factory=list)
    ground: float = GROUND   # m: environment.ground of the recorded scenario (`framing.recorded_ground`)


def _empty_shapes() -> tuple[np.ndarray, np.ndarray]:
    return np.zeros(0), np.zeros((0, 0, 2))


def _shapes(rec: Recording, body: str) -> tuple[np.ndarray, np.ndarray]:
    if not rec.has(f"{body}/shape"):
        return _empty_shapes()
    t, pos = rec.shapes(body)
    return (t, pos) if len(t) else _empty_shapes()


def _tip_speed(rec: Recording) -> tuple[np.ndarray, np.ndarray]:
    """The tip's speed at every rod sub-step sample (the peak metric's series), else at window ends."""
    if not rec.has("rod/tip"):
        return np.zeros(0), np.zeros(0)
    s = rec.tip_samples()
    if s.get("t") is not None and len(s["t"]) >= 2:
        t, v = s["t"], s["vel"]
    else:
        tip = rec.tip()
        if not tip:
            return np.zeros(0), np.zeros(0)
        t, v = tip["t"], tip["vel"]
    order = np.argsort(t, kind="stable")
    return t[order], np.linalg.norm(v[order], axis=1)


def _fly_speed(rec: Recording) -> tuple[np.ndarray, np.ndarray]:
    if not rec.has("line/diagnostics"):
        return np.zeros(0), np.zeros(0)
    d = rec.line_diagnostics()
    if not d or not len(d["t"]):
        return np.zeros(0), np.zeros(0)
    return d["t"], np.linalg.norm(d["fly_vel"], axis=1)


def convergence_note(rec: Recording) -> str:
    """Whether the recording's metrics are converged results: the run summary's note for its
    recorded scenario, or why that cannot be said."""
    if rec.scenario_toml is None:
        return "not known to be converged (no scenario recorded)"
    from castsim.errors import CastsimError
    from castsim.services.analysis.converge import resolution_note
    from castsim.services.scenario import loads_scenario

    try:
        return resolution_note(loads_scenario(rec.scenario_toml, path=f"{rec.path} (recorded scenario)"))[1]
    except CastsimError as exc:
        return f"not known to be converged (recorded scenario not usable: {str(exc)[:120]})"


def run_status(rec: Recording, values: dict[str, float]) -> str:
    """How the run ended, for the table: FAILED, cut short before turn-over, or completed."""
    if rec.failure:
        return f"FAILED ({rec.failure}): the figures cover what was recorded"
    if not math.isfinite(values.get("turnover_time", math.nan)) and rec.has("line/shape"):
        span = rec.time_span
        upto = f" (recorded up to {span[1]:.3f} s)" if span else ""
        return f"cut short before turn-over{upto}: no turn-over time, the loop metrics are partial"
    return "completed"


def cast1_points(rec: Recording) -> list[MeasuredPoint]:
    """The measured Cast #1's rod-tip speeds at its events (`measured_cast.EVENTS`) on
    ``rec``'s time axis — the article's t = 0 at the simulated RSP (`events.find_events`, as
    ``castsim validate``) — for a recording of a scenario named ``cast1``; [] for any other,
    or when the recording has no RSP (no rod shapes or tip, a cast cut short before it)."""
    if rec.scenario_name != "cast1":
        return []
    from castsim.services.analysis import events as ev
    from castsim.services.analysis import measured_cast as mc

    try:
        rsp = ev.find_events(ev.track_from_recording(rec, mc.CHORD_BASE_S)).RSP
    except ev.MissingData:
        return []
    if not math.isfinite(rsp):
        return []
    return [MeasuredPoint(e.name, rsp + e.t, e.tip_speed) for e in mc.EVENTS]


def page_text(text: str) -> str:
    """``text`` from a file as plain text on the page: control characters escaped
    (`bounds.printable`) and ``<>&`` as entities, so that Plotly's tags (``<a href>``,
    ``<br>``) in a recorded name are shown, not followed."""
    import html

    from castsim.recorder.bounds import printable

    return html.escape(printable(text), quote=False)


def cast_data(rec: Recording, label: str,
              measured: Callable[[Recording], list[MeasuredPoint]] = cast1_points) -> CastData:
    """The page's data of one recording; ``measured(rec)``: its measured points ([] for none).
    The label, the ending and the notes (from the file) are shown as plain text (`page_text`)."""
    from .compare_table import compare_values  # compare's table: the same metrics, the same reading

    values = compare_values(rec)
    line_t, line_pos = _shapes(rec, "line")
    rod_t, rod_pos = _shapes(rec, "rod")
    tip_t, tip_speed = _tip_speed(rec)
    fly_t, fly_speed = _fly_speed(rec)
    return CastData(label=page_text(label), line_t=line_t, line_pos=line_pos, rod_t=rod_t, rod_pos=rod_pos,
                    tip_t=tip_t, tip_speed=tip_speed, fly_t=fly_t, fly_speed=fly_speed, values=values,
                    status=page_text(run_status(rec, values)), convergence=page_text(convergence_note(rec)),
                    measured=list(measured(rec)), ground=recorded_ground(rec))


def frame_times(casts: Sequence[CastData], fps: float) -> np.ndarray:
    """The frames' sim times (s): t0 + k/fps over the shapes' span of all casts (at least one
    frame); `SetupError` past `MAX_FRAMES`."""
    ts = [c.line_t for c in casts if len(c.line_t)] + [c.rod_t for c in casts if len(c.rod_t)]
    if not ts:
        return np.zeros(0)
    t0, t1 = min(float(t[0]) for t in ts), max(float(t[-1]) for t in ts)
    n = int(math.floor((t1 - t0) * fps + 1e-9)) + 1
    if n > MAX_FRAMES:
        raise SetupError(f"--fps {fps:g}: {n} frames over {t1 - t0:.3g} s, more than {MAX_FRAMES}; "
                         f"give a smaller --fps")
    return t0 + np.arange(n) / fps


def _index_at(ts: np.ndarray, t: float) -> int:
    """The last snapshot at or before ``t`` (the first one before it starts)."""
    return max(int(np.searchsorted(ts, t + 1e-12, side="right")) - 1, 0)


def _xy(pos: np.ndarray, ts: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    if not len(ts):
        return np.zeros(0), np.zeros(0)
    p = pos[_index_at(ts, t)]
    return p[:, 0], p[:, 1]


def _colour(i: int) -> str:
    from plotly.colors import qualitative

    return qualitative.Plotly[i % len(qualitative.Plotly)]


def _fmt(v: float) -> str:
    return f"{v:.4g}" if math.isfinite(v) else "-"


def metrics_table(casts: Sequence[CastData]) -> tuple[list[str], list[list[str]]]:
    """(header, columns) of the metrics table: the run's ending, whether its metrics are
    converged, then compare's rows (a metric no run has is left out), label with unit."""
    from .compare_table import compare_rows

    names, cols = ["run", "metrics"], [[c.status, c.convergence] for c in casts]
    for key, label, unit in compare_rows():
        vals = [c.values.get(key, math.nan) for c in casts]
        if not any(math.isfinite(v) for v in vals):
            continue
        names.append(f"{label.strip()} ({unit})" if unit else label.strip())
        for col, v in zip(cols, vals):
            col.append(_fmt(v))
    return ["metric", *[c.label for c in casts]], [names, *cols]


def build_figure(casts: Sequence[CastData], fps: float = FPS):
    """The page's `plotly.graph_objects.Figure`: traces, frames, slider, play/pause, table."""
    go = require_plotly()
    from plotly.subplots import make_subplots

    times = frame_times(casts, fps)
    t_first = float(times[0]) if len(times) else 0.0
    fig = make_subplots(
        rows=3, cols=2, row_heights=[0.46, 0.24, 0.30], vertical_spacing=0.11, horizontal_spacing=0.07,
        specs=[[{}, {}], [{}, {}], [{"type": "table", "colspan": 2}, None]],
        subplot_titles=("the cast (m)", f"following the loop (within {FOLLOW_BEHIND:g} m of the front)",
                        "rod-tip speed (m/s)", "fly speed, the line's free end (m/s)", ""))
    animated: list[int] = []  # trace indices that the frames update, in their order
    for i, c in enumerate(casts):
        col = _colour(i)
        for panel in (1, 2):
            for body, pos, ts, width in (("rod", c.rod_pos, c.rod_t, 4), ("line", c.line_pos, c.line_t, 1.6)):
                x, y = _xy(pos, ts, t_first)
                fig.add_trace(go.Scatter(x=x, y=y, mode="lines", line=dict(color=col, width=width),
                                         name=f"{c.label}: {body}", legendgroup=c.label,
                                         showlegend=panel == 1 and body == "line"), row=1, col=panel)
                animated.append(len(fig.data) - 1)
        fig.add_trace(go.Scatter(x=c.tip_t, y=c.tip_speed, mode="lines", line=dict(color=col, width=1.2),
                                 name=f"{c.label}: tip speed", legendgroup=c.label, showlegend=False), row=2, col=1)
        fig.add_trace(go.Scatter(x=c.fly_t, y=c.fly_speed, mode="lines", line=dict(color=col, width=1.2),
                                 name=f"{c.label}: fly speed", legendgroup=c.label, showlegend=False), row=2, col=2)
        if c.measured:
            fig.add_trace(go.Scatter(x=[p.t for p in c.measured], y=[p.speed for p in c.measured],
                                     mode="markers+text", text=[p.name for p in c.measured], textposition="top center",
                                     marker=dict(color=col, symbol="x", size=10),
                                     name=f"{c.label}: measured tip speed (Cast #1)", legendgroup=c.label),
                          row=2, col=1)
    tops = [max([float(np.nanmax(s)) for c in casts for s in (getattr(c, k),) if len(s)] + [1.0])
            for k in ("tip_speed", "fly_speed")]
    tops[0] = max([tops[0]] + [p.speed for c in casts for p in c.measured])
    for panel, top in zip((1, 2), tops):  # the slider's time on the speed plots
        fig.add_trace(go.Scatter(x=[t_first, t_first], y=[0, top], mode="lines", showlegend=False,
                                 line=dict(color="grey", width=1, dash="dot"), name="slider time",
                                 hoverinfo="skip"), row=2, col=panel)
        animated.append(len(fig.data) - 1)
    header, columns = metrics_table(casts)
    fig.add_trace(go.Table(header=dict(values=header, align="left"), cells=dict(values=columns, align="left"),
                           columnwidth=[2] + [3] * len(casts)), row=3, col=1)
    grounds = sorted({c.ground for c in casts})
    for g, panel in ((g, panel) for g in grounds for panel in (1, 2)):  # both cast panels; the fixed one holds it
        fig.add_hline(y=g, line=dict(color="olivedrab", width=1.5), row=1, col=panel, name="ground")
    xr, yr = _bounds([c.line_pos for c in casts] + [c.rod_pos for c in casts]
                     + [np.array([[0.0, g] for g in grounds])], 0.03)
    fig.update_xaxes(range=xr, row=1, col=1, title_text="x (m, forward)")
    fig.update_yaxes(range=yr, row=1, col=1, scaleanchor="x", scaleratio=1, title_text="y (m, up)")
    fig.update_yaxes(scaleanchor="x2", scaleratio=1, row=1, col=2)
    fig.update_xaxes(title_text="t (s)", row=2)
    fig.update_yaxes(rangemode="tozero", row=2)
    frames, steps = [], []
    for k, t in enumerate(times):
        data, lines_now = [], []
        for c in casts:
            for _panel in (1, 2):
                for pos, ts in ((c.rod_pos, c.rod_t), (c.line_pos, c.line_t)):
                    x, y = _xy(pos, ts, t)
                    data.append(go.Scatter(x=x, y=y))
            if len(c.line_t):
                lines_now.append(c.line_pos[_index_at(c.line_t, t)])
        data += [go.Scatter(x=[t, t], y=[0, top]) for top in tops]
        fx, fy = follow_box(lines_now)
        frames.append(go.Frame(name=f"{k}", data=data, traces=animated,
                               layout=dict(xaxis2=dict(range=fx), yaxis2=dict(range=fy))))
        steps.append(dict(method="animate", label=f"{t:.3f}",
                          args=[[f"{k}"], dict(mode="immediate", frame=dict(duration=0, redraw=True),
                                               transition=dict(duration=0))]))
    fig.frames = frames
    if len(times):
        fx, fy = follow_box([c.line_pos[_index_at(c.line_t, t_first)] for c in casts if len(c.line_t)])
        fig.update_xaxes(range=fx, row=1, col=2)
        fig.update_yaxes(range=fy, row=1, col=2)
    fig.update_layout(height=1200, title=dict(text=f"castsim view: {', '.join(c.label for c in casts)}", x=0.01),
                      legend=dict(orientation="h", y=1.07, x=0.35))
    if steps:
        _controls(fig, steps, fps)
    else:
        fig.add_annotation(text="no rod or line shapes recorded", xref="x domain", yref="y domain",
                           x=0.5, y=0.5, showarrow=False, row=1, col=1)
    return fig


def _controls(fig: Any, steps: list[dict], fps: float) -> None:
    """Play/pause and the time slider, between the speed plots and the table."""
    bar = (fig.layout.yaxis3.domain[0] + fig.data[-1].domain.y[1]) / 2
    fig.update_layout(
        updatemenus=[dict(type="buttons", direction="left", x=0.0, y=bar, xanchor="left", yanchor="middle",
                          buttons=[dict(label="play", method="animate",
                                        args=[None, dict(frame=dict(duration=1000 / fps, redraw=True),
                                                         fromcurrent=True, transition=dict(duration=0))]),
                                   dict(label="pause", method="animate",
                                        args=[[None], dict(mode="immediate", frame=dict(duration=0, redraw=False),
                                                           transition=dict(duration=0))])])],
        sliders=[dict(active=0, steps=steps, x=0.1, y=bar + 0.01, len=0.9, xanchor="left", yanchor="middle",
                      currentvalue=dict(prefix="t = ", suffix=" s", xanchor="right"), pad=dict(t=0, b=0))])


def write_html(fig: Any, out: str | Path) -> Path:
    """Write ``fig`` as one self-contained HTML file (plotly.js embedded, no CDN); its path."""
    out = Path(out)
    fig.write_html(out, include_plotlyjs=True, full_html=True, auto_play=False, div_id="castsim-view",
                   config=dict(responsive=True, displaylogo=False))
    return out
