"""The report of a paired ensemble (``castsim compare --ensemble``): the text tables and the
band plot, both from the JSON object the command prints (`castsim.services.cli.ensemble`)."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping

__all__ = ["format_ensemble", "plot_bands"]


def _num(b: Mapping[str, Any]) -> dict[str, float]:
    """A band's numbers, None (JSON's NaN) as NaN: the report reads the command's JSON too."""
    return {k: math.nan if b.get(k) is None else float(b[k]) for k in ("median", "lo", "hi")}


def _g(v: Any) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.4g}"


def _cell(b: Mapping[str, Any], scale: float = 1.0) -> str:
    n = _num(b)
    return f"{_g(scale * n['median'])} [{_g(scale * n['lo'])}, {_g(scale * n['hi'])}]"


def _table(head: list[str], rows: list[list[str]]) -> list[str]:
    w = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(head)]
    out = ["| " + " | ".join(h.ljust(x) for h, x in zip(head, w)) + " |",
           "|" + "|".join("-" * (x + 2) for x in w) + "|"]
    return out + ["| " + " | ".join(c.ljust(x) for c, x in zip(r, w)) + " |" for r in rows]


def _title(label: str, unit: str) -> str:
    return label.strip() + (f" ({unit})" if unit else "")


def _metric_rows(doc: Mapping[str, Any]):
    from castsim.services.analysis.metrics import METRICS

    for m in METRICS:
        bands = doc["metrics"].get(m.name)
        if bands and any(math.isfinite(_num(b)["median"]) for b in bands.values()):
            yield m, bands


def format_ensemble(doc: Mapping[str, Any], what: str = "designs") -> str:
    """Per metric each design's median [5 %, 95 %], then each later design's paired difference
    against the first with its band, the numerical error and the verdict (a time's in ms,
    `castsim.views.compare_table.difference_unit`); then what was sampled. ``what``: the
    labels' kind in the heading ("designs", "sweep values")."""
    from castsim.services.analysis.metrics import metric
    from castsim.views.compare_table import difference_unit

    s, labels = doc["sampling"], doc["labels"]
    lines = [f"ensemble: {len(labels)} {what} x {s['n']} input sets ({s['sampler']}, seed {s['seed']}), "
             f"sampled: {', '.join(s['inputs'])}"]
    for lab, held in s["held"].items():
        if held:
            lines.append(f"  {lab}: held at its own value (does not apply): {', '.join(held)}")
    unit = {m.name: m.unit for m, _ in _metric_rows(doc)}
    name = {m.name: _title(m.label, m.unit) for m, _ in _metric_rows(doc)}
    lines += ["", "median [5 %, 95 %] over the input sets"]
    lines += _table(["metric"] + labels, [[name[k]] + [_cell(b[lab]) for lab in labels]
                                          for k, b in ((m.name, bb) for m, bb in _metric_rows(doc))])
    for lab in labels[1:]:
        lines += ["", f"{lab} - {labels[0]}, paired: median [5 %, 95 %], numerical error, verdict"]
        rows = []
        for k, u in unit.items():
            d = doc["differences"][k][lab]
            e = d.get("error")
            scale, shown = difference_unit(u)
            rows.append([_title(metric(k).label, shown), _cell(d, scale), "-" if e is None else f"±{_g(scale * e)}",
                         d["verdict"]])
        lines += _table(["metric", "difference", "numerical", "verdict"], rows)
    lines += ["", f"numerical error: {doc['numerical']['how']}",
              f"verdict: higher/lower when the difference exceeds the numerical error in >= 95 % of the input sets"]
    for lab, note in doc.get("convergence", {}).items():
        lines.append(f"{lab}: {note}")
    if doc.get("failed"):
        lines.append(f"FAILED casts (their sets are left out of the bands): {', '.join(doc['failed'])}")
    return "\n".join(lines)


def plot_bands(doc: Mapping[str, Any], out: str | Path) -> Path:
    """One panel per metric: each design's median with its 90 % band (left), each later design's
    paired difference with its band and ± the numerical error shaded (right); to ``out``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from castsim.views.compare_table import difference_unit

    rows = list(_metric_rows(doc))
    labels = doc["labels"]
    fig, axes = plt.subplots(len(rows), 2, figsize=(9, 1.6 * len(rows) + 1), squeeze=False)
    for (m, bands), (ax, axd) in zip(rows, axes):
        title = _title(m.label, m.unit)
        scale, shown = difference_unit(m.unit)
        for i, lab in enumerate(labels):
            b = _num(bands[lab])
            ax.errorbar([b["median"]], [i], xerr=[[b["median"] - b["lo"]], [b["hi"] - b["median"]]], fmt="o", capsize=4,
                        color=f"C{i}")
        ax.set_yticks(range(len(labels)), labels)
        ax.set_title(title, fontsize="small")
        for i, lab in enumerate(labels[1:]):
            d = {k: scale * v for k, v in _num(doc["differences"][m.name][lab]).items()}
            axd.errorbar([d["median"]], [i], xerr=[[d["median"] - d["lo"]], [d["hi"] - d["median"]]], fmt="s",
                         capsize=4, color=f"C{i + 1}")
        for i, lab in enumerate(labels[1:]):
            e = doc["differences"][m.name][lab].get("error")
            if e is not None and math.isfinite(e):
                axd.fill_betweenx([i - 0.3, i + 0.3], -scale * e, scale * e, color="0.85", zorder=0)
        axd.axvline(0.0, color="0.4", lw=0.8)
        axd.set_yticks(range(len(labels) - 1), [f"{lab} - {labels[0]}" for lab in labels[1:]])
        axd.set_title(f"difference{f' ({shown})' if shown else ''}: {', '.join(doc['differences'][m.name][lab]['verdict'] for lab in labels[1:])}",
                      fontsize="small")
    fig.suptitle(f"{len(labels)} designs x {doc['sampling']['n']} input sets: medians, 90 % bands; "
                 f"grey: the numerical error", fontsize="medium")
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 1.0 - 0.4 / fig.get_figheight()))
    fig.savefig(out)
    plt.close(fig)
    return Path(out)
