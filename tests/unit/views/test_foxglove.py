"""castsim export-foxglove: JSON channels with JSON Schemas, foxglove.SceneUpdate of the
cast, read back with the mcap library's own reader and validated with jsonschema."""
from __future__ import annotations

import json
import math

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from castsim.protocol import codec
from castsim.protocol.messages import Shape, TipKinematics
from castsim.views.cli import main
from castsim.views.foxglove import (
    FRAME_ID, SCENE_TOPIC, ExportError, export_foxglove, scene_update, scene_update_schema, series_schemas,
)
from castsim.recorder.synthetic import fake_cast
from castsim.recorder.writer import McapRecorder

SCENARIO = 'name = "fake"\n[rod]\nlength = 2.7\n'


def record(path, runs=("c",), **cast):
    """Record a fake cast per run into one file; return {run: [(suffix, msg), ...]}."""
    sent: dict[str, list] = {}
    with McapRecorder(path, run=runs[0]) as rec:
        rec.add_scenario(SCENARIO, "fake")
        for run in runs:
            sent[run] = list(fake_cast(**cast))
            for suffix, msg in sent[run]:
                rec.write(f"castsim/{run}/{suffix}", codec.encode(msg))
    return sent


def committed(sent, suffix):
    """The last message of each window of ``suffix``, by window (independent of the code)."""
    last = {}
    for s, m in sent:
        if s == suffix:
            last[m.window] = m
    return [last[w] for w in sorted(last)]


def strict_json(data: bytes):
    def bad(token):
        raise AssertionError(f"non-JSON constant {token} in message")
    return json.loads(data, parse_constant=bad)


def read_back(path):
    """(schema, channel, message, decoded JSON) of every message, with mcap's reader."""
    out = []
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            out.append((schema, channel, message, strict_json(message.data)))
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    return out, summary, meta


def test_every_message_validates_and_scene_points_equal_shapes(tmp_path):
    src, dst = tmp_path / "cast.mcap", tmp_path / "fox.mcap"
    sent = record(src, windows=60, shape_every=10, iterations=2)["c"]
    result = export_foxglove(src, dst)
    msgs, summary, meta = read_back(dst)

    validators = {}
    for schema, channel, message, doc in msgs:
        assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
        if schema.id not in validators:
            sdoc = json.loads(schema.data)
            cls = jsonschema.validators.validator_for(sdoc, default=jsonschema.Draft202012Validator)
            cls.check_schema(sdoc)
            validators[schema.id] = cls(sdoc)
        validators[schema.id].validate(doc)  # raises on the first bad message
        assert message.publish_time == message.log_time

    by_topic: dict[str, list] = {}
    for schema, channel, message, doc in msgs:
        by_topic.setdefault(channel.topic, []).append((schema, message, doc))
    expected_topics = {"/castsim/rod/tip", "/castsim/line/tip_force", "/castsim/orchestrator/tip_force",
                       "/castsim/line/diagnostics", "/castsim/orchestrator/status", SCENE_TOPIC}
    assert set(by_topic) == expected_topics
    assert by_topic[SCENE_TOPIC][0][0].name == "foxglove.SceneUpdate"
    assert summary.statistics.message_count == len(msgs) == result.message_count

    # numeric series: one message per committed window, equal to the last iteration's values
    tips = committed(sent, "rod/tip")
    got = by_topic["/castsim/rod/tip"]
    assert len(got) == len(tips) == 60
    for (_, message, doc), m in zip(got, tips, strict=True):
        assert message.log_time == round(m.t * 1e9)
        assert doc["timestamp"] == {"sec": 0, "nsec": round(m.t * 1e9)}
        assert (doc["pos"]["x"], doc["pos"]["y"]) == (m.pos[0], m.pos[1])
        assert (doc["vel"]["x"], doc["vel"]["y"]) == (m.vel[0], m.vel[1])
        assert doc["iteration"] == 1 and doc["speed"] == pytest.approx(np.hypot(*m.vel), rel=1e-15)
        assert doc["butt_angle_deg"] == pytest.approx(math.degrees(m.butt_angle), rel=1e-15)
    forces = committed(sent, "line/tip_force")
    got = by_topic["/castsim/line/tip_force"]
    assert len(got) == len(forces)
    for (_, _, doc), m in zip(got, forces, strict=True):
        assert [doc["force"]["x"], doc["force"]["y"]] == m.force.tolist()
        assert [[doc["jacobian"]["xx"], doc["jacobian"]["xy"]],
                [doc["jacobian"]["yx"], doc["jacobian"]["yy"]]] == m.jacobian.tolist()
    assert all("jacobian" not in d for _, _, d in by_topic["/castsim/orchestrator/tip_force"])
    diags = committed(sent, "line/diagnostics")
    for (_, _, doc), m in zip(by_topic["/castsim/line/diagnostics"], diags, strict=True):
        assert doc["fly_vel"] == {"x": m.fly_vel[0], "y": m.fly_vel[1]}
        assert doc["energy"] == pytest.approx(m.kinetic + m.potential, rel=1e-15)
    assert [d["iterations"] for _, _, d in by_topic["/castsim/orchestrator/status"]] == [2] * 60

    # scene: one update per shape time, an entity per body, LINE_STRIP through (x, 0, y)
    rods, lines = committed(sent, "rod/shape"), committed(sent, "line/shape")
    scenes = by_topic[SCENE_TOPIC]
    assert len(scenes) == len(rods) == len(lines) == 6 == result.shape_times
    for (_, message, doc), rod, line in zip(scenes, rods, lines, strict=True):
        assert message.log_time == round(rod.t * 1e9) == round(line.t * 1e9)
        ents = {e["id"]: e for e in doc["entities"]}
        assert set(ents) == {"rod", "line"}
        for body, shape in (("rod", rod), ("line", line)):
            e = ents[body]
            assert e["frame_id"] == FRAME_ID and e["timestamp"]["nsec"] == round(shape.t * 1e9)
            (prim,) = e["lines"]
            assert prim["type"] == 0 and prim["thickness"] > 0 and prim["color"]["a"] == 1.0
            pts = np.array([[p["x"], p["y"], p["z"]] for p in prim["points"]])
            expect = np.column_stack([shape.positions[:, 0], np.zeros(len(shape.positions)),
                                      shape.positions[:, 1]])
            np.testing.assert_array_equal(pts, expect)

    # the source's metadata is copied; the export says what it did
    assert meta["castsim"]["run"] == "c" and meta["scenario"]["toml"] == SCENARIO
    assert meta["export"]["every"] == "1" and meta["export"]["run"] == "c"


def test_every_n_decimates_the_scene_and_run_selects_one_run(tmp_path):
    src, dst = tmp_path / "two.mcap", tmp_path / "fox.mcap"
    sent = record(src, runs=("a", "b"), windows=95, shape_every=5, iterations=1)
    n_times = len(committed(sent["b"], "rod/shape"))
    assert n_times == 19
    assert main(["export-foxglove", str(src), "-o", str(dst), "--every", "4", "--run", "b"]) == 0
    msgs, _, meta = read_back(dst)
    scenes = [(m, d) for _, c, m, d in msgs if c.topic == SCENE_TOPIC]
    assert len(scenes) == math.ceil(n_times / 4) == 5
    kept = committed(sent["b"], "rod/shape")[::4]
    assert [m.log_time for m, _ in scenes] == [round(s.t * 1e9) for s in kept]
    tips = [d for _, c, _, d in msgs if c.topic == "/castsim/rod/tip"]
    assert len(tips) == 95  # series are not decimated
    assert meta["export"]["run"] == "b" and meta["export"]["every"] == "4"


def test_schemas_reject_bad_messages_and_nan_becomes_null(tmp_path):
    scene = jsonschema.Draft202012Validator(scene_update_schema())
    good = scene_update(1_500_000_000, {"rod": np.array([[0.0, 0.0], [-1.0, 2.0]])})
    scene.validate(good)
    assert good["entities"][0]["timestamp"] == {"sec": 1, "nsec": 500_000_000}
    bad = json.loads(json.dumps(good))
    bad["entities"][0]["lines"][0]["points"][0]["x"] = "0"
    with pytest.raises(jsonschema.ValidationError):
        scene.validate(bad)
    bad = json.loads(json.dumps(good))
    bad["entities"][0]["timestamp"]["nsec"] = 1_000_000_000
    with pytest.raises(jsonschema.ValidationError):
        scene.validate(bad)

    tip_schema = jsonschema.Draft202012Validator(series_schemas()["tip_kinematics"])
    src, dst = tmp_path / "nan.mcap", tmp_path / "fox.mcap"
    with McapRecorder(src, run="n") as rec:  # butt angle NaN is allowed on the wire
        m = TipKinematics(window=0, iteration=0, t=0.001, pos=np.array([-2.7, 0.1]),
                          vel=np.array([1.0, 2.0]), acc=np.array([0.0, 0.0]))
        rec.write("castsim/n/rod/tip", codec.encode(m))
        rec.write("castsim/n/rod/shape", codec.encode(
            Shape(body="rod", window=0, t=0.001, positions=np.array([[0.0, 0.0], [-2.7, 0.1]]))))
    export_foxglove(src, dst)
    (doc,) = [d for _, c, _, d in read_back(dst)[0] if c.topic == "/castsim/rod/tip"]
    assert doc["butt_angle"] is None and doc["butt_angle_deg"] is None
    tip_schema.validate(doc)
    del doc["vel"]
    with pytest.raises(jsonschema.ValidationError, match="vel"):
        tip_schema.validate(doc)


def test_cli_errors(tmp_path, capsys):
    src = tmp_path / "c.mcap"
    record(src, windows=5, shape_every=0)
    with pytest.raises(SystemExit) as exc:
        main(["export-foxglove", str(src)])
    assert exc.value.code == 2 and "the output is missing" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["export-foxglove", str(src), "-o", str(tmp_path / "o.mcap"), "--every", "0"])
    assert exc.value.code == 2
    assert "--every" in capsys.readouterr().err
    assert main(["export-foxglove", str(tmp_path / "none.mcap"), "-o", str(tmp_path / "o.mcap")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert not (tmp_path / "o.mcap").exists()
    with pytest.raises(ExportError, match="every"):
        export_foxglove(src, tmp_path / "o.mcap", every=0)
    with pytest.raises(ExportError, match="input file"):
        export_foxglove(src, src)
