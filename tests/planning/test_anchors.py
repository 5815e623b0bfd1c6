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
