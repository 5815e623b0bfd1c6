"""The evaluation protocol: which episodes an eval runs, fixed by the task, the seed and the episode's index.

The paper evaluates every method on the same randomized episodes (its appendix, "Evaluation
Protocol"): five seeds of 200 episodes, the same object poses, geometries and targets for each
method. `episode` draws episode ``index`` of ``seed`` for a task from
``np.random.default_rng([TASK_CODES[task], seed, index])`` and nothing else, so the list is the
same whatever the executor, the number of workers, the backend or the order episodes run in.

How each task draws its episodes:

- ``carry-box`` (the paper's protocol): the robot at the origin facing a uniform heading; the box's
  centre x, y uniform in [-5, 5] m (redrawn within `CARRY_MIN_START_DISTANCE_M` of the robot), its
  length, width and height each uniform in [0.20, 0.50] m, its heading uniform; its centre height
  uniform from its half-height to 0.8 m. A box whose bottom lies `MIN_SUPPORT_HEIGHT_M` or more
  above the floor stands on a table of that height (0.7 m square, the box near its edge on the
  robot's side), a lower one on the floor. The target: on the floor, x, y uniform in [-5, 5] m, at
  least `CARRY_MIN_GOAL_DISTANCE_M` from the box and clear of the table.
- ``push-suitcase`` (the paper's protocol: the suitcase's pose and the target direction): the
  suitcase 1 to 2.5 m from the robot at a uniform bearing and heading, its target 0.8 to 1.8 m
  away in a direction uniform over the whole circle (the robot first turns it to face the goal).
- ``relocate-ball``, ``slide-box``, ``kick-ball``: the planner's scenario generator
  (`oc_drake.planning.scenarios.random_scenario`) from the episode's scenario seed (`_sub_seed`:
  distinct for every episode of a seed, and below 1,000,000, where training never draws).
- chaining tasks (`oc_drake.tasks.chains.CHAIN_TASKS`): `oc_drake.tasks.chains.chain_scenario`
  the same way (random layouts and, for ``stack-boxes``, the boxes' order as the layout gives it).
- ``stand``, ``walk-to``: `oc_drake.tasks.locomotion.locomotion_scenario` the same way.
- ``protocol-i`` (the paper's long-horizon protocol I, single-object sequential goals): one
  0.3 x 0.3 x 0.25 m box 1.5 m ahead of the robot and `LONG_ROUNDS` carries of it, each target
  uniform within 3 m of the origin and 1 to 2.5 m from the previous one. The run lasts its time limit.
- ``protocol-iii`` (multi-object sequential goals): five boxes of sides uniform in [0.22, 0.36] m on 5
  of `LONG_SLOTS` places around the robot; `LONG_ROUNDS` carries, the boxes in a random order
  round after round, each to a random free place. (Protocol II, which moves the object to a new
  start between rounds, needs the run loop to move objects between stages: not built.)

Pure: numpy only (the scene and task types), no simulator.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from oc_drake.errors import UsageError
from oc_drake.models.scene import SceneSpec, scene_from_dict
from oc_drake.planning.goals import Goal
from oc_drake.planning.scenarios import box_object, pose_dict, random_scenario
from oc_drake.tasks.chains import CHAIN_TASKS, chain_scenario
from oc_drake.tasks.locomotion import LOCOMOTION_TASKS, LocomotionTask, locomotion_scenario
from oc_drake.tasks.stages import single_skill_task
from oc_drake.tasks.task import Stage, Target, Task

SKILL_TASKS: tuple[str, ...] = ("carry-box", "relocate-ball", "push-suitcase", "slide-box", "kick-ball")
LONG_TASKS: tuple[str, ...] = ("protocol-i", "protocol-iii")
"""The paper's long-horizon protocols I (one box, goal after goal) and III (five boxes, goal after goal)."""
EVAL_TASKS: tuple[str, ...] = (*SKILL_TASKS, *CHAIN_TASKS, *LOCOMOTION_TASKS, *LONG_TASKS)
"""Every task `episode` draws."""
TASK_CODES: dict[str, int] = {name: i for i, name in enumerate(EVAL_TASKS)}
"""Each task's first word of its episodes' seed sequence (so two tasks never share a draw)."""

CARRY_XY_RANGE_M = (-5.0, 5.0)
"""Range of the box's centre x and of its y, m (the paper)."""
CARRY_SIDE_RANGE_M = (0.20, 0.50)
"""Range of each of the box's length, width and height, m (the paper)."""
CARRY_MAX_CENTRE_HEIGHT_M = 0.8
"""The box's centre height is uniform from its half-height to this, m (the paper)."""
MIN_SUPPORT_HEIGHT_M = 0.05
"""A box whose bottom would lie lower than this stands on the floor: a support thinner than 5 cm is a plate, m."""
CARRY_MIN_START_DISTANCE_M = 1.2
"""The box's centre lies at least this far from the robot's start, m (redrawn otherwise)."""
CARRY_MIN_GOAL_DISTANCE_M = 1.0
"""The target lies at least this far from the box's start, m."""
TABLE_SIDE_M = 0.7
"""Edge of the square table under a raised box, m."""
TABLE_CLEARANCE_M = 0.8
"""The target lies at least this far from the table's centre, m."""
EVAL_SCENARIO_SEEDS = 1_000_000
"""Scenario seeds below this are evaluation seeds (training draws its scenarios above them)."""
LONG_ROUNDS = 200
"""Goals (stages) of a long-horizon episode: more than a run of 60 simulated minutes completes (it ends at its time limit)."""
LONG_SLOTS = 10
"""Protocol III: places on a circle where boxes start and go (a box goes to a free one)."""
LONG_SLOT_RADIUS_M = 2.5
"""... the circle's radius, m (neighbouring places 1.5 m apart)."""
MAX_REDRAWS = 1000
"""Redraws of a rejected position at most (a draw is rejected with probability below 0.2)."""


@dataclass(frozen=True)
class Episode:
    """One evaluation episode: what it is and how to rebuild it.

    Attributes:
        task: the task's name (one of `EVAL_TASKS`).
        seed: the evaluation seed.
        index: the episode's index within the seed, from 0.
        scene: the scene, as `SceneSpec.to_dict` writes it.
        task_spec: the task: ``{"goal": ...}`` for a locomotion task, else the stages.
        digest: the first 16 hex digits of the SHA-256 of ``scene`` and ``task_spec`` (two episodes
            with the same digest are the same episode).
    """

    task: str
    seed: int
    index: int
    scene: dict[str, Any]
    task_spec: dict[str, Any]
    digest: str

    @property
    def key(self) -> tuple[int, int]:
        """``(seed, index)``: the episode's place in an eval."""
        return (self.seed, self.index)


def check_task(task: str) -> str:
    """``task`` if `episode` draws it, else a `UsageError` for ``--task``."""
    if task not in EVAL_TASKS:
        raise UsageError("--task", f"unknown task {task!r} (known: {', '.join(EVAL_TASKS)})")
    return task


def episode(task: str, seed: int, index: int) -> Episode:
    """Episode ``index`` of ``seed`` for ``task`` (see the module docstring).

    Raises:
        UsageError: an unknown task, or a negative seed or index.
    """
    check_task(task)
    for name, value in (("--seeds", seed), ("--episodes", index)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
            raise UsageError(name, f"must be a non-negative integer, got {value!r}")
    rng = np.random.default_rng([TASK_CODES[task], int(seed), int(index)])
    scene, built = _draw(task, rng, _sub_seed(task, int(seed), int(index)))
    scene_d = scene.to_dict()
    spec = _task_spec(built)
    text = json.dumps({"scene": scene_d, "task": spec}, sort_keys=True)
    return Episode(task, int(seed), int(index), scene_d, spec, hashlib.sha256(text.encode()).hexdigest()[:16])


def episodes(task: str, seeds: list[int], count: int) -> list[Episode]:
    """Episodes 0 to ``count - 1`` of each seed, seed after seed."""
    return [episode(task, s, i) for s in seeds for i in range(count)]


def build(ep: Episode) -> tuple[SceneSpec, Task | LocomotionTask]:
    """The scene and task of ``ep`` (the same objects `episode` drew)."""
    scene = scene_from_dict(ep.scene)
    rng = np.random.default_rng([TASK_CODES[ep.task], ep.seed, ep.index])
    _, task = _draw(
        ep.task, rng, _sub_seed(ep.task, ep.seed, ep.index)
    )  # the draw is cheap; rebuilding it avoids a second task format
    return scene, task


def _task_spec(task: Task | LocomotionTask) -> dict[str, Any]:
    if isinstance(task, LocomotionTask):
        return {"name": task.name, "goal": None if task.goal is None else [float(v) for v in task.goal]}
    return {
        "name": task.name,
        "stages": [
            {
                "object": s.object,
                "skill": s.skill,
                "target": {
                    "type": s.target.type,
                    "xy": list(s.target.position_xy),
                    "radius": s.target.radius,
                    "yaw": s.target.yaw,
                },
                "support": s.support,
            }
            for s in task.stages
        ],
    }


@functools.lru_cache(maxsize=64)
def _seed_order(task: str, seed: int) -> np.ndarray:
    return np.random.default_rng([TASK_CODES[task], seed, 1]).permutation(EVAL_SCENARIO_SEEDS)


def _sub_seed(task: str, seed: int, index: int) -> int:
    """The scenario seed of episode ``index`` of ``seed`` for a generator that takes one integer.

    Episode ``index`` of a seed gets element ``index`` of a permutation (fixed by the task and the
    seed) of the evaluation scenario seeds, 0 to `EVAL_SCENARIO_SEEDS` - 1, which training never
    uses (`train.references.TRAINING_SEED_BASE`): no two episodes of a seed share a scene.
    """
    if index >= EVAL_SCENARIO_SEEDS:
        raise UsageError("--episodes", f"at most {EVAL_SCENARIO_SEEDS} episodes per seed, got index {index}")
    return int(_seed_order(task, seed)[index])


def _draw(task: str, rng: np.random.Generator, scenario_seed: int) -> tuple[SceneSpec, Task | LocomotionTask]:
    if task == "carry-box":
        return _carry_box(rng)
    if task == "push-suitcase":
        return _push_suitcase(rng)
    if task in SKILL_TASKS:
        scene, goal = random_scenario(task, scenario_seed)
        return scene, single_skill_task(goal)
    if task in CHAIN_TASKS:
        return chain_scenario(task, scenario_seed)
    if task == "protocol-i":
        return _protocol_i(rng)
    if task == "protocol-iii":
        return _protocol_iii(rng)
    return locomotion_scenario(task, scenario_seed)


def _uniform_xy(rng: np.random.Generator, reject: Any) -> np.ndarray:
    for _ in range(MAX_REDRAWS):
        xy = rng.uniform(*CARRY_XY_RANGE_M, 2)
        if not reject(xy):
            return xy
    raise RuntimeError("no position drawn: the rejection test refuses the whole range")  # a bug, not a user's error


def _carry_box(rng: np.random.Generator) -> tuple[SceneSpec, Task]:
    robot_yaw = float(rng.uniform(-math.pi, math.pi))
    box_xy = _uniform_xy(rng, lambda xy: float(np.linalg.norm(xy)) < CARRY_MIN_START_DISTANCE_M)
    size = [float(v) for v in rng.uniform(*CARRY_SIDE_RANGE_M, 3)]
    box_yaw = float(rng.uniform(-math.pi, math.pi))
    centre_z = float(rng.uniform(size[2] / 2, CARRY_MAX_CENTRE_HEIGHT_M))
    base = centre_z - size[2] / 2
    objects: list[dict[str, Any]] = []
    table_xy = None
    if base >= MIN_SUPPORT_HEIGHT_M:
        # The box near the table's edge that faces the robot (the robot cannot stand in the table).
        toward = -box_xy / max(float(np.linalg.norm(box_xy)), 1e-9)
        axes = [np.array([math.cos(box_yaw), math.sin(box_yaw)]), np.array([-math.sin(box_yaw), math.cos(box_yaw)])]
        i, sign = max(((i, s) for i in (0, 1) for s in (1.0, -1.0)), key=lambda a: float(a[1] * axes[a[0]] @ toward))
        table_xy = box_xy - sign * axes[i] * max(TABLE_SIDE_M / 2 - size[i] / 2 - 0.02, 0.0)
        objects.append(
            {
                "name": "table",
                "kind": "table",
                "size": [TABLE_SIDE_M, TABLE_SIDE_M, base],
                "pose": pose_dict(table_xy, base / 2, box_yaw),
            }
        )
    else:
        base = 0.0
    objects.append(box_object("box", box_xy, size, box_yaw, base=base))

    def bad_goal(xy: np.ndarray) -> bool:
        if float(np.linalg.norm(xy - box_xy)) < CARRY_MIN_GOAL_DISTANCE_M:
            return True
        return table_xy is not None and float(np.linalg.norm(xy - table_xy)) < TABLE_CLEARANCE_M

    goal_xy = _uniform_xy(rng, bad_goal)
    scene = scene_from_dict({"name": "carry-box-eval", "robot": {"position": [0.0, 0.0], "yaw": robot_yaw}, "objects": objects})
    return scene, single_skill_task(Goal("carry-box", "box", goal_xy))


def _push_suitcase(rng: np.random.Generator) -> tuple[SceneSpec, Task]:
    robot_yaw = float(rng.uniform(-math.pi, math.pi))
    bearing = float(rng.uniform(-math.pi, math.pi))
    xy = float(rng.uniform(1.0, 2.5)) * np.array([math.cos(bearing), math.sin(bearing)])
    size = [float(rng.uniform(0.25, 0.4)), float(rng.uniform(0.4, 0.55)), float(rng.uniform(0.6, 0.75))]
    yaw = float(rng.uniform(-math.pi, math.pi))
    direction = float(rng.uniform(-math.pi, math.pi))
    goal_xy = xy + float(rng.uniform(0.8, 1.8)) * np.array([math.cos(direction), math.sin(direction)])
    scene = scene_from_dict(
        {
            "name": "push-suitcase-eval",
            "robot": {"position": [0.0, 0.0], "yaw": robot_yaw},
            "objects": [box_object("suitcase", xy, size, yaw, mass=6.0, kind="suitcase")],
        }
    )
    return scene, single_skill_task(Goal("push-suitcase", "suitcase", goal_xy))


def _carry_stage(name: str, xy: np.ndarray) -> Stage:
    return Stage(name, "carry-box", Target("pose", (float(xy[0]), float(xy[1]))))


def _protocol_i(rng: np.random.Generator) -> tuple[SceneSpec, Task]:
    box_xy = np.array([1.5, 0.0])
    stages = []
    previous = box_xy
    for _ in range(LONG_ROUNDS):
        for _ in range(MAX_REDRAWS):
            xy = rng.uniform(-3.0, 3.0, 2)
            if float(np.linalg.norm(xy)) <= 3.0 and 1.0 <= float(np.linalg.norm(xy - previous)) <= 2.5:
                break
        stages.append(_carry_stage("box", xy))
        previous = xy
    scene = scene_from_dict(
        {
            "name": "protocol-i",
            "robot": {"position": [0.0, 0.0], "yaw": 0.0},
            "objects": [box_object("box", box_xy, [0.3, 0.3, 0.25], float(rng.uniform(-0.5, 0.5)))],
        }
    )
    return scene, Task("protocol-i", "object_transfer", tuple(stages))


def _protocol_iii(rng: np.random.Generator) -> tuple[SceneSpec, Task]:
    angles = 2 * math.pi * np.arange(LONG_SLOTS) / LONG_SLOTS
    slots = LONG_SLOT_RADIUS_M * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    start = rng.choice(LONG_SLOTS, 5, replace=False)
    names = [f"box{k}" for k in range(5)]
    objects = [
        box_object(name, slots[slot], [float(v) for v in rng.uniform(0.22, 0.36, 3)], float(rng.uniform(-math.pi, math.pi)))
        for name, slot in zip(names, start, strict=True)
    ]
    where = dict(zip(names, (int(v) for v in start), strict=True))
    stages: list[Stage] = []
    while len(stages) < LONG_ROUNDS:
        for k in rng.permutation(5):
            free = sorted(set(range(LONG_SLOTS)) - set(where.values()))
            slot = int(rng.choice(free))
            where[names[k]] = slot
            stages.append(_carry_stage(names[k], slots[slot]))
    scene = scene_from_dict({"name": "protocol-iii", "robot": {"position": [0.0, 0.0], "yaw": 0.0}, "objects": objects})
    return scene, Task("protocol-iii", "object_transfer", tuple(stages[:LONG_ROUNDS]))
