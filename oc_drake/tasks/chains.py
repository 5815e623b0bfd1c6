"""The paper's chaining tasks, with random scenes: each a `SceneSpec` and a `Task`.

- ``stack-boxes``: three boxes from random floor positions into one stack at the goal, in order.
- ``push-stack``: push the suitcase to its goal, then carry a small box onto it.
- ``carry-push``: carry a box onto a shelf, then push a large box beneath the shelf.
- ``relocate-kick``: carry a ball to the penalty mark, step back, kick it into the goal.
- ``push-relocate``: push a box into an area, then put a ball onto it.
"""

from __future__ import annotations

import numpy as np

from oc_drake.errors import InvalidSceneError
from oc_drake.models.scene import SceneSpec, scene_from_dict
from oc_drake.planning.scenarios import ball_object, box_object, pose_dict
from oc_drake.tasks.task import DEFAULT_POSE_TOLERANCE, DEFAULT_REGION_RADIUS, Stage, Target, Task

CHAIN_TASKS: tuple[str, ...] = ("stack-boxes", "push-stack", "carry-push", "relocate-kick", "push-relocate")


MAX_DRAWS = 50
"""Draws of a chaining scene at most before its generator gives up (a draw is redrawn when objects overlap)."""


def chain_scenario(name: str, seed: int) -> tuple[SceneSpec, Task]:
    """A random scene and the task ``name`` in it, reproducible from ``seed``.

    The first draw comes from ``default_rng(seed)``; a draw whose objects start inside each other
    (`oc_drake.models.scene.validate_scene` refuses it) is redrawn from ``default_rng([seed, k])``,
    ``k = 1, 2, ...``, so a seed whose first draw is sound gives the same scene as it always did.
    """
    if name not in CHAIN_TASKS:
        raise KeyError(name)
    error: InvalidSceneError | None = None
    for k in range(MAX_DRAWS):
        try:
            return _draw(name, seed, np.random.default_rng(seed if k == 0 else [seed, k]))
        except InvalidSceneError as e:
            error = e
    raise InvalidSceneError("seed", f"no sound {name} scene in {MAX_DRAWS} draws from seed {seed}: {error}")


def _draw(name: str, seed: int, rng: np.random.Generator) -> tuple[SceneSpec, Task]:
    """One draw of the scene and task ``name``."""
    yaw = float(rng.uniform(-0.4, 0.4))
    ahead = np.array([np.cos(yaw), np.sin(yaw)])
    left = np.array([-ahead[1], ahead[0]])

    def spot(distance: tuple[float, float], lateral: tuple[float, float]) -> np.ndarray:
        return ahead * rng.uniform(*distance) + left * rng.uniform(*lateral)

    pose = lambda xy: Target("pose", (float(xy[0]), float(xy[1])), None, DEFAULT_POSE_TOLERANCE)  # noqa: E731
    region = lambda xy, r=DEFAULT_REGION_RADIUS: Target("region", (float(xy[0]), float(xy[1])), None, r)  # noqa: E731
    objects: list[dict] = []
    stages: list[Stage] = []
    if name == "stack-boxes":
        goal = spot((1.2, 1.6), (-0.3, 0.3))
        sides = (-1.0, 1.0, -1.0)
        for i, side in enumerate(sides):
            xy = ahead * rng.uniform(1.0, 2.2) + left * side * rng.uniform(0.8, 1.4) + ahead * 0.6 * i
            objects.append(
                box_object(
                    f"box{i}",
                    xy,
                    [0.3, 0.3, 0.25],
                    float(rng.uniform(-0.5, 0.5)),
                    color=[[0.9, 0.2, 0.2, 1], [0.2, 0.7, 0.2, 1], [0.2, 0.3, 0.9, 1]][i],
                )
            )
            stages.append(Stage(f"box{i}", "carry-box", pose(goal), None if i == 0 else f"box{i - 1}"))
    elif name == "push-stack":
        suitcase = spot((1.2, 1.5), (-0.2, 0.2))
        objects.append(
            box_object("suitcase", suitcase, [0.3, 0.5, 0.55], yaw + float(rng.uniform(-0.2, 0.2)), mass=6.0, kind="suitcase")
        )
        goal = suitcase + ahead * rng.uniform(0.8, 1.2) + left * rng.uniform(-0.3, 0.3)
        small = spot((0.8, 1.2), (0.9, 1.3))
        objects.append(box_object("small_box", small, [0.25, 0.25, 0.2], float(rng.uniform(-0.5, 0.5)), mass=1.0))
        stages += [
            Stage("suitcase", "push-suitcase", region(goal, 0.15)),
            Stage("small_box", "carry-box", pose(goal), "suitcase"),
        ]
    elif name == "carry-push":
        shelf_xy = ahead * 3.0 + left * rng.uniform(-0.2, 0.2)
        objects.append(
            {"name": "shelf", "kind": "shelf", "size": [0.9, 0.5, 0.75], "pose": pose_dict(shelf_xy, 0.375, yaw + np.pi / 2)}
        )
        objects.append(
            box_object("box", spot((1.0, 1.4), (0.8, 1.2)), [0.28, 0.28, 0.22], float(rng.uniform(-0.5, 0.5)), mass=1.5)
        )
        large = shelf_xy - ahead * rng.uniform(1.3, 1.6) + left * rng.uniform(-0.2, 0.2)
        objects.append(box_object("large_box", large, [0.3, 0.45, 0.6], yaw + np.pi / 2, mass=5.0, kind="suitcase"))
        stages += [
            Stage("box", "carry-box", pose(shelf_xy + left * 0.15), "shelf"),
            Stage("large_box", "push-suitcase", region(shelf_xy, 0.15)),
        ]
    elif name == "relocate-kick":
        ball = spot((1.0, 1.5), (0.6, 1.0))
        objects.append(ball_object("ball", ball, 0.15, mass=0.45))
        mark = spot((1.3, 1.6), (-0.3, 0.3))
        goal_xy = mark + ahead * 3.0
        stages += [Stage("ball", "relocate-ball", pose(mark)), Stage("ball", "kick-ball", region(goal_xy, 0.6))]
    else:  # push-relocate
        box = spot((1.2, 1.5), (-0.2, 0.2))
        # The paper pushes this box with Push Suitcase: a 4 kg box 0.3 m deep along the push with the floor's
        # friction (0.8) tips before it slides under palms at 0.35 m or higher (0.15 m / (1.3 x 0.8) = 0.14 m
        # is the highest push that slides it; measured, it tipped at every push). It slides on the suitcase's
        # friction (0.2), 0.5 m deep along the push.
        objects.append(box_object("box", box, [0.5, 0.3, 0.45], yaw, mass=4.0, kind="suitcase"))
        area = box + ahead * rng.uniform(0.8, 1.1)
        objects.append(ball_object("ball", spot((0.8, 1.2), (0.9, 1.3)), 0.14, mass=0.4))
        stages += [Stage("box", "push-suitcase", region(area, 0.2)), Stage("ball", "relocate-ball", region(area, 0.2), "box")]
    scene = scene_from_dict({"name": f"{name}-{seed}", "robot": {"position": [0.0, 0.0], "yaw": yaw}, "objects": objects})
    task_type = "spatial_rearrangement" if name == "stack-boxes" else "object_transfer"
    return scene, Task(name, task_type, tuple(stages))
