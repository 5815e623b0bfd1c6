"""``python -m train.train_cli --config NAME [--out DIR] [--resume CKPT] [overrides]``: train CF-Track.

``--config`` picks a recipe of `train.configs` (``smoke``, ``cpu``, ``paper``); every field of it can then be
overridden with tyro's flags, ``--ppo.gamma 0.98``, ``--env.num-envs 512``, ``--network.hidden 256 256``,
``--amp.no-enabled`` (``--help`` lists them all with the recipe's values). ``--resume CKPT`` continues a run: its
config comes from the checkpoint unless ``--config`` is given, overrides still apply, and the logs go on in the
checkpoint's folder unless ``--out`` says otherwise. Without ``--out`` a new run writes to
``runs/train/<name>-<time>/``. A mistake ends with exit code 2 and one line ``error: <field>: <reason>``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import tyro

from oc_drake.errors import OcDrakeError
from train import configs
from train.configs import TrainConfig, TrainingConfigError


class _Parser(argparse.ArgumentParser):
    """argparse, but a mistake is one line in the project's form (exit code 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"error: {self.prog}: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The fixed flags of ``python -m train train`` (the recipe's field overrides are tyro's, `resolve`)."""
    parser = _Parser(prog="python -m train train", add_help=False)
    parser.add_argument("--config", choices=sorted(configs.CONFIGS), default=None)
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--resume", type=Path, default=None)
    return parser


def _checkpoint_config(path: Path) -> TrainConfig:
    import torch

    if not path.is_file():
        raise TrainingConfigError("--resume", f"no file {str(path)!r}")
    state = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(state, dict) or not isinstance(state.get("config"), str):
        raise TrainingConfigError("--resume", f"{str(path)!r} carries no config")
    return configs.from_json(state["config"])


def _tyro_cli(base: TrainConfig, args: list[str], description: str) -> TrainConfig:
    """Tyro's parse of the overrides; its boxed error message becomes the project's one line (exit code 2)."""
    if any(a in ("-h", "--help") for a in args):
        return tyro.cli(TrainConfig, default=base, args=args, prog=build_parser().prog, description=description)
    captured = io.StringIO()
    try:
        with contextlib.redirect_stderr(captured), contextlib.redirect_stdout(captured):
            return tyro.cli(TrainConfig, default=base, args=args, prog=build_parser().prog, description=description)
    except SystemExit as e:
        text = [line.strip("│╭╮╰╯─-| ").strip() for line in captured.getvalue().splitlines()]
        text = [line for line in text if line and not line.startswith(("For full helptext", "Perhaps", "Argument helptext"))]
        reason = next((line for line in text if ":" in line), text[0] if text else "bad option")
        raise TrainingConfigError("overrides", reason[:200]) from e


def resolve(argv: Sequence[str]) -> tuple[TrainConfig, Path, Path | None]:
    """(config, output folder, checkpoint to resume) from the command line."""
    known, rest = build_parser().parse_known_args(list(argv))
    if known.config is None and known.resume is None:
        raise TrainingConfigError("--config", f"required unless --resume is given; one of {', '.join(configs.CONFIGS)}")
    base = configs.make(known.config) if known.config is not None else _checkpoint_config(known.resume)
    description = (
        "Train CF-Track (PPO + AMP). Fixed flags: --config {smoke,cpu,paper}, --out DIR, --resume CKPT; "
        f"the overrides below show the values of the recipe {base.name!r}."
    )
    cfg = configs.validate(_tyro_cli(base, rest, description))
    if known.out is not None:
        out = known.out
    elif known.resume is not None:
        out = known.resume.parent
    else:
        out = Path("runs") / "train" / f"{cfg.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    return cfg, out, known.resume


def main(argv: Sequence[str] | None = None) -> int:
    """Train as the command line says; 0 when the run completed, 2 on a usage or config error, 130 on Ctrl-C (``latest.pt`` saved)."""
    try:
        cfg, out, resume = resolve(sys.argv[1:] if argv is None else argv)
    except OcDrakeError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    from train.runner import Runner, TrainingInterrupted

    try:
        runner = Runner(cfg, out_dir=out, resume=resume)
        last = runner.train()
    except OcDrakeError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except TrainingInterrupted as stop:
        if stop.checkpoint is not None:
            print(
                f"interrupted after iteration {stop.iteration}; saved {stop.checkpoint} (go on with --resume {stop.checkpoint})",
                file=sys.stderr,
            )
        else:
            print(f"interrupted after iteration {stop.iteration} (no --out: nothing saved)", file=sys.stderr)
        return 130
    if runner.dist.is_main:
        print(f"trained to iteration {runner.iteration}: {last if last is not None else out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
