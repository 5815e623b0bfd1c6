"""`RobotState` and `ObjectState`: the simulator-independent state every core reads.

One convention, whatever simulator produced the state (the two adapters in
`oc_drake.adapters` absorb the differences):

- ``base_position``: pelvis origin in the world, m.
- ``base_quaternion``: pelvis orientation (w, x, y, z).
- ``base_linear_velocity``: velocity of the pelvis origin, expressed in the world, m/s.
- ``base_angular_velocity``: angular velocity of the pelvis, expressed in the world, rad/s.
- ``joint_positions`` / ``joint_velocities``: canonical (Unitree SDK) order, rad and rad/s.

Fields may carry a leading batch shape (N envs); every field then has the same one.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray

from oc_drake.models import g1

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class RobotState:
    """The G1's floating-base state (see the module docstring for frames and units).

    Attributes:
        base_position: (..., 3) m.
        base_quaternion: (..., 4) (w, x, y, z).
        base_linear_velocity: (..., 3) m/s, world frame.
        base_angular_velocity: (..., 3) rad/s, world frame.
        joint_positions: (..., 29) rad, canonical order.
        joint_velocities: (..., 29) rad/s, canonical order.
    """

    base_position: FloatArray
    base_quaternion: FloatArray
    base_linear_velocity: FloatArray
    base_angular_velocity: FloatArray
    joint_positions: FloatArray
    joint_velocities: FloatArray

    @property
    def batch_shape(self) -> tuple[int, ...]:
        """The leading batch shape (``()`` for a single robot)."""
        return self.base_position.shape[:-1]

    @staticmethod
    def standing(
        joint_positions: FloatArray | None = None,
        base_position: FloatArray | None = None,
        base_quaternion: FloatArray | None = None,
    ) -> RobotState:
        """A state at rest: the given (or knees-bent nominal) joints, pelvis at ``base_position``."""
        q = g1.NOMINAL_POSES[g1.DEFAULT_POSE] if joint_positions is None else joint_positions
        return RobotState(
            base_position=np.asarray(base_position if base_position is not None else [0.0, 0.0, 0.76], dtype=np.float64),
            base_quaternion=np.asarray(
                base_quaternion if base_quaternion is not None else [1.0, 0.0, 0.0, 0.0], dtype=np.float64
            ),
            base_linear_velocity=np.zeros(3),
            base_angular_velocity=np.zeros(3),
            joint_positions=np.asarray(q, dtype=np.float64).copy(),
            joint_velocities=np.zeros(g1.NUM_JOINTS),
        )

    def allclose(self, other: RobotState, *, atol: float = 0.0) -> bool:
        """Whether every field agrees with ``other`` within ``atol``."""
        return all(np.allclose(getattr(self, f.name), getattr(other, f.name), rtol=0.0, atol=atol) for f in fields(self))


@dataclass(frozen=True)
class ObjectState:
    """A free object's state, same conventions as `RobotState`'s base.

    Attributes:
        position: (..., 3) bounding-box centre in the world, m.
        quaternion: (..., 4) (w, x, y, z).
        linear_velocity: (..., 3) m/s, world frame.
        angular_velocity: (..., 3) rad/s, world frame.
    """

    position: FloatArray
    quaternion: FloatArray
    linear_velocity: FloatArray
    angular_velocity: FloatArray


@dataclass(frozen=True)
class BodyPoses:
    """World poses of `g1.TRACKED_BODIES` (torso, left hand, right hand, left foot, right foot).

    Attributes:
        positions: (..., 5, 3) m.
        rotations: (..., 5, 3, 3).
    """

    positions: FloatArray
    rotations: FloatArray

    @property
    def torso(self) -> tuple[FloatArray, FloatArray]:
        """The torso pose (p (..., 3), R (..., 3, 3))."""
        return self.positions[..., 0, :], self.rotations[..., 0, :, :]


@dataclass(frozen=True)
class RobotSnapshot:
    """What the 50 Hz systems read about the robot: its state and its tracked bodies' poses.

    The simulator computes the body poses anyway (Drake's body-pose port, MuJoCo's ``xpos``),
    so nothing in the 50 Hz path runs forward kinematics.
    """

    state: RobotState
    bodies: BodyPoses


@dataclass(frozen=True)
class ObjectStates:
    """Poses of the scene's movable objects, by name (the payload of the diagram's object port).

    Attributes:
        names: object names, in scene order.
        poses: (M, 7) position (m) then quaternion (w, x, y, z) of each, world frame.
        velocities: (M, 6) linear (m/s) then angular (rad/s) velocity of each, world frame.
    """

    names: tuple[str, ...]
    poses: FloatArray
    velocities: FloatArray

    def pose(self, name: str) -> FloatArray:
        """(7,) pose of object ``name``; `KeyError` naming the known objects if there is none."""
        try:
            return self.poses[self.names.index(name)]
        except ValueError:
            raise KeyError(f"no object {name!r} (objects: {', '.join(self.names)})") from None
