"""`train.env.env.TrackingEnv`: shapes, determinism, observations against an independent path, resets, terminations."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import torch

from oc_drake.adapters import MujocoRobotAdapter, mujoco_object_state
from oc_drake.assist import AssistedController
from oc_drake.contact_flow import sample_contact_flow
from oc_drake.models import g1
from oc_drake.models.mujoco_builder import build_mujoco_model
from oc_drake.models.scene import default_scene
from oc_drake.observation import ObjectPose, critic_extras, frame_observation, initial_history, push_history, residual_extras
from oc_drake.state import BodyPoses
from train.env.amp import AMP_FRAME_SIZE
from train.env.backend import CpuBackend
from train.env.env import EnvConfig, StepData, TrackingEnv
from train.env.episodes import Episode, StandSource
from train.randomization import RandomizationConfig, UniformRange


@pytest.fixture(scope="module")
def spec():
    return default_scene()


@pytest.fixture(scope="module")
def mscene(spec):
    return build_mujoco_model(spec)


def _env(spec, mscene, n=3, **config):
    reward = config.pop("reward", None)
    duration = config.pop("duration_s", 20.0)
    kwargs = {"reward": reward} if reward is not None else {}
    return TrackingEnv(CpuBackend([mscene] * n, threads=2), StandSource(spec, duration_s=duration), EnvConfig(**config), **kwargs)


def test_shapes_and_types(spec, mscene):
    env = _env(spec, mscene, n=3)
    obs = env.reset()
    assert obs["policy"].shape == (3, 1229) and obs["critic"].shape == (3, 1241)
    assert obs["policy"].dtype == torch.float32 and obs["policy"].device.type == "cpu"
    assert env.spec.policy_size == 1229 and env.spec.critic_size == 1241
    obs, rewards, dones, extras = env.step(torch.zeros(3, 29))
    assert rewards.shape == (3,) and rewards.dtype == torch.float32
    assert dones.shape == (3,) and dones.dtype == torch.bool
    assert extras["time_outs"].shape == (3,) and extras["time_outs"].dtype == torch.bool
    assert extras["amp_obs"].shape == (3, 10 * AMP_FRAME_SIZE) and AMP_FRAME_SIZE == 41
    torch.testing.assert_close(obs["critic"][:, :1229], obs["policy"])
    assert env.get_observations() is obs
    assert int(env.episode_length_buf[0]) == 1
    with pytest.raises(ValueError, match="actions"):
        env.step(torch.zeros(3, 28))
    with pytest.raises(ValueError, match="action_mode"):
        EnvConfig(action_mode="delta")


def _independent(mscene, qpos, qvel, reference, tick, last_action, half_extents):
    """The observation's parts from MuJoCo's own kinematics (mj_forward) and the adapter, one world."""
    m = mscene.model
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = qpos, qvel
    mujoco.mj_forward(m, d)
    state = MujocoRobotAdapter(m).robot_state(d)
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in g1.TRACKED_BODIES]
    bodies = BodyPoses(d.xpos[ids].copy(), d.xmat[ids].reshape(-1, 3, 3).copy())
    box = mujoco_object_state(m, d, "box")
    obj = ObjectPose(box.position, box.quaternion, np.asarray(half_extents), np.array(1.0))
    frame = frame_observation(state, bodies, obj, last_action)
    flow = sample_contact_flow(reference, tick, bodies.torso).as_vector()
    return d, state, bodies, frame, flow


@pytest.mark.parametrize("mode", ["absolute", "residual"])
def test_observation_equals_the_cores_on_mujocos_state(spec, mscene, mode):
    env = _env(spec, mscene, n=2, action_mode=mode)
    obs = env.reset()
    reference = StandSource(spec).episode(0, np.random.default_rng(0)).reference
    half = spec.object("box").half_extents
    rng = np.random.default_rng(5)
    history = None
    last = np.zeros((2, 29))
    pelvis = mujoco.mj_name2id(mscene.model, mujoco.mjtObj.mjOBJ_BODY, "pelvis")
    for tick in range(0, 12):
        if tick > 0:
            action = rng.normal(0.0, 0.3, (2, 29))
            obs, _, dones, extras = env.step(torch.as_tensor(action, dtype=torch.float32))
            assert not dones.any()
            last = action.astype(np.float32).astype(np.float64)
        for i in range(2):
            d, state, bodies, frame, flow = _independent(
                mscene, env.backend.qpos()[i], env.backend.qvel()[i], reference, tick, last[i], half
            )
            h = initial_history(frame) if history is None or tick == 0 else push_history(history[i], frame)
            if history is None:
                history = np.zeros((2,) + h.shape)
            history[i] = h
            expected = np.concatenate([flow, h.ravel()])
            if mode == "residual":  # the reference's joints at the flow offsets follow, from the whole reference
                expected = np.concatenate([expected, residual_extras(reference.joint_positions, tick)])
            np.testing.assert_allclose(obs["policy"][i].numpy(), expected, rtol=1e-5, atol=1e-5)
            n = len(expected)
            np.testing.assert_allclose(obs["critic"][i, n:].numpy(), critic_extras(state, bodies, flow), rtol=1e-5, atol=1e-5)
            if tick > 0:
                # AMP's newest frame, from MuJoCo's kinematics directly
                amp = extras["amp_obs"][i, :41].numpy()
                R_T = bodies.rotations[0]
                yaw = math.atan2(R_T[1, 0], R_T[0, 0])
                c, s = math.cos(yaw), math.sin(yaw)
                rel = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]]) @ (d.xpos[-1] - bodies.positions[0])
                R_B = d.xmat[pelvis].reshape(3, 3)
                expected_amp = np.concatenate(
                    [[d.xpos[pelvis][2]], state.joint_positions, R_B.T @ [0.0, 0.0, -1.0], rel, env.backend.contacts()[i], [0.0]]
                )
                np.testing.assert_allclose(amp, expected_amp, rtol=1e-5, atol=1e-5)
    assert np.abs(obs["policy"][:, 539 + 138 * 4 : 539 + 138 * 5].numpy()).max() > 0  # the oldest slot holds real frames


def _same_seed_twice(make_env, n: int) -> TrackingEnv:
    """Two envs from ``make_env()`` with one seed, 100 steps of the same random actions: every output equal, bit for bit."""
    runs = []
    for _ in range(2):
        env = make_env()
        gen = torch.Generator().manual_seed(7)
        obs = env.reset()
        out = [obs["policy"].clone()]
        resets = 0
        for _ in range(100):
            obs, rew, dones, extras = env.step(torch.randn(n, 29, generator=gen))
            out += [obs["policy"].clone(), obs["critic"].clone(), rew.clone(), extras["amp_obs"].clone()]
            out.append(torch.tensor([v for k, v in sorted(extras["log"].items())]))
            resets += int(dones.sum())
        runs.append((out, resets, env))
    assert runs[0][1] > 0  # falls or time-outs: resets happened
    assert runs[0][1] == runs[1][1]
    for a, b in zip(runs[0][0], runs[1][0], strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    return runs[0][2]


@pytest.mark.parametrize(
    "config",
    [{"action_mode": "absolute"}, {"action_mode": "residual", "assist": True, "initial_assist_scale": 0.5, "duration_s": 0.5}],
)
def test_same_seed_same_observations_and_rewards(spec, mscene, config):
    def reward(step: StepData) -> np.ndarray:
        return -np.linalg.norm(step.bodies.positions[:, 0] - step.reference_frame[:, :3], axis=-1) - 1e-3 * (
            step.actuator_force**2
        ).sum(-1)

    _same_seed_twice(lambda: _env(spec, mscene, n=4, reward=reward, **config), 4)


def test_same_seed_same_run_with_the_paper_reward_randomization_and_a_library(small_library):
    from train.env.domain import PaperRandomization
    from train.env.sources import LibrarySource, library_structures

    (template, _), *_ = library_structures(small_library)  # the carry-box plans without a table

    def make():
        source = LibrarySource(small_library, template)
        randomization = PaperRandomization(4, RandomizationConfig(push_interval_s=UniformRange(0.3, 0.6)))
        return TrackingEnv(CpuBackend([template] * 4, threads=2), source, EnvConfig(seed=11), randomization=randomization)

    env = _same_seed_twice(make, 4)
    assert env.randomization.pushes > 0  # the pushes were part of it
    assert len({env.backend.world_scene(w).scene.name for w in range(4)}) > 1  # and the library's scenes


def test_same_seed_same_run_with_clips_and_the_assist(clip_dir):
    from train.env.domain import PaperRandomization
    from train.env.sources import ClipSource

    clips = sorted(clip_dir.glob("*walk*.npz"))[:3]

    def make():
        source = ClipSource(clips, feedforward=False)
        return TrackingEnv(
            CpuBackend([source.prepared] * 3, threads=2),
            source,
            EnvConfig(seed=4, assist=True, initial_assist_scale=0.7),
            randomization=PaperRandomization(3),
        )

    env = _same_seed_twice(make, 3)
    assert env.assist_scale.tolist() == [0.7] * 3


def test_residual_targets_at_zero_action_are_the_assisted_controllers(spec, mscene):
    seen = []

    def reward(step: StepData) -> np.ndarray:
        seen.append(step.joint_targets.copy())
        return np.zeros(len(step.action))

    env = _env(spec, mscene, n=2, action_mode="residual", reward=reward)
    env.reset()
    env.step(torch.zeros(2, 29))
    reference = StandSource(spec).episode(0, np.random.default_rng(0)).reference
    box = spec.object("box")
    command = AssistedController(
        {"box": box.mass}, {"box": box.mu}, half_extents={"box": box.half_extents}, support_friction=spec.floor.friction
    )(reference, 0)
    np.testing.assert_allclose(seen[0], np.tile(command.joint_targets, (2, 1)), atol=1e-12)
    assert np.abs(command.feedforward).max() > 1.0  # the feedforward is not trivially zero


def test_a_fallen_world_is_reset_and_starts_like_a_fresh_episode(spec, mscene):
    env = _env(spec, mscene, n=3)
    first = env.reset()
    qpos = env.backend.qpos()[1:2].copy()
    qpos[0, 3:7] = [math.cos(0.65), math.sin(0.65), 0.0, 0.0]  # the pelvis tilted 1.3 rad (over the 1.0 rad of a fall)
    env.backend.reset(np.array([1]), qpos, np.zeros((1, mscene.model.nv)))
    obs, _, dones, extras = env.step(torch.zeros(3, 29))
    assert dones.tolist() == [False, True, False]
    assert extras["terminations"].tolist() == [False, True, False] and not extras["time_outs"].any()
    torch.testing.assert_close(obs["policy"][1], first["policy"][1], rtol=0, atol=0)
    assert int(env.episode_length_buf[1]) == 0 and int(env.episode_length_buf[0]) == 1
    # the AMP frame of the fall, before the reset: gravity's z in the pelvis frame, -cos(tilt)
    assert extras["amp_obs"][0, 32].item() < -0.9 < -0.5 < extras["amp_obs"][1, 32].item()


def test_time_out_at_the_reference_end(spec, mscene):
    env = _env(spec, mscene, n=2, duration_s=0.1)  # 6 frames: the last is reached after 5 steps
    env.reset()
    for k in range(1, 6):
        _, _, dones, extras = env.step(torch.zeros(2, 29))
        assert dones.tolist() == [k == 5] * 2
        assert extras["time_outs"].tolist() == [k == 5] * 2
        assert not extras["terminations"].any()


def test_the_assist_holds_the_pelvis_and_scale_zero_is_no_assist(spec, mscene):
    heights = {}
    for scale in (0.0, 1.0):
        env = _env(spec, mscene, n=1, action_mode="residual", assist=True, initial_assist_scale=scale)
        env.reset()
        reference_z = spec.robot.base_pose().position[2]
        errors = []
        for _ in range(60):
            env.step(torch.zeros(1, 29))
            errors.append(abs(env.backend.qpos()[0, 2] - reference_z))
        heights[scale] = (max(errors), env.backend.qpos()[0].copy())
    plain = _env(spec, mscene, n=1, action_mode="residual")
    plain.reset()
    for _ in range(60):
        plain.step(torch.zeros(1, 29))
    np.testing.assert_array_equal(heights[0.0][1], plain.backend.qpos()[0])  # all scales 0: the plain path
    assert heights[1.0][0] < 0.02
    assert heights[1.0][0] < heights[0.0][0]


def test_constant_track_equals_the_per_frame_track_of_a_hold(spec):
    from train.env.episodes import ReferenceTrack

    episode = StandSource(spec, duration_s=0.06).episode(0, np.random.default_rng(0))
    box = spec.object("box")
    controller = AssistedController(
        {"box": box.mass}, {"box": box.mu}, half_extents={"box": box.half_extents}, support_friction=spec.floor.friction
    )
    per_frame = ReferenceTrack.of(episode.reference, controller)
    assert per_frame.feedforward.shape == (4, 29) and per_frame.pelvis_targets.shape == (4, 13)
    np.testing.assert_allclose(episode.track.feedforward, per_frame.feedforward, atol=1e-12)
    np.testing.assert_allclose(episode.track.pelvis_targets, per_frame.pelvis_targets, atol=1e-12)
    np.testing.assert_allclose(episode.object_reference[:, :3], np.tile(box.pose.position, (4, 1)))


def test_an_episode_of_another_structure_is_refused(spec, mscene):
    from oc_drake.models.scene import scene_from_dict

    empty = scene_from_dict({})  # no objects: the backend's worlds have a box
    env = TrackingEnv(CpuBackend([mscene] * 1, threads=0), StandSource(empty), EnvConfig())
    with pytest.raises(ValueError, match="movable objects"):
        env.reset()


def test_assigning_episode_lengths_sets_the_counter(spec, mscene):
    env = _env(spec, mscene, n=2, max_episode_s=1.0)
    env.reset()
    env.episode_length_buf = torch.tensor([0, 48])  # as rsl-rl's runner spreads the episodes' ends
    _, _, dones, extras = env.step(torch.zeros(2, 29))
    assert int(env.episode_length_buf[0]) == 1
    _, _, dones, extras = env.step(torch.zeros(2, 29))
    assert dones.tolist() == [False, True] and extras["time_outs"].tolist() == [False, True]  # 50 steps = 1 s
    assert int(env.episode_length_buf[1]) == 0


def test_set_assist_scale_takes_a_float_or_one_per_world_and_is_logged(spec, mscene):
    env = _env(spec, mscene, n=3, action_mode="residual", assist=True)
    env.reset()
    env.set_assist_scale(0.25)
    _, _, _, extras = env.step(torch.zeros(3, 29))
    assert env.assist_scale.tolist() == [0.25] * 3 and extras["log"]["assist_scale"] == 0.25
    env.set_assist_scale(np.array([0.0, 0.5, 1.0]))
    _, _, _, extras = env.step(torch.zeros(3, 29))
    assert extras["log"]["assist_scale"] == pytest.approx(0.5)
    env.set_assist_scale(torch.tensor([1.0, 1.0, 0.0]))
    assert env.assist_scale.tolist() == [1.0, 1.0, 0.0]
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        env.set_assist_scale(np.ones(2))
    with pytest.raises(ValueError, match="finite values >= 0"):
        env.set_assist_scale(-1.0)


def test_a_long_reference_is_read_through_a_window_from_the_start_frame(spec, mscene):
    from oc_drake.contact_flow import FLOW_SIZE, FlowTargets, sample_flow_vector
    from train.env.sources import WalkToSource
    from train.motion import state_at

    walk = WalkToSource(1, seed=3, random_start=False)
    reference = walk.walks[0][0]
    start = 400
    assert reference.num_frames > start + 200

    class FromFrame:
        def episode(self, world, rng):
            ep = walk.episode(world, rng)
            return Episode(**{**ep.__dict__, "start_frame": start, "robot": state_at(reference, start)})

    env = TrackingEnv(CpuBackend([walk.prepared] * 2, threads=0), FromFrame(), EnvConfig(max_episode_s=0.2))
    assert env._refs.capacity == 0
    env.reset()
    assert env._refs.capacity == env.max_episode_length + 52 < reference.num_frames  # not the whole reference
    whole = FlowTargets.from_reference(reference)
    for k in range(env.max_episode_length):
        assert env.reference_index.tolist() == [start + k] * 2
        m = env._measure()
        p_WT, R_WT = m["bodies"].torso
        np.testing.assert_allclose(
            env.observation_arrays()["policy"][:, :FLOW_SIZE],
            sample_flow_vector(whole, np.full(2, start + k), p_WT, R_WT),
            atol=1e-12,
        )
        _, _, dones, extras = env.step(torch.zeros(2, 29))
    assert dones.all() and extras["time_outs"].all()  # cut at max_episode_s, inside the reference


def test_residual_actions_refuse_a_track_without_feedforward(spec, mscene):
    from train.env.sources import WalkToSource

    walk = WalkToSource(1)
    env = TrackingEnv(CpuBackend([walk.prepared], threads=0), walk, EnvConfig(action_mode="residual"))
    with pytest.raises(ValueError, match="feedforward=True"):
        env.reset()
