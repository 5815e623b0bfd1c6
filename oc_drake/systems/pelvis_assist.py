"""`PelvisAssist`: the assisted executor's pelvis wrench, scaled, beside another executor (the policy's)."""

from __future__ import annotations

from typing import Any

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, DiscreteValues, EventStatus

from oc_drake.assist import AssistedController, AssistGains, ServoCommand, servo_step
from oc_drake.plan import Plan
from oc_drake.systems.assist_servo import AssistServo
from oc_drake.systems.contact_flow_sampler import control_tick
from oc_drake.systems.profiling import timed_callback
from oc_drake.systems.values import expect
from oc_drake.timing import CONTROL_PERIOD_S, PHYSICS_TIME_STEP_S


class PelvisAssist(AssistServo):
    """The pelvis wrench of the assisted executor times ``scale``, for a loop whose joints another executor drives.

    .. pydrake_system::

        name: PelvisAssist
        input_ports:
        - plan
        - plant_state
        - body_poses
        output_ports:
        - assist
        - pelvis_wrench

    The same cores and timing as `AssistedExecutor`'s wrench: every 20 ms the command of the
    plan's frame of the tick (`oc_drake.assist.AssistedController`, its pelvis target; no object
    states, so no hold torque, which the wrench does not use); every 5 ms
    `oc_drake.assist.servo_step` with ``scale``, of which only the `AssistOutput` is kept (the
    joints are the other executor's). ``pelvis_wrench`` (two `ExternallyAppliedSpatialForce`, pelvis
    and torso, for the plant's applied-spatial-force input) and ``assist`` (the impulses so far)
    are held between physics steps (no direct feedthrough).

    Args:
        plant: the finalized plant (for the pelvis's indices in its state).
        robot: the G1's model instance.
        scale: multiplies the wrench (`servo_step`'s ``scale``), in (0, 1].
        gains: gains and bounds of the assist (`AssistGains()` by default).
    """

    def __init__(self, *, plant: Any, robot: Any, scale: float, gains: AssistGains | None = None) -> None:
        super().__init__()
        if not (np.isfinite(scale) and 0.0 < scale <= 1.0):
            raise ValueError(f"scale: must lie in (0, 1], got {scale!r}")
        self.scale = float(scale)
        self.controller = AssistedController({}, {}, gains)
        self.gains = self.controller.gains
        self._DeclareServo(plant, robot)
        self.plan_input = self.DeclareAbstractInputPort("plan", AbstractValue.Make(None))
        self.plant_state_input = self.DeclareVectorInputPort("plant_state", plant.num_multibody_states())
        self.body_poses_input = self.DeclareAbstractInputPort("body_poses", plant.get_body_poses_output_port().Allocate())
        self.DeclarePeriodicDiscreteUpdateEvent(CONTROL_PERIOD_S, 0.0, self._Update)
        self.DeclarePeriodicDiscreteUpdateEvent(PHYSICS_TIME_STEP_S, 0.0, self._UpdateServo)
        self.assist_output = self.DeclareStateOutputPort("assist", self._assist)
        self._DeclareWrenchOutput()

    @timed_callback
    def _Update(self, context: Context, discrete_state: DiscreteValues) -> EventStatus:
        plan = expect(self.plan_input.Eval(context), Plan, "plan")
        command = self.controller(plan.reference, plan.frame(control_tick(context.get_time())))
        discrete_state.get_mutable_vector(self._command).SetFromVector(
            ServoCommand.from_command(command, context.get_time()).to_vector()
        )
        discrete_state.get_mutable_vector(self._started).SetFromVector([1.0])
        return EventStatus.Succeeded()

    @timed_callback
    def _UpdateServo(self, context: Context, discrete_state: DiscreteValues) -> EventStatus:
        state, torso = self._ServoInputs(context, self.plant_state_input, self.body_poses_input)
        _, assist = servo_step(
            self.servo_command(context), context.get_time(), state, torso, self.assist(context), self.gains, scale=self.scale
        )
        discrete_state.get_mutable_vector(self._assist).SetFromVector(assist.to_vector())
        return EventStatus.Succeeded()
