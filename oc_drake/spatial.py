"""Rotation helpers over a leading batch axis (pure numpy).

Conventions, for the whole code base: quaternions are (w, x, y, z); a 6D rotation is the
first two columns of the rotation matrix, stacked column after column
(``[R00, R10, R20, R01, R11, R21]``); world z is up.
"""

from __future__ import annotations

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
