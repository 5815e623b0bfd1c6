"""The rotation helpers of `oc_drake.spatial` against scipy's `Rotation` and hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from oc_drake.spatial import (
    axis_angle_to_rotation,
    quat_multiply,
    quat_to_rotation,
    quat_to_rotation_entries,
    rotation_angle,
    rotation_error,
    rotation_from_6d,
    rotation_log,
    rotation_to_6d,
    rotation_to_quat,
    rotation_vector,
    rotation_vector_between,
    slerp,
    wrap_angle,
    yaw_of_quat,
    yaw_quaternion,
)

N = 200


def _wxyz(r: Rotation) -> np.ndarray:
    """scipy's scalar-last quaternions as (w, x, y, z)."""
    return np.roll(r.as_quat(), 1, axis=-1)


def _scipy(q: np.ndarray) -> Rotation:
    """(w, x, y, z) quaternions as a scipy `Rotation` (scalar last)."""
    return Rotation.from_quat(np.roll(np.asarray(q), -1, axis=-1))


def _unit(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _same_rotation_vector(v: np.ndarray, ref: np.ndarray, atol: float) -> None:
    """Equal rotation vectors; at a half turn ``v`` and ``-v`` are the same rotation."""
    for a, b in zip(np.atleast_2d(v), np.atleast_2d(ref), strict=True):
        if abs(np.linalg.norm(b) - np.pi) < 1e-6:
            assert min(np.abs(a - b).max(), np.abs(a + b).max()) < atol, (a, b)
        else:
            np.testing.assert_allclose(a, b, rtol=0, atol=atol)


# -- quaternions and matrices -------------------------------------------------------------------


def test_quat_to_rotation_matches_scipy():
    r = Rotation.random(N, random_state=0)
    np.testing.assert_allclose(quat_to_rotation(_wxyz(r)), r.as_matrix(), rtol=0, atol=1e-14)


def test_quat_to_rotation_entries_equal_the_array_form():
    r = Rotation.random(N, random_state=1)
    for q, R in zip(_wxyz(r), r.as_matrix(), strict=True):
        np.testing.assert_allclose(np.reshape(quat_to_rotation_entries(*q.tolist()), (3, 3)), R, rtol=0, atol=1e-14)


def test_rotation_to_quat_matches_scipy_with_w_non_negative():
    r = Rotation.random(N, random_state=2)
    q = rotation_to_quat(r.as_matrix())
    ref = _wxyz(r)
    ref *= np.where(ref[:, :1] < 0, -1.0, 1.0)
    np.testing.assert_allclose(q, ref, rtol=0, atol=1e-12)
    assert np.all(q[:, 0] >= 0)


def test_six_d_rotation_round_trips_and_gram_schmidt_repairs_noise():
    R = Rotation.random(100, random_state=6).as_matrix()
    np.testing.assert_allclose(rotation_from_6d(rotation_to_6d(R)), R, rtol=0, atol=1e-12)
    noisy = rotation_to_6d(R) + np.random.default_rng(6).normal(scale=1e-3, size=(100, 6))
    Rn = rotation_from_6d(noisy)
    np.testing.assert_allclose(np.linalg.det(Rn), 1.0, atol=1e-12)
    np.testing.assert_allclose(Rn.transpose(0, 2, 1) @ Rn, np.broadcast_to(np.eye(3), Rn.shape), atol=1e-12)
    np.testing.assert_allclose(Rn[:, :, 0], noisy[:, :3] / np.linalg.norm(noisy[:, :3], axis=1, keepdims=True), atol=1e-15)


# -- the rotation logarithm -------------------------------------------------------------------


def test_rotation_log_matches_scipy_for_random_rotations():
    r = Rotation.random(N, random_state=3)
    np.testing.assert_allclose(rotation_log(r.as_matrix()), r.as_rotvec(), rtol=0, atol=1e-12)


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-9, 1e-6, 0.3, 2.0, np.pi - 1e-4, np.pi - 1e-7, np.pi])
def test_rotation_log_near_zero_and_near_a_half_turn(angle):
    axes = _unit(np.random.default_rng(4), 20)
    R = axis_angle_to_rotation(axes, np.full(20, angle))
    v = rotation_log(R)
    ref = Rotation.from_matrix(R).as_rotvec()
    _same_rotation_vector(v, ref, atol=1e-7 if angle > 3 else 1e-12)
    # The angle itself, against the hand value; near 0 it must be accurate relative to itself.
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), angle, rtol=1e-6, atol=1e-7 if angle > 3 else 0)
    if angle > 0:  # the axis, up to sign at a half turn
        cos_axis = np.abs(np.sum(v * axes, axis=1)) / np.linalg.norm(v, axis=1)
        np.testing.assert_allclose(cos_axis, 1.0, atol=1e-6)


def test_rotation_log_is_the_scalar_form_row_by_row_and_checks_its_shape():
    R = Rotation.random(30, random_state=5).as_matrix().reshape(5, 6, 3, 3)
    v = rotation_log(R)
    assert v.shape == (5, 6, 3)
    for i in range(5):
        for j in range(6):
            assert tuple(v[i, j]) == rotation_vector(*R[i, j].ravel().tolist())
    with pytest.raises(ValueError, match="R: expected"):
        rotation_log(np.eye(4))


def test_rotation_error_is_the_world_frame_rotation_vector_between():
    a, b = Rotation.random(N, random_state=7), Rotation.random(N, random_state=8)
    ref = (a * b.inv()).as_rotvec()
    for k in range(N):
        Ra, Rb = a[k].as_matrix(), b[k].as_matrix()
        np.testing.assert_allclose(rotation_error(Ra, Rb), ref[k], rtol=0, atol=1e-12)
        np.testing.assert_allclose(rotation_vector_between(Ra.ravel().tolist(), Rb.ravel().tolist()), ref[k], rtol=0, atol=1e-12)
    # A half turn and a tiny turn on top of a random rotation.
    base = b[0].as_matrix()
    for angle in (np.pi, 1e-9):
        turn = axis_angle_to_rotation(np.array([0.0, 0.6, 0.8]), angle)
        _same_rotation_vector(rotation_error(turn @ base, base), np.array([0.0, 0.6, 0.8]) * angle, atol=1e-9 * max(angle, 1e-3))


# -- the angle between quaternions -----------------------------------------------------------


def test_rotation_angle_matches_scipy_and_ignores_the_sign_of_q():
    q0, q1 = _wxyz(Rotation.random(N, random_state=9)), _wxyz(Rotation.random(N, random_state=10))
    ref = (_scipy(q0).inv() * _scipy(q1)).magnitude()
    np.testing.assert_allclose(rotation_angle(q0, q1), ref, rtol=0, atol=1e-12)
    a = rotation_angle(q0, q1)
    for s0, s1 in ((-1, 1), (1, -1), (-1, -1)):
        np.testing.assert_allclose(rotation_angle(s0 * q0, s1 * q1), a, rtol=0, atol=1e-15)
    np.testing.assert_allclose(rotation_angle(q1, q0), a, rtol=0, atol=1e-15)  # symmetric in its arguments
    assert np.all((a >= 0) & (a <= np.pi))


@pytest.mark.parametrize("angle", [1e-9, 1e-6, np.pi - 1e-7, np.pi])
def test_rotation_angle_near_zero_and_near_a_half_turn(angle):
    q0 = _wxyz(Rotation.random(20, random_state=11))
    axes = _unit(np.random.default_rng(12), 20)
    turn = np.column_stack([np.full(20, math.cos(angle / 2)), math.sin(angle / 2) * axes])
    q1 = quat_multiply(q0, turn)
    # acos(|w|) would give 0 or ~1e-8 here: atan2 keeps the relative accuracy.
    np.testing.assert_allclose(rotation_angle(q0, q1), angle, rtol=1e-6)
    np.testing.assert_allclose(rotation_angle(q0, -q1), angle, rtol=1e-6)


def test_rotation_angle_batch_equals_row_by_row():
    q0, q1 = _wxyz(Rotation.random(50, random_state=13)), _wxyz(Rotation.random(50, random_state=14))
    batch = rotation_angle(q0, q1)
    rows = np.array([float(rotation_angle(a, b)) for a, b in zip(q0, q1, strict=True)])
    np.testing.assert_array_equal(batch, rows)  # bit for bit
    assert rotation_angle(q0[0], q1[0]).shape == ()
    # Broadcasting: one start against a (T, M) grid.
    grid = rotation_angle(q0[:1].reshape(1, 1, 4), q1.reshape(5, 10, 4))
    assert grid.shape == (5, 10)
    np.testing.assert_array_equal(grid.ravel(), [float(rotation_angle(q0[0], b)) for b in q1])


# -- yaw and wrapping --------------------------------------------------------------------------


def test_wrap_angle_is_half_open_at_minus_pi():
    values = [np.pi, -np.pi, 3 * np.pi, -3 * np.pi, 0.5, -0.5, 2 * np.pi, 0.0, 7.0]
    expected = [-np.pi, -np.pi, -np.pi, -np.pi, 0.5, -0.5, 0.0, 0.0, 7.0 - 2 * np.pi]
    np.testing.assert_allclose(wrap_angle(values), expected, rtol=0, atol=1e-12)
    assert float(wrap_angle(np.pi)) == -np.pi and float(wrap_angle(-np.pi)) == -np.pi
    a = np.linspace(-20, 20, 1001)
    w = wrap_angle(a)
    assert np.all(w >= -np.pi) and np.all(w < np.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12)
    np.testing.assert_allclose(np.sin(w), np.sin(a), atol=1e-12)
    np.testing.assert_array_equal(w, [float(wrap_angle(float(x))) for x in a])  # batch equals per-value


def test_yaw_of_quat_is_the_known_yaw_and_scipys_heading():
    yaws = np.random.default_rng(15).uniform(-np.pi, np.pi, N)
    np.testing.assert_allclose(yaw_of_quat(yaw_quaternion(yaws)), np.arctan2(np.sin(yaws), np.cos(yaws)), rtol=0, atol=1e-12)
    # Any rotation: the heading of its x axis, scipy's first intrinsic z-y-x angle.
    r = Rotation.random(N, random_state=16)
    q = _wxyz(r)
    ref = r.as_euler("ZYX")[:, 0]
    np.testing.assert_allclose(yaw_of_quat(q), ref, rtol=0, atol=1e-9)
    # Need not be normalised, and q and -q give one yaw.
    np.testing.assert_allclose(yaw_of_quat(-2.5 * q), ref, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(yaw_of_quat(q), [float(yaw_of_quat(row)) for row in q])


# -- slerp -------------------------------------------------------------------------------------


def _same_quaternions(a: np.ndarray, b: np.ndarray, atol: float) -> None:
    flip = np.where(np.sum(a * b, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    np.testing.assert_allclose(a, flip * b, rtol=0, atol=atol)


def test_slerp_matches_scipy():
    alpha = np.linspace(0, 1, 21)
    q0s, q1s = _wxyz(Rotation.random(20, random_state=17)), _wxyz(Rotation.random(20, random_state=18))
    for q0, q1 in zip(q0s, q1s, strict=True):
        ref = _wxyz(Slerp([0.0, 1.0], _scipy(np.stack([q0, q1])))(alpha))
        _same_quaternions(slerp(q0, q1, alpha), ref, atol=1e-12)
        np.testing.assert_allclose(slerp(q0, -q1, alpha), slerp(q0, q1, alpha), atol=1e-12)  # q1, -q1: one path


def test_slerp_is_shortest_path_with_constant_rate():
    rng = np.random.default_rng(0)
    alpha = np.linspace(0, 1, 21)
    for _ in range(20):
        q0, q1 = _wxyz(Rotation.random(random_state=rng)), _wxyz(Rotation.random(random_state=rng))
        path = slerp(q0, q1, alpha)
        total = float(rotation_angle(q0, q1))
        assert total <= np.pi + 1e-12  # never the long way round
        np.testing.assert_allclose(rotation_angle(q0, path), alpha * total, atol=1e-9)  # constant angular rate
        np.testing.assert_allclose(rotation_angle(path[:-1], path[1:]), total / 20, atol=1e-9)
        assert float(rotation_angle(path[-1], q1)) < 1e-9 and float(rotation_angle(path[0], q0)) < 1e-9


def test_slerp_takes_the_short_way_for_a_yaw_of_350_degrees():
    q0, q1 = yaw_quaternion(0.0), yaw_quaternion(np.deg2rad(350))
    mid = slerp(q0, q1, np.array([0.5]))[0]
    assert float(rotation_angle(mid, yaw_quaternion(np.deg2rad(-5)))) < 1e-9


def test_slerp_between_nearly_equal_quaternions():
    q0 = _wxyz(Rotation.random(random_state=19))
    q1 = quat_multiply(q0, [math.cos(5e-10), math.sin(5e-10), 0.0, 0.0])  # 1e-9 rad apart
    alpha = np.linspace(0, 1, 5)
    path = slerp(q0, q1, alpha)
    np.testing.assert_allclose(np.linalg.norm(path, axis=1), 1.0, atol=1e-15)
    _same_quaternions(path, _wxyz(Slerp([0.0, 1.0], _scipy(np.stack([q0, q1])))(alpha)), atol=1e-15)
