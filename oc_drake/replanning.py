"""CF-Gen's replanning policy, pure: which plan the robot tracks at each control tick, and why.

`Replanner` is the policy that `oc_drake.systems.cf_gen.CfGenSystem` runs in the Drake diagram
and the MuJoCo training env runs without Drake. It holds no per-run state: the caller keeps the
current `Plan` and the `CfGenStatus` and hands them back at every tick.

- `Replanner.initial` makes the first plan: the first stage that is not complete
  (`StagePlanner.current_stage`), or the stand-up when there is none. A `PlanningError` here is
  not caught: a task that cannot be planned at all is the user's error.
- `Replanner.step` runs once per control tick. Its triggers, in this order:

  1. the task is done and something undid it: the stage machine's stage is planned again
     (``replan: task undone``), once the retry tick has come;
  2. a plan failed a moment ago: the current plan is kept until ``status.retry_tick``;
  3. the plan's last frame is reached, or the stage is complete mid-plan (its object at rest on
     its target, every object slower than `SETTLED_SPEED_M_S`, the plan's hands off at this
     frame: a kicked ball that stops in its region): the next stage (``next``), or the stand-up
     (``task complete``);
  4. the monitor requests a replan, later than the plan's first tick (``replan: monitor request``);
  5. a phase ends: where the hands are about to let go of the object (the plan's hand flags
     turn off) and the planner judges where it would land (`StagePlanner.lands_off_target`), an
     object that would land off its target has its stage planned again from here (``refine``,
     at most `MAX_REFINEMENTS` times a stage) and one that would land on it is let go, however
     far it hangs from its predicted pose; elsewhere, an object more than ``phase_check_deviation``
     from its prediction replans (``replan: object off-plan after <phase>``); else the new phase
     is only noted.

  A `PlanningError` in 3 to 5 keeps the current plan, counts the failure, and moves the retry
  tick `REPLAN_RETRY_TICKS` ahead. When even the stand-up cannot be planned, the robot holds where
  it is (``task complete (holding: <error>)``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from oc_drake.errors import PlanningError
from oc_drake.monitor import object_deviation, yaw_weights
from oc_drake.plan import Plan
from oc_drake.reference import Keyframe, Reference, hold_reference
from oc_drake.state import ObjectStates, RobotSnapshot, RobotState
from oc_drake.tasks.stages import REST_SPEED_M_S

SETTLED_SPEED_M_S = REST_SPEED_M_S
"""A stage whose object is complete mid-plan ends then only when every object moves slower than this, m/s (the task's rest speed)."""
PHASE_CHECK_DEVIATION = 0.05
"""At a phase boundary, an object this far (m-equivalent) from its predicted pose triggers a replan (default)."""
PHASE_CHECK_YAW_WEIGHT = 0.25
"""The phase-boundary check's yaw weight (m per rad of yaw error, `oc_drake.monitor.object_deviation`)."""
REPLAN_RETRY_TICKS = 25
"""Ticks (0.5 s) to wait after a replan fails before trying again (a CF-Gen plan costs about 0.2 s of wall time)."""
FAILED_PREFIX = "plan failed: "
"""How the event of a plan that raised `PlanningError` starts (the error's message follows)."""
MAX_REFINEMENTS = 4
"""How many times a stage whose object would land off its target is planned again before the hands let go (``refine``)."""


@dataclass(frozen=True)
class CfGenStatus:
    """CF-Gen's bookkeeping (abstract state in the diagram).

    Attributes:
        stage: the stage being worked on, or -1 when the task is done.
        reached: the furthest stage started so far (the stage machine's memory).
        replans: how many times a plan was replaced for a failure (not for a completed stage).
        last_phase: the phase label at the previous tick.
        events: (tick, text) of every plan, stage change and replan, for logs.
        failed_plans: how many replans (or next-stage plans) raised `PlanningError`; the
            current plan is kept and the planner tries again `REPLAN_RETRY_TICKS` later.
        retry_tick: the first tick at which a failed plan may be tried again.
        refinements: how many times the current stage was planned again because its object
            would land off its target (``refine``); back to 0 when another stage is planned.
    """

    stage: int = 0
    reached: int = 0
    replans: int = 0
    last_phase: str = ""
    events: tuple[tuple[int, str], ...] = ()
    failed_plans: int = 0
    retry_tick: int = -1
    refinements: int = 0

    @property
    def done(self) -> bool:
        """Whether the task is complete."""
        return self.stage < 0

    @property
    def consecutive_failures(self) -> int:
        """How many plans failed in a row since the last one that succeeded (the trailing ``plan failed`` events)."""
        count = 0
        for _, text in reversed(self.events):
            if not text.startswith(FAILED_PREFIX):
                break
            count += 1
        return count


class StageLike(Protocol):
    """What the replanner reads of a task stage (`oc_drake.tasks.task.Stage`), for its event texts."""

    @property
    def skill(self) -> str:
        """The stage's skill name."""
        ...

    @property
    def object(self) -> str:
        """The stage's object name."""
        ...


class TaskLike(Protocol):
    """What the replanner reads of a task (`oc_drake.tasks.task.Task`)."""

    @property
    def stages(self) -> Sequence[StageLike]:
        """The task's stages, in order."""
        ...


class StagePlanner(Protocol):
    """The planner the replanner calls (what `oc_drake.tasks.stages.TaskPlanner` offers)."""

    @property
    def task(self) -> TaskLike:
        """The task being planned."""
        ...

    @property
    def object_names(self) -> Sequence[str]:
        """The task's objects, in the order of every reference's ``object_names``."""
        ...

    def current_stage(self, objects: ObjectStates, reached: int, /) -> int | None:
        """The first stage that counts and is not complete, or ``None`` when the task is done."""
        ...

    def lands_off_target(self, index: int, objects: ObjectStates, /) -> bool | None:
        """Whether stage ``index``'s object, let go now, would land farther off its target than the planner aims for.

        ``None`` where the planner does not judge it (not a placement it models).
        """
        ...

    def plan_stage(self, index: int, robot: RobotState, objects: ObjectStates, /, *, replan: bool = False) -> Reference:
        """The reference of stage ``index`` from the current state; raises `PlanningError`."""
        ...

    def stand_up(self, robot: RobotState, objects: ObjectStates, /) -> Reference:
        """The robot's stand-up from where it is; raises `PlanningError`."""
        ...


def _robot_state(robot: RobotSnapshot | RobotState) -> RobotState:
    return robot.state if isinstance(robot, RobotSnapshot) else robot


def _failed(status: CfGenStatus, tick: int, error: PlanningError) -> CfGenStatus:
    """``status`` after a plan raised ``error`` at ``tick``: counted, logged, retried later."""
    return replace(
        status,
        failed_plans=status.failed_plans + 1,
        retry_tick=tick + REPLAN_RETRY_TICKS,
        events=status.events + ((tick, f"{FAILED_PREFIX}{error}"),),
    )


class Replanner:
    """CF-Gen's replanning policy: the stage machine, the replan triggers, the retry back-off.

    Args:
        planner: the task planner (CF-Gen for the scene and the task).
        phase_check_deviation: the phase-boundary check's threshold (`oc_drake.monitor.object_deviation`, m).
        replanning: ``False`` switches online replanning off (the paper's R_succ against its R_succ*):
            triggers 1, 4 and 5 (task undone, monitor request, object off-plan or about to land off
            target at a phase end) are ignored; each stage is still planned when the previous one ends.
        headless: the objects the phase-boundary check compares by position alone (balls, as
            `oc_drake.monitor.MonitorConfig.headless`).

    Raises:
        ValueError: ``phase_check_deviation`` is not positive and finite.
    """

    def __init__(
        self,
        *,
        planner: StagePlanner,
        phase_check_deviation: float = PHASE_CHECK_DEVIATION,
        replanning: bool = True,
        headless: Sequence[str] = (),
    ) -> None:
        if not (np.isfinite(phase_check_deviation) and phase_check_deviation > 0):
            raise ValueError(f"phase_check_deviation: must be positive and finite, got {phase_check_deviation!r}")
        self.planner = planner
        self.headless = frozenset(headless)
        self.phase_check_deviation = float(phase_check_deviation)
        self.replanning = bool(replanning)

    def initial(self, tick: int, robot: RobotSnapshot | RobotState, objects: ObjectStates) -> tuple[Plan, CfGenStatus]:
        """The first plan, starting at ``tick``, and the status that goes with it.

        Raises:
            PlanningError: the current stage cannot be planned (not caught: the task cannot be started).
        """
        plan, status = self._start_stage(tick, _robot_state(robot), objects, CfGenStatus(), "plan", replan=False)
        return plan, status

    def step(
        self,
        tick: int,
        plan: Plan | None,
        status: CfGenStatus,
        robot: RobotSnapshot | RobotState,
        objects: ObjectStates,
        replan_requested: bool,
    ) -> tuple[Plan | None, CfGenStatus]:
        """One control tick of the policy (see the module docstring for the triggers and their order).

        Args:
            tick: the control tick (``round(t / 0.02)``).
            plan: the plan being tracked; ``None`` before the first one (then this is `initial`).
            status: the bookkeeping from the previous tick.
            robot: the robot now.
            objects: the objects now.
            replan_requested: whether the failure monitor requests a replan.

        Returns:
            The new plan, or ``None`` to keep ``plan``; and the new status.
        """
        if plan is None:
            return self.initial(tick, robot, objects)
        state = _robot_state(robot)
        frame = plan.frame(tick)
        ref = plan.reference
        if status.done:
            if not self.replanning:
                return None, status
            stage = self.planner.current_stage(objects, status.reached)
            if stage is None or tick < status.retry_tick:
                return None, status
            try:  # something was knocked over after the task ended
                return self._start_stage(tick, state, objects, status, "replan: task undone", replan=True)
            except PlanningError as e:
                return None, _failed(status, tick, e)
        phase = ref.phase_name(frame)
        new: Plan | None = None
        try:
            if tick < status.retry_tick:
                pass  # a plan failed a moment ago: keep tracking the current one until the retry tick
            elif frame >= ref.num_frames - 1 or self._settled(ref, frame, objects, status):
                new, status = self._start_stage(tick, state, objects, status, "next", replan=False)
            elif not self.replanning:
                status = status if phase == status.last_phase else replace(status, last_phase=phase)
            elif replan_requested and tick > plan.start_tick:
                new, status = self._start_stage(tick, state, objects, status, "replan: monitor request", replan=True)
            elif phase != status.last_phase and frame > 0:
                releasing = bool(ref.contacts[frame - 1, :2].any() and not ref.contacts[frame, :2].any())
                landing = self.planner.lands_off_target(status.stage, objects) if releasing else None
                if landing is not None:
                    if landing and status.refinements < MAX_REFINEMENTS:
                        reason = f"would land off target after {status.last_phase}"
                        new, status = self._refine(tick, state, objects, status, reason)
                    else:
                        status = replace(status, last_phase=phase)
                elif self._off_plan(ref, frame, objects):
                    reason = f"replan: object off-plan after {status.last_phase}"
                    new, status = self._start_stage(tick, state, objects, status, reason, replan=True)
                else:
                    status = replace(status, last_phase=phase)
        except PlanningError as e:
            # The robot is where physics put it, and CF-Gen could not plan from there: say so in
            # the events, keep the current plan (the sampler holds its last frame when it ends),
            # and try again a little later.
            new, status = None, replace(_failed(status, tick, e), last_phase=phase)
        return new, status

    def _settled(self, ref: Reference, frame: int, objects: ObjectStates, status: CfGenStatus) -> bool:
        """Whether the stage being worked on is complete mid-plan: its object at rest on its target, the hands off it.

        A kicked ball that stops inside its region while the robot walks up for another kick, or
        before the plan's predicted roll has ended, is done then, not at the plan's end (seen:
        kick-ball seed 100, the ball at rest 0.16 m from its target for 40 s while the robot walked
        up to it and kicked it again).

        Only a later stage (or none: the task done) counts. An earlier stage undone mid-plan waits for
        the plan's end, the monitor or a phase check: a base box nudged to the edge of its tolerance by the
        box put on it switched stack-boxes between its first two stages every few ticks, each switch a new
        plan (seed 0 of the eval, 2026-12-25: 26 switches in 180 s, then a fall).
        """
        if ref.contacts[frame, :2].any() or not len(objects.names):
            return False
        if float(np.max(np.linalg.norm(objects.velocities[:, :3], axis=1))) >= SETTLED_SPEED_M_S:
            return False
        current = self.planner.current_stage(objects, status.reached)
        return current is None or current > status.stage

    def _off_plan(self, ref: Reference, frame: int, objects: ObjectStates) -> bool:
        """Whether an object of ``ref`` is more than ``phase_check_deviation`` from its pose at ``frame``."""
        if not ref.object_names:
            return False
        predicted = ref.object_poses[frame]
        observed = np.array([objects.pose(n) for n in ref.object_names])
        weights = yaw_weights(ref.object_names, PHASE_CHECK_YAW_WEIGHT, self.headless)
        deviation = object_deviation(observed, predicted, weights)
        return float(np.max(deviation)) > self.phase_check_deviation

    def _refine(
        self, tick: int, robot: RobotState, objects: ObjectStates, status: CfGenStatus, why: str
    ) -> tuple[Plan, CfGenStatus]:
        """The current stage replanned from here to place its object on target (``refine: <why>``); raises `PlanningError`."""
        stage = status.stage
        reference = self.planner.plan_stage(stage, robot, objects, replan=True)
        described = self.planner.task.stages[stage]
        status = replace(
            status,
            refinements=status.refinements + 1,
            last_phase=reference.phase_name(0),
            events=status.events + ((tick, f"refine: {why}: stage {stage} ({described.skill} {described.object})"),),
        )
        return Plan(reference, tick), status

    def _start_stage(
        self, tick: int, robot: RobotState, objects: ObjectStates, status: CfGenStatus, reason: str, *, replan: bool
    ) -> tuple[Plan, CfGenStatus]:
        """The stage machine's stage planned from here at ``tick`` (or the stand-up when the task is done)."""
        stage = self.planner.current_stage(objects, status.reached)
        if stage is None:
            # Done: stand up from wherever the robot is (the sampler always has a plan to read); if
            # even that cannot be planned from here, hold where the robot is.
            try:
                done = self.planner.stand_up(robot, objects)
                text = "task complete"
            except PlanningError as e:
                done = self._hold(robot, objects)
                text = f"task complete (holding: {e})"
            return Plan(done, tick), replace(status, stage=-1, events=status.events + ((tick, text),))
        reference = self.planner.plan_stage(stage, robot, objects, replan=replan)
        described = self.planner.task.stages[stage]
        status = replace(
            status,
            stage=stage,
            refinements=status.refinements if stage == status.stage else 0,
            reached=max(status.reached, stage),
            replans=status.replans + (1 if replan else 0),
            last_phase=reference.phase_name(0),
            events=status.events + ((tick, f"{reason}: stage {stage} ({described.skill} {described.object})"),),
        )
        return Plan(reference, tick), status

    def _hold(self, robot: RobotState, objects: ObjectStates) -> Reference:
        """A one-frame reference holding the robot and the task's objects where they are."""
        names = tuple(self.planner.object_names)
        keyframe = Keyframe(
            robot.base_position,
            robot.base_quaternion,
            robot.joint_positions,
            np.array([objects.pose(n) for n in names]),
        )
        return hold_reference(keyframe, 1, object_names=names)
