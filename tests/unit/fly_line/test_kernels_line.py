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


# ------------------------------------------------------------------ roundoff bounds
# The two kernels evaluate the same formulas in another order (and C's libm for numpy's
# exp/log), so they differ by roundoff; how far that moves a result is the problem's
# conditioning, bounded here from the documented error of each operation (Higham,
# Accuracy and Stability of Numerical Algorithms, 2nd ed.) -- not from what one machine
# printed. Each bound is twice one kernel's: either may err. Every term of a formula
# (a few flops, an exp or log of a few ulp) is taken to ≤ TERM relative error.
EPS = float(np.finfo(float).eps)
TERM = 32 * EPS
GAMMA4 = 4 * EPS / (1 - 4 * EPS)


class _Hinges:
    """The hinge-force system B f = r at angles φ (B SPD, 3 bands: `_setup_band`), for
    componentwise bounds of its band-Cholesky solve: the computed f solves
    (B + δB) f = r + δr with |δB| ≤ γ_4 |Rᵀ||R| (Thm 10.3), so
    |δf| ≤ |B⁻¹| (γ_4 |Rᵀ||R| |f| + |δr|)."""

    def __init__(self, line, phi):
        ab = line._band(np.exp(1j * phi))
        N = ab.shape[1]
        B = np.zeros((N, N))
        for j in range(N):
            for i in range(max(0, j - 3), j + 1):
                B[i, j] = B[j, i] = ab[3 + i - j, j]
        self.B = B
        self.inv = np.abs(np.linalg.inv(B))
        self.Rt = np.abs(np.linalg.cholesky(B))

    def solve_bound(self, f, r_abs):
        """|δf| (real components) for the solution f and the right-hand side's |δr|."""
        fa = np.abs(np.asarray(f, float))
        return self.inv @ (GAMMA4 * (self.Rt @ (self.Rt.T @ fa)) + r_abs)


def _eval_bound(line, phi, dphi, vt: complex, at: complex) -> dict:
    """Bounds on how far the kernels' right-hand side at one state differs by roundoff:
    φ̈ (per element), f_0 (N), the air power and the dampers' power (W). ``line`` is a
    numpy, banded FlyLine used only as a probe. f comes from the hinge solve (`_Hinges`)
    with each term of r to TERM; φ̈_i = −kφ_i Im(ē_i (f_i + f_i+1)) + τ_i/J_i; the powers
    are sums of terms of one sign (≤ 0), so to (TERM + n ε) of themselves."""
    n = line._n
    z, hd, vc = line._kin(phi, dphi, vt)
    with np.errstate(divide="ignore"):
        G, p_air = line._neg_air_forces(z, vc) if line._air else (np.zeros(n, complex), 0.0)
    tau, p_bend = line._bending(phi, dphi) if line._bend else (None, 0.0)
    ffly = 0j
    if line._kfly > 0.0:
        vf = complex(vc[-1] + hd[-1])
        ffly = -line._kfly * abs(vf) * vf
    ddphi, f0 = line._solve_banded(z, hd, dphi, G, at, tau, ffly)
    f = line._f_last
    # |r| term by term, as `_solve_banded` forms it
    a = np.abs(G * line._ninvm) + np.abs(hd * dphi) + (0.0 if tau is None else np.abs(line._kphi * tau))
    r = np.zeros(line._nh)
    r[0] = abs(at) + abs(line._g)
    if line._fly:
        r[1:] += a
        r[:n] += a
        r[n] += abs(ffly) / line._mf
    else:
        r[1:] += a[:-1]
        r += a
    df = _Hinges(line, phi).solve_bound(f.view(np.float64), TERM * np.repeat(r, 2))
    dfc = np.hypot(df[0::2], df[1::2])  # per hinge, complex
    pair = dfc[:n] + (dfc[1:] if line._fly else np.r_[dfc[1:], 0.0])
    d_acc = line._kphi * pair + TERM * np.abs(ddphi)
    return {"acc": 2 * d_acc, "f0": 2 * float(dfc[0]), "ddphi": float(np.abs(ddphi).max()),
            "p_air": 2 * (TERM + n * EPS) * abs(p_air), "p_bend": 2 * (TERM + n * EPS) * abs(p_bend)}


def _jacobian_bound(line, phi) -> float:
    """The interface Jacobian is −(the first 2×2 block of B⁻¹) (`tip_jacobian`): the
    solve's componentwise bound on its columns, symmetrized, plus its own rounding."""
    h = _Hinges(line, phi)
    E = np.zeros((h.B.shape[0], 2))
    E[0, 0] = E[1, 1] = 1.0
    X = np.linalg.solve(h.B, E)
    d = max(float(h.solve_bound(X[:, k], np.zeros(len(E)))[:2].max()) for k in range(2))
    return 2 * (d + EPS * float(np.abs(X[:2]).max()))


def _velocity_bound(line, dphi, vt) -> tuple:
    """Centre velocities v_i = v_t + Σ_{k<i} L_k φ̇_k e⊥_k + ½ L_i φ̇_i e⊥_i and the fly's:
    sums of up to n + 1 terms of TERM each, so (TERM + (n + 1) ε) Σ |terms|."""
    terms = np.r_[abs(complex(*vt)), np.cumsum(line._L * np.abs(dphi))]
    c = 2 * (TERM + (line._n + 1) * EPS)
    return c * terms[1:] + c * terms[0], c * float(terms[-1] + terms[0])


def _energy_bound(line, st, pos, vt) -> np.ndarray:
    """Kinetic Σ ½ m |v|² + ½ J φ̇² (terms ≥ 0): δT ≤ Σ m |v| δv + (TERM + n ε) T; potential
    g Σ m y: δV ≤ g Σ m δy + (TERM + n ε) g Σ m |y|, δy as δv with L for L φ̇."""
    dv, dvf = _velocity_bound(line, st.dphi, vt)
    vc = np.abs(line._kin(st.phi, st.dphi, complex(*vt))[2])
    T, V = line.energies(st, pos, vt)
    dy, dyf = _velocity_bound(line, np.ones(line._n), pos)
    y = np.abs(line.element_centres(st, pos)[:, 1])
    c = 2 * (TERM + (line._n + 2) * EPS)
    g = line.params.g
    mf = line._mf if line._fly else 0.0
    vf = float(np.linalg.norm(line.fly_velocity(st, vt)))
    dT = float(line._m @ (vc * dv)) + mf * vf * dvf + c * T
    y_fly = abs(pos[1]) + float(line._L.sum())  # |y| of the fly at most
    dV = g * float(line._m @ dy) + g * mf * dyf + c * g * (float(line._m @ y) + mf * y_fly)
    return np.array([dT, dV])


def _assert_within(a, b, bound, what=""):
    """|a − b| ≤ bound (elementwise, broadcast), and the bound below 1e-6 of a's scale: a
    bound that still tests something."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    err = np.abs(a - b)
    assert np.all(err <= bound), (what, float(np.max(err - bound)), float(np.max(err)), float(np.max(bound)))
    assert float(np.max(bound)) <= 1e-6 * max(float(np.abs(a).max()), 1e-300), (what, float(np.max(bound)))


MESHES = {
    "bending-30": lambda: bending_line(30),
    "bending-120": lambda: bending_line(120),
    "robson-30": lambda: LineParams.tapered(n_elements=30),
    "no-fly": lambda: bending_line(20, fly=False),
    "no-leader": lambda: bending_line(20, leader=False),
    "fly-without-drag": lambda: bending_line(12, fly_drag_area=0.0),
    "EI-no-eta": lambda: bending_line(16, eta=0.0),
    "air-off-clamped": lambda: LineParams.tapered(n_elements=10, air=False, EI=1e-3, eta=5e-3, root_clamp=0.3),
    "still-air": lambda: bending_line(15, rho_air=0.0),
    "one-element": lambda: LineParams.uniform(1.0, 1, 0.5e-3, fly_mass=1e-4, fly_drag_area=1e-5),
}


def _power_gradients(line, phi, dphi, vt: complex, at: complex) -> np.ndarray:
    """(2, 3): ‖∂/∂φ‖₁ and ‖∂/∂φ̇‖₁ of (f_0, P_air, P_bend) at a state, by central
    differences of the probe's right-hand side (a derivative of the problem, the step
    1e-7 far above roundoff): how a state's difference moves the powers, to first order."""
    out = np.zeros((2, 3))
    for row, x in enumerate((phi, dphi)):
        for i in range(len(x)):
            vals = []
            for s in (1.0, -1.0):
                y = np.array(x, float)
                y[i] += s * 1e-7
                _, f0, pa, pb = line._core(y, dphi, at, vt) if row == 0 else line._core(phi, y, at, vt)
                vals.append(np.array([f0.real, f0.imag, pa, pb]))
            d = np.abs(vals[0] - vals[1]) / 2e-7
            out[row] += [math.hypot(d[0], d[1]), d[2], d[3]]
    return out


class _Drift:
    """How far two runs whose right-hand sides differ by roundoff can drift apart.

    RK4: per step φ̇ moves by h δφ̈ and φ by h²/2 δφ̈ + h (φ̇'s drift so far), each also by
    the update's rounding (2 ε |y|); the works by h (δP at the state + ∇P · the state's
    drift). An implicit step (``tol``: newton_tol; A, b its tableau) also stops each
    stage at a residual r with |r_φ| ≤ tol, |r_φ̇| ≤ tol/h: the step's hF = A⁻¹(Y − y − r)
    makes y_new = y + bᵀA⁻¹(δY − r), and the stage error δY = (I − A⊗hJ)⁻¹ r is ≤ |r|
    for the modes the A-stable step damps, so a step moves by ≤ 2 ‖bᵀA⁻¹‖₁ tol (per
    kernel) in φ, tol/h in φ̇, and the works by h Σ|b_i| ∇P · that. The steps do not
    amplify a perturbation (RK4 in its stability region, the implicit ones A-stable), so
    these add at most linearly, as for the rod. The right-hand side's bounds are the
    larger of those at a window's two ends."""

    def __init__(self, probe, tol=None, tableau=None):
        self.probe = probe
        self.E = dict(phi=0.0, dphi=0.0, work_tip=0.0, work_air=0.0, work_bend=0.0)
        self.tol, self.c_step, self.c_work = tol, 0.0, 1.0
        if tol is not None:
            rows, b, _ = tableau  # A's rows, lower triangular, the diagonal last
            A = np.zeros((len(b), len(b)))
            for i, row in enumerate(rows):
                A[i, :len(row)] = row
            b = np.array(b, float)
            self.c_step = 2 * 2 * float(np.abs(np.linalg.solve(A.T, b)).sum())  # both kernels
            self.gamma = float(A[0, 0])
            self.c_work = float(np.abs(b).sum())

    def window(self, s0, s1, tip, steps: int, h_min: float | None = None, iterations: int | None = None,
               dt: float | None = None) -> dict:
        """Add ``steps`` steps from s0 to s1 (``h_min``: the shortest, when halved).
        ``iterations``: the Newton iterations both kernels took over them (asserted
        equal), steps of at most ``dt``: then the two ran the same iterations, each
        iterate moved only by its roundoff (the right-hand side's hγ δφ̈, and the Newton
        solve's n ε κ∞(N) times a correction ≤ h |φ̈|, N = M + (hγη + (hγ)²) K), which the
        converging iteration does not amplify; the smaller of that and the tol bound."""
        h = (s1.t - s0.t) / steps  # (split or halved steps are shorter: Σ h is the window)
        hs = h if h_min is None else h_min
        acc = f0 = pa = pb = v = ddphi = 0.0
        grad = np.zeros((2, 3))
        for s in (s0, s1):
            _, vt, at = tip(s.t)
            vt, at = complex(*vt), complex(*at)
            b = _eval_bound(self.probe, s.phi, s.dphi, vt, at)
            ddphi = max(ddphi, b["ddphi"])
            acc, f0 = max(acc, float(b["acc"].max())), max(f0, b["f0"])
            pa, pb, v = max(pa, b["p_air"]), max(pb, b["p_bend"]), max(v, abs(vt))
            grad = np.maximum(grad, _power_gradients(self.probe, s.phi, s.dphi, vt, at))
        step = np.zeros(2)  # (φ, φ̇) a step moves by beyond the right-hand side's roundoff
        stage = np.zeros(2)  # a stage value's difference between the kernels
        if self.tol is not None:
            stage = 2 * self.tol * np.array([1.0, 1.0 / hs])  # both kernels
            step = self.c_step * self.tol * np.array([1.0, 1.0 / hs])
        if iterations is not None:
            p = self.probe
            z = np.exp(1j * s1.phi)
            g = self.gamma * dt
            Nm = p._mass_matrix(z.real, z.imag) + (g * p.params.eta + g * g) * p._Kb
            kappa = float(np.abs(Nm).sum(axis=1).max()) * float(np.abs(np.linalg.inv(Nm)).sum(axis=1).max())
            per_it = g * acc + 2 * p._n * EPS * kappa * dt * ddphi  # φ̇, both kernels
            it = np.array([g * per_it + 2 * EPS * float(np.abs(s1.phi).max()), per_it]) * iterations
            step = np.minimum(step, it / steps) if self.tol is not None else it / steps
            stage = np.minimum(stage, it) if self.tol is not None else it
        E = self.E
        for _ in range(steps):
            drift = np.array([E["phi"], E["dphi"]]) + stage
            E["phi"] += h * h / 2 * acc + h * E["dphi"] + 2 * EPS * float(np.abs(s1.phi).max()) + step[0]
            E["dphi"] += h * acc + 2 * EPS * float(np.abs(s1.dphi).max()) + step[1]
            cw = h * self.c_work
            E["work_tip"] += cw * v * (f0 + grad[:, 0] @ drift) + 2 * EPS * abs(s1.work_tip)
            E["work_air"] += cw * (pa + grad[:, 1] @ drift) + 2 * EPS * abs(s1.work_air)
            E["work_bend"] += cw * (pb + grad[:, 2] @ drift) + 2 * EPS * abs(s1.work_bend)
        return E

    def fly_speed(self, s, vt) -> float:
        """The fly's speed moves by at most |δv_fly| ≤ Σ L (δφ̇ + |φ̇| δφ) (+ rounding)."""
        L = self.probe._L
        return float(L.sum()) * (self.E["dphi"] + float(np.abs(s.dphi).max()) * self.E["phi"]) + \
            _velocity_bound(self.probe, s.dphi, vt)[1]


def _states_agree(a, b, E: dict, what=""):
    for k in ("phi", "dphi", "work_tip", "work_air", "work_bend"):
        _assert_within(getattr(a, k), getattr(b, k), E[k], f"{what}{k}")


def _outputs_agree(probe, ref, fast, st, pos, vt, at):
    """Everything the adapter takes from the line at one state, by both kernels, within
    the roundoff bounds above."""
    b = _eval_bound(probe, st.phi, st.dphi, complex(*vt), complex(*at))
    x, y = ref._eval(st, vt, at), fast._eval(st, vt, at)
    _assert_within(x[0], y[0], b["acc"], "φ̈")
    _assert_within([x[1].real, x[1].imag], [y[1].real, y[1].imag], b["f0"], "f_0")
    _assert_within(x[2], y[2], b["p_air"], "air power (fly included)")
    _assert_within(x[3], y[3], b["p_bend"], "dampers' power")
    _assert_within(ref.tip_force(st, pos, vt, at), fast.tip_force(st, pos, vt, at), b["f0"], "tip force")
    _assert_within(ref.tip_jacobian(st, pos, vt), fast.tip_jacobian(st, pos, vt), _jacobian_bound(probe, st.phi),
                   "tip Jacobian")
    _assert_within(ref.energies(st, pos, vt), fast.energies(st, pos, vt), _energy_bound(probe, st, pos, vt), "energies")
    dv, dvf = _velocity_bound(probe, st.dphi, vt)
    _assert_within(ref.element_velocities(st, vt), fast.element_velocities(st, vt), dv[:, None], "centre velocities")
    _assert_within(ref.fly_velocity(st, vt), fast.fly_velocity(st, vt), dvf, "fly velocity")
    return x


def _probe(monkeypatch, p):
    monkeypatch.setenv("CASTSIM_KERNELS", "numpy")
    probe = FlyLine(p, method="banded")
    monkeypatch.setenv("CASTSIM_KERNELS", "compiled")
    return probe


@pytest.mark.parametrize("name", sorted(MESHES))
def test_rhs_tip_force_powers_and_jacobian_agree_on_random_states(monkeypatch, name):
    """Within the roundoff bounds each evaluation's conditioning sets (`_eval_bound`,
    `_jacobian_bound`, `_velocity_bound`, `_energy_bound`)."""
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
    energies) over 4 windows of 1 ms: the states within the drift `_Drift` allows,
    the outputs at a state within the bounds of one evaluation."""
    p = params()
    ref, fast = pair(monkeypatch, p, dt=dt, tip_tol=tip_tol)
    drift = _Drift(_probe(monkeypatch, p))
    sa = sb = LineState.straight(p.n, angle=2.5)
    for k in range(4):
        traj, pos, vel, acc = tip_motion(1e-3 * k, 1e-3 * (k + 1))
        s0, rhs0 = sa, ref.n_rhs
        sa, sb = ref.advance(sa, traj.t_end, traj), fast.advance(sb, traj.t_end, traj)
        _states_agree(sa, sb, drift.window(s0, sa, traj, (ref.n_rhs - rhs0) // 4))
        _outputs_agree(drift.probe, ref, fast, sa, pos, vel, acc)
    assert abs(sa.work_tip) > 0 and sa.t == sb.t == pytest.approx(4e-3)
    assert ref.n_rhs == fast.n_rhs and ref.n_split == fast.n_split
    if tip_tol is not None:
        assert fast.n_split > 0  # the knot-splitting path ran too


def test_a_window_over_the_rigid_rod_s_stop_agrees(monkeypatch):
    """A plain callable tip (no ``rates``, no knots) with a breakpoint (the drive's stop
    t2, where the tip acceleration jumps) inside the window: steps land on it. Within
    the drift `_Drift` allows."""
    from castsim.services.rigid_rod.kinematics import RigidRod

    rod = RigidRod()
    (t2,) = rod.breakpoints
    p = bending_line(40)
    ref, fast = pair(monkeypatch, p, dt=3e-5)
    drift = _Drift(_probe(monkeypatch, p))
    s0 = LineState.straight(p.n, angle=2.5, t=t2 - 1.01e-3)
    sa, sb = ref.advance(s0, t2 + 1e-3, rod), fast.advance(s0, t2 + 1e-3, rod)
    _states_agree(sa, sb, drift.window(s0, sa, rod, ref.n_rhs // 4))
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
    """sdirk2: within the drift `_Drift` allows for the same Newton iterations. adaptive:
    roundoff may flip a step's acceptance, so the two may take other steps; each accepted
    step's local error is held to rtol |y| + atol (the works ride along in y), a
    stable run adds these at most linearly, so either run is within n (rtol |y| + atol)
    of the exact one, n its steps (≤ its right-hand sides), and the two within twice."""
    from castsim.services.fly_line.solver import chain

    p = bending_line(20)
    traj, *_ = tip_motion(0.0, 2e-3)
    s0 = LineState.straight(p.n, angle=2.5)
    kw = dict(dt=2e-4, newton_tol=1e-13, newton_max_iter=30)
    ref, fast = pair(monkeypatch, p, integrator="sdirk2", **kw)
    drift = _Drift(_probe(monkeypatch, p), kw["newton_tol"], chain._DIRK["sdirk2"])
    sa, sb = ref.advance(s0, 2e-3, traj), fast.advance(s0, 2e-3, traj)
    assert ref.n_halved == fast.n_halved == 0 and ref.n_newton == fast.n_newton
    _states_agree(sa, sb, drift.window(s0, sa, traj, 10, iterations=ref.n_newton, dt=kw["dt"]))
    rtol, atol = 1e-8, 1e-10
    ref, fast = pair(monkeypatch, p, integrator="adaptive", rtol=rtol, atol=atol)
    sa, sb = ref.advance(s0, 2e-3, traj), fast.advance(s0, 2e-3, traj)
    n = max(ref.n_rhs, fast.n_rhs)
    for k in ("dphi", "work_tip"):
        x = getattr(sa, k)
        assert float(np.max(np.abs(x - getattr(sb, k)))) <= 2 * n * (rtol * float(np.abs(x).max()) + atol), k


@pytest.mark.parametrize("fly, clamp", [(True, False), (False, False), (True, True)])
def test_the_banded_newton_solve_equals_the_dense_newton_matrix(monkeypatch, fly, clamp):
    """_chain_c.newton_solve (the Newton matrix M + cb K as a band of the hinge forces,
    O(n)) against numpy's dense (M + cb K)⁻¹ (M r2 − g K r1) on random bent states, with
    and without the fly's mass and a clamped root.

    The bound is the system's conditioning, not a machine's roundoff: both solves are
    backward stable (Gaussian elimination / Cholesky, |δA| ≤ γ_n |L||U|: a normwise
    backward error η = ‖A x̂ − b‖ / (‖A‖‖x̂‖ + ‖b‖) of at most n ε), so each solution is
    within κ∞(A) η of the exact one (Higham, Accuracy and Stability, Thm 7.2) and the two
    within 2 n ε κ∞(A) of each other. A wrong band or right-hand side gives an η of order 1."""
    from castsim.services.fly_line.solver import _chain_c

    p = bending_line(30, eta=0.05, fly=fly)
    if clamp:
        p = dataclasses.replace(p, root_clamp=2.0)
    _, fast = pair(monkeypatch, p)
    n = p.n
    rng = np.random.default_rng(7)
    for cb, g in ((1e-8, 1.7e-4), (3e-5, 2e-3)):
        phi = 2.5 + np.cumsum(rng.normal(0.0, 0.4, n))
        r1, r2 = rng.normal(size=n), rng.normal(size=n)
        z = np.exp(1j * phi)
        M = fast._mass_matrix(z.real, z.imag)
        K = fast._Kb
        want = np.linalg.solve(M + cb * K, M @ r2 - g * (K @ r1))
        got = np.empty(n)
        assert _chain_c.newton_solve(fast._kc, phi, cb, g, r1, r2, got) == 0
        A, b = M + cb * K, M @ r2 - g * (K @ r1)
        norm_A = float(np.abs(A).sum(axis=1).max())
        kappa = norm_A * float(np.abs(np.linalg.inv(A)).sum(axis=1).max())
        eta = float(np.abs(A @ got - b).max()) / (norm_A * float(np.abs(got).max()) + float(np.abs(b).max()))
        assert eta <= n * EPS, eta / EPS  # the band solve is backward stable for M + cb K
        err = float(np.abs(got - want).max())
        assert err <= 2 * n * EPS * kappa * float(np.abs(want).max()), (err, kappa)


@pytest.mark.parametrize("integ", ["sdirk2", "sdirk3", "midpoint"])
def test_implicit_steps_in_c_agree_over_windows(monkeypatch, integ):
    """FlyLine.advance compiled (the window in C, `_chain_c.dirk_window`: Newton matrix
    "bending", the mass matrix with the springs and dampers as a band of the hinge
    forces) against numpy's dense Cholesky, over 3 windows of the shipped kind of line
    (η = 50 ms): within the drift `_Drift` allows (Newton to newton_tol)."""
    from castsim.services.fly_line.solver import chain

    p = bending_line(40, eta=0.05)
    kw = dict(dt=1e-3 / 3, newton_tol=1e-13, newton_max_iter=30)
    ref, fast = pair(monkeypatch, p, integrator=integ, **kw)
    drift = _Drift(_probe(monkeypatch, p), kw["newton_tol"], chain._DIRK[integ])
    sa = sb = LineState.straight(p.n, angle=2.5)
    for k in range(3):
        traj, pos, vel, acc = tip_motion(1e-3 * k, 1e-3 * (k + 1))
        s0, it0 = sa, ref.n_newton
        sa, sb = ref.advance(sa, traj.t_end, traj), fast.advance(sb, traj.t_end, traj)
        assert ref.n_newton == fast.n_newton
        _states_agree(sa, sb, drift.window(s0, sa, traj, 3, iterations=ref.n_newton - it0, dt=kw["dt"]))
    assert ref.n_newton == fast.n_newton > 0 and ref.n_halved == fast.n_halved == 0


@pytest.mark.parametrize("integ", ["sdirk2", "sdirk3", "midpoint"])
def test_a_whole_implicit_window_in_c_agrees_with_its_steps_in_numpy(monkeypatch, integ):
    """FlyLine.advance_peak: compiled, the window's steps and the fly-speed peak run in C
    (`_chain_c.dirk_window`, the tip's quintic evaluated there); numpy, `advance` with an
    ``on_step`` peak tracker. Over 3 windows of the shipped kind of line: the states
    within the drift `_Drift` allows, the peaks within what that drift moves the fly's
    speed by."""
    from castsim.services.fly_line.solver import chain

    p = bending_line(40, eta=0.05)
    kw = dict(dt=1e-3 / 3, newton_tol=1e-13, newton_max_iter=30)
    ref, fast = pair(monkeypatch, p, integrator=integ, **kw)
    drift = _Drift(_probe(monkeypatch, p), kw["newton_tol"], chain._DIRK[integ])
    sa = sb = LineState.straight(p.n, angle=2.5)
    peaks = []
    for k in range(3):
        traj, *_ = tip_motion(1e-3 * k, 1e-3 * (k + 1))
        s0, it0 = sa, ref.n_newton
        (sa, pa), (sb, pb) = ref.advance_peak(sa, traj.t_end, traj), fast.advance_peak(sb, traj.t_end, traj)
        assert ref.n_newton == fast.n_newton
        _states_agree(sa, sb, drift.window(s0, sa, traj, 3, iterations=ref.n_newton - it0, dt=kw["dt"]))
        _assert_within(pa, pb, drift.fly_speed(sa, traj(traj.t_end)[1]), "peak")
        peaks.append(pa)
        # the peak is over the step ends: at least the window end's fly speed (the
        # same numpy evaluation at the same state: no roundoff between them)
        end = float(np.linalg.norm(ref.fly_velocity(sa, traj(traj.t_end)[1])))
        assert pa >= end
    assert ref.n_newton == fast.n_newton > 0 and ref.n_steps == fast.n_steps == 9
    assert min(peaks) > 0.0


def test_a_failed_step_of_a_window_in_c_is_halved_and_the_window_finished(monkeypatch):
    """Newton allowed 2 iterations at a long step: dirk_window stops at the failing step;
    it and the rest of the window are halved as the numpy reference does. Within the
    drift `_Drift` allows for the same Newton iterations in both (every iteration
    counted, the failed attempts' too)."""
    from castsim.services.fly_line.solver import chain

    p = bending_line(20)
    ref, fast = pair(monkeypatch, p, integrator="sdirk2", dt=1e-3, newton_max_iter=2)
    traj, *_ = tip_motion(0.0, 2e-3)
    s0 = LineState.straight(p.n, angle=2.5)
    (sa, pa), (sb, pb) = ref.advance_peak(s0, 2e-3, traj), fast.advance_peak(s0, 2e-3, traj)
    assert ref.n_halved == fast.n_halved > 0
    assert ref.n_newton == fast.n_newton  # the failed step's iterations counted once
    drift = _Drift(_probe(monkeypatch, p), ref.newton_tol, chain._DIRK["sdirk2"])
    drift.window(s0, sa, traj, ref.n_steps + ref.n_halved, 1e-3 / 2 ** min(ref.n_halved, 6),
                 iterations=ref.n_newton, dt=1e-3)
    _assert_within(sa.dphi, sb.dphi, drift.E["dphi"], "dphi")
    _assert_within(pa, pb, drift.fly_speed(sa, traj(2e-3)[1]), "peak")


def test_a_window_in_c_that_blows_up_names_the_element_and_time_as_numpy(monkeypatch):
    """A step whose update goes non-finite (an infinite weight in the tableau): the C
    window hands the step back and the error names what the numpy reference names."""
    from castsim.services.fly_line.solver import chain

    A, b, c = chain._DIRK["sdirk2"]
    monkeypatch.setitem(chain._DIRK, "sdirk2", (A, (b[0], math.inf), c))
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
    the numpy step the compiled one hands it to) alike; within the drift `_Drift`
    allows for the same Newton iterations in both, as above."""
    from castsim.services.fly_line.solver import chain

    p = bending_line(20)
    ref, fast = pair(monkeypatch, p, integrator="sdirk2", dt=1e-3, newton_max_iter=2)
    traj, *_ = tip_motion(0.0, 2e-3)
    s0 = LineState.straight(p.n, angle=2.5)
    sa, sb = ref.advance(s0, 2e-3, traj), fast.advance(s0, 2e-3, traj)
    assert ref.n_halved == fast.n_halved > 0
    drift = _Drift(_probe(monkeypatch, p), ref.newton_tol, chain._DIRK["sdirk2"])
    assert ref.n_newton == fast.n_newton
    E = drift.window(s0, sa, traj, ref.n_steps + ref.n_halved, 1e-3 / 2 ** min(ref.n_halved, 6),
                     iterations=ref.n_newton, dt=1e-3)
    _assert_within(sa.dphi, sb.dphi, E["dphi"], "dphi")
    _assert_within(sa.work_tip, sb.work_tip, E["work_tip"], "work_tip")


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
