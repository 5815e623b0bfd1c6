"""Training configurations: typed dataclasses, built by one factory function per recipe.

``smoke`` (a tiny run on the fake env, learns on a CPU in a minute), ``cpu`` (the laptop recipe: residual actions,
the assist curriculum, an MLP), ``paper`` (the paper's settings for GPUs: 4096 envs per GPU, absolute actions, the
full transformer). Every field can be overridden from the command line (`train.train_cli`, tyro). A config
serializes to plain JSON (`to_dict`, `from_dict`), which is what a checkpoint carries.
"""

from __future__ import annotations

import dataclasses
import json
import math
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

from oc_drake.errors import OcDrakeError


class TrainingConfigError(OcDrakeError, ValueError):
    """A training configuration field has a value it cannot take.

    Attributes:
        field: dotted path of the offending field, e.g. ``ppo.mini_batches``.
        reason: what is wrong with its value.
    """

    def __init__(self, field: str, reason: str) -> None:
        self.field = field
        self.reason = reason
        super().__init__(f"{field}: {reason}")


@dataclass(frozen=True)
class NetworkConfig:
    """Actor and critic bodies (the same shape for both).

    Attributes:
        kind: ``"transformer"`` (tokens per observation block) or ``"mlp"`` (the whole vector).
        width: transformer token width.
        layers: transformer encoder layers.
        heads: attention heads.
        feedforward: width of each encoder layer's feedforward block.
        hidden: ELU MLP sizes (the transformer's head, or the whole MLP).
        init_std: initial action noise standard deviation (in action units).
        obs_normalization: running mean / std normalization of the observations.
    """

    kind: Literal["transformer", "mlp"] = "transformer"
    width: int = 128
    layers: int = 3
    heads: int = 8
    feedforward: int = 256
    hidden: tuple[int, ...] = (512, 256, 128)
    init_std: float = 1.0
    obs_normalization: bool = True


@dataclass(frozen=True)
class PpoConfig:
    """PPO (rsl-rl-lib's `PPO`), the paper's table.

    Attributes:
        gamma: discount factor.
        lam: GAE lambda.
        clip: ratio and value clip parameter.
        value_loss_coef: weight of the value loss.
        clipped_value_loss: whether the value loss is clipped around the rollout's values.
        entropy_coef: weight of the entropy bonus.
        max_grad_norm: gradient norm clip (actor and critic separately).
        epochs: learning epochs per iteration.
        mini_batches: mini-batches per epoch.
        learning_rate: initial Adam learning rate.
        schedule: ``"adaptive"`` (KL-driven) or ``"fixed"``.
        desired_kl: target KL of the adaptive schedule.
    """

    gamma: float = 0.99
    lam: float = 0.95
    clip: float = 0.2
    value_loss_coef: float = 1.0
    clipped_value_loss: bool = True
    entropy_coef: float = 0.005
    max_grad_norm: float = 1.0
    epochs: int = 5
    mini_batches: int = 4
    learning_rate: float = 1e-3
    schedule: Literal["adaptive", "fixed"] = "adaptive"
    desired_kl: float = 0.01


@dataclass(frozen=True)
class AmpConfig:
    """Adversarial motion prior (`train.amp`), the paper's table.

    Attributes:
        enabled: whether the style reward and the discriminator are used.
        hidden: discriminator MLP sizes.
        learning_rate: discriminator Adam learning rate.
        replay_size: policy AMP observations kept for the discriminator.
        reward_coef: AMP (style) reward coefficient.
        task_reward_lerp: weight of the task reward in the combined reward.
        loss_coef: weight of the discriminator's least-squares loss.
        grad_penalty_coef: gradient-penalty coefficient.
        grad_penalty_lambda: gradient-penalty lambda.
        obs_normalization: running normalization of the AMP observations.
        expert_path: a ``.pt`` file holding an (M, 410) float tensor of expert AMP observations (loaded with
            ``weights_only=True``); empty: ask the env (``expert_amp_observations(count)``).
        expert_count: how many expert windows to ask the env for when ``expert_path`` is empty.
        save_buffer: whether checkpoints carry the replay buffer (up to 164 MB at 100,000 x 410 floats).
    """

    enabled: bool = True
    hidden: tuple[int, ...] = (256, 256)
    learning_rate: float = 1e-3
    replay_size: int = 100_000
    reward_coef: float = 0.5
    task_reward_lerp: float = 0.85
    loss_coef: float = 1.0
    grad_penalty_coef: float = 1.0
    grad_penalty_lambda: float = 1.0
    obs_normalization: bool = True
    expert_path: str = ""
    expert_count: int = 100_000
    save_buffer: bool = False


@dataclass(frozen=True)
class AssistConfig:
    """The assist curriculum: ``assist_scale`` starts at ``initial`` and drops by ``step`` when the metric passes.

    Attributes:
        enabled: whether the schedule runs (off: the scale stays at ``initial``).
        initial: starting assist scale (1: full assist, 0: none).
        step: decrease per passed check.
        metric: ``"episode_length"`` (mean steps of the last finished episodes), ``"survival"`` (the share
            of the last finished episodes that ended in a time-out, not a fall or a lost object) or
            ``"step_reward"`` (mean per-step task reward of the iteration).
        threshold: the metric value to pass (steps, a share in [0, 1], or reward per step).
        patience: iterations to wait after a decrease (or the start) before the next check.
        window: finished episodes averaged for ``episode_length`` and ``survival``.
        spread: each world's assist is the scale times its own fixed fraction in [0, 1] (world ``w`` of all
            ``W`` worlds, every rank's together, gets ``w / (W - 1)``), instead of the scale itself: some worlds
            always learn without help, and the mean assist is half the scale.
    """

    enabled: bool = False
    initial: float = 0.0
    step: float = 0.1
    metric: Literal["episode_length", "survival", "step_reward"] = "episode_length"
    threshold: float = 400.0
    patience: int = 50
    window: int = 200
    spread: bool = False


@dataclass(frozen=True)
class EnvConfig:
    """Which env, how many copies, how actions are read.

    Attributes:
        kind: ``"tracking"`` (`train.env.TrackingEnv`, MuJoCo) or ``"fake"`` (`train.fake_env.FakeTrackingEnv`).
        num_envs: parallel envs per process (per GPU under torchrun).
        action_mode: ``"absolute"`` (joint targets = nominal + scale * action) or ``"residual"`` (offsets from the
            reference's joint positions).
        episode_length: episode length in policy steps (time-out).
        task: the tracking env's task (`train.env.factory.TASKS`: ``stand``, ``walk-to``, ``locomotion``).
        assist: whether the pelvis assist acts in the tracking env (the curriculum lowers its scale).
        randomization: whether the paper's domain randomization and pushes are on.
        walk_pool_size: walks planned ahead for ``walk-to`` and ``locomotion`` (`train.env.factory`).
        push_curriculum: the assist curriculum's scale also weakens the pushes, by ``1 - scale``
            (`train.env.env.EnvConfig.push_curriculum`): with ``assist`` off, the curriculum grows the
            pushes from none (scale 1) to the paper's (scale 0) instead of removing an assist.
    """

    kind: Literal["tracking", "fake"] = "tracking"
    num_envs: int = 4096
    action_mode: Literal["absolute", "residual", "balanced"] = "absolute"
    episode_length: int = 500
    task: Literal["stand", "walk-to", "locomotion"] = "stand"
    assist: bool = False
    randomization: bool = True
    walk_pool_size: int = 64
    push_curriculum: bool = False


@dataclass(frozen=True)
class TrainConfig:
    """One training run.

    Attributes:
        name: the recipe's name (``smoke``, ``cpu``, ``paper``).
        seed: random seed (rank r uses seed + r).
        device: ``"auto"`` (CUDA when present), ``"cpu"`` or ``"cuda"`` (the local rank's GPU under torchrun).
        threads: torch CPU threads (0: torch's default).
        max_iterations: the iteration to stop after (a resumed run continues up to it).
        rollout: env steps per env per iteration.
        save_interval: a ``model_<iteration>.pt`` every this many iterations (and at the end).
        tensorboard: also write TensorBoard scalars.
        progress: show a tqdm progress bar.
        env: the env.
        network: actor and critic bodies.
        ppo: PPO.
        amp: adversarial motion prior.
        assist: the assist curriculum.
    """

    name: str = "paper"
    seed: int = 0
    device: Literal["auto", "cpu", "cuda"] = "auto"
    threads: int = 0
    max_iterations: int = 50_000
    rollout: int = 24
    save_interval: int = 500
    tensorboard: bool = False
    progress: bool = True
    env: EnvConfig = field(default_factory=EnvConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    ppo: PpoConfig = field(default_factory=PpoConfig)
    amp: AmpConfig = field(default_factory=AmpConfig)
    assist: AssistConfig = field(default_factory=AssistConfig)


def paper() -> TrainConfig:
    """The paper's settings (Table of training hyperparameters), for GPUs: 4096 envs per GPU, absolute actions."""
    return TrainConfig(name="paper")


def cpu() -> TrainConfig:
    """The laptop recipe: 256 envs of ``locomotion`` (stands and walks), residual actions, the assist curriculum.

    What learned on two cores (docs/training.md, "CPU training runs"): an MLP 256-256 for actor and
    critic (a transformer forward and backward over 16 tokens costs several times the env step
    here), an initial action std of 0.1 (at 1.0 the action-rate penalty outweighs the tracking
    reward and ending episodes pays; at 0.3 no trend), a fixed learning rate of 1e-4 (the adaptive
    schedule sat at its 1e-5 floor), one torch thread. The assist starts at full scale and drops by
    0.1 whenever at least 90 % of the last 200 finished episodes ran to their time-out. AMP is off:
    its expert windows and discriminator were not part of the runs that learned here.
    """
    return TrainConfig(
        name="cpu",
        device="cpu",
        threads=1,
        max_iterations=3000,
        save_interval=100,
        env=EnvConfig(kind="tracking", num_envs=256, action_mode="residual", episode_length=500, task="locomotion", assist=True),
        network=NetworkConfig(kind="mlp", hidden=(256, 256), init_std=0.1),
        ppo=PpoConfig(learning_rate=1e-4, schedule="fixed"),
        amp=AmpConfig(enabled=False, replay_size=50_000),
        assist=AssistConfig(enabled=True, initial=1.0, step=0.1, metric="survival", threshold=0.9, patience=50),
    )


def smoke() -> TrainConfig:
    """A pipeline check that learns on a CPU in about a minute: the fake env, 256 envs, 16-step rollouts, an MLP 64-64.

    One torch thread: on two shared cores more threads only contend (docs/training.md).
    """
    return TrainConfig(
        name="smoke",
        device="cpu",
        threads=1,
        max_iterations=60,
        rollout=16,
        save_interval=20,
        env=EnvConfig(kind="fake", num_envs=256, action_mode="absolute", episode_length=32),
        network=NetworkConfig(kind="mlp", hidden=(64, 64)),
        amp=AmpConfig(hidden=(64, 64), replay_size=20_000, expert_count=8192),
        assist=AssistConfig(enabled=True, initial=1.0, step=0.25, metric="step_reward", threshold=0.3, patience=5),
    )


CONFIGS: dict[str, Callable[[], TrainConfig]] = {"smoke": smoke, "cpu": cpu, "paper": paper}
"""The recipes by name."""


def make(name: str) -> TrainConfig:
    """The recipe called ``name``."""
    if name not in CONFIGS:
        raise TrainingConfigError("config", f"unknown recipe {name!r}; known: {', '.join(CONFIGS)}")
    return CONFIGS[name]()


def validate(cfg: TrainConfig) -> TrainConfig:
    """Return ``cfg`` if its fields are consistent, else raise `TrainingConfigError` naming the field."""
    positive = {
        "env.num_envs": cfg.env.num_envs,
        "rollout": cfg.rollout,
        "max_iterations": cfg.max_iterations,
        "save_interval": cfg.save_interval,
        "ppo.epochs": cfg.ppo.epochs,
        "ppo.mini_batches": cfg.ppo.mini_batches,
        "env.episode_length": cfg.env.episode_length,
        "amp.replay_size": cfg.amp.replay_size,
        "network.width": cfg.network.width,
        "network.heads": cfg.network.heads,
        "env.walk_pool_size": cfg.env.walk_pool_size,
    }
    for name, value in positive.items():
        if value <= 0:
            raise TrainingConfigError(name, f"must be positive, got {value}")
    if cfg.network.kind == "transformer" and cfg.network.width % cfg.network.heads:
        raise TrainingConfigError("network.heads", f"must divide network.width ({cfg.network.width}), got {cfg.network.heads}")
    if not cfg.network.hidden:
        raise TrainingConfigError("network.hidden", "must list at least one size")
    if cfg.env.num_envs * cfg.rollout < cfg.ppo.mini_batches:
        raise TrainingConfigError(
            "ppo.mini_batches",
            f"{cfg.ppo.mini_batches} exceeds the rollout batch env.num_envs * rollout = {cfg.env.num_envs * cfg.rollout}",
        )
    unit = {"ppo.gamma": cfg.ppo.gamma, "ppo.lam": cfg.ppo.lam}
    for field_name, number in unit.items():
        if not (math.isfinite(number) and 0.0 < number <= 1.0):
            raise TrainingConfigError(field_name, f"must lie in (0, 1], got {number}")
    rates = {
        "ppo.learning_rate": cfg.ppo.learning_rate,
        "ppo.clip": cfg.ppo.clip,
        "ppo.desired_kl": cfg.ppo.desired_kl,
        "ppo.max_grad_norm": cfg.ppo.max_grad_norm,
    }
    for field_name, number in rates.items():
        if not (math.isfinite(number) and number > 0.0):
            raise TrainingConfigError(field_name, f"must be positive and finite, got {number}")
    weights = {"ppo.entropy_coef": cfg.ppo.entropy_coef, "ppo.value_loss_coef": cfg.ppo.value_loss_coef}
    for field_name, number in weights.items():
        if not (math.isfinite(number) and number >= 0.0):
            raise TrainingConfigError(field_name, f"must be finite and >= 0, got {number}")
    if not 0.0 <= cfg.amp.task_reward_lerp <= 1.0:
        raise TrainingConfigError("amp.task_reward_lerp", f"must lie in [0, 1], got {cfg.amp.task_reward_lerp}")
    if not 0.0 <= cfg.assist.initial <= 1.0:
        raise TrainingConfigError("assist.initial", f"must lie in [0, 1], got {cfg.assist.initial}")
    if cfg.assist.step <= 0.0:
        raise TrainingConfigError("assist.step", f"must be positive, got {cfg.assist.step}")
    if cfg.network.init_std <= 0.0:
        raise TrainingConfigError("network.init_std", f"must be positive, got {cfg.network.init_std}")
    return cfg


def to_dict(cfg: TrainConfig) -> dict[str, Any]:
    """The config as nested plain dicts, lists, strings and numbers (JSON-ready)."""
    return json.loads(json.dumps(dataclasses.asdict(cfg)))


def to_json(cfg: TrainConfig) -> str:
    """The config as a JSON string (sorted keys)."""
    return json.dumps(to_dict(cfg), sort_keys=True)


def _build(cls: type, data: dict[str, Any], path: str) -> Any:
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise TrainingConfigError(f"{path}{sorted(unknown)[0]}", "no such field")
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        hint = hints[name]
        if dataclasses.is_dataclass(hint):
            if not isinstance(value, dict):
                raise TrainingConfigError(f"{path}{name}", f"expected a mapping, got {value!r}")
            kwargs[name] = _build(typing.cast(type, hint), value, f"{path}{name}.")
        elif typing.get_origin(hint) is tuple or hint is tuple:
            kwargs[name] = tuple(value)
        elif hint is float and isinstance(value, int):
            kwargs[name] = float(value)
        else:
            kwargs[name] = value
    return cls(**kwargs)


def from_dict(data: dict[str, Any]) -> TrainConfig:
    """The config `to_dict` wrote (missing fields take their defaults; unknown ones raise)."""
    return typing.cast(TrainConfig, _build(TrainConfig, data, ""))


def from_json(text: str) -> TrainConfig:
    """The config `to_json` wrote."""
    return from_dict(json.loads(text))
