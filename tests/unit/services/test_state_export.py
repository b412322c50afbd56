"""Exported participant state (restart policy): Checkpoint(export=True) -> Ack
info["state"], Restore(state=...) in a *fresh* adapter continues bit-identically;
the new fields stay off the wire when default (protocol v1 peers see the old bytes)."""
import msgpack
import numpy as np
import pytest

from castsim.protocol import codec
from castsim.protocol.messages import Ack, Checkpoint, ErrorReply, Restore, Step, TipKinematics
from castsim.services.adapter import make_adapter
from castsim.services.participant import ControlHandler
from castsim.services.scenario import load_scenario

W = 1e-3


@pytest.fixture(scope="module")
def scenarios():
    return {
        "fe": load_scenario("flexible-paper").with_overrides({"rod.n_elements": 8, "coupling.shape_every": 2}),
        # 120 line elements: the spring line's explicit sub-steps diverge at rigid's 960 (plumbing, not physics)
        "rigid": load_scenario("rigid").with_overrides({"coupling.shape_every": 2, "line.n_elements": 120}),
    }


class Pair:
    """A rod and a line hosted by ControlHandlers, as in two participant processes."""

    def __init__(self, sc, kind, line=lambda: make_adapter("line")):
        self.published = []
        self.tips = {}

        def pub(msg, data):
            self.published.append(data)
            if isinstance(msg, TipKinematics):
                self.tips[(msg.window, msg.iteration)] = msg

        self.rod = ControlHandler(make_adapter(kind), name="rod", run="x", publish=pub, log=lambda t: None)
        self.line = ControlHandler(line(), name="line", run="x", publish=pub,
                                   inputs_for=lambda st: (self.tips[(st.window, st.iteration)],),
                                   log=lambda t: None)
        for h, who in ((self.rod, "rod"), (self.line, "line")):
            self.ask(h, sc.configure("x", who))

    @staticmethod
    def ask(handler, msg):
        reply, _ = handler.handle(codec.encode(msg))
        ans = codec.decode(reply)
        assert isinstance(ans, Ack), ans
        return ans

    def window(self, k):
        self.published.clear()
        for h in (self.rod, self.line):
            self.ask(h, Step(window=k, iteration=0, t0=k * W, dt=W, use_jacobian=False))
        return list(self.published)


@pytest.mark.parametrize("kind", ["fe", "rigid"])
def test_exported_state_restores_a_fresh_process_bit_identically(kind, scenarios):
    sc = scenarios[kind]
    a = Pair(sc, kind)
    for k in range(4):
        a.window(k)
    states = {}
    for h in (a.rod, a.line):
        ack = Pair.ask(h, Checkpoint(window=4, export=True))
        assert isinstance(ack.info["state"], bytes) and ack.info["state"]
        states[h.name] = ack.info["state"]
    want = [a.window(k) for k in range(4, 9)]

    b = Pair(sc, kind)  # fresh adapters, only configured: at t0
    for h in (b.rod, b.line):
        Pair.ask(h, Restore(window=4, state=states[h.name]))
        assert h.t == pytest.approx(4 * W, abs=1e-15)
    got = [b.window(k) for k in range(4, 9)]
    assert got == want  # every published message, byte for byte

    # without the state the fresh process is still at t0 and says so
    c = Pair(sc, kind)
    reply, _ = c.rod.handle(codec.encode(Step(window=4, iteration=0, t0=4 * W, dt=W)))
    err = codec.decode(reply)
    assert isinstance(err, ErrorReply) and err.code == "state"


def test_restore_rejects_a_state_that_is_not_an_export(scenarios):
    p = Pair(scenarios["rigid"], "rigid")
    for bad in (b"not msgpack \xc1", b"hello", msgpack.packb({"v": 1, "type": "state"})):
        reply, _ = p.line.handle(codec.encode(Restore(window=2, state=bad)))
        err = codec.decode(reply)
        assert isinstance(err, ErrorReply), err
        assert err.code == "validation" and err.field.startswith("Restore.state"), err


def test_checkpoint_without_export_returns_no_state(scenarios):
    p = Pair(scenarios["rigid"], "rigid")
    p.window(0)
    assert "state" not in Pair.ask(p.rod, Checkpoint(window=1)).info


def test_new_fields_are_left_off_the_wire_when_default():
    assert msgpack.unpackb(codec.encode(Checkpoint(window=3))) == {"v": 1, "type": "checkpoint", "window": 3}
    assert msgpack.unpackb(codec.encode(Restore(window=3))) == {"v": 1, "type": "restore", "window": 3}
    on = msgpack.unpackb(codec.encode(Checkpoint(window=3, export=True)))
    assert on["export"] is True
    assert codec.decode(codec.encode(Restore(window=3, state=b"abc"))) == Restore(window=3, state=b"abc")
    # an old peer's bytes decode to the defaults
    old = msgpack.packb({"v": 1, "type": "restore", "window": 5})
    assert codec.decode(old) == Restore(window=5, state=b"")
    with pytest.raises(Exception):
        codec.encode(Checkpoint(window=3, export=1))  # not a bool


def test_a_restore_cannot_smuggle_code(tmp_path):
    # Restore.state comes from the network: it is msgpack data, never unpickled; a
    # pickle that would write a file is refused and the file stays absent
    import os
    import pickle

    target = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (os.system, (f"touch {target}",))

    adapter = make_adapter("line")
    with pytest.raises(Exception, match="Restore.state"):
        adapter.import_state(0, pickle.dumps(Evil()))
    assert not target.exists()


# ------------------------------------------------- third-party adapters, same route
import dataclasses  # noqa: E402
import importlib.util  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

EXAMPLES = Path(__file__).resolve().parents[3] / "examples"


def _load(path: Path):
    spec = importlib.util.spec_from_file_location(path.stem + "_example", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


template = _load(EXAMPLES / "template_line.py")
sys.path.insert(0, str(EXAMPLES / "spring_line"))
spring = _load(EXAMPLES / "spring_line" / "spring_line.py")


@dataclasses.dataclass(frozen=True)
class TetherState:
    """A third party's own frozen state dataclass."""

    t: float
    pos: np.ndarray
    vel: np.ndarray
    work_tip: float
    placed: bool


class DataclassTemplate(template.TemplateLine):
    state_type = TetherState

    def save_state(self):
        return TetherState(**super().save_state())

    def load_state(self, state):
        assert isinstance(state, TetherState)
        super().load_state(dataclasses.asdict(state))


THIRD_PARTY = {
    "template (dict state)": lambda: template.TemplateLine(0.01, 50.0, 1e-4),
    "template (dataclass state)": lambda: DataclassTemplate(0.01, 50.0, 1e-4),
    "spring line": lambda: spring.SpringLineAdapter(),
}


@pytest.mark.parametrize("which", list(THIRD_PARTY))
def test_a_third_party_state_exports_and_restores_a_fresh_process(which, scenarios):
    sc = scenarios["rigid"]
    a = Pair(sc, "rigid", THIRD_PARTY[which])
    for k in range(3):
        a.window(k)
    state = {h.name: Pair.ask(h, Checkpoint(window=3, export=True)).info["state"] for h in (a.rod, a.line)}
    assert all(isinstance(v, bytes) for v in state.values())
    want = [a.window(k) for k in range(3, 6)]
    b = Pair(sc, "rigid", THIRD_PARTY[which])
    for h in (b.rod, b.line):
        Pair.ask(h, Restore(window=3, state=state[h.name]))
    assert [b.window(k) for k in range(3, 6)] == want
    # a built-in line's state is not this line's
    fly = Pair(sc, "rigid")
    for k in range(3):
        fly.window(k)
    foreign = Pair.ask(fly.line, Checkpoint(window=3, export=True)).info["state"]
    reply, _ = b.line.handle(codec.encode(Restore(window=3, state=foreign)))
    err = codec.decode(reply)
    assert isinstance(err, ErrorReply) and err.field == "Restore.state.schema", err


def test_a_participant_keeps_only_the_checkpoints_it_can_be_asked_for(scenarios):
    """The latest KEEP_CHECKPOINTS windows plus the last exported one, however long the run."""
    from castsim.services.adapter import KEEP_CHECKPOINTS

    p = Pair(scenarios["rigid"], "rigid")
    Pair.ask(p.line, Checkpoint(window=0, export=True))
    for k in range(40):
        Pair.ask(p.rod, Checkpoint(window=k))
        Pair.ask(p.line, Checkpoint(window=k))
        p.window(k)
    assert p.line.adapter.checkpoints() == [0, 38, 39][-(KEEP_CHECKPOINTS + 1):]
    assert len(p.rod.adapter.checkpoints()) == KEEP_CHECKPOINTS
    reply, _ = p.line.handle(codec.encode(Restore(window=20)))
    assert codec.decode(reply).code == "state"
    Pair.ask(p.line, Restore(window=0))  # the exported one is still there


def test_the_in_process_proxy_takes_the_same_route(scenarios, tmp_path):
    """InProcessProxy exports the same envelope and refuses a pickle without running it."""
    import os
    import pickle

    from castsim.services.orchestrator.inprocess import InProcessProxy
    from castsim.services.orchestrator.proxy import ParticipantFailed

    target = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (os.system, (f"touch {target}",))

    sc = scenarios["rigid"]
    line = InProcessProxy("line", make_adapter("line"))
    line.configure(sc.configure("x", "line"))
    state = line.checkpoint(0, export=True).info["state"]
    assert isinstance(state, bytes) and msgpack.unpackb(state)["schema"] == "castsim.fly_line/1"
    with pytest.raises(ParticipantFailed, match="Restore.state"):
        line.restore(0, state=pickle.dumps(Evil()))
    assert not target.exists()
    assert line.restore(0, state=state).t == 0.0
