"""The CF-Track training loop: rsl-rl-lib's PPO and rollout storage, the AMP learner, the assist curriculum, logs.

One iteration: ``rollout`` env steps with the stochastic policy (the task reward blended with the AMP style reward,
time-outs bootstrapped by PPO), GAE returns, the PPO update (``epochs`` x ``mini_batches``), as many discriminator
mini-batches, the assist curriculum's check; then a row in ``metrics.jsonl``, the progress bar, and on
``save_interval`` a checkpoint. Iterations count from 1; a checkpoint of iteration k resumes at k + 1.

The env (built by an env factory, so tests run a fake one) follows the rsl-rl VecEnv style of `TrackingEnv`:

- attributes ``num_envs``, optionally ``num_actions`` (default 29) and ``assist_scale`` (or ``set_assist_scale``);
- ``reset()`` returns ``obs`` or ``(obs, extras)``; ``step(actions (N, 29))`` returns ``(obs, rewards (N,),
  dones (N,), extras)``, torch tensors;
- ``obs``: the policy observation (N, 1229), or a mapping with ``"policy"`` and ``"critic"``;
- the critic observation (N, 1241), policy then the 12 privileged values, in ``obs["critic"]``,
  ``extras["observations"]["critic"]`` (the rsl-rl 2 convention) or ``extras["critic_obs"]``;
- ``extras["time_outs"]`` (N,) bool, ``extras["amp_obs"]`` (N, 410) when AMP is on, optionally ``extras["log"]``
  (name -> scalar or tensor, averaged per iteration into ``env/<name>`` metrics).

Multi-GPU and multi-node: under ``torchrun`` (``WORLD_SIZE``, ``RANK``, ``LOCAL_RANK`` set) the process group is
initialised (NCCL on CUDA, gloo on CPU), rank 0's parameters are broadcast, PPO's and the discriminator's gradients
are averaged over ranks, the normalizers pool their statistics, and only rank 0 logs and saves (its own envs'
episode figures). Checkpoints are dicts of tensors and plain types, the resolved config as a JSON string inside, so
``torch.load(path, weights_only=True)`` reads them.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import torch
from rsl_rl.algorithms import PPO
from rsl_rl.storage import RolloutStorage
from tensordict import TensorDict

from oc_drake.errors import OcDrakeError
from train import configs
from train.amp import AmpLearner
from train.configs import AssistConfig, TrainConfig, TrainingConfigError
from train.networks import G1_LAYOUT, POLICY_GROUP, PRIVILEGED_GROUP, Actor, BodySpec, Critic, ObservationLayout, layout_for

CHECKPOINT_FORMAT = "oc_drake.train.checkpoint/1"
"""The ``format`` entry of every checkpoint this runner writes."""

EnvFactory = Callable[[TrainConfig, torch.device, int], Any]
"""``factory(cfg, device, seed) -> env``."""


class EnvInterfaceError(OcDrakeError, ValueError):
    """The env returned something the runner cannot read; the message names the entry and what it got."""


@dataclass(frozen=True)
class DistributedInfo:
    """Where this process sits in a torchrun job.

    Attributes:
        enabled: whether a process group was initialised.
        rank: global rank.
        local_rank: rank on this node.
        world_size: number of processes.
        device: this process's torch device.
    """

    enabled: bool
    rank: int
    local_rank: int
    world_size: int
    device: torch.device

    @property
    def is_main(self) -> bool:
        """Whether this process logs and saves (rank 0)."""
        return self.rank == 0


def resolve_device(preference: str, local_rank: int = 0) -> torch.device:
    """``"auto"``: the local rank's GPU when CUDA is present, else the CPU; ``"cuda"`` demands a GPU."""
    if preference == "cpu" or (preference == "auto" and not torch.cuda.is_available()):
        return torch.device("cpu")
    if not torch.cuda.is_available():
        raise TrainingConfigError("device", "'cuda' asked for but torch sees no CUDA device")
    return torch.device("cuda", local_rank)


def init_distributed(preference: str) -> DistributedInfo:
    """Join the torchrun process group named by ``WORLD_SIZE`` / ``RANK`` / ``LOCAL_RANK`` (none set: one process).

    The rendezvous is ``env://`` (``MASTER_ADDR``, ``MASTER_PORT``, which torchrun sets). The backend is NCCL on
    CUDA devices and gloo on the CPU.
    """
    if "WORLD_SIZE" not in os.environ:
        return DistributedInfo(False, 0, 0, 1, resolve_device(preference))
    world_size = int(os.environ["WORLD_SIZE"])
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    if world_size <= 0 or not 0 <= rank < world_size:
        raise TrainingConfigError("RANK", f"must lie in [0, WORLD_SIZE = {world_size}), got {rank}")
    device = resolve_device(preference, local_rank)
    if device.type == "cuda":
        torch.cuda.set_device(device)
    if not torch.distributed.is_initialized():
        backend = "nccl" if device.type == "cuda" else "gloo"
        torch.distributed.init_process_group(backend=backend, rank=rank, world_size=world_size)
    return DistributedInfo(True, rank, local_rank, world_size, device)


def make_env(cfg: TrainConfig, device: torch.device, seed: int) -> Any:
    """The env ``cfg.env.kind`` names: the fake env here, or `train.env.TrackingEnv`."""
    if cfg.env.kind == "fake":
        from train.fake_env import FakeTrackingEnv

        return FakeTrackingEnv(cfg.env.num_envs, episode_length=cfg.env.episode_length, device=device, seed=seed)
    from train.env.factory import make_tracking_env

    return make_tracking_env(
        task=cfg.env.task,
        num_envs=cfg.env.num_envs,
        seed=seed,
        action_mode=cfg.env.action_mode,
        episode_length=cfg.env.episode_length,
        assist=cfg.env.assist,
        randomization=cfg.env.randomization,
        push_curriculum=cfg.env.push_curriculum,
        device=device,
        walk_pool_size=cfg.env.walk_pool_size,
    )


class EnvAdapter:
    """The env as rsl-rl 5 wants it: a `TensorDict` with the ``policy`` and ``privileged`` groups.

    Args:
        env: the env (see the module docstring).
        layout: observation sizes.
        device: where the tensors go.
    """

    def __init__(self, env: Any, layout: ObservationLayout, device: torch.device) -> None:
        self.env = env
        self.layout = layout
        self.device = device
        self.num_envs = int(env.num_envs)
        self.num_actions = int(getattr(env, "num_actions", 29))

    def _tensor(self, value: Any, name: str, columns: int | None) -> torch.Tensor:
        if not isinstance(value, torch.Tensor):
            raise EnvInterfaceError(f"{name}: expected a torch tensor, got {type(value).__name__}")
        shape = (self.num_envs,) if columns is None else (self.num_envs, columns)
        if tuple(value.shape) != shape:
            raise EnvInterfaceError(f"{name}: expected shape {shape}, got {tuple(value.shape)}")
        return value.to(self.device)

    def observations(self, obs: Any, extras: Mapping[str, Any]) -> TensorDict:
        """The `TensorDict` of one env output."""
        critic: Any = None
        if isinstance(obs, Mapping):
            policy = obs["policy"]
            critic = obs.get("critic")
        else:
            policy = obs
        if critic is None:
            nested = extras.get("observations")
            critic = nested.get("critic") if isinstance(nested, Mapping) else extras.get("critic_obs")
        if critic is None:
            raise EnvInterfaceError(
                "critic observation: none in obs['critic'], extras['observations']['critic'] or extras['critic_obs']"
            )
        policy = self._tensor(policy, "policy observation", self.layout.policy_size)
        critic = self._tensor(critic, "critic observation", self.layout.critic_size)
        groups = {POLICY_GROUP: policy.float(), PRIVILEGED_GROUP: critic[:, self.layout.policy_size :].float()}
        return TensorDict(groups, batch_size=[self.num_envs], device=self.device)

    def reset(self) -> TensorDict:
        """Reset the env; its first observations."""
        out = self.env.reset()
        obs, extras = out if isinstance(out, tuple) else (out, {})
        return self.observations(obs, extras)

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict[str, Any]]:
        """Step the env; (observations, rewards (N,), dones (N,), extras with ``time_outs`` on the device)."""
        obs, rewards, dones, extras = self.env.step(actions)
        extras = dict(extras)
        rewards = self._tensor(rewards, "rewards", None).float()
        dones = self._tensor(dones, "dones", None).bool()
        if "time_outs" in extras:
            extras["time_outs"] = self._tensor(extras["time_outs"], "extras['time_outs']", None).bool()
        return self.observations(obs, extras), rewards, dones, extras

    def set_assist_scale(self, scale: float | torch.Tensor) -> None:
        """Hand the assist scale (one, or (N,) one per world) to the env (its ``set_assist_scale`` or ``assist_scale``)."""
        setter = getattr(self.env, "set_assist_scale", None)
        if callable(setter):
            setter(scale)
        else:
            self.env.assist_scale = scale


class AssistSchedule:
    """The assist curriculum: the scale drops by ``step`` whenever the metric passes ``threshold``.

    A check happens once ``patience`` iterations have passed since the start or the last decrease.

    Args:
        cfg: the curriculum settings.
    """

    def __init__(self, cfg: AssistConfig) -> None:
        self.cfg = cfg
        self.scale = cfg.initial
        self.since = 0

    def update(self, episode_length: float | None, step_reward: float, survival: float | None = None) -> bool:
        """Count one iteration with its figures; whether the scale dropped."""
        if not self.cfg.enabled or self.scale <= 0.0:
            return False
        self.since += 1
        if self.since < self.cfg.patience:
            return False
        value = {"episode_length": episode_length, "survival": survival, "step_reward": step_reward}[self.cfg.metric]
        if value is None or value < self.cfg.threshold:
            return False
        self.scale = max(0.0, round(self.scale - self.cfg.step, 9))
        self.since = 0
        return True


def load_expert(cfg: TrainConfig, env: Any) -> torch.Tensor:
    """The (M, 410) expert AMP observations: ``cfg.amp.expert_path`` or the env's ``expert_amp_observations``."""
    if cfg.amp.expert_path:
        data = torch.load(cfg.amp.expert_path, map_location="cpu", weights_only=True)
        if isinstance(data, Mapping):
            data = data.get("amp_obs")
        if not isinstance(data, torch.Tensor):
            raise TrainingConfigError("amp.expert_path", f"{cfg.amp.expert_path!r} holds no tensor (nor 'amp_obs')")
        return data.float()
    source = getattr(env, "expert_amp_observations", None)
    if not callable(source):
        raise TrainingConfigError("amp.expert_path", "empty, and the env has no expert_amp_observations(count)")
    return cast(torch.Tensor, source(cfg.amp.expert_count)).float()


def _drop_rows_after(path: Path, iteration: int) -> None:
    """Keep only the rows of ``path`` up to ``iteration``: a run resumed from an earlier checkpoint rewrites the rest."""
    if not path.exists():
        return
    kept = []
    for line in path.read_text().splitlines(keepends=True):
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue  # a row cut short when the run was killed
        if isinstance(row, dict) and isinstance(row.get("iteration"), int) and row["iteration"] <= iteration:
            kept.append(line if line.endswith("\n") else line + "\n")
    path.write_text("".join(kept))


def _mean(values: Any) -> float | None:
    return float(sum(values) / len(values)) if len(values) else None


def _finite(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


class TrainingInterrupted(Exception):  # noqa: N818  (not an error: the user stopped it)
    """A run stopped by Ctrl-C (SIGINT); ``latest.pt`` holds its state, for ``--resume``.

    Attributes:
        iteration: the last iteration completed.
        checkpoint: the checkpoint written, or ``None`` without an output folder.
    """

    def __init__(self, iteration: int, checkpoint: Path | None) -> None:
        super().__init__(f"interrupted after iteration {iteration}")
        self.iteration = iteration
        self.checkpoint = checkpoint


class Runner:
    """Build everything for one config and train.

    Args:
        cfg: the resolved config.
        out_dir: where logs and checkpoints go (rank 0 only; None: nothing written).
        env_factory: ``factory(cfg, device, seed) -> env``.
        resume: a checkpoint to continue from (iteration, models, optimizers, normalizers, assist scale, AMP).
        expert: (M, 410) expert AMP observations; None: `load_expert`.
    """

    def __init__(
        self,
        cfg: TrainConfig,
        *,
        out_dir: Path | None,
        env_factory: EnvFactory = make_env,
        resume: Path | None = None,
        expert: torch.Tensor | None = None,
    ) -> None:
        self.cfg = configs.validate(cfg)
        self.dist = init_distributed(cfg.device)
        self.device = self.dist.device
        self.out_dir = Path(out_dir) if out_dir is not None and self.dist.is_main else None
        if cfg.threads > 0:
            torch.set_num_threads(cfg.threads)
        torch.manual_seed(cfg.seed + self.dist.rank)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(cfg.seed + self.dist.rank)

        self.layout = layout_for(cfg.env.action_mode) if cfg.env.kind == "tracking" else G1_LAYOUT
        self.env = EnvAdapter(env_factory(cfg, self.device, cfg.seed + self.dist.rank), self.layout, self.device)
        self.obs = self.env.reset()

        net = cfg.network
        spec = BodySpec(net.kind, net.width, net.layers, net.heads, net.feedforward, tuple(net.hidden))
        self.actor = Actor(
            self.layout, spec, actions=self.env.num_actions, init_std=net.init_std, normalize=net.obs_normalization
        )
        self.critic = Critic(self.layout, spec, normalize=net.obs_normalization)
        storage = RolloutStorage("rl", self.env.num_envs, cfg.rollout, self.obs, [self.env.num_actions], str(self.device))
        multi_gpu = {"global_rank": self.dist.rank, "world_size": self.dist.world_size} if self.dist.enabled else None
        p = cfg.ppo
        self.ppo = PPO(
            cast(Any, self.actor),
            cast(Any, self.critic),
            storage,
            num_learning_epochs=p.epochs,
            num_mini_batches=p.mini_batches,
            clip_param=p.clip,
            gamma=p.gamma,
            lam=p.lam,
            value_loss_coef=p.value_loss_coef,
            entropy_coef=p.entropy_coef,
            learning_rate=p.learning_rate,
            max_grad_norm=p.max_grad_norm,
            use_clipped_value_loss=p.clipped_value_loss,
            schedule=p.schedule,
            desired_kl=p.desired_kl,
            device=str(self.device),
            multi_gpu_cfg=multi_gpu,
        )

        self.amp: AmpLearner | None = None
        if cfg.amp.enabled:
            a = cfg.amp
            self.amp = AmpLearner(
                load_expert(cfg, self.env.env) if expert is None else expert,
                hidden=a.hidden,
                learning_rate=a.learning_rate,
                replay_size=a.replay_size,
                reward_coef=a.reward_coef,
                task_reward_lerp=a.task_reward_lerp,
                loss_coef=a.loss_coef,
                grad_penalty_coef=a.grad_penalty_coef,
                grad_penalty_lambda=a.grad_penalty_lambda,
                normalize=a.obs_normalization,
                device=self.device,
                world_size=self.dist.world_size,
            )

        self.assist = AssistSchedule(cfg.assist)
        self.iteration = 0
        self.env_steps = 0
        if resume is not None:
            self.load(resume)
        self._apply_assist()
        if self.dist.enabled:
            self.ppo.broadcast_parameters()
            if self.amp is not None:
                self.amp.broadcast()

        self.episode_returns: deque[float] = deque(maxlen=cfg.assist.window)
        self.episode_lengths: deque[float] = deque(maxlen=cfg.assist.window)
        self.episode_time_outs: deque[float] = deque(maxlen=cfg.assist.window)
        self.current_return = torch.zeros(self.env.num_envs, device=self.device)
        self.current_length = torch.zeros(self.env.num_envs, device=self.device)

    # ----------------------------------------------------------------------------------------------------- state
    def checkpoint(self) -> dict[str, Any]:
        """The training state: tensors and plain types only, the config as JSON."""
        state: dict[str, Any] = {
            "format": CHECKPOINT_FORMAT,
            "iteration": self.iteration,
            "env_steps": self.env_steps,
            "config": configs.to_json(self.cfg),
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "optimizer": self.ppo.optimizer.state_dict(),
            "learning_rate": float(self.ppo.learning_rate),
            "assist_scale": float(self.assist.scale),
            "assist_since": int(self.assist.since),
        }
        if self.amp is not None:
            state["amp"] = self.amp.state_dict(include_buffer=self.cfg.amp.save_buffer)
        return state

    def save(self, path: Path) -> None:
        """Write the checkpoint to ``path`` (rank 0 only)."""
        if not self.dist.is_main:
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        torch.save(self.checkpoint(), tmp)
        tmp.replace(path)

    def load(self, path: Path) -> None:
        """Restore a checkpoint written by `save` (loaded with ``weights_only=True``)."""
        state = torch.load(path, map_location=self.device, weights_only=True)
        if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
            raise TrainingConfigError("resume", f"{str(path)!r} is not a {CHECKPOINT_FORMAT} checkpoint")
        try:
            self.actor.load_state_dict(state["actor"])
            self.critic.load_state_dict(state["critic"])
            self.ppo.optimizer.load_state_dict(state["optimizer"])
        except (RuntimeError, ValueError) as error:
            reason = str(error).splitlines()[0]
            raise TrainingConfigError("resume", f"{str(path)!r} does not fit this config's networks: {reason}") from None
        self.ppo.learning_rate = float(state["learning_rate"])
        for group in self.ppo.optimizer.param_groups:
            group["lr"] = self.ppo.learning_rate
        self.iteration = int(state["iteration"])
        self.env_steps = int(state["env_steps"])
        self.assist.scale = float(state["assist_scale"])
        self.assist.since = int(state["assist_since"])
        if self.amp is not None and "amp" in state:
            self.amp.load_state_dict(state["amp"])

    # ------------------------------------------------------------------------------------------------------ loop
    def _rollout(self) -> dict[str, Any]:
        task_sum = torch.zeros((), device=self.device)
        style_sum = torch.zeros((), device=self.device)
        total_sum = torch.zeros((), device=self.device)
        logs: dict[str, list[float]] = {}
        with torch.inference_mode():
            for _ in range(self.cfg.rollout):
                actions = self.ppo.act(self.obs)
                self.obs, task, dones, extras = self.env.step(actions)
                reward = task
                if self.amp is not None:
                    if "amp_obs" not in extras:
                        raise EnvInterfaceError("extras['amp_obs']: missing while amp.enabled is true")
                    amp_obs = extras["amp_obs"].to(self.device).float()
                    reward, style = self.amp.rewards(amp_obs, task)
                    self.amp.record(amp_obs)
                    style_sum += style.mean()
                self.ppo.process_env_step(self.obs, reward, dones, extras)
                task_sum += task.mean()
                total_sum += reward.mean()
                self.current_return += task
                self.current_length += 1
                if dones.any():
                    self.episode_returns.extend(self.current_return[dones].tolist())
                    self.episode_lengths.extend(self.current_length[dones].tolist())
                    time_outs = extras.get("time_outs")
                    if time_outs is not None:
                        self.episode_time_outs.extend(time_outs.to(dones.device)[dones].float().tolist())
                    self.current_return[dones] = 0.0
                    self.current_length[dones] = 0.0
                for name, value in extras.get("log", {}).items():
                    scalar = value.float().mean().item() if isinstance(value, torch.Tensor) else float(value)
                    logs.setdefault(name, []).append(scalar)
            self.ppo.compute_returns(self.obs)
        steps = self.cfg.rollout
        figures: dict[str, Any] = {
            "mean_reward": task_sum.item() / steps,
            "mean_total_reward": total_sum.item() / steps,
            "mean_style_reward": style_sum.item() / steps if self.amp is not None else None,
        }
        figures.update({f"env/{name.lstrip('/')}": sum(v) / len(v) for name, v in logs.items()})
        return figures

    def _update(self) -> dict[str, Any]:
        losses = self.ppo.update()
        figures: dict[str, Any] = {
            "value_loss": losses["value"],
            "surrogate_loss": losses["surrogate"],
            "entropy": losses["entropy"],
            "learning_rate": float(self.ppo.learning_rate),
            "action_std": self.actor.output_std.mean().item(),
        }
        if self.amp is not None:
            batches = self.cfg.ppo.epochs * self.cfg.ppo.mini_batches
            batch_size = self.env.num_envs * self.cfg.rollout // self.cfg.ppo.mini_batches
            stats = self.amp.update(batches, batch_size, self.generator)
            figures.update(
                {
                    "amp_loss": stats.amp_loss,
                    "grad_penalty": stats.grad_penalty,
                    "disc_expert_score": stats.expert_score,
                    "disc_policy_score": stats.policy_score,
                    "disc_accuracy": stats.accuracy,
                }
            )
        return figures

    def _sync_assist(self) -> None:
        if self.dist.enabled:
            scale = torch.tensor([self.assist.scale], dtype=torch.float64, device=self.device)
            torch.distributed.broadcast(scale, src=0)
            self.assist.scale = float(scale.item())
        self._apply_assist()

    def assist_fractions(self) -> torch.Tensor | None:
        """(num_envs,) this rank's worlds' fixed shares of the assist scale with ``assist.spread``, else ``None``."""
        if not self.cfg.assist.spread:
            return None
        n = self.env.num_envs
        total = n * self.dist.world_size
        index = torch.arange(n, dtype=torch.float64) + self.dist.rank * n
        return index / max(total - 1, 1)

    def _apply_assist(self) -> None:
        """Hand the schedule's scale to the env: the same for every world, or spread over them (``assist.spread``)."""
        fractions = self.assist_fractions()
        self.env.set_assist_scale(self.assist.scale if fractions is None else fractions * self.assist.scale)

    def train(self) -> Path | None:
        """Run up to ``cfg.max_iterations``; the last checkpoint written (rank 0), else None.

        Raises:
            TrainingInterrupted: on ``KeyboardInterrupt`` (Ctrl-C, SIGINT), after ``latest.pt`` is saved.
        """
        from tqdm import tqdm

        writer = None
        metrics = None
        if self.out_dir is not None:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            (self.out_dir / "config.json").write_text(json.dumps(configs.to_dict(self.cfg), indent=2, sort_keys=True))
            metrics_path = self.out_dir / "metrics.jsonl"
            _drop_rows_after(metrics_path, self.iteration)
            metrics = metrics_path.open("a")
            if self.cfg.tensorboard:
                from torch.utils.tensorboard import SummaryWriter

                writer = SummaryWriter(str(self.out_dir / "tensorboard"))
        bar = tqdm(
            total=self.cfg.max_iterations,
            initial=self.iteration,
            disable=not (self.cfg.progress and self.dist.is_main),
            dynamic_ncols=True,
        )
        last: Path | None = None
        batch = self.env.num_envs * self.cfg.rollout * self.dist.world_size
        self.ppo.train_mode()
        try:
            while self.iteration < self.cfg.max_iterations:
                start = time.perf_counter()
                row_rollout = self._rollout()
                collect = time.perf_counter() - start
                row_update = self._update()
                learn = time.perf_counter() - start - collect
                self.iteration += 1
                self.env_steps += batch
                episode_length = _mean(self.episode_lengths)
                survival = _mean(self.episode_time_outs)
                # The curriculum judges a full window only: the first iterations of a run (or of a resumed
                # one, whose window starts empty) see a handful of finished episodes, and one time-out
                # there read as 100 % survival and dropped the scale at once (cpu-loco-bal-spread).
                full = len(self.episode_lengths) == self.cfg.assist.window
                dropped = self.assist.update(
                    episode_length if full else None, row_rollout["mean_reward"], survival if full else None
                )
                self._sync_assist()
                row: dict[str, Any] = {
                    "iteration": self.iteration,
                    "env_steps": self.env_steps,
                    "mean_reward": row_rollout["mean_reward"],
                    "mean_episode_length": episode_length,
                    "mean_episode_return": _mean(self.episode_returns),
                    "survival": survival,
                    "assist_scale": self.assist.scale,
                    "assist_dropped": dropped,
                    "env_steps_per_s": batch / (collect + learn),
                    "collect_s": collect,
                    "learn_s": learn,
                }
                row.update({k: v for k, v in row_rollout.items() if k != "mean_reward"})
                row.update(row_update)
                row = {k: _finite(v) for k, v in row.items()}
                if metrics is not None:
                    metrics.write(json.dumps(row) + "\n")
                    metrics.flush()
                if writer is not None:
                    for key, value in row.items():
                        if isinstance(value, int | float) and not isinstance(value, bool) and key != "iteration":
                            writer.add_scalar(key, value, self.iteration)
                bar.update(1)
                bar.set_postfix(
                    reward=f"{row['mean_reward']:.3f}",
                    ep_len=f"{episode_length or 0.0:.1f}",
                    assist=f"{self.assist.scale:.2f}",
                    sps=f"{row['env_steps_per_s']:.0f}",
                    refresh=False,
                )
                finished = self.iteration >= self.cfg.max_iterations
                if self.out_dir is not None and (self.iteration % self.cfg.save_interval == 0 or finished):
                    last = self.out_dir / f"model_{self.iteration}.pt"
                    self.save(last)
                    self.save(self.out_dir / "latest.pt")
        except KeyboardInterrupt:
            # Ctrl-C (or SIGINT from a job runner): keep what was learned since the last save. The
            # weights may carry part of the interrupted iteration's update; the counter does not.
            if self.out_dir is not None and self.dist.is_main:
                self.save(self.out_dir / "latest.pt")
            raise TrainingInterrupted(self.iteration, self.out_dir / "latest.pt" if self.out_dir is not None else None) from None
        finally:
            bar.close()
            if metrics is not None:
                metrics.close()
            if writer is not None:
                writer.close()
        return last
