"""`make_tracking_env`: the `TrackingEnv` a training recipe names (`train.configs.EnvConfig`).

The trainer builds its env here, so a recipe's fields are all it takes: the task (which episode
source), the worlds, the action mode, whether the assist acts (the curriculum then lowers its
scale) and whether the paper's domain randomization is on. The worlds are the robot alone on
the floor: the locomotion tasks. The manipulation skills train from a CF-Gen reference library
(`train.env.sources.LibrarySource` over `python -m train references`); no recipe names one yet.
"""

from __future__ import annotations

import torch

from oc_drake.actions import uses_reference
from oc_drake.models.mujoco_builder import build_mujoco_model
from oc_drake.models.scene import scene_from_dict
from oc_drake.timing import CONTROL_PERIOD_S
from train.env.backend import CpuBackend
from train.env.domain import PaperRandomization
from train.env.env import EnvConfig, TrackingEnv
from train.env.episodes import EpisodeSource, MixtureSource, StandSource
from train.env.reward import PaperReward
from train.env.sources import WalkToSource
from train.references import scenario_seed

TASKS = ("stand", "walk-to", "locomotion")
"""The tasks a recipe can name: hold the standing pose, walk to a goal 1 to 3 m away, or both
(``locomotion``: each episode a stand with probability `LOCOMOTION_STAND_SHARE`, else a walk)."""

LOCOMOTION_STAND_SHARE = 0.3
"""The share of ``locomotion`` episodes that are stands (the rest are walks, which also start and
end standing)."""

WALK_POOL_SIZE = 64
"""Walks planned ahead for ``walk-to`` and ``locomotion`` (about 0.45 s each here). They are the
scenarios at the training seeds of the env's seed (`train.references.scenario_seed`), so no
walk of the evaluation seeds (below 1,000,000) is trained on."""


def make_tracking_env(
    *,
    task: str,
    num_envs: int,
    seed: int,
    action_mode: str,
    episode_length: int,
    assist: bool,
    randomization: bool,
    device: torch.device | str = "cpu",
    threads: int = 2,
    walk_pool_size: int = WALK_POOL_SIZE,
    push_curriculum: bool = False,
) -> TrackingEnv:
    """The env for ``task`` over ``num_envs`` CPU worlds (see the module docstring).

    Args:
        task: one of `TASKS`.
        num_envs: worlds.
        seed: the env's seed (episodes, randomization).
        action_mode: ``absolute`` or ``residual``.
        episode_length: policy steps before a time-out.
        assist: whether the pelvis assist acts (its scale starts at 1).
        randomization: whether the paper's domain randomization and pushes are on.
        device: where the env's tensors go.
        threads: physics threads.
        walk_pool_size: walks planned ahead (``walk-to``, ``locomotion``).
        push_curriculum: the curriculum's scale weakens the pushes (`train.env.env.EnvConfig.push_curriculum`).

    Raises:
        ValueError: naming the field, for an unknown task.
    """
    if task not in TASKS:
        raise ValueError(f"env.task: expected one of {', '.join(TASKS)}, got {task!r}")
    residual = uses_reference(action_mode)
    duration_s = episode_length * CONTROL_PERIOD_S
    source: EpisodeSource
    scene = scene_from_dict({"name": task})
    template = build_mujoco_model(scene)
    if task == "stand":
        source = StandSource(scene, duration_s=duration_s)
    elif task == "walk-to":
        source = WalkToSource(walk_pool_size, seed=scenario_seed(seed, 0), scene=scene, feedforward=residual)
    else:
        source = MixtureSource(
            [
                StandSource(scene, duration_s=duration_s),
                WalkToSource(walk_pool_size, seed=scenario_seed(seed, 0), scene=scene, feedforward=residual),
            ],
            [LOCOMOTION_STAND_SHARE, 1.0 - LOCOMOTION_STAND_SHARE],
        )
    backend = CpuBackend([template] * num_envs, threads=threads)
    config = EnvConfig(
        action_mode=action_mode, assist=assist, max_episode_s=duration_s, seed=seed, push_curriculum=push_curriculum
    )
    return TrackingEnv(
        backend,
        source,
        config,
        reward=PaperReward(),
        randomization=PaperRandomization(num_envs) if randomization else None,
        device=device,
    )
