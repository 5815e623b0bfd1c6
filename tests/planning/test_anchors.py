"""`ObjectGeometry` of a box resting on any of its faces (`spatial.upright_frame`)."""

from __future__ import annotations

import numpy as np

from oc_drake.planning.anchors import ObjectGeometry
from oc_drake.spatial import axis_angle_to_rotation, quat_to_rotation, rotation_to_quat, upright_frame


def _corners(R: np.ndarray, half: np.ndarray) -> np.ndarray:
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
    c = (signs * half) @ R.T
    return c[np.lexsort(np.round(c, 9).T)]


def test_an_upright_box_keeps_its_frame():
    R = axis_angle_to_rotation(np.array([0.0, 0.0, 1.0]), 0.7) @ axis_angle_to_rotation(np.array([1.0, 0.0, 0.0]), 0.3)
    half = np.array([0.1, 0.2, 0.3])
    out, h = upright_frame(R, half)
    assert out is R and h is half


def test_any_resting_face_is_relabelled_to_the_same_box_with_z_up():
    rng = np.random.default_rng(5)
    half = np.array([0.1, 0.2, 0.3])
    for _ in range(200):
        axis = rng.normal(size=3)
        R = axis_angle_to_rotation(axis / np.linalg.norm(axis), rng.uniform(0, np.pi))
        out, h = upright_frame(R, half)
        np.testing.assert_allclose(out.T @ out, np.eye(3), atol=1e-12)
        assert np.linalg.det(out) > 0.999
        assert out[2, 2] >= 1 / np.sqrt(3) - 1e-12  # z is the axis nearest up, pointing up
        assert out[2, 2] == np.abs(R[2]).max()
        np.testing.assert_allclose(_corners(out, h), _corners(R, half), atol=1e-9)  # the same box


def test_a_box_lying_on_its_side_has_the_height_and_horizontal_axes_of_how_it_rests():
    # Size 0.4 x 0.2 x 0.34 turned 90 degrees about x: it rests on a 0.4 x 0.34 face, 0.2 high.
    q = rotation_to_quat(axis_angle_to_rotation(np.array([1.0, 0.0, 0.0]), np.pi / 2))
    geo = ObjectGeometry.from_pose("box", np.array([1.0, 0.0, 0.1, *q]), np.array([0.2, 0.1, 0.17]))
    assert abs(geo.height - 0.2) < 1e-9
    assert abs(geo.bottom) < 1e-9
    for i in (0, 1):
        a = geo.rotation[:, i]
        assert abs(a[2]) < 1e-9  # both horizontal axes lie on the floor
    np.testing.assert_allclose(sorted(geo.half_extents[:2]), [0.17, 0.2])
    # A ball is never relabelled.
    ball = ObjectGeometry.from_pose("ball", np.array([0.0, 0.0, 0.1, *q]), np.array([0.1, 0.1, 0.1]))
    np.testing.assert_allclose(ball.rotation, quat_to_rotation(q))


def _suitcase(yaw: float) -> ObjectGeometry:
    R = axis_angle_to_rotation(np.array([0.0, 0.0, 1.0]), yaw)
    return ObjectGeometry("suitcase", np.array([1.0, 2.0, 0.35]), R, np.array([0.17, 0.25, 0.35]))


def test_a_push_goes_straight_when_the_goal_is_near_a_face_normal_and_in_two_legs_along_normals_otherwise():
    from oc_drake.planning.anchors import PUSH_DIRECT_MAX_ANGLE, push_legs

    rng = np.random.default_rng(3)
    for _ in range(200):
        yaw = float(rng.uniform(-np.pi, np.pi))
        obj = _suitcase(yaw)
        c = obj.position[:2]
        bearing = float(rng.uniform(-np.pi, np.pi))
        distance = float(rng.uniform(0.1, 2.0))
        goal = c + distance * np.array([np.cos(bearing), np.sin(bearing)])
        legs = push_legs(obj, goal)
        np.testing.assert_allclose(legs[-1], goal, atol=1e-12)  # the last leg ends at the goal
        normals = [s * obj.axis(i) for i in (0, 1) for s in (1.0, -1.0)]
        off = min(np.arccos(np.clip(n @ (goal - c) / distance, -1, 1)) for n in normals)  # from the nearest normal
        if off <= PUSH_DIRECT_MAX_ANGLE:
            assert len(legs) == 1
            continue
        assert len(legs) == 2
        # Each leg moves the suitcase forward along one face's normal, the two faces adjacent.
        first, second = legs[0] - c, legs[1] - legs[0]
        n1 = max(normals, key=lambda n: float(n @ first))
        n2 = max(normals, key=lambda n: float(n @ second))
        np.testing.assert_allclose(first, n1 * np.linalg.norm(first), atol=1e-9)
        np.testing.assert_allclose(second, n2 * np.linalg.norm(second), atol=1e-9)
        assert abs(float(n1 @ n2)) < 1e-9
        assert np.linalg.norm(first) <= np.linalg.norm(second) + 1e-9  # sideways first, the last along the best face
    # Exactly along a face's normal, and 9 and 11 degrees off it.
    obj = _suitcase(0.0)
    for degrees, count in ((0.0, 1), (9.0, 1), (11.0, 2)):
        a = np.radians(degrees)
        assert len(push_legs(obj, obj.position[:2] + 1.2 * np.array([np.cos(a), np.sin(a)]))) == count
