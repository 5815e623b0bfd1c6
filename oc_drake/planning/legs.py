"""Leg inverse kinematics of the G1: damped Gauss-Newton on the analytic chain Jacobian (pure numpy).

Each leg is a serial chain of 6 revolute joints from the pelvis to its ankle-roll link
(hip pitch, hip roll, hip yaw, knee, ankle pitch, ankle roll). `solve_leg` moves only that
leg's joints so that the ankle-roll frame reaches a world pose, for a given pelvis pose.

The Jacobian is geometric and analytic: column ``i`` is ``[a_i x (p_foot - p_i); a_i]`` with
``a_i`` the world axis and ``p_i`` the world position of joint ``i``, both from the same
forward pass that computes the foot pose. The step is Levenberg-Marquardt with Sugihara's
damping (``0.5 |e|^2 + w``): near Gauss-Newton close to a solution, robust far from one.
Joint limits are enforced by clipping after every step; the best iterate is returned, so an
unreachable target gives the closest pose found and a large residual (the caller decides).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from oc_drake.kinematics import ForwardKinematics
from oc_drake.models import g1
from oc_drake.spatial import axis_angle_to_rotation, quat_to_rotation, rotation_vector

FloatArray = NDArray[np.float64]

SIDES: tuple[str, str] = ("left", "right")
"""The two legs, in contact-flag order."""
LEG_JOINTS: tuple[str, ...] = ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll")
"""The 6 joints of a leg, from the pelvis out (prefix ``left_``/``right_``, suffix ``_joint``)."""

_DAMPING_FLOOR = 1e-7  # w in Sugihara's damping E + w (the Jacobian's entries are O(0.1..1))
_DIAG6 = np.diag_indices(6)

Vec = tuple[float, float, float]
Columns = tuple[Vec, Vec, Vec]  # a rotation as its 3 columns (the frame's x, y, z axes in the world)


@dataclass(frozen=True)
class LegSolution:
    """The result of one leg IK solve.

    Attributes:
        q: (29,) joint positions, canonical order, rad (only the solved leg differs from the guess).
        position_error_m: distance between the reached and the target ankle-roll origin, m.
        rotation_error_rad: angle between the reached and the target ankle-roll orientation, rad.
        iterations: Gauss-Newton steps taken to reach the returned iterate.
    """

    q: FloatArray
    position_error_m: float
    rotation_error_rad: float
    iterations: int


@dataclass(frozen=True)
class _Joint:
    """One joint of a leg chain, as plain floats.

    The inner loop runs on Python scalars: for 6 joints numpy's per-call overhead costs more
    than the arithmetic.
    """

    p_fixed: Vec  # joint origin in the previous link frame, m
    R_fixed: Columns | None  # joint frame in the previous link frame (columns); None for the identity
    axis_index: int  # k when the axis is +-e_k, else -1
    axis_sign: float  # +-1 for a coordinate axis
    axis: Vec  # unit axis in the joint frame


@dataclass(frozen=True)
class _Chain:
    """One leg, precomputed once: its joints from the pelvis out, their canonical indices and limits."""

    joints: tuple[_Joint, ...]
    joint_index: NDArray[np.int64]  # (6,) canonical joint indices
    lower: tuple[float, ...]  # (6,) rad
    upper: tuple[float, ...]  # (6,) rad


def _check_side(side: str) -> None:
    if side not in SIDES:
        raise ValueError(f"side: expected 'left' or 'right', got {side!r}")


def _columns(R: FloatArray) -> Columns:
    c = np.asarray(R, dtype=np.float64).T.tolist()
    return (tuple(c[0]), tuple(c[1]), tuple(c[2]))  # type: ignore[return-value]


def _rotate_columns(cols: Columns, F: Columns) -> Columns:
    """``R @ F`` for rotations given as columns (column m of the product is ``R @ F[:, m]``)."""
    (x0, x1, x2), (y0, y1, y2), (z0, z1, z2) = cols
    out = []
    for a, b, c in F:
        out.append((a * x0 + b * y0 + c * z0, a * x1 + b * y1 + c * z1, a * x2 + b * y2 + c * z2))
    return (out[0], out[1], out[2])


@functools.cache
def _chain(side: str) -> _Chain:
    """The precomputed chain of one leg (cached: built once per process)."""
    d = g1.g1_description()
    by_child = {j.child: j for j in d.joints}
    urdf_joints = []
    body = f"{side}_ankle_roll_link"
    while body != d.root:
        joint = by_child[body]
        urdf_joints.append(joint)
        body = joint.parent
    urdf_joints.reverse()
    names = [j.name for j in urdf_joints]
    expected = [f"{side}_{n}_joint" for n in LEG_JOINTS]
    if names != expected or any(j.type != "revolute" for j in urdf_joints):
        raise RuntimeError(f"{side} leg chain in the URDF is {names}, expected {expected} (all revolute)")
    joints = []
    for j in urdf_joints:
        axis = j.axis / np.linalg.norm(j.axis)
        k = int(np.argmax(np.abs(axis)))
        coordinate = abs(abs(float(axis[k])) - 1.0) < 1e-12
        R_PJ = j.R_PJ
        joints.append(
            _Joint(
                p_fixed=tuple(float(v) for v in j.origin_xyz),  # type: ignore[arg-type]
                R_fixed=None if np.allclose(R_PJ, np.eye(3), atol=1e-15) else _columns(R_PJ),
                axis_index=k if coordinate else -1,
                axis_sign=float(np.sign(axis[k])) if coordinate else 1.0,
                axis=tuple(float(v) for v in axis),  # type: ignore[arg-type]
            )
        )
    lower, upper = g1.joint_limits()
    idx = np.array([g1.JOINT_INDEX[n] for n in names], dtype=np.int64)
    return _Chain(tuple(joints), idx, tuple(float(v) for v in lower[idx]), tuple(float(v) for v in upper[idx]))


def _axis_angle_columns(axis: Vec, angle: float) -> Columns:
    return _columns(axis_angle_to_rotation(np.array(axis), angle))


def _leg_fk(chain: _Chain, R_base: Columns, p_base: Vec, q_leg: list[float]) -> tuple[Vec, Columns, list[list[float]]]:
    """The foot's world position and rotation (columns), and the (6, 6) geometric Jacobian as rows.

    Jacobian rows are linear (x, y, z) then angular (x, y, z) velocity in the world; column i
    is ``[a_i x (p_foot - p_i); a_i]``. A joint's own rotation leaves its origin and its axis
    where they are, so both are read off the forward pass before the rotation is applied.
    """
    cols = R_base
    px, py, pz = p_base
    origins: list[Vec] = []
    axes: list[Vec] = []
    for joint, q in zip(chain.joints, q_leg, strict=True):
        (x0, x1, x2), (y0, y1, y2), (z0, z1, z2) = cols
        a, b, c = joint.p_fixed
        px, py, pz = px + a * x0 + b * y0 + c * z0, py + a * x1 + b * y1 + c * z1, pz + a * x2 + b * y2 + c * z2
        if joint.R_fixed is not None:
            cols = _rotate_columns(cols, joint.R_fixed)
        origins.append((px, py, pz))
        k = joint.axis_index
        if k >= 0:
            s = joint.axis_sign
            col = cols[k]
            axes.append((s * col[0], s * col[1], s * col[2]))
            # Rotation about e_k mixes the two other columns i, j = k+1, k+2 (mod 3).
            i, j = (k + 1) % 3, (k + 2) % 3
            sn, cs = s * math.sin(q), math.cos(q)
            ci, cj = cols[i], cols[j]
            new_i = (cs * ci[0] + sn * cj[0], cs * ci[1] + sn * cj[1], cs * ci[2] + sn * cj[2])
            new_j = (cs * cj[0] - sn * ci[0], cs * cj[1] - sn * ci[1], cs * cj[2] - sn * ci[2])
            mixed = [col, col, col]
            mixed[i], mixed[j] = new_i, new_j
            cols = (mixed[0], mixed[1], mixed[2])
        else:
            a, b, c = joint.axis
            (x0, x1, x2), (y0, y1, y2), (z0, z1, z2) = cols
            axes.append((a * x0 + b * y0 + c * z0, a * x1 + b * y1 + c * z1, a * x2 + b * y2 + c * z2))
            cols = _rotate_columns(cols, _axis_angle_columns(joint.axis, q))
    lin: list[list[float]] = [[], [], []]
    ang: list[list[float]] = [[], [], []]
    for (ox, oy, oz), (ax, ay, az) in zip(origins, axes, strict=True):
        rx, ry, rz = px - ox, py - oy, pz - oz
        lin[0].append(ay * rz - az * ry)
        lin[1].append(az * rx - ax * rz)
        lin[2].append(ax * ry - ay * rx)
        ang[0].append(ax)
        ang[1].append(ay)
        ang[2].append(az)
    return (px, py, pz), cols, lin + ang


def _rotation_error(target_rows: list[list[float]], cols: Columns) -> Vec:
    """``log(R_target R^T)``: the world-frame rotation vector from ``R`` (columns) to the target."""
    (t00, t01, t02), (t10, t11, t12), (t20, t21, t22) = target_rows
    (x0, x1, x2), (y0, y1, y2), (z0, z1, z2) = cols
    # (R_t R^T)[a][b] = sum_m R_t[a][m] R[b][m], and R[b][m] is column m's entry b.
    return rotation_vector(
        t00 * x0 + t01 * y0 + t02 * z0, t00 * x1 + t01 * y1 + t02 * z1, t00 * x2 + t01 * y2 + t02 * z2,
        t10 * x0 + t11 * y0 + t12 * z0, t10 * x1 + t11 * y1 + t12 * z1, t10 * x2 + t11 * y2 + t12 * z2,
        t20 * x0 + t21 * y0 + t22 * z0, t20 * x1 + t21 * y1 + t22 * z1, t20 * x2 + t21 * y2 + t22 * z2,
    )  # fmt: skip


def solve_leg(
    side: str,
    pelvis_position: ArrayLike,
    pelvis_quaternion: ArrayLike,
    foot_position: ArrayLike,
    foot_rotation: ArrayLike,
    q_guess: ArrayLike,
    *,
    iterations: int = 20,
    tol: float = 1e-5,
) -> LegSolution:
    """Move one leg so that its ankle-roll frame reaches a world pose.

    Args:
        side: ``left`` or ``right``.
        pelvis_position: (3,) pelvis position in the world, m.
        pelvis_quaternion: (4,) pelvis orientation (w, x, y, z).
        foot_position: (3,) target world position of ``<side>_ankle_roll_link``'s origin, m.
        foot_rotation: (3, 3) target world rotation of that frame.
        q_guess: (29,) joint positions, canonical order, rad: the start of the iteration; every
            joint but the 6 of this leg is copied to the result unchanged.
        iterations: the most Gauss-Newton steps.
        tol: stop once the position error (m) and the rotation error (rad) are both below it.

    Returns:
        The best iterate (smallest ``|e_p|^2 + |e_R|^2``), within the joint limits. An unreachable
        target is no error here: the residual tells the caller.

    Raises:
        ValueError: ``side`` is not ``left`` or ``right``, or an array has the wrong shape.
    """
    _check_side(side)
    chain = _chain(side)
    p_base = np.asarray(pelvis_position, dtype=np.float64)
    quat = np.asarray(pelvis_quaternion, dtype=np.float64)
    p_target = np.asarray(foot_position, dtype=np.float64)
    R_target = np.asarray(foot_rotation, dtype=np.float64)
    q = np.array(q_guess, dtype=np.float64)
    for name, value, shape in (
        ("pelvis_position", p_base, (3,)),
        ("pelvis_quaternion", quat, (4,)),
        ("foot_position", p_target, (3,)),
        ("foot_rotation", R_target, (3, 3)),
        ("q_guess", q, (g1.NUM_JOINTS,)),
    ):
        if value.shape != shape:
            raise ValueError(f"{name}: expected shape {shape}, got {value.shape}")
    R_base = _columns(quat_to_rotation(quat / np.linalg.norm(quat)))
    p0: Vec = (float(p_base[0]), float(p_base[1]), float(p_base[2]))
    tx, ty, tz = (float(v) for v in p_target)
    target_rows = R_target.tolist()
    idx = chain.joint_index
    lower, upper = chain.lower, chain.upper
    q_leg = [min(max(float(v), lo), hi) for v, lo, hi in zip(q[idx].tolist(), lower, upper, strict=True)]
    best_q, best_cost, best_ep, best_er = q_leg, math.inf, math.inf, math.inf
    steps = best_steps = 0
    tol2 = tol * tol
    while True:
        (px, py, pz), cols, J_rows = _leg_fk(chain, R_base, p0, q_leg)
        ex, ey, ez = tx - px, ty - py, tz - pz
        wx, wy, wz = _rotation_error(target_rows, cols)
        ep2, er2 = ex * ex + ey * ey + ez * ez, wx * wx + wy * wy + wz * wz
        cost = ep2 + er2
        if cost < best_cost:
            best_q, best_cost, best_steps = q_leg, cost, steps
            best_ep, best_er = ep2, er2
            if ep2 < tol2 and er2 < tol2:
                break
        if steps >= iterations:
            break
        J = np.array(J_rows)
        A = J.T @ J
        A[_DIAG6] += 0.5 * cost + _DAMPING_FLOOR
        dq = np.linalg.solve(A, J.T @ np.array([ex, ey, ez, wx, wy, wz])).tolist()
        q_leg = [min(max(v + d, lo), hi) for v, d, lo, hi in zip(q_leg, dq, lower, upper, strict=True)]
        steps += 1
    q[idx] = best_q
    return LegSolution(q=q, position_error_m=math.sqrt(best_ep), rotation_error_rad=math.sqrt(best_er), iterations=best_steps)


@functools.cache
def _feet_fk() -> ForwardKinematics:
    return ForwardKinematics((g1.LEFT_FOOT_BODY, g1.RIGHT_FOOT_BODY))


FEET_CACHE_SIZE = 8
"""How many configurations `foot_pose` remembers the feet of (the planner asks for the left then the right foot of one keyframe, often several times)."""


@functools.lru_cache(maxsize=FEET_CACHE_SIZE)
def _feet_of(config: bytes) -> tuple[FloatArray, FloatArray]:
    """Both feet's (2, 3) positions and (2, 3, 3) rotations (read-only) for one configuration's 36 floats as bytes."""
    x = np.frombuffer(config, dtype=np.float64)
    p, R = _feet_fk()(x[:3], x[3:7], x[7:])
    p.flags.writeable = R.flags.writeable = False
    return p, R


def _feet_poses(pelvis_position: ArrayLike, pelvis_quaternion: ArrayLike, q: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Both feet's poses; one configuration is remembered by the exact bits of its inputs, a batch is computed."""
    parts = [np.asarray(x, dtype=np.float64) for x in (pelvis_position, pelvis_quaternion, q)]
    if [x.shape for x in parts] != [(3,), (4,), (g1.NUM_JOINTS,)]:
        return _feet_fk()(*parts)
    return _feet_of(np.concatenate(parts).tobytes())


def foot_pose(side: str, pelvis_position: ArrayLike, pelvis_quaternion: ArrayLike, q: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """World pose of ``<side>_ankle_roll_link`` by `ForwardKinematics`.

    Args:
        side: ``left`` or ``right``.
        pelvis_position: (3,) pelvis position in the world, m.
        pelvis_quaternion: (4,) pelvis orientation (w, x, y, z).
        q: (29,) joint positions, canonical order, rad.

    Returns:
        ``p`` (3,) in m and ``R`` (3, 3), world frame.
    """
    _check_side(side)
    p, R = _feet_poses(pelvis_position, pelvis_quaternion, q)
    k = SIDES.index(side)
    return p[k].copy(), R[k].copy()
