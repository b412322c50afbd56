"""The compiled rod kernels (_beam_c) against the numpy reference (element.py): strains,
internal force and band tangent on random states, and a whole FE run of some ms with a
tip load, agree to 1e-10; CASTSIM_KERNELS=numpy selects the reference."""
import math
import os

import numpy as np
import pytest

from castsim.services.drive import RobsonDrive
from castsim.services.rod_fe.solver import (Beam, BeamModel, GeneralizedAlpha, Newmark, RodDynamics, TipLoad,
                                            paper_rod_sections)

REL = 1e-10
if os.environ.get("CASTSIM_KERNELS", "").strip().lower() == "numpy":
    pytest.skip("CASTSIM_KERNELS=numpy: the compiled kernels are not under test", allow_module_level=True)
# otherwise a missing extension (not built at install) fails these tests: CI builds it


def close(a, b, rel=REL):
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = max(float(np.abs(a).max()), 1e-300)
    assert float(np.abs(a - b).max()) <= rel * scale, (a, b)


def both(monkeypatch, make):
    monkeypatch.setenv("CASTSIM_KERNELS", "numpy")
    ref = make()
    monkeypatch.setenv("CASTSIM_KERNELS", "compiled")
    fast = make()
    return ref, fast


@pytest.mark.parametrize("n", [1, 6, 30, 60])
def test_force_tangent_and_strains_agree_on_random_states(monkeypatch, n):
    rng = np.random.default_rng(n)
    beams = [Beam.from_tubes(paper_rod_sections(), n),
             Beam.from_stiffness(1.5, n, EI=lambda s: 2.0 + s, EA=300.0, GA=80.0, angle=rng.uniform(-3, 3))]
    for beam in beams:
        ref, fast = both(monkeypatch, lambda: BeamModel(beam))
        assert (ref.kernels, fast.kernels) == ("numpy", "compiled")
        for scale in (0.0, 0.05, 0.3):
            q = rng.normal(scale=scale, size=ref.N)
            q[2::3] = rng.uniform(-2.5, 2.5, size=ref.N // 3)  # large rotations
            fa, Ka = ref.force_and_tangent(q)
            fb, Kb = fast.force_and_tangent(q)
            assert Kb.shape == Ka.shape and fb.shape == fa.shape
            close(fa, fb)
            close(Ka, Kb)
            close(ref.internal_force(q), fast.internal_force(q))
            for x, y in zip(ref.strains(q), fast.strains(q)):
                close(x, y)
        assert np.abs(Ka).max() > 0 and np.abs(fa).max() > 0


@pytest.mark.parametrize("integrator", [GeneralizedAlpha(0.9), Newmark()])
def test_a_cast_of_some_ms_with_a_tip_load_agrees(monkeypatch, integrator):
    """The paper rod (30 elements) driven by the Robson stroke for 6 windows of 1 ms, 3
    sub-steps each, pulled by a line-like tip load with its apparent-mass Jacobian."""
    beam = Beam.from_tubes(paper_rod_sections(), 30)
    drive = RobsonDrive()
    make = lambda: RodDynamics(beam, drive, integrator=integrator, damping_eta=5.0, t0=0.05)  # noqa: E731
    ref, fast = both(monkeypatch, make)
    assert (ref.model.kernels, fast.model.kernels) == ("numpy", "compiled")
    # the roundoff floor: the numpy reference itself, started 1 ulp away in q
    monkeypatch.setenv("CASTSIM_KERNELS", "numpy")
    ulp = make()
    q0 = ulp.checkpoint().q.copy()
    ulp.reset(np.nextafter(q0, np.inf), ulp.checkpoint().v)
    jac = -0.01 * np.eye(2)
    runs = ([], [], [])
    for k in range(6):
        t0, t1 = 0.05 + 1e-3 * k, 0.05 + 1e-3 * (k + 1)
        f = np.array([-0.2 * math.sin(300 * t0), -0.1])
        load = TipLoad(t0, t1, f, f + 0.01, jacobian=jac)
        for run, rod in zip(runs, (ref, fast, ulp)):
            run += [np.concatenate((s.pos, s.vel, s.acc)) for s in rod.advance(t1, 3, load)]
        assert ref.last_newton_iterations == fast.last_newton_iterations
    # tip position and velocity to 1e-10 of their range over the run; the acceleration
    # (stiff axial modes: EA·ε roundoff over a node's mass) to its own roundoff floor
    ta, tb, tu = (np.array(r) for r in runs)
    close(ta[:, 0:2], tb[:, 0:2])
    close(ta[:, 2:4], tb[:, 2:4])
    floor = float(np.abs(tu[:, 4:6] - ta[:, 4:6]).max())
    assert 0.0 < floor < 1e-6 * float(np.abs(ta[:, 4:6]).max())
    assert float(np.abs(tb[:, 4:6] - ta[:, 4:6]).max()) <= 10.0 * floor
    # the whole state (the butt's and the slender tip's rotations are the sensitive DOFs)
    ca, cb, cu = ref.checkpoint(), fast.checkpoint(), ulp.checkpoint()
    for name in ("q", "v", "a"):
        x, y, u = getattr(ca, name), getattr(cb, name), getattr(cu, name)
        floor = float(np.abs(u - x).max())
        assert 0.0 < floor < 1e-4 * float(np.abs(x).max()), name
        assert float(np.abs(y - x).max()) <= 10.0 * floor, name
    close(ref.energies(), fast.energies())
    assert np.abs(ca.v).max() > 1.0  # the rod did move


def test_the_kernel_checks_its_arrays(monkeypatch):
    from castsim.services.rod_fe.solver import _beam_c

    monkeypatch.setenv("CASTSIM_KERNELS", "compiled")
    m = BeamModel(Beam.from_stiffness(1.0, 4, EI=1.0))
    with pytest.raises(ValueError, match="q must hold"):
        _beam_c.kin(m._kc, np.zeros(m.N - 1), np.empty((7, m.n)))
    with pytest.raises(ValueError, match="out must hold"):
        _beam_c.tangent(m._kc, m._kin(np.zeros(m.N)), np.empty((15, m.N)))


def test_the_kernel_checks_its_index_inputs(monkeypatch):
    """Pivots, counts and sizes the C kernel indexes with come from its caller: out of
    range they raise ValueError (naming them) instead of reading out of bounds, also
    from a solver whose cached factorization was corrupted in memory."""
    from castsim.services.rod_fe.solver import _beam_c

    monkeypatch.setenv("CASTSIM_KERNELS", "compiled")
    rod = RodDynamics(Beam.from_tubes(paper_rod_sections(), 6), RobsonDrive(), integrator=GeneralizedAlpha(0.9),
                      t0=0.05)
    rod.advance(rod.t + 1e-3, 3)
    assert rod._lu is not None
    M = rod.model.N - 3
    saved = rod.checkpoint()
    for bad, row in ((2 ** 30, 0), (-1, 0), (M, M - 1), (7, 1)):  # row 1 may pivot to rows 1..6 only
        rod.restore(saved)
        rod._lu[1] = rod._lu[1].copy()
        rod._lu[1][row] = bad
        with pytest.raises(ValueError, match=rf"piv_old\[{row}\] = {bad} is not a pivot"):
            rod.advance(rod.t + 1e-3, 3)
    rod.restore(saved)
    rod.advance(rod.t + 1e-3, 3)  # the checked pivots of a good factorization pass

    m = rod.model
    N = m.N
    args = lambda sc, hist: (m._kc, np.zeros((4, N)), rod._mass_band, rod._MG_band, rod._f_grav,  # noqa: E731
                             rod._Mc0, sc, np.zeros(4), np.zeros(2), None, None, np.empty((M, 16)),
                             np.empty(M, np.int32), hist, np.empty(N))
    for max_iter in (float("nan"), 1e300, -1.0, 9.0):  # hist holds 10: max_iter + 2 must fit
        sc = np.array([1.0, 1.0, 0.0, 0.0, 1e-8, 1.0, 0.0, 1e-12, max_iter, 6, 0.1, 0, 0, 0])
        with pytest.raises(ValueError, match="max_iter"):
            _beam_c.newton(*args(sc, np.empty(10)))
    with pytest.raises(ValueError, match="n must be in"):
        _beam_c.new_beam(2 ** 30, *(np.zeros(1) for _ in range(9)))
    with pytest.raises(ValueError, match="piv must hold"):
        _beam_c.factor(m._kc, np.zeros(N), rod._mass_band, rod._MG_band, np.zeros(5), np.zeros(4),
                       np.empty((M, 16)), np.empty(M - 1, np.int32))


def test_a_checkpoint_crosses_between_the_kernels(monkeypatch):
    """The tangent in RodState (where it was formed) and its in-process factors (LAPACK's
    band LU and 0-based pivots) have one format: a numpy-made checkpoint continues in the
    compiled solver as in the numpy one, with the same reuse of that tangent, and back,
    with its factors or with the tangent factored again by the solver restoring it."""
    import dataclasses

    beam = Beam.from_tubes(paper_rod_sections(), 12)
    make = lambda: RodDynamics(beam, RobsonDrive(), integrator=GeneralizedAlpha(0.9), t0=0.05)  # noqa: E731
    ref, fast = both(monkeypatch, make)
    for src, dst in ((ref, fast), (fast, ref)):
        src.advance(src.t + 1e-3, 3)
        cp = src.checkpoint()
        assert cp.tangent is not None and cp.tangent[0].shape == (src.model.N,)
        assert cp.factors[0].shape == (16, src.model.N - 3) and cp.factors[1].dtype == np.int32
        a = src.advance(src.t + 1e-3, 3)
        iters = src.last_newton_iterations
        for state in (cp, dataclasses.replace(cp, factors=None)):
            dst.restore(state)
            b = dst.advance(dst.t + 1e-3, 3)
            assert dst.last_newton_iterations == iters
            close([s.pos for s in a], [s.pos for s in b])
            close([s.vel for s in a], [s.vel for s in b])
            lu_a, lu_b = src.checkpoint().factors[0], dst.checkpoint().factors[0]
            close(lu_a, lu_b, 1e-8)
