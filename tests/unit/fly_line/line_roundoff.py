"""Roundoff bounds for comparing two computations of the fly line (the compiled kernels
and the numpy reference, the banded and the dense solves).

The two kernels evaluate the same formulas in another order (and C's libm for numpy's
exp/log), so they differ by roundoff; how far that moves a result is the problem's
conditioning, bounded here from the documented error of each operation (Higham,
Accuracy and Stability of Numerical Algorithms, 2nd ed.) -- not from what one machine
printed. Each bound is twice one kernel's: either may err. Every term of a formula
(a few flops, an exp or log of a few ulp) is taken to ≤ TERM relative error.
"""
import math

import numpy as np

EPS = float(np.finfo(float).eps)
TERM = 32 * EPS
GAMMA4 = 4 * EPS / (1 - 4 * EPS)


class Hinges:
    """The hinge-force system B f = r at angles φ (B SPD, 3 bands: `_setup_band`), for
    componentwise bounds of its band-Cholesky solve: the computed f solves
    (B + δB) f = r + δr with |δB| ≤ γ_4 |Rᵀ||R| (Thm 10.3), so
    |δf| ≤ |B⁻¹| (γ_4 |Rᵀ||R| |f| + |δr|)."""

    def __init__(self, line, phi):
        # by band routines (LAPACK pbtrf/pbtrs, as the solver): dense ones go through a
        # threaded BLAS that crawls on a loaded machine
        from scipy.linalg import cho_solve_banded, cholesky_banded

        ab = np.array(line._band(np.exp(1j * phi)))
        N = ab.shape[1]
        B = np.zeros((N, N))
        R = np.zeros((N, N))
        rb = cholesky_banded(ab, lower=False)
        for j in range(N):
            for i in range(max(0, j - 3), j + 1):
                B[i, j] = B[j, i] = ab[3 + i - j, j]
                R[i, j] = rb[3 + i - j, j]
        self.B = B
        self.Binv = cho_solve_banded((rb, False), np.eye(N))
        self.inv = np.abs(self.Binv)
        self.Rt = np.abs(R.T)

    def solve_bound(self, f, r_abs):
        """|δf| (real components) for the solution f and the right-hand side's |δr|."""
        fa = np.abs(np.asarray(f, float))
        return self.inv @ (GAMMA4 * (self.Rt @ (self.Rt.T @ fa)) + r_abs)


def eval_bound(line, phi, dphi, vt: complex, at: complex) -> dict:
    """Bounds on how far the kernels' right-hand side at one state differs by roundoff:
    φ̈ (per element), f_0 (N), the air power and the dampers' power (W). ``line`` is a
    numpy, banded FlyLine used only as a probe. f comes from the hinge solve (`Hinges`)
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
    df = Hinges(line, phi).solve_bound(f.view(np.float64), TERM * np.repeat(r, 2))
    dfc = np.hypot(df[0::2], df[1::2])  # per hinge, complex
    pair = dfc[:n] + (dfc[1:] if line._fly else np.r_[dfc[1:], 0.0])
    d_acc = line._kphi * pair + TERM * np.abs(ddphi)
    return {"acc": 2 * d_acc, "f0": 2 * float(dfc[0]), "f": 2 * dfc, "ddphi": float(np.abs(ddphi).max()),
            "p_air": 2 * (TERM + n * EPS) * abs(p_air), "p_bend": 2 * (TERM + n * EPS) * abs(p_bend)}


def jacobian_bound(line, phi) -> float:
    """The interface Jacobian is −(the first 2×2 block of B⁻¹) (`tip_jacobian`): the
    solve's componentwise bound on its columns, symmetrized, plus its own rounding."""
    h = Hinges(line, phi)
    E = np.zeros((h.B.shape[0], 2))
    E[0, 0] = E[1, 1] = 1.0
    X = h.Binv @ E
    d = max(float(h.solve_bound(X[:, k], np.zeros(len(E)))[:2].max()) for k in range(2))
    return 2 * (d + EPS * float(np.abs(X[:2]).max()))


def velocity_bound(line, dphi, vt) -> tuple:
    """Centre velocities v_i = v_t + Σ_{k<i} L_k φ̇_k e⊥_k + ½ L_i φ̇_i e⊥_i and the fly's:
    sums of up to n + 1 terms of TERM each, so (TERM + (n + 1) ε) Σ |terms|."""
    terms = np.r_[abs(complex(*vt)), np.cumsum(line._L * np.abs(dphi))]
    c = 2 * (TERM + (line._n + 1) * EPS)
    return c * terms[1:] + c * terms[0], c * float(terms[-1] + terms[0])


def energy_bound(line, st, pos, vt) -> np.ndarray:
    """Kinetic Σ ½ m |v|² + ½ J φ̇² (terms ≥ 0): δT ≤ Σ m |v| δv + (TERM + n ε) T; potential
    g Σ m y: δV ≤ g Σ m δy + (TERM + n ε) g Σ m |y|, δy as δv with L for L φ̇."""
    dv, dvf = velocity_bound(line, st.dphi, vt)
    vc = np.abs(line._kin(st.phi, st.dphi, complex(*vt))[2])
    T, V = line.energies(st, pos, vt)
    dy, dyf = velocity_bound(line, np.ones(line._n), pos)
    y = np.abs(line.element_centres(st, pos)[:, 1])
    c = 2 * (TERM + (line._n + 2) * EPS)
    g = line.params.g
    mf = line._mf if line._fly else 0.0
    vf = float(np.linalg.norm(line.fly_velocity(st, vt)))
    dT = float(line._m @ (vc * dv)) + mf * vf * dvf + c * T
    y_fly = abs(pos[1]) + float(line._L.sum())  # |y| of the fly at most
    dV = g * float(line._m @ dy) + g * mf * dyf + c * g * (float(line._m @ y) + mf * y_fly)
    return np.array([dT, dV])


def assert_within(a, b, bound, what=""):
    """|a − b| ≤ bound (elementwise, broadcast), and the bound below 1e-6 of a's scale: a
    bound that still tests something."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    err = np.abs(a - b)
    assert np.all(err <= bound), (what, float(np.max(err - bound)), float(np.max(err)), float(np.max(bound)))
    assert float(np.max(bound)) <= 1e-6 * max(float(np.abs(a).max()), 1e-300), (what, float(np.max(bound)))




def power_gradients(line, phi, dphi, vt: complex, at: complex) -> np.ndarray:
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


class Drift:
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
        self._seen = {}  # (id(state), v_t, a_t) -> (state, its bounds, its gradients)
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
            key = (id(s), vt, at)  # a window's start is the last one's end: computed once
            if key not in self._seen:
                self._seen = {key: (s, eval_bound(self.probe, s.phi, s.dphi, vt, at),
                                    power_gradients(self.probe, s.phi, s.dphi, vt, at)), **self._seen}
            _, b, gr = self._seen[key]
            ddphi = max(ddphi, b["ddphi"])
            acc, f0 = max(acc, float(b["acc"].max())), max(f0, b["f0"])
            pa, pb, v = max(pa, b["p_air"]), max(pb, b["p_bend"]), max(v, abs(vt))
            grad = np.maximum(grad, gr)
        step = np.zeros(2)  # (φ, φ̇) a step moves by beyond the right-hand side's roundoff
        stage = np.zeros(2)  # a stage value's difference between the kernels
        if self.tol is not None:
            stage = 2 * self.tol * np.array([1.0, 1.0 / hs])  # both kernels
            step = self.c_step * self.tol * np.array([1.0, 1.0 / hs])
        if iterations is not None:
            p = self.probe
            z = np.exp(1j * s1.phi)
            g = self.gamma * dt
            Nm = p.mass_matrix(z.real, z.imag) + p.newton_bending(g)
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
            velocity_bound(self.probe, s.dphi, vt)[1]


def states_agree(a, b, E: dict, what=""):
    for k in ("phi", "dphi", "work_tip", "work_air", "work_bend"):
        assert_within(getattr(a, k), getattr(b, k), E[k], f"{what}{k}")


def numpy_line(p, **kw):
    """A FlyLine on the numpy kernels (a probe for the bounds: it owns the band and the
    dense matrices the formulas need), whatever CASTSIM_KERNELS says."""
    import os

    from castsim.services.fly_line.solver import FlyLine

    old = os.environ.get("CASTSIM_KERNELS")
    os.environ["CASTSIM_KERNELS"] = "numpy"
    try:
        return FlyLine(p, **kw)
    finally:
        if old is None:
            del os.environ["CASTSIM_KERNELS"]
        else:
            os.environ["CASTSIM_KERNELS"] = old


def dense_bound(line, phi, dphi, vt: complex, at: complex) -> dict:
    """Bounds on the roundoff of the dense method (`_solve_dense`: M φ̈ = Q by Cholesky,
    the interface Jacobian by LU) at one state: φ̈ (per element), f_0 (N), the
    Jacobian (kg). ``line``: a numpy FlyLine of method "dense" (a probe).

    Cholesky: |δM| ≤ γ_{n+1} |Rᵀ||R| (Higham Thm 10.3), and M's entries (outer products)
    and Q's terms each to TERM, Q's sums of n terms to n ε more: |δφ̈| ≤ |M⁻¹| ((γ_{n+1}
    |Rᵀ||R| + TERM |M|) |φ̈| + (n ε + TERM) |Q|ₜ), |Q|ₜ the sum of |terms|. f_0 =
    m a_t + Σ S L (φ̈ e⊥ − φ̇² e) − m g − Σ F: Σ S L δφ̈ plus (n ε + TERM) of its |terms|.
    The Jacobian −(m I − Gᵀ M⁻¹ G): LU with partial pivoting, |δM| ≤ γ_n |L||U| (Thm 9.3)."""
    import scipy.linalg

    n = line._n
    eps = EPS
    z, hd, vc = line._kin(phi, dphi, vt)
    with np.errstate(divide="ignore"):
        G, _ = line._neg_air_forces(z, vc) if line._air else (np.zeros(n, complex), 0.0)
    F = -G
    tau, _ = line._bending(phi, dphi) if line._bend else (None, 0.0)
    ffly = 0j
    if line._kfly > 0.0:
        vf = complex(vc[-1] + hd[-1])
        ffly = -line._kfly * abs(vf) * vf
    ddphi, f0 = line._solve_dense(z, dphi, F, at, tau, ffly)
    c, s = np.abs(z.real), np.abs(z.imag)
    psi = dphi * dphi
    Fa = np.cumsum(np.abs(F)[::-1])[::-1] + abs(ffly)
    ALL = np.abs(line._ALL)
    SL = np.abs(line._SL)
    Q = (SL * (line.params.g * c + s * abs(at.real) + c * abs(at.imag)) + c * (ALL @ (s * psi))
         + s * (ALL @ (c * psi)) + line._L * (s + c) * Fa + (0.0 if tau is None else np.abs(tau)))
    M = line.mass_matrix(z.real, z.imag)
    Mi = np.abs(np.linalg.inv(M))
    Rt = np.abs(np.linalg.cholesky(M))
    g1 = (n + 1) * eps / (1 - (n + 1) * eps)
    a = np.abs(ddphi)
    sums = n * eps + TERM
    d_acc = Mi @ (g1 * (Rt @ (Rt.T @ a)) + TERM * (np.abs(M) @ a) + sums * Q)
    m = line._mtot
    f_terms = m * (abs(at) + line.params.g) + float(SL @ (a + psi)) + float(np.abs(F).sum()) + abs(ffly)
    d_f0 = float(SL @ d_acc) + sums * f_terms
    Gm = (line._SL * (1j * z)).view(np.float64).reshape(n, 2)
    X = np.linalg.solve(M, Gm)
    _, L, U = scipy.linalg.lu(M)
    gn = n * eps / (1 - n * eps)
    dX = Mi @ (gn * (np.abs(L) @ (np.abs(U) @ np.abs(X))) + TERM * (np.abs(M) @ np.abs(X)))
    d_jac = float((np.abs(Gm).T @ dX).max()) + sums * (float((np.abs(Gm).T @ np.abs(X)).max()) + m)
    return {"acc": d_acc, "f0": d_f0, "jac": d_jac}


def assert_banded_and_dense_agree(p, fb, fd, st, tp, tv, ta):
    """The banded (``fb``, either kernel) and dense (``fd``) methods at one state: the
    accelerations, tip force and interface Jacobian within the sum of the two solves'
    roundoff bounds (`eval_bound`, `jacobian_bound`: the band; `dense_bound`)."""
    band, dense = numpy_line(p, method="banded"), numpy_line(p, method="dense")
    vt, at = complex(*tv), complex(*ta)
    b = eval_bound(band, st.phi, st.dphi, vt, at)
    d = dense_bound(dense, st.phi, st.dphi, vt, at)
    assert_within(fb.accelerations(st, tp, tv, ta), fd.accelerations(st, tp, tv, ta), b["acc"] + d["acc"], "φ̈")
    assert_within(fb.tip_force(st, tp, tv, ta), fd.tip_force(st, tp, tv, ta), b["f0"] + d["f0"], "tip force")
    assert_within(fb.tip_jacobian(st, tp, tv), fd.tip_jacobian(st, tp, tv), jacobian_bound(band, st.phi) + d["jac"],
                  "tip Jacobian")


def tension_bound(line, phi, dphi, vt: complex, at: complex, d_acc, own_forces: bool = False) -> np.ndarray:
    """How far `hinge_tensions` (n,) or (n+1,) may be off by roundoff, given the bound
    ``d_acc`` (n,) on its φ̈. Newton's sum f_k = Σ_{j≥k} (m_j (a_j + ½ Δa_j − g) − F_j)
    (+ the fly's), a_j = a_t + Σ_{i<j} Δa_i, Δa_i = L_i (i φ̈_i − φ̇_i²) e_i: φ̈'s error
    moves f_k by Σ_{j≥k} m_j (Σ_{i<j} L_i δφ̈_i + ½ L_j δφ̈_j) (+ m_f Σ L δφ̈), and the
    sums of up to 2n + 2 terms add (2n + 2) ε + TERM of their |terms|. ``own_forces``:
    the numpy banded method takes the f_k from its hinge solve (`Hinges`) instead."""
    n = line._n
    z, hd, vc = line._kin(phi, dphi, vt)
    if own_forces:
        b = eval_bound(line, phi, dphi, vt, at)
        return b["f"] + 4 * EPS * np.abs(line._f_last)  # (T_k = −Re f_k ē_k: 2 roundings more)
    L, m = line._L, line._m
    with np.errstate(divide="ignore"):
        ddphi = line._core(phi, dphi, at, vt)[0]
        F = line._air_forces(z, vc)[0] if line._air else np.zeros(n, complex)
    dacc = np.abs(L * (np.abs(ddphi) + dphi * dphi))
    ah = abs(at) + np.concatenate(([0.0], np.cumsum(dacc)))
    terms = m * (ah[:-1] + 0.5 * dacc + line.params.g) + np.abs(F)
    dd = L * d_acc
    dah = np.concatenate(([0.0], np.cumsum(dd)))
    moved = m * (dah[:-1] + 0.5 * dd)
    c = (2 * n + 2) * EPS + TERM
    out = np.cumsum((moved + c * terms)[::-1])[::-1]
    if line._fly:
        vf = abs(complex(vc[-1] + hd[-1]))
        pf = line._mf * (dah[-1] + c * (ah[-1] + line.params.g)) + c * line._kfly * vf * vf
        out = np.append(out + pf, pf)
    return out
