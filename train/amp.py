"""Adversarial motion priors for CF-Track: discriminator, replay buffer, gradient penalty and the style reward.

The discriminator D scores one AMP observation, a 10-frame window of 41-value frames (410 values; the window is
itself the transition, so no (state, next state) pair is formed). It is trained least-squares style on expert
windows (target +1) against windows the policy produced (target -1), those drawn from a replay buffer of the last
100,000 policy windows:

    L_D = 0.5 * (mean (D(x_E) - 1)^2 + mean (D(x_P) + 1)^2)
    L_gp = coef * lambda * mean ||grad_z D(z)||^2 at the expert samples z (in normalized coordinates)
    r_style = reward_coef * max(0, 1 - 0.25 * (D(x) - 1)^2)
    r = lerp * r_task + (1 - lerp) * r_style

with the paper's AMP reward coefficient 0.5, task-reward lerp 0.85, gradient-penalty coefficient and lambda 1.0
(their product weighs the zero-centred penalty) and an AMP loss coefficient 1.0 on L_D. The AMP observations are
normalized by a running mean / std that learns from both the expert and the policy samples.

amp-rsl-rl 2.2.3 imports against rsl-rl-lib 5.5.1 but is not used: its discriminator takes (state, next state)
pairs rather than one window, its reward is a softplus of the logit rather than the task-reward lerp, its penalty
weight is fixed at 10 inside the update, the discriminator shares the policy optimizer (and its KL-adapted learning
rate), its expert data come from its own motion-file loader, and its gradients are not reduced across ranks.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from rsl_rl.modules import EmpiricalNormalization
from torch import nn


def style_reward(scores: torch.Tensor, reward_coef: float) -> torch.Tensor:
    """The style reward ``reward_coef * max(0, 1 - 0.25 (d - 1)^2)`` of discriminator scores ``d``, elementwise."""
    return reward_coef * torch.clamp(1.0 - 0.25 * (scores - 1.0) ** 2, min=0.0)


def combine_rewards(task: torch.Tensor, style: torch.Tensor, task_reward_lerp: float) -> torch.Tensor:
    """``lerp * task + (1 - lerp) * style``, elementwise."""
    return task_reward_lerp * task + (1.0 - task_reward_lerp) * style


def least_squares_loss(expert_scores: torch.Tensor, policy_scores: torch.Tensor) -> torch.Tensor:
    """``0.5 * (mean (d_E - 1)^2 + mean (d_P + 1)^2)``: expert windows toward +1, policy windows toward -1."""
    return 0.5 * (((expert_scores - 1.0) ** 2).mean() + ((policy_scores + 1.0) ** 2).mean())


def gradient_penalty(
    score: Callable[[torch.Tensor], torch.Tensor], inputs: torch.Tensor, coef: float, lam: float
) -> torch.Tensor:
    """``coef * lam * mean_i ||grad_z score(z_i)||^2`` at the rows ``z_i`` of ``inputs`` (B, D).

    Args:
        score: maps (B, D) to (B, 1) scores (a module or a function); differentiated with a graph kept, so the penalty trains it.
        inputs: the points (not differentiated through: they are detached first).
        coef: the penalty coefficient.
        lam: the penalty lambda (multiplies ``coef``).
    """
    z = inputs.detach().requires_grad_(True)
    out = score(z)
    (grad,) = torch.autograd.grad(out.sum(), z, create_graph=True)
    return coef * lam * grad.pow(2).sum(dim=-1).mean()


class Discriminator(nn.Module):
    """D: (B, 410) raw AMP observations -> (B, 1) scores, a ReLU MLP after a running normalizer.

    Args:
        inputs: AMP observation size (410).
        hidden: hidden sizes (the paper: 256, 256).
        normalize: whether to normalize the inputs by their running mean / std.
    """

    def __init__(self, inputs: int, hidden: Sequence[int] = (256, 256), *, normalize: bool = True) -> None:
        super().__init__()
        self.inputs = inputs
        self.normalizer: nn.Module = EmpiricalNormalization(inputs) if normalize else nn.Identity()
        sizes = (inputs, *hidden)
        modules: list[nn.Module] = []
        for a, b in zip(sizes[:-1], sizes[1:], strict=True):
            modules += [nn.Linear(a, b), nn.ReLU()]
        modules.append(nn.Linear(sizes[-1], 1))
        self.trunk = nn.Sequential(*modules)

    def forward(self, amp_obs: torch.Tensor) -> torch.Tensor:
        """Scores of raw AMP observations."""
        return self.trunk(self.normalizer(amp_obs))

    def update_normalization(self, *batches: torch.Tensor) -> None:
        """Fold raw AMP observations into the running mean / std (train mode only)."""
        if isinstance(self.normalizer, EmpiricalNormalization):
            for batch in batches:
                self.normalizer.update(batch)


class ReplayBuffer:
    """A ring buffer of the most recent ``capacity`` policy AMP observations.

    Args:
        capacity: number of rows kept (the paper: 100,000).
        size: values per row (410).
        device: where the rows live.
    """

    def __init__(self, capacity: int, size: int, device: torch.device | str = "cpu") -> None:
        if capacity <= 0:
            raise ValueError(f"amp.replay_size: must be positive, got {capacity}")
        self.capacity = capacity
        self.data = torch.zeros(capacity, size, device=device)
        self.cursor = 0
        self.count = 0

    def __len__(self) -> int:
        return self.count

    def insert(self, rows: torch.Tensor) -> None:
        """Append (B, size) rows, overwriting the oldest once full (only the last ``capacity`` of a large batch)."""
        rows = rows.detach().to(self.data.device, self.data.dtype)[-self.capacity :]
        index = (self.cursor + torch.arange(rows.shape[0], device=self.data.device)) % self.capacity
        self.data[index] = rows
        self.cursor = (self.cursor + rows.shape[0]) % self.capacity
        self.count = min(self.capacity, self.count + rows.shape[0])

    def sample(self, batch: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """(batch, size) rows drawn uniformly with replacement from those stored."""
        if self.count == 0:
            raise ValueError("amp replay buffer: empty, nothing to sample")
        index = torch.randint(self.count, (batch,), generator=generator, device=self.data.device)
        return self.data[index]

    def state_dict(self) -> dict[str, torch.Tensor | int]:
        """The stored rows (only the filled ones) and the cursor, tensors and ints only."""
        return {"data": self.data[: self.count].clone(), "cursor": self.cursor, "count": self.count}

    def load_state_dict(self, state: dict) -> None:
        """Restore what `state_dict` returned (the capacity stays this buffer's)."""
        data = state["data"].to(self.data.device)
        count = min(int(state["count"]), self.capacity, data.shape[0])
        self.data[:count] = data[:count]
        self.count = count
        self.cursor = int(state["cursor"]) % self.capacity


@dataclass
class AmpStats:
    """Means over one discriminator update.

    Attributes:
        amp_loss: the least-squares discriminator loss.
        grad_penalty: the gradient penalty (already weighted).
        expert_score: mean D on expert windows (toward +1).
        policy_score: mean D on policy windows (toward -1).
        accuracy: fraction of expert windows scored above 0 and policy windows below 0.
    """

    amp_loss: float
    grad_penalty: float
    expert_score: float
    policy_score: float
    accuracy: float


class AmpLearner:
    """The discriminator with its optimizer, replay buffer and expert data; rewards and updates.

    Args:
        expert: (M, 410) expert AMP observations (windows from reference clips).
        hidden: discriminator hidden sizes.
        learning_rate: Adam learning rate of the discriminator.
        replay_size: replay buffer capacity.
        reward_coef: AMP reward coefficient.
        task_reward_lerp: weight of the task reward in the combined reward.
        loss_coef: weight of the least-squares loss.
        grad_penalty_coef: gradient-penalty coefficient.
        grad_penalty_lambda: gradient-penalty lambda.
        normalize: AMP observation normalization.
        device: torch device.
        world_size: number of ranks whose gradients are averaged (1: no communication).
    """

    def __init__(
        self,
        expert: torch.Tensor,
        *,
        hidden: Sequence[int] = (256, 256),
        learning_rate: float = 1e-3,
        replay_size: int = 100_000,
        reward_coef: float = 0.5,
        task_reward_lerp: float = 0.85,
        loss_coef: float = 1.0,
        grad_penalty_coef: float = 1.0,
        grad_penalty_lambda: float = 1.0,
        normalize: bool = True,
        device: torch.device | str = "cpu",
        world_size: int = 1,
    ) -> None:
        if expert.ndim != 2 or expert.shape[0] == 0:
            raise ValueError(f"amp expert data: must be a non-empty (M, D) tensor, got shape {tuple(expert.shape)}")
        self.device = torch.device(device)
        self.expert = expert.to(self.device, torch.float32)
        self.size = int(expert.shape[1])
        self.discriminator = Discriminator(self.size, hidden, normalize=normalize).to(self.device)
        self.optimizer = torch.optim.Adam(self.discriminator.parameters(), lr=learning_rate)
        self.buffer = ReplayBuffer(replay_size, self.size, self.device)
        self.reward_coef = reward_coef
        self.task_reward_lerp = task_reward_lerp
        self.loss_coef = loss_coef
        self.grad_penalty_coef = grad_penalty_coef
        self.grad_penalty_lambda = grad_penalty_lambda
        self.world_size = world_size

    def check(self, amp_obs: torch.Tensor) -> None:
        """Raise if ``amp_obs`` is not (N, size)."""
        if amp_obs.ndim != 2 or amp_obs.shape[1] != self.size:
            raise ValueError(f"extras['amp_obs']: expected shape (N, {self.size}), got {tuple(amp_obs.shape)}")

    @torch.no_grad()
    def rewards(self, amp_obs: torch.Tensor, task: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(combined, style) rewards, both (N,), for the AMP observations (N, 410) reached and task rewards (N,)."""
        self.check(amp_obs)
        scores = self.discriminator(amp_obs.to(self.device)).squeeze(-1)
        style = style_reward(scores, self.reward_coef)
        return combine_rewards(task, style, self.task_reward_lerp), style

    def record(self, amp_obs: torch.Tensor) -> None:
        """Put policy AMP observations (N, 410) into the replay buffer."""
        self.check(amp_obs)
        self.buffer.insert(amp_obs)

    def _normalized_score(self, z: torch.Tensor) -> torch.Tensor:
        return self.discriminator.trunk(z)

    def update(self, batches: int, batch_size: int, generator: torch.Generator | None = None) -> AmpStats:
        """Train the discriminator on ``batches`` mini-batches of ``batch_size`` expert and policy windows each."""
        sums = torch.zeros(5, device=self.device)
        self.discriminator.train()
        for _ in range(batches):
            index = torch.randint(self.expert.shape[0], (batch_size,), generator=generator, device=self.device)
            expert = self.expert[index]
            policy = self.buffer.sample(batch_size, generator)
            d_expert = self.discriminator(expert)
            d_policy = self.discriminator(policy)
            amp_loss = least_squares_loss(d_expert, d_policy)
            penalty = gradient_penalty(
                self._normalized_score,
                self.discriminator.normalizer(expert),
                self.grad_penalty_coef,
                self.grad_penalty_lambda,
            )
            loss = self.loss_coef * amp_loss + penalty
            self.optimizer.zero_grad()
            loss.backward()
            if self.world_size > 1:
                self._all_reduce_gradients()
            self.optimizer.step()
            self.discriminator.update_normalization(expert, policy)
            with torch.no_grad():
                correct = (d_expert > 0).float().mean() + (d_policy < 0).float().mean()
                sums += torch.stack([amp_loss, penalty, d_expert.mean(), d_policy.mean(), 0.5 * correct]).detach()
        mean = (sums / max(batches, 1)).tolist()
        return AmpStats(*mean)

    def _all_reduce_gradients(self) -> None:
        for parameter in self.discriminator.parameters():
            if parameter.grad is not None:
                torch.distributed.all_reduce(parameter.grad, op=torch.distributed.ReduceOp.SUM)
                parameter.grad /= self.world_size

    def broadcast(self) -> None:
        """Copy rank 0's discriminator to every rank."""
        for tensor in self.discriminator.state_dict().values():
            torch.distributed.broadcast(tensor, src=0)

    def state_dict(self, *, include_buffer: bool) -> dict:
        """Discriminator, its optimizer and (``include_buffer``) the replay buffer: tensors and plain types only."""
        state: dict = {"discriminator": self.discriminator.state_dict(), "optimizer": self.optimizer.state_dict()}
        if include_buffer:
            state["buffer"] = self.buffer.state_dict()
        return state

    def load_state_dict(self, state: dict) -> None:
        """Restore what `state_dict` returned; a missing buffer leaves this one as it is."""
        self.discriminator.load_state_dict(state["discriminator"])
        self.optimizer.load_state_dict(state["optimizer"])
        if "buffer" in state:
            self.buffer.load_state_dict(state["buffer"])
