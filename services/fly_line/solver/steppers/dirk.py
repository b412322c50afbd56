"""The diagonally implicit Runge–Kutta steppers of the line (SDIRK2, SDIRK3, the implicit
midpoint rule): fixed steps of dt with a modified Newton iteration per stage, a step
halved when it does not converge. The numpy reference (`Dirk._try`) and the compiled
step and window (`_chain_c.dirk_step`, `dirk_window`) side by side."""
from __future__ import annotations

import math
from typing import Tuple

import numpy as np

from ..errors import LineError, NonFiniteState, SingularSystem
from ..lapack import lapack
from ..params import LineState
from ..tip import TipMotion, TipTrajectory
from .grid import bad_element, breakpoints, right_of, sample, step_ends
from .protocol import LineSystem

#: Diagonally implicit Runge–Kutta tableaux (A, b, c): Alexander's L-stable SDIRK2 and
#: SDIRK3 (stiffly accurate, orders 2 and 3) and the implicit midpoint rule (A-stable,
#: symmetric, order 2).
_G2 = 1.0 - 1.0 / math.sqrt(2.0)
_G3 = 0.43586652150845899942
_B31 = -(6.0 * _G3**2 - 16.0 * _G3 + 1.0) / 4.0
_B32 = (6.0 * _G3**2 - 20.0 * _G3 + 5.0) / 4.0
TABLEAUX = {
    "sdirk2": (((_G2,), (1.0 - _G2, _G2)), (1.0 - _G2, _G2), (_G2, 1.0)),
    "sdirk3": (((_G3,), (0.5 * (1.0 + _G3) - _G3, _G3), (_B31, _B32, _G3)), (_B31, _B32, _G3),
               (_G3, 0.5 * (1.0 + _G3), 1.0)),
    "midpoint": (((0.5,),), (1.0,), (0.5,)),
}


#: The last resort (`Dirk._rescue`): its iteration cap in multiples of newton_max_iter,
#: and the halvings it may go on to (6 without it).
RESCUE_ITER = 4
RESCUE_DEPTH = 12


class Dirk:
    """Steps of ``dt`` (s) with the tableau ``integrator`` (a key of `TABLEAUX`); each stage
    by Newton to ``newton_tol`` rad in at most ``newton_max_iter`` iterations, with the
    ``newton_matrix`` "bending" or "full" (see `FlyLine`)."""

    def __init__(self, integrator: str, dt: float, newton_tol: float, newton_max_iter: int,
                 newton_matrix: str) -> None:
        self.integrator = integrator
        self.dt = dt
        self.newton_tol = newton_tol
        self.newton_max_iter = newton_max_iter
        self.newton_matrix = newton_matrix
        self.rescue = True  # False: a step failing after 6 halvings raises, as before `_rescue`
        self._tab = _tableau(integrator)  # the C kernels' form, made once
        self._kept: set[tuple[float, float]] = set()  # (t, h) s of the steps halved in `_window`
        self._window: tuple[float, float] | None = None  # (t0, t_end) s of the window advanced last

    def begin(self, t0: float, t_end: float) -> None:
        """Advancing from t0 to t_end (s): a window advanced again from its start (a coupling
        iteration, restored) keeps the halvings an earlier pass needed, so every pass takes
        the same steps or finer ones. Otherwise whether a step is halved (its Newton
        converging at h or not) could differ between nearly equal tip inputs: the force
        would jump by the step's truncation error and the implicit coupling's fixed point
        could not be resolved below it (docs/README-coupling.md, "A halving kept for the
        window"). A new window forgets them."""
        if self._window != (t0, t_end):
            self._window = (t0, t_end)
            self._kept.clear()

    def forget(self) -> None:
        """Forget the kept halvings: the next window, even the same one, decides afresh (a
        state imported from outside is a new start, not a coupling iteration's restore)."""
        self._window = None
        self._kept.clear()

    def advance(self, line: LineSystem, state: LineState, t_end: float, tip: TipMotion, on_step=None) -> LineState:
        """Fixed steps of dt (the rk4 grid, split at the tip's breakpoints) with the
        diagonally implicit tableau of ``integrator``; the work integrals by the same
        weights. A stage at time t + c h sees the tip there (c > 0, so a step starting on
        a breakpoint sees its right-hand side). Without ``on_step``, a window that
        `window` can run in C goes there (the same steps, the same numbers)."""
        if on_step is None and self.window_in_c(line, tip):
            return self.window(line, state, t_end, tip)[0]  # `window` calls `begin`
        self.begin(state.t, t_end)
        n = line.n
        y = np.concatenate((state.phi, state.dphi))
        works = np.array([state.work_tip, state.work_air, state.work_bend])
        ends, _ = step_ends(state.t, t_end, self.dt, breakpoints(tip, state.t, t_end))
        line.n_steps += len(ends)
        y, works = self._steps(line, y, works, state.t, ends, tip, on_step)
        return LineState(t_end, y[:n], y[n:], float(works[0]), float(works[1]), float(works[2]))

    def _steps(self, line: LineSystem, y: np.ndarray, works: np.ndarray, t: float, ends: list[float],
               tip: TipMotion, on_step=None) -> Tuple[np.ndarray, np.ndarray]:
        """Step by step from (t, y) through ``ends`` (s), ``on_step(t, phi, dphi)`` after each;
        a step goes on with the last one's Newton matrix and stages (`_try`'s carry)."""
        n = line.n
        carry: dict = {}  # nothing carried into a window's first step
        for t1 in ends:
            y, works = self._step(line, y, works, t, t1 - t, tip, 0, carry)
            t = t1
            if on_step is not None:
                on_step(t1, y[:n], y[n:])
        return y, works

    def window_in_c(self, line: LineSystem, tip: TipMotion) -> bool:
        """A whole implicit window can run in C: compiled kernels, the "bending" Newton
        matrix and a `TipTrajectory` (exactly: a subclass may evaluate otherwise)."""
        return line.kc is not None and self.newton_matrix == "bending" and type(tip) is TipTrajectory

    def window(self, line: LineSystem, state: LineState, t_end: float, tip: "TipTrajectory") -> Tuple[LineState, float]:
        """`advance_peak` in C: the steps of `advance` in one call; a step whose Newton
        iteration fails, and the rest of the window, go on here (halving as `_step`)."""
        n = line.n
        Am, b, c = self._tab
        t = state.t
        self.begin(t, t_end)
        ends, _ = step_ends(t, t_end, self.dt, breakpoints(tip, t, t_end))
        line.n_steps += len(ends)
        S, E = np.array([t, *ends[:-1]]), np.array(ends)
        y = np.concatenate((state.phi, state.dphi))
        works = np.array([state.work_tip, state.work_air, state.work_bend])
        # C runs the steps before the first one halved in an earlier pass (`begin`)
        m = next((j for j in range(len(ends)) if (S[j], E[j] - S[j]) in self._kept), len(ends))
        status, k, peak = 1, 0, 0.0
        if m > 0:
            status, k, its, peak, t_bad = line.cmod.dirk_window(
                line.kc, y, works, S[:m], E[:m], np.ascontiguousarray(tip._t, dtype=float),
                np.ascontiguousarray(tip._c, dtype=float), tip._tol, Am, b, c,
                self.newton_tol, self.newton_max_iter)
            line.n_newton += its
            if status == 3:
                tip(t_bad)  # raises TipRangeError naming the time
            if status == 0 and m < len(ends):
                status, k = 1, m
        if status in (1, 2, 4):  # the failed step and the rest of the window as `advance` does them
            # (it halves the step, or names the element and time where it failed)
            tracker = FlyPeak(line, tip, peak)
            y, works = self._steps(line, y, works, float(S[k]), ends[k:], tip, tracker)
            peak = tracker.peak
        return LineState.own(float(t_end), y[:n], y[n:], float(works[0]), float(works[1]), float(works[2])), float(peak)

    def _step(self, line: LineSystem, y: np.ndarray, works: np.ndarray, t: float, h: float, tip: TipMotion,
              depth: int, carry: dict | None = None) -> Tuple[np.ndarray, np.ndarray]:
        """One step of h from (t, y): (y, works); halves itself if a stage's Newton
        iteration fails (compiled or not, alike). A step that fails with a ``carry`` is
        taken afresh first, its iterations not counted (as `window`'s)."""
        if (t, h) in self._kept:  # halved in an earlier pass over this window (`begin`)
            if carry:
                carry.clear()  # as after a failed try: the halves start afresh
            return self._halve(line, y, works, t, h, tip, depth)
        compiled = line.kc is not None and self.newton_matrix == "bending"
        n0 = line.n_newton
        out = (self._step_compiled(line, y, works, t, h, tip, carry) if compiled
               else self._try(line, y, works, t, h, tip, carry=carry))
        if out is not None:
            return out
        if carry:
            line.n_newton = n0
            carry.clear()
            return self._step(line, y, works, t, h, tip, depth, carry)
        n = line.n
        finite = bool(np.isfinite(y).all())
        if depth >= 6 and finite:
            out = self._rescue(line, y, works, t, h, tip)
            if out is not None:
                return out
        if depth >= (RESCUE_DEPTH if self.rescue else 6) or not finite:
            Y = self._try(line, y, works, t, h, tip, failed_stage=True)
            if Y is not None and not np.isfinite(Y).all():
                raise NonFiniteState(t + h, bad_element(Y[:n], Y[n:], y[n:]),
                                     "implicit stage became non-finite")
            also = ", nor with the full Newton matrix" if self.rescue else ""
            raise LineError(f"implicit integrator ({self.integrator}): Newton did not converge at "
                            f"t = {t:.6g} s after halving the step {depth} times (h = {h:.3g} s){also}; "
                            "raise newton_max_iter or reduce dt")
        line.n_halved += 1
        self._kept.add((t, h))
        return self._halve(line, y, works, t, h, tip, depth)

    def _halve(self, line: LineSystem, y: np.ndarray, works: np.ndarray, t: float, h: float, tip: TipMotion,
               depth: int) -> Tuple[np.ndarray, np.ndarray]:
        """The step of h (s) from (t, y) as two of h/2: (y, works)."""
        y, works = self._step(line, y, works, t, 0.5 * h, tip, depth + 1)
        return self._step(line, y, works, t + 0.5 * h, 0.5 * h, tip, depth + 1)

    def _rescue(self, line: LineSystem, y: np.ndarray, works: np.ndarray, t: float, h: float, tip: TipMotion):
        """The last resort of a step of h (s) that failed after 6 or more halvings: the
        same stages to the same ``newton_tol`` by `_try` with the "full" Newton matrix and
        `RESCUE_ITER` × ``newton_max_iter`` iterations: (y, works), counted in
        ``line.n_rescued``, or None (`_step` then halves on, to `RESCUE_DEPTH`). A step
        that runs without it never comes here, so it changes no cast that ran before
        (the halvings refine the step; more iterations everywhere would not)."""
        if not self.rescue:
            return None
        out = self._try(line, y, works, t, h, tip, full=True, itmax=RESCUE_ITER * self.newton_max_iter)
        if out is not None:
            line.n_rescued += 1
        return out

    def _try(self, line: LineSystem, y: np.ndarray, works: np.ndarray, t: float, h: float, tip: TipMotion,
             failed_stage: bool = False, carry: dict | None = None, full: bool = False,
             itmax: int | None = None):
        """One step of h (the numpy reference): (y, works), or None when a stage's Newton
        iteration fails (``failed_stage``: then the failing stage's last iterate Y
        instead, None if every stage converged). ``carry`` (newton_matrix "bending"):
        what the window's last step left, filled by this one on success: its Newton
        matrix, reused while h is its h to 1e-9, and its stage derivatives, from which
        the stage values are predicted (stage 0: the last one; stage i: the line through
        that and stage i − 1's, at t + c_i h); the iteration stops at the same residual.
        `_chain_c.dirk_one` does the same. ``full``: the "full" Newton matrix whatever
        ``newton_matrix``; ``itmax``: the iteration cap instead of ``newton_max_iter``."""
        A, b, c = TABLEAUX[self.integrator]
        n = line.n
        g = A[0][0] * h  # hγ, the same on every stage's diagonal
        z = np.exp(1j * y[:n])
        cf = lu = k0 = None
        full = full or self.newton_matrix == "full"
        if full or failed_stage:
            carry = None
        kp = None
        if carry:
            kp, hp, hf = carry["ks"], carry["h"], carry["hf"]
            cr = [sum(row) for row in A]  # c_i as dirk_one sums them
        if full:
            v0, a0 = sample(tip, right_of(tip, t))
            try:
                k0 = line.deriv(y, a0, v0)[0]
            except SingularSystem:
                raise NonFiniteState(t, bad_element(y[:n], y[n:]), "implicit step start") from None
            M, Kp, Kw = line.linearization(y[:n], y[n:], k0[n:], a0)
            # Newton matrix (M − hγ K_φ̇ − (hγ)² K_φ) for δφ̇, δφ = r_φ + hγ δφ̇
            from scipy.linalg import lu_factor, lu_solve

            lu = lu_factor(M - g * Kw - (g * g) * Kp, check_finite=False)
        elif carry and abs(hf - h) <= 1e-9 * h:
            M, cf = carry["M"], carry["cf"]
        else:
            M, hf = line.mass_matrix(z.real, z.imag), h
            if line.bending:  # Newton matrix (M + hγ C + (hγ)² K) for δφ̇, δφ = r_φ + hγ δφ̇
                cf, info = lapack().dpotrf(M + line.newton_bending(g), lower=0, clean=0, overwrite_a=0)
                if info != 0:
                    raise NonFiniteState(t + h, bad_element(y[:n], y[n:]), "Newton matrix singular")
        ks: list[np.ndarray] = []
        pw: list[tuple[float, float, float]] = []
        tol, itmax = self.newton_tol, self.newton_max_iter if itmax is None else itmax
        for i in range(len(c)):
            v, a = sample(tip, t + c[i] * h)
            base = y.copy()
            for j in range(i):
                base += (A[i][j] * h) * ks[j]
            if ks and kp is not None:
                rr = (cr[i] - cr[i - 1]) * h / (cr[i - 1] * h + (1.0 - cr[-1]) * hp)
                Y = base + g * (ks[-1] + rr * (ks[-1] - kp[-1]))
            elif ks:
                Y = base + g * ks[-1]
            elif kp is not None:
                Y = y + g * kp[-1]
            elif k0 is not None:
                Y = y + g * k0
            else:  # the angles move on with their rates; the rates start unchanged
                Y = y.copy()
                Y[:n] += g * y[n:]
            failed = False
            for it in range(itmax + 1):
                try:
                    F, f0, pa, pb = line.deriv(Y, a, v)
                except SingularSystem:
                    failed = True
                    break
                r = base + g * F - Y
                e1, e2 = float(np.abs(r[:n]).max()), h * float(np.abs(r[n:]).max())
                err = max(e1, e2) if math.isfinite(e1 + e2) else math.inf  # max() would drop a NaN e2
                if not math.isfinite(err) or it == itmax and err > tol:
                    failed = True
                    break
                if err <= tol:
                    break
                r1, r2 = r[:n], r[n:]
                if lu is not None:
                    dw = lu_solve(lu, M @ r2 + g * (Kp @ r1), check_finite=False)
                elif cf is None:
                    dw = r2
                else:
                    dw, _ = lapack().dpotrs(cf, M @ r2 - g * (line.stiffness @ r1), lower=0)
                Y[:n] += r1 + g * dw
                Y[n:] += dw
                if not failed_stage:
                    line.n_newton += 1
            if failed:
                return Y if failed_stage else None
            ks.append(F)
            pw.append(((f0 * v.conjugate()).real, pa, pb))
        if failed_stage:
            return None
        y_new = y.copy()
        w_new = works.copy()
        for i in range(len(c)):
            y_new += (b[i] * h) * ks[i]
            w_new += (b[i] * h) * np.array(pw[i])
        if not np.isfinite(y_new).all():
            raise NonFiniteState(t + h, bad_element(y_new[:n], y_new[n:], y[n:]), "implicit step")
        if carry is not None:
            carry.update(ks=ks, h=h, hf=hf, M=M, cf=cf)
        return y_new, w_new

    def _step_compiled(self, line: LineSystem, y: np.ndarray, works: np.ndarray, t: float, h: float, tip: TipMotion,
                       carry: dict | None = None):
        """`_try` (newton_matrix "bending") by `_chain_c.dirk_step`: (y, works) after
        the step, or None if a stage's Newton iteration failed; ``carry`` as there (its
        contents kept in C: here only whether there are any)."""
        n = line.n
        Am, b, c = self._tab
        s = len(c)
        tv, ta = np.empty((s, 2)), np.empty((s, 2))
        for i in range(s):
            v, a = sample(tip, t + c[i] * h)
            tv[i], ta[i] = (v.real, v.imag), (a.real, a.imag)
        y_out, w_out = np.empty(2 * n), np.empty(3)
        status, its = line.cmod.dirk_step(line.kc, np.ascontiguousarray(y, dtype=float),
                                          np.ascontiguousarray(works, dtype=float), h, Am, b,
                                          tv, ta, self.newton_tol, self.newton_max_iter,
                                          y_out, w_out, bool(carry))
        line.n_newton += its
        if status == 2:
            raise NonFiniteState(t + h, bad_element(y[:n], y[n:]), "Newton matrix singular")
        if status == 1:
            return None
        if not np.isfinite(y_out).all():
            raise NonFiniteState(t + h, bad_element(y_out[:n], y_out[n:], y[n:]), "implicit step")
        if carry is not None:
            carry["in_c"] = True
        return y_out, w_out


def _tableau(integrator: str) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The implicit ``integrator``'s tableau for the C kernels: A (s, s) (zeros above
    the diagonal), b (s,), c (s,)."""
    A, b, c = TABLEAUX[integrator]
    Am = np.zeros((len(c), len(c)))
    for i, row in enumerate(A):
        Am[i, :len(row)] = row
    return Am, np.array(b, float), np.array(c, float)


class FlyPeak:
    """An ``on_step`` callback: ``peak``, the largest fly speed (m/s) at the step ends
    (from ``start``), the tip's velocity from ``tip``."""

    def __init__(self, line: LineSystem, tip: TipMotion, start: float = 0.0) -> None:
        self.line, self.tip, self.peak = line, tip, float(start)

    def __call__(self, t: float, phi: np.ndarray, dphi: np.ndarray) -> None:
        self.peak = max(self.peak, self.line.fly_speed(LineState(t, phi, dphi), self.tip(t)[1]))
