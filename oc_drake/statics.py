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
from oc_drake.models.urdf import Joint, RobotDescription
from oc_drake.spatial import quat_to_rotation

FloatArray = NDArray[np.float64]
GRAVITY = np.array([0.0, 0.0, -9.81])
_EYE = np.eye(3)
_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])
_NEXT = np.array([1, 2, 0])
_PREVIOUS = np.array([2, 0, 1])


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """``np.cross`` of (..., 3) arrays, the same products and differences, without its axis handling."""
    a, b = np.asarray(a), np.asarray(b)
    return a[..., _NEXT] * b[..., _PREVIOUS] - a[..., _PREVIOUS] * b[..., _NEXT]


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
        self._weights = self.mass[:, None] * GRAVITY  # (L, 3)
        self._distal_f = self.distal.astype(np.float64)
        self._distal_weights = self._distal_f @ self._weights  # (29, 3): the weight beyond each joint
        self._tracked_distal_f = self.tracked_distal.astype(np.float64)
        self._build_tree(d, by_child, self.fk.bodies)

    def _build_tree(self, d: RobotDescription, by_child: dict[str, Joint], bodies: tuple[str, ...]) -> None:
        """The constants of `pose`: the links on the way to ``bodies``, as 4 x 4 transforms, batched by depth.

        Node 0 is the root (the pelvis); the others are sorted by their depth in the tree, so the
        nodes of one depth are a contiguous block whose transforms one batched product gives.
        """
        depth = {d.root: 0}
        for body in bodies:
            chain = []
            b = body
            while b not in depth:
                chain.append(b)
                b = by_child[b].parent
            for link in reversed(chain):
                depth[link] = depth[by_child[link].parent] + 1
        nodes = sorted(depth, key=lambda n: depth[n])  # stable: the root first, then by depth
        index = {n: i for i, n in enumerate(nodes)}
        local = np.zeros((len(nodes), 4, 4))
        local[:, 3, 3] = 1.0
        revolute, columns, axes = [], [], []
        for i, link in enumerate(nodes[1:], start=1):
            joint = by_child[link]
            local[i, :3, :3] = joint.R_PJ
            local[i, :3, 3] = joint.origin_xyz
            if joint.type == "revolute":
                revolute.append(i)
                columns.append(g1.JOINT_INDEX[joint.name])
                axes.append(joint.axis / np.linalg.norm(joint.axis))
        a = np.array(axes)
        x, y, z = a[:, 0], a[:, 1], a[:, 2]
        zero = np.zeros_like(x)
        self._local = local
        self._revolute = np.array(revolute)
        self._columns = np.array(columns)
        self._R_PJ = local[self._revolute, :3, :3].copy()
        # Rodrigues, R = c I + (1 - c) a a^T + s [a]x, term by term as `spatial.axis_angle_to_rotation` sums it
        self._outer = a[:, :, None] * a[:, None, :]
        self._skew = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], axis=-1).reshape(-1, 3, 3)
        self._levels = []
        for level in range(1, max(depth.values()) + 1):
            block = [i for i, n in enumerate(nodes) if depth[n] == level]
            parents = np.array([index[by_child[nodes[i]].parent] for i in block])
            self._levels.append((block[0], block[-1] + 1, parents))
        self._num_nodes = len(nodes)
        self._link_rows = np.array([index[n] for n in self.links])
        self._com_h = np.concatenate([self.com, np.ones((len(self.links), 1))], axis=1)[:, :, None]  # (L, 4, 1)
        self._joint_nodes = np.array([index[d.joint(j).child] for j in g1.JOINT_NAMES])
        # columns: the origin (0, 0, 0, 1) and the axis (a, 0) of each joint in its child's frame
        self._joint_h = np.zeros((g1.NUM_JOINTS, 4, 2))
        self._joint_h[:, 3, 0] = 1.0
        self._joint_h[:, :3, 1] = self.axes
        self._tracked_nodes = np.array([index[b] for b in g1.TRACKED_BODIES])

    def pose(self, base_position: FloatArray, base_quaternion: FloatArray, joint_positions: FloatArray) -> _Pose:
        """The world frames this model needs for one configuration.

        The same forward kinematics as `ForwardKinematics` (``self.fk``), in fewer numpy calls:
        every joint's rotation in one batched call, then one product per depth of the tree.
        """
        angles = np.asarray(joint_positions, dtype=np.float64)[self._columns]
        c = np.cos(angles)[:, None, None]
        s = np.sin(angles)[:, None, None]
        rotation = c * _EYE + (1 - c) * self._outer + s * self._skew
        local = self._local.copy()
        local[self._revolute, :3, :3] = self._R_PJ @ rotation
        T = np.empty((self._num_nodes, 4, 4))
        T[0, :3, :3] = quat_to_rotation(base_quaternion)
        T[0, :3, 3] = base_position
        T[0, 3] = _LAST_ROW
        for start, stop, parents in self._levels:
            np.matmul(T[parents], local[start:stop], out=T[start:stop])
        coms = (T[self._link_rows] @ self._com_h)[:, :3, 0]
        joints = T[self._joint_nodes] @ self._joint_h  # (29, 4, 2): origin, axis
        tracked = T[self._tracked_nodes]
        return _Pose(coms, joints[:, :3, 0], joints[:, :3, 1], tracked[:, :3, 3], tracked[:, :3, :3])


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
    # sum over distal links of (c - o) x w = (sum c x w) - o x (sum w), for every joint at once
    moment: FloatArray = mm._distal_f @ _cross(pose.coms, mm._weights) - _cross(pose.origins, mm._distal_weights)
    if forces:
        # the same identity over the forces: joint j carries sum_k d_jk (p_k x f_k) - o_j x (sum_k d_jk f_k)
        carry = mm._tracked_distal_f[:, [body for body, _, _ in forces]]  # (29, F)
        f = np.array([force for _, _, force in forces], dtype=np.float64)
        moment += carry @ _cross(np.array([point for _, point, _ in forces], dtype=np.float64), f)
        moment -= _cross(pose.origins, carry @ f)
    if torques:
        moment += mm._tracked_distal_f[:, [body for body, _ in torques]] @ np.array([t for _, t in torques], dtype=np.float64)
    return -np.einsum("ji,ji->j", pose.axes, moment)
