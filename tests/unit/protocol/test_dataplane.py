"""`castsim.protocol.dataplane`: a received sample is the valid message its key carries."""
from __future__ import annotations

import msgpack
import numpy as np
import pytest

from castsim.protocol import codec, dataplane, keys
from castsim.protocol.errors import DecodeError, ValidationError
from castsim.protocol.messages import LineDiagnostics, Shape, Status, TipForce

RUN = "dp"
FORCE = TipForce(window=4, iteration=0, t=0.005, force=np.array([1.0, -2.0]), acc_ref=np.zeros(2))


def test_every_data_key_of_the_run_takes_its_own_type():
    shape = Shape(body="line", window=9, t=0.01, positions=np.zeros((3, 2)))
    for key in (keys.tip_force(RUN), keys.relaxed_force(RUN)):
        got = dataplane.check_sample(RUN, key, codec.encode(FORCE))
        assert got.window == 4 and got.force.tolist() == [1.0, -2.0]
    assert dataplane.check_sample(RUN, keys.shape(RUN, "line"), codec.encode(shape)).window == 9
    status = Status(window=0, t=0.001, iterations=1, residual=0.0, wall_time=0.1, scheme="one-way")
    assert dataplane.check_sample(RUN, keys.status(RUN), codec.encode(status)) == status
    assert set(keys.data_types(RUN).values()) == {"tip_kinematics", "tip_force", "shape", "line_diagnostics",
                                                  "status", "error"}


@pytest.mark.parametrize("key,payload,field", [
    (f"castsim/{RUN}/line/diag", codec.encode(FORCE), "key"),
    (f"castsim/{RUN}/lien/tip_force", codec.encode(FORCE), "key"),
    (keys.line_diagnostics(RUN), codec.encode(FORCE), "type"),
    (keys.shape(RUN, "rod"), codec.encode(Shape(body="line", window=0, t=0.0, positions=np.zeros((1, 2)))),
     "Shape.body"),
], ids=["wrong-key", "wrong-participant", "wrong-type", "wrong-body"])
def test_a_sample_on_the_wrong_key_names_what_is_wrong(key, payload, field):
    with pytest.raises(ValidationError) as info:
        dataplane.check_sample(RUN, key, payload)
    assert info.value.field == field and key in str(info.value)


def test_schema_violations_name_the_field_and_where_reads_the_window():
    wire = codec.to_wire(FORCE)
    wire["force"] = {"dtype": "<f8", "shape": [3], "data": np.zeros(3).tobytes()}
    bad = msgpack.packb(wire, use_bin_type=True)
    with pytest.raises(ValidationError) as info:
        dataplane.check_sample(RUN, keys.tip_force(RUN), bad)
    assert info.value.field == "TipForce.force" and "(3,)" in str(info.value)
    assert dataplane.where(bad) == (4, 0.005)
    with pytest.raises(DecodeError):
        dataplane.check_sample(RUN, keys.tip_force(RUN), b"\x00garbage")
    assert dataplane.where(b"\x00garbage") == (None, None)
    assert dataplane.where(msgpack.packb({"window": -1, "t": "soon"})) == (None, None)
    assert dataplane.where(msgpack.packb({"window": 3, "t": float("inf")})) == (3, None)
    diag = LineDiagnostics(window=2, t=0.003, first_vel=np.zeros(2), last_vel=np.zeros(2), fly_vel=np.zeros(2),
                           kinetic=0.0, potential=0.0, work_tip=0.0, work_air=0.0)
    assert dataplane.where(codec.encode(diag)) == (2, 0.003)


def test_printable_escapes_control_characters_and_cuts():
    assert dataplane.printable("castsim/x/\x1b[31mred") == "castsim/x/\\x1b[31mred"
    assert dataplane.printable("k" * 300, 10) == "k" * 10 + "..."
