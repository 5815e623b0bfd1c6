"""The assist's pelvis wrench over a batch of worlds, and its form as MuJoCo ``xfrc_applied``.

`pelvis_wrench_batch` is `oc_drake.assist.pelvis_wrench` over a leading axis of N worlds, in
numpy: the same formulas, term by term in the same order, so it agrees with the per-world
core to rounding (a test compares them world by world, rotation errors near 0 and near a
half turn included). At the physics rate a Python call per world would cost about as much
as the physics itself (256 worlds x 4 substeps per policy step).

`assist_xfrc` turns the wrench (scaled per world by the curriculum factor) into the
``xfrc_applied`` rows of the pelvis and the torso. The assist's forces act at the body
origins (Drake's `SpatialForce` at the body frame, `oc_drake.assist.AssistOutput.body_wrenches`);
MuJoCo's ``xfrc_applied`` acts at the body's centre of mass, so each torque gains
``(o - c) x f``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from oc_drake.assist import AssistGains, AssistWrench

FloatArray = NDArray[np.float64]


def _rotation_entries(q: FloatArray) -> list[FloatArray]:
    """The nine rotation-matrix entries (each (N,)) of (N, 4) unit quaternions, as `spatial.quat_to_rotation_entries` sums them."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    ww, xx, yy, zz = w * w, x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    return [
        ww + xx - yy - zz, 2.0 * (xy - wz), 2.0 * (xz + wy),
        2.0 * (xy + wz), ww - xx + yy - zz, 2.0 * (yz - wx),
        2.0 * (xz - wy), 2.0 * (yz + wx), ww - xx - yy + zz,
    ]  # fmt: skip


def rotation_vector_batch(r: list[FloatArray]) -> FloatArray:
    """(N, 3) rotation vectors of N rotations given as nine (N,) entries (row after row): `spatial.rotation_vector` batched."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
    wx, wy, wz = 0.5 * (r21 - r12), 0.5 * (r02 - r20), 0.5 * (r10 - r01)
    sin = np.sqrt(wx * wx + wy * wy + wz * wz)
    cos = 0.5 * (r00 + r11 + r22 - 1.0)
    angle = np.arctan2(sin, cos)
    regular = sin > 1e-9
    k = angle / np.where(regular, sin, 1.0)
    out = np.stack([wx, wy, wz], axis=-1)
    out = np.where(regular[:, None], out * k[:, None], out)  # near the identity (cos > 0): first order, as is
    half_turn = ~regular & ~(cos > 0.0)
    if half_turn.any():
        # (R + I) / 2 = n n^T: the axis from its dominant column.
        B = np.stack(
            [
                np.stack([(r00 + 1) / 2, r01 / 2, r02 / 2], axis=-1),
                np.stack([r10 / 2, (r11 + 1) / 2, r12 / 2], axis=-1),
                np.stack([r20 / 2, r21 / 2, (r22 + 1) / 2], axis=-1),
            ],
            axis=-2,
        )
        diag = np.stack([B[:, 0, 0], B[:, 1, 1], B[:, 2, 2]], axis=-1)
        i = np.argmax(diag, axis=-1)
        rows = np.arange(len(i))
        norm = np.sqrt(np.maximum(B[rows, i, i], 1e-300))
        column = B[rows, :, i] / norm[:, None] * angle[:, None]
        out = np.where(half_turn[:, None], column, out)
    return out


def pelvis_wrench_batch(
    target: ArrayLike,
    elapsed_s: ArrayLike,
    position: ArrayLike,
    quaternion: ArrayLike,
    linear_velocity: ArrayLike,
    angular_velocity: ArrayLike,
    torso_position: ArrayLike,
    gains: AssistGains,
) -> AssistWrench:
    """`oc_drake.assist.pelvis_wrench` for N worlds: every argument with a leading (N,) axis, fields (N, 3).

    Args:
        target: (N, 13) `oc_drake.assist.AssistCommand.pelvis` of each world.
        elapsed_s: (N,) or a float: time since the target was set, s.
        position: (N, 3) the pelvis now, world, m.
        quaternion: (N, 4) its orientation (w, x, y, z), unit.
        linear_velocity: (N, 3) world, m/s.
        angular_velocity: (N, 3) world, rad/s.
        torso_position: (N, 3) the torso link's origin, world, m.
        gains: gains and bounds (shared by every world).
    """
    g = gains
    t = np.asarray(target, dtype=np.float64)
    x = np.asarray(position, dtype=np.float64)
    v = np.asarray(linear_velocity, dtype=np.float64)
    w = np.asarray(angular_velocity, dtype=np.float64)
    torso = np.asarray(torso_position, dtype=np.float64)
    n = len(t)
    e = np.broadcast_to(np.asarray(elapsed_s, dtype=np.float64), (n,))[:, None]
    p_t, v_t, w_t = t[:, 0:3], t[:, 7:10], t[:, 10:13]
    force = g.kp_force * (p_t + v_t * e - x) + g.kd_force * (v_t - v)
    a = _rotation_entries(t[:, 3:7])
    b = _rotation_entries(np.asarray(quaternion, dtype=np.float64))
    a00, a01, a02, a10, a11, a12, a20, a21, a22 = a
    b00, b01, b02, b10, b11, b12, b20, b21, b22 = b
    rv = rotation_vector_batch(
        [
            a00 * b00 + a01 * b01 + a02 * b02, a00 * b10 + a01 * b11 + a02 * b12, a00 * b20 + a01 * b21 + a02 * b22,
            a10 * b00 + a11 * b01 + a12 * b02, a10 * b10 + a11 * b11 + a12 * b12, a10 * b20 + a11 * b21 + a12 * b22,
            a20 * b00 + a21 * b01 + a22 * b02, a20 * b10 + a21 * b11 + a22 * b12, a20 * b20 + a21 * b21 + a22 * b22,
        ]
    )  # fmt: skip
    err = rv + w_t * e
    rate = w_t - w
    r = torso - x
    rr = r[:, 0] * r[:, 0] + r[:, 1] * r[:, 1] + r[:, 2] * r[:, 2]
    length = np.maximum(np.sqrt(rr), 1e-9)
    axis = r / length[:, None]
    tilt = g.kp_tilt * err + g.kd_tilt * rate
    along = tilt[:, 0] * axis[:, 0] + tilt[:, 1] * axis[:, 1] + tilt[:, 2] * axis[:, 2]
    tilt = tilt - along[:, None] * axis
    yaw = g.kp_yaw * err + g.kd_yaw * rate
    along = yaw[:, 0] * axis[:, 0] + yaw[:, 1] * axis[:, 1] + yaw[:, 2] * axis[:, 2]
    yaw = along[:, None] * axis
    total = tilt + yaw
    norm = np.sqrt(total[:, 0] * total[:, 0] + total[:, 1] * total[:, 1] + total[:, 2] * total[:, 2])
    over = norm > g.max_torque
    k = np.where(over, g.max_torque / np.where(over, norm, 1.0), 1.0)[:, None]
    tilt, yaw, total = (
        np.where(over[:, None], tilt * k, tilt),
        np.where(over[:, None], yaw * k, yaw),
        np.where(over[:, None], total * k, total),
    )
    d = np.maximum(rr, 1e-9)[:, None]
    couple = (
        np.stack(
            [
                tilt[:, 1] * r[:, 2] - tilt[:, 2] * r[:, 1],
                tilt[:, 2] * r[:, 0] - tilt[:, 0] * r[:, 2],
                tilt[:, 0] * r[:, 1] - tilt[:, 1] * r[:, 0],
            ],
            axis=-1,
        )
        / d
    )  # r x couple = tilt
    fn = np.sqrt(force[:, 0] * force[:, 0] + force[:, 1] * force[:, 1] + force[:, 2] * force[:, 2])
    big = fn > g.max_force
    force = np.where(big[:, None], force * (g.max_force / np.where(big, fn, 1.0))[:, None], force)
    return AssistWrench(force, total, couple, yaw)


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    return np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def assist_xfrc(
    wrench: AssistWrench, scale: ArrayLike, R_pelvis: ArrayLike, R_torso: ArrayLike, com_offsets: ArrayLike
) -> FloatArray:
    """(N, 2, 6) ``xfrc_applied`` rows (force, then torque about the centre of mass; world) of the pelvis and the torso.

    The pelvis takes the yaw torque and the force less the couple's force, the torso the
    couple's force (`oc_drake.assist.AssistOutput.body_wrenches`), all times ``scale``.

    Args:
        wrench: `pelvis_wrench_batch`'s result, fields (N, 3).
        scale: (N,) the curriculum factor of each world (0: no assist).
        R_pelvis: (N, 3, 3) the pelvis's rotation.
        R_torso: (N, 3, 3) the torso's rotation.
        com_offsets: (N, 2, 3) each body's centre of mass in its own frame (MuJoCo ``body_ipos``), m.
    """
    s = np.asarray(scale, dtype=np.float64)[:, None]
    ipos = np.asarray(com_offsets, dtype=np.float64)
    f_pelvis = (wrench.force - wrench.couple_force) * s
    f_torso = wrench.couple_force * s
    # o - c = -R ipos, the origin seen from the centre of mass
    r_pelvis = -np.einsum("nij,nj->ni", np.asarray(R_pelvis, dtype=np.float64), ipos[:, 0])
    r_torso = -np.einsum("nij,nj->ni", np.asarray(R_torso, dtype=np.float64), ipos[:, 1])
    out = np.empty((len(s), 2, 6))
    out[:, 0, :3] = f_pelvis
    out[:, 0, 3:] = wrench.yaw_torque * s + _cross(r_pelvis, f_pelvis)
    out[:, 1, :3] = f_torso
    out[:, 1, 3:] = _cross(r_torso, f_torso)
    return out
