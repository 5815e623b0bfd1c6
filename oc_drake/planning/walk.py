"""CF-Gen's locomotion as a plan of its own: a walk to a goal stance, a standing hold, and their planner.

`walk_reference` is CF-Gen's footstep walk (`oc_drake.planning.locomotion.walk_phases`, the
walks of every approach) from a standing robot to a goal stance, timed into a `Reference`.
`LocomotionPlanner` plans the locomotion tasks of `oc_drake.tasks.locomotion` (``stand``,
``walk-to``) for `oc_drake.systems.cf_gen.CfGenSystem`: it offers what the replanner calls of a
task planner (`oc_drake.replanning.StagePlanner`) and the run's success test.

Pure numpy (and ruckig, through `oc_drake.reference.build_reference`): no Drake, so the
training env's reference library (`train.references`) plans the same walks.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from oc_drake.models.scene import SceneSpec
from oc_drake.planning.goals import CfGenConfig
from oc_drake.planning.locomotion import Stance, StepLimits, feet_positions, walk_phases
from oc_drake.reference import Keyframe, Reference, build_reference, hold_reference
from oc_drake.state import ObjectStates, RobotState
from oc_drake.tasks.locomotion import GOAL_HOLD_S, LocomotionTask
from oc_drake.timing import CONTROL_PERIOD_S

FloatArray = NDArray[np.float64]

WALK_PHASE = "walk"
"""The phase label of every step of `walk_reference`."""

LOCOMOTION_STEP_LIMITS = StepLimits(max_step_length=0.15, max_lateral=0.05, weight_shift=1.0)
"""The locomotion tasks' step limits: the quasi-static weight shift (`StepLimits.weight_shift`), with steps short
enough (0.15 m ahead, 0.05 m sideways) that the trailing leg reaches while the centre of mass is over the stance sole
at the knees-bent height (with CF-Gen's 0.25 m and 0.10 m it reaches only part of the way; docs/planning.md)."""
LOCOMOTION_CONFIG = CfGenConfig(step_limits=LOCOMOTION_STEP_LIMITS)
"""The locomotion tasks' planner limits (`walk_reference` and `LocomotionPlanner` by default): CF-Gen's, with
`LOCOMOTION_STEP_LIMITS`. The policy is trained on these walks (`train.env.sources.WalkToSource`)."""


def _keyframe(robot: RobotState) -> Keyframe:
    return Keyframe(robot.base_position.copy(), robot.base_quaternion.copy(), robot.joint_positions.copy())


def walk_reference(
    robot: RobotState, goal_xy: Sequence[float] | FloatArray, goal_yaw: float, *, config: CfGenConfig | None = None
) -> Reference:
    """CF-Gen's locomotion from a standing robot to the stance at ``goal_xy`` facing ``goal_yaw``.

    The footsteps and their swing and land keyframes are `oc_drake.planning.locomotion.walk_phases`
    from the robot's feet (as CF-Gen's approach walks are), with CF-Gen's step limits, timed by
    `oc_drake.reference.build_reference` under its motion limits (phase ``walk``, hands off).
    A robot already at the goal gets a one-frame hold.

    Args:
        robot: the start (its joints and pelvis; velocities are ignored: the walk starts at rest).
        goal_xy: (2,) where the pelvis (the midpoint of the feet) should end, m.
        goal_yaw: the heading to end with, rad.
        config: CF-Gen's limits (`LOCOMOTION_CONFIG` by default: the quasi-static walk).

    Raises:
        PlanningError: a leg cannot reach a footstep.
    """
    config = config or LOCOMOTION_CONFIG
    start = _keyframe(robot)
    goal = Stance(np.asarray(goal_xy, dtype=np.float64), float(goal_yaw))
    phases = walk_phases(start, feet_positions(start), goal, limits=config.step_limits, name=WALK_PHASE)
    if not phases:
        return hold_reference(start, 1)
    return build_reference(start, phases, limits=config.limits)


def hold_ticks(duration_s: float) -> int:
    """Frames of a hold lasting ``duration_s`` (the first frame at 0 s, the last at ``duration_s``)."""
    return int(round(duration_s / CONTROL_PERIOD_S)) + 1


class LocomotionPlanner:
    """The planner of a locomotion task, as `CfGenSystem` calls a task planner.

    - ``stand``: a hold of the robot's pose (both feet down, hands off) for the task's ``duration_s``;
    - ``walk-to``: `walk_reference` to the task's goal, then a hold of its last frame for
      `oc_drake.tasks.locomotion.GOAL_HOLD_S` (phase ``hold``: the walk has played out); a robot
      already at the goal (`LocomotionTask.at_goal`) gets the hold alone.

    The task has one stage, and the stage machine never finds it complete: the stage machine judges
    the objects, and a locomotion task has none. Its success is the robot's, judged when the run
    ends (`LocomotionTask.success`). When a plan's last frame is reached the replanner plans the
    stage again from where the robot stands (a walk that fell short is walked on).

    Args:
        scene: the scene (no objects are moved).
        task: the locomotion task.
        config: CF-Gen's limits (the walk's step and motion limits; `LOCOMOTION_CONFIG` by default).

    Attributes:
        object_names: the task's objects: none.
    """

    object_names: tuple[str, ...] = ()

    def __init__(self, scene: SceneSpec, task: LocomotionTask, config: CfGenConfig | None = None) -> None:
        self.scene = scene
        self.task = task
        self.config = config or LOCOMOTION_CONFIG

    def current_stage(self, objects: ObjectStates, reached: int = 0) -> int:
        """The task's one stage, 0: never complete by the objects (see the class docstring)."""
        return 0

    def lands_off_target(self, index: int, objects: ObjectStates) -> bool | None:
        """Not judged (``None``): a locomotion task places no object."""
        return None

    def plan_stage(self, index: int, robot: RobotState, objects: ObjectStates, *, replan: bool = False) -> Reference:
        """The stand's hold, or the walk to the goal and its hold, from ``robot`` as it is now.

        Raises:
            ValueError: ``index`` is not 0.
            PlanningError: a leg cannot reach a footstep of the walk.
        """
        if index != 0:
            raise ValueError(f"index: a locomotion task has one stage, 0; got {index!r}")
        if self.task.name == "stand":
            return hold_reference(_keyframe(robot), hold_ticks(self.task.duration_s))
        goal = self.task.goal_array()
        hold = hold_reference(_keyframe(robot), hold_ticks(GOAL_HOLD_S))
        if self.task.at_goal(robot):
            return hold
        walk = walk_reference(robot, goal[:2], float(goal[2]), config=self.config)
        last = walk.keyframe(walk.num_frames - 1)
        return walk.concatenate(hold_reference(last, hold_ticks(GOAL_HOLD_S)))

    def stand_up(self, robot: RobotState, objects: ObjectStates) -> Reference:
        """A one-frame hold of the robot where it is (the robot already stands: there is no task object to let go of)."""
        return hold_reference(_keyframe(robot), 1)

    def walk_played_out(self, reference: Reference, frame: int) -> bool:
        """Whether ``frame`` of a plan of this planner lies in its closing hold (a stand is always holding)."""
        return reference.phase_name(frame) == "hold"


__all__: Sequence[str] = (
    "LOCOMOTION_CONFIG",
    "LOCOMOTION_STEP_LIMITS",
    "LocomotionPlanner",
    "WALK_PHASE",
    "hold_ticks",
    "walk_reference",
)
