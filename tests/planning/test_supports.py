"""Support geometry for CF-Gen, against hand-computed values: support tops, the prop under an object,
standing clear of it, and targets inside static props."""

from __future__ import annotations

import math

import numpy as np
import pytest

from oc_drake.errors import PlanningError
from oc_drake.models.scene import scene_from_dict
from oc_drake.planning.anchors import ObjectGeometry
from oc_drake.planning.goals import Goal, object_states_from_scene
from oc_drake.planning.supports import (
    SUPPORT_CLEARANCE,
    check_target_free,
    clear_of_support,
    support_height,
    support_under,
)
from oc_drake.spatial import yaw_quaternion

TABLE = {"name": "table", "kind": "table", "size": [0.7, 0.7, 0.5], "pose": {"position": [2.0, 0.0, 0.25]}}


def _scene(*extra: dict):
    objects = [
        TABLE,
        {"name": "box", "kind": "box", "size": [0.3, 0.3, 0.3], "pose": {"position": [2.0, 0.0, 0.65]}},
        {"name": "crate", "kind": "box", "size": [0.4, 0.4, 0.2], "pose": {"position": [0.0, 1.5, 0.1]}},
        *extra,
    ]
    return scene_from_dict({"robot": {"position": [0.0, 0.0]}, "objects": objects})


def _geometry(scene, name: str, position=None) -> ObjectGeometry:
    spec = scene.object(name)
    pose = np.array([*(spec.pose.position if position is None else position), *spec.pose.quaternion])
    return ObjectGeometry.from_pose(spec.kind, pose, np.array(spec.half_extents))


def test_support_height_is_the_top_of_the_support_now():
    scene = _scene()
    objects = object_states_from_scene(scene)
    goal = Goal("carry-box", "box", np.array([0.0, 1.5]))
    assert support_height(scene, goal) == 0.0  # the floor
    assert support_height(scene, Goal("carry-box", "box", np.array([2.0, 0.0]), support="table")) == pytest.approx(0.5)
    onto_crate = Goal("carry-box", "box", np.array([0.0, 1.5]), support="crate")
    assert support_height(scene, onto_crate, objects) == pytest.approx(0.2)
    # A movable support is read from the object states: the crate lifted 0.1 m.
    poses = objects.poses.copy()
    poses[objects.names.index("crate"), 2] += 0.1
    lifted = type(objects)(objects.names, poses, objects.velocities)
    assert support_height(scene, onto_crate, lifted) == pytest.approx(0.3)
    # An already resolved top is kept.
    assert support_height(scene, Goal("carry-box", "box", np.array([0.0, 1.5]), support="crate", support_top=0.9)) == 0.9


def test_support_height_refuses_a_missing_support_and_the_object_itself():
    scene = _scene()
    with pytest.raises(PlanningError, match="no support 'desk'"):
        support_height(scene, Goal("carry-box", "box", np.array([0.0, 1.5]), support="desk"))
    with pytest.raises(PlanningError, match="its own support"):
        support_height(scene, Goal("carry-box", "box", np.array([0.0, 1.5]), support="box"))


def test_the_prop_under_an_object_is_the_static_one_whose_top_it_rests_on():
    scene = _scene()
    assert support_under(scene, _geometry(scene, "box")).name == "table"
    assert support_under(scene, _geometry(scene, "crate")) is None  # on the floor
    assert support_under(scene, _geometry(scene, "box", [2.0, 0.0, 0.70])) is None  # 5 cm above the top
    assert support_under(scene, _geometry(scene, "box", [2.4, 0.0, 0.65])) is None  # beside the table


def test_the_stance_backs_out_of_the_tables_footprint_by_the_clearance():
    table = _scene().object("table")
    centre = np.array([2.0, 0.0, 0.65])
    # Straight on: the footprint's edge is 0.35 m behind the centre.
    stance = clear_of_support(np.array([1.7, 0.0]), np.array([1.0, 0.0]), centre, table)
    np.testing.assert_allclose(stance, [2.0 - 0.35 - SUPPORT_CLEARANCE, 0.0], atol=1e-12)
    # At 30 degrees the backward ray leaves through the x face, 0.35 / cos 30 deg from the centre.
    approach = np.array([math.cos(math.radians(30)), math.sin(math.radians(30))])
    stance = clear_of_support(centre[:2] - 0.2 * approach, approach, centre, table)
    np.testing.assert_allclose(stance, centre[:2] - approach * (0.35 / math.cos(math.radians(30)) + SUPPORT_CLEARANCE))
    # Far enough already, or no prop: the stance stays.
    far = np.array([1.0, 0.0])
    assert clear_of_support(far, np.array([1.0, 0.0]), centre, table) is far
    assert clear_of_support(far, np.array([1.0, 0.0]), centre, None) is far


def test_the_stance_backs_out_of_a_turned_table():
    turned = dict(TABLE, pose={"position": [2.0, 0.0, 0.25], "quaternion": list(yaw_quaternion(math.pi / 4))})
    table = scene_from_dict({"objects": [turned]}).object("table")
    # Along the table's diagonal the footprint reaches 0.35 * sqrt(2) from its centre.
    stance = clear_of_support(np.array([1.8, 0.0]), np.array([1.0, 0.0]), np.array([2.0, 0.0, 0.65]), table)
    np.testing.assert_allclose(stance, [2.0 - 0.35 * math.sqrt(2) - SUPPORT_CLEARANCE, 0.0], atol=1e-12)


def test_a_target_inside_a_static_prop_is_refused_and_one_under_a_shelf_is_not():
    shelf = {"name": "shelf", "kind": "shelf", "size": [0.9, 0.5, 0.75], "pose": {"position": [0.0, -2.0, 0.375]}}
    scene = _scene(shelf)
    crate = _geometry(scene, "crate")
    with pytest.raises(PlanningError, match="inside table 'table'"):
        check_target_free(scene, Goal("push-suitcase", "crate", np.array([2.1, 0.1])), crate)
    check_target_free(scene, Goal("carry-box", "crate", np.array([2.0, 0.0]), support="table"), crate)  # onto it
    check_target_free(scene, Goal("push-suitcase", "crate", np.array([0.0, -2.0])), crate)  # beneath the board
    with pytest.raises(PlanningError, match="inside shelf 'shelf'"):
        check_target_free(scene, Goal("push-suitcase", "crate", np.array([0.42, -2.0])), crate)  # a side panel
    check_target_free(scene, Goal("push-suitcase", "crate", np.array([1.0, 1.0])), crate)  # open floor
