"""The training env against the Drake diagram: the same state gives the same observation, the same action the same PD
targets, and a new action first moves a joint at the same physics step in both.

The Drake side is the real policy loop (`build_policy_loop`): CF-Gen's plan and the `PolicyExecutor` (which samples
the contact flow itself) with a policy file. The env gets the same plan (its reference), tick, robot state and box pose.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator

from oc_drake.adapters import DrakeRobotAdapter
from oc_drake.contact_flow import FLOW_SIZE
from oc_drake.models import g1
from oc_drake.models.mujoco_builder import build_mujoco_model
from oc_drake.observation import FRAME_OBS_SIZE, ObservationSpec
from oc_drake.planning.scenarios import random_scenario
from oc_drake.policy.metadata import executor_metadata
from oc_drake.policy.model import random_checkpoint
from oc_drake.policy.onnx_policy import OnnxPolicy
from oc_drake.spatial import axis_angle_to_rotation, quat_multiply, rotation_to_quat, yaw_quaternion
from oc_drake.state import RobotState
from oc_drake.systems.closed_loop import build_policy_loop
from oc_drake.tasks.stages import single_skill_task
from oc_drake.timing import CONTROL_PERIOD_S, PHYSICS_TIME_STEP_S
from train.env.backend import CpuBackend
from train.env.env import EnvConfig, TrackingEnv
from train.env.episodes import Episode, ReferenceTrack, StandSource


@pytest.fixture(scope="module")
def scenario():
    return random_scenario("carry-box", 1)


@pytest.fixture(scope="module")
def loop(scenario, tmp_path_factory):
    scene, goal = scenario
    checkpoint = random_checkpoint(tmp_path_factory.mktemp("policy") / "random.onnx")
    built = build_policy_loop(scene, single_skill_task(goal), checkpoint=checkpoint)
    simulator = Simulator(built.diagram)
    root = simulator.get_mutable_context()
    built.scene.set_initial_state(built.scene.plant.GetMyMutableContextFromRoot(root))
    simulator.Initialize()  # CF-Gen's first plan (an initialization event)
    return built, simulator


@pytest.fixture(scope="module")
def mscene(scenario):
    return build_mujoco_model(scenario[0])


class _OneEpisode:
    """An episode source that always gives the same episode."""

    def __init__(self, episode: Episode) -> None:
        self._episode = episode

    def episode(self, world: int, rng: np.random.Generator) -> Episode:
        return self._episode


def _random_state(rng: np.random.Generator) -> tuple[RobotState, np.ndarray]:
    """A robot off every special case (joints within limits, moving, base tilted and turned) and a tilted box pose."""
    lower, upper = g1.joint_limits()
    margin = 0.1 * (upper - lower)
    heading = float(rng.uniform(-math.pi, math.pi))
    tilt = rotation_to_quat(axis_angle_to_rotation([math.cos(heading), math.sin(heading), 0.0], float(rng.uniform(0.2, 0.4))))
    state = RobotState(
        base_position=np.array([*rng.uniform(-0.5, 0.5, 2), rng.uniform(0.7, 0.78)]),
        base_quaternion=quat_multiply(yaw_quaternion(float(rng.uniform(-math.pi, math.pi))), tilt),
        base_linear_velocity=rng.normal(0.0, 0.3, 3),
        base_angular_velocity=rng.normal(0.0, 0.5, 3),
        joint_positions=rng.uniform(lower + margin, upper - margin),
        joint_velocities=rng.normal(0.0, 0.5, g1.NUM_JOINTS),
    )
    box_q = quat_multiply(
        yaw_quaternion(float(rng.uniform(-math.pi, math.pi))), rotation_to_quat(axis_angle_to_rotation([1.0, 0, 0], 0.2))
    )
    box = np.array([*rng.uniform(0.5, 1.0, 2), rng.uniform(0.2, 0.5), *box_q])
    return state, box


def _drake_tick(built, simulator, state: RobotState, box: np.ndarray, tick: int):
    """Place the state in the diagram at ``tick``; the executor's observation and its update at that tick."""
    root = simulator.get_mutable_context()
    plant = built.scene.plant
    plant_context = plant.GetMyMutableContextFromRoot(root)
    DrakeRobotAdapter(plant, built.scene.robot).set_state(plant_context, state)
    plant.SetFreeBodyPose(plant_context, built.scene.objects["box"], RigidTransform(Quaternion(box[3:]), box[:3]))
    root.SetTime(tick * CONTROL_PERIOD_S)
    ex = built.executor
    ex_context = ex.GetMyMutableContextFromRoot(root)
    observation = ex.observation(ex_context)
    updated = ex.CreateDefaultContext()
    updated.SetTimeStateAndParametersFrom(ex_context)
    ex._Update(ex_context, updated.get_mutable_state())  # the tick's (unrestricted) update, into a copy
    update = updated.get_discrete_state()
    history = update.get_vector(int(ex._history)).value().copy()
    # the update stores the history it observed (a residual or balanced observation has the reference's joints after it)
    np.testing.assert_array_equal(observation[FLOW_SIZE : FLOW_SIZE + history.size], history)
    action = update.get_vector(int(ex._action)).value().copy()
    desired = update.get_vector(int(ex._desired)).value().copy()
    return observation[:FLOW_SIZE], history, action, desired


def _env_at(mscene, scene, plan, state, box, tick, record=None):
    reference = plan.reference
    episode = Episode(
        robot=state,
        object_poses=box[None],
        reference=reference,
        start_frame=plan.frame(tick),
        track=ReferenceTrack.kinematic(reference),
        active_object=0,
        object_reference=reference.object_poses[:, reference.object_names.index("box")].copy(),
        half_extents=np.array([scene.object("box").half_extents]),
    )

    def reward(step):
        if record is not None:
            record.append(step)
        return np.zeros(1)

    env = TrackingEnv(CpuBackend([mscene], threads=0), _OneEpisode(episode), EnvConfig(), reward=reward)
    env.reset()
    return env


def _plan(built, simulator):
    context = built.cf_gen.GetMyContextFromRoot(simulator.get_context())
    return context.get_abstract_state(int(built.cf_gen._plan_index)).get_value()


@pytest.mark.parametrize("seed, tick", [(0, 37), (1, 120)])
def test_the_same_state_gives_the_same_policy_observation(loop, mscene, scenario, seed, tick):
    built, simulator = loop
    state, box = _random_state(np.random.default_rng(seed))
    plan = _plan(built, simulator)
    assert plan.frame(tick) < plan.reference.num_frames - 60  # a real look-ahead, not the held last frame
    flow, history, _, _ = _drake_tick(built, simulator, state, box, tick)
    env = _env_at(mscene, scenario[0], plan, state, box, tick)
    observed = env.observation_arrays()["policy"][0]
    spec = ObservationSpec()
    np.testing.assert_allclose(observed[:FLOW_SIZE], flow, rtol=0, atol=1e-6)
    np.testing.assert_allclose(observed[FLOW_SIZE:], history, rtol=0, atol=1e-6)
    # the comparison covers what a state makes: the box in the observation, velocities, a tilted gravity
    assert np.abs(observed[spec.block("history[0].object_corners").slice]).min() > 1e-3
    assert np.abs(observed[spec.block("history[0].joint_velocities").slice]).max() > 0.1
    assert abs(observed[spec.block("history[0].gravity").slice][2] + 1.0) > 1e-2
    # measured: 4e-16 (the same cores; Drake's and the numpy FK agree to rounding)
    assert np.abs(observed - np.concatenate([flow, history])).max() < 1e-12


def test_the_same_action_gives_the_same_pd_targets_and_torques(loop, mscene, scenario):
    import mujoco

    built, simulator = loop
    state, box = _random_state(np.random.default_rng(2))
    plan = _plan(built, simulator)
    _, _, action, desired = _drake_tick(built, simulator, state, box, 50)
    assert np.abs(action).max() > 0.05  # the random policy's action, not zeros
    steps: list = []
    env = _env_at(mscene, scenario[0], plan, state, box, 50, record=steps)
    env.step(torch.as_tensor(action[None], dtype=torch.float32))  # the ONNX action is float32: no rounding
    np.testing.assert_array_equal(steps[0].joint_targets[0], desired[:29])
    np.testing.assert_array_equal(desired[29:], 0.0)
    # MuJoCo's position actuators at those targets give Drake's PD law with the plant's own gains and effort limits
    m = mscene.model
    d = mujoco.MjData(m)
    layout = env.backend.layout
    env._adapter.to_vectors(state, d.qpos, d.qvel)
    d.ctrl[layout.actuator_of_joint] = desired[:29]
    mujoco.mj_forward(m, d)
    actuators = built.scene.actuators
    kp = np.array([a.get_controller_gains().p for a in actuators])
    kd = np.array([a.get_controller_gains().d for a in actuators])
    effort = np.array([a.effort_limit() for a in actuators])
    drake_pd = np.clip(
        kp * (desired[:29] - state.joint_positions) + kd * (desired[29:] - state.joint_velocities), -effort, effort
    )
    np.testing.assert_allclose(d.actuator_force[layout.actuator_of_joint], drake_pd, rtol=0, atol=1e-9)
    assert np.count_nonzero(np.abs(drake_pd) >= effort) > 0  # the clamp is exercised too


# ----------------------------------------------------------------------------------------------
# Timing: when a new action first moves a joint

STEP_TICK = 5
"""The tick at which the action steps (t = 0.1 s)."""
JOINT = g1.JOINT_INDEX["left_elbow_joint"]
STEP_ACTION = np.zeros(g1.NUM_JOINTS)
STEP_ACTION[JOINT] = 1.0


class _StepSession:
    """An ONNX Runtime session stand-in: zeros until call ``STEP_TICK`` (the tick's update), then `STEP_ACTION`.

    It keeps every observation it is given (float32, as the policy gets it).
    """

    def __init__(self, step: bool) -> None:
        self.step = step
        self.calls = 0
        self.observations: list[np.ndarray] = []

    def run(self, names, feeds):
        (x,) = feeds.values()
        self.observations.append(np.asarray(x[0], dtype=np.float64))
        out = STEP_ACTION if self.step and self.calls >= STEP_TICK else np.zeros(g1.NUM_JOINTS)
        self.calls += 1
        return [out[None].astype(np.float32)]


def _drake_joint_trace(scenario, step: bool, ticks: int):
    """The joint's position after every physics step of the policy loop (``ticks`` control ticks), and the session.

    Also what the executor's update at each tick k reads: the robot state, the box pose (7) and the
    plan, at t = k * 0.02 before that tick's updates.
    """
    scene, goal = scenario
    session = _StepSession(step)
    policy = OnnxPolicy(session=session, metadata=executor_metadata(), path=Path("step-policy.onnx"))
    built = build_policy_loop(scene, single_skill_task(goal), checkpoint=policy)
    simulator = Simulator(built.diagram)
    root = simulator.get_mutable_context()
    plant = built.scene.plant
    built.scene.set_initial_state(plant.GetMyMutableContextFromRoot(root))
    simulator.Initialize()
    adapter = DrakeRobotAdapter(plant, built.scene.robot)

    def at_tick():
        plant_context = plant.GetMyContextFromRoot(root)
        X = plant.GetFreeBodyPose(plant_context, built.scene.objects["box"])
        box = np.concatenate([X.translation(), X.rotation().ToQuaternion().wxyz()])
        return adapter.robot_state(plant_context), box, _plan(built, simulator)

    trace, inputs = [], [at_tick()]
    steps_per_tick = round(CONTROL_PERIOD_S / PHYSICS_TIME_STEP_S)
    for i in range(1, ticks * steps_per_tick + 1):
        simulator.AdvanceTo(round(i * PHYSICS_TIME_STEP_S, 9))  # the state reached by the plant step that left (i - 1) h
        trace.append(adapter.robot_state(plant.GetMyContextFromRoot(root)).joint_positions[JOINT])
        if i % steps_per_tick == 0:  # at tick i / 4, before its updates (Drake runs them as the next step starts)
            inputs.append(at_tick())
    return np.array(trace), session, inputs[:ticks]


class _RecordingBackend(CpuBackend):
    """`CpuBackend` stepping one physics step per call, keeping the qpos after each."""

    def __init__(self, scenes) -> None:
        super().__init__(scenes, threads=0)
        self.trace: list[np.ndarray] = []

    def step(self, ctrl, substeps, wrench=None, *, first_ctrl=None):
        for s in range(substeps):
            super().step(first_ctrl if s == 0 and first_ctrl is not None else ctrl, 1)
            self.trace.append(self.qpos()[0].copy())


def _env_joint_trace(scenario, mscene, step: bool, ticks: int, latency: int):
    backend = _RecordingBackend([mscene])
    env = TrackingEnv(backend, StandSource(scenario[0]), EnvConfig(action_latency_steps=latency), reward=lambda s: np.zeros(1))
    env.reset()
    for k in range(ticks):
        action = STEP_ACTION if step and k >= STEP_TICK else np.zeros(g1.NUM_JOINTS)
        env.step(torch.as_tensor(action[None], dtype=torch.float32))
    column = env._adapter._q_joint[JOINT]
    return np.array([q[column] for q in backend.trace])


def _first_moved_s(held: np.ndarray, stepped: np.ndarray) -> float:
    """The time (s) of the first state at which the stepped run's joint differs from the held run's (trace[i] is at (i + 1) h)."""
    moved = np.flatnonzero(np.abs(stepped - held) > 1e-12)
    assert len(moved), "the step never moved the joint"
    return round((int(moved[0]) + 1) * PHYSICS_TIME_STEP_S, 9)


def test_a_new_action_first_moves_the_joint_one_physics_step_after_the_tick_in_drake_and_in_the_env(scenario, mscene):
    ticks = STEP_TICK + 3
    tick_s = STEP_TICK * CONTROL_PERIOD_S
    held, _, _ = _drake_joint_trace(scenario, False, ticks)
    stepped, session, _ = _drake_joint_trace(scenario, True, ticks)
    assert session.calls >= ticks
    drake_s = _first_moved_s(held, stepped)
    # Drake: the plant step that leaves the tick still sees the old desired state (the executor's
    # update at that tick and the plant's run together, from the state before the tick); the state
    # after the next plant step is the first to move.
    assert drake_s == pytest.approx(tick_s + 2 * PHYSICS_TIME_STEP_S)
    env_s = _first_moved_s(
        _env_joint_trace(scenario, mscene, False, ticks, 1), _env_joint_trace(scenario, mscene, True, ticks, 1)
    )
    assert env_s == drake_s  # the env copies it (EnvConfig.action_latency_steps = 1, the default)
    # A plain MuJoCo decimation loop would move the joint one physics step (5 ms) earlier than Drake.
    plain_s = _first_moved_s(
        _env_joint_trace(scenario, mscene, False, ticks, 0), _env_joint_trace(scenario, mscene, True, ticks, 0)
    )
    assert plain_s == pytest.approx(drake_s - PHYSICS_TIME_STEP_S)


def test_drake_feeds_the_policy_the_contact_flow_of_its_own_tick_as_the_env_does(scenario, mscene):
    # At tick k the executor's update and the env observe the reference frame k in the torso-yaw
    # frame of the state at tick k (the paper's observation), from tick 0 on. Measured: 3e-8 (the
    # policy's float32 input). The flow of tick k - 1 is 8.7 mm off or more (below); the state one
    # plant step after the tick (what a discrete update of the executor reads) 0.2 to 0.7 mm.
    ticks = 7
    _, session, inputs = _drake_joint_trace(scenario, False, ticks)
    assert session.calls == ticks  # one policy call per tick, the first at tick 0
    frame = slice(FLOW_SIZE, FLOW_SIZE + FRAME_OBS_SIZE)
    flows = []
    for k in (0, 1, 2, 3, 6):
        state, box, plan = inputs[k]
        observed = _env_at(mscene, scenario[0], plan, state, box, k).observation_arrays()["policy"][0]
        drake = session.observations[k]
        np.testing.assert_allclose(drake[:FLOW_SIZE], observed[:FLOW_SIZE], rtol=0, atol=1e-6)  # float32 observation
        # the newest history frame too: the same state at the same tick (the last action is zero in both)
        np.testing.assert_allclose(drake[frame], observed[frame], rtol=0, atol=1e-6)
        flows.append(observed[:FLOW_SIZE])
    # A flow one tick late is far outside the tolerance: tick 0 is a real flow (not the zeros of an
    # empty hold), and consecutive ticks' flows differ (measured 1.0, a contact flag, then 8.7 mm).
    assert np.abs(flows[0]).max() > 0.1
    steps = [np.abs(b - a).max() for a, b in zip(flows[:3], flows[1:4], strict=True)]
    assert min(steps) > 1e-3, steps


# ----------------------------------------------------------------------------------------------
# The balanced action mode: the balance prior from the same state in both


def _random_balanced_policy(path: Path) -> Path:
    from oc_drake.policy.model import export_onnx

    metadata = executor_metadata("balanced")
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        linear = torch.nn.Linear(metadata.input_size, metadata.output_size)
        torch.nn.init.normal_(linear.weight, 0.0, 0.01)
    return export_onnx(linear, path, metadata)


def test_the_balanced_mode_gives_the_same_pd_targets_in_drake_and_in_the_env(scenario, mscene, tmp_path):
    from oc_drake.actions import residual_targets

    scene, goal = scenario
    built = build_policy_loop(scene, single_skill_task(goal), checkpoint=_random_balanced_policy(tmp_path / "balanced.onnx"))
    simulator = Simulator(built.diagram)
    built.scene.set_initial_state(built.scene.plant.GetMyMutableContextFromRoot(simulator.get_mutable_context()))
    simulator.Initialize()
    assert built.executor.action_mode == "balanced"
    state, box = _random_state(np.random.default_rng(4))
    plan = _plan(built, simulator)
    tick = 50
    _, _, action, desired = _drake_tick(built, simulator, state, box, tick)
    reference = plan.reference
    k = plan.frame(tick)
    track = ReferenceTrack.of(reference, built.executor._controller)
    episode = Episode(
        robot=state,
        object_poses=box[None],
        reference=reference,
        start_frame=k,
        track=track,
        active_object=0,
        object_reference=reference.object_poses[:, reference.object_names.index("box")].copy(),
        half_extents=np.array([scene.object("box").half_extents]),
    )
    steps: list = []

    def reward(step):
        steps.append(step)
        return np.zeros(1)

    env = TrackingEnv(CpuBackend([mscene], threads=0), _OneEpisode(episode), EnvConfig(action_mode="balanced"), reward=reward)
    env.reset()
    env.step(torch.as_tensor(action[None], dtype=torch.float32))
    np.testing.assert_allclose(steps[0].joint_targets[0], desired[:29], rtol=0, atol=1e-9)
    # The prior is in it: the targets are not the residual mode's (the random state is far off the reference).
    residual = residual_targets(action, reference.joint_positions[k], track.feedforward[k])
    assert np.abs(desired[:29] - residual).max() > 1e-2
