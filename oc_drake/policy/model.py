"""The CF-Track actor: a transformer over contact-flow and history tokens (torch).

Tokens: the 11 contact-flow frames (49 values each) and the 5 history frames (138 each), each
embedded to ``width``, plus a learned position embedding per token; a transformer encoder
(the paper: 3 layers, 8 heads); the mean token through an MLP (the paper's hidden sizes
512, 256, 128) to the 29 actions. Actions are joint-position offsets from the nominal pose in
units of `g1.ACTION_SCALE`. Training (PPO + AMP) is not built yet; a checkpoint with random
weights exercises the executor. The diagram runs the actor from a `torch.export` program
(TorchScript is deprecated in torch 2.13), one thread, under `torch.inference_mode`.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from oc_drake.contact_flow import FRAME_SIZE, NUM_OFFSETS
from oc_drake.models import g1
from oc_drake.observation import FRAME_OBS_SIZE, HISTORY

OBSERVATION_SIZE = NUM_OFFSETS * FRAME_SIZE + HISTORY * FRAME_OBS_SIZE
"""The policy input length (1229)."""


class TransformerActor(nn.Module):
    """(B, 1229) observations -> (B, 29) actions.

    Args:
        width: token width.
        layers: encoder layers.
        heads: attention heads.
        hidden: MLP head sizes.
    """

    def __init__(self, *, width: int = 128, layers: int = 3, heads: int = 8, hidden: tuple[int, ...] = (512, 256, 128)) -> None:
        super().__init__()
        self.offsets: int = NUM_OFFSETS
        self.frame: int = FRAME_SIZE
        self.history: int = HISTORY
        self.history_frame: int = FRAME_OBS_SIZE
        self.flow_embed = nn.Linear(FRAME_SIZE, width)
        self.history_embed = nn.Linear(FRAME_OBS_SIZE, width)
        self.position = nn.Parameter(torch.zeros(NUM_OFFSETS + HISTORY, width))
        layer = nn.TransformerEncoderLayer(width, heads, dim_feedforward=2 * width, batch_first=True, dropout=0.0)
        self.encoder = nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)
        sizes = (width, *hidden)
        mlp: list[nn.Module] = []
        for a, b in zip(sizes[:-1], sizes[1:], strict=True):
            mlp += [nn.Linear(a, b), nn.ELU()]
        mlp.append(nn.Linear(sizes[-1], g1.NUM_JOINTS))
        self.head = nn.Sequential(*mlp)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Actions for a batch of observations."""
        n = self.offsets * self.frame
        flow = obs[:, :n].reshape(-1, self.offsets, self.frame)
        history = obs[:, n:].reshape(-1, self.history, self.history_frame)
        tokens = torch.cat([self.flow_embed(flow), self.history_embed(history)], dim=1) + self.position
        return self.head(self.encoder(tokens).mean(dim=1))


def export_policy(model: nn.Module, path: Path) -> None:
    """Save ``model`` with `torch.export` (a ``.pt2`` program: what the diagram runs, no training code to load it).

    The batch size is left free, so the same file serves one env in the diagram and N in the env.
    """
    model.eval()
    example = torch.zeros(2, OBSERVATION_SIZE)
    program = torch.export.export(model, (example,), dynamic_shapes=({0: torch.export.Dim.AUTO},))
    torch.export.save(program, str(path))


def random_checkpoint(path: Path, *, seed: int = 0) -> Path:
    """An exported actor with random weights (for exercising the executor before training exists)."""
    torch.manual_seed(seed)
    export_policy(TransformerActor(), path)
    return path


class ExportedPolicy:
    """An exported actor loaded for inference: one thread, no autograd, float32 in, float64 out.

    Args:
        path: the ``.pt2`` file written by `export_policy`.
    """

    def __init__(self, path: Path) -> None:
        if not Path(path).is_file():
            raise FileNotFoundError(f"checkpoint: no file {str(path)!r}")
        torch.set_num_threads(1)
        self.module = torch.export.load(str(path)).module()

    def __call__(self, obs):  # type: ignore[no-untyped-def]
        """(1229,) or (B, 1229) numpy observation -> (29,) or (B, 29) numpy actions."""
        import numpy as np

        x = torch.as_tensor(np.atleast_2d(obs), dtype=torch.float32)
        with torch.inference_mode():
            y = self.module(x).double().numpy()
        return y[0] if np.ndim(obs) == 1 else y
