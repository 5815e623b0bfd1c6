"""Actor and critic networks: tokenisation, normalization in the graph, the Gaussian, the paper's shape, export."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torch import nn

from oc_drake.observation import CRITIC_BLOCKS
from oc_drake.policy.model import OBSERVATION_SIZE, TransformerActor
from train import configs
from train.networks import G1_LAYOUT, POLICY_GROUP, PRIVILEGED_GROUP, Actor, BodySpec, Critic, TokenTransformer

SMALL = BodySpec("transformer", width=32, layers=1, heads=4, feedforward=64, hidden=(64, 32))


def observations(n: int, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {
        POLICY_GROUP: torch.randn(n, G1_LAYOUT.policy_size, generator=g),
        PRIVILEGED_GROUP: torch.randn(n, G1_LAYOUT.privileged_size, generator=g),
    }


def test_layout_sizes_agree_with_the_policy_module_and_the_critic_blocks():
    assert G1_LAYOUT.policy_size == OBSERVATION_SIZE == 1229
    assert G1_LAYOUT.critic_size == OBSERVATION_SIZE + sum(size for _, size in CRITIC_BLOCKS) == 1241


def test_actor_body_tokenises_like_the_existing_transformer_actor():
    torch.manual_seed(1)
    spec = BodySpec("transformer", width=128, layers=3, heads=8, feedforward=256, hidden=(512, 256, 128))
    body = TokenTransformer(G1_LAYOUT, spec, 29, privileged=False)
    with torch.no_grad():
        body.position.normal_()
    reference = TransformerActor()
    reference.load_state_dict(body.state_dict())
    x = observations(6)[POLICY_GROUP]
    body.eval()
    reference.eval()
    torch.testing.assert_close(body(x), reference(x))


@pytest.mark.parametrize("kind", ["transformer", "mlp"])
def test_critic_reads_the_privileged_values_and_the_actor_does_not(kind):
    torch.manual_seed(0)
    spec = BodySpec(kind, width=32, layers=1, heads=4, feedforward=64, hidden=(32,))
    actor, critic = Actor(G1_LAYOUT, spec), Critic(G1_LAYOUT, spec)
    obs = observations(4)
    other = dict(obs, **{PRIVILEGED_GROUP: obs[PRIVILEGED_GROUP] + 1.0})
    assert critic(obs).shape == (4, 1)
    assert (critic(obs) - critic(other)).abs().min() > 1e-6
    torch.testing.assert_close(actor(obs), actor(other))


def test_normalizer_is_inside_the_exported_policy():
    torch.manual_seed(0)
    actor = Actor(G1_LAYOUT, SMALL)
    data = torch.randn(500, G1_LAYOUT.policy_size, dtype=torch.float64) * 3.0 + 2.0
    actor.train()
    actor.update_normalization(data.float())
    exported = actor.export_module()
    x = torch.randn(3, G1_LAYOUT.policy_size) * 3.0 + 2.0
    mean = data.numpy().mean(axis=0)
    std = data.numpy().std(axis=0)  # population std, as the running estimate after one batch
    by_hand = (x.numpy() - mean) / (std + 1e-2)
    expected = actor.policy.body(torch.as_tensor(by_hand, dtype=torch.float32))
    torch.testing.assert_close(exported(x), expected, atol=1e-4, rtol=1e-4)


def test_gaussian_starts_at_unit_std_and_its_log_prob_and_entropy_are_those_of_a_normal():
    torch.manual_seed(0)
    actor = Actor(G1_LAYOUT, SMALL, init_std=1.0)
    obs = observations(5)
    sample = actor(obs, stochastic_output=True)
    mean = actor(obs)
    torch.testing.assert_close(actor.output_std, torch.ones(5, 29))
    by_hand = (-0.5 * (sample - mean) ** 2 - 0.5 * math.log(2 * math.pi)).sum(dim=-1)
    torch.testing.assert_close(actor.get_output_log_prob(sample), by_hand)
    torch.testing.assert_close(actor.output_entropy, torch.full((5,), 29 * (0.5 + 0.5 * math.log(2 * math.pi))))
    assert sum(p.numel() for p in actor.distribution.parameters() if p.requires_grad) == 29


def test_paper_network_is_three_layers_eight_heads_elu_head_512_256_128_no_dropout():
    net = configs.paper().network
    actor = Actor(G1_LAYOUT, BodySpec(net.kind, net.width, net.layers, net.heads, net.feedforward, net.hidden))
    body = actor.policy.body
    assert isinstance(body, TokenTransformer)
    assert len(body.encoder.layers) == 3
    assert all(layer.self_attn.num_heads == 8 for layer in body.encoder.layers)
    dropouts = [m.p for m in body.modules() if isinstance(m, nn.Dropout)]
    assert dropouts and all(p == 0.0 for p in dropouts)
    linears = [m for m in body.head if isinstance(m, nn.Linear)]
    assert [m.out_features for m in linears] == [512, 256, 128, 29]
    assert sum(isinstance(m, nn.ELU) for m in body.head) == 3
    assert body.position.shape[0] == 16  # 11 flow + 5 history tokens (the critic has 17)
    assert TokenTransformer(G1_LAYOUT, SMALL, 1, privileged=True).position.shape[0] == 17


def test_exported_actor_runs_in_onnxruntime_with_its_normalization():
    ort = pytest.importorskip("onnxruntime")
    pytest.importorskip("onnxscript")
    import tempfile
    from pathlib import Path

    torch.manual_seed(0)
    actor = Actor(G1_LAYOUT, SMALL)
    actor.train()
    actor.update_normalization(torch.randn(200, G1_LAYOUT.policy_size) * 2.0 + 1.0)
    module = actor.export_module()
    x = torch.randn(4, G1_LAYOUT.policy_size) * 2.0 + 1.0
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "actor.onnx"
        torch.onnx.export(
            module,
            (torch.zeros(2, G1_LAYOUT.policy_size),),
            str(path),
            dynamo=True,
            input_names=["obs"],
            output_names=["actions"],
            dynamic_shapes=({0: torch.export.Dim("batch")},),
        )
        session = ort.InferenceSession(str(path))
        (y,) = session.run(None, {"obs": x.numpy()})
    np.testing.assert_allclose(y, module(x).detach().numpy(), atol=1e-5)
