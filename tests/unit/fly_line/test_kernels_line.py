"""The compiled line kernels (_chain_c) against the numpy reference (chain.py): the
right-hand side, tip force, powers and interface Jacobian on random states, and whole
window sequences, agree within the roundoff bounds their conditioning sets (see "roundoff
bounds" below); the selection (CASTSIM_KERNELS) and the fallback."""
import dataclasses
import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from line_roundoff import (EPS, Drift, assert_within, energy_bound, eval_bound, jacobian_bound, states_agree,
                           velocity_bound)
from castsim.services.fly_line.solver import (FlyLine, LineParams, LineState, NonFiniteState, TipTrajectory,
                                              bending_line)

if os.environ.get("CASTSIM_KERNELS", "").strip().lower() == "numpy":
    pytest.skip("CASTSIM_KERNELS=numpy: the compiled kernels are not under test", allow_module_level=True)
# otherwise a missing extension (not built at install) fails these tests: CI builds it


def pair(monkeypatch, params, **kw):
    """(numpy, compiled) FlyLine on the same parameters."""
    monkeypatch.setenv("CASTSIM_KERNELS", "numpy")
    ref = FlyLine(params, **kw)
    monkeypatch.setenv("CASTSIM_KERNELS", "compiled")
    fast = FlyLine(params, **kw)
    assert (ref.kernels, fast.kernels) == ("numpy", "compiled")
    return ref, fast


MESHES = {
    "bending-30": lambda: bending_line(30),
    "bending-120": lambda: bending_line(120),
    "robson-30": lambda: LineParams.tapered(n_elements=30),
    "no-fly": lambda: bending_line(20, fly=False),
    "no-leader": lambda: bending_line(20, leader=False),
    "fly-without-drag": lambda: bending_line(12, fly_drag_area=0.0),
    "EI-no-eta": lambda: bending_line(16, eta=0.0),
    "leader-eta": lambda: bending_line(20, eta=5e-3, leader_eta=1e-3),  # the dampers per hinge
    "air-off-clamped": lambda: LineParams.tapered(n_elements=10, air=False, EI=1e-3, eta=5e-3, root_clamp=0.3),
    "still-air": lambda: bending_line(15, rho_air=0.0),
    "one-element": lambda: LineParams.uniform(1.0, 1, 0.5e-3, fly_mass=1e-4, fly_drag_area=1e-5),
}


def _outputs_agree(probe, ref, fast, st, pos, vt, at):
    """Everything the adapter takes from the line at one state, by both kernels, within
    the roundoff bounds above."""
    b = eval_bound(probe, st.phi, st.dphi, complex(*vt), complex(*at))
    x, y = ref._eval(st, vt, at), fast._eval(st, vt, at)
    assert_within(x[0], y[0], b["acc"], "φ̈")
    assert_within([x[1].real, x[1].imag], [y[1].real, y[1].imag], b["f0"], "f_0")
    assert_within(x[2], y[2], b["p_air"], "air power (fly included)")
    assert_within(x[3], y[3], b["p_bend"], "dampers' power")
    assert_within(ref.tip_force(st, pos, vt, at), fast.tip_force(st, pos, vt, at), b["f0"], "tip force")
    assert_within(ref.tip_jacobian(st, pos, vt), fast.tip_jacobian(st, pos, vt), jacobian_bound(probe, st.phi),
                   "tip Jacobian")
    assert_within(ref.energies(st, pos, vt), fast.energies(st, pos, vt), energy_bound(probe, st, pos, vt), "energies")
    dv, dvf = velocity_bound(probe, st.dphi, vt)
    assert_within(ref.element_velocities(st, vt), fast.element_velocities(st, vt), dv[:, None], "centre velocities")
    assert_within(ref.fly_velocity(st, vt), fast.fly_velocity(st, vt), dvf, "fly velocity")
    return x


def _probe(monkeypatch, p):
    monkeypatch.setenv("CASTSIM_KERNELS", "numpy")
    probe = FlyLine(p, method="banded")
    monkeypatch.setenv("CASTSIM_KERNELS", "compiled")
    return probe


@pytest.mark.parametrize("name", sorted(MESHES))
def test_rhs_tip_force_powers_and_jacobian_agree_on_random_states(monkeypatch, name):
    """Within the roundoff bounds each evaluation's conditioning sets (`eval_bound`,
    `jacobian_bound`, `velocity_bound`, `energy_bound`)."""
    p = MESHES[name]()
    ref, fast = pair(monkeypatch, p)
    probe = _probe(monkeypatch, p)
    rng = np.random.default_rng(len(name))
    for _ in range(4):
        st = LineState(0.0, rng.uniform(-4, 4, p.n), rng.normal(0, 30, p.n))
        at, vt = rng.normal(0, 80, 2), rng.normal(0, 15, 2)
        a = _outputs_agree(probe, ref, fast, st, rng.normal(0, 2, 2), vt, at)
    if p.air and p.rho_air > 0:
        assert a[2] < 0.0  # the air does take power: the comparison is not of zeros
    assert ref.n_rhs == fast.n_rhs == 8  # _eval and tip_force, 4 states


def tip_motion(t0, t1, m=6):
    """A rod tip's window: a fast arc, its acceleration samples ringing by ±30 m/s²
    (as a rod's sub-steps do: the quintic pieces then carry content RK4 misses)."""
    t = np.linspace(t0, t1, m)
    w = 12.0
    pos = np.c_[1.5 * np.cos(w * t), 1.5 * np.sin(w * t) + 2.0 * t**2]
    vel = np.c_[-1.5 * w * np.sin(w * t), 1.5 * w * np.cos(w * t) + 4.0 * t]
    acc = np.c_[-1.5 * w * w * np.cos(w * t), -1.5 * w * w * np.sin(w * t) + 4.0 + 30.0 * (-1.0) ** np.arange(m)]
    return TipTrajectory.from_samples(t, pos, vel, acc), pos[-1], vel[-1], acc[-1]


@pytest.mark.parametrize("params, dt, tip_tol", [
    (lambda: bending_line(60), 3e-5, 1e-7),  # steps straddle knots: split
    (lambda: LineParams.tapered(n_elements=30), 1e-4, None),
])
def test_a_sequence_of_windows_agrees_with_the_numpy_reference(monkeypatch, params, dt, tip_tol):
    """What the line adapter computes per window (state, works, tip force, Jacobian,
    energies) over 4 windows of 1 ms: the states within the drift `Drift` allows,
    the outputs at a state within the bounds of one evaluation."""
    p = params()
    ref, fast = pair(monkeypatch, p, dt=dt, tip_tol=tip_tol)
    drift = Drift(_probe(monkeypatch, p))
    sa = sb = LineState.straight(p.n, angle=2.5)
    for k in range(4):
        traj, pos, vel, acc = tip_motion(1e-3 * k, 1e-3 * (k + 1))
        s0, rhs0 = sa, ref.n_rhs
        sa, sb = ref.advance(sa, traj.t_end, traj), fast.advance(sb, traj.t_end, traj)
        states_agree(sa, sb, drift.window(s0, sa, traj, (ref.n_rhs - rhs0) // 4))
        _outputs_agree(drift.probe, ref, fast, sa, pos, vel, acc)
    assert abs(sa.work_tip) > 0 and sa.t == sb.t == pytest.approx(4e-3)
    assert ref.n_rhs == fast.n_rhs and ref.n_split == fast.n_split
    if tip_tol is not None:
        assert fast.n_split > 0  # the knot-splitting path ran too


def test_a_window_over_the_rigid_rod_s_stop_agrees(monkeypatch):
    """A plain callable tip (no ``rates``, no knots) with a breakpoint (the drive's stop
    t2, where the tip acceleration jumps) inside the window: steps land on it. Within
    the drift `Drift` allows."""
    from castsim.services.rigid_rod.kinematics import RigidRod

    rod = RigidRod()
    (t2,) = rod.breakpoints
    p = bending_line(40)
    ref, fast = pair(monkeypatch, p, dt=3e-5)
    drift = Drift(_probe(monkeypatch, p))
    s0 = LineState.straight(p.n, angle=2.5, t=t2 - 1.01e-3)
    sa, sb = ref.advance(s0, t2 + 1e-3, rod), fast.advance(s0, t2 + 1e-3, rod)
    states_agree(sa, sb, drift.window(s0, sa, rod, ref.n_rhs // 4))
    assert ref.n_steps == fast.n_steps and ref.n_rhs == fast.n_rhs
    assert abs(sa.work_tip) > 0


def test_a_tip_asked_beyond_its_window_raises_alike(monkeypatch):
    from castsim.services.fly_line.solver import TipRangeError

    p = bending_line(10)
    traj, *_ = tip_motion(0.0, 1e-3)
    for line in pair(monkeypatch, p, dt=1e-4):
        with pytest.raises(TipRangeError, match="outside its window"):
            line.advance(LineState.straight(p.n), 1.5e-3, traj)


def test_a_blow_up_is_reported_alike(monkeypatch):
    """RK4 far beyond its stability limit: both raise NonFiniteState at the same step."""
    p = bending_line(120)
    ref, fast = pair(monkeypatch, p, dt=2e-3)
    traj, *_ = tip_motion(0.0, 0.1, 11)
    errs = []
    for line in (ref, fast):
        with pytest.raises(NonFiniteState) as e:
            line.advance(LineState.straight(p.n, angle=2.5), 0.1, traj)
        errs.append(e.value)
    assert errs[0].t == errs[1].t  # the same step; the element named (the fastest of a
    assert all(0 <= e.element < p.n for e in errs)  # blown-up state) may differ by roundoff


def test_implicit_and_adaptive_integrators_use_the_compiled_rhs(monkeypatch):
    """sdirk2: within the drift `Drift` allows for the same Newton iterations. adaptive:
    roundoff may flip a step's acceptance, so the two may take other steps; each accepted
    step's local error is held to rtol |y| + atol (the works ride along in y), a
    stable run adds these at most linearly, so either run is within n (rtol |y| + atol)
    of the exact one, n its steps (≤ its right-hand sides), and the two within twice."""
    from castsim.services.fly_line.solver.steppers import dirk

    p = bending_line(20)
    traj, *_ = tip_motion(0.0, 2e-3)
    s0 = LineState.straight(p.n, angle=2.5)
    kw = dict(dt=2e-4, newton_tol=1e-13, newton_max_iter=30)
    ref, fast = pair(monkeypatch, p, integrator="sdirk2", **kw)
    drift = Drift(_probe(monkeypatch, p), kw["newton_tol"], dirk.TABLEAUX["sdirk2"])
    sa, sb = ref.advance(s0, 2e-3, traj), fast.advance(s0, 2e-3, traj)
    assert ref.n_halved == fast.n_halved == 0 and ref.n_newton == fast.n_newton
    states_agree(sa, sb, drift.window(s0, sa, traj, 10, iterations=ref.n_newton, dt=kw["dt"]))
    rtol, atol = 1e-8, 1e-10
    ref, fast = pair(monkeypatch, p, integrator="adaptive", rtol=rtol, atol=atol)
    sa, sb = ref.advance(s0, 2e-3, traj), fast.advance(s0, 2e-3, traj)
    n = max(ref.n_rhs, fast.n_rhs)
    for k in ("dphi", "work_tip"):
        x = getattr(sa, k)
        assert float(np.max(np.abs(x - getattr(sb, k)))) <= 2 * n * (rtol * float(np.abs(x).max()) + atol), k


@pytest.mark.parametrize("fly, clamp, leader_eta", [(True, False, None), (False, False, None), (True, True, None),
                                                     (True, False, 1e-3), (True, True, 2e-3)])
def test_the_banded_newton_solve_equals_the_dense_newton_matrix(monkeypatch, fly, clamp, leader_eta):
    """_chain_c.newton_solve (the Newton matrix M + hγ C + (hγ)² K as a band of the hinge
    forces, O(n)) against numpy's dense (M + `newton_bending`)⁻¹ (M r2 − g K r1) on random
    bent states, with and without the fly's mass and a clamped root, one η for line and
    leader (C = η K) or the leader's own (C per hinge).

    The bound is the system's conditioning, not a machine's roundoff: both solves are
    backward stable (Gaussian elimination / Cholesky, |δA| ≤ γ_n |L||U|: a normwise
    backward error η = ‖A x̂ − b‖ / (‖A‖‖x̂‖ + ‖b‖) of at most n ε), so each solution is
    within κ∞(A) η of the exact one (Higham, Accuracy and Stability, Thm 7.2) and the two
    within 2 n ε κ∞(A) of each other. A wrong band or right-hand side gives an η of order 1."""
    from castsim.services.fly_line.solver import _chain_c

    p = bending_line(30, eta=0.05, fly=fly, leader_eta=leader_eta)
    if clamp:
        p = dataclasses.replace(p, root_clamp=2.0)
    _, fast = pair(monkeypatch, p)
    assert (p.uniform_eta is None) == (leader_eta is not None)
    n = p.n
    rng = np.random.default_rng(7)
    for g in (1.7e-4, 2e-3, 3e-2):
        phi = 2.5 + np.cumsum(rng.normal(0.0, 0.4, n))
        r1, r2 = rng.normal(size=n), rng.normal(size=n)
        z = np.exp(1j * phi)
        M = fast.mass_matrix(z.real, z.imag)
        K = fast._Kb
        A, b = M + fast.newton_bending(g), M @ r2 - g * (K @ r1)
        want = np.linalg.solve(A, b)
        got = np.empty(n)
        assert _chain_c.newton_solve(fast._kc, phi, g, r1, r2, got) == 0
        norm_A = float(np.abs(A).sum(axis=1).max())
        kappa = norm_A * float(np.abs(np.linalg.inv(A)).sum(axis=1).max())
        eta = float(np.abs(A @ got - b).max()) / (norm_A * float(np.abs(got).max()) + float(np.abs(b).max()))
        assert eta <= n * EPS, eta / EPS  # the band solve is backward stable for M + G
        err = float(np.abs(got - want).max())
        assert err <= 2 * n * EPS * kappa * float(np.abs(want).max()), (err, kappa)


@pytest.mark.parametrize("integ", ["sdirk2", "sdirk3", "midpoint"])
def test_implicit_steps_in_c_agree_over_windows(monkeypatch, integ):
    """FlyLine.advance compiled (the window in C, `_chain_c.dirk_window`: Newton matrix
    "bending", the mass matrix with the springs and dampers as a band of the hinge
    forces) against numpy's dense Cholesky, over 3 windows of the shipped kind of line
    (η = 50 ms): within the drift `Drift` allows (Newton to newton_tol)."""
    from castsim.services.fly_line.solver.steppers import dirk

    p = bending_line(40, eta=0.05)
    kw = dict(dt=1e-3 / 3, newton_tol=1e-13, newton_max_iter=30)
    ref, fast = pair(monkeypatch, p, integrator=integ, **kw)
    drift = Drift(_probe(monkeypatch, p), kw["newton_tol"], dirk.TABLEAUX[integ])
    sa = sb = LineState.straight(p.n, angle=2.5)
    for k in range(3):
        traj, pos, vel, acc = tip_motion(1e-3 * k, 1e-3 * (k + 1))
        s0, it0 = sa, ref.n_newton
        sa, sb = ref.advance(sa, traj.t_end, traj), fast.advance(sb, traj.t_end, traj)
        assert ref.n_newton == fast.n_newton
        states_agree(sa, sb, drift.window(s0, sa, traj, 3, iterations=ref.n_newton - it0, dt=kw["dt"]))
    assert ref.n_newton == fast.n_newton > 0 and ref.n_halved == fast.n_halved == 0


def test_implicit_steps_one_c_call_each_carry_the_window_as_numpy(monkeypatch):
    """A tip that is no `TipTrajectory` (the rigid rod): the window's steps are one
    `_chain_c.dirk_step` each, every one after the first told to go on from the last
    (its Newton matrix kept while h is, its stages predicting the next's), as the numpy
    reference's `_dirk_try` carry does; over windows through the rod's stop t2 (a shorter
    step there: refactored). The same Newton iterations in both, the states within the
    drift `Drift` allows for them."""
    from castsim.services.fly_line.solver.steppers import dirk, grid
    from castsim.services.rigid_rod.kinematics import RigidRod

    p = bending_line(40, eta=0.05)
    rod = RigidRod()
    kw = dict(dt=1e-3 / 3, newton_tol=1e-13, newton_max_iter=30)
    ref, fast = pair(monkeypatch, p, integrator="sdirk2", **kw)
    assert not fast._stepper.window_in_c(fast, rod)
    drift = Drift(_probe(monkeypatch, p), kw["newton_tol"], dirk.TABLEAUX["sdirk2"])
    t0 = 0.147
    sa = sb = LineState.straight(p.n, angle=2.5, t=t0)
    for k in range(3):
        t1 = t0 + 1e-3 * (k + 1)
        s0, it0, st0 = sa, ref.n_newton, ref.n_steps
        sa, sb = ref.advance(sa, t1, rod), fast.advance(sb, t1, rod)
        assert ref.n_newton == fast.n_newton and ref.n_steps == fast.n_steps
        ends, _ = grid.step_ends(s0.t, t1, kw["dt"], grid.breakpoints(rod, s0.t, t1))
        assert ref.n_steps - st0 == len(ends)
        h_min = float(np.diff([s0.t] + ends).min())
        states_agree(sa, sb, drift.window(s0, sa, rod, len(ends), h_min, iterations=ref.n_newton - it0,
                                          dt=kw["dt"]))
    assert ref.n_steps == 10  # the stop's window has four steps
    assert ref.n_halved == fast.n_halved == 0


@pytest.mark.parametrize("integ, leader_eta", [("sdirk2", None), ("sdirk3", None), ("midpoint", None),
                                               ("sdirk2", 5e-3)])
def test_a_whole_implicit_window_in_c_agrees_with_its_steps_in_numpy(monkeypatch, integ, leader_eta):
    """FlyLine.advance_peak: compiled, the window's steps and the fly-speed peak run in C
    (`_chain_c.dirk_window`, the tip's quintic evaluated there); numpy, `advance` with an
    ``on_step`` peak tracker. Over 3 windows of the shipped kind of line (one η, or the
    leader's own: the Newton matrix's dampers per hinge): the states within the drift
    `Drift` allows, the peaks within what that drift moves the fly's speed by."""
    from castsim.services.fly_line.solver.steppers import dirk

    p = bending_line(40, eta=0.05, leader_eta=leader_eta)
    kw = dict(dt=1e-3 / 3, newton_tol=1e-13, newton_max_iter=30)
    ref, fast = pair(monkeypatch, p, integrator=integ, **kw)
    drift = Drift(_probe(monkeypatch, p), kw["newton_tol"], dirk.TABLEAUX[integ])
    sa = sb = LineState.straight(p.n, angle=2.5)
    peaks = []
    for k in range(3):
        traj, *_ = tip_motion(1e-3 * k, 1e-3 * (k + 1))
        s0, it0 = sa, ref.n_newton
        (sa, pa), (sb, pb) = ref.advance_peak(sa, traj.t_end, traj), fast.advance_peak(sb, traj.t_end, traj)
        assert ref.n_newton == fast.n_newton
        states_agree(sa, sb, drift.window(s0, sa, traj, 3, iterations=ref.n_newton - it0, dt=kw["dt"]))
        assert_within(pa, pb, drift.fly_speed(sa, traj(traj.t_end)[1]), "peak")
        peaks.append(pa)
        # the peak is over the step ends: at least the window end's fly speed (the same
        # state and velocity; np.hypot there, np.linalg.norm here: ≤ 2 γ_3 of |v| apart)
        end = float(np.linalg.norm(ref.fly_velocity(sa, traj(traj.t_end)[1])))
        assert pa >= end * (1 - 6 * EPS / (1 - 3 * EPS))
    assert ref.n_newton == fast.n_newton > 0 and ref.n_steps == fast.n_steps == 9
    assert min(peaks) > 0.0


def test_a_failed_step_of_a_window_in_c_is_halved_and_the_window_finished(monkeypatch):
    """Newton allowed 2 iterations at a long step: dirk_window stops at the failing step;
    it and the rest of the window are halved as the numpy reference does. Within the
    drift `Drift` allows for the same Newton iterations in both (every iteration
    counted, the failed attempts' too)."""
    from castsim.services.fly_line.solver.steppers import dirk

    p = bending_line(20)
    ref, fast = pair(monkeypatch, p, integrator="sdirk2", dt=1e-3, newton_max_iter=2)
    traj, *_ = tip_motion(0.0, 2e-3)
    s0 = LineState.straight(p.n, angle=2.5)
    (sa, pa), (sb, pb) = ref.advance_peak(s0, 2e-3, traj), fast.advance_peak(s0, 2e-3, traj)
    assert ref.n_halved == fast.n_halved > 0
    assert ref.n_newton == fast.n_newton  # the failed step's iterations counted once
    drift = Drift(_probe(monkeypatch, p), ref.newton_tol, dirk.TABLEAUX["sdirk2"])
    drift.window(s0, sa, traj, ref.n_steps + ref.n_halved, 1e-3 / 2 ** min(ref.n_halved, 6),
                 iterations=ref.n_newton, dt=1e-3)
    assert_within(sa.dphi, sb.dphi, drift.E["dphi"], "dphi")
    assert_within(pa, pb, drift.fly_speed(sa, traj(2e-3)[1]), "peak")


@pytest.mark.parametrize("kernels", ["numpy", "compiled"])
def test_a_window_advanced_again_keeps_the_halvings_of_an_earlier_pass(monkeypatch, kernels):
    """A coupling iteration restores the line and advances the same window again: a step
    halved in an earlier pass is halved again even where its Newton would now converge
    at the full step (here: 30 iterations allowed instead of 2), so the passes take the
    same steps and the line's force has no jump between nearly equal tip inputs. A new
    window forgets them: it takes the full steps."""
    p = bending_line(20)
    ref, fast = pair(monkeypatch, p, integrator="sdirk2", dt=1e-3, newton_max_iter=2)
    fl = fast if kernels == "compiled" else ref
    full = pair(monkeypatch, p, integrator="sdirk2", dt=1e-3, newton_max_iter=30)[kernels == "compiled"]
    traj, *_ = tip_motion(0.0, 2e-3)
    s0 = LineState.straight(p.n, angle=2.5)
    first, _ = fl.advance_peak(s0, 2e-3, traj)
    halved = fl.n_halved
    assert halved > 0
    fl._stepper.newton_max_iter = 30
    again, _ = fl.advance_peak(s0, 2e-3, traj)
    plain, _ = full.advance_peak(s0, 2e-3, traj)
    assert full.n_halved == 0 and fl.n_halved == halved  # no Newton failed in either
    # the first pass's steps (each converged within 2 iterations: the same iterates), not
    # the full steps', which differ by their truncation error
    np.testing.assert_array_equal(again.dphi, first.dphi)
    assert not np.allclose(again.dphi, plain.dphi, rtol=1e-6, atol=0.0)
    # another window (another end) from the same start: the full steps, as a fresh line's
    traj1, *_ = tip_motion(0.0, 1e-3)
    a, _ = fl.advance_peak(s0, 1e-3, traj1)
    b, _ = full.advance_peak(s0, 1e-3, traj1)
    np.testing.assert_array_equal(a.dphi, b.dphi)


def test_a_window_in_c_that_blows_up_names_the_element_and_time_as_numpy(monkeypatch):
    """A step whose update goes non-finite (an infinite weight in the tableau): the C
    window hands the step back and the error names what the numpy reference names."""
    from castsim.services.fly_line.solver.steppers import dirk

    A, b, c = dirk.TABLEAUX["sdirk2"]
    monkeypatch.setitem(dirk.TABLEAUX, "sdirk2", (A, (b[0], math.inf), c))
    p = bending_line(12)
    ref, fast = pair(monkeypatch, p, integrator="sdirk2", dt=1e-3 / 3)
    traj, *_ = tip_motion(0.0, 1e-3)
    s0 = LineState.straight(p.n, angle=2.5)
    with pytest.raises(NonFiniteState) as ea:
        ref.advance_peak(s0, 1e-3, traj)
    with pytest.raises(NonFiniteState) as eb:
        fast.advance_peak(s0, 1e-3, traj)
    assert (eb.value.t, eb.value.element) == (ea.value.t, ea.value.element)
    assert eb.value.element >= 0


def test_a_tip_asked_outside_its_window_in_c_names_the_time(monkeypatch):
    from castsim.services.fly_line.solver import TipRangeError

    _, fast = pair(monkeypatch, bending_line(10), integrator="sdirk2", dt=1e-3 / 3)
    traj, *_ = tip_motion(0.0, 1e-3)
    with pytest.raises(TipRangeError, match="outside its window"):
        fast.advance_peak(LineState.straight(10 + fast.params.n - 10, angle=2.5), 2e-3, traj)


def test_a_failed_implicit_step_in_c_is_halved_as_in_numpy(monkeypatch):
    """Newton allowed 2 iterations at a long step: stages fail, the step is halved (by
    the numpy step the compiled one hands it to) alike; within the drift `Drift`
    allows for the same Newton iterations in both, as above."""
    from castsim.services.fly_line.solver.steppers import dirk

    p = bending_line(20)
    ref, fast = pair(monkeypatch, p, integrator="sdirk2", dt=1e-3, newton_max_iter=2)
    traj, *_ = tip_motion(0.0, 2e-3)
    s0 = LineState.straight(p.n, angle=2.5)
    sa, sb = ref.advance(s0, 2e-3, traj), fast.advance(s0, 2e-3, traj)
    assert ref.n_halved == fast.n_halved > 0
    drift = Drift(_probe(monkeypatch, p), ref.newton_tol, dirk.TABLEAUX["sdirk2"])
    assert ref.n_newton == fast.n_newton
    E = drift.window(s0, sa, traj, ref.n_steps + ref.n_halved, 1e-3 / 2 ** min(ref.n_halved, 6),
                     iterations=ref.n_newton, dt=1e-3)
    assert_within(sa.dphi, sb.dphi, E["dphi"], "dphi")
    assert_within(sa.work_tip, sb.work_tip, E["work_tip"], "work_tip")


def test_dense_method_stays_on_numpy(monkeypatch):
    monkeypatch.setenv("CASTSIM_KERNELS", "compiled")
    line = FlyLine(LineParams.tapered(n_elements=8, rotational_inertia=False))
    assert line.method == "dense" and line.kernels == "numpy"


def test_the_kernel_checks_its_arrays(monkeypatch):
    from castsim.services.fly_line.solver import _chain_c

    _, fast = pair(monkeypatch, bending_line(5))
    n = fast.params.n
    out = np.empty(n)
    with pytest.raises(ValueError, match="phi must hold"):
        _chain_c.core(fast._kc, np.zeros(n + 1), np.zeros(n), 0.0, 0.0, 0.0, 0.0, out)
    with pytest.raises(TypeError, match="float64"):
        _chain_c.core(fast._kc, np.zeros(n, np.float32), np.zeros(n), 0.0, 0.0, 0.0, 0.0, out)
    with pytest.raises(ValueError, match="contiguous"):  # a view: the solver never passes one
        _chain_c.core(fast._kc, np.zeros(n), np.zeros(n), 0.0, 0.0, 0.0, 0.0, np.zeros(n)[::-1])


def test_the_kernel_checks_its_sizes():
    """Sizes the line's C kernel keeps as ints are bounded: a huge element count raises."""
    from castsim.services.fly_line.solver import _chain_c

    with pytest.raises(ValueError, match="n must be in"):
        _chain_c.new_chain(2 ** 30, 0, 0, 0, 0, 0.0, 9.81, 0.0, 0.0, 0.0, *(np.zeros(6) for _ in range(9)))


FALLBACK = textwrap.dedent("""
    import importlib.abc, sys, warnings
    class Block(importlib.abc.MetaPathFinder):  # the extensions are "not built"
        def find_spec(self, name, path=None, target=None):
            if name.endswith(("._chain_c", "._beam_c")):
                raise ImportError(f"no module named {name!r} (blocked by the test)")
    sys.meta_path.insert(0, Block())
    warnings.simplefilter("always")
    with warnings.catch_warnings(record=True) as got:
        from castsim.services.fly_line.solver import FlyLine, bending_line
        from castsim.services.rod_fe.solver import Beam, BeamModel
        lines = [FlyLine(bending_line(5)) for _ in range(3)]
        rod = BeamModel(Beam.from_stiffness(1.0, 4, EI=1.0))
    print([l.kernels for l in lines], rod.kernels, len(got), str(got[0].message) if got else "")
""")


def run_py(code, **env):
    e = dict(os.environ, **env)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=e, timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip()


def test_a_missing_extension_falls_back_to_numpy_with_one_warning():
    out = run_py(FALLBACK, CASTSIM_KERNELS="")
    assert out.startswith("['numpy', 'numpy', 'numpy'] numpy 1 "), out
    assert "not built" in out and "CASTSIM_KERNELS=numpy" in out


@pytest.mark.parametrize("value, expect", [("numpy", "numpy 0"), ("compiled", "compiled 0"),
                                           ("", "compiled 0"), ("fortran", "numpy 1")])
def test_castsim_kernels_selects_the_implementation(value, expect):
    code = textwrap.dedent("""
        import warnings
        warnings.simplefilter("always")
        with warnings.catch_warnings(record=True) as got:
            from castsim.services.fly_line.solver import FlyLine, bending_line
            a, b = FlyLine(bending_line(5)), FlyLine(bending_line(6))
        assert a.kernels == b.kernels
        print(a.kernels, len(got))
    """)
    assert run_py(code, CASTSIM_KERNELS=value) == expect
