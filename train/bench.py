"""``python -m train bench [--json]`` (or ``python -m train.bench``): the training env's policy steps per second against bare physics, same run.

Figures (CPU backend, ``--threads`` rollout threads, ``--worlds`` worlds of one carry-box
scene, the ``stand`` episodes, random actions drawn from a standard normal, the paper's reward
(`train.env.reward.PaperReward`), every observation built; ``--randomization`` adds the paper's
domain randomization, `train.env.domain.PaperRandomization`):

- ``env_steps_per_s``: `TrackingEnv.step` calls times worlds, per second.
- ``raw_physics_steps_per_s``: the same backend's worlds stepped bare (``mujoco.rollout``,
  4 physics steps per call) from the state each env round started at, with the controls the
  env computed in that round replayed (the first physics step's and the others', as the env
  gave them: the same physics, without the env's work), in physics
  steps per second divided by the 4 substeps: the ceiling of ``env_steps_per_s``.
- ``ratio``: the median over rounds of each round's env rate over its bare rate (the pairs
  share the machine's load of the moment), goal at least 0.5, aim 0.8.
- ``physics_share``: the env's own physics time over its whole step time, summed over the timed
  steps: the same ratio measured within the same steps (no pairing of rounds), which the
  machine's load moves less.
- ``profile_ms``: the env's time per step by phase (physics, measure, observation, flow, ...).

Env and bare rounds alternate (``--rounds`` of ``--steps`` policy steps each) and each figure
is the median over rounds, so the machine's load moves both alike. ``--assist`` turns the
pelvis assist on (one rollout call per physics step, the wrench computed in between);
``--compare-threads`` also times Python threads over one ``MjData`` per world (``mj_step``,
the batched arrays gathered), the alternative to ``rollout`` (docs/performance.md).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np
import torch

from oc_drake.models.mujoco_builder import build_mujoco_model
from oc_drake.planning.scenarios import random_scenario
from oc_drake.timing import SUBSTEPS
from train.env.backend import CpuBackend
from train.env.domain import PaperRandomization
from train.env.env import EnvConfig, TrackingEnv
from train.env.episodes import StandSource

GOAL_RATIO = 0.5
AIM_RATIO = 0.8


def _raw_round(backend: CpuBackend, start_state: np.ndarray, controls: list[tuple[np.ndarray, np.ndarray]]) -> float:
    """Seconds to replay ``controls`` (per policy step: the first physics step's and the others' (N, nu)) bare from ``start_state``; the backend's state is kept."""
    saved = backend.state()
    backend.set_state(start_state)
    start = time.perf_counter()
    for first, ctrl in controls:
        backend.step(ctrl, SUBSTEPS, first_ctrl=first)
    wall = time.perf_counter() - start
    backend.set_state(saved)
    return wall


class _ThreadedWorlds:
    """The alternative to ``rollout``: ``threads`` Python threads, each stepping its share of one ``MjData`` per world.

    After each policy step the batched arrays the env reads (qpos, qvel, sensordata) are gathered
    from the ``MjData`` s, as a backend would have to.
    """

    def __init__(self, model: mujoco.MjModel, state: np.ndarray, threads: int) -> None:
        self.model = model
        self.datas = [mujoco.MjData(model) for _ in range(len(state))]
        for d, s in zip(self.datas, state, strict=True):
            mujoco.mj_setState(model, d, s, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        self.threads = threads
        n = len(state)
        self.qpos = np.zeros((n, model.nq))
        self.qvel = np.zeros((n, model.nv))
        self.sensors = np.zeros((n, model.nsensordata))

    def _work(self, lo: int, hi: int, first: np.ndarray, ctrl: np.ndarray) -> None:
        m = self.model
        for i in range(lo, hi):
            d = self.datas[i]
            for s in range(SUBSTEPS):
                d.ctrl[:] = first[i] if s == 0 else ctrl[i]
                mujoco.mj_step(m, d)

    def step(self, controls: tuple[np.ndarray, np.ndarray]) -> None:
        first, ctrl = controls
        n = len(self.datas)
        bounds = np.linspace(0, n, self.threads + 1).astype(int)
        workers = [threading.Thread(target=self._work, args=(bounds[i], bounds[i + 1], first, ctrl)) for i in range(self.threads)]
        for w in workers:
            w.start()
        for w in workers:
            w.join()
        for i, d in enumerate(self.datas):
            self.qpos[i] = d.qpos
            self.qvel[i] = d.qvel
            self.sensors[i] = d.sensordata


def run(
    *,
    worlds: int = 256,
    threads: int = 2,
    steps: int = 5,
    rounds: int = 15,
    assist: bool = False,
    randomization: bool = False,
    compare_threads: bool = False,
    seed: int = 0,
) -> dict[str, Any]:
    """Measure and return the figures (see the module docstring)."""
    scene, _ = random_scenario("carry-box", seed)
    mscene = build_mujoco_model(scene)
    backend = CpuBackend([mscene] * worlds, threads=threads)
    env = TrackingEnv(
        backend,
        StandSource(scene),
        EnvConfig(assist=assist, action_mode="residual" if assist else "absolute", seed=seed),
        randomization=PaperRandomization(worlds) if randomization else None,
    )
    generator = torch.Generator().manual_seed(seed)
    env.reset()
    for _ in range(steps):  # warm-up: caches, first falls
        env.step(torch.randn(worlds, env.num_actions, generator=generator))
    env.reset_profile()
    env_rates, raw_rates, thread_rates = [], [], []
    env_steps = 0
    env_wall = 0.0
    for _ in range(rounds):
        round_start = backend.state()
        controls = []
        actions = [torch.randn(worlds, env.num_actions, generator=generator) for _ in range(steps)]
        start = time.perf_counter()
        for a in actions:
            first = env._previous_ctrl.copy()
            env.step(a)
            controls.append((first, env._ctrl.copy()))
        wall = time.perf_counter() - start
        env_rates.append(worlds * steps / wall)
        env_wall += wall
        env_steps += steps
        raw_rates.append(worlds * steps / _raw_round(backend, round_start, controls))
        if compare_threads:
            stepper = _ThreadedWorlds(backend.template.model, round_start, threads)
            start = time.perf_counter()
            for pair in controls:
                stepper.step(pair)
            thread_rates.append(worlds * steps / (time.perf_counter() - start))
    backend.close()
    env_rate, raw_rate = statistics.median(env_rates), statistics.median(raw_rates)
    ratios = [e / r for e, r in zip(env_rates, raw_rates, strict=True)]
    out: dict[str, Any] = {
        "env_steps_per_s": round(env_rate, 1),
        "raw_physics_steps_per_s": round(raw_rate, 1),
        "ratio": round(statistics.median(ratios), 3),
        "physics_share": round(env.profile.get("physics", 0.0) / env_wall, 3),
        "goal_ratio": GOAL_RATIO,
        "aim_ratio": AIM_RATIO,
        "worlds": worlds,
        "threads": threads,
        "assist": assist,
        "randomization": randomization,
        "reward": "paper",
        "rounds": rounds,
        "steps_per_round": steps,
        "env_steps_per_s_rounds": [round(r, 1) for r in env_rates],
        "raw_physics_steps_per_s_rounds": [round(r, 1) for r in raw_rates],
        "ratio_rounds": [round(r, 3) for r in ratios],
        "profile_ms": {k: round(v / env_steps * 1e3, 3) for k, v in sorted(env.profile.items(), key=lambda kv: -kv[1])},
    }
    if compare_threads:
        out["threads_physics_steps_per_s"] = round(statistics.median(thread_rates), 1)
        out["threads_physics_steps_per_s_rounds"] = [round(r, 1) for r in thread_rates]
        out["rollout_over_threads"] = round(statistics.median([r / t for r, t in zip(raw_rates, thread_rates, strict=True)]), 3)
    return out


class _NoPhysics(CpuBackend):
    """`CpuBackend` whose step leaves the state as it is: the env's own (host) work without physics."""

    def step(self, ctrl: np.ndarray, substeps: int, wrench: Any = None, *, first_ctrl: np.ndarray | None = None) -> None:
        if wrench is not None:
            for s in range(substeps):
                wrench(s, self.qpos(), self.qvel())


def host_only(*, worlds: int = 1024, steps: int = 20, assist: bool = False, seed: int = 0) -> dict[str, Any]:
    """The env's time per policy step without physics (``--host-only``): the numpy cores, rewards, copies.

    The robots stand still on a backend that does not step (no falls, no resets): what every policy
    step costs on the host whatever the backend, and what cores on the device would take over.
    """
    scene, _ = random_scenario("carry-box", seed)
    backend = _NoPhysics([build_mujoco_model(scene)] * worlds, threads=0)
    env = TrackingEnv(backend, StandSource(scene), EnvConfig(assist=assist, action_mode="residual" if assist else "absolute"))
    env.reset()
    actions = torch.zeros(worlds, env.num_actions)
    env.step(actions)
    env.reset_profile()
    start = time.perf_counter()
    for _ in range(steps):
        env.step(actions)
    wall = time.perf_counter() - start
    return {
        "host_ms_per_step": round(wall / steps * 1e3, 3),
        "host_us_per_world_step": round(wall / steps / worlds * 1e6, 3),
        "worlds": worlds,
        "assist": assist,
        "profile_ms": {k: round(v / steps * 1e3, 3) for k, v in sorted(env.profile.items(), key=lambda kv: -kv[1])},
    }


def build_parser(prog: str = "python -m train.bench") -> argparse.ArgumentParser:
    """The ``python -m train bench`` argument parser."""
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0] if __doc__ else None)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--worlds", type=int, default=256, help="worlds (default 256)")
    parser.add_argument("--threads", type=int, default=2, help="rollout threads (default 2)")
    parser.add_argument("--steps", type=int, default=5, help="policy steps per round (default 5)")
    parser.add_argument("--rounds", type=int, default=15, help="alternating env and bare rounds (default 15)")
    parser.add_argument("--assist", action="store_true", help="the pelvis assist on (residual actions)")
    parser.add_argument("--randomization", action="store_true", help="the paper's domain randomization on")
    parser.add_argument(
        "--host-only", action="store_true", help="the env's own time per step on a backend that does not step (no physics)"
    )
    parser.add_argument("--compare-threads", action="store_true", help="also time Python threads over MjData with mj_step")
    parser.add_argument("--seed", type=int, default=0, help="scene, env and action seed (default 0)")
    return parser


def main(argv: Sequence[str] | None = None, prog: str = "python -m train.bench") -> int:
    """The command line: prints the figures (one JSON object with ``--json``); returns the exit status."""
    parser = build_parser(prog)
    args = parser.parse_args(list(argv) if argv is not None else None)
    for name in ("worlds", "threads", "steps", "rounds"):
        if getattr(args, name) < (0 if name == "threads" else 1):
            parser.error(f"--{name}: must be positive, got {getattr(args, name)}")
    if args.host_only:
        result = host_only(worlds=args.worlds, steps=args.steps * args.rounds, assist=args.assist, seed=args.seed)
        print(json.dumps(result) if args.json else "\n".join(f"{k}: {v}" for k, v in result.items()))
        return 0
    result = run(
        worlds=args.worlds,
        threads=args.threads,
        steps=args.steps,
        rounds=args.rounds,
        assist=args.assist,
        randomization=args.randomization,
        compare_threads=args.compare_threads,
        seed=args.seed,
    )
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key}: {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
