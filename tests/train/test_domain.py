"""`train.env.domain.PaperRandomization`: the paper's randomization written into each world, pushes, the joint offsets."""

from __future__ import annotations

import copy

import mujoco
import numpy as np
import pytest
import torch

from oc_drake.models import g1
from oc_drake.observation import ObservationSpec
from oc_drake.planning.scenarios import random_scenario
from train.env.backend import CpuBackend
from train.env.domain import WRITTEN_FIELDS, PaperRandomization
from train.env.env import EnvConfig, StepData, TrackingEnv
from train.env.episodes import Episode, StandSource
from train.env.sources import prepared_scene
from train.randomization import RandomizationConfig, RandomizationTargets, UniformRange, apply_to_mujoco


class _Kinds:
    """StandSource's episodes with the object friction class of a kicked ball."""

    def __init__(self, scene, kinds):
        self._source = StandSource(scene)
        self._kinds = kinds

    def episode(self, world, rng):
        ep = self._source.episode(world, rng)
        return Episode(**{**ep.__dict__, "object_kinds": self._kinds})


@pytest.fixture(scope="module")
def ball():
    spec, _ = random_scenario("kick-ball", 2)
    return spec, prepared_scene(spec)


def _env(spec, scene, n=3, randomization=None, **config):
    randomization = randomization or PaperRandomization(n)
    steps: list[StepData] = []

    def reward(step):
        steps.append(step)
        return np.zeros(n)

    env = TrackingEnv(
        CpuBackend([scene] * n, threads=0),
        _Kinds(spec, ("kick",)),
        EnvConfig(**config),
        reward=reward,
        randomization=randomization,
    )
    return env, randomization, steps


def test_each_world_gets_its_own_draw_from_its_scenes_defaults(ball):
    spec, scene = ball
    env, rand, _ = _env(spec, scene)
    for _ in range(2):  # twice: the second reset must not compound on the first
        env.reset()
    targets = RandomizationTargets.from_model(scene.model, ["ball"])
    ball_body = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_BODY, "ball")
    ball_geom = int(np.flatnonzero(scene.model.geom_bodyid == ball_body)[0])
    torso = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_BODY, g1.TORSO_BODY)
    for w in range(3):
        model = env.backend.world_model(w)
        draw = rand.samples[w]
        assert draw is not None and draw.object_kinds == ("kick",)
        # the quantities, from the scene's defaults and the draw (hand-derived, not through apply_to_mujoco)
        np.testing.assert_allclose(model.body_ipos[torso], scene.model.body_ipos[torso] + draw.torso_com_offset[0], atol=1e-15)
        np.testing.assert_allclose(
            model.body_mass[ball_body], spec.object("ball").mass * draw.object_mass_scale[0, 0], rtol=1e-12
        )
        assert 0.05 <= model.geom_friction[ball_geom, 0] <= 0.10  # the kick ball's class: mean of U[0.06, 0.12] and U[0.04, 0.08]
        kp = g1.KP * draw.stiffness_scale[0]
        np.testing.assert_allclose(model.actuator_gainprm[targets.actuators, 0], kp, rtol=1e-12)
        np.testing.assert_allclose(model.actuator_biasprm[targets.actuators, 1], -kp, rtol=1e-12)
        assert model.geom_priority[ball_geom] == 2 and model.geom_priority[targets.robot_geoms].min() == 1
        # mj_setConst ran: the subtree mass includes the drawn ball mass
        assert model.body_subtreemass[ball_body] == pytest.approx(model.body_mass[ball_body])
    masses = env.backend.model_field("body_mass")[:, ball_body]
    assert len(set(masses.tolist())) == 3  # one draw per world
    assert scene.model.body_mass[ball_body] == spec.object("ball").mass  # the scene itself is untouched


def test_writing_through_model_fields_gives_the_same_models(ball):
    spec, scene = ball
    models = []
    for through in (False, True):
        env, _, _ = _env(spec, scene, randomization=PaperRandomization(3, through_fields=through), seed=5)
        env.reset()
        models.append([copy.copy(env.backend.world_model(w)) for w in range(3)])
    for a, b in zip(*models, strict=True):
        for name in WRITTEN_FIELDS:
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    # and the fields are what apply_to_mujoco writes on the scene (the core), world by world
    env, rand, _ = _env(spec, scene, seed=5)
    env.reset()
    for w in range(3):
        fresh = copy.copy(scene.model)
        apply_to_mujoco(fresh, rand.samples[w], 0, RandomizationTargets.from_model(scene.model, ["ball"]))
        for name in WRITTEN_FIELDS:
            np.testing.assert_allclose(
                getattr(env.backend.world_model(w), name), getattr(fresh, name), rtol=0, atol=1e-12, err_msg=name
            )


def test_pushes_land_at_their_interval_with_their_velocity(ball):
    spec, scene = ball
    config = RandomizationConfig(
        push_interval_s=UniformRange(0.1, 0.1), push_velocity_xy=UniformRange(0.5, 0.5), push_velocity_z=UniformRange(0.2, 0.2)
    )
    rand = PaperRandomization(2, config)
    backend = CpuBackend([scene] * 2, threads=0)
    rand.on_reset(backend, np.arange(2), np.random.default_rng(0), [StandSource(spec).episode(0, np.random.default_rng(0))] * 2)
    before = backend.qvel().copy()
    rand.on_step(backend, np.array([4, 5]), np.random.default_rng(1))  # 0.08 s and 0.10 s into the episode
    after = backend.qvel()
    np.testing.assert_array_equal(after[0], before[0])
    np.testing.assert_allclose(
        after[1, :3] - before[1, :3], [0.5, 0.5, 0.2], atol=1e-15
    )  # the pelvis free joint's world velocity
    np.testing.assert_array_equal(after[1, 3:], before[1, 3:])
    assert rand.pushes == 1
    rand.on_step(backend, np.array([5, 9]), np.random.default_rng(2))  # world 1's next push is due at 0.2 s
    assert rand.pushes == 2


def test_the_push_curriculum_scales_the_pushes_by_one_minus_the_curriculum_scale(ball):
    spec, scene = ball
    config = RandomizationConfig(
        push_interval_s=UniformRange(0.1, 0.1), push_velocity_xy=UniformRange(0.5, 0.5), push_velocity_z=UniformRange(0.2, 0.2)
    )
    env, rand, _ = _env(spec, scene, n=2, randomization=PaperRandomization(2, config), push_curriculum=True)
    assert rand.push_scale == 0.0 and env.push_scale == 0.0  # the curriculum starts at scale 1: no pushes
    env.set_assist_scale(0.7)
    assert rand.push_scale == pytest.approx(0.3)
    env.set_assist_scale(np.array([0.0, 0.4]))  # per world: the mean
    assert rand.push_scale == pytest.approx(0.8)
    env.set_assist_scale(2.0)  # clipped
    assert rand.push_scale == 0.0
    env.set_assist_scale(0.75)
    env.reset()
    before = env.backend.qvel().copy()
    rand.on_step(env.backend, np.array([5, 5]), np.random.default_rng(1))
    np.testing.assert_allclose(env.backend.qvel()[:, :3] - before[:, :3], [[0.125, 0.125, 0.05]] * 2, atol=1e-15)
    _, _, _, extras = env.step(torch.zeros(2, 29))
    assert extras["log"]["push_scale"] == pytest.approx(0.25)
    # Without the flag the curriculum leaves the pushes whole.
    env2, rand2, _ = _env(spec, scene, n=2, randomization=PaperRandomization(2, config))
    env2.set_assist_scale(0.7)
    assert rand2.push_scale == 1.0


def test_the_env_observes_the_encoder_bias_and_the_offset_default_pose(ball):
    spec, scene = ball
    env, rand, steps = _env(spec, scene, n=2)
    env.reset()
    bias, offset = rand.joint_offsets()
    assert np.abs(bias).max() > 1e-3 and np.abs(offset).max() > 1e-3 and np.abs(bias).max() <= 0.01
    block = ObservationSpec().block("history[0].joint_positions").slice
    q = env._measure()["state"].joint_positions
    observed = env.observation_arrays()["policy"][:, block]
    np.testing.assert_allclose(observed, q + bias - offset - g1.NOMINAL_POSES[g1.DEFAULT_POSE], atol=1e-12)
    action = torch.tensor(np.random.default_rng(0).normal(0, 0.3, (2, 29)), dtype=torch.float32)
    _, _, dones, extras = env.step(action)
    assert not dones.any()
    expected = g1.NOMINAL_POSES[g1.DEFAULT_POSE] + offset + g1.ACTION_SCALE * action.double().numpy()
    np.testing.assert_allclose(steps[-1].joint_targets, expected, atol=1e-12)
    # the AMP frame (and the reward) see the true joints: no bias
    true_q = env._measure()["state"].joint_positions
    np.testing.assert_allclose(extras["amp_obs"][:, 1:30].double().numpy(), true_q, atol=1e-6)
    observed = env.observation_arrays()["policy"][:, block]
    np.testing.assert_allclose(observed, true_q + bias - offset - g1.NOMINAL_POSES[g1.DEFAULT_POSE], atol=1e-12)
