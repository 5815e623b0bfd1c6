"""CF-Track actor and critic: token transformers (or an MLP) over the observation blocks, with running normalization.

The observation is cut into tokens by its blocks (`ObservationLayout`): the 11 contact-flow frames (49 values each)
and the 5 history frames (138 each), each embedded to ``width`` by a linear map per block kind, plus a learned
position embedding per token; the critic's 12 privileged values are one more token. A transformer encoder (the
paper: 3 layers, 8 heads, no dropout) mixes the tokens, their mean goes through an ELU MLP head (512, 256, 128) to
the output. This is the tokenisation of `oc_drake.policy.model.TransformerActor`, with the same parameter names, so
an actor body loads into that class. ``kind="mlp"`` replaces the transformer by an MLP over the whole (normalized)
vector, the cheap option for CPU training (see docs/training.md).

Two layers of modules:

- `PolicyNet` / `ValueNet`: plain modules, ``(B, D)`` tensor in, ``(B, 29)`` mean action / ``(B, 1)`` value out,
  normalizer included, so an export carries the normalization inside its graph (`PolicyNet` is what gets exported).
- `Actor` / `Critic`: what `rsl_rl.algorithms.PPO` (rsl-rl-lib 5.5) drives: a `TensorDict` of observation groups
  in, a Gaussian with a learned state-independent std (`rsl_rl.modules.GaussianDistribution`) on the actor.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Literal

import torch
from rsl_rl.modules import EmpiricalNormalization, GaussianDistribution
from tensordict import TensorDict
from torch import nn

from oc_drake.actions import uses_reference
from oc_drake.contact_flow import FRAME_SIZE, NUM_OFFSETS
from oc_drake.models import g1
from oc_drake.observation import CRITIC_BLOCKS, FRAME_OBS_SIZE, HISTORY

POLICY_GROUP = "policy"
"""The observation group holding the policy observation (N, 1229)."""
PRIVILEGED_GROUP = "privileged"
"""The observation group holding the critic's privileged extras (N, 12); the critic reads policy + privileged."""


@dataclass(frozen=True)
class ObservationLayout:
    """How the flat observation splits into tokens.

    Attributes:
        flow_frames: number of contact-flow frames (tokens), the paper's 11 offsets.
        flow_frame_size: values per contact-flow frame (49).
        history_frames: number of history frames (tokens), K = 5.
        history_frame_size: values per history frame (138).
        privileged_size: the critic's extra values after the policy observation (12); one token.
        residual_frame_size: values per flow frame of the residual block that follows the history with
            residual actions (29: the reference's joints at each flow offset,
            `oc_drake.observation.residual_extras`), 0 without; the transformer joins each offset's to its
            flow frame's token.
    """

    flow_frames: int = NUM_OFFSETS
    flow_frame_size: int = FRAME_SIZE
    history_frames: int = HISTORY
    history_frame_size: int = FRAME_OBS_SIZE
    privileged_size: int = sum(size for _, size in CRITIC_BLOCKS)
    residual_frame_size: int = 0

    @property
    def base_size(self) -> int:
        """Length of the flow and history blocks (1229 for the G1)."""
        return self.flow_frames * self.flow_frame_size + self.history_frames * self.history_frame_size

    @property
    def policy_size(self) -> int:
        """Length of the policy observation (1229 for the G1; 1548 with the residual block)."""
        return self.base_size + self.flow_frames * self.residual_frame_size

    @property
    def critic_size(self) -> int:
        """Length of the critic observation, policy then privileged (1241 for the G1)."""
        return self.policy_size + self.privileged_size


G1_LAYOUT = ObservationLayout()
"""The CF-Track layout of `oc_drake.observation` (1229 policy, 1241 critic)."""
G1_RESIDUAL_LAYOUT = ObservationLayout(residual_frame_size=g1.NUM_JOINTS)
"""The layout with residual actions: the reference's joints at the flow offsets follow (1548 policy, 1560 critic)."""


def layout_for(action_mode: str) -> ObservationLayout:
    """The G1 observation layout of ``action_mode`` (``absolute``: `G1_LAYOUT`; ``residual``: `G1_RESIDUAL_LAYOUT`)."""
    return G1_RESIDUAL_LAYOUT if uses_reference(action_mode) else G1_LAYOUT


@dataclass(frozen=True)
class BodySpec:
    """The shape of a network body (what `configs.NetworkConfig` resolves to).

    Attributes:
        kind: ``"transformer"`` (tokens over the observation blocks) or ``"mlp"`` (the whole vector).
        width: token width of the transformer.
        layers: transformer encoder layers.
        heads: attention heads (``width`` must be a multiple of it).
        feedforward: width of each encoder layer's feedforward block.
        hidden: hidden sizes of the ELU MLP (the transformer's head, or the whole MLP body).
    """

    kind: Literal["transformer", "mlp"] = "transformer"
    width: int = 128
    layers: int = 3
    heads: int = 8
    feedforward: int = 256
    hidden: tuple[int, ...] = (512, 256, 128)


def _elu_mlp(sizes: tuple[int, ...], output: int) -> nn.Sequential:
    modules: list[nn.Module] = []
    for a, b in zip(sizes[:-1], sizes[1:], strict=True):
        modules += [nn.Linear(a, b), nn.ELU()]
    modules.append(nn.Linear(sizes[-1], output))
    return nn.Sequential(*modules)


class TokenTransformer(nn.Module):
    """(B, D) observation -> (B, output): tokens per observation block, a transformer encoder, mean pool, MLP head.

    Its parameter names (``flow_embed``, ``history_embed``, ``position``, ``encoder``, ``head``) are those of
    `oc_drake.policy.model.TransformerActor`; with ``privileged=True`` it adds ``privileged_embed`` and one token.

    Args:
        layout: where the blocks sit in the observation.
        spec: width, layers, heads, feedforward and head sizes.
        output: output size.
        privileged: whether the input carries the critic's privileged values after the policy observation.
    """

    def __init__(self, layout: ObservationLayout, spec: BodySpec, output: int, *, privileged: bool) -> None:
        super().__init__()
        self.flow_frames = layout.flow_frames
        self.flow_frame_size = layout.flow_frame_size
        self.history_frames = layout.history_frames
        self.history_frame_size = layout.history_frame_size
        self.privileged = privileged
        tokens = layout.flow_frames + layout.history_frames + (1 if privileged else 0)
        self.residual_frame_size = layout.residual_frame_size
        self.flow_embed = nn.Linear(layout.flow_frame_size + layout.residual_frame_size, spec.width)
        self.history_embed = nn.Linear(layout.history_frame_size, spec.width)
        self.privileged_embed = nn.Linear(layout.privileged_size, spec.width) if privileged else None
        self.position = nn.Parameter(torch.zeros(tokens, spec.width))
        layer = nn.TransformerEncoderLayer(
            spec.width, spec.heads, dim_feedforward=spec.feedforward, batch_first=True, dropout=0.0
        )
        self.encoder = nn.TransformerEncoder(layer, spec.layers, enable_nested_tensor=False)
        self.head = _elu_mlp((spec.width, *spec.hidden), output)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Outputs for a batch of (normalized) observations."""
        n_flow = self.flow_frames * self.flow_frame_size
        n_base = n_flow + self.history_frames * self.history_frame_size
        n_policy = n_base + self.flow_frames * self.residual_frame_size
        flow = obs[:, :n_flow].reshape(-1, self.flow_frames, self.flow_frame_size)
        history = obs[:, n_flow:n_base].reshape(-1, self.history_frames, self.history_frame_size)
        if self.residual_frame_size:
            residual = obs[:, n_base:n_policy].reshape(-1, self.flow_frames, self.residual_frame_size)
            flow = torch.cat([flow, residual], dim=-1)
        parts = [self.flow_embed(flow), self.history_embed(history)]
        if self.privileged_embed is not None:
            parts.append(self.privileged_embed(obs[:, n_policy:]).unsqueeze(1))
        tokens = torch.cat(parts, dim=1) + self.position
        return self.head(self.encoder(tokens).mean(dim=1))


class MlpBody(nn.Module):
    """(B, D) observation -> (B, output) through an ELU MLP.

    Args:
        inputs: input size D.
        spec: its ``hidden`` sizes are used.
        output: output size.
    """

    def __init__(self, inputs: int, spec: BodySpec, output: int) -> None:
        super().__init__()
        self.head = _elu_mlp((inputs, *spec.hidden), output)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Outputs for a batch of (normalized) observations."""
        return self.head(obs)


def _make_body(layout: ObservationLayout, spec: BodySpec, output: int, *, privileged: bool) -> nn.Module:
    if spec.kind == "transformer":
        return TokenTransformer(layout, spec, output, privileged=privileged)
    if spec.kind == "mlp":
        return MlpBody(layout.critic_size if privileged else layout.policy_size, spec, output)
    raise ValueError(f"network.kind: must be 'transformer' or 'mlp', got {spec.kind!r}")


def _normalizer(size: int, enabled: bool) -> nn.Module:
    return EmpiricalNormalization(size) if enabled else nn.Identity()


class PolicyNet(nn.Module):
    """The exportable actor: (B, 1229) raw observations -> (B, 29) mean actions, normalization inside.

    Args:
        layout: the observation layout.
        spec: the body.
        actions: action size.
        normalize: whether to keep a running mean / std normalizer in front of the body.
    """

    def __init__(
        self, layout: ObservationLayout, spec: BodySpec, *, actions: int = g1.NUM_JOINTS, normalize: bool = True
    ) -> None:
        super().__init__()
        self.obs_size = layout.policy_size
        self.actions = actions
        self.normalizer = _normalizer(layout.policy_size, normalize)
        self.body = _make_body(layout, spec, actions, privileged=False)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Mean actions for a batch of raw observations."""
        return self.body(self.normalizer(obs))


class ValueNet(nn.Module):
    """The critic's value function: (B, 1241) raw critic observations -> (B, 1), normalization inside.

    Args:
        layout: the observation layout.
        spec: the body.
        normalize: whether to keep a running mean / std normalizer in front of the body.
    """

    def __init__(self, layout: ObservationLayout, spec: BodySpec, *, normalize: bool = True) -> None:
        super().__init__()
        self.obs_size = layout.critic_size
        self.normalizer = _normalizer(layout.critic_size, normalize)
        self.body = _make_body(layout, spec, 1, privileged=True)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Values for a batch of raw critic observations."""
        return self.body(self.normalizer(obs))


class _RslModel(nn.Module):
    """The part of rsl-rl-lib 5.5's model interface that PPO calls and a feed-forward model answers trivially."""

    is_recurrent: bool = False

    def reset(self, dones: torch.Tensor | None = None, hidden_state: object = None) -> None:
        """No recurrent state to reset."""

    def get_hidden_state(self) -> None:
        """No recurrent state."""
        return None

    def detach_hidden_state(self, dones: torch.Tensor | None = None) -> None:
        """No recurrent state."""


class Actor(_RslModel):
    """The policy as rsl-rl's PPO drives it: a Gaussian around `PolicyNet` with a learned std per action.

    Args:
        layout: the observation layout.
        spec: the body.
        actions: action size.
        init_std: initial standard deviation of every action (the paper: 1.0).
        normalize: observation normalization.
    """

    def __init__(
        self,
        layout: ObservationLayout,
        spec: BodySpec,
        *,
        actions: int = g1.NUM_JOINTS,
        init_std: float = 1.0,
        normalize: bool = True,
    ) -> None:
        super().__init__()
        self.obs_groups = [POLICY_GROUP]
        self.policy = PolicyNet(layout, spec, actions=actions, normalize=normalize)
        self.distribution = GaussianDistribution(actions, init_std=init_std, std_type="scalar", learn_std=True)

    def _input(self, obs: TensorDict | torch.Tensor) -> torch.Tensor:
        return obs if isinstance(obs, torch.Tensor) else obs[POLICY_GROUP]

    def forward(
        self,
        obs: TensorDict | torch.Tensor,
        masks: torch.Tensor | None = None,
        hidden_state: object = None,
        stochastic_output: bool = False,
    ) -> torch.Tensor:
        """Mean actions, or (``stochastic_output``) samples from the Gaussian, whose parameters are then kept."""
        mean = self.policy(self._input(obs))
        if not stochastic_output:
            return mean
        self.distribution.update(mean)
        return self.distribution.sample()

    @property
    def output_mean(self) -> torch.Tensor:
        """Mean of the last distribution."""
        return self.distribution.mean

    @property
    def output_std(self) -> torch.Tensor:
        """Standard deviation of the last distribution (or of the parameter before any)."""
        if self.distribution._distribution is None:
            return self.distribution.std_param.detach()
        return self.distribution.std

    @property
    def output_entropy(self) -> torch.Tensor:
        """(B,) entropy of the last distribution, summed over actions."""
        return self.distribution.entropy

    @property
    def output_distribution_params(self) -> tuple[torch.Tensor, ...]:
        """(mean, std) of the last distribution."""
        return self.distribution.params

    def get_output_log_prob(self, outputs: torch.Tensor) -> torch.Tensor:
        """(B,) log-probability of ``outputs`` under the last distribution."""
        return self.distribution.log_prob(outputs)

    def get_kl_divergence(self, old_params: tuple[torch.Tensor, ...], new_params: tuple[torch.Tensor, ...]) -> torch.Tensor:
        """(B,) KL(old || new) of two Gaussians given as (mean, std)."""
        return self.distribution.kl_divergence(old_params, new_params)

    def update_normalization(self, obs: TensorDict | torch.Tensor) -> None:
        """Fold a batch of raw observations into the running mean / std (train mode only)."""
        normalizer = self.policy.normalizer
        if isinstance(normalizer, EmpiricalNormalization):
            normalizer.update(self._input(obs))

    def export_module(self) -> PolicyNet:
        """A CPU copy of `PolicyNet` in eval mode: (B, 1229) -> (B, 29) mean actions, normalizer inside."""
        module = copy.deepcopy(self.policy).to("cpu")
        module.eval()
        return module


class Critic(_RslModel):
    """The value function as rsl-rl's PPO drives it: `ValueNet` over the policy and privileged groups.

    Args:
        layout: the observation layout.
        spec: the body.
        normalize: observation normalization.
    """

    def __init__(self, layout: ObservationLayout, spec: BodySpec, *, normalize: bool = True) -> None:
        super().__init__()
        self.obs_groups = [POLICY_GROUP, PRIVILEGED_GROUP]
        self.value = ValueNet(layout, spec, normalize=normalize)

    def _input(self, obs: TensorDict | torch.Tensor) -> torch.Tensor:
        if isinstance(obs, torch.Tensor):
            return obs
        return torch.cat([obs[POLICY_GROUP], obs[PRIVILEGED_GROUP]], dim=-1)

    def forward(
        self,
        obs: TensorDict | torch.Tensor,
        masks: torch.Tensor | None = None,
        hidden_state: object = None,
        stochastic_output: bool = False,
    ) -> torch.Tensor:
        """(B, 1) values."""
        return self.value(self._input(obs))

    def update_normalization(self, obs: TensorDict | torch.Tensor) -> None:
        """Fold a batch of raw critic observations into the running mean / std (train mode only)."""
        normalizer = self.value.normalizer
        if isinstance(normalizer, EmpiricalNormalization):
            normalizer.update(self._input(obs))
