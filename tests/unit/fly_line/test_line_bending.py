"""Bending stiffness, Kelvin–Voigt damping, leader and fly (opt-in LineParams fields)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq, root
from scipy.special import j0, j1, y0, y1

from castsim.services.fly_line.solver import FlyLine, LineParameterError, LineParams, LineState
from castsim.services.rigid_rod.kinematics import RigidRod

import fly_line_reference as ref
from line_roundoff import assert_banded_and_dense_agree


@pytest.fixture
def rng():
    return np.random.default_rng(20261217)


def short_line(n=7, **kw):
    return LineParams.tapered(length=2.0, n_elements=n, level_length=1.2, r_level=0.52e-3, r_end=0.3e-3, **kw)


# ------------------------------------------------------------------ an independent reference
def _angle(u, v):
    return math.atan2(u[0] * v[1] - u[1] * v[0], u[0] * v[0] + u[1] * v[1])


def _hinge_angles(p, phi, tip_pos):
    """Relative angles θ_j from the node positions (atan2 of successive segments)."""
    nodes = [np.asarray(tip_pos, float)]
    for i in range(len(phi)):
        nodes.append(nodes[-1] + p.lengths[i] * np.array([math.cos(phi[i]), math.sin(phi[i])]))
    seg = [nodes[i + 1] - nodes[i] for i in range(len(phi))]
    th = [0.0 if p.root_clamp is None else _angle([math.cos(p.root_clamp), math.sin(p.root_clamp)], seg[0])]
    th += [_angle(seg[j - 1], seg[j]) for j in range(1, len(phi))]
    return np.array(th), nodes[-1]


def _k(p):
    EI, L = p.EI, p.lengths
    k = [EI[0] / (0.5 * L[0]) if p.root_clamp is not None else 0.0]
    k += [0.5 * (EI[j - 1] + EI[j]) / (0.5 * (L[j - 1] + L[j])) for j in range(1, p.n)]
    return np.array(k)


def reference_accelerations(p, phi, dphi, tp, tv, ta):
    """Lagrange's equations by finite differences: the point-mass chain of the existing
    reference, plus the fly as a point at node n, the springs' potential and the
    dampers' Rayleigh function written with the hinge angles of the node positions."""
    phi = np.asarray(phi, float)
    dphi = np.asarray(dphi, float)
    X, m, V, C, VC, Jp, Jc = ref.kinematics(p, phi, dphi, tp, tv)
    cent = ref._second(lambda q: ref.points(p, q, tp)[0], phi, dphi)
    M = np.einsum("k,kai,kaj->ij", m, Jp, Jp)
    grav = np.array([0.0, -p.g])
    Q = np.einsum("k,kai,ka->i", m, Jp, grav - np.asarray(ta, float)[None, :] - cent)
    Q += np.einsum("kai,ka->i", Jc, ref.air_forces(p, phi, VC))
    if p.fly_mass > 0:
        Jf = ref._jac(lambda q: _hinge_angles(p, q, tp)[1], phi)
        cf = ref._second(lambda q: _hinge_angles(p, q, tp)[1], phi, dphi)
        M += p.fly_mass * Jf.T @ Jf
        Q += p.fly_mass * Jf.T @ (grav - np.asarray(ta, float) - cf)
        vf = Jf @ dphi + np.asarray(tv, float)
        Q += Jf.T @ (-0.5 * p.rho_air * p.fly_drag_area * np.linalg.norm(vf) * vf)
    k = _k(p)
    Jt = ref._jac(lambda q: _hinge_angles(p, q, tp)[0], phi)  # dθ/dφ
    th = _hinge_angles(p, phi, tp)[0]
    Q += -Jt.T @ (k * th) - Jt.T @ (p.eta * k * (Jt @ dphi))
    return np.linalg.solve(M, Q)


def random_case(p, rng, speed=8.0):
    """Random state; neighbouring angles differ by < 1.2 rad, so the reference's atan2
    hinge angles need no unwrapping (the solver's θ_j = φ_j − φ_{j−1} is continuous)."""
    n = p.n
    phi = rng.uniform(-math.pi, math.pi) + np.cumsum(rng.uniform(-1.2, 1.2, n))
    return (LineState(0.0, phi, rng.normal(0.0, speed, n)),
            rng.normal(0, 1, 2), rng.normal(0, 0.6 * speed, 2), rng.normal(0, 6 * speed, 2))


BEND = dict(EI=2e-3, eta=0.01, fly_mass=0.4e-3, fly_drag_area=2e-5)


@pytest.mark.parametrize("kw", [BEND, dict(EI=2e-3, eta=0.01), dict(fly_mass=0.4e-3, fly_drag_area=2e-5),
                                dict(EI=2e-3, eta=0.005, root_clamp=0.3)])
@pytest.mark.parametrize("method", ["banded", "dense"])
def test_accelerations_match_an_independent_lagrangian(kw, method, rng):
    p = short_line(**kw)
    fl = FlyLine(p, method=method)
    for speed in (0.2, 8.0, 60.0):
        st, tp, tv, ta = random_case(p, rng, speed)
        got = fl.accelerations(st, tp, tv, ta)
        want = reference_accelerations(p, st.phi, st.dphi, tp, tv, ta)
        assert got == pytest.approx(want, rel=1e-6, abs=1e-6 * np.abs(want).max())


def test_banded_and_dense_agree_with_everything_on(rng):
    p = LineParams.tapered(n_elements=40, leader_length=2.7, leader_diameter=0.4e-3, leader_EI=5e-6,
                           EI=1e-3, eta=5e-3, fly_mass=0.3e-3, fly_drag_area=3e-5)
    """Within the two solves' roundoff bounds (line_roundoff.assert_banded_and_dense_agree)."""
    b, d = FlyLine(p, method="banded"), FlyLine(p, method="dense")
    for _ in range(3):
        st, tp, tv, ta = random_case(p, rng, 20.0)
        assert_banded_and_dense_agree(p, b, d, st, tp, tv, ta)


# ------------------------------------------------------------------ the Robson chain recovered
def _cast(p, T=0.25, **kw):
    rod = RigidRod()
    fl = FlyLine(p, **kw)
    return fl, fl.advance(LineState.straight(p.n), T, rod)


def test_zero_stiffness_zero_fly_is_the_chain_bit_for_bit():
    _, a = _cast(LineParams.tapered())
    _, b = _cast(LineParams.tapered(EI=0.0, eta=0.005, fly_mass=0.0, fly_drag_area=0.0))
    assert np.array_equal(a.phi, b.phi) and np.array_equal(a.dphi, b.dphi)
    assert (a.work_tip, a.work_air, b.work_bend) == (b.work_tip, b.work_air, 0.0)


@pytest.mark.parametrize("method", ["banded", "dense"])
def test_vanishing_stiffness_through_the_bending_code_is_the_chain_to_1e12(method):
    n = 30 if method == "banded" else 10
    _, a = _cast(LineParams.tapered(n_elements=n), method=method)
    _, b = _cast(LineParams.tapered(n_elements=n, EI=1e-300, eta=1.0), method=method)
    assert LineParams.tapered(EI=1e-300).has_bending
    assert b.phi == pytest.approx(a.phi, abs=1e-12) and b.dphi == pytest.approx(a.dphi, rel=1e-12, abs=1e-9)
    assert b.work_tip == pytest.approx(a.work_tip, rel=1e-12)


def test_a_vanishing_fly_tends_to_the_line_without_fly():
    _, a = _cast(LineParams.tapered())
    _, b = _cast(LineParams.tapered(fly_mass=1e-9, fly_drag_area=1e-12))
    assert b.phi == pytest.approx(a.phi, abs=1e-5)
    assert b.work_tip == pytest.approx(a.work_tip, rel=1e-5)


# ------------------------------------------------------------------ cantilever (clamped heavy beam)
def cantilever(n, EI=1.0, length=1.0, radius=1.5e-3, g=9.81, **kw):
    return LineParams.uniform(length, n, radius, density=1400.0, EI=EI, air=False, g=g, root_clamp=0.0, **kw)


def static_shape(p):
    fl = FlyLine(p)
    z = np.zeros(2)
    acc = lambda q: fl.accelerations(LineState(0, q, np.zeros(p.n)), z, z, z)
    sol = root(acc, np.zeros(p.n))
    assert np.abs(acc(sol.x)).max() < 1e-9 * np.abs(acc(np.zeros(p.n))).max()
    return fl.hinge_positions(LineState(0, sol.x, np.zeros(p.n)), z)


def test_clamped_cantilever_static_shape_converges_to_euler_bernoulli():
    errs = []
    for n in (10, 20, 40):
        p = cantilever(n)
        q = p.masses.sum() / p.total_length * p.g
        nodes = static_shape(p)
        x = nodes[:, 0]
        w = q * x**2 * (6 - 4 * x + x**2) / 24.0  # L = 1, EI = 1
        errs.append(np.abs(-nodes[:, 1] - w).max() / w[-1])
    assert errs[-1] < 0.001  # includes the (w/L)² ≈ 1e-4 geometric nonlinearity
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=0.1)  # second order in the element length
    assert errs[1] / errs[2] == pytest.approx(4.0, rel=0.1)


def cantilever_frequencies(n):
    p = cantilever(n, g=0.0)
    fl = FlyLine(p)
    z = np.zeros(2)
    h = 1e-7
    K = np.empty((n, n))
    for j in range(n):
        d = np.zeros(n)
        d[j] = h
        K[:, j] = (fl.accelerations(LineState(0, d, np.zeros(n)), z, z, z)
                   - fl.accelerations(LineState(0, -d, np.zeros(n)), z, z, z)) / (2 * h)
    w = np.sqrt(np.sort(np.linalg.eigvals(-K).real))
    mu = p.masses.sum() / p.total_length
    return w[:2] / math.sqrt(1.0 / mu)  # / sqrt(EI/(μ L⁴)), L = 1, EI = 1


def test_clamped_cantilever_frequencies_converge_to_1875_and_4694_squared():
    exact = np.array([1.8751041**2, 4.6940911**2])
    errs = [np.abs(cantilever_frequencies(n) / exact - 1) for n in (10, 20, 40)]
    assert errs[-1][0] < 0.01 and errs[-1][1] < 0.02
    for k in range(2):
        assert errs[0][k] > errs[1][k] > errs[2][k]


def test_static_shape_is_where_the_damped_implicit_dynamics_settles():
    p = cantilever(12, eta=0.05)
    fl = FlyLine(p, integrator="sdirk2", dt=5e-3)
    z = np.zeros(2)
    s = fl.advance(LineState(0, np.zeros(12), np.zeros(12)), 1.5, _fixed())
    assert fl.hinge_positions(s, z) == pytest.approx(static_shape(p), abs=1e-6)


def _fixed():
    from castsim.services.fly_line.solver import TipTrajectory
    return TipTrajectory.fixed((0.0, 0.0))


# ------------------------------------------------------------------ hanging chain with a fly
def hanging_fly_exact(length, mu, M, g=9.81):
    """First pendulum frequency of a hanging chain (μ kg/m) with a point mass M at its
    free end: y = A J0(ζ) + B Y0(ζ), ζ = 2ω√(u/g), u = s + M/μ from the fly up;
    y = 0 at the top, ζ y + 2 y_ζ = 0 at the fly (M ÿ = T y_u)."""
    a = M / mu

    def det(w):
        za, zl = 2 * w * math.sqrt(a / g), 2 * w * math.sqrt((length + a) / g)
        return (za * j0(za) - 2 * j1(za)) * y0(zl) - (za * y0(za) - 2 * y1(za)) * j0(zl)

    w_lo = 0.5 * math.sqrt(g / (length + a))  # below the pendulum of the whole length
    ws = np.linspace(w_lo, 3 * math.sqrt(g / length), 400)
    d = [det(w) for w in ws]
    i = next(i for i in range(len(ws) - 1) if d[i] * d[i + 1] < 0)
    return brentq(det, ws[i], ws[i + 1], xtol=1e-14)


def hanging_frequency(n, M):
    p = LineParams.uniform(1.0, n, 0.5e-3, air=False, fly_mass=M)
    fl = FlyLine(p)
    z = np.zeros(2)
    phi0 = np.full(n, -math.pi / 2)
    h = 1e-7
    K = np.empty((n, n))
    for j in range(n):
        d = np.zeros(n)
        d[j] = h
        K[:, j] = (fl.accelerations(LineState(0, phi0 + d, np.zeros(n)), z, z, z)
                   - fl.accelerations(LineState(0, phi0 - d, np.zeros(n)), z, z, z)) / (2 * h)
    return float(np.sqrt(np.sort(np.linalg.eigvals(-K).real))[0]), p


def test_fly_mass_enters_the_hanging_chain_mode():
    e = []
    for n in (10, 20, 40):
        w, p = hanging_frequency(n, M=0.4e-3)
        mu = p.masses.sum()
        exact = hanging_fly_exact(1.0, mu, 0.4e-3)
        e.append(abs(w / exact - 1))
    assert e[-1] < 0.005 and e[0] > e[1] > e[2]
    w0 = hanging_frequency(40, 0.0)[0]
    assert abs(w0 / hanging_frequency(40, 0.4e-3)[0] - 1) > 0.02  # the fly's mass is visible


def test_hanging_line_with_fly_pulls_with_line_plus_fly_weight():
    p = LineParams.uniform(1.0, 10, 0.5e-3, fly_mass=2e-3)
    fl = FlyLine(p)
    z = np.zeros(2)
    st = LineState(0, np.full(10, -math.pi / 2), np.zeros(10))
    assert fl.tip_force(st, z, z, z) == pytest.approx([0.0, -(p.masses.sum() + 2e-3) * p.g], rel=1e-12, abs=1e-15)
    assert fl.accelerations(st, z, z, z) == pytest.approx(np.zeros(10), abs=1e-9)


# ------------------------------------------------------------------ energy books
@pytest.mark.parametrize("kw, integ", [(BEND, dict(integrator="rk4", dt=1e-4)),
                                       (dict(EI=1e-3, eta=5e-3), dict(integrator="rk4", dt=1e-4)),
                                       (BEND, dict(integrator="adaptive", rtol=1e-10, atol=1e-12))])
def test_energy_balance_with_bending_dissipation_and_fly(kw, integ):
    p = LineParams.tapered(**kw)
    rod = RigidRod()
    fl = FlyLine(p, **integ)
    s0 = LineState.straight(p.n)
    s = fl.advance(s0, 0.25, rod)
    E = lambda st, t: sum(fl.energies(st, *rod(t)[:2])) + fl.bending_energy(st)
    lhs = E(s, 0.25) - E(s0, 0.0)
    rhs = s.work_tip + s.work_air + s.work_bend
    assert s.work_bend < 0 and fl.bending_energy(s) > 0 and s.work_air < 0
    assert lhs == pytest.approx(rhs, abs=1e-6 * s.work_tip)
    # the fly's share is in it: leave it out and the books do not close
    if p.fly_mass:
        vf = fl.fly_velocity(s, rod(0.25)[1])
        assert 0.5 * p.fly_mass * float(vf @ vf) > 1e-3 * s.work_tip


def test_damper_and_air_power_never_positive(rng):
    p = short_line(**BEND)
    fl = FlyLine(p)
    for _ in range(20):
        st, _, tv, _ = random_case(p, rng, 30.0)
        assert fl.bending_power(st) <= 0.0 and fl.air_power(st, tv) <= 0.0


# ------------------------------------------------------------------ parameters
def test_EI_follows_the_taper_and_the_leader_appends():
    p = LineParams.tapered(EI=1e-3, leader_length=2.7, leader_diameter=0.4e-3, leader_EI=5e-6,
                           fly_mass=0.1e-3)
    assert p.n == 30 + 8 and p.total_length == pytest.approx(12.7)
    assert p.EI[0] == pytest.approx(1e-3) and p.EI[29] == pytest.approx(1e-3 * (p.radii[29] / 0.52e-3)**4)
    assert np.all(p.EI[30:] == 5e-6) and np.all(p.densities[30:] == 1140.0)
    leader_mass = 1140.0 * math.pi * (0.2e-3)**2 * 2.7
    assert p.masses[30:].sum() == pytest.approx(leader_mass)
    assert p.total_mass == pytest.approx(LineParams.tapered().total_mass + leader_mass + 0.1e-3)
    u = LineParams.uniform(1.0, 4, 1e-3, EI=2.0)
    assert np.all(u.EI == 2.0) and u.hinge_stiffness == pytest.approx([0.0, 8.0, 8.0, 8.0])


@pytest.mark.parametrize("kw, field", [(dict(EI=-1.0), "EI"), (dict(EI=[1.0, 2.0]), "EI"), (dict(eta=-1e-3), "eta"),
                                       (dict(fly_mass=-1.0), "fly_mass"), (dict(fly_drag_area=1e-4), "fly_drag_area"),
                                       (dict(densities=[1.0]), "densities"), (dict(root_clamp=math.inf), "root_clamp")])
def test_bad_new_parameters_are_refused_by_name(kw, field):
    with pytest.raises(LineParameterError, match=field):
        LineParams.uniform(1.0, 4, 1e-3, **kw)


def test_work_bend_survives_to_dict_and_default_mapping_is_unchanged():
    s = LineState(0.1, [1.0, 2.0], [0.0, 0.5], 1.0, -0.5, -0.25)
    assert LineState.from_dict(s.to_dict()) == s
    assert set(LineState.straight(3).to_dict()) == {"t", "phi", "dphi", "work_tip", "work_air"}


def test_bending_line_converges_under_refinement_at_reduced_duration():
    """The docs' claim in short: the preset's shape at 0.3 s moves < 5 cm from 120 to 240
    line elements, while 30 → 60 still moves it several times more."""
    from castsim.services.fly_line.solver import bending_line

    def shape(n):
        p = bending_line(n)
        fl = FlyLine(p, integrator="sdirk2", dt=5e-4)
        s = fl.advance(LineState.straight(p.n), 0.3, RigidRod())
        nodes = fl.hinge_positions(s, RigidRod()(0.3)[0])
        seg = np.linalg.norm(np.diff(nodes, axis=0), axis=1)
        arc = np.concatenate(([0.0], np.cumsum(seg)))
        u = np.linspace(0.0, arc[-1], 400)
        return np.stack([np.interp(u, arc, nodes[:, 0]), np.interp(u, arc, nodes[:, 1])], axis=1)

    d = lambda a, b: float(np.linalg.norm(a - b, axis=1).max())
    coarse, fine = d(shape(30), shape(60)), d(shape(120), shape(240))
    assert fine < 0.05
    assert coarse > 5 * fine  # converging: the coarse meshes still differ (7 cm at η = 50 ms)
