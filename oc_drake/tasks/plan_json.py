"""The plan JSON a VLM emits (the paper's appendix schema), validated into a `Task` against a scene.

A VLM looks at a top-down image of the scene, reads an instruction and returns object-level
subgoals: which object, which skill (``pick_place``, ``push``, ``kick``) and where it goes. This
module checks such a plan field by field against the scene (the object must be a movable object
of the scene, the skill must suit its kind, the target must lie on the floor and outside the
static props...) and turns it into a `Task` whose stages name CF-Gen's meta-skills.

Two optional fields of ``target`` extend the paper's schema: ``radius`` (the success tolerance,
m) and ``support`` (the scene object to place the object on). `plan_schema.json` is the JSON
Schema of the format; `prompt_template.txt` is the paper's prompt followed by that schema.

Every mistake raises `InvalidTaskError` whose ``path`` is the JSON path of the offending field
(``subgoals[2].target.position_xy``; top-level keys are plain: ``task_type``, ``subgoals``) and
whose reason names the value. No input, however malformed, raises anything else. A plan holds
at most `MAX_SUBGOALS` subgoals; a plan file at most `oc_drake.validation.MAX_INPUT_BYTES`
bytes (1 MB), refused unread when larger. The checks take time linear in the number of
subgoals (the same-pose check hashes targets into a grid) times the number of static props.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from oc_drake import validation as check
from oc_drake.errors import InvalidTaskError
from oc_drake.models.scene import ObjectSpec, SceneSpec
from oc_drake.tasks.task import (
    DEFAULT_POSE_TOLERANCE,
    DEFAULT_REGION_RADIUS,
    FLOOR_HALF_EXTENT,
    JSON_SKILLS,
    SKILL_FOR_KIND,
    TASK_TYPES,
    Stage,
    Target,
    Task,
)

SCHEMA_PATH = Path(__file__).parent / "plan_schema.json"
"""The JSON Schema (draft 2020-12) of the plan format, extensions included."""
PROMPT_PATH = Path(__file__).parent / "prompt_template.txt"
"""The prompt to send a VLM with the image and the instruction: the paper's template and the schema."""

TARGET_TYPES: tuple[str, ...] = ("region", "pose")
"""The values of ``target.type``."""
SAME_POSE_DISTANCE = 0.05
"""Two targets closer than this in x, y (and on the same support) send two objects to one pose, m."""
MAX_SUBGOALS = 200
"""A plan holds at most this many subgoals (a generated layout has one per box, up to 171)."""
FOOTPRINT_KINDS: tuple[str, ...] = ("table", "shelf", "wall")
"""Static props whose footprint no target may lie in unless it is the target's ``support``.

Baskets are left out: they are receptacles, and a target inside one means "in the basket".
"""

_TOP_KEYS = ("task_type", "subgoals")
_SUBGOAL_KEYS = ("object_id", "visual_attributes", "skill", "target")
_VISUAL_KEYS = ("shape", "color")
_TARGET_KEYS = ("type", "position_xy", "yaw", "semantic_label", "matching_constraint", "radius", "support")
_DEFAULT_RADIUS = {"region": DEFAULT_REGION_RADIUS, "pose": DEFAULT_POSE_TOLERANCE}
_SHAPE_FOR_KIND = {"box": "box", "suitcase": "suitcase", "ball": "sphere"}


def _json_skill_for_meta_skill() -> dict[str, str]:
    inverse: dict[str, str] = {}
    for (json_skill, _kind), meta in SKILL_FOR_KIND.items():
        if inverse.setdefault(meta, json_skill) != json_skill:
            raise RuntimeError(f"meta-skill {meta!r} is reached from two JSON skills")  # a bug in SKILL_FOR_KIND
    return inverse


JSON_SKILL_FOR_META_SKILL: dict[str, str] = _json_skill_for_meta_skill()
"""The inverse of `SKILL_FOR_KIND`: the JSON skill of each meta-skill (``carry-box`` -> ``pick_place``...)."""


# ----------------------------------------------------------------------------------------------
# Field checks


def _mapping(value: Any, where: str, allowed: tuple[str, ...], what: str, *, prefix: str | None = None) -> Mapping[Any, Any]:
    return check.mapping(value, where, allowed, InvalidTaskError, what=what, prefix=prefix)


def _required(d: Mapping[Any, Any], key: str, where: str) -> Any:
    return check.required(d, key, where, InvalidTaskError)


def _string(value: Any, where: str, *, optional: bool = False) -> str | None:
    return check.string(value, where, InvalidTaskError, optional=optional)


def _choice(value: Any, where: str, choices: tuple[str, ...], what: str) -> str:
    return check.choice(value, where, choices, what, InvalidTaskError)


def _number(value: Any, where: str, *, positive: bool = False) -> float:
    return check.number(value, where, InvalidTaskError, positive=positive)


def _position(value: Any, where: str) -> tuple[float, float]:
    x, y = check.vector(value, where, 2, InvalidTaskError, what="a list of 2 numbers [x, y]")
    for axis, v in (("x", x), ("y", y)):
        if abs(v) > FLOOR_HALF_EXTENT:
            raise InvalidTaskError(
                where, f"{axis} = {v:g} m of [{x:g}, {y:g}] is outside the floor (|x|, |y| <= {FLOOR_HALF_EXTENT:g} m)"
            )
    return x, y


def _scene_object(scene: SceneSpec, name: str) -> ObjectSpec | None:
    for obj in scene.objects:
        if obj.name == name:
            return obj
    return None


def _movable_names(scene: SceneSpec) -> str:
    return ", ".join(o.name for o in scene.movable_objects) or "none"


def _kinds_phrase(kinds: Sequence[str]) -> str:
    return " or ".join(f"a {k}" for k in kinds)


# ----------------------------------------------------------------------------------------------
# Footprints of static props


def _footprint(obj: ObjectSpec) -> np.ndarray:
    """The counter-clockwise convex hull (k, 2) of the prop's bounding box projected onto the floor."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
    corners = (signs * np.asarray(obj.half_extents)) @ obj.pose.rotation.T + np.asarray(obj.pose.position)
    points = sorted({(float(x), float(y)) for x, y in corners[:, :2]})

    def cross(o: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple[float, float]] = []
    upper: list[tuple[float, float]] = []
    for p in points:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(points):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1], dtype=np.float64)


def _inside(hull: np.ndarray, xy: tuple[float, float]) -> bool:
    """Whether ``xy`` lies strictly inside the convex polygon ``hull`` (a degenerate hull has no inside)."""
    if len(hull) < 3:
        return False
    edges = np.roll(hull, -1, axis=0) - hull
    to_point = np.asarray(xy) - hull
    return bool(np.all(edges[:, 0] * to_point[:, 1] - edges[:, 1] * to_point[:, 0] > 1e-12))


# ----------------------------------------------------------------------------------------------
# Parsing


def _target(value: Any, where: str, obj: ObjectSpec, scene: SceneSpec) -> tuple[Target, str | None]:
    d = _mapping(value, where, _TARGET_KEYS, "a target object with type and position_xy")
    kind = _choice(_required(d, "type", where), f"{where}.type", TARGET_TYPES, "target type")
    xy = _position(_required(d, "position_xy", where), f"{where}.position_xy")
    yaw_raw = d.get("yaw")
    yaw = None if yaw_raw is None else _number(yaw_raw, f"{where}.yaw")
    radius_raw = d.get("radius")
    radius = _DEFAULT_RADIUS[kind] if radius_raw is None else _number(radius_raw, f"{where}.radius", positive=True)
    label = _string(d.get("semantic_label"), f"{where}.semantic_label", optional=True)
    constraint = _string(d.get("matching_constraint"), f"{where}.matching_constraint", optional=True)
    support = _string(d.get("support"), f"{where}.support", optional=True)
    if support is not None:
        if support == obj.name:
            raise InvalidTaskError(f"{where}.support", f"{support!r} is the object itself; an object cannot be placed on itself")
        if _scene_object(scene, support) is None:
            raise InvalidTaskError(
                f"{where}.support",
                f"unknown object {support!r} (scene objects: {', '.join(o.name for o in scene.objects) or 'none'})",
            )
    target = Target(
        type=kind,
        position_xy=(float(xy[0]), float(xy[1])),
        yaw=yaw,
        radius=radius,
        semantic_label=label,
        matching_constraint=constraint,
    )
    return target, support


def _check_footprints(
    xy: tuple[float, float], support: str | None, scene: SceneSpec, hulls: Sequence[tuple[ObjectSpec, np.ndarray]], where: str
) -> None:
    if support is not None and (sup := _scene_object(scene, support)) is not None and sup.movable:
        return  # stacked on a movable object, which may itself rest on a prop
    for prop, hull in hulls:
        if prop.name != support and _inside(hull, xy):
            raise InvalidTaskError(
                where,
                f"[{xy[0]:g}, {xy[1]:g}] lies inside the footprint of the {prop.kind} {prop.name!r}"
                + (f" (set support: {prop.name!r} to place the object on it)" if prop.kind != "wall" else ""),
            )


def _subgoal(value: Any, where: str, scene: SceneSpec) -> Stage:
    d = _mapping(value, where, _SUBGOAL_KEYS, "a subgoal object with object_id, skill and target")
    object_id = _required(d, "object_id", where)
    if not isinstance(object_id, str):
        raise InvalidTaskError(f"{where}.object_id", f"expected an object name, got {check.show(object_id)}")
    obj = _scene_object(scene, object_id)
    if obj is None:
        raise InvalidTaskError(f"{where}.object_id", f"unknown object {object_id!r} (movable objects: {_movable_names(scene)})")
    if not obj.movable:
        raise InvalidTaskError(
            f"{where}.object_id", f"{object_id!r} is a {obj.kind}, a static prop (movable objects: {_movable_names(scene)})"
        )
    visual_raw = d.get("visual_attributes")
    if visual_raw is not None:
        visual = _mapping(visual_raw, f"{where}.visual_attributes", _VISUAL_KEYS, "an object with optional shape and color")
        for key in _VISUAL_KEYS:
            _string(visual.get(key), f"{where}.visual_attributes.{key}", optional=True)
    skill = _choice(_required(d, "skill", where), f"{where}.skill", JSON_SKILLS, "skill")
    meta = SKILL_FOR_KIND.get((skill, obj.kind))
    if meta is None:
        kinds = [k for (s, k) in SKILL_FOR_KIND if s == skill]
        raise InvalidTaskError(f"{where}.skill", f"{skill} needs {_kinds_phrase(kinds)}; {object_id!r} is a {obj.kind}")
    target, support = _target(_required(d, "target", where), f"{where}.target", obj, scene)
    return Stage(object=object_id, skill=meta, target=target, support=support)


def parse_plan(data: Any, scene: SceneSpec, *, name: str = "plan-file") -> Task:
    """Validate a decoded plan JSON against ``scene`` and turn it into a `Task`.

    Args:
        data: the plan as `json.loads` gives it: ``{"task_type": ..., "subgoals": [...]}``.
        scene: the scene the plan acts in; ``object_id`` and ``support`` name its objects.
        name: the task's name.

    Returns:
        The task: one stage per subgoal, in order, each with the meta-skill that
        `SKILL_FOR_KIND` gives for the subgoal's skill and the object's kind, and the target's
        ``radius`` defaulting to `DEFAULT_REGION_RADIUS` (regions) or `DEFAULT_POSE_TOLERANCE` (poses).

    Raises:
        InvalidTaskError: on any mistake, with the JSON path of the offending field
            (``subgoals[1].target.position_xy``) and a reason naming its value. Nothing else is raised.
    """
    d = _mapping(data, "plan", _TOP_KEYS, "a JSON object with task_type and subgoals", prefix="")
    task_type = _choice(_required(d, "task_type", ""), "task_type", TASK_TYPES, "task type")
    subgoals = check.sequence(_required(d, "subgoals", ""), "subgoals", InvalidTaskError, what="a list of subgoals")
    if not subgoals:
        raise InvalidTaskError("subgoals", "must hold at least one subgoal, got []")
    if len(subgoals) > MAX_SUBGOALS:
        raise InvalidTaskError("subgoals", f"holds {len(subgoals)} subgoals, more than the {MAX_SUBGOALS} a plan may hold")
    hulls = [(prop, _footprint(prop)) for prop in scene.objects if prop.kind in FOOTPRINT_KINDS]
    targets = _TargetGrid(SAME_POSE_DISTANCE)
    stages: list[Stage] = []
    for i, raw in enumerate(subgoals):
        where = f"subgoals[{i}]"
        stage = _subgoal(raw, where, scene)
        xy = (float(stage.target.position_xy[0]), float(stage.target.position_xy[1]))
        _check_footprints(xy, stage.support, scene, hulls, f"{where}.target.position_xy")
        clash = targets.first_clash(xy, stage.object, stage.support)
        if clash is not None:
            raise InvalidTaskError(
                f"{where}.target.position_xy",
                f"two objects sent to the same pose: [{xy[0]:g}, {xy[1]:g}] for {stage.object!r} is within "
                f"{SAME_POSE_DISTANCE:g} m of subgoals[{clash}]'s target for {stages[clash].object!r}",
            )
        targets.add(i, xy, stage.object, stage.support)
        stages.append(stage)
    return Task(name=name, task_type=task_type, stages=tuple(stages))


class _TargetGrid:
    """The targets so far, hashed into square cells of half the same-pose distance.

    Two targets closer than ``distance`` lie at most two cells apart in x and in y, so a new
    target is compared only with those in the 5 x 5 cells around its own: the check of a whole
    plan takes time linear in its subgoals (the same target repeated lands in one entry).
    """

    def __init__(self, distance: float) -> None:
        self.distance = distance
        self.cell = distance / 2
        # (support, cell x, cell y) -> {(x, y, object): the first subgoal index with that target}
        self.cells: defaultdict[tuple[str | None, int, int], dict[tuple[float, float, str], int]] = defaultdict(dict)

    def _key(self, xy: tuple[float, float]) -> tuple[int, int]:
        return math.floor(xy[0] / self.cell), math.floor(xy[1] / self.cell)

    def add(self, index: int, xy: tuple[float, float], obj: str, support: str | None) -> None:
        """Record subgoal ``index``'s target (kept once per place and object: the first index)."""
        cx, cy = self._key(xy)
        self.cells[(support, cx, cy)].setdefault((xy[0], xy[1], obj), index)

    def first_clash(self, xy: tuple[float, float], obj: str, support: str | None) -> int | None:
        """The first earlier subgoal sending another object to within ``distance`` of ``xy`` on ``support``."""
        cx, cy = self._key(xy)
        best: int | None = None
        for dx in range(-2, 3):
            for dy in range(-2, 3):
                for (x, y, other), j in self.cells.get((support, cx + dx, cy + dy), {}).items():
                    if other != obj and math.dist(xy, (x, y)) < self.distance and (best is None or j < best):
                        best = j
        return best


def load_plan_file(path: str | Path, scene: SceneSpec, *, name: str = "plan-file") -> Task:
    """Read a plan JSON file and `parse_plan` it.

    Args:
        path: the file.
        scene: the scene the plan acts in.
        name: the task's name.

    Returns:
        The validated task.

    Raises:
        InvalidTaskError: with path ``plan`` when the file cannot be read (missing, a folder, a
            pipe, over `oc_drake.validation.MAX_INPUT_BYTES` bytes, not UTF-8) or is not JSON
            (``not valid JSON at line L column C``), else as `parse_plan`.
    """
    path = Path(path)
    text = check.read_text_file(path, "plan", InvalidTaskError)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise InvalidTaskError("plan", f"not valid JSON at line {e.lineno} column {e.colno}") from e
    except RecursionError as e:
        raise InvalidTaskError("plan", f"{str(path)!r} is nested too deeply to read") from e
    except ValueError as e:  # e.g. an integer literal beyond Python's digit limit
        reason = str(e) if len(str(e)) <= 60 else str(e)[:57] + "..."
        raise InvalidTaskError("plan", f"{str(path)!r} is not readable JSON: {reason}") from e
    return parse_plan(data, scene, name=name)


def task_to_plan_json(task: Task, scene: SceneSpec) -> dict[str, Any]:
    """The plan JSON of a task, so that ``parse_plan(task_to_plan_json(t, s), s)`` equals ``t``.

    Meta-skills map back to JSON skills (``carry-box`` and ``relocate-ball`` to ``pick_place``,
    ``push-suitcase`` to ``push``, ``kick-ball`` to ``kick``); ``radius`` is written only where it
    differs from its type's default, ``visual_attributes.shape`` from the object's kind.

    Args:
        task: the task (its name is not part of the JSON).
        scene: the scene whose objects the stages name.

    Returns:
        Plain data for `json.dumps`.

    Raises:
        InvalidTaskError: when a stage's meta-skill has no JSON skill (``slide-box``) or its object is not in the scene.
    """
    subgoals: list[dict[str, Any]] = []
    for i, stage in enumerate(task.stages):
        skill = JSON_SKILL_FOR_META_SKILL.get(stage.skill)
        if skill is None:
            raise InvalidTaskError(
                f"stages[{i}].skill",
                f"meta-skill {stage.skill!r} has no plan JSON skill (known: {', '.join(JSON_SKILL_FOR_META_SKILL)})",
            )
        obj = _scene_object(scene, stage.object)
        if obj is None:
            raise InvalidTaskError(f"stages[{i}].object", f"unknown object {stage.object!r}")
        t = stage.target
        target: dict[str, Any] = {
            "type": t.type,
            "position_xy": [float(t.position_xy[0]), float(t.position_xy[1])],
            "yaw": None if t.yaw is None else float(t.yaw),
        }
        if t.semantic_label is not None:
            target["semantic_label"] = t.semantic_label
        if t.matching_constraint is not None:
            target["matching_constraint"] = t.matching_constraint
        if t.radius != _DEFAULT_RADIUS.get(t.type):
            target["radius"] = float(t.radius)
        if stage.support is not None:
            target["support"] = stage.support
        subgoal: dict[str, Any] = {"object_id": stage.object}
        if obj.kind in _SHAPE_FOR_KIND:
            subgoal["visual_attributes"] = {"shape": _SHAPE_FOR_KIND[obj.kind]}
        subgoal["skill"] = skill
        subgoal["target"] = target
        subgoals.append(subgoal)
    return {"task_type": task.task_type, "subgoals": subgoals}


def load_schema() -> dict[str, Any]:
    """The plan format's JSON Schema (`SCHEMA_PATH`), decoded."""
    schema: dict[str, Any] = json.loads(SCHEMA_PATH.read_text(encoding="utf-8"))
    return schema
