"""`FailureMonitorSystem`: `oc_drake.monitor.monitor_step` at 50 Hz, a replan request held as discrete state."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, EventStatus, LeafSystem

from oc_drake.monitor import MonitorConfig, MonitorState, monitor_step
from oc_drake.plan import Plan
from oc_drake.state import ObjectStates
from oc_drake.systems.contact_flow_sampler import control_tick
from oc_drake.systems.profiling import timed_callback
from oc_drake.systems.values import expect
from oc_drake.timing import CONTROL_PERIOD_S


class FailureMonitorSystem(LeafSystem):
    """Compares the observed object poses with the plan's and requests a replan when they drift apart.

    .. pydrake_system::

        name: FailureMonitorSystem
        input_ports:
        - plan
        - objects
        output_ports:
        - deviation
        - replan_request

    ``plan`` carries a `Plan`, ``objects`` an `ObjectStates` (the plan's objects are looked up in
    it by name; a missing one is a `KeyError` naming it). Every 20 ms (a periodic discrete update
    at t = 0, 0.02, ...) the system runs `monitor_step` on the frame ``plan.frame(tick)`` of the
    control tick ``tick = round(t / 0.02)`` and stores the result in its discrete state:

    - ``deviation`` (1): this tick's deviation, m (max over the plan's objects).
    - ``replan_request`` (1): 1.0 while a replan is requested, else 0.0.

    Both outputs are that state (a zero-order hold, no direct feedthrough); before the first
    update both are 0. The state also holds the run of consecutive failure ticks and the start
    tick of the plan last seen; a plan with another start tick (a new plan) restarts the run
    at 0, so one failure gives one request.
    """

    def __init__(self, *, config: MonitorConfig | None = None) -> None:
        """Declare the ports, the state and the 50 Hz update.

        Args:
            config: the monitor's thresholds (default `MonitorConfig()`); a `ValueError` if invalid.
        """
        super().__init__()
        self.config = (config if config is not None else MonitorConfig()).validate()
        self.plan_input = self.DeclareAbstractInputPort("plan", AbstractValue.Make(None))
        self.objects_input = self.DeclareAbstractInputPort("objects", AbstractValue.Make(None))
        self._deviation = self.DeclareDiscreteState(BasicVector(np.zeros(1)))
        self._request = self.DeclareDiscreteState(BasicVector(np.zeros(1)))
        # [consecutive failure ticks, start tick of the plan last seen]
        self._bookkeeping = self.DeclareDiscreteState(BasicVector(np.zeros(2)))
        self.DeclarePeriodicDiscreteUpdateEvent(CONTROL_PERIOD_S, 0.0, self._Update)
        self.deviation_output = self.DeclareStateOutputPort("deviation", self._deviation)
        self.replan_request_output = self.DeclareStateOutputPort("replan_request", self._request)

    def consecutive_ticks(self, context: Context) -> int:
        """The run of consecutive failure ticks held in ``context`` (this system's context)."""
        return int(context.get_discrete_state(self._bookkeeping).GetAtIndex(0))

    @timed_callback
    def _Update(self, context: Context, discrete_state: DiscreteValues) -> EventStatus:
        plan = expect(self.plan_input.Eval(context), Plan, "plan")
        objects = expect(self.objects_input.Eval(context), ObjectStates, "objects")
        count, last_start_tick = context.get_discrete_state(self._bookkeeping).CopyToVector()
        if plan.start_tick != int(last_start_tick):
            count = 0.0
        names = plan.reference.object_names
        observed = np.stack([objects.pose(name) for name in names]) if names else np.zeros((0, 7))
        state = monitor_step(
            self.config,
            MonitorState(consecutive_ticks=int(count)),
            plan.reference,
            plan.frame(control_tick(context.get_time())),
            observed,
        )
        discrete_state.get_mutable_vector(self._deviation).SetAtIndex(0, state.deviation)
        discrete_state.get_mutable_vector(self._request).SetAtIndex(0, 1.0 if state.request else 0.0)
        discrete_state.get_mutable_vector(self._bookkeeping).SetFromVector(
            [float(state.consecutive_ticks), float(plan.start_tick)]
        )
        return EventStatus.Succeeded()
