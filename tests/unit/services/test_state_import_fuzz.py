"""A mutation fuzz of every field of each built-in solver's exported state (issue 20,
item 2), through the participant's control handler (the code a participant process
runs on a Restore): every mutation of tests/state_mutations.py (bounds, signs, NaN, inf,
huge values, wrong lengths, shapes, dtypes and layouts, deleted and added fields) gives
an ErrorReply of code "validation" naming ``Restore.state.<field>``, or is taken and the
next Step answers (an Ack, or a "solver" ErrorReply when the solver cannot step from
that state); never an exception, and a good Restore afterwards steps bit for bit as the
reference. The same full set through real processes over Zenoh (without the rod's tip
load): tests/integration/test_state_fuzz.py.
"""
from __future__ import annotations


import pytest

from castsim.protocol import codec
from castsim.protocol.messages import Ack, Checkpoint, ErrorReply, Restore, Step, TipKinematics
from castsim.services.adapter import make_adapter
from castsim.services.participant import ControlHandler
from castsim.services.scenario import load_scenario
from state_mutations import mutations

K = 3  # windows stepped before the export; the fuzzed Restore is of window K


def _scenario(kind):
    if kind == "fe":
        return load_scenario("flexible").with_overrides({"rod.n_elements": 6, "line.n_elements": 8})
    return load_scenario("rigid").with_overrides({"line.n_elements": 8})


class Solver:
    """One participant (a ControlHandler round an adapter) with the rod's tips it needs."""

    def __init__(self, kind, tips):
        sc = _scenario("fe" if kind.startswith("fe") else "rigid")
        self.w = sc.coupling.window
        self.role = "line" if kind == "line" else "rod"
        self.use_jacobian = kind == "fe+J"
        self.published = []
        self.tips = tips
        adapter = make_adapter({"fe": "fe", "fe+J": "fe", "rigid": "rigid", "line": "line"}[kind])
        self.h = ControlHandler(adapter, name=self.role, run="x", publish=lambda m, d: self.published.append(d),
                                inputs_for=lambda st: (self.tips[st.window],) if self.role == "line" else (),
                                log=lambda t: None)
        self.ask(sc.configure("x", self.role))
        self.schema, self.dims = adapter.state_schema, adapter.state_dims()

    def send(self, msg):
        reply, _ = self.h.handle(codec.encode(msg))
        return codec.decode(reply)

    def ask(self, msg):
        ans = self.send(msg)
        assert isinstance(ans, Ack), ans
        return ans

    def step(self, k):
        self.published.clear()
        force = dict(force0=[1.0, -0.5], force1=[1.2, -0.4], acc0=[0.0, 0.0], acc1=[1.0, 0.0],
                     jacobian=[[-0.01, 0.0], [0.0, -0.01]]) if self.use_jacobian else {}
        ans = self.send(Step(window=k, iteration=0, t0=k * self.w, dt=self.w, use_jacobian=self.use_jacobian,
                             **force))
        return ans, list(self.published)


@pytest.fixture(scope="module")
def exported():
    """kind -> (envelope of window K, what window K's Step published after it)."""
    out = {}
    for rod_kind in ("fe", "fe+J", "rigid"):
        rod = Solver(rod_kind, {})
        tips = {}
        for k in range(K + 1):
            if k == K:
                state = rod.ask(Checkpoint(window=K, export=True)).info["state"]
            ans, pub = rod.step(k)
            assert isinstance(ans, Ack), ans
            tips[k] = next(codec.decode(d) for d in pub if isinstance(codec.decode(d), TipKinematics))
            if k == K:
                out[rod_kind] = (state, pub, tips)
    tips = out["rigid"][2]
    line = Solver("line", tips)
    for k in range(K):
        line.step(k)
    state = line.ask(Checkpoint(window=K, export=True)).info["state"]
    out["line"] = (state, line.step(K)[1], tips)
    return out


@pytest.mark.parametrize("kind", ["fe", "fe+J", "rigid", "line"])
def test_every_mutation_of_every_field_is_refused_naming_it_or_steps(kind, exported):
    state, want, tips = exported[kind]
    p = Solver(kind, tips)
    cases = list(mutations(state, p.schema, p.dims))
    assert {f for f, _, _ in cases} == set(p.schema.fields)  # every field is fuzzed
    taken = refused = stepped = 0
    for fname, label, data in cases:
        what = f"{kind}: {fname} {label}"
        ans = p.send(Restore(window=K, state=data))
        if isinstance(ans, ErrorReply):
            assert (ans.code, ans.field) == ("validation", f"Restore.state.{fname}"), (what, ans)
            assert "Traceback" not in ans.message, what
            refused += 1
            continue
        assert isinstance(ans, Ack), (what, ans)
        taken += 1
        ans, _ = p.step(K)
        assert isinstance(ans, Ack) or (isinstance(ans, ErrorReply) and ans.code == "solver"), (what, ans)
        stepped += isinstance(ans, Ack)
    # the participant is not poisoned: the good state steps bit for bit as the reference
    p.ask(Restore(window=K, state=state))
    ans, got = p.step(K)
    assert isinstance(ans, Ack) and got == want
    # most mutations are refused, and for a solver with numbers to vary some are taken and step
    assert refused >= 15 * len(p.schema.fields) and (kind == "rigid" or stepped > 20), (refused, taken, stepped)


def test_a_rod_state_with_pivots_is_refused_and_the_rod_steps_on(exported):
    """The attack of the issue: a state carrying ``piv`` = 2**30 (the rod indexed with it)
    is refused naming it; the rod's state has no pivots any more."""
    import msgpack
    import numpy as np

    state, want, tips = exported["fe"]
    p = Solver("fe", tips)
    env = msgpack.unpackb(state)
    assert not {"lu", "piv"} & set(env["fields"]) and "tan_q" in env["fields"]
    n = p.dims["N"] - 3
    env["fields"]["piv"] = {"dtype": "<f8", "shape": [n], "data": np.full(n, 2.0 ** 30).tobytes()}
    ans = p.send(Restore(window=K, state=msgpack.packb(env)))
    assert isinstance(ans, ErrorReply) and (ans.code, ans.field) == ("validation", "Restore.state.piv"), ans
    p.ask(Restore(window=K, state=state))
    assert p.step(K)[1] == want
