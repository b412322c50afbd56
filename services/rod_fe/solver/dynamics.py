"""Transient dynamics of the rod: Newmark / generalized-α with Newton iterations.

Equation of motion (all in the global frame, N = 3(n+1) DOFs):

    M q̈ + η M (q̇ − v_rig(q)) + f_int(q) = f_grav + f_tip(t, q̈_tip)

M: consistent mass (Eq. 23) plus an optional tip point mass; f_grav: gravity on the
mass; f_tip: the line's pull (`TipLoad`). Newton residual Y = R_ext − M q̈ − C q̇_rel
− f_int(q) (the errata's corrected Step 4).

**Damping acts on velocities relative to the butt's rigid rotation**: v_rig(q) is the
velocity the current shape would have if it turned rigidly about the butt with the
prescribed rate Ω, i.e. Ω·(−y, x, 1) per node. Mass-proportional damping on absolute
velocities would act as a drag on the whole swinging rod and bend it during the
stroke; here a rigidly turning rod feels none (tested), and once the butt stops
(Ω → 0) it is ordinary C = ηM damping. Its q-dependence (through v_rig) is in the
Newton tangent. ``braking_reference="absolute"`` is the paper's Eq. 24 read literally,
C = ηM on the absolute velocities q̇ (a drag on the whole swinging rod while the butt
still turns after t2): a documented modelling choice, not a misprint.

Energy books (`energy_books`, `castsim.services.rod_fe.solver.energy`): each step adds
Δq·(f_n + f_{n+1})/2 of the butt reaction (drive work), the damping force and the tip
load, with the forces as the equation enforces them at the step ends.

Time integration: generalized-α in the Arnold–Brüls (2007) form — equilibrium is
enforced at t_{n+1} with the true acceleration q̈, and an auxiliary acceleration a
carries the α-weighting; for linear problems it is Chung–Hulbert (1993). α_m = α_f = 0
is Newmark (β, γ), the paper's trapezoidal rule at β = ¼, γ = ½.

Butt: node 0 is pinned at the origin and its FE rotation is prescribed as
−(θ(t) − θ(t0)), rate Ω = −θ', acceleration −θ'' (θ grows as the rod comes forward,
which turns it clockwise in the x-y frame).

Newton per step: predictor aux_{n+1} = aux_n; banded LU (LAPACK gbtrf/gbtrs) of the
effective tangent K + (c_a + η c_v) M − ηΩ M G − c_a J_tip, reused across steps while
it converges fast (see `RodDynamics._step`); a backtracking line search; a step that
still fails is cut into halves (up to ``max_step_cuts`` times) before
NewtonDivergence is raised.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .element import BAND_ROWS, DIAG, KL, KU, BeamModel, Csr, band_solve, band_to_dense, csr_matvec_add
from .energy import RodEnergy
from .errors import NewtonDivergence, RodParameterError
from .modal import first_bending_frequency
from .sections import Beam
from .statics import external_load, newton_static

DriveFn = Callable[[float], "tuple[float, float, float]"]

#: Steps a factorized effective tangent may be reused for (within one advance call).
TANGENT_MAX_AGE = 20
#: A reused tangent is re-formed when an iteration reduces the residual by less than this factor.
TANGENT_RATIO = 0.1
#: Choices of `RodDynamics(braking_reference=...)`.
BRAKING_REFERENCES = ("relative", "absolute")
#: Length of `RodState.books`.
BOOKS = 7
#: Largest magnitude of a restored state's entries (SI units): its squares times the
#: rod's stiffnesses and masses (the energies, the butt reaction) stay finite.
MAX_STATE_MAGNITUDE = 1e100
_ZERO2 = np.zeros(2)
_ZERO2.flags.writeable = False
#: Halvings of a Newton correction that increased the residual (a backtracking line search).
MAX_BACKTRACKS = 6


# ------------------------------------------------------------------ integrators
@dataclass(frozen=True)
class Newmark:
    """Newmark's method; β = ¼, γ = ½ is the trapezoidal rule (the paper's)."""

    beta: float = 0.25
    gamma: float = 0.5

    def __post_init__(self) -> None:
        for name in ("beta", "gamma"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise RodParameterError(f"Newmark.{name}", v, "a finite number > 0")

    def coefficients(self) -> tuple[float, float, float, float]:
        """(α_m, α_f, β, γ)."""
        return 0.0, 0.0, float(self.beta), float(self.gamma)


@dataclass(frozen=True)
class GeneralizedAlpha:
    """Generalized-α (Chung & Hulbert 1993) with spectral radius ρ∞ at infinite frequency.

    α_m = (2ρ∞ − 1)/(ρ∞ + 1), α_f = ρ∞/(ρ∞ + 1), γ = ½ − α_m + α_f, β = ¼(γ + ½)².
    ρ∞ = 1: trapezoidal rule; ρ∞ = 0: asymptotic annihilation.
    """

    rho_inf: float = 0.9

    def __post_init__(self) -> None:
        v = self.rho_inf
        if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.0 <= v <= 1.0):
            raise RodParameterError("GeneralizedAlpha.rho_inf", v, "in [0, 1]")

    def coefficients(self) -> tuple[float, float, float, float]:
        r = float(self.rho_inf)
        am = (2.0 * r - 1.0) / (r + 1.0)
        af = r / (r + 1.0)
        g = 0.5 - am + af
        return am, af, 0.25 * (g + 0.5) ** 2, g


# ------------------------------------------------------------------ data
def _vec2(name: str, v: object) -> np.ndarray:
    a = np.array(v, dtype=float)
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        raise RodParameterError(name, v, "a finite 2-vector")
    a.flags.writeable = False
    return a


@dataclass(frozen=True, eq=False)
class TipLoad:
    """The line's pull on the rod tip over one window [t0, t1] (s).

    F(t, a) = lerp(force0, force1)(t) + jacobian @ (a − lerp(acc0, acc1)(t)), lerp
    linear in t; force (2,) N, acc (2,) m/s² (the tip acceleration the forces were
    computed with), jacobian (2, 2) kg = dF/da_tip (≈ −apparent mass of the line).
    """

    t0: float
    t1: float
    force0: np.ndarray
    force1: np.ndarray
    acc0: np.ndarray = field(default_factory=lambda: np.zeros(2))
    acc1: np.ndarray = field(default_factory=lambda: np.zeros(2))
    jacobian: np.ndarray | None = None

    def __post_init__(self) -> None:
        for name in ("t0", "t1"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float, np.floating)) and math.isfinite(v)):
                raise RodParameterError(f"TipLoad.{name}", v, "a finite time in s")
        if self.t1 < self.t0:
            raise RodParameterError("TipLoad.t1", self.t1, f">= t0 = {self.t0}")
        for name in ("force0", "force1", "acc0", "acc1"):
            object.__setattr__(self, name, _vec2(f"TipLoad.{name}", getattr(self, name)))
        if self.jacobian is not None:
            J = np.array(self.jacobian, dtype=float)
            if J.shape != (2, 2) or not np.all(np.isfinite(J)):
                raise RodParameterError("TipLoad.jacobian", self.jacobian, "a finite (2, 2) array or None")
            J.flags.writeable = False
            object.__setattr__(self, "jacobian", J)

    def _w(self, t: float) -> float:
        span = self.t1 - self.t0
        return 0.0 if span <= 0.0 else (t - self.t0) / span

    def force(self, t: float, acc: np.ndarray) -> np.ndarray:
        """F(t, a), (2,) N."""
        w = self._w(t)
        f = (1.0 - w) * self.force0 + w * self.force1
        if self.jacobian is not None:
            f = f + self.jacobian @ (np.asarray(acc) - ((1.0 - w) * self.acc0 + w * self.acc1))
        return f


def _state_array(name: str, value: object, shape: tuple[int, ...]) -> np.ndarray:
    """A restored state's array: a float copy of ``shape``, finite, within MAX_STATE_MAGNITUDE."""
    a = np.array(value, dtype=float)
    if a.shape != shape or not _within(a):
        raise RodParameterError(name, f"an array of shape {a.shape}",
                                f"finite, of shape {shape}, entries within ±{MAX_STATE_MAGNITUDE:g}")
    return a


def _within(a: np.ndarray) -> bool:
    """Every entry within ±MAX_STATE_MAGNITUDE (NaN is not)."""
    return not a.size or bool(a.max() <= MAX_STATE_MAGNITUDE and a.min() >= -MAX_STATE_MAGNITUDE)


def _frozen_copy(a: np.ndarray) -> np.ndarray:
    c = np.array(a, dtype=float, copy=True)
    c.flags.writeable = False
    return c


@dataclass(frozen=True, eq=False)
class RodState:
    """Everything for a bit-identical restore.

    t (s); q, v, a (N,): DOFs, their rates and true accelerations; aux (N,): the
    generalized-α auxiliary acceleration (= a for Newmark; not meaningful on the
    prescribed butt DOFs); steps: steps taken so far; tangent: where the effective
    tangent the next step would reuse was formed, ``(q_tan (N,), Ω (rad/s), η (1/s), age
    (steps), h (s), J (2, 2) | None, solves of the last step)``: `restore` factors it
    again from that (the same bits), so the state holds no factorization or pivots.
    factors: that tangent's (lu (16, N − 3), piv (N − 3,)) as `checkpoint` made it, only
    to spare the factorization on a restore in the same process (checked; never exported).
    """

    t: float
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    aux: np.ndarray
    steps: int = 0
    tangent: tuple | None = None  # (q_tan, Ω, η, age, h, J, last step's solves): see above
    #: energy books (7,): W_butt, W_frame, W_damp, W_line (J; see `RodEnergy`), e0 (J), the
    #: tip load (2,) N the last step enforced; None: start the books afresh at restore
    books: np.ndarray | None = None
    factors: tuple | None = field(default=None, repr=False)


@dataclass(frozen=True, eq=False)
class TipSample:
    """Tip kinematics at time t (s): pos (m), vel (m/s), acc (m/s²), (2,) each, global frame."""

    t: float
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray


# ------------------------------------------------------------------ the solver
def _num(name: str, v: object, lo: float | None = None, strict: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
        raise RodParameterError(name, v, "a finite number")
    v = float(v)
    if lo is not None and (v <= lo if strict else v < lo):
        raise RodParameterError(name, v, f"{'>' if strict else '>='} {lo}")
    return v


class RodDynamics:
    """The rod in motion, butt pinned at the origin with a prescribed rotation.

    beam: given along +x (any straight beam); it is laid along the rod direction at θ(t0)
    from the origin, (−cos θ, sin θ). drive: any callable t -> (θ, θ', θ'') (rad, rad/s,
    rad/s²), the butt angle (e.g. `castsim.services.drive.RobsonDrive`; the solver does
    not import it); the butt node's FE rotation is −(θ(t) − θ(t0)).
    dt (s): default step of `advance` when n_sub is not given. gravity (m/s², along −y).
    damping_eta (1/s): η of C = ηM before ``braking_time`` (s); from then on η =
    braking_eta ("critical": 2ω1, ζ = 1 in the first clamped bending mode; a float in
    1/s; None: no switch). braking_reference: "relative" (default: the damping acts on
    q̇ − Ω v_rig(q), see the module doc) | "absolute" (on q̇, Eq. 24 read literally).
    initial: "static" (equilibrium under gravity at θ(t0), butt
    clamped) or "straight" (undeformed). The initial velocity is the rigid rotation at
    the drive's rate θ'(t0). tol: Newton tolerance — a step has converged when the
    max-norm of the residual is ≤ tol × the largest of the inertia, gravity and tip
    forces (plus a roundoff floor), or when the last Newton correction is ≤
    tol × max(1, L) (m or rad); max_iter: Newton iterations per step.
    tip_mass (kg): a point mass on the tip node (it is part of M, so C = ηM damps it
    too). max_step_cuts: a step whose Newton iteration fails is retried as 2, 4, …
    2^max_step_cuts equal steps before NewtonDivergence is raised.

    After each `advance`, ``last_newton_iterations`` is the number of Newton
    iterations (linear solves) it took in total and ``last_residuals`` the residual
    norms (N) of its last step. NewtonDivergence.step counts steps since the start
    (or the last `reset`), 1-based.
    """

    def __init__(
        self,
        beam: Beam,
        drive: DriveFn,
        *,
        dt: float = 1e-4,
        integrator: Newmark | GeneralizedAlpha = Newmark(),
        gravity: float = 9.81,
        damping_eta: float = 0.0,
        braking_time: float | None = None,
        braking_eta: float | str | None = "critical",
        initial: str = "static",
        tol: float = 1e-6,
        max_iter: int = 25,
        tip_mass: float = 0.0,
        t0: float = 0.0,
        max_step_cuts: int = 4,
        braking_reference: str = "relative",
    ) -> None:
        if not isinstance(beam, Beam):
            raise RodParameterError("beam", type(beam).__name__, "a Beam")
        if beam.mass <= 0.0:
            raise RodParameterError("beam.rhoA", "all zero", "> 0 (a massless beam has no dynamics)")
        if not callable(drive):
            raise RodParameterError("drive", drive, "a callable t -> (θ, θ', θ'')")
        if not isinstance(integrator, (Newmark, GeneralizedAlpha)):
            raise RodParameterError("integrator", integrator, "Newmark(...) or GeneralizedAlpha(...)")
        self.dt = _num("dt", dt, 0.0, strict=True)
        self.gravity = _num("gravity", gravity)
        self.damping_eta = _num("damping_eta", damping_eta, 0.0)
        self.tol = _num("tol", tol, 0.0, strict=True)
        if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) or max_iter < 1:
            raise RodParameterError("max_iter", max_iter, "an integer >= 1")
        self.max_iter = int(max_iter)
        if isinstance(max_step_cuts, bool) or not isinstance(max_step_cuts, (int, np.integer)) or max_step_cuts < 0:
            raise RodParameterError("max_step_cuts", max_step_cuts, "an integer >= 0")
        self.max_step_cuts = int(max_step_cuts)
        self.tip_mass = _num("tip_mass", tip_mass, 0.0)
        t0 = _num("t0", t0)
        if initial not in ("static", "straight"):
            raise RodParameterError("initial", initial, "'static' or 'straight'")
        if braking_reference not in BRAKING_REFERENCES:
            raise RodParameterError("braking_reference", braking_reference, "'relative' or 'absolute'")
        self.braking_reference = braking_reference
        self._relative = braking_reference == "relative"
        self.integrator = integrator
        self.drive = drive
        th0, w0, acc0 = self._drive(t0)
        self.theta0 = th0

        # the cast frame's rod direction for butt angle θ: (−cos θ, sin θ)
        self.beam = beam.placed((0.0, 0.0), math.atan2(math.sin(th0), -math.cos(th0)))
        self.model = m = BeamModel(self.beam)
        N = m.N
        self._mass_band = m.mass_band.copy()
        self._mass_band[DIAG, N - 3] += self.tip_mass
        self._mass_band[DIAG, N - 2] += self.tip_mass
        Md = band_to_dense(self._mass_band)
        self._Md = Md
        self._M = Csr.from_dense(Md)
        self._M_row2 = Md[2, :6].copy()  # the butt rotation's row of M (nodes 0 and 1 only)
        self._zeroN = np.zeros(N)  # the damping force without damping (shared, never written)
        self._vr0 = self._v_rig(np.zeros(N))
        self._half_stiff = tuple(0.5 * m.L0 * k for k in (m.EA, m.GA, m.EI))  # U = Σ ½ L0 (EA ε² + GA γ² + EI κ²)
        self._zeroN.flags.writeable = False
        self._negM = -self._M.data
        # M G, G = d v_rig / (Ω dq): per node (u, w) -> (−dw, du)
        G = np.zeros((N, N))
        G[0::3, 1::3] = -np.eye(N // 3)
        G[1::3, 0::3] = np.eye(N // 3)
        MG = Md @ G
        self._MGs = Csr.from_dense(MG)
        self._Mc0 = Md @ self._v_rig(np.zeros(N))  # M v_rig(0)
        self._MG_band = np.zeros((BAND_ROWS, N))
        for k in range(-KU, KL + 1):
            j = np.arange(max(0, -k), min(N, N - k))
            self._MG_band[DIAG + k, j] = MG[j + k, j]
        self._f_grav = external_load(m, gravity=self.gravity, tip_mass=self.tip_mass)
        # element 0 as Python floats (the butt reaction of the energy books) and M's row 2,
        # whose only non-zeros are the rotations of nodes 0 and 1
        assert np.count_nonzero(self._M_row2[[0, 1, 3, 4]]) == 0
        self._e0 = tuple(float(x) for x in (
            m.phi0[0], m.dX[0, 0], m.dX[0, 1], m.iL0[0], m.EA[0], m.GA[0], m.EI_L0[0], 0.5 * m.L0[0],
            self._M_row2[2], self._M_row2[5], self._f_grav[2]))
        self._grav_ref = float(np.abs(self._f_grav[3:]).max())
        self._dq_tol = self.tol * max(1.0, self.beam.length)

        if braking_time is None or braking_eta is None:
            self.braking_time = None
            self.braking_eta = None
        else:
            self.braking_time = _num("braking_time", braking_time)
            if isinstance(braking_eta, str):
                if braking_eta != "critical":
                    raise RodParameterError("braking_eta", braking_eta, "'critical', a float >= 0 (1/s) or None")
                w1 = 2.0 * math.pi * first_bending_frequency(beam, tip_mass=self.tip_mass)
                self.braking_eta = 2.0 * w1
            else:
                self.braking_eta = _num("braking_eta", braking_eta, 0.0)

        # initial state
        q = np.zeros(N)
        if initial == "static" and self.gravity != 0.0:
            ok = False
            steps = 1
            while not ok and steps <= 64:
                qs = np.zeros(N)
                for k in range(1, steps + 1):
                    qs, _, ok, res = newton_static(m, self._f_grav * (k / steps), qs, 3, 1e-11, 50)
                    if not ok:
                        break
                steps *= 4
            if not ok:
                raise NewtonDivergence(0, t0, 50, res, "initial static equilibrium")
            q = qs
        self._coef = integrator.coefficients()
        self.last_newton_iterations = 0
        self.last_residuals: list[float] = []
        self.reset(q, t=t0)

    # -------------------------------------------------------------- helpers
    def _drive(self, t: float) -> tuple[float, float, float]:
        out = self.drive(t)
        try:
            th, w, acc = (float(x) for x in out)
        except (TypeError, ValueError) as exc:
            raise RodParameterError(f"drive({t})", out, "a tuple (θ, θ', θ'') of floats") from exc
        if not (math.isfinite(th) and math.isfinite(w) and math.isfinite(acc)):
            raise RodParameterError(f"drive({t})", out, "finite")
        return th, w, acc

    def _v_rig(self, q: np.ndarray) -> np.ndarray:
        """Velocity field (N,) of a rigid rotation of shape q about the origin at unit rate."""
        x = self.model.positions(q)
        vr = np.empty(q.size)
        vr[0::3] = -x[:, 1]
        vr[1::3] = x[:, 0]
        vr[2::3] = 1.0
        return vr

    def _eta(self, t: float) -> float:
        if self.braking_time is not None and t >= self.braking_time:
            return self.braking_eta  # type: ignore[return-value]
        return self.damping_eta

    def _initial_acceleration(self, q: np.ndarray, v: np.ndarray, w0: float, acc0: float) -> np.ndarray:
        a = np.zeros(q.size)
        a[2] = -acc0
        eta = self._eta(self._t)
        r = self._f_grav - self.model.internal_force(q) - self._Md @ a
        if eta:
            r -= self._damping_force(q, v, eta, -w0)
        # the free DOFs' mass matrix is banded: a band solve, O(N) (a dense least-squares
        # solve took 9 s of a 1000-element rod's Configure); least squares only when it is
        # singular (no rotational inertia)
        x, info = band_solve(self._mass_band, r, 3)
        if info != 0 or not np.isfinite(x).all():
            x = np.linalg.lstsq(self._Md[3:, 3:], r[3:], rcond=None)[0]
        a[3:] = x
        return a

    # -------------------------------------------------------------- public
    def reset(self, q: np.ndarray, v: np.ndarray | None = None, *, t: float | None = None) -> None:
        """Start afresh from DOFs q (N,) (m, rad; global frame, beam as placed) and rates v
        (N,) (default: the rigid rotation at the drive's rate) at time t (default: now).

        The butt DOFs are overwritten by the drive's values; accelerations are made
        consistent with the equation of motion (no tip load); the step count and the
        integrator history are cleared.
        """
        N = self.model.N
        q = np.array(q, dtype=float)
        if q.shape != (N,) or not np.all(np.isfinite(q)):
            raise RodParameterError("q", f"array of shape {q.shape}", f"finite, shape ({N},)")
        t = self._t if t is None else _num("t", t)
        th, w, acc = self._drive(t)
        q[0] = q[1] = 0.0
        q[2] = -(th - self.theta0)
        self._t = t
        if v is None:
            v = -w * self._v_rig(q)
        else:
            v = np.array(v, dtype=float)
            if v.shape != (N,) or not np.all(np.isfinite(v)):
                raise RodParameterError("v", f"array of shape {v.shape}", f"finite, shape ({N},)")
            v[0] = v[1] = 0.0
            v[2] = -w
        a = self._initial_acceleration(q, v, w, acc)
        self._set_state(np.array([q, v, a, a]))
        self._steps = 0
        self._lu = None
        self._start_books()

    def _set_state(self, S: np.ndarray) -> None:
        """Rows of S (4, N): q, v, a, aux."""
        self._S = S
        self._q, self._v, self._a, self._aux = S

    @property
    def t(self) -> float:
        """Current time, s."""
        return self._t

    @property
    def state(self) -> RodState:
        return self.checkpoint()

    def checkpoint(self) -> RodState:
        """A copy of the full state (read-only arrays)."""
        tan = factors = None
        if self._lu is not None:
            lu, piv, eta, age, h, J, last, q_tan, om = self._lu
            tan = (_frozen_copy(q_tan), om, eta, age, h, None if J is None else _frozen_copy(J), last)
            factors = (_frozen_copy(lu), piv.copy())
        return RodState(self._t, _frozen_copy(self._q), _frozen_copy(self._v), _frozen_copy(self._a),
                        _frozen_copy(self._aux), self._steps, tan, _frozen_copy(self._books), factors)

    def restore(self, state: RodState) -> None:
        """Return to ``state`` exactly (bit-identical continuation). Every entry is
        checked (RodParameterError naming ``RodState.<field>`` or ``RodState.tangent.<entry>``)
        before anything changes; the tangent is factored again unless ``state.factors``
        holds a valid factorization of it."""
        N = self.model.N
        names = ("q", "v", "a", "aux")
        try:
            S = np.array([getattr(state, k) for k in names], dtype=float)
        except (ValueError, TypeError):
            S = None
        if S is None or S.shape != (4, N) or not _within(S):  # which one
            for k in names:
                _state_array(f"RodState.{k}", getattr(state, k), (N,))
        t = _num("RodState.t", state.t)
        steps = state.steps
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or not 0 <= steps <= 2 ** 53:
            raise RodParameterError("RodState.steps", steps, "an integer in [0, 2**53]")
        lu = self._restored_tangent(state.tangent, state.factors)
        books = None if state.books is None else _state_array("RodState.books", state.books, (BOOKS,))
        before = (self._t, self._S, self._steps, self._lu, self._books, self._prev)
        self._t = t
        self._set_state(S)
        self._steps = int(steps)
        self._lu = lu
        try:
            if books is None:
                self._start_books()
            else:
                self._books = books
                self._refresh_prev()
        except (ValueError, ArithmeticError) as e:  # all at once: the solver is as it was
            self._t, S, self._steps, self._lu, self._books, self._prev = before
            self._set_state(S)
            raise RodParameterError("RodState", f"a state ({e})", "one the rod can step from") from None

    def _restored_tangent(self, tan: tuple | None, factors: tuple | None) -> list | None:
        """`RodState.tangent` checked, as `_step`'s cache (its factorization: ``factors``
        if they are one of this shape, else made again from where it was formed)."""
        if tan is None:
            return None
        N = self.model.N
        if not isinstance(tan, tuple) or len(tan) != 7:
            raise RodParameterError("RodState.tangent", type(tan).__name__,
                                    "None or (q_tan, om, eta, age, h, J, solves)")
        q_tan, om, eta, age, h, J, last = tan
        where = "RodState.tangent"
        q_tan = _state_array(f"{where}.q_tan", q_tan, (N,))
        om, eta = _num(f"{where}.om", om), _num(f"{where}.eta", eta)
        h = _num(f"{where}.h", h, 0.0, strict=True)
        for name, v, hi in (("age", age, TANGENT_MAX_AGE), ("solves", last, self.max_iter)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 0 <= v <= hi:
                raise RodParameterError(f"{where}.{name}", v, f"an integer in [0, {hi}]")
        if J is not None:
            J = _state_array(f"{where}.J", J, (2, 2))
        lu = piv = None
        if factors is not None and len(factors) == 2:  # in-process: the pivots checked, then used
            lu, piv = (np.asarray(x) for x in factors)
            M = N - 3
            j = np.arange(M)
            if (lu.shape == (BAND_ROWS, M) and lu.dtype == np.float64 and piv.shape == (M,)
                    and piv.dtype == np.int32 and np.all((piv >= j) & (piv <= np.minimum(j + KL, M - 1)))):
                lu, piv = np.array(lu, order="F"), piv.copy()
            else:
                lu = piv = None
        if lu is None:
            lu, piv = self._factor_tangent(q_tan, om, eta, h, J)
        return [lu, piv, eta, int(age), h, J, int(last), q_tan, om]

    def _newton_coefs(self, h: float) -> tuple[float, float, float]:
        """(c_q, c_v, c_a) of a step of h (s): d aux/dq, d v/dq, d q̈/dq."""
        am, af, beta, gamma = self._coef
        cq = 1.0 / (beta * (h * h))
        cv = gamma / (beta * h)
        return cq, cv, (1.0 - am) / (1.0 - af) * cq

    def _factor_tangent(self, q_tan, om: float, eta: float, h: float, J) -> tuple[np.ndarray, np.ndarray]:
        """The effective tangent `_step` forms at q_tan for a step of h, factored:
        (lu (16, N − 3), piv (N − 3,) int32, 0-based), the same bits as `_step`'s."""
        m = self.model
        N = m.N
        where = "RodState.tangent"
        try:
            _, cv, ca = self._newton_coefs(h)
        except ZeroDivisionError:
            raise RodParameterError(f"{where}.h", h, "a step (s) whose 1/h² is finite") from None
        # each scalar's term of the tangent finite, or that entry is named
        for name, value, term in (("h", h, ca * cv), ("eta", eta, ca + eta * cv), ("om", om, eta * om),
                                  ("J", J, 0.0 if J is None else ca * float(np.abs(J).max()))):
            if not math.isfinite(term):
                raise RodParameterError(f"{where}.{name}", value, "a value whose term of the tangent is finite")
        if m._kc is not None:
            lu = np.empty((N - 3, BAND_ROWS))
            piv = np.empty(N - 3, dtype=np.int32)
            Jv = np.zeros(4) if J is None else np.ascontiguousarray(J, dtype=float).ravel()
            info = m._cmod.factor(m._kc, np.ascontiguousarray(q_tan, dtype=float), self._mass_band, self._MG_band,
                                  np.array([ca, cv, eta, om, J is not None], dtype=float), Jv, lu, piv)
            lu = lu.T
        else:
            from scipy.linalg import lapack

            K = self._effective_tangent(m._kin(q_tan), ca, cv, eta, om, J)
            lu, piv, info = lapack.dgbtrf(np.asfortranarray(K[:, 3:]), KL, KU, overwrite_ab=1)
            piv = piv.astype(np.int32, copy=False)
        if info != 0 or not np.all(np.isfinite(lu)):
            if J is not None:  # the tip Jacobian's term alone can make it singular: name J then
                try:
                    self._factor_tangent(q_tan, om, eta, h, None)
                except RodParameterError:
                    pass
                else:
                    raise RodParameterError(f"{where}.J", J, "a tip Jacobian that leaves the tangent regular")
            raise RodParameterError(f"{where}.q_tan", "a point where the tangent is singular or not finite",
                                    "where a regular tangent was formed")
        return lu, piv

    def tip(self) -> TipSample:
        """Tip kinematics now."""
        return TipSample(self._t, self.model.X[-1] + self._q[-3:-1], self._v[-3:-1].copy(), self._a[-3:-1].copy())

    def node_positions(self) -> np.ndarray:
        """Deformed node positions (n+1, 2), m."""
        return self.model.positions(self._q)

    def node_rotations(self) -> np.ndarray:
        """Absolute cross-section angle of each node (n+1,), rad from +x."""
        return self.model.phi0[0] + self._q[2::3]

    def energies(self) -> tuple[float, float, float]:
        """(kinetic, strain, gravitational potential) energy now, J (tip mass included)."""
        Mv = np.zeros(self._v.size)
        csr_matvec_add(self._M, self._M.data, self._v, Mv)
        kin = 0.5 * float(self._v @ Mv)
        eps, gam, kap = self.model.strains(self._q)
        hEA, hGA, hEI = self._half_stiff
        strain = float(hEA @ (eps * eps)) + float(hGA @ (gam * gam)) + float(hEI @ (kap * kap))
        pot = -float(self._f_grav @ self._q)
        return kin, strain, pot

    # -------------------------------------------------------------- energy books
    def _damping_force(self, q: np.ndarray, v: np.ndarray, eta: float, Om: float) -> np.ndarray:
        """f_d = ηM(q̇ − Ω v_rig(q)) (relative) or ηM q̇ (absolute), (N,) N; Ω rad/s the
        butt's FE rotation rate."""
        return self._damping(q, v, eta, Om)[0]

    def _damping(self, q: np.ndarray, v: np.ndarray, eta: float, Om: float) -> tuple[np.ndarray, float]:
        """(f_d, Ω v_rig(q)·f_d W) — see `_damping_force`."""
        if not eta:
            return self._zeroN, 0.0
        vr = None
        if Om and self._relative:
            vr = self._vr0.copy()  # v_rig(q) = v_rig(0) + (−w, u, 0) per node
            vr[0::3] -= q[1::3]
            vr[1::3] += q[0::3]
            x = v - Om * vr
        else:
            x = v
        y = np.zeros(q.size)
        csr_matvec_add(self._M, self._M.data, x, y)
        y *= eta
        return y, (0.0 if vr is None else Om * float(vr @ y))

    def _butt_reaction(self, q: np.ndarray, a: np.ndarray, fd: np.ndarray) -> float:
        """The reaction moment (N·m) at the butt's prescribed rotation: row 2 of
        M q̈ + f_d + f_int − f_grav (element 0's internal force only)."""
        phi0, dX, dY, iL, EA, GA, EIL, hL, m2, m5, g2 = self._e0
        u0, w0, t0, u1, w1, t1 = q[:6].tolist()
        om = phi0 + 0.5 * (t0 + t1)
        c, s = math.cos(om), math.sin(om)
        dx, dy = dX + u1 - u0, dY + w1 - w0
        e1 = (dx * c + dy * s) * iL
        gam = (dy * c - dx * s) * iL
        f_int2 = -EIL * (t1 - t0) + hL * (EA * (e1 - 1.0) * gam - GA * gam * e1)
        return m2 * float(a[2]) + m5 * float(a[5]) + float(fd[2]) + f_int2 - g2

    def _enforced(self, q: np.ndarray, v: np.ndarray, a: np.ndarray, eta: float, Om: float):
        """(f_d (N,) N, butt reaction N·m, Ω v_rig(q)·f_d W: minus the frame's power) as the equation
        enforces them at the state (q, v, a); Om: the damping's reference rate (0: absolute)."""
        fd, frame = self._damping(q, v, eta, Om)
        return fd, self._butt_reaction(q, a, fd), frame

    def _refresh_prev(self) -> None:
        """The forces the equation enforces now (from the state; bit-identical on restore)."""
        _, w, _ = self._drive(self._t)
        self._prev = self._enforced(self._q, self._v, self._a, self._eta(self._t),
                                    -w if self._relative else 0.0)

    def _start_books(self) -> None:
        """Open the books now: works 0, e0 = the energy now, no tip load."""
        self._books = np.zeros(BOOKS)
        self._books[4] = sum(self.energies())
        self._refresh_prev()

    def _book_step(self, q0: np.ndarray, h: float, eta: float, Om: float, f_tip: np.ndarray) -> None:
        """Add the step (h s) from q0 to the current state: Δq·(f_n + f_{n+1})/2 of each
        force; the damping's work split into the frame's (trapezoid of its power) and the
        dissipation (the rest)."""
        dq = self._q - q0
        fd, R, frame = new = self._enforced(self._q, self._v, self._a, eta, Om)
        fd0, R0, frame0 = self._prev
        b = self._books
        w_frame = -0.5 * h * (frame0 + frame)
        b[0] += 0.5 * dq[2] * (R0 + R)
        b[1] += w_frame
        if fd0 is not self._zeroN or fd is not self._zeroN:
            b[2] += 0.5 * (float(dq @ fd0) + float(dq @ fd)) + w_frame
        b[3] -= 0.5 * float(dq[-3:-1] @ (b[5:7] + f_tip))
        b[5:7] = f_tip
        self._prev = new

    def energy_books(self) -> RodEnergy:
        """The energy books now (`RodEnergy`), since the last `reset`."""
        kin, strain, pot = self.energies()
        b = self._books
        return RodEnergy(self._t, kin, strain, pot, float(b[4]), float(b[0] + b[1]), float(b[1]),
                         float(b[2]), float(b[3]))

    def advance(self, t_end: float, n_sub: int | None = None, load: TipLoad | None = None) -> list[TipSample]:
        """Advance from t to t_end in n_sub equal steps (default: ceil((t_end − t)/dt)).

        load: the line's pull over the window (None: none). Returns n_sub + 1 tip
        samples, the first at the start. On NewtonDivergence the state is left as it
        was before the call.
        """
        t_end = _num("t_end", t_end)
        if t_end <= self._t:
            raise RodParameterError("t_end", t_end, f"> t = {self._t}")
        if n_sub is None:
            n_sub = max(1, math.ceil((t_end - self._t) / self.dt - 1e-9))
        if isinstance(n_sub, bool) or not isinstance(n_sub, (int, np.integer)) or n_sub < 1:
            raise RodParameterError("n_sub", n_sub, "an integer >= 1")
        if load is not None and not isinstance(load, TipLoad):
            raise RodParameterError("load", type(load).__name__, "a TipLoad or None")
        saved = self.checkpoint()
        self._coef = self.integrator.coefficients()
        t_start = self._t
        h = (t_end - t_start) / n_sub
        samples = [self.tip()]
        iters = 0
        try:
            for k in range(1, n_sub + 1):
                t_new = t_end if k == n_sub else t_start + (t_end - t_start) * k / n_sub
                iters += self._interval(t_new, h, load)
                samples.append(self.tip())
        except NewtonDivergence:
            self.restore(saved)
            raise
        self.last_newton_iterations = iters
        return samples

    # -------------------------------------------------------------- one step
    def _interval(self, t1: float, h: float, load: TipLoad | None) -> int:
        """One sample interval of length h ending at t1, cut into 2, 4, … 2^max_step_cuts
        equal steps when Newton fails; returns the linear solves spent."""
        t0 = self._t
        snap = (self._t, self._S, self._steps, None if self._lu is None else list(self._lu),
                self._books.copy(), self._prev)
        spent = 0
        last: NewtonDivergence | None = None
        for cut in range(self.max_step_cuts + 1):
            pieces = 1 << cut
            try:
                for j in range(1, pieces + 1):
                    tj = t1 if j == pieces else t0 + (t1 - t0) * j / pieces
                    spent += self._step(tj, h / pieces, load)
                return spent
            except NewtonDivergence as e:
                spent += e.iterations
                last = e
                self._t, S, self._steps, lu, books, self._prev = snap
                self._books = books.copy()
                self._set_state(S)
                self._lu = None if lu is None else list(lu)
        assert last is not None
        what = f"also with the step cut into {1 << self.max_step_cuts}" if self.max_step_cuts else ""
        raise NewtonDivergence(snap[2] + 1, t1, spent, last.residual, what)

    def _residual(self, q, kin, a, v, Om: float, eta: float, f_base, J) -> np.ndarray:
        """Y = f_grav + f_tip(a) − M a − ηM(v − Ω v_rig(q)) − f_int(q), (N,) N."""
        m = self.model
        N = m.N
        r = self._f_grav - m._force(kin)
        csr_matvec_add(self._M, self._negM, a, r)  # r −= M a
        if eta:
            # − ηM (v − Ω v_rig(q)) with v_rig(q) = G q + c0 (linear in q)
            csr_matvec_add(self._M, self._negM * eta, v, r)
            if Om:
                c = eta * Om
                csr_matvec_add(self._MGs, self._MGs.data * c, q, r)
                r += c * self._Mc0
        if f_base is not None:
            r[-3:-1] += f_base if J is None else f_base + J @ a[-3:-1]
        return r

    def _effective_tangent(self, kin, ca: float, cv: float, eta: float, Om: float, J) -> np.ndarray:
        """−dY/dq for q̈ = ca·q + …, q̇ = cv·q + … (band storage (16, N))."""
        K = self.model._tangent(kin)
        K += (ca + eta * cv) * self._mass_band
        if eta and Om:
            K -= (eta * Om) * self._MG_band
        if J is not None:
            N = self.model.N
            for i in range(2):  # −∂f_tip/∂q = −J ca on the tip (u, w) block
                for j in range(2):
                    K[DIAG + i - j, N - 3 + j] -= ca * J[i, j]
        return K

    def _newton_compiled(self, P, h, cache, ca, cv, eta, Om, J, f_base):
        """`_step`'s Newton loop by the C kernel: P's rows q, v, a updated in place; returns
        (ok, iterations, residual norm, linear solves, the tangent cache as `_step` keeps it)."""
        m = self.model
        N = m.N
        sc = np.array([ca, cv, eta, Om, self.tol, self._grav_ref, m.force_floor, self._dq_tol, self.max_iter,
                       MAX_BACKTRACKS, TANGENT_RATIO, f_base is not None, J is not None, 0.0])
        Jv = np.zeros(4) if J is None else np.ascontiguousarray(J, dtype=float).ravel()
        fb = np.zeros(2) if f_base is None else np.ascontiguousarray(f_base, dtype=float)
        lu_new = np.empty((N - 3, BAND_ROWS))  # (the transpose of LAPACK's Fortran (16, N − 3) band)
        piv_new = np.empty(N - 3, dtype=np.int32)
        lu_old = piv_old = None
        if cache is not None:
            lu_old = np.ascontiguousarray(cache[0].T)
            piv_old = np.ascontiguousarray(cache[1], dtype=np.int32)
        hist = np.empty(self.max_iter + 2)
        q_tan = np.empty(N)
        ok, it, r_norm, solves, nh, reformed = m._cmod.newton(
            m._kc, P, self._mass_band, self._MG_band, self._f_grav, self._Mc0, sc, Jv, fb, lu_old, piv_old,
            lu_new, piv_new, hist, q_tan)
        self.last_residuals = hist[:nh].tolist()
        if reformed:
            cache = [lu_new.T, piv_new, eta, 0, h, None if J is None else J.copy(), 0, q_tan, Om]
        return bool(ok), it, r_norm, solves, cache

    def _step(self, t1: float, h: float, load: TipLoad | None) -> int:
        """One step to t1 (s) of size h (s); returns the number of linear solves.

        Newton–Raphson with a backtracking line search. The factorized effective
        tangent is kept from step to step and re-formed when an iteration reduces
        the residual by less than 1/TANGENT_RATIO, when η, h or the tip Jacobian
        change, after a step that needed more than two solves, or after
        TANGENT_MAX_AGE steps. The factorization is part of `RodState`, so a restore
        replays bit-identically.
        """
        m = self.model
        am, af, beta, gamma = self._coef
        hh = h * h
        cq, cv, ca = self._newton_coefs(h)  # d aux / dq, d v / dq, d q̈ / dq
        # rows: q predicted (aux_{n+1} = aux_n), its v and true a, and q̂ (q at aux_{n+1} = 0)
        C = np.array([[1.0, h, 0.0, 0.5 * hh],
                      [0.0, 1.0, 0.0, h],
                      [0.0, 0.0, -af / (1.0 - af), 1.0 / (1.0 - af)],
                      [1.0, h, 0.0, hh * (0.5 - beta)]])
        P = C @ self._S
        q, v, a, q_hat = P
        d_qva = np.array([[1.0], [cv], [ca]])

        th, w, acc = self._drive(t1)
        Om, Omd = -w, -acc
        Om_d = Om if self._relative else 0.0  # the damping's reference rotation rate
        eta = self._eta(t1)
        J = None if load is None else load.jacobian
        f_base = None
        if load is not None:
            wl = load._w(t1)
            f_base = (1.0 - wl) * load.force0 + wl * load.force1
            if J is not None:
                f_base = f_base - J @ ((1.0 - wl) * load.acc0 + wl * load.acc1)
        q[0] = q[1] = 0.0
        q[2] = -(th - self.theta0)
        v[0] = v[1] = 0.0
        v[2] = Om
        a[0] = a[1] = 0.0
        a[2] = Omd

        N = m.N
        cache = self._lu
        if cache is not None and (
            cache[2] != eta or cache[3] >= TANGENT_MAX_AGE or abs(cache[4] - h) > 1e-9 * h
            or cache[6] > 2  # the last step was hard: do not start this one on an old tangent
            or (J is None) != (cache[5] is None) or (J is not None and not np.array_equal(J, cache[5]))
        ):
            cache = None
        if m._kc is not None:  # the same loop in C (_beam_c.newton)
            ok, it, r_norm, solves, cache = self._newton_compiled(P, h, cache, ca, cv, eta, Om_d, J, f_base)
        else:
            from scipy.linalg import lapack  # the numpy reference only (scipy.linalg costs start-up)

            r_prev = math.inf
            solves = 0
            thresh = 0.0
            it = 0
            hist = self.last_residuals = []
            backtracks = 0
            dq = None
            ok = False
            fresh = False
            while True:
                kin = m._kin(q)
                r = self._residual(q, kin, a, v, Om_d, eta, f_base, J)
                rf = r[3:]
                r_norm = float(np.abs(rf).max())
                hist.append(r_norm)
                if it and not r_norm < r_prev and backtracks < MAX_BACKTRACKS and math.isfinite(r_prev):
                    # the full Newton correction made things worse: take half of it
                    backtracks += 1
                    dq *= 0.5
                    P[:3, 3:] -= d_qva * dq
                    it += 1
                    if it >= self.max_iter:
                        break
                    continue
                if it == 0:
                    inert = np.zeros(N)
                    csr_matvec_add(self._M, self._M.data, a, inert)
                    ref = max(float(np.abs(inert[3:]).max()), self._grav_ref,
                              0.0 if f_base is None else float(np.abs(f_base).max()))
                    thresh = self.tol * ref + m.force_floor
                if not math.isfinite(r_norm) or it == self.max_iter:
                    break
                if r_norm <= thresh:
                    ok = True
                    break
                if cache is None or (r_norm > TANGENT_RATIO * r_prev and not fresh):
                    K = self._effective_tangent(kin, ca, cv, eta, Om_d, J)
                    lu, piv, info = lapack.dgbtrf(np.asfortranarray(K[:, 3:]), KL, KU, overwrite_ab=1)
                    if info != 0:
                        r_norm = math.inf
                        break
                    cache = [lu, piv, eta, 0, h, None if J is None else J.copy(), 0, q.copy(), Om_d]
                    fresh = True
                else:
                    fresh = False  # used once: may be re-formed at the next iterate
                dq, info = lapack.dgbtrs(cache[0], KL, KU, rf, cache[1])
                solves += 1
                P[:3, 3:] += d_qva * dq
                r_prev = r_norm
                it += 1
                dq_max = float(np.abs(dq).max())
                if not math.isfinite(dq_max):
                    r_norm = math.inf
                    break
                # converged on the correction: the next one would be far smaller
                if dq_max <= self._dq_tol:
                    ok = True
                    break
        if not ok:
            self._lu = None
            raise NewtonDivergence(self._steps + 1, t1, it, r_norm)
        if cache is not None:
            cache[3] += 1
            cache[6] = solves
        self._lu = cache
        q_hat -= q
        q_hat *= -cq  # now aux_{n+1} = (q − q̂)/(β h²)
        q0 = self._q
        self._S = P
        self._q, self._v, self._a, self._aux = P
        self._t = t1
        self._steps += 1
        if f_base is None:
            f_tip = _ZERO2
        else:
            f_tip = f_base if J is None else f_base + J @ a[-3:-1]
        self._book_step(q0, h, eta, Om_d, f_tip)
        return solves
