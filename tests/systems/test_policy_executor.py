"""PolicyExecutor in the physical closed loop: a random-weight absolute policy (contract, hold, history, reset) and
residual policies (the reference and feedforward of the plan's frame, the observation's extra block)."""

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


def _updated(ex, context):
    """The discrete values the executor's tick update (an unrestricted update) writes from ``context``, in a copy."""
    scratch = ex.CreateDefaultContext()
    scratch.SetTimeStateAndParametersFrom(context)
    ex._Update(context, scratch.get_mutable_state())
    return scratch.get_discrete_state()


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
    assert ex.desired_state_output.size() == 58 and ex.action_output.size() == 29
    assert ex.action_mode == "absolute"
    assert built.assist is None  # assist_scale 0: nothing added
    assert not any(type(s).__name__ == "PelvisAssist" for s in built.diagram.GetSystems())


def test_the_executor_runs_the_file_in_onnxruntime_and_refuses_a_mismatched_one(loop, tmp_path):
    # Export against torch and every bad file: tests/policy/test_policy_file.py.
    import dataclasses

    from oc_drake.errors import InvalidPolicyError
    from oc_drake.policy.metadata import executor_metadata
    from oc_drake.policy.onnx_policy import OnnxPolicy, load_policy

    built, _, checkpoint = loop
    assert isinstance(built.executor._policy, OnnxPolicy) and built.executor._policy.path == checkpoint
    scene, goal = random_scenario("carry-box", 1)
    residual = dataclasses.replace(executor_metadata(), action_mode="residual")  # residual, but the absolute layout
    policy = load_policy(checkpoint)
    with pytest.raises(InvalidPolicyError, match=r"^metadata\.input_size: expected 1548, found 1229$"):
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
    updated = _updated(ex, context)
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
    # The flow is the plan's at the tick, in the torso-yaw frame of the robot now: the torso's target
    # 0 and 50 ticks ahead, by hand (the heading from atan2, the target moved to the torso and turned back).
    plan = ex.plan_input.Eval(context)
    p_T, R_T = robot.bodies.torso
    yaw = np.arctan2(R_T[1, 0], R_T[0, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    to_yaw = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    k = plan.frame(round(context.get_time() / 0.02))
    last = plan.reference.num_frames - 1
    assert 0 <= k < last - 50  # the plan runs on past the last offset: no clamping at either end
    flow = ex.observation(context)[:539].reshape(11, 49)
    for row, ahead in ((0, 0), (10, 50)):
        expected = to_yaw @ (plan.reference.body_positions[k + ahead, 0] - p_T)
        np.testing.assert_allclose(flow[row, :3], expected, rtol=0, atol=1e-12)
    assert np.abs(flow[10, :3] - flow[0, :3]).max() > 1e-3  # the plan moves the torso: the offsets are told apart


# ---- residual actions ------------------------------------------------------------------------------


def _linear_policy(path, weight: np.ndarray, mode: str = "residual"):
    """A policy file computing ``action = weight @ observation`` (no bias), in ``mode``'s layout."""
    import torch

    from oc_drake.policy.metadata import executor_metadata
    from oc_drake.policy.model import export_onnx

    metadata = executor_metadata(mode)
    module = torch.nn.Linear(metadata.input_size, 29, bias=False)
    with torch.no_grad():
        module.weight.copy_(torch.as_tensor(weight, dtype=torch.float32))
    return export_onnx(module, path, metadata)


RESIDUAL_SIZE = 1229 + 319
AHEAD = 50
"""The last flow offset: the policy below copies the reference's joints this many ticks ahead."""


@pytest.fixture(scope="module")
def ahead_policy(tmp_path_factory):
    """A residual policy whose action is the extra block's last offset: the reference's joints 50 ticks ahead, minus nominal."""
    w = np.zeros((29, RESIDUAL_SIZE))
    w[np.arange(29), 1229 + 10 * 29 + np.arange(29)] = 1.0
    return _linear_policy(tmp_path_factory.mktemp("residual") / "ahead.onnx", w)


def test_a_residual_file_is_loaded_from_its_path_and_refused_in_the_absolute_layout(ahead_policy, tmp_path):
    from oc_drake.errors import InvalidPolicyError
    from oc_drake.systems.policy_executor import load_executor_policy

    policy = load_executor_policy(ahead_policy)
    assert policy.metadata.action_mode == "residual" and policy.metadata.input_size == RESIDUAL_SIZE
    assert policy.metadata.observation_blocks[-1] == ("residual.reference_joint_positions", 319)
    absolute = load_executor_policy(_linear_policy(tmp_path / "absolute.onnx", np.zeros((29, 1229)), "absolute"))
    assert absolute.metadata.action_mode == "absolute"
    # A residual file of the absolute layout: refused for the residual layout's size.
    import onnx

    from oc_drake.policy.metadata import METADATA_KEY, executor_metadata

    model = onnx.load(str(tmp_path / "absolute.onnx"))
    entry = next(p for p in model.metadata_props if p.key == METADATA_KEY)
    import dataclasses

    entry.value = dataclasses.replace(executor_metadata(), action_mode="residual").to_json()
    bad = tmp_path / "mislabelled.onnx"
    bad.write_bytes(model.SerializeToString())
    with pytest.raises(InvalidPolicyError, match=r"mislabelled.onnx': metadata\.input_size: expected 1548, found 1229$"):
        load_executor_policy(bad)


def test_a_residual_policy_tracks_the_frame_of_the_tick_with_the_envs_feedforward_and_reads_the_reference_ahead(
    ahead_policy,
):
    from oc_drake.assist import AssistedController
    from oc_drake.models import g1
    from train.env.episodes import ReferenceTrack

    scene, goal = random_scenario("carry-box", 1)
    built = build_policy_loop(scene, single_skill_task(goal), checkpoint=ahead_policy)
    ex = built.executor
    assert ex.action_mode == "residual"
    simulator = Simulator(built.diagram)
    built.scene.set_initial_state(built.scene.plant.GetMyContextFromRoot(simulator.get_mutable_context()))
    simulator.AdvanceTo(0.1)
    plan = built.cf_gen.plan_output.Eval(built.cf_gen.GetMyContextFromRoot(simulator.get_context()))
    ref = plan.reference
    # A tick inside the lift (the hands hold the box: the feedforward carries the grip), then the last tick.
    lift = int(np.flatnonzero(ref.phase == ref.phase_names.index("lift"))[0]) + 3
    masses = {o.name: o.mass for o in scene.movable_objects}
    frictions = {o.name: o.mu for o in scene.movable_objects}
    half = {o.name: o.half_extents for o in scene.movable_objects}
    track = ReferenceTrack.of(
        ref, AssistedController(masses, frictions, half_extents=half)
    )  # the training env's per-frame feedforward
    bare = ReferenceTrack.of(ref, AssistedController({}, {})).feedforward
    assert np.abs(track.feedforward[lift] - bare[lift]).max() > 0.5  # the grip is in it
    nominal = g1.NOMINAL_POSES[g1.DEFAULT_POSE]
    last = ref.num_frames - 1
    for frame in (lift, last - 10, last + 30):
        root = simulator.get_context().Clone()
        root.SetTime((plan.start_tick + frame) * 0.02)
        ctx = ex.GetMyContextFromRoot(root)
        updated = _updated(ex, ctx)
        action = updated.get_vector(int(ex._action)).value()
        ahead = ref.joint_positions[min(frame + AHEAD, last)]  # held at the reference's end, as the flow is
        np.testing.assert_allclose(action, ahead - nominal, rtol=0, atol=1e-6)  # float32 inside the graph
        k = min(frame, last)
        expected = ref.joint_positions[k] + track.feedforward[k] / g1.KP + g1.ACTION_SCALE * action
        desired = updated.get_vector(int(ex._desired)).value()
        np.testing.assert_allclose(desired[:29], expected, rtol=1e-14, atol=1e-14)
        np.testing.assert_array_equal(desired[29:], np.zeros(29))


def test_a_zero_residual_policy_with_the_full_scaled_assist_stands_like_the_assisted_executor(tmp_path):
    from oc_drake.tasks.locomotion import locomotion_scenario
    from oc_drake.tasks.stages import robot_upright

    zero = _linear_policy(tmp_path / "zero.onnx", np.zeros((29, RESIDUAL_SIZE)))
    scene, task = locomotion_scenario("stand", 0, duration_s=1.0)
    built = build_policy_loop(scene, task, checkpoint=zero, assist_scale=1.0)
    assert built.assist is not None and built.assist.scale == 1.0
    simulator = Simulator(built.diagram)
    built.scene.set_initial_state(built.scene.plant.GetMyContextFromRoot(simulator.get_mutable_context()))
    simulator.AdvanceTo(1.0)
    root = simulator.get_context()
    robot = built.cf_gen.robot_input.Eval(built.cf_gen.GetMyContextFromRoot(root)).state
    assert robot_upright(robot)
    # Zero actions: the targets are the assisted executor's 50 Hz targets (the held pose plus tau / kp).
    from oc_drake.assist import AssistedController

    plan = built.cf_gen.plan_output.Eval(built.cf_gen.GetMyContextFromRoot(root))
    desired = built.executor.desired_state_output.Eval(built.executor.GetMyContextFromRoot(root))
    assisted = AssistedController({}, {})(plan.reference, plan.frame(round(root.get_time() / 0.02))).joint_targets
    np.testing.assert_allclose(desired[:29], assisted, rtol=0, atol=1e-12)
    assert np.abs(assisted - scene.robot.joint_vector()).max() > 1e-3  # the feedforward is not nothing
    force, torque = built.assist.impulses(built.assist.GetMyContextFromRoot(root))
    assert force > 0.0 and torque >= 0.0


@pytest.mark.parametrize("scale", [0.5, 0.25])
def test_the_scaled_assist_is_that_fraction_of_the_full_one_at_the_same_state(scale, tmp_path_factory):
    from oc_drake.tasks.locomotion import locomotion_scenario

    zero = _linear_policy(tmp_path_factory.mktemp("zero") / "zero.onnx", np.zeros((29, RESIDUAL_SIZE)))
    scene, task = locomotion_scenario("walk-to", 2)
    outputs = []
    for s in (1.0, scale):
        built = build_policy_loop(scene, task, checkpoint=zero, assist_scale=s)
        simulator = Simulator(built.diagram)
        built.scene.set_initial_state(built.scene.plant.GetMyContextFromRoot(simulator.get_mutable_context()))
        # The first wrench is made at t = 5 ms from the state there, which no wrench has touched yet.
        simulator.AdvanceTo(0.006)
        outputs.append(built.assist.assist(built.assist.GetMyContextFromRoot(simulator.get_context())))
    full, part = outputs
    assert np.linalg.norm(full.force) > 1.0  # the plan turns or walks from the start: the assist pulls
    for name in ("force", "torque", "couple_force", "yaw_torque"):
        np.testing.assert_array_equal(getattr(part, name), scale * getattr(full, name))
