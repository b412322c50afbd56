"""The line reports the fly's speed peak over its solver steps, not only at window ends
(issue 12, item 5): LineDiagnostics.fly_speed_max, checked against stepping the solver by
hand; the wire keeps it optional."""
from __future__ import annotations

import math
import numpy as np
import pytest

from castsim.protocol import codec
from castsim.protocol.errors import ProtocolError
from castsim.protocol.messages import LineDiagnostics
from castsim.services.fly_line.adapter import FlyLineAdapter
from castsim.services.fly_line.solver import FlyLine, LineParams, LineState, bending_line
from castsim.services.rigid_rod.kinematics import RigidRod


@pytest.mark.parametrize("integrator, params", [("sdirk2", bending_line(40)), ("rk4", LineParams.tapered(n_elements=20))])
def test_peak_over_the_windows_steps_equals_stepping_by_hand(integrator, params):
    """The bounds, from the code rather than a run: sdirk2 steps through the same ends
    (`_step_ends`: t0 + k dt, and t2) with the same step code in both, so the states
    are equal to the bit; the speeds differ only as np.hypot (the peak) and
    np.linalg.norm (here) round |v|, ≤ 2 γ_3 of it. RK4's adapter ends its steps at
    t0 + k (t1 − t0)/3, here at t0 + k dt: ≤ 4 ulp(t) apart, which shifts a step's
    result by ≤ 2 |ẏ| δt; the steps do not amplify a perturbation (RK4 in its stability
    region), so these add linearly, φ also by h × φ̇'s drift so far, and the fly's speed
    moves by ≤ Σ L (δφ̇ + |φ̇| δφ)."""
    rod, dt = RigidRod(), 1e-3 / 3
    fl = FlyLine(params, integrator=integrator, dt=dt)
    a = b = LineState.straight(params.n)
    seen_between = False
    g3 = 3 * np.finfo(float).eps / (1 - 3 * np.finfo(float).eps)
    e_phi = e_dphi = 0.0  # the drift between the two RK4 runs so far (rad, rad/s)
    L = float(fl.params.lengths.sum())
    for k in range(1, 181):  # through the stop (t2 = 0.149 s), when the fly speeds up fast
        t0, t1 = (k - 1) * 1e-3, k * 1e-3
        b, peak = FlyLineAdapter._advance(fl, b, t1, rod)
        speeds = []
        ends = [t0 + dt, t0 + 2 * dt, t1]
        if integrator == "sdirk2":  # the implicit integrators report every step, the one ending at t2 too
            ends = sorted(set(ends) | {b for b in rod.breakpoints if t0 < b < t1})
        for t in ends:  # the same steps, one call each
            t_prev = a.t
            a = fl.advance(a, t, rod)
            speeds.append(float(np.linalg.norm(fl.fly_velocity(a, rod(a.t)[1]))))
            if integrator == "rk4":
                dt_ends = 4 * math.ulp(t)
                e_phi += 2 * float(np.abs(a.dphi).max()) * dt_ends + (t - t_prev) * e_dphi
                e_dphi += 2 * float(np.abs(fl.accelerations(a, *rod(t))).max()) * dt_ends
        d_speed = L * (e_dphi + float(np.abs(a.dphi).max()) * e_phi)
        assert abs(peak - max(speeds)) <= d_speed + 2 * g3 * max(speeds), (k, peak - max(speeds), d_speed)
        end = float(np.linalg.norm(fl.fly_velocity(b, rod(t1)[1])))
        assert peak >= end * (1 - 2 * g3)  # the end is one of the steps: the same state
        seen_between |= peak > end * (1 + 1e-6)
    if integrator == "sdirk2":
        assert np.array_equal(a.phi, b.phi) and np.array_equal(a.dphi, b.dphi)
    else:
        assert np.abs(a.phi - b.phi).max() <= e_phi, (np.abs(a.phi - b.phi).max(), e_phi)
        assert e_phi < 1e-9  # a bound that still tests something
    assert seen_between  # some window peaks between its ends


def test_fly_speed_max_is_optional_on_the_wire():
    z = np.zeros(2)
    base = dict(window=1, t=0.001, first_vel=z, last_vel=z, fly_vel=z, kinetic=0.0, potential=0.0,
                work_tip=0.0, work_air=0.0)
    plain = codec.encode(LineDiagnostics(**base))
    assert codec.encode(LineDiagnostics(**base, fly_speed_max=0.0)) == plain  # left off at 0
    assert codec.decode(codec.encode(LineDiagnostics(**base, fly_speed_max=12.5))).fly_speed_max == 12.5
    with pytest.raises(ProtocolError, match="fly_speed_max"):
        codec.encode(LineDiagnostics(**base, fly_speed_max=-1.0))
