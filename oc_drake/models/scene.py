"""`SceneSpec`: the one description of a scene that builds both simulators.

A scene is the G1's initial pose and joint positions, the objects (movable boxes,
suitcases and balls, static tables, shelves, baskets and walls) with their sizes, masses,
frictions and poses, and the floor. It loads from YAML (see ``oc_drake/models/scenes/``)
and is validated as it loads: every mistake raises `InvalidSceneError` naming the field
and the value, and nothing else escapes, however malformed the file. After the fields, the
whole scene must be physically plausible (`oc_drake.models.plausibility`: sizes, masses,
frictions and positions within bounds, no object inside the robot or another object).

YAML is read with PyYAML and checked here, field by field, rather than with Drake's
``yaml_load_typed``: that keeps the error messages in the project's ``field: reason`` form
and keeps the spec importable without pydrake (the training env reads it too). The file is
refused unread when it is larger than `oc_drake.validation.MAX_INPUT_BYTES` (1 MB) or no
regular file, and refused when its YAML expands (through aliases) to more than
`MAX_YAML_VALUES` values or nests deeper than `MAX_YAML_DEPTH`. `SceneLoader` reads ``1e9``
(no dot, or no exponent sign) as a number, as YAML 1.2 does, where PyYAML's YAML 1.1 reads
a string.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from oc_drake import validation as check
from oc_drake.errors import InvalidSceneError
from oc_drake.models import g1
from oc_drake.models.objects import (
    DEFAULT_FRICTION,
    MOVABLE_KINDS,
    OBJECT_KINDS,
    SIZE_LENGTH,
    half_extents,
)
from oc_drake.models.plausibility import MAX_OBJECTS, check_plausible
from oc_drake.spatial import quat_to_rotation, yaw_quaternion

SCENES_DIR = Path(__file__).parent / "scenes"
"""The example scene files shipped with the package."""
MAX_YAML_VALUES = 100_000
"""A scene file's YAML may expand to at most this many values (a 200-object scene is about 5000)."""
MAX_YAML_DEPTH = 16
"""A scene file's YAML may nest at most this deep (a scene nests 5 deep: objects, an object, pose, position)."""


class SceneLoader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):  # type: ignore[misc]
    """PyYAML's safe loader (the C one, libyaml, where installed) that also reads ``1e9`` as a float.

    PyYAML resolves scalars by the YAML 1.1 rules, under which a float has a dot and an
    exponent has a sign: ``1e9``, ``1E-3`` and ``1.0e9`` would be strings. This loader adds
    the YAML 1.2 form (an optional dot, an optional exponent sign) as a float.
    """


SceneLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


@dataclass(frozen=True)
class Pose:
    """A rigid pose in the world.

    Attributes:
        position: (x, y, z) in m.
        quaternion: (w, x, y, z), unit.
    """

    position: tuple[float, float, float]
    quaternion: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) rotation matrix."""
        return quat_to_rotation(np.array(self.quaternion))


@dataclass(frozen=True)
class RobotSpec:
    """The G1's initial state: upright, both feet on the floor.

    Attributes:
        position: (x, y) of the pelvis in m.
        yaw: heading of the pelvis in rad.
        base_height: pelvis height in m; ``None`` puts the soles on the floor.
        nominal_pose: a name in `g1.NOMINAL_POSES`, the posture the joints start in.
        joint_positions: overrides by joint name (with or without ``_joint``), rad.
    """

    position: tuple[float, float] = (0.0, 0.0)
    yaw: float = 0.0
    base_height: float | None = None
    nominal_pose: str = g1.DEFAULT_POSE
    joint_positions: Mapping[str, float] = field(default_factory=dict)

    def joint_vector(self) -> np.ndarray:
        """(29,) initial joint positions, canonical order, rad."""
        q = g1.NOMINAL_POSES[self.nominal_pose].copy()
        for name, value in self.joint_positions.items():
            q[g1.JOINT_INDEX[_joint_name(name)]] = value
        return q

    def base_pose(self) -> Pose:
        """The initial pelvis pose (feet on the floor when ``base_height`` is ``None``)."""
        from oc_drake.kinematics import standing_base_height

        z = self.base_height if self.base_height is not None else standing_base_height(self.joint_vector())
        quat = yaw_quaternion(self.yaw)
        return Pose((self.position[0], self.position[1], z), tuple(float(v) for v in quat))  # type: ignore[arg-type]


@dataclass(frozen=True)
class ObjectSpec:
    """One object.

    Attributes:
        name: unique in the scene; the object id of plans and logs.
        kind: one of `OBJECT_KINDS`.
        size: boxes and props (x, y, z) full extents, ball (radius,); m.
        pose: pose of the bounding-box centre.
        mass: kg (movable kinds only).
        friction: Coulomb friction coefficient (static and dynamic).
        color: (r, g, b, a) in [0, 1], or ``None`` for the kind's default.
    """

    name: str
    kind: str
    size: tuple[float, ...]
    pose: Pose
    mass: float = 1.0
    friction: float | None = None
    color: tuple[float, float, float, float] | None = None

    @property
    def movable(self) -> bool:
        """Whether the object is a free body (box, suitcase, ball) rather than a static prop."""
        return self.kind in MOVABLE_KINDS

    @property
    def mu(self) -> float:
        """The friction coefficient in force (the kind's default when none was given)."""
        return self.friction if self.friction is not None else DEFAULT_FRICTION[self.kind]

    @property
    def half_extents(self) -> tuple[float, float, float]:
        """Half extents of the bounding box in the object frame, m."""
        return half_extents(self.kind, self.size)


@dataclass(frozen=True)
class FloorSpec:
    """The floor: the plane z = 0.

    Attributes:
        friction: Coulomb friction coefficient.
    """

    friction: float = 0.8


@dataclass(frozen=True)
class SceneSpec:
    """A whole scene: robot, objects, floor."""

    robot: RobotSpec = field(default_factory=RobotSpec)
    objects: tuple[ObjectSpec, ...] = ()
    floor: FloorSpec = field(default_factory=FloorSpec)
    name: str = "scene"

    def object(self, name: str) -> ObjectSpec:
        """The object called ``name``; `KeyError` if there is none."""
        for obj in self.objects:
            if obj.name == name:
                return obj
        raise KeyError(name)

    @property
    def movable_objects(self) -> tuple[ObjectSpec, ...]:
        """The free bodies, in scene order."""
        return tuple(o for o in self.objects if o.movable)

    def to_dict(self) -> dict[str, Any]:
        """Plain data that `scene_from_dict` reads back (for writing the resolved scene next to a run)."""
        d = asdict(self)
        d["robot"]["joint_positions"] = dict(self.robot.joint_positions)
        d["objects"] = [{k: v for k, v in o.items() if v is not None} for o in d["objects"]]
        return d

    def with_objects(self, objects: tuple[ObjectSpec, ...]) -> SceneSpec:
        """A copy with other objects (validated)."""
        return validate_scene(replace(self, objects=objects))


# ----------------------------------------------------------------------------------------------
# Validation and loading


def _joint_name(name: str) -> str:
    return name if name.endswith("_joint") else f"{name}_joint"


def _number(value: Any, where: str, *, positive: bool = False, nonnegative: bool = False) -> float:
    return check.number(value, where, InvalidSceneError, positive=positive, nonnegative=nonnegative)


def _vector(value: Any, where: str, length: int, *, positive: bool = False, nonnegative: bool = False) -> tuple[float, ...]:
    return check.vector(value, where, length, InvalidSceneError, positive=positive, nonnegative=nonnegative)


def _mapping(value: Any, where: str, allowed: tuple[str, ...] | None) -> Mapping[Any, Any]:
    return check.mapping(value, where, allowed, InvalidSceneError, optional=True)


def _pose(value: Any, where: str) -> Pose:
    d = _mapping(value, where, ("position", "quaternion"))
    position = _vector(check.required(d, "position", where, InvalidSceneError), f"{where}.position", 3)
    quaternion = _vector(d.get("quaternion", [1.0, 0.0, 0.0, 0.0]), f"{where}.quaternion", 4)
    norm = math.sqrt(sum(v * v for v in quaternion))
    if abs(norm - 1.0) > 1e-3:
        raise InvalidSceneError(
            f"{where}.quaternion", f"must be a unit quaternion (w, x, y, z), got {list(quaternion)} with norm {norm:.6g}"
        )
    return Pose(position, tuple(v / norm for v in quaternion))  # type: ignore[arg-type]


def _robot(value: Any, where: str) -> RobotSpec:
    d = _mapping(value, where, ("position", "yaw", "base_height", "nominal_pose", "joint_positions"))
    nominal = check.choice(
        d.get("nominal_pose", g1.DEFAULT_POSE), f"{where}.nominal_pose", tuple(g1.NOMINAL_POSES), "pose", InvalidSceneError
    )
    joints = _mapping(d.get("joint_positions"), f"{where}.joint_positions", None)
    lower, upper = g1.joint_limits()
    checked: dict[str, float] = {}
    for name, q in joints.items():
        field_path = check.child(f"{where}.joint_positions", name)
        full = _joint_name(name) if isinstance(name, str) else ""
        if full not in g1.JOINT_INDEX:
            raise InvalidSceneError(field_path, f"unknown joint name {check.show(name)}")
        v = _number(q, field_path)
        i = g1.JOINT_INDEX[full]
        if not lower[i] <= v <= upper[i]:
            raise InvalidSceneError(field_path, f"{v} is outside the joint limits [{lower[i]}, {upper[i]}]")
        checked[full] = v
    height = d.get("base_height")
    return RobotSpec(
        position=_vector(d.get("position", [0.0, 0.0]), f"{where}.position", 2),  # type: ignore[arg-type]
        yaw=_number(d.get("yaw", 0.0), f"{where}.yaw"),
        base_height=None if height is None else _number(height, f"{where}.base_height", positive=True),
        nominal_pose=nominal,
        joint_positions=checked,
    )


def _object(value: Any, where: str) -> ObjectSpec:
    d = _mapping(value, where, ("name", "kind", "size", "pose", "mass", "friction", "color"))
    for key in ("name", "kind", "size", "pose"):
        check.required(d, key, where, InvalidSceneError)
    name = check.name(d["name"], f"{where}.name", InvalidSceneError)
    kind = check.choice(d["kind"], f"{where}.kind", OBJECT_KINDS, "object kind", InvalidSceneError)
    size = _vector(d["size"], f"{where}.size", SIZE_LENGTH[kind], positive=True)
    mass = _number(d.get("mass", 1.0), f"{where}.mass", positive=True)
    friction = d.get("friction")
    color = d.get("color")
    return ObjectSpec(
        name=name,
        kind=kind,
        size=size,
        pose=_pose(d["pose"], f"{where}.pose"),
        mass=mass,
        friction=None if friction is None else _number(friction, f"{where}.friction", nonnegative=True),
        color=None if color is None else _color(color, f"{where}.color"),  # type: ignore[arg-type]
    )


def _color(value: Any, where: str) -> tuple[float, ...]:
    rgba = _vector(value, where, 4, nonnegative=True)
    if any(v > 1 for v in rgba):
        raise InvalidSceneError(where, f"components must lie in [0, 1], got {list(rgba)}")
    return rgba


def scene_from_dict(data: Any, *, name: str = "scene") -> SceneSpec:
    """Build and validate a `SceneSpec` from plain data (as YAML gives it)."""
    d = check.mapping(data, "scene", ("name", "robot", "objects", "floor"), InvalidSceneError, prefix="", optional=True)
    objects_raw = check.sequence(d.get("objects") or [], "objects", InvalidSceneError)
    if len(objects_raw) > MAX_OBJECTS:
        raise InvalidSceneError("objects", f"holds {len(objects_raw)} objects, more than the {MAX_OBJECTS} a scene may hold")
    floor = _mapping(d.get("floor"), "floor", ("friction",))
    spec = SceneSpec(
        robot=_robot(d.get("robot"), "robot"),
        objects=tuple(_object(o, f"objects[{i}]") for i, o in enumerate(objects_raw)),
        floor=FloorSpec(_number(floor.get("friction", 0.8), "floor.friction", nonnegative=True)),
        name=check.name(d["name"], "name", InvalidSceneError) if "name" in d else name,
    )
    return validate_scene(spec)


def validate_scene(spec: SceneSpec) -> SceneSpec:
    """Check what spans fields and physical plausibility; returns ``spec``.

    Unique names, nothing under the floor, then `oc_drake.models.plausibility.check_plausible`
    (sizes, masses, frictions and positions within bounds; no object inside the robot or another object).

    Raises:
        InvalidSceneError: naming the field and the value.
    """
    seen: set[str] = set()
    for i, obj in enumerate(spec.objects):
        if obj.name in seen:
            raise InvalidSceneError(f"objects[{i}].name", f"duplicate object name {obj.name!r}")
        seen.add(obj.name)
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * obj.half_extents
        lowest = (
            float(np.min(corners @ obj.pose.rotation.T[:, 2]) + obj.pose.position[2])
            if obj.kind != "ball"
            else obj.pose.position[2] - obj.size[0]
        )
        if lowest < -1e-3:
            raise InvalidSceneError(f"objects[{i}].pose.position", f"the object reaches {lowest:.3f} m, below the floor")
    check_plausible(spec)
    return spec


def parse_scene_yaml(text: str, *, name: str = "scene", source: str = "the scene") -> SceneSpec:
    """Parse scene YAML text with `SceneLoader` and validate it (`scene_from_dict`).

    Args:
        text: the YAML.
        name: the scene's name when the YAML gives none.
        source: how messages name the text (a file's path, quoted).

    Raises:
        InvalidSceneError: ``scene: ... is not valid YAML at line L`` (or cannot be read as YAML:
            a 5000-digit integer, a date that does not exist), over `MAX_YAML_VALUES` or
            `MAX_YAML_DEPTH`, or any field mistake. Nothing else is raised.
    """
    try:
        data = yaml.load(text, Loader=SceneLoader)  # noqa: S506 - SceneLoader is a SafeLoader
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise InvalidSceneError("scene", f"{source} is not valid YAML{where}") from None
    except (ValueError, TypeError, OverflowError, RecursionError) as e:  # a value PyYAML's constructors cannot build
        reason = str(e) if len(str(e)) <= 60 else str(e)[:57] + "..."
        raise InvalidSceneError("scene", f"{source} holds a value YAML cannot read ({reason})") from None
    check.bounded_data(data, "scene", InvalidSceneError, max_values=MAX_YAML_VALUES, max_depth=MAX_YAML_DEPTH, subject=source)
    return scene_from_dict(data, name=name)


def load_scene(path: str | Path) -> SceneSpec:
    """Read a scene YAML file; `InvalidSceneError` on any mistake (a missing file included).

    The file must be a regular file of at most `oc_drake.validation.MAX_INPUT_BYTES` bytes of
    UTF-8 text (checked before it is parsed), then as `parse_scene_yaml`.
    """
    path = Path(path)
    text = check.read_text_file(path, "scene", InvalidSceneError)
    return parse_scene_yaml(text, name=path.stem, source=repr(str(path)))


def default_scene() -> SceneSpec:
    """The embedded default: the G1 at the origin facing +x, a 0.3 m, 2 kg box on the floor 0.8 m ahead."""
    return load_scene(SCENES_DIR / "default.yaml")
