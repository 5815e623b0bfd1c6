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
