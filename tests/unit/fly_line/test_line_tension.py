"""Hinge tensions and the compressed fraction (issue 12, item 6) against exact limits."""
from __future__ import annotations

import math

import numpy as np
import pytest

from castsim.services.fly_line.solver import FlyLine, LineParams, LineState


def params(n=9, **kw):
    kw.setdefault("g", 9.81)
    return LineParams.tapered(length=3.0, n_elements=n, level_length=2.0, r_level=0.52e-3, r_end=0.3e-3, **kw)


@pytest.mark.parametrize("fly", [0.0, 2e-3], ids=["no-fly", "fly"])
def test_a_hanging_line_carries_the_weight_below_each_hinge(fly):
    p = params(fly_mass=fly) if fly else params()
    line = FlyLine(p)
    st = LineState(0.0, np.full(p.n, -math.pi / 2), np.zeros(p.n), 0.0, 0.0)
    T = line.hinge_tensions(st, [0.0, 0.0], [0.0, 0.0])
    below = p.g * (np.cumsum(p.masses[::-1])[::-1] + fly)
    np.testing.assert_allclose(T[:p.n], below, rtol=1e-12)
    if fly:
        assert T[-1] == pytest.approx(p.g * fly, rel=1e-12)
    assert line.compressed_fraction(st, [0.0, 0.0], [0.0, 0.0]) == 0.0


def test_a_spinning_straight_line_carries_the_centripetal_force():
    """Straight along +x, turning rigidly about a fixed tip at ω, no gravity or air:
    T_k = ω² Σ_{j≥k} m_j x_j (x_j the centre's distance)."""
    p = params(g=0.0, air=False)
    line = FlyLine(p)
    w = 3.0
    st = LineState(0.0, np.zeros(p.n), np.full(p.n, w), 0.0, 0.0)
    x = np.cumsum(p.lengths) - 0.5 * p.lengths
    T = line.hinge_tensions(st, [0.0, 0.0], [0.0, 0.0])
    np.testing.assert_allclose(T, w**2 * np.cumsum((p.masses * x)[::-1])[::-1], rtol=1e-12)


@pytest.mark.parametrize("kernels", ["compiled", "numpy"])
@pytest.mark.parametrize("kw", [{}, {"EI": 1e-3}, {"fly_mass": 1e-3, "fly_drag_area": 1e-5}],
                         ids=["robson", "bending", "fly"])
def test_tension_at_the_tip_is_the_pull_on_the_rod_and_methods_agree(kw, kernels, monkeypatch):
    """numpy: the banded solve's own hinge forces; compiled and dense: Newton's sum. The
    methods agree within the sum of their roundoff bounds (line_roundoff.tension_bound
    on the φ̈ bounds of the band and dense solves, or on the hinge solve's f), and the
    tip's tension is the tip force along e_0 within the same bound and the f_0 one."""
    from line_roundoff import dense_bound, eval_bound, numpy_line, tension_bound

    monkeypatch.setenv("CASTSIM_KERNELS", kernels)
    p = params(**kw)
    rng = np.random.default_rng(7)
    st = LineState(0.0, rng.normal(size=p.n) * 0.6 - 1.0, rng.normal(size=p.n) * 4.0, 0.0, 0.0)
    vel, acc = np.array([3.0, -1.0]), np.array([40.0, 12.0])
    banded, dense = FlyLine(p, method="banded"), FlyLine(p, method="dense")
    T = banded.hinge_tensions(st, vel, acc)
    band_p, dense_p = numpy_line(p, method="banded"), numpy_line(p, method="dense")
    vt, at = complex(*vel), complex(*acc)
    b = eval_bound(band_p, st.phi, st.dphi, vt, at)
    d_band = tension_bound(band_p, st.phi, st.dphi, vt, at, b["acc"], own_forces=kernels == "numpy")
    d_dense = tension_bound(dense_p, st.phi, st.dphi, vt, at, dense_bound(dense_p, st.phi, st.dphi, vt, at)["acc"])
    err = np.abs(dense.hinge_tensions(st, vel, acc) - T)
    assert np.all(err <= d_band + d_dense), (err, d_band + d_dense)
    assert (d_band + d_dense).max() < 1e-8 * np.abs(T).max()  # a bound that still tests something
    e0 = np.array([math.cos(st.phi[0]), math.sin(st.phi[0])])
    along = float(banded.tip_force(st, [0, 0], vel, acc) @ e0)
    assert abs(T[0] - along) <= d_band[0] + b["f0"] + 4 * np.finfo(float).eps * abs(T[0]), (T[0] - along, d_band[0])
    frac = banded.compressed_fraction(st, vel, acc)
    assert frac == np.count_nonzero(T < 0) / T.size


def test_a_line_pushed_from_the_tip_is_in_compression():
    """A straight horizontal line whose tip is pushed along it (no gravity): every hinge
    pushes the line beyond it."""
    p = params(g=0.0, air=False)
    line = FlyLine(p)
    st = LineState(0.0, np.zeros(p.n), np.zeros(p.n), 0.0, 0.0)
    T = line.hinge_tensions(st, [0.0, 0.0], [50.0, 0.0])  # the tip accelerates towards the line
    np.testing.assert_allclose(T, -50.0 * np.cumsum(p.masses[::-1])[::-1], rtol=1e-12)
    assert line.compressed_fraction(st, [0.0, 0.0], [50.0, 0.0]) == 1.0
