"""The locomotion tasks of ``oc-drake run``: ``stand`` and ``walk-to``, their random scenes, success and pushes.

- ``stand``: hold the standing contact flow (both feet down, hands off) for the run's duration.
  Success: the robot upright (`oc_drake.tasks.stages.robot_upright`: pelvis above 0.45 m, tilted
  less than 30 degrees) at every control tick of a run of at least `STAND_MIN_DURATION_S`.
- ``walk-to``: CF-Gen's footstep walk to a goal stance (x, y, heading) 1 to 3 m away
  (`oc_drake.planning.walk.LocomotionPlanner`). Success: at the end of the run the pelvis within
  `GOAL_POSITION_TOLERANCE_M` of the goal in x, y, its heading within `GOAL_YAW_TOLERANCE_RAD`,
  the robot upright.

Scenes come from ``--seed``, drawn as the training library draws its locomotion scenarios
(`train.references.make_scenario`): the robot at x, y uniform in [-1, 1] m facing a uniform
heading; the walk's goal at a uniform bearing, 1 to 3 m away, facing a uniform heading. No
objects.

The pushes of ``--disturb push`` are the paper's (its domain-randomization table, as
`train.randomization.RandomizationConfig` has them): every 1 to 3 s (uniform) the pelvis gets
a velocity kick, x and y each uniform in [-0.5, 0.5] m/s, z in [-0.2, 0.2] m/s (`push_schedule`).

Pure: numpy only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from oc_drake.models.scene import SceneSpec, scene_from_dict
from oc_drake.spatial import wrap_angle, yaw_of_quat
from oc_drake.state import RobotState
from oc_drake.tasks.stages import robot_upright
from oc_drake.timing import CONTROL_PERIOD_S

FloatArray = NDArray[np.float64]

LOCOMOTION_TASKS: tuple[str, ...] = ("stand", "walk-to")
"""The tasks for the robot alone."""
STAND_MIN_DURATION_S = 20.0
"""A stand succeeds only over a run at least this long, s (and it is the stand's default duration)."""
WALK_DISTANCE_M: tuple[float, float] = (1.0, 3.0)
"""Range of a ``walk-to`` goal's distance from the start, m."""
GOAL_POSITION_TOLERANCE_M = 0.20
"""A walk ends at its goal with the pelvis this close to the goal's x, y, m."""
GOAL_YAW_TOLERANCE_RAD = math.radians(15)
"""... and its heading this close to the goal's, rad."""
GOAL_HOLD_S = 1.0
"""How long a ``walk-to`` plan holds its last frame after the walk, s (the run settles in it and ends)."""
PUSH_INTERVAL_S: tuple[float, float] = (1.0, 3.0)
"""Time between two pushes, s (uniform)."""
PUSH_VELOCITY_XY: tuple[float, float] = (-0.5, 0.5)
"""Range of the x and of the y velocity a push adds to the pelvis, m/s (uniform, each)."""
PUSH_VELOCITY_Z: tuple[float, float] = (-0.2, 0.2)
"""Range of the z velocity a push adds, m/s (uniform)."""


@dataclass(frozen=True)
class LocomotionStage:
    """The one stage of a locomotion task, as the replanner names it in its events.

    Attributes:
        skill: ``stand`` or ``walk-to``.
        object: what the stage moves: the robot itself.
    """

    skill: str
    object: str = "robot"


@dataclass(frozen=True)
class LocomotionTask:
    """A task for the robot alone (see the module docstring).

    Attributes:
        name: ``stand`` or ``walk-to``.
        duration_s: ``stand``: how long the standing hold lasts, s (the run's duration).
        goal: ``walk-to``: the goal stance, (x m, y m, heading rad); ``None`` for ``stand``.
        task_type: ``locomotion``.
    """

    name: str
    duration_s: float = STAND_MIN_DURATION_S
    goal: tuple[float, float, float] | None = None
    task_type: str = "locomotion"

    def __post_init__(self) -> None:
        if self.name not in LOCOMOTION_TASKS:
            raise ValueError(f"name: expected one of {', '.join(LOCOMOTION_TASKS)}, got {self.name!r}")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"duration_s: expected a positive number of seconds, got {self.duration_s!r}")
        if (self.goal is None) != (self.name == "stand"):
            raise ValueError(
                f"goal: {self.name} {'takes none' if self.name == 'stand' else 'needs (x, y, yaw)'}, got {self.goal!r}"
            )
        if self.goal is not None:
            goal = tuple(float(v) for v in self.goal)
            if len(goal) != 3 or not all(math.isfinite(v) for v in goal):
                raise ValueError(f"goal: expected 3 finite numbers (x, y, yaw), got {self.goal!r}")
            object.__setattr__(self, "goal", goal)

    @property
    def stages(self) -> tuple[LocomotionStage, ...]:
        """The task's one stage."""
        return (LocomotionStage(self.name),)

    def goal_array(self) -> FloatArray:
        """(3,) the goal stance (x, y, yaw); `ValueError` for a stand."""
        if self.goal is None:
            raise ValueError(f"goal: {self.name} has no goal")
        return np.array(self.goal, dtype=np.float64)

    def goal_errors(self, robot: RobotState) -> tuple[float, float]:
        """The pelvis's distance from the goal in x, y (m) and its heading error (rad, absolute) now."""
        goal = self.goal_array()
        distance = float(np.linalg.norm(np.asarray(robot.base_position[:2], dtype=np.float64) - goal[:2]))
        heading = abs(float(wrap_angle(float(yaw_of_quat(robot.base_quaternion)) - goal[2])))
        return distance, heading

    def at_goal(self, robot: RobotState) -> bool:
        """Whether the pelvis is within `GOAL_POSITION_TOLERANCE_M` and `GOAL_YAW_TOLERANCE_RAD` of the goal."""
        distance, heading = self.goal_errors(robot)
        return distance <= GOAL_POSITION_TOLERANCE_M and heading <= GOAL_YAW_TOLERANCE_RAD


def locomotion_scenario(name: str, seed: int, *, duration_s: float = STAND_MIN_DURATION_S) -> tuple[SceneSpec, LocomotionTask]:
    """The scene (the robot alone) and the task ``name`` from ``seed`` (reproducible; see the module docstring).

    Args:
        name: ``stand`` or ``walk-to``.
        seed: the scenario seed.
        duration_s: the stand's duration, s (ignored by ``walk-to``).

    Raises:
        KeyError: ``name`` is not a locomotion task.
    """
    if name not in LOCOMOTION_TASKS:
        raise KeyError(name)
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-1.0, 1.0, 2)
    yaw = float(rng.uniform(-math.pi, math.pi))
    scene = scene_from_dict({"name": f"{name}-{seed}", "robot": {"position": [float(v) for v in xy], "yaw": yaw}})
    if name == "stand":
        return scene, LocomotionTask("stand", duration_s=duration_s)
    distance = float(rng.uniform(*WALK_DISTANCE_M))
    bearing = float(rng.uniform(-math.pi, math.pi))
    goal_xy = xy + distance * np.array([math.cos(bearing), math.sin(bearing)])
    return scene, LocomotionTask("walk-to", goal=(float(goal_xy[0]), float(goal_xy[1]), float(rng.uniform(-math.pi, math.pi))))


def upright_throughout(base_positions: ArrayLike, base_quaternions: ArrayLike) -> bool:
    """Whether `robot_upright` holds at every sample: (T, 3) pelvis positions (m) and (T, 4) quaternions (w, x, y, z)."""
    p = np.asarray(base_positions, dtype=np.float64).reshape(-1, 3)
    q = np.asarray(base_quaternions, dtype=np.float64).reshape(-1, 4)
    if len(p) != len(q):
        raise ValueError(f"base_quaternions: expected {len(p)} rows, one per position, got {len(q)}")
    return len(p) > 0 and all(robot_upright(RobotState.standing(None, p[k], q[k])) for k in range(len(p)))


def stand_success(upright_all_run: bool, sim_time_s: float) -> bool:
    """A stand's success: upright at every tick (``upright_all_run``) of a run of `STAND_MIN_DURATION_S` or more."""
    return bool(upright_all_run) and sim_time_s >= STAND_MIN_DURATION_S - 1e-9


def push_schedule(rng: np.random.Generator, duration_s: float, start_s: float = 0.0) -> tuple[FloatArray, FloatArray]:
    """The pushes of a run: their times and the velocities they add to the pelvis.

    The first push comes one interval (U `PUSH_INTERVAL_S`) after ``start_s``, each next one an
    interval after the previous; the times are rounded to control ticks (20 ms), so a run applies
    each at a tick. Per push the generator draws the interval, then x and y (U `PUSH_VELOCITY_XY`),
    then z (U `PUSH_VELOCITY_Z`).

    Args:
        rng: the run's generator (advanced).
        duration_s: pushes up to this time, s (inclusive).
        start_s: the schedule's start, s.

    Returns:
        ``(times, velocities)``: (P,) s, increasing, in (``start_s``, ``duration_s``]; (P, 3) world-frame
        linear velocities to add to the pelvis, m/s.
    """
    if not (math.isfinite(duration_s) and math.isfinite(start_s)):
        raise ValueError(f"duration_s, start_s: must be finite, got {duration_s!r}, {start_s!r}")
    times: list[float] = []
    velocities: list[FloatArray] = []
    t = float(start_s)
    while True:
        t += float(rng.uniform(*PUSH_INTERVAL_S))
        xy = rng.uniform(*PUSH_VELOCITY_XY, 2)
        z = float(rng.uniform(*PUSH_VELOCITY_Z))
        tick = round(round(t / CONTROL_PERIOD_S) * CONTROL_PERIOD_S, 10)
        if tick > duration_s + 1e-9:
            break
        times.append(tick)
        velocities.append(np.array([xy[0], xy[1], z]))
    return np.array(times, dtype=np.float64), np.array(velocities, dtype=np.float64).reshape(-1, 3)


__all__: Sequence[str] = (
    "GOAL_HOLD_S",
    "GOAL_POSITION_TOLERANCE_M",
    "GOAL_YAW_TOLERANCE_RAD",
    "LOCOMOTION_TASKS",
    "LocomotionStage",
    "LocomotionTask",
    "PUSH_INTERVAL_S",
    "PUSH_VELOCITY_XY",
    "PUSH_VELOCITY_Z",
    "STAND_MIN_DURATION_S",
    "WALK_DISTANCE_M",
    "locomotion_scenario",
    "push_schedule",
    "stand_success",
    "upright_throughout",
)
