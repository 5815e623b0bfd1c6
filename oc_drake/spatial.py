"""Rotation helpers over a leading batch axis (pure numpy).

Conventions, for the whole code base: quaternions are (w, x, y, z); a 6D rotation is the
first two columns of the rotation matrix, stacked column after column
(``[R00, R10, R20, R01, R11, R21]``); world z is up.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def rpy_to_rotation(rpy: ArrayLike) -> FloatArray:
    """(..., 3) roll, pitch, yaw (URDF's fixed-axis x-y-z) to (..., 3, 3) rotation matrices."""
    rpy = np.asarray(rpy, dtype=np.float64)
    r, p, y = rpy[..., 0], rpy[..., 1], rpy[..., 2]
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    R = np.empty(rpy.shape[:-1] + (3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def _quat_product_map() -> FloatArray:
    """(16, 9) M with ``vec(R) = vec(q q^T) @ M`` for unit q (each entry of R is quadratic in q)."""
    M = np.zeros((4, 4, 3, 3))
    w, x, y, z = range(4)

    def put(i: int, j: int, entry: tuple[int, int], coef: float) -> None:
        M[i, j][entry] += coef

    for a, c in ((w, 1), (x, 1), (y, -1), (z, -1)):
        put(a, a, (0, 0), c)
    for a, c in ((w, 1), (x, -1), (y, 1), (z, -1)):
        put(a, a, (1, 1), c)
    for a, c in ((w, 1), (x, -1), (y, -1), (z, 1)):
        put(a, a, (2, 2), c)
    for (i, j), entry, c in (
        ((x, y), (0, 1), 2), ((w, z), (0, 1), -2), ((x, z), (0, 2), 2), ((w, y), (0, 2), 2),
        ((x, y), (1, 0), 2), ((w, z), (1, 0), 2), ((y, z), (1, 2), 2), ((w, x), (1, 2), -2),
        ((x, z), (2, 0), 2), ((w, y), (2, 0), -2), ((y, z), (2, 1), 2), ((w, x), (2, 1), 2),
    ):  # fmt: skip
        put(i, j, entry, c / 2)
        put(j, i, entry, c / 2)
    return M.reshape(16, 9)


_QUAT_MAP = _quat_product_map()


def quat_to_rotation(q: ArrayLike) -> FloatArray:
    """(..., 4) unit quaternions (w, x, y, z) to (..., 3, 3) rotation matrices."""
    q = np.asarray(q, dtype=np.float64)
    outer = q[..., :, None] * q[..., None, :]
    return (outer.reshape(q.shape[:-1] + (16,)) @ _QUAT_MAP).reshape(q.shape[:-1] + (3, 3))


def rotation_to_quat(R: ArrayLike) -> FloatArray:
    """(..., 3, 3) rotation matrices to (..., 4) unit quaternions (w, x, y, z) with w >= 0."""
    R = np.asarray(R, dtype=np.float64)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    # Four candidate magnitudes; pick the largest for numerical stability (Shepperd's method).
    t = np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    k = np.argmax(t, axis=-1)
    s = np.sqrt(np.maximum(np.take_along_axis(t, k[..., None], -1)[..., 0], 1e-300)) * 2
    q = np.empty(R.shape[:-2] + (4,))
    c0, c1, c2, c3 = (k == 0), (k == 1), (k == 2), (k == 3)
    r10, r01, r20, r02, r21, r12 = R[..., 1, 0], R[..., 0, 1], R[..., 2, 0], R[..., 0, 2], R[..., 2, 1], R[..., 1, 2]
    q[..., 0] = np.select([c0, c1, c2, c3], [s / 4, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s])
    q[..., 1] = np.select([c0, c1, c2, c3], [(r21 - r12) / s, s / 4, (r01 + r10) / s, (r02 + r20) / s])
    q[..., 2] = np.select([c0, c1, c2, c3], [(r02 - r20) / s, (r01 + r10) / s, s / 4, (r12 + r21) / s])
    q[..., 3] = np.select([c0, c1, c2, c3], [(r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, s / 4])
    q *= np.where(q[..., :1] < 0, -1.0, 1.0)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def axis_angle_to_rotation(axis: ArrayLike, angle: ArrayLike) -> FloatArray:
    """Rodrigues: unit ``axis`` (..., 3) and ``angle`` (...) in rad to (..., 3, 3)."""
    axis = np.asarray(axis, dtype=np.float64)
    angle = np.asarray(angle, dtype=np.float64)
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    c, s = np.cos(angle), np.sin(angle)
    C = 1 - c
    R = np.empty(np.broadcast_shapes(axis.shape[:-1], angle.shape) + (3, 3))
    R[..., 0, 0] = c + x * x * C
    R[..., 0, 1] = x * y * C - z * s
    R[..., 0, 2] = x * z * C + y * s
    R[..., 1, 0] = y * x * C + z * s
    R[..., 1, 1] = c + y * y * C
    R[..., 1, 2] = y * z * C - x * s
    R[..., 2, 0] = z * x * C - y * s
    R[..., 2, 1] = z * y * C + x * s
    R[..., 2, 2] = c + z * z * C
    return R


def yaw_rotation(yaw: ArrayLike) -> FloatArray:
    """(...) yaw angles in rad to (..., 3, 3) rotations about world z."""
    yaw = np.asarray(yaw, dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.zeros(yaw.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, -s, s, c, 1.0
    return R


def yaw_of_rotation(R: ArrayLike) -> FloatArray:
    """(..., 3, 3) rotations to their yaw (heading of the x axis projected on the floor), rad."""
    R = np.asarray(R, dtype=np.float64)
    return np.arctan2(R[..., 1, 0], R[..., 0, 0])


def rotation_to_6d(R: ArrayLike) -> FloatArray:
    """(..., 3, 3) rotations to (..., 6): the first two columns, column after column."""
    R = np.asarray(R, dtype=np.float64)
    return np.concatenate([R[..., :, 0], R[..., :, 1]], axis=-1)


def rotation_from_6d(d6: ArrayLike) -> FloatArray:
    """(..., 6) to (..., 3, 3) by Gram-Schmidt on the two columns (exact inverse of `rotation_to_6d`)."""
    d6 = np.asarray(d6, dtype=np.float64)
    a, b = d6[..., :3], d6[..., 3:]
    x = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b - np.sum(x * b, axis=-1, keepdims=True) * x
    y = b / np.linalg.norm(b, axis=-1, keepdims=True)
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=-1)


def quat_multiply(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Hamilton product of (..., 4) quaternions (w, x, y, z)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def yaw_quaternion(yaw: ArrayLike) -> FloatArray:
    """(...) yaw angles in rad to (..., 4) quaternions about world z."""
    yaw = np.asarray(yaw, dtype=np.float64)
    out = np.zeros(yaw.shape + (4,))
    out[..., 0] = np.cos(yaw / 2)
    out[..., 3] = np.sin(yaw / 2)
    return out


def quat_conjugate(q: ArrayLike) -> FloatArray:
    """(..., 4) the conjugate (the inverse of a unit quaternion), (w, x, y, z)."""
    q = np.asarray(q, dtype=np.float64)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_to_rotation_entries(w: float, x: float, y: float, z: float) -> tuple[float, ...]:
    """The nine entries of one unit quaternion's rotation matrix, row after row, in Python floats.

    The same matrix as `quat_to_rotation`, for callers at the physics rate where numpy's
    per-call cost dominates on one 3 x 3 (a test checks it against `quat_to_rotation`).
    """
    ww, xx, yy, zz = w * w, x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    return (
        ww + xx - yy - zz, 2.0 * (xy - wz), 2.0 * (xz + wy),
        2.0 * (xy + wz), ww - xx + yy - zz, 2.0 * (yz - wx),
        2.0 * (xz - wy), 2.0 * (yz + wx), ww - xx - yy + zz,
    )  # fmt: skip


def rotation_vector(
    r00: float, r01: float, r02: float, r10: float, r11: float, r12: float, r20: float, r21: float, r22: float
) -> tuple[float, float, float]:
    """The rotation vector (unit axis times angle in [0, pi], rad) of one rotation given by its entries.

    The one rotation logarithm of the code base, in Python floats (the leg IK and the assist
    servo call it in their inner loops). The angle is ``atan2(sin, cos)``, accurate near 0 and
    near pi; near a half turn the axis comes from the dominant column of ``(R + I) / 2 = n n^T``.
    """
    wx, wy, wz = 0.5 * (r21 - r12), 0.5 * (r02 - r20), 0.5 * (r10 - r01)
    sin = math.sqrt(wx * wx + wy * wy + wz * wz)
    cos = 0.5 * (r00 + r11 + r22 - 1.0)
    angle = math.atan2(sin, cos)
    if sin > 1e-9:
        k = angle / sin
        return (wx * k, wy * k, wz * k)
    if cos > 0.0:  # near the identity: first order
        return (wx, wy, wz)
    B = ((r00 + 1) / 2, r01 / 2, r02 / 2), (r10 / 2, (r11 + 1) / 2, r12 / 2), (r20 / 2, r21 / 2, (r22 + 1) / 2)
    i = max(range(3), key=lambda m: B[m][m])
    norm = math.sqrt(max(B[i][i], 1e-300))
    return (B[0][i] / norm * angle, B[1][i] / norm * angle, B[2][i] / norm * angle)


def rotation_log(R: ArrayLike) -> FloatArray:
    """(..., 3, 3) rotations to (..., 3) rotation vectors (unit axis times angle in [0, pi], rad).

    See `rotation_vector`, which it applies to each matrix.
    """
    R = np.asarray(R, dtype=np.float64)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"R: expected (..., 3, 3) rotations, got shape {R.shape}")
    flat = R.reshape(-1, 9).tolist()
    return np.array([rotation_vector(*m) for m in flat], dtype=np.float64).reshape(R.shape[:-2] + (3,))


def rotation_error(R_desired: ArrayLike, R: ArrayLike) -> FloatArray:
    """(3,) the world-frame rotation vector that turns ``R`` into ``R_desired``: ``log(R_desired R^T)``, rad."""
    a = np.asarray(R_desired, dtype=np.float64).ravel().tolist()
    b = np.asarray(R, dtype=np.float64).ravel().tolist()
    return np.array(rotation_vector_between(a, b))


def rotation_vector_between(a: list[float], b: list[float]) -> tuple[float, float, float]:
    """`rotation_error` on row-major Python lists of nine entries: ``log(A B^T)``."""
    a00, a01, a02, a10, a11, a12, a20, a21, a22 = a
    b00, b01, b02, b10, b11, b12, b20, b21, b22 = b
    # (A B^T)_ij = sum_k a_ik b_jk
    return rotation_vector(
        a00 * b00 + a01 * b01 + a02 * b02, a00 * b10 + a01 * b11 + a02 * b12, a00 * b20 + a01 * b21 + a02 * b22,
        a10 * b00 + a11 * b01 + a12 * b02, a10 * b10 + a11 * b11 + a12 * b12, a10 * b20 + a11 * b21 + a12 * b22,
        a20 * b00 + a21 * b01 + a22 * b02, a20 * b10 + a21 * b11 + a22 * b12, a20 * b20 + a21 * b21 + a22 * b22,
    )  # fmt: skip


def rotation_angle(q0: ArrayLike, q1: ArrayLike) -> FloatArray:
    """(...,) the angle (rad, in [0, pi]) of the rotation between (..., 4) unit quaternions ``q0`` and ``q1``.

    ``2 atan2(|v|, |w|)`` of ``conj(q0) q1``: accurate near 0 (unlike ``acos``), and the same for ``q`` and ``-q``.
    """
    d = quat_multiply(quat_conjugate(q0), q1)
    v = d[..., 1:]
    # |v| as one product per quaternion: the same bits for one quaternion as for a batch.
    sin = np.sqrt((v[..., None, :] @ v[..., :, None])[..., 0, 0])
    cos = np.abs(d[..., 0])
    # math.atan2, element by element: its bits differ from np.arctan2's in the last place, and the
    # reference timing (ruckig) and the monitor must agree on one value for one pair.
    angles = [2.0 * math.atan2(s_, c_) for s_, c_ in zip(np.ravel(sin).tolist(), np.ravel(cos).tolist(), strict=True)]
    return np.asarray(angles, dtype=np.float64).reshape(np.shape(cos))


def wrap_angle(angle: ArrayLike) -> FloatArray:
    """(...,) angles wrapped into [-pi, pi), rad (the one wrap convention of the code base)."""
    return np.asarray(np.mod(np.asarray(angle, dtype=np.float64) + np.pi, 2.0 * np.pi) - np.pi, dtype=np.float64)


def yaw_of_quat(q: ArrayLike) -> FloatArray:
    """(..., 4) quaternions (w, x, y, z) to their yaw (`yaw_of_rotation` of their rotation), rad.

    Need not be normalised: the yaw of ``s * q`` is the yaw of ``q``.
    """
    return yaw_of_rotation(quat_to_rotation(q))


def upright_frame(rotation: ArrayLike, half_extents: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """A box's frame relabelled so its z is the box axis nearest world up, and its half extents with it.

    Returns ``rotation`` and ``half_extents`` unchanged (the same arrays) when the frame's own z is that axis
    and points up. Otherwise the axes turn cyclically (z := the upward axis, x and y the two after it; a
    right-handed frame), and an axis that points down is flipped together with the new x. A box is the same
    box under this relabelling: the planner sees a box tipped onto its side as it rests.
    """
    R = np.asarray(rotation, dtype=np.float64)
    k = int(np.argmax(np.abs(R[2])))
    if k == 2 and R[2, 2] > 0:
        return R, np.asarray(half_extents, dtype=np.float64)
    order = [(k + 1) % 3, (k + 2) % 3, k]
    out = R[:, order].copy()
    if out[2, 2] < 0:
        out[:, 2] *= -1.0
        out[:, 0] *= -1.0
    return out, np.asarray(half_extents, dtype=np.float64)[order]


def twist_angle(q: ArrayLike) -> FloatArray:
    """(..., 4) quaternions (w, x, y, z) to the angle of their twist about world z, rad, in [-pi, pi).

    The swing-twist decomposition ``q = swing * twist``, ``twist`` a turn about z: ``2 atan2(z, w)``. For a
    turn about z alone it is `yaw_of_quat`; unlike the heading of the x axis it stays defined and steady
    for an object tipped onto any face (an x axis pointing straight up has no heading). ``q`` and ``-q``
    give the same angle; ``q`` need not be normalised.
    """
    q = np.asarray(q, dtype=np.float64)
    return wrap_angle(2.0 * np.arctan2(q[..., 3], q[..., 0]))


def relative_yaw(q_a: ArrayLike, q_b: ArrayLike) -> FloatArray:
    """(...,) `twist_angle` of ``q_a * conj(q_b)``: how far orientation ``a`` is turned about world z from ``b``, rad.

    For two upright objects it is the difference of their yaws (wrapped); a tilt between them (a box
    swinging in the hands, or lying on its side in both) adds no turn.
    """
    return twist_angle(quat_multiply(q_a, quat_conjugate(q_b)))


def slerp(q0: ArrayLike, q1: ArrayLike, alpha: ArrayLike) -> FloatArray:
    """Spherical linear interpolation of unit quaternions (w, x, y, z), shortest path.

    Args:
        q0: (4,) start.
        q1: (4,) end.
        alpha: (T,) path parameter in [0, 1].

    Returns:
        (T, 4) unit quaternions; the angle to ``q0`` grows linearly with ``alpha``.
    """
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    alpha = np.asarray(alpha, dtype=np.float64)
    dot = float(q0 @ q1)
    if dot < 0.0:  # q and -q are the same rotation: take the short way round
        q1, dot = -q1, -dot
    if dot > 1.0 - 1e-12:
        out = q0[None] + alpha[:, None] * (q1 - q0)[None]
    else:
        theta = math.acos(min(dot, 1.0))
        s = math.sin(theta)
        out = (np.sin((1 - alpha) * theta) / s)[:, None] * q0 + (np.sin(alpha * theta) / s)[:, None] * q1
    return np.asarray(out / np.linalg.norm(out, axis=1, keepdims=True), dtype=np.float64)
