"""The AMP discriminator's observation: one 41-value frame per tick, a history of 10 (410).

Per frame, in order (`AMP_FRAME_BLOCKS`): the base height (the pelvis origin's height above
the floor, m), the 29 joint positions (canonical order, rad, raw), the gravity direction in the
pelvis frame (3), the active object's position in the robot frame (3: the torso-yaw frame of
`oc_drake.contact_flow`, as the policy observation; zeros without an object), the 4 contact
flags (left hand, right hand, left foot, right foot: 0 or 1) and the AMP domain identifier (1).
The history is newest first, as the policy's. A motion-clip dataset builds its frames with
the same `amp_frame` from its own states, so the two agree by construction.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from oc_drake.contact_flow import yaw_rotation_transpose
from oc_drake.models import g1
from oc_drake.spatial import quat_to_rotation
from oc_drake.state import BodyPoses, RobotState

FloatArray = NDArray[np.float64]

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
