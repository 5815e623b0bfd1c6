"""Static joint torques of the G1: gravity and external point forces, in numpy.

The torque a joint must give to hold a pose still is the moment, about its axis, of every
external force acting on the links beyond it (seen from the pelvis): the links' weights, and
the forces of the world on the robot (the ground under a foot, an object on a hand). With the
pelvis as the root this needs no contact solver: the caller says which forces act where.
Used by the standing controller (both feet loaded) and the assisted executor (feet loaded as
the plan's contacts say, hands pressing on an object).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from oc_drake.kinematics import ForwardKinematics
from oc_drake.models import g1

FloatArray = NDArray[np.float64]
GRAVITY = np.array([0.0, 0.0, -9.81])


class MassModel:
    """Every massive link of the G1 and, for every canonical joint, the links beyond it.

    Attributes:
        links: the massive links.
        mass: (L,) kg.
        com: (L, 3) centre of mass in each link's frame, m.
        axes: (29, 3) each joint's axis in its child link's frame.
        distal: (29, L) whether link ``l`` lies beyond joint ``j`` (seen from the pelvis).
        total_mass: kg.
    """

    def __init__(self) -> None:
        d = g1.g1_description()
        self.links = [name for name, link in d.links.items() if link.inertial is not None and link.inertial.mass > 0]
        self.mass = np.array([d.links[n].inertial.mass for n in self.links])  # type: ignore[union-attr]
        self.com = np.array([d.links[n].inertial.com for n in self.links])  # type: ignore[union-attr]
        joint_child = [d.joint(j).child for j in g1.JOINT_NAMES]
        extra = [b for b in (*joint_child, *g1.TRACKED_BODIES) if b not in self.links]
        self.fk = ForwardKinematics([*self.links, *dict.fromkeys(extra)])
        self._joint_rows = np.array([self.fk.bodies.index(b) for b in joint_child])
        self._tracked_rows = np.array([self.fk.bodies.index(b) for b in g1.TRACKED_BODIES])
        axes = np.array([d.joint(j).axis for j in g1.JOINT_NAMES], dtype=np.float64)
        self.axes = axes / np.linalg.norm(axes, axis=1, keepdims=True)
        by_child = {j.child: j for j in d.joints}

        def beyond(bodies: list[str] | tuple[str, ...]) -> NDArray[np.bool_]:
            """(29, B): whether body ``b`` lies beyond canonical joint ``j`` (the joints between it and the pelvis)."""
            out = np.zeros((g1.NUM_JOINTS, len(bodies)), dtype=bool)
            for b, link in enumerate(bodies):
                chain = link
                while chain != d.root:
                    joint = by_child[chain]
                    if joint.name in g1.JOINT_INDEX:
                        out[g1.JOINT_INDEX[joint.name], b] = True
                    chain = joint.parent
            return out

        self.distal = beyond(self.links)
        self.tracked_distal = beyond(g1.TRACKED_BODIES)
        """(29, 5): which joints carry a force applied to a tracked body."""
        self.total_mass = float(self.mass.sum())

    def pose(self, base_position: FloatArray, base_quaternion: FloatArray, joint_positions: FloatArray) -> _Pose:
        """The world frames this model needs for one configuration."""
        p, R = self.fk(base_position, base_quaternion, joint_positions)
        n = len(self.links)
        c = p[:n] + np.einsum("bij,bj->bi", R[:n], self.com)
        origins = p[self._joint_rows]
        axes_w = np.einsum("jik,jk->ji", R[self._joint_rows], self.axes)
        return _Pose(c, origins, axes_w, p[self._tracked_rows], R[self._tracked_rows])


class _Pose:
    """One configuration's link centres of mass, joint origins and axes, tracked-body frames (world)."""

    def __init__(self, coms: FloatArray, origins: FloatArray, axes: FloatArray, tracked_p: FloatArray, tracked_R: FloatArray):
        self.coms = coms
        self.origins = origins
        self.axes = axes
        self.tracked_p = tracked_p
        self.tracked_R = tracked_R


_MASS_MODEL: MassModel | None = None


def mass_model() -> MassModel:
    """The G1's `MassModel`, built once."""
    global _MASS_MODEL
    if _MASS_MODEL is None:
        _MASS_MODEL = MassModel()
    return _MASS_MODEL


def center_of_mass_of(pose: _Pose) -> FloatArray:
    """(3,) whole-body centre of mass, m."""
    mm = mass_model()
    return (mm.mass[:, None] * pose.coms).sum(0) / mm.total_mass


def static_torques(
    pose: _Pose,
    forces: list[tuple[int, FloatArray, FloatArray]],
    torques: list[tuple[int, FloatArray]] = (),  # type: ignore[assignment]
) -> FloatArray:
    """(29,) joint torques, N m, that hold ``pose`` still against gravity, ``forces`` and ``torques``.

    Args:
        pose: from `MassModel.pose`.
        forces: external forces on the robot: (tracked-body row of `g1.TRACKED_BODIES`, point of
            application (3,) in the world, force (3,) in the world, N). The ground under a foot
            pushes up; an object squeezed by a hand pushes back on the hand.
        torques: external torques on the robot: (tracked-body row, torque (3,) in the world, N m).
    """
    mm = mass_model()
    weights = mm.mass[:, None] * GRAVITY  # (L, 3)
    # sum over distal links of (c - o) x w = (sum c x w) - o x (sum w), for every joint at once
    moment: FloatArray = mm.distal @ np.cross(pose.coms, weights) - np.cross(pose.origins, mm.distal @ weights)
    for body, point, force in forces:
        rows = mm.tracked_distal[:, body]
        moment[rows] += np.cross(point, force) - np.cross(pose.origins[rows], force)
    for body, torque in torques:
        moment[mm.tracked_distal[:, body]] += torque
    return -np.einsum("ji,ji->j", pose.axes, moment)
