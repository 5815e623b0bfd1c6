"""``python -m train play``: a trained CF-Track policy in the MuJoCo training env, as a Meshcat replay and a summary.

``python -m train play --checkpoint CKPT --out DIR [--task stand|walk-to|locomotion] [--seed N] [--steps N]
[--worlds K]`` builds the training env (`train.env.factory.make_tracking_env`) with the policy's action mode,
runs ``--steps`` policy steps (50 Hz) in ``--worlds`` worlds with deterministic actions (the policy's mean), and
writes into ``--out``:

- ``replay.html``: a self-contained Meshcat recording of world ``--replay-world`` (default 0), the robot's
  trajectory drawn through Drake's Meshcat from the G1 model (`oc_drake.planning.output.replay_from_arrays`, the
  path ``oc-drake plan`` writes its replay with). When an episode ends the world starts a new one at once, so the
  recording jumps back to the start pose there.
- ``play.json``: the settings and, per world, the steps, the falls, the time-outs, the mean reward per step and
  every episode (its first and last step, length, outcome and return); `summarize` computes them.

``CKPT`` is a training checkpoint (``latest.pt``, ``model_<iteration>.pt``; read with ``torch.load(...,
weights_only=True)``, the actor rebuilt from the config it carries, as `train.export` does) or an ONNX policy
file (`oc_drake.systems.policy_executor.load_executor_policy`: its metadata names the action mode). The task and
the episode length come from a checkpoint's config unless ``--task`` / ``--episode-length`` say otherwise; an
ONNX file carries neither, so it plays ``stand`` for 500 steps an episode unless told. The paper's domain
randomization and pushes are off unless ``--randomization``; the assist is off unless ``--assist-scale S``.

A user's mistake (no such checkpoint, a file that is neither kind, an ``--out`` that is a file or a folder that is
not empty, a bad number) ends with exit code 2 and one line ``error: <flag>: <reason>``, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import stat
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from oc_drake.errors import OcDrakeError, UsageError

EXIT_USAGE = 2
"""Exit code of a user's mistake."""
TASKS = ("stand", "walk-to", "locomotion")
"""The tasks ``--task`` takes (`train.env.factory.TASKS`; a test keeps the two equal)."""
ONNX_TASK = "stand"
"""The task an ONNX policy plays unless ``--task`` says otherwise (the file does not name one)."""
ONNX_EPISODE_LENGTH = 500
"""Policy steps an episode of an ONNX policy lasts unless ``--episode-length`` says otherwise (10 s)."""

_ESCAPES = re.compile(r"\x1b\[[0-9;]*[A-Za-z]|[\x00-\x08\x0b-\x1f\x7f]")
"""Terminal escape sequences and control characters, which an error line leaves out."""

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class _Parser(argparse.ArgumentParser):
    """argparse, but its errors are one line in the project's form (exit code 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_USAGE, f"error: {self.prog}: {message}\n")


def _whole(text: str, minimum: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < minimum:
        raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {text!r}")
    return value


def _positive(text: str) -> int:
    return _whole(text, 1)


def _non_negative(text: str) -> int:
    return _whole(text, 0)


def _scale(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {text!r}") from None
    if not (math.isfinite(value) and 0.0 <= value <= 1.0):
        raise argparse.ArgumentTypeError(f"must lie in [0, 1], got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The ``python -m train play`` argument parser."""
    parser = _Parser(
        prog="python -m train play",
        description=(
            "Run a trained CF-Track policy (a training checkpoint .pt, or an ONNX policy file) in the MuJoCo training "
            "env with deterministic actions, and write replay.html (a Meshcat recording of one world) and play.json "
            "(steps, falls, time-outs, mean reward, per world) into --out."
        ),
    )
    parser.add_argument("--checkpoint", type=Path, required=True, help="a training checkpoint (.pt) or a policy file (.onnx)")
    parser.add_argument("--out", type=Path, required=True, help="the folder to write (new, or empty)")
    parser.add_argument(
        "--task", choices=TASKS, default=None, help=f"the env's task (default: the checkpoint's; {ONNX_TASK} for ONNX)"
    )
    parser.add_argument("--seed", type=_non_negative, default=0, help="the env's seed (default 0)")
    parser.add_argument(
        "--steps", type=_positive, default=None, help="policy steps at 50 Hz (default: one episode, --episode-length)"
    )
    parser.add_argument("--worlds", type=_positive, default=1, help="worlds run side by side (default 1)")
    parser.add_argument(
        "--episode-length",
        type=_positive,
        default=None,
        help=f"policy steps before a time-out (default: the checkpoint's; {ONNX_EPISODE_LENGTH} for ONNX)",
    )
    parser.add_argument("--randomization", action="store_true", help="the paper's domain randomization and pushes")
    parser.add_argument("--assist-scale", type=_scale, default=0.0, help="the pelvis assist's scale, in [0, 1] (default 0: off)")
    parser.add_argument("--replay-world", type=_non_negative, default=0, help="the world replay.html shows (default 0)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


# ------------------------------------------------------------------------------------------------ the policy


@dataclass(frozen=True)
class PlayPolicy:
    """A policy ready to act in the env, deterministically.

    Attributes:
        act: ``act(obs)``: (K, I) float32 policy observations (a CPU tensor) -> (K, 29) mean actions (a tensor).
        action_mode: ``absolute`` or ``residual`` (`oc_drake.actions`).
        kind: ``checkpoint`` (a training checkpoint) or ``onnx`` (a policy file).
        task: the task its config trained on; None for an ONNX file.
        episode_length: its config's episode length, policy steps; None for an ONNX file.
        source: what ``play.json`` says about where it came from (the file, the iteration and recipe of a checkpoint).
    """

    act: Callable[[Any], Any]
    action_mode: str
    kind: str
    task: str | None
    episode_length: int | None
    source: dict[str, Any]


def _is_torch_archive(path: Path) -> bool:
    """Whether ``path`` starts as ``torch.save`` writes (a zip, or a legacy pickle)."""
    try:
        with path.open("rb") as f:
            head = f.read(4)
    except OSError:
        return False
    return head.startswith((b"PK\x03\x04", b"PK\x05\x06")) or (len(head) >= 2 and head[0] == 0x80 and 2 <= head[1] <= 5)


def _checkpoint_policy(path: Path) -> PlayPolicy:
    import torch

    from train.export import actor_from_checkpoint

    state, cfg, actor = actor_from_checkpoint(path)
    where = str(path)
    if cfg.env.kind != "tracking":
        raise UsageError("--checkpoint", f"{where!r}: its actor was trained on the {cfg.env.kind} env, not the tracking env")
    module = actor.export_module()

    def act(obs: torch.Tensor) -> torch.Tensor:
        with torch.inference_mode():
            return module(obs)

    source = {"path": where, "kind": "checkpoint", "iteration": int(state.get("iteration", 0)), "recipe": cfg.name}
    return PlayPolicy(act, cfg.env.action_mode, "checkpoint", cfg.env.task, cfg.env.episode_length, source)


def _onnx_policy(path: Path) -> PlayPolicy:
    import torch

    from oc_drake.errors import InvalidPolicyError
    from oc_drake.systems.policy_executor import load_executor_policy

    try:
        policy = load_executor_policy(path)
    except InvalidPolicyError as e:
        raise UsageError("--checkpoint", str(e)) from None

    def act(obs: torch.Tensor) -> torch.Tensor:
        return torch.from_numpy(policy(obs.numpy()))

    source = {"path": str(path), "kind": "onnx"}
    return PlayPolicy(act, policy.metadata.action_mode, "onnx", None, None, source)


def load_play_policy(path: Path) -> PlayPolicy:
    """The policy in ``path``: a training checkpoint when it is a torch archive (a zip or a pickle), else ONNX.

    A ``.pt`` or ``.pth`` file that is no torch archive is refused as a checkpoint, not read as ONNX.

    Raises:
        UsageError: for ``--checkpoint``: no such file, a folder, a file that is neither kind, or weights that
            do not make an actor of the tracking env's layout.
    """
    if not path.exists():
        raise UsageError("--checkpoint", f"{str(path)!r}: no such file")
    if not path.is_file():
        raise UsageError("--checkpoint", f"{str(path)!r}: not a regular file")
    if _is_torch_archive(path):
        return _checkpoint_policy(path)
    if path.suffix.lower() in (".pt", ".pth"):
        raise UsageError(
            "--checkpoint", f"{str(path)!r}: not a training checkpoint (torch.save writes a zip archive; this file is not one)"
        )
    return _onnx_policy(path)


# ------------------------------------------------------------------------------------------------- the run


@dataclass(frozen=True)
class PlayRecord:
    """What a play recorded: T policy steps of K worlds, and the trajectory of the replayed world.

    Attributes:
        rewards: (T, K) each world's reward at each step.
        terminations: (T, K) the env ended the world's episode at that step as a failure (a fall; an object lost).
        time_outs: (T, K) the env cut the world's episode at that step (its length, or its reference's end).
        time: (T + 1,) s, the start and every step, 0.02 s apart.
        pelvis_position: (T + 1, 3) the replayed world's pelvis position, m (after a reset: the new episode's start).
        pelvis_quaternion: (T + 1, 4) its pelvis orientation (w, x, y, z).
        joint_positions: (T + 1, 29) its joints, canonical order, rad.
        object_names: the M movable objects of its scene.
        object_poses: (T + 1, M, 7) their positions (m) and quaternions (w, x, y, z).
        scene: its scene (`oc_drake.models.scene.SceneSpec`).
    """

    rewards: FloatArray
    terminations: BoolArray
    time_outs: BoolArray
    time: FloatArray
    pelvis_position: FloatArray
    pelvis_quaternion: FloatArray
    joint_positions: FloatArray
    object_names: tuple[str, ...]
    object_poses: FloatArray
    scene: Any


def run_play(
    policy: PlayPolicy,
    *,
    task: str,
    steps: int,
    worlds: int,
    seed: int,
    episode_length: int,
    randomization: bool = False,
    assist_scale: float = 0.0,
    replay_world: int = 0,
    progress: bool = False,
) -> PlayRecord:
    """Run ``policy`` for ``steps`` policy steps in ``worlds`` worlds of ``task`` 's training env.

    Raises:
        UsageError: for ``--replay-world``, a world that is not among ``worlds``.
    """
    import torch
    from tqdm import tqdm

    from oc_drake.adapters import MujocoRobotAdapter
    from oc_drake.models.mujoco_builder import BASE_JOINT
    from oc_drake.timing import CONTROL_PERIOD_S
    from train.env.factory import make_tracking_env

    if replay_world >= worlds:
        raise UsageError("--replay-world", f"must be below --worlds {worlds}, got {replay_world}")
    env = make_tracking_env(
        task=task,
        num_envs=worlds,
        seed=seed,
        action_mode=policy.action_mode,
        episode_length=episode_length,
        assist=assist_scale > 0.0,
        randomization=randomization,
        threads=min(2, worlds),
    )
    env.set_assist_scale(assist_scale)
    layout = env.backend.layout
    adapter = MujocoRobotAdapter(env.backend.template.model, BASE_JOINT)
    scene = env.backend.world_scene(replay_world).scene
    object_columns = layout.object_pose_columns()
    qpos = np.zeros((steps + 1, layout.nq))
    rewards = np.zeros((steps, worlds))
    terminations = np.zeros((steps, worlds), dtype=bool)
    time_outs = np.zeros((steps, worlds), dtype=bool)

    falls = cut = 0
    obs = env.reset()
    qpos[0] = env.backend.qpos()[replay_world]
    with tqdm(total=steps, disable=not progress, dynamic_ncols=True, desc="play", unit="step") as bar:
        for k in range(steps):
            actions = policy.act(obs["policy"])
            obs, reward, _, extras = env.step(torch.as_tensor(actions, dtype=torch.float32))
            rewards[k] = reward.to("cpu", torch.float64).numpy()
            terminations[k] = extras["terminations"].to("cpu").numpy()
            time_outs[k] = extras["time_outs"].to("cpu").numpy()
            qpos[k + 1] = env.backend.qpos()[replay_world]
            falls += int(terminations[k].sum())
            cut += int(time_outs[k].sum())
            bar.update(1)
            bar.set_postfix(falls=falls, time_outs=cut, refresh=False)
    state = adapter.from_vectors(qpos, np.zeros((steps + 1, layout.nv)))
    return PlayRecord(
        rewards=rewards,
        terminations=terminations,
        time_outs=time_outs,
        time=np.arange(steps + 1, dtype=np.float64) * CONTROL_PERIOD_S,
        pelvis_position=state.base_position,
        pelvis_quaternion=state.base_quaternion,
        joint_positions=state.joint_positions,
        object_names=tuple(layout.object_names),
        object_poses=qpos[:, object_columns],
        scene=scene,
    )


def summarize(rewards: FloatArray, terminations: BoolArray, time_outs: BoolArray) -> list[dict[str, Any]]:
    """Per world: its steps, falls, time-outs, mean reward per step, return and episodes.

    Pure numpy. Step ``k`` (1-based) ends a world's episode where ``terminations`` (a fall) or ``time_outs`` is
    set at row ``k - 1``; the next episode starts after it. An episode is ``{"first_step", "last_step",
    "length", "outcome", "return"}`` with the outcome ``fall``, ``time_out`` or ``running`` (the steps after the
    last end, when there are any).

    Args:
        rewards: (T, K) rewards.
        terminations: (T, K) episode ends that are failures.
        time_outs: (T, K) episode ends that are time-outs.

    Raises:
        ValueError: the arrays' shapes differ, or a step is both a termination and a time-out.
    """
    rewards = np.asarray(rewards, dtype=np.float64)
    terminations = np.asarray(terminations, dtype=bool)
    time_outs = np.asarray(time_outs, dtype=bool)
    if rewards.ndim != 2 or terminations.shape != rewards.shape or time_outs.shape != rewards.shape:
        raise ValueError(
            f"rewards, terminations, time_outs: expected one (T, K) shape, got {rewards.shape}, "
            f"{terminations.shape}, {time_outs.shape}"
        )
    both = np.argwhere(terminations & time_outs)
    if len(both):
        raise ValueError(f"terminations, time_outs: step {both[0][0] + 1} of world {both[0][1]} is both")
    steps, worlds = rewards.shape
    summary = []
    for w in range(worlds):
        episodes = []
        first = 1
        for end in np.flatnonzero(terminations[:, w] | time_outs[:, w]).tolist():
            outcome = "fall" if terminations[end, w] else "time_out"
            episodes.append(_episode(first, end + 1, outcome, rewards[first - 1 : end + 1, w]))
            first = end + 2
        if first <= steps:
            episodes.append(_episode(first, steps, "running", rewards[first - 1 :, w]))
        summary.append(
            {
                "world": w,
                "steps": steps,
                "falls": int(terminations[:, w].sum()),
                "time_outs": int(time_outs[:, w].sum()),
                "mean_reward": float(rewards[:, w].mean()) if steps else 0.0,
                "return": float(rewards[:, w].sum()),
                "episodes": episodes,
            }
        )
    return summary


def _episode(first: int, last: int, outcome: str, rewards: FloatArray) -> dict[str, Any]:
    return {
        "first_step": first,
        "last_step": last,
        "length": last - first + 1,
        "outcome": outcome,
        "return": float(rewards.sum()),
    }


def write_replay(record: PlayRecord, path: Path) -> None:
    """Write ``record`` 's trajectory as a self-contained Meshcat recording (`replay_from_arrays`) to ``path``."""
    import logging

    from oc_drake.planning.output import replay_from_arrays

    logger = logging.getLogger("drake")  # Meshcat's "listening at http://..." line: nobody is served here
    level = logger.level
    logger.setLevel(max(level, logging.WARNING))
    try:
        replay_from_arrays(
            record.scene,
            record.time,
            record.pelvis_position,
            record.pelvis_quaternion,
            record.joint_positions,
            record.object_names,
            record.object_poses,
            path,
        )
    finally:
        logger.setLevel(level)


# --------------------------------------------------------------------------------------------- the command


def check_out(out: Path) -> None:
    """``--out`` must be a new folder (under a writable one) or an empty one; links are not followed.

    Raises:
        UsageError: for ``--out``: a symbolic link, a file, a folder that holds something or that cannot be
            written, or a new folder that cannot be made.
    """
    shown = repr(str(out))
    try:
        info = os.lstat(out)
    except FileNotFoundError:
        info = None
    except OSError as e:
        raise UsageError("--out", f"cannot use {shown}: {e.strerror or e}") from None
    if info is None:
        parent = next(p for p in out.absolute().parents if os.path.lexists(p))
        if not parent.is_dir():
            raise UsageError("--out", f"cannot create {shown}: {str(parent)!r} is not a folder")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise UsageError("--out", f"cannot create {shown}: {str(parent)!r} is not writable")
        return
    if stat.S_ISLNK(info.st_mode):
        raise UsageError("--out", f"{shown} is a symbolic link; give a real folder (links are not followed)")
    if not stat.S_ISDIR(info.st_mode):
        raise UsageError("--out", f"{shown} is a file; give a new or empty folder")
    if not os.access(out, os.W_OK | os.X_OK):
        raise UsageError("--out", f"{shown} is not writable")
    try:
        entries = sorted(os.listdir(out))
    except OSError as e:
        raise UsageError("--out", f"cannot read {shown}: {e.strerror or e}") from None
    if entries:
        shown_entries = ", ".join(entries[:3]) + (", ..." if len(entries) > 3 else "")
        count = f"{len(entries)} {'entry' if len(entries) == 1 else 'entries'}"
        raise UsageError("--out", f"{shown} is not empty ({count}: {shown_entries}); give a new or empty folder")


def play(
    checkpoint: Path,
    out: Path,
    *,
    task: str | None = None,
    seed: int = 0,
    steps: int | None = None,
    worlds: int = 1,
    episode_length: int | None = None,
    randomization: bool = False,
    assist_scale: float = 0.0,
    replay_world: int = 0,
    progress: bool = False,
) -> dict[str, Any]:
    """The command: load, run, write ``replay.html`` and ``play.json`` into ``out``; returns what play.json holds.

    ``None`` for ``task``, ``episode_length`` or ``steps``: the checkpoint's task and episode length (`ONNX_TASK`,
    `ONNX_EPISODE_LENGTH` for an ONNX file), one episode's steps.

    Raises:
        UsageError: naming the flag (see `load_play_policy`, `check_out`, `run_play`).
    """
    check_out(out)
    if replay_world >= worlds:
        raise UsageError("--replay-world", f"must be below --worlds {worlds}, got {replay_world}")
    policy = load_play_policy(checkpoint)
    task = task or policy.task or ONNX_TASK
    if task not in TASKS:
        raise UsageError("--task", f"the checkpoint's task {task!r} has no env here; give one of {', '.join(TASKS)}")
    episode_length = episode_length or policy.episode_length or ONNX_EPISODE_LENGTH
    steps = steps or episode_length
    record = run_play(
        policy,
        task=task,
        steps=steps,
        worlds=worlds,
        seed=seed,
        episode_length=episode_length,
        randomization=randomization,
        assist_scale=assist_scale,
        replay_world=replay_world,
        progress=progress,
    )
    per_world = summarize(record.rewards, record.terminations, record.time_outs)
    summary: dict[str, Any] = {
        "checkpoint": policy.source,
        "task": task,
        "action_mode": policy.action_mode,
        "seed": seed,
        "steps": steps,
        "worlds": worlds,
        "episode_length": episode_length,
        "control_period_s": float(record.time[1] - record.time[0]),
        "randomization": randomization,
        "assist_scale": assist_scale,
        "deterministic": True,
        "replay_world": replay_world,
        "falls": sum(w["falls"] for w in per_world),
        "time_outs": sum(w["time_outs"] for w in per_world),
        "mean_reward": float(record.rewards.mean()),
        "per_world": per_world,
    }
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError("--out", f"cannot create {str(out)!r}: {e.strerror or e}") from None
    write_replay(record, out / "replay.html")
    (out / "play.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def _one_line(text: str) -> str:
    """``text`` on one line, without terminal escape sequences (torch's messages carry some)."""
    return " ".join(_ESCAPES.sub("", text).split())


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``python -m train play``; returns the exit code (0, or 2 with one ``error:`` line on stderr)."""
    args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        summary = play(
            args.checkpoint,
            args.out,
            task=args.task,
            seed=args.seed,
            steps=args.steps,
            worlds=args.worlds,
            episode_length=args.episode_length,
            randomization=args.randomization,
            assist_scale=args.assist_scale,
            replay_world=args.replay_world,
            progress=not args.no_progress,
        )
    except OcDrakeError as e:
        print(f"error: {_one_line(str(e))}", file=sys.stderr)
        return EXIT_USAGE
    print(
        f"wrote {args.out / 'replay.html'} and {args.out / 'play.json'}: {summary['task']}, {summary['worlds']} worlds x "
        f"{summary['steps']} steps, falls {summary['falls']}, time-outs {summary['time_outs']}, "
        f"mean reward {summary['mean_reward']:.4f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
