"""Rolling resistance of a ball on the floor: one model for Drake and MuJoCo (pure numpy).

Drake's point contact lets a ball roll on a flat floor without losing speed (a relocated ball once
ended 57 m away); MuJoCo's contacts resist rolling only with ``condim`` 6 and a rolling friction
coefficient. Both simulators get the same model, a coefficient of rolling resistance
`ROLLING_RESISTANCE` (``C_rr``, dimensionless, the ratio of the resisting force to the load):

- MuJoCo: the ball's geom has ``condim`` 6 and rolling friction ``C_rr * r`` (a length: the torque
  that resists rolling is at most that times the normal force), `mujoco_rolling_friction`;
- Drake: `rolling_resistance_force` applies ``C_rr * m * g`` at the ball's centre against its
  horizontal velocity while it rests on the floor (`oc_drake.systems.rolling_resistance`), and
  `spin_resistance_torque` the torsional friction MuJoCo's ``condim`` 6 has (`TORSIONAL_FRICTION_M`)
  against its spin about the vertical.

For a solid sphere rolling without slipping the two decelerate it alike: a torque ``tau`` against
the rolling and a force ``tau / r`` at the centre both give ``a = (tau / r) / (7 m / 5)``, so
``a = 5 C_rr g / 7`` (0.35 m/s^2 at ``C_rr`` 0.05: a ball kicked at 2 m/s rolls about 5.7 m). The load
is taken as the ball's weight (a ball pressed down by a hand carries more; the force is only for the
floor, where it rolls free). Below `SPEED_EPS_M_S` the force falls linearly to zero so the ball comes to
rest without chattering.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

ROLLING_RESISTANCE = 0.05
"""C_rr of a ball on the floor (a soccer ball on short grass is about 0.03 to 0.1; on a hard floor about 0.01)."""
GRAVITY = 9.81
"""m/s^2."""
FLOOR_MARGIN_M = 5e-3
"""A ball whose lowest point is within this of the floor (z = 0) is on it, m."""
SPEED_EPS_M_S = 0.02
"""Below this horizontal speed the force is proportional to the speed, m/s."""
TORSIONAL_FRICTION_M = 0.005
"""The floor's resistance to a ball spinning about the vertical, a length: the torque is at most this times the load (MuJoCo's torsional friction, its default, which the ball geoms keep)."""
SPIN_EPS_RAD_S = 0.2
"""Below this spin the torque is proportional to it, rad/s."""


def mujoco_rolling_friction(radius: float) -> float:
    """The rolling friction coefficient of a MuJoCo ball geom of ``radius`` (m): ``C_rr * radius``, m."""
    if not (np.isfinite(radius) and radius > 0):
        raise ValueError(f"radius: expected a positive number of metres, got {radius!r}")
    return ROLLING_RESISTANCE * radius


def rolling_resistance_force(
    position: ArrayLike, velocity: ArrayLike, radius: float, mass: float, surface_z: float = 0.0
) -> FloatArray:
    """(3,) world force, N, on the centre of a ball at ``position`` moving at ``velocity`` (both (3,), world, m, m/s).

    Zero unless the ball lies on the surface at height ``surface_z`` (the floor, 0, or the top of a box,
    `surface_under`): its lowest point at most `FLOOR_MARGIN_M` above it; there ``-C_rr m g`` along its
    horizontal velocity, scaled down linearly below `SPEED_EPS_M_S`.
    """
    p = np.asarray(position, dtype=np.float64)
    v = np.asarray(velocity, dtype=np.float64)
    force = np.zeros(3)
    if p[2] - radius - surface_z > FLOOR_MARGIN_M:
        return force
    speed = float(np.hypot(v[0], v[1]))
    if speed == 0.0:
        return force
    magnitude = ROLLING_RESISTANCE * mass * GRAVITY * min(1.0, speed / SPEED_EPS_M_S)
    force[:2] = -magnitude * v[:2] / speed
    return force


def spin_resistance_torque(
    position: ArrayLike, angular_velocity: ArrayLike, radius: float, mass: float, surface_z: float = 0.0
) -> FloatArray:
    """(3,) world torque, N m, on a ball at ``position`` spinning at ``angular_velocity`` (both (3,), world, m, rad/s).

    Zero unless the ball lies on the surface at ``surface_z`` (as `rolling_resistance_force`); there
    ``-TORSIONAL_FRICTION_M m g`` about world z against the spin's z component, scaled down linearly
    below `SPIN_EPS_RAD_S`. Drake's point contact has no torsional friction: a kicked ball went on
    spinning where it stopped (1 to 3 rad/s for minutes), which no task's rest test accepts; MuJoCo's
    ``condim`` 6 contact resists the spin with the same coefficient.
    """
    p = np.asarray(position, dtype=np.float64)
    w = np.asarray(angular_velocity, dtype=np.float64)
    torque = np.zeros(3)
    if p[2] - radius - surface_z > FLOOR_MARGIN_M:
        return torque
    torque[2] = -TORSIONAL_FRICTION_M * mass * GRAVITY * float(np.clip(w[2] / SPIN_EPS_RAD_S, -1.0, 1.0))
    return torque


LEVEL_COS = 0.985
"""A box's face is level when its normal is within about 10 degrees of vertical (the cosine)."""


def surface_under(position: ArrayLike, radius: float, boxes: list[tuple[FloatArray, FloatArray, FloatArray]]) -> float:
    """The height of the surface a ball at ``position`` (m, world) rests on: the top of a box under it, or the floor, 0.

    ``boxes`` are (centre (3,), rotation (3, 3), half extents (3,)) in the world frame. A box counts when one of its
    faces is level (`LEVEL_COS`), its top lies within `FLOOR_MARGIN_M` of the ball's lowest point, and the ball's
    centre lies over that face. Drake's point contact lets a ball roll across a box's top as freely as across the
    floor (a ball put onto a pushed box rolled off it at 0.1 m/s); MuJoCo's ``condim`` 6 resists rolling on every
    contact of the ball, so both resist on the box too.
    """
    p = np.asarray(position, dtype=np.float64)
    bottom = float(p[2]) - radius
    for centre, rotation, half in boxes:
        up = np.abs(rotation[2])  # |cos| of each box axis to world z
        axis = int(np.argmax(up))
        if up[axis] < LEVEL_COS:
            continue
        top = float(centre[2]) + float(half[axis]) * float(up[axis])
        if abs(bottom - top) > FLOOR_MARGIN_M:
            continue
        local = rotation.T @ (p - np.asarray(centre))
        others = [i for i in range(3) if i != axis]
        if all(abs(float(local[i])) <= float(half[i]) for i in others):
            return top
    return 0.0
