"""`CfGenSystem`: CF-Gen in the diagram, with the task's stage machine; plan and stage in abstract state."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, EventStatus, LeafSystem, State

from oc_drake.errors import PlanningError
from oc_drake.monitor import object_deviation
from oc_drake.plan import Plan
from oc_drake.planning.task_planner import TaskPlanner
from oc_drake.reference import Keyframe, hold_reference
from oc_drake.state import ObjectStates, RobotSnapshot
from oc_drake.systems.contact_flow_sampler import control_tick
from oc_drake.systems.profiling import timed_callback
from oc_drake.systems.values import expect
from oc_drake.timing import CONTROL_PERIOD_S

PHASE_CHECK_DEVIATION = 0.05
"""At a phase boundary, an object this far (m-equivalent) from its predicted pose triggers a replan (default)."""
REPLAN_RETRY_TICKS = 25
"""Ticks (0.5 s) to wait after a replan fails before trying again (a CF-Gen plan costs about 0.2 s of wall time)."""


@dataclass(frozen=True)
class CfGenStatus:
    """CF-Gen's bookkeeping (abstract state).

    Attributes:
        stage: the stage being worked on, or -1 when the task is done.
        reached: the furthest stage started so far (the stage machine's memory).
        replans: how many times a plan was replaced for a failure (not for a completed stage).
        last_phase: the phase label at the previous tick.
        events: (tick, text) of every plan, stage change and replan, for logs.
        failed_plans: how many replans (or next-stage plans) raised `PlanningError`; the
            current plan is kept and the planner tries again `REPLAN_RETRY_TICKS` later.
        retry_tick: the first tick at which a failed plan may be tried again.
    """

    stage: int = 0
    reached: int = 0
    replans: int = 0
    last_phase: str = ""
    events: tuple[tuple[int, str], ...] = ()
    failed_plans: int = 0
    retry_tick: int = -1

    @property
    def done(self) -> bool:
        """Whether the task is complete."""
        return self.stage < 0


class CfGenSystem(LeafSystem):
    """Plans the task stage by stage; replans on a monitor request or an off-plan phase end.

    .. pydrake_system::

        name: CfGenSystem
        input_ports:
        - robot
        - objects
        - replan_request
        output_ports:
        - plan
        - status

    ``robot`` is a `RobotSnapshot`, ``objects`` an `ObjectStates`, ``replan_request`` (1) the
    monitor's request (> 0.5 requests). ``status`` is the `CfGenStatus` (stage, replans, events).
    ``plan`` is the current `Plan`, held in abstract state:
    the first plan is made by an initialization event, later ones by a 50 Hz unrestricted
    update, so a new plan reaches the sampler at the next tick (no direct feedthrough).

    The stage machine (`TaskPlanner.current_stage`): when the plan's last frame is reached, or
    the current stage's object reaches its target, the next stage that is not complete is
    planned; a stage whose placed object was displaced is planned again. A monitor request, or a
    phase that ends with the object more than ``phase_check_deviation`` off its prediction,
    replans the current stage from the current state.

    Args:
        planner: the task planner (CF-Gen for the scene and the task).
        phase_check_deviation: the phase-boundary check's threshold (`oc_drake.monitor.object_deviation`, m).
    """

    def __init__(self, *, planner: TaskPlanner, phase_check_deviation: float = PHASE_CHECK_DEVIATION) -> None:
        super().__init__()
        if not (np.isfinite(phase_check_deviation) and phase_check_deviation > 0):
            raise ValueError(f"phase_check_deviation: must be positive and finite, got {phase_check_deviation!r}")
        self._planner = planner
        self.phase_check_deviation = float(phase_check_deviation)
        self.robot_input = self.DeclareAbstractInputPort("robot", AbstractValue.Make(None))
        self.objects_input = self.DeclareAbstractInputPort("objects", AbstractValue.Make(None))
        self.replan_request_input = self.DeclareVectorInputPort("replan_request", 1)
        self._plan_index = self.DeclareAbstractState(AbstractValue.Make(None))
        self._status_index = self.DeclareAbstractState(AbstractValue.Make(CfGenStatus()))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._Initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(CONTROL_PERIOD_S, 0.0, self._Update)
        self.plan_output = self.DeclareStateOutputPort("plan", self._plan_index)
        self.status_output = self.DeclareStateOutputPort("status", self._status_index)

    def status(self, context: Context) -> CfGenStatus:
        """The bookkeeping in ``context``."""
        return context.get_abstract_state(int(self._status_index)).get_value()

    def _inputs(self, context: Context) -> tuple[RobotSnapshot, ObjectStates]:
        robot = expect(self.robot_input.Eval(context), RobotSnapshot, "robot")
        objects = expect(self.objects_input.Eval(context), ObjectStates, "objects")
        return robot, objects

    def _set(self, state: State, plan: Plan | None, status: CfGenStatus) -> None:
        if plan is not None:
            state.get_mutable_abstract_state(int(self._plan_index)).set_value(plan)
        state.get_mutable_abstract_state(int(self._status_index)).set_value(status)

    def _start_stage(
        self, tick: int, robot: RobotSnapshot, objects: ObjectStates, status: CfGenStatus, reason: str, *, replan: bool
    ) -> tuple[Plan | None, CfGenStatus]:
        stage = self._planner.current_stage(objects, status.reached)
        if stage is None:
            # Done: stand up from wherever the robot is (the sampler always has a plan to read); if
            # even that cannot be planned from here, hold where the robot is.
            try:
                done = self._planner.stand_up(robot.state, objects)
                text = "task complete"
            except PlanningError as e:
                state = robot.state
                names = self._planner.object_names
                done = hold_reference(
                    Keyframe(
                        state.base_position,
                        state.base_quaternion,
                        state.joint_positions,
                        np.array([objects.pose(n) for n in names]),
                    ),
                    1,
                    object_names=names,
                )
                text = f"task complete (holding: {e})"
            return Plan(done, tick), replace(status, stage=-1, events=status.events + ((tick, text),))
        reference = self._planner.plan_stage(stage, robot.state, objects, replan=replan)
        status = replace(
            status,
            stage=stage,
            reached=max(status.reached, stage),
            replans=status.replans + (1 if replan else 0),
            last_phase=reference.phase_name(0),
            events=status.events
            + (
                (
                    tick,
                    f"{reason}: stage {stage} ({self._planner.task.stages[stage].skill} {self._planner.task.stages[stage].object})",
                ),
            ),
        )
        return Plan(reference, tick), status

    @timed_callback
    def _Initialize(self, context: Context, state: State) -> EventStatus:
        robot, objects = self._inputs(context)
        plan, status = self._start_stage(control_tick(context.get_time()), robot, objects, CfGenStatus(), "plan", replan=False)
        self._set(state, plan, status)
        return EventStatus.Succeeded()

    @timed_callback
    def _Update(self, context: Context, state: State) -> EventStatus:
        plan = context.get_abstract_state(int(self._plan_index)).get_value()
        status: CfGenStatus = context.get_abstract_state(int(self._status_index)).get_value()
        if plan is None:
            return self._Initialize(context, state)
        robot, objects = self._inputs(context)
        tick = control_tick(context.get_time())
        frame = plan.frame(tick)
        ref = plan.reference
        if status.done:
            stage = self._planner.current_stage(objects, status.reached)
            if stage is not None and tick >= status.retry_tick:  # something was knocked over after the task ended
                try:
                    undone, status = self._start_stage(tick, robot, objects, status, "replan: task undone", replan=True)
                except PlanningError as e:
                    undone, status = None, self._failed(status, tick, e)
                self._set(state, undone, status)
            return EventStatus.Succeeded()
        phase = ref.phase_name(frame)
        new: Plan | None = None
        try:
            if tick < status.retry_tick:
                pass  # a plan failed a moment ago: keep tracking the current one until the retry tick
            elif frame >= ref.num_frames - 1:
                new, status = self._start_stage(tick, robot, objects, status, "next", replan=False)
            elif self.replan_request_input.Eval(context)[0] > 0.5 and tick > plan.start_tick:
                new, status = self._start_stage(tick, robot, objects, status, "replan: monitor request", replan=True)
            elif phase != status.last_phase and frame > 0:
                predicted = ref.object_poses[frame]
                observed = np.array([objects.pose(n) for n in ref.object_names])
                if len(observed) and float(np.max(object_deviation(observed, predicted, 0.25))) > self.phase_check_deviation:
                    new, status = self._start_stage(
                        tick, robot, objects, status, f"replan: object off-plan after {status.last_phase}", replan=True
                    )
                else:
                    status = replace(status, last_phase=phase)
        except PlanningError as e:
            # The robot is where physics put it, and CF-Gen could not plan from there: say so in
            # the events, keep the current plan (the sampler holds its last frame when it ends),
            # and try again a little later. The very first plan is not caught: a task that cannot
            # be planned at all is the user's error (see `_Initialize`).
            new, status = None, replace(self._failed(status, tick, e), last_phase=phase)
        self._set(state, new, status)
        return EventStatus.Succeeded()

    @staticmethod
    def _failed(status: CfGenStatus, tick: int, error: PlanningError) -> CfGenStatus:
        """``status`` after a plan raised ``error`` at ``tick``: counted, logged, retried later."""
        return replace(
            status,
            failed_plans=status.failed_plans + 1,
            retry_tick=tick + REPLAN_RETRY_TICKS,
            events=status.events + ((tick, f"plan failed: {error}"),),
        )
