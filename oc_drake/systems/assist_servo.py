"""`AssistServo`: the pieces `AssistedExecutor` and `PelvisAssist` share: the servo's state, its inputs, the wrench output.

A mixin for a `LeafSystem`. Each system calls `_DeclareServo` for the bodies, the adapter and the
servo's discrete state, declares its ports in its own order (`_DeclareWrenchOutput` for
``pelvis_wrench``), and reads the held command and assist with `servo_command` and `assist`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.systems.framework import Context, LeafSystem

from oc_drake.adapters import DrakeRobotAdapter
from oc_drake.assist import AssistOutput, ServoCommand
from oc_drake.models import g1
from oc_drake.state import RobotState


class AssistServo(LeafSystem):
    """The assist servo's shared state and outputs (see the module docstring)."""

    def _DeclareServo(self, plant: Any, robot: Any) -> None:
        """The pelvis and torso bodies, the state adapter, and the discrete state: command, started, assist."""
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
        self._command = self.DeclareDiscreteState(ServoCommand.SIZE)
        """The last 50 Hz command, a `ServoCommand` in its flat form."""
        self._started = self.DeclareDiscreteState(1)
        self._assist = self.DeclareDiscreteState(AssistOutput.SIZE)
        """The assist of the last physics step, an `AssistOutput` in its flat form."""

    def _DeclareWrenchOutput(self) -> None:
        """The ``pelvis_wrench`` output: the held assist as two `ExternallyAppliedSpatialForce` (pelvis, torso)."""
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
        """The applied wrench's force impulse (N s) and torque impulse (N m s) so far."""
        a = self.assist(context)
        return a.force_impulse, a.torque_impulse

    def servo_command(self, context: Context) -> ServoCommand | None:
        """The command the servo tracks in ``context``, or ``None`` before the first 50 Hz update."""
        if context.get_discrete_state(self._started).value()[0] < 0.5:
            return None
        return ServoCommand.from_vector(context.get_discrete_state(self._command).value())

    def _ServoInputs(self, context: Context, plant_state_input: Any, body_poses_input: Any) -> tuple[RobotState, Any]:
        """The robot's state and the torso link's origin (3,) now, from the plant's state and body-pose inputs."""
        x = plant_state_input.Eval(context)
        state = self._adapter.from_vectors(x[: self._nq], x[self._nq :])
        return state, body_poses_input.Eval(context)[self._torso_row].translation()

    def _CalcWrench(self, context: Context, output: AbstractValue) -> None:
        wrenches = self.assist(context).body_wrenches()
        pelvis, torso = self._wrench  # set_value copies them into the output
        pelvis.F_Bq_W = SpatialForce(wrenches[0])
        torso.F_Bq_W = SpatialForce(wrenches[1])
        output.set_value(self._wrench)
