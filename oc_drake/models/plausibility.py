"""Physical plausibility of a scene, checked before anything is built or planned.

`check_plausible` refuses, with `InvalidSceneError` naming the field and the value:

- more than `MAX_OBJECTS` objects;
- a bounding-box half extent outside `HALF_EXTENT_RANGE_M` (a ball's radius included), or a
  wall, board or panel of a shelf or basket thinner than `MIN_PRIMITIVE_SIZE_M`;
- a movable object's mass outside `MASS_RANGE_KG` (a static prop is welded: its mass is unused);
- a friction coefficient (of an object or the floor) outside `FRICTION_RANGE`;
- an object reaching beyond the floor (its footprint outside +-`FLOOR_HALF_EXTENT` in x or y) or
  above `MAX_TOP_HEIGHT_M`; the robot's pelvis outside the floor, its yaw beyond
  `MAX_ABS_YAW_RAD`, its ``base_height`` outside `BASE_HEIGHT_RANGE_M`;
- an object inside the robot's body (`ROBOT_BODY_HALF_EXTENTS_M`, a box about the pelvis), or
  an object inside a static prop (or a prop inside another), by more than `OVERLAP_TOLERANCE_M`.
  Objects are compared by their primitives (`oc_drake.models.objects.object_primitives`), so a
  box resting on a table, a ball lying in a basket or a box beneath a shelf's board is fine; a
  box sunk into a table is not. Two movable objects inside each other are refused too (the
  physics would fling them apart at the first step); ``movable_pairs=False`` leaves them alone.

The bounds are wide of every generated scene (`oc_drake.planning.scenarios`,
`oc_drake.tasks.chains`, `oc_drake.tasks.layouts`) and every shipped scene; docs/models.md lists
them. Pure numpy: the overlap test is the separating-axis test of two oriented boxes (15 axes)
and the closest point of a box to a sphere.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from oc_drake.errors import InvalidSceneError
from oc_drake.models.objects import object_primitives
from oc_drake.tasks.task import FLOOR_HALF_EXTENT

if TYPE_CHECKING:
    from oc_drake.models.scene import ObjectSpec, SceneSpec

FloatArray = NDArray[np.float64]

MAX_OBJECTS = 200
"""A scene holds at most this many objects (a generated layout holds up to 171 boxes)."""
HALF_EXTENT_RANGE_M = (0.005, 1.5)
"""Every half extent of an object's bounding box (a ball's radius), m: from a 1 cm die to a 3 m wall."""
MIN_PRIMITIVE_SIZE_M = 0.005
"""Every full extent of every primitive (a basket's wall, a shelf's board) is at least this, m."""
MASS_RANGE_KG = (0.05, 50.0)
"""A movable object's mass, kg: what the G1 can be asked to push or carry (its payload is 3 kg per arm)."""
FRICTION_RANGE = (0.05, 2.0)
"""Coulomb friction coefficient of an object or the floor: from ice to rubber on rubber."""
MAX_TOP_HEIGHT_M = 4.0
"""No object reaches higher than this above the floor, m (the G1 is 1.32 m tall)."""
MAX_ABS_YAW_RAD = 2.0 * math.pi
"""The robot's yaw lies within one turn either way, rad."""
BASE_HEIGHT_RANGE_M = (0.4, 1.2)
"""A given ``robot.base_height`` (the pelvis height), m; standing with knees bent it is 0.757 m."""
ROBOT_BODY_HALF_EXTENTS_M = (0.15, 0.25, 0.66)
"""Half extents of the box no object may start inside: forward, sideways and up about the pelvis
x, y (turned by the robot's yaw), from the floor to 1.32 m, m. The G1 is 0.45 m wide and about
0.3 m deep at the feet."""
OVERLAP_TOLERANCE_M = 0.005
"""Two solids may interpenetrate by this much (rounding in a scene file), m; touching is always fine."""


class Solid:
    """A box or a sphere in the world: one primitive of an object, or the robot's body.

    Attributes:
        center: (3,) world position of the centre, m.
        rotation: (3, 3) world rotation (columns: the box's axes).
        half: (3,) half extents of a box, m (a sphere: its radius three times).
        sphere: whether it is a sphere.
    """

    def __init__(self, center: FloatArray, rotation: FloatArray, half: FloatArray, *, sphere: bool = False) -> None:
        self.center = np.asarray(center, dtype=np.float64)
        self.rotation = np.asarray(rotation, dtype=np.float64)
        self.half = np.asarray(half, dtype=np.float64)
        self.sphere = sphere

    def corners(self) -> FloatArray:
        """(8, 3) world corners of the solid's bounding box (a sphere's: its axis-aligned cube), m."""
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
        if self.sphere:
            return self.center + signs * self.half
        return self.center + (signs * self.half) @ self.rotation.T

    def aabb(self) -> tuple[FloatArray, FloatArray]:
        """(3,) lower and (3,) upper corners of the world axis-aligned bounding box, m."""
        c = self.corners()
        return c.min(axis=0), c.max(axis=0)


def object_solids(obj: ObjectSpec) -> list[Solid]:
    """The world solids of ``obj``: its primitives placed at its pose."""
    R = obj.pose.rotation
    p = np.asarray(obj.pose.position, dtype=np.float64)
    solids = []
    for prim in object_primitives(obj.kind, obj.size):
        center = p + R @ np.asarray(prim.position, dtype=np.float64)
        if prim.kind == "sphere":
            solids.append(Solid(center, R, np.full(3, prim.size[0]), sphere=True))
        else:
            solids.append(Solid(center, R, 0.5 * np.asarray(prim.size, dtype=np.float64)))
    return solids


def robot_solid(position: tuple[float, float], yaw: float) -> Solid:
    """The robot's body box (`ROBOT_BODY_HALF_EXTENTS_M`) at its pelvis x, y and yaw, standing on the floor."""
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    half = np.asarray(ROBOT_BODY_HALF_EXTENTS_M, dtype=np.float64)
    return Solid(np.array([position[0], position[1], half[2]]), R, half)


def penetration(a: Solid, b: Solid) -> float:
    """How deep ``a`` and ``b`` interpenetrate, m: positive when they overlap, zero or less when apart or touching.

    Two boxes: the smallest overlap of their projections on the 15 separating axes (the 3 + 3
    face normals and the 9 edge cross products), which is their penetration depth. A box and a
    sphere: the radius less the distance from the centre to the box (or plus the distance to
    the nearest face, for a centre inside). Two spheres: the sum of the radii less the distance.
    """
    if a.sphere and b.sphere:
        return float(a.half[0] + b.half[0] - np.linalg.norm(b.center - a.center))
    if a.sphere or b.sphere:
        sphere, box = (a, b) if a.sphere else (b, a)
        local = box.rotation.T @ (sphere.center - box.center)
        closest = np.clip(local, -box.half, box.half)
        distance = float(np.linalg.norm(local - closest))
        if distance > 0.0:
            return float(sphere.half[0]) - distance
        return float(sphere.half[0] + np.min(box.half - np.abs(local)))
    A, B = a.rotation, b.rotation
    crosses = np.cross(A.T[:, None, :], B.T[None, :, :]).reshape(9, 3)
    norms = np.linalg.norm(crosses, axis=1)
    axes = np.concatenate([A.T, B.T, crosses[norms > 1e-9] / norms[norms > 1e-9, None]])
    reach_a = np.abs(axes @ A) @ a.half
    reach_b = np.abs(axes @ B) @ b.half
    gap = np.abs(axes @ (b.center - a.center))
    return float(np.min(reach_a + reach_b - gap))


def _in_range(value: float, bounds: tuple[float, float], where: str, what: str, unit: str) -> None:
    lo, hi = bounds
    if not lo <= value <= hi:
        u = f" {unit}" if unit else ""
        raise InvalidSceneError(where, f"{what} {value:g}{u} is outside [{lo:g}, {hi:g}]{u}")


def _check_object(i: int, obj: ObjectSpec, solids: list[Solid]) -> None:
    where = f"objects[{i}]"
    lo, hi = HALF_EXTENT_RANGE_M
    if obj.kind == "ball":
        if not lo <= obj.size[0] <= hi:
            raise InvalidSceneError(f"{where}.size[0]", f"radius {obj.size[0]:g} m is outside [{lo:g}, {hi:g}] m")
    else:
        for k, size in enumerate(obj.size):
            if not lo <= size / 2 <= hi:
                raise InvalidSceneError(
                    f"{where}.size[{k}]",
                    f"{size:g} m is a half extent of {size / 2:g} m, outside [{lo:g}, {hi:g}] m (sizes {2 * lo:g} to {2 * hi:g} m)",
                )
    for solid in solids:
        if not solid.sphere and float(np.min(2.0 * solid.half)) < MIN_PRIMITIVE_SIZE_M:
            raise InvalidSceneError(
                f"{where}.size",
                f"a {obj.kind} of size {list(obj.size)} has a wall or board {float(np.min(2.0 * solid.half)):.3g} m thick, "
                f"thinner than {MIN_PRIMITIVE_SIZE_M:g} m",
            )
    if obj.movable:
        _in_range(obj.mass, MASS_RANGE_KG, f"{where}.mass", "mass", "kg")
    if obj.friction is not None:
        _in_range(obj.friction, FRICTION_RANGE, f"{where}.friction", "friction coefficient", "")
    lower = np.min([s.aabb()[0] for s in solids], axis=0)
    upper = np.max([s.aabb()[1] for s in solids], axis=0)
    for axis, name in ((0, "x"), (1, "y")):
        for reach in (float(lower[axis]), float(upper[axis])):
            if abs(reach) > FLOOR_HALF_EXTENT:
                raise InvalidSceneError(
                    f"{where}.pose.position",
                    f"the object reaches {name} = {reach:.4g} m, outside the floor (|x|, |y| <= {FLOOR_HALF_EXTENT:g} m)",
                )
    if float(upper[2]) > MAX_TOP_HEIGHT_M:
        raise InvalidSceneError(
            f"{where}.pose.position", f"the object reaches {float(upper[2]):.3g} m up, above the {MAX_TOP_HEIGHT_M:g} m allowed"
        )


def _check_robot(spec: SceneSpec) -> None:
    robot = spec.robot
    for axis, v in zip("xy", robot.position, strict=True):
        if abs(v) > FLOOR_HALF_EXTENT:
            raise InvalidSceneError(
                "robot.position", f"{axis} = {v:g} m is outside the floor (|x|, |y| <= {FLOOR_HALF_EXTENT:g} m)"
            )
    if abs(robot.yaw) > MAX_ABS_YAW_RAD:
        raise InvalidSceneError("robot.yaw", f"{robot.yaw:g} rad is more than one turn (|yaw| <= {MAX_ABS_YAW_RAD:.4g} rad)")
    if robot.base_height is not None:
        _in_range(robot.base_height, BASE_HEIGHT_RANGE_M, "robot.base_height", "pelvis height", "m")


def check_plausible(spec: SceneSpec, *, movable_pairs: bool = True) -> None:
    """Refuse a scene that is physically implausible (see the module docstring for every bound).

    Args:
        spec: the scene.
        movable_pairs: also refuse two movable objects inside each other.

    Raises:
        InvalidSceneError: naming the field (``objects[2].mass``, ``robot.position``...) and the value.
    """
    if len(spec.objects) > MAX_OBJECTS:
        raise InvalidSceneError("objects", f"holds {len(spec.objects)} objects, more than the {MAX_OBJECTS} a scene may hold")
    _check_robot(spec)
    _in_range(spec.floor.friction, FRICTION_RANGE, "floor.friction", "friction coefficient", "")
    solids = [object_solids(obj) for obj in spec.objects]
    for i, obj in enumerate(spec.objects):
        _check_object(i, obj, solids[i])
    _check_overlaps(spec, solids, movable_pairs=movable_pairs)


def _check_overlaps(spec: SceneSpec, solids: list[list[Solid]], *, movable_pairs: bool) -> None:
    """No object inside the robot's body or inside another object (by more than `OVERLAP_TOLERANCE_M`)."""
    if not solids:
        return
    robot = robot_solid(spec.robot.position, spec.robot.yaw)
    boxes = [[s.aabb() for s in group] for group in solids]
    lower = np.array([np.min([b[0] for b in group], axis=0) for group in boxes])  # (N, 3)
    upper = np.array([np.max([b[1] for b in group], axis=0) for group in boxes])
    r_lo, r_hi = robot.aabb()
    near_robot = np.all((np.minimum(upper, r_hi) - np.maximum(lower, r_lo)) > OVERLAP_TOLERANCE_M, axis=1)
    for i in (int(k) for k in np.flatnonzero(near_robot)):
        depth = max(penetration(robot, s) for s in solids[i])
        if depth > OVERLAP_TOLERANCE_M:
            raise InvalidSceneError(
                f"objects[{i}].pose.position",
                f"{spec.objects[i].name!r} starts inside the robot's body (a "
                f"{' x '.join(f'{2 * h:g}' for h in ROBOT_BODY_HALF_EXTENTS_M)} m box about the pelvis), {depth:.3f} m deep",
            )
    # Pairs whose axis-aligned boxes overlap (vectorized), then the exact test on their primitives.
    overlap = np.min(np.minimum(upper[:, None], upper[None]) - np.maximum(lower[:, None], lower[None]), axis=2)
    compared = overlap > OVERLAP_TOLERANCE_M
    if not movable_pairs:
        movable = np.array([obj.movable for obj in spec.objects])
        compared &= ~(movable[:, None] & movable[None])
    candidates = np.argwhere(np.triu(compared, k=1))
    for j, i in sorted((int(b), int(a)) for a, b in candidates):  # the later object j names the overlap
        depth = max(penetration(p, q) for p in solids[i] for q in solids[j])
        if depth > OVERLAP_TOLERANCE_M:
            raise InvalidSceneError(
                f"objects[{j}].pose.position",
                f"{spec.objects[j].name!r} starts inside {spec.objects[i].name!r}, {depth:.3f} m deep "
                f"(resting on it is fine; at most {OVERLAP_TOLERANCE_M:g} m)",
            )
