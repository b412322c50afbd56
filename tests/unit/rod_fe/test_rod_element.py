"""The Reissner element: internal force vs the paper's energy, tangent vs finite differences."""
import math

import numpy as np
import pytest

from castsim.services.rod_fe.solver import Beam, BeamModel, paper_rod_sections
from castsim.services.rod_fe.solver.element import band_matvec, band_to_dense


def paper_energy(beam: Beam, q: np.ndarray) -> float:
    """Strain energy (Eq. 11, one Gauss point) with ε, γ from Eq. 6 and Eq. 10, written
    independently of the solver."""
    X = beam.X
    U = q.reshape(-1, 3)
    total = 0.0
    for e in range(beam.n_elements):
        X1, X2 = X[e], X[e + 1]
        x1, x2 = X1 + U[e, :2], X2 + U[e + 1, :2]
        L0 = math.dist(X1, X2)
        L = math.dist(x1, x2)
        cpsi = ((X2[0] - X1[0]) * (x2[0] - x1[0]) + (X2[1] - X1[1]) * (x2[1] - x1[1])) / (L * L0)
        spsi = ((X2[0] - X1[0]) * (x2[1] - x1[1]) - (X2[1] - X1[1]) * (x2[0] - x1[0])) / (L * L0)
        th = 0.5 * (U[e, 2] + U[e + 1, 2])
        eps = (L * cpsi * math.cos(th) + L * spsi * math.sin(th)) / L0 - 1.0
        gam = (L * spsi * math.cos(th) - L * cpsi * math.sin(th)) / L0
        kap = (U[e + 1, 2] - U[e, 2]) / L0
        total += 0.5 * L0 * (beam.EA[e] * eps**2 + beam.GA[e] * gam**2 + beam.EI[e] * kap**2)
    return total


def random_state(model, rng, scale):
    q = rng.normal(scale=scale, size=model.N)
    q[2::3] = rng.uniform(-2.5, 2.5, size=model.N // 3)  # large rotations
    return q


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_internal_force_is_the_gradient_of_the_papers_energy(seed):
    rng = np.random.default_rng(seed)
    beam = Beam.from_stiffness(2.0, 4, EI=3.0, EA=lambda s: 50.0 + 10 * s, GA=20.0, angle=rng.uniform(-3, 3))
    m = BeamModel(beam)
    q = random_state(m, rng, 0.3)
    f = m.internal_force(q)
    h = 1e-6
    fd = np.array([(paper_energy(beam, q + h * e) - paper_energy(beam, q - h * e)) / (2 * h) for e in np.eye(m.N)])
    np.testing.assert_allclose(f, fd, rtol=1e-6, atol=1e-6 * np.abs(f).max())


def _gamma(k: int) -> float:
    """γ_k = k ε / (1 − k ε): the relative error bound of a k-term sum or product."""
    eps = np.finfo(float).eps
    return k * eps / (1 - k * eps)


def _abs_tangent(m: BeamModel, q: np.ndarray) -> np.ndarray:
    """(N, N) the tangent's products in absolute value, |S||H| (element.py `_tangent`:
    K = S H, H the 7 quantities of each element)."""
    from castsim.services.rod_fe.solver.element import Csr, _csr_matvec

    c, s, e1, gam, N, Q, dth = m._kin(q)
    EAl, GAl = m.EA_L0, m.GA_L0
    EAg, GAe = np.abs(m.EA * gam), np.abs(m.GA * e1)
    N, Q, c, s, e1, gam = (np.abs(v) for v in (N, Q, c, s, e1, gam))
    H = np.array([EAl * c * c + GAl * s * s, (EAl + GAl) * c * s, EAl * s * s + GAl * c * c,
                  (EAg + Q) * c + (GAe + N) * s, (EAg + Q) * s + (GAe + N) * c,
                  m.L0 * (EAg * gam + GAe * e1 + N * e1 + Q * gam), m.EI_L0]).T.ravel()
    S = m._S
    absS = Csr(S.indptr, S.indices, np.abs(S.data), S.shape)
    return band_to_dense(_csr_matvec(absS, H).reshape(-1, m.N))


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_analytic_tangent_equals_finite_difference_jacobian(seed):
    rng = np.random.default_rng(seed)
    if seed == 3:
        beam = Beam.from_tubes(paper_rod_sections(), 6)
        scale = 0.05
    else:
        beam = Beam.from_stiffness(1.5, 5, EI=lambda s: 2.0 + s, EA=300.0, GA=80.0, angle=rng.uniform(-3, 3))
        scale = 0.2
    m = BeamModel(beam)
    q = random_state(m, rng, scale)
    f, Kb = m.force_and_tangent(q)
    K = band_to_dense(Kb)
    np.testing.assert_array_equal(f, m.internal_force(q))
    h = 1e-7 * max(1.0, np.abs(q).max())
    J = np.column_stack([(m.internal_force(q + h * e) - m.internal_force(q - h * e)) / (2 * h) for e in np.eye(m.N)])
    assert np.abs(K - J).max() <= 1e-6 * np.abs(K).max()
    # conservative internal forces: symmetric tangent. Each entry is a sum over the (at
    # most 2) elements of Σ_ij L_ia H_ij L_jb with the element's 7 quantities H and exact
    # L (0, ±1, ½, 1/L0 folded into H); K_ab and K_ba add the same products, maybe grouped
    # otherwise (the C kernel forms H L, then Lᵀ(H L)): ≤ 2 γ_18 Σ |products| = 2 γ_18
    # (|S||H|) apart, S the constant map H → band (the numpy reference: the same CSR row
    # for both, so equal to the bit).
    assert np.all(np.abs(K - K.T) <= 2 * _gamma(18) * _abs_tangent(m, q)), np.abs(K - K.T).max()
    # band storage round-trip: the band sum (≤ 16 terms a row) and the dense one (N terms,
    # the zeros exact) each within γ_k |K||x| of K x (Higham, Accuracy and Stability, §3.5)
    x = rng.normal(size=m.N)
    err = np.abs(band_matvec(Kb, x) - K @ x)
    assert np.all(err <= (_gamma(16) + _gamma(m.N)) * (np.abs(K) @ np.abs(x))), err.max()


def test_reference_tangent_is_the_linear_timoshenko_element():
    """At the undeformed state k = ∫BᵀDB (corrected Eq. 19): axial EA/L and the
    one-point-integrated Timoshenko element, written out by hand."""
    L, EA, GA, EI = 0.7, 11.0, 5.0, 3.0
    m = BeamModel(Beam.from_stiffness(L, 1, EI=EI, EA=EA, GA=GA))
    _, Kb = m.force_and_tangent(np.zeros(6))
    K = band_to_dense(Kb)
    want = np.zeros((6, 6))
    ax = [0, 3]
    want[np.ix_(ax, ax)] = EA / L * np.array([[1, -1], [-1, 1]])
    bw = [1, 2, 4, 5]
    g = np.array([-1 / L, -0.5, 1 / L, -0.5])  # δγ = δw' − δθ at the midpoint
    k = np.array([0, -1 / L, 0, 1 / L])  # δκ = δθ'
    want[np.ix_(bw, bw)] = L * (GA * np.outer(g, g) + EI * np.outer(k, k))
    np.testing.assert_allclose(K, want, rtol=1e-14, atol=1e-14)


def test_rigid_motion_gives_no_strain_and_no_force():
    rng = np.random.default_rng(7)
    beam = Beam.from_stiffness(2.0, 6, EI=3.0, EA=100.0, GA=50.0, angle=0.4)
    m = BeamModel(beam)
    a = 2.1
    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    x = beam.X @ R.T + rng.normal(size=2)
    q = np.zeros((beam.n_elements + 1, 3))
    q[:, :2] = x - beam.X
    q[:, 2] = a
    f = m.internal_force(q.ravel())
    assert np.abs(f).max() < 1e-12 * beam.EA.max()
    for s in m.strains(q.ravel()):
        assert np.abs(s).max() < 1e-14
