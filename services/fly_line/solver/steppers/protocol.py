"""What a line stepper needs of a model (as PyElastica's ``StepperProtocol``, the other
way round: the system side). A stepper knows the model only through this."""
from __future__ import annotations

from types import ModuleType
from typing import Protocol, Tuple

import numpy as np

from ..params import LineState


class LineSystem(Protocol):
    """The packed state y = (φ, φ̇) (2n,) rad, rad/s and its derivative, the Newton
    matrices' parts, the compiled kernels, and the counters the steppers keep."""

    n_rhs: int  # right-hand-side evaluations
    n_steps: int  # fixed steps planned, before any split
    n_split: int  # RK4 steps split at the tip's knots
    n_newton: int  # Newton iterations of the implicit steppers
    n_halved: int  # implicit steps halved because Newton did not converge
    n_rescued: int  # steps failing after 6 halvings that the full Newton matrix ran

    @property
    def n(self) -> int:
        """Elements (angles)."""

    @property
    def bending(self) -> bool:
        """Whether the hinges have springs and dampers (the work of the dampers is kept)."""

    @property
    def stiffness(self) -> np.ndarray:
        """K (n, n) N·m/rad: the springs' stiffness in the angles."""

    def newton_bending(self, g: float) -> np.ndarray:
        """hγ C + (hγ)² K (n, n) for ``g`` = hγ (s): the springs' and dampers' share of the
        implicit steps' Newton matrix (C the dampers' matrix, η K with one η)."""

    @property
    def kc(self) -> object | None:
        """The compiled kernels' data of this line (`_chain_c`), None for the numpy reference."""

    @property
    def cmod(self) -> ModuleType:
        """The compiled kernels' module (only when ``kc`` is not None)."""

    def deriv(self, y: np.ndarray, at: complex, vt: complex) -> Tuple[np.ndarray, complex, float, float]:
        """(dy/dt (2n,), f_0 (N, force of the tip on the line), air power W, dampers' power W)
        at tip acceleration ``at`` (m/s²) and velocity ``vt`` (m/s), complex; raises
        `SingularSystem` when the chain's system does not factor."""

    def mass_matrix(self, c: np.ndarray, s: np.ndarray) -> np.ndarray:
        """M (n, n) kg·m² at cos φ, sin φ (n,)."""

    def linearization(self, phi: np.ndarray, dphi: np.ndarray, ddphi: np.ndarray,
                      tip_acc: complex) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(M, K_φ, K_φ̇) (n, n): ∂φ̈/∂φ = M⁻¹ K_φ, ∂φ̈/∂φ̇ = M⁻¹ K_φ̇ (the stiff part)."""

    def fly_speed(self, state: LineState, tip_vel) -> float:
        """Speed (m/s) of the free end."""
