"""`CfGenSystem`: CF-Gen in the diagram, the plan and its bookkeeping in abstract state."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, EventStatus, LeafSystem, State

from oc_drake.monitor import object_deviation
from oc_drake.plan import Plan
from oc_drake.planning.cfgen import CfGen, Goal
from oc_drake.state import ObjectStates, RobotSnapshot
from oc_drake.systems.contact_flow_sampler import control_tick
from oc_drake.systems.values import expect
from oc_drake.timing import CONTROL_PERIOD_S

PHASE_CHECK_DEVIATION = 0.05
"""At a phase boundary, an object this far (m-equivalent) from its predicted pose triggers a replan."""


@dataclass(frozen=True)
class CfGenStatus:
    """CF-Gen's bookkeeping (abstract state).

    Attributes:
        replans: how many times the plan was replaced after the first.
        last_phase: the phase label at the previous tick.
        events: (tick, text) of every plan and replan, for logs.
    """

    replans: int = 0
    last_phase: str = ""
    events: tuple[tuple[int, str], ...] = ()


class CfGenSystem(LeafSystem):
    """Plans at start, then replans on a monitor request or when a phase ends with the object off-plan.

    .. pydrake_system::

        name: CfGenSystem
        input_ports:
        - robot
        - objects
        - replan_request
        output_ports:
        - plan

    ``robot`` is a `RobotSnapshot`, ``objects`` an `ObjectStates`, ``replan_request`` (1) the
    monitor's request (> 0.5 requests). ``plan`` is the current `Plan`, held in abstract state:
    the first plan is made by an initialization event, later ones by a 50 Hz unrestricted update,
    so a new plan reaches the sampler at the next tick (no direct feedthrough).

    Args:
        planner: the CF-Gen core for the scene.
        goal: the goal to achieve.
    """

    def __init__(self, *, planner: CfGen, goal: Goal) -> None:
        super().__init__()
        self._planner = planner
        self._goal = goal
        self.robot_input = self.DeclareAbstractInputPort("robot", AbstractValue.Make(None))
        self.objects_input = self.DeclareAbstractInputPort("objects", AbstractValue.Make(None))
        self.replan_request_input = self.DeclareVectorInputPort("replan_request", 1)
        self._plan_index = self.DeclareAbstractState(AbstractValue.Make(None))
        self._status_index = self.DeclareAbstractState(AbstractValue.Make(CfGenStatus()))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._Initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(CONTROL_PERIOD_S, 0.0, self._Update)
        self.plan_output = self.DeclareStateOutputPort("plan", self._plan_index)

    def status(self, context: Context) -> CfGenStatus:
        """The bookkeeping in ``context``."""
        return context.get_abstract_state(int(self._status_index)).get_value()

    def _inputs(self, context: Context) -> tuple[RobotSnapshot, ObjectStates]:
        robot = expect(self.robot_input.Eval(context), RobotSnapshot, "robot")
        objects = expect(self.objects_input.Eval(context), ObjectStates, "objects")
        return robot, objects

    def _Initialize(self, context: Context, state: State) -> EventStatus:
        robot, objects = self._inputs(context)
        tick = control_tick(context.get_time())
        reference = self._planner.plan(robot.state, objects, self._goal)
        state.get_mutable_abstract_state(int(self._plan_index)).set_value(Plan(reference, tick))
        status = CfGenStatus(0, reference.phase_name(0), ((tick, "plan"),))
        state.get_mutable_abstract_state(int(self._status_index)).set_value(status)
        return EventStatus.Succeeded()

    def _Update(self, context: Context, state: State) -> EventStatus:
        plan = context.get_abstract_state(int(self._plan_index)).get_value()
        if plan is None:
            return self._Initialize(context, state)
        status: CfGenStatus = context.get_abstract_state(int(self._status_index)).get_value()
        robot, objects = self._inputs(context)
        tick = control_tick(context.get_time())
        frame = plan.frame(tick)
        phase = plan.reference.phase_name(frame)
        reason = None
        if self.replan_request_input.Eval(context)[0] > 0.5 and tick > plan.start_tick:
            reason = "replan: monitor request"
        elif phase != status.last_phase and 0 < frame < plan.reference.num_frames:
            predicted = plan.reference.object_poses[min(frame, plan.reference.num_frames - 1)]
            observed = np.array([objects.pose(n) for n in plan.reference.object_names])
            if len(observed) and float(np.max(object_deviation(observed, predicted, 0.25))) > PHASE_CHECK_DEVIATION:
                reason = f"replan: object off-plan at the end of {status.last_phase}"
        if reason is not None:
            reference = self._planner.replan(robot.state, objects, self._goal)
            state.get_mutable_abstract_state(int(self._plan_index)).set_value(Plan(reference, tick))
            status = CfGenStatus(status.replans + 1, reference.phase_name(0), status.events + ((tick, reason),))
        else:
            status = replace(status, last_phase=phase)
        state.get_mutable_abstract_state(int(self._status_index)).set_value(status)
        return EventStatus.Succeeded()
