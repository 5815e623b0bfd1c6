"""AMP: the gradient penalty, the style reward and its blend, the discriminator loss, the replay buffer, learning."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from train.amp import (
    AmpLearner,
    ReplayBuffer,
    combine_rewards,
    gradient_penalty,
    least_squares_loss,
    style_reward,
)


def test_gradient_penalty_of_a_linear_discriminator_is_coef_lambda_norm_w_squared():
    linear = nn.Linear(3, 1)
    with torch.no_grad():
        linear.weight.copy_(torch.tensor([[1.0, -2.0, 0.5]]))
        linear.bias.fill_(7.0)
    x = torch.randn(16, 3)
    # ||w||^2 = 1 + 4 + 0.25 = 5.25 at every point; times coef 2 and lambda 0.5
    assert gradient_penalty(linear, x, coef=2.0, lam=0.5).item() == pytest.approx(5.25, rel=1e-6)
    assert gradient_penalty(linear, x, coef=1.0, lam=1.0).item() == pytest.approx(5.25, rel=1e-6)


def test_gradient_penalty_of_a_quadratic_is_the_mean_squared_norm_of_the_points():
    class Half(nn.Module):
        def forward(self, z):
            return 0.5 * (z**2).sum(dim=-1, keepdim=True)  # gradient z

    x = torch.tensor([[1.0, 2.0], [3.0, 0.0]])
    # (||(1,2)||^2 + ||(3,0)||^2) / 2 = (5 + 9) / 2 = 7, times 3
    assert gradient_penalty(Half(), x, coef=3.0, lam=1.0).item() == pytest.approx(21.0)


def test_gradient_penalty_trains_the_discriminator():
    linear = nn.Linear(2, 1)
    penalty = gradient_penalty(linear, torch.randn(4, 2), coef=1.0, lam=1.0)
    penalty.backward()
    # d/dw ||w||^2 = 2 w
    torch.testing.assert_close(linear.weight.grad, 2 * linear.weight.detach())


def test_style_reward_by_hand():
    d = torch.tensor([1.0, -1.0, 0.0, 2.0, 3.0, -3.0])
    # 1 - 0.25 (d - 1)^2 = 1, 0, 0.75, 0.75, 0, -3 (clamped to 0); times 0.5
    torch.testing.assert_close(style_reward(d, 0.5), torch.tensor([0.5, 0.0, 0.375, 0.375, 0.0, 0.0]))


def test_reward_blend_by_hand():
    task, style = torch.tensor([1.0, 0.0, 2.0]), torch.tensor([0.5, 0.5, 0.0])
    # 0.85 * task + 0.15 * style = 0.925, 0.075, 1.7
    torch.testing.assert_close(combine_rewards(task, style, 0.85), torch.tensor([0.925, 0.075, 1.7]))


def test_least_squares_loss_by_hand():
    # 0.5 * (mean((1-1)^2, (0-1)^2) + mean((-1+1)^2, (1+1)^2)) = 0.5 * (0.5 + 2) = 1.25
    loss = least_squares_loss(torch.tensor([[1.0], [0.0]]), torch.tensor([[-1.0], [1.0]]))
    assert loss.item() == pytest.approx(1.25)


def test_replay_buffer_keeps_the_newest_rows_and_samples_only_stored_ones():
    buffer = ReplayBuffer(4, 1)
    buffer.insert(torch.tensor([[1.0], [2.0], [3.0]]))
    assert len(buffer) == 3
    assert set(buffer.sample(200, torch.Generator().manual_seed(0)).flatten().tolist()) == {1.0, 2.0, 3.0}
    buffer.insert(torch.tensor([[4.0], [5.0], [6.0]]))
    assert len(buffer) == 4
    assert sorted(buffer.data.flatten().tolist()) == [3.0, 4.0, 5.0, 6.0]
    buffer.insert(torch.arange(10.0, 20.0)[:, None])  # more than the capacity: the last four stay
    assert sorted(buffer.data.flatten().tolist()) == [16.0, 17.0, 18.0, 19.0]
    restored = ReplayBuffer(4, 1)
    restored.load_state_dict(buffer.state_dict())
    assert restored.data.flatten().tolist() == buffer.data.flatten().tolist()
    assert (restored.cursor, len(restored)) == (buffer.cursor, len(buffer))


def test_replay_buffer_refuses_to_sample_when_empty():
    with pytest.raises(ValueError, match="empty"):
        ReplayBuffer(3, 2).sample(1)


def test_learner_separates_expert_from_policy_and_rewards_expert_like_motion():
    g = torch.Generator().manual_seed(0)
    expert = torch.randn(2000, 6, generator=g) + 2.0
    policy = torch.randn(2000, 6, generator=g) - 2.0
    learner = AmpLearner(expert, hidden=(32, 32), replay_size=5000)
    learner.record(policy)
    for _ in range(10):
        stats = learner.update(batches=10, batch_size=128, generator=g)
    assert stats.accuracy > 0.95
    assert stats.expert_score > 0.5 > -0.5 > stats.policy_score
    task = torch.zeros(200)
    combined_expert, style_expert = learner.rewards(expert[:200], task)
    combined_policy, style_policy = learner.rewards(policy[:200], task)
    assert style_expert.mean() > 0.3 > 0.1 > style_policy.mean()
    torch.testing.assert_close(combined_expert, 0.15 * style_expert)
    scores = learner.discriminator(expert[:200]).squeeze(-1).detach()
    torch.testing.assert_close(style_expert, 0.5 * torch.clamp(1 - 0.25 * (scores - 1) ** 2, min=0))


def test_learner_rejects_amp_observations_of_the_wrong_size():
    learner = AmpLearner(torch.zeros(4, 410), hidden=(8,))
    with pytest.raises(ValueError, match=r"amp_obs.*\(N, 410\).*\(3, 41\)"):
        learner.record(torch.zeros(3, 41))


def test_learner_state_round_trip_with_and_without_the_buffer():
    g = torch.Generator().manual_seed(1)
    learner = AmpLearner(torch.randn(50, 4, generator=g), hidden=(8,), replay_size=100)
    learner.record(torch.randn(30, 4, generator=g))
    learner.update(2, 16, g)
    other = AmpLearner(torch.randn(50, 4, generator=g), hidden=(8,), replay_size=100)
    other.load_state_dict(learner.state_dict(include_buffer=False))
    assert len(other.buffer) == 0
    x = torch.randn(5, 4, generator=g)
    torch.testing.assert_close(other.discriminator(x), learner.discriminator(x))
    other.load_state_dict(learner.state_dict(include_buffer=True))
    assert len(other.buffer) == 30
    torch.testing.assert_close(other.buffer.data[:30], learner.buffer.data[:30])
