"""`ObjectStatesSystem`: the plant's movable objects as one `ObjectStates` payload."""

from __future__ import annotations

from typing import Any

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem

from oc_drake.state import ObjectStates


class ObjectStatesSystem(LeafSystem):
    """Reads the movable objects' poses and velocities from the plant's body ports.

    .. pydrake_system::

        name: ObjectStatesSystem
        input_ports:
        - body_poses
        - body_spatial_velocities
        output_ports:
        - objects

    ``objects`` is an `ObjectStates` (names in scene order, poses (M, 7), velocities (M, 6), world
    frame), a cached calculation read by the 50 Hz systems in their updates.

    Args:
        plant: the finalized plant.
        bodies: object name -> its body, in scene order.
    """

    def __init__(self, *, plant: Any, bodies: dict[str, Any]) -> None:
        super().__init__()
        self._names = tuple(bodies)
        self._indices = [int(b.index()) for b in bodies.values()]
        self.body_poses_input = self.DeclareAbstractInputPort("body_poses", plant.get_body_poses_output_port().Allocate())
        self.body_velocities_input = self.DeclareAbstractInputPort(
            "body_spatial_velocities", plant.get_body_spatial_velocities_output_port().Allocate()
        )
        self.objects_output = self.DeclareAbstractOutputPort(
            "objects", lambda: AbstractValue.Make(None), self._Calc, prerequisites_of_calc={self.all_input_ports_ticket()}
        )

    def _Calc(self, context: Context, output: AbstractValue) -> None:
        poses = self.body_poses_input.Eval(context)
        velocities = self.body_velocities_input.Eval(context)
        p = np.zeros((len(self._names), 7))
        v = np.zeros((len(self._names), 6))
        for k, i in enumerate(self._indices):
            X, V = poses[i], velocities[i]
            p[k, :3] = X.translation()
            p[k, 3:] = X.rotation().ToQuaternion().wxyz()
            v[k, :3] = V.translational()
            v[k, 3:] = V.rotational()
        output.set_value(ObjectStates(self._names, p, v))
