"""Random scenes and goals per meta-skill, for `oc-drake plan --seed N`, tests and benchmarks.

Every draw is reproducible from its seed. Ranges keep the task inside what CF-Gen is meant
to do (objects within a few metres, graspable sizes, supports up to 0.8 m high).
"""

from __future__ import annotations

import numpy as np

from oc_drake.models.scene import SceneSpec, scene_from_dict
from oc_drake.planning.goals import SKILLS, Goal
from oc_drake.spatial import yaw_quaternion


def pose_dict(xy: np.ndarray, z: float, yaw: float = 0.0) -> dict:
    """A scene-file pose: the object centre at (x, y, z), turned by ``yaw`` about z."""
    return {"position": [float(xy[0]), float(xy[1]), float(z)], "quaternion": [float(v) for v in yaw_quaternion(yaw)]}


def box_object(  # type: ignore[no-untyped-def]
    name: str,
    xy: np.ndarray,
    size: list[float],
    yaw: float,
    *,
    mass: float = 2.0,
    kind: str = "box",
    color=None,
    base: float = 0.0,
) -> dict:
    """A scene-file entry for a box-shaped object (box, suitcase) standing on the floor, or on a support ``base`` m high."""
    d = {"name": name, "kind": kind, "size": size, "mass": mass, "pose": pose_dict(xy, base + size[2] / 2, yaw)}
    if color is not None:
        d["color"] = color
    return d


def ball_object(name: str, xy: np.ndarray, radius: float, *, mass: float) -> dict:
    """A scene-file entry for a ball resting on the floor."""
    return {"name": name, "kind": "ball", "size": [radius], "mass": mass, "pose": pose_dict(xy, radius)}


def random_scenario(skill: str, seed: int) -> tuple[SceneSpec, Goal]:
    """A scene with one object for ``skill`` (and maybe a support) and a goal for it."""
    if skill not in SKILLS:
        raise KeyError(skill)
    rng = np.random.default_rng(seed)
    robot_yaw = float(rng.uniform(-np.pi, np.pi))
    robot_xy = rng.uniform(-1.0, 1.0, 2)
    heading = np.array([np.cos(robot_yaw), np.sin(robot_yaw)])
    # The object lies ahead of the robot within +-60 degrees, 0.8 to 2.0 m away.
    bearing = robot_yaw + float(rng.uniform(-1.0, 1.0))
    distance = float(rng.uniform(0.8, 2.0))
    obj_xy = robot_xy + distance * np.array([np.cos(bearing), np.sin(bearing)])
    obj_yaw = float(rng.uniform(-np.pi, np.pi))
    objects: list[dict] = []
    support = None
    if skill == "carry-box":
        size = [float(rng.uniform(0.22, 0.40)), float(rng.uniform(0.22, 0.40)), float(rng.uniform(0.25, 0.40))]
        base = 0.0
        if rng.random() < 0.4:
            base = float(rng.uniform(0.3, 0.8))
            size[0], size[1] = min(size[0], 0.32), min(size[1], 0.32)  # the arms reach across the table's edge
            # The box near the table's edge on the robot's side (the robot cannot stand in the table).
            toward = _unit(obj_xy - robot_xy)
            axes = [np.array([np.cos(obj_yaw), np.sin(obj_yaw)]), np.array([-np.sin(obj_yaw), np.cos(obj_yaw)])]
            i, sign = max(((i, sg) for i in (0, 1) for sg in (1.0, -1.0)), key=lambda a: float(a[1] * axes[a[0]] @ toward))
            table_xy = obj_xy + sign * axes[i] * (0.35 - size[i] / 2 - 0.02)
            objects.append(
                {"name": "table", "kind": "table", "size": [0.7, 0.7, base], "pose": pose_dict(table_xy, base / 2, obj_yaw)}
            )
        objects.append(box_object("box", obj_xy, size, obj_yaw, base=base))
        name = "box"
        goal_xy = obj_xy + float(rng.uniform(1.0, 2.0)) * _dir(rng, heading)
    elif skill == "relocate-ball":
        objects.append(ball_object("ball", obj_xy, float(rng.uniform(0.14, 0.18)), mass=0.5))
        name = "ball"
        goal_xy = obj_xy + float(rng.uniform(1.0, 2.0)) * _dir(rng, heading)
    elif skill == "push-suitcase":
        size = [float(rng.uniform(0.25, 0.4)), float(rng.uniform(0.4, 0.55)), float(rng.uniform(0.6, 0.75))]
        objects.append(box_object("suitcase", obj_xy, size, obj_yaw, mass=6.0, kind="suitcase"))
        name = "suitcase"
        goal_xy = obj_xy + float(rng.uniform(0.8, 1.8)) * _dir(rng, _unit(obj_xy - robot_xy), spread=0.6)
    elif skill == "slide-box":
        size = [float(rng.uniform(0.25, 0.4)), float(rng.uniform(0.25, 0.4)), float(rng.uniform(0.15, 0.3))]
        objects.append(box_object("box", obj_xy, size, obj_yaw, mass=1.5))
        name = "box"
        goal_xy = obj_xy + float(rng.uniform(0.5, 1.2)) * _dir(rng, _unit(obj_xy - robot_xy), spread=0.5)
    else:  # kick-ball
        objects.append(ball_object("ball", obj_xy, float(rng.uniform(0.10, 0.12)), mass=0.45))
        name = "ball"
        goal_xy = obj_xy + float(rng.uniform(2.0, 4.0)) * _dir(rng, _unit(obj_xy - robot_xy), spread=0.8)
    scene = scene_from_dict(
        {"name": f"{skill}-{seed}", "robot": {"position": [float(v) for v in robot_xy], "yaw": robot_yaw}, "objects": objects}
    )
    return scene, Goal(skill, name, np.asarray(goal_xy, dtype=float), None, support)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-9)


def _dir(rng: np.random.Generator, around: np.ndarray, spread: float = np.pi) -> np.ndarray:
    a = float(np.arctan2(around[1], around[0]) + rng.uniform(-spread, spread))
    return np.array([np.cos(a), np.sin(a)])
