"""ContactFlowSampler and RobotStateSystem: port contract, update = core, 50 Hz hold, reset repeatability."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.primitives import ConstantValueSource

from oc_drake.contact_flow import FLOW_SIZE, sample_flow_vector
from oc_drake.models.drake_builder import build_drake_scene
from oc_drake.models.scene import default_scene
from oc_drake.observation import body_poses_from_state
from oc_drake.plan import Plan
from oc_drake.reference import Keyframe, Phase, build_reference
from oc_drake.spatial import yaw_quaternion
from oc_drake.state import RobotSnapshot, RobotState
from oc_drake.systems.contact_flow_sampler import ContactFlowSampler, control_tick
from oc_drake.systems.robot_state import RobotStateSystem
from oc_drake.systems.standing_controller import StandingControllerSystem


def _plan(start_tick: int = 0) -> Plan:
    spec = default_scene()
    pose = spec.robot.base_pose()
    q = spec.robot.joint_vector()
    start = Keyframe(np.array(pose.position), np.array(pose.quaternion), q)
    end = Keyframe(np.array(pose.position) + [0.4, 0.1, -0.05], yaw_quaternion(0.5), q + 0.1)
    ref = build_reference(start, [Phase("move", end, (False, False, True, True)), Phase("back", start, (True, True, True, True))])
    return Plan(ref, start_tick)


@pytest.fixture(scope="module")
def loop():
    """The standing G1 with RobotStateSystem and ContactFlowSampler fed by a constant plan."""
    spec = default_scene()
    scene = build_drake_scene(spec, visual=False)
    b, plant = scene.builder, scene.plant
    pose = spec.robot.base_pose()
    init = RobotState.standing(spec.robot.joint_vector(), np.array(pose.position), np.array(pose.quaternion))
    stand = b.AddSystem(StandingControllerSystem(plant=plant, robot=scene.robot, initial_state=init))
    b.Connect(plant.get_state_output_port(), stand.plant_state_input)
    b.Connect(stand.desired_state_output, plant.get_desired_state_input_port(scene.robot))
    robot = b.AddSystem(RobotStateSystem(plant=plant, robot=scene.robot))
    b.Connect(plant.get_state_output_port(), robot.plant_state_input)
    b.Connect(plant.get_body_poses_output_port(), robot.body_poses_input)
    source = b.AddSystem(ConstantValueSource(AbstractValue.Make(_plan())))
    sampler = b.AddSystem(ContactFlowSampler())
    b.Connect(source.get_output_port(), sampler.plan_input)
    b.Connect(robot.robot_output, sampler.robot_input)
    diagram = b.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    scene.set_initial_state(plant.GetMyContextFromRoot(context))
    return diagram, simulator, sampler, robot, scene


def test_port_sizes():
    # Names, order, feedthrough, hold and reset: tests/systems/test_conformance.py.
    assert ContactFlowSampler().contact_flow_output.size() == FLOW_SIZE == 539


def test_update_equals_the_core():
    sampler = ContactFlowSampler()
    context = sampler.CreateDefaultContext()
    plan = _plan(start_tick=3)
    rng = np.random.default_rng(0)
    state = RobotState.standing(base_position=np.array([0.2, -0.1, 0.75]), base_quaternion=yaw_quaternion(0.3))
    state = RobotState(
        state.base_position,
        state.base_quaternion,
        rng.normal(size=3),
        rng.normal(size=3),
        state.joint_positions + 0.05,
        state.joint_velocities,
    )
    bodies = body_poses_from_state(state)
    sampler.plan_input.FixValue(context, AbstractValue.Make(plan))
    sampler.robot_input.FixValue(context, AbstractValue.Make(RobotSnapshot(state, bodies)))
    for t in (0.0, 0.1, 0.34, 10.0):
        context.SetTime(t)
        values = sampler.EvalUniquePeriodicDiscreteUpdate(context)
        expected = sample_flow_vector(plan.targets, control_tick(t) - 3, *bodies.torso)
        np.testing.assert_array_equal(values.get_vector(0).CopyToVector(), expected)


def test_wrong_payload_names_the_port():
    sampler = ContactFlowSampler()
    context = sampler.CreateDefaultContext()
    sampler.plan_input.FixValue(context, AbstractValue.Make(RobotState.standing()))
    sampler.robot_input.FixValue(context, AbstractValue.Make(None))
    with pytest.raises(TypeError, match="input port 'plan': expected a Plan, got RobotState"):
        sampler.EvalUniquePeriodicDiscreteUpdate(context)


def _run(simulator, sampler, diagram, until: float, step: float):
    context = simulator.get_mutable_context()
    sampler_context = sampler.GetMyContextFromRoot(context)
    times, flows = [], []
    t = context.get_time()
    while t < until - 1e-12:
        t = round(t + step, 10)
        simulator.AdvanceTo(t)
        times.append(t)
        flows.append(sampler.contact_flow_output.Eval(sampler_context).copy())
    return np.array(times), np.array(flows)


def test_robot_state_system_matches_the_plant(loop):
    diagram, simulator, _, robot, scene = loop
    context = simulator.get_context()
    snapshot = robot.robot_output.Eval(robot.GetMyContextFromRoot(context))
    assert isinstance(snapshot, RobotSnapshot)
    fk = body_poses_from_state(snapshot.state)
    np.testing.assert_allclose(snapshot.bodies.positions, fk.positions, atol=1e-12)
    np.testing.assert_allclose(snapshot.bodies.rotations, fk.rotations, atol=1e-12)
