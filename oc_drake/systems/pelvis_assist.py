"""`PelvisAssist`: the assisted executor's pelvis wrench, scaled, beside another executor (the policy's)."""

from __future__ import annotations

from typing import Any

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.systems.framework import Context, DiscreteValues, EventStatus, LeafSystem

from oc_drake.adapters import DrakeRobotAdapter
from oc_drake.assist import AssistedController, AssistGains, AssistOutput, ServoCommand, servo_step
from oc_drake.models import g1
from oc_drake.plan import Plan
from oc_drake.systems.contact_flow_sampler import control_tick
from oc_drake.systems.profiling import timed_callback
from oc_drake.systems.values import expect
from oc_drake.timing import CONTROL_PERIOD_S, PHYSICS_TIME_STEP_S


class PelvisAssist(LeafSystem):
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
        self._pelvis = plant.GetBodyByName(g1.BASE_BODY, robot).index()
        self._torso = plant.GetBodyByName(g1.TORSO_BODY, robot).index()
        self._torso_row = int(self._torso)
        self._wrench = [ExternallyAppliedSpatialForce(), ExternallyAppliedSpatialForce()]
        """_CalcWrench's two forces (pelvis, torso): their bodies and points are fixed, their wrenches set at each call."""
        for force, body in zip(self._wrench, (self._pelvis, self._torso), strict=True):
            force.body_index = body
            force.p_BoBq_B = np.zeros(3)
        self._adapter = DrakeRobotAdapter(plant, robot)
        self._nq = plant.num_positions()
        self.plan_input = self.DeclareAbstractInputPort("plan", AbstractValue.Make(None))
        self.plant_state_input = self.DeclareVectorInputPort("plant_state", plant.num_multibody_states())
        self.body_poses_input = self.DeclareAbstractInputPort("body_poses", plant.get_body_poses_output_port().Allocate())
        self._command = self.DeclareDiscreteState(ServoCommand.SIZE)
        """The last 50 Hz command, a `ServoCommand` in its flat form."""
        self._started = self.DeclareDiscreteState(1)
        self._assist = self.DeclareDiscreteState(AssistOutput.SIZE)
        """The assist of the last physics step, an `AssistOutput` in its flat form."""
        self.DeclarePeriodicDiscreteUpdateEvent(CONTROL_PERIOD_S, 0.0, self._Update)
        self.DeclarePeriodicDiscreteUpdateEvent(PHYSICS_TIME_STEP_S, 0.0, self._UpdateServo)
        self.assist_output = self.DeclareStateOutputPort("assist", self._assist)
        self.pelvis_wrench_output = self.DeclareAbstractOutputPort(
            "pelvis_wrench",
            lambda: AbstractValue.Make([ExternallyAppliedSpatialForce(), ExternallyAppliedSpatialForce()]),
            self._CalcWrench,
            prerequisites_of_calc={self.discrete_state_ticket(self._assist)},
        )

    def assist(self, context: Context) -> AssistOutput:
        """The assist held in ``context`` (the ``assist`` output, named)."""
        return AssistOutput.from_vector(context.get_discrete_state(self._assist).value())

    def impulses(self, context: Context) -> tuple[float, float]:
        """The applied (scaled) wrench's force impulse (N s) and torque impulse (N m s) so far."""
        a = self.assist(context)
        return a.force_impulse, a.torque_impulse

    def servo_command(self, context: Context) -> ServoCommand | None:
        """The command the servo tracks in ``context``, or ``None`` before the first 50 Hz update."""
        if context.get_discrete_state(self._started).value()[0] < 0.5:
            return None
        return ServoCommand.from_vector(context.get_discrete_state(self._command).value())

    def _CalcWrench(self, context: Context, output: AbstractValue) -> None:
        wrenches = self.assist(context).body_wrenches()
        pelvis, torso = self._wrench  # set_value copies them into the output
        pelvis.F_Bq_W = SpatialForce(wrenches[0])
        torso.F_Bq_W = SpatialForce(wrenches[1])
        output.set_value(self._wrench)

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
        x = self.plant_state_input.Eval(context)
        state = self._adapter.from_vectors(x[: self._nq], x[self._nq :])
        torso = self.body_poses_input.Eval(context)[self._torso_row].translation()
        _, assist = servo_step(
            self.servo_command(context), context.get_time(), state, torso, self.assist(context), self.gains, scale=self.scale
        )
        discrete_state.get_mutable_vector(self._assist).SetFromVector(assist.to_vector())
        return EventStatus.Succeeded()
