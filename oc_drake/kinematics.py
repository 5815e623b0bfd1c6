"""Forward kinematics of the G1 in numpy, over a leading batch axis.

Simulator-free: used to cache world poses of the tracked bodies once per reference
segment, and by the training env. The parity tests check it against Drake and MuJoCo.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from oc_drake.models import g1
from oc_drake.models.urdf import RobotDescription
from oc_drake.spatial import quat_to_rotation

FloatArray = NDArray[np.float64]


Component = Any
"""One coordinate of a vector: a Python float (one configuration) or a (...) array (a batch)."""
Vector = tuple[Component, Component, Component]
Columns = tuple[Vector, Vector, Vector]
"""A rotation as its three columns (the frame's x, y and z axes in the world), each a `Vector`."""


@dataclass(frozen=True)
class _Step:
    body: str
    parent: int  # index into the step list, -1 for the base
    R_PJ: tuple[tuple[float, float, float], ...] | None  # noqa: N815 - joint frame in the parent link frame, rows; None for the identity
    p_PJ: tuple[float, float, float]  # noqa: N815 - joint origin in the parent link frame, m
    axis: tuple[float, float, float]  # unit axis in the joint frame
    axis_index: int  # k when the axis is +-e_k, else -1
    axis_sign: float  # +-1 for a coordinate axis
    joint_index: int  # canonical joint index, -1 for a fixed joint


def _rotate(cols: Columns, M: tuple[tuple[Any, Any, Any], ...]) -> Columns:
    """``R @ M`` for ``R`` as columns and ``M`` (3, 3) as rows: column m of the product is ``sum_k R[:, k] M[k][m]``."""
    out = []
    for m in range(3):
        a, b, c = M[0][m], M[1][m], M[2][m]
        out.append(tuple(a * cols[0][i] + b * cols[1][i] + c * cols[2][i] for i in range(3)))
    return (out[0], out[1], out[2])  # type: ignore[return-value]


class ForwardKinematics:
    """World poses of chosen bodies from a floating-base configuration.

    Each body's pose is composed joint by joint along its chain from the pelvis, every frame
    kept as its three columns, coordinate by coordinate: a joint whose axis is a coordinate
    axis (every G1 joint) only mixes two columns by the cosine and sine of its angle, and
    fixed offsets with zero entries cost nothing. One configuration runs on Python floats
    (for a handful of numbers numpy's per-call cost is most of the time); a batch runs the
    same arithmetic on (...) arrays, one coordinate at a time.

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
            axis = joint.axis / np.linalg.norm(joint.axis)
            k = int(np.argmax(np.abs(axis)))
            coordinate = bool(np.all(np.delete(axis, k) == 0.0)) and abs(float(axis[k])) == 1.0
            R_PJ = np.asarray(joint.R_PJ, dtype=np.float64)
            steps.append(
                _Step(
                    body=link,
                    parent=index[joint.parent],
                    R_PJ=None if np.array_equal(R_PJ, np.eye(3)) else tuple(tuple(float(v) for v in row) for row in R_PJ),  # type: ignore[misc]
                    p_PJ=tuple(float(v) for v in joint.origin_xyz),  # type: ignore[arg-type]
                    axis=tuple(float(v) for v in axis),  # type: ignore[arg-type]
                    axis_index=k if coordinate else -1,
                    axis_sign=float(np.sign(axis[k])) if coordinate else 1.0,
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
        batch = np.broadcast_shapes(p_base.shape[:-1], R_base.shape[:-2], q.shape[:-1])
        if batch == ():
            p0: Vector = tuple(float(v) for v in p_base)  # type: ignore[assignment]
            R_rows = R_base.tolist()
            cols0: Columns = tuple(tuple(R_rows[i][m] for i in range(3)) for m in range(3))  # type: ignore[assignment]
            angles: Any = q.tolist()
            cos: Any = math.cos
            sin: Any = math.sin
        else:
            p_base = np.broadcast_to(p_base, batch + (3,))
            R_base = np.broadcast_to(R_base, batch + (3, 3))
            # Contiguous coordinates: numpy's element-wise loops run fastest on them.
            p0 = tuple(np.ascontiguousarray(p_base[..., i]) for i in range(3))  # type: ignore[assignment]
            cols0 = tuple(tuple(np.ascontiguousarray(R_base[..., i, m]) for i in range(3)) for m in range(3))  # type: ignore[assignment]
            angles = np.ascontiguousarray(np.moveaxis(np.broadcast_to(q, batch + q.shape[-1:]), -1, 0))
            cos, sin = np.cos, np.sin
        frames: list[tuple[Vector, Columns]] = []
        for step in self._steps:
            p_P, cols = (p0, cols0) if step.parent < 0 else frames[step.parent]
            terms = [(m, w) for m, w in enumerate(step.p_PJ) if w != 0.0]
            p = []
            for i in range(3):
                acc = p_P[i]
                for m, w in terms:
                    acc = acc + w * cols[m][i]
                p.append(acc)
            if step.R_PJ is not None:
                cols = _rotate(cols, step.R_PJ)
            if step.joint_index >= 0:
                angle = angles[step.joint_index]
                k = step.axis_index
                if k >= 0:
                    # A rotation about +-e_k mixes the two other columns i, j = k + 1, k + 2 (mod 3).
                    i, j = (k + 1) % 3, (k + 2) % 3
                    cs, sn = cos(angle), step.axis_sign * sin(angle)
                    ci, cj = cols[i], cols[j]
                    mixed = [cols[0], cols[1], cols[2]]
                    mixed[i] = (cs * ci[0] + sn * cj[0], cs * ci[1] + sn * cj[1], cs * ci[2] + sn * cj[2])
                    mixed[j] = (cs * cj[0] - sn * ci[0], cs * cj[1] - sn * ci[1], cs * cj[2] - sn * ci[2])
                    cols = (mixed[0], mixed[1], mixed[2])
                else:
                    x, y, z = step.axis
                    cs, sn = cos(angle), sin(angle)
                    C = 1.0 - cs
                    rows = (
                        (cs + x * x * C, x * y * C - z * sn, x * z * C + y * sn),
                        (y * x * C + z * sn, cs + y * y * C, y * z * C - x * sn),
                        (z * x * C - y * sn, z * y * C + x * sn, cs + z * z * C),
                    )
                    cols = _rotate(cols, rows)
            frames.append(((p[0], p[1], p[2]), cols))
        picked = [(p0, cols0) if i < 0 else frames[i] for i in self._out]
        shape = batch + (len(picked),)
        p_out = np.empty(shape + (3,))
        R_out = np.empty(shape + (3, 3))
        for n, (position, columns) in enumerate(picked):
            for i in range(3):
                p_out[..., n, i] = position[i]
                for m in range(3):
                    R_out[..., n, i, m] = columns[m][i]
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
