"""The implicit integrators (sdirk2, sdirk3, midpoint) of the stiff, bending line."""
from __future__ import annotations

import numpy as np
import pytest

from castsim.services.fly_line.solver import FlyLine, LineError, LineParameterError, LineParams, LineState, NonFiniteState
from castsim.services.rigid_rod.kinematics import RigidRod

ROD = RigidRod()


def bending_line(n=20, **kw):
    return LineParams.tapered(n_elements=n, EI=1e-3, eta=5e-3, fly_mass=0.2e-3, fly_drag_area=2e-5, **kw)


def run(p, T, **kw):
    fl = FlyLine(p, **kw)
    return fl, fl.advance(LineState.straight(p.n), T, ROD)


@pytest.fixture(scope="module")
def reference():
    p = bending_line()
    return p, run(p, 0.2, integrator="rk4", dt=5e-5)[1]


@pytest.mark.parametrize("integrator, order", [("sdirk2", 2), ("midpoint", 2), ("sdirk3", 3)])
def test_order_of_accuracy(integrator, order, reference):
    p, ref = reference
    errs = []
    for dt in (2e-3, 1e-3, 5e-4):
        s = run(p, 0.2, integrator=integrator, dt=dt, newton_tol=1e-12, newton_max_iter=20)[1]
        errs.append(np.abs(s.phi - ref.phi).max())
    r = [errs[0] / errs[1], errs[1] / errs[2]]
    assert r[1] == pytest.approx(2.0**order, rel=0.3), (errs, r)
    assert errs[-1] < (1e-3 if order == 2 else 1e-4)


def test_energy_books_close_as_the_step_shrinks():
    p = bending_line()
    gaps = []
    for dt in (1e-3, 5e-4):
        fl, s = run(p, 0.2, integrator="sdirk2", dt=dt, newton_tol=1e-12, newton_max_iter=20)
        E = lambda st, t: sum(fl.energies(st, *ROD(t)[:2])) + fl.bending_energy(st)
        gaps.append(abs(E(s, 0.2) - E(LineState.straight(p.n), 0.0) - (s.work_tip + s.work_air + s.work_bend)))
        assert s.work_bend < 0
    assert gaps[1] < gaps[0] / 3 and gaps[1] < 1e-3 * s.work_tip


def test_stiff_line_where_rk4_at_the_same_step_blows_up():
    p = bending_line(n=120)
    with pytest.raises(NonFiniteState):
        run(p, 0.05, integrator="rk4", dt=1e-3)
    fl, s = run(p, 0.05, integrator="sdirk2", dt=1e-3)
    ref = run(p, 0.05, integrator="sdirk2", dt=2.5e-4)[1]
    tip = ROD(0.05)[0]
    gap = np.abs(fl.hinge_positions(s, tip) - fl.hinge_positions(ref, tip)).max()
    assert gap < 2e-3  # m


def test_runs_the_chain_without_bending_too():
    p = LineParams.tapered()
    a = run(p, 0.2, integrator="rk4", dt=1e-3)[1]
    fl, b = run(p, 0.2, integrator="sdirk2", dt=5e-4)
    assert b.work_bend == 0.0 and fl.n_newton > 0
    assert np.abs(b.phi - a.phi).max() < 1e-2


def test_newton_that_cannot_converge_halves_then_fails_with_a_clear_error():
    fl = FlyLine(bending_line(), integrator="sdirk2", dt=1e-3, newton_tol=1e-300, newton_max_iter=1)
    fl._stepper.rescue = False  # the full Newton matrix reaches a zero residual here (test_line_rescue.py)
    with pytest.raises(LineError, match="Newton did not converge"):
        fl.advance(LineState.straight(20), 0.01, ROD)
    assert fl.n_halved >= 6


@pytest.mark.parametrize("kw, name", [(dict(newton_max_iter=0), "newton_max_iter"), (dict(newton_tol=0.0), "newton_tol"),
                                      (dict(integrator="bdf9"), "integrator"), (dict(newton_matrix="exact"), "newton_matrix")])
def test_bad_options_are_refused(kw, name):
    with pytest.raises(LineParameterError, match=name):
        FlyLine(LineParams.tapered(), **kw)


def test_linearization_matches_finite_differences_of_the_accelerations(rng=np.random.default_rng(3)):
    p = LineParams.tapered(length=2.0, n_elements=8, level_length=1.2, EI=2e-3, eta=0.01, fly_mass=0.3e-3, air=False)
    fl = FlyLine(p)
    phi = np.cumsum(rng.uniform(-1.0, 1.0, 8))
    dphi = rng.normal(0, 10, 8)
    tv, ta = rng.normal(0, 3, 2), rng.normal(0, 30, 2)
    acc = lambda q, w: fl.accelerations(LineState(0, q, w), np.zeros(2), tv, ta)
    M, Kp, Kw = fl.linearization(phi, dphi, acc(phi, dphi), complex(*ta))
    h = 1e-6
    Jp = np.stack([(acc(phi + h * e, dphi) - acc(phi - h * e, dphi)) / (2 * h) for e in np.eye(8)], axis=1)
    Jw = np.stack([(acc(phi, dphi + h * e) - acc(phi, dphi - h * e)) / (2 * h) for e in np.eye(8)], axis=1)
    assert np.linalg.solve(M, Kp) == pytest.approx(Jp, rel=1e-5, abs=1e-5 * np.abs(Jp).max())
    assert np.linalg.solve(M, Kw) == pytest.approx(Jw, rel=1e-5, abs=1e-5 * np.abs(Jw).max())


def test_full_and_bending_newton_matrices_give_the_same_steps():
    """The two Newton matrices solve the same stage equations and stop each stage at a
    residual |r_φ| ≤ newton_tol rad. With hF = A⁻¹(Y − y − r) a step is
    y_new = y + bᵀA⁻¹(δY − r); sdirk2 is stiffly accurate (bᵀA⁻¹ = e_sᵀ) and the stage
    error δY = (I − A⊗hJ)⁻¹ r is ≤ |r| on the modes the L-stable step damps, so each run's
    step is within 2 newton_tol of the exact step, the two within 4 newton_tol, and the
    stable steps add these at most linearly. The bound comes from newton_tol, not a run."""
    from castsim.services.fly_line.solver.steppers import dirk

    p = bending_line()
    T, dt, tol = 0.1, 5e-4, 1e-11
    a = run(p, T, integrator="sdirk2", dt=dt, newton_tol=tol, newton_max_iter=20)
    b = run(p, T, integrator="sdirk2", dt=dt, newton_tol=tol, newton_max_iter=20, newton_matrix="full")
    assert a[0].n_halved == b[0].n_halved == 0  # the same steps of dt
    rows, w, _ = dirk.TABLEAUX["sdirk2"]
    A = np.array([list(r) + [0.0] * (len(w) - len(r)) for r in rows])
    per_run = float(np.abs(np.linalg.solve(A.T, w)).sum()) * 2 * tol  # ‖bᵀA⁻¹‖₁ (|δY| + |r|)
    assert np.abs(a[1].phi - b[1].phi).max() <= 2 * per_run * round(T / dt)
    assert b[0].n_newton < a[0].n_newton
