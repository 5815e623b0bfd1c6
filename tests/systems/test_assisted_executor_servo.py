"""AssistedExecutor in the assisted loop: its updates and outputs are `oc_drake.assist`'s core on the same inputs."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from oc_drake.adapters import DrakeRobotAdapter
from oc_drake.assist import AssistOutput, ServoCommand, servo_step
from oc_drake.models import g1
from oc_drake.planning.scenarios import random_scenario
from oc_drake.systems.closed_loop import build_assisted_loop
from oc_drake.tasks.stages import single_skill_task


@pytest.fixture(scope="module")
def loop(tmp_path_factory):
    scene, goal = random_scenario("carry-box", 0)
    loop = build_assisted_loop(scene, single_skill_task(goal), log_path=tmp_path_factory.mktemp("servo") / "log.mcap")
    simulator = Simulator(loop.diagram)
    loop.scene.set_initial_state(loop.scene.plant.GetMyContextFromRoot(simulator.get_mutable_context()))
    simulator.Initialize()
    yield loop, simulator
    loop.logger.close()


def _contexts(loop, simulator):
    ex = loop.diagram.GetSubsystemByName("assisted_executor")
    root = simulator.get_context()
    return ex, ex.GetMyContextFromRoot(root), loop.scene.plant.GetMyContextFromRoot(root)


def test_port_sizes(loop):
    # Names, order, feedthrough, hold and reset: tests/systems/test_conformance.py.
    loop, _ = loop
    ex = loop.diagram.GetSubsystemByName("assisted_executor")
    assert ex.desired_state_output.size() == 2 * g1.NUM_JOINTS and ex.assist_output.size() == AssistOutput.SIZE


@pytest.mark.parametrize("t", [0.3, 0.61, 1.0])
def test_the_servo_update_and_the_wrench_are_the_cores(loop, t):
    loop, simulator = loop
    simulator.AdvanceTo(t)
    ex, context, plant_context = _contexts(loop, simulator)
    command = ex.servo_command(context)
    assert command is not None
    # The last 50 Hz tick at or before t made it (Drake runs the tick at t as the next step starts).
    assert command.time_s == pytest.approx(np.floor(t / 0.02 - 1e-9) * 0.02, abs=1e-9)
    updated = context.get_discrete_state().Clone()
    ex._UpdateServo(context, updated)

    # The core, on the plant's own state and torso pose (not the executor's inputs: this checks the wiring too).
    plant = loop.scene.plant
    state = DrakeRobotAdapter(plant, loop.scene.robot).robot_state(plant_context)
    torso = plant.EvalBodyPoseInWorld(plant_context, loop.scene.bodies[g1.TORSO_BODY]).translation()
    desired, assist = servo_step(command, t, state, torso, ex.assist(context), ex.gains)
    assert desired is not None
    np.testing.assert_allclose(updated.get_vector(int(ex._desired)).value(), desired, rtol=0, atol=1e-12)
    np.testing.assert_allclose(updated.get_vector(int(ex._assist)).value(), assist.to_vector(), rtol=0, atol=1e-12)
    assert np.linalg.norm(assist.force) > 0.0  # the assist acts: the comparison is not of zeros
    assert assist.force_impulse > 0.0 and assist.torque_impulse > 0.0

    held = ex.assist(context)
    np.testing.assert_array_equal(ex.assist_output.Eval(context), held.to_vector())
    assert ex.impulses(context) == (held.force_impulse, held.torque_impulse)
    pelvis, torso_force = ex.pelvis_wrench_output.Eval(context)
    assert pelvis.body_index == ex._pelvis and torso_force.body_index == ex._torso
    np.testing.assert_array_equal(pelvis.p_BoBq_B, np.zeros(3))
    np.testing.assert_array_equal(torso_force.p_BoBq_B, np.zeros(3))
    np.testing.assert_array_equal(pelvis.F_Bq_W.rotational(), held.yaw_torque)
    np.testing.assert_array_equal(pelvis.F_Bq_W.translational(), held.force - held.couple_force)
    np.testing.assert_array_equal(torso_force.F_Bq_W.rotational(), np.zeros(3))
    np.testing.assert_array_equal(torso_force.F_Bq_W.translational(), held.couple_force)


def test_the_50hz_update_stores_the_controllers_command(loop):
    loop, simulator = loop
    ex, context, _ = _contexts(loop, simulator)
    updated = context.get_discrete_state().Clone()
    ex._Update(context, updated)
    cmd = ex.command(context)
    stored = ServoCommand.from_vector(updated.get_vector(int(ex._command)).value())
    want = ServoCommand.from_command(cmd, context.get_time())
    for name, _ in ServoCommand.FIELDS:
        np.testing.assert_array_equal(getattr(stored, name), getattr(want, name), err_msg=name)
    np.testing.assert_array_equal(updated.get_vector(int(ex._targets)).value(), cmd.joint_targets)


def test_before_the_first_tick_the_servo_holds_its_initial_targets(loop):
    loop, _ = loop
    ex = loop.diagram.GetSubsystemByName("assisted_executor")
    root = loop.diagram.CreateDefaultContext()
    loop.scene.set_initial_state(loop.scene.plant.GetMyContextFromRoot(root))
    context = ex.GetMyContextFromRoot(root)
    assert ex.servo_command(context) is None
    initial = context.get_discrete_state(ex._desired).value().copy()
    updated = context.get_discrete_state().Clone()
    ex._UpdateServo(context, updated)
    np.testing.assert_array_equal(updated.get_vector(int(ex._desired)).value(), initial)
    np.testing.assert_array_equal(updated.get_vector(int(ex._assist)).value(), np.zeros(AssistOutput.SIZE))
