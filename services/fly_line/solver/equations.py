"""The equations of Robson's fly line, a chain of n rigid cylinders hinged at the rod tip:
the angular accelerations, the tip's force and the powers for a state and a tip motion.

Two equivalent ways to get the angular accelerations φ̈ (n,) from the state:

* ``method="dense"`` — the paper's Lagrange equations a φ̈ = Q (Section 3.1 with the
  errata: a_ij, a_ii, Q_i including the corrected skin-friction sign), assembled with
  numpy and solved by Cholesky (a is SPD). O(n³) per evaluation. Works with and
  without the cylinders' rotational inertia.
* ``method="banded"`` — Newton–Euler with the hinge forces as unknowns: element i gets
  f_i from its tip-side neighbour (f_0 from the rod tip, f_n = 0), and equating the
  acceleration of each hinge seen from both sides gives a symmetric positive definite
  block-tridiagonal system (2×2 blocks, 3 bands) in the f_k, solved by LAPACK ``dpbsv``
  in O(n). It needs each cylinder's own rotational inertia m L²/12 (the default), since
  that is what links a hinge-force couple to φ̈. f_0 is directly the tip reaction.

``method="auto"`` picks banded when the rotational inertia is on, dense otherwise.

Internally 2-vectors are complex numbers x + iy; e_i = exp(iφ_i), e_i⊥ = i e_i.
Air forces act at the element centres (as in the paper):
F_k = −C_D ρ_a r_k L_k v_n|v_n| e_k⊥ − C_S ρ_a π r_k L_k v_s|v_s| e_k,
so their power Σ F_k·ṙ_k = −Σ (C_D ρ_a r L |v_n|³ + C_S ρ_a π r L |v_s|³) ≤ 0.

The compiled-or-numpy choice is made once, in `ChainEquations._compiled`; each place that
can run in C (`_core` here, the outputs in `model`, the steppers) has the numpy
reference beside it.
"""
from __future__ import annotations

import math
from types import ModuleType
from typing import Tuple

import numpy as np

from castsim import _kernels

from .errors import SingularSystem
from .lapack import lapack
from .params import RE_PER_R_V, LineParams

# C_D(Re) of the errata (7.16 | 7.16 Re^-0.42 | 3.02 Re^-0.165 | 0.9, breaks at 1, 34, 1580):
# ln C_D is piecewise linear in ln Re. The repeated abscissae carry the jumps at 34 and
# 1580 (np.interp takes the right-hand piece from a repeated point on); below Re = 1
# np.interp returns the first value, 7.16. `drag_coefficient` is the plain form.
_CD_LNRE = np.log(np.array([1.0, 34.0, 34.0, 1580.0, 1580.0, 1e300]))
_CD_LNCD = np.log(np.array([7.16, 7.16 * 34.0**-0.42, 3.02 * 34.0**-0.165,
                            3.02 * 1580.0**-0.165, 0.9, 0.9]))


class ChainEquations:
    """The chain's equations of motion for ``params`` by ``method`` ("banded" or "dense",
    resolved; see the module docstring), with the compiled kernels where they apply.
    Keeps small scratch buffers: use one per thread."""

    def __init__(self, params: LineParams, method: str) -> None:
        self.params = params
        self.method = method
        self.n_rhs = 0  # right-hand-side evaluations so far (for benchmarks)
        self._f_last = None  # the last banded solve's hinge forces (n_h,) complex N
        self._eval_forces = None  # (state, tip acc, tip vel, hinge forces) of the last `_eval`

        p = params
        n = p.n
        L = p.lengths.astype(float)
        m = p.masses
        r = p.radii
        self._n = n
        self._L = L
        self._m = m
        # opt-in physics (params.py): the Robson chain runs the original code when all off
        self._mf = p.fly_mass
        self._fly = p.fly_mass > 0.0
        self._kfly = (0.5 * p.rho_air * p.fly_drag_area) if p.air else 0.0
        self._bend = p.has_bending
        self._kb = p.hinge_stiffness
        self._cb = p.hinge_damping
        self._eta = p.uniform_eta
        self._clamp = p.root_clamp
        self._extra = self._bend or self._fly
        self._nh = n + 1 if self._fly else n  # hinge-force unknowns (f_n: line on the fly)
        self._invJ = 12.0 / (m * L**2)
        # K = Dᵀ diag(k) D, θ = D φ: the springs' stiffness in the angles (tridiagonal)
        K = _tridiagonal(self._kb)
        self._Kb = K
        self._Cb = None  # C, made at first use (`damping`)
        self._mtot = float(m.sum()) + p.fly_mass
        self._half = 0.5 * L
        self._g = -1j * p.g
        on = 1.0 if p.air else 0.0
        self._kD = on * p.rho_air * r * L
        self._kS = on * p.Cs * p.rho_air * math.pi * r * L
        self._air = p.air and p.rho_air > 0.0
        self._reR = RE_PER_R_V * r
        self._J = m * L**2 / 12.0 if p.rotational_inertia else np.zeros(n)
        # banded form
        self._invm = 1.0 / m
        self._kphi = 6.0 / (m * L)  # (L/2) / J
        self._ihL = 0.5j * L
        self._nkphi = -self._kphi
        self._ninvm = -self._invm
        self._zeros_c = np.zeros(n, complex)
        with np.errstate(divide="ignore"):
            self._lnkD = np.log(self._kD)  # -inf when air is off (then unused)
        self._Kair = np.repeat(self._kS, 2)
        if self.method == "banded":
            self._setup_band()
        self._kc = self._compiled() if self.method == "banded" else None
        # dense (paper) form
        tail = np.concatenate((np.cumsum(m[::-1])[::-1][1:], [0.0]))  # Σ_{k>i} m_k
        if self._fly:
            tail = tail + p.fly_mass  # the fly is beyond every element
        self._S = tail + 0.5 * m  # Σ_k c_ki m_k
        idx = np.arange(n)
        A = self._S[np.maximum.outer(idx, idx)]
        self._ALL = A * np.outer(L, L)
        self._diag = (tail + (m / 3.0 if p.rotational_inertia else 0.25 * m)) * L**2
        self._SL = self._S * L
        self._di = np.diag_indices(n)

    def _compiled(self):
        """The C kernel's line data (a capsule, `_chain_c`), or None for the numpy reference
        (``CASTSIM_KERNELS=numpy`` or no extension: castsim._kernels)."""
        mod = _kernels.load("castsim.services.fly_line.solver._chain_c")
        if mod is None:
            return None
        self._cmod = mod
        f = lambda a: np.ascontiguousarray(a, dtype=float)  # noqa: E731
        eta = -1.0 if self._eta is None else float(self._eta)  # < 0: the dampers per hinge (cb)
        return mod.new_chain(self._n, int(self._fly), int(self._air), int(self._bend),
                             int(self._clamp is not None), float(self._clamp or 0.0), float(self.params.g),
                             float(self._mf), float(self._kfly), eta, f(_CD_LNRE), f(_CD_LNCD), f(self._L),
                             f(self._m), f(self._reR), f(self._lnkD), f(self._kS), f(self._kb), f(self._cb))

    @property
    def kernels(self) -> str:
        """"compiled" (the C kernels, banded method only) or "numpy" (the reference)."""
        return "numpy" if self._kc is None else "compiled"

    # ------------------------------------------------------------------ the steppers' view (`LineSystem`)
    @property
    def n(self) -> int:
        """Elements (angles)."""
        return self._n

    @property
    def bending(self) -> bool:
        """Whether the hinges have springs and dampers."""
        return self._bend

    @property
    def stiffness(self) -> np.ndarray:
        """K (n, n) N·m/rad, the springs' stiffness in the angles (zeros without EI)."""
        return self._Kb

    @property
    def damping(self) -> np.ndarray:
        """C (n, n) N·m·s/rad, the dampers' matrix in the angles, Dᵀ diag(c) D (η K with one
        η: those products, as the single-η line always had them)."""
        if self._Cb is None:
            self._Cb = self._eta * self._Kb if self._eta is not None else _tridiagonal(self._cb)
        return self._Cb

    def newton_bending(self, g: float) -> np.ndarray:
        """hγ C + (hγ)² K (n, n) for ``g`` = hγ (s): what the springs and dampers add to the
        mass matrix in the implicit steps' Newton matrix; (hγ η + (hγ)²) K with one η (the
        operations of the single-η line, so its casts stay bit for bit)."""
        if self._eta is not None:
            return (g * self._eta + g * g) * self._Kb
        return g * self.damping + (g * g) * self._Kb

    @property
    def kc(self):
        """This line's data for the C kernels (a capsule), None for the numpy reference."""
        return self._kc

    @property
    def cmod(self) -> ModuleType:
        """The C kernels' module `_chain_c` (set when ``kc`` is)."""
        return self._cmod

    # ------------------------------------------------------------------ core physics
    def _air_forces(self, z: np.ndarray, vc: np.ndarray) -> Tuple[np.ndarray, float]:
        """Air forces F (n,) complex N at the centres and their total power (W, ≤ 0)."""
        G, power = self._neg_air_forces(z, vc)
        return -G, power

    def _neg_air_forces(self, z: np.ndarray, vc: np.ndarray) -> Tuple[np.ndarray, float]:
        """−F (n,) complex N and the air power (W, ≤ 0); the sign saves an operation.
        Needs np.errstate(divide="ignore") (ln Re = −inf at rest gives C_D = 7.16)."""
        q = vc * z.conjugate()  # v_s + i v_n: velocity in the element frame
        re = np.abs(q)
        re *= self._reR
        # k_D C_D = exp(ln k_D + ln C_D(Re)), ln C_D interpolated exactly (see _CD_LNRE)
        lcd = np.interp(np.log(re, out=re), _CD_LNRE, _CD_LNCD)
        lcd += self._lnkD
        K = self._Kair  # interleaved (C_S ρ π r L, k_D C_D) per element
        K[1::2] = np.exp(lcd)
        qv = q.view(np.float64)
        G = K * qv
        G *= np.abs(qv)
        power = -float(G @ qv)
        G = G.view(np.complex128)
        G *= z
        return G, power

    def _kin(self, phi: np.ndarray, dphi: np.ndarray, vt: complex):
        """e_i = exp(iφ_i) (n,) and centre velocities (n,) complex m/s."""
        z = np.exp(phi * 1j)
        hd = (self._ihL * dphi) * z  # ½ L φ̇ e⊥
        vc = hd + hd
        vc[0] += vt
        vc = vc.cumsum()
        vc -= hd
        return z, hd, vc

    def _core(self, phi, dphi, at: complex, vt: complex):
        """(φ̈ (n,), f_0 (complex, N, force of the tip on the line), air power W (the
        fly's drag included), power of the bending dampers W (≤ 0))."""
        self.n_rhs += 1
        if self._kc is not None:
            dd = np.empty(self._n)
            info, fx, fy, p_air, p_bend = self._cmod.core(self._kc, np.ascontiguousarray(phi, dtype=float),
                                                          np.ascontiguousarray(dphi, dtype=float),
                                                          at.real, at.imag, vt.real, vt.imag, dd)
            if info != 0:
                raise SingularSystem(f"hinge-force system not positive definite (info = {info})")
            return dd, complex(fx, fy), p_air, p_bend
        z, hd, vc = self._kin(phi, dphi, vt)
        if self._air:
            G, p_air = self._neg_air_forces(z, vc)
        else:
            G, p_air = self._zeros_c, 0.0
        if not self._extra:  # Robson's chain: exactly the original operations
            if self.method == "banded":
                ddphi, f0 = self._solve_banded(z, hd, dphi, G, at)
            else:
                ddphi, f0 = self._solve_dense(z, dphi, -G, at)
            return ddphi, f0, p_air, 0.0
        tau, p_bend = self._bending(phi, dphi) if self._bend else (None, 0.0)
        ffly = 0j
        if self._kfly > 0.0:  # quadratic drag on the fly, at node n
            vf = complex(vc[-1] + hd[-1])
            sp = abs(vf)
            ffly = -self._kfly * sp * vf
            p_air += -self._kfly * (sp * sp * sp)  # (not **: a blow-up must give inf, not raise)
        if self.method == "banded":
            ddphi, f0 = self._solve_banded(z, hd, dphi, G, at, tau, ffly)
        else:
            ddphi, f0 = self._solve_dense(z, dphi, -G, at, tau, ffly)
        return ddphi, f0, p_air, p_bend

    def _bending(self, phi: np.ndarray, dphi: np.ndarray) -> Tuple[np.ndarray, float]:
        """Generalized forces τ (n,) N·m of the hinge springs and dampers and the dampers'
        power (W, ≤ 0). Hinge j ≥ 1 bends by θ_j = φ_j − φ_{j−1} (hinge 0: φ_0 − the
        clamp angle, or free); its moment M_j = k_j θ_j + c_j θ̇_j (c_j = η k_j with one η,
        `LineParams.hinge_damping`) acts +M_j on element j−1 and −M_j on element j, so
        τ_i = M_{i+1} − M_i = −∂V/∂φ_i − ∂D/∂φ̇_i with V = Σ ½ k_j θ_j², D = Σ ½ c_j θ̇_j²."""
        n = self._n
        th = np.empty(n)
        thd = np.empty(n)
        th[1:] = phi[1:] - phi[:-1]
        thd[1:] = dphi[1:] - dphi[:-1]
        if self._clamp is None:
            th[0] = thd[0] = 0.0
        else:
            th[0] = phi[0] - self._clamp
            thd[0] = dphi[0]
        mom = self._kb * th
        mom += self._cb * thd
        tau = -mom
        tau[:-1] += mom[1:]
        return tau, -float(self._cb @ (thd * thd))

    def _setup_band(self) -> None:
        """Gather plan for the band of the hinge-force matrix.

        Element i adds E_i = I/m_i + P_i to the diagonal blocks of f_i and f_{i+1} and
        C_i = −I/m_i + P_i to their coupling block, P_i = (3/m_i) e⊥e⊥ᵀ =
        (3/2m_i)[[1 − cos2φ, −sin2φ], [−sin2φ, 1 + cos2φ]] (3/m = (L/2)²/J). Every band
        entry is const + c1 W[i1] + c2 W[i2] with W = (cos2φ_0, sin2φ_0, ..., 0).
        Storage: LAPACK upper band, ab[3 + i − j, j] = K[i, j], kept Fortran-ordered.
        """
        n = self._n
        nh = self._nh
        im = 1.0 / self._m
        N = 2 * nh
        const = np.zeros((N, 4))  # [column j, band row r] = ab[r, j]
        c1 = np.zeros((N, 4)); c2 = np.zeros((N, 4))
        i1 = np.full((N, 4), N); i2 = np.full((N, 4), N)  # index N -> W[N] = 0
        C, S = (lambda k: 2 * k), (lambda k: 2 * k + 1)
        for k in range(nh):  # hinge k; with a fly, hinge n joins the last element to it
            a = 1.5 * im[min(k, n - 1)]
            if k < n:
                const[2 * k, 3] = const[2 * k + 1, 3] = 2.5 * im[k]
                c1[2 * k, 3], i1[2 * k, 3] = -a, C(k)
                c1[2 * k + 1, 3], i1[2 * k + 1, 3] = a, C(k)
                c1[2 * k + 1, 2], i1[2 * k + 1, 2] = -a, S(k)
            if k >= 1:
                b = 1.5 * im[k - 1]
                const[2 * k, 3] += 2.5 * im[k - 1]
                const[2 * k + 1, 3] += 2.5 * im[k - 1]
                c2[2 * k, 3], i2[2 * k, 3] = -b, C(k - 1)
                c2[2 * k + 1, 3], i2[2 * k + 1, 3] = b, C(k - 1)
                c2[2 * k + 1, 2], i2[2 * k + 1, 2] = -b, S(k - 1)
            if k + 1 < nh:
                c1[2 * k + 2, 2], i1[2 * k + 2, 2] = -a, S(k)
                const[2 * k + 2, 1] = 0.5 * im[k]
                c1[2 * k + 2, 1], i1[2 * k + 2, 1] = -a, C(k)
                const[2 * k + 3, 1] = 0.5 * im[k]
                c1[2 * k + 3, 1], i1[2 * k + 3, 1] = a, C(k)
                c1[2 * k + 3, 0], i1[2 * k + 3, 0] = -a, S(k)
        if self._fly:  # the fly's own I/m_f on f_n (a point: no rotation)
            const[2 * n, 3] += 1.0 / self._mf
            const[2 * n + 1, 3] += 1.0 / self._mf
        self._b_const = const.ravel()
        self._b_c1, self._b_c2 = c1.ravel(), c2.ravel()
        self._b_i1, self._b_i2 = i1.ravel(), i2.ravel()
        self._W = np.zeros(N + 1)

    def _band(self, z: np.ndarray) -> np.ndarray:
        """Upper band storage (4, 2n), Fortran-ordered, of the hinge-force matrix."""
        W = self._W
        W[:2 * self._n] = (z * z).view(np.float64)
        ab = self._b_c1 * W.take(self._b_i1)
        ab += self._b_c2 * W.take(self._b_i2)
        ab += self._b_const
        return ab.reshape(-1, 4).T

    def _solve_banded(self, z, hd, dphi, G, at: complex, tau=None, ffly: complex = 0j):
        """G = −F (air); hd = ½ L φ̇ e⊥ from `_kin`; ``tau`` (n,) the bending torques or
        None; ``ffly`` the air force on the fly (used only with a fly).

        Row k equates hinge k's acceleration seen from element k and from element k−1
        (from the rod tip for k = 0, from the fly for k = n): the unknown f enter the
        band, the known parts the right-hand side. A torque τ_i adds τ_i/J_i to φ̈_i, so
        (L_i/2)(τ_i/J_i) e⊥_i to the fly-side hinge of element i and its negative to the
        tip-side one: only the right-hand side changes, the band stays as it is."""
        n = self._n
        e = hd * (dphi * -1j)  # (L/2) φ̇² e: hinge acc. = centre acc. ∓ (L/2) φ̇² e
        cc = G * self._ninvm
        bp = cc - e
        cc += e
        if tau is not None:
            w = (self._kphi * tau) * (1j * z)
            bp += w
            cc -= w
        rhs = np.empty(self._nh, complex)
        rhs[0] = at - self._g
        if self._fly:
            rhs[1:] = bp
            rhs[:n] -= cc
            rhs[n] -= ffly / self._mf  # the fly: f_n/m_f + g + F_fly/m_f
        else:
            rhs[1:] = bp[:-1]
            rhs -= cc
        _, x, info = lapack().dpbsv(self._band(z), rhs.view(np.float64), overwrite_ab=1, overwrite_b=1)
        if info != 0:
            raise SingularSystem(f"hinge-force system not positive definite (dpbsv info = {info})")
        f = x.view(np.complex128)
        self._f_last = f  # the hinge forces (`hinge_tensions`); a fresh array every call
        if self._fly:
            fs = f[:n] + f[1:]
        else:
            fs = f.copy()
            fs[:-1] += f[1:]
        fs *= z.conjugate()
        ddphi = fs.imag
        ddphi *= self._nkphi
        if tau is not None:
            ddphi += tau * self._invJ
        return ddphi, complex(f[0])

    def mass_matrix(self, c: np.ndarray, s: np.ndarray) -> np.ndarray:
        M = self._ALL * (np.outer(c, c) + np.outer(s, s))
        M[self._di] = self._diag
        return M

    def _solve_dense(self, z, dphi, F, at: complex, tau=None, ffly: complex = 0j):
        c, s = z.real, z.imag
        L = self._L
        M = self.mass_matrix(c, s)
        psi = dphi * dphi
        Fsum = np.cumsum(F[::-1])[::-1] - 0.5 * F  # Σ_k c_ki F_k
        if self._fly:
            Fsum = Fsum + ffly  # the fly is beyond every element (c = 1)
        Q = (
            -self._SL * (self.params.g * c - s * at.real + c * at.imag)
            + c * (self._ALL @ (s * psi)) - s * (self._ALL @ (c * psi))
            + L * (-s * Fsum.real + c * Fsum.imag)
        )
        if tau is not None:
            Q = Q + tau
        cf, info = lapack().dpotrf(M, lower=0, clean=0, overwrite_a=1)
        if info != 0:
            raise SingularSystem(f"mass matrix not positive definite (dpotrf info = {info})")
        ddphi, _ = lapack().dpotrs(cf, Q, lower=0)
        # Newton for the whole line: f_0 = Σ m r̈ − Σ (m g + F)
        u = 1j * z
        macc = self._mtot * at + np.sum(self._SL * (ddphi * u - psi * z))
        f0 = macc - self._mtot * self._g - complex(F.sum())
        if self._fly:
            f0 -= ffly
        return ddphi, f0

    def deriv(self, y: np.ndarray, at: complex, vt: complex):
        """d/dt of the packed state y = (φ, φ̇) (2n,), with f_0, the air power and the
        bending dampers' power."""
        n = self._n
        k = np.empty(2 * n)
        w = y[n:]
        k[:n] = w
        ddphi, f0, pa, pb = self._core(y[:n], w, at, vt)
        k[n:] = ddphi
        return k, f0, pa, pb


def _tridiagonal(k: np.ndarray) -> np.ndarray:
    """Dᵀ diag(k) D (n, n), θ = D φ the hinge angles (θ_0 = φ_0: the clamp, k_0 = 0 when
    pinned): the springs' (or dampers') matrix in the angles from their per-hinge k (n,)."""
    n = k.size
    K = np.zeros((n, n))
    K[0, 0] = k[0]
    for j in range(1, n):
        K[j, j] += k[j]
        K[j - 1, j - 1] += k[j]
        K[j, j - 1] -= k[j]
        K[j - 1, j] -= k[j]
    return K
