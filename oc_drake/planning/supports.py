"""Supports and static props for CF-Gen: heights, the prop under an object, standing clear, free targets.

How high a support's top is, which static prop an object rests on, where to stand clear of it,
and whether a target is free of the static props. Pure (numpy only): plain functions of the
scene, the goal and the object's geometry, used by `oc_drake.planning.cfgen.CfGen` (the goal
checks) and `oc_drake.planning.skills.SkillPhases` (the carry's stances).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from oc_drake.errors import PlanningError
from oc_drake.models.objects import object_primitives
from oc_drake.models.scene import ObjectSpec, SceneSpec
from oc_drake.planning.anchors import ObjectGeometry
from oc_drake.planning.goals import Goal
from oc_drake.state import ObjectStates

FloatArray = NDArray[np.float64]

SUPPORT_CLEARANCE = 0.12
"""How far outside a table's or shelf's footprint the pelvis stands, m (room for the feet and knees)."""


def support_height(scene: SceneSpec, goal: Goal, objects: ObjectStates | None = None) -> float:
    """Top of the goal's support (0 for the floor), m; a movable support is read from ``objects``.

    Raises:
        PlanningError: the support is not in the scene, or is the goal's object itself.
    """
    if goal.support_top is not None:
        return goal.support_top
    if goal.support is None:
        return 0.0
    try:
        prop = scene.object(goal.support)
    except KeyError:
        raise PlanningError(f"{goal.skill}: no support {goal.support!r} in the scene") from None
    if goal.support == goal.object:
        raise PlanningError(f"{goal.skill}: the object cannot be its own support")
    z = prop.pose.position[2]
    if prop.movable and objects is not None and goal.support in objects.names:
        z = float(objects.pose(goal.support)[2])
    return float(z + prop.half_extents[2])


def check_target_free(scene: SceneSpec, goal: Goal, obj: ObjectGeometry) -> None:
    """Refuse a target whose placed object would overlap a static prop (a wall, the inside of a table).

    Raises:
        PlanningError: the target lies inside a static prop.
    """
    z_bottom = support_height(scene, goal) if goal.skill in ("carry-box", "relocate-ball") else 0.0
    lo_z, hi_z = z_bottom + 0.01, z_bottom + obj.height - 0.01
    r = float(np.max(obj.half_extents[:2]))
    for prop in scene.objects:
        if prop.movable or prop.name == goal.support:
            continue
        R = prop.pose.rotation
        # Check the prop's parts (a shelf's board and panels), not its bounding box: under a shelf is free.
        for part in object_primitives(prop.kind, prop.size):
            h = np.array(part.size) / 2 if part.kind == "box" else np.full(3, part.size[0])
            centre = np.array(prop.pose.position) + R @ np.array(part.position)
            local = R.T @ (np.array([goal.position[0], goal.position[1], centre[2]]) - centre)
            inside_xy = abs(local[0]) < h[0] + r * 0.5 and abs(local[1]) < h[1] + r * 0.5
            if inside_xy and lo_z < centre[2] + h[2] and hi_z > centre[2] - h[2]:
                raise PlanningError(
                    f"{goal.skill}: target ({goal.position[0]:.2f}, {goal.position[1]:.2f}) lies inside {prop.kind} {prop.name!r}"
                )


def support_under(scene: SceneSpec, obj: ObjectGeometry) -> ObjectSpec | None:
    """The static prop the object rests on (its top within 2 cm of the object's bottom, under its centre), if any."""
    for prop in scene.objects:
        if prop.movable:
            continue
        top = prop.pose.position[2] + prop.half_extents[2]
        local = prop.pose.rotation.T @ (obj.position - np.array(prop.pose.position))
        if abs(top - obj.bottom) < 0.02 and abs(local[0]) <= prop.half_extents[0] and abs(local[1]) <= prop.half_extents[1]:
            return prop
    return None


def exit_distance(approach: FloatArray, centre: FloatArray, prop: ObjectSpec) -> float:
    """How far from ``centre`` (x, y) a ray along ``-approach`` leaves the prop's footprint, m."""
    R = prop.pose.rotation[:2, :2]
    h = np.array(prop.half_extents[:2])
    c = R.T @ (np.asarray(centre[:2]) - np.array(prop.pose.position[:2]))  # object centre, prop frame
    d = R.T @ (-np.asarray(approach))  # backwards, prop frame
    with np.errstate(divide="ignore", invalid="ignore"):  # d == 0 (the ray parallel to two faces): inf there
        t = np.where(np.abs(d) > 1e-9, (np.sign(d) * h - c) / d, np.inf)
    return float(np.min(t))


def clear_of_support(
    stance_xy: FloatArray,
    approach: FloatArray,
    centre: FloatArray,
    prop: ObjectSpec | None,
    *,
    clearance: float = SUPPORT_CLEARANCE,
) -> FloatArray:
    """``stance_xy`` moved back along ``-approach`` until the pelvis is ``clearance`` outside the prop's footprint.

    A table or shelf under the object must not be where the robot's legs are; the hands then reach
    further, and the keyframe IK refuses a stance it cannot reach from.

    Args:
        stance_xy: (2,) the pelvis's planned x, y, m.
        approach: (2,) unit direction from the stance toward the object.
        centre: (2,) or (3,) the object's (or the palms') centre, m.
        prop: the prop under it, or ``None`` (then ``stance_xy`` is returned as it is).
        clearance: how far outside the footprint, m (`SUPPORT_CLEARANCE` by default).
    """
    if prop is None:
        return stance_xy
    required = exit_distance(approach, centre, prop) + clearance
    current = float((np.asarray(centre[:2]) - stance_xy) @ approach)
    return stance_xy if current >= required else np.asarray(centre[:2]) - approach * required


__all__: Sequence[str] = (
    "SUPPORT_CLEARANCE",
    "check_target_free",
    "clear_of_support",
    "exit_distance",
    "support_height",
    "support_under",
)
