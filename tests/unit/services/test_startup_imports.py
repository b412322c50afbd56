"""Lean start-up: what each process must not import before it needs it (issue 13 item 4).

Each check runs a fresh interpreter and looks at ``sys.modules`` afterwards, since an
import made earlier by the test session would hide the one under test.
"""
import json
import subprocess
import sys

import pytest


def _loaded(code: str, modules: tuple[str, ...]) -> dict[str, bool]:
    probe = f"{code}\nimport json, sys\nprint(json.dumps({{m: m in sys.modules for m in {modules!r}}}))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_line_service_start_up_does_not_import_scipy_integrate():
    # what the line process loads up to its first window: service, adapter, solver, a Configure
    code = ("import castsim.services.fly_line.service, castsim.services.fly_line.adapter\n"
            "from castsim.services.scenario import load_scenario\n"
            "from castsim.services.fly_line.adapter import FlyLineAdapter\n"
            "FlyLineAdapter().configure(load_scenario('flexible').configure('r', 'line'))\n")
    got = _loaded(code, ("scipy.integrate", "castsim.services.fly_line.solver.chain"))
    assert got["castsim.services.fly_line.solver.chain"], "the probe did not load the line solver"
    assert not got["scipy.integrate"]


@pytest.mark.parametrize("argv", [["run", "--check"], ["run", "rigid", "--check", "--json"]])
def test_run_check_imports_no_numpy(argv):
    code = ("import contextlib, io\nfrom castsim.services.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            f"    assert main({argv!r}) == 0\n")
    got = _loaded(code, ("numpy", "importlib.metadata", "castsim.protocol.codec", "castsim.services.launcher"))
    assert got == {"numpy": False, "importlib.metadata": False, "castsim.protocol.codec": False,
                   "castsim.services.launcher": True}


def test_recorder_service_does_not_import_the_reader():
    got = _loaded("import castsim.recorder.service", ("castsim.recorder.reader", "castsim.recorder.writer"))
    assert got == {"castsim.recorder.reader": False, "castsim.recorder.writer": True}


def test_lazy_package_names_still_resolve():
    code = ("import castsim.protocol as p, castsim.recorder as r\n"
            "assert p.encode is __import__('castsim.protocol.codec', fromlist=['x']).encode\n"
            "assert r.Recording.__module__ == 'castsim.recorder.reader'\n"
            "from castsim.protocol import Configure, decode, ValidationError\n"
            "from castsim.recorder import McapRecorder, RecorderError\n"
            "assert set(p.__all__) <= set(dir(p)) and set(r.__all__) <= set(dir(r))\n"
            "try:\n    p.nothing\nexcept AttributeError:\n    pass\nelse:\n    raise SystemExit(3)\n")
    got = _loaded(code, ("numpy",))
    assert got["numpy"]  # the codec (and numpy) came in when its names were used


def test_version_still_printed():
    out = subprocess.run([sys.executable, "-m", "castsim", "--version"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.startswith("castsim ") and len(out.stdout.split()) == 2


def test_a_sweep_case_outlasts_its_launchers_stop_without_importing_the_launcher():
    """`cases.STOP_GRACE` is derived from the launcher's graces (`castsim.services.stop_grace`):
    a case stopped by its sweep has the time its own launcher takes to stop and finalize."""
    code = ("import castsim.services.sweep.cases as c\nimport sys\n"
            "assert 'castsim.services.launcher' not in sys.modules, 'cases imported the launcher'\n"
            "import castsim.services.launcher as l\n"
            "assert c.STOP_GRACE > l.TERM_GRACE + l.FINALIZE_GRACE, (c.STOP_GRACE, l.TERM_GRACE, l.FINALIZE_GRACE)\n")
    got = _loaded(code, ("castsim.services.launcher",))
    assert got["castsim.services.launcher"]
