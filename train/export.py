"""``python -m train export``: a training checkpoint as a policy file the Drake policy executor runs.

``python -m train export --checkpoint model_<iter>.pt --out policy.onnx`` reads the checkpoint with
``torch.load(..., weights_only=True)`` (tensors and plain types only: nothing in the file runs),
rebuilds the actor from the config the checkpoint carries (as `train.runner.Runner` builds it),
loads its weights, and writes `train.networks.Actor.export_module` (the mean action, the
observation normalizer inside) with `oc_drake.policy.model.export_onnx` and the metadata of the
config's action mode (`oc_drake.policy.metadata.executor_metadata`: the joint order, the
observation layout, the action scale, the gains, 50 Hz). ``oc-drake run --executor policy
--checkpoint policy.onnx`` then runs it.

A user's mistake (no such checkpoint, a file that is not one, weights that do not fit their
config, an actor whose input is not the layout of its action mode, an unusable ``--out``) ends
with exit code 2 and one line ``error: <flag>: <reason>``.
"""

from __future__ import annotations

import argparse
import os
import stat
import sys
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from oc_drake.errors import OcDrakeError, UsageError

EXIT_USAGE = 2
"""Exit code of a user's mistake."""


class _Parser(argparse.ArgumentParser):
    """argparse, but its errors are one line in the project's form (exit code 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_USAGE, f"error: {self.prog}: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The ``python -m train export`` argument parser."""
    parser = _Parser(
        prog="python -m train export",
        description=(
            "Export the actor of a training checkpoint (model_<iteration>.pt, read with weights_only=True) as an "
            "ONNX policy file with its metadata, for oc-drake run --executor policy --checkpoint FILE."
        ),
    )
    parser.add_argument("--checkpoint", type=Path, required=True, help="the training checkpoint (.pt)")
    parser.add_argument("--out", type=Path, required=True, help="the policy file to write (.onnx; a file there is replaced)")
    return parser


def _first_line(error: BaseException, limit: int = 160) -> str:
    lines = [line.strip() for line in str(error).strip().splitlines() if line.strip()]
    text = lines[0] if lines else type(error).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _bad(path: Path, reason: str) -> UsageError:
    return UsageError("--checkpoint", f"{str(path)!r}: {reason}")


def read_checkpoint(path: Path) -> Mapping[str, Any]:
    """The checkpoint at ``path`` read with ``torch.load(..., weights_only=True)`` on the CPU.

    Raises:
        UsageError: for ``--checkpoint``: no such file, a file torch's restricted unpickler refuses
            (any pickle that would build an object or call a function), or not a training checkpoint.
    """
    import torch

    from train.runner import CHECKPOINT_FORMAT

    if not path.is_file():
        raise _bad(path, "no such file" if not path.exists() else "not a regular file")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - torch raises UnpicklingError, RuntimeError, EOFError, ... for bad files
        raise _bad(path, f"not a weights-only training checkpoint ({_first_line(e)})") from None
    if not isinstance(state, Mapping) or state.get("format") != CHECKPOINT_FORMAT:
        raise _bad(path, f"not a {CHECKPOINT_FORMAT} checkpoint (python -m train train writes them)")
    for key, kind in (("config", str), ("actor", Mapping)):
        if not isinstance(state.get(key), kind):
            raise _bad(path, f"its {key!r} entry is missing or not a {kind.__name__}")
    return state


def actor_from_checkpoint(path: Path) -> tuple[Mapping[str, Any], Any, Any]:
    """The checkpoint at ``path`` (`read_checkpoint`), its validated config and its actor, rebuilt as the runner builds it.

    Returns:
        (the checkpoint's entries, its `train.configs.TrainConfig`, its `train.networks.Actor` with the weights loaded).

    Raises:
        UsageError: for ``--checkpoint``: see `read_checkpoint`; a config that is not a training config; weights that
            do not fit the config's network.
    """
    from oc_drake.models import g1
    from train import configs
    from train.networks import G1_LAYOUT, Actor, BodySpec, layout_for

    with warnings.catch_warnings():  # torch warns about a pickle's protocol before refusing it: the error says enough
        warnings.simplefilter("ignore")
        state = read_checkpoint(path)
    try:
        cfg = configs.validate(configs.from_json(state["config"]))
    except (OcDrakeError, ValueError, TypeError, KeyError) as e:
        raise _bad(path, f"its config is not a training config ({_first_line(e)})") from None
    net = cfg.network
    spec = BodySpec(net.kind, net.width, net.layers, net.heads, net.feedforward, tuple(net.hidden))
    try:
        layout = layout_for(cfg.env.action_mode) if cfg.env.kind == "tracking" else G1_LAYOUT
        actor = Actor(layout, spec, actions=g1.NUM_JOINTS, init_std=net.init_std, normalize=net.obs_normalization)
        actor.load_state_dict(dict(state["actor"]))
    except (RuntimeError, ValueError, TypeError) as e:
        raise _bad(path, f"its actor weights do not fit its config's network ({_first_line(e)})") from None
    return state, cfg, actor


def export_checkpoint(checkpoint: Path, out: Path) -> dict[str, Any]:
    """Write the actor of ``checkpoint`` to the policy file ``out``; what was written (iteration, recipe, mode, sizes).

    Raises:
        UsageError: for ``--checkpoint`` (see `actor_from_checkpoint`; an actor whose input size is not its action
            mode's layout) or ``--out``.
    """
    from oc_drake.policy.metadata import executor_metadata
    from oc_drake.policy.model import export_onnx

    _check_out(out)
    state, cfg, actor = actor_from_checkpoint(checkpoint)
    module = actor.export_module()
    metadata = executor_metadata(cfg.env.action_mode)
    if module.obs_size != metadata.input_size:
        raise _bad(
            checkpoint,
            f"the actor takes {module.obs_size} observations; a policy with {cfg.env.action_mode} actions reads "
            f"{metadata.input_size} ({', '.join(name for name, _ in metadata.observation_blocks[-1:])} last)",
        )
    export_onnx(module, out, metadata)
    return {
        "iteration": int(state.get("iteration", 0)),
        "recipe": cfg.name,
        "action_mode": metadata.action_mode,
        "input_size": metadata.input_size,
        "output_size": metadata.output_size,
    }


def _check_out(out: Path) -> None:
    """``--out`` may be a new file in an existing folder, or a regular file to replace; never a folder or a link."""
    try:
        info = os.lstat(out)
    except FileNotFoundError:
        info = None
    except OSError as e:
        raise UsageError("--out", f"cannot use {str(out)!r}: {e.strerror or e}") from None
    if info is not None:
        if stat.S_ISLNK(info.st_mode):
            raise UsageError("--out", f"{str(out)!r} is a symbolic link; give a real file (links are not followed)")
        if not stat.S_ISREG(info.st_mode):
            raise UsageError("--out", f"{str(out)!r} is {'a folder' if stat.S_ISDIR(info.st_mode) else 'not a regular file'}")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise UsageError("--out", f"cannot create {str(out)!r}: {str(parent)!r} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UsageError("--out", f"cannot create {str(out)!r}: {str(parent)!r} is not writable")


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``python -m train export``; returns the exit code (0, or 2 with one ``error:`` line on stderr)."""
    args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        done = export_checkpoint(args.checkpoint, args.out)
    except OcDrakeError as e:
        message = " ".join(str(e).split())
        print(f"error: {message}", file=sys.stderr)
        return EXIT_USAGE
    print(
        f"wrote {args.out}: the {done['recipe']} actor of iteration {done['iteration']}, {done['action_mode']} actions, "
        f"{done['input_size']} observations -> {done['output_size']} actions"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
