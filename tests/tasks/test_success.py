"""Task success at the end of a run: objects at rest over a window, the robot upright, and the stand-up plan."""

from __future__ import annotations

import numpy as np
import pytest

from oc_drake.planning.goals import object_states_from_scene, robot_state_from_scene
from oc_drake.planning.scenarios import random_scenario
from oc_drake.planning.task_planner import TaskPlanner
from oc_drake.spatial import quat_multiply, rotation_to_quat, yaw_quaternion
from oc_drake.state import ObjectStates, RobotState
from oc_drake.tasks.stages import PLACE_PRECISION_M, StageMachine, objects_at_rest, robot_upright, single_skill_task


def _objects(position, quaternion=(1.0, 0.0, 0.0, 0.0)) -> ObjectStates:
    return ObjectStates(("box",), np.array([[*position, *quaternion]]), np.zeros((1, 6)))


def test_rest_is_judged_on_the_mean_speed_over_the_window():
    before = _objects([1.0, 0.0, 0.15])
    assert objects_at_rest(before, _objects([1.0, 0.01, 0.15]), ("box",), 0.5)  # 2 cm/s
    assert not objects_at_rest(before, _objects([1.0, 0.03, 0.15]), ("box",), 0.5)  # 6 cm/s
    turned = _objects([1.0, 0.0, 0.15], yaw_quaternion(0.3))  # 0.6 rad/s
    assert not objects_at_rest(before, turned, ("box",), 0.5)
    assert objects_at_rest(before, _objects([1.0, 0.0, 0.15], yaw_quaternion(0.2)), ("box",), 0.5)
    with pytest.raises(ValueError, match="window_s"):
        objects_at_rest(before, before, ("box",), 0.0)


def test_upright_means_pelvis_high_and_not_tilted():
    standing = RobotState.standing(np.zeros(29), np.array([0.0, 0.0, 0.75]), yaw_quaternion(1.0))
    assert robot_upright(standing)
    low = RobotState.standing(np.zeros(29), np.array([0.0, 0.0, 0.40]), yaw_quaternion(1.0))
    assert not robot_upright(low)
    from oc_drake.spatial import axis_angle_to_rotation

    tilt = rotation_to_quat(axis_angle_to_rotation(np.array([0.0, 1.0, 0.0]), np.radians(35)))
    fallen = RobotState.standing(np.zeros(29), np.array([0.0, 0.0, 0.75]), quat_multiply(yaw_quaternion(1.0), tilt))
    assert not robot_upright(fallen)


def test_task_success_needs_all_three_parts():
    scene, goal = random_scenario("carry-box", 0)
    planner = StageMachine(scene, single_skill_task(goal))  # judging success needs no planner
    spec = scene.object("box")
    at_goal = _objects([goal.position[0], goal.position[1], spec.half_extents[2]])
    standing = robot_state_from_scene(scene)
    assert planner.task_success(at_goal, at_goal, 0.5, standing)
    moving = _objects([goal.position[0] - 0.05, goal.position[1], spec.half_extents[2]])
    assert not planner.task_success(at_goal, moving, 0.5, standing)  # 10 cm/s over the window
    crouched = RobotState.standing(standing.joint_positions, standing.base_position * [1, 1, 0.5], standing.base_quaternion)
    assert not planner.task_success(at_goal, at_goal, 0.5, crouched)
    assert not planner.task_success(object_states_from_scene(scene), object_states_from_scene(scene), 0.5, standing)


def test_a_box_hung_tilted_over_its_target_would_land_off_it():
    """A box tilted 35 degrees, its centre over the target, tips half its depth away (hand-computed in test_landing)."""
    scene, goal = random_scenario("carry-box", 0)
    machine = StageMachine(scene, single_skill_task(goal))
    half = np.array(scene.object("box").half_extents)
    x, y = goal.position
    level = _objects([x, y, half[2] + 0.05])
    assert not machine.lands_off_target(0, level)  # it drops straight down onto the target
    assert not machine.lands_off_target(0, _objects([x + 0.04, y, half[2]]))
    assert machine.lands_off_target(0, _objects([x + 0.06, y, half[2]]))
    from oc_drake.spatial import axis_angle_to_rotation

    tilt = rotation_to_quat(axis_angle_to_rotation(np.array([0.0, 1.0, 0.0]), np.radians(35)))
    assert machine.lands_off_target(0, _objects([x, y, half[2] + 0.07], tilt))
    # The landing of that box (about 10 cm toward -x) compensated: it lands on the target.
    shift = half[0] * (1 - np.cos(np.radians(35))) + half[2] * np.sin(np.radians(35))
    assert shift > PLACE_PRECISION_M
    assert not machine.lands_off_target(0, _objects([x + shift, y, half[2] + 0.07], tilt))
    # Turned to where its centre stands over the edge: a toss-up, let go as it is.
    balance = rotation_to_quat(axis_angle_to_rotation(np.array([0.0, 1.0, 0.0]), np.arctan2(half[0], half[2])))
    assert not machine.lands_off_target(0, _objects([x + 0.3, y, 0.3], balance))
    assert machine.lands_off_target(0, _objects([x + 0.3, y, 0.3], tilt))
    assert machine.lands_off_target(-1, level) is None  # no stage: not judged


def test_stand_up_rises_from_a_crouch_and_holds_when_already_standing():
    scene, goal = random_scenario("carry-box", 0)
    planner = TaskPlanner(scene, single_skill_task(goal))
    objects = object_states_from_scene(scene)
    standing = robot_state_from_scene(scene)
    assert planner.stand_up(standing, objects).num_frames == 1
    crouch = planner.plan_stage(0, standing, objects)
    k = int(np.argmin(crouch.pelvis_position[:, 2]))  # the deepest crouch of the carry
    low = RobotState.standing(crouch.joint_positions[k], crouch.pelvis_position[k], crouch.pelvis_quaternion[k])
    up = planner.stand_up(low, objects)
    assert up.num_frames > 10 and up.pelvis_position[-1, 2] > low.base_position[2] + 0.1
    assert not up.contacts[:, :2].any()  # hands off while standing up


def test_stand_up_with_the_hands_at_the_box_lets_go_before_rising():
    # A task can complete with the palms still on the box (a replan finds it on its target mid-place):
    # the stand-up first backs the palms out sideways, then rises (standing straight up dragged the box).
    scene, goal = random_scenario("carry-box", 0)
    planner = TaskPlanner(scene, single_skill_task(goal))
    objects = object_states_from_scene(scene)
    carry = planner.plan_stage(0, robot_state_from_scene(scene), objects)
    k = max(i for i in range(carry.num_frames) if carry.phase_name(i) == "crouch_grasp")  # palms on the box
    at_box = RobotState.standing(carry.joint_positions[k], carry.pelvis_position[k], carry.pelvis_quaternion[k])
    up = planner.stand_up(at_box, objects)
    assert up.phase_name(0) == "recover"
    released = max(i for i in range(up.num_frames) if up.phase_name(i) == "recover")
    left0, right0 = planner.cfgen.keyframes.palms(up.keyframe(0))
    left1, right1 = planner.cfgen.keyframes.palms(up.keyframe(released))
    assert np.linalg.norm(left1 - right1) > np.linalg.norm(left0 - right0) + 0.05  # the palms backed out
    assert up.pelvis_position[released, 2] < up.pelvis_position[0, 2] + 0.05  # before rising
    assert up.pelvis_position[-1, 2] > up.pelvis_position[0, 2] + 0.1
    assert not up.contacts[:, :2].any()
