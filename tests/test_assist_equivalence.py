"""The assist servo's math against independent references: scipy's rotations and hand-computed wrenches and impulses."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from oc_drake.assist import AssistGains, AssistOutput, ServoCommand, pelvis_wrench, servo_step
from oc_drake.models import g1
from oc_drake.spatial import (
    quat_to_rotation,
    quat_to_rotation_entries,
    rotation_error,
    rotation_log,
    rotation_to_quat,
    rotation_vector_between,
)
from oc_drake.state import RobotState

GAINS = AssistGains()
LEVEL = np.array([1.0, 0.0, 0.0, 0.0])
PELVIS = np.array([0.2, -0.1, 0.75])
TORSO = PELVIS + np.array([0.0, 0.0, 0.4])  # straight above: the pelvis-to-torso axis is world z
ZERO3 = np.zeros(3)


def _unit_vectors(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _same_rotation_vector(got: np.ndarray, want: np.ndarray, angle: float, atol: float) -> None:
    """``got`` equals ``want``; at a half turn ``-want`` names the same rotation and is accepted too."""
    if angle > np.pi - 1e-3 and np.abs(got + want).max() < np.abs(got - want).max():
        want = -want
    np.testing.assert_allclose(got, want, rtol=0.0, atol=atol)


# Angles near 0 and near pi, where a rotation log loses accuracy if done naively (acos, a 1/sin).
ANGLES = [0.0, 1e-12, 1e-9, 1e-7, 1e-4, 0.3, 1.0, 2.0, 3.0, np.pi - 1e-3, np.pi - 1e-6, np.pi - 1e-8, np.pi - 1e-10, np.pi]


@pytest.mark.parametrize("angle", ANGLES)
def test_rotation_log_equals_scipys_rotation_vector(angle: float) -> None:
    rng = np.random.default_rng(int(angle * 1e3))
    axes = _unit_vectors(rng, 100)
    R = Rotation.from_rotvec(axes * angle).as_matrix()
    got = rotation_log(R)
    assert got.shape == (100, 3)
    # Near a half turn the log is ill-conditioned: a rounding of 1e-16 in R moves the vector by about 1e-16 / (pi - angle).
    atol = 1e-12 if angle < 3.0 else 1e-7
    for g, R_i in zip(got, R, strict=True):
        _same_rotation_vector(g, Rotation.from_matrix(R_i).as_rotvec(), angle, atol)
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), angle, rtol=0.0, atol=atol)


@pytest.mark.parametrize("angle", ANGLES)
def test_rotation_error_is_the_rotation_from_the_measured_to_the_desired(angle: float) -> None:
    rng = np.random.default_rng(7 + int(angle * 1e3))
    for axis, start in zip(_unit_vectors(rng, 50), Rotation.random(50, random_state=1), strict=True):
        R = start.as_matrix()
        R_desired = (Rotation.from_rotvec(axis * angle) * start).as_matrix()  # turn R by angle about axis, world frame
        want = Rotation.from_matrix(R_desired @ R.T).as_rotvec()
        atol = 1e-12 if angle < 3.0 else 1e-7
        _same_rotation_vector(rotation_error(R_desired, R), want, angle, atol)
        flat = rotation_vector_between(R_desired.ravel().tolist(), R.ravel().tolist())
        _same_rotation_vector(np.array(flat), want, angle, atol)


def test_quat_to_rotation_entries_equal_the_batched_form_and_scipy() -> None:
    rng = np.random.default_rng(3)
    q = rng.normal(size=(200, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    for quat, R, R_scipy in zip(q, quat_to_rotation(q), Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix(), strict=True):
        entries = quat_to_rotation_entries(*quat.tolist())
        assert all(isinstance(e, float) for e in entries)
        np.testing.assert_allclose(np.array(entries).reshape(3, 3), R, rtol=0.0, atol=1e-15)
        np.testing.assert_allclose(np.array(entries).reshape(3, 3), R_scipy, rtol=0.0, atol=1e-14)


def _target(position=PELVIS, quaternion=LEVEL, velocity=(0.0, 0.0, 0.0), angular_velocity=(0.0, 0.0, 0.0)) -> np.ndarray:
    return np.concatenate([position, quaternion, velocity, angular_velocity]).astype(float)


def _wrench(target, position=PELVIS, quaternion=LEVEL, velocity=ZERO3, angular_velocity=ZERO3, elapsed=0.0, gains=GAINS):
    return pelvis_wrench(target, elapsed, position, quaternion, velocity, angular_velocity, TORSO, gains)


def test_a_position_error_under_the_bound_gives_the_spring_force_alone() -> None:
    w = _wrench(_target(PELVIS + np.array([0.01, -0.02, 0.03])))
    np.testing.assert_allclose(w.force, [20.0, -40.0, 60.0], rtol=1e-12)  # kp_force 2000 N/m x error
    for v in (w.torque, w.couple_force, w.yaw_torque):
        np.testing.assert_allclose(v, 0.0, atol=1e-12)
    # The damper: 0.1 m/s too slow upwards adds kd_force 200 N s/m x 0.1 m/s.
    slow = _wrench(_target(velocity=(0.0, 0.0, 0.1)))
    np.testing.assert_allclose(slow.force, [0.0, 0.0, 20.0], rtol=1e-12)


def test_a_large_position_error_is_clipped_to_the_bound_along_the_error() -> None:
    w = _wrench(_target(PELVIS + np.array([0.3, 0.0, 0.4])))  # 2000 x 0.5 m = 1000 N, bound 200 N
    np.testing.assert_allclose(w.force, [120.0, 0.0, 160.0], rtol=1e-12)


def test_a_yaw_error_gives_only_a_yaw_torque() -> None:
    yawed = rotation_to_quat(Rotation.from_rotvec([0.0, 0.0, 0.2]).as_matrix())
    w = _wrench(_target(), quaternion=yawed, angular_velocity=np.array([0.0, 0.0, 1.0]))
    # back by 0.2 rad: kp_yaw 100 x -0.2, and kd_yaw 2 x (0 - 1 rad/s)
    np.testing.assert_allclose(w.yaw_torque, [0.0, 0.0, -22.0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(w.torque, w.yaw_torque, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(w.couple_force, 0.0, atol=1e-12)
    np.testing.assert_allclose(w.force, 0.0, atol=1e-12)


def test_a_pitch_error_gives_a_couple_whose_moment_is_the_tilt_torque() -> None:
    pitched = rotation_to_quat(Rotation.from_rotvec([0.0, 0.1, 0.0]).as_matrix())
    w = _wrench(_target(), quaternion=pitched)
    tilt = np.array([0.0, -40.0, 0.0])  # kp_tilt 400 N m/rad x -0.1 rad
    np.testing.assert_allclose(w.torque, tilt, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(w.yaw_torque, 0.0, atol=1e-12)
    # r = (0, 0, 0.4): r x c = tilt with c horizontal gives c = (-100, 0, 0) N, on the torso; -c on the pelvis.
    np.testing.assert_allclose(w.couple_force, [-100.0, 0.0, 0.0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.cross(TORSO - PELVIS, w.couple_force), tilt, rtol=1e-12, atol=1e-12)


def test_a_large_rotation_error_is_clipped_with_tilt_and_yaw_scaled_alike() -> None:
    turned = rotation_to_quat(Rotation.from_rotvec([0.0, 0.3, 0.4]).as_matrix())
    w = _wrench(_target(), quaternion=turned)
    # unclipped: tilt 400 x (0, -0.3, 0) = (0, -120, 0), yaw 100 x (0, 0, -0.4) = (0, 0, -40); norm 126.5 > 80
    unclipped = np.array([0.0, -120.0, -40.0])
    k = GAINS.max_torque / np.linalg.norm(unclipped)
    np.testing.assert_allclose(w.torque, k * unclipped, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(w.yaw_torque, [0.0, 0.0, -40.0 * k], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(w.couple_force, [-120.0 * k / 0.4, 0.0, 0.0], rtol=1e-12, atol=1e-12)


def test_the_bodies_wrenches_add_up_to_the_assist() -> None:
    """Force and moment about the pelvis of what `AssistOutput.body_wrenches` applies equal the assist's force and torque."""
    rng = np.random.default_rng(5)
    for _ in range(50):
        quaternion = rotation_to_quat(Rotation.from_rotvec(0.3 * rng.normal(size=3)).as_matrix())
        target = _target(PELVIS + 0.02 * rng.normal(size=3), LEVEL, 0.1 * rng.normal(size=3), 0.3 * rng.normal(size=3))
        torso = PELVIS + np.array([0.0, 0.0, 0.4]) + 0.05 * rng.normal(size=3)
        w = pelvis_wrench(target, 0.01, PELVIS, quaternion, np.zeros(3), np.zeros(3), torso, GAINS)
        out = AssistOutput(w.force, w.torque, 0.0, 0.0, w.couple_force, w.yaw_torque).body_wrenches()
        np.testing.assert_allclose(out[0, 3:] + out[1, 3:], w.force, rtol=0.0, atol=1e-9)
        moment = out[0, :3] + out[1, :3] + np.cross(torso - PELVIS, out[1, 3:])
        np.testing.assert_allclose(moment, w.torque, rtol=0.0, atol=1e-9)


def _command(pelvis: np.ndarray, time_s: float = 0.0) -> ServoCommand:
    q = g1.NOMINAL_POSES[g1.DEFAULT_POSE]
    zero = np.zeros(g1.NUM_JOINTS)
    return ServoCommand(q.copy(), q.copy(), zero, zero, pelvis, time_s)


def _standing(height_error: float) -> RobotState:
    return RobotState.standing(base_position=PELVIS - np.array([0.0, 0.0, height_error]))


def test_servo_steps_sum_the_held_wrenches_into_the_impulses() -> None:
    """Three steps 1, 2, 3 cm too low under a yaw error: forces 20, 40, 60 N, torque 10 N m each; the impulses lag one step."""
    yawed = rotation_to_quat(Rotation.from_rotvec([0.0, 0.0, 0.1]).as_matrix())
    command = _command(_target())
    previous = AssistOutput.zero(force_impulse=1.0, torque_impulse=0.5)
    outputs = []
    for i, error in enumerate((0.01, 0.02, 0.03)):
        s = _standing(error)
        state = RobotState(
            s.base_position, yawed, s.base_linear_velocity, s.base_angular_velocity, s.joint_positions, s.joint_velocities
        )
        _, previous = servo_step(command, 0.0, state, TORSO - np.array([0.0, 0.0, error]), previous, GAINS)
        outputs.append(previous)
        np.testing.assert_allclose(previous.force, [0.0, 0.0, 20.0 * (i + 1)], rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(previous.torque), 10.0, rtol=1e-9)
    dt = 0.005
    np.testing.assert_allclose([o.force_impulse for o in outputs], [1.0, 1.0 + 20 * dt, 1.0 + 60 * dt], rtol=1e-12)
    np.testing.assert_allclose([o.torque_impulse for o in outputs], [0.5, 0.5 + 10 * dt, 0.5 + 20 * dt], rtol=1e-12)


def test_before_the_first_command_nothing_is_tracked_and_the_impulses_carry_on() -> None:
    held = AssistOutput(np.array([3.0, 4.0, 0.0]), np.array([0.0, 0.0, 2.0]), 1.0, 0.5, np.ones(3), np.ones(3))
    desired, out = servo_step(None, 0.3, _standing(0.05), TORSO, held, GAINS)
    assert desired is None
    for v in (out.force, out.torque, out.couple_force, out.yaw_torque):
        np.testing.assert_array_equal(v, np.zeros(3))
    assert out.force_impulse == pytest.approx(1.0 + 5.0 * 0.005, rel=1e-15)
    assert out.torque_impulse == pytest.approx(0.5 + 2.0 * 0.005, rel=1e-15)


def test_the_servo_tracks_the_plan_moved_on_since_the_command() -> None:
    v = np.linspace(-0.5, 0.5, g1.NUM_JOINTS)
    ff = np.linspace(1.0, 3.0, g1.NUM_JOINTS)
    q = g1.NOMINAL_POSES[g1.DEFAULT_POSE]
    command = ServoCommand(q + ff / g1.KP, q.copy(), v, ff, _target(velocity=(0.5, 0.0, 0.0)), time_s=1.0)
    state = RobotState.standing(joint_positions=q + 0.04 * v - 0.01, base_position=PELVIS + np.array([0.02, 0.0, 0.0]))
    desired, out = servo_step(command, 1.04, state, TORSO + np.array([0.02, 0.0, 0.0]), AssistOutput.zero(), GAINS)
    assert desired is not None
    # 40 ms on: the plan is at q + 0.04 v; the joints lag by 0.01 rad, which the extra stiffness (3 x) adds back.
    np.testing.assert_allclose(desired[: g1.NUM_JOINTS], q + 0.04 * v + ff / g1.KP + 3.0 * 0.01, rtol=0.0, atol=1e-12)
    np.testing.assert_array_equal(desired[g1.NUM_JOINTS :], v)
    # the pelvis target moved on by 0.5 m/s x 40 ms = 2 cm, where the pelvis is; it lags by 0.5 m/s
    np.testing.assert_allclose(out.force, [GAINS.kd_force * 0.5, 0.0, 0.0], rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("scale", [0.0, 0.25, 1.0])
def test_the_curriculum_scale_multiplies_the_applied_wrench(scale: float) -> None:
    pitched = rotation_to_quat(Rotation.from_rotvec([0.0, 0.1, 0.05]).as_matrix())
    s = _standing(0.02)
    state = RobotState(
        s.base_position, pitched, s.base_linear_velocity, s.base_angular_velocity, s.joint_positions, s.joint_velocities
    )
    previous = AssistOutput(np.array([0.0, 6.0, 8.0]), np.zeros(3), 2.0, 1.0, np.zeros(3), np.zeros(3))
    full = pelvis_wrench(_target(), 0.0, state.base_position, pitched, np.zeros(3), np.zeros(3), TORSO, GAINS)
    desired, out = servo_step(_command(_target()), 0.0, state, TORSO, previous, GAINS, scale=scale)
    _, unscaled = servo_step(_command(_target()), 0.0, state, TORSO, previous, GAINS)
    np.testing.assert_array_equal(unscaled.force, full.force)  # at the default scale: the wrench itself, bit for bit
    np.testing.assert_array_equal(unscaled.couple_force, full.couple_force)
    for got, want in (
        (out.force, full.force),
        (out.torque, full.torque),
        (out.couple_force, full.couple_force),
        (out.yaw_torque, full.yaw_torque),
    ):
        np.testing.assert_allclose(got, scale * want, rtol=1e-15, atol=0.0)
    assert np.linalg.norm(full.force) > 10.0 and np.linalg.norm(full.torque) > 10.0
    assert out.force_impulse == pytest.approx(2.0 + 10.0 * 0.005)  # the previous (applied) wrench, whatever the scale now
    assert desired is not None


def test_the_scale_must_be_finite_and_non_negative() -> None:
    with pytest.raises(ValueError, match="scale"):
        servo_step(None, 0.0, _standing(0.0), TORSO, AssistOutput.zero(), GAINS, scale=-0.5)
    with pytest.raises(ValueError, match="scale"):
        servo_step(None, 0.0, _standing(0.0), TORSO, AssistOutput.zero(), GAINS, scale=float("nan"))
