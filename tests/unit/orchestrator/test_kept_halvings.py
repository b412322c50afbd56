"""The implicit coupling through a window whose line steps are halved in some iterations and
not in others (`Dirk.begin`): the physical designer example under input set 4 of
`castsim compare --ensemble 8` (seed 0). Its window 179 (t = 0.18 s) alternated between the
line's third step halved and not; the force jumped by 4.5e-4 relative between the two, and
IQN-ILS, its restart and the Aitken fallback all ended at a residual of 4.4e-4 after 30
iterations. With the halving kept for the window's later iterations the window converges."""
from __future__ import annotations

from pathlib import Path

import pytest

from castsim.services.fly_line.solver.steppers import dirk
from castsim.services.orchestrator.inprocess import run_in_process
from castsim.services.scenario import load_scenario

EXAMPLE = Path(__file__).resolve().parents[3] / "examples" / "designer" / "taper-9ft-5wt-physical.toml"
SET4 = {"line.Cs": 0.011529775289954582, "line.rho_air": 0.9618446825654164,
        "line.fly_mass": 0.0001369578415762485, "line.fly_drag_area": 1.534940956843485e-05,
        "rod.braking": 71.15655062785873}  # η (1/s) = ζ × the rod's critical η, as the ensemble sets it


def cast():
    """The example under set 4 to the end of window 179 (180 windows of 1 ms), no shapes."""
    return load_scenario(EXAMPLE).with_overrides({**SET4, "run.duration": 0.18, "coupling.shape_every": 0})


@pytest.mark.timeout(240)
def test_a_window_whose_line_halves_a_step_in_some_iterations_converges(monkeypatch):
    """Converged in every window, window 179 in a few iterations without a fallback. (Each
    pass deciding afresh, as before, this cast fails: NotConverged at window 179, residual
    4.4e-4; not run here, it costs a second cast.) The kept halvings did act: some
    iteration halved a step because an earlier one had to."""
    sc = cast()
    assert sc.coupling.scheme == "implicit" and sc.coupling.relaxation == "iqn-ils"
    kept = []
    step = dirk.Dirk._step

    def counting(self, line, y, works, t, h, *a, **kw):
        if (t, h) in self._kept:
            kept.append(self._window)
        return step(self, line, y, works, t, h, *a, **kw)

    monkeypatch.setattr(dirk.Dirk, "_step", counting)
    res = run_in_process(sc)
    assert res.windows == 180 and res.unconverged_windows == 0
    assert res.residuals.max() <= sc.coupling.tol
    assert res.iterations[179] < 10 and res.fallback_windows == 0
    assert kept
