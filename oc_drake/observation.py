"""The CF-Track observation: its layout (`ObservationSpec`) and the functions that build it.

Policy input ``x_t = [F_t, H_t]``: the contact flow (539) then a history of K = 5 frames,
newest first, each frame ``o = [s_prop, s_obj]`` (138 values):

- proprioception (105): end-effector positions 4 x 3 (left hand, right hand, left foot,
  right foot) in the torso-yaw frame; base angular velocity in the pelvis frame; the gravity
  direction in the pelvis frame; joint positions minus the nominal pose; joint velocities;
  the last action (29 each, canonical order);
- object (33): position, 6D rotation and the 8 bounding-box corners of the active object, in
  the torso-yaw frame (zeros when there is none).

The critic adds privileged extras (12): torso position error and 6D rotation error (the
flow's offset-0 torso target relative to the current torso), base linear velocity in the
pelvis frame. "Robot frame" is the torso-yaw frame of `oc_drake.contact_flow` throughout.

A policy with ``residual`` actions (`oc_drake.actions`) reads one more block after the history,
`RESIDUAL_BLOCK` (319): the reference's joint positions at the 11 flow offsets, minus the
nominal pose (`residual_extras`), since its actions are offsets from the reference's joints.

Everything works over leading batch axes; the inputs are simulator-independent
(`RobotState`, `BodyPoses`, `ObjectPose`), so the Drake diagram and the MuJoCo env build the
same vector from the same state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from oc_drake.contact_flow import FLOW_SIZE, FRAME_LAYOUT, NUM_OFFSETS, OFFSETS, yaw_rotation_transpose
from oc_drake.models import g1
from oc_drake.spatial import quat_to_rotation
from oc_drake.state import BodyPoses, RobotState

FloatArray = NDArray[np.float64]

HISTORY = 5
"""K, the number of observation frames in the history (newest first)."""

FRAME_BLOCKS: tuple[tuple[str, int], ...] = (
    ("end_effector_positions", 12),
    ("base_angular_velocity", 3),
    ("gravity", 3),
    ("joint_positions", g1.NUM_JOINTS),
    ("joint_velocities", g1.NUM_JOINTS),
    ("last_action", g1.NUM_JOINTS),
    ("object_position", 3),
    ("object_rotation", 6),
    ("object_corners", 24),
)
"""One history frame, in order (138 values)."""
FRAME_OBS_SIZE = sum(size for _, size in FRAME_BLOCKS)
CRITIC_BLOCKS: tuple[tuple[str, int], ...] = (
    ("torso_position_error", 3),
    ("torso_rotation_error", 6),
    ("base_linear_velocity", 3),
)
"""The critic's privileged extras, after the policy observation."""

RESIDUAL_BLOCK: tuple[str, int] = ("reference_joint_positions", NUM_OFFSETS * g1.NUM_JOINTS)
"""The residual policy's extra block after the history: 11 offsets x 29 joints (319 values)."""
RESIDUAL_EXTRAS_SIZE = RESIDUAL_BLOCK[1]

_CORNERS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
_NOMINAL = g1.NOMINAL_POSES[g1.DEFAULT_POSE]
_OFFSET_TICKS = np.array(OFFSETS, dtype=np.int64)


@dataclass(frozen=True)
class Block:
    """A named slice of an observation vector."""

    name: str
    start: int
    size: int

    @property
    def slice(self) -> slice:
        """The slice of this block in the vector."""
        return slice(self.start, self.start + self.size)


@dataclass(frozen=True)
class ObservationSpec:
    """Every block of the policy and critic vectors, with its size and slice.

    Block names: ``contact_flow[k].<field>`` for flow offset ``k`` (fields of
    `contact_flow.FRAME_LAYOUT`), ``history[i].<block>`` for history frame ``i`` (0 = newest;
    blocks of `FRAME_BLOCKS`), then ``critic.<block>`` (`CRITIC_BLOCKS`).
    """

    history: int = HISTORY
    joint_names: tuple[str, ...] = g1.JOINT_NAMES
    offsets: tuple[int, ...] = OFFSETS

    @property
    def blocks(self) -> tuple[Block, ...]:
        """All blocks, policy then critic extras."""
        out: list[Block] = []
        start = 0
        for k in range(NUM_OFFSETS):
            for name, size in FRAME_LAYOUT:
                out.append(Block(f"contact_flow[{k}].{name}", start, size))
                start += size
        for i in range(self.history):
            for name, size in FRAME_BLOCKS:
                out.append(Block(f"history[{i}].{name}", start, size))
                start += size
        for name, size in CRITIC_BLOCKS:
            out.append(Block(f"critic.{name}", start, size))
            start += size
        return tuple(out)

    @property
    def flow_slice(self) -> slice:
        """Where the contact flow sits in the policy vector."""
        return slice(0, FLOW_SIZE)

    @property
    def policy_size(self) -> int:
        """Length of the policy observation (1229 for K = 5)."""
        return FLOW_SIZE + self.history * FRAME_OBS_SIZE

    @property
    def critic_size(self) -> int:
        """Length of the critic observation (policy + 12)."""
        return self.policy_size + sum(size for _, size in CRITIC_BLOCKS)

    def block(self, name: str) -> Block:
        """The block called ``name``; `KeyError` naming the known prefixes if there is none."""
        for b in self.blocks:
            if b.name == name:
                return b
        raise KeyError(
            f"no observation block {name!r} (names look like 'contact_flow[0].torso_position', 'history[0].gravity', 'critic.base_linear_velocity')"
        )


def body_poses_from_state(state: RobotState) -> BodyPoses:
    """`BodyPoses` by numpy forward kinematics (for callers without a simulator at hand)."""
    from oc_drake.reference import tracked_fk

    p, R = tracked_fk()(state.base_position, state.base_quaternion, state.joint_positions)
    return BodyPoses(p, R)


@dataclass(frozen=True)
class ObjectPose:
    """The active object's pose and size.

    Attributes:
        position: (..., 3) bounding-box centre, world, m.
        quaternion: (..., 4) (w, x, y, z).
        half_extents: (..., 3) of the bounding box in the object frame, m.
        present: (...,) 1.0 where there is an object, 0.0 where its blocks are zeros.
    """

    position: FloatArray
    quaternion: FloatArray
    half_extents: FloatArray
    present: FloatArray


def no_object(batch: tuple[int, ...] = ()) -> ObjectPose:
    """An absent object (its observation blocks are zeros)."""
    quat = np.zeros(batch + (4,))
    quat[..., 0] = 1.0
    return ObjectPose(np.zeros(batch + (3,)), quat, np.zeros(batch + (3,)), np.zeros(batch))


def frame_observation(state: RobotState, bodies: BodyPoses, obj: ObjectPose, last_action: ArrayLike) -> FloatArray:
    """One history frame ``o_t`` (..., 138) in the `FRAME_BLOCKS` layout."""
    p_WT, R_WT = bodies.torso
    Rz = yaw_rotation_transpose(R_WT)  # row vectors @ Rz = R_z(yaw)^T applied
    batch = state.joint_positions.shape[:-1]
    R_WB = quat_to_rotation(state.base_quaternion)
    R_WO = quat_to_rotation(obj.quaternion)
    # Points in the torso-yaw frame: 4 end effectors, the object centre, its 8 corners.
    corners_W = obj.position[..., None, :] + (_CORNERS * obj.half_extents[..., None, :]) @ np.swapaxes(R_WO, -1, -2)
    points_W = np.concatenate([bodies.positions[..., 1:5, :], obj.position[..., None, :], corners_W], axis=-2)
    points = (points_W - p_WT[..., None, :]) @ Rz  # (..., 13, 3)
    # Base-frame vectors: R^T w (a row vector times R), and R^T (0, 0, -1) = minus R's last row.
    w_B = (state.base_angular_velocity[..., None, :] @ R_WB)[..., 0, :]
    g_B = -R_WB[..., 2, :]
    R_YO = np.swapaxes(Rz, -1, -2) @ R_WO
    present = np.asarray(obj.present, dtype=np.float64)[..., None]
    object_part = np.concatenate(
        [points[..., 4, :], R_YO[..., :, 0], R_YO[..., :, 1], points[..., 5:, :].reshape(batch + (24,))], axis=-1
    )
    return np.concatenate(
        [
            points[..., :4, :].reshape(batch + (12,)),
            w_B,
            g_B,
            state.joint_positions - _NOMINAL,
            state.joint_velocities,
            np.asarray(last_action, dtype=np.float64),
            object_part * present,
        ],
        axis=-1,
    )


def initial_history(frame: FloatArray, history: int = HISTORY) -> FloatArray:
    """(..., K, 138): the history at a reset, every slot the first frame."""
    return np.repeat(np.asarray(frame)[..., None, :], history, axis=-2)


def push_history(history: FloatArray, frame: FloatArray) -> FloatArray:
    """(..., K, 138): ``frame`` in slot 0, the older frames shifted by one, the oldest dropped."""
    return np.concatenate([np.asarray(frame)[..., None, :], history[..., :-1, :]], axis=-2)


def policy_observation(flow: FloatArray, history: FloatArray) -> FloatArray:
    """(..., 539 + K * 138): the contact flow then the history frames, newest first."""
    batch = history.shape[:-2]
    return np.concatenate([flow, history.reshape(batch + (-1,))], axis=-1)


def critic_extras(state: RobotState, bodies: BodyPoses, flow: FloatArray) -> FloatArray:
    """(..., 12): torso position and 6D rotation error to the offset-0 target, base linear velocity (pelvis frame)."""
    _, R_WT = bodies.torso
    Rz = yaw_rotation_transpose(R_WT)
    R_YT = np.swapaxes(Rz, -1, -2) @ R_WT  # current torso in the yaw frame
    target_p = flow[..., 0:3]  # the offset-0 torso target, already relative to the current torso
    a, b = flow[..., 3:6], flow[..., 6:9]
    R_target = np.stack([a, b, np.cross(a, b)], axis=-1)
    R_err = np.swapaxes(R_YT, -1, -2) @ R_target
    R_WB = quat_to_rotation(state.base_quaternion)
    v_B = np.einsum("...ji,...j->...i", R_WB, state.base_linear_velocity)
    return np.concatenate([target_p, R_err[..., :, 0], R_err[..., :, 1], v_B], axis=-1)


def residual_extras(joint_positions: ArrayLike, tick: ArrayLike, length: ArrayLike | None = None) -> FloatArray:
    """(..., 319): the reference's joint positions at the flow offsets, minus the nominal pose, offset-major.

    For each offset ``k`` of `OFFSETS` the frame ``tick + k`` clamped to [0, ``length`` - 1]: the
    last frame is held past the end, as `oc_drake.contact_flow.sample_flow_vector` holds it. The
    values are relative to the nominal pose, as the history's ``joint_positions`` block.

    Args:
        joint_positions: (T, 29) one reference's joint positions per frame, rad; or (N, T, 29), one
            reference per env (padded past each one's ``length``).
        tick: the frame of "now": an int, or (N,) with (N, T, 29) joints.
        length: () or (N,) the number of valid frames of each reference (default T).
    """
    q = np.asarray(joint_positions, dtype=np.float64)
    if q.ndim not in (2, 3) or q.shape[-1] != g1.NUM_JOINTS:
        raise ValueError(f"joint_positions: expected shape (T, {g1.NUM_JOINTS}) or (N, T, {g1.NUM_JOINTS}), got {q.shape}")
    T = q.shape[-2]
    ticks = np.asarray(tick, dtype=np.int64)
    n = np.asarray(T if length is None else length, dtype=np.int64)
    if q.ndim == 2:
        if ticks.ndim != 0 or n.ndim != 0:
            raise ValueError(f"tick, length: one reference takes one tick and one length, got shapes {ticks.shape}, {n.shape}")
        idx = np.minimum(np.maximum(ticks + _OFFSET_TICKS, 0), n - 1)
        return (q[idx] - _NOMINAL).reshape(RESIDUAL_EXTRAS_SIZE)
    N = q.shape[0]
    ticks = np.broadcast_to(ticks, (N,))
    n = np.broadcast_to(n, (N,))
    idx = np.minimum(np.maximum(ticks[:, None] + _OFFSET_TICKS, 0), n[:, None] - 1)  # (N, 11)
    return (q[np.arange(N)[:, None], idx] - _NOMINAL).reshape(N, RESIDUAL_EXTRAS_SIZE)
