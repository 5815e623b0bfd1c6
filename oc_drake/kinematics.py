"""Forward kinematics of the G1 in numpy, over a leading batch axis.

Simulator-free: used to cache world poses of the tracked bodies once per reference
segment, and by the training env. The parity tests check it against Drake and MuJoCo.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from oc_drake.models import g1
from oc_drake.models.urdf import RobotDescription
from oc_drake.spatial import axis_angle_to_rotation, quat_to_rotation

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class _Step:
    body: str
    parent: int  # index into the step list, -1 for the base
    R_PJ: FloatArray  # noqa: N815
    p_PJ: FloatArray  # noqa: N815
    axis: FloatArray
    joint_index: int  # canonical joint index, -1 for a fixed joint


class ForwardKinematics:
    """World poses of chosen bodies from a floating-base configuration.

    Args:
        bodies: link names whose poses `__call__` returns, in that order.
        description: the robot tree (the G1 by default).
        joint_names: the order of the joint-position columns (canonical by default).
    """

    def __init__(
        self,
        bodies: Sequence[str] = g1.TRACKED_BODIES,
        *,
        description: RobotDescription | None = None,
        joint_names: Sequence[str] = g1.JOINT_NAMES,
    ) -> None:
        description = description or g1.g1_description()
        by_child = {j.child: j for j in description.joints}
        needed: list[str] = []
        for body in bodies:
            if body not in description.links:
                raise KeyError(f"unknown body {body!r}")
            chain = []
            b = body
            while b != description.root:
                chain.append(b)
                b = by_child[b].parent
            for link in reversed(chain):
                if link not in needed:
                    needed.append(link)
        column = {name: i for i, name in enumerate(joint_names)}
        steps: list[_Step] = []
        index = {description.root: -1}
        for link in needed:
            joint = by_child[link]
            steps.append(
                _Step(
                    body=link,
                    parent=index[joint.parent],
                    R_PJ=joint.R_PJ,
                    p_PJ=joint.origin_xyz,
                    axis=joint.axis / np.linalg.norm(joint.axis),
                    joint_index=column[joint.name] if joint.type == "revolute" else -1,
                )
            )
            index[link] = len(steps) - 1
        self._steps = steps
        self._root = description.root
        self._out = [index[b] for b in bodies]
        self.bodies = tuple(bodies)

    def __call__(
        self, base_position: ArrayLike, base_quaternion: ArrayLike, joint_positions: ArrayLike
    ) -> tuple[FloatArray, FloatArray]:
        """Poses of `bodies` in the world.

        Args:
            base_position: (..., 3) pelvis position in the world, m.
            base_quaternion: (..., 4) pelvis orientation (w, x, y, z).
            joint_positions: (..., 29) joint positions in ``joint_names`` order, rad.

        Returns:
            ``p_WB`` (..., B, 3) in m and ``R_WB`` (..., B, 3, 3), B = len(bodies).
        """
        p_base = np.asarray(base_position, dtype=np.float64)
        R_base = quat_to_rotation(base_quaternion)
        q = np.asarray(joint_positions, dtype=np.float64)
        R_list: list[FloatArray] = []
        p_list: list[FloatArray] = []
        for step in self._steps:
            if step.parent < 0:
                R_P, p_P = R_base, p_base
            else:
                R_P, p_P = R_list[step.parent], p_list[step.parent]
            R_WJ = R_P @ step.R_PJ
            p = p_P + np.einsum("...ij,j->...i", R_P, step.p_PJ)
            if step.joint_index >= 0:
                R_WJ = R_WJ @ axis_angle_to_rotation(step.axis, q[..., step.joint_index])
            R_list.append(R_WJ)
            p_list.append(p)
        p_out = np.stack([p_base if i < 0 else p_list[i] for i in self._out], axis=-2)
        R_out = np.stack([R_base if i < 0 else R_list[i] for i in self._out], axis=-3)
        return p_out, R_out


def sole_points_in_foot() -> FloatArray:
    """(4, 3) corners of the sole contact capsules' bottom in the ankle-roll frame, m."""
    return np.array([[-0.05, 0.026, g1.SOLE_Z], [0.12, 0.028, g1.SOLE_Z], [-0.05, -0.026, g1.SOLE_Z], [0.12, -0.028, g1.SOLE_Z]])


def standing_base_height(joint_positions: ArrayLike) -> float:
    """Pelvis height at which the lowest sole point of either foot touches z = 0, m (pelvis level)."""
    fk = ForwardKinematics((g1.LEFT_FOOT_BODY, g1.RIGHT_FOOT_BODY))
    p, R = fk(np.zeros(3), np.array([1.0, 0, 0, 0]), joint_positions)
    corners = p[:, None, :] + np.einsum("bij,kj->bki", R, sole_points_in_foot())
    return float(-corners[..., 2].min())
