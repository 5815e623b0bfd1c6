"""PolicyExecutor with a random-weight ONNX policy in the physical closed loop: contract, hold, history, reset."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from oc_drake.actions import active_object_pose, joint_targets
from oc_drake.observation import FRAME_OBS_SIZE, HISTORY, frame_observation
from oc_drake.planning.scenarios import random_scenario
from oc_drake.policy.model import random_checkpoint
from oc_drake.systems.closed_loop import build_policy_loop
from oc_drake.tasks.stages import single_skill_task


@pytest.fixture(scope="module")
def loop(tmp_path_factory):
    checkpoint = random_checkpoint(tmp_path_factory.mktemp("policy") / "random.onnx")
    scene, goal = random_scenario("carry-box", 1)
    built = build_policy_loop(scene, single_skill_task(goal), checkpoint=checkpoint)
    simulator = Simulator(built.diagram)
    built.scene.set_initial_state(built.scene.plant.GetMyContextFromRoot(simulator.get_mutable_context()))
    return built, simulator, checkpoint


def test_port_sizes(loop):
    # Names, order, feedthrough, hold and reset: tests/systems/test_conformance.py.
    built, _, _ = loop
    ex = built.executor
    assert ex.desired_state_output.size() == 58 and ex.action_output.size() == 29 and ex.contact_flow_input.size() == 539


def test_the_executor_runs_the_file_in_onnxruntime_and_refuses_a_mismatched_one(loop, tmp_path):
    # Export against torch and every bad file: tests/policy/test_policy_file.py.
    import dataclasses

    from oc_drake.errors import InvalidPolicyError
    from oc_drake.policy.metadata import executor_metadata
    from oc_drake.policy.onnx_policy import OnnxPolicy, load_policy

    built, _, checkpoint = loop
    assert isinstance(built.executor._policy, OnnxPolicy) and built.executor._policy.path == checkpoint
    scene, goal = random_scenario("carry-box", 1)
    residual = dataclasses.replace(executor_metadata(), action_mode="residual")
    policy = load_policy(checkpoint)
    with pytest.raises(InvalidPolicyError, match=r"^metadata\.action_mode: expected 'absolute', found 'residual'$"):
        build_policy_loop(
            scene, single_skill_task(goal), checkpoint=OnnxPolicy(session=policy._session, metadata=residual, path=checkpoint)
        )
    with pytest.raises(InvalidPolicyError, match="absent.onnx': no such file"):
        build_policy_loop(scene, single_skill_task(goal), checkpoint=tmp_path / "absent.onnx")


def test_runs_2s_holds_at_50hz_shifts_history_and_resets_exactly(loop):
    built, simulator, _ = loop
    initial = simulator.get_context().Clone()
    runs = []
    for _ in range(2):
        simulator.get_mutable_context().SetTimeStateAndParametersFrom(initial)
        simulator.Initialize()
        ctx = built.executor.GetMyContextFromRoot(simulator.get_context())
        targets, histories, times = [], [], []
        t = 0.0
        while t < 2.0 - 1e-9:
            t = round(t + 0.005, 6)
            simulator.AdvanceTo(t)
            times.append(t)
            targets.append(built.executor.desired_state_output.Eval(ctx).copy())
            histories.append(built.executor.history(ctx))
        runs.append(np.array(targets))
        targets_a = np.array(targets)
        changed = np.flatnonzero(np.any(np.diff(targets_a, axis=0) != 0, axis=1)) + 1
        assert len(changed) > 50  # a random policy moves the targets nearly every tick
        for i in changed:  # a change needs a 20 ms tick in [t[i-1], t[i]) (Drake runs the tick's update as the next step starts)
            first_tick = np.ceil(times[i - 1] / 0.02 - 1e-9) * 0.02
            assert first_tick < times[i] - 1e-9, times[i]
        # Between ticks k and k+1 the history shifts by one frame: slot 1 is the old slot 0.
        h0, h1 = histories[3], histories[7]  # t = 0.02 and 0.04 (after the updates at those ticks)
        assert h0.shape == (HISTORY, FRAME_OBS_SIZE)
        np.testing.assert_array_equal(h1[1], h0[0])
        np.testing.assert_array_equal(h1[2:], h0[1:-1])
    np.testing.assert_array_equal(runs[0], runs[1])


def test_the_update_is_the_action_mapping_and_the_observation_core(loop):
    built, simulator, _ = loop
    simulator.AdvanceTo(simulator.get_context().get_time() + 0.1)  # past the first tick, wherever the earlier tests left it
    ex = built.executor
    context = ex.GetMyContextFromRoot(simulator.get_context())
    updated = context.get_discrete_state().Clone()
    ex._Update(context, updated)
    robot = ex.robot_input.Eval(context)
    obj = active_object_pose(ex.objects_input.Eval(context), ex._active, ex._half)
    assert float(obj.present) == 1.0  # the carried box is in the observation: its path is compared too
    last = context.get_discrete_state(ex._action).value()
    frame = frame_observation(robot.state, robot.bodies, obj, last)
    history = updated.get_vector(int(ex._history)).value().reshape(HISTORY, FRAME_OBS_SIZE)
    np.testing.assert_array_equal(history[0], frame)
    action = updated.get_vector(int(ex._action)).value()
    assert np.abs(action).max() > 0.0
    desired = updated.get_vector(int(ex._desired)).value()
    np.testing.assert_array_equal(desired[:29], joint_targets(action, "absolute"))
    np.testing.assert_array_equal(desired[29:], np.zeros(29))
