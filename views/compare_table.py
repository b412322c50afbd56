"""`castsim compare`'s table: its rows (metric, label, unit), one recording's values, the
change of a value against the reference's, the Markdown table, and ``--labels``.

Used by ``castsim compare`` (`castsim.views.cli`), ``castsim view``'s metrics table
(`castsim.views.html_view`) and the ensembles' reports. A change is relative (``+4.2%``),
except for a time-like metric (unit s: times of peaks, the turn-over time, event times),
whose change is the difference in ms (``+12.0 ms``): a time's percentage depends on where
its clock starts.
"""
from __future__ import annotations

import logging
import math

from castsim.recorder.errors import RecorderError
from castsim.recorder.reader import Recording

__all__ = ["EXTRA_ROWS", "compare_rows", "compare_values", "difference_unit", "change_text",
           "format_compare", "split_labels"]

EXTRA_ROWS = (("duration", "recorded span", "s"), ("mean_iterations", "coupling iterations / window (mean)", ""))
"""compare's rows after the cast's metrics: of `castsim.views.analysis.cast_figures`."""


def compare_rows() -> list[tuple[str, str, str]]:
    """The table's rows: (metric key, label, unit) — `castsim.services.analysis.metrics.METRICS`,
    then `EXTRA_ROWS`."""
    from castsim.services.analysis.metrics import METRICS

    return [(m.name, m.label, m.unit) for m in METRICS] + list(EXTRA_ROWS)


def compare_values(rec: Recording) -> dict[str, float]:
    """The metrics of one recording (`recording_metrics`, NaN for what it lacks), and
    the `EXTRA_ROWS` figures."""
    from castsim.services.analysis.metrics import recording_metrics

    from .analysis import cast_figures

    figs = cast_figures(rec).as_dict()
    try:
        values = recording_metrics(rec)
    except (RecorderError, ValueError, IndexError, ArithmeticError) as exc:  # a failed run's fragment, odd times
        logging.getLogger(__name__).debug("%s: metrics: %s", rec.path, exc)
        values = {}
    return {**{k: math.nan for k, _, _ in compare_rows()}, **values,
            **{k: figs[k] for k, _, _ in EXTRA_ROWS}}


def difference_unit(unit: str) -> tuple[float, str]:
    """(scale, unit) in which a difference of a metric in ``unit`` is shown: a time's (s) in
    ms (1e3, "ms"), any other's in its own unit (1.0, unit)."""
    return (1e3, "ms") if unit == "s" else (1.0, unit)


def change_text(v: float, ref: float, unit: str) -> str:
    """`` (+12.0 ms)`` for a time-like ``unit`` (s), else `` (+4.2%)`` of ``|ref|``; "" where
    either is undefined, or (relative) the reference is at rounding level (a rigid rod's dip
    is 1e-17 m)."""
    if not (math.isfinite(v) and math.isfinite(ref)):
        return ""
    scale, shown = difference_unit(unit)
    if shown == "ms":
        return f" ({scale * (v - ref):+.1f} ms)"
    if abs(ref) <= 1e-9 * max(abs(v), 1e-300):
        return ""
    return f" ({100.0 * (v - ref) / abs(ref):+.1f}%)"


def format_compare(labels: list[str], figs: list[dict[str, float]],
                   rows: list[tuple[str, str, str]] | None = None,
                   failed: list[bool] | None = None) -> str:
    """Markdown table: one row per metric, one column per recording; from the second
    column on, each value with its change against the first (`change_text`: ``+4.2%``, a
    time's ``+12.0 ms``). A failed run's column heading says FAILED; a metric no run has is
    left out."""
    rows = rows if rows is not None else compare_rows()
    failed = failed or [False] * len(labels)
    heads = [f"{lab} (FAILED)" if bad and "(FAILED)" not in lab else lab for lab, bad in zip(labels, failed)]
    cells: list[tuple[str, list[str]]] = []
    for key, label, unit in rows:
        vals = [f.get(key, math.nan) for f in figs]
        if all(not math.isfinite(v) for v in vals):
            continue
        name = f"{label} ({unit})" if unit else label
        texts = [f"{vals[0]:.4g}" if math.isfinite(vals[0]) else "-"]
        # the change against the first run; none for a failed run (its metrics cover a part)
        texts += [(f"{v:.4g}" + ("" if bad or failed[0] else change_text(v, vals[0], unit)))
                  if math.isfinite(v) else "-" for v, bad in zip(vals[1:], failed[1:])]
        cells.append((name, texts))
    if any(failed):
        cells.insert(0, ("run", ["FAILED" if bad else "completed" for bad in failed]))
    w = max([len(n) for n, _ in cells] + [len("metric")])
    cws = [max([12, len(h)] + [len(t[i]) for _, t in cells]) for i, h in enumerate(heads)]
    out = [f"| {'metric':<{w}} | " + " | ".join(f"{h:>{cw}}" for h, cw in zip(heads, cws)) + " |",
           "|" + "-" * (w + 2) + "|" + "|".join("-" * (cw + 1) + ":" for cw in cws) + "|"]
    for name, texts in cells:
        out.append(f"| {name:<{w}} | " + " | ".join(f"{t:>{cw}}" for t, cw in zip(texts, cws)) + " |")
    return "\n".join(out)


def split_labels(text: str, n: int) -> list[str]:
    """``--labels A,B,...``: ``n`` distinct non-empty labels; ValueError naming --labels."""
    labels = [s.strip() for s in text.split(",")]
    if len(labels) != n or not all(labels):
        raise ValueError(f"--labels: {len(labels)} label{'s' if len(labels) != 1 else ''} for {n} "
                         f"recordings (give one non-empty label per recording, comma-separated)")
    if len(set(labels)) != n:
        raise ValueError(f"--labels: labels must differ ({text!r})")
    return labels
