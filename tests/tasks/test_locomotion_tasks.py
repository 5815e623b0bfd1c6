"""The locomotion tasks (stand, walk-to): scenes from seeds, goals, success, the pushes, their planner, their runs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from oc_drake.models import g1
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


# ---- runs ----------------------------------------------------------------------------------------


def test_a_kinematic_stand_succeeds_over_twenty_seconds_and_fails_shorter(tmp_path):
    from oc_drake.logs import read_run_log
    from oc_drake.run import run_task

    scene, task = locomotion_scenario("stand", 0)
    summary = run_task(scene, task, executor="kinematic", out_dir=tmp_path / "a", seed=0, max_time_s=20.0, progress=False)
    assert summary["success"] is True and summary["upright_throughout"] is True and summary["sim_time_s"] == pytest.approx(20.0)
    assert summary["goal"] is None and summary["final_object_error_m"] is None and summary["replans"] == 0
    log = read_run_log(tmp_path / "a" / "log.mcap")
    assert len(log.robot.time) == 1001 and np.ptp(log.robot.base_position, axis=0).max() == 0.0  # held, every tick logged
    short_scene, short = locomotion_scenario("stand", 0, duration_s=2.0)
    summary = run_task(short_scene, short, executor="kinematic", out_dir=tmp_path / "b", max_time_s=2.0, progress=False)
    assert summary["upright_throughout"] is True and summary["success"] is False  # upright, but not for 20 s


def test_a_kinematic_walk_to_ends_at_its_goal_and_succeeds(tmp_path):
    from oc_drake.run import run_task

    scene, task = locomotion_scenario("walk-to", 0)
    summary = run_task(scene, task, executor="kinematic", out_dir=tmp_path, seed=0, progress=False)
    walk = walk_reference(robot_state_from_scene(scene), task.goal[:2], task.goal[2])
    assert summary["success"] is True and summary["goal_distance_m"] < 1e-6 and summary["goal_heading_error_deg"] < 1e-6
    # It ends 0.5 s (to the next 0.1 s step) into the hold after the walk, not at the 900 s limit.
    assert walk.duration_s + 0.5 <= summary["sim_time_s"] <= walk.duration_s + 0.7
    assert [e[1] for e in summary["events"]] == ["plan: stage 0 (walk-to robot)"]


def test_an_assisted_walk_to_reaches_its_goal_in_physics(tmp_path):
    from oc_drake.planning.goals import CfGenConfig
    from oc_drake.planning.walk import LOCOMOTION_STEP_LIMITS
    from oc_drake.run import run_task
    from oc_drake.systems.closed_loop import ASSISTED_LIMITS

    scene, task = locomotion_scenario("walk-to", 0)  # a 1 m quasi-static walk with two turns, about 76 s
    summary = run_task(scene, task, executor="assisted", out_dir=tmp_path, seed=0, progress=False)
    assert summary["success"] is True, {k: summary[k] for k in ("goal_distance_m", "goal_heading_error_deg", "sim_time_s")}
    assert summary["goal_distance_m"] < 0.05 and summary["upright_throughout"] is True
    # The assisted loop walks the quasi-static walk (the locomotion tasks' step limits) under its own motion limits,
    # and the run ends soon after it (not at the 900 s limit).
    config = CfGenConfig(limits=ASSISTED_LIMITS, step_limits=LOCOMOTION_STEP_LIMITS)
    walk = walk_reference(robot_state_from_scene(scene), task.goal[:2], task.goal[2], config=config)
    assert walk.duration_s + 0.5 <= summary["sim_time_s"] < walk.duration_s + 5.0
    assert summary["assist_impulse_Ns"] > 0.0


def test_an_assisted_stand_is_pushed_on_the_seeds_schedule_and_the_push_is_a_velocity_kick(tmp_path):
    from pydrake.systems.analysis import Simulator

    from oc_drake.run import _push, run_task
    from oc_drake.systems.closed_loop import build_assisted_loop

    scene, task = locomotion_scenario("stand", 4, duration_s=4.0)
    summary = run_task(scene, task, executor="assisted", out_dir=tmp_path, seed=4, max_time_s=4.0, disturb="push", progress=False)
    times, velocities = push_schedule(np.random.default_rng(4), 4.0)
    assert len(times) >= 1 and [p["time_s"] for p in summary["pushes"]] == pytest.approx(list(times), abs=1e-9)
    np.testing.assert_array_equal([p["velocity_m_s"] for p in summary["pushes"]], velocities)
    assert summary["upright_throughout"] is True and summary["success"] is False  # 4 s: too short to count
    # The kick: the pelvis's linear velocity gains exactly the push; its angular velocity is kept.
    loop = build_assisted_loop(scene, task)
    simulator = Simulator(loop.diagram)
    context = simulator.get_mutable_context()
    loop.scene.set_initial_state(loop.scene.plant.GetMyContextFromRoot(context))
    simulator.AdvanceTo(0.3)
    plant = loop.scene.plant
    pelvis = plant.GetBodyByName(g1.BASE_BODY, loop.scene.robot)
    before = plant.EvalBodySpatialVelocityInWorld(plant.GetMyContextFromRoot(context), pelvis)
    kick = np.array([0.3, -0.4, 0.1])
    record = _push(loop, context, 0.3, kick)
    after = plant.EvalBodySpatialVelocityInWorld(plant.GetMyContextFromRoot(context), pelvis)
    np.testing.assert_allclose(after.translational(), before.translational() + kick, rtol=0, atol=1e-12)
    np.testing.assert_allclose(after.rotational(), before.rotational(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(record["pelvis_velocity_before_m_s"], before.translational(), rtol=0, atol=0)


def test_locomotion_runs_refuse_object_disturbances_and_kinematic_pushes(tmp_path):
    from oc_drake.errors import UsageError
    from oc_drake.run import run_task

    scene, task = locomotion_scenario("stand", 0)
    with pytest.raises(UsageError, match=r"^--disturb: drop moves the task's object; stand has none"):
        run_task(scene, task, executor="assisted", disturb="drop", out_dir=tmp_path / "a", progress=False)
    with pytest.raises(UsageError, match=r"^--disturb: push kicks the plant's pelvis; the kinematic executor has no physics"):
        run_task(scene, task, executor="kinematic", disturb="push", out_dir=tmp_path / "b", progress=False)
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
