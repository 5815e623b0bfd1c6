"""The run-log format: protobuf messages that the file's own descriptors decode, read back exactly by `read_run_log`.

The references: the descriptors the file carries (decoded here with protobuf alone, not with the
reader's `mcap_protobuf` decoder nor `oc_drake.proto`'s classes), protobuf's own serializer,
Foxglove's own compiled schemas, scipy's quaternions and mcap's chunk index.
"""

from __future__ import annotations

import importlib
import json
import warnings

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.json_format import MessageToDict
from mcap.reader import make_reader
from mcap.writer import Writer
from scipy.spatial.transform import Rotation

from oc_drake import logs
from oc_drake.contact_flow import FLOW_SIZE, OFFSETS
from oc_drake.errors import OcDrakeError
from oc_drake.logs import InvalidRunLogError, RunLogWriter, TruncatedLogWarning, read_run_log, read_topic
from oc_drake.models import g1
from oc_drake.observation import body_poses_from_state
from oc_drake.spatial import quat_to_rotation, rotation_to_quat, yaw_quaternion
from oc_drake.state import BodyPoses, ObjectStates, RobotSnapshot, RobotState

NAMES = ("box", "chair")
FOXGLOVE_TYPES = {"/tf": "foxglove.FrameTransforms", "/objects": "foxglove.FrameTransforms", "/events": "foxglove.Log"}
"""The topics that carry Foxglove's own message types, by the names Foxglove's schemas give them."""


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


def _file_messages(path):
    """Every message of ``path`` as (topic, schema, raw bytes, message decoded with the file's own descriptors).

    The message classes are built here from each schema record's FileDescriptorSet with protobuf alone.
    """
    classes = {}
    out = []
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if schema.id not in classes:
                files = {fd.name: fd for fd in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file}
                pool = descriptor_pool.DescriptorPool()

                def add(name, files=files, pool=pool):
                    fd = files.pop(name, None)
                    if fd is not None:
                        for dependency in fd.dependency:
                            add(dependency)
                        pool.Add(fd)

                while files:
                    add(next(iter(files)))
                classes[schema.id] = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
            decoded = classes[schema.id].FromString(message.data)
            out.append((channel.topic, schema, message, decoded))
    return out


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
    assert log.contact_flow.values.shape == (4, 539) and log.contact_flow.values.dtype == np.float64
    # The flow is written in float32: each value reads back as its nearest float32.
    np.testing.assert_array_equal(log.contact_flow.values, np.stack(sent["flow"]).astype(np.float32))
    assert np.max(np.abs(log.contact_flow.values / np.stack(sent["flow"]) - 1)) <= 2.0**-24
    np.testing.assert_array_equal(log.action.values, np.stack(sent["action"]))
    np.testing.assert_array_equal(log.deviation.deviation, [d for d, _ in sent["deviation"]])
    np.testing.assert_array_equal(log.deviation.replan_request, [r for _, r in sent["deviation"]])
    assert log.deviation.replan_request.dtype == np.bool_
    assert log.events == tuple(sent["events"])


def test_every_topic_decodes_with_the_descriptors_the_file_carries(written):
    path, times, _ = written
    messages = _file_messages(path)
    counts = {topic: 0 for topic in logs.TOPICS}
    for topic, schema, message, decoded in messages:
        counts[topic] += 1
        assert schema.encoding == "protobuf" and schema.name == logs.TOPIC_TYPES[topic]
        # Re-serialized by protobuf, the decoded message is the bytes written: every field is one the
        # schema declares (no unknown field survives a round trip unchanged in canonical order), in canonical form.
        assert decoded.SerializeToString() == message.data, topic
        assert message.log_time == message.publish_time
        if topic != "/events":
            stamps = (
                [decoded.timestamp] if decoded.DESCRIPTOR.name != "FrameTransforms" else [t.timestamp for t in decoded.transforms]
            )
            assert all(s.ToNanoseconds() == message.log_time for s in stamps)
    assert counts == dict.fromkeys(logs.TOPICS, len(times))
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert {c.topic: c.message_encoding for c in summary.channels.values()} == dict.fromkeys(logs.TOPICS, "protobuf")
    assert all(summary.schemas[c.schema_id].name == logs.TOPIC_TYPES[c.topic] for c in summary.channels.values())
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
    own = {logs.TOPIC_TYPES[t] for t in ("/robot/state", "/contact_flow", "/action", "/monitor/deviation")}
    assert own == {"oc_drake.RobotState", "oc_drake.ContactFlow", "oc_drake.Action", "oc_drake.MonitorDeviation"}


def test_foxglove_topics_carry_foxglove_own_schemas(written):
    path, _, _ = written
    seen = set()
    for topic, schema, message, decoded in _file_messages(path):
        if topic not in FOXGLOVE_TYPES:
            continue
        seen.add(topic)
        assert schema.name == FOXGLOVE_TYPES[topic]
        # Each foxglove/*.proto file in the schema is the one Foxglove's package compiles.
        for fd in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
            if fd.name.startswith("foxglove/"):
                module = importlib.import_module(f"foxglove_schemas_protobuf.{fd.name.removeprefix('foxglove/')[:-6]}_pb2")
                compiled = descriptor_pb2.FileDescriptorProto()
                module.DESCRIPTOR.CopyToProto(compiled)
                assert fd == compiled, fd.name
        # And Foxglove's own classes read the bytes as the file's descriptors do.
        name = FOXGLOVE_TYPES[topic].removeprefix("foxglove.")
        foxglove_class = getattr(importlib.import_module(f"foxglove_schemas_protobuf.{name}_pb2"), name)
        assert MessageToDict(foxglove_class.FromString(message.data)) == MessageToDict(decoded)
    assert seen == set(FOXGLOVE_TYPES)


def test_metadata_names_the_layouts(written):
    path, _, _ = written
    with open(path, "rb") as f:
        (record,) = [m for m in make_reader(f).iter_metadata() if m.name == logs.METADATA_NAME]
    assert record.metadata["joint_names"].split(",") == list(g1.JOINT_NAMES)
    assert record.metadata["tracked_bodies"].split(",") == list(g1.TRACKED_BODIES)
    assert [int(k) for k in record.metadata["contact_flow_offsets"].split(",")] == list(OFFSETS)
    assert record.metadata["contact_flow_layout"].startswith("11 frames")


def test_events_are_foxglove_logs_at_their_tick(written):
    path, _, sent = written
    events = read_topic(path, "/events")
    assert len(events) == len(sent["events"])
    for (ns, message), (t, tick, text) in zip(events, sent["events"], strict=True):
        assert ns == round(t * 1e9)
        assert message.timestamp.ToNanoseconds() == tick * 20_000_000  # the event's control tick
        assert message.message == text and message.name == "oc_drake"
        assert message.DESCRIPTOR.enum_types_by_name["Level"].values_by_number[message.level].name == "INFO"


def test_tf_is_foxglove_frame_transforms(written):
    path, times, sent = written
    messages = read_topic(path, "/tf")
    assert len(messages) == len(times)  # one for the robot per sample; the objects' are /objects
    ns, robot_tf = messages[-1]
    assert ns == 1_234_567_890
    transforms = list(robot_tf.transforms)
    assert [t.child_frame_id for t in transforms] == [g1.BASE_BODY, *g1.TRACKED_BODIES]
    assert {t.parent_frame_id for t in transforms} == {"world"}
    assert (transforms[0].timestamp.seconds, transforms[0].timestamp.nanos) == (1, 234_567_890)
    snap = sent["robot"][-1]
    for i, tf in enumerate(transforms[1:]):
        np.testing.assert_array_equal([tf.translation.x, tf.translation.y, tf.translation.z], snap.bodies.positions[i])
        q = np.array([tf.rotation.w, tf.rotation.x, tf.rotation.y, tf.rotation.z])
        np.testing.assert_allclose(quat_to_rotation(q), snap.bodies.rotations[i], atol=1e-12)
    pelvis = transforms[0].rotation
    np.testing.assert_array_equal([pelvis.w, pelvis.x, pelvis.y, pelvis.z], snap.state.base_quaternion)
    objects = read_topic(path, "/objects")
    assert len(objects) == len(times)
    _, objects_tf = objects[-1]
    assert [t.child_frame_id for t in objects_tf.transforms] == list(NAMES)
    assert {t.parent_frame_id for t in objects_tf.transforms} == {"world"}
    box = objects_tf.transforms[1]
    np.testing.assert_array_equal(
        [box.translation.x, box.translation.y, box.translation.z, box.rotation.w, box.rotation.x, box.rotation.y, box.rotation.z],
        sent["objects"][-1].poses[1],
    )


def _scipy_quat(R: np.ndarray) -> np.ndarray:
    """scipy's quaternion of ``R`` as (w, x, y, z) with w >= 0."""
    q = np.roll(Rotation.from_matrix(R).as_quat(), 1)
    return q if q[0] >= 0 else -q


def _noisy_sample(rng: np.random.Generator, *, non_finite: bool):
    """A random snapshot, objects, flow, action and deviation; ``non_finite`` puts NaN and inf in some."""
    snap = _snapshot(rng)
    bodies, state = snap.bodies, snap.state
    flow = rng.normal(size=FLOW_SIZE) * 10.0 ** rng.integers(-8, 8)
    action = rng.normal(size=29)
    deviation = float(rng.uniform())
    objects = _objects(rng)
    if non_finite:
        flow[[5, 77, 400, 401]] = [np.nan, np.inf, -np.inf, 1e39]  # 1e39 is beyond float32: +inf
        flow[[6, 7]] = [0.0, -0.0]
        action[4] = np.nan
        rotations = bodies.rotations.copy()
        rotations[2, 1, 1] = np.nan
        bodies = BodyPoses(bodies.positions, rotations)
        velocities = state.joint_velocities.copy()
        velocities[[0, 1]] = [np.inf, -0.0]
        state = RobotState(
            state.base_position,
            state.base_quaternion,
            state.base_linear_velocity,
            state.base_angular_velocity,
            state.joint_positions,
            velocities,
        )
        deviation = np.nan
        poses = objects.poses.copy()
        poses[0, 4:] = 0.0  # a yaw-only quaternion's zero x and y: left out of the message
        objects = ObjectStates(objects.names, poses, objects.velocities)
    return RobotSnapshot(state, bodies), objects, flow, action, deviation


def test_messages_are_protobufs_serialization_of_what_was_written(tmp_path):
    """Read with the file's descriptors (not `read_run_log`), compared with protobuf's serializer and scipy."""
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
    raw = _file_messages(path)
    order = ["/robot/state", "/tf", "/objects", "/contact_flow", "/action", "/monitor/deviation"]
    assert [topic for topic, *_ in raw] == order * len(sent)
    for k, (t, snap, objects, flow, action, deviation, request) in enumerate(sent):
        tick = raw[k * len(order) : (k + 1) * len(order)]
        ns = tick[0][2].log_time
        assert abs(ns - t * 1e9) <= 0.5
        (_, _, robot_raw, robot), (_, _, _, robot_tf), (_, _, objs_raw, objs), *rest = tick
        (_, _, flow_raw, _), (_, _, action_raw, _), (_, _, dev_raw, _) = rest

        def new(message, ns=ns):
            """A message of ``message``'s class, built by protobuf, with its timestamp at ``ns``."""
            out = type(message)()
            out.timestamp.FromNanoseconds(ns)
            return out

        s = snap.state
        expected = new(robot)
        for name in (
            "base_position",
            "base_quaternion",
            "base_linear_velocity",
            "base_angular_velocity",
            "joint_positions",
            "joint_velocities",
        ):
            getattr(expected, name).extend(getattr(s, name).tolist())
        assert expected.SerializeToString() == robot_raw.data
        expected = new(tick[3][3])
        expected.values.extend(flow.tolist())  # protobuf's own rounding to float32
        assert expected.SerializeToString() == flow_raw.data
        expected = new(tick[4][3])
        expected.values.extend(action.tolist())
        assert expected.SerializeToString() == action_raw.data
        expected = new(tick[5][3])
        expected.deviation, expected.replan_request = deviation, request
        assert expected.SerializeToString() == dev_raw.data
        expected = type(objs)()
        for name, pose in zip(objects.names, objects.poses, strict=True):
            tf = expected.transforms.add(parent_frame_id="world", child_frame_id=name)
            tf.timestamp.FromNanoseconds(ns)
            tf.translation.SetInParent()
            tf.rotation.SetInParent()
            tf.translation.x, tf.translation.y, tf.translation.z = pose[:3]
            tf.rotation.w, tf.rotation.x, tf.rotation.y, tf.rotation.z = pose[3:]
        assert expected.SerializeToString() == objs_raw.data

        transforms = list(robot_tf.transforms)
        assert [tf.child_frame_id for tf in transforms] == [g1.BASE_BODY, *g1.TRACKED_BODIES]
        assert all(tf.timestamp.ToNanoseconds() == ns for tf in transforms)
        pelvis = transforms[0]
        np.testing.assert_array_equal([pelvis.translation.x, pelvis.translation.y, pelvis.translation.z], s.base_position)
        np.testing.assert_array_equal(
            [pelvis.rotation.w, pelvis.rotation.x, pelvis.rotation.y, pelvis.rotation.z], s.base_quaternion
        )
        for i, tf in enumerate(transforms[1:]):
            np.testing.assert_array_equal([tf.translation.x, tf.translation.y, tf.translation.z], snap.bodies.positions[i])
            q = [tf.rotation.w, tf.rotation.x, tf.rotation.y, tf.rotation.z]
            R = snap.bodies.rotations[i]
            if np.all(np.isfinite(R)):
                np.testing.assert_allclose(q, _scipy_quat(R), rtol=0, atol=1e-12)
            else:
                assert np.all(np.isnan(q))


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


def test_non_finite_values_read_back_as_written(tmp_path):
    path = tmp_path / "nan.mcap"
    flow = np.arange(FLOW_SIZE, dtype=float)
    flow[[3, 7, 8, 9]] = [np.nan, np.inf, -np.inf, -1e40]
    action = np.zeros(29)
    action[[0, 1]] = [np.inf, np.nan]
    with RunLogWriter(path) as w:
        w.write_flow(0.0, flow)
        w.write_action(0.0, action)
        w.write_deviation(0.0, np.nan, True)
    log = read_run_log(path)
    assert np.isnan(log.contact_flow.values[0, 3]) and log.contact_flow.values[0, 7] == np.inf
    assert log.contact_flow.values[0, 8] == log.contact_flow.values[0, 9] == -np.inf  # -1e40 is beyond float32
    np.testing.assert_array_equal(np.delete(log.contact_flow.values[0], [3, 7, 8, 9]), np.delete(flow, [3, 7, 8, 9]))
    np.testing.assert_array_equal(log.action.values[0], action)
    assert np.isnan(log.deviation.deviation[0]) and log.deviation.replan_request[0]


def test_objects_with_no_objects(tmp_path):
    path = tmp_path / "none.mcap"
    with RunLogWriter(path) as w:
        w.write_objects(0.0, ObjectStates((), np.zeros((0, 7)), np.zeros((0, 6))))
        w.write_objects(0.02, ObjectStates((), np.zeros((0, 7)), np.zeros((0, 6))))
    log = read_run_log(path)
    assert log.objects.poses.shape == (2, 0, 7)
    assert [len(m.transforms) for _, m in read_topic(path, "/objects")] == [0, 0]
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


def _one_channel_log(path, topic, *, schema_name, schema_encoding, schema_data, message_encoding, data):
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start()
        schema_id = writer.register_schema(name=schema_name, encoding=schema_encoding, data=schema_data)
        channel_id = writer.register_channel(topic=topic, message_encoding=message_encoding, schema_id=schema_id)
        writer.add_message(channel_id=channel_id, log_time=0, data=data, publish_time=0)
        writer.finish()


def test_a_log_of_the_earlier_json_format_raises(tmp_path):
    path = tmp_path / "json.mcap"
    _one_channel_log(
        path,
        "/action",
        schema_name="oc_drake.Action",
        schema_encoding="jsonschema",
        schema_data=json.dumps({"type": "object"}).encode(),
        message_encoding="json",
        data=json.dumps({"values": [0.0] * 29}).encode(),
    )
    with pytest.raises(
        InvalidRunLogError, match=r"json\.mcap: topic /action has message encoding 'json' \(a log of oc_drake's earlier JSON"
    ):
        read_run_log(path)


def test_a_topic_with_another_message_type_or_undecodable_bytes_raises(tmp_path):
    from oc_drake.proto import run_log

    path = tmp_path / "swapped.mcap"
    flow = run_log.file_descriptor_set(run_log.CONTACT_FLOW)
    _one_channel_log(
        path,
        "/action",
        schema_name="oc_drake.ContactFlow",
        schema_encoding="protobuf",
        schema_data=flow,
        message_encoding="protobuf",
        data=b"",
    )
    with pytest.raises(InvalidRunLogError, match="topic /action has schema 'oc_drake.ContactFlow'"):
        read_run_log(path)
    path = tmp_path / "garbage.mcap"
    action = run_log.file_descriptor_set(run_log.ACTION)
    _one_channel_log(
        path,
        "/action",
        schema_name="oc_drake.Action",
        schema_encoding="protobuf",
        schema_data=action,
        message_encoding="protobuf",
        data=b"\x12\x40\x00",
    )
    with pytest.raises(
        InvalidRunLogError, match=r"garbage\.mcap: a /action message \(log time 0 ns\) does not decode as oc_drake.Action"
    ):
        read_topic(path, "/action")
    path = tmp_path / "no_descriptors.mcap"
    _one_channel_log(
        path,
        "/action",
        schema_name="oc_drake.Action",
        schema_encoding="protobuf",
        schema_data=b"\xff\xff",
        message_encoding="protobuf",
        data=b"",
    )
    with pytest.raises(InvalidRunLogError, match="the schema of topic /action is not a readable FileDescriptorSet"):
        read_run_log(path)


def test_a_complete_log_is_not_truncated_and_warns_nothing(written):
    path, _, _ = written
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert not read_run_log(path).truncated
        read_topic(path, "/events")


@pytest.fixture(scope="module")
def chunked(tmp_path_factory):
    """A log of 200 ticks (robot first in each) in chunks of 64 KiB, with its chunk index as mcap's reader gives it."""
    path = tmp_path_factory.mktemp("chunked") / "run.mcap"
    rng = np.random.default_rng(3)
    with RunLogWriter(path, chunk_size=64 * 1024) as w:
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
    with pytest.raises(ValueError, match="chunk_size"):
        RunLogWriter(tmp_path / "zero.mcap", chunk_size=0)
    with RunLogWriter(path) as w:
        with pytest.raises(ValueError, match="contact_flow: expected shape"):
            w.write_flow(0.0, np.zeros(10))
        with pytest.raises(ValueError, match="log time"):
            w.write_action(-0.1, np.zeros(29))
        with pytest.raises(ValueError, match="event tick must be >= 0, got -1"):
            w.write_event(0.0, -1, "before the start")
    assert w.closed
    with pytest.raises(RuntimeError, match="closed"):
        w.write_event(0.0, 0, "late")
    with pytest.raises(ValueError, match="unknown topic"):
        read_topic(path, "/nope")
    assert read_run_log(path).action.values.shape == (0, 29)  # still a valid, empty log
