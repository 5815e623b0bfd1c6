"""A fake CF-Track env with the `TrackingEnv` interface and a learnable reward, for tests and the smoke recipe.

Each step shows fresh observations of the CF-Track sizes (policy 1229, critic 1241): the first 29 values are
``2 + 3 z`` with ``z`` standard normal, the others a fixed vector (as many entries of the real observation barely
move; observation normalization sees both); the task is to output the target ``t = tanh(z)``. The reward is
``exp(-mean_j (u_j - t_j)^2 / 0.25)`` for the applied action
``u = a + 0.5 * assist_scale * (t - a)`` (the assist pulls the action halfway to the target at scale 1), an episode
ends early when that mean squared error exceeds 2 and times out after ``episode_length`` steps. AMP frames (41
values) are the applied action, zeros and a domain id of 1, stacked newest first over 10 steps; expert windows are
the same frames with the action replaced by targets of fresh observations, so tracking well also looks expert.
"""

from __future__ import annotations

import torch

from train.networks import G1_LAYOUT, ObservationLayout

AMP_FRAME_SIZE = 41
"""Values per AMP frame."""
AMP_HISTORY = 10
"""AMP frames per AMP observation."""


class FakeTrackingEnv:
    """A batch of ``num_envs`` contextual-bandit episodes with CF-Track shaped tensors.

    Args:
        num_envs: parallel envs.
        episode_length: time-out, in steps.
        device: torch device of every tensor it returns.
        seed: seed of its generator.
        layout: observation sizes.
        num_actions: action size (29).
    """

    def __init__(
        self,
        num_envs: int,
        *,
        episode_length: int = 32,
        device: torch.device | str = "cpu",
        seed: int = 0,
        layout: ObservationLayout = G1_LAYOUT,
        num_actions: int = 29,
    ) -> None:
        self.num_envs = num_envs
        self.num_actions = num_actions
        self.device = torch.device(device)
        self.max_episode_length = episode_length
        self.layout = layout
        self.assist_scale = 0.0
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed)
        self.episode_length_buf = torch.zeros(num_envs, dtype=torch.long, device=self.device)
        self.constant = torch.rand(layout.policy_size, generator=self.generator, device=self.device) - 0.5
        self.obs = torch.zeros(num_envs, layout.policy_size, device=self.device)
        self.amp_window = torch.zeros(num_envs, AMP_HISTORY, AMP_FRAME_SIZE, device=self.device)

    def _observe(self) -> None:
        z = torch.randn(self.num_envs, self.num_actions, generator=self.generator, device=self.device)
        self.obs = self.constant.expand(self.num_envs, -1).clone()
        self.obs[:, : self.num_actions] = 2.0 + 3.0 * z

    def _target(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh((obs[:, : self.num_actions] - 2.0) / 3.0)

    def _frame(self, action: torch.Tensor) -> torch.Tensor:
        rest = torch.zeros(action.shape[0], AMP_FRAME_SIZE - self.num_actions, device=self.device)
        rest[:, -1] = 1.0
        return torch.cat([action.clamp(-2.0, 2.0), rest], dim=-1)

    def _extras(self, time_outs: torch.Tensor, error: torch.Tensor | None) -> dict:
        privileged = self._target(self.obs)[:, : self.layout.privileged_size]
        extras: dict = {
            "observations": {"critic": torch.cat([self.obs, privileged], dim=-1)},
            "time_outs": time_outs,
            "amp_obs": self.amp_window.reshape(self.num_envs, -1).clone(),
        }
        if error is not None:
            extras["log"] = {"/fake/action_error": error.mean()}
        return extras

    def reset(self) -> tuple[torch.Tensor, dict]:
        """Start every env: random episode offsets (so time-outs spread), fresh observations; (obs, extras)."""
        self.episode_length_buf = torch.randint(
            self.max_episode_length, (self.num_envs,), generator=self.generator, device=self.device
        )
        self._observe()
        self.amp_window[:] = self._frame(torch.zeros(self.num_envs, self.num_actions, device=self.device))[:, None]
        return self.obs.clone(), self._extras(torch.zeros(self.num_envs, dtype=torch.bool, device=self.device), None)

    def step(self, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, dict]:
        """Apply (N, 29) actions; (obs (N, 1229), rewards (N,), dones (N,) bool, extras)."""
        target = self._target(self.obs)
        scale = torch.as_tensor(self.assist_scale, dtype=actions.dtype, device=actions.device)
        scale = scale[:, None] if scale.ndim == 1 else scale  # one per world, or one for all
        applied = actions + 0.5 * scale * (target - actions)
        error = ((applied - target) ** 2).mean(dim=-1)
        rewards = torch.exp(-error / 0.25)
        frame = self._frame(applied)
        self.amp_window = torch.cat([frame[:, None], self.amp_window[:, :-1]], dim=1)
        self.episode_length_buf += 1
        time_outs = self.episode_length_buf >= self.max_episode_length
        dones = time_outs | (error > 2.0)
        self.episode_length_buf[dones] = 0
        self._observe()
        extras = self._extras(time_outs, error)
        self.amp_window[dones] = frame[dones][:, None]
        return self.obs.clone(), rewards, dones, extras

    def expert_amp_observations(self, count: int) -> torch.Tensor:
        """(count, 410) expert AMP observations: windows of frames whose action is the target of a fresh observation."""
        z = torch.randn(count * AMP_HISTORY, self.num_actions, generator=self.generator, device=self.device)
        return self._frame(torch.tanh(z)).reshape(count, AMP_HISTORY * AMP_FRAME_SIZE)
