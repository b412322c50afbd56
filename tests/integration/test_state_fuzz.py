"""Exported states no longer drive C indexing (issue 20, item 2): a mutation fuzz of every
field of each built-in solver's exported state, each mutation sent in a real Restore to
a real participant process over Zenoh (loopback, peer mode; one process per solver takes
them all).

The attack of the issue first: a rod state whose pivots are 2**30 (the rod segfaulted in
gb_solve at the next Step) is refused naming ``Restore.state.piv``: the state carries no
pivots or LU any more (the rod factors its tangent again from where it was formed).

Then every mutation of tests/state_mutations.py (out-of-bounds, negative, NaN, ±inf and
huge numbers, 2**30, wrong types, lengths, shapes, dtypes, byte counts and layouts,
deleted and added fields) of every field of the FE rod's, the rigid rod's and the
line's state, through the process (the full set, not a subset: one process answers
them in a few seconds): each gets an ErrorReply of code "validation" naming
``Restore.state.<field>``, or is taken and the next Step answers (an Ack, or a "solver"
ErrorReply when the solver cannot step from that state). The process never dies, and at
the end a good Restore steps to the same bytes as before the fuzz. The unit twin with a
tip load and Jacobian on the rod: tests/unit/services/test_state_import_fuzz.py.
"""
from __future__ import annotations

import threading
import time

import msgpack
import numpy as np
import pytest

from castsim.protocol import codec, keys
from castsim.protocol.messages import Ack, Checkpoint, ErrorReply, Finish, Restore, Step, TipKinematics
from castsim.services.adapter import make_adapter
from castsim.services.scenario import load_scenario
from state_mutations import mutations

K = 3  # windows stepped before the export; every fuzzed Restore is of window K
REPLY_TIMEOUT = 60.0  # s, per request: a Step of a 6-element rod window is milliseconds


class Published:
    """The data a participant publishes on ``key``, by window (the latest bytes)."""

    def __init__(self, session, key):
        self._cond = threading.Condition()
        self.by_window: dict[int, bytes] = {}
        self._sub = session.declare_subscriber(key, self._on)

    def _on(self, sample):
        data = sample.payload.to_bytes()
        with self._cond:
            self.by_window[codec.decode(data).window] = data
            self._cond.notify_all()

    def take(self, window, timeout=REPLY_TIMEOUT):
        """Wait for the next message of ``window`` (one published after `forget`)."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while window not in self.by_window:
                left = deadline - time.monotonic()
                assert left > 0, f"nothing published for window {window} within {timeout} s"
                self._cond.wait(left)
            return self.by_window.pop(window)

    def forget(self):
        with self._cond:
            self.by_window.clear()

    def close(self):
        self._sub.undeclare()


class Participant:
    """A real participant process, configured, with what it publishes and the tips it needs."""

    def __init__(self, castsim_service, kind):
        command, name, sc = {
            "fe": ("rod", "rod", load_scenario("flexible").with_overrides({"rod.n_elements": 6})),
            "rigid": ("rigid-rod", "rod", load_scenario("rigid")),
            "line": ("line", "line", load_scenario("rigid").with_overrides({"line.n_elements": 8})),
        }[kind]
        self.svc = castsim_service(command, name=name)
        self.session, self.run, self.w = self.svc.net.session, self.svc.run, sc.coupling.window
        cfg = sc.configure(self.run, name)
        assert isinstance(self.svc.request(cfg, timeout=REPLY_TIMEOUT), Ack)
        self.out = Published(self.session, keys.tip(self.run) if name == "rod" else keys.tip_force(self.run))
        self.tips: dict[int, bytes] = {}
        if name == "line":  # the rigid rod's tips, made here and published before each Step
            rod = make_adapter("rigid")
            rod.configure(sc.configure(self.run, "rod"))
            for k in range(K + 1):
                tip = next(m for m in rod.step(self.step_msg(k), ()) if isinstance(m, TipKinematics))
                self.tips[k] = codec.encode(tip)
        adapter = make_adapter({"fe": "fe", "rigid": "rigid", "line": "line"}[kind])
        adapter.configure(cfg)
        self.schema, self.dims = adapter.state_schema, adapter.state_dims()

    def step_msg(self, k):
        return Step(window=k, iteration=0, t0=k * self.w, dt=self.w, use_jacobian=False)

    def request(self, msg):
        return self.svc.request(msg, timeout=REPLY_TIMEOUT)

    def step(self, k):
        if k in self.tips:
            self.session.put(keys.tip(self.run), self.tips[k])
        return self.request(self.step_msg(k))


@pytest.mark.parametrize("kind", ["fe", "rigid", "line"])
def test_every_mutation_of_every_field_through_a_real_participant(castsim_service, kind):
    p = Participant(castsim_service, kind)
    for k in range(K):
        assert isinstance(p.step(k), Ack)
    state = p.request(Checkpoint(window=K, export=True)).info["state"]
    p.out.forget()
    assert isinstance(p.step(K), Ack)
    want = p.out.take(K)

    if kind == "fe":  # the attack: pivots of 2**30
        env = msgpack.unpackb(state)
        assert not {"lu", "piv"} & set(env["fields"])
        n = p.dims["N"] - 3
        env["fields"]["piv"] = {"dtype": "<f8", "shape": [n], "data": np.full(n, 2.0 ** 30).tobytes()}
        err = p.request(Restore(window=K, state=msgpack.packb(env)))
        assert isinstance(err, ErrorReply) and (err.code, err.field) == ("validation", "Restore.state.piv"), err

    cases = list(mutations(state, p.schema, p.dims))
    assert {f for f, _, _ in cases} == set(p.schema.fields)
    refused = stepped = 0
    for fname, label, data in cases:
        what = f"{kind}: {fname} {label}"
        ans = p.request(Restore(window=K, state=data))
        if isinstance(ans, ErrorReply):
            assert (ans.code, ans.field) == ("validation", f"Restore.state.{fname}"), (what, ans)
            refused += 1
            continue
        assert isinstance(ans, Ack), (what, ans)
        ans = p.step(K)
        assert isinstance(ans, Ack) or (isinstance(ans, ErrorReply) and ans.code == "solver"), (what, ans)
        stepped += isinstance(ans, Ack)
    assert p.svc.poll() is None, p.svc.log()
    assert refused >= 15 * len(p.schema.fields) and (kind == "rigid" or stepped > 20), (refused, stepped)

    # still serving, and not poisoned: the good state steps to the same bytes
    assert isinstance(p.request(Restore(window=K, state=state)), Ack)
    p.out.forget()
    assert isinstance(p.step(K), Ack)
    assert p.out.take(K) == want
    assert "Traceback" not in p.svc.log(), p.svc.log()
    p.out.close()
    assert isinstance(p.request(Finish()), Ack) and p.svc.wait(20) == 0
