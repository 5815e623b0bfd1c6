"""The run-log format: write with `RunLogWriter`, read back with `read_run_log`, bit-exact; /tf is foxglove.FrameTransforms."""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import make_reader

from oc_drake import logs
from oc_drake.contact_flow import FLOW_SIZE
from oc_drake.logs import FRAME_TRANSFORMS_SCHEMA, RunLogWriter, read_run_log, read_topic
from oc_drake.models import g1
from oc_drake.observation import body_poses_from_state
from oc_drake.spatial import quat_to_rotation, yaw_quaternion
from oc_drake.state import ObjectStates, RobotSnapshot, RobotState

NAMES = ("box", "chair")


def _snapshot(rng: np.random.Generator) -> RobotSnapshot:
    base = RobotState.standing(base_position=rng.normal(size=3), base_quaternion=yaw_quaternion(rng.uniform(-3, 3)))
    state = RobotState(
        base.base_position,
        base.base_quaternion,
        rng.normal(size=3),
        rng.normal(size=3),
        base.joint_positions + rng.normal(scale=0.1, size=29),
        rng.normal(size=29),
    )
    return RobotSnapshot(state, body_poses_from_state(state))


def _objects(rng: np.random.Generator) -> ObjectStates:
    poses = np.concatenate([rng.normal(size=(2, 3)), np.stack([yaw_quaternion(rng.uniform(-3, 3)) for _ in NAMES])], axis=1)
    return ObjectStates(NAMES, poses, rng.normal(size=(2, 6)))


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """A log of 4 samples per topic, with what was written."""
    path = tmp_path_factory.mktemp("logs") / "run.mcap"
    rng = np.random.default_rng(7)
    times = [0.0, 0.02, 0.04, 1.23456789]
    sent: dict[str, list] = {"robot": [], "objects": [], "flow": [], "action": [], "deviation": [], "events": []}
    with RunLogWriter(path) as w:
        for k, t in enumerate(times):
            snap, objs = _snapshot(rng), _objects(rng)
            flow, action = rng.normal(size=FLOW_SIZE) * 1e3, rng.normal(size=29) / 3
            dev, req = float(rng.uniform()), bool(k % 2)
            w.write_robot(t, snap)
            w.write_objects(t, objs)
            w.write_flow(t, flow)
            w.write_action(t, action)
            w.write_deviation(t, dev, req)
            w.write_event(t, k * 3, f"event {k}: stage {k}")
            sent["robot"].append(snap)
            sent["objects"].append(objs)
            sent["flow"].append(flow)
            sent["action"].append(action)
            sent["deviation"].append((dev, req))
            sent["events"].append((t, k * 3, f"event {k}: stage {k}"))
    return path, np.array(times), sent


def test_round_trip_is_exact(written):
    path, times, sent = written
    log = read_run_log(path)
    assert log.path == str(path)
    for series in (log.robot, log.objects, log.contact_flow, log.action, log.deviation):
        np.testing.assert_array_equal(series.time, times)
    for field in (
        "base_position",
        "base_quaternion",
        "base_linear_velocity",
        "base_angular_velocity",
        "joint_positions",
        "joint_velocities",
    ):
        expected = np.stack([getattr(s.state, field) for s in sent["robot"]])
        np.testing.assert_array_equal(getattr(log.robot, field), expected)
    assert log.robot.joint_positions.shape == (4, 29)
    assert log.objects.names == NAMES
    assert log.objects.poses.shape == (4, 2, 7)
    np.testing.assert_array_equal(log.objects.poses, np.stack([o.poses for o in sent["objects"]]))
    assert log.contact_flow.values.shape == (4, 539)
    np.testing.assert_array_equal(log.contact_flow.values, np.stack(sent["flow"]))
    np.testing.assert_array_equal(log.action.values, np.stack(sent["action"]))
    np.testing.assert_array_equal(log.deviation.deviation, [d for d, _ in sent["deviation"]])
    np.testing.assert_array_equal(log.deviation.replan_request, [r for _, r in sent["deviation"]])
    assert log.deviation.replan_request.dtype == np.bool_
    assert log.events == tuple(sent["events"])


def test_schemas_and_encodings_are_json(written):
    path, _, _ = written
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    topics = {c.topic: c for c in summary.channels.values()}
    assert set(topics) == set(logs.TOPICS)
    for channel in topics.values():
        assert channel.message_encoding == "json"
        schema = summary.schemas[channel.schema_id]
        assert schema.encoding == "jsonschema"
        json.loads(schema.data)
    assert summary.schemas[topics["/tf"].schema_id].name == "foxglove.FrameTransforms"
    robot_schema = json.loads(summary.schemas[topics["/robot/state"].schema_id].data)
    assert all(name in robot_schema["description"] for name in g1.JOINT_NAMES)
    assert summary.statistics is not None
    assert summary.statistics.channel_message_counts[topics["/contact_flow"].id] == 4


def _check(message, schema, where="message"):
    """``message`` has exactly ``schema``'s properties, of the schema's types (a tiny JSON-schema check)."""
    kind = schema["type"]
    if kind == "object":
        assert isinstance(message, dict), where
        assert set(message) == set(schema["properties"]), where
        for key, sub in schema["properties"].items():
            _check(message[key], sub, f"{where}.{key}")
    elif kind == "array":
        assert isinstance(message, list), where
        for i, item in enumerate(message):
            _check(item, schema["items"], f"{where}[{i}]")
    elif kind == "integer":
        assert isinstance(message, int) and not isinstance(message, bool), where
        assert schema.get("minimum", -np.inf) <= message <= schema.get("maximum", np.inf), where
    elif kind == "number":
        assert isinstance(message, float | int) and not isinstance(message, bool), where
    elif kind == "string":
        assert isinstance(message, str), where
    else:
        raise AssertionError(f"{where}: unexpected schema type {kind}")


def test_tf_is_foxglove_frame_transforms(written):
    path, times, sent = written
    messages = read_topic(path, "/tf")
    assert len(messages) == 2 * len(times)  # one for the robot, one for the objects, per sample
    # The fields Foxglove's FrameTransforms schema names.
    item = FRAME_TRANSFORMS_SCHEMA["properties"]["transforms"]["items"]
    assert set(item["properties"]) == {"timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"}
    assert set(item["properties"]["rotation"]["properties"]) == {"x", "y", "z", "w"}
    assert set(item["properties"]["timestamp"]["properties"]) == {"sec", "nsec"}
    for _, m in messages:
        _check(m, FRAME_TRANSFORMS_SCHEMA)
    ns, robot_tf = messages[-2]
    assert ns == 1_234_567_890
    frames = [t["child_frame_id"] for t in robot_tf["transforms"]]
    assert frames == [g1.BASE_BODY, *g1.TRACKED_BODIES]
    assert {t["parent_frame_id"] for t in robot_tf["transforms"]} == {"world"}
    assert robot_tf["transforms"][0]["timestamp"] == {"sec": 1, "nsec": 234_567_890}
    snap = sent["robot"][-1]
    for i, tf in enumerate(robot_tf["transforms"][1:]):
        np.testing.assert_array_equal([tf["translation"][a] for a in "xyz"], snap.bodies.positions[i])
        q = np.array([tf["rotation"][a] for a in "wxyz"])
        np.testing.assert_allclose(quat_to_rotation(q), snap.bodies.rotations[i], atol=1e-12)
    pelvis = robot_tf["transforms"][0]
    np.testing.assert_array_equal([pelvis["rotation"][a] for a in "wxyz"], snap.state.base_quaternion)
    _, objects_tf = messages[-1]
    assert [t["child_frame_id"] for t in objects_tf["transforms"]] == list(NAMES)
    np.testing.assert_array_equal(
        [objects_tf["transforms"][1]["translation"][a] for a in "xyz"], sent["objects"][-1].poses[1, :3]
    )


def test_missing_topics_give_empty_arrays(tmp_path):
    path = tmp_path / "empty.mcap"
    with RunLogWriter(path) as w:
        w.write_event(0.5, 25, "plan")
    log = read_run_log(path)
    assert log.robot.time.shape == (0,)
    assert log.robot.joint_positions.shape == (0, 29)
    assert log.robot.base_quaternion.shape == (0, 4)
    assert log.objects.poses.shape == (0, 0, 7) and log.objects.names == ()
    assert log.contact_flow.values.shape == (0, 539)
    assert log.action.values.shape == (0, 29)
    assert log.deviation.deviation.shape == log.deviation.replan_request.shape == (0,)
    assert log.events == ((0.5, 25, "plan"),)


def test_non_finite_values_read_back_as_nan(tmp_path):
    path = tmp_path / "nan.mcap"
    flow = np.arange(FLOW_SIZE, dtype=float)
    flow[[3, 7]] = [np.nan, np.inf]
    with RunLogWriter(path) as w:
        w.write_flow(0.0, flow)
        w.write_deviation(0.0, np.nan, True)
    log = read_run_log(path)
    assert np.isnan(log.contact_flow.values[0, [3, 7]]).all()
    np.testing.assert_array_equal(np.delete(log.contact_flow.values[0], [3, 7]), np.delete(flow, [3, 7]))
    assert np.isnan(log.deviation.deviation[0])


def test_objects_with_no_objects(tmp_path):
    path = tmp_path / "none.mcap"
    with RunLogWriter(path) as w:
        w.write_objects(0.0, ObjectStates((), np.zeros((0, 7)), np.zeros((0, 6))))
        w.write_objects(0.02, ObjectStates((), np.zeros((0, 7)), np.zeros((0, 6))))
    log = read_run_log(path)
    assert log.objects.poses.shape == (2, 0, 7)
    assert read_topic(path, "/tf") == []


def test_a_file_that_is_not_a_log_raises_value_error(tmp_path):
    for name, data in (("text.mcap", b"hello, this is not an MCAP file\n" * 10), ("empty.mcap", b"")):
        path = tmp_path / name
        path.write_bytes(data)
        with pytest.raises(ValueError, match=name):
            read_run_log(path)
        with pytest.raises(ValueError, match=name):
            read_topic(path, "/events")


def test_writer_rejects_bad_input(tmp_path):
    path = tmp_path / "bad.mcap"
    with RunLogWriter(path) as w:
        with pytest.raises(ValueError, match="contact_flow: expected shape"):
            w.write_flow(0.0, np.zeros(10))
        with pytest.raises(ValueError, match="log time"):
            w.write_action(-0.1, np.zeros(29))
    assert w.closed
    with pytest.raises(RuntimeError, match="closed"):
        w.write_event(0.0, 0, "late")
    with pytest.raises(ValueError, match="unknown topic"):
        read_topic(path, "/nope")
    assert read_run_log(path).action.values.shape == (0, 29)  # still a valid, empty log
