"""Physical plausibility of scenes: every bound, just inside and just outside, and the overlap test."""

from __future__ import annotations

import copy
import math
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from oc_drake.errors import InvalidSceneError
from oc_drake.models import plausibility
from oc_drake.models.plausibility import Solid, check_plausible, penetration
from oc_drake.models.scene import scene_from_dict
from oc_drake.spatial import quat_to_rotation, yaw_quaternion

BASE = {
    "robot": {"position": [0.0, 0.0]},
    "objects": [
        {"name": "box", "kind": "box", "size": [0.3, 0.3, 0.3], "mass": 2.0, "pose": {"position": [4.0, 0.0, 0.15]}},
        {"name": "table", "kind": "table", "size": [0.6, 0.8, 0.6], "pose": {"position": [4.0, 4.0, 0.3]}},
    ],
}


def _scene(**changes):
    """BASE with ``changes``: ``robot`` / ``floor`` dicts merged, ``box`` / ``table`` dicts merged into that object."""
    data = copy.deepcopy(BASE)
    for key, value in changes.items():
        if key in ("robot", "floor"):
            data.setdefault(key, {}).update(value)
        else:
            obj = next(o for o in data["objects"] if o["name"] == key)
            obj.update(value)
    return data


def _at(x, y, z):
    return {"pose": {"position": [x, y, z]}}


# (what, the change just inside, the change just outside, field, reason, the constant)
BOUNDS = [
    ("half extent, high", {"box": {"size": [3.0, 0.3, 0.3]}}, {"box": {"size": [3.02, 0.3, 0.3]}},
     "objects[0].size[0]", "half extent of 1.51 m, outside [0.005, 1.5] m", plausibility.HALF_EXTENT_RANGE_M),
    ("half extent, low", {"box": {"size": [0.3, 0.01, 0.3]}}, {"box": {"size": [0.3, 0.009, 0.3]}},
     "objects[0].size[1]", "half extent of 0.0045 m, outside [0.005, 1.5] m", plausibility.HALF_EXTENT_RANGE_M),
    ("ball radius", {"box": {"kind": "ball", "size": [1.5], "pose": {"position": [4.0, 0.0, 1.5]}}},
     {"box": {"kind": "ball", "size": [1.6], "pose": {"position": [4.0, 0.0, 1.6]}}},
     "objects[0].size[0]", "radius 1.6 m is outside [0.005, 1.5] m", plausibility.HALF_EXTENT_RANGE_M),
    ("mass, low", {"box": {"mass": 0.05}}, {"box": {"mass": 0.049}}, "objects[0].mass",
     "mass 0.049 kg is outside [0.05, 50] kg", plausibility.MASS_RANGE_KG),
    ("mass, high", {"box": {"mass": 50}}, {"box": {"mass": 50.5}}, "objects[0].mass",
     "mass 50.5 kg is outside [0.05, 50] kg", plausibility.MASS_RANGE_KG),
    ("friction, low", {"box": {"friction": 0.05}}, {"box": {"friction": 0.04}}, "objects[0].friction",
     "friction coefficient 0.04 is outside [0.05, 2]", plausibility.FRICTION_RANGE),
    ("friction, high", {"table": {"friction": 2.0}}, {"table": {"friction": 2.1}}, "objects[1].friction",
     "friction coefficient 2.1 is outside [0.05, 2]", plausibility.FRICTION_RANGE),
    ("floor friction", {"floor": {"friction": 0.05}}, {"floor": {"friction": 0.01}}, "floor.friction",
     "friction coefficient 0.01 is outside [0.05, 2]", plausibility.FRICTION_RANGE),
    ("top height", {"box": _at(4.0, 0.0, 3.85)}, {"box": _at(4.0, 0.0, 3.86)}, "objects[0].pose.position",
     "reaches 4.01 m up, above the 4 m allowed", plausibility.MAX_TOP_HEIGHT_M),
    ("floor edge, x", {"box": _at(9.85, 0.0, 0.15)}, {"box": _at(9.86, 0.0, 0.15)}, "objects[0].pose.position",
     "reaches x = 10.01 m, outside the floor (|x|, |y| <= 10 m)", plausibility.FLOOR_HALF_EXTENT),
    ("floor edge, y", {"box": _at(4.0, -9.85, 0.15)}, {"box": _at(4.0, -9.86, 0.15)}, "objects[0].pose.position",
     "reaches y = -10.01 m, outside the floor", plausibility.FLOOR_HALF_EXTENT),
    ("robot on the floor", {"robot": {"position": [-10.0, 0.0]}}, {"robot": {"position": [-10.01, 0.0]}},
     "robot.position", "x = -10.01 m is outside the floor", plausibility.FLOOR_HALF_EXTENT),
    ("robot yaw", {"robot": {"yaw": 6.28}}, {"robot": {"yaw": -6.3}}, "robot.yaw",
     "-6.3 rad is more than one turn", plausibility.MAX_ABS_YAW_RAD),
    ("base height, low", {"robot": {"base_height": 0.4}}, {"robot": {"base_height": 0.39}}, "robot.base_height",
     "pelvis height 0.39 m is outside [0.4, 1.2] m", plausibility.BASE_HEIGHT_RANGE_M),
    ("base height, high", {"robot": {"base_height": 1.2}}, {"robot": {"base_height": 1.21}}, "robot.base_height",
     "pelvis height 1.21 m is outside [0.4, 1.2] m", plausibility.BASE_HEIGHT_RANGE_M),
    # The robot's body: 0.15 m ahead of the pelvis; the box's near face at 0.296 is 4 mm in, at 0.29, 1 cm.
    ("robot body, ahead", {"box": _at(0.296, 0.0, 0.15)}, {"box": _at(0.29, 0.0, 0.15)}, "objects[0].pose.position",
     "'box' starts inside the robot's body (a 0.3 x 0.5 x 1.32 m box about the pelvis), 0.010 m deep",
     plausibility.ROBOT_BODY_HALF_EXTENTS_M),
    # Turned a quarter turn, the body reaches 0.25 m along x.
    ("robot body, turned", {"robot": {"yaw": math.pi / 2}, "box": _at(0.396, 0.0, 0.15)},
     {"robot": {"yaw": math.pi / 2}, "box": _at(0.39, 0.0, 0.15)}, "objects[0].pose.position",
     "inside the robot's body", plausibility.ROBOT_BODY_HALF_EXTENTS_M),
    # Resting on the table's top (0.6 m) is fine, 4 mm in is within the tolerance, 1 cm in is not.
    ("inside a table", {"box": _at(4.0, 4.0, 0.746)}, {"box": _at(4.0, 4.0, 0.74)}, "objects[1].pose.position",
     "'table' starts inside 'box', 0.010 m deep", plausibility.OVERLAP_TOLERANCE_M),
]  # fmt: skip


@pytest.mark.parametrize(("what", "inside", "outside", "field", "reason", "bound"), BOUNDS, ids=[b[0] for b in BOUNDS])
def test_each_bound_just_inside_and_just_outside(what, inside, outside, field, reason, bound):
    scene_from_dict(_scene(**inside))  # no error
    with pytest.raises(InvalidSceneError) as e:
        scene_from_dict(_scene(**outside))
    assert e.value.field == field, str(e.value)
    assert reason in e.value.reason, str(e.value)
    for number in np.ravel(bound):  # the message states the bound it applies
        if what not in ("robot body, ahead", "robot body, turned", "inside a table", "robot yaw"):
            assert f"{float(number):g}" in e.value.reason, (number, str(e.value))


def test_the_stated_bounds():
    # docs/models.md names these numbers; a change here is a change of what a scene may be.
    assert plausibility.HALF_EXTENT_RANGE_M == (0.005, 1.5)
    assert plausibility.MASS_RANGE_KG == (0.05, 50.0)
    assert plausibility.FRICTION_RANGE == (0.05, 2.0)
    assert plausibility.MAX_OBJECTS == 200 and plausibility.MAX_TOP_HEIGHT_M == 4.0 and plausibility.OVERLAP_TOLERANCE_M == 0.005


def test_a_static_props_mass_is_not_bounded():
    scene_from_dict(_scene(table={"mass": 500.0}))  # welded: its mass is unused


def test_a_basket_too_narrow_for_its_walls():
    basket = {"kind": "basket", "size": [0.04, 0.5, 0.3]}
    with pytest.raises(InvalidSceneError, match=r"objects\[1\]\.size: a basket of size \[0.04, 0.5, 0.3\] has a wall"):
        scene_from_dict(_scene(table=basket))
    scene_from_dict(_scene(table={"kind": "basket", "size": [0.06, 0.5, 0.3]}))


def test_a_ball_in_a_basket_and_a_box_under_a_shelf_are_fine_a_ball_through_its_wall_is_not():
    basket = {"name": "basket", "kind": "basket", "size": [0.5, 0.5, 0.3], "pose": {"position": [3.0, -2.0, 0.15]}}
    ball = {"name": "ball", "kind": "ball", "size": [0.1], "mass": 0.4, "pose": {"position": [3.0, -2.0, 0.12]}}
    shelf = {"name": "shelf", "kind": "shelf", "size": [0.9, 0.5, 0.75], "pose": {"position": [3.0, 2.0, 0.375]}}
    under = {"name": "under", "kind": "box", "size": [0.4, 0.4, 0.6], "mass": 5.0, "pose": {"position": [3.0, 2.0, 0.3]}}
    scene_from_dict({"objects": [basket, ball, shelf, under]})
    through = copy.deepcopy(ball)
    through["pose"]["position"] = [3.0 + 0.25, -2.0, 0.15]  # the centre on the wall
    with pytest.raises(InvalidSceneError, match=r"objects\[1\]\.pose\.position: 'ball' starts inside 'basket'"):
        scene_from_dict({"objects": [basket, through]})
    wide = copy.deepcopy(under)
    wide["size"] = [0.9, 0.4, 0.6]  # through the shelf's side panels
    with pytest.raises(InvalidSceneError, match="'wide' starts inside 'shelf'|'under' starts inside 'shelf'"):
        scene_from_dict({"objects": [shelf, wide]})


def test_two_movable_objects_inside_each_other_are_refused():
    a = {"name": "a", "kind": "box", "size": [0.3, 0.3, 0.3], "pose": {"position": [2.0, 0.0, 0.15]}}
    b = {"name": "b", "kind": "box", "size": [0.3, 0.3, 0.3], "pose": {"position": [2.1, 0.0, 0.15]}}
    with pytest.raises(InvalidSceneError, match=r"objects\[1\]\.pose\.position: 'b' starts inside 'a', 0.200 m deep"):
        scene_from_dict({"objects": [a, b]})
    on_top = {**b, "pose": {"position": [2.0, 0.0, 0.45]}}  # resting on it is fine
    check_plausible(scene_from_dict({"objects": [a, on_top]}))
    spec = scene_from_dict({"objects": [a, {**b, "pose": {"position": [2.5, 0.0, 0.15]}}]})
    from dataclasses import replace

    overlapping = replace(
        spec, objects=(spec.objects[0], replace(spec.objects[1], pose=replace(spec.objects[1].pose, position=(2.1, 0.0, 0.15))))
    )
    check_plausible(overlapping, movable_pairs=False)  # asked to leave movable pairs alone


def test_the_object_limit_and_a_full_scene_is_quick():
    boxes = [
        {"name": f"b{i}_{j}", "kind": "box", "size": [0.3, 0.3, 0.3], "pose": {"position": [1.0 + 0.4 * i, -2.0 + 0.4 * j, 0.15]}}
        for i in range(20)
        for j in range(10)
    ]
    start = time.perf_counter()
    assert len(scene_from_dict({"objects": boxes}).objects) == plausibility.MAX_OBJECTS
    assert time.perf_counter() - start < 2.0
    extra = {"name": "extra", "kind": "box", "size": [0.3, 0.3, 0.3], "pose": {"position": [-3.0, 0.0, 0.15]}}
    with pytest.raises(InvalidSceneError) as e:
        scene_from_dict({"objects": [*boxes, extra]})
    assert str(e.value) == "objects: holds 201 objects, more than the 200 a scene may hold"


# ----------------------------------------------------------------------------------------------
# The overlap test against independent references


def _box(center, yaw=0.0, half=(0.1, 0.1, 0.1), quaternion=None):
    R = quat_to_rotation(np.asarray(quaternion if quaternion is not None else yaw_quaternion(yaw), dtype=float))
    return Solid(np.asarray(center, dtype=float), R, np.asarray(half, dtype=float))


def _sphere(center, radius):
    return Solid(np.asarray(center, dtype=float), np.eye(3), np.full(3, radius), sphere=True)


def test_axis_aligned_boxes_overlap_by_the_smallest_axis_overlap():
    a = _box([0.0, 0.0, 0.0], half=(0.5, 0.2, 0.3))
    b = _box([0.6, 0.1, -0.35], half=(0.2, 0.2, 0.1))
    # overlaps per axis: x 0.5 + 0.2 - 0.6 = 0.1, y 0.2 + 0.2 - 0.1 = 0.3, z 0.3 + 0.1 - 0.35 = 0.05
    assert penetration(a, b) == pytest.approx(0.05) and penetration(b, a) == pytest.approx(0.05)
    assert penetration(a, _box([1.0, 0.0, 0.0], half=(0.5, 0.2, 0.3))) == pytest.approx(0.0, abs=1e-12)  # touching
    assert penetration(a, _box([2.0, 0.0, 0.0])) == pytest.approx(-1.4)


def test_a_box_turned_45_degrees_reaches_its_half_diagonal():
    a = _box([0.0, 0.0, 0.0], half=(0.1, 0.1, 0.1))
    b = _box([0.1 + 0.1 * math.sqrt(2) - 0.02, 0.0, 0.0], yaw=math.pi / 4, half=(0.1, 0.1, 0.1))
    assert penetration(a, b) == pytest.approx(0.02)


def test_spheres():
    assert penetration(_sphere([0, 0, 0], 0.2), _sphere([0.3, 0, 0], 0.15)) == pytest.approx(0.05)
    box = _box([0.0, 0.0, 0.0], half=(0.2, 0.3, 0.4))
    assert penetration(box, _sphere([0.3, 0.0, 0.0], 0.15)) == pytest.approx(0.05)  # the face
    corner = np.array([0.2, 0.3, 0.4]) + 0.1 / math.sqrt(3)  # 0.1 beyond the corner along the diagonal
    assert penetration(_sphere(corner, 0.12), box) == pytest.approx(0.02)
    assert penetration(_sphere([0.15, 0.0, 0.0], 0.01), box) == pytest.approx(0.06)  # inside: the nearest face is 5 cm off


def _chebyshev_radius(a: Solid, b: Solid) -> float:
    """The largest t such that a point lies at least t inside every face of both boxes (a linear program)."""
    rows, rhs = [], []
    for box in (a, b):
        for k in range(3):
            axis = box.rotation[:, k]
            for sign in (1.0, -1.0):  # sign * axis . (x - c) + t <= h
                rows.append([*(sign * axis), 1.0])
                rhs.append(box.half[k] + sign * axis @ box.center)
    result = linprog([0, 0, 0, -1.0], A_ub=np.array(rows), b_ub=np.array(rhs), bounds=[(None, None)] * 3 + [(None, 10.0)])
    return float(-result.fun)


_UNIT = st.floats(-1.0, 1.0)


@settings(max_examples=300, deadline=None)
@given(
    st.tuples(_UNIT, _UNIT, _UNIT, _UNIT),
    st.tuples(_UNIT, _UNIT, _UNIT, _UNIT),
    st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)),
    st.tuples(st.floats(0.02, 0.3), st.floats(0.02, 0.3), st.floats(0.02, 0.3)),
    st.tuples(st.floats(0.02, 0.3), st.floats(0.02, 0.3), st.floats(0.02, 0.3)),
)
def test_box_penetration_agrees_with_a_linear_program(qa, qb, offset, half_a, half_b):
    qa, qb = np.array(qa), np.array(qb)
    if np.linalg.norm(qa) < 0.1 or np.linalg.norm(qb) < 0.1:
        return
    a = _box([0.0, 0.0, 0.0], half=half_a, quaternion=qa / np.linalg.norm(qa))
    b = _box(offset, half=half_b, quaternion=qb / np.linalg.norm(qb))
    depth, t = penetration(a, b), _chebyshev_radius(a, b)
    # A common interior point (t > 0) is an overlap, and none is none.
    assert (depth > 1e-9) == (t > 1e-9) or abs(depth) < 1e-6 or abs(t) < 1e-6
    if t > 0:  # a common ball of radius t needs a move of 2 t to separate the boxes
        assert depth >= 2 * t - 1e-7


def test_the_generators_and_the_shipped_scenes_are_plausible():
    from oc_drake.models.scene import SCENES_DIR, load_scene
    from oc_drake.planning.goals import SKILLS
    from oc_drake.planning.scenarios import random_scenario
    from oc_drake.tasks.chains import CHAIN_TASKS, chain_scenario
    from oc_drake.tasks.layouts import layout_scene

    for path in SCENES_DIR.glob("*.yaml"):
        load_scene(path)
    for seed in range(200):
        for skill in SKILLS:
            random_scenario(skill, seed)
        for name in CHAIN_TASKS:
            chain_scenario(name, seed)
    for n in (1, 6, 30, 60):
        layout_scene(n, seed=n)
