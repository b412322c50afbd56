"""The line's steppers (services/fly_line/solver/steppers/) step any system with the
`LineSystem` methods, not only the line: here a stand-in, n undamped oscillators
φ̈ = −K φ (M = I), whose every step is known in closed form for each method. A stepper
that reached for the line's internals would fail on it; one that used another tableau,
stage time or Newton matrix would miss the closed form."""
from __future__ import annotations

import ast
import math
import pathlib

import numpy as np
import pytest

from castsim.services.fly_line.solver import LineState
from castsim.services.fly_line.solver.steppers import adaptive, dirk, rk4

EPS = float(np.finfo(float).eps)
STEPPERS = pathlib.Path(dirk.__file__).parent


class Oscillators:
    """A `LineSystem` that is not a line: y = (φ, φ̇) (2n,), φ̈ = −K φ, M = I, no tip force."""

    def __init__(self, omega: np.ndarray) -> None:
        self.K = np.diag(omega**2)
        self.n_rhs = self.n_steps = self.n_split = self.n_newton = self.n_halved = self.n_rescued = 0

    n = property(lambda self: self.K.shape[0])
    bending = property(lambda self: True)  # the springs K: the "bending" Newton matrix is then exact
    stiffness = property(lambda self: self.K)

    def newton_bending(self, g):
        return (g * g) * self.K  # no dampers
    kc = property(lambda self: None)  # no compiled kernels: the numpy reference steps it

    def deriv(self, y, at, vt):
        self.n_rhs += 1
        n = self.n
        return np.concatenate((y[n:], -self.K @ y[:n])), 0j, 0.0, 0.0

    def mass_matrix(self, c, s):
        return np.eye(self.n)

    def linearization(self, phi, dphi, ddphi, tip_acc):
        return np.eye(self.n), -self.K, np.zeros_like(self.K)

    def fly_speed(self, state, tip_vel):
        return float(abs(state.dphi[-1]))


def still(t):
    z = np.zeros(2)
    return z, z, z


def closed_form(A, b, h: float, J: np.ndarray, y0: np.ndarray, steps: int) -> np.ndarray:
    """y after ``steps`` steps of h of the Runge–Kutta tableau (A, b) on y' = J y: each
    step y + h Σ b_i k_i with the stages (I − h A⊗J) k = (1⊗J) y solved exactly."""
    s, m = len(b), J.shape[0]
    Am = np.zeros((s, s))
    for i, row in enumerate(A):
        Am[i, :len(row)] = row
    lhs = np.eye(s * m) - h * np.kron(Am, J)
    y = y0.copy()
    for _ in range(steps):
        k = np.linalg.solve(lhs, np.kron(np.ones(s), J @ y)).reshape(s, m)
        y = y + h * (np.asarray(b) @ k)
    return y


RK4 = (((), (0.5,), (0.0, 0.5), (0.0, 0.0, 1.0)), (1 / 6, 1 / 3, 1 / 3, 1 / 6))


def setup(n_steps: int = 40, h: float = 1e-3):
    omega = np.array([3.0, 40.0, 700.0])  # ω h up to 0.7: far from the limit of small steps
    sys_ = Oscillators(omega)
    n = sys_.n
    s0 = LineState(0.0, np.array([0.3, -0.2, 0.1]), np.array([1.0, 0.5, -2.0]))
    J = np.block([[np.zeros((n, n)), np.eye(n)], [-sys_.K, np.zeros((n, n))]])
    return sys_, s0, J, np.concatenate((s0.phi, s0.dphi)), n_steps * h, h


def test_rk4_steps_a_foreign_system_as_its_tableau_says():
    """Explicit RK4 is the closed form to roundoff: each of the N steps adds a few
    roundings of |y| (4 stages of a 2×2 block), ≤ 64 N ε |y|."""
    sys_, s0, J, y0, T, h = setup()
    got = rk4.Rk4(h, None).advance(sys_, s0, T, still)
    want = closed_form(*RK4, h, J, y0, 40)
    scale = float(np.abs(want).max())
    np.testing.assert_allclose(np.concatenate((got.phi, got.dphi)), want, rtol=0, atol=64 * 40 * EPS * scale)
    assert sys_.n_rhs == 4 * 40 and sys_.n_steps == 40 and got.t == T


@pytest.mark.parametrize("name", sorted(dirk.TABLEAUX))
def test_dirk_steps_a_foreign_system_by_its_newton_matrix(name):
    """On a linear system whose springs are all of J, the "bending" Newton matrix
    M + hγ η K + (hγ)² K is the exact one: every stage converges after one iteration
    (n_newton = stages × steps), and each stage residual ≤ newton_tol rad moves a step
    by at most ‖bᵀA⁻¹‖₁ 2 newton_tol (test_line_implicit), added over the A-stable
    steps (|R(iωh)| ≤ 1): so the closed form to N ‖bᵀA⁻¹‖₁ 2 newton_tol / h on φ̇."""
    sys_, s0, J, y0, T, h = setup()
    tol = 1e-12
    stepper = dirk.Dirk(name, h, tol, 8, "bending")
    got = stepper.advance(sys_, s0, T, still)
    A, b, _ = dirk.TABLEAUX[name]
    want = closed_form(A, b, h, J, y0, 40)
    Am = np.zeros((len(b), len(b)))
    for i, row in enumerate(A):
        Am[i, :len(row)] = row
    per_step = float(np.abs(np.linalg.solve(Am.T, b)).sum()) * 2 * tol
    np.testing.assert_allclose(got.phi, want[:3], rtol=0, atol=40 * per_step)
    np.testing.assert_allclose(got.dphi, want[3:], rtol=0, atol=40 * per_step / h)
    assert sys_.n_newton == len(b) * 40 and sys_.n_halved == 0 and sys_.n_steps == 40


def test_the_full_newton_matrix_steps_it_alike():
    """newton_matrix "full" asks the system's `linearization` (M, K_φ = −K, K_φ̇ = 0):
    exact here too, so the same one iteration per stage and the same closed form."""
    sys_, s0, J, y0, T, h = setup()
    tol = 1e-12
    got = dirk.Dirk("sdirk2", h, tol, 8, "full").advance(sys_, s0, T, still)
    A, b, _ = dirk.TABLEAUX["sdirk2"]
    want = closed_form(A, b, h, J, y0, 40)
    Am = np.array([[A[0][0], 0.0], list(A[1])])
    per_step = float(np.abs(np.linalg.solve(Am.T, b)).sum()) * 2 * tol
    np.testing.assert_allclose(got.phi, want[:3], rtol=0, atol=40 * per_step)
    assert sys_.n_newton == 2 * 40


def test_adaptive_steps_a_foreign_system_to_its_tolerance():
    """solve_ivp holds each accepted step's local error to rtol |y| + atol; a stable run
    adds these at most linearly over its steps (≤ its right-hand sides): so the exact
    solution φ(t) = φ0 cos ωt + φ̇0/ω sin ωt to n_rhs (rtol |y| + atol)."""
    sys_, s0, _, _, T, _ = setup()
    rtol, atol = 1e-9, 1e-12
    got = adaptive.Adaptive("RK45", rtol, atol).advance(sys_, s0, T, still)
    w = np.sqrt(np.diag(sys_.K))
    phi = s0.phi * np.cos(w * T) + s0.dphi / w * np.sin(w * T)
    dphi = -s0.phi * w * np.sin(w * T) + s0.dphi * np.cos(w * T)
    scale = max(float(np.abs(phi).max()), float(np.abs(dphi).max()), float(np.abs(s0.dphi).max()))
    bound = sys_.n_rhs * (rtol * scale + atol)
    assert float(np.abs(got.phi - phi).max()) <= bound
    assert float(np.abs(got.dphi - dphi).max()) <= bound
    assert math.isfinite(got.work_tip) and got.work_tip == 0.0


def test_no_stepper_imports_the_line_model():
    """A stepper knows the model only through protocol.LineSystem: no import of the
    model's modules (equations, model, chain) or of its classes, at any depth."""
    banned_modules = {"equations", "model", "chain"}
    banned_names = {"FlyLine", "LineModel", "ChainEquations"}
    files = sorted(STEPPERS.glob("*.py"))
    assert {f.name for f in files} >= {"protocol.py", "rk4.py", "dirk.py", "adaptive.py"}
    for f in files:
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom):
                parts = set((node.module or "").split("."))
                names = {a.name for a in node.names}
                assert not parts & banned_modules, (f.name, node.module)
                assert not names & (banned_names | banned_modules), (f.name, names)
            elif isinstance(node, ast.Import):
                for a in node.names:
                    assert not set(a.name.split(".")) & banned_modules, (f.name, a.name)
