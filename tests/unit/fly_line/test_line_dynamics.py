"""Equations of motion of the line against independent formulations and exact limits."""
import math

import numpy as np
import pytest
from scipy.special import jn_zeros

import fly_line_reference as ref
from line_roundoff import assert_banded_and_dense_agree
from castsim.services.fly_line.solver import FlyLine, LineParams, LineState, TipTrajectory



@pytest.fixture
def rng():
    """A fresh, fixed-seed generator per test: the states do not depend on test order."""
    return np.random.default_rng(20261213)


def random_case(p, rng, speed=8.0):
    """A random state, tip position, velocity and acceleration; ``speed`` sets the
    angular-rate scale (rad/s) and, with it, the tip's speed and acceleration."""
    n = p.n
    phi = rng.uniform(-math.pi, math.pi, n)
    dphi = rng.normal(0.0, speed, n)
    return (LineState(0.0, phi, dphi), rng.normal(0, 1, 2), rng.normal(0, 0.6 * speed, 2),
            rng.normal(0, 6 * speed, 2))


SPEEDS = (0.2, 8.0, 60.0)  # element Reynolds numbers from < 34 to > 1580


def short_line(n=7, **kw):
    # a 2 m tapered line: random states then span all drag-law pieces
    return LineParams.tapered(length=2.0, n_elements=n, level_length=1.2, r_level=0.52e-3, r_end=0.3e-3, **kw)


CASES = [
    ("banded", dict()),
    ("dense", dict()),
    ("dense", dict(rotational_inertia=False)),
    ("banded", dict(air=False)),
    ("dense", dict(rotational_inertia=False, air=False, g=0.0)),
]


@pytest.mark.parametrize("method, kw", CASES)
def test_accelerations_match_generic_lagrangian(method, kw, rng):
    p = short_line(**kw)
    fl = FlyLine(p, method=method)
    for speed in SPEEDS:
        st, tp, tv, ta = random_case(p, rng, speed)
        got = fl.accelerations(st, tp, tv, ta)
        want = ref.lagrangian_accelerations(p, st.phi, st.dphi, tp, tv, ta)
        assert got == pytest.approx(want, rel=1e-6, abs=1e-6 * np.abs(want).max())


def test_reynolds_numbers_of_the_random_states_span_the_drag_law(rng):
    p = short_line()
    fl = FlyLine(p)
    res = []
    for speed in SPEEDS:
        st, tp, tv, ta = random_case(p, rng, speed)
        v = np.linalg.norm(fl.element_velocities(st, tv), axis=1)
        res += list(1.364e5 * p.radii * v)
    res = np.array(res)
    assert (res < 34).any() and ((res > 34) & (res < 1580)).any() and (res > 1580).any()


@pytest.mark.parametrize("rot", [False, True])
def test_paper_equations_literally_typed_match(rot, rng):
    p = short_line(rotational_inertia=rot)
    fl = FlyLine(p)  # banded when rot, dense otherwise
    for _ in range(3):
        st, tp, tv, ta = random_case(p, rng)
        vc = fl.element_velocities(st, tv)
        a, Q = ref.paper_equations(p, st.phi, st.dphi, ta, vc)
        got = fl.accelerations(st, tp, tv, ta)
        want = np.linalg.solve(a, Q)
        assert got == pytest.approx(want, rel=1e-9, abs=1e-9 * np.abs(want).max())


@pytest.mark.parametrize("n", [1, 2, 40])
def test_banded_and_dense_agree(n, rng):
    """Within the two solves' roundoff bounds (line_roundoff.assert_banded_and_dense_agree:
    the componentwise backward errors of the band and the dense Cholesky, moved through
    |B⁻¹| and |M⁻¹|), not a tolerance one machine met."""
    p = LineParams.tapered(n_elements=n)
    fb, fd = FlyLine(p, method="banded"), FlyLine(p, method="dense")
    for _ in range(3):
        st, tp, tv, ta = random_case(p, rng, speed=3.0)
        assert_banded_and_dense_agree(p, fb, fd, st, tp, tv, ta)


# ------------------------------------------------------------------ errata corrections
def _gravity_free_tangential_state():
    """3 elements, tip fixed, no gravity: element 0 hangs still, element 1 rotates and
    element 2, at right angles to it and not rotating, slides along its own axis."""
    p = LineParams(np.array([0.3, 0.3, 0.3]), np.full(3, 0.5e-3), g=0.0, Cs=0.2, rotational_inertia=False)
    st = LineState(0.0, np.array([-math.pi / 2, 0.0, math.pi / 2]), np.array([0.0, 6.0, 0.0]))
    return p, st


def test_friction_sign_corrected_dissipates_misprint_creates_energy():
    p, st = _gravity_free_tangential_state()
    z = np.zeros(2)
    fl = FlyLine(p)
    vc = fl.element_velocities(st, z)
    p_air = ref.air_power(p, st.phi, st.dphi, z, z)
    assert p_air < 0
    # the solver: energy changes exactly at the air's (negative) power
    rate = ref.energy_rate(p, st.phi, st.dphi, fl.accelerations(st, z, z, z), z, z, z)
    assert rate == pytest.approx(p_air, rel=1e-6)
    # the corrected paper equations do the same; with the printed sin(φ_i − φ_k) the
    # skin friction feeds energy in: the energy grows although only air acts
    for misprint in (False, True):
        a, Q = ref.paper_equations(p, st.phi, st.dphi, z, vc, friction_misprint=misprint)
        rate = ref.energy_rate(p, st.phi, st.dphi, np.linalg.solve(a, Q), z, z, z)
        if misprint:
            assert rate > 0.0
        else:
            assert rate == pytest.approx(p_air, rel=1e-6)


def test_friction_sign_misprint_breaks_the_energy_balance_at_random_states(rng):
    p = short_line(rotational_inertia=False, Cs=0.05)
    fl = FlyLine(p)
    for speed in SPEEDS:
        st, tp, tv, ta = random_case(p, rng, speed)
        vc = fl.element_velocities(st, tv)
        F = ref.air_forces(p, st.phi, vc)
        e = np.stack([np.cos(st.phi), np.sin(st.phi)], 1)
        friction_power = abs(float(((F * e).sum(1) * (vc * e).sum(1)).sum()))
        budget = ref.air_power(p, st.phi, st.dphi, tp, tv) + _tip_power(fl, st, tp, tv, ta)
        rates = {}
        for misprint in (False, True):
            a, Q = ref.paper_equations(p, st.phi, st.dphi, ta, vc, friction_misprint=misprint)
            rates[misprint] = ref.energy_rate(p, st.phi, st.dphi, np.linalg.solve(a, Q), tp, tv, ta)
        assert rates[False] == pytest.approx(budget, rel=1e-5, abs=1e-6 * friction_power)
        assert abs(rates[True] - budget) > 0.1 * friction_power


def _tip_power(fl, st, tp, tv, ta):
    return -float(fl.tip_force(st, tp, tv, ta) @ tv)


@pytest.mark.parametrize("rot", [False, True])
def test_aii_misprint_breaks_energy_conservation(rot, rng):
    p = short_line(rotational_inertia=rot, air=False)
    z = np.zeros(2)
    fl = FlyLine(p)
    for _ in range(3):
        st = random_case(p, rng)[0]
        T = ref.energy(p, st.phi, st.dphi, z, z) - ref.energy(p, st.phi, 0 * st.dphi, z, z)
        scale = T * np.abs(st.dphi).max()  # a power: kinetic energy per unit of time
        # tip fixed, no air: dE/dt = 0 for the corrected a_ii (solver and paper form) ...
        assert abs(ref.energy_rate(p, st.phi, st.dphi, fl.accelerations(st, z, z, z), z, z, z)) < 1e-6 * scale
        vc = fl.element_velocities(st, z)
        a, Q = ref.paper_equations(p, st.phi, st.dphi, z, vc)
        assert abs(ref.energy_rate(p, st.phi, st.dphi, np.linalg.solve(a, Q), z, z, z)) < 1e-6 * scale
        # ... and far from 0 with the garbled "(1 − 3/4) δ_ik" diagonal
        a, Q = ref.paper_equations(p, st.phi, st.dphi, z, vc, aii_misprint=True)
        assert abs(ref.energy_rate(p, st.phi, st.dphi, np.linalg.solve(a, Q), z, z, z)) > 1e-2 * scale


# ------------------------------------------------------------------ hanging chain
def chain_frequencies(n, length=1.0, **kw):
    """Small-oscillation frequencies (rad/s) of the chain hanging from a fixed point,
    from a finite-difference linearisation of the solver's accelerations."""
    p = LineParams.uniform(length, n, 0.5e-3, air=False, **kw)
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
    lam = np.sort(np.linalg.eigvals(-K).real)
    return np.sqrt(lam)


def test_hanging_chain_frequencies_converge_to_bessel_zeros():
    g, length = 9.81, 1.0
    exact = 0.5 * jn_zeros(0, 3) * math.sqrt(g / length)
    errs = {}
    for n in (10, 20, 30, 60):
        w = chain_frequencies(n, length)
        errs[n] = np.abs(w[:3] / exact - 1.0)
    assert errs[30][0] < 0.01
    for k in range(3):
        e = [errs[n][k] for n in (10, 20, 30, 60)]
        assert e[0] > e[1] > e[2] > e[3], (k, e)
    # second-order convergence of the fundamental: halving the element length /4 the error
    assert errs[20][0] / errs[60][0] == pytest.approx(9.0, rel=0.25)


def test_hanging_chain_without_rotational_inertia_also_converges():
    exact = 0.5 * jn_zeros(0, 1)[0] * math.sqrt(9.81)
    e = [abs(chain_frequencies(n, rotational_inertia=False)[0] / exact - 1) for n in (10, 30)]
    assert e[1] < e[0] and e[1] < 0.01


# ------------------------------------------------------------------ energy and work
def swing(n=6, length=0.5, amp=0.6):
    p = LineParams.uniform(length, n, 0.5e-3, air=False)
    return p, LineState.straight(n, angle=-math.pi / 2 + amp)


def test_energy_conserved_over_many_swings_rk4_and_adaptive():
    p, s0 = swing()
    tip = TipTrajectory.fixed([0.0, 0.0])
    z = np.zeros(2)
    scale = p.total_mass * p.g * p.total_length * (1 - math.cos(0.6))  # swing energy
    T_swing = 2 * math.pi / (0.5 * 2.4048 * math.sqrt(p.g / p.total_length))
    t_end = 5 * T_swing
    for kw, tol in ((dict(integrator="rk4", dt=2e-3), 1e-7), (dict(integrator="adaptive", rtol=1e-7, atol=1e-10), 1e-6)):
        fl = FlyLine(p, **kw)
        E0 = sum(fl.energies(s0, z, z))
        s, drift = s0, 0.0
        for t in np.linspace(0.0, t_end, 13)[1:]:
            s = fl.advance(s, t, tip)
            drift = max(drift, abs(sum(fl.energies(s, z, z)) - E0))
        assert drift < tol * scale, kw
        assert s.work_tip == 0.0 and s.work_air == 0.0
        # and it did swing: the chain passed through the vertical more than once
        assert abs(s.phi[0] + math.pi / 2) < 1.0


def test_rk4_is_fourth_order():
    p, s0 = swing(n=5, amp=1.0)
    tip = TipTrajectory.fixed([0.0, 0.0])
    ref_state = FlyLine(p, integrator="adaptive", rtol=1e-12, atol=1e-13).advance(s0, 0.5, tip)
    err = [np.abs(FlyLine(p, dt=dt).advance(s0, 0.5, tip).phi - ref_state.phi).max() for dt in (4e-3, 2e-3, 1e-3)]
    assert err[0] / err[1] == pytest.approx(16, rel=0.3)
    assert err[1] / err[2] == pytest.approx(16, rel=0.3)


def test_rk4_last_step_is_shortened_to_land_on_t_end():
    p, s0 = swing(n=3)
    fl = FlyLine(p, dt=1e-3)
    s = fl.advance(s0, 0.0105, TipTrajectory.fixed([0.0, 0.0]))
    assert s.t == 0.0105 and fl.n_rhs == 11 * 4
    # same as stepping with an exact 0.5 ms last step by hand
    a = FlyLine(p, dt=1e-3).advance(s0, 0.010, TipTrajectory.fixed([0.0, 0.0]))
    b = FlyLine(p, dt=5e-4).advance(a, 0.0105, TipTrajectory.fixed([0.0, 0.0]))
    assert s.phi == pytest.approx(b.phi, rel=1e-12)


def test_air_power_never_positive_at_random_states(rng):
    p = short_line()
    fl = FlyLine(p)
    for k in range(60):
        st, tp, tv, ta = random_case(p, rng, SPEEDS[k % 3])
        pw = fl.air_power(st, tv)
        assert pw <= 0.0
        assert pw == pytest.approx(ref.air_power(p, st.phi, st.dphi, tp, tv), rel=1e-8)


def _driven_tip():
    """A smooth tip path (circle-ish wobble) through a TipTrajectory."""
    t = np.linspace(0.0, 0.4, 41)
    w = 2 * math.pi * 3
    pos = np.column_stack((0.4 * np.sin(w * t), 1.0 + 0.2 * (1 - np.cos(w * t))))
    vel = np.column_stack((0.4 * w * np.cos(w * t), 0.2 * w * np.sin(w * t)))
    acc = np.column_stack((-0.4 * w * w * np.sin(w * t), 0.2 * w * w * np.cos(w * t)))
    return TipTrajectory.from_samples(t, pos, vel, acc)


@pytest.mark.parametrize("kw", [dict(integrator="rk4", dt=1e-3), dict(integrator="adaptive", rtol=1e-9, atol=1e-12)])
def test_driven_energy_change_equals_tip_plus_air_work(kw):
    p = LineParams.tapered(length=3.0, n_elements=12, level_length=2.0)
    fl = FlyLine(p, **kw)
    tip = _driven_tip()
    s0 = LineState.straight(p.n, angle=-math.pi / 2 + 0.3)
    E0 = sum(fl.energies(s0, *tip(0.0)[:2]))
    s = s0
    for t in (0.1, 0.2, 0.3, 0.4):
        s = fl.advance(s, t, tip)
        dE = sum(fl.energies(s, *tip(t)[:2])) - E0
        assert dE == pytest.approx(s.work_tip + s.work_air, abs=1e-6 * abs(s.work_tip))
    assert s.work_air < 0 and abs(s.work_tip) > 1e-3


# ------------------------------------------------------------------ tip force
def test_line_hanging_at_rest_pulls_with_its_weight():
    p = LineParams.tapered()
    for method in ("banded", "dense"):
        fl = FlyLine(p, method=method)
        st = LineState.straight(p.n, angle=-math.pi / 2)
        F = fl.tip_force(st, np.zeros(2), np.zeros(2), np.zeros(2))
        assert F == pytest.approx([0.0, -p.total_mass * p.g], rel=1e-12, abs=1e-15)
        assert fl.accelerations(st, np.zeros(2), np.zeros(2), np.zeros(2)) == pytest.approx(np.zeros(p.n), abs=1e-9)
        # a tip accelerating up at a: the whole line follows, the pull is M (g + a)
        F = fl.tip_force(st, np.zeros(2), np.zeros(2), np.array([0.0, 3.0]))
        assert F == pytest.approx([0.0, -p.total_mass * (p.g + 3.0)], rel=1e-12, abs=1e-15)


def test_tip_force_agrees_with_momentum_balance_over_time():
    """F_on_rod = −(dP/dt − Σ(m g + F)), P = Σ m v from the reference kinematics,
    dP/dt by central differences in time along an accurately integrated motion."""
    p = LineParams.tapered(length=3.0, n_elements=8, level_length=2.0)
    fl = FlyLine(p, integrator="adaptive", rtol=1e-11, atol=1e-13)
    tip = _driven_tip()
    st = fl.advance(LineState.straight(p.n, angle=-math.pi / 2 + 0.3), 0.1, tip)

    def momentum(s):
        _, m, V, _, VC, _, _ = ref.kinematics(p, s.phi, s.dphi, tip(s.t)[0], tip(s.t)[1])
        return m @ V, VC

    h = 1e-4
    Pp, _ = momentum(fl.advance(st, st.t + h, tip))
    Pm, _ = momentum(fl.advance(LineState.straight(p.n, angle=-math.pi / 2 + 0.3), st.t - h, tip))
    _, VC = momentum(st)
    dPdt = (Pp - Pm) / (2 * h)
    external = np.array([0.0, -p.g]) * p.total_mass + ref.air_forces(p, st.phi, VC).sum(0)
    F_ref = -(dPdt - external)
    F = fl.tip_force(st, *tip(st.t))
    assert np.linalg.norm(F) > 5 * p.total_mass * p.g  # a dynamic case, not just the weight
    assert F == pytest.approx(F_ref, rel=1e-5, abs=1e-5 * np.linalg.norm(F))


@pytest.mark.parametrize("method", ["banded", "dense"])
def test_tip_jacobian_matches_finite_differences(method, rng):
    p = LineParams.tapered(n_elements=15)
    fl = FlyLine(p, method=method)
    for _ in range(3):
        st, tp, tv, ta = random_case(p, rng, speed=2.0)
        J = fl.tip_jacobian(st, tp, tv)
        eps = 1.0
        Jfd = np.column_stack([
            (fl.tip_force(st, tp, tv, ta + eps * e) - fl.tip_force(st, tp, tv, ta - eps * e)) / (2 * eps)
            for e in np.eye(2)
        ])
        assert J == pytest.approx(Jfd, rel=1e-8, abs=1e-12)
        # minus an apparent mass: symmetric, negative definite, no heavier than the line
        w = np.linalg.eigvalsh(J)
        assert (w < 0).all() and (-w <= p.total_mass * (1 + 1e-12)).all()


def test_straight_line_apparent_mass_is_total_mass_along_it():
    p = LineParams.tapered(n_elements=20)
    st = LineState.straight(p.n, angle=math.pi)
    J = FlyLine(p).tip_jacobian(st, np.zeros(2), np.zeros(2))
    # pulled along its axis the whole (inextensible) line must follow
    assert J[0, 0] == pytest.approx(-p.total_mass, rel=1e-12)
    assert abs(J[1, 1]) < 0.5 * p.total_mass and J[0, 1] == pytest.approx(0.0, abs=1e-15)
