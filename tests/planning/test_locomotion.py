"""Locomotion: footstep plans keep to their limits and end at the goal; walk phases keep the stance foot still."""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pytest

from oc_drake.errors import PlanningError
from oc_drake.kinematics import ForwardKinematics, standing_base_height
from oc_drake.models import g1
from oc_drake.planning.goals import CfGenConfig
from oc_drake.planning.locomotion import (
    LAND_DURATION_S,
    SHIFT_DURATION_S,
    SHIFT_KEYFRAMES,
    SOLE_CENTRE_IN_FOOT,
    SWING_DURATION_S,
    Footstep,
    Stance,
    StepLimits,
    feet_positions,
    foot_place,
    mean_yaw,
    nominal_stance_width,
    plan_footsteps,
    stance_from_feet,
    walk_phases,
)
from oc_drake.planning.walk import LOCOMOTION_CONFIG, LOCOMOTION_STEP_LIMITS
from oc_drake.reference import Keyframe, Phase, build_reference
from oc_drake.spatial import (
    quat_to_rotation,
    rotation_log,
    rotation_to_quat,
    wrap_angle,
    yaw_of_rotation,
    yaw_quaternion,
    yaw_rotation,
)
from oc_drake.statics import center_of_mass_of, mass_model

Q0 = g1.NOMINAL_POSES["knees_bent"]
LIMITS = StepLimits()
FEET_FK = ForwardKinematics((g1.LEFT_FOOT_BODY, g1.RIGHT_FOOT_BODY))
SIDES = ("left", "right")


def _start_keyframe(objects: np.ndarray | None = None) -> Keyframe:
    return Keyframe(
        np.array([0.0, 0.0, standing_base_height(Q0)]),
        np.array([1.0, 0.0, 0.0, 0.0]),
        Q0.copy(),
        np.zeros((0, 7)) if objects is None else objects,
    )


# ----------------------------------------------------------------------------------------------
# StepLimits, Stance


def test_step_limit_defaults_and_the_nominal_stance_width():
    assert LIMITS.max_step_length == 0.25 and LIMITS.max_lateral == 0.10 and LIMITS.max_turn == 0.35
    assert LIMITS.step_height == 0.06
    assert 0.235 < LIMITS.stance_width < 0.240
    p_left, p_right = feet_positions(_start_keyframe())
    assert nominal_stance_width() == pytest.approx(float(np.linalg.norm(p_left - p_right)), abs=1e-12)


@pytest.mark.parametrize("name", [f.name for f in dataclasses.fields(StepLimits) if f.name != "weight_shift"])
@pytest.mark.parametrize("value", [0.0, -0.1, float("nan"), float("inf")])
def test_step_limits_reject_non_positive_values_naming_the_field(name, value):
    with pytest.raises(ValueError, match=f"^{name}:"):
        StepLimits(**{name: value})


@pytest.mark.parametrize("value", [-0.1, 1.5, float("nan"), float("inf"), True, "1"])
def test_step_limits_reject_a_weight_shift_outside_0_to_1(value):
    with pytest.raises(ValueError, match="^weight_shift: must be a number in \\[0, 1\\]"):
        StepLimits(weight_shift=value)


def test_the_weight_shift_is_off_for_cfgen_skills_and_on_for_the_locomotion_tasks():
    assert StepLimits().weight_shift == 0.0 and CfGenConfig().step_limits.weight_shift == 0.0
    assert LOCOMOTION_STEP_LIMITS.weight_shift == 1.0
    assert LOCOMOTION_CONFIG.step_limits is LOCOMOTION_STEP_LIMITS
    assert dataclasses.replace(LOCOMOTION_STEP_LIMITS, weight_shift=0.0, max_step_length=0.25, max_lateral=0.1) == StepLimits()


def test_step_limits_reject_a_lateral_shift_that_would_cross_the_feet():
    with pytest.raises(ValueError, match="^max_lateral:"):
        StepLimits(max_lateral=0.3)


def test_stance_validates_and_converts():
    s = Stance([1, 2], 3)
    assert s.position.dtype == np.float64 and s.position.shape == (2,) and isinstance(s.yaw, float)
    with pytest.raises(ValueError, match="^position:"):
        Stance([1.0, 2.0, 3.0], 0.0)
    with pytest.raises(ValueError, match="^yaw:"):
        Stance([1.0, 2.0], float("nan"))


def test_stance_from_feet_is_the_midpoint_and_mean_heading():
    s = stance_from_feet(np.array([1.0, 2.0, 0.03]), yaw_rotation(0.2), np.array([3.0, 0.0, 0.04]), yaw_rotation(0.4))
    np.testing.assert_allclose(s.position, [2.0, 1.0])
    assert s.yaw == pytest.approx(0.3)
    # Across the +-pi seam: the short way round.
    s = stance_from_feet(np.zeros(3), yaw_rotation(3.1), np.zeros(3), yaw_rotation(-3.1))
    assert abs(wrap_angle(s.yaw - np.pi)) < 1e-12
    assert mean_yaw(0.1, -0.3) == pytest.approx(-0.1)


# ----------------------------------------------------------------------------------------------
# Footsteps

GOALS = [
    ((0.0, 0.0, 0.0), (0.8, 0.25, 1.0)),  # diagonal (a short walk within 0.5 rad of the heading), then turn
    ((0.0, 0.0, 0.0), (1.5, 0.5, 1.0)),  # a long walk 0.32 rad off the heading: turn toward the path first
    ((0.0, 0.0, 0.0), (0.5, 1.5, 1.0)),  # turn toward the path first
    ((0.0, 0.0, 0.0), (0.0, 0.2, 0.0)),  # side step left
    ((0.0, 0.0, 0.0), (0.05, -0.25, 0.1)),  # side step right
    ((0.0, 0.0, 0.0), (-1.0, 0.0, 0.0)),  # turn around, walk, turn back
    ((0.0, 0.0, 0.0), (-0.2, 0.0, 0.0)),  # short step back
    ((0.0, 0.0, 0.0), (0.0, 0.0, 1.2)),  # pure turns
    ((0.0, 0.0, 0.0), (0.0, 0.0, -2.5)),
    ((0.3, -0.2, 3.0), (0.3, -0.2, -3.0)),  # a small turn across the +-pi seam
    ((1.0, 1.0, 2.0), (-1.0, 2.0, -2.0)),
    ((0.0, 0.0, 0.0), (0.03, 0.01, 0.0)),  # tiny
    ((0.0, 0.0, 0.0), (3.0, 0.0, 0.0)),  # straight ahead
]


def _check_steps(start: Stance, goal: Stance, steps: list[Footstep], limits: StepLimits, ankle_height: float) -> None:
    """Replay ``steps`` from ``start``, checking every limit; then the final feet against ``goal``."""
    feet = {side: (foot_place(start, side, limits.stance_width), start.yaw) for side in SIDES}
    tol = 1e-9
    for k, step in enumerate(steps):
        assert step.side in SIDES
        assert step.position.shape == (3,) and step.position[2] == ankle_height
        prev_xy, prev_yaw = feet[step.side]
        assert abs(wrap_angle(step.yaw - prev_yaw)) <= limits.max_turn + tol, f"step {k}: the foot turns too far"
        assert np.linalg.norm(step.position[:2] - prev_xy) > 0 or step.yaw != prev_yaw, f"step {k} does not move"
        feet[step.side] = (step.position[:2], step.yaw)
        (p_left, yaw_left), (p_right, yaw_right) = feet["left"], feet["right"]
        assert abs(wrap_angle(yaw_left - yaw_right)) <= limits.max_turn + tol, f"step {k}: feet turned apart"
        heading = mean_yaw(yaw_left, yaw_right)
        forward, lateral = yaw_rotation(-heading)[:2, :2] @ (p_left - p_right)
        assert abs(forward) <= limits.max_step_length + tol, f"step {k}: {forward:.3f} m ahead of the other foot"
        assert abs(lateral - limits.stance_width) <= limits.max_lateral + tol, f"step {k}: stance shifts {lateral:.3f} m"
        assert lateral > 0.05, f"step {k}: the feet cross"
    for side in SIDES:
        xy, yaw = feet[side]
        assert np.linalg.norm(xy - foot_place(goal, side, limits.stance_width)) < 1e-3
        assert abs(wrap_angle(yaw - goal.yaw)) < 1e-6


@pytest.mark.parametrize("start, goal", GOALS)
def test_footsteps_keep_to_the_limits_and_end_at_the_goal(start, goal):
    start, goal = Stance(start[:2], start[2]), Stance(goal[:2], goal[2])
    steps = plan_footsteps(start, goal, LIMITS, ankle_height=0.04)
    assert steps
    _check_steps(start, goal, steps, LIMITS, 0.04)


def test_random_footstep_plans_with_other_limits():
    rng = np.random.default_rng(0)
    for _ in range(200):
        limits = StepLimits(
            max_step_length=rng.uniform(0.1, 0.4), max_lateral=rng.uniform(0.03, 0.15), max_turn=rng.uniform(0.1, 0.6)
        )
        start = Stance(rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi))
        goal = Stance(start.position + rng.uniform(-2, 2, 2) * rng.choice([0.05, 0.3, 1.0]), rng.uniform(-np.pi, np.pi))
        steps = plan_footsteps(start, goal, limits)
        _check_steps(start, goal, steps, limits, -g1.SOLE_Z)


def test_walks_evenly_along_the_path_and_lands_exactly_at_the_goal():
    start, goal = Stance([0.0, 0.0], 0.0), Stance([1.1, 0.0], 0.0)
    steps = plan_footsteps(start, goal, LIMITS)
    assert len(steps) == 6  # ceil(1.1 / 0.25) = 5 steps of 0.22 m ahead of the other foot, then the trailing foot
    x = [s.position[0] for s in steps]
    np.testing.assert_allclose(x, [0.22, 0.44, 0.66, 0.88, 1.1, 1.1], atol=1e-12)
    assert [s.side for s in steps] == ["left", "right", "left", "right", "left", "right"]


def test_a_pure_turn_steps_in_place_leading_with_the_foot_on_the_side_of_the_turn():
    for yaw, lead in ((1.2, "left"), (-1.2, "right")):
        start, goal = Stance([0.4, -0.3], 0.2), Stance([0.4, -0.3], 0.2 + yaw)
        steps = plan_footsteps(start, goal, LIMITS)
        assert len(steps) == 2 * math.ceil(1.2 / LIMITS.max_turn)
        assert steps[0].side == lead
        assert [s.side for s in steps[::2]] == [lead] * (len(steps) // 2)
        for s in steps:  # every foot stays on the circle of its stance place around the pelvis
            assert np.linalg.norm(s.position[:2] - start.position) == pytest.approx(LIMITS.stance_width / 2, abs=1e-12)


def test_side_steps_lead_with_the_foot_on_the_side_of_the_path():
    assert plan_footsteps(Stance([0, 0], 0), Stance([0, 0.2], 0))[0].side == "left"
    assert plan_footsteps(Stance([0, 0], 0), Stance([0, -0.2], 0))[0].side == "right"
    steps = plan_footsteps(Stance([0, 0], 0), Stance([0, 0.25], 0))
    assert all(abs(wrap_angle(s.yaw)) < 1e-12 for s in steps)  # no turning for a side step
    assert len(steps) == math.ceil(0.25 / LIMITS.max_lateral) + 1  # 3 stance shifts, then the trailing foot


def test_turns_toward_a_path_off_the_heading_first():
    steps = plan_footsteps(Stance([0, 0], 0), Stance([0.5, 1.5], 1.0))
    path_yaw = math.atan2(1.5, 0.5)
    assert steps[0].side == "left"  # the path is to the left
    first_walk = next(i for i, s in enumerate(steps) if abs(s.yaw - path_yaw) < 1e-9 and np.linalg.norm(s.position[:2]) > 0.2)
    assert all(s.yaw <= path_yaw + 1e-9 for s in steps[:first_walk])


def test_zero_motion_gives_no_steps():
    assert plan_footsteps(Stance([0.3, 0.1], 0.5), Stance([0.3, 0.1], 0.5)) == []
    assert plan_footsteps(Stance([0.3, 0.1], 0.5), Stance([0.3, 0.1], 0.5 + 2 * np.pi)) == []


# ----------------------------------------------------------------------------------------------
# Walk phases


def _phase_end_ticks(reference, phases: list[Phase]) -> list[int]:
    """The frame each phase ends at (`build_reference` puts its keyframe there exactly)."""
    ticks, k = [], 0
    for ph in phases:
        k += 1
        while not np.array_equal(reference.joint_positions[k], ph.end.joint_positions):
            k += 1
        ticks.append(k)
    return ticks


def _object(position, yaw) -> np.ndarray:
    return np.array([*position, *yaw_quaternion(yaw)])


def _walk(goal: Stance, *, objects=None, carried=(), substeps: int = 1, limits: StepLimits | None = None):
    start = _start_keyframe(objects)
    feet = feet_positions(start)
    phases = walk_phases(
        start, feet, goal, carried=carried, hand_contacts=(False, True), name="walk", substeps=substeps, limits=limits
    )
    reference = build_reference(start, phases, object_names=[f"o{i}" for i in range(len(start.object_poses))])
    p, R = FEET_FK(reference.pelvis_position, reference.pelvis_quaternion, reference.joint_positions)
    p_left, R_left = feet_positions(start)[0], FEET_FK(start.pelvis_position, start.pelvis_quaternion, Q0)[1][0]
    R_right = FEET_FK(start.pelvis_position, start.pelvis_quaternion, Q0)[1][1]
    steps = plan_footsteps(stance_from_feet(p_left, R_left, feet[1], R_right), goal, ankle_height=-g1.SOLE_Z)
    return start, phases, reference, p, R, steps


@pytest.fixture(scope="module")
def short_walk():
    objects = np.stack([_object([0.35, 0.0, 0.9], 0.3), _object([1.0, -0.5, 0.2], 0.0)])
    return _walk(Stance([0.6, -0.15], -0.5), objects=objects, carried=(True, False))


def test_walk_phases_follow_the_footsteps(short_walk):
    start, phases, reference, p, R, steps = short_walk
    assert len(steps) >= 4 and len(phases) == 2 * len(steps)
    ticks = _phase_end_ticks(reference, phases)
    for i, step in enumerate(steps):
        swing, land = phases[2 * i], phases[2 * i + 1]
        s = 0 if step.side == "left" else 1
        assert swing.name == land.name == "walk"
        assert swing.duration_s == SWING_DURATION_S and land.duration_s == LAND_DURATION_S
        expected = [False, True, True, True]
        expected[2 + s] = False
        assert swing.contacts == tuple(expected) and land.contacts == (False, True, True, True)
        begin = 0 if i == 0 else ticks[2 * i - 1]
        assert (ticks[2 * i] - begin) * reference.dt >= SWING_DURATION_S - 1e-9
        assert (ticks[2 * i + 1] - ticks[2 * i]) * reference.dt >= LAND_DURATION_S - 1e-9
        assert np.all(reference.contacts[begin + 1 : ticks[2 * i] + 1] == expected)
        # At landing: the swing foot at its target, flat.
        k = ticks[2 * i + 1]
        assert np.linalg.norm(p[k, s] - step.position) < 1e-3
        assert np.linalg.norm(rotation_log(R[k, s].T @ yaw_rotation(step.yaw))) < 0.02
        assert R[k, s, 2, 2] > math.cos(0.02)  # the sole plane is horizontal
        # The apex: raised by step_height over its start (at the swing keyframe), never higher.
        apex = ticks[2 * i]
        start_z = p[begin, s, 2]
        assert p[apex, s, 2] == pytest.approx((start_z + step.position[2]) / 2 + LIMITS.step_height, abs=1e-4)
        assert p[begin : k + 1, s, 2].max() < max(start_z, step.position[2]) + LIMITS.step_height + 1e-3
        # The pelvis rides between the feet at the start height.
        np.testing.assert_allclose(reference.pelvis_position[k, 2], start.pelvis_position[2], atol=1e-12)
        np.testing.assert_allclose(reference.pelvis_position[k, :2], p[k, :, :2].mean(axis=0), atol=1e-4)


def test_the_stance_foot_stays_put_at_every_keyframe_and_within_5_mm_between(short_walk):
    _, phases, reference, p, _, steps = short_walk
    ticks = _phase_end_ticks(reference, phases)
    for i, step in enumerate(steps):
        stance = 1 if step.side == "left" else 0
        begin = 0 if i == 0 else ticks[2 * i - 1]
        frames = p[begin : ticks[2 * i + 1] + 1, stance]
        for k in (ticks[2 * i], ticks[2 * i + 1]):
            assert np.linalg.norm(p[k, stance] - p[begin, stance]) < 3e-3  # measured 1.7 mm at most: the leg solves' residual
        # Between keyframes `build_reference` interpolates the joints linearly: the foot drifts a little.
        assert np.linalg.norm(frames - frames[0], axis=1).max() < 5e-3


def test_with_substeps_the_stance_foot_moves_less_than_a_millimetre():
    _, phases, reference, p, _, steps = _walk(Stance([0.8, 0.25], 0.6), substeps=3)
    assert len(phases) == 6 * len(steps)
    ticks = _phase_end_ticks(reference, phases)
    worst = 0.0
    for i, step in enumerate(steps):
        stance = 1 if step.side == "left" else 0
        begin = 0 if i == 0 else ticks[6 * i - 1]
        frames = p[begin : ticks[6 * i + 5] + 1, stance]
        worst = max(worst, float(np.linalg.norm(frames - frames[0], axis=1).max()))
        s = 1 - stance
        assert np.linalg.norm(p[ticks[6 * i + 5], s] - step.position) < 1e-3
    assert worst < 1e-3
    assert sum(ph.duration_s for ph in phases[:6]) == pytest.approx(SWING_DURATION_S + LAND_DURATION_S)


def _pose(position, quaternion) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3] = quat_to_rotation(quaternion)
    X[:3, 3] = position
    return X


def test_a_carried_object_moves_with_the_pelvis_and_an_uncarried_one_stays(short_walk):
    start, phases, reference, _, _, _ = short_walk
    X_PO_start = np.linalg.inv(_pose(start.pelvis_position, start.pelvis_quaternion)) @ _pose(
        start.object_poses[0, :3], start.object_poses[0, 3:]
    )
    ticks = _phase_end_ticks(reference, phases)
    worst = 0.0
    for k in range(reference.num_frames):
        X_WP = _pose(reference.pelvis_position[k], reference.pelvis_quaternion[k])
        X_PO = np.linalg.inv(X_WP) @ _pose(reference.object_poses[k, 0, :3], reference.object_poses[k, 0, 3:])
        err = np.linalg.norm(X_PO[:3, 3] - X_PO_start[:3, 3])
        if k in ticks:  # exact at every keyframe
            assert err < 1e-9
            assert np.linalg.norm(rotation_log(X_PO[:3, :3].T @ X_PO_start[:3, :3])) < 1e-9
        worst = max(worst, float(err))
    assert worst < 2e-3  # between keyframes the object's and the pelvis's interpolations differ slightly
    np.testing.assert_array_equal(reference.object_poses[:, 1], np.tile(start.object_poses[1], (reference.num_frames, 1)))
    final = reference.object_poses[-1, 0]
    assert np.linalg.norm(final[:3] - start.object_poses[0, :3]) > 0.3  # it did travel


def test_the_whole_walk_to_1_5_0_5_yaw_1(capsys):
    goal = Stance([1.5, 0.5], 1.0)
    start = _start_keyframe()
    t0 = time.perf_counter()
    phases = walk_phases(start, feet_positions(start), goal)
    t_plan = time.perf_counter() - t0
    t0 = time.perf_counter()
    reference = build_reference(start, phases)
    t_ref = time.perf_counter() - t0
    with capsys.disabled():
        print(
            f"\n1.5 m walk: {len(phases) // 2} footsteps, walk_phases {t_plan * 1e3:.1f} ms, build_reference"
            f" {t_ref * 1e3:.1f} ms, {reference.duration_s:.1f} s of motion"
        )
    assert all(ph.name == "approach" for ph in phases)
    end = reference.keyframe(reference.num_frames - 1)
    p_left, p_right = feet_positions(end)
    np.testing.assert_allclose(end.pelvis_position[:2], goal.position, atol=1e-3)
    assert abs(wrap_angle(float(yaw_of_rotation(quat_to_rotation(end.pelvis_quaternion))) - goal.yaw)) < 1e-6
    assert np.linalg.norm(p_left[:2] - foot_place(goal, "left", LIMITS.stance_width)) < 1e-3
    assert np.linalg.norm(p_right[:2] - foot_place(goal, "right", LIMITS.stance_width)) < 1e-3
    _, R = FEET_FK(end.pelvis_position, end.pelvis_quaternion, end.joint_positions)
    for s in range(2):
        assert np.linalg.norm(rotation_log(R[s].T @ yaw_rotation(goal.yaw))) < 1e-4
    np.testing.assert_allclose(end.joint_positions[12:], Q0[12:], atol=0)  # waist and arms untouched
    np.testing.assert_allclose(end.pelvis_position[2], start.pelvis_position[2])


def test_the_pelvis_keeps_its_pitch():
    start = _start_keyframe()
    pitch = np.array([math.cos(0.05), 0.0, math.sin(0.05), 0.0])
    start = dataclasses.replace(start, pelvis_quaternion=pitch, pelvis_position=start.pelvis_position - [0, 0, 0.01])
    phases = walk_phases(start, feet_positions(start), Stance([0.3, 0.0], 0.4))
    R0 = quat_to_rotation(pitch)
    for ph in phases:
        R = quat_to_rotation(ph.end.pelvis_quaternion)
        tilt = yaw_rotation(-float(yaw_of_rotation(R))) @ R
        np.testing.assert_allclose(tilt, R0, atol=1e-9)


def test_an_unreachable_walk_raises_a_planning_error_naming_the_phase_step_and_residual():
    start = _start_keyframe()
    feet = feet_positions(start)
    raised = dataclasses.replace(start, pelvis_position=start.pelvis_position + [0.0, 0.0, 0.25])
    with pytest.raises(PlanningError, match=r"^approach: footstep 0 .*residual \d+\.\d mm"):
        walk_phases(raised, feet, Stance([0.5, 0.0], 0.0))
    with pytest.raises(PlanningError, match=r"^approach: footstep \d+ "):
        walk_phases(start, feet, Stance([0.5, 0.0], 0.0), limits=StepLimits(max_step_length=0.9, step_height=0.5))


def test_walk_phases_reject_malformed_arguments_and_do_nothing_at_the_goal():
    start = _start_keyframe(np.stack([_object([0.3, 0, 0.9], 0.0)]))
    feet = feet_positions(start)
    with pytest.raises(ValueError, match="^carried:"):
        walk_phases(start, feet, Stance([0.5, 0.0], 0.0), carried=(True, False))
    with pytest.raises(ValueError, match="^start_feet:"):
        walk_phases(start, (feet[0][:2], feet[1]), Stance([0.5, 0.0], 0.0))
    with pytest.raises(ValueError, match="^substeps:"):
        walk_phases(start, feet, Stance([0.5, 0.0], 0.0), substeps=0)
    R = FEET_FK(start.pelvis_position, start.pelvis_quaternion, Q0)[1]
    here = stance_from_feet(feet[0], R[0], feet[1], R[1])
    assert walk_phases(start, feet, here) == []


def test_feet_positions_are_forward_kinematics():
    start = _start_keyframe()
    start = dataclasses.replace(start, pelvis_position=np.array([0.3, -0.2, 0.7]), pelvis_quaternion=yaw_quaternion(0.7))
    p, _ = FEET_FK(start.pelvis_position, start.pelvis_quaternion, start.joint_positions)
    p_left, p_right = feet_positions(start)
    np.testing.assert_allclose(p_left, p[0], atol=1e-15)
    np.testing.assert_allclose(p_right, p[1], atol=1e-15)
    assert rotation_to_quat(np.eye(3))[0] == 1.0


def test_legs_and_locomotion_import_no_simulator():
    import subprocess
    import sys

    code = (
        "import sys\n"
        "import oc_drake.planning.legs, oc_drake.planning.locomotion\n"
        "print(','.join(m for m in ('pydrake', 'mujoco', 'torch') if m in sys.modules))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "", f"imported {r.stdout.strip()}"


# ----------------------------------------------------------------------------------------------
# The quasi-static walk (weight shift)


def _com_in_stance_sole(reference, p, R) -> np.ndarray:
    """Per single-support frame: the centre of mass in the stance foot's frame (x, y), m; the sole spans
    x in [-0.05, 0.12], y in [-0.026, 0.026] (`sole_points_in_foot`)."""
    rows = []
    mm = mass_model()
    for k in range(reference.num_frames):
        left, right = reference.contacts[k, 2], reference.contacts[k, 3]
        if left == right:
            continue
        s = 0 if left else 1
        com = center_of_mass_of(
            mm.pose(reference.pelvis_position[k], reference.pelvis_quaternion[k], reference.joint_positions[k])
        )
        rows.append((R[k, s].T @ (com - p[k, s]))[:2])
    return np.array(rows)


@pytest.fixture(scope="module")
def straight_walks():
    goal = Stance([1.0, 0.0], 0.0)
    return {
        "dynamic": _walk(goal),
        "locomotion": _walk(goal, limits=LOCOMOTION_STEP_LIMITS),
        "long steps": _walk(goal, limits=StepLimits(weight_shift=1.0)),
    }


def test_the_quasi_static_walk_holds_the_centre_of_mass_over_the_stance_sole_and_the_dynamic_one_does_not(
    straight_walks,
):
    # The independent check: the whole-body centre of mass (the mass model, itself checked against Drake) of every
    # single-support frame against the stance sole's rectangle.
    _, _, reference, p, R, _ = straight_walks["locomotion"]
    local = _com_in_stance_sole(reference, p, R)
    assert len(local) > 50
    assert np.all((local[:, 0] > -0.05) & (local[:, 0] < 0.12)), local[:, 0].min()
    assert np.abs(local[:, 1]).max() < 0.026, np.abs(local[:, 1]).max()
    # The keyframes aim at the sole's centre: the worst single-support frame (measured 1.2 cm) lies within 1.5 cm of it sideways.
    assert np.abs(local[:, 1] - SOLE_CENTRE_IN_FOOT[1]).max() < 0.015
    _, _, reference0, p0, R0, _ = straight_walks["dynamic"]
    local0 = _com_in_stance_sole(reference0, p0, R0)
    assert np.abs(local0[:, 1]).max() > 0.08  # the pelvis between the feet: far outside the sole
    # With CF-Gen's long steps the trailing leg does not reach all the way: the shift stops short, but the centre
    # of mass still lies far nearer the sole than without it.
    _, _, reference1, p1, R1, _ = straight_walks["long steps"]
    local1 = _com_in_stance_sole(reference1, p1, R1)
    assert 0.026 < np.abs(local1[:, 1]).max() < 0.05


def test_the_quasi_static_walk_adds_a_shift_per_step_and_a_settle_and_keeps_the_stance_foot_still(straight_walks):
    start, phases, reference, p, R, _ = straight_walks["locomotion"]
    p_left, R_left = feet_positions(start)[0], FEET_FK(start.pelvis_position, start.pelvis_quaternion, Q0)[1][0]
    p_right, R_right = feet_positions(start)[1], FEET_FK(start.pelvis_position, start.pelvis_quaternion, Q0)[1][1]
    steps = plan_footsteps(
        stance_from_feet(p_left, R_left, p_right, R_right),
        Stance([1.0, 0.0], 0.0),
        LOCOMOTION_STEP_LIMITS,
        ankle_height=-g1.SOLE_Z,
    )
    per_step = SHIFT_KEYFRAMES + 2
    assert len(phases) == per_step * len(steps) + 1
    ticks = _phase_end_ticks(reference, phases)
    both = (False, True, True, True)
    for i, step in enumerate(steps):
        first = per_step * i
        shifts, swing, land = (
            phases[first : first + SHIFT_KEYFRAMES],
            phases[first + SHIFT_KEYFRAMES],
            phases[first + per_step - 1],
        )
        assert all(ph.duration_s == pytest.approx(SHIFT_DURATION_S / SHIFT_KEYFRAMES) and ph.contacts == both for ph in shifts)
        assert (swing.duration_s, land.duration_s) == (SWING_DURATION_S, LAND_DURATION_S) and land.contacts == both
        s = 0 if step.side == "left" else 1
        assert swing.contacts[2 + s] is False and swing.contacts[3 - s] is True
        begin = 0 if i == 0 else ticks[first - 1]
        stance = 1 - s
        for k in ticks[first : first + per_step]:
            assert np.linalg.norm(p[k, stance] - p[begin, stance]) < 3e-3  # measured 1.7 mm at most: the leg solves' residual
        # Between keyframes the joints are interpolated linearly; with the pelvis moving about 0.3 m in a shift the
        # planted feet drift more than in the dynamic walk (measured 13 mm at most with two shift keyframes).
        shift_end = ticks[first + SHIFT_KEYFRAMES - 1]
        for foot in (0, 1):
            assert np.linalg.norm(p[begin : shift_end + 1, foot] - p[begin, foot], axis=1).max() < 0.015
        assert (
            np.linalg.norm(p[shift_end:, stance][: ticks[first + per_step - 1] - shift_end + 1] - p[begin, stance], axis=1).max()
            < 0.015
        )
        # The swing foot does not move while the weight shifts, and lands on its target.
        assert np.linalg.norm(p[shift_end, s] - p[begin, s]) < 3e-3
        assert np.linalg.norm(p[ticks[first + per_step - 1], s] - step.position) < 1e-3
    # Settled: the pelvis between the feet at the start height, both feet down, at the goal.
    end = reference.num_frames - 1
    np.testing.assert_allclose(reference.pelvis_position[end, :2], p[end, :, :2].mean(axis=0), atol=1e-4)
    np.testing.assert_allclose(reference.pelvis_position[end, :2], [1.0, 0.0], atol=1e-3)
    np.testing.assert_allclose(reference.pelvis_position[end, 2], start.pelvis_position[2], atol=1e-12)
    assert phases[-1].contacts == both


def test_the_dynamic_walk_is_the_default_and_unchanged_by_the_weight_shift_option(straight_walks):
    _, phases, reference, *_ = straight_walks["dynamic"]
    _, phases_default, reference_default, *_ = _walk(Stance([1.0, 0.0], 0.0), limits=StepLimits(weight_shift=0.0))
    assert len(phases) == len(phases_default)
    np.testing.assert_array_equal(reference.joint_positions, reference_default.joint_positions)
    np.testing.assert_array_equal(reference.pelvis_position, reference_default.pelvis_position)


@pytest.mark.parametrize(
    ("goal_xy", "turns_first"),
    [((0.8, 0.25), False), ((1.5, 0.5), True), ((3.0, 1.0), True), ((3.0, 0.3), False), ((0.3, 0.9), True)],
)
def test_a_long_walk_off_the_heading_turns_toward_its_path_first(goal_xy, turns_first):
    # Three 3 to 4 m walks 0.32 to 0.41 rad off the heading fell in the assisted loop: the torso sank
    # and pitched forward step by step. Short diagonal walks (under `LONG_WALK_M`) stay diagonal.
    from oc_drake.planning.locomotion import LONG_WALK_M, LONG_WALK_TURN_ANGLE_RAD

    goal = Stance(np.array(goal_xy), 0.0)
    steps = plan_footsteps(Stance(np.zeros(2), 0.0), goal)
    first = steps[0]
    turned = abs(wrap_angle(first.yaw)) > 1e-6
    assert turned == turns_first
    angle = abs(np.arctan2(goal_xy[1], goal_xy[0]))
    assert turns_first == (angle > (LONG_WALK_TURN_ANGLE_RAD if np.hypot(*goal_xy) > LONG_WALK_M else 0.5))
