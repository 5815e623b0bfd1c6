"""SceneSpec loading and its errors."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from oc_drake.errors import InvalidSceneError
from oc_drake.models import g1
from oc_drake.models.scene import SCENES_DIR, default_scene, load_scene, scene_from_dict

GOOD = {
    "robot": {"position": [0.0, 0.0], "joint_positions": {"left_elbow": 0.5}},
    "objects": [
        {"name": "box", "kind": "box", "size": [0.3, 0.3, 0.3], "mass": 2.0, "pose": {"position": [0.8, 0.0, 0.15]}},
        {"name": "table", "kind": "table", "size": [0.6, 0.6, 0.6], "pose": {"position": [2.0, 0.0, 0.3]}},
    ],
}


def _with(path: str, value):
    data = copy.deepcopy(GOOD)
    node = data
    keys = path.split(".")
    for key in keys[:-1]:
        node = node[int(key)] if isinstance(node, list) else node[key]
    last = keys[-1]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
    return data


def test_good_scene_loads():
    spec = scene_from_dict(GOOD)
    assert spec.object("box").mass == 2.0
    assert spec.robot.joint_vector()[g1.JOINT_INDEX["left_elbow_joint"]] == 0.5
    assert not spec.object("table").movable and spec.object("box").movable


@pytest.mark.parametrize("path", sorted(p.name for p in SCENES_DIR.glob("*.yaml")))
def test_shipped_scenes_load(path):
    spec = load_scene(SCENES_DIR / path)
    assert spec.objects, path


def test_default_scene_is_a_box_in_front_of_the_robot():
    spec = default_scene()
    box = spec.object("box")
    assert box.kind == "box" and box.pose.position[0] > 0.3 and box.pose.position[2] == pytest.approx(box.size[2] / 2)


BAD = [
    ("objects.0.kind", "crate", "objects[0].kind", "unknown object kind 'crate'"),
    ("objects.0.size", [0.3, -0.3, 0.3], "objects[0].size[1]", "must be positive, got -0.3"),
    ("objects.0.size", [0.3, 0.0, 0.3], "objects[0].size[1]", "must be positive, got 0.0"),
    ("objects.0.size", [0.3, 0.3], "objects[0].size", "expected a list of 3 numbers"),
    ("objects.0.mass", 0.0, "objects[0].mass", "must be positive, got 0.0"),
    ("objects.0.mass", -1, "objects[0].mass", "must be positive, got -1"),
    (
        "objects.0.pose",
        {"position": [0.8, 0.0, 0.15], "quaternion": [math.nan, 0, 0, 1]},
        "objects[0].pose.quaternion[0]",
        "must be finite, got nan",
    ),
    (
        "objects.0.pose",
        {"position": [0.8, 0.0, 0.15], "quaternion": [1, 1, 0, 0]},
        "objects[0].pose.quaternion",
        "must be a unit quaternion",
    ),
    ("objects.0.pose", {"position": [0.8, math.inf, 0.15]}, "objects[0].pose.position[1]", "must be finite, got inf"),
    ("objects.0.pose", {"position": [0.8, 0.0, 0.05]}, "objects[0].pose.position", "below the floor"),
    ("objects.0.name", "table", "objects[1].name", "duplicate object name 'table'"),
    ("objects.0.color", [1.0, 0.0, 2.0, 1.0], "objects[0].color", "components must lie in [0, 1]"),
    ("objects.0.friction", -0.1, "objects[0].friction", "must be non-negative"),
    ("objects.0.mass", "heavy", "objects[0].mass", "expected a number, got 'heavy'"),
    ("objects.0.mass", 10**400, "objects[0].mass", "must be finite"),  # an int too large for a float
    ("objects.0.size", list(range(100)), "objects[0].size", "expected a list of 3 numbers, got [0, 1, 2, 3, 4, 5, ...]"),
    ("objects.0.name", "red box", "objects[0].name", "expected a name of letters, digits, '_' or '-', got 'red box'"),
    ("objects.0.kind", ["box"], "objects[0].kind", "unknown object kind ['box']"),
    ("robot.joint_positions", {"left knee": 0.1}, "robot.joint_positions['left knee']", "unknown joint name 'left knee'"),
    ("objects", {"box": 1}, "objects", "expected a list, got {'box': 1}"),
    ("robot.joint_positions", {"left_elbo": 0.1}, "robot.joint_positions.left_elbo", "unknown joint name 'left_elbo'"),
    ("robot.joint_positions", {"left_knee": 5.0}, "robot.joint_positions.left_knee", "outside the joint limits"),
    ("robot.nominal_pose", "crouch", "robot.nominal_pose", "unknown pose 'crouch'"),
    ("robot.colour", "red", "robot.colour", "unknown field"),
]


@pytest.mark.parametrize(("path", "value", "field", "reason"), BAD, ids=[b[2] + ":" + b[3][:20] for b in BAD])
def test_bad_input_names_the_field_and_value(path, value, field, reason):
    with pytest.raises(InvalidSceneError) as info:
        scene_from_dict(_with(path, value))
    assert info.value.field == field
    assert reason in str(info.value)
    assert str(info.value).startswith(field + ": ")
    assert isinstance(info.value, ValueError)


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(InvalidSceneError, match="cannot read"):
        load_scene(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("robot: [unclosed\n")
    with pytest.raises(InvalidSceneError, match="not valid YAML at line"):
        load_scene(bad)
    top = tmp_path / "list.yaml"
    top.write_text("- 1\n- 2\n")
    with pytest.raises(InvalidSceneError, match="expected a mapping") as info:
        load_scene(top)
    assert str(info.value) == "scene: expected a mapping, got [1, 2]"


def test_round_trips_through_plain_data(tmp_path):
    from oc_drake.runs import write_scene

    spec = load_scene(SCENES_DIR / "props.yaml")
    write_scene(tmp_path / "scene.yaml", spec)
    again = load_scene(tmp_path / "scene.yaml")
    assert again == spec


def test_robot_starts_with_soles_on_the_floor():
    from oc_drake.kinematics import ForwardKinematics, sole_points_in_foot

    spec = default_scene()
    pose = spec.robot.base_pose()
    p, R = ForwardKinematics((g1.LEFT_FOOT_BODY, g1.RIGHT_FOOT_BODY))(
        np.array(pose.position), np.array(pose.quaternion), spec.robot.joint_vector()
    )
    corners = p[:, None] + np.einsum("bij,kj->bki", R, sole_points_in_foot())
    assert corners[..., 2].min() == pytest.approx(0.0, abs=1e-12)
    assert pose.position[2] == pytest.approx(g1.NOMINAL_PELVIS_HEIGHT["knees_bent"], abs=0.01)


def test_the_loader_is_libyaml_where_installed_and_reads_1e9_as_a_number():
    import yaml

    from oc_drake.models.scene import SceneLoader

    if hasattr(yaml, "CSafeLoader"):
        assert issubclass(SceneLoader, yaml.CSafeLoader)
    assert issubclass(SceneLoader, yaml.constructor.SafeConstructor)  # no Python objects built from tags
    assert not issubclass(SceneLoader, yaml.constructor.FullConstructor)
    text = "[1e9, 1E9, -2e-3, 1.0e9, .5e1, 1_0e1, 1.5, 1e, e9, 0x10, 1e9x]"
    assert yaml.load(text, Loader=SceneLoader) == [1e9, 1e9, -2e-3, 1e9, 5.0, 100.0, 1.5, "1e", "e9", 16, "1e9x"]  # noqa: S506
    assert yaml.safe_load("[1e9]") == ["1e9"]  # PyYAML's own loader is left as it was


def test_a_files_name_is_the_default_and_an_explicit_name_is_checked(tmp_path):
    path = tmp_path / "my scene.yaml"
    path.write_text("objects: []\n")
    assert load_scene(path).name == "my scene"
    path.write_text("name: my scene\n")
    with pytest.raises(InvalidSceneError, match="name: expected a name of letters"):
        load_scene(path)


def test_a_scene_file_is_read_bounded(tmp_path):
    from oc_drake.validation import MAX_INPUT_BYTES

    path = tmp_path / "s.yaml"
    path.write_text("name: ok\n" + "#" * (MAX_INPUT_BYTES - 9))
    assert path.stat().st_size == MAX_INPUT_BYTES and load_scene(path).name == "ok"
    path.write_text("name: ok\n" + "#" * (MAX_INPUT_BYTES - 8))
    with pytest.raises(InvalidSceneError, match="holds more than 1000000 bytes"):
        load_scene(path)
    with pytest.raises(InvalidSceneError, match="it is a folder, not a file"):
        load_scene(tmp_path)
