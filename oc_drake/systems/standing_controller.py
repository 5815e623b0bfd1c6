"""`StandingControllerSystem`: 50 Hz PD targets that keep the G1 standing (see `oc_drake.standing`)."""

from __future__ import annotations

from typing import Any

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, EventStatus, LeafSystem

from oc_drake.adapters import DrakeRobotAdapter
from oc_drake.models import g1
from oc_drake.standing import BalanceGains, StandingController, heading
from oc_drake.state import RobotState
from oc_drake.timing import CONTROL_PERIOD_S


class StandingControllerSystem(LeafSystem):
    """Holds a standing pose: PD targets from a static feedforward and a balance feedback.

    .. pydrake_system::

        name: StandingControllerSystem
        input_ports:
        - plant_state
        output_ports:
        - desired_state

    ``plant_state`` is the plant's full state output (nq + nv); ``desired_state`` (58) is the
    G1's PD desired state, 29 positions then 29 zero velocities, canonical order, held
    between 50 Hz updates (a state output: no direct feedthrough).

    Args:
        plant: the finalized plant holding the G1.
        robot: the G1's model instance.
        initial_state: the robot's initial state (the pose to hold and the balance reference).
        gains: balance gains.
    """

    def __init__(self, *, plant: Any, robot: Any, initial_state: RobotState, gains: BalanceGains | None = None) -> None:
        super().__init__()
        self._adapter = DrakeRobotAdapter(plant, robot)
        self._nq = plant.num_positions()
        self._core = StandingController(initial_state.joint_positions, initial_state.base_position, heading(initial_state), gains)
        initial = np.concatenate([self._core.targets(initial_state), np.zeros(g1.NUM_JOINTS)])
        self.plant_state_input = self.DeclareVectorInputPort("plant_state", plant.num_multibody_states())
        self._targets = self.DeclareDiscreteState(BasicVector(initial))
        self.DeclarePeriodicDiscreteUpdateEvent(CONTROL_PERIOD_S, 0.0, self._Update)
        self.desired_state_output = self.DeclareStateOutputPort("desired_state", self._targets)

    def _Update(self, context: Context, discrete_state: DiscreteValues) -> EventStatus:
        x = self.plant_state_input.Eval(context)
        state = self._adapter.from_vectors(x[: self._nq], x[self._nq :])
        discrete_state.get_mutable_vector(self._targets).get_mutable_value()[: g1.NUM_JOINTS] = self._core.targets(state)
        return EventStatus.Succeeded()
