"""The numpy forward kinematics over batches and for any joint axis, against independent references."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.linalg import expm

from oc_drake.adapters import DrakeRobotAdapter
from oc_drake.kinematics import ForwardKinematics
from oc_drake.models import g1
from oc_drake.models.urdf import RobotDescription
from oc_drake.spatial import quat_to_rotation
from oc_drake.state import RobotState

BODIES = (g1.BASE_BODY,) + g1.TRACKED_BODIES


def _random_configurations(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    lower, upper = g1.joint_limits()
    quat = rng.normal(size=(n, 4))
    return rng.uniform(-2, 2, (n, 3)), quat / np.linalg.norm(quat, axis=1, keepdims=True), rng.uniform(lower, upper, (n, 29))


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _homogeneous_fk(description: RobotDescription, body: str, p: np.ndarray, quat: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The 4 x 4 world pose of ``body``: the URDF's transforms multiplied from the root, each joint's rotation as expm of its skew axis."""
    by_child = {j.child: j for j in description.joints}
    chain = []
    b = body
    while b != description.root:
        chain.append(by_child[b])
        b = by_child[b].parent
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = quat_to_rotation(quat), p
    for joint in reversed(chain):
        origin = np.eye(4)
        origin[:3, :3], origin[:3, 3] = joint.R_PJ, joint.origin_xyz
        motion = np.eye(4)
        if joint.type == "revolute":
            axis = joint.axis / np.linalg.norm(joint.axis)
            motion[:3, :3] = expm(_skew(axis) * q[g1.JOINT_INDEX[joint.name]])
        X = X @ origin @ motion
    return X


def test_a_batch_of_frames_agrees_with_drake_frame_by_frame(drake_scene):
    scene, _, context = drake_scene
    pc = scene.plant.GetMyContextFromRoot(context.Clone())
    adapter = DrakeRobotAdapter(scene.plant, scene.robot)
    p, quat, q = _random_configurations(40, seed=1)
    p_fk, R_fk = ForwardKinematics(BODIES)(p, quat, q)
    assert p_fk.shape == (40, len(BODIES), 3) and R_fk.shape == (40, len(BODIES), 3, 3)
    for n in range(40):
        adapter.set_state(pc, RobotState(p[n], quat[n], np.zeros(3), np.zeros(3), q[n], np.zeros(29)))
        for k, name in enumerate(BODIES):
            X = scene.plant.EvalBodyPoseInWorld(pc, scene.bodies[name])
            np.testing.assert_allclose(p_fk[n, k], X.translation(), atol=1e-12)
            np.testing.assert_allclose(R_fk[n, k], X.rotation().matrix(), atol=1e-12)


def test_one_configuration_and_any_batch_shape_give_the_same_poses():
    # The single-configuration path (Python floats) and the batched one (arrays) are two codes.
    p, quat, q = _random_configurations(6, seed=2)
    fk = ForwardKinematics(BODIES)
    p_b, R_b = fk(p.reshape(2, 3, 3), quat.reshape(2, 3, 4), q.reshape(2, 3, 29))
    for n in range(6):
        p_1, R_1 = fk(p[n], quat[n], q[n])
        np.testing.assert_allclose(p_b.reshape(6, -1, 3)[n], p_1, atol=1e-14)
        np.testing.assert_allclose(R_b.reshape(6, -1, 3, 3)[n], R_1, atol=1e-14)
    # One pelvis pose broadcast against a batch of joint positions.
    p_c, _ = fk(p[0], quat[0], q)
    np.testing.assert_allclose(p_c[3], fk(p[0], quat[0], q[3])[0], atol=1e-14)


@pytest.mark.parametrize("batched", [False, True])
def test_joints_with_tilted_axes_and_turned_frames_follow_the_homogeneous_product(batched):
    # The G1's axes are all coordinate axes; tilt every one (and every joint frame) to reach the general path.
    rng = np.random.default_rng(3)
    d = g1.g1_description()
    joints = []
    for j in d.joints:
        axis = j.axis + rng.uniform(-0.3, 0.3, 3)
        joints.append(
            dataclasses.replace(j, axis=axis / np.linalg.norm(axis), origin_rpy=j.origin_rpy + rng.uniform(-0.2, 0.2, 3))
        )
    tilted = dataclasses.replace(d, joints=tuple(joints))
    fk = ForwardKinematics(g1.TRACKED_BODIES, description=tilted)
    p, quat, q = _random_configurations(5, seed=4)
    p_fk, R_fk = fk(p, quat, q) if batched else (None, None)
    for n in range(5):
        p_n, R_n = (p_fk[n], R_fk[n]) if batched else fk(p[n], quat[n], q[n])
        for k, body in enumerate(g1.TRACKED_BODIES):
            X = _homogeneous_fk(tilted, body, p[n], quat[n], q[n])
            np.testing.assert_allclose(p_n[k], X[:3, 3], atol=1e-12)
            np.testing.assert_allclose(R_n[k], X[:3, :3], atol=1e-12)
