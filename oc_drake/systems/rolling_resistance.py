"""`RollingResistance`: the floor's resistance to a rolling ball, as forces on the plant (`oc_drake.rolling`)."""

from __future__ import annotations

from typing import Any

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.systems.framework import Context, LeafSystem

from oc_drake.rolling import rolling_resistance_force, spin_resistance_torque, surface_under


class RollingResistance(LeafSystem):
    """Applies `oc_drake.rolling.rolling_resistance_force` and `spin_resistance_torque` to every ball of the plant.

    .. pydrake_system::

        name: RollingResistance
        input_ports:
        - body_poses
        - body_spatial_velocities
        output_ports:
        - forces

    ``forces`` is a list of `ExternallyAppliedSpatialForce`, one per ball, at its centre, in the
    world frame; it reads the plant's state outputs (the plant's state breaks the loop), so it
    changes at every physics step.

    A ball resting on the level top of one of ``boxes`` (a pushed box, a table) is resisted there as on the
    floor (`oc_drake.rolling.surface_under`).

    Args:
        plant: the finalized plant.
        balls: ball name -> (its body, radius m, mass kg).
        boxes: name -> (its body, (3,) half extents m) of the movable box-shaped bodies a ball may rest on.
        fixed_boxes: (centre (3,), rotation (3, 3), half extents (3,)), world, of the static ones (tables).
    """

    def __init__(
        self,
        *,
        plant: Any,
        balls: dict[str, tuple[Any, float, float]],
        boxes: dict[str, tuple[Any, Any]] | None = None,
        fixed_boxes: list[tuple[Any, Any, Any]] | None = None,
    ) -> None:
        super().__init__()
        self._balls = [(body.index(), float(radius), float(mass)) for body, radius, mass in balls.values()]
        self._boxes = [(body.index(), np.asarray(half, dtype=np.float64)) for body, half in (boxes or {}).values()]
        self._fixed: list[tuple[Any, Any, Any]] = [
            (np.asarray(c, dtype=np.float64), np.asarray(R, dtype=np.float64), np.asarray(h, dtype=np.float64))
            for c, R, h in (fixed_boxes or [])
        ]
        self.body_poses_input = self.DeclareAbstractInputPort("body_poses", plant.get_body_poses_output_port().Allocate())
        self.body_velocities_input = self.DeclareAbstractInputPort(
            "body_spatial_velocities", plant.get_body_spatial_velocities_output_port().Allocate()
        )
        self.forces_output = self.DeclareAbstractOutputPort(
            "forces",
            lambda: AbstractValue.Make([ExternallyAppliedSpatialForce() for _ in self._balls]),
            self._Calc,
            prerequisites_of_calc={self.all_input_ports_ticket()},
        )

    def _Calc(self, context: Context, output: AbstractValue) -> None:
        poses = self.body_poses_input.Eval(context)
        velocities = self.body_velocities_input.Eval(context)
        forces = []
        boxes: list[tuple[Any, Any, Any]] = [
            (poses[int(i)].translation(), poses[int(i)].rotation().matrix(), half) for i, half in self._boxes
        ]
        boxes += self._fixed
        for index, radius, mass in self._balls:
            X, V = poses[int(index)], velocities[int(index)]
            z = surface_under(X.translation(), radius, boxes) if boxes else 0.0
            f = ExternallyAppliedSpatialForce()
            f.body_index = index
            f.p_BoBq_B = np.zeros(3)
            f.F_Bq_W = SpatialForce(
                spin_resistance_torque(X.translation(), V.rotational(), radius, mass, z),
                rolling_resistance_force(X.translation(), V.translational(), radius, mass, z),
            )
            forces.append(f)
        output.set_value(forces)
