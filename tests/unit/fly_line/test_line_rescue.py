"""The implicit line's last resort (`Dirk._rescue`): a step whose "bending"-matrix Newton
iteration fails after 6 halvings is taken with the "full" Newton matrix."""
from __future__ import annotations

import numpy as np
import pytest

from castsim.services.fly_line.solver import FlyLine, LineError, LineParams, LineState
from castsim.services.fly_line.solver.steppers.dirk import Dirk
from castsim.services.rigid_rod.kinematics import RigidRod

ROD = RigidRod()
P = LineParams.tapered(n_elements=20, EI=1e-3, eta=5e-3, fly_mass=0.2e-3, fly_drag_area=2e-5)
# newton_max_iter 1 at 1e-10 rad: the bending matrix's contraction (about 0.1-0.2 per
# iteration here) cannot meet the tolerance in one iteration once the loop forms (t ≈ 0.15 s)
HARD = dict(integrator="sdirk2", dt=1e-3, newton_tol=1e-10, newton_max_iter=1)
T_HARD = 0.152  # s: just past the first step that needs the rescue


def line(rescue: bool, **kw) -> FlyLine:
    fl = FlyLine(P, **kw)
    fl._stepper.rescue = rescue
    return fl


def test_without_the_rescue_the_hard_cast_fails_as_before():
    fl = line(False, **HARD)
    with pytest.raises(LineError, match="after halving the step 6 times"):
        fl.advance(LineState.straight(P.n), T_HARD, ROD)
    assert fl.n_rescued == 0


def test_rescued_steps_are_the_stage_equations_solved_to_the_newton_tolerance():
    fl = line(True, **HARD)
    calls = []
    rescue = fl._stepper._rescue

    def recording(ln, y, works, t, h, tip):  # records each rescue's input and output, runs it unchanged
        out = rescue(ln, y, works, t, h, tip)
        calls.append((y.copy(), works.copy(), t, h, out))
        return out

    fl._stepper._rescue = recording
    s = fl.advance(LineState.straight(P.n), T_HARD, ROD)
    assert np.isfinite(s.phi).all() and fl.n_rescued == len(calls) > 0
    n, tol = P.n, HARD["newton_tol"]
    tight = Dirk("sdirk2", HARD["dt"], 1e-14, 50, "full")  # the same step, Newton to round-off
    for y, works, t, h, out in calls[:3]:
        assert h == pytest.approx(HARD["dt"] / 2**6)  # only at the last halving
        assert fl._stepper._try(fl, y, works, t, h, ROD) is None  # the bending matrix fails here
        ref = tight._try(fl, y, works, t, h, ROD)
        # SDIRK2 is stiffly accurate: the new state is the last stage, whose residual
        # max(|r_φ|, h |r_φ̇|) ≤ tol, and a contracting iteration's error ≤ its residual × 1/(1 − ρ)
        err = max(np.abs(out[0][:n] - ref[0][:n]).max(), h * np.abs(out[0][n:] - ref[0][n:]).max())
        assert err <= 2 * tol
        assert np.abs(out[1] - ref[1]).max() <= 1e-9 * np.abs(ref[1]).max()  # the work integrals


@pytest.mark.parametrize("kernels", ["compiled", "numpy"])
def test_a_cast_that_needs_no_rescue_is_bit_for_bit_unchanged(kernels, monkeypatch):
    monkeypatch.setenv("CASTSIM_KERNELS", kernels)
    kw = dict(integrator="sdirk2", dt=1e-3, newton_tol=1e-10, newton_max_iter=2)  # halves, never 6 times
    runs = []
    for rescue in (False, True):
        fl = line(rescue, **kw)
        s = fl.advance(LineState.straight(P.n), T_HARD, ROD)
        runs.append((fl, s))
    (a, sa), (b, sb) = runs
    if a.kernels != kernels:
        pytest.skip(f"the {kernels} kernels are not built here")
    assert a.n_halved == b.n_halved > 0 and b.n_rescued == 0 and a.n_newton == b.n_newton
    for k in ("phi", "dphi"):
        assert np.array_equal(getattr(sa, k), getattr(sb, k))
    assert (sa.work_tip, sa.work_air, sa.work_bend) == (sb.work_tip, sb.work_air, sb.work_bend)
