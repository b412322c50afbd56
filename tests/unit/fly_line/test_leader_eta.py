"""The leader's own bending damping (`LineParams.leader_eta`): the dampers per hinge, the
hinge joining line and leader, the checks, and that a line without it (or with the line's
η spelled out) steps bit for bit as before, compiled and numpy."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from castsim.services.fly_line.solver import FlyLine, LineParameterError, LineParams, LineState, TipTrajectory
from castsim.services.fly_line.solver import bending_line, presets

ETA, LEADER = 5e-3, 1e-3


def test_the_dampers_are_the_leaders_eta_in_the_leader_and_the_ei_weighted_mean_where_they_join():
    p = bending_line(30, eta=ETA, leader_eta=LEADER)
    n, nl = p.n, p.n_leader
    j = n - nl  # the hinge between the last line element and the first leader element
    assert nl == round(presets.LEADER_LENGTH / (10.0 / 30)) and p.uniform_eta is None
    k, c = p.hinge_stiffness, p.hinge_damping
    np.testing.assert_allclose(c[1:j], ETA * k[1:j], rtol=4e-16)
    np.testing.assert_allclose(c[j + 1:], LEADER * k[j + 1:], rtol=4e-16)
    EI = p.EI
    want = (ETA * EI[j - 1] + LEADER * EI[j]) / (EI[j - 1] + EI[j])
    assert c[j] / k[j] == pytest.approx(want, rel=1e-15) and LEADER < want < ETA
    np.testing.assert_array_equal(p.element_eta, np.r_[np.full(n - nl, ETA), np.full(nl, LEADER)])


@pytest.mark.parametrize("leader_eta", [None, ETA])
def test_one_eta_keeps_the_dampers_as_they_were(leader_eta):
    p = bending_line(30, eta=ETA, leader_eta=leader_eta)
    assert p.uniform_eta == ETA
    np.testing.assert_array_equal(p.hinge_damping, ETA * p.hinge_stiffness)


@pytest.mark.parametrize("kw, msg", [
    (dict(leader_eta=-1e-3), "line.leader_eta must be >= 0"),
    (dict(leader_eta=float("nan")), "line.leader_eta must be finite"),
    (dict(leader_eta="1 ms"), "line.leader_eta must be a number"),
    (dict(leader_eta=1e-3, leader_length=0.0), "line.leader_eta needs line.leader_length"),
])
def test_a_bad_leader_eta_names_the_field(kw, msg):
    args = dict(EI=1e-3, eta=ETA, leader_length=2.7, leader_diameter=0.35e-3, leader_EI=1.8e-6)
    with pytest.raises(LineParameterError, match=msg):
        LineParams.tapered(n_elements=12, **{**args, **kw})


def test_a_leader_eta_without_a_leader_is_refused():
    with pytest.raises(LineParameterError, match="line.leader_eta needs a leader"):
        LineParams.uniform(1.0, 4, 0.5e-3, EI=1e-3, leader_eta=1e-3)
    with pytest.raises(LineParameterError, match=r"line.n_leader must be an integer in \[0, 4\]"):
        LineParams.uniform(1.0, 4, 0.5e-3, n_leader=5)


def _windows(kernels: str, p: LineParams, monkeypatch) -> list[LineState]:
    monkeypatch.setenv("CASTSIM_KERNELS", kernels)
    fl = FlyLine(p, integrator="sdirk2", dt=1e-3 / 3)
    assert fl.kernels == kernels
    st, out = LineState.straight(p.n, angle=2.5), []
    for k in range(3):
        t = np.linspace(1e-3 * k, 1e-3 * (k + 1), 4)
        w = 12.0
        pos = np.c_[1.5 * np.cos(w * t), 1.5 * np.sin(w * t)]
        vel = np.c_[-1.5 * w * np.sin(w * t), 1.5 * w * np.cos(w * t)]
        acc = np.c_[-1.5 * w * w * np.cos(w * t), -1.5 * w * w * np.sin(w * t)]
        traj = TipTrajectory.from_samples(t, pos, vel, acc)
        st = fl.advance(st, traj.t_end, traj)
        out.append(st)
    return out


@pytest.mark.parametrize("kernels", ["compiled", "numpy"])
def test_a_line_without_leader_eta_steps_bit_for_bit_as_with_the_lines_eta_spelled_out(kernels, monkeypatch):
    """The same SDIRK2 windows (Newton matrix, dampers, work integrals): == to the bit. The
    leader's own η moves them (the test sees the key)."""
    p = bending_line(40, eta=ETA)
    a = _windows(kernels, p, monkeypatch)
    b = _windows(kernels, dataclasses.replace(p, leader_eta=ETA), monkeypatch)
    assert a == b
    c = _windows(kernels, dataclasses.replace(p, leader_eta=LEADER), monkeypatch)
    assert c[-1].work_bend != a[-1].work_bend and not np.array_equal(c[-1].phi, a[-1].phi)
