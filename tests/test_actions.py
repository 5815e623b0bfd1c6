"""The policy's action mapping and its view of the active object, against hand-computed values."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from oc_drake.actions import ACTION_MODES, absolute_targets, active_object_pose, joint_targets, residual_targets
from oc_drake.models import g1
from oc_drake.observation import no_object
from oc_drake.state import ObjectStates

KNEE = g1.JOINT_INDEX["left_knee_joint"]
WRIST = g1.JOINT_INDEX["right_wrist_yaw_joint"]


def test_absolute_is_the_nominal_pose_plus_the_scaled_action() -> None:
    nominal = g1.NOMINAL_POSES["knees_bent"]
    np.testing.assert_array_equal(absolute_targets(np.zeros(29)), nominal)
    action = np.zeros(29)
    action[KNEE], action[WRIST] = 1.0, -2.0
    got = absolute_targets(action)
    # 0.25 x effort limit / kp: the knee's 139 N m over 99.098 N m/rad, the wrist's 5 N m over 16.778 N m/rad
    assert got[KNEE] == pytest.approx(0.669 + 0.25 * 139.0 / 99.098427782326, rel=1e-12)
    assert got[WRIST] == pytest.approx(0.0 - 2.0 * 0.25 * 5.0 / 16.77832748185191, rel=1e-12)
    others = np.ones(29, dtype=bool)
    others[[KNEE, WRIST]] = False
    np.testing.assert_array_equal(got[others], nominal[others])
    np.testing.assert_array_equal(joint_targets(action), got)  # absolute is the default mode


def test_residual_is_the_reference_plus_the_feedforward_offset_plus_the_scaled_action() -> None:
    reference = np.full(29, 0.1)
    feedforward = np.zeros(29)
    feedforward[KNEE] = 2.0 * g1.KP[KNEE]  # an offset of 2 rad, to read the sum by eye
    action = np.zeros(29)
    action[KNEE] = 0.5
    got = residual_targets(action, reference, feedforward, scale=0.2)
    assert got[KNEE] == pytest.approx(0.1 + 2.0 + 0.2 * 0.5, rel=1e-15)
    np.testing.assert_allclose(np.delete(got, KNEE), 0.1, rtol=0.0, atol=0.0)
    # default scale: g1.ACTION_SCALE, per joint
    default = residual_targets(np.ones(29), reference, np.zeros(29))
    np.testing.assert_allclose(default, 0.1 + g1.ACTION_SCALE, rtol=1e-15)
    via_mode = joint_targets(np.ones(29), "residual", reference_positions=reference, feedforward=np.zeros(29))
    np.testing.assert_array_equal(via_mode, default)


def test_residual_with_no_action_is_the_assisted_executors_target() -> None:
    from oc_drake.assist import AssistedController
    from oc_drake.reference import Keyframe, Phase, build_reference
    from oc_drake.spatial import yaw_quaternion

    q = g1.NOMINAL_POSES[g1.DEFAULT_POSE]
    start = Keyframe(np.array([0.0, 0.0, 0.76]), yaw_quaternion(0.0), q, np.zeros((0, 7)))
    end = Keyframe(np.array([0.1, 0.0, 0.76]), yaw_quaternion(0.0), q, np.zeros((0, 7)))
    ref = build_reference(start, [Phase("p", end, (False, False, True, True))], object_names=())
    cmd = AssistedController({}, {})(ref, 2)
    got = residual_targets(np.zeros(29), ref.joint_positions[2], cmd.feedforward)
    np.testing.assert_allclose(got, cmd.joint_targets, rtol=0.0, atol=1e-12)


@pytest.mark.parametrize("mode", ACTION_MODES)
def test_a_batch_equals_its_rows(mode: str) -> None:
    rng = np.random.default_rng(4)
    actions = rng.uniform(-1, 1, (6, 29))
    reference = rng.uniform(-1, 1, (6, 29))
    feedforward = rng.normal(size=(6, 29)) * 10.0
    batch = joint_targets(actions, mode, reference_positions=reference, feedforward=feedforward)
    assert batch.shape == (6, 29)
    for i in range(6):
        row = joint_targets(actions[i], mode, reference_positions=reference[i], feedforward=feedforward[i])
        assert row.shape == (29,)
        np.testing.assert_array_equal(batch[i], row)
    assert len({tuple(r) for r in batch}) == 6  # the rows differ: the comparison is not of copies of one row


def test_bad_shapes_and_modes_are_named() -> None:
    with pytest.raises(ValueError, match=r"action: expected shape \(\.\.\., 29\)"):
        absolute_targets(np.zeros(28))
    with pytest.raises(ValueError, match="reference_positions"):
        residual_targets(np.zeros(29), np.zeros(3), np.zeros(29))
    with pytest.raises(ValueError, match="scale"):
        residual_targets(np.zeros(29), np.zeros(29), np.zeros(29), scale=np.ones(3))
    with pytest.raises(ValueError, match="residual.*reference_positions"):
        joint_targets(np.zeros(29), "residual")
    with pytest.raises(ValueError, match="'delta'"):
        joint_targets(np.zeros(29), "delta")


def _objects() -> ObjectStates:
    poses = np.array([[1.0, 2.0, 3.0, 0.6, 0.0, 0.8, 0.0], [4.0, 5.0, 6.0, 1.0, 0.0, 0.0, 0.0]])
    return ObjectStates(("box", "ball"), poses, np.zeros((2, 6)))


def test_the_active_objects_pose_and_size_or_none() -> None:
    half = {"box": np.array([0.1, 0.2, 0.3]), "ball": [0.05, 0.05, 0.05]}
    box = active_object_pose(_objects(), "box", half)
    np.testing.assert_array_equal(box.position, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(box.quaternion, [0.6, 0.0, 0.8, 0.0])
    np.testing.assert_array_equal(box.half_extents, [0.1, 0.2, 0.3])
    assert float(box.present) == 1.0
    ball = active_object_pose(_objects(), "ball", half)
    np.testing.assert_array_equal(ball.position, [4.0, 5.0, 6.0])
    assert ball.half_extents.dtype == np.float64
    absent = no_object()
    for obj in (active_object_pose(_objects(), None, half), active_object_pose(_objects(), "basket", half)):
        assert float(obj.present) == 0.0
        for name in ("position", "quaternion", "half_extents"):
            np.testing.assert_array_equal(getattr(obj, name), getattr(absent, name))
    with pytest.raises(KeyError, match="half_extents.*'box'"):
        active_object_pose(_objects(), "box", {"ball": [0.05, 0.05, 0.05]})


def test_the_actions_core_imports_no_simulator() -> None:
    code = "import sys, oc_drake.actions\nprint(','.join(m for m in ('pydrake', 'mujoco', 'torch') if m in sys.modules))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == ""


def test_targets_are_clamped_to_the_joint_ranges_widened_by_the_margin():
    from oc_drake.actions import TARGET_LIMIT_MARGIN, joint_targets

    lower, upper = g1.joint_limits()
    q = g1.NOMINAL_POSES[g1.DEFAULT_POSE]
    # A fallen robot's balance prior: feedforward torques far beyond anything the joints can take.
    huge = np.tile(g1.KP * 70.0, (2, 1)) * np.array([[1.0], [-1.0]])
    for mode in ("residual", "balanced"):
        t = joint_targets(np.zeros((2, 29)), mode, reference_positions=np.tile(q, (2, 1)), feedforward=huge)
        np.testing.assert_allclose(t[0], upper + TARGET_LIMIT_MARGIN)
        np.testing.assert_allclose(t[1], lower - TARGET_LIMIT_MARGIN)
    np.testing.assert_allclose(joint_targets(np.full(29, 1e6), "absolute"), upper + TARGET_LIMIT_MARGIN)
    # Within the ranges nothing changes.
    small = joint_targets(np.full(29, 0.1), "residual", reference_positions=q, feedforward=np.zeros(29))
    np.testing.assert_allclose(small, q + g1.ACTION_SCALE * 0.1)
