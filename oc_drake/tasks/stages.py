"""The stage machine: which stage of a `Task` to work on, stage completion, task success.

Pure (numpy only): the Drake diagram and the training env judge stages with this one code.
The planner on top of it, `oc_drake.planning.task_planner.TaskPlanner`, needs Drake.

Completion is defined here, in one place, and in ``docs/tasks.md``:

- carry-box, relocate-ball: the object's centre within the target's radius in x, y, resting on
  its support (its lowest point within 3 cm of the support's top, the floor's being 0: a box may
  rest on any face, `lowest_point`, but on a face: its axis nearest up within 15 degrees of
  vertical), and, when the
  target has a yaw, its heading within 15 degrees of it (a box's heading modulo 90 degrees).
- push-suitcase, slide-box: the object's centre within the target's radius in x, y.
- kick-ball: the same, the ball slower than `REST_SPEED_M_S` (one rolling through the region
  has not arrived: it may stop beyond it).

Before a carry-box box is let go, `StageMachine.lands_off_target` says whether it would land
more than `PLACE_PRECISION_M` from its target's centre (`oc_drake.planning.landing`); the replanner
then places it again (`oc_drake.replanning`), aiming at the centre, not the rim.

A task succeeds (`task_success`) when every stage is complete at once, every task object is at
rest (its mean speed over the last 0.5 s below 5 cm/s and 0.5 rad/s) and the robot is upright (pelvis above 0.45 m, tilted
less than 30 degrees). `StageMachine.current_stage` is the first
stage that is not complete: after an earlier object was displaced (protocol III of the paper),
that earlier stage is worked on again before the later ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from oc_drake.models.scene import SceneSpec
from oc_drake.planning.goals import Goal
from oc_drake.planning.landing import balancing, landing_pose
from oc_drake.reference import Reference
from oc_drake.spatial import quat_to_rotation, rotation_angle, twist_angle
from oc_drake.state import ObjectStates, RobotState
from oc_drake.tasks.task import Stage, Target, Task

REST_TOLERANCE_M = 0.03
"""How far above its support's top a placed object's bottom may be, m."""
REST_TILT_RAD = math.radians(15.0)
"""How far a placed box's axis nearest up may lean from vertical, rad: a box on any face, not on an edge (held
tilted with a corner down, the lowest-point test alone declared a carry complete before its release: floor seed 4)."""
YAW_TOLERANCE_RAD = math.radians(15)
"""Heading tolerance of a pose target with a yaw, rad."""


REST_SPEED_M_S = 0.05
"""An object is at rest below this speed, m/s."""
REST_ANGULAR_SPEED_RAD_S = 0.5
"""... and below this angular speed, rad/s."""
REST_WINDOW_S = 0.5
"""The window the rest speeds are averaged over, s."""
UPRIGHT_MIN_PELVIS_HEIGHT_M = 0.45
"""The robot is upright with its pelvis above this height (a deep crouch is 0.5 m), m."""
UPRIGHT_MAX_TILT_RAD = math.radians(30)
"""... and its pelvis tilted less than this from vertical, rad."""

PLACE_PRECISION_M = 0.05
"""A carry-box box about to be let go is placed again when it would land farther than this from its target's centre (x, y), m (half the 0.1 m tolerance)."""

KICK_GOAL_RADIUS = 0.6
"""A kicked ball counts as arrived within this distance of its target, m."""


def single_skill_task(goal: Goal) -> Task:
    """A one-stage task for a meta-skill goal (a kick's target is a 0.6 m region, the others 0.1 m poses)."""
    xy = (float(goal.position[0]), float(goal.position[1]))
    if goal.skill == "kick-ball":
        target = Target("region", xy, None, KICK_GOAL_RADIUS)
    else:
        target = Target("pose", xy, goal.yaw)
    return Task(goal.skill, "object_transfer", (Stage(goal.object, goal.skill, target, goal.support),))


FALLEN_MAX_PELVIS_HEIGHT_M = 0.3
"""The robot lies on the floor with its pelvis below this height (a deep crouch is 0.5 m), m ..."""
FALLEN_MIN_TILT_RAD = math.radians(60)
"""... or with its pelvis tilted more than this from vertical, rad (a crouch pitches the pelvis up to about 30 degrees)."""


def robot_fallen(robot: RobotState) -> bool:
    """Whether the robot lies fallen: pelvis below `FALLEN_MAX_PELVIS_HEIGHT_M` or tilted beyond `FALLEN_MIN_TILT_RAD`.

    Stricter than not `robot_upright`: a crouch may leave upright for a moment, never fallen.
    """
    tilt = math.acos(float(np.clip(quat_to_rotation(robot.base_quaternion)[2, 2], -1.0, 1.0)))
    return float(robot.base_position[2]) < FALLEN_MAX_PELVIS_HEIGHT_M or tilt > FALLEN_MIN_TILT_RAD


def robot_upright(robot: RobotState) -> bool:
    """Whether the robot stands: pelvis above `UPRIGHT_MIN_PELVIS_HEIGHT_M`, tilt below `UPRIGHT_MAX_TILT_RAD`."""
    tilt = math.acos(float(np.clip(quat_to_rotation(robot.base_quaternion)[2, 2], -1.0, 1.0)))
    return float(robot.base_position[2]) > UPRIGHT_MIN_PELVIS_HEIGHT_M and tilt < UPRIGHT_MAX_TILT_RAD


def objects_at_rest(before: ObjectStates, after: ObjectStates, names: tuple[str, ...], window_s: float) -> bool:
    """Whether every object in ``names`` is at rest: its mean speeds from ``before`` to ``after`` (``window_s`` apart).

    Below `REST_SPEED_M_S` and `REST_ANGULAR_SPEED_RAD_S`. Averaged, not instantaneous: a box resting on the floor under stiff point contact chatters at
    0.02 to 0.04 m/s and 0.1 to 0.25 rad/s while its pose stays put to 0.1 mm (measured).
    """
    if window_s <= 0:
        raise ValueError(f"window_s: must be positive, got {window_s!r}")
    for name in names:
        p0, p1 = before.pose(name), after.pose(name)
        speed = float(np.linalg.norm(p1[:3] - p0[:3])) / window_s
        turn = float(rotation_angle(p0[3:], p1[3:])) / window_s
        if speed >= REST_SPEED_M_S or turn >= REST_ANGULAR_SPEED_RAD_S:
            return False
    return True


def stage_goal(stage: Stage) -> Goal:
    """The CF-Gen goal of ``stage``."""
    return Goal(stage.skill, stage.object, np.asarray(stage.target.position_xy, dtype=float), stage.target.yaw, stage.support)


def support_top(scene: SceneSpec, stage: Stage, objects: ObjectStates) -> float:
    """Height of the top of the stage's support now (0 for the floor), m."""
    if stage.support is None:
        return 0.0
    spec = scene.object(stage.support)
    z = float(objects.pose(stage.support)[2]) if spec.movable else float(spec.pose.position[2])
    return z + float(spec.half_extents[2])


def lowest_point(pose: np.ndarray, half_extents: tuple[float, ...] | np.ndarray, kind: str) -> float:
    """Height of an object's lowest point, m: a ball's centre less its radius, a box's lowest corner.

    A box resting on any of its faces (an upright one: its centre less its half height; one tipped onto
    its side: less the half extent that now stands vertical).
    """
    half = np.asarray(half_extents, dtype=np.float64)
    if kind == "ball":
        return float(pose[2]) - float(half[0])
    return float(pose[2]) - float(np.abs(quat_to_rotation(pose[3:7])[2]) @ half)


def stage_complete(scene: SceneSpec, stage: Stage, objects: ObjectStates) -> bool:
    """Whether ``stage``'s object is at its target now (see the module docstring)."""
    pose = objects.pose(stage.object)
    if float(np.linalg.norm(pose[:2] - np.asarray(stage.target.position_xy))) > stage.target.radius:
        return False
    if stage.skill == "kick-ball":
        i = objects.names.index(stage.object)
        if float(np.linalg.norm(objects.velocities[i, :3])) >= REST_SPEED_M_S:
            return False
    if stage.skill in ("carry-box", "relocate-ball"):
        spec = scene.object(stage.object)
        if abs(lowest_point(pose, spec.half_extents, spec.kind) - support_top(scene, stage, objects)) > REST_TOLERANCE_M:
            return False
        if spec.kind != "ball" and float(np.abs(quat_to_rotation(pose[3:7])[2]).max()) < math.cos(REST_TILT_RAD):
            return False  # on an edge or a corner: still held, or leaning on something, not resting on a face
        if stage.target.yaw is not None:
            yaw = float(twist_angle(pose[3:]))
            period = math.pi / 2 if spec.kind == "box" else 2 * math.pi
            error = (yaw - stage.target.yaw + period / 2) % period - period / 2
            if abs(error) > YAW_TOLERANCE_RAD:
                return False
    return True


@dataclass(frozen=True)
class TaskPlan:
    """A whole task planned kinematically, stage after stage.

    Attributes:
        reference: the concatenated reference (object poses for every object of the task).
        stage_starts: the first frame of each stage.
    """

    reference: Reference
    stage_starts: tuple[int, ...]


class StageMachine:
    """Which stage of a `Task` to work on, and whether the task is done, judged from the object states.

    Holds no memory of its own: the furthest stage started (``reached``) is kept by the caller
    (`oc_drake.systems.cf_gen.CfGenSystem` keeps it in its abstract state).

    Args:
        scene: the scene (the objects' kinds and sizes, the static supports).
        task: the task.

    Attributes:
        object_names: the task's objects, each once, in the order the stages first name them.
    """

    def __init__(self, scene: SceneSpec, task: Task) -> None:
        self.scene = scene
        self.task = task
        self.object_names = tuple(dict.fromkeys(s.object for s in task.stages))

    def superseded(self, index: int, reached: int) -> bool:
        """Whether stage ``index`` no longer counts: a later stage already started moves its object on.

        (relocate-kick carries the ball to the mark, then kicks it away from the mark.)
        """
        later = self.task.stages[index + 1 : reached + 1]
        return any(s.object == self.task.stages[index].object for s in later)

    def current_stage(self, objects: ObjectStates, reached: int = 0) -> int | None:
        """The first stage that counts and is not complete, or ``None`` when the task is done.

        ``reached`` is the furthest stage started so far (the stage machine's memory).
        """
        for i, stage in enumerate(self.task.stages):
            if self.superseded(i, reached):
                continue
            if not stage_complete(self.scene, stage, objects):
                return i
        return None

    def lands_off_target(self, index: int, objects: ObjectStates) -> bool | None:
        """Whether stage ``index``'s box, let go now, would land more than `PLACE_PRECISION_M` off its target.

        Where it lands: `oc_drake.planning.landing.landing_pose` (a box hung tilted tips over its
        lowest edge). The replanner asks this as the hands are about to let go. ``False`` also for a
        box that balances on its edge (`landing.balancing`): which face it falls onto is then a
        toss-up, and moving it would not make it less of one. ``None`` for a stage that is not a
        carry-box placement of a box (no stage at all: ``index`` -1).
        """
        if not 0 <= index < len(self.task.stages):
            return None
        stage = self.task.stages[index]
        spec = self.scene.object(stage.object)
        if stage.skill != "carry-box" or spec.kind != "box":
            return None
        pose, half = objects.pose(stage.object), np.array(spec.half_extents)
        if balancing(pose, half):
            return False
        landed = landing_pose(pose, half, support_top(self.scene, stage, objects))
        return float(np.linalg.norm(landed[:2] - np.asarray(stage.target.position_xy))) > PLACE_PRECISION_M

    def success(self, objects: ObjectStates) -> bool:
        """Whether every stage that counts at the end is complete (the objects' poses only; see `task_success`)."""
        return self.current_stage(objects, reached=len(self.task.stages) - 1) is None

    def task_success(self, objects: ObjectStates, before: ObjectStates, window_s: float, robot: RobotState) -> bool:
        """The task's success at the end of a run: `success`, the objects at rest, the robot upright.

        The objects' rest is judged over the last ``window_s``; ``before`` is their state then.
        """
        at_rest = objects_at_rest(before, objects, self.object_names, window_s)
        return self.success(objects) and at_rest and robot_upright(robot)


def predicted_objects(plan: TaskPlan, objects: ObjectStates, frame: int = -1) -> ObjectStates:
    """The object states the plan predicts at ``frame`` (at rest)."""
    ref = plan.reference
    poses = objects.poses.copy()
    for i, name in enumerate(ref.object_names):
        poses[objects.names.index(name)] = ref.object_poses[frame, i]
    return ObjectStates(objects.names, poses, np.zeros_like(objects.velocities))
