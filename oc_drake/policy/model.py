"""The CF-Track actor: a transformer over contact-flow and history tokens (torch).

Tokens: the 11 contact-flow frames (49 values each) and the 5 history frames (138 each), each
embedded to ``width``, plus a learned position embedding per token; a transformer encoder
(the paper: 3 layers, 8 heads); the mean token through an MLP (the paper's hidden sizes
512, 256, 128) to the 29 actions. Actions are joint-position offsets from the nominal pose in
units of `g1.ACTION_SCALE`. Training (PPO + AMP) is not built yet; `random_checkpoint` writes a
policy file with random weights to exercise the executor.

Two files, two uses. A policy file (`export_onnx`) is ONNX with `PolicyMetadata`: what the Drake
executor and anyone given a policy runs (`oc_drake.policy.onnx_policy.load_policy`: no code from the
file runs). A training checkpoint (`save_training_checkpoint`) is a torch state dict, read back only
with ``torch.load(..., weights_only=True)``, which refuses anything but tensors and plain containers.
"""

from __future__ import annotations

import logging
import os
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import torch
from torch import nn

from oc_drake.contact_flow import FRAME_SIZE, NUM_OFFSETS
from oc_drake.errors import InvalidPolicyError
from oc_drake.models import g1
from oc_drake.observation import FRAME_OBS_SIZE, HISTORY
from oc_drake.policy.metadata import METADATA_KEY, PolicyMetadata, executor_metadata
from oc_drake.policy.onnx_policy import MAX_POLICY_BYTES, load_policy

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


@contextmanager
def _quiet_exporter() -> Iterator[None]:
    """The ONNX exporter without its notes on stderr (missing torchvision, torch-internal deprecations)."""
    logger = logging.getLogger("torch.onnx")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            warnings.simplefilter("ignore", DeprecationWarning)
            yield
    finally:
        logger.setLevel(level)


def export_onnx(actor: nn.Module, path: Path, metadata: PolicyMetadata) -> Path:
    """Write ``actor`` as a policy file: ONNX (opset of `torch.onnx.export` with ``dynamo=True``) plus ``metadata``.

    The batch axis is free, so one file serves one env in the diagram and N in the env. The graph's
    input and output take ``metadata``'s names; ``metadata`` goes, as JSON, under `METADATA_KEY`.
    The file is written whole (a temporary file renamed) and read back with `load_policy` checked
    against ``metadata``.

    Args:
        actor: the module, (B, ``metadata.input_size``) -> (B, ``metadata.output_size``); put in eval mode.
        path: the ``.onnx`` file to write.
        metadata: what the file says about the actor.

    Returns:
        ``path``.
    """
    path = Path(path)
    actor.eval()
    example = torch.zeros(2, metadata.input_size)
    with _quiet_exporter():
        program = torch.onnx.export(
            actor,
            (example,),
            dynamo=True,
            input_names=[metadata.input_name],
            output_names=[metadata.output_name],
            dynamic_shapes=({0: torch.export.Dim("batch")},),
            verbose=False,
        )
    if program is None:  # only without dynamo=True; kept for the type checker
        raise RuntimeError("torch.onnx.export returned no program")
    model = program.model_proto
    for i in reversed(range(len(model.metadata_props))):
        if model.metadata_props[i].key == METADATA_KEY:
            del model.metadata_props[i]
    entry = model.metadata_props.add()
    entry.key = METADATA_KEY
    entry.value = metadata.to_json()
    data = model.SerializeToString()
    if len(data) > MAX_POLICY_BYTES:
        raise InvalidPolicyError(f"the exported actor is {len(data)} bytes, over the {MAX_POLICY_BYTES} a policy file may be")
    partial = path.with_name(path.name + ".partial")
    partial.write_bytes(data)
    os.replace(partial, path)
    load_policy(path, expected=metadata)
    return path


def random_checkpoint(path: Path, *, seed: int = 0) -> Path:
    """A policy file (`export_onnx`, `executor_metadata`) of a `TransformerActor` with random weights from ``seed``.

    Torch's global random state is left as it was.
    """
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        actor = TransformerActor()
    return export_onnx(actor, path, executor_metadata())


def save_training_checkpoint(actor: nn.Module, path: Path) -> Path:
    """Write ``actor``'s state dict (tensors only) with `torch.save`; `load_training_checkpoint` reads it."""
    torch.save(actor.state_dict(), Path(path))
    return Path(path)


def load_training_checkpoint(path: Path, actor: nn.Module | None = None) -> nn.Module:
    """Load a state dict written by `save_training_checkpoint` into ``actor`` (default a new `TransformerActor`).

    The file is read with ``torch.load(..., weights_only=True)``: torch's restricted unpickler, which
    builds tensors and plain containers and refuses any other object, so a crafted file cannot run code.

    Raises:
        InvalidPolicyError: no such file, a file ``weights_only`` refuses, or a state dict that does
            not fit ``actor``.
    """
    where = str(path)
    if not Path(path).is_file():
        raise InvalidPolicyError("no such file", path=where)
    try:
        state = torch.load(Path(path), map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - torch raises UnpicklingError, RuntimeError, ... for bad files
        first = (str(e).strip().splitlines() or [type(e).__name__])[0][:160]
        raise InvalidPolicyError(f"not a weights-only training checkpoint ({first})", path=where) from None
    if not isinstance(state, dict) or not all(isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()):
        raise InvalidPolicyError("not a training checkpoint: expected a state dict (names to tensors)", path=where)
    actor = actor if actor is not None else TransformerActor()
    try:
        actor.load_state_dict(state)
    except RuntimeError as e:
        first = (str(e).strip().splitlines() or ["mismatch"])[0][:160]
        raise InvalidPolicyError(f"the state dict does not fit the actor ({first})", path=where) from None
    return actor
