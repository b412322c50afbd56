"""Coupling schemes on analytic stand-ins (see orch_standins.py): a light "rod" mass on a
driven spring carrying a heavy "line" (a rigid added mass plus a mass on a spring),
checked against the closed-form monolithic solution."""
from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

from orch_standins import (
    MassSpringLine, Params, SpringRod, exact_coupled, exact_rod_alone, scenario,
)
from castsim.protocol.messages import Status, Step, TipForce
from castsim.services.adapter import AdapterError
from castsim.services.orchestrator.coupling import (
    CouplingDiverged, CouplingError, NotConverged, run_cast,
)
from castsim.services.orchestrator.inprocess import InProcessProxy
from castsim.services.orchestrator.proxy import ParticipantFailed

P = Params()


class Spy(InProcessProxy):
    """InProcessProxy that logs every request."""

    def __init__(self, name, adapter, log):
        super().__init__(name, adapter)
        self.log = log
        self.steps: list[Step] = []
        self.outs: list = []

    def configure(self, msg):
        self.log.append((self.name, "configure"))
        return super().configure(msg)

    def step(self, msg, inputs=()):
        self.steps.append(msg)
        out = super().step(msg, inputs)
        self.outs.append(out)
        return out

    def checkpoint(self, window):
        self.log.append((self.name, "checkpoint", window))
        return super().checkpoint(window)

    def restore(self, window):
        self.log.append((self.name, "restore", window))
        return super().restore(window)

    def finish(self, reason="completed"):
        self.log.append((self.name, "finish", reason))
        return super().finish(reason)


def cast(duration=0.2, rod_kw=None, **coupling):
    """Run the stand-ins; return (result, rod adapter, line adapter, spies, log)."""
    sc = scenario(duration, **coupling)
    rod, line = SpringRod(P, **(rod_kw or {})), MassSpringLine(P)
    log: list = []
    rp, lp = Spy("rod", rod, log), Spy("line", line, log)
    res = run_cast(sc, rp, lp)
    return res, rod, line, (rp, lp), log


def rod_error(rod, t):
    return float(np.linalg.norm(rod.state["x"] - exact_coupled(P, [t])["x_r"][0]))


# ------------------------------------------------------------------------- one-way
def test_one_way_rod_gets_no_load_and_follows_the_rod_alone():
    res, rod, line, (rp, lp), _ = cast(0.2, scheme="one-way")
    assert all(s.force0.size == 0 and s.force1.size == 0 and not s.use_jacobian for s in rp.steps)
    assert len(rp.steps) == len(lp.steps) == 200
    err = np.linalg.norm(rod.state["x"] - exact_rod_alone(P, [0.2])[0])
    assert err < 5e-5  # Newmark at 0.25 ms on a 11 Hz oscillator
    # coupled motion differs by centimetres: the load really is absent
    assert np.linalg.norm(rod.state["x"] - exact_coupled(P, [0.2])["x_r"][0]) > 1e-2
    assert res.iterations.tolist() == [1] * 200 and res.scheme == "one-way"


# ------------------------------------------------------------------------ explicit
def test_plain_explicit_diverges_and_names_the_window():
    log: list = []
    rod, line = SpringRod(P), MassSpringLine(P)
    with pytest.raises(CouplingDiverged) as ei:
        run_cast(scenario(0.2, scheme="explicit", interface_jacobian=False),
                 Spy("rod", rod, log), Spy("line", line, log))
    e = ei.value
    assert 1 <= e.window < 15  # added mass 4x the rod mass: amplification ~4 per window
    assert e.t == pytest.approx((e.window + 1) * 1e-3)
    assert np.linalg.norm(e.force) > 50.0
    assert f"window {e.window}" in str(e) and "N" in str(e) and "max_force" in str(e)
    # both participants were told the run failed
    assert [x[0] for x in log if x[1] == "finish"] == ["rod", "line"]
    assert all(x[2].startswith("failed") for x in log if x[1] == "finish")


def test_explicit_with_jacobian_is_stable_and_first_order():
    errs = []
    for w in (2e-3, 1e-3, 5e-4):
        res, rod, _, (rp, _), _ = cast(0.2, scheme="explicit", window=w)
        assert res.iterations.max() == 1
        errs.append(rod_error(rod, 0.2))
        # from window 1 on the rod gets the line's previous force and its Jacobian
        s = rp.steps[5]
        assert s.use_jacobian and np.allclose(s.jacobian, -P.m_a * np.eye(2))
        assert np.array_equal(s.force0, s.force1) and np.array_equal(s.acc0, s.acc1)
    assert errs[0] < 1e-2
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    assert all(1.6 < r < 2.6 for r in ratios), (errs, ratios)


def test_explicit_without_tip_samples_uses_window_ends():
    res, rod, _, _, _ = cast(0.1, scheme="explicit", rod_kw={"no_samples": True})
    assert rod_error(rod, 0.1) < 5e-3
    assert abs(res.energy_balance_rel) < 5e-3


# ------------------------------------------------------------------------ implicit
def test_implicit_converges_to_the_monolithic_solution_second_order():
    errs = []
    for w in (2e-3, 1e-3):
        res, rod, _, _, log = cast(0.2, scheme="implicit", window=w, relaxation="aitken", tol=1e-10)
        assert np.all(res.residuals <= 1e-10)
        errs.append(rod_error(rod, 0.2))
        n = round(0.2 / w)
        assert sum(1 for x in log if x[:2] == ("rod", "checkpoint")) == n
        assert sum(1 for x in log if x[:2] == ("rod", "restore")) == int(res.iterations.sum()) - n
    assert errs[1] < 1e-5
    assert 3.3 < errs[0] / errs[1] < 4.7, errs


@pytest.mark.parametrize("jac", [True, False])
def test_iterations_decrease_constant_aitken_iqn(jac, capsys):
    omega = 0.5 if jac else 0.15  # without J the map's gain is ≈ −(1 + m_a/m_r): ω < 0.4
    means, finals = {}, {}
    for rel in ("constant", "aitken", "iqn-ils"):
        res, rod, _, _, _ = cast(0.1, scheme="implicit", relaxation=rel, omega=omega,
                                 interface_jacobian=jac, tol=1e-8, max_iterations=100)
        means[rel] = res.iterations.mean()
        finals[rel] = rod.state["x"].copy()
        assert np.all(res.residuals <= 1e-8)
    with capsys.disabled():
        print(f"\n  stand-in implicit iterations/window (J {'on' if jac else 'off'}): "
              + ", ".join(f"{k} {v:.2f}" for k, v in means.items()))
    assert means["constant"] > means["aitken"] > means["iqn-ils"]
    # same converged solution whatever the relaxation, and it is the monolithic one
    for rel in ("aitken", "iqn-ils"):
        assert np.linalg.norm(finals[rel] - finals["constant"]) < 1e-7
    assert np.linalg.norm(finals["iqn-ils"] - exact_coupled(P, [0.1])["x_r"][0]) < 1e-4


def test_implicit_constant_relaxation_too_large_without_jacobian_diverges():
    with pytest.raises(CouplingDiverged) as ei:
        cast(0.1, scheme="implicit", relaxation="constant", omega=0.5, interface_jacobian=False,
             tol=1e-8, max_iterations=100)
    assert ei.value.window == 0


def test_not_converged_at_the_cap_and_continue():
    with pytest.raises(NotConverged) as ei:
        cast(0.05, scheme="implicit", relaxation="constant", tol=1e-12, max_iterations=3)
    e = ei.value
    assert (e.window, e.iterations) == (0, 3) and e.residual > 1e-12
    assert "window 0" in str(e) and "3 iterations" in str(e)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        res, *_ = cast(0.05, scheme="implicit", relaxation="constant", tol=1e-12, max_iterations=3,
                       on_max_iterations="continue")
    assert res.unconverged_windows == 50 and res.iterations.tolist() == [3] * 50
    assert len([x for x in w if issubclass(x.category, RuntimeWarning)]) == 50


def test_implicit_hands_the_rod_the_committed_start_and_relaxed_end():
    published = []
    sc = scenario(0.02, scheme="implicit", relaxation="aitken", tol=1e-9)
    log: list = []
    rp, lp = Spy("rod", SpringRod(P), log), Spy("line", MassSpringLine(P), log)
    run_cast(sc, rp, lp, publish=published.append)
    forces = [m for m in published if isinstance(m, TipForce)]
    statuses = [m for m in published if isinstance(m, Status)]
    assert len(forces) == len(rp.steps)  # one relaxed force per rod solve
    assert [s.window for s in statuses] == list(range(20))
    by_window: dict = {}
    for s, f in zip(rp.steps, forces):
        assert (f.window, f.iteration) == (s.window, s.iteration)
        assert np.array_equal(f.force, s.force1) and np.array_equal(f.acc_ref, s.acc1)
        by_window.setdefault(s.window, []).append(s)
    line_force = {}  # window -> the line's force of its last (committed) solve
    for s, out in zip(lp.steps, lp.outs):
        line_force[s.window] = next(m for m in out if isinstance(m, TipForce))
    for k in range(1, 20):
        assert [s.iteration for s in by_window[k]] == list(range(len(by_window[k])))
        # force0/acc0 of window k = what the line returned for the committed window k-1
        for s in by_window[k]:
            assert np.array_equal(s.force0, line_force[k - 1].force)
            assert np.array_equal(s.acc0, line_force[k - 1].acc_ref)
        # converged: the rod's end load F1 + J (a_end - acc1) equals the line's force
        s = by_window[k][-1]
        tip = rp.outs[rp.steps.index(s)][0]
        applied = s.force1 + s.jacobian @ (tip.acc - s.acc1)
        assert np.linalg.norm(applied - line_force[k].force) <= 1e-9 * max(np.linalg.norm(applied), 1e-2)


# -------------------------------------------------------------------------- energy
@pytest.mark.parametrize("scheme", ["one-way", "explicit", "implicit"])
def test_interface_energy_balance(scheme):
    rels = []
    for w in (2e-3, 1e-3):
        res, *_ = cast(0.2, scheme=scheme, window=w, tol=1e-10)
        ref = res.line_energy_change - res.air_work
        assert res.air_work < 0 and abs(ref) > 1e-3
        rels.append(abs(res.energy_balance_rel))
    assert rels[1] < 2e-3
    assert rels[0] / rels[1] > 2.5  # the interface integral converges (≈ second order)


def test_peak_fly_speed_matches_exact():
    res, *_ = cast(0.2, scheme="implicit", tol=1e-10)
    t = np.arange(1, 201) * 1e-3
    v2 = np.linalg.norm(exact_coupled(P, t)["v_2"], axis=1)
    assert res.peak_fly_speed == pytest.approx(v2.max(), rel=1e-3)
    assert res.peak_fly_time == pytest.approx(t[np.argmax(v2)], abs=1.5e-3)
    d = res.to_dict()
    json.dumps(d)
    assert d["windows"] == 200 and d["iterations_total"] == int(res.iterations.sum())
    assert d["real_time_factor"] == pytest.approx(0.2 / res.wall_time)


# ------------------------------------------------------------------------ failures
class FailingLine(MassSpringLine):
    def step(self, msg, inputs):
        if msg.window == 5:
            raise AdapterError("chain blew up: Newton residual 1e9 > 1e-8", field="LineState.phi")
        return super().step(msg, inputs)


def test_participant_failure_names_it_and_finishes_the_others():
    log: list = []
    rec = Spy("recorder", MassSpringLine(P), log)
    with pytest.raises(ParticipantFailed) as ei:
        run_cast(scenario(0.02, scheme="explicit"), Spy("rod", SpringRod(P), log),
                 Spy("line", FailingLine(P), log), recorder=rec)
    e = ei.value
    assert (e.participant, e.window) == ("line", 5) and e.t == pytest.approx(0.005)
    assert "LineState.phi" in str(e)
    fin = [x[0] for x in log if x[1] == "finish"]
    assert fin == ["rod", "recorder"]  # not the failed line; recorder last


def test_recorder_configured_after_the_participants_whose_sessions_it_checks_finished_last():
    log: list = []
    rec = Spy("recorder", MassSpringLine(P), log)
    run_cast(scenario(0.01, scheme="one-way"), Spy("rod", SpringRod(P), log),
             Spy("line", MassSpringLine(P), log), recorder=rec)
    cfg = [x[0] for x in log if x[1] == "configure"]
    fin = [x[0] for x in log if x[1] == "finish"]
    # the recorder's Configure names the rod's and line's sessions, so it comes after theirs
    assert cfg == ["rod", "line", "recorder"] and fin == ["rod", "line", "recorder"]
    assert all(x[2] == "completed" for x in log if x[1] == "finish")


def test_bad_scheme_is_rejected():
    with pytest.raises(CouplingError, match="coupling.scheme"):
        cast(0.01, scheme="gauss-seidel")


def test_status_callback_per_window():
    seen = []
    sc = scenario(0.01, scheme="explicit")
    run_cast(sc, InProcessProxy("rod", SpringRod(P)), InProcessProxy("line", MassSpringLine(P)),
             on_status=seen.append)
    assert [s.window for s in seen] == list(range(10))
    assert all(s.iterations == 1 and math.isfinite(s.residual) and s.scheme == "explicit" for s in seen)
    assert all(b.wall_time >= a.wall_time for a, b in zip(seen, seen[1:]))


# ---------------------------------------------------------------------- pipelining
class MailboxLine(InProcessProxy):
    """A line that, like a Zenoh participant, gets the tip from a mailbox the rod fills
    (a stand-in for the subscription), so run_cast may pipeline its requests."""

    needs_inputs = False

    def __init__(self, adapter, box, timeout=5.0):
        super().__init__("line", adapter)
        self.box = box
        self.timeout = timeout
        self.started_before_tip = 0

    def step(self, msg, inputs=()):
        import threading
        key = (msg.window, msg.iteration)
        with self.box["cond"]:
            if key not in self.box["tips"]:
                self.started_before_tip += 1
            if not self.box["cond"].wait_for(lambda: key in self.box["tips"], self.timeout):
                raise ParticipantFailed("line", msg.window, msg.t0, "no tip")
            tip = self.box["tips"].pop(key)
        assert threading.current_thread().name == "castsim-line-requests"
        return super().step(msg, [tip])


def mailbox():
    import threading
    box = {"cond": threading.Condition(), "tips": {}}

    def post(m):
        if m.TYPE == "tip_kinematics":
            with box["cond"]:
                box["tips"][(m.window, m.iteration)] = m
                box["cond"].notify_all()
    return box, post


class SlowRod(SpringRod):
    def step(self, msg, inputs):
        import time
        time.sleep(0.002)  # the line's request goes out while the rod still works
        if msg.window == getattr(self, "fail_at", -1):
            raise AdapterError("rod Newton diverged", field="RodState.q")
        return super().step(msg, inputs)


@pytest.mark.parametrize("scheme", ["explicit", "implicit"])
def test_pipelined_requests_give_the_same_cast(scheme):
    seq, *_ = cast(0.03, scheme=scheme, tol=1e-9)
    box, post = mailbox()
    line = MailboxLine(MassSpringLine(P), box)
    res = run_cast(scenario(0.03, scheme=scheme, tol=1e-9),
                   InProcessProxy("rod", SlowRod(P), on_message=post), line)
    assert line.started_before_tip > 0  # really concurrent
    assert res.iterations.tolist() == seq.iterations.tolist()
    assert res.interface_work == seq.interface_work and res.peak_fly_speed == seq.peak_fly_speed


def test_pipelined_rod_failure_does_not_wait_for_the_line():
    import time
    box, post = mailbox()
    rod = SlowRod(P)
    rod.fail_at = 3
    log: list = []
    line = MailboxLine(MassSpringLine(P), box, timeout=10.0)
    t0 = time.monotonic()
    with pytest.raises(ParticipantFailed) as ei:
        run_cast(scenario(0.03, scheme="explicit"), InProcessProxy("rod", rod, on_message=post), line,
                 recorder=Spy("recorder", MassSpringLine(P), log))
    assert ei.value.participant == "rod" and ei.value.window == 3
    assert time.monotonic() - t0 < 5.0  # did not sit out the line's 10 s input wait
    assert [x[0] for x in log if x[1] == "finish"] == ["recorder"]
