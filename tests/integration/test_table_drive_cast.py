"""A cast driven by a table (PCHIP angle + a smoothstep haul) over real processes on loopback:
the recorded tip is the rigid rod's closed form on the moving butt, and the FE rod's samples
are the solver's driven directly by the same drive (Configure carried the table intact)."""
from __future__ import annotations

import re

import numpy as np

from test_cast import _ok, _samples, direct_rod, run_json
from castsim.recorder.reader import Recording
from castsim.services.rigid_rod.kinematics import RigidRod
from castsim.services.scenario import load_scenario, scenario_file

TABLE = '''[drive]
model = "table"
t = [0.0, 0.01, 0.02, 0.04]
angle_deg = [60.0, 62.0, 70.0, 75.0]

[drive.hand]
start = [-0.3, 0.0]
stop = [-0.25, 0.02]
t_start = 0.0
t_stop = 0.04

'''


def _write(tmp_path, name: str):
    text = re.sub(r"\[drive\].*?\n\n", TABLE, scenario_file(name).read_text(), count=1, flags=re.S)
    path = tmp_path / f"{name}-table.toml"
    path.write_text(text)
    return path


def test_a_table_drive_rigid_cast_follows_the_moving_butt(castsim, tmp_path):
    path = _write(tmp_path, "rigid")
    _ok(run_json(castsim, "run", str(path), "--duration", "0.03", "--out", "rt.mcap"))
    s = _samples(Recording.open(tmp_path / "rt.mcap"))
    sc = load_scenario(str(path))
    pos, vel, acc = RigidRod(sc.rod["length"], sc.drive).samples(s["t"].ravel())
    np.testing.assert_allclose(s["pos"].reshape(-1, 2), pos, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(s["vel"].reshape(-1, 2), vel, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(s["acc"].reshape(-1, 2), acc, rtol=1e-12, atol=1e-10)
    assert abs(pos[0, 0] - pos[-1, 0]) > 0.05  # the butt did move


def test_a_table_drive_fe_cast_is_the_solver_driven_directly(castsim, tmp_path):
    path = _write(tmp_path, "flexible-regularised")
    _ok(run_json(castsim, "run", str(path), "--duration", "0.01", "--out", "ft.mcap"))
    s = _samples(Recording.open(tmp_path / "ft.mcap"))
    dyn = direct_rod(load_scenario(str(path)))
    n_sub = s["t"].shape[1] - 1
    got = []
    for w in range(s["t"].shape[0]):
        got.append(dyn.advance(float(s["t"][w, -1]), n_sub))
    pos = np.array([[x.pos for x in win] for win in got])
    np.testing.assert_allclose(s["pos"], pos, rtol=1e-12, atol=1e-14)
