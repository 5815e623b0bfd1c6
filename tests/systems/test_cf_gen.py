"""CfGenSystem in Drake: ports, the first plan at initialization, the request port, state kept, reset repeatability.

The policy's branches are tested without Drake in tests/test_replanning.py; these run it with the real planner.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource

from oc_drake.observation import body_poses_from_state
from oc_drake.plan import Plan
from oc_drake.planning.goals import object_states_from_scene, robot_state_from_scene
from oc_drake.planning.scenarios import random_scenario
from oc_drake.planning.task_planner import TaskPlanner
from oc_drake.replanning import REPLAN_RETRY_TICKS
from oc_drake.state import ObjectStates, RobotSnapshot
from oc_drake.systems.cf_gen import CfGenSystem
from oc_drake.tasks.chains import chain_scenario
from oc_drake.tasks.stages import predicted_objects
from oc_drake.tasks.task import Stage, Target, Task


@pytest.fixture(scope="module")
def scenario():
    scene, goal = random_scenario("carry-box", 5)
    task = Task("carry", "object_transfer", (Stage(goal.object, goal.skill, Target("pose", goal.position)),))
    return scene, goal, TaskPlanner(scene, task)


def _diagram(scenario, request: float, objects_value: ObjectStates | None = None):
    scene, goal, planner = scenario
    robot = robot_state_from_scene(scene)
    b = DiagramBuilder()
    cf = b.AddSystem(CfGenSystem(planner=planner))
    snapshot = b.AddSystem(ConstantValueSource(AbstractValue.Make(RobotSnapshot(robot, body_poses_from_state(robot)))))
    objects = b.AddSystem(ConstantValueSource(AbstractValue.Make(objects_value or object_states_from_scene(scene))))
    req = b.AddSystem(ConstantVectorSource(np.array([request])))
    b.Connect(snapshot.get_output_port(), cf.robot_input)
    b.Connect(objects.get_output_port(), cf.objects_input)
    b.Connect(req.get_output_port(), cf.replan_request_input)
    return b.Build(), cf


def test_port_contract(scenario):
    scene, goal, planner = scenario
    cf = CfGenSystem(planner=planner)
    assert [cf.get_input_port(i).get_name() for i in range(cf.num_input_ports())] == ["robot", "objects", "replan_request"]
    assert [cf.get_output_port(i).get_name() for i in range(cf.num_output_ports())] == ["plan", "status"]
    assert not cf.HasAnyDirectFeedthrough()


@pytest.mark.parametrize("request_value", [0.0, 0.5])  # a request is a value above 0.5
def test_first_plan_at_initialization_and_no_replan_without_cause(scenario, request_value):
    diagram, cf = _diagram(scenario, request_value)
    sim = Simulator(diagram)
    sim.Initialize()
    ctx = cf.GetMyContextFromRoot(sim.get_context())
    plan = cf.plan_output.Eval(ctx)
    assert isinstance(plan, Plan) and plan.start_tick == 0
    assert plan.reference.phase_name(0) == "approach"
    sim.AdvanceTo(0.2)
    later = cf.plan_output.Eval(ctx)  # the robot is where the plan says: no replan
    assert later.start_tick == 0
    np.testing.assert_array_equal(later.reference.joint_positions, plan.reference.joint_positions)
    assert cf.status(ctx).replans == 0 and cf.status(ctx).events == ((0, "plan: stage 0 (carry-box box)"),)


def test_monitor_request_replans_from_the_current_tick(scenario):
    diagram, cf = _diagram(scenario, 1.0)
    sim = Simulator(diagram)
    sim.Initialize()
    ctx = cf.GetMyContextFromRoot(sim.get_context())
    sim.AdvanceTo(0.021)
    plan = cf.plan_output.Eval(ctx)
    assert plan.start_tick == 1
    status = cf.status(ctx)
    assert status.replans == 1 and status.events[-1] == (1, "replan: monitor request: stage 0 (carry-box box)")


def test_reset_from_a_cloned_context_repeats_the_run(scenario):
    diagram, cf = _diagram(scenario, 1.0)
    sim = Simulator(diagram)
    initial = sim.get_context().Clone()
    runs = []
    for _ in range(2):
        sim.get_mutable_context().SetTimeStateAndParametersFrom(initial)
        sim.Initialize()
        sim.AdvanceTo(0.05)
        ctx = cf.GetMyContextFromRoot(sim.get_context())
        plan = cf.plan_output.Eval(ctx)
        runs.append((plan.start_tick, plan.reference.joint_positions.copy(), cf.status(ctx).events))
    assert runs[0][0] == runs[1][0] and runs[0][2] == runs[1][2]
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


def test_plan_is_shared_not_copied_by_drake_state(scenario):
    """Drake deep-copies abstract values; a Plan (read-only arrays) is shared instead of copied every tick."""
    scene, goal, planner = scenario
    ref = planner.cfgen.plan(robot_state_from_scene(scene), object_states_from_scene(scene), goal)
    plan = Plan(ref, 0)
    assert AbstractValue.Make(plan).Clone().get_value() is plan
    with pytest.raises(ValueError, match="read-only"):
        plan.reference.joint_positions[0, 0] = 1.0


def test_stage_machine_skips_completed_stages_and_finishes():
    """With the first box already at the goal, the machine starts at stage 1; with all done, it reports done."""
    scene, task = chain_scenario("stack-boxes", 1)
    planner = TaskPlanner(scene, task)
    objects = object_states_from_scene(scene)
    plan = planner.plan_all(robot_state_from_scene(scene), objects)
    after_first = predicted_objects(plan, objects, plan.stage_starts[1])
    goal = task.stages[0]
    diagram, cf = _diagram((scene, goal, planner), 0.0, after_first)
    sim = Simulator(diagram)
    sim.Initialize()
    ctx = cf.GetMyContextFromRoot(sim.get_context())
    assert cf.status(ctx).stage == 1 and cf.plan_output.Eval(ctx).reference.stage[0] == 1
    diagram, cf = _diagram((scene, goal, planner), 0.0, predicted_objects(plan, objects))
    sim = Simulator(diagram)
    sim.Initialize()
    ctx = cf.GetMyContextFromRoot(sim.get_context())
    assert cf.status(ctx).done and cf.status(ctx).events[-1][1] == "task complete"
    assert cf.plan_output.Eval(ctx).reference.phase_names == ("hold",)
    sim.AdvanceTo(0.1)
    assert [e[1] for e in cf.status(ctx).events].count("task complete") == 1


def test_a_replan_that_cannot_be_planned_keeps_the_plan_and_retries_later(scenario, monkeypatch):
    from oc_drake.errors import PlanningError

    scene, goal, _ = scenario
    planner = TaskPlanner(
        scene, Task("carry", "object_transfer", (Stage(goal.object, goal.skill, Target("pose", goal.position)),))
    )
    diagram, cf = _diagram((scene, goal, planner), 1.0)  # the monitor asks for a replan at every tick
    sim = Simulator(diagram)
    sim.Initialize()
    ctx = cf.GetMyContextFromRoot(sim.get_context())
    first = cf.plan_output.Eval(ctx)

    def refuse(*args, **kwargs):
        if kwargs.get("replan"):
            raise PlanningError("carry-box: phase lift: IK missed its hands targets by 9.9 cm")
        raise AssertionError("only replans are expected here")

    monkeypatch.setattr(planner, "plan_stage", refuse)
    sim.AdvanceTo(0.05)  # ticks 1 and 2: the first fails, the second waits
    status = cf.status(ctx)
    assert status.failed_plans == 1 and status.replans == 0
    assert status.events[-1][1].startswith("plan failed: carry-box: phase lift")
    assert cf.plan_output.Eval(ctx) is first  # the robot keeps tracking the plan it had
    sim.AdvanceTo(0.02 * (1 + REPLAN_RETRY_TICKS) + 0.005)  # the retry tick: tried again, failed again
    assert cf.status(ctx).failed_plans == 2


@pytest.mark.parametrize(("threshold", "replans"), [(0.05, 1), (0.15, 0)])
def test_the_phase_boundary_check_replans_above_its_threshold(scenario, threshold, replans):
    # The box moves 8 cm while the robot walks to it: the check at the end of the approach replans at
    # 5 cm (the kinematic loop's default) and lets it be at 15 cm (the physical loops').
    scene, goal, planner = scenario
    cf = CfGenSystem(planner=planner, phase_check_deviation=threshold)
    ctx = cf.CreateDefaultContext()
    robot = robot_state_from_scene(scene)
    objects = object_states_from_scene(scene)
    cf.robot_input.FixValue(ctx, RobotSnapshot(robot, body_poses_from_state(robot)))
    cf.objects_input.FixValue(ctx, objects)
    cf.replan_request_input.FixValue(ctx, np.array([0.0]))
    sim = Simulator(cf, ctx)
    sim.Initialize()
    ref = cf.plan_output.Eval(ctx).reference
    boundary = next(k for k in range(ref.num_frames) if ref.phase_name(k) != "approach")
    sim.AdvanceTo((boundary - 5) * 0.02)
    poses = objects.poses.copy()
    poses[objects.names.index(goal.object), 0] += 0.08
    cf.objects_input.FixValue(ctx, ObjectStates(objects.names, poses, objects.velocities))
    sim.AdvanceTo((boundary + 5) * 0.02)
    status = cf.status(ctx)
    assert status.replans == replans
    assert any("off-plan after approach" in text for _, text in status.events) == bool(replans)


def test_a_non_positive_phase_check_threshold_is_refused(scenario):
    with pytest.raises(ValueError, match="phase_check_deviation"):
        CfGenSystem(planner=scenario[2], phase_check_deviation=0.0)
