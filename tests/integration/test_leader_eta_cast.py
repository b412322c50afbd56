"""A scenario without `line.leader_eta` casts bit for bit as with the line's η spelled out
there (the leader's dampers then are the single-η line's, in the same operations), with the
compiled kernels and with the numpy reference; the leader's own η moves the cast."""
from __future__ import annotations

import numpy as np
import pytest

from castsim.recorder.reader import Recording
from castsim.services.launcher import launch_in_process
from castsim.services.scenario import load_scenario

#: into the stroke (60 ms), the leader bending; numpy's dense Newton matrix on a coarser line
RUN = {"compiled": {"run.duration": 0.06}, "numpy": {"run.duration": 0.06, "line.n_elements": 30}}


def _cast(tmp_path, name: str, overrides: dict) -> dict[str, np.ndarray]:
    sc = load_scenario("flexible-regularised").with_overrides(overrides)
    path = tmp_path / f"{name}.mcap"
    launch_in_process(sc, run=name, out=path)
    rec = Recording.open(path)
    t, nodes = rec.shapes("line")
    out = {f"diag.{k}": v for k, v in rec.line_diagnostics().items()}
    out.update({f"tip.{k}": v for k, v in rec.tip().items()})
    return {**out, "shape.t": t, "shape.nodes": nodes}


@pytest.mark.parametrize("kernels", ["compiled", "numpy"])
def test_unset_leader_eta_is_the_cast_of_the_lines_eta_bit_for_bit(tmp_path, monkeypatch, kernels):
    monkeypatch.setenv("CASTSIM_KERNELS", kernels)
    eta = load_scenario("flexible-regularised").line["eta"]
    short = RUN[kernels]
    unset = _cast(tmp_path, "unset", short)
    same = _cast(tmp_path, "same", {**short, "line.leader_eta": eta})
    assert unset.keys() == same.keys() and len(unset["shape.t"]) >= 10
    for k in unset:
        np.testing.assert_array_equal(unset[k], same[k], err_msg=k)
    own = _cast(tmp_path, "own", {**short, "line.leader_eta": 1e-3})
    assert not np.array_equal(own["shape.nodes"], unset["shape.nodes"])   # the key reaches the solver
