"""Where a box let go over a support comes to rest (`oc_drake.planning.landing`): hand-computed tips and properties."""

from __future__ import annotations

import math

import numpy as np
import pytest

from oc_drake.planning.landing import BALANCE_MARGIN, balancing, box_corners, landing_pose
from oc_drake.spatial import axis_angle_to_rotation, quat_multiply, quat_to_rotation, rotation_to_quat, yaw_quaternion

HALF = np.array([0.17, 0.12, 0.15])
"""Half depth (x), width (y) and height (z) of the box, m."""


def _pitched(theta: float, position=(1.0, 2.0, 0.4), yaw: float = 0.0) -> np.ndarray:
    """A box turned ``theta`` about its y axis (top toward +x for theta > 0), then ``yaw`` about z."""
    q = quat_multiply(yaw_quaternion(yaw), rotation_to_quat(axis_angle_to_rotation(np.array([0.0, 1.0, 0.0]), theta)))
    return np.array([*position, *q])


@pytest.mark.parametrize("theta", [math.radians(d) for d in (10.0, 25.0, 40.0, 46.0, -30.0)])
def test_a_pitched_box_tips_over_its_lowest_edge(theta):
    """Hand-computed: the lowest bottom edge stays put and the centre ends half the depth inside it.

    At 46 degrees the front face points further down than the bottom, but the centre still lies on the
    bottom's side of the edge (the box topples forward only past atan(0.17 / 0.15) = 48.6 degrees).
    """
    a, c = HALF[0], HALF[2]
    landed = landing_pose(_pitched(theta), HALF, 0.05)
    # The lowest bottom edge of the box turned by theta about y lies at x = a cos(theta) - c sin(theta)
    # from the centre (for theta < 0, the edge on the other side: -a cos(theta) - c sin(theta)).
    s = math.copysign(1.0, theta)
    edge_x = 1.0 + s * a * math.cos(theta) - c * math.sin(theta)
    np.testing.assert_allclose(landed[:3], [edge_x - s * a, 2.0, 0.05 + c], atol=1e-12)
    np.testing.assert_allclose(quat_to_rotation(landed[3:]), np.eye(3), atol=1e-12)  # level, heading kept


def test_a_level_box_lands_below_where_it_is_and_height_does_not_matter():
    level = np.array([0.3, -0.2, 0.9, 1.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(landing_pose(level, HALF, 0.0), [0.3, -0.2, 0.15, 1.0, 0.0, 0.0, 0.0], atol=1e-12)
    high, low = _pitched(0.5, position=(1.0, 2.0, 1.2)), _pitched(0.5, position=(1.0, 2.0, 0.35))
    np.testing.assert_allclose(landing_pose(high, HALF, 0.0), landing_pose(low, HALF, 0.0), atol=1e-12)


def test_landing_turns_with_the_scene_about_the_vertical():
    theta, yaw = math.radians(30.0), 1.1
    pose = _pitched(theta, position=(0.0, 0.0, 0.4))
    turned = _pitched(theta, position=(0.0, 0.0, 0.4), yaw=yaw)
    R = quat_to_rotation(yaw_quaternion(yaw))
    expected = landing_pose(pose, HALF, 0.0)
    got = landing_pose(turned, HALF, 0.0)
    np.testing.assert_allclose(got[:3], R @ expected[:3], atol=1e-12)
    np.testing.assert_allclose(quat_to_rotation(got[3:]), R @ quat_to_rotation(expected[3:]), atol=1e-12)


def test_a_box_turned_past_half_a_right_angle_falls_onto_its_side():
    landed = landing_pose(_pitched(math.radians(60.0)), HALF, 0.0)
    R = quat_to_rotation(landed[3:])
    np.testing.assert_allclose(abs(R[2, 0]), 1.0, atol=1e-12)  # its x axis now vertical
    assert landed[2] == pytest.approx(HALF[0])  # resting on an x face
    assert box_corners(landed, HALF)[:, 2].min() == pytest.approx(0.0, abs=1e-12)


def test_landing_takes_a_batch():
    poses = np.stack([_pitched(t) for t in (0.0, 0.3, -0.6)])
    batch = landing_pose(poses, HALF, np.array([0.0, 0.1, 0.2]))
    assert batch.shape == (3, 7)
    for i, (t, top) in enumerate(zip((0.0, 0.3, -0.6), (0.0, 0.1, 0.2), strict=True)):
        np.testing.assert_allclose(batch[i], landing_pose(_pitched(t), HALF, top), atol=1e-12)
    corners = box_corners(poses, HALF)
    assert corners.shape == (3, 8, 3)
    np.testing.assert_allclose(corners[0, :, 2].min(), 0.4 - HALF[2], atol=1e-12)


def test_a_box_balances_only_with_its_centre_over_the_edge_it_stands_on():
    critical = math.atan2(HALF[0], HALF[2])  # turned about y by this, the centre stands over the lower edge
    for theta, expected in ((critical, True), (critical - 0.5 * BALANCE_MARGIN, True), (critical + 0.5 * BALANCE_MARGIN, True),
                            (critical - 2 * BALANCE_MARGIN, False), (critical + 2 * BALANCE_MARGIN, False), (0.3, False)):  # fmt: skip
        assert bool(balancing(_pitched(theta), HALF)) == expected, math.degrees(theta)
    # Either side of the balance, the box falls onto a different face.
    before = landing_pose(_pitched(critical - 2 * BALANCE_MARGIN), HALF, 0.0)
    after = landing_pose(_pitched(critical + 2 * BALANCE_MARGIN), HALF, 0.0)
    assert before[2] == pytest.approx(HALF[2]) and after[2] == pytest.approx(HALF[0])
    assert balancing(np.stack([_pitched(critical), _pitched(0.0)]), HALF).tolist() == [True, False]
