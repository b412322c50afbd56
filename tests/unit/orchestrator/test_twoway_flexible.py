"""Two-way coupling accuracy on the flexible cast, in-process, short (issue 4).

The defect these would have caught: explicit coupling + interface Jacobian with the
paper's rod (trapezoidal rule, 0.1 ms) leaves the line's pull a window behind, so the
tip acceleration jumps at every window start and rings at the rod's sub-step; the
line's 1 ms RK4 step sampled it at t, t + h/2, t + h only, its energy theorem broke
(ΔE − W_air 9.05 J against W_tip 7.15 J in 0.5 s) and the fly went twice as fast. The
line now splits such steps at the rod's sample times (`FlyLine(tip_tol=...)`).

Tolerances (measured by benchmarks/bench_twoway.py, figures in brackets):
- the line's own books, |W_tip − (ΔE − W_air)| / (ΔE − W_air): ≤ 0.1 % for the paper
  rod's explicit cast with splitting (0.000 %), against 8.4 % at 0.2 s without it;
  ≤ 0.5 % on the default rod, where the 1 ms RK4 step's own error on the chain shows
  (0.01-0.04 % two-way, 0.20 % one-way; 0.000 % at 0.1 ms);
- line alone on a sawtooth tip: W_tip within 1e-4 of RK4 at 20 µs (1e-6); without the
  split the books are off by more than 5 % (15 %);
- interface balance (∫F·v − (ΔE − W_air)) / (ΔE − W_air): ≤ 1.5 % for explicit at 1 ms
  windows (−0.3 … −0.9 %: its window-end force model misses the lagged pull's
  in-window shape), ≤ 0.5 % for implicit (−0.26 … −0.31 %);
- explicit vs implicit tip paths, 0.2 s, 1 ms windows: ≤ 40 mm (23 mm, default rod;
  first order in the window: 16 → 7 → 3.6 mm at 1, 0.5, 0.2 ms with the paper rod over
  0.5 s) and ≤ 5 % of the two-way effect (one-way vs two-way, ≈ 1 m).
Ruled out as causes, and pinned here: the rod applies F(t, a) exactly (a Jacobian load
−M I plus M's weight is a point mass M on the tip, to 1e-9 m), and the orchestrator
hands the explicit rod what its predictor says.
"""
from __future__ import annotations


import msgspec
import numpy as np
import pytest

from orch_standins import MassSpringLine, Params, SpringRod, scenario
from castsim.protocol.messages import TipKinematics
from castsim.services.fly_line.adapter import TIP_TOL, FlyLineAdapter
from castsim.services.fly_line.solver import FlyLine, LineParams, LineState, TipTrajectory
from castsim.services.orchestrator.coupling import CouplingError, run_cast
from castsim.services.orchestrator.inprocess import InProcessProxy, run_in_process
from castsim.services.scenario import load_scenario

DURATION = 0.2  # s: past the rod's stop (0.149 s), where the pull peaks


# ------------------------------------------------------------------ the line alone
def _line_params() -> LineParams:
    return LineParams.tapered(length=10.0, n_elements=30, level_length=8.0, r_level=0.52e-3,
                              r_end=0.30e-3, density=1158.0, rho_air=1.2, Cs=0.005, g=9.81,
                              rotational_inertia=True, air=True)


def _sawtooth_tip(T=0.05, window=1e-3, m=10, a0=(300.0, 100.0), jump=(1500.0, 0.0)):
    """Windows of m samples of a tip whose acceleration ramps up by ``jump`` over each
    window and drops back within its first sample interval (what lagged explicit
    coupling does to the rod tip); piecewise-linear acceleration integrated exactly."""
    a0, jump = np.asarray(a0), np.asarray(jump)
    hs = window / m
    nk = round(T / window)
    acc = np.array([a0 + jump * (1.0 if j == 0 else j / m) for _ in range(nk) for j in range(m)] + [a0 + jump])
    vel = np.zeros_like(acc)
    pos = np.zeros_like(acc)
    for i in range(1, len(acc)):
        vel[i] = vel[i - 1] + 0.5 * hs * (acc[i - 1] + acc[i])
        pos[i] = pos[i - 1] + hs * vel[i - 1] + hs * hs * (acc[i - 1] / 3 + acc[i] / 6)
    ts = np.arange(len(acc)) * hs
    return [TipTrajectory.from_samples(ts[m * k:m * k + m + 1], pos[m * k:m * k + m + 1],
                                       vel[m * k:m * k + m + 1], acc[m * k:m * k + m + 1])
            for k in range(nk)], pos, vel


def _drive(trajs, pos, vel, **kw):
    p = _line_params()
    fl = FlyLine(p, integrator="rk4", **kw)
    s = LineState.straight(p.n, t=0.0)
    e0 = sum(fl.energies(s, pos[0], vel[0]))
    for tr in trajs:
        s = fl.advance(s, tr.t_end, tr)
    de = sum(fl.energies(s, pos[-1], vel[-1])) - e0
    return s, de - s.work_air, fl


def test_line_splits_rk4_steps_that_miss_the_tips_acceleration():
    trajs, pos, vel = _sawtooth_tip()
    ref, ref_de, _ = _drive(trajs, pos, vel, dt=2e-5)  # independent: the same tip, 50x finer
    assert abs(ref.work_tip - ref_de) <= 1e-5 * ref_de  # the fine run closes its books
    coarse, coarse_de, _ = _drive(trajs, pos, vel, dt=1e-3)
    assert abs(coarse.work_tip - coarse_de) > 0.05 * coarse_de  # the defect: 1 ms RK4 alone
    split, split_de, fl = _drive(trajs, pos, vel, dt=1e-3, tip_tol=TIP_TOL)
    assert fl.n_split == fl.n_steps == len(trajs)  # every step straddles a drop
    assert abs(split.work_tip - split_de) <= 1e-4 * split_de
    assert split.work_tip == pytest.approx(ref.work_tip, rel=1e-4)
    assert np.allclose(split.phi, ref.phi, atol=1e-5) and np.allclose(split.dphi, ref.dphi, atol=1e-3)


def test_line_does_not_split_a_smooth_tip():
    # uniform acceleration: Simpson's rule is exact, no step is split, same result as off
    m, window = 10, 1e-3
    a = np.array([200.0, 50.0])
    ts = np.arange(51 * m) * (window / m)
    pos, vel, acc = 0.5 * a * ts[:, None] ** 2, a * ts[:, None], np.tile(a, (len(ts), 1))
    trajs = [TipTrajectory.from_samples(ts[m * k:m * k + m + 1], pos[m * k:m * k + m + 1],
                                        vel[m * k:m * k + m + 1], acc[m * k:m * k + m + 1])
             for k in range(50)]
    on, _, fl = _drive(trajs, pos, vel, dt=1e-3, tip_tol=TIP_TOL)
    off, _, _ = _drive(trajs, pos, vel, dt=1e-3)
    assert fl.n_split == 0 and fl.n_steps == 50
    assert np.array_equal(on.phi, off.phi) and on.work_tip == off.work_tip


def test_tip_tol_is_validated():
    with pytest.raises(Exception, match="tip_tol"):
        FlyLine(_line_params(), tip_tol=-1.0)


# --------------------------------------------------------------- the coupled cast
class _Line(FlyLineAdapter):
    def __init__(self, tip_tol):
        super().__init__()
        self._tol = tip_tol

    def configure(self, msg):
        return super().configure(msgspec.structs.replace(msg, section={**msg.section, "tip_tol": self._tol}))


def _cast(name: str, scheme: str, tip_tol=TIP_TOL, **kw):
    sc = load_scenario(name).with_overrides({"run.duration": DURATION, "coupling.scheme": scheme,
                                             "coupling.relaxation": "iqn-ils", "coupling.shape_every": 0,
                                             "coupling.interface_jacobian": True})
    tips: dict[int, np.ndarray] = {}

    def rec(_key, m):
        if isinstance(m, TipKinematics):
            tips[m.window] = m.pos  # the last iteration of a window is the committed one
    res = run_in_process(sc, run="h12", record=rec, line_adapter=_Line(tip_tol), **kw)
    return res, np.array([tips[k] for k in sorted(tips)])


def _books(res) -> float:
    ref = res.line_energy_change - res.air_work
    return (res.line_work_tip - ref) / ref


@pytest.mark.timeout(120)
def test_explicit_paper_rod_line_books_close():
    """The paper's rod (Newmark, 0.1 ms): the case that broke."""
    res, _ = _cast("flexible-paper", "explicit")
    assert res.interface_work > 4.0  # the rod really loads the line (J)
    assert abs(_books(res)) <= 1e-3, _books(res)
    assert abs(res.energy_balance_rel) <= 0.015, res.energy_balance_rel
    bad, _ = _cast("flexible-paper", "explicit", tip_tol=None)  # the line as it was
    assert abs(_books(bad)) > 0.03, _books(bad)


@pytest.mark.timeout(120)
def test_explicit_and_implicit_agree_on_the_default_cast():
    ex, pe = _cast("flexible-regularised", "explicit")   # the coupling's accuracy, not the line's damping
    im, pi = _cast("flexible-regularised", "implicit")
    one, p1 = _cast("flexible-regularised", "one-way")
    assert ex.iterations.max() == 1 and im.iterations.mean() <= 6.0
    effect = float(np.linalg.norm(p1 - pi, axis=1).max())
    gap = float(np.linalg.norm(pe - pi, axis=1).max())
    assert effect > 0.5, effect  # the line's pull moves the tip by ~1 m
    assert gap <= 0.040 and gap <= 0.05 * effect, (gap, effect)
    for r in (ex, im, one):  # the 1 ms RK4's own error on the line's dynamics (not split here)
        assert abs(_books(r)) <= 5e-3, (r.scheme, _books(r))
    assert abs(ex.energy_balance_rel) <= 0.015 and abs(im.energy_balance_rel) <= 0.005
    assert ex.peak_fly_speed == pytest.approx(im.peak_fly_speed, rel=0.05)


# ------------------------------------------------ the rod's use of the Jacobian
def test_rod_applies_the_jacobian_as_an_added_tip_mass():
    """F(t, a) = lerp(force) + J (a − lerp(acc)) with J = −M I and force = the weight of
    M is, exactly, a point mass M on the tip: the rod's tip_mass (in its mass matrix)."""
    from castsim.services.rod_fe.solver import Beam, Newmark, RodDynamics, TipLoad, TubeSection

    sc = load_scenario("flexible-paper")
    r = sc.rod
    keys = ("length", "od_bottom", "id_bottom", "od_top", "id_top", "E")
    secs = [TubeSection(*(float(x[k]) for k in keys), ferrule_od=x.get("ferrule_od")) for x in r["sections"]]
    beam = Beam.from_tubes(secs, r["n_elements"], overlap=r["overlap"], density=r["density"],
                           poisson=r["poisson"], shear_factor=r["shear_factor"])
    M, g, w = 0.006, 9.81, 1e-3
    kw = dict(dt=1e-4, integrator=Newmark(), gravity=g, braking_time=None, braking_eta=None, initial="straight")
    massive, loaded = RodDynamics(beam, sc.drive, tip_mass=M, **kw), RodDynamics(beam, sc.drive, **kw)
    weight = np.array([0.0, -M * g])
    start = loaded.tip().pos
    for k in range(60):
        sa = massive.advance((k + 1) * w, 10)
        sb = loaded.advance((k + 1) * w, 10, TipLoad(k * w, (k + 1) * w, weight, weight,
                                                     np.zeros(2), np.zeros(2), -M * np.eye(2)))
        for x, y in zip(sa, sb):
            assert np.allclose(x.pos, y.pos, rtol=0, atol=1e-9) and np.allclose(x.acc, y.acc, rtol=1e-6, atol=1e-6)
    # the drive really moved the tip (it lags the butt: the rod bends back)
    assert np.linalg.norm(sb[-1].pos - start) > 0.005 and np.linalg.norm(sb[-1].acc) > 10.0


# ----------------------------------------------------------- explicit predictors
def _spy_cast(pred, duration=0.01):
    steps, tips, forces = [], [], []

    class Rod(InProcessProxy):
        def step(self, msg, inputs=()):
            steps.append(msg)
            out = super().step(msg, inputs)
            tips.append(next(m for m in out if isinstance(m, TipKinematics)))
            return out

    class Line(InProcessProxy):
        def step(self, msg, inputs=()):
            out = super().step(msg, inputs)
            forces.append(out[0])
            return out
    P = Params()
    run_cast(scenario(duration, scheme="explicit"), Rod("rod", SpringRod(P)), Line("line", MassSpringLine(P)),
             explicit_predictor=pred)
    assert len(steps) == len(tips) == len(forces) == round(duration / 1e-3)
    return steps, tips, forces


def test_explicit_predictors_hand_the_rod_what_they_say():
    steps, _, forces = _spy_cast("hold")
    for k in range(1, len(steps)):
        s, f = steps[k], forces[k - 1]
        assert s.use_jacobian and np.array_equal(s.jacobian, f.jacobian)
        assert np.array_equal(s.force0, f.force) and np.array_equal(s.force1, f.force)
        assert np.array_equal(s.acc0, f.acc_ref) and np.array_equal(s.acc1, f.acc_ref)
    steps, _, forces = _spy_cast("extrapolate")
    for k in range(2, len(steps)):
        s, f1, f0 = steps[k], forces[k - 1], forces[k - 2]
        assert np.allclose(s.force0, f1.force) and np.allclose(s.acc0, f1.acc_ref)
        assert np.allclose(s.force1, 2 * f1.force - f0.force)
        assert np.allclose(s.acc1, 2 * f1.acc_ref - f0.acc_ref)
    steps, tips, forces = _spy_cast("continuous")
    for k in range(2, len(steps)):
        prev, s = steps[k - 1], steps[k]
        # force0 = the force the rod felt at the end of window k−1: F(t, a) has no jump
        felt = prev.force1 + prev.jacobian @ (tips[k - 1].acc - prev.acc1)
        assert np.allclose(s.force0, felt, rtol=1e-12, atol=1e-12)
        assert np.allclose(s.force1, forces[k - 1].force) and np.allclose(s.acc0, forces[k - 1].acc_ref)


def test_unknown_explicit_predictor_is_rejected():
    P = Params()
    with pytest.raises(CouplingError, match="explicit_predictor"):
        run_cast(scenario(0.01, scheme="explicit"), InProcessProxy("rod", SpringRod(P)),
                 InProcessProxy("line", MassSpringLine(P)), explicit_predictor="magic")
