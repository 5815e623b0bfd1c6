"""Walking routes around the static props: the footprint geometry by hand, and the planner's walks."""

from __future__ import annotations

import numpy as np

from oc_drake.models.scene import scene_from_dict
from oc_drake.planning.routes import ROUTE_BLOCK_MARGIN_M, ROUTE_CORNER_MARGIN_M, Footprint, prop_footprints, route

TABLE = Footprint(np.array([2.0, 0.0]), 0.0, np.array([0.35, 0.35]))


def _clear(path: list[np.ndarray], start: np.ndarray, goal: np.ndarray, f: Footprint, margin: float) -> bool:
    points = [start, *path, goal]
    return not any(f.blocks(a, b, margin) for a, b in zip(points[:-1], points[1:], strict=True))


def test_a_footprint_blocks_the_segments_that_cross_it_inflated():
    assert TABLE.blocks(np.array([0.0, 0.0]), np.array([4.0, 0.0]), 0.0)
    assert not TABLE.blocks(np.array([0.0, 0.4]), np.array([4.0, 0.4]), 0.0)  # 5 cm past its side
    assert TABLE.blocks(np.array([0.0, 0.4]), np.array([4.0, 0.4]), 0.1)  # ... but inside the margin
    assert not TABLE.blocks(np.array([0.0, 0.0]), np.array([1.6, 0.0]), 0.0)  # stops short of it
    turned = Footprint(np.array([0.0, 0.0]), np.pi / 4, np.array([0.5, 0.05]))  # a thin wall along the diagonal
    assert turned.blocks(np.array([0.3, -0.3]), np.array([-0.3, 0.3]), 0.0)
    assert not turned.blocks(np.array([0.3, 0.0]), np.array([0.6, 0.3]), 0.0)
    assert TABLE.contains(np.array([2.3, 0.3]), 0.0) and not TABLE.contains(np.array([2.4, 0.0]), 0.0)
    assert np.allclose(sorted(TABLE.corners(0.1)[:, 0]), [1.55, 1.55, 2.45, 2.45])


def test_a_walk_through_a_table_goes_round_it_and_a_clear_one_goes_straight():
    start, goal = np.array([0.0, 0.0]), np.array([4.0, 0.1])
    path = route(start, goal, [TABLE])
    assert 1 <= len(path) <= 2
    assert _clear(path, start, goal, TABLE, ROUTE_BLOCK_MARGIN_M)
    length = sum(np.linalg.norm(b - a) for a, b in zip([start, *path], [*path, goal], strict=True))
    assert length < 4.0 + 2 * (0.35 + ROUTE_CORNER_MARGIN_M)  # round the near side, not the long way
    assert route(start, np.array([0.0, 3.0]), [TABLE]) == []


def test_a_stance_at_the_table_is_reached_without_crossing_it():
    # The pelvis 0.12 m outside the far edge (a grasp from the table's other side), the robot on this side.
    far = np.array([2.0 + 0.35 + 0.12, 0.0])
    path = route(np.array([0.0, 0.0]), far, [TABLE])
    assert path and _clear(path, np.array([0.0, 0.0]), far, TABLE, 0.0)
    # From a start pressed against the table (inside its margin) the route still goes round it.
    pressed = np.array([2.0 - 0.35 - 0.05, 0.0])
    path = route(pressed, far, [TABLE])
    assert path and _clear(path, pressed, far, TABLE, 0.0)


def test_the_scene_footprints_are_the_static_props_only():
    scene = scene_from_dict(
        {
            "robot": {"position": [0.0, 0.0]},
            "objects": [
                {"name": "table", "kind": "table", "size": [0.7, 0.7, 0.5], "pose": {"position": [2.0, 0.0, 0.25]}},
                {"name": "box", "kind": "box", "size": [0.3, 0.3, 0.3], "pose": {"position": [2.0, 0.0, 0.65]}},
            ],
        }
    )
    (f,) = prop_footprints(scene)
    assert np.allclose(f.centre, [2.0, 0.0]) and np.allclose(f.half, [0.35, 0.35])


def test_a_movable_objects_footprint_covers_it_upright_turned_or_on_its_side():
    from oc_drake.planning.routes import object_footprint
    from oc_drake.spatial import axis_angle_to_rotation, quat_multiply, rotation_to_quat, yaw_quaternion

    half = np.array([0.2, 0.1, 0.05])
    upright = object_footprint(np.array([1.0, 2.0, 0.05, *yaw_quaternion(0.3)]), half)
    assert np.allclose(upright.centre, [1.0, 2.0]) and np.allclose(upright.half, [0.2, 0.1])
    assert upright.contains(np.array([1.0, 2.0]) + 0.19 * np.array([np.cos(0.3), np.sin(0.3)]), 0.0)
    # On its side (rolled 90 degrees about its x axis): its 0.05 m half height now lies across the floor.
    rolled = rotation_to_quat(axis_angle_to_rotation(np.array([1.0, 0.0, 0.0]), np.pi / 2))
    side = object_footprint(np.array([0.0, 0.0, 0.1, *quat_multiply(yaw_quaternion(0.5), rolled)]), half)
    assert np.allclose(side.half, [0.2, 0.05], atol=1e-9)
    # On its end (pitched 90 degrees): its x axis points up, the footprint takes the y axis's heading.
    pitched = rotation_to_quat(axis_angle_to_rotation(np.array([0.0, 1.0, 0.0]), np.pi / 2))
    end = object_footprint(np.array([0.0, 0.0, 0.2, *pitched]), half)
    assert np.allclose(sorted(end.half), [0.05, 0.1], atol=1e-9)


def test_the_walk_to_the_next_box_goes_round_the_box_just_put_down():
    """stack-boxes eval seed 0 #2: the robot, at the first box it just put down, walked through it to the second."""
    from oc_drake.evaluation.protocol import build, episode
    from oc_drake.planning.goals import object_states_from_scene, robot_state_from_scene
    from oc_drake.planning.routes import object_footprint
    from oc_drake.planning.task_planner import TaskPlanner

    scene, task = build(episode("stack-boxes", 0, 2))
    d = scene.to_dict()
    # The state the log showed at the end of stage 0: box0 at the stack, the robot just behind it.
    d["robot"]["position"], d["robot"]["yaw"] = [1.242, -0.03], 1.257
    box0 = next(o for o in d["objects"] if o["name"] == "box0")
    box0["pose"]["position"] = [1.28, 0.465, box0["pose"]["position"][2]]
    box0["pose"]["quaternion"] = [0.735, 0.0, 0.0, 0.678]
    scene = scene_from_dict(d)
    assert task.stages[1].object == "box1"
    objects = object_states_from_scene(scene)
    ref = TaskPlanner(scene, task).plan_stage(1, robot_state_from_scene(scene), objects)
    f = object_footprint(objects.pose("box0"), np.array(scene.object("box0").half_extents))
    names = [ref.phase_names[p] for p in ref.phase]
    walk = [k for k, n in enumerate(names) if n in ("approach", "waypoint")]
    assert walk
    # The pelvis keeps the legs' half width off the box all the way (it starts 0.5 m behind it).
    inside = [k for k in walk if f.contains(ref.pelvis_position[k, :2], 0.1)]
    assert not inside, f"the walk passes over box0 at frames {inside[:3]}..."
    # And the plan reaches box1 (the walk ends at its grasp stance).
    box1 = objects.pose("box1")[:2]
    assert np.linalg.norm(ref.pelvis_position[walk[-1], :2] - box1) < 0.6
