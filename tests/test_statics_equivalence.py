"""The batched forward kinematics and statics of `oc_drake.statics` equal the per-link reference computation."""

from __future__ import annotations

import numpy as np
import pytest

from oc_drake.models import g1
from oc_drake.statics import GRAVITY, mass_model, static_torques


def _reference_pose(base_position, base_quaternion, joint_positions):
    """`MassModel.pose` as it was: `ForwardKinematics` link by link, then the frames it needs."""
    mm = mass_model()
    p, R = mm.fk(base_position, base_quaternion, joint_positions)
    joint_rows = [mm.fk.bodies.index(g1.g1_description().joint(j).child) for j in g1.JOINT_NAMES]
    tracked_rows = [mm.fk.bodies.index(b) for b in g1.TRACKED_BODIES]
    n = len(mm.links)
    coms = p[:n] + np.einsum("bij,bj->bi", R[:n], mm.com)
    axes = np.einsum("jik,jk->ji", R[joint_rows], mm.axes)
    return coms, p[joint_rows], axes, p[tracked_rows], R[tracked_rows]


def _reference_torques(pose, forces, torques=()):
    """`static_torques` as it was: ``np.cross``, one force at a time."""
    mm = mass_model()
    weights = mm.mass[:, None] * GRAVITY
    moment = mm.distal @ np.cross(pose.coms, weights) - np.cross(pose.origins, mm.distal @ weights)
    for body, point, force in forces:
        rows = mm.tracked_distal[:, body]
        moment[rows] += np.cross(point, force) - np.cross(pose.origins[rows], force)
    for body, torque in torques:
        moment[mm.tracked_distal[:, body]] += torque
    return -np.einsum("ji,ji->j", pose.axes, moment)


def _random_configuration(rng):
    quaternion = rng.normal(size=4)
    return rng.normal(size=3), quaternion / np.linalg.norm(quaternion), rng.uniform(-np.pi, np.pi, g1.NUM_JOINTS)


@pytest.mark.parametrize("seed", range(5))
def test_pose_equals_the_link_by_link_forward_kinematics(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(20):
        config = _random_configuration(rng)
        pose = mass_model().pose(*config)
        for got, want in zip(
            (pose.coms, pose.origins, pose.axes, pose.tracked_p, pose.tracked_R), _reference_pose(*config), strict=True
        ):
            assert got.shape == want.shape
            np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-12)


def test_pose_at_the_nominal_pose_and_identity_base() -> None:
    q = g1.NOMINAL_POSES[g1.DEFAULT_POSE]
    config = (np.array([0.0, 0.0, 0.76]), np.array([1.0, 0.0, 0.0, 0.0]), q)
    pose = mass_model().pose(*config)
    for got, want in zip(
        (pose.coms, pose.origins, pose.axes, pose.tracked_p, pose.tracked_R), _reference_pose(*config), strict=True
    ):
        np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_static_torques_equal_the_force_by_force_sum(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    for _ in range(20):
        pose = mass_model().pose(*_random_configuration(rng))
        forces = [(int(rng.integers(0, 5)), rng.normal(size=3), 100.0 * rng.normal(size=3)) for _ in range(rng.integers(0, 6))]
        torques = [(int(rng.integers(0, 5)), 10.0 * rng.normal(size=3)) for _ in range(rng.integers(0, 3))]
        np.testing.assert_allclose(
            static_torques(pose, forces, torques), _reference_torques(pose, forces, torques), rtol=0.0, atol=1e-9
        )
    pose = mass_model().pose(*_random_configuration(rng))
    np.testing.assert_allclose(static_torques(pose, []), _reference_torques(pose, []), rtol=0.0, atol=1e-9)
