"""`Task`: an ordered list of stages, each one object, one meta-skill and one target."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

TASK_TYPES: tuple[str, ...] = ("object_transfer", "spatial_rearrangement")
"""The plan JSON's ``task_type`` values (the paper's appendix)."""
JSON_SKILLS: tuple[str, ...] = ("pick_place", "push", "kick")
"""The plan JSON's ``skill`` values."""
SKILL_FOR_KIND: dict[tuple[str, str], str] = {
    ("pick_place", "box"): "carry-box",
    ("pick_place", "ball"): "relocate-ball",
    ("push", "suitcase"): "push-suitcase",
    ("push", "box"): "push-suitcase",
    ("kick", "ball"): "kick-ball",
}
"""Which meta-skill (`oc_drake.planning.cfgen.SKILLS`) a JSON skill means for an object kind."""
FLOOR_HALF_EXTENT = 10.0
"""Targets must lie within +-10 m of the origin in x and y (the simulated floor), m."""
DEFAULT_REGION_RADIUS = 0.3
"""A region target is reached within this distance of its centre, m."""
DEFAULT_POSE_TOLERANCE = 0.1
"""A pose target is reached within this distance, m."""


@dataclass(frozen=True)
class Target:
    """Where a stage sends its object.

    Attributes:
        type: ``pose`` (a precise place) or ``region`` (anywhere within ``radius``).
        position_xy: (2,) x, y of the object's centre, m.
        yaw: target heading, rad, or ``None`` for any.
        radius: success tolerance around ``position_xy``, m.
        semantic_label: free text (``"basket"``, ``"letter O"``), or ``None``.
        matching_constraint: free text (``"same color"``), or ``None``.
    """

    type: str
    position_xy: tuple[float, float]
    yaw: float | None = None
    radius: float = DEFAULT_POSE_TOLERANCE
    semantic_label: str | None = None
    matching_constraint: str | None = None

    def __post_init__(self) -> None:
        # A tuple, not an array: targets (and so tasks) compare with ==.
        object.__setattr__(self, "position_xy", tuple(float(v) for v in np.asarray(self.position_xy, dtype=float)))


@dataclass(frozen=True)
class Stage:
    """One stage of a task.

    Attributes:
        object: the object's name in the scene.
        skill: a meta-skill of `oc_drake.planning.cfgen.SKILLS` (``carry-box``, ``push-suitcase``, ...).
        target: where the object goes.
        support: the object (static prop or movable) to place it on, or ``None`` for the floor.
    """

    object: str
    skill: str
    target: Target
    support: str | None = None


@dataclass(frozen=True)
class Task:
    """An ordered list of stages.

    Attributes:
        name: the task's name (``stack-boxes``, ``plan-file``, ...).
        task_type: one of `TASK_TYPES`.
        stages: the stages, in execution order.
    """

    name: str
    task_type: str
    stages: tuple[Stage, ...]
