"""References: LERP/SLERP shape, ruckig timing, concatenation, cuts, cached kinematics."""

from __future__ import annotations

import numpy as np
import pytest
from ruckig import InputParameter, Result, Ruckig, Trajectory

from oc_drake.errors import InvalidReferenceError
from oc_drake.kinematics import ForwardKinematics
from oc_drake.models import g1
from oc_drake.reference import (
    Keyframe,
    MotionLimits,
    Phase,
    TimeScaling,
    build_reference,
    hold_reference,
    profile_positions,
    time_phase,
)
from oc_drake.spatial import quat_multiply, yaw_quaternion

Q0 = g1.NOMINAL_POSES["knees_bent"]
STAND = (False, False, True, True)


def _kf(x=0.0, y=0.0, z=0.757, yaw=0.0, dq=0.0, objects=None):
    return Keyframe(np.array([x, y, z]), yaw_quaternion(yaw), Q0 + dq, np.zeros((0, 7)) if objects is None else objects)


def _random_quat(rng):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def _finite_differences(x: np.ndarray, dt: float):
    v = np.diff(x, axis=0) / dt
    a = np.diff(x, 2, axis=0) / dt**2
    j = np.diff(x, 3, axis=0) / dt**3
    return v, a, j


def _unit_move(velocity: float, acceleration: float, jerk: float) -> Trajectory:
    inp = InputParameter(1)
    inp.current_position, inp.target_position = [0.0], [1.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [velocity], [acceleration], [jerk]
    trajectory = Trajectory(1)
    assert Ruckig(1).calculate(inp, trajectory) in (Result.Working, Result.Finished)
    return trajectory


@pytest.mark.parametrize("seed", range(5))
def test_profile_positions_are_ruckigs_own_positions_bit_for_bit(seed):
    # Limits over four decades: profiles with and without their constant-velocity and
    # constant-acceleration pieces; times before, at and past the end.
    rng = np.random.default_rng(seed)
    for _ in range(40):
        trajectory = _unit_move(10 ** rng.uniform(-2, 1.5), 10 ** rng.uniform(-2, 2), 10 ** rng.uniform(-1, 3))
        times = np.concatenate([[0.0], np.sort(rng.uniform(0.0, 1.2 * trajectory.duration, 60)), [trajectory.duration]])
        expected = np.array([trajectory.at_time(float(t))[0][0] for t in times])
        assert profile_positions(trajectory, times).tobytes() == expected.tobytes()


def test_profile_positions_run_from_rest_to_the_target_within_the_limits():
    trajectory = _unit_move(1.2, 3.0, 20.0)
    dt = 1e-3
    x = profile_positions(trajectory, np.arange(0.0, trajectory.duration + 0.1, dt))
    assert x[0] == 0.0 and abs(x[-1] - 1.0) < 1e-12
    v, a, j = _finite_differences(x, dt)
    assert v.min() >= -1e-9 and v.max() <= 1.2 + 1e-6
    assert np.abs(a).max() <= 3.0 + 1e-3 and np.abs(j).max() <= 20.0 + 1e-1
    assert v.max() > 1.19  # it reaches its velocity limit: the profile is the time-optimal one


@pytest.mark.parametrize("seed", range(10))
def test_ruckig_timed_phase_never_exceeds_its_limits(seed):
    rng = np.random.default_rng(seed)
    limits = MotionLimits(
        pelvis_velocity=rng.uniform(0.2, 1.0),
        pelvis_acceleration=rng.uniform(0.5, 3.0),
        pelvis_jerk=rng.uniform(2.0, 20.0),
        joint_velocity=rng.uniform(0.5, 3.0, 29),
        joint_acceleration=rng.uniform(2.0, 10.0, 29),
        joint_jerk=rng.uniform(10.0, 80.0, 29),
    )
    start = _kf()
    end = _kf(
        x=rng.uniform(-1, 1), y=rng.uniform(-1, 1), z=rng.uniform(0.6, 0.8), yaw=rng.uniform(-1, 1), dq=rng.uniform(-0.5, 0.5, 29)
    )
    # Hold before and after so the finite differences see the phase start and end at rest.
    ref = build_reference(
        start, [Phase("hold", start, STAND, 0.2), Phase("move", end, STAND), Phase("hold", end, STAND, 0.2)], limits=limits
    )
    dt = ref.dt
    x = np.concatenate([ref.pelvis_position, ref.joint_positions], axis=1)
    vmax = np.concatenate([np.full(3, limits.pelvis_velocity), limits.joint_velocity])
    amax = np.concatenate([np.full(3, limits.pelvis_acceleration), limits.joint_acceleration])
    jmax = np.concatenate([np.full(3, limits.pelvis_jerk), limits.joint_jerk])
    v, a, j = _finite_differences(x, dt)
    assert np.all(np.abs(v) <= vmax * (1 + 1e-6) + 1e-9)
    assert np.all(np.abs(a) <= amax * (1 + 1e-6) + 1e-9)
    assert np.all(np.abs(j) <= jmax * (1 + 1e-6) + 1e-9)
    # Some DoF runs near one of its limits: the timing is not padded with a fixed guess.
    assert max(np.max(np.abs(v) / vmax), np.max(np.abs(a) / amax), np.max(np.abs(j) / jmax)) > 0.5


def test_phase_duration_is_time_optimal_for_a_single_dof():
    """1 m of pelvis travel with v=1, a=1, j=inf-ish: the rest-to-rest optimum is 2 s (accelerate 1 s, decelerate 1 s)."""
    limits = MotionLimits(pelvis_velocity=1.0, pelvis_acceleration=1.0, pelvis_jerk=1e6)
    timing = time_phase(_kf(), _kf(x=1.0), limits)
    assert 2.0 <= timing.duration_s <= 2.02 + 1e-9  # rounded up to whole ticks
    assert timing.ticks in (100, 101)
    # Longer moves reach the velocity limit: 3 m takes 1 + 2 + 1 = 4 s.
    assert 4.0 <= time_phase(_kf(), _kf(x=3.0), limits).duration_s <= 4.02 + 1e-9


def test_linear_scaling_is_the_papers_lerp():
    ref = build_reference(_kf(), [Phase("move", _kf(x=1.0), STAND)], scaling=TimeScaling.LINEAR)
    np.testing.assert_allclose(np.diff(ref.pelvis_position[:, 0], 2), 0.0, atol=1e-12)
    v = np.diff(ref.pelvis_position[:, 0]) / ref.dt
    assert v.max() <= MotionLimits().pelvis_velocity + 1e-9


def test_phases_end_at_their_keyframes_with_their_flags_and_labels():
    a, b = _kf(x=0.5, yaw=0.4, dq=0.1), _kf(x=0.5, y=0.3, yaw=-0.2)
    ref = build_reference(_kf(), [Phase("walk", a, STAND), Phase("reach", b, (True, True, True, True), duration_s=0.5)])
    assert ref.phase_names == ("walk", "reach")
    walk = np.flatnonzero(ref.phase == 0)
    reach = np.flatnonzero(ref.phase == 1)
    assert walk[0] == 0 and reach[0] == walk[-1] + 1 and reach[-1] == ref.num_frames - 1
    end_walk = ref.keyframe(walk[-1])
    np.testing.assert_array_equal(end_walk.pelvis_position, a.pelvis_position)
    np.testing.assert_array_equal(end_walk.joint_positions, a.joint_positions)
    np.testing.assert_array_equal(ref.keyframe(ref.num_frames - 1).pelvis_quaternion, b.pelvis_quaternion)
    assert np.all(ref.contacts[walk[1:]] == np.array(STAND)) and np.all(ref.contacts[reach])
    assert len(reach) >= 25  # a fixed duration is a lower bound


def test_object_poses_move_with_the_plan():
    objects0 = np.array([[1.0, 0.0, 0.15, 1, 0, 0, 0]])
    objects1 = np.array([[1.0, 0.0, 0.45, *yaw_quaternion(0.5)]])
    ref = build_reference(
        _kf(objects=objects0), [Phase("lift", _kf(z=0.7, objects=objects1), (True, True, True, True))], object_names=("box",)
    )
    assert ref.object_poses.shape == (ref.num_frames, 1, 7)
    np.testing.assert_allclose(ref.object_poses[-1, 0], objects1[0])
    assert np.all(np.diff(ref.object_poses[:, 0, 2]) >= -1e-12)
    with pytest.raises(InvalidReferenceError, match="object_poses"):
        build_reference(_kf(), [Phase("lift", _kf(objects=objects1), STAND)], object_names=("box",))


def test_concatenate_and_cut():
    first = build_reference(_kf(), [Phase("walk", _kf(x=0.5), STAND)])
    second = build_reference(_kf(x=0.5), [Phase("turn", _kf(x=0.5, yaw=1.0), STAND)], stage=1)
    both = first.concatenate(second)
    assert both.num_frames == first.num_frames + second.num_frames - 1
    assert both.phase_names == ("walk", "turn")
    assert both.stage[0] == 0 and both.stage[-1] == 1
    np.testing.assert_array_equal(both.body_positions[: first.num_frames], first.body_positions)
    with pytest.raises(InvalidReferenceError, match="starts"):
        first.concatenate(build_reference(_kf(x=2.0), [Phase("x", _kf(), STAND)]))
    cut = both.cut(10)
    assert cut.num_frames == 11 and cut.phase_name(10) == "walk"
    tail = both.tail(10)
    assert tail.num_frames == both.num_frames - 10
    np.testing.assert_array_equal(cut.concatenate(tail).joint_positions, both.joint_positions)
    with pytest.raises(InvalidReferenceError, match="tick"):
        both.cut(both.num_frames)


def test_cached_body_poses_are_forward_kinematics():
    ref = build_reference(_kf(), [Phase("move", _kf(x=0.3, yaw=0.7, dq=0.2), STAND)])
    fk = ForwardKinematics(g1.TRACKED_BODIES)
    for k in (0, ref.num_frames // 2, ref.num_frames - 1):
        p, R = fk(ref.pelvis_position[k], ref.pelvis_quaternion[k], ref.joint_positions[k])
        np.testing.assert_allclose(ref.body_positions[k], p, atol=1e-12)
        np.testing.assert_allclose(ref.body_rotations[k], R, atol=1e-12)


def test_hold_reference():
    ref = hold_reference(_kf(x=0.2), 30)
    assert ref.num_frames == 30 and ref.phase_names == ("hold",)
    assert np.all(ref.pelvis_position[:, 0] == 0.2)


def test_pelvis_rotation_composes_as_hamilton_product():
    # A sanity check of the quaternion helpers the references rely on.
    q = quat_multiply(yaw_quaternion(0.3), yaw_quaternion(0.4))
    np.testing.assert_allclose(q, yaw_quaternion(0.7), atol=1e-12)


def test_a_phase_that_only_turns_an_object_is_timed_by_its_rotation():
    q0 = np.array([[1.0, 0.0, 0.15, 1, 0, 0, 0]])
    q1 = np.array([[1.0, 0.0, 0.15, *yaw_quaternion(1.0)]])
    timing = time_phase(
        _kf(objects=q0),
        _kf(objects=q1),
        MotionLimits(pelvis_angular_velocity=1.0, pelvis_angular_acceleration=1e6, pelvis_angular_jerk=1e9),
    )
    assert timing.duration_s >= 1.0 - 1e-6  # 1 rad at 1 rad/s


def test_a_phase_with_a_time_scale_runs_that_much_faster():
    """Velocity x s, acceleration x s^2, jerk x s^3: ruckig's time divides by s (a kick's swing)."""
    limits = MotionLimits()
    slow = build_reference(_kf(), [Phase("move", _kf(x=0.5), STAND)], limits=limits)
    fast = build_reference(_kf(), [Phase("move", _kf(x=0.5), STAND, time_scale=3.0)], limits=limits)
    assert (fast.num_frames - 1) == pytest.approx((slow.num_frames - 1) / 3.0, abs=1.5)
    np.testing.assert_allclose(fast.pelvis_position[-1], slow.pelvis_position[-1])
    with pytest.raises(InvalidReferenceError, match="time_scale"):
        build_reference(_kf(), [Phase("move", _kf(x=0.5), STAND, time_scale=0.0)])
