"""`CfGenSystem`: CF-Gen in the diagram, with the task's stage machine; plan and stage in abstract state."""

from __future__ import annotations

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, EventStatus, LeafSystem, State

from oc_drake.monitor import headless_objects
from oc_drake.plan import Plan
from oc_drake.planning.task_planner import TaskPlanner
from oc_drake.replanning import PHASE_CHECK_DEVIATION, CfGenStatus, Replanner
from oc_drake.state import ObjectStates, RobotSnapshot
from oc_drake.systems.contact_flow_sampler import control_tick
from oc_drake.systems.profiling import timed_callback
from oc_drake.systems.values import expect
from oc_drake.timing import CONTROL_PERIOD_S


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
    update (no direct feedthrough). Drake runs a time's discrete updates after its unrestricted
    ones, so a plan made at a tick reaches the systems with discrete updates (the sampler, the
    monitor, the assisted executor) at that tick and those with unrestricted ones (the policy
    executor) at the next.

    The stage machine (`StageMachine.current_stage`, which `TaskPlanner` extends): when the plan's last frame is reached, the
    first stage that is not complete is planned (a stage whose object is already at its target is
    skipped; a stage whose placed object was displaced is planned again). A monitor request, or a
    phase that ends with the object more than ``phase_check_deviation`` off its prediction,
    replans the current stage from the current state. The policy is `oc_drake.replanning.Replanner`
    (shared with the MuJoCo env); this system reads the ports, calls it at initialization and at
    every tick, and keeps the plan and the `CfGenStatus` it returns in abstract state.

    Args:
        planner: the task planner (CF-Gen for the scene and the task).
        phase_check_deviation: the phase-boundary check's threshold (`oc_drake.monitor.object_deviation`, m).
        replanning: ``False`` switches online replanning off (`oc_drake.replanning.Replanner`).
    """

    def __init__(
        self, *, planner: TaskPlanner, phase_check_deviation: float = PHASE_CHECK_DEVIATION, replanning: bool = True
    ) -> None:
        super().__init__()
        self._replanner = Replanner(
            planner=planner,
            phase_check_deviation=phase_check_deviation,
            replanning=replanning,
            headless=headless_objects(planner.scene),
        )
        self.robot_input = self.DeclareAbstractInputPort("robot", AbstractValue.Make(None))
        self.objects_input = self.DeclareAbstractInputPort("objects", AbstractValue.Make(None))
        self.replan_request_input = self.DeclareVectorInputPort("replan_request", 1)
        self._plan_index = self.DeclareAbstractState(AbstractValue.Make(None))
        self._status_index = self.DeclareAbstractState(AbstractValue.Make(CfGenStatus()))
        self.DeclareInitializationUnrestrictedUpdateEvent(self._Initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(CONTROL_PERIOD_S, 0.0, self._Update)
        self.plan_output = self.DeclareStateOutputPort("plan", self._plan_index)
        self.status_output = self.DeclareStateOutputPort("status", self._status_index)

    @property
    def phase_check_deviation(self) -> float:
        """The phase-boundary check's threshold (m)."""
        return self._replanner.phase_check_deviation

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

    @timed_callback
    def _Initialize(self, context: Context, state: State) -> EventStatus:
        robot, objects = self._inputs(context)
        plan, status = self._replanner.initial(control_tick(context.get_time()), robot, objects)
        self._set(state, plan, status)
        return EventStatus.Succeeded()

    @timed_callback
    def _Update(self, context: Context, state: State) -> EventStatus:
        plan: Plan | None = context.get_abstract_state(int(self._plan_index)).get_value()
        status: CfGenStatus = context.get_abstract_state(int(self._status_index)).get_value()
        robot, objects = self._inputs(context)
        requested = bool(self.replan_request_input.Eval(context)[0] > 0.5)
        new, status = self._replanner.step(control_tick(context.get_time()), plan, status, robot, objects, requested)
        self._set(state, new, status)
        return EventStatus.Succeeded()
