"""The fly line as callers use it: `FlyLine`, the line model (`model`, `equations`) with
the stepper its ``integrator`` names (`steppers`: RK4, the DIRK family, adaptive).
"""
from __future__ import annotations

import math
from typing import Callable, Tuple

import numpy as np

from .errors import LineParameterError, NonFiniteState
from .model import LineModel
from .params import LineParams, LineState
from .steppers.adaptive import Adaptive
from .steppers.dirk import TABLEAUX, Dirk, FlyPeak
from .steppers.grid import bad_element
from .steppers.rk4 import Rk4
from .tip import TipMotion

_INTEGRATORS = ("rk4", "adaptive", *TABLEAUX)
_METHODS = ("auto", "banded", "dense")


class FlyLine(LineModel):
    """Equations of motion, integrators and diagnostics of one line.

    ``integrator``: "rk4" (fixed steps of ``dt`` s, the paper's, last step shortened to
    land on t_end), "adaptive" (scipy ``solve_ivp`` with ``adaptive_method``, RK45 by
    default, error control by ``rtol``/``atol``; ``dt`` is then unused), or an implicit
    one for the stiff (bending) line, fixed steps of ``dt`` like rk4: "sdirk2" (L-stable,
    order 2), "sdirk3" (L-stable, order 3), "midpoint" (A-stable, order 2). Each stage
    is solved by a modified Newton iteration whose matrix keeps the stiff part exactly
    (the chain's mass matrix with the bending springs and dampers, M + hγ C + (hγ)² K,
    factored once per step) and iterates out the rest; it stops when the stage residual
    max(|r_φ|, dt |r_φ̇|) ≤ ``newton_tol`` rad, and a step whose iteration does not
    converge in ``newton_max_iter`` is halved (up to 6 times, then once more
    with the "full" Newton matrix, then LineError).
    ``newton_matrix``: "bending" (default: mass matrix, springs and dampers only, a
    Cholesky per step) or "full" (adds the gravity, tip-acceleration, centripetal and
    inertial-coupling derivatives, see `linearization`; an LU per step and one extra
    right-hand side: fewer iterations and halvings, more cost per step at n ≲ 300).
    ``method``: "auto" | "banded" | "dense" (see `equations`).
    ``tip_tol`` (m/s, rk4 only; None = off): an RK4 step samples the tip at t, t + h/2,
    t + h only, so tip-acceleration content between those (e.g. a rod ringing at its own
    sub-step) drives the chain wrongly, and the line's energy theorem ΔE = W_tip + W_air
    stops closing. If the tip motion has ``knots`` (`TipTrajectory`: its sample times), a
    step whose Simpson quadrature of the tip acceleration, h/6 (a(t) + 4 a(t + h/2) +
    a(t + h)), misses the tip's velocity change by more than ``tip_tol`` is split at the
    knots inside it (one RK4 step per piece, where the tip is a single polynomial).
    An instance keeps small scratch buffers: use one per thread.
    """

    def __init__(
        self,
        params: LineParams,
        *,
        integrator: str = "rk4",
        dt: float = 1e-3,
        rtol: float = 1e-6,
        atol: float = 1e-9,
        method: str = "auto",
        adaptive_method: str = "RK45",
        tip_tol: float | None = None,
        newton_tol: float = 1e-9,
        newton_max_iter: int = 8,
        newton_matrix: str = "bending",
    ) -> None:
        if not isinstance(params, LineParams):
            raise LineParameterError(f"params must be LineParams, got {type(params).__name__}")
        if integrator not in _INTEGRATORS:
            raise LineParameterError(f"integrator must be one of {_INTEGRATORS}, got {integrator!r}")
        if method not in _METHODS:
            raise LineParameterError(f"method must be one of {_METHODS}, got {method!r}")
        checks = (("dt", dt), ("rtol", rtol), ("atol", atol), ("newton_tol", newton_tol))
        if tip_tol is not None:
            checks += (("tip_tol", tip_tol),)
        for name, v in checks:
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise LineParameterError(f"{name} must be a finite number > 0, got {v!r}")
        if isinstance(newton_max_iter, bool) or not isinstance(newton_max_iter, int) or newton_max_iter < 1:
            raise LineParameterError(f"newton_max_iter must be an integer >= 1, got {newton_max_iter!r}")
        if newton_matrix not in ("full", "bending"):
            raise LineParameterError(f"newton_matrix must be 'full' or 'bending', got {newton_matrix!r}")
        if method == "auto":
            method = "banded" if params.rotational_inertia else "dense"
        if method == "banded" and not params.rotational_inertia:
            raise LineParameterError(
                "method='banded' needs params.rotational_inertia=True (got False); use 'dense'"
            )
        self.integrator = integrator
        self.dt = float(dt)
        self.rtol = float(rtol)
        self.atol = float(atol)
        self.adaptive_method = adaptive_method
        self.tip_tol = None if tip_tol is None else float(tip_tol)
        self.newton_tol = float(newton_tol)
        self.newton_max_iter = int(newton_max_iter)
        self.newton_matrix = newton_matrix
        self.n_newton = 0  # Newton iterations of the implicit integrators so far
        self.n_halved = 0  # implicit steps halved because Newton did not converge
        self.n_rescued = 0  # of those at the last halving, steps the full Newton matrix ran (Dirk._rescue)
        self.n_steps = 0  # RK4 steps of dt (or shortened) planned so far, before any split
        self.n_split = 0  # of those, split at the tip's knots (see tip_tol)
        super().__init__(params, method)
        if integrator == "rk4":
            self._stepper = Rk4(self.dt, self.tip_tol)
        elif integrator == "adaptive":
            self._stepper = Adaptive(adaptive_method, self.rtol, self.atol)
        else:
            self._stepper = Dirk(integrator, self.dt, self.newton_tol, self.newton_max_iter, newton_matrix)

    def advance(self, state: LineState, t_end: float, tip: TipMotion,
                on_step: Callable[[float, np.ndarray, np.ndarray], None] | None = None) -> LineState:
        """Integrate from state.t to ``t_end`` (s) with the tip driven by ``tip``; the
        work integrals are carried along. Returns a new state (``state`` is untouched).
        ``on_step(t, phi, dphi)``: called after every step of the implicit integrators
        (sdirk2, sdirk3, midpoint; the others ignore it), e.g. for per-step peaks.

        If ``tip`` has a ``breakpoints`` attribute (times, s, where its acceleration jumps,
        e.g. `RigidRod` at the drive's stop t2), steps are split there and a step that
        starts at one uses the acceleration just after it; otherwise a step straddling a
        jump integrates the tip's power to O(dt) only. Raises NonFiniteState (time and
        element) if the state blows up, e.g. when dt is too long for the chain's fastest
        mode (RK4 at 1 ms: fine for the paper's 30 elements, unstable beyond ~100)."""
        t_end = self._check_advance(state, t_end)
        if t_end == state.t:
            return state
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):  # blow-ups raise NonFiniteState
            return self._stepper.advance(self, state, t_end, tip, on_step)

    def forget_history(self) -> None:
        """Start afresh from the next advance: what the stepper kept of an earlier pass over a
        window (the DIRK family's halvings) is dropped, so the result is the state's alone."""
        forget = getattr(self._stepper, "forget", None)
        if forget is not None:
            forget()

    def _check_advance(self, state: LineState, t_end: float) -> float:
        """``t_end`` as a float; LineParameterError / NonFiniteState for what `advance`
        cannot start from."""
        self._check_state(state)
        t_end = float(t_end)
        if not math.isfinite(t_end) or t_end < state.t:
            raise LineParameterError(f"t_end must be finite and >= state.t = {state.t}, got {t_end}")
        if not (np.isfinite(state.phi).all() and np.isfinite(state.dphi).all()):
            raise NonFiniteState(state.t, bad_element(state.phi, state.dphi), "initial state")
        return t_end

    def advance_peak(self, state: LineState, t_end: float, tip: TipMotion) -> Tuple[LineState, float]:
        """`advance` with the implicit integrators (sdirk2, sdirk3, midpoint), and the
        largest fly speed (m/s) at the steps' ends. With the compiled kernels and a
        `TipTrajectory` tip the whole window runs in C (`Dirk.window`: `_chain_c.dirk_window`),
        else by `advance`'s ``on_step``."""
        if not isinstance(self._stepper, Dirk):
            raise LineParameterError(f"advance_peak needs an implicit integrator, not {self.integrator!r}")
        if self._stepper.window_in_c(self, tip):
            t_end = self._check_advance(state, t_end)
            if t_end > state.t:
                return self._stepper.window(self, state, t_end, tip)
        peak = FlyPeak(self, tip)
        return self.advance(state, t_end, tip, on_step=peak), peak.peak
