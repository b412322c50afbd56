"""Paired ensembles over the unmeasured inputs: the sample, its application to a scenario,
the bands and the verdict (issue 21, item 3; ``castsim compare --ensemble``).

An *input set* is one value per sampled input of `castsim.services.designer.uncertainty.RANGES`
(each in its range's unit). `draw` spreads N sets over the ranges with ``scipy.stats.qmc``
(Latin hypercube or scrambled Sobol, seeded; uniform in the value or in its logarithm as the
range says). `overrides` turns a set into the ``--set`` keys of one scenario, so every design
runs under the same N sets (paired). `band` is a median and 90 % band (5th–95th percentile);
`verdict` calls a paired difference "higher" when it exceeds the numerical error in ≥ 95 % of
the sets, "lower" when it is below minus that error in ≥ 95 %, else "not distinguishable".
`numerical_errors` reads a design's numerical error per metric from ``castsim converge --json``
(or from a base/refined pair of metrics): the change under refinement, floored at converge's
`castsim.services.analysis.converge.ABS_FLOOR`; a difference's error is the sum of its two
designs'.
"""
from __future__ import annotations

import inspect
import math
from typing import Any, Mapping, Sequence

import numpy as np

from .uncertainty import RANGES, value

__all__ = ["SAMPLERS", "QUANTILES", "SHARE", "sampleable", "default_inputs", "draw", "to_ranges", "overrides", "band",
           "verdict", "numerical_errors", "summarise"]

SAMPLERS = ("lhs", "sobol")
QUANTILES = (5.0, 95.0)  # %: the 90 % band
SHARE = 0.95             # share of the input sets a difference must keep its sign in


def sampleable() -> list[str]:
    """The inputs that are scenario keys (a `Range` with ``fixed`` is the model's constant: no key)."""
    return [n for n, r in RANGES.items() if r.fixed is None]


def default_inputs() -> list[str]:
    """`sampleable` without the regularisers and the inputs not `Range.resolved`: their plausible
    values are not all converged at the shipped resolution (uncertainty.py), so by default they
    stay at the scenario's value."""
    return [n for n in sampleable() if not RANGES[n].regulariser and RANGES[n].resolved]


def _engine(sampler: str, d: int, seed: int):
    from scipy.stats import qmc

    cls = {"lhs": qmc.LatinHypercube, "sobol": qmc.Sobol}[sampler]
    # scipy >= 1.15 names the seed ``rng``; older versions ``seed``
    key = "rng" if "rng" in inspect.signature(cls).parameters else "seed"
    return cls(d, **{key: seed})


def draw(names: Sequence[str], n: int, *, seed: int, sampler: str = "lhs") -> np.ndarray:
    """(n, len(names)) input sets in the ranges' units: the unit-cube sample of ``sampler``
    ("lhs" or "sobol", seeded by ``seed``) mapped to [lo, hi], linearly or in the log."""
    if sampler not in SAMPLERS:
        raise ValueError(f"sampler: {sampler!r} is not one of {', '.join(SAMPLERS)}")
    if n < 1 or not names:
        raise ValueError("draw: needs n >= 1 and at least one input")
    eng = _engine(sampler, len(names), seed)
    if sampler == "sobol" and n & (n - 1) == 0:
        u = eng.random_base2(int(math.log2(n)))   # a whole power of two keeps Sobol's balance
    else:
        import warnings
        with warnings.catch_warnings():  # Sobol off a power of two: scipy warns of lost balance
            warnings.simplefilter("ignore", UserWarning)
            u = eng.random(n)
    return to_ranges(names, u)


def to_ranges(names: Sequence[str], u: np.ndarray) -> np.ndarray:
    """(n, len(names)) values in the ranges' units of unit-cube points ``u`` (n, len(names)):
    lo + u (hi − lo), or lo (hi/lo)^u where the range's scale is log."""
    u = np.asarray(u, dtype=float)
    out = np.empty_like(u)
    for j, name in enumerate(names):
        r = RANGES[name]
        if r.scale == "log":
            out[:, j] = np.exp(math.log(r.lo) + u[:, j] * (math.log(r.hi) - math.log(r.lo)))
        else:
            out[:, j] = r.lo + u[:, j] * (r.hi - r.lo)
    return out


def critical_eta(rod: Mapping[str, Any]) -> float:
    """η (1/s) of ``rod.braking = "critical"`` for the scenario's FE rod: 2ω₁ of its first
    clamped bending mode, as the rod service computes it (`damping.Damping`)."""
    from castsim.services.rod_fe.adapter import _beam, _overlap
    from castsim.services.rod_fe.solver.modal import first_bending_frequency

    beam = _beam(rod, rod["n_elements"], _overlap(rod), rod["density"], rod["poisson"], rod["shear_factor"])
    return 2.0 * 2.0 * math.pi * first_bending_frequency(beam)


def overrides(scenario: Any, names: Sequence[str], values: Sequence[float],
              eta_crit: float | None = None) -> tuple[dict[str, float], list[str]]:
    """The ``--set`` keys that put one input set on ``scenario``, and the inputs left at the
    scenario's own value (they do not apply: a rigid rod's, a key the scenario leaves out, a
    braking that is not "critical"). ``rod.braking`` is sampled as ζ and set as the η (1/s)
    = ζ·``eta_crit`` (`critical_eta`, computed when None)."""
    out: dict[str, float] = {}
    held: list[str] = []
    for name, v in zip(names, values):
        if value(name, scenario) is None:
            held.append(name)
        elif name == "rod.braking":
            if scenario.rod.get("braking") != "critical":
                held.append(name)
                continue
            eta = critical_eta(scenario.rod) if eta_crit is None else eta_crit
            out[name] = float(v) * eta
        else:
            out[name] = float(v)
    return out, held


def band(x: Sequence[float]) -> dict[str, float]:
    """{median, lo, hi}: the median and the 5th/95th percentiles (linear interpolation) of the
    finite values of ``x``; NaN for each when none is finite."""
    a = np.asarray(x, dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {"median": math.nan, "lo": math.nan, "hi": math.nan}
    lo, med, hi = np.percentile(a, [QUANTILES[0], 50.0, QUANTILES[1]])
    return {"median": float(med), "lo": float(lo), "hi": float(hi)}


def verdict(diff: Sequence[float], error: float = 0.0) -> str:
    """"higher" when ``diff`` > ``error`` in ≥ `SHARE` of the sets, "lower" when < −``error``,
    else "not distinguishable" (a NaN — the metric undefined in one design — counts for neither);
    "undefined" when no set has the metric in both designs."""
    d = np.asarray(diff, dtype=float)
    if d.size == 0 or not np.isfinite(d).any():
        return "undefined"
    e = abs(error) if math.isfinite(error) else math.inf
    if np.mean(d > e) >= SHARE:
        return "higher"
    if np.mean(d < -e) >= SHARE:
        return "lower"
    return "not distinguishable"


def numerical_errors(doc: Mapping[str, Any]) -> dict[str, float]:
    """{metric: error} from a ``castsim converge --json`` object: per metric |error_base| (the
    base's Richardson error, three levels) where converge found the metric asymptotic, else
    |refined − base|; at least the absolute floor of its unit. ValueError naming the field."""
    from castsim.services.analysis.converge import ABS_FLOOR

    rows = doc.get("metrics") if isinstance(doc, Mapping) else None
    if not isinstance(rows, list):
        raise ValueError("metrics: expected the list of `castsim converge --json`")

    def number(v: Any) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    out: dict[str, float] = {}
    for i, m in enumerate(rows):
        if not isinstance(m, Mapping) or not isinstance(m.get("name"), str):
            raise ValueError(f"metrics[{i}].name: expected a metric name")
        rich = m.get("error_base")
        if m.get("asymptotic") is True and rich is not None:
            if not number(rich):
                raise ValueError(f"metrics[{i}].error_base ({m['name']}): expected a number")
            err = abs(float(rich))
        else:
            a, b = m.get("base"), m.get("refined")
            if a is None or b is None:  # undefined at one resolution (a short run's loop)
                continue
            if not (number(a) and number(b)):
                raise ValueError(f"metrics[{i}] ({m['name']}): base and refined must be numbers")
            err = abs(float(b) - float(a))
        floor = ABS_FLOOR.get(str(m.get("unit", "")), 0.0)
        out[m["name"]] = max(err, floor) if math.isfinite(err) else math.inf
    return out


def summarise(labels: Sequence[str], values: Mapping[str, Mapping[str, Sequence[float]]],
              errors: Mapping[str, Mapping[str, float]] | None = None) -> dict[str, Any]:
    """``metrics[name][label] = band`` of every design and ``differences[name][label] =
    {median, lo, hi, verdict, error}`` of each later design minus the first, paired by input set;
    ``values[label][name]`` holds one value per input set (NaN for a failed cast).
    ``errors[label][name]``: each design's numerical error; a difference's is the sum of its two
    designs' (their discretisation errors need not cancel), None where one is unknown: the
    verdict is then on the sign alone."""
    first = labels[0]
    names = list(values[first])
    metrics: dict[str, dict[str, Any]] = {}
    diffs: dict[str, dict[str, Any]] = {}
    for name in names:
        metrics[name] = {lab: band(values[lab][name]) for lab in labels}
        base = np.asarray(values[first][name], dtype=float)
        diffs[name] = {}
        for lab in labels[1:]:
            pair = [None if errors is None else errors.get(x, {}).get(name) for x in (first, lab)]
            err = None if None in pair else float(pair[0]) + float(pair[1])
            d = np.asarray(values[lab][name], dtype=float) - base
            diffs[name][lab] = {**band(d), "verdict": verdict(d, 0.0 if err is None else err), "error": err}
    return {"metrics": metrics, "differences": diffs}
