"""The float-by-float servo functions of `oc_drake.assist` equal their numpy reference forms."""

from __future__ import annotations

import numpy as np
import pytest

from oc_drake.assist import AssistGains, _clip_norm, pelvis_wrench, rotation_error
from oc_drake.spatial import quat_to_rotation


def _reference_clip_norm(v, bound):
    n = float(np.linalg.norm(v))
    return v * (bound / n) if n > bound else v


def _reference_rotation_error(R_desired, R):
    E = R_desired @ R.T
    angle = float(np.arccos(np.clip((np.trace(E) - 1.0) / 2.0, -1.0, 1.0)))
    axis = np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])
    s = float(np.linalg.norm(axis))
    if s < 1e-9:
        if angle < 1.0:
            return np.zeros(3)
        M = (E + np.eye(3)) / 2.0
        i = int(np.argmax(np.diag(M)))
        return M[:, i] / np.sqrt(M[i, i]) * angle
    return axis / s * angle


def _reference_pelvis_wrench(target, elapsed_s, position, quaternion, linear_velocity, angular_velocity, torso_position, gains):
    p_t = target[0:3] + target[7:10] * elapsed_s
    force = gains.kp_force * (p_t - position) + gains.kd_force * (target[7:10] - linear_velocity)
    err = _reference_rotation_error(quat_to_rotation(target[3:7]), quat_to_rotation(quaternion)) + target[10:13] * elapsed_s
    rate = target[10:13] - angular_velocity
    r = np.asarray(torso_position, dtype=float) - position
    axis = r / max(float(np.linalg.norm(r)), 1e-9)
    tilt = gains.kp_tilt * err + gains.kd_tilt * rate
    tilt = tilt - (tilt @ axis) * axis
    yaw = gains.kp_yaw * err + gains.kd_yaw * rate
    yaw = (yaw @ axis) * axis
    total = tilt + yaw
    n = float(np.linalg.norm(total))
    if n > gains.max_torque:
        tilt, yaw, total = tilt * (gains.max_torque / n), yaw * (gains.max_torque / n), total * (gains.max_torque / n)
    couple = np.cross(tilt, r) / max(float(r @ r), 1e-9)
    return _reference_clip_norm(force, gains.max_force), total, couple, yaw


def _unit(v):
    return v / np.linalg.norm(v)


def _random_rotation(rng):
    return quat_to_rotation(_unit(rng.normal(size=4)))


@pytest.mark.parametrize("seed", range(3))
def test_rotation_error_equals_the_matrix_form(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(200):
        R = _random_rotation(rng)
        for R_desired in (_random_rotation(rng), R @ quat_to_rotation(_unit(np.r_[1.0, 1e-3 * rng.normal(size=3)]))):
            np.testing.assert_allclose(rotation_error(R_desired, R), _reference_rotation_error(R_desired, R), rtol=0, atol=1e-9)
    R = _random_rotation(rng)
    np.testing.assert_array_equal(rotation_error(R, R), np.zeros(3))
    half = quat_to_rotation(np.array([0.0, 0.0, 0.6, 0.8]))  # a half turn about (0, 0.6, 0.8)
    np.testing.assert_allclose(rotation_error(half, np.eye(3)), _reference_rotation_error(half, np.eye(3)), rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.abs(rotation_error(half, np.eye(3))), np.pi * np.array([0.0, 0.6, 0.8]), atol=1e-6)


def test_clip_norm_equals_the_norm_form() -> None:
    rng = np.random.default_rng(7)
    for _ in range(100):
        v = rng.normal(size=3) * 10.0
        for bound in (0.0, 1.0, 10.0, 100.0):
            np.testing.assert_array_equal(_clip_norm(v, bound), _reference_clip_norm(v, bound))


@pytest.mark.parametrize("seed", range(3))
def test_pelvis_wrench_equals_the_numpy_form(seed: int) -> None:
    rng = np.random.default_rng(10 + seed)
    for gains in (AssistGains(), AssistGains(max_force=1e6, max_torque=1e6)):
        for _ in range(200):
            position = rng.normal(size=3)
            quaternion = _unit(rng.normal(size=4))
            # targets near the state (the servo's usual case) and far from it (the bounds act)
            near = _unit(quaternion + 0.05 * rng.normal(size=4))
            scale = rng.choice([0.01, 1.0])
            target = np.concatenate(
                [position + scale * rng.normal(size=3), near if scale < 0.1 else _unit(rng.normal(size=4)), rng.normal(size=6)]
            )
            args = (
                target,
                float(rng.uniform(0.0, 0.02)),
                position,
                quaternion,
                rng.normal(size=3),
                rng.normal(size=3),
                position + np.array([0.0, 0.0, 0.4]) + 0.05 * rng.normal(size=3),
                gains,
            )
            w = pelvis_wrench(*args)
            for got, want in zip((w.force, w.torque, w.couple_force, w.yaw_torque), _reference_pelvis_wrench(*args), strict=True):
                assert got.shape == (3,)
                np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
