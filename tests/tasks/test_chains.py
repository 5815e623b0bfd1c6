"""Chaining tasks and the stage machine."""

from __future__ import annotations

import numpy as np
import pytest

from oc_drake.planning.goals import object_states_from_scene, robot_state_from_scene
from oc_drake.planning.task_planner import TaskPlanner
from oc_drake.state import ObjectStates
from oc_drake.tasks.chains import CHAIN_TASKS, chain_scenario
from oc_drake.tasks.stages import StageMachine, predicted_objects, stage_complete

SCENES = 20


@pytest.mark.parametrize("name", CHAIN_TASKS)
def test_each_chaining_task_plans_from_random_scenes(name):
    for seed in range(SCENES):
        scene, task = chain_scenario(name, seed)
        planner = TaskPlanner(scene, task)
        objects = object_states_from_scene(scene)
        plan = planner.plan_all(robot_state_from_scene(scene), objects)
        ref = plan.reference
        # Stage labels run 0, 1, ... in order and each stage starts where the previous one ended.
        assert list(dict.fromkeys(ref.stage.tolist())) == list(range(len(task.stages))), f"seed {seed}"
        assert list(plan.stage_starts) == sorted(plan.stage_starts)
        final = predicted_objects(plan, objects)
        assert planner.success(final), (
            f"{name} seed {seed}: stage {planner.current_stage(final, len(task.stages) - 1)} incomplete"
        )
        assert not planner.success(objects)


def _with_pose(objects: ObjectStates, name: str, pose: np.ndarray) -> ObjectStates:
    poses = objects.poses.copy()
    poses[objects.names.index(name)] = pose
    return ObjectStates(objects.names, poses, objects.velocities)


def test_stage_machine_advances_and_goes_back_for_a_displaced_object():
    scene, task = chain_scenario("stack-boxes", 1)
    planner = TaskPlanner(scene, task)
    objects = object_states_from_scene(scene)
    assert planner.current_stage(objects) == 0
    plan = planner.plan_all(robot_state_from_scene(scene), objects)
    after_first = predicted_objects(plan, objects, plan.stage_starts[1])
    assert stage_complete(scene, task.stages[0], after_first)
    assert planner.current_stage(after_first, reached=1) == 1
    done = predicted_objects(plan, objects)
    assert planner.current_stage(done, reached=2) is None
    # Protocol III: the bottom box knocked away after the others were placed: back to stage 0.
    knocked = _with_pose(done, "box0", done.pose("box0") + np.array([0.6, 0.3, 0.0, 0, 0, 0, 0]))
    assert planner.current_stage(knocked, reached=2) == 0
    # A box placed but off its support (box1 fell next to the stack) is not complete.
    fallen = done.pose("box1").copy()
    fallen[2] = 0.125
    assert not stage_complete(scene, task.stages[1], _with_pose(done, "box1", fallen))


def test_the_stage_machine_alone_judges_a_hand_built_stack():
    """No planner: three boxes put by hand onto the goal, one on the other, then one of them moved."""
    scene, task = chain_scenario("stack-boxes", 0)
    machine = StageMachine(scene, task)
    assert machine.object_names == ("box0", "box1", "box2")
    objects = object_states_from_scene(scene)
    goal = task.stages[0].target.position_xy
    poses, z = objects.poses.copy(), 0.0
    for name in machine.object_names:
        height = 2 * scene.object(name).half_extents[2]
        poses[objects.names.index(name), :3] = [goal[0], goal[1], z + height / 2]
        z += height
    stacked = ObjectStates(objects.names, poses, objects.velocities)
    assert machine.current_stage(objects) == 0
    assert machine.success(stacked) and machine.current_stage(stacked, reached=2) is None
    # The middle box 4 cm too high (not resting on box0): stage 1 is not complete.
    raised = _with_pose(stacked, "box1", stacked.pose("box1") + np.array([0, 0, 0.04, 0, 0, 0, 0]))
    assert machine.current_stage(raised, reached=2) == 1
    # The top box 12 cm off the goal (pose tolerance 10 cm): stage 2.
    off = _with_pose(stacked, "box2", stacked.pose("box2") + np.array([0.12, 0, 0, 0, 0, 0, 0]))
    assert machine.current_stage(off, reached=2) == 2 and not machine.success(off)


def test_a_superseded_stage_does_not_call_the_robot_back():
    """relocate-kick: once the kick started, the ball leaving the penalty mark is the point."""
    scene, task = chain_scenario("relocate-kick", 2)
    planner = TaskPlanner(scene, task)
    objects = object_states_from_scene(scene)
    plan = planner.plan_all(robot_state_from_scene(scene), objects)
    kicked = predicted_objects(plan, objects)
    assert planner.current_stage(kicked, reached=0) == 0  # before the kick stage, the mark is the goal
    assert planner.current_stage(kicked, reached=1) is None
    assert planner.success(kicked)


def test_replanning_the_current_stage_from_a_displaced_object_reaches_it():
    scene, task = chain_scenario("push-stack", 3)
    planner = TaskPlanner(scene, task)
    objects = object_states_from_scene(scene)
    plan = planner.plan_all(robot_state_from_scene(scene), objects)
    k = plan.stage_starts[1]
    ref = plan.reference
    from oc_drake.state import RobotState

    robot = RobotState.standing(ref.joint_positions[k], ref.pelvis_position[k], ref.pelvis_quaternion[k])
    state = predicted_objects(plan, objects, k)
    moved = _with_pose(state, "small_box", state.pose("small_box") + np.array([0.15, -0.1, 0, 0, 0, 0, 0]))
    new = planner.plan_stage(1, robot, moved, replan=True)
    np.testing.assert_allclose(new.pelvis_position[0], robot.base_position, atol=1e-9)
    assert np.all(new.stage == 1)
    assert planner.success(_with_pose(moved, "small_box", new.object_poses[-1, new.object_names.index("small_box")]))


def test_a_box_resting_on_its_side_at_its_target_is_placed_and_one_held_above_it_is_not():
    """Seen in physics (carry-box eval seed 917, episode 3): a box put down on its side 9 cm from its target
    counted as not resting (its centre less its upright half height is 10 cm up), so the robot picked it up
    and put it down again, on its side, until the time limit."""
    from oc_drake.models.scene import scene_from_dict
    from oc_drake.spatial import quat_multiply, yaw_quaternion
    from oc_drake.tasks.stages import lowest_point
    from oc_drake.tasks.task import Stage, Target

    size = [0.44, 0.5, 0.3]
    scene = scene_from_dict({"objects": [{"name": "box", "kind": "box", "size": size, "pose": {"position": [1.0, 0.0, 0.15]}}]})
    stage = Stage(object="box", skill="carry-box", target=Target(type="pose", position_xy=(2.0, 1.0), radius=0.1))
    objects = object_states_from_scene(scene)
    on_side = quat_multiply(yaw_quaternion(0.7), np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0]))
    for z, expected in ((0.25, True), (0.27, True), (0.35, False)):  # resting (the 0.5 m side vertical); 2 cm up; 10 cm up
        pose = np.array([2.05, 1.03, z, *on_side])
        assert lowest_point(pose, np.array(size) / 2, "box") == pytest.approx(z - 0.25, abs=1e-9)
        assert stage_complete(scene, stage, _with_pose(objects, "box", pose)) is expected, z
    # Held tilted 30 degrees with an edge on the floor (its lowest point at 0): on an edge, not resting.
    from oc_drake.spatial import axis_angle_to_rotation, rotation_to_quat

    tilt = np.radians(30.0)
    edge = rotation_to_quat(axis_angle_to_rotation(np.array([0.0, 1.0, 0.0]), tilt))
    z = 0.22 * np.sin(tilt) + 0.15 * np.cos(tilt)
    held = np.array([2.05, 1.03, z, *edge])
    assert lowest_point(held, np.array(size) / 2, "box") == pytest.approx(0.0, abs=1e-9)
    assert not stage_complete(scene, stage, _with_pose(objects, "box", held))
    upright = np.array([2.05, 1.03, 0.15, *yaw_quaternion(0.3)])
    assert stage_complete(scene, stage, _with_pose(objects, "box", upright))
    assert not stage_complete(scene, stage, _with_pose(objects, "box", upright + np.array([0.2, 0, 0, 0, 0, 0, 0])))
