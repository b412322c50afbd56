"""Parameters and state of the Robson fly line; the drag law.

Frame: x forward, y up (see `castsim.services.drive`). Element 0 hangs on the rod tip, element
n-1 carries the fly. Element i is a rigid cylinder of length L_i, radius r_i at angle
φ_i from +x; e_i = (cos φ_i, sin φ_i) points from its tip-side hinge to its fly-side hinge.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from .errors import LineParameterError

#: Reynolds number per (m · m/s): Re = RE_PER_R_V · r · |v| (diameter based, ν = 1.466e-5 m²/s).
RE_PER_R_V = 1.364e5


def drag_coefficient(re: np.ndarray) -> np.ndarray:
    """Normal (pressure) drag coefficient C_D(Re) of a cylinder, Robson's piecewise law.

    7.16 for Re < 1; 7.16 Re^-0.42 for 1 ≤ Re < 34; 3.02 Re^-0.165 for 34 ≤ Re < 1580;
    0.9 for Re ≥ 1580. ``re``: any shape, ≥ 0; returns the same shape.
    """
    re = np.asarray(re, dtype=float)
    rc = np.maximum(re, 1.0)  # Re < 1 gives exactly 7.16 through the first branch
    low = 7.16 * rc**-0.42
    mid = 3.02 * rc**-0.165
    return np.where(re < 34.0, low, np.where(re < 1580.0, mid, 0.9))


def _check_positive_array(name: str, a: Any) -> np.ndarray:
    try:
        arr = np.array(a, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise LineParameterError(f"line.{name} must be an array of numbers, got {a!r}") from exc
    if arr.size < 1:
        raise LineParameterError(f"line.{name} must have n >= 1 elements, got {arr.size}")
    bad = np.flatnonzero(~np.isfinite(arr) | (arr <= 0.0))
    if bad.size:
        i = int(bad[0])
        raise LineParameterError(f"line.{name}[{i}] must be finite and > 0, got {arr[i]!r}")
    arr.setflags(write=False)
    return arr


def _check_scalar(name: str, v: Any, *, positive: bool, allow_zero: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
        raise LineParameterError(f"line.{name} must be a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise LineParameterError(f"line.{name} must be finite, got {v!r}")
    if positive and (v < 0.0 or (v == 0.0 and not allow_zero)):
        limit = ">= 0" if allow_zero else "> 0"
        raise LineParameterError(f"line.{name} must be {limit}, got {v!r}")
    return v


@dataclass(frozen=True)
class LineParams:
    """The line: per-element ``lengths`` and ``radii`` (n,) m (element 0 at the rod tip),
    ``density`` kg/m³, air density ``rho_air`` kg/m³, skin-friction coefficient ``Cs``,
    gravity ``g`` m/s² (acting along −y).

    ``rotational_inertia``: include each cylinder's own inertia m L²/12 about its centre
    (a_ii = (Σ_{k>i} m_k + ⅓ m_i) L_i², the default); False is the paper's form
    (¼ m_i), which is nearly singular at a light free end (errata, "Step size").
    ``air``: False switches drag and skin friction off.

    Opt-in physics beyond Robson's chain (the defaults leave it out exactly, see
    docs/README-solvers.md "Bending, damping, leader and fly"):

    ``EI``: bending stiffness, N·m². A scalar is the value at the line's largest radius
    and follows the taper ∝ r⁴ per element; an array (n,) gives each element's EI as is.
    Each inner hinge j (between elements j−1 and j) becomes a rotational spring
    k_j = ½(EI_{j−1} + EI_j) / l̄_j, l̄_j = ½(L_{j−1} + L_j) (the discrete ∫ ½ EI κ² ds).
    0 (default) = the hinged chain.
    ``eta``: Kelvin–Voigt retardation time η, s: bending moment EI (κ + η κ̇), i.e. a
    rotational damper η k_j beside each spring. 0 = none.
    ``leader_eta``: the leader's own η, s (≥ 0), for its last ``n_leader`` elements;
    None (default) = ``eta`` there too. The damper at hinge j is then the discrete
    ∫ ½ η EI κ̇² ds as the spring is of ∫ ½ EI κ² ds: c_j = ½(η_{j−1} EI_{j−1} + η_j EI_j) / l̄_j,
    so the hinge joining line and leader takes the EI-weighted mean of the two η
    (`hinge_damping`).
    ``n_leader``: how many of the last elements are the leader (`tapered` sets it); 0 = none.
    ``densities``: per-element densities (n,) kg/m³ (e.g. a nylon leader after the
    line); None = ``density`` everywhere.
    ``fly_mass``: a point mass at the free end (node n), kg; ``fly_drag_area``: its
    C_D·A, m² (drag −½ ρ_a C_D A |v| v at the fly; needs ``fly_mass`` > 0). 0 = no fly.
    ``root_clamp``: None (default) pins the line at the rod tip; an angle (rad) clamps it
    there by a spring k_0 = EI_0 / (L_0/2) (with its damper) against that fixed
    direction — a verification case (the clamped cantilever), not a casting option.
    """

    lengths: np.ndarray
    radii: np.ndarray
    density: float = 1158.0
    rho_air: float = 1.2
    Cs: float = 0.005
    g: float = 9.81
    rotational_inertia: bool = True
    air: bool = True
    EI: Any = 0.0
    eta: float = 0.0
    leader_eta: Any = None
    n_leader: int = 0
    densities: Any = None
    fly_mass: float = 0.0
    fly_drag_area: float = 0.0
    root_clamp: Any = None

    def __post_init__(self) -> None:
        L = _check_positive_array("lengths", self.lengths)
        r = _check_positive_array("radii", self.radii)
        if L.size != r.size:
            raise LineParameterError(
                f"line.radii must have the same length as line.lengths ({L.size}), got {r.size}"
            )
        object.__setattr__(self, "lengths", L)
        object.__setattr__(self, "radii", r)
        object.__setattr__(self, "density", _check_scalar("density", self.density, positive=True))
        object.__setattr__(self, "rho_air", _check_scalar("rho_air", self.rho_air, positive=True, allow_zero=True))
        object.__setattr__(self, "Cs", _check_scalar("Cs", self.Cs, positive=True, allow_zero=True))
        object.__setattr__(self, "g", _check_scalar("g", self.g, positive=False))
        for name in ("rotational_inertia", "air"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise LineParameterError(f"line.{name} must be a bool, got {getattr(self, name)!r}")
            object.__setattr__(self, name, bool(getattr(self, name)))
        n = L.size
        if self.densities is not None:
            rho = _check_positive_array("densities", self.densities)
            if rho.size != n:
                raise LineParameterError(
                    f"line.densities must have the same length as line.lengths ({n}), got {rho.size}")
            object.__setattr__(self, "densities", rho)
        EI = self.EI
        if isinstance(EI, (list, tuple, np.ndarray)):
            try:
                ei = np.array(EI, dtype=float).reshape(-1)
            except (TypeError, ValueError) as exc:
                raise LineParameterError(f"line.EI must be a number or an array of numbers, got {EI!r}") from exc
            if ei.size != n:
                raise LineParameterError(f"line.EI must have the same length as line.lengths ({n}), got {ei.size}")
            bad = np.flatnonzero(~np.isfinite(ei) | (ei < 0.0))
            if bad.size:
                i = int(bad[0])
                raise LineParameterError(f"line.EI[{i}] must be finite and >= 0, got {ei[i]!r}")
        else:
            belly = _check_scalar("EI", EI, positive=True, allow_zero=True)
            ei = belly * (r / r.max())**4 if belly > 0.0 else np.zeros(n)
        ei.setflags(write=False)
        object.__setattr__(self, "EI", ei)
        object.__setattr__(self, "eta", _check_scalar("eta", self.eta, positive=True, allow_zero=True))
        nl = self.n_leader
        if isinstance(nl, bool) or not isinstance(nl, (int, np.integer)) or not 0 <= nl <= n:
            raise LineParameterError(f"line.n_leader must be an integer in [0, {n}], got {nl!r}")
        object.__setattr__(self, "n_leader", int(nl))
        if self.leader_eta is not None:
            if nl == 0:
                raise LineParameterError("line.leader_eta needs a leader (n_leader >= 1)")
            object.__setattr__(self, "leader_eta",
                               _check_scalar("leader_eta", self.leader_eta, positive=True, allow_zero=True))
        object.__setattr__(self, "fly_mass", _check_scalar("fly_mass", self.fly_mass, positive=True, allow_zero=True))
        object.__setattr__(self, "fly_drag_area",
                           _check_scalar("fly_drag_area", self.fly_drag_area, positive=True, allow_zero=True))
        if self.fly_drag_area > 0.0 and self.fly_mass == 0.0:
            raise LineParameterError("line.fly_drag_area > 0 needs line.fly_mass > 0 (a fly with drag has mass)")
        if self.root_clamp is not None:
            object.__setattr__(self, "root_clamp", _check_scalar("root_clamp", self.root_clamp, positive=False))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, LineParams):
            return NotImplemented
        return (np.array_equal(self.lengths, other.lengths) and np.array_equal(self.radii, other.radii)
                and np.array_equal(self.EI, other.EI) and self._dens() == other._dens()
                and self._scalars() == other._scalars())

    def __hash__(self) -> int:
        return hash((self.lengths.tobytes(), self.radii.tobytes(), self.EI.tobytes(), self._dens(),
                     self._scalars()))

    def _dens(self) -> bytes | None:
        return None if self.densities is None else self.densities.tobytes()

    def _scalars(self) -> tuple:
        return (self.density, self.rho_air, self.Cs, self.g, self.rotational_inertia, self.air,
                self.eta, self.leader_eta, self.n_leader, self.fly_mass, self.fly_drag_area, self.root_clamp)

    @property
    def masses(self) -> np.ndarray:
        """Element masses ρ π r² L (n,) kg (``densities`` per element if given)."""
        rho = self.density if self.densities is None else self.densities
        return rho * math.pi * self.radii**2 * self.lengths

    @property
    def has_bending(self) -> bool:
        """Whether any hinge (or the root clamp) carries a spring."""
        return bool(self.EI.any())

    @property
    def hinge_stiffness(self) -> np.ndarray:
        """Rotational spring k_j (n,) N·m/rad: k_0 the root clamp (0 when pinned), k_j for
        j ≥ 1 the hinge between elements j−1 and j, ½(EI_{j−1} + EI_j) / (½(L_{j−1} + L_j))."""
        return self._per_hinge(self.EI)

    def _per_hinge(self, w: np.ndarray) -> np.ndarray:
        """A per-element modulus w (n,) (EI N·m², or η EI N·m²·s) as per hinge (n,): ½(w_{j−1} +
        w_j) / (½(L_{j−1} + L_j)) for j ≥ 1, w_0 / (½ L_0) at the root clamp (0 when pinned)."""
        L = self.lengths
        k = np.zeros(self.n)
        k[1:] = (w[:-1] + w[1:]) / (L[:-1] + L[1:])
        if self.root_clamp is not None:
            k[0] = w[0] / (0.5 * L[0])
        return k

    @property
    def uniform_eta(self) -> float | None:
        """η (s) when every hinge's damper is η k_j with one η (the dampers' matrix is η K),
        None when the leader's own η differs from the line's."""
        if self.leader_eta is None or self.leader_eta == self.eta:
            return self.eta
        return None

    @property
    def element_eta(self) -> np.ndarray:
        """η per element (n,) s: ``eta``, the last ``n_leader`` ``leader_eta`` if set."""
        eta = np.full(self.n, self.eta)
        if self.leader_eta is not None:
            eta[self.n - self.n_leader:] = self.leader_eta
        return eta

    @property
    def hinge_damping(self) -> np.ndarray:
        """Rotational damper c_j (n,) N·m·s/rad beside each spring of `hinge_stiffness`:
        η k_j with one η (exactly those products: the casts of one η are unchanged); with the
        leader's own η, the dampers' ∫ ½ η EI κ̇² ds discretised as the springs' energy,
        c_j = ½(η_{j−1} EI_{j−1} + η_j EI_j) / (½(L_{j−1} + L_j)): within line or leader η k_j
        to roundoff, at the hinge joining them the EI-weighted mean of the two η."""
        eta = self.uniform_eta
        if eta is not None:
            return eta * self.hinge_stiffness
        return self._per_hinge(self.element_eta * self.EI)

    @property
    def n(self) -> int:
        """Number of elements."""
        return int(self.lengths.size)

    @property
    def total_mass(self) -> float:
        """Line mass (kg), the fly included."""
        return float(self.masses.sum()) + self.fly_mass

    @property
    def total_length(self) -> float:
        """Line length (m)."""
        return float(self.lengths.sum())

    @classmethod
    def uniform(cls, length: float, n_elements: int, radius: float, **kw: Any) -> "LineParams":
        """n equal elements of one radius over ``length`` m."""
        n = _check_count(n_elements)
        length = _check_scalar("length", length, positive=True)
        return cls(np.full(n, length / n), np.full(n, float(radius)), **kw)

    @classmethod
    def tapered(
        cls,
        length: float = 10.0,
        n_elements: int = 30,
        level_length: float = 8.0,
        r_level: float = 0.52e-3,
        r_end: float = 0.30e-3,
        *,
        EI: float = 0.0,
        leader_length: float = 0.0,
        leader_diameter: float = 0.0,
        leader_density: float = 1140.0,
        leader_EI: float = 0.0,
        leader_eta: Any = None,
        **kw: Any,
    ) -> "LineParams":
        """The paper's line shape: radius ``r_level`` for ``level_length`` m from the rod
        tip, then a linear taper to ``r_end`` at the free end; n equal elements, each with
        the average radius over its span. Defaults: the paper's 10 m line (errata radii).

        ``EI`` (N·m²): the belly (level part) bending stiffness; each line element gets
        EI (r_i / r_level)⁴. ``leader_length`` > 0 (m) appends a level leader of
        ``leader_diameter`` (m), ``leader_density`` (kg/m³, nylon 1140) and ``leader_EI``
        (N·m²) after the line, in round(leader_length / (length / n)) ≥ 1 equal elements
        (so n_elements counts the line only), damped by ``leader_eta`` (s; None: ``eta``).
        Other keywords go to `LineParams`.
        """
        n = _check_count(n_elements)
        length = _check_scalar("length", length, positive=True)
        level_length = _check_scalar("level_length", level_length, positive=True, allow_zero=True)
        r_level = _check_scalar("r_level", r_level, positive=True)
        r_end = _check_scalar("r_end", r_end, positive=True)
        if level_length > length:
            raise LineParameterError(
                f"line.level_length must be <= line.length ({length} m), got {level_length}"
            )
        edges = np.linspace(0.0, length, n + 1)
        taper = length - level_length

        def integral(s: np.ndarray) -> np.ndarray:  # ∫_0^s r(σ) dσ, exact for the piecewise-linear r
            s = np.asarray(s, dtype=float)
            u = np.clip(s - level_length, 0.0, None)
            slope = (r_end - r_level) / taper if taper > 0 else 0.0
            return r_level * s + 0.5 * slope * u**2

        radii = np.diff(integral(edges)) / np.diff(edges)
        lengths = np.diff(edges)
        EI = _check_scalar("EI", EI, positive=True, allow_zero=True)
        leader_length = _check_scalar("leader_length", leader_length, positive=True, allow_zero=True)
        if leader_length == 0.0:
            if leader_eta is not None:
                raise LineParameterError("line.leader_eta needs line.leader_length (there is no leader without it)")
            if EI > 0.0:
                kw["EI"] = EI * (radii / r_level)**4
            return cls(lengths, radii, **kw)
        d = _check_scalar("leader_diameter", leader_diameter, positive=True)
        rho_l = _check_scalar("leader_density", leader_density, positive=True)
        ei_l = _check_scalar("leader_EI", leader_EI, positive=True, allow_zero=True)
        nl = max(1, int(round(leader_length / (length / n))))
        rho = np.concatenate((np.full(n, float(kw.pop("density", 1158.0))), np.full(nl, rho_l)))
        return cls(
            np.concatenate((lengths, np.full(nl, leader_length / nl))),
            np.concatenate((radii, np.full(nl, 0.5 * d))),
            EI=np.concatenate((EI * (radii / r_level)**4, np.full(nl, ei_l))),
            densities=rho, leader_eta=leader_eta, n_leader=nl, **kw)


def _check_count(n: Any) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise LineParameterError(f"line.n_elements must be an integer >= 1, got {n!r}")
    return int(n)


@dataclass(frozen=True)
class LineState:
    """Line state at time ``t`` (s): angles ``phi`` (n,) rad from +x of e_i, rates
    ``dphi`` (n,) rad/s, and the work done on the line since the start by the rod tip
    (``work_tip``) and by the air (``work_air``, ≤ 0), and of the bending dampers
    (``work_bend`` = −D_bend ≤ 0; 0 without η), J, integrated with the state. Immutable: keeping a reference is a checkpoint.
    """

    t: float
    phi: np.ndarray
    dphi: np.ndarray
    work_tip: float = 0.0
    work_air: float = 0.0
    work_bend: float = 0.0

    @classmethod
    def own(cls, t: float, phi: np.ndarray, dphi: np.ndarray, work_tip: float, work_air: float,
            work_bend: float) -> "LineState":
        """A state of float64 (n,) arrays made for it, which the caller keeps no other use of
        (a stepper's result): taken as they are, made read-only, no copies or checks."""
        st = object.__new__(cls)
        phi.setflags(write=False)
        dphi.setflags(write=False)
        for k, v in (("t", t), ("phi", phi), ("dphi", dphi), ("work_tip", work_tip), ("work_air", work_air),
                     ("work_bend", work_bend)):
            object.__setattr__(st, k, v)
        return st

    def __post_init__(self) -> None:
        phi = np.array(self.phi, dtype=float).reshape(-1)
        dphi = np.array(self.dphi, dtype=float).reshape(-1)
        if phi.size < 1:
            raise LineParameterError(f"state.phi must have n >= 1 entries, got {phi.size}")
        if dphi.shape != phi.shape:
            raise LineParameterError(f"state.dphi must have shape {phi.shape}, got {dphi.shape}")
        phi.setflags(write=False)
        dphi.setflags(write=False)
        object.__setattr__(self, "phi", phi)
        object.__setattr__(self, "dphi", dphi)
        object.__setattr__(self, "t", float(self.t))
        object.__setattr__(self, "work_tip", float(self.work_tip))
        object.__setattr__(self, "work_air", float(self.work_air))
        object.__setattr__(self, "work_bend", float(self.work_bend))

    @property
    def n(self) -> int:
        return int(self.phi.size)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, LineState):
            return NotImplemented
        return (self.t == other.t and np.array_equal(self.phi, other.phi)
                and np.array_equal(self.dphi, other.dphi)
                and (self.work_tip, self.work_air, self.work_bend)
                == (other.work_tip, other.work_air, other.work_bend))

    def __hash__(self) -> int:
        return hash((self.t, self.phi.tobytes(), self.dphi.tobytes(), self.work_tip, self.work_air,
                     self.work_bend))

    @classmethod
    def straight(cls, n: int, angle: float = math.pi, t: float = 0.0) -> "LineState":
        """All n elements at ``angle`` (rad), at rest; default π: horizontal, behind the tip (−x)."""
        n = _check_count(n)
        return cls(t, np.full(n, float(angle)), np.zeros(n))

    def to_dict(self) -> dict[str, Any]:
        """Plain mapping (lists and floats) for checkpoints and messages."""
        d = {
            "t": self.t,
            "phi": self.phi.tolist(),
            "dphi": self.dphi.tolist(),
            "work_tip": self.work_tip,
            "work_air": self.work_air,
        }
        if self.work_bend != 0.0:  # only with bending dampers: the chain's mapping is unchanged
            d["work_bend"] = self.work_bend
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "LineState":
        """Inverse of `to_dict`."""
        return cls(d["t"], d["phi"], d["dphi"], d.get("work_tip", 0.0), d.get("work_air", 0.0),
                   d.get("work_bend", 0.0))
