"""What the views' axes show of a cast: a box around points, the box that follows the loop
(the line's front), a zoom about a box's centre, and the ground the recorded scenario gives.

Used by ``castsim view``'s follow panel (`castsim.views.html_view`) and ``castsim animate``
(`castsim.views.animate`). Boxes are ([x0, x1], [y0, y1]) in m.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["FOLLOW", "FOLLOW_BEHIND", "FOLLOW_MIN_SIDE", "ZOOM_MAX", "bounds", "follow_box", "zoom", "recorded_ground"]

FOLLOW = ("none", "loop")
"""The views' axes: none (fixed over the whole cast) or loop (following the line's front each
frame, `follow_box`)."""
ZOOM_MAX = 100.0
"""Largest magnification `zoom` is asked for (``castsim animate --zoom``: in (0, ZOOM_MAX])."""

FOLLOW_BEHIND = 2.0
"""m: the follow view shows the line nodes less than this behind the line's front."""
FOLLOW_MIN_SIDE = 1.0
"""m: smallest side of the follow view's box (a straight line's front is one node)."""

Box = tuple[list[float], list[float]]


def bounds(points: list[np.ndarray], pad: float, min_side: float | None = None) -> Box:
    """x and y ranges around ``points`` (each (k, 2)), each padded by ``pad`` of the larger
    side; a square of at least ``min_side`` m when that is given."""
    allp = np.concatenate([p.reshape(-1, 2) for p in points if p.size]) if any(p.size for p in points) else np.zeros((1, 2))
    allp = allp[np.isfinite(allp).all(axis=1)]
    if not len(allp):
        allp = np.zeros((1, 2))
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    side = max(float((hi - lo).max()), min_side or 0.0, 1e-3)
    mid = (lo + hi) / 2
    half = np.full(2, side / 2) if min_side is not None else (hi - lo) / 2
    half = half + pad * side
    return [float(mid[0] - half[0]), float(mid[0] + half[0])], [float(mid[1] - half[1]), float(mid[1] + half[1])]


def follow_box(lines: list[np.ndarray]) -> Box:
    """The follow view's ranges for one frame: the nodes of each line (n, 2) within
    `FOLLOW_BEHIND` m behind its forward-most node, a square of at least `FOLLOW_MIN_SIDE` m."""
    near = [p[p[:, 0] >= p[:, 0].max() - FOLLOW_BEHIND] for p in lines if len(p)]
    return bounds(near, 0.08, FOLLOW_MIN_SIDE)


def zoom(box: Box, factor: float, about: tuple[float, float] | None = None) -> Box:
    """``box`` magnified ``factor`` times (its sides divided by ``factor``) about the point
    ``about`` (m; default its centre), which stays where it is in the box."""
    (x0, x1), (y0, y1) = box
    ax, ay = about if about is not None else ((x0 + x1) / 2, (y0 + y1) / 2)
    return ([ax + (x0 - ax) / factor, ax + (x1 - ax) / factor],
            [ay + (y0 - ay) / factor, ay + (y1 - ay) / factor])


def recorded_ground(rec) -> float:
    """m: ``environment.ground`` of recording ``rec``'s scenario (`Recording.scenario_toml`,
    read by `castsim.views.scenario_diff.parse_scenario`), the model's default where it is
    absent, unreadable or not a number in the key's range (a recording is data)."""
    from castsim.services.scenario_model import GROUND, GROUND_RANGE

    from .scenario_diff import parse_scenario

    v = (parse_scenario(rec.scenario_toml) or {}).get("environment.ground", GROUND)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and GROUND_RANGE[0] <= v <= GROUND_RANGE[1]):
        return GROUND
    return float(v)
