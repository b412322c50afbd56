"""Statics against exact solutions: elastica tables, roll-up, linear limits, pinned support."""
import math
from pathlib import Path

import numpy as np
import pytest

from castsim.services.rod_fe.solver import Beam, NewtonDivergence, RodParameterError, solve_static

REF = Path(__file__).resolve().parents[2] / "data" / "reference"
TAPERED = np.loadtxt(REF / "tapered_cantilever.csv", delimiter=",", comments="#", skiprows=7)
TIP_LOAD = np.loadtxt(REF / "tip_load_cantilever.csv", delimiter=",", comments="#", skiprows=4)

L_F, EI0, P_F = 25.4, 516566.45, 4448.22  # Fertis: m, N·m², N


def fertis(r: float, n: int):
    beam = Beam.from_stiffness(L_F, n, EI=lambda x: EI0 * (r + (1 - r) * x / L_F) ** 3)
    res = solve_static(beam, tip_force=(0.0, -P_F))
    return -res.tip_displacement[1], -res.tip_displacement[0], -math.degrees(res.tip_rotation)


def test_reference_tables_load():
    assert TAPERED.shape == (10, 7) and TIP_LOAD.shape == (10, 4)


@pytest.mark.parametrize("row", list(TAPERED), ids=[f"r={r[0]}" for r in TAPERED])
def test_tapered_cantilever_every_row_within_0p05_percent(row):
    W, U, th = fertis(row[0], 100)
    assert W == pytest.approx(row[1], rel=5e-4)
    assert U == pytest.approx(row[2], rel=5e-4)
    assert th == pytest.approx(row[3], rel=5e-4)


@pytest.mark.parametrize("row", list(TIP_LOAD), ids=[f"k={r[0]:g}" for r in TIP_LOAD])
def test_uniform_cantilever_every_row_within_0p05_percent(row):
    L, EI = 1.7, 2.3
    beam = Beam.from_stiffness(L, 100, EI=EI)
    res = solve_static(beam, tip_force=(0.0, row[0] * EI / L**2))
    assert res.tip_displacement[1] / L == pytest.approx(row[1], rel=5e-4)
    assert -res.tip_displacement[0] / L == pytest.approx(row[2], rel=5e-4)
    assert res.tip_rotation == pytest.approx(row[3], rel=5e-4)
    # the deformed positions end at the tip displacement
    np.testing.assert_allclose(res.positions[-1], [L, 0.0] + res.tip_displacement, rtol=0, atol=1e-12)
    assert res.rotations[-1] == res.tip_rotation and res.q.shape == (303,)


def test_observed_order_of_convergence_is_two():
    k_row, r_row = TIP_LOAD[4], TAPERED[6]  # k = 5; r = 2.0
    ns = (10, 20, 40)
    err_k, err_r = [], []
    for n in ns:
        beam = Beam.from_stiffness(1.0, n, EI=1.0)
        res = solve_static(beam, tip_force=(0.0, k_row[0]))
        err_k.append([abs(res.tip_displacement[1] - k_row[1]), abs(-res.tip_displacement[0] - k_row[2]),
                      abs(res.tip_rotation - k_row[3])])
        W, U, th = fertis(r_row[0], n)
        err_r.append([abs(W - r_row[1]), abs(U - r_row[2]), abs(th - r_row[3])])
    for err in (np.array(err_k), np.array(err_r)):
        order = np.log2(err[:-1] / err[1:])
        assert np.all((order > 1.8) & (order < 2.25)), order


def test_roll_up_into_a_full_circle():
    L, EI = 2.0, 5.0
    beam = Beam.from_stiffness(L, 40, EI=EI)
    res = solve_static(beam, tip_moment=2 * math.pi * EI / L, load_steps=8)
    assert res.tip_rotation == pytest.approx(2 * math.pi, rel=1e-9)
    assert np.hypot(*res.positions[-1]) < 1e-5 * L  # tip back at the root
    # exactly the regular polygon of n chords L/n turning by 2π/n (ε = γ = 0, κ uniform)
    n = beam.n_elements
    ang = (np.arange(n) + 0.5) * 2 * math.pi / n
    want = np.vstack([[0.0, 0.0], np.cumsum(L / n * np.c_[np.cos(ang), np.sin(ang)], axis=0)])
    np.testing.assert_allclose(res.positions, want, rtol=0, atol=1e-9 * L)
    np.testing.assert_allclose(res.rotations, np.linspace(0, 2 * math.pi, n + 1), rtol=1e-9)


@pytest.mark.parametrize("GA", [None, 40.0])
def test_small_load_linear_limit_timoshenko(GA):
    L, EI, EA = 1.3, 2.0, 1e7
    P = 1e-6 * EI / L**2
    beam = Beam.from_stiffness(L, 100, EI=EI, EA=EA, GA=GA)
    res = solve_static(beam, tip_force=(0.0, P), load_steps=1)
    want = P * L**3 / (3 * EI) + P * L / (beam.GA[0])
    assert res.tip_displacement[1] == pytest.approx(want, rel=1e-4)
    assert res.tip_rotation == pytest.approx(P * L**2 / (2 * EI), rel=1e-4)
    # axial: PL/EA
    res = solve_static(beam, tip_force=(P, 0.0), load_steps=1)
    assert res.tip_displacement[0] == pytest.approx(P * L / EA, rel=1e-9)


def test_gravity_on_a_uniform_cantilever():
    L, EI, rhoA, g = 1.0, 1e3, 0.5, 9.81
    beam = Beam.from_stiffness(L, 100, EI=EI, rhoA=rhoA)
    res = solve_static(beam, gravity=g)
    w = rhoA * g
    assert -res.tip_displacement[1] == pytest.approx(w * L**4 / (8 * EI), rel=1e-4)


def test_pinned_support_hanging_bar_under_side_force():
    """A stiff bar hanging from a pin: tan φ = 2F/W for a rigid bar."""
    L, rhoA, g = 1.0, 2.0, 9.81
    W = rhoA * L * g
    beam = Beam.from_stiffness(L, 20, EI=1e4 * W * L**2, EA=1e8 * W, GA=1e8 * W, rhoA=rhoA, angle=-math.pi / 2)
    F = 0.3 * W
    res = solve_static(beam, tip_force=(F, 0.0), gravity=g, support="pinned")
    phi = math.atan2(2 * F, W)
    # a pin fixes the rotation only up to whole turns (documented)
    turns = round((res.tip_rotation - phi) / (2 * math.pi))
    assert res.tip_rotation - 2 * math.pi * turns == pytest.approx(phi, rel=1e-4)
    np.testing.assert_allclose(res.positions[-1], [L * math.sin(phi), -L * math.cos(phi)], atol=1e-4 * L)
    assert res.rotations[0] - 2 * math.pi * turns == pytest.approx(phi, rel=1e-3)  # the root turns freely


def test_step_cutting_rescues_a_single_huge_increment():
    """Both runs end at the same equilibrium within what solve_static's convergence test
    guarantees, not a tolerance one run met: it stops at a free residual ≤ tol·max|f_ext|
    plus the model's roundoff floor (statics.newton_static), which moves q by at most
    |K⁻¹| times that (K the tangent at the solution, free DOFs), or at a Newton
    correction ≤ tol·max(1, L), past which the (quadratic) error is smaller still; the
    two solutions within twice the larger of these."""
    from castsim.services.rod_fe.solver import BeamModel
    from castsim.services.rod_fe.solver.element import band_to_dense

    beam = Beam.from_stiffness(1.0, 30, EI=1.0)
    tol, F = 1e-10, 20.0  # solve_static's default tol
    res = solve_static(beam, tip_force=(0.0, F), load_steps=1, max_iter=8)
    assert res.load_steps > 1  # the one requested step had to be cut
    ref = solve_static(beam, tip_force=(0.0, F), load_steps=20)
    m = BeamModel(beam)
    bound = np.zeros(m.N - 3)
    for r in (res, ref):
        K = band_to_dense(m.force_and_tangent(r.q)[1])[3:, 3:]
        q = r.q.reshape(-1, 3)
        floor = m.force_floor * (1.0 + float(np.abs(q[:, :2]).max()) / float(m.L0.min()) + float(np.abs(q[:, 2]).max()))
        by_residual = np.abs(np.linalg.inv(K)).sum(axis=1) * (tol * F + floor)
        bound += np.maximum(by_residual, tol * max(1.0, beam.length))
    assert np.all(np.abs(res.q - ref.q)[3:] <= bound), float(np.max(np.abs(res.q - ref.q)[3:] - bound))
    assert np.array_equal(res.q[:3], ref.q[:3])  # the clamped DOFs
    assert bound.max() < 1e-5 * np.abs(ref.q).max()  # a bound that still tests something


def test_newton_divergence_names_step_time_iterations_residual():
    beam = Beam.from_stiffness(1.0, 30, EI=1.0)
    with pytest.raises(NewtonDivergence) as ei:
        solve_static(beam, tip_force=(0.0, 50.0), load_steps=1, max_iter=1)
    e = ei.value
    assert e.step == 0 and 0 < e.t <= 1.0 and e.iterations == 1 and e.residual > 0
    msg = str(e)
    assert "step 0" in msg and "iterations" in msg and "residual" in msg


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"support": "welded"}, "support"),
        ({"load_steps": 0}, "load_steps"),
        ({"tip_force": (1.0,)}, "tip_force"),
        ({"tip_force": (float("nan"), 0.0)}, "tip_force"),
        ({"tol": -1.0}, "tol"),
        ({"gravity": float("inf")}, "gravity"),
    ],
)
def test_bad_static_parameters(kwargs, field):
    beam = Beam.from_stiffness(1.0, 4, EI=1.0)
    with pytest.raises(RodParameterError, match=field):
        solve_static(beam, **kwargs)
