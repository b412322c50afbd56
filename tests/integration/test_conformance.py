"""The conformance suite (`castsim.services.conformance`) against our services, the third-party
example line (`examples/spring_line`) and its broken variants (`examples/broken`), and the
example's physics against exact results.

Every service runs as a real process on a private loopback network (free port, peer mode,
multicast off) that `run_conformance` opens and closes; it stops every process it starts.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from castsim.services import cli
from castsim.services.conformance import CHECKS, run_conformance
from castsim.services.cli import conformance as conformance_verb

pytestmark = pytest.mark.timeout(120)

REPO = Path(__file__).resolve().parents[2]
PY = sys.executable
EXAMPLE = f"{PY} {REPO / 'examples' / 'spring_line' / 'spring_line.py'}"
BROKEN = REPO / "examples" / "broken"


def _assert_conformant(report) -> None:
    assert report.ok, report.format()
    assert [r.name for r in report.results] == list(CHECKS[report.role])


@pytest.mark.parametrize("role, command, scenario, windows", [
    ("line", f"{PY} -m castsim line", "flexible-regularised", 10),
    ("rod", f"{PY} -m castsim rod", "flexible-regularised", 10),
    ("rod", f"{PY} -m castsim rigid-rod", "rigid", 10),
], ids=["line", "fe-rod", "rigid-rod"])
def test_our_services_conform(role, command, scenario, windows):
    report = run_conformance(role, command, scenario=scenario, windows=windows, timeout=15.0,
                             run=f"conf-{role}")
    _assert_conformant(report)
    assert report.latency["n"] >= windows and 0 < report.latency["median"] <= report.latency["p95"]
    assert "batch(es) of 3 windows" in report.result("batch").got  # the wire was exercised, not "not offered"
    for check in ("credit", "step-checkpoint"):  # the runtime offers them: exercised too
        assert "not offered" not in report.result(check).got, report.format()
    if "rigid" not in command:  # the rigid rod's state (t) is its drive's: exported, nothing to continue
        assert "bit-identical after the import" in report.result("state-export").got, report.format()


def test_example_line_conforms():
    report = run_conformance("line", EXAMPLE, windows=10, timeout=15.0, run="conf-example")
    _assert_conformant(report)


def test_example_line_conforms_with_environment_only():
    # the contract's other half: no flags, CASTSIM_RUN / CASTSIM_ZENOH_* alone
    report = run_conformance("line", EXAMPLE, windows=3, timeout=15.0, run="conf-env", env_only=True)
    _assert_conformant(report)


@pytest.mark.parametrize("variant, first_failure, only", [
    ("wrong_version", "version", True),
    ("nondeterministic_restore", "restore-determinism", True),
    ("dies_on_bad_message", "malformed-not-msgpack", False),
    ("never_acks", "configure", False),
    ("batch_not_sent", "batch", True),  # says info["batch"] = 1, puts one message per window
])
def test_broken_variant_fails_the_named_check(variant, first_failure, only):
    report = run_conformance("line", f"{PY} {BROKEN / (variant + '.py')}", windows=3, timeout=10.0,
                             run=f"broken-{variant.replace('_', '-')}")
    assert not report.ok
    failed = report.failed
    assert failed and failed[0] == first_failure, report.format()
    if only:
        assert failed == [first_failure], report.format()
    r = report.result(first_failure)
    assert r.status == "FAIL" and r.expected and r.got
    if variant == "never_acks":
        assert "no reply" in r.got
    if variant == "dies_on_bad_message":
        assert "exited with code 1" in report.result("malformed-sample").got


BAD_LINE = Path(__file__).resolve().parent / "standins" / "bad_line.py"
#: the checks a run fails on at once, or that break a restart, each with the misbehaviour
#: of `standins/bad_line.py` it must catch and a word of what it says
MISBEHAVIOURS = {
    "credit": ("credit-ignored", "info['windows'] = None"),
    "step-checkpoint": ("step-flags-ignored", "Step.t0"),
    "state-export": ("export-lossy", "after the import"),
    "one-reply": ("double-reply", "with 2 replies"),
    "own-keys": ("wrong-key", "line/diag"),
    "finite-data": ("nan-extra", "non-finite"),
    "shape-cadence": ("shape-off-by-one", "no Shape after window(s) [1,"),
    "authenticated-join": ("ignore-secret", "CASTSIM_ZENOH_SECRET_FILE"),
}


def test_each_new_check_fails_its_misbehaving_line():
    """All the misbehaviours on at once, each confined to its own check: exactly those
    eight checks fail, each saying what it saw; every other check still passes."""
    modes = ",".join(m for m, _ in MISBEHAVIOURS.values()) + ",force-wrong-key"  # own-keys: a type off its key
    report = run_conformance("line", f"{PY} {BAD_LINE} --at 2 --misbehave {modes}", windows=5, timeout=8.0,
                             run="conf-misbehave")
    assert report.failed == [c for c in CHECKS["line"] if c in MISBEHAVIOURS], report.format()
    assert not report.skipped
    for check, (_, says) in MISBEHAVIOURS.items():
        assert says in report.result(check).got, report.format()
    assert "'tip_force' on castsim/conf-misbehave/line/diagnostics" in report.result("own-keys").got



def test_cli_lines_summary_and_exit_codes(tmp_path):
    cmd = [PY, "-m", "castsim.services.conformance", "--role", "rod", "--command", f"{PY} -m castsim rigid-rod",
           "--scenario", "rigid", "--windows", "3", "--run", "conf-cli"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=90)
    assert done.returncode == 0, done.stdout + done.stderr
    lines = done.stdout.splitlines()
    checks = [ln.split()[1] for ln in lines if ln.startswith(("PASS ", "FAIL ", "SKIP "))]
    assert checks == list(CHECKS["rod"])
    assert all(ln.startswith("PASS ") and "expected:" in ln and "got:" in ln for ln in lines[1:-1])
    assert lines[-1].startswith(f"summary: {len(checks)}/{len(checks)} passed")

    missing = subprocess.run([PY, "-m", "castsim.services.conformance", "--role", "line", "--json", "--command",
                              str(tmp_path / "no-such-service")], capture_output=True, text=True, timeout=60)
    assert missing.returncode == 1
    obj = json.loads(missing.stdout)
    assert obj["ok"] is False and obj["failed"] == ["launch"]
    assert [c["name"] for c in obj["checks"]] == list(CHECKS["line"])
    assert obj["checks"][0]["status"] == "FAIL" and "No such file" in obj["checks"][0]["got"]
    assert {c["status"] for c in obj["checks"][1:]} == {"SKIP"}

    # the `castsim conformance` registration (services/cli/__init__.py registers the verb)
    argv = ["conformance", "--role", "line", "--command", "x", "--timeout", "2"]
    args = cli.build_parser(argv).parse_args(argv)
    assert args.func is conformance_verb.main and args.timeout == 2.0 and args.windows == 20

    bad = subprocess.run([PY, "-m", "castsim.services.conformance", "--role", "line", "--command", "x",
                          "--timeout", "-1"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--timeout" in bad.stderr


# ---------------------------------------------------------------- the example's physics
sys.path.insert(0, str(REPO / "examples" / "spring_line"))
import chain  # noqa: E402


def test_example_chain_hangs_in_exact_static_equilibrium():
    """Hanging from a fixed tip with each spring pre-stretched by the weight below it, the
    chain must stay at rest and pull the tip down with exactly its whole weight."""
    p = chain.ChainParams.from_section({"air": False, "n_elements": 12}, 9.81)
    below = np.cumsum(p.masses[::-1])[::-1][1:] * p.g          # weight under each segment
    seg = p.rest * (1.0 + below / p.EA)                        # T = EA (l/l0 − 1)
    y = -np.concatenate(([0.0], np.cumsum(seg)))
    st = chain.ChainState(0.0, np.column_stack((np.zeros_like(y), y)), np.zeros((p.n + 1, 2)))
    fixed = lambda t: (np.zeros(2), np.zeros(2), np.zeros(2))  # noqa: E731
    for k in range(20):
        st = chain.advance(p, st, (k + 1) * 1e-3, fixed)
    np.testing.assert_allclose(chain.tip_force(p, st, np.zeros(2)), [0.0, -p.total_mass * p.g],
                               rtol=1e-9, atol=1e-12)
    assert np.max(np.abs(st.vel)) < 1e-9
    assert p.total_mass == pytest.approx(1158.0 * math.pi * np.sum(
        (0.52e-3 + (0.30e-3 - 0.52e-3) * np.clip(((np.arange(12) + 0.5) * 10 / 12 - 8) / 2, 0, 1)) ** 2 * 10 / 12),
        rel=1e-12)


def test_example_chain_energy_balance_under_a_cast():
    """Driven by the rigid rod of the paper's cast: ΔE = W_tip + W_air − dissipated, the
    residual shrinking as the sub-step does (first-order, symplectic Euler)."""
    from castsim.services.rigid_rod.kinematics import RigidRod
    from castsim.services.scenario import load_scenario

    sc = load_scenario("rigid")
    rod = RigidRod(2.69, sc.drive)
    residuals = []
    for h in (1e-4, 5e-5):
        p = chain.ChainParams.from_section({**sc.line, "n_elements": 15}, sc.gravity, substep=h)
        st = chain.ChainState.straight(p, rod.tip(0.0)[0])
        e0 = sum(chain.energies(p, st))
        for k in range(120):
            st = chain.advance(p, st, (k + 1) * 1e-3, rod.tip)
        de = sum(chain.energies(p, st)) - e0
        residuals.append(de - (st.work_tip + st.work_air - st.dissipated))
        assert st.work_tip > 0.5 and st.work_air < 0 and st.dissipated >= 0
    assert abs(residuals[0]) < 0.005 * st.work_tip, residuals      # measured 0.14 %
    assert 0.4 < residuals[1] / residuals[0] < 0.6, residuals        # halves with h: order 1
