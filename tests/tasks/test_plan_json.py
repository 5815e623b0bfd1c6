"""The plan JSON a VLM emits: parsing, validation against a scene, the inverse, the shipped schema and prompt."""

from __future__ import annotations

import copy
import json
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from oc_drake.errors import InvalidTaskError
from oc_drake.models.scene import scene_from_dict
from oc_drake.tasks.plan_json import (
    PROMPT_PATH,
    SCHEMA_PATH,
    load_plan_file,
    load_schema,
    parse_plan,
    task_to_plan_json,
)
from oc_drake.tasks.task import (
    DEFAULT_POSE_TOLERANCE,
    DEFAULT_REGION_RADIUS,
    JSON_SKILLS,
    TASK_TYPES,
    Stage,
    Target,
    Task,
)

_Q45 = [math.cos(math.pi / 8), 0.0, 0.0, math.sin(math.pi / 8)]  # 45 deg about z

SCENE = scene_from_dict(
    {
        "name": "plan-test",
        "objects": [
            {
                "name": "red_box",
                "kind": "box",
                "size": [0.3, 0.3, 0.3],
                "pose": {"position": [0.6, 0.5, 0.15]},
                "color": [0.9, 0.1, 0.1, 1.0],
            },
            {
                "name": "blue_box",
                "kind": "box",
                "size": [0.3, 0.3, 0.3],
                "pose": {"position": [0.6, -0.5, 0.15]},
                "color": [0.1, 0.1, 0.9, 1.0],
            },
            {"name": "ball", "kind": "ball", "size": [0.11], "mass": 0.45, "pose": {"position": [1.0, 0.0, 0.11]}},
            {"name": "suitcase", "kind": "suitcase", "size": [0.4, 0.25, 0.6], "pose": {"position": [-0.8, 0.8, 0.3]}},
            {"name": "wall", "kind": "wall", "size": [0.1, 3.0, 1.0], "pose": {"position": [3.0, 0.0, 0.5]}},
            {"name": "table", "kind": "table", "size": [0.6, 0.8, 0.6], "pose": {"position": [1.5, -2.0, 0.3]}},
            {
                "name": "turned_table",
                "kind": "table",
                "size": [1.0, 0.2, 0.6],
                "pose": {"position": [-2.0, -2.0, 0.3], "quaternion": _Q45},
            },
            {"name": "basket", "kind": "basket", "size": [0.5, 0.5, 0.3], "pose": {"position": [-1.5, 1.5, 0.15]}},
        ],
    }
)

VALID: dict[str, Any] = {
    "task_type": "spatial_rearrangement",
    "subgoals": [
        {
            "object_id": "red_box",
            "visual_attributes": {"shape": "box", "color": "chartreuse"},
            "skill": "pick_place",
            "target": {
                "type": "pose",
                "position_xy": [1.0, 1.0],
                "yaw": 0.5,
                "semantic_label": "letter O",
                "matching_constraint": "same color",
            },
        },
        {"object_id": "ball", "skill": "kick", "target": {"type": "region", "position_xy": [2.0, -0.5]}},
        {"object_id": "suitcase", "skill": "push", "target": {"type": "region", "position_xy": [-1.0, 1.0], "radius": 0.5}},
        {
            "object_id": "blue_box",
            "skill": "pick_place",
            "target": {"type": "pose", "position_xy": [1.5, -2.0], "yaw": None, "support": "table"},
        },
    ],
}

DELETE = object()


def _with(path: tuple[Any, ...], value: Any, base: Any = None) -> Any:
    """A deep copy of ``base`` (default VALID) with the node at ``path`` replaced (or deleted with DELETE)."""
    data = copy.deepcopy(VALID if base is None else base)
    if not path:
        return value
    node = data
    for key in path[:-1]:
        node = node[key]
    if value is DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return data


def _tasks_equal(a: Task, b: Task) -> bool:
    # Target holds a numpy array, so dataclass == on Task raises rather than compare; compare field by field.
    if (a.name, a.task_type, len(a.stages)) != (b.name, b.task_type, len(b.stages)):
        return False
    for sa, sb in zip(a.stages, b.stages, strict=True):
        ta, tb = sa.target, sb.target
        if (sa.object, sa.skill, sa.support) != (sb.object, sb.skill, sb.support):
            return False
        if (ta.type, ta.yaw, ta.radius, ta.semantic_label, ta.matching_constraint) != (
            tb.type,
            tb.yaw,
            tb.radius,
            tb.semantic_label,
            tb.matching_constraint,
        ):
            return False
        if not np.array_equal(ta.position_xy, tb.position_xy):
            return False
    return True


# ----------------------------------------------------------------------------------------------
# A valid plan


def test_valid_plan_parses_into_the_task():
    task = parse_plan(VALID, SCENE, name="heart")
    assert task.name == "heart" and task.task_type == "spatial_rearrangement" and len(task.stages) == 4
    s0, s1, s2, s3 = task.stages
    assert (s0.object, s0.skill, s0.support) == ("red_box", "carry-box", None)
    assert s0.target.type == "pose" and s0.target.yaw == 0.5 and s0.target.radius == DEFAULT_POSE_TOLERANCE
    assert s0.target.semantic_label == "letter O" and s0.target.matching_constraint == "same color"
    assert s0.target.position_xy == (1.0, 1.0) and all(type(v) is float for v in s0.target.position_xy)
    assert (s1.object, s1.skill) == ("ball", "kick-ball")
    assert s1.target.type == "region" and s1.target.radius == DEFAULT_REGION_RADIUS and s1.target.yaw is None
    assert s1.target.semantic_label is None and s1.target.matching_constraint is None
    assert (s2.skill, s2.target.radius) == ("push-suitcase", 0.5)
    assert (s3.object, s3.skill, s3.support, s3.target.yaw) == ("blue_box", "carry-box", "table", None)


def test_default_name_is_plan_file():
    assert parse_plan(VALID, SCENE).name == "plan-file"


@pytest.mark.parametrize(
    ("object_id", "skill", "meta_skill"),
    [
        ("red_box", "pick_place", "carry-box"),
        ("red_box", "push", "push-suitcase"),
        ("ball", "pick_place", "relocate-ball"),
        ("ball", "kick", "kick-ball"),
        ("suitcase", "push", "push-suitcase"),
    ],
)
def test_skill_maps_to_the_meta_skill_of_the_kind(object_id, skill, meta_skill):
    data = {
        "task_type": "object_transfer",
        "subgoals": [{"object_id": object_id, "skill": skill, "target": {"type": "region", "position_xy": [0.0, 2.0]}}],
    }
    assert parse_plan(data, SCENE).stages[0].skill == meta_skill


@pytest.mark.parametrize("task_type", TASK_TYPES)
def test_both_task_types_parse(task_type):
    assert parse_plan(_with(("task_type",), task_type), SCENE).task_type == task_type


def test_optional_fields_may_be_null():
    data = _with(("subgoals", 0, "visual_attributes"), None)
    for key in ("yaw", "semantic_label", "matching_constraint", "radius", "support"):
        data["subgoals"][0]["target"][key] = None
    stage = parse_plan(data, SCENE).stages[0]
    assert stage.target.yaw is None and stage.target.radius == DEFAULT_POSE_TOLERANCE and stage.support is None


def test_the_floor_edge_is_on_the_floor():
    task = parse_plan(_with(("subgoals", 1, "target", "position_xy"), [10.0, -10]), SCENE)
    assert task.stages[1].target.position_xy == (10.0, -10.0)


def test_stacking_on_a_moved_box_is_not_the_same_pose():
    data = _with(("subgoals", 3, "target"), {"type": "pose", "position_xy": [1.0, 1.0], "support": "red_box"})
    assert parse_plan(data, SCENE).stages[3].support == "red_box"


def test_stacking_on_a_box_over_a_table_is_not_inside_the_table():
    data = _with(("subgoals", 3, "target"), {"type": "pose", "position_xy": [1.5, -2.0], "support": "red_box"})
    assert parse_plan(data, SCENE).stages[3].support == "red_box"


def test_the_same_object_twice_to_one_place_is_allowed():
    data = _with(("subgoals", 1), copy.deepcopy(VALID["subgoals"][0]))
    assert [s.object for s in parse_plan(data, SCENE).stages[:2]] == ["red_box", "red_box"]


def test_targets_just_apart_are_allowed():
    data = _with(("subgoals", 1, "target", "position_xy"), [1.0, 1.06])
    assert len(parse_plan(data, SCENE).stages) == 4


def test_a_basket_is_a_receptacle_not_an_obstacle():
    data = _with(
        ("subgoals", 1), {"object_id": "ball", "skill": "pick_place", "target": {"type": "region", "position_xy": [-1.5, 1.5]}}
    )
    assert parse_plan(data, SCENE).stages[1].skill == "relocate-ball"


def test_footprint_of_a_turned_table_follows_its_yaw():
    # The 1.0 x 0.2 table turned 45 deg about z: its long axis runs along (1, 1).
    along = _with(("subgoals", 0, "target", "position_xy"), [-2.0 + 0.3, -2.0 + 0.3])
    with pytest.raises(InvalidTaskError, match="turned_table") as e:
        parse_plan(along, SCENE)
    assert e.value.path == "subgoals[0].target.position_xy"
    # Inside the unturned table's box, but outside the turned one.
    across = _with(("subgoals", 0, "target", "position_xy"), [-2.0 + 0.4, -2.0 - 0.05])
    assert parse_plan(across, SCENE).stages[0].target.position_xy == (-1.6, -2.05)


def test_a_target_on_a_table_it_is_placed_on_is_fine_but_not_on_another_table():
    data = _with(("subgoals", 3, "target", "support"), "turned_table")
    with pytest.raises(InvalidTaskError, match="footprint of the table 'table'") as e:
        parse_plan(data, SCENE)
    assert e.value.path == "subgoals[3].target.position_xy"


def test_numpy_and_tuple_inputs_parse_too():
    data = _with(("subgoals", 0, "target", "position_xy"), (np.float64(1.0), np.float32(1.0)))
    data["subgoals"] = tuple(data["subgoals"])
    assert parse_plan(data, SCENE).stages[0].target.position_xy == (1.0, 1.0)


# ----------------------------------------------------------------------------------------------
# Round trip


def test_round_trip_through_task_to_plan_json():
    task = parse_plan(VALID, SCENE)
    data = task_to_plan_json(task, SCENE)
    assert data["subgoals"][0]["skill"] == "pick_place" and data["subgoals"][1]["skill"] == "kick"
    assert data["subgoals"][2]["skill"] == "push" and data["subgoals"][2]["target"]["radius"] == 0.5
    assert "radius" not in data["subgoals"][1]["target"]
    assert data["subgoals"][3]["target"]["support"] == "table"
    again = parse_plan(json.loads(json.dumps(data, allow_nan=False)), SCENE)
    assert _tasks_equal(again, task)


def test_round_trip_of_hand_built_tasks():
    stages = (
        Stage("ball", "relocate-ball", Target("pose", np.array([0.3, -4.0]), yaw=-1.25, radius=0.02)),
        Stage("blue_box", "push-suitcase", Target("region", np.array([-1.0, -0.25]), radius=DEFAULT_REGION_RADIUS)),
        Stage("red_box", "carry-box", Target("pose", np.array([-1.0, -0.25])), support="blue_box"),
    )
    task = Task("plan-file", "object_transfer", stages)
    assert _tasks_equal(parse_plan(task_to_plan_json(task, SCENE), SCENE), task)


def test_tasks_equal_can_fail():
    task = parse_plan(VALID, SCENE)
    moved = _with(("subgoals", 0, "target", "position_xy"), [1.0, 1.01])
    assert not _tasks_equal(parse_plan(moved, SCENE), task)


def test_task_to_plan_json_rejects_a_meta_skill_without_json_skill():
    task = Task("t", "object_transfer", (Stage("red_box", "slide-box", Target("pose", np.array([0.0, 2.0]))),))
    with pytest.raises(InvalidTaskError, match="slide-box") as e:
        task_to_plan_json(task, SCENE)
    assert e.value.path == "stages[0].skill"


# ----------------------------------------------------------------------------------------------
# Malformed and wrong plans

SG0, SG1, SG2, SG3 = (("subgoals", i) for i in range(4))
T0, T1, T2, T3 = (("subgoals", i, "target") for i in range(4))

BAD = [
    # the top level
    ((), [VALID], "plan", "expected a JSON object with task_type and subgoals"),
    ((), "make a heart", "plan", "got 'make a heart'"),
    (("task_type",), DELETE, "task_type", "missing"),
    (("task_type",), "dance", "task_type", "unknown task type 'dance'"),
    (("subgoals",), DELETE, "subgoals", "missing"),
    (("subgoals",), [], "subgoals", "at least one subgoal"),
    (("subgoals",), {"object_id": "ball"}, "subgoals", "expected a list of subgoals"),
    (("comment",), "hi", "comment", "unknown field 'comment'"),
    # a subgoal
    (SG1, "kick the ball", "subgoals[1]", "expected a subgoal object"),
    ((*SG0, "object_id"), DELETE, "subgoals[0].object_id", "missing"),
    ((*SG0, "object_id"), "green_box", "subgoals[0].object_id", "unknown object 'green_box'"),
    ((*SG0, "object_id"), 7, "subgoals[0].object_id", "expected an object name, got 7"),
    ((*SG0, "object_id"), "wall", "subgoals[0].object_id", "'wall' is a wall, a static prop"),
    ((*SG3, "object_id"), "table", "subgoals[3].object_id", "'table' is a table, a static prop"),
    ((*SG0, "skill"), DELETE, "subgoals[0].skill", "missing"),
    ((*SG0, "skill"), "fly", "subgoals[0].skill", "unknown skill 'fly'"),
    ((*SG0, "skill"), "pick-place", "subgoals[0].skill", "unknown skill 'pick-place'"),
    ((*SG0, "skill"), ["kick"], "subgoals[0].skill", "unknown skill ['kick']"),
    ((*SG0, "skill"), "kick", "subgoals[0].skill", "kick needs a ball; 'red_box' is a box"),
    ((*SG1, "skill"), "push", "subgoals[1].skill", "push needs a suitcase or a box; 'ball' is a ball"),
    ((*SG2, "skill"), "pick_place", "subgoals[2].skill", "pick_place needs a box or a ball; 'suitcase' is a suitcase"),
    ((*SG0, "priority"), 1, "subgoals[0].priority", "unknown field 'priority'"),
    ((*SG0, "visual_attributes"), "red", "subgoals[0].visual_attributes", "expected an object with optional shape and color"),
    ((*SG0, "visual_attributes", "size"), "big", "subgoals[0].visual_attributes.size", "unknown field 'size'"),
    ((*SG0, "visual_attributes", "color"), [1, 0, 0], "subgoals[0].visual_attributes.color", "expected a string, got [1, 0, 0]"),
    ((*SG0, "visual_attributes", "shape"), 3, "subgoals[0].visual_attributes.shape", "expected a string, got 3"),
    # a target
    ((*SG0, "target"), DELETE, "subgoals[0].target", "missing"),
    ((*SG0, "target"), [1.0, 1.0], "subgoals[0].target", "expected a target object"),
    ((*T0, "type"), DELETE, "subgoals[0].target.type", "missing"),
    ((*T0, "type"), "area", "subgoals[0].target.type", "unknown target type 'area'"),
    ((*T0, "position_xy"), DELETE, "subgoals[0].target.position_xy", "missing"),
    ((*T0, "position_xy"), "1.0, 1.0", "subgoals[0].target.position_xy", "expected a list of 2 numbers [x, y], got '1.0, 1.0'"),
    ((*T0, "position_xy"), [1.0, True], "subgoals[0].target.position_xy[1]", "expected a number, got True"),
    ((*T0, "position_xy"), ["1.0", 1.0], "subgoals[0].target.position_xy[0]", "expected a number, got '1.0'"),
    ((*T0, "position_xy"), {"x": 1.0, "y": 1.0}, "subgoals[0].target.position_xy", "expected a list of 2 numbers"),
    ((*T0, "position_xy"), [1.0, 1.0, 0.0], "subgoals[0].target.position_xy", "got [1.0, 1.0, 0.0]"),
    ((*T0, "position_xy"), [1.0], "subgoals[0].target.position_xy", "expected a list of 2 numbers"),
    ((*T0, "position_xy"), [math.nan, 1.0], "subgoals[0].target.position_xy[0]", "must be finite, got nan"),
    ((*T0, "position_xy"), [1.0, -math.inf], "subgoals[0].target.position_xy[1]", "must be finite, got -inf"),
    ((*T0, "position_xy"), [10**400, 1.0], "subgoals[0].target.position_xy[0]", "must be finite"),
    ((*T0, "position_xy"), [12.0, 1.0], "subgoals[0].target.position_xy", "x = 12 m of [12, 1] is outside the floor"),
    ((*T0, "position_xy"), [1.0, -10.5], "subgoals[0].target.position_xy", "y = -10.5 m of [1, -10.5] is outside the floor"),
    ((*T0, "yaw"), "north", "subgoals[0].target.yaw", "expected a number, got 'north'"),
    ((*T0, "yaw"), math.inf, "subgoals[0].target.yaw", "must be finite, got inf"),
    ((*T0, "yaw"), False, "subgoals[0].target.yaw", "expected a number, got False"),
    ((*T0, "semantic_label"), 3, "subgoals[0].target.semantic_label", "expected a string, got 3"),
    ((*T0, "matching_constraint"), {"color": "red"}, "subgoals[0].target.matching_constraint", "expected a string"),
    ((*T0, "z"), 0.3, "subgoals[0].target.z", "unknown field 'z'"),
    ((*T2, "radius"), -0.2, "subgoals[2].target.radius", "must be positive, got -0.2"),
    ((*T2, "radius"), 0, "subgoals[2].target.radius", "must be positive, got 0"),
    ((*T2, "radius"), math.nan, "subgoals[2].target.radius", "must be finite, got nan"),
    ((*T2, "radius"), "wide", "subgoals[2].target.radius", "expected a number, got 'wide'"),
    ((*T3, "support"), "blue_box", "subgoals[3].target.support", "'blue_box' is the object itself"),
    ((*T3, "support"), "shelf9", "subgoals[3].target.support", "unknown object 'shelf9'"),
    ((*T3, "support"), 1, "subgoals[3].target.support", "expected a string, got 1"),
    # across fields and the scene
    ((*T3, "support"), DELETE, "subgoals[3].target.position_xy", "inside the footprint of the table 'table'"),
    ((*T0, "position_xy"), [3.0, 0.5], "subgoals[0].target.position_xy", "[3, 0.5] lies inside the footprint of the wall 'wall'"),
    ((*T1, "position_xy"), [1.03, 0.97], "subgoals[1].target.position_xy", "two objects sent to the same pose"),
    ((*T2, "position_xy"), [2.0, -0.5], "subgoals[2].target.position_xy", "within 0.05 m of subgoals[1]'s target for 'ball'"),
]


@pytest.mark.parametrize(("where", "value", "path", "reason"), BAD, ids=[f"{c[2]}-{i}" for i, c in enumerate(BAD)])
def test_bad_plan_names_the_path_and_the_value(where, value, path, reason):
    with pytest.raises(InvalidTaskError) as e:
        parse_plan(_with(where, value), SCENE)
    assert e.value.path == path, str(e.value)
    assert reason in e.value.reason, str(e.value)
    assert str(e.value) == f"{path}: {e.value.reason}"


def test_unknown_object_lists_the_movable_objects():
    with pytest.raises(InvalidTaskError) as e:
        parse_plan(_with(("subgoals", 0, "object_id"), "crate"), SCENE)
    assert "red_box, blue_box, ball, suitcase" in e.value.reason and "wall" not in e.value.reason


def test_self_referential_and_deep_values_do_not_escape():
    loop: list[Any] = []
    loop.append(loop)
    with pytest.raises(InvalidTaskError) as e:
        parse_plan(_with(("subgoals", 0), loop), SCENE)
    assert e.value.path == "subgoals[0]"
    deep: Any = 0.0
    for _ in range(100_000):
        deep = [deep]
    for where in ((), ("subgoals",), ("subgoals", 0, "target", "position_xy")):
        with pytest.raises(InvalidTaskError):
            parse_plan(_with(where, deep), SCENE)


def test_a_huge_integer_is_reported_not_raised():
    with pytest.raises(InvalidTaskError, match="object_id"):
        parse_plan(_with(("subgoals", 0, "object_id"), 10**5000), SCENE)


# ----------------------------------------------------------------------------------------------
# Files


def test_load_plan_file_reads_a_plan(tmp_path):
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(VALID, indent=2))
    task = load_plan_file(path, SCENE)
    assert task.name == "plan-file" and _tasks_equal(task, parse_plan(VALID, SCENE))


def test_load_plan_file_on_a_missing_file(tmp_path):
    path = tmp_path / "nope.json"
    with pytest.raises(InvalidTaskError) as e:
        load_plan_file(path, SCENE)
    assert e.value.path == "plan" and "cannot read" in e.value.reason and "nope.json" in e.value.reason
    assert "No such file or directory" in e.value.reason


def test_load_plan_file_on_a_folder(tmp_path):
    with pytest.raises(InvalidTaskError, match="cannot read"):
        load_plan_file(tmp_path, SCENE)


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ('{"task_type": }', "not valid JSON at line 1 column 15"),
        ('{\n  "task_type": "object_transfer",\n  "subgoals": [\n}', "not valid JSON at line 4 column 1"),
        ("", "not valid JSON at line 1 column 1"),
    ],
)
def test_load_plan_file_on_broken_json(tmp_path, text, reason):
    path = tmp_path / "plan.json"
    path.write_text(text)
    with pytest.raises(InvalidTaskError) as e:
        load_plan_file(path, SCENE)
    assert e.value.path == "plan" and e.value.reason == reason


@pytest.mark.parametrize(
    ("content", "reason"),
    [
        (b"\xff\xfe{}", "is not UTF-8 text"),
        (b"[" * 200_000, "nested too deeply"),
        (b"[" + b"9" * 5000 + b"]", "is not readable JSON"),
    ],
)
def test_load_plan_file_on_unreadable_bytes(tmp_path, content, reason):
    path = tmp_path / "plan.json"
    path.write_bytes(content)
    with pytest.raises(InvalidTaskError) as e:
        load_plan_file(path, SCENE)
    assert e.value.path == "plan" and reason in e.value.reason


def test_load_plan_file_passes_semantic_errors_on(tmp_path):
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(_with(("subgoals", 1, "skill"), "push")))
    with pytest.raises(InvalidTaskError) as e:
        load_plan_file(path, SCENE)
    assert e.value.path == "subgoals[1].skill"


# ----------------------------------------------------------------------------------------------
# The shipped schema and prompt


def _defs(schema: dict[str, Any], name: str) -> dict[str, Any]:
    return schema["$defs"][name]


def test_schema_matches_the_parser():
    schema = load_schema()
    assert SCHEMA_PATH.name == "plan_schema.json" and schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert set(schema["properties"]) == {"task_type", "subgoals"} and set(schema["required"]) == {"task_type", "subgoals"}
    assert schema["properties"]["task_type"]["enum"] == list(TASK_TYPES)
    subgoal, target = _defs(schema, "subgoal"), _defs(schema, "target")
    assert set(subgoal["properties"]) == {"object_id", "visual_attributes", "skill", "target"}
    assert subgoal["properties"]["skill"]["enum"] == list(JSON_SKILLS)
    assert set(target["properties"]) == {
        "type",
        "position_xy",
        "yaw",
        "semantic_label",
        "matching_constraint",
        "radius",
        "support",
    }
    assert set(target["required"]) == {"type", "position_xy"} and target["properties"]["type"]["enum"] == ["region", "pose"]
    for node in (schema, subgoal, target, subgoal["properties"]["visual_attributes"]):
        assert node["additionalProperties"] is False

    def walk(node: Any) -> int:
        # Every property and definition carries a description (or refers to one that does).
        count = 0
        if isinstance(node, dict):
            for group in ("properties", "$defs"):
                for sub in node.get(group, {}).values():
                    assert "description" in sub or "$ref" in sub, sub
                    count += 1 + walk(sub)
            if isinstance(node.get("items"), dict):
                count += walk(node["items"])
        return count

    assert walk(schema) == 2 + 2 + 4 + 2 + 7  # top level, $defs, subgoal, visual_attributes, target


def test_every_schema_key_parses():
    # A plan that sets every field the schema names is accepted.
    target = {k: None for k in _defs(load_schema(), "target")["properties"]}
    target.update(
        type="region",
        position_xy=[0.0, 3.0],
        yaw=1.0,
        semantic_label="goal",
        matching_constraint="any",
        radius=0.4,
        support="blue_box",
    )
    data = {
        "task_type": "object_transfer",
        "subgoals": [
            {"object_id": "ball", "visual_attributes": {"shape": "sphere", "color": "white"}, "skill": "kick", "target": target}
        ],
    }
    assert parse_plan(data, SCENE).stages[0].support == "blue_box"


def test_prompt_is_the_papers_template_and_the_schema():
    text = PROMPT_PATH.read_text()
    assert text.startswith("You are a high-level planner for a humanoid loco-manipulation system.")
    for line in (
        "1. A top-down image of the scene with movable objects.",
        "3. Available meta-skills: pick-place, push, kick, and spatial rearrangement.",
        "- Do not output humanoid joint motions, contact timings, or low-level controls.",
        "Return the plan using the required JSON schema.",
        '"skill": "pick_place | push | kick"',
    ):
        assert line in text
    target = _defs(load_schema(), "target")["properties"]
    for key in (*target, "object_id", "visual_attributes", "task_type", "subgoals"):
        assert f'"{key}"' in text, key


# ----------------------------------------------------------------------------------------------
# Fuzzing: nothing escapes but InvalidTaskError

_KEYS = st.sampled_from(
    [
        "task_type",
        "subgoals",
        "object_id",
        "visual_attributes",
        "shape",
        "color",
        "skill",
        "target",
        "type",
        "position_xy",
        "yaw",
        "radius",
        "support",
    ]
)
_LEAVES = (
    st.none()
    | st.booleans()
    | st.integers()
    | st.integers(min_value=-(10**400), max_value=10**400)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=12)
    | st.sampled_from([*TASK_TYPES, *JSON_SKILLS, "region", "pose", *(o.name for o in SCENE.objects)])
)
JSON_VALUES = st.recursive(
    _LEAVES,
    lambda children: st.lists(children, max_size=4) | st.dictionaries(_KEYS | st.text(max_size=6), children, max_size=5),
    max_leaves=25,
)
_FUZZ = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _parse_or_reject(data: Any) -> Task | None:
    try:
        task = parse_plan(data, SCENE)
    except InvalidTaskError as e:
        assert e.path and str(e) == f"{e.path}: {e.reason}"
        return None
    assert isinstance(task, Task) and task.stages
    return task


@_FUZZ
@given(JSON_VALUES)
def test_fuzz_arbitrary_json_at_the_top(data):
    _parse_or_reject(data)


def _or_junk(plausible: st.SearchStrategy[Any]) -> st.SearchStrategy[Any]:
    # Mostly the plausible value, sometimes junk (one_of would not weigh repeated branches).
    return st.integers(0, 5).flatmap(lambda i: JSON_VALUES if i == 0 else plausible)


_PLAN_SHAPED = st.fixed_dictionaries(
    {
        "task_type": _or_junk(st.sampled_from(TASK_TYPES)),
        "subgoals": _or_junk(
            st.lists(
                st.fixed_dictionaries(
                    {
                        "object_id": _or_junk(st.sampled_from([o.name for o in SCENE.objects])),
                        "skill": _or_junk(st.sampled_from(JSON_SKILLS)),
                        "target": _or_junk(
                            st.fixed_dictionaries(
                                {
                                    "type": _or_junk(st.sampled_from(["region", "pose"])),
                                    "position_xy": _or_junk(st.lists(st.floats(-11, 11), min_size=2, max_size=2)),
                                },
                                optional={
                                    "yaw": JSON_VALUES,
                                    "radius": JSON_VALUES,
                                    "support": JSON_VALUES,
                                    "semantic_label": JSON_VALUES,
                                },
                            )
                        ),
                    },
                    optional={"visual_attributes": JSON_VALUES},
                ),
                max_size=3,
            )
        ),
    }
)


@_FUZZ
@given(_PLAN_SHAPED)
def test_fuzz_plan_shaped_json(data):
    _parse_or_reject(data)


def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix]
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _paths(v, (*prefix, i))
    return out


_VALID_PATHS = _paths(VALID)


@_FUZZ
@given(st.sampled_from(_VALID_PATHS), JSON_VALUES | st.just(DELETE))
def test_fuzz_one_field_replaced(where, value):
    if value is DELETE and not where:
        value = None
    if value is DELETE and isinstance(where[-1], int):
        return  # deleting a list element is no JSON mutation of one field
    task = _parse_or_reject(_with(where, value))
    if task is not None:
        assert len(task.stages) == len(VALID["subgoals"])


_NUMBERS = st.floats(allow_nan=True, allow_infinity=True) | st.floats(-12.0, 12.0) | st.integers(-12, 12)


@_FUZZ
@given(
    st.lists(
        st.tuples(
            st.sampled_from(
                [("red_box", "pick_place"), ("blue_box", "push"), ("ball", "kick"), ("ball", "pick_place"), ("suitcase", "push")]
            ),
            st.sampled_from(["region", "pose"]),
            st.tuples(_NUMBERS, _NUMBERS),
            st.none() | _NUMBERS,
            st.none() | _NUMBERS,
            st.none() | st.sampled_from([o.name for o in SCENE.objects]),
        ),
        min_size=1,
        max_size=5,
    )
)
def test_fuzz_valid_plans_with_random_numbers(subgoals):
    data = {
        "task_type": "spatial_rearrangement",
        "subgoals": [
            {
                "object_id": obj,
                "skill": skill,
                "target": {"type": kind, "position_xy": list(xy), "yaw": yaw, "radius": radius, "support": support},
            }
            for (obj, skill), kind, xy, yaw, radius, support in subgoals
        ],
    }
    task = _parse_or_reject(data)
    if task is not None:
        again = parse_plan(json.loads(json.dumps(task_to_plan_json(task, SCENE), allow_nan=False)), SCENE)
        assert _tasks_equal(again, task)
        for stage, (_, kind, xy, yaw, radius, _) in zip(task.stages, subgoals, strict=True):
            assert stage.target.position_xy == tuple(float(v) for v in xy)
            assert stage.target.yaw == (None if yaw is None else float(yaw))
            assert stage.target.radius == (
                float(radius) if radius is not None else {"region": DEFAULT_REGION_RADIUS, "pose": DEFAULT_POSE_TOLERANCE}[kind]
            )


@pytest.mark.parametrize(
    ("where", "path"),
    [(("",), "['']"), (("a b",), "['a b']"), (("subgoals", 0, "target", "x.y"), "subgoals[0].target['x.y']")],
)
def test_odd_unknown_keys_get_a_readable_path(where, path):
    with pytest.raises(InvalidTaskError) as e:
        parse_plan(_with(where, 1), SCENE)
    assert e.value.path == path


# ----------------------------------------------------------------------------------------------
# Bounds: the number of subgoals, and the same-pose check against a quadratic reference

_BOXES = scene_from_dict(
    {
        "objects": [
            {
                "name": f"b{k}",
                "kind": "box",
                "size": [0.3, 0.3, 0.3],
                "pose": {"position": [1.0 + 0.4 * (k % 20), -2.0 + 0.4 * (k // 20), 0.15]},
            }
            for k in range(200)
        ]
    }
)


def _first_same_pose_clash(targets: list[tuple[str, tuple[float, float]]]) -> tuple[int, int] | None:
    """(i, j): the first subgoal i sending another object within SAME_POSE_DISTANCE of subgoal j's target (j the first)."""
    from oc_drake.tasks.plan_json import SAME_POSE_DISTANCE

    for i, (obj, xy) in enumerate(targets):
        for j in range(i):
            if targets[j][0] != obj and math.dist(xy, targets[j][1]) < SAME_POSE_DISTANCE:
                return i, j
    return None


@settings(max_examples=300, deadline=None)
@given(
    st.lists(
        st.tuples(st.sampled_from(["b0", "b1", "b2"]), st.tuples(st.floats(-4.0, -3.8), st.floats(2.0, 2.2))),
        min_size=1,
        max_size=12,
    )
)
def test_the_same_pose_check_agrees_with_comparing_every_pair(targets):
    plan = {
        "task_type": "spatial_rearrangement",
        "subgoals": [
            {"object_id": obj, "skill": "pick_place", "target": {"type": "pose", "position_xy": list(xy)}} for obj, xy in targets
        ],
    }
    expected = _first_same_pose_clash(targets)
    if expected is None:
        assert len(parse_plan(plan, _BOXES).stages) == len(targets)
        return
    i, j = expected
    with pytest.raises(InvalidTaskError) as e:
        parse_plan(plan, _BOXES)
    assert e.value.path == f"subgoals[{i}].target.position_xy"
    assert f"of subgoals[{j}]'s target for {targets[j][0]!r}" in e.value.reason


def test_a_plan_of_the_most_subgoals_parses_quickly_and_one_more_is_refused():
    import time

    from oc_drake.tasks.plan_json import MAX_SUBGOALS

    subgoals = [
        {
            "object_id": f"b{k}",
            "skill": "pick_place",
            "target": {"type": "pose", "position_xy": [-1.0 - 0.06 * (k % 40), -3.0 + 0.5 * (k // 40)]},
        }
        for k in range(MAX_SUBGOALS)
    ]
    start = time.perf_counter()
    assert len(parse_plan({"task_type": "spatial_rearrangement", "subgoals": subgoals}, _BOXES).stages) == 200
    assert time.perf_counter() - start < 2.0
    with pytest.raises(InvalidTaskError) as e:
        parse_plan({"task_type": "spatial_rearrangement", "subgoals": [*subgoals, subgoals[0]]}, _BOXES)
    assert str(e.value) == "subgoals: holds 201 subgoals, more than the 200 a plan may hold"


def test_a_plan_file_over_1_mb_is_refused_unread(tmp_path):
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(VALID) + " " * 1_000_000)
    with pytest.raises(InvalidTaskError) as e:
        load_plan_file(path, SCENE)
    assert (
        e.value.path == "plan"
        and e.value.reason == f"{str(path)!r} holds more than 1000000 bytes, the most an input file may hold"
    )
