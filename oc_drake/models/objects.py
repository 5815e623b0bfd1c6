"""Objects of a scene: movable (box, suitcase, ball) and static props (table, shelf, basket, wall).

Each kind decomposes into primitives in the object's frame; the Drake and MuJoCo builders
turn the same primitives into their own geometry, so both simulators see one shape.
"""

from __future__ import annotations

from dataclasses import dataclass

MOVABLE_KINDS: tuple[str, ...] = ("box", "suitcase", "ball")
STATIC_KINDS: tuple[str, ...] = ("table", "shelf", "basket", "wall")
OBJECT_KINDS: tuple[str, ...] = MOVABLE_KINDS + STATIC_KINDS

SIZE_LENGTH: dict[str, int] = {"box": 3, "suitcase": 3, "ball": 1, "table": 3, "shelf": 3, "basket": 3, "wall": 3}
"""How many numbers ``size`` takes per kind: boxes and props (x, y, z) full extents in m; a ball (radius,)."""

DEFAULT_FRICTION: dict[str, float] = {
    "box": 0.8, "suitcase": 0.2, "ball": 0.6, "table": 0.8, "shelf": 0.8, "basket": 0.8, "wall": 0.5
}  # fmt: skip
"""Friction coefficient used when a scene gives none (the suitcase slides: low friction)."""

SHELF_BOARD_THICKNESS = 0.03
SHELF_SIDE_THICKNESS = 0.04
BASKET_WALL_THICKNESS = 0.02


@dataclass(frozen=True)
class ObjectPrimitive:
    """A box or sphere in an object's frame.

    Attributes:
        kind: ``box`` or ``sphere``.
        size: box (3 full extents) or sphere (radius,), m.
        position: (3,) centre in the object frame, m.
    """

    kind: str
    size: tuple[float, ...]
    position: tuple[float, float, float]


def object_primitives(kind: str, size: tuple[float, ...]) -> list[ObjectPrimitive]:
    """The primitives of an object of ``kind`` and ``size``; the object frame is its bounding-box centre."""
    if kind in ("box", "suitcase", "table", "wall"):
        return [ObjectPrimitive("box", tuple(size), (0.0, 0.0, 0.0))]
    if kind == "ball":
        return [ObjectPrimitive("sphere", (size[0],), (0.0, 0.0, 0.0))]
    sx, sy, sz = size
    if kind == "shelf":
        # A board on two side panels, open at front and back (something can be pushed beneath it).
        b, s = SHELF_BOARD_THICKNESS, SHELF_SIDE_THICKNESS
        return [
            ObjectPrimitive("box", (sx, sy, b), (0.0, 0.0, sz / 2 - b / 2)),
            ObjectPrimitive("box", (s, sy, sz - b), (-sx / 2 + s / 2, 0.0, -b / 2)),
            ObjectPrimitive("box", (s, sy, sz - b), (sx / 2 - s / 2, 0.0, -b / 2)),
        ]
    if kind == "basket":
        t = BASKET_WALL_THICKNESS
        return [
            ObjectPrimitive("box", (sx, sy, t), (0.0, 0.0, -sz / 2 + t / 2)),
            ObjectPrimitive("box", (t, sy, sz), (-sx / 2 + t / 2, 0.0, 0.0)),
            ObjectPrimitive("box", (t, sy, sz), (sx / 2 - t / 2, 0.0, 0.0)),
            ObjectPrimitive("box", (sx - 2 * t, t, sz), (0.0, -sy / 2 + t / 2, 0.0)),
            ObjectPrimitive("box", (sx - 2 * t, t, sz), (0.0, sy / 2 - t / 2, 0.0)),
        ]
    raise KeyError(kind)


def half_extents(kind: str, size: tuple[float, ...]) -> tuple[float, float, float]:
    """Half extents of the object's bounding box in its own frame, m."""
    if kind == "ball":
        return (size[0], size[0], size[0])
    return (size[0] / 2, size[1] / 2, size[2] / 2)


def combined_friction(a: float, b: float) -> float:
    """Drake's combination of two Coulomb coefficients in contact, ``2ab / (a + b)`` (0 when both are 0)."""
    return 2.0 * a * b / (a + b) if a + b > 0 else 0.0
