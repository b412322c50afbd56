"""End-to-end casts: `castsim run` spawns recorder, rod, line and orchestrator as real
processes on loopback (Zenoh peer mode, multicast off, free ports); every process is
stopped by the `castsim` fixture (process group SIGTERM, then SIGKILL).

Tolerances, stated:
- Zenoh vs in-process: the same code on the same inputs; tip samples and forces agree
  to rtol 1e-9 (numpy's SIMD reductions may round differently per memory alignment).
- Recorded tip samples vs the rod solver driven directly: rtol 1e-12.
- Interface energy (∫ −F·v_tip dt vs the line's ΔE − W_air): one-way within 1 % once
  the line has taken real work (0.2 s of the flexible cast, ≈ 11 J; measured 0.26 %).
  Two-way: rod-side interface work vs the line's own tip work within 2 % (the
  coupling's part; measured 0.3-0.5 %); the full balance within 1 % with
  line.dt = 0.1 ms (measured 0.3-0.5 %) and, since the line splits RK4 steps at the
  rod's sample times where its three samples miss the tip's acceleration (`FlyLine`
  ``tip_tol``; before, the line's own energy theorem broke at the paper's 1 ms step:
  4-21 %), also at the paper's steps: explicit within 1.5 %, implicit within 0.5 %
  (measured −0.49 %, −0.26 %; benchmarks/bench_twoway.py).
- Explicit vs implicit (interface Jacobian on), first 0.5 s of the flexible cast: the
  rod-tip paths agree within 5 % of the two-way effect itself (the largest distance
  between the one-way and the implicit tip paths, ≈ 1 m) and within 40 mm (measured
  23-24 mm; 16 mm with the paper's rod: explicit lags the force by one window, first
  order in the window, and the gap is largest in the rod's braked oscillation after
  the stop); the impulse of the line's pull within 10 %
  (measured 3.5-4.5 %); its window-by-window rms difference within 20 % of its peak
  (measured ≈ 9 %: the force spikes at the stop are shifted by the lag).
"""
from __future__ import annotations

import json
import math
import os
import signal
import time

import numpy as np
import pytest

from conftest import join_run, wait_reachable, wait_status
from castsim.protocol import codec, keys
from castsim.protocol.messages import ErrorReply
from castsim.protocol.session import free_tcp_port
from castsim.recorder.reader import Recording
from castsim.services.rigid_rod.kinematics import RigidRod
from castsim.services.rod_fe.solver import Beam, GeneralizedAlpha, Newmark, RodDynamics, TubeSection
from castsim.services.scenario import load_scenario

# The flexible casts here test coupling and transport, not the line's damping: the default's rod
# and stroke with the regularised 120-element line, a tenth of the default's cost.
R = "flexible-regularised"

def run_json(castsim, *args, timeout=180.0) -> dict:
    rc, out, err = castsim.run(*args, "--json", "--quiet", timeout=timeout)
    lines = [ln for ln in out.splitlines() if ln.strip()]
    assert len(lines) == 1, f"stdout must be exactly one JSON object:\n{out}\n{err}"
    doc = json.loads(lines[0])
    doc["_rc"] = rc
    doc["_stderr"] = err
    return doc


def _ok(doc):
    assert doc["_rc"] == 0 and doc["ok"], doc
    return doc


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def _assert_close(a, b, rtol, atol=0.0, what=""):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=rtol, atol=atol, err_msg=what)


def direct_rod(sc) -> RodDynamics:
    """The FE rod built straight from the scenario's numbers (not through the adapter)."""
    r = sc.rod
    secs = [TubeSection(s["length"], s["od_bottom"], s["id_bottom"], s["od_top"], s["id_top"], s["E"])
            for s in r["sections"]]
    beam = Beam.from_tubes(secs, r["n_elements"], overlap=r["overlap"], density=r["density"],
                           poisson=r["poisson"], shear_factor=r["shear_factor"])
    d = sc.drive
    integrator = Newmark() if r["integrator"] == "newmark" else GeneralizedAlpha(r["rho_inf"])
    return RodDynamics(beam, d, dt=r["dt"], integrator=integrator, gravity=sc.gravity,
                       braking_time=d.t2, braking_eta="critical", initial="static")


def _samples(rec: Recording) -> dict[str, np.ndarray]:
    """Committed tip samples, windows in order, stacked (m windows, s samples, ...)."""
    tips = rec.tip()
    return {"t": tips["sample_t"], "pos": tips["sample_pos"], "vel": tips["sample_vel"],
            "acc": tips["sample_acc"], "window": tips["window"], "end_pos": tips["pos"]}


# ---------------------------------------------------------------------- one-way
def test_rigid_one_way_zenoh_equals_in_process_and_the_closed_form(castsim, tmp_path):
    z = _ok(run_json(castsim, "run", "rigid-paper", "--duration", "0.2", "--out", "z.mcap"))
    p = _ok(run_json(castsim, "run", "rigid-paper", "--duration", "0.2", "--out", "p.mcap", "--in-process"))
    assert z["mode"] == "zenoh" and p["mode"] == "in-process" and z["windows"] == p["windows"] == 200
    rz, rp = Recording.open(tmp_path / "z.mcap"), Recording.open(tmp_path / "p.mcap")
    assert rz.finalized and rp.finalized
    sz, sp = _samples(rz), _samples(rp)
    np.testing.assert_array_equal(sz["window"], np.arange(200))
    # the rod's own output: the closed-form rigid-rod tip at every recorded sample time
    rod = RigidRod(2.69, load_scenario("rigid").drive)
    t = sz["t"].ravel()
    pos, vel, acc = rod.samples(t)
    _assert_close(sz["pos"].reshape(-1, 2), pos, 1e-12, 1e-14, "tip pos vs closed form")
    _assert_close(sz["vel"].reshape(-1, 2), vel, 1e-12, 1e-12, "tip vel vs closed form")
    _assert_close(sz["acc"].reshape(-1, 2), acc, 1e-12, 1e-10, "tip acc vs closed form")
    # Zenoh and in-process: the same messages to rounding
    for k in ("t", "pos", "vel", "acc"):
        np.testing.assert_array_equal(sz[k], sp[k])  # the rigid rod is closed form: bitwise
    fz, fp = rz.tip_force(), rp.tip_force()
    _assert_close(fz["force"], fp["force"], 1e-9, 1e-12, "line force zenoh vs in-process")
    dz, dp = rz.line_diagnostics(), rp.line_diagnostics()
    _assert_close(dz["fly_vel"], dp["fly_vel"], 1e-9, 1e-12)
    for key in ("peak_fly_speed", "interface_work", "line_energy_change", "air_work"):
        assert z[key] == pytest.approx(p[key], rel=1e-9), key
    assert abs(z["energy_balance_rel"]) < 0.01
    # the recording carries the effective scenario
    assert "duration = 0.2" in rz.scenario_toml and rz.scenario_name == "rigid-paper"


def test_fe_one_way_recording_equals_the_rod_solver(castsim, tmp_path):
    # flexible-regularised: the default's rod and stroke with the 120-element line (a tenth of the
    # default's cost; the point is the rod and the books, not the line's damping). 0.2 s: through
    # the stroke's peak (t2 = 0.149 s), so the line has taken ~11 J and the energy balance is a real test
    doc = _ok(run_json(castsim, "run", "flexible-regularised", "--duration", "0.2", "--out", "fe.mcap"))
    assert (doc["scenario"], doc["rod"], doc["scheme"], doc["windows"]) == ("flexible-regularised", "fe", "one-way", 200)
    rec = Recording.open(tmp_path / "fe.mcap")
    s = _samples(rec)
    sc = load_scenario("flexible-regularised")
    assert sc.rod["integrator"] == "generalized-alpha"  # the accuracy-matched default rod step
    n_sub = round(sc.coupling.window / sc.rod["dt"])
    assert n_sub == 3 and s["t"].shape == (200, n_sub + 1)  # rod sub-steps per 1 ms window, both ends
    dyn = direct_rod(sc)
    ref = [dyn.advance(k * 1e-3 + 1e-3, n_sub) for k in range(200)]  # the orchestrator's window ends
    _assert_close(s["t"], [[x.t for x in w] for w in ref], 1e-12)
    _assert_close(s["pos"], [[x.pos for x in w] for w in ref], 1e-12, 1e-14, "tip pos vs RodDynamics")
    _assert_close(s["vel"], [[x.vel for x in w] for w in ref], 1e-10, 1e-12, "tip vel vs RodDynamics")
    _assert_close(s["acc"], [[x.acc for x in w] for w in ref], 1e-8, 1e-9, "tip acc vs RodDynamics")
    # The line's own books (its tip work, integrated with its state, vs ΔE − W_air) close
    # tightly; the orchestrator's rod-side ∫ −F·v dt takes the force at the window ends
    # only (linear in between, plus the Jacobian term), good to about 1 % on this cast
    # (measured −1.1 % with the line at 1/3 ms: benchmarks/bench_twoway.py).
    # The converged line runs SDIRK2, whose work integrals (tableau weights over steps not
    # split at the rod's samples) close its books to ≈ 0.7 % here, not RK4's 1e-6 (README-solvers.md).
    line_books = doc["line_work_tip"] - (doc["line_energy_change"] - doc["air_work"] - doc["bend_work"])
    assert abs(line_books) < 1e-2 * doc["line_work_tip"], doc
    assert doc["interface_work"] > 5.0 and abs(doc["energy_balance_rel"]) < 0.015, doc
    rod_shapes = rec.shapes("rod")
    assert len(rod_shapes[0]) == 200 // sc.coupling.shape_every
    # a real cast: the tip moved (back, at first: the rod bends under the stroke) and the
    # line picked up speed
    assert np.linalg.norm(s["end_pos"][-1] - s["end_pos"][0]) > 0.05
    assert doc["peak_fly_speed"] > 0.5


def test_fe_explicit_over_zenoh_equals_in_process(castsim, tmp_path):
    # both through the CLI, so both run with the services' single-threaded BLAS (a
    # multi-threaded dense solve in the test process differs at 1e-6 on the SDIRK2 line)
    z = _ok(run_json(castsim, "run", R, "--coupling", "explicit", "--duration", "0.15", "--out", "ex.mcap"))
    p = _ok(run_json(castsim, "run", R, "--coupling", "explicit", "--duration", "0.15", "--out", "ip.mcap",
                     "--in-process"))
    rz, rp = Recording.open(tmp_path / "ex.mcap"), Recording.open(tmp_path / "ip.mcap")
    sz, sp = _samples(rz), _samples(rp)
    fz, fp = rz.tip_force(), rp.tip_force()
    assert len(sz["pos"]) == len(sp["pos"]) == 150
    _assert_close(sz["pos"], sp["pos"], 1e-9, 1e-12, "explicit tip")
    _assert_close(fz["force"], fp["force"], 1e-9, 1e-10, "explicit force")
    _assert_close(fz["jacobian"], fp["jacobian"], 1e-9, 1e-12)
    for key in ("interface_work", "peak_fly_speed", "line_energy_change"):
        assert z[key] == pytest.approx(p[key], rel=1e-8), key


# ---------------------------------------------------------------------- two-way
@pytest.mark.slow
def test_two_way_half_cast_explicit_and_implicit_agree_and_energy_balances(castsim, tmp_path):
    """≥ 0.5 s of the flexible cast, interface Jacobian on: explicit and implicit at the
    paper's steps, and explicit with line.dt = 0.1 ms for the full energy balance. The
    three casts run side by side (each keeps about one core busy, in lock-step)."""
    runs = {"explicit": ("--coupling", "explicit"), "implicit": ("--coupling", "implicit"),
            "fine": ("--coupling", "explicit", "--set", "line.dt=1e-4"),
            "oneway": ("--coupling", "one-way")}
    procs = {name: castsim.start("run", R, *flags, "--interface-jacobian", "on", "--duration", "0.5",
                                 "--out", f"{name}.mcap", "--run", name, "--json", "--quiet")
             for name, flags in runs.items()}
    docs = {}
    for name, p in procs.items():
        out, err = p.communicate(timeout=280)
        assert p.returncode == 0, err[-3000:]
        docs[name] = json.loads(out)
    ex, im, fine = docs["explicit"], docs["implicit"], docs["fine"]
    del docs["oneway"]  # the reference for how much two-way coupling changes the cast
    assert ex["windows"] == im["windows"] == fine["windows"] == 500
    assert ex["sim_time"] == pytest.approx(0.5)
    recs = {name: Recording.open(tmp_path / f"{name}.mcap") for name in runs}
    # implicit: per-window iterations are recorded and stay small
    st = recs["implicit"].status()
    assert len(st["iterations"]) == 500 and st["iterations"].max() == im["iterations_max"]
    assert im["iterations_mean"] <= 6.0 and im["iterations_max"] <= 15, im
    assert st["residual"].max() <= 1e-6  # every window converged to coupling.tol
    assert ex["iterations_max"] == 1
    # energy at the interface
    for name, d in docs.items():
        work_line = recs[name].line_diagnostics()["work_tip"][-1]
        assert d["interface_work"] > 1.0  # the rod really loads the line (J)
        # rod-side ∫F·v vs the line's own tip work: the coupling's consistency
        assert abs(d["interface_work"] - work_line) <= 0.02 * work_line, (name, d)
    # full balance (line's ΔE − W_air): with line.dt = 0.1 ms, and at the paper's steps
    assert abs(fine["energy_balance_rel"]) <= 0.01, fine
    assert abs(ex["energy_balance_rel"]) <= 0.015 and abs(im["energy_balance_rel"]) <= 0.005, (ex, im)
    # the two schemes agree, to well within the effect of the two-way coupling itself
    pe, pi, p1 = (recs[n].tip()["pos"] for n in ("explicit", "implicit", "oneway"))
    gap = np.linalg.norm(pe - pi, axis=1).max()
    effect = np.linalg.norm(p1 - pi, axis=1).max()  # one-way vs implicit: the line's pull
    assert effect > 0.2, effect  # the rod really feels the line (measured ~1 m)
    assert gap <= 0.05 * effect and gap <= 0.040, (gap, effect)
    fe, fi = recs["explicit"].tip_force()["force"], recs["implicit"].tip_force()["force"]
    impulse_e, impulse_i = fe.sum(axis=0) * 1e-3, fi.sum(axis=0) * 1e-3  # ∫F dt, N s
    assert np.linalg.norm(impulse_i) > 0.1
    assert np.linalg.norm(impulse_e - impulse_i) <= 0.10 * np.linalg.norm(impulse_i), (impulse_e, impulse_i)
    rms = math.sqrt(np.mean(np.sum((fe - fi) ** 2, axis=1)))
    peak = np.linalg.norm(fi, axis=1).max()
    assert peak > 1.0 and rms <= 0.20 * peak, (rms, peak)


def test_plain_explicit_without_jacobian_diverges_with_a_clear_error(castsim, tmp_path):
    t0 = time.monotonic()
    doc = run_json(castsim, "run", R, "--coupling", "explicit", "--interface-jacobian", "off",
                   "--duration", "0.2", "--out", "div.mcap")
    assert doc["_rc"] == 1 and doc["ok"] is False, doc
    msg = doc["error"]
    assert "diverged" in msg and f"window {doc['window']}" in msg and "F = [" in msg, msg
    assert 0 <= doc["window"] < 200 and doc["t"] == pytest.approx((doc["window"] + 1) * 1e-3)
    assert time.monotonic() - t0 < 60
    rec = Recording.open(tmp_path / "div.mcap")  # what was recorded is readable
    assert rec.count(keys.tip("cast")) >= 1


# ---------------------------------------------------------------------- failures
def _query(session, key: str, payload: bytes) -> ErrorReply:
    replies = list(session.get(key, payload=payload, timeout=10.0))
    assert len(replies) == 1, replies
    r = replies[0]
    data = r.ok.payload.to_bytes() if r.ok is not None else r.err.payload.to_bytes()
    return codec.decode(data)


def test_malformed_messages_mid_run_get_error_replies_and_the_run_completes(castsim, tmp_path, run_secret):
    import msgpack

    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    # long enough to still run while the probes arrive, however fast the machine (the
    # rigid-paper cast runs faster than real time)
    p = castsim.start("run", "rigid-paper", "--duration", "4", "--run", "mal", "--listen", ep,
                      "--out", "mal.mcap", "--json", "--quiet", env=run_secret.env())
    with join_run(ep, run_secret) as s:
        wait_status(s, "mal", 50)
        wait_reachable(s, "mal", {"rod", "line", "recorder"})
        # not msgpack at all, on the line's control key
        e1 = _query(s, keys.ctl("mal", "line"), b"\xc1 this is not msgpack")
        assert isinstance(e1, ErrorReply) and e1.code == "decode" and e1.participant == "line"
        # a well-formed map missing a field, on the rod's control key
        bad = msgpack.packb({"v": 1, "type": "step", "window": 3, "iteration": 0, "t0": 0.003})
        e2 = _query(s, keys.ctl("mal", "rod"), bad)
        assert isinstance(e2, ErrorReply) and e2.code == "validation" and e2.field.endswith("dt"), e2
        # (garbage published under the run's root, on any key, ends the run:
        # tests/integration/test_bad_data.py)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 0, err[-3000:]
    doc = json.loads(out)
    assert doc["ok"] and doc["windows"] == 4000
    rec = Recording.open(tmp_path / "mal.mcap")
    assert sum(rec.undecodable(k) for k in rec.keys()) == 0
    assert len(rec.tip()["window"]) == 4000


def test_killing_the_line_ends_the_run_by_its_lost_token(castsim, tmp_path, run_secret):
    """SIGKILL the line mid-run: the orchestrator sees its liveliness token go and the run
    ends, naming the line, long before the 30 s step timeout could have ended it (the
    promise; how soon depends on the machine's load)."""
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    logs = tmp_path / "logs"
    step_timeout = 30.0
    p = castsim.start("run", "rigid-paper", "--duration", "5", "--run", "kill", "--listen", ep,
                      "--set", f"coupling.step_timeout={step_timeout:g}",
                      "--logs", str(logs), "--out", "kill.mcap", "--json", "--quiet", env=run_secret.env())
    with join_run(ep, run_secret) as s:
        wait_status(s, "kill", 100)
    pids = {n: int((logs / f"{n}.pid").read_text()) for n in ("recorder", "rod", "line", "orchestrator")}
    os.kill(pids["line"], signal.SIGKILL)
    t_kill = time.monotonic()
    out, err = p.communicate(timeout=2 * step_timeout)
    elapsed = time.monotonic() - t_kill
    assert p.returncode == 1, (p.returncode, err[-3000:])
    assert elapsed < step_timeout / 2, f"the run took {elapsed:.2f} s to end after the line was killed"
    doc = json.loads(out)
    assert doc["ok"] is False and "line" in doc["error"] and "liveliness token lost" in doc["error"], doc
    assert doc.get("participant") == "line", doc
    rec = Recording.open(tmp_path / "kill.mcap")  # readable, finalized or recovered
    n = len(rec.tip()["window"])
    assert n >= 100
    assert all(_gone(pid) for pid in pids.values()), pids
