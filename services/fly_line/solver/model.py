"""The line model: for a state and the tip's motion, the accelerations, the force on the
rod tip and its Jacobian, the Newton matrix's linearization, hinge tensions, positions,
velocities, energies and powers (the equations themselves: `equations`)."""
from __future__ import annotations

from typing import Tuple

import numpy as np

from .equations import ChainEquations
from .errors import LineError, LineParameterError
from .lapack import lapack
from .outputs import WindowOutputs, window_outputs
from .params import LineState
from .tip import as_complex as _c


def _v(z: complex) -> np.ndarray:
    return np.array([z.real, z.imag])


class LineModel(ChainEquations):
    """What a caller asks of one line at one instant (positions m, velocities m/s,
    accelerations m/s² as (2,) arrays; states `LineState`)."""

    # ------------------------------------------------------------------ public physics
    def _check_state(self, state: LineState) -> None:
        if not isinstance(state, LineState):
            raise LineParameterError(f"state must be LineState, got {type(state).__name__}")
        if state.n != self._n:
            raise LineParameterError(f"state.phi must have n = {self._n} entries, got {state.n}")

    def _eval(self, state: LineState, tip_vel, tip_acc):
        self._check_state(state)
        at, vt = _c(tip_acc), _c(tip_vel)
        self._f_last = None  # set by the numpy banded solve only (not by the C kernel)
        with np.errstate(divide="ignore"):
            out = self._core(state.phi, state.dphi, at, vt)
        # the banded solve's hinge forces, for `hinge_tensions` at the same state and tip
        self._eval_forces = (state, at, vt, self._f_last) if self._f_last is not None else None
        return out

    def accelerations(self, state: LineState, tip_pos, tip_vel, tip_acc) -> np.ndarray:
        """φ̈ (n,) rad/s² for the state and the tip's position (2,) m, velocity (2,) m/s,
        acceleration (2,) m/s²."""
        return self._eval(state, tip_vel, tip_acc)[0]

    def tip_force(self, state: LineState, tip_pos, tip_vel, tip_acc) -> np.ndarray:
        """Force (2,) N of the line ON the rod tip: −(Σ m_k r̈_k − Σ (m_k g⃗ + F_k))."""
        return -_v(self._eval(state, tip_vel, tip_acc)[1])

    def tip_jacobian(self, state: LineState, tip_pos, tip_vel) -> np.ndarray:
        """dF_on_rod/da_tip (2, 2) kg at fixed state: minus the line's apparent mass at
        the tip (symmetric, negative definite, magnitude ≤ total mass)."""
        self._check_state(state)
        if self._kc is not None:
            x = np.empty(4)
            info = self._cmod.tip_solve(self._kc, state.phi, x)
            if info != 0:
                raise LineError(f"hinge-force system not positive definite (info = {info})")
            jac = -x.reshape(2, 2)
            return 0.5 * (jac + jac.T)
        z = np.exp(1j * state.phi)
        if self.method == "banded":
            b = np.zeros((2 * self._nh, 2), order="F")
            b[0, 0] = b[1, 1] = 1.0
            _, x, info = lapack().dpbsv(self._band(z), b, overwrite_ab=1, overwrite_b=1)
            if info != 0:
                raise LineError(f"hinge-force system not positive definite (dpbsv info = {info})")
            jac = -x[:2, :]
        else:
            M = self.mass_matrix(z.real, z.imag)
            G = (self._SL * (1j * z)).view(np.float64).reshape(self._n, 2)  # rows S_j L_j e_j⊥
            jac = -(self._mtot * np.eye(2) - G.T @ np.linalg.solve(M, G))
        return 0.5 * (jac + jac.T)

    def hinge_tensions(self, state: LineState, tip_vel, tip_acc) -> np.ndarray:
        """Tension (N) at each hinge, (n,) — hinge 0 at the rod tip — or (n+1,) with a fly
        (hinge n holds it); negative: compression. Newton on the part of the line beyond
        hinge k: f_k = Σ_{j≥k} (m_j (r̈_j − g⃗) − F_j) (+ the fly's), the force the inner
        part exerts on it; T_k = −f_k·e_k (e_{n−1} for the fly). The numpy banded method
        has the f_k as the unknowns of its solve (taken from there, at no extra solve after
        a `tip_force` at the same state and tip); the dense one and the C kernel (which
        does not return them) sum Newton's law with the accelerations φ̈."""
        self._check_state(state)
        phi, dphi = state.phi, state.dphi
        at, vt = _c(tip_acc), _c(tip_vel)
        if self.method == "banded" and self._kc is None:  # the numpy solve's own unknowns
            hit = self._eval_forces  # (reused after `tip_force` at the same point)
            if hit is None or hit[0] is not state or hit[1] != at or hit[2] != vt:
                self._eval(state, tip_vel, tip_acc)
            f = self._eval_forces[3]
            z = np.exp(phi * 1j)
            if self._fly:
                z = np.append(z, z[-1])
            return -(f * z.conjugate()).real
        with np.errstate(divide="ignore"):
            ddphi = self._core(phi, dphi, at, vt)[0]
            z, hd, vc = self._kin(phi, dphi, vt)
            F = self._air_forces(z, vc)[0] if self._air else self._zeros_c
        dacc = self._L * (ddphi * 1j - dphi * dphi) * z  # hinge k+1's acceleration − hinge k's
        ah = at + np.concatenate(([0j], np.cumsum(dacc)))
        f = np.cumsum((self._m * (ah[:-1] + 0.5 * dacc - self._g) - F)[::-1])[::-1]
        if not self._fly:
            return -(f * z.conjugate()).real
        vf = complex(vc[-1] + hd[-1])
        pf = self._mf * (ah[-1] - self._g) + self._kfly * abs(vf) * vf  # − the fly's drag
        f = np.append(f + pf, pf)
        return -(f * np.append(z, z[-1]).conjugate()).real

    def compressed_fraction(self, state: LineState, tip_vel, tip_acc) -> float:
        """The share (in [0, 1]) of hinges in compression: tension below −1e-9 of the
        line's weight (round-off at a slack end does not count)."""
        return self.compressed_share(self.hinge_tensions(state, tip_vel, tip_acc))

    def compressed_share(self, tensions: np.ndarray) -> float:
        """`compressed_fraction` of given hinge tensions (N)."""
        floor = 1e-9 * self._mtot * max(self.params.g, 1.0)
        return float(np.count_nonzero(tensions < -floor)) / tensions.size

    def window_outputs(self, state: LineState, tip_pos, tip_vel, tip_acc, jacobian: bool = True,
                       tensions: bool = False, nodes: bool = False) -> WindowOutputs:
        """What the adapter sends at a window's end, in one call (`outputs.window_outputs`):
        the tip force, its Jacobian if ``jacobian``, the energies, the first, last and
        fly velocities, the hinge tensions if ``tensions``, the hinge positions if ``nodes``."""
        return window_outputs(self, state, tip_pos, tip_vel, tip_acc, jacobian, tensions, nodes)

    def hinge_positions(self, state: LineState, tip_pos) -> np.ndarray:
        """Hinge positions (n+1, 2) m: node 0 = rod tip, node n = the fly (free end)."""
        self._check_state(state)
        z = np.exp(1j * state.phi) * self._L
        nodes = np.concatenate(([0j], np.cumsum(z))) + _c(tip_pos)
        return nodes.view(np.float64).reshape(-1, 2).copy()

    def element_centres(self, state: LineState, tip_pos) -> np.ndarray:
        """Element centres (n, 2) m."""
        self._check_state(state)
        z = np.exp(1j * state.phi) * self._L
        cen = np.cumsum(z) - 0.5 * z + _c(tip_pos)
        return cen.view(np.float64).reshape(-1, 2).copy()

    def _outputs(self, state: LineState, tip_pos, tip_vel):
        """(kinetic J, potential J, centre velocities (n, 2) m/s, fly velocity (2,) m/s) by
        the C kernel (`_chain_c.outputs`): `energies`, `element_velocities`, `fly_velocity`."""
        vc = np.empty((self._n, 2))
        p, v = _c(tip_pos), _c(tip_vel)
        T, V, fx, fy = self._cmod.outputs(self._kc, state.phi, state.dphi, p.real, p.imag, v.real, v.imag, vc)
        return T, V, vc, np.array([fx, fy])

    def element_velocities(self, state: LineState, tip_vel) -> np.ndarray:
        """Velocities (n, 2) m/s of the element centres."""
        self._check_state(state)
        if self._kc is not None:
            return self._outputs(state, (0.0, 0.0), tip_vel)[2]
        _, _, vc = self._kin(state.phi, state.dphi, _c(tip_vel))
        return vc.view(np.float64).reshape(-1, 2).copy()

    def fly_speed(self, state: LineState, tip_vel) -> float:
        """Speed (m/s) of the free end: |`fly_velocity`|."""
        v = self.fly_velocity(state, tip_vel)
        return float(np.hypot(v[0], v[1]))

    def fly_velocity(self, state: LineState, tip_vel) -> np.ndarray:
        """Velocity (2,) m/s of the free end (node n)."""
        self._check_state(state)
        if self._kc is not None:
            return self._outputs(state, (0.0, 0.0), tip_vel)[3]
        z = np.exp(1j * state.phi)
        return _v(_c(tip_vel) + complex(np.sum(self._L * state.dphi * 1j * z)))

    def energies(self, state: LineState, tip_pos, tip_vel) -> Tuple[float, float]:
        """(kinetic, potential) J; potential Σ m g y_centre, relative to y = 0. Kinetic
        includes the cylinders' own rotation when ``rotational_inertia``."""
        self._check_state(state)
        if self._kc is not None:  # (the banded method: rotational_inertia is on)
            return self._outputs(state, tip_pos, tip_vel)[:2]
        _, _, vc = self._kin(state.phi, state.dphi, _c(tip_vel))
        T = 0.5 * float(self._m @ (vc.real**2 + vc.imag**2)) + 0.5 * float(self._J @ state.dphi**2)
        y = self.element_centres(state, tip_pos)[:, 1]
        if not self._fly:
            return T, float(self.params.g * (self._m @ y))
        vf = self.fly_velocity(state, tip_vel)
        yf = self.hinge_positions(state, tip_pos)[-1, 1]
        return (T + 0.5 * self._mf * float(vf @ vf),
                float(self.params.g * (self._m @ y)) + self.params.g * self._mf * float(yf))

    def bending_energy(self, state: LineState) -> float:
        """Strain energy of the hinge springs, Σ ½ k_j θ_j² (J); 0 without EI."""
        self._check_state(state)
        if not self._bend:
            return 0.0
        phi = state.phi
        th = np.empty(self._n)
        th[1:] = phi[1:] - phi[:-1]
        th[0] = 0.0 if self._clamp is None else phi[0] - self._clamp
        return 0.5 * float(self._kb @ (th * th))

    def bending_power(self, state: LineState) -> float:
        """Power of the bending dampers, −Σ c_j θ̇_j² (W, ≤ 0; c_j = η k_j with one η)."""
        self._check_state(state)
        return self._bending(state.phi, state.dphi)[1] if self._bend else 0.0

    def air_power(self, state: LineState, tip_vel) -> float:
        """Power of the air forces on the line, Σ F_k·ṙ_k (W), ≤ 0."""
        self._check_state(state)
        if not self._air:
            return 0.0
        z, hd, vc = self._kin(state.phi, state.dphi, _c(tip_vel))
        with np.errstate(divide="ignore"):
            p = self._air_forces(z, vc)[1]
        if self._kfly > 0.0:
            sp = abs(complex(vc[-1] + hd[-1]))
            p -= self._kfly * (sp * sp * sp)
        return p

    def tip_power(self, state: LineState, tip_vel, tip_acc) -> float:
        """Power the rod tip puts into the line, −F_on_rod·v_tip (W)."""
        f0 = self._eval(state, tip_vel, tip_acc)[1]
        return float(f0.real * tip_vel[0] + f0.imag * tip_vel[1])


    def linearization(self, phi: np.ndarray, dphi: np.ndarray, ddphi: np.ndarray, tip_acc: complex):
        """(M, K_φ, K_φ̇) (n, n) each: the chain's mass matrix and the derivatives of its
        generalized forces minus the inertial coupling, so that ∂φ̈/∂φ = M⁻¹ K_φ and
        ∂φ̈/∂φ̇ = M⁻¹ K_φ̇ at the state (φ, φ̇) with accelerations φ̈, tip acceleration
        ``tip_acc`` (complex m/s²). From the dense form M(φ) φ̈ = Q(φ, φ̇) + τ: gravity and
        tip acceleration (diagonal), the centripetal terms Σ_j A_ij L_i L_j sin(φ_j − φ_i)
        φ̇_j², −∂(M(φ) φ̈)/∂φ, and the springs −K and dampers −C (η K with one η). The air forces are left
        out (they are not stiff), so this is the Newton matrix, not an exact Jacobian."""
        z = np.exp(1j * np.asarray(phi, float))
        c, s = z.real, z.imag
        M = self.mass_matrix(c, s)
        ALL = self._ALL
        cos = np.outer(c, c) + np.outer(s, s)  # cos(φ_i − φ_j)
        sin = np.outer(s, c) - np.outer(c, s)  # sin(φ_i − φ_j)
        di = self._di
        B = ALL * cos * (dphi * dphi)[None, :]
        Kp = B.copy()
        Kp[di] -= B.sum(axis=1)  # ∂/∂φ of Σ_j A L L sin(φ_j − φ_i) φ̇_j²
        H = ALL * sin * ddphi[None, :]
        Kp -= H
        Kp[di] += H.sum(axis=1)  # −∂(M φ̈)/∂φ (M's diagonal is constant)
        at = complex(tip_acc)
        Kp[di] += self._SL * (self.params.g * s + c * at.real + s * at.imag)
        Kw = -2.0 * ALL * sin * dphi[None, :]
        if self._bend:
            Kp -= self._Kb
            Kw -= self.damping
        return M, Kp, Kw
