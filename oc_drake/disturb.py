"""Disturbances of the paper's robustness table, applied to a running closed loop.

- ``offset``: right after the first plan, the task's first object moves by up to 10 cm in x
  and y and up to 90 degrees in yaw (uniform, from the run's seed).
- ``drop``: one second into the first transport phase, the carried object is put on the
  ground where it is (upright, at rest, its heading kept).

Both edit the object's state in the running context: the plant's free body in the physical
loops, the executor's state in the kinematic loop. CF-Gen is told nothing; the failure
monitor sees the object leave its plan and requests a replan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.framework import Context

from oc_drake.models.scene import SceneSpec
from oc_drake.spatial import quat_multiply, yaw_of_quat, yaw_quaternion

DISTURBANCES = ("drop", "offset")
OFFSET_MAX_M = 0.10
OFFSET_MAX_YAW_RAD = math.pi / 2
OFFSET_AT_S = 0.04
"""When ``offset`` strikes: the second control tick (the first plan is made at t = 0)."""
DROP_AFTER_TRANSPORT_S = 1.0
"""How long into the first transport phase ``drop`` strikes, s."""


@dataclass(frozen=True)
class Disturbance:
    """What was done, for the run summary and the log's events."""

    kind: str
    object: str
    time_s: float
    pose_before: tuple[float, ...]
    pose_after: tuple[float, ...]


def offset_pose(pose: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``pose`` (7) moved by up to `OFFSET_MAX_M` in x and y and turned by up to `OFFSET_MAX_YAW_RAD` about z."""
    dx, dy = rng.uniform(-OFFSET_MAX_M, OFFSET_MAX_M, 2)
    yaw = float(rng.uniform(-OFFSET_MAX_YAW_RAD, OFFSET_MAX_YAW_RAD))
    out = np.asarray(pose, dtype=float).copy()
    out[0] += dx
    out[1] += dy
    out[3:] = quat_multiply(yaw_quaternion(yaw), out[3:])
    return out


def dropped_pose(pose: np.ndarray, half_height: float) -> np.ndarray:
    """``pose`` put on the floor below where it is: upright, its heading kept."""
    yaw = float(yaw_of_quat(np.asarray(pose[3:], dtype=float)))
    return np.concatenate([[pose[0], pose[1], half_height], yaw_quaternion(yaw)])


def set_object_pose(loop, context: Context, name: str, pose: np.ndarray) -> None:  # type: ignore[no-untyped-def]
    """Put object ``name`` of the running ``loop`` at ``pose``, at rest (physical or kinematic loop)."""
    if loop.scene is None:
        loop.executor.set_object_pose(loop.executor.GetMyMutableContextFromRoot(context), name, pose)
        return
    plant = loop.scene.plant
    plant_context = plant.GetMyMutableContextFromRoot(context)
    body = loop.scene.objects[name]
    q = np.asarray(pose[3:], dtype=float)
    plant.SetFreeBodyPose(plant_context, body, RigidTransform(Quaternion(q / np.linalg.norm(q)), np.asarray(pose[:3])))
    plant.SetFreeBodySpatialVelocity(plant_context, body, SpatialVelocity(np.zeros(3), np.zeros(3)))


def half_height(scene: SceneSpec, name: str) -> float:
    """Half the height of object ``name``, m."""
    return float(scene.object(name).half_extents[2])
