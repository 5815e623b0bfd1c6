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


def plan_flow(plan: Plan, robot: RobotSnapshot, tick: int) -> np.ndarray:
    """(539,) the contact flow of ``plan``'s frame for ``tick`` in the torso-yaw frame of ``robot``.

    `sample_flow_vector` of the plan's frame ``tick - plan.start_tick`` (held at both ends) at the
    torso pose of ``robot.bodies``: what the sampler stores at a tick and what the policy executor
    observes at it.
    """
    p_WT, R_WT = robot.bodies.torso
    return sample_flow_vector(plan.targets, plan.frame(tick), p_WT, R_WT)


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

    Drake runs the discrete updates of a time after its unrestricted ones (the plant's step,
    CF-Gen's, the policy and the kinematic executors'), from what those wrote: at tick k the
    sampler reads the plan CF-Gen holds after the tick and (in the physical loops) the robot one
    plant step (5 ms) after it, and the output holds that flow until tick k + 1; a system reading
    it at tick k gets tick k - 1's.
    The log records this output. The policy executor does not read it: it samples the plan itself
    in its update (`plan_flow`), at the state of its own tick, as the training env does.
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
        flow = plan_flow(plan, robot, control_tick(context.get_time()))
        discrete_state.get_mutable_vector(self._flow).SetFromVector(flow)
        return EventStatus.Succeeded()
