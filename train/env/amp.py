"""The AMP discriminator's observation: one 41-value frame per tick, a history of 10 (410).

Per frame, in order (`AMP_FRAME_BLOCKS`): the base height (the pelvis origin's height above
the floor, m), the 29 joint positions (canonical order, rad, raw), the gravity direction in the
pelvis frame (3), the active object's position in the robot frame (3: the torso-yaw frame of
`oc_drake.contact_flow`, as the policy observation; zeros without an object), the 4 contact
flags (left hand, right hand, left foot, right foot: 0 or 1) and the AMP domain identifier (1).
The history is newest first, as the policy's; the env restarts it at an episode's first tick
with that tick's frame in all 10 slots.

Expert windows (the discriminator's "real" data) come from references, as an `ExpertMotion`:
a `oc_drake.reference.Reference` (a CF-Gen plan, a walk, a hold or a motion clip) with the
positions of the objects an episode could observe and which one it observes from each frame.
`reference_amp_frames` builds the reference's frames with the same `amp_frame` from the
reference's own arrays (its pelvis pose, joints, the cached forward kinematics of its torso, its
contact flags), `amp_windows` stacks them as the env does, and `expert_windows` gives the window
the env would show at a frame: the one of an episode that started 9 frames earlier (or at frame
0, the older slots then holding frame 0), which observes the object of its start frame
throughout. `sample_expert_windows` draws windows from weighted motions. A robot that follows a
reference exactly shows exactly these windows (tests/train/test_amp_expert.py replays one).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from oc_drake.contact_flow import yaw_rotation_transpose
from oc_drake.models import g1
from oc_drake.reference import Reference
from oc_drake.spatial import quat_to_rotation
from oc_drake.state import BodyPoses, RobotState

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

AMP_FRAME_BLOCKS: tuple[tuple[str, int], ...] = (
    ("base_height", 1),
    ("joint_positions", g1.NUM_JOINTS),
    ("gravity", 3),
    ("object_position", 3),
    ("contacts", 4),
    ("domain_id", 1),
)
"""One AMP frame, in order (41 values)."""
AMP_FRAME_SIZE = sum(size for _, size in AMP_FRAME_BLOCKS)
AMP_HISTORY = 10
"""Frames in the AMP observation (newest first): 410 values."""


def amp_frame(
    state: RobotState,
    bodies: BodyPoses,
    object_position: ArrayLike,
    object_present: ArrayLike,
    contacts: ArrayLike,
    domain_id: ArrayLike,
) -> FloatArray:
    """(..., 41) AMP frames in the `AMP_FRAME_BLOCKS` layout.

    Args:
        state: the robot (batch shape ...).
        bodies: its tracked bodies' world poses (the torso gives the robot frame).
        object_position: (..., 3) the active object's position, world, m.
        object_present: (...,) 1.0 where there is an active object, 0.0 where its block is zeros.
        contacts: (..., 4) contact flags.
        domain_id: (...,) the AMP domain identifier.
    """
    p_WT, R_WT = bodies.torso
    Rz = yaw_rotation_transpose(R_WT)
    batch = state.joint_positions.shape[:-1]
    g_B = -quat_to_rotation(state.base_quaternion)[..., 2, :]
    rel = ((np.asarray(object_position, dtype=np.float64) - p_WT)[..., None, :] @ Rz)[..., 0, :]
    present = np.asarray(object_present, dtype=np.float64)[..., None]
    return np.concatenate(
        [
            state.base_position[..., 2:3],
            state.joint_positions,
            g_B,
            rel * present,
            np.broadcast_to(np.asarray(contacts, dtype=np.float64), batch + (4,)),
            np.broadcast_to(np.asarray(domain_id, dtype=np.float64), batch)[..., None],
        ],
        axis=-1,
    )


@dataclass(frozen=True)
class ExpertMotion:
    """A reference as the AMP expert data see it: what an episode on it would observe.

    Attributes:
        reference: the motion (T frames).
        object_positions: (T, M, 3) world positions of the M objects an episode on it can observe,
            per frame (the reference's prediction for the objects it moves, the resting pose for
            the others), m; M may be 0.
        active_object: (T,) int: the object (index into ``object_positions`` ' M) that an episode
            starting at each frame observes, -1 for none.
        domain_id: the AMP domain identifier of its frames (the episodes' `Episode.domain_id`).
        weight: its relative probability among the motions windows are drawn from (> 0).

    Raises:
        ValueError: naming the field, for a shape that does not fit the reference, an index out
            of range or a weight that is not a positive finite number.
    """

    reference: Reference
    object_positions: FloatArray
    active_object: IntArray
    domain_id: float = 0.0
    weight: float = 1.0

    def __post_init__(self) -> None:
        T = self.reference.num_frames
        p = np.asarray(self.object_positions)
        if p.ndim != 3 or p.shape[0] != T or p.shape[2] != 3:
            raise ValueError(f"ExpertMotion.object_positions: expected shape ({T}, M, 3), got {p.shape}")
        a = np.asarray(self.active_object)
        if a.shape != (T,):
            raise ValueError(f"ExpertMotion.active_object: expected shape ({T},), got {a.shape}")
        if T and (a.min() < -1 or a.max() >= p.shape[1]):
            raise ValueError(
                f"ExpertMotion.active_object: expected indices in [-1, {p.shape[1]}), got values in [{a.min()}, {a.max()}]"
            )
        if not (np.isfinite(self.weight) and self.weight > 0):
            raise ValueError(f"ExpertMotion.weight: expected a positive finite number, got {self.weight!r}")

    @staticmethod
    def without_objects(reference: Reference, *, domain_id: float = 0.0, weight: float = 1.0) -> ExpertMotion:
        """A motion whose episodes observe no object (walks, motion clips)."""
        T = reference.num_frames
        return ExpertMotion(reference, np.zeros((T, 0, 3)), np.full(T, -1, dtype=np.int64), domain_id, weight)

    def reweighted(self, factor: float) -> ExpertMotion:
        """The same motion with its weight times ``factor``."""
        return ExpertMotion(self.reference, self.object_positions, self.active_object, self.domain_id, self.weight * factor)


def reference_amp_frames(reference: Reference, object_positions: ArrayLike | None = None, domain_id: float = 0.0) -> FloatArray:
    """(T, 41) the AMP frames of a robot that is exactly on ``reference`` at each of its frames.

    The base height and the gravity direction come from the reference's pelvis pose, the joints
    are its joints, the robot frame is its torso (`Reference.body_positions` and
    `Reference.body_rotations`: the same forward kinematics the env's backend reads), the contact
    flags are its contact flags. The frame holds no velocities.

    Args:
        reference: the motion.
        object_positions: (T, 3) the observed object's world position per frame, m; ``None``: no
            object (its block is zeros).
        domain_id: the AMP domain identifier.

    Raises:
        ValueError: naming the argument, for ``object_positions`` of another shape.
    """
    T = reference.num_frames
    state = RobotState(
        base_position=reference.pelvis_position,
        base_quaternion=reference.pelvis_quaternion,
        base_linear_velocity=np.zeros((T, 3)),  # not part of the frame
        base_angular_velocity=np.zeros((T, 3)),
        joint_positions=reference.joint_positions,
        joint_velocities=np.zeros_like(reference.joint_positions),
    )
    bodies = BodyPoses(reference.body_positions, reference.body_rotations)
    if object_positions is None:
        position, present = np.zeros((T, 3)), np.zeros(T)
    else:
        position = np.asarray(object_positions, dtype=np.float64)
        if position.shape != (T, 3):
            raise ValueError(f"object_positions: expected shape ({T}, 3), got {position.shape}")
        present = np.ones(T)
    return amp_frame(state, bodies, position, present, reference.contacts.astype(np.float64), np.full(T, float(domain_id)))


def window_frames(newest: ArrayLike) -> IntArray:
    """(K, 10) the frames of the windows whose newest frames are ``newest`` (K,), newest first, clamped at frame 0."""
    k = np.asarray(newest, dtype=np.int64)
    return np.maximum(k[:, None] - np.arange(AMP_HISTORY, dtype=np.int64), 0)


def amp_windows(frames: FloatArray, newest: ArrayLike) -> FloatArray:
    """(K, 410) windows of ``frames`` (T, 41) whose newest frames are ``newest`` (K,): frames k, k-1, ..., k-9, flattened.

    Slots before frame 0 hold frame 0, as the env's history right after an episode starts.

    Raises:
        ValueError: naming the argument, for a frame outside [0, T).
    """
    k = np.asarray(newest, dtype=np.int64)
    if k.size and (k.min() < 0 or k.max() >= frames.shape[0]):
        raise ValueError(f"newest: expected frames in [0, {frames.shape[0]}), got values in [{k.min()}, {k.max()}]")
    return frames[window_frames(k)].reshape(len(k), AMP_HISTORY * frames.shape[-1])


def expert_windows(motion: ExpertMotion, newest: ArrayLike) -> FloatArray:
    """(K, 410) the windows of ``motion`` whose newest frames are ``newest`` (K,).

    Window ``k`` is what the env shows at frame ``k`` of an episode on the motion that started at
    frame ``max(k - 9, 0)``: frames ``k`` down to ``k - 9`` (frame 0 in the slots before it), all
    with the object that start frame observes (``motion.active_object``).
    """
    k = np.asarray(newest, dtype=np.int64)
    out = np.zeros((len(k), AMP_HISTORY * AMP_FRAME_SIZE))
    active = np.asarray(motion.active_object)[np.maximum(k - (AMP_HISTORY - 1), 0)] if len(k) else np.zeros(0, np.int64)
    for a in np.unique(active).tolist():
        objects = None if a < 0 else np.asarray(motion.object_positions)[:, a]
        frames = reference_amp_frames(motion.reference, objects, motion.domain_id)
        rows = active == a
        out[rows] = amp_windows(frames, k[rows])
    return out


def sample_expert_windows(motions: Sequence[ExpertMotion], count: int, rng: np.random.Generator) -> NDArray[np.float32]:
    """(count, 410) float32 expert windows: a motion by its weight, then its newest frame uniformly (`expert_windows`).

    Raises:
        ValueError: naming the argument, for no motion or a negative count.
    """
    if not motions:
        raise ValueError("motions: no expert motion to draw windows from")
    if count < 0:
        raise ValueError(f"count: expected a number of windows >= 0, got {count}")
    weights = np.array([m.weight for m in motions], dtype=np.float64)
    which = rng.choice(len(motions), size=count, p=weights / weights.sum())
    out = np.zeros((count, AMP_HISTORY * AMP_FRAME_SIZE), dtype=np.float32)
    for i in np.unique(which).tolist():
        rows = np.flatnonzero(which == i)
        out[rows] = expert_windows(motions[i], rng.integers(0, motions[i].reference.num_frames, size=len(rows)))
    return out
