"""The locomotion tasks (stand, walk-to): scenes from seeds, goals, success, the pushes, their planner, their runs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from oc_drake.planning.goals import robot_state_from_scene
from oc_drake.planning.walk import LocomotionPlanner, walk_reference
from oc_drake.spatial import yaw_quaternion
from oc_drake.state import ObjectStates, RobotState
from oc_drake.tasks.locomotion import (
    GOAL_HOLD_S,
    LocomotionTask,
    locomotion_scenario,
    push_schedule,
    stand_success,
    upright_throughout,
)

NO_OBJECTS = ObjectStates((), np.zeros((0, 7)), np.zeros((0, 6)))


def _robot(x: float, y: float, yaw: float, z: float = 0.76) -> RobotState:
    return RobotState.standing(None, np.array([x, y, z]), yaw_quaternion(yaw))


def test_scenarios_are_reproducible_and_drawn_as_the_training_librarys():
    from train.references import make_scenario

    for seed in (0, 7, 1_000_003):  # an evaluation seed and a training one alike
        scene, task = locomotion_scenario("walk-to", seed)
        again = locomotion_scenario("walk-to", seed)
        assert again[1] == task and again[0].robot == scene.robot and not scene.objects
        start = np.array(scene.robot.position)
        assert np.all(np.abs(start) <= 1.0)
        assert 1.0 <= np.linalg.norm(np.array(task.goal[:2]) - start) <= 3.0 and abs(task.goal[2]) <= math.pi
        library = make_scenario("walk-to", seed)  # the training library's own draw, written apart
        np.testing.assert_array_equal(library.walk_goal, task.goal)
        assert library.scene.robot == scene.robot
        stand_scene, stand = locomotion_scenario("stand", seed, duration_s=3.0)
        assert stand_scene.robot == make_scenario("stand", seed).scene.robot
        assert stand.goal is None and stand.duration_s == 3.0
    assert locomotion_scenario("walk-to", 1)[1] != locomotion_scenario("walk-to", 2)[1]
    with pytest.raises(KeyError):
        locomotion_scenario("run", 0)


def test_a_task_checks_its_fields():
    with pytest.raises(ValueError, match="goal: walk-to needs"):
        LocomotionTask("walk-to")
    with pytest.raises(ValueError, match="goal: stand takes none"):
        LocomotionTask("stand", goal=(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="duration_s"):
        LocomotionTask("stand", duration_s=0.0)
    with pytest.raises(ValueError, match="name: expected one of stand, walk-to"):
        LocomotionTask("jog")
    assert LocomotionTask("walk-to", goal=(1, 2, 3)).goal == (1.0, 2.0, 3.0)


def test_the_goal_is_reached_within_20_cm_and_15_degrees():
    task = LocomotionTask("walk-to", goal=(2.0, 1.0, math.pi - 0.1))
    assert task.at_goal(_robot(2.0, 1.0, math.pi - 0.1))
    distance, heading = task.goal_errors(_robot(2.12, 0.84, -math.pi + 0.05))  # 20 cm off; the heading across the wrap
    assert distance == pytest.approx(0.2, abs=1e-12) and heading == pytest.approx(0.15, abs=1e-12)
    assert task.at_goal(_robot(2.119, 0.841, -math.pi + 0.05))  # 19.9 cm
    assert not task.at_goal(_robot(2.13, 0.84, math.pi - 0.1))  # 20.6 cm
    assert not task.at_goal(_robot(2.0, 1.0, math.pi - 0.1 + math.radians(15.5)))
    assert task.at_goal(_robot(2.0, 1.0, math.pi - 0.1 - math.radians(14.5)))


def test_upright_throughout_needs_every_sample_and_a_stand_twenty_seconds():
    T = 50
    p = np.tile([0.0, 0.0, 0.76], (T, 1))
    q = np.tile([1.0, 0.0, 0.0, 0.0], (T, 1))
    assert upright_throughout(p, q)
    low = p.copy()
    low[30, 2] = 0.44  # one sample below 0.45 m
    assert not upright_throughout(low, q)
    tilted = q.copy()
    tilted[10] = [math.cos(math.radians(31) / 2), math.sin(math.radians(31) / 2), 0.0, 0.0]  # 31 degrees of roll
    assert not upright_throughout(p, tilted)
    tilted[10] = [math.cos(math.radians(29) / 2), 0.0, math.sin(math.radians(29) / 2), 0.0]
    assert upright_throughout(p, tilted)
    assert not upright_throughout(np.zeros((0, 3)), np.zeros((0, 4)))
    assert stand_success(True, 20.0) and not stand_success(True, 19.9) and not stand_success(False, 30.0)


def test_pushes_follow_the_papers_ranges_and_the_seed():
    from train.randomization import RandomizationConfig

    paper = RandomizationConfig()  # the training env's table, written apart
    assert (paper.push_interval_s.low, paper.push_interval_s.high) == (1.0, 3.0)
    assert (paper.push_velocity_xy.low, paper.push_velocity_xy.high) == (-0.5, 0.5)
    assert (paper.push_velocity_z.low, paper.push_velocity_z.high) == (-0.2, 0.2)
    times, velocities = push_schedule(np.random.default_rng(5), 600.0)
    assert velocities.shape == (len(times), 3) and 200 < len(times) < 600  # 600 s at 1 to 3 s apart
    gaps = np.diff(np.concatenate([[0.0], times]))
    assert gaps.min() >= 1.0 - 0.02 and gaps.max() <= 3.0 + 0.02  # rounded to 20 ms ticks
    assert gaps.min() < 1.1 and gaps.max() > 2.9  # and they do spread over the range
    np.testing.assert_allclose(times / 0.02, np.round(times / 0.02), atol=1e-6)
    assert np.abs(velocities[:, :2]).max() <= 0.5 and np.abs(velocities[:, 2]).max() <= 0.2
    assert np.abs(velocities[:, :2]).max() > 0.45 and np.abs(velocities[:, 2]).max() > 0.18
    again = push_schedule(np.random.default_rng(5), 600.0)
    np.testing.assert_array_equal(again[0], times)
    np.testing.assert_array_equal(again[1], velocities)
    short, _ = push_schedule(np.random.default_rng(5), 10.0)
    np.testing.assert_array_equal(short, times[times <= 10.0])
    assert len(push_schedule(np.random.default_rng(0), 0.5)[0]) == 0


def test_walk_reference_ends_at_the_goal_stance_and_the_planner_holds_it_after():
    scene, task = locomotion_scenario("walk-to", 0)
    robot = robot_state_from_scene(scene)
    goal = task.goal_array()
    walk = walk_reference(robot, goal[:2], goal[2])
    end = walk.keyframe(walk.num_frames - 1)
    final = RobotState.standing(end.joint_positions, end.pelvis_position, end.pelvis_quaternion)
    assert task.goal_errors(final)[0] < 1e-9 and task.goal_errors(final)[1] < 1e-9
    planner = LocomotionPlanner(scene, task)
    assert planner.current_stage(NO_OBJECTS, 0) == 0 and planner.object_names == ()
    plan = planner.plan_stage(0, robot, NO_OBJECTS)
    hold = round(GOAL_HOLD_S / 0.02)
    assert plan.num_frames == walk.num_frames + hold
    np.testing.assert_array_equal(plan.joint_positions[: walk.num_frames], walk.joint_positions)
    np.testing.assert_array_equal(plan.joint_positions[walk.num_frames :], np.tile(end.joint_positions, (hold, 1)))
    assert not planner.walk_played_out(plan, walk.num_frames - 2) and planner.walk_played_out(plan, walk.num_frames)
    # At the goal already (a replan after the walk): the hold alone.
    again = planner.plan_stage(0, final, NO_OBJECTS, replan=True)
    assert again.phase_names == ("hold",) and again.num_frames == hold + 1
    with pytest.raises(ValueError, match="one stage"):
        planner.plan_stage(1, robot, NO_OBJECTS)


def test_the_stand_holds_the_standing_pose_for_its_duration():
    scene, task = locomotion_scenario("stand", 3, duration_s=2.0)
    robot = robot_state_from_scene(scene)
    plan = LocomotionPlanner(scene, task).plan_stage(0, robot, NO_OBJECTS)
    assert plan.num_frames == 101 and plan.phase_names == ("hold",)
    np.testing.assert_array_equal(plan.joint_positions, np.tile(scene.robot.joint_vector(), (101, 1)))
    assert np.all(plan.contacts == [False, False, True, True])  # hands off, both feet down
