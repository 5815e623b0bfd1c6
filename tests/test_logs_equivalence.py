"""`RunLogWriter` writes the same message bytes as its numpy reference form (old `_floats`, `rotation_to_quat`)."""

from __future__ import annotations

import json

import numpy as np
from mcap.reader import make_reader

from oc_drake.contact_flow import FLOW_SIZE
from oc_drake.logs import RunLogWriter, _quaternions
from oc_drake.models import g1
from oc_drake.observation import body_poses_from_state
from oc_drake.spatial import quat_to_rotation, rotation_to_quat, yaw_quaternion
from oc_drake.state import BodyPoses, ObjectStates, RobotSnapshot, RobotState


def _ref_floats(values, shape):
    a = np.asarray(values, dtype=np.float64)
    assert a.shape == shape
    if np.all(np.isfinite(a)):
        return a.tolist()
    out = a.astype(object)
    out[~np.isfinite(a)] = None
    return out.tolist()


def _ref_transform(ns, child, position, quaternion):
    p = _ref_floats(position, (3,))
    w, x, y, z = _ref_floats(quaternion, (4,))
    return {
        "timestamp": {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000},
        "parent_frame_id": "world",
        "child_frame_id": child,
        "translation": {"x": p[0], "y": p[1], "z": p[2]},
        "rotation": {"x": x, "y": y, "z": z, "w": w},
    }


def _ref_messages(t, snap, objects, flow, action, deviation):
    """(topic, message) in the order the writer writes them, built as the writer did before it wrote Python floats."""
    ns = int(round(t * 1e9))
    s = snap.state
    robot = {
        "time": float(t),
        "base_position": _ref_floats(s.base_position, (3,)),
        "base_quaternion": _ref_floats(s.base_quaternion, (4,)),
        "base_linear_velocity": _ref_floats(s.base_linear_velocity, (3,)),
        "base_angular_velocity": _ref_floats(s.base_angular_velocity, (3,)),
        "joint_positions": _ref_floats(s.joint_positions, (29,)),
        "joint_velocities": _ref_floats(s.joint_velocities, (29,)),
    }
    quats = rotation_to_quat(snap.bodies.rotations)
    tf = [_ref_transform(ns, g1.BASE_BODY, s.base_position, s.base_quaternion)]
    tf += [_ref_transform(ns, name, snap.bodies.positions[i], quats[i]) for i, name in enumerate(g1.TRACKED_BODIES)]
    poses = np.asarray(objects.poses, dtype=np.float64)
    out = [("/robot/state", robot), ("/tf", {"transforms": tf})]
    out.append(("/objects", {"names": list(objects.names), "poses": _ref_floats(poses, (len(objects.names), 7))}))
    out.append(("/tf", {"transforms": [_ref_transform(ns, n, poses[i, :3], poses[i, 3:]) for i, n in enumerate(objects.names)]}))
    out.append(("/contact_flow", {"values": _ref_floats(flow, (FLOW_SIZE,))}))
    out.append(("/action", {"values": _ref_floats(action, (29,))}))
    d = float(deviation[0])
    out.append(("/monitor/deviation", {"deviation": d if np.isfinite(d) else None, "replan_request": bool(deviation[1])}))
    return [(topic, json.dumps(m, separators=(",", ":"), allow_nan=False).encode()) for topic, m in out]


def _sample(rng, *, non_finite):
    quat = rng.normal(size=4)
    state = RobotState(
        rng.normal(size=3),
        quat / np.linalg.norm(quat),
        rng.normal(size=3),
        rng.normal(size=3),
        g1.NOMINAL_POSES[g1.DEFAULT_POSE] + rng.normal(scale=0.3, size=29),
        rng.normal(size=29) * 1e3,
    )
    bodies = body_poses_from_state(state)
    flow, action = rng.normal(size=FLOW_SIZE) * 10.0 ** rng.integers(-8, 8), rng.normal(size=29)
    if non_finite:
        flow[rng.integers(0, FLOW_SIZE, 3)] = [np.nan, np.inf, -np.inf]
        action[4] = np.nan
        rotations = bodies.rotations.copy()
        rotations[2, 1, 1] = np.nan
        bodies = BodyPoses(bodies.positions, rotations)
    objects = ObjectStates(
        ("box", "chair"),
        np.concatenate([rng.normal(size=(2, 3)), np.stack([yaw_quaternion(a) for a in rng.uniform(-3, 3, 2)])], axis=1),
        np.zeros((2, 6)),
    )
    deviation = (np.nan if non_finite else float(rng.uniform()), float(rng.integers(0, 2)))
    return RobotSnapshot(state, bodies), objects, flow, action, deviation


def test_writer_bytes_equal_the_reference(tmp_path):
    rng = np.random.default_rng(3)
    path = tmp_path / "run.mcap"
    expected = []
    with RunLogWriter(path) as w:
        for k in range(30):
            t = 0.02 * k
            snap, objects, flow, action, deviation = _sample(rng, non_finite=k % 5 == 4)
            w.write_robot(t, snap)
            w.write_objects(t, objects)
            w.write_flow(t, flow)
            w.write_action(t, action)
            w.write_deviation(t, *deviation)
            expected += _ref_messages(t, snap, objects, flow, action, deviation)
    with open(path, "rb") as f:
        got = [(channel.topic, message.data) for _, channel, message in make_reader(f).iter_messages(log_time_order=False)]
    assert len(got) == len(expected)
    for (topic, data), (want_topic, want) in zip(got, expected, strict=True):
        assert topic == want_topic
        assert data == want


def test_quaternions_equal_rotation_to_quat_bit_for_bit() -> None:
    rng = np.random.default_rng(0)
    q = rng.normal(size=(2000, 4))
    R = quat_to_rotation(q / np.linalg.norm(q, axis=1, keepdims=True))
    # each of Shepperd's four branches, exactly
    R = np.concatenate([R, np.stack([np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])])])
    np.testing.assert_array_equal(np.array(_quaternions(R)), rotation_to_quat(R))
    R[3, 0, 2] = np.nan
    np.testing.assert_array_equal(np.array(_quaternions(R)), rotation_to_quat(R))
