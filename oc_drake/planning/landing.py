"""Where a box let go over a flat support comes to rest: it tips over its lowest corner onto a face.

Pure (numpy only): the stage machine judges a placement with it before the hands let go
(`oc_drake.tasks.stages.StageMachine.lands_off_target`), and CF-Gen plans a held box's place
from it (`oc_drake.planning.skills.SkillPhases.replace_held`).

Two palms hold a box on a line through both, above its centre of mass, and the box turns about
that line: a grip a few centimetres behind the centre (the arms fall short in a crouch, the box
slips while the robot walks) lets it hang 15 to 40 degrees tilted (docs/closed_loop.md). Set down
like that, it stands on its lowest edge; let go, it falls onto the face below that edge, and its
centre lands about half its depth from where it hung. `landing_pose` is that motion, quasi-static
and without slip: the box is lowered until its lowest corner touches the support, then turned
about that corner by its weight onto a face.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from itertools import product

import numpy as np
from numpy.typing import ArrayLike, NDArray

from oc_drake.spatial import axis_angle_to_rotation, quat_to_rotation, rotation_to_quat

FloatArray = NDArray[np.float64]

_SIGNS = np.array(list(product((-1.0, 1.0), repeat=3)))
"""(8, 3) the corners of a unit box, in its frame."""


def box_corners(pose: ArrayLike, half_extents: ArrayLike) -> FloatArray:
    """(..., 8, 3) the world corners of boxes at ``pose`` (..., 7: position m, quaternion w x y z), ``half_extents`` (..., 3) m."""
    pose = np.asarray(pose, dtype=np.float64)
    half = np.asarray(half_extents, dtype=np.float64)
    R = quat_to_rotation(pose[..., 3:])
    local = _SIGNS * half[..., None, :]  # (..., 8, 3)
    return pose[..., None, :3] + np.einsum("...ij,...kj->...ki", R, local)


def landing_pose(pose: ArrayLike, half_extents: ArrayLike, support_top: ArrayLike) -> FloatArray:
    """(..., 7) the pose a box held at ``pose`` comes to rest in when let go over a flat support.

    The box is lowered until its lowest corner touches the support, then falls about that corner
    the way its weight turns it (toward the side of the corner its centre lies on) onto one of
    the three faces that meet there: the one that turn brings down first. A box that hangs level
    lands where it is, at the support's height.

    Args:
        pose: (..., 7) the box's pose now: position (m), quaternion (w, x, y, z).
        half_extents: (..., 3) half sizes in the box frame, m.
        support_top: (...) height of the support's top, m.

    Returns:
        (..., 7) the resting pose, its quaternion with w >= 0.
    """
    pose = np.asarray(pose, dtype=np.float64)
    half = np.broadcast_to(np.asarray(half_extents, dtype=np.float64), pose.shape[:-1] + (3,))
    R = quat_to_rotation(pose[..., 3:])
    corners = box_corners(pose, half)
    index = np.argmin(corners[..., 2], axis=-1)
    pivot = np.take_along_axis(corners, index[..., None, None], -2)[..., 0, :]
    signs = _SIGNS[index]  # (..., 3): the pivot's corner in the box frame
    # The three faces at the pivot: outward normals R[:, i] * sign_i. Each lands after the turn
    # that brings its normal onto -z, about k = n x (-z) (by the angle between n and -z).
    normals = np.swapaxes(R * signs[..., None, :], -1, -2)  # (..., 3 faces, 3)
    k = np.stack([-normals[..., 1], normals[..., 0], np.zeros_like(normals[..., 0])], axis=-1)
    sin = np.linalg.norm(k, axis=-1)
    angle = np.arctan2(sin, -normals[..., 2])
    # The weight turns the box about (c - pivot) x (-z): the face whose turn goes that way, and soonest.
    lever = pose[..., :3] - pivot
    gravity_axis = np.stack([-lever[..., 1], lever[..., 0], np.zeros_like(lever[..., 0])], axis=-1)
    along = np.einsum("...fi,...i->...f", k, gravity_axis)
    level = sin < 1e-9  # a face already flat (the box level): nothing to turn
    candidate = np.where(level | (along > 0.0), angle, np.inf)
    face = np.where(np.isfinite(candidate).any(axis=-1), np.argmin(candidate, axis=-1), np.argmin(angle, axis=-1))
    n = np.take_along_axis(normals, face[..., None, None], -2)[..., 0, :]
    k_face = np.take_along_axis(k, face[..., None, None], -2)[..., 0, :]
    s_face = np.take_along_axis(sin, face[..., None], -1)[..., 0]
    unit = np.where(s_face[..., None] > 1e-12, k_face / np.maximum(s_face, 1e-12)[..., None], np.array([1.0, 0.0, 0.0]))
    Q = axis_angle_to_rotation(unit, np.arctan2(s_face, -n[..., 2]))
    centre = pivot + np.einsum("...ij,...j->...i", Q, lever)
    centre[..., 2] = np.asarray(support_top, dtype=np.float64) + np.take_along_axis(half, face[..., None], -1)[..., 0]
    return np.concatenate([centre, rotation_to_quat(Q @ R)], axis=-1)


BALANCE_MARGIN = math.radians(4)
"""A box whose centre lies within this angle of straight above the edge (or corner) it stands on balances on it (`balancing`), rad."""
EDGE_TOLERANCE = 0.01
"""Two lowest corners within this of each other in height make the edge a box stands on, m (`balancing`)."""


def balancing(pose: ArrayLike, half_extents: ArrayLike) -> NDArray[np.bool_]:
    """(...) whether boxes at ``pose`` (..., 7), stood on their lowest edge or corner, balance there: which way they fall is a toss-up.

    Their centre lies within `BALANCE_MARGIN` of straight above it (a box turned about an edge by
    ``atan(half depth / half height)``). The pivot is the edge between the two lowest corners
    when those lie within `EDGE_TOLERANCE` of each other in height (the centre's offset along that
    edge does not tip the box), else the lowest corner.
    """
    pose = np.asarray(pose, dtype=np.float64)
    corners = box_corners(pose, half_extents)
    order = np.argsort(corners[..., 2], axis=-1)
    lowest = np.take_along_axis(corners, order[..., :1, None], -2)[..., 0, :]
    second = np.take_along_axis(corners, order[..., 1:2, None], -2)[..., 0, :]
    # The two lowest corners of a box are always joined by an edge, unless two opposite corners of
    # a face tie (a box turned about a face diagonal): then it stands on a corner either way.
    on_edge = (second[..., 2] - lowest[..., 2] < EDGE_TOLERANCE) & (
        np.sum(_SIGNS[order[..., 0]] != _SIGNS[order[..., 1]], axis=-1) == 1
    )
    edge = second - lowest
    axis = edge / np.maximum(np.linalg.norm(edge, axis=-1, keepdims=True), 1e-12)
    lever = pose[..., :3] - lowest
    across = lever - np.where(on_edge[..., None], np.einsum("...i,...i->...", lever, axis)[..., None] * axis, 0.0)
    return np.asarray(np.arctan2(np.linalg.norm(across[..., :2], axis=-1), across[..., 2]) < BALANCE_MARGIN)


__all__: Sequence[str] = ("BALANCE_MARGIN", "EDGE_TOLERANCE", "balancing", "box_corners", "landing_pose")
