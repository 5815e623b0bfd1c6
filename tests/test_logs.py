"""The run-log format: write with `RunLogWriter`, read back bit-exact (by `read_run_log` and by the mcap reader); /tf is foxglove.FrameTransforms."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from mcap.reader import make_reader
from scipy.spatial.transform import Rotation

from oc_drake import logs
from oc_drake.contact_flow import FLOW_SIZE
from oc_drake.errors import OcDrakeError
from oc_drake.logs import (
    FRAME_TRANSFORMS_SCHEMA,
    InvalidRunLogError,
    RunLogWriter,
    TruncatedLogWarning,
    read_run_log,
    read_topic,
)
from oc_drake.models import g1
from oc_drake.observation import body_poses_from_state
from oc_drake.spatial import quat_to_rotation, rotation_to_quat, yaw_quaternion
from oc_drake.state import BodyPoses, ObjectStates, RobotSnapshot, RobotState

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


def _scipy_quat(R: np.ndarray) -> np.ndarray:
    """scipy's quaternion of ``R`` as (w, x, y, z) with w >= 0."""
    q = np.roll(Rotation.from_matrix(R).as_quat(), 1)
    return q if q[0] >= 0 else -q


def _strict_json(data: bytes):
    def refuse(token: str):
        raise AssertionError(f"{token} is not JSON")

    return json.loads(data, parse_constant=refuse)


def _equal_or_null(decoded, sent) -> None:
    """The decoded JSON values are the sent floats exactly; a non-finite float was written as null."""
    sent = np.asarray(sent, dtype=np.float64).ravel()
    flat = np.ravel(np.array(decoded, dtype=object))
    assert flat.shape == sent.shape
    finite = np.isfinite(sent)
    assert all(v is None for v in flat[~finite])
    np.testing.assert_array_equal(flat[finite].astype(np.float64), sent[finite])


def _noisy_sample(rng: np.random.Generator, *, non_finite: bool):
    """A random snapshot, objects, flow, action and deviation; ``non_finite`` puts NaN and inf in some."""
    snap = _snapshot(rng)
    bodies = snap.bodies
    flow = rng.normal(size=FLOW_SIZE) * 10.0 ** rng.integers(-8, 8)
    action = rng.normal(size=29)
    deviation = float(rng.uniform())
    if non_finite:
        flow[[5, 77, 400]] = [np.nan, np.inf, -np.inf]
        action[4] = np.nan
        rotations = bodies.rotations.copy()
        rotations[2, 1, 1] = np.nan
        bodies = BodyPoses(bodies.positions, rotations)
        deviation = np.nan
    return RobotSnapshot(snap.state, bodies), _objects(rng), flow, action, deviation


def test_raw_messages_decode_to_what_was_written(tmp_path):
    """Read with the mcap reader and json alone (not `read_run_log`): every value is the input or null."""
    rng = np.random.default_rng(3)
    path = tmp_path / "run.mcap"
    sent = []
    with RunLogWriter(path) as w:
        for k in range(30):
            t = 0.02 * k
            snap, objects, flow, action, deviation = _noisy_sample(rng, non_finite=k % 5 == 4)
            w.write_robot(t, snap)
            w.write_objects(t, objects)
            w.write_flow(t, flow)
            w.write_action(t, action)
            w.write_deviation(t, deviation, bool(k % 2))
            sent.append((t, snap, objects, flow, action, deviation, bool(k % 2)))
    with open(path, "rb") as f:
        raw = [(c.topic, m.log_time, m.publish_time, m.data) for _, c, m in make_reader(f).iter_messages(log_time_order=False)]
    order = ["/robot/state", "/tf", "/objects", "/tf", "/contact_flow", "/action", "/monitor/deviation"]
    assert [topic for topic, *_ in raw] == order * len(sent)
    for k, (t, snap, objects, flow, action, deviation, request) in enumerate(sent):
        tick = raw[k * len(order) : (k + 1) * len(order)]
        for _, log_time, publish_time, _ in tick:
            assert log_time == publish_time and abs(log_time - t * 1e9) <= 0.5
        robot, robot_tf, objs, objs_tf, flow_m, action_m, dev_m = (_strict_json(data) for *_, data in tick)
        s = snap.state
        assert robot["time"] == t
        for name in ("base_position", "base_quaternion", "base_linear_velocity", "base_angular_velocity"):
            _equal_or_null(robot[name], getattr(s, name))
        _equal_or_null(robot["joint_positions"], s.joint_positions)
        _equal_or_null(robot["joint_velocities"], s.joint_velocities)
        transforms = robot_tf["transforms"]
        assert [tf["child_frame_id"] for tf in transforms] == [g1.BASE_BODY, *g1.TRACKED_BODIES]
        for tf in transforms + objs_tf["transforms"]:
            stamp = tf["timestamp"]
            assert 0 <= stamp["nsec"] < 1_000_000_000 and stamp["sec"] * 1_000_000_000 + stamp["nsec"] == tick[0][1]
        _equal_or_null([transforms[0]["translation"][a] for a in "xyz"], s.base_position)
        _equal_or_null([transforms[0]["rotation"][a] for a in "wxyz"], s.base_quaternion)
        for i, tf in enumerate(transforms[1:]):
            _equal_or_null([tf["translation"][a] for a in "xyz"], snap.bodies.positions[i])
            q = [tf["rotation"][a] for a in "wxyz"]
            R = snap.bodies.rotations[i]
            if np.all(np.isfinite(R)):
                np.testing.assert_allclose(q, _scipy_quat(R), rtol=0, atol=1e-12)
            else:
                assert q == [None, None, None, None]
        assert objs["names"] == list(NAMES)
        _equal_or_null(objs["poses"], objects.poses)
        assert [tf["child_frame_id"] for tf in objs_tf["transforms"]] == list(NAMES)
        for i, tf in enumerate(objs_tf["transforms"]):
            _equal_or_null([tf["translation"][a] for a in "xyz"], objects.poses[i, :3])
            _equal_or_null([tf["rotation"][a] for a in "wxyz"], objects.poses[i, 3:])
        _equal_or_null(flow_m["values"], flow)
        _equal_or_null(action_m["values"], action)
        assert dev_m == {"deviation": deviation if np.isfinite(deviation) else None, "replan_request": request}


def test_tf_quaternions_are_scipys_and_rotation_to_quats():
    """The writer's Python-float quaternions: scipy's (w >= 0) and `spatial.rotation_to_quat`'s bits, on every branch."""
    R = Rotation.random(2000, random_state=0).as_matrix()
    # each of Shepperd's four branches, exactly (the half turns have w = 0: their sign is free)
    R = np.concatenate([R, np.stack([np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])])])
    q = np.array(logs._quaternions(R))
    ref = np.array([_scipy_quat(m) for m in R])
    flip = np.where(np.sum(q * ref, axis=1, keepdims=True) < 0, -1.0, 1.0)
    np.testing.assert_allclose(q, flip * ref, rtol=0, atol=1e-12)
    assert np.all(flip[:2000] == 1.0) and np.all(q[:, 0] >= 0)
    np.testing.assert_array_equal(q, rotation_to_quat(R))
    R[3, 0, 2] = np.nan  # a non-finite entry: numpy's form, NaN for that rotation only
    q = np.array(logs._quaternions(R))
    assert np.all(np.isnan(q[3])) and np.all(np.isfinite(np.delete(q, 3, axis=0)))
    np.testing.assert_array_equal(q, rotation_to_quat(R))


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


def test_a_file_that_is_not_a_log_raises_one_line_invalid_run_log_error(tmp_path):
    for name, data in (("text.mcap", b"hello, this is not an MCAP file\n" * 10), ("empty.mcap", b""), ("short.mcap", b"\x89MC")):
        path = tmp_path / name
        path.write_bytes(data)
        for read in (read_run_log, lambda p: read_topic(p, "/events")):
            with pytest.raises(InvalidRunLogError, match=name) as caught:
                read(path)
            assert isinstance(caught.value, OcDrakeError) and isinstance(caught.value, ValueError)
            assert "\n" not in str(caught.value) and caught.value.path == str(path)


def test_a_complete_log_is_not_truncated_and_warns_nothing(written):
    path, _, _ = written
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert not read_run_log(path).truncated
        read_topic(path, "/events")


@pytest.fixture(scope="module")
def chunked(tmp_path_factory):
    """A log of 200 ticks (robot first in each), several MCAP chunks, with its chunk index as mcap's reader gives it."""
    path = tmp_path_factory.mktemp("chunked") / "run.mcap"
    rng = np.random.default_rng(3)
    with RunLogWriter(path) as w:
        for k in range(200):
            t = 0.02 * k
            w.write_robot(t, _snapshot(rng))
            w.write_objects(t, _objects(rng))
            w.write_flow(t, rng.normal(size=FLOW_SIZE))
            w.write_action(t, rng.normal(size=29))
            w.write_deviation(t, float(rng.uniform()), False)
    with open(path, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 3
    return path, chunks


def test_a_log_cut_at_a_chunk_boundary_reads_the_complete_chunks_before_it(chunked, tmp_path):
    """The reference is mcap's chunk index: a cut at a chunk's end keeps it, one byte earlier loses it."""
    path, chunks = chunked
    data = path.read_bytes()
    full = read_run_log(path)
    ends = [c.chunk_start_offset + c.chunk_length for c in chunks]
    robot_ns = np.round(full.robot.time * 1e9)
    for k, end in enumerate(ends):
        for cut, last_complete in ((end - 1, k - 1), (end, k), (end + 1, k)):
            part = tmp_path / f"cut-{cut}.mcap"
            part.write_bytes(data[:cut])
            with pytest.warns(TruncatedLogWarning, match=f"{part.name}: truncated run log"):
                log = read_run_log(part)
            assert log.truncated
            # Robot is the first message of a tick: a tick's robot message is in a complete chunk
            # exactly when the tick is no later than the last message of the last complete chunk.
            expected = int(np.sum(robot_ns <= chunks[last_complete].message_end_time)) if last_complete >= 0 else 0
            assert len(log.robot.time) == expected, (cut, k)
            np.testing.assert_array_equal(log.robot.joint_velocities, full.robot.joint_velocities[:expected])
            with pytest.warns(TruncatedLogWarning):
                assert len(read_topic(part, "/robot/state")) == expected


def test_a_log_damaged_before_its_end_raises(chunked, tmp_path):
    path, chunks = chunked
    data = bytearray(path.read_bytes())
    middle = chunks[0].chunk_start_offset + chunks[0].chunk_length // 2
    data[middle] ^= 0xFF
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    with pytest.raises(InvalidRunLogError, match=r"damaged\.mcap: damaged at byte \d+ of \d+"):
        read_run_log(damaged)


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
