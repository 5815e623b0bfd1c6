"""Contact flow: 11 future frames of body targets and contact flags, in the torso-yaw frame.

For each offset ``k`` in `OFFSETS` (control ticks ahead), the flow holds the targets of the
torso, the two rubber hands and the two ankle-roll links (position and 6D rotation each) and
the 4 contact flags (left hand, right hand, left foot, right foot), read from a `Reference`
at ``tick + k`` (the last frame is held past its end). Positions and rotations are expressed
in the current torso-yaw frame Y: origin at the current torso position, rotated by the
torso's yaw only (``p_Y = R_z(yaw)^T (p_W - p_WT)``, ``R_Y = R_z(yaw)^T R_W``).

The vector layout (`as_vector`, 539 values) is offset-major, one 49-value frame per offset
(a token per future frame, as a transformer reads it), each frame laid out as `FRAME_LAYOUT`:
torso position and 6D rotation, left hand, right hand, left ankle, right ankle (position
then 6D rotation each), then the 4 contacts. The paper's observation table lists the same
539 values grouped by quantity; it fixes no order. Everything works over leading batch axes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from oc_drake.kinematics import ForwardKinematics
from oc_drake.models import g1
from oc_drake.reference import Reference
from oc_drake.state import RobotState

FloatArray = NDArray[np.float64]

OFFSETS: tuple[int, ...] = (0, 1, 2, 3, 4, 8, 12, 16, 24, 32, 50)
"""Look-ahead of each flow frame, in 50 Hz control ticks (50 ticks = 1 s)."""
NUM_OFFSETS = len(OFFSETS)
NUM_BODIES = len(g1.TRACKED_BODIES)
FRAME_SIZE = NUM_BODIES * 9 + 4  # 49
FLOW_SIZE = NUM_OFFSETS * FRAME_SIZE  # 539
_OFFSETS = np.array(OFFSETS, dtype=np.int64)

FRAME_LAYOUT: tuple[tuple[str, int], ...] = (
    ("torso_position", 3), ("torso_rotation", 6),
    ("left_hand_position", 3), ("left_hand_rotation", 6),
    ("right_hand_position", 3), ("right_hand_rotation", 6),
    ("left_foot_position", 3), ("left_foot_rotation", 6),
    ("right_foot_position", 3), ("right_foot_rotation", 6),
    ("contacts", 4),
)  # fmt: skip
"""One flow frame (49 values): name and size of each field, in order."""


@dataclass(frozen=True)
class ContactFlow:
    """A contact flow, in the torso-yaw frame. ``...`` is any batch shape.

    Attributes:
        torso_position: (..., 11, 3) m.
        torso_rotation: (..., 11, 6) 6D rotation.
        hand_positions: (..., 11, 2, 3) left, right rubber hand, m.
        hand_rotations: (..., 11, 2, 6).
        foot_positions: (..., 11, 2, 3) left, right ankle-roll link, m.
        foot_rotations: (..., 11, 2, 6).
        contacts: (..., 11, 4) in {0, 1}: left hand, right hand, left foot, right foot.
    """

    torso_position: FloatArray
    torso_rotation: FloatArray
    hand_positions: FloatArray
    hand_rotations: FloatArray
    foot_positions: FloatArray
    foot_rotations: FloatArray
    contacts: FloatArray

    def frames(self) -> FloatArray:
        """(..., 11, 49) one `FRAME_LAYOUT` frame per offset."""
        batch = self.torso_position.shape[:-2]
        n = NUM_OFFSETS
        bodies = np.concatenate(
            [
                np.concatenate([self.torso_position, self.torso_rotation], axis=-1)[..., None, :],
                np.concatenate([self.hand_positions, self.hand_rotations], axis=-1),
                np.concatenate([self.foot_positions, self.foot_rotations], axis=-1),
            ],
            axis=-2,
        )  # (..., 11, 5, 9)
        return np.concatenate([bodies.reshape(batch + (n, NUM_BODIES * 9)), self.contacts], axis=-1)

    def as_vector(self) -> FloatArray:
        """(..., 539): the frames of `frames`, offset after offset."""
        f = self.frames()
        return f.reshape(f.shape[:-2] + (FLOW_SIZE,))

    @staticmethod
    def from_vector(vector: ArrayLike) -> ContactFlow:
        """The inverse of `as_vector`."""
        v = np.asarray(vector, dtype=np.float64)
        if v.shape[-1] != FLOW_SIZE:
            raise ValueError(f"vector: expected {FLOW_SIZE} values in the last axis, got {v.shape[-1]}")
        f = v.reshape(v.shape[:-1] + (NUM_OFFSETS, FRAME_SIZE))
        bodies = f[..., : NUM_BODIES * 9].reshape(f.shape[:-1] + (NUM_BODIES, 9))
        return ContactFlow(
            torso_position=bodies[..., 0, :3],
            torso_rotation=bodies[..., 0, 3:],
            hand_positions=bodies[..., 1:3, :3],
            hand_rotations=bodies[..., 1:3, 3:],
            foot_positions=bodies[..., 3:5, :3],
            foot_rotations=bodies[..., 3:5, 3:],
            contacts=f[..., NUM_BODIES * 9 :],
        )


_POSITION_SELECT = np.repeat(np.arange(3 * NUM_BODIES) % 3 == 0, 3).astype(np.float64)
"""(45,) ones on the position entries of a frame's 45 body values (position, column 0, column 1 per body)."""
_SAMPLE_BLOCK = 32
"""Envs per block of the batched sampler: a block's frames (32 x 11 x 49 values, 138 kB) and vectors stay in a core's L2 cache."""


@dataclass(frozen=True)
class FlowTargets:
    """A reference's tracked-body targets packed for fast sampling (one reference, or a batch).

    Attributes:
        frames: (..., T, 49) per frame, in `FRAME_LAYOUT` but in the world frame: world
            positions of `g1.TRACKED_BODIES` (m) and 6D world rotations, then the contact flags.
        length: (...,) number of valid frames of each reference (the rest is padding).
    """

    frames: FloatArray
    length: NDArray[np.int64]

    @staticmethod
    def from_reference(reference: Reference) -> FlowTargets:
        """Pack one reference (once per segment, not per tick)."""
        T = reference.num_frames
        r6 = np.concatenate([reference.body_rotations[..., :, 0], reference.body_rotations[..., :, 1]], axis=-1)
        bodies = np.concatenate([reference.body_positions, r6], axis=-1).reshape(T, NUM_BODIES * 9)
        frames = np.concatenate([bodies, reference.contacts.astype(np.float64)], axis=1)
        return FlowTargets(np.ascontiguousarray(frames), np.array(T, dtype=np.int64))

    @staticmethod
    def stack(references: list[Reference]) -> FlowTargets:
        """Pack N references of any lengths into (N, T_max, 49) (padded with each one's last frame)."""
        packed = [FlowTargets.from_reference(r) for r in references]
        t_max = max(int(p.length) for p in packed)
        frames = np.stack([np.concatenate([p.frames, np.repeat(p.frames[-1:], t_max - int(p.length), axis=0)]) for p in packed])
        return FlowTargets(frames, np.array([int(p.length) for p in packed], dtype=np.int64))


def yaw_rotation_transpose(R_WT: ArrayLike) -> FloatArray:
    """(..., 3, 3) ``R_z(yaw)`` of torso rotations (..., 3, 3): right-multiplying row vectors by it applies ``R_z(yaw)^T``.

    The yaw is the heading of the torso's x axis on the floor: ``cos, sin = (R00, R10) / |(R00, R10)|``.
    """
    R = np.asarray(R_WT, dtype=np.float64)
    x, y = R[..., 0, 0], R[..., 1, 0]
    h = np.hypot(x, y)
    c, s = x / h, y / h
    Rz = np.zeros(R.shape)
    Rz[..., 0, 0] = c
    Rz[..., 0, 1] = -s
    Rz[..., 1, 0] = s
    Rz[..., 1, 1] = c
    Rz[..., 2, 2] = 1.0
    return Rz


def sample_flow_vector(targets: FlowTargets, tick: ArrayLike, p_WT: ArrayLike, R_WT: ArrayLike) -> FloatArray:
    """The contact flow vector (B..., 539) at frame ``tick`` for a torso at (``p_WT``, ``R_WT``).

    Args:
        targets: packed reference(s), batch shape B (or none: one reference for every env).
        tick: (B...) frame index of "now" in each reference; ``tick + offset`` is clamped to
            [0, length - 1], so the last frame is held past the end.
        p_WT: (B..., 3) current torso position, m.
        R_WT: (B..., 3, 3) current torso rotation.
    """
    if targets.frames.ndim == 2 and np.ndim(tick) == 0:
        return _sample_one(targets, int(np.asarray(tick)), np.asarray(p_WT, dtype=np.float64), yaw_rotation_transpose(R_WT))
    tick = np.asarray(tick, dtype=np.int64)
    batch = tick.shape
    M = int(np.prod(batch, dtype=np.int64))
    T = targets.frames.shape[-2]
    frames_flat = targets.frames.reshape(-1, FRAME_SIZE)
    length = np.broadcast_to(targets.length, batch).reshape(M)
    ticks = tick.reshape(M)
    origin = np.asarray(p_WT, dtype=np.float64).reshape(M, 1, 3)
    Rz = yaw_rotation_transpose(np.asarray(R_WT, dtype=np.float64).reshape(M, 3, 3))
    idx = np.minimum(np.maximum(ticks[:, None] + _OFFSETS, 0), length[:, None] - 1)  # (M, 11), in range
    if targets.frames.ndim > 2:
        idx += (np.arange(M) * T)[:, None]
    # Rotate, then translate the positions only: (p - o) Rz = p Rz - o Rz; the rotation columns are directions.
    shift = np.tile((origin @ Rz).reshape(M, 3), 3 * NUM_BODIES) * _POSITION_SELECT  # (M, 45)
    out = np.empty((M, NUM_OFFSETS, FRAME_SIZE))
    # Block by block, so each block's gathered frames and rotated vectors stay in cache from one step to the next.
    n = min(_SAMPLE_BLOCK, M)
    vectors = np.empty((n, NUM_OFFSETS * NUM_BODIES * 3, 3))
    rotated = np.empty((n, NUM_OFFSETS * NUM_BODIES * 3, 3))
    for start in range(0, M, _SAMPLE_BLOCK):
        stop = min(start + _SAMPLE_BLOCK, M)
        block = out[start:stop]
        np.take(frames_flat, idx[start:stop], axis=0, out=block, mode="clip")  # world frames, the flags already in place
        v, r = vectors[: stop - start], rotated[: stop - start]
        v.reshape(block.shape[:2] + (NUM_BODIES * 9,))[...] = block[:, :, : NUM_BODIES * 9]
        np.matmul(v, Rz[start:stop], out=r)
        np.subtract(r.reshape(block.shape[:2] + (NUM_BODIES * 9,)), shift[start:stop, None, :], out=block[:, :, : NUM_BODIES * 9])
    return out.reshape(batch + (FLOW_SIZE,))


def _sample_one(targets: FlowTargets, tick: int, origin: FloatArray, Rz: FloatArray) -> FloatArray:
    """`sample_flow_vector` for one reference and one env (the Drake diagram's case), with fewer numpy calls."""
    last = int(targets.length) - 1
    frames = targets.frames[np.minimum(np.maximum(tick + _OFFSETS, 0), last)]  # (11, 49)
    out = np.empty((NUM_OFFSETS, FRAME_SIZE))
    shift = np.tile(origin @ Rz, 3 * NUM_BODIES) * _POSITION_SELECT
    out[:, : NUM_BODIES * 9] = (frames[:, : NUM_BODIES * 9].reshape(-1, 3) @ Rz).reshape(NUM_OFFSETS, NUM_BODIES * 9) - shift
    out[:, NUM_BODIES * 9 :] = frames[:, NUM_BODIES * 9 :]
    return out.reshape(FLOW_SIZE)


def sample_flow_targets(targets: FlowTargets, tick: ArrayLike, p_WT: ArrayLike, R_WT: ArrayLike) -> ContactFlow:
    """`sample_flow_vector`, as a structured `ContactFlow`."""
    return ContactFlow.from_vector(sample_flow_vector(targets, tick, p_WT, R_WT))


def sample_contact_flow(reference: Reference, tick: int, X_WT: tuple[ArrayLike, ArrayLike]) -> ContactFlow:
    """The contact flow of one ``reference`` at frame ``tick``; ``X_WT`` = (p_WT (3,), R_WT (3, 3)), the torso pose.

    Convenience over `sample_flow_targets`; a caller sampling every tick packs the reference once
    with `FlowTargets.from_reference` instead.
    """
    return sample_flow_targets(FlowTargets.from_reference(reference), tick, X_WT[0], X_WT[1])


_TORSO_FK: ForwardKinematics | None = None


def torso_pose(state: RobotState) -> tuple[FloatArray, FloatArray]:
    """The torso's world pose (p (..., 3), R (..., 3, 3)) from a robot state (numpy FK, 3 joints)."""
    global _TORSO_FK
    if _TORSO_FK is None:
        _TORSO_FK = ForwardKinematics((g1.TORSO_BODY,))
    p, R = _TORSO_FK(state.base_position, state.base_quaternion, state.joint_positions)
    return p[..., 0, :], R[..., 0, :, :]
