"""`train.env.reward.PaperReward`: the env's step data into the paper's reward terms, against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from oc_drake.contact_flow import FlowTargets
from oc_drake.models import g1
from oc_drake.models.scene import default_scene
from oc_drake.spatial import rotation_to_quat
from oc_drake.state import BodyPoses, RobotState
from train.env.backend import ELBOW_WRIST_INDEX, CpuBackend
from train.env.env import EnvConfig, StepData, TrackingEnv
from train.env.episodes import StandSource
from train.env.reward import PaperReward
from train.rewards import PENALTY_TERMS, TERMS, TRACKING_TERMS, RewardConfig

DT = 0.02
TRACKING_WEIGHT = 5.4
"""The paper's tracking weights summed (0.2 x 4 + 0.4 x 2 + 1.0 x 2 + 0.4 x 2 + 1.0)."""
OBJECT_WEIGHT = 2.8
"""The object and interaction terms' weights (1.0 x 2 + 0.4 x 2)."""


@pytest.fixture(scope="module")
def reference():
    return StandSource(default_scene(), duration_s=0.1).episode(0, np.random.default_rng(0)).reference


def _on_reference(reference, n: int = 2, **changes) -> StepData:
    """A step whose robot is exactly on the reference's frame 0 (box on its reference, contacts as planned, at rest)."""
    frame = FlowTargets.from_reference(reference).frames[0]
    p, R = reference.body_positions[0], reference.body_rotations[0]
    lower, upper = g1.joint_limits()
    box = np.concatenate([reference.object_poses[0, 0]])
    fields = dict(
        state=RobotState(
            np.tile(reference.pelvis_position[0], (n, 1)),
            np.tile(reference.pelvis_quaternion[0], (n, 1)),
            np.zeros((n, 3)),
            np.zeros((n, 3)),
            np.tile(reference.joint_positions[0], (n, 1)),
            np.zeros((n, 29)),
        ),
        bodies=BodyPoses(np.tile(p, (n, 1, 1)), np.tile(R, (n, 1, 1, 1))),
        previous_body_positions=np.tile(p, (n, 1, 1)),
        reference_frame=np.tile(frame, (n, 1)),
        reference_body_quaternions=np.tile(rotation_to_quat(R), (n, 1, 1)),
        reference_joint_positions=np.tile(reference.joint_positions[0], (n, 1)),
        reference_pelvis=np.zeros((n, 13)),
        object_pose=np.tile(box, (n, 1)),
        object_reference=np.tile(box, (n, 1)),
        object_present=np.ones(n),
        contacts=np.tile(reference.contacts[0].astype(float), (n, 1)),
        actuator_force=np.zeros((n, 29)),
        action=np.zeros((n, 29)),
        last_action=np.zeros((n, 29)),
        joint_targets=np.zeros((n, 29)),
        joint_limits=(lower, upper),
        dt=DT,
    )
    fields.update(changes)
    return StepData(**fields)


def test_a_robot_on_its_reference_earns_every_tracking_weight(reference):
    out = PaperReward()(_on_reference(reference, object_present=np.array([1.0, 0.0])))
    np.testing.assert_allclose(out.total, [DT * TRACKING_WEIGHT, DT * (TRACKING_WEIGHT - OBJECT_WEIGHT)], rtol=1e-12)
    for name in TRACKING_TERMS:
        np.testing.assert_allclose(out.terms[name][0], 1.0, rtol=1e-12)
    for name in PENALTY_TERMS:
        np.testing.assert_array_equal(out.terms[name], 0.0)
    assert sorted(out.weighted) == sorted(TERMS)


def test_a_shifted_robot_loses_the_world_terms_and_keeps_the_local_ones(reference):
    shift = np.array([0.3, 0.0, 0.0])  # the whole robot 0.3 m off in x (= sigma of the position terms)
    step = _on_reference(reference)
    moved = BodyPoses(step.bodies.positions + shift, step.bodies.rotations)
    out = PaperReward()(_on_reference(reference, bodies=moved, previous_body_positions=moved.positions))
    e = math.exp(-1.0)
    np.testing.assert_allclose(out.terms["torso_position"], e, rtol=1e-12)
    np.testing.assert_allclose(out.terms["wrist_position"], e, rtol=1e-12)
    np.testing.assert_allclose(out.terms["local_body_position"], 1.0, rtol=1e-12)  # relative to the anchor: unchanged
    np.testing.assert_allclose(out.terms["object_position"], 1.0, rtol=1e-12)  # the box stayed
    # each hand is 0.3 m further from the box than planned: exp(-0.09 / 0.1^2)
    np.testing.assert_allclose(out.terms["interaction_position"], math.exp(-0.09 / 0.01), rtol=1e-9)


def test_the_penalties_from_the_step(reference):
    n = 2
    action = np.full((n, 29), 0.1)
    force = np.zeros((n, 29))
    force[:, ELBOW_WRIST_INDEX] = 10.0
    force[:, g1.JOINT_INDEX["left_knee_joint"]] = 100.0  # not an elbow or wrist: not penalized
    step = _on_reference(reference, action=action, actuator_force=force)
    # the feet 1 cm further in x than one policy step ago: 0.5 m/s each; world 1's feet are off the ground
    previous = step.previous_body_positions.copy()
    previous[:, 3:5, 0] -= 0.01
    contacts = step.contacts.copy()
    contacts[1, 2:] = 0.0
    lower, upper = g1.joint_limits()
    joints = step.state.joint_positions.copy()
    j = g1.JOINT_INDEX["left_elbow_joint"]
    soft_upper = (lower[j] + upper[j]) / 2 + 0.9 * (upper[j] - lower[j]) / 2
    joints[:, j] = soft_upper + 0.05  # 0.05 rad past the soft limit
    state = RobotState(
        step.state.base_position, step.state.base_quaternion, step.state.base_linear_velocity,
        step.state.base_angular_velocity, joints, step.state.joint_velocities,
    )  # fmt: skip
    out = PaperReward()(
        _on_reference(
            reference, action=action, actuator_force=force, previous_body_positions=previous, contacts=contacts, state=state
        )
    )
    np.testing.assert_allclose(out.terms["action_rate"], 29 * 0.01, rtol=1e-12)
    np.testing.assert_allclose(out.terms["elbow_wrist_torque"], 8 * 100.0, rtol=1e-12)
    np.testing.assert_allclose(out.terms["foot_slip"], [1.0, 0.0], rtol=1e-9)
    np.testing.assert_allclose(out.terms["joint_limit"], 0.05, rtol=1e-9)
    np.testing.assert_allclose(out.weighted["foot_slip"], [DT * -0.1, 0.0], rtol=1e-9)
    # world 1's feet are off while the reference has them down: contact matching drops to exp(-2/4)
    np.testing.assert_allclose(out.terms["contact_matching"], [1.0, math.exp(-0.5)], rtol=1e-12)


def test_the_env_logs_every_weighted_term_and_its_reward_is_their_sum():
    spec = default_scene()
    from oc_drake.models.mujoco_builder import build_mujoco_model

    scene = build_mujoco_model(spec)
    env = TrackingEnv(CpuBackend([scene] * 3, threads=0), StandSource(spec), EnvConfig())
    env.reset()
    _, rewards, _, extras = env.step(torch.zeros(3, 29))
    log = extras["log"]
    assert {f"reward/{t}" for t in TERMS} <= set(log)
    assert log["reward/total"] == pytest.approx(sum(log[f"reward/{t}"] for t in TERMS), rel=1e-9)
    assert log["reward/total"] == pytest.approx(float(rewards.double().mean()), rel=1e-6)
    # standing still on a stand reference: nearly every tracking weight (the box and its reference agree)
    assert 0.9 * DT * TRACKING_WEIGHT < float(rewards.min()) < DT * TRACKING_WEIGHT
    assert RewardConfig().step_dt_s == DT
