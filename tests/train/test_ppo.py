"""rsl-rl-lib's PPO as the runner drives it (with `train.networks.Actor`): GAE, the clipped surrogate, the clipped value loss.

The expected numbers are worked out by hand in the comments.
"""

from __future__ import annotations

import math

import pytest
import torch
from rsl_rl.algorithms import PPO
from rsl_rl.storage import RolloutStorage
from tensordict import TensorDict
from torch import nn

from train.networks import POLICY_GROUP, Actor, BodySpec, ObservationLayout

TINY = ObservationLayout(flow_frames=1, flow_frame_size=2, history_frames=1, history_frame_size=2, privileged_size=1)


class TableCritic(nn.Module):
    """A critic whose value is the observation group ``v``: the test sets every V(s) by hand."""

    is_recurrent = False

    def __init__(self) -> None:
        super().__init__()
        self.unused = nn.Parameter(torch.zeros(1))

    def forward(self, obs, masks=None, hidden_state=None, stochastic_output=False):
        return obs["v"] + 0.0 * self.unused

    def reset(self, dones=None, hidden_state=None):
        pass

    def get_hidden_state(self):
        return None

    def update_normalization(self, obs):
        pass


def zero_actor(actions: int) -> Actor:
    """Mean 0, std 1 for every action (all body weights zero)."""
    actor = Actor(TINY, BodySpec("mlp", hidden=(4,)), actions=actions, init_std=1.0, normalize=False)
    with torch.no_grad():
        for p in actor.policy.parameters():
            p.zero_()
    return actor


def observations(values: list[float]) -> TensorDict:
    n = len(values)
    return TensorDict({POLICY_GROUP: torch.zeros(n, TINY.policy_size), "v": torch.tensor(values).reshape(n, 1)}, batch_size=[n])


def make_ppo(num_envs: int, steps: int, actions: int, **kwargs) -> PPO:
    storage = RolloutStorage("rl", num_envs, steps, observations([0.0] * num_envs), [actions])
    return PPO(zero_actor(actions), TableCritic(), storage, **kwargs)


def test_gae_returns_and_advantages_with_a_termination_and_a_time_out():
    gamma, lam = 0.9, 0.8
    ppo = make_ppo(2, 3, 1, gamma=gamma, lam=lam)
    values = [[0.5, 1.0], [1.0, 2.0], [1.5, 3.0], [2.0, 4.0]]  # V(s_t) for env 0, env 1; row 3 is the last obs
    rewards = [[1.0, 0.5], [2.0, 0.5], [3.0, 1.0]]
    dones = [[False, False], [True, True], [False, False]]  # env 0 terminates at t = 1, env 1 times out there
    time_outs = [[False, False], [False, True], [False, False]]
    with torch.inference_mode():
        for t in range(3):
            ppo.act(observations(values[t]))
            ppo.process_env_step(
                observations(values[t + 1]),
                torch.tensor(rewards[t]),
                torch.tensor(dones[t]),
                {"time_outs": torch.tensor(time_outs[t])},
            )
        ppo.compute_returns(observations(values[3]))
    # env 0: d2 = 3 + 0.9*2 - 1.5 = 3.3, A2 = 3.3; d1 = 2 - 1 = 1 (terminal), A1 = 1;
    #        d0 = 1 + 0.9*1 - 0.5 = 1.4, A0 = 1.4 + 0.72*1 = 2.12.  R = A + V = 2.62, 2.0, 4.8
    # env 1: the time-out step's reward is bootstrapped with its own V: r1 = 0.5 + 0.9*2 = 2.3;
    #        d2 = 1 + 0.9*4 - 3 = 1.6, A2 = 1.6; d1 = 2.3 - 2 = 0.3, A1 = 0.3;
    #        d0 = 0.5 + 0.9*2 - 1 = 1.3, A0 = 1.3 + 0.72*0.3 = 1.516.  R = 2.516, 2.3, 4.6
    expected_returns = torch.tensor([[2.62, 2.516], [2.0, 2.3], [4.8, 4.6]])
    expected_advantages = torch.tensor([[2.12, 1.516], [1.0, 0.3], [3.3, 1.6]])
    storage = ppo.storage
    torch.testing.assert_close(storage.returns[..., 0], expected_returns, atol=1e-5, rtol=0)
    normalized = (expected_advantages - expected_advantages.mean()) / expected_advantages.std()
    torch.testing.assert_close(storage.advantages[..., 0], normalized, atol=1e-5, rtol=0)


def test_clipped_surrogate_and_clipped_value_loss():
    ppo = make_ppo(4, 1, 1, clip_param=0.2, num_learning_epochs=1, num_mini_batches=1, schedule="fixed", entropy_coef=0.0)
    old_values = [0.0, 0.0, 0.0, 0.0]
    new_values = [0.1, 0.5, -0.5, 0.3]  # what the critic says at update time
    with torch.inference_mode():
        ppo.act(observations(new_values))
        ppo.process_env_step(observations(new_values), torch.zeros(4), torch.zeros(4, dtype=torch.bool), {})
    storage = ppo.storage
    actions = torch.tensor([0.3, -0.2, 1.0, 0.0])
    ratios = torch.tensor([1.5, 0.5, 1.1, 0.7])
    log_prob_now = -0.5 * actions**2 - 0.5 * math.log(2 * math.pi)  # N(0, 1), the zero actor's distribution
    storage.actions[0, :, 0] = actions
    storage.actions_log_prob[0, :, 0] = log_prob_now - torch.log(ratios)
    storage.values[0, :, 0] = torch.tensor(old_values)
    storage.returns[0, :, 0] = torch.tensor([1.0, 1.0, -1.0, 0.0])
    storage.advantages[0, :, 0] = torch.tensor([1.0, 1.0, -1.0, -1.0])
    losses = ppo.update()
    # surrogate: max(-A r, -A clip(r, 0.8, 1.2)) = max(-1.5, -1.2), max(-0.5, -0.8), max(1.1, 1.1), max(0.7, 0.8)
    #          = -1.2, -0.5, 1.1, 0.8 -> mean 0.05
    assert losses["surrogate"] == pytest.approx(0.05, abs=1e-6)
    # value: v_clip = 0 + clamp(v - 0, -0.2, 0.2) = 0.1, 0.2, -0.2, 0.2; (v - R)^2 = 0.81, 0.25, 0.25, 0.09;
    #        (v_clip - R)^2 = 0.81, 0.64, 0.64, 0.04; max -> 0.81, 0.64, 0.64, 0.09 -> mean 0.545
    assert losses["value"] == pytest.approx(0.545, abs=1e-6)
    # entropy of N(0, 1) in one dimension: 0.5 + 0.5 log(2 pi)
    assert losses["entropy"] == pytest.approx(0.5 + 0.5 * math.log(2 * math.pi), abs=1e-6)


def test_unclipped_value_loss_is_the_plain_squared_error():
    ppo = make_ppo(4, 1, 1, num_learning_epochs=1, num_mini_batches=1, schedule="fixed", use_clipped_value_loss=False)
    new_values = [0.1, 0.5, -0.5, 0.3]
    with torch.inference_mode():
        ppo.act(observations(new_values))
        ppo.process_env_step(observations(new_values), torch.zeros(4), torch.zeros(4, dtype=torch.bool), {})
    ppo.storage.values.zero_()
    ppo.storage.returns[0, :, 0] = torch.tensor([1.0, 1.0, -1.0, 0.0])
    ppo.storage.advantages.zero_()
    losses = ppo.update()
    assert losses["value"] == pytest.approx((0.81 + 0.25 + 0.25 + 0.09) / 4, abs=1e-6)
