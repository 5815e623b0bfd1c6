"""The executor's physics-rate servo and wrench output equal their numpy reference forms, in the assisted loop."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from oc_drake.assist import joint_servo_targets
from oc_drake.models import g1
from oc_drake.planning.scenarios import random_scenario
from oc_drake.systems.closed_loop import build_assisted_loop
from oc_drake.tasks.stages import single_skill_task
from oc_drake.timing import PHYSICS_TIME_STEP_S
from tests.test_assist_equivalence import _reference_pelvis_wrench


@pytest.fixture(scope="module")
def loop(tmp_path_factory):
    scene, goal = random_scenario("carry-box", 0)
    loop = build_assisted_loop(scene, single_skill_task(goal), log_path=tmp_path_factory.mktemp("servo") / "log.mcap")
    simulator = Simulator(loop.diagram)
    loop.scene.set_initial_state(loop.scene.plant.GetMyContextFromRoot(simulator.get_mutable_context()))
    simulator.Initialize()
    yield loop, simulator
    loop.logger.close()


def _reference_servo(ex, context):
    """`AssistedExecutor._UpdateServo` as it was: (desired state, assist) after one update."""
    previous = context.get_discrete_state(ex._assist).value()
    impulse_f = previous[6] + float(np.linalg.norm(previous[0:3])) * PHYSICS_TIME_STEP_S
    impulse_t = previous[7] + float(np.linalg.norm(previous[3:6])) * PHYSICS_TIME_STEP_S
    command = context.get_discrete_state(ex._command).value()
    n = 4 * g1.NUM_JOINTS
    elapsed = context.get_time() - command[-1]
    x = ex.plant_state_input.Eval(context)
    state = ex._adapter.from_vectors(x[: ex._nq], x[ex._nq :])
    targets = joint_servo_targets(command[:n], elapsed, state.joint_positions, ex.gains)
    desired = np.concatenate([targets, command[2 * g1.NUM_JOINTS : 3 * g1.NUM_JOINTS]])
    torso = ex.body_poses_input.Eval(context)[int(ex._torso)].translation()
    force, torque, couple, yaw = _reference_pelvis_wrench(
        command[n : n + 13],
        elapsed,
        state.base_position,
        state.base_quaternion,
        state.base_linear_velocity,
        state.base_angular_velocity,
        torso,
        ex.gains,
    )
    return desired, np.concatenate([force, torque, [impulse_f, impulse_t], couple, yaw])


@pytest.mark.parametrize("t", [0.3, 0.61, 1.0])
def test_servo_and_wrench_equal_the_reference(loop, t):
    loop, simulator = loop
    simulator.AdvanceTo(t)
    ex = loop.diagram.GetSubsystemByName("assisted_executor")
    context = ex.GetMyContextFromRoot(simulator.get_context())
    assert context.get_discrete_state(ex._started).value()[0] > 0.5
    updated = context.get_discrete_state().Clone()
    ex._UpdateServo(context, updated)
    desired, assist = _reference_servo(ex, context)
    np.testing.assert_allclose(updated.get_vector(int(ex._desired)).value(), desired, rtol=0, atol=1e-9)
    np.testing.assert_allclose(updated.get_vector(int(ex._assist)).value(), assist, rtol=0, atol=1e-9)
    assert np.linalg.norm(assist[0:3]) > 0.0  # the assist acts: the comparison is not of zeros

    out = ex.pelvis_wrench_output.Allocate()
    ex._CalcWrench(context, out)
    pelvis, torso = out.get_value()
    a = context.get_discrete_state(ex._assist).value()
    assert pelvis.body_index == ex._pelvis and torso.body_index == ex._torso
    np.testing.assert_array_equal(pelvis.p_BoBq_B, np.zeros(3))
    np.testing.assert_array_equal(torso.p_BoBq_B, np.zeros(3))
    np.testing.assert_array_equal(pelvis.F_Bq_W.rotational(), a[11:14])
    np.testing.assert_array_equal(pelvis.F_Bq_W.translational(), a[0:3] - a[8:11])
    np.testing.assert_array_equal(torso.F_Bq_W.rotational(), np.zeros(3))
    np.testing.assert_array_equal(torso.F_Bq_W.translational(), a[8:11])
