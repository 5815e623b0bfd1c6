"""Random scenes and goals per meta-skill, for `oc-drake plan --seed N`, tests and benchmarks.

Every draw is reproducible from its seed. Ranges keep the task inside what CF-Gen is meant
to do (objects within a few metres, graspable sizes, supports up to 0.8 m high).
"""

from __future__ import annotations

import numpy as np

from oc_drake.models.scene import SceneSpec, scene_from_dict
from oc_drake.planning.cfgen import SKILLS, Goal


def _yaw_quat(yaw: float) -> list[float]:
    return [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))]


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
            objects.append(
                {
                    "name": "table",
                    "kind": "table",
                    "size": [0.7, 0.7, base],
                    "pose": {"position": [*obj_xy, base / 2], "quaternion": _yaw_quat(obj_yaw)},
                }
            )
        objects.append(
            {
                "name": "box",
                "kind": "box",
                "size": size,
                "mass": 2.0,
                "pose": {"position": [*obj_xy, base + size[2] / 2], "quaternion": _yaw_quat(obj_yaw)},
            }
        )
        name = "box"
        goal_xy = obj_xy + float(rng.uniform(1.0, 2.0)) * _dir(rng, heading)
    elif skill == "relocate-ball":
        r = float(rng.uniform(0.14, 0.18))
        objects.append({"name": "ball", "kind": "ball", "size": [r], "mass": 0.5, "pose": {"position": [*obj_xy, r]}})
        name = "ball"
        goal_xy = obj_xy + float(rng.uniform(1.0, 2.0)) * _dir(rng, heading)
    elif skill == "push-suitcase":
        size = [float(rng.uniform(0.25, 0.4)), float(rng.uniform(0.4, 0.55)), float(rng.uniform(0.6, 0.75))]
        objects.append(
            {
                "name": "suitcase",
                "kind": "suitcase",
                "size": size,
                "mass": 6.0,
                "pose": {"position": [*obj_xy, size[2] / 2], "quaternion": _yaw_quat(obj_yaw)},
            }
        )
        name = "suitcase"
        goal_xy = obj_xy + float(rng.uniform(0.8, 1.8)) * _dir(rng, _unit(obj_xy - robot_xy), spread=0.6)
    elif skill == "slide-box":
        size = [float(rng.uniform(0.25, 0.4)), float(rng.uniform(0.25, 0.4)), float(rng.uniform(0.15, 0.3))]
        objects.append(
            {
                "name": "box",
                "kind": "box",
                "size": size,
                "mass": 1.5,
                "pose": {"position": [*obj_xy, size[2] / 2], "quaternion": _yaw_quat(obj_yaw)},
            }
        )
        name = "box"
        goal_xy = obj_xy + float(rng.uniform(0.5, 1.2)) * _dir(rng, _unit(obj_xy - robot_xy), spread=0.5)
    else:  # kick-ball
        r = float(rng.uniform(0.10, 0.12))
        objects.append({"name": "ball", "kind": "ball", "size": [r], "mass": 0.45, "pose": {"position": [*obj_xy, r]}})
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
