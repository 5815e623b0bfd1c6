"""`RobotStateSystem`: the plant's state and body poses as one `RobotSnapshot` for the 50 Hz systems."""

from __future__ import annotations

from typing import Any

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem

from oc_drake.adapters import DrakeRobotAdapter
from oc_drake.models import g1
from oc_drake.state import BodyPoses, RobotSnapshot


class RobotStateSystem(LeafSystem):
    """Converts the plant's state to the simulator-independent `RobotSnapshot`.

    .. pydrake_system::

        name: RobotStateSystem
        input_ports:
        - plant_state
        - body_poses
        output_ports:
        - robot

    ``plant_state`` is the plant's full state (nq + nv); ``body_poses`` the plant's body-pose
    output (every body's world pose, computed by the plant anyway). ``robot`` is the
    `RobotSnapshot` (canonical joint order, world-frame twists, the tracked bodies' poses);
    it is a cached calculation with direct feedthrough, read by the 50 Hz systems in their
    updates, so it adds no algebraic loop.

    Args:
        plant: the finalized plant holding the G1.
        robot: the G1's model instance.
    """

    def __init__(self, *, plant: Any, robot: Any) -> None:
        super().__init__()
        self._adapter = DrakeRobotAdapter(plant, robot)
        self._nq = plant.num_positions()
        self._body_indices = [int(plant.GetBodyByName(name, robot).index()) for name in g1.TRACKED_BODIES]
        self.plant_state_input = self.DeclareVectorInputPort("plant_state", plant.num_multibody_states())
        self.body_poses_input = self.DeclareAbstractInputPort("body_poses", plant.get_body_poses_output_port().Allocate())
        self.robot_output = self.DeclareAbstractOutputPort(
            "robot",
            lambda: AbstractValue.Make(None),
            self._CalcRobot,
            prerequisites_of_calc={self.all_input_ports_ticket()},
        )

    def _CalcRobot(self, context: Context, output: AbstractValue) -> None:
        x = self.plant_state_input.Eval(context)
        poses = self.body_poses_input.Eval(context)
        positions = np.array([poses[i].translation() for i in self._body_indices])
        rotations = np.array([poses[i].rotation().matrix() for i in self._body_indices])
        output.set_value(RobotSnapshot(self._adapter.from_vectors(x[: self._nq], x[self._nq :]), BodyPoses(positions, rotations)))
