"""`ContactFlowSampler`: the plan sampled into the 539-value contact flow, held at 50 Hz."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, EventStatus, LeafSystem

from oc_drake.contact_flow import FLOW_SIZE, sample_flow_vector
from oc_drake.plan import Plan
from oc_drake.state import RobotSnapshot
from oc_drake.systems.profiling import timed_callback
from oc_drake.systems.values import expect
from oc_drake.timing import CONTROL_PERIOD_S


def control_tick(time_s: float) -> int:
    """The control tick at ``time_s`` (ticks are 20 ms apart, tick 0 at t = 0)."""
    return int(round(time_s / CONTROL_PERIOD_S))


class ContactFlowSampler(LeafSystem):
    """Samples the current plan at the 11 contact-flow offsets, in the current torso-yaw frame.

    .. pydrake_system::

        name: ContactFlowSampler
        input_ports:
        - plan
        - robot
        output_ports:
        - contact_flow

    ``plan`` carries a `Plan` (a `Reference` and its start tick), ``robot`` a `RobotSnapshot`.
    Every 20 ms (a periodic discrete update at t = 0, 0.02, ...) the sampler computes
    `sample_flow_vector` for the frame ``tick - plan.start_tick`` and stores it in its discrete
    state; ``contact_flow`` (539) is that state: a zero-order hold with no direct feedthrough.
    Before the first update the flow is all zeros.
    """

    def __init__(self) -> None:
        super().__init__()
        self.plan_input = self.DeclareAbstractInputPort("plan", AbstractValue.Make(None))
        self.robot_input = self.DeclareAbstractInputPort("robot", AbstractValue.Make(None))
        self._flow = self.DeclareDiscreteState(BasicVector(np.zeros(FLOW_SIZE)))
        self.DeclarePeriodicDiscreteUpdateEvent(CONTROL_PERIOD_S, 0.0, self._Update)
        self.contact_flow_output = self.DeclareStateOutputPort("contact_flow", self._flow)

    @timed_callback
    def _Update(self, context: Context, discrete_state: DiscreteValues) -> EventStatus:
        plan = expect(self.plan_input.Eval(context), Plan, "plan")
        robot = expect(self.robot_input.Eval(context), RobotSnapshot, "robot")
        p_WT, R_WT = robot.bodies.torso
        flow = sample_flow_vector(plan.targets, plan.frame(control_tick(context.get_time())), p_WT, R_WT)
        discrete_state.get_mutable_vector(self._flow).SetFromVector(flow)
        return EventStatus.Succeeded()
