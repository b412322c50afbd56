"""The line in time against exact solutions (issue 21 item 7): free fall in vacuum and with
drag, a line towed at constant speed (the critical angle), pinned-free beam frequencies and
the Kelvin–Voigt damping ratio ζ = ηω/2, each with its observed order.

The orders, and why:
- free fall (vacuum and with drag) and the towed line's steady state are exact solutions of
  the discrete chain itself (a straight line on which every element's net force per unit
  mass is the tip's acceleration): the error is roundoff at any dt and n, checked as such;
  the towed line's transient converges in time at SDIRK2's order 2;
- the pinned-free frequencies converge at order 4 in the element length: the elements' own
  inertia m L²/12 cancels the O(L²) error of the hinge springs' curvature (without it,
  the paper's form, order 2);
- Kelvin–Voigt: the semi-discrete damping ratio is ηω/2 exactly (the dampers are η times the
  springs); in time a mode's exponent s = −ζω ± iω√(1 − ζ²) converges at the integrator's
  order (SDIRK2 2, SDIRK3 3).
Each order is asserted as log₂ of an error ratio within ±0.25 of the method's.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from castsim.services.fly_line.solver import FlyLine, LineParams, LineState, TipTrajectory
from castsim.services.fly_line.solver.params import RE_PER_R_V, drag_coefficient

R = 0.5e-3  # m, a fly line's belly radius (0.98 g/m at 1158 kg/m³)
BAND = 0.25  # observed order = the method's ± this


def order(e_coarse: float, e_fine: float) -> float:
    """Observed order of a halving: log₂ of the error ratio."""
    return math.log2(e_coarse / e_fine)


def linearised(p: LineParams) -> tuple[np.ndarray, np.ndarray]:
    """(∂φ̈/∂φ, ∂φ̈/∂φ̇) (n, n) 1/s², 1/s of a line straight along +x at rest, tip fixed."""
    fl, n, z, h = FlyLine(p), p.n, np.zeros(2), 1e-6
    A, B = np.empty((n, n)), np.empty((n, n))
    for j in range(n):
        d = np.zeros(n)
        d[j] = h
        acc = lambda phi, dphi: fl.accelerations(LineState(0.0, phi, dphi), z, z, z)
        A[:, j] = (acc(d, 0 * d) - acc(-d, 0 * d)) / (2 * h)
        B[:, j] = (acc(0 * d, d) - acc(0 * d, -d)) / (2 * h)
    return A, B


def weightless(n: int, **kw) -> LineParams:
    """1 m of uniform line, EI = 1e-3 N·m², no air, no gravity (a pinned-free beam)."""
    return LineParams.uniform(1.0, n, R, air=False, g=0.0, EI=1e-3, **kw)


# ------------------------------------------------------------------ free fall
def test_free_fall_in_vacuum_is_the_weightless_line():
    """A bent, vibrating line whose tip falls freely moves relative to the tip exactly as
    the weightless line on a fixed tip; held, gravity moves it by tenths of a radian."""
    n, T = 16, 0.3
    phi0 = 0.2 * np.sin(np.linspace(0.0, 2.0, n))
    fall = lambda t: (np.array([0.0, -4.905 * t * t]), np.array([0.0, -9.81 * t]), np.array([0.0, -9.81]))
    heavy = LineParams.uniform(1.0, n, R, air=False, EI=1e-3, eta=5e-3)
    fl = FlyLine(heavy, integrator="sdirk2", dt=1e-3)
    s_fall = fl.advance(LineState(0.0, phi0, np.zeros(n)), T, fall)
    f_fall = fl.tip_force(s_fall, *fall(T))
    fl0 = FlyLine(weightless(n, eta=5e-3), integrator="sdirk2", dt=1e-3)
    s0 = fl0.advance(LineState(0.0, phi0, np.zeros(n)), T, TipTrajectory.fixed((0.0, 0.0)))
    assert np.abs(s_fall.phi - s0.phi).max() < 1e-12 and np.abs(s_fall.dphi - s0.dphi).max() < 1e-10
    np.testing.assert_allclose(f_fall, fl0.tip_force(s0, np.zeros(2), np.zeros(2), np.zeros(2)), atol=1e-12)
    held = fl.advance(LineState(0.0, phi0, np.zeros(n)), T, TipTrajectory.fixed((0.0, 0.0)))
    assert np.abs(held.phi - s0.phi).max() > 0.1


def _falling_cylinder(p: LineParams):
    """The vertical fall from rest of a horizontal uniform line in air (every element alike):
    v̇ = −g − ρ_a r C_D(Re) v|v| / (ρ π r²), as a tip motion t -> (pos, vel, acc), and its
    terminal speed (m/s)."""
    k = p.rho_air * R / (p.density * math.pi * R * R)
    cd = lambda v: float(drag_coefficient(RE_PER_R_V * R * abs(v)))
    rhs = lambda v: -p.g - k * cd(v) * v * abs(v)
    sol = solve_ivp(lambda t, y: [y[1], rhs(y[1])], (0.0, 2.0), [0.0, 0.0], rtol=1e-12, atol=1e-12,
                    dense_output=True, method="DOP853")

    def tip(t):
        y, v = sol.sol(t)
        return np.array([0.0, y]), np.array([0.0, v]), np.array([0.0, rhs(v)])
    return tip, brentq(lambda u: p.g - k * cd(u) * u * u, 0.1, 100.0, xtol=1e-14)


def test_free_fall_with_drag_follows_the_falling_cylinder_to_terminal_speed():
    """A horizontal line whose tip falls as the line would alone in air (from rest to 99 %
    of its terminal speed) stays horizontal and pulls on the tip with nothing; the same tip
    in vacuum lets it swing down."""
    n = 20
    p = LineParams.uniform(1.0, n, R, EI=1e-4, eta=5e-3)
    tip, u_t = _falling_cylinder(p)
    assert -tip(2.0)[1][1] > 0.99 * u_t and 3.0 < u_t < 4.0  # ≈ 3.5 m/s, C_D ≈ 1.2 at Re ≈ 240
    weight = p.masses.sum() * p.g
    for dt in (2e-3, 1e-3):
        fl = FlyLine(p, integrator="sdirk2", dt=dt, newton_tol=1e-12)  # φ̇ is resolved to newton_tol / dt
        worst = [0.0]
        on_step = lambda t, phi, dphi: worst.__setitem__(0, max(worst[0], float(np.abs(phi).max())))
        s = fl.advance(LineState(0.0, np.zeros(n), np.zeros(n)), 2.0, tip, on_step=on_step)
        assert worst[0] < 1e-9 and np.abs(s.dphi).max() < 1e-8
        assert np.linalg.norm(fl.tip_force(s, *tip(2.0))) < 1e-9 * weight
    vac = FlyLine(LineParams.uniform(1.0, n, R, EI=1e-4, eta=5e-3, air=False), integrator="sdirk2", dt=2e-3)
    s = vac.advance(LineState(0.0, np.zeros(n), np.zeros(n)), 0.5, tip)
    assert np.abs(s.phi).max() > 0.1  # without the drag that holds it up, the line swings down


# ------------------------------------------------------------------ towed line
def _tow(U):
    return lambda t: (np.array([-U * t, 0.0]), np.array([-U, 0.0]), np.zeros(2))


def test_towed_line_settles_at_the_critical_angle_and_pulls_with_weight_plus_drag():
    """Towed at U along −x, a uniform line trails straight at the critical angle θ below
    the flow where the normal drag balances the normal weight: ρ_a r C_D U² sin²θ =
    ρ π r² g cos θ (Re from |v| = U, so C_D is one number); the tip then carries the
    weight plus the drag (normal and skin friction)."""
    n, U = 20, 5.0
    p = LineParams.uniform(1.0, n, R, EI=1e-4, eta=5e-3)
    cd = float(drag_coefficient(RE_PER_R_V * R * U))
    a = p.density * math.pi * R * p.g / (p.rho_air * cd * U * U)
    theta = math.acos((math.sqrt(a * a + 4.0) - a) / 2.0)  # 39.2°
    fl = FlyLine(p, integrator="sdirk2", dt=2e-3)
    s = fl.advance(LineState(0.0, np.full(n, -1.5), np.zeros(n)), 6.0, _tow(U))
    assert np.abs(s.phi + theta).max() < 1e-4 and math.degrees(theta) == pytest.approx(39.2, abs=0.1)
    e_s, e_n = np.array([math.cos(theta), -math.sin(theta)]), np.array([math.sin(theta), math.cos(theta)])
    v = np.array([-U, 0.0])
    vs, vn = float(v @ e_s), float(v @ e_n)
    drag = -(p.rho_air * R * cd * vn * abs(vn)) * e_n - (p.Cs * p.rho_air * math.pi * R * vs * abs(vs)) * e_s
    np.testing.assert_allclose(fl.tip_force(s, *_tow(U)(6.0)), drag + [0.0, -p.masses.sum() * p.g],
                               rtol=1e-4, atol=1e-8)


def test_towed_lines_transient_converges_at_sdirk2s_order():
    n, U, T = 20, 5.0, 0.3
    p = LineParams.uniform(1.0, n, R, EI=1e-4, eta=5e-3)
    start = LineState(0.0, np.full(n, -1.5), np.zeros(n))
    run = lambda dt: FlyLine(p, integrator="sdirk2", dt=dt, newton_tol=1e-12).advance(start, T, _tow(U)).phi
    ref = run(1e-4)
    e = [np.abs(run(dt) - ref).max() for dt in (4e-3, 2e-3, 1e-3)]
    assert order(e[1], e[2]) == pytest.approx(2.0, abs=BAND), e
    assert e[2] < 2e-5


# ------------------------------------------------------------------ pinned-free beam
def _pinned_free_errors(n: int, rotational_inertia: bool) -> np.ndarray:
    """Relative errors of the first two elastic frequencies against β² √(EI/μ), β L the
    roots of tan βL = tanh βL (3.9266, 7.0686)."""
    p = weightless(n, rotational_inertia=rotational_inertia)
    w = np.sqrt(np.abs(np.sort(np.linalg.eigvals(-linearised(p)[0]).real)))[1:3]  # [0]: the rigid swing
    bl = [brentq(lambda x: math.tan(x) - math.tanh(x), lo, hi) for lo, hi in ((3.5, 4.5), (6.8, 7.5))]
    return np.abs(w / (np.square(bl) * math.sqrt(1e-3 / p.masses.sum())) - 1.0)


@pytest.mark.parametrize("rotational_inertia, expect", [(True, 4.0), (False, 2.0)])
def test_pinned_free_beam_frequencies_converge_at_their_order(rotational_inertia, expect):
    e = [_pinned_free_errors(n, rotational_inertia) for n in (8, 16, 32)]
    for k in range(2):
        assert order(e[1][k], e[2][k]) == pytest.approx(expect, abs=BAND), (k, e)
    assert e[2].max() < (2e-6 if rotational_inertia else 5e-3)


# ------------------------------------------------------------------ Kelvin–Voigt damping
@pytest.mark.parametrize("integrator, expect", [("sdirk2", 2.0), ("sdirk3", 3.0)])
def test_kelvin_voigt_damping_ratio_is_eta_omega_over_two_at_the_integrators_order(integrator, expect):
    n, eta = 16, 5e-3
    p = weightless(n, eta=eta)
    A, B = linearised(p)
    np.testing.assert_allclose(B, eta * A, atol=1e-9 * np.abs(A).max())  # dampers = η × springs
    s, V = np.linalg.eig(np.block([[np.zeros((n, n)), np.eye(n)], [A, B]]))
    elastic = [k for k in np.argsort(np.abs(s)) if s[k].imag > 1.0]  # not the rigid swing (s ≈ 0)
    for k in elastic[:3]:  # ζ = −Re s / |s| against η ω / 2, ω = |s| the undamped frequency
        assert -s[k].real / abs(s[k]) == pytest.approx(eta * abs(s[k]) / 2, rel=1e-9)
    k = elastic[0]  # the first mode, ω = 16.2 rad/s, ζ = 0.040
    errs_s, errs_zeta = _stepped_mode_errors(p, integrator, s[k], V[:, k], (32, 64, 128))
    assert order(errs_s[1], errs_s[2]) == pytest.approx(expect, abs=BAND), errs_s
    assert order(errs_zeta[1], errs_zeta[2]) == pytest.approx(expect, abs=BAND), errs_zeta
    assert errs_zeta[2] < 1e-4  # ζ = 0.0404 to 0.25 %


def _stepped_mode_errors(p: LineParams, integrator: str, s_k: complex, v_k: np.ndarray, per_period,
                         amplitude: float = 1e-4):
    """Relative errors of mode k's exponent s_k (1/s, eigenvector v_k (2n,) of the
    linearised line) and absolute errors of its ζ, stepped from that mode alone (largest
    angle ``amplitude`` rad) over two periods at each number of steps per period."""
    n = p.n
    x0 = (v_k + v_k.conj()).real
    x0 *= amplitude / np.abs(x0[:n]).max()  # small: the chain is linear to O(amplitude²)
    A, B = linearised(p)
    s, V = np.linalg.eig(np.block([[np.zeros((n, n)), np.eye(n)], [A, B]]))
    W = np.linalg.inv(V)[int(np.argmin(np.abs(s - s_k)))]
    errs_s, errs_zeta = [], []
    for m in per_period:
        h = 2 * math.pi / abs(s_k) / m
        c = [W @ x0]
        fl = FlyLine(p, integrator=integrator, dt=h, newton_tol=1e-14, newton_max_iter=30)
        fl.advance(LineState(0.0, x0[:n], x0[n:]), 2 * m * h, TipTrajectory.fixed((0.0, 0.0)),
                   on_step=lambda t, phi, dphi: c.append(W @ np.concatenate((phi, dphi))))
        c = np.asarray(c)
        s_h = np.mean(np.log(c[1:] / c[:-1])) / h  # the mode's exponent, stepped
        errs_s.append(abs(s_h - s_k) / abs(s_k))
        errs_zeta.append(abs(-s_h.real / abs(s_h) + s_k.real / abs(s_k)))
    return errs_s, errs_zeta


def test_a_leader_with_its_own_eta_vibrates_at_its_own_damping_ratio():
    """A stiff line (EI 1e-3 N·m², η 5 ms) ending in a leader 10⁴ times softer with its own
    η = 1 ms: the leader's modes keep their strain energy in the leader, so they decay at
    ζ = η_leader ω / 2 (the line's η there would be 5×). Kelvin–Voigt dissipates the
    η-weighted strain energy: ζ = (ω/2) xᵀCx / xᵀKx over the undamped mode x, to first
    order in ζ (non-proportional damping couples the modes at O(ζ) relative), and the
    stepped mode's exponent converges to its own at SDIRK2's order 2."""
    nl = nd = 8
    n = nl + nd
    EI = np.concatenate((np.full(nl, 1e-3), np.full(nd, 1e-7)))
    kw = dict(air=False, g=0.0, EI=EI, eta=5e-3, n_leader=nd)
    p = LineParams(np.full(n, 1.0 / n), np.full(n, R), leader_eta=1e-3, **kw)
    assert p.uniform_eta is None
    fl = FlyLine(p)
    A, B = linearised(p)
    s, V = np.linalg.eig(np.block([[np.zeros((n, n)), np.eye(n)], [A, B]]))
    w2, X = np.linalg.eig(-A)  # undamped: K x = ω² M x
    elastic = [k for k in np.argsort(np.abs(s)) if s[k].imag > 1.0]
    for k in elastic[:3]:
        om = abs(s[k])
        zeta = -s[k].real / om
        x = X[:, int(np.argmin(np.abs(np.sqrt(np.abs(w2.real)) - om)))].real
        energy = float(x @ fl.damping @ x) / float(x @ fl.stiffness @ x)  # the η its strain sees
        assert zeta / (om / 2) == pytest.approx(energy, rel=zeta)
        assert zeta / (om / 2) == pytest.approx(1e-3, rel=0.01)  # the leader's, not the line's 5 ms
    one = LineParams(np.full(n, 1.0 / n), np.full(n, R), **kw)  # no leader_eta: the line's η everywhere
    s1 = np.linalg.eigvals(np.block([[np.zeros((n, n)), np.eye(n)], [*linearised(one)]]))
    k1 = [k for k in np.argsort(np.abs(s1)) if s1[k].imag > 1.0][0]
    # (exact in the semi-discrete line; 1e-6: the eigensolver on a 10⁴ stiffness contrast)
    assert -s1[k1].real / abs(s1[k1]) == pytest.approx(5e-3 * abs(s1[k1]) / 2, rel=1e-6)
    k = elastic[0]  # ω = 1.27 rad/s, ζ = 6.4e-4
    # 1e-6 rad: a leader without tension bends nonlinearly at O(amplitude² · contrast)
    errs_s, errs_zeta = _stepped_mode_errors(p, "sdirk2", s[k], V[:, k], (16, 32, 64), amplitude=1e-6)
    assert order(errs_s[1], errs_s[2]) == pytest.approx(2.0, abs=BAND), errs_s
    # ζ this light (6e-4) is stepped at order 3 here (SDIRK2's leading error is in the
    # frequency); at least 2, and the stepped decay is the leader's: within 1 % of its ζ
    assert order(errs_zeta[1], errs_zeta[2]) >= 2.0 - BAND, errs_zeta
    assert errs_zeta[2] < 0.01 * (-s[k].real / abs(s[k]))
