"""`train.env.assist`: the batched pelvis wrench equals `oc_drake.assist.pelvis_wrench` world by world; the xfrc rows equal mj_applyFT."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from oc_drake.assist import AssistGains, AssistOutput, pelvis_wrench
from oc_drake.models.mujoco_builder import build_mujoco_model
from oc_drake.models.scene import default_scene
from oc_drake.spatial import quat_multiply
from train.env.assist import assist_xfrc, pelvis_wrench_batch


def _unit_quaternions(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _cases(rng, n=240):
    target = np.concatenate([rng.normal(0, 0.3, (n, 3)), _unit_quaternions(rng, n), rng.normal(0, 0.5, (n, 6))], axis=1)
    quat = _unit_quaternions(rng, n)
    # rotation errors exactly zero, tiny (the first-order branch), and half turns (the axis-from-column branch)
    quat[:30] = target[:30, 3:7]
    tiny = target[30:60, 3:7] + rng.normal(0, 1e-12, (30, 4))
    quat[30:60] = tiny / np.linalg.norm(tiny, axis=1, keepdims=True)
    axis = rng.normal(size=(30, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    quat[60:90] = quat_multiply(target[60:90, 3:7], np.concatenate([np.zeros((30, 1)), axis], axis=1))
    position = rng.normal(0, 0.3, (n, 3))
    position[90:120] += 2.0  # far from the target: the force is clipped
    velocity = rng.normal(0, 0.5, (n, 3))
    omega = rng.normal(0, 0.5, (n, 3))
    omega[120:150] *= 100.0  # the torque is clipped
    torso = position + np.array([0.0, 0.0, 0.4]) + rng.normal(0, 0.05, (n, 3))
    torso[150:155] = position[150:155]  # a degenerate pelvis-to-torso axis
    elapsed = rng.uniform(0.0, 0.02, n)
    return target, elapsed, position, quat, velocity, omega, torso


@pytest.mark.parametrize("gains", [AssistGains(), AssistGains(max_force=30.0, max_torque=5.0, kd_yaw=7.0)])
def test_batch_equals_pelvis_wrench_world_by_world(gains):
    rng = np.random.default_rng(0)
    target, elapsed, position, quat, velocity, omega, torso = _cases(rng)
    batch = pelvis_wrench_batch(target, elapsed, position, quat, velocity, omega, torso, gains)
    clipped_force = clipped_torque = 0
    for i in range(len(target)):
        one = pelvis_wrench(target[i], elapsed[i], position[i], quat[i], velocity[i], omega[i], torso[i], gains)
        for name in ("force", "torque", "couple_force", "yaw_torque"):
            expected = getattr(one, name)
            np.testing.assert_allclose(getattr(batch, name)[i], expected, rtol=1e-12, atol=1e-12 * (1 + np.abs(expected).max()))
        clipped_force += np.isclose(np.linalg.norm(one.force), gains.max_force)
        clipped_torque += np.isclose(np.linalg.norm(one.torque), gains.max_torque)
    assert clipped_force >= 30 and clipped_torque >= 30  # the clipped branches were exercised


def test_a_scalar_elapsed_time_broadcasts():
    rng = np.random.default_rng(1)
    target, _, position, quat, velocity, omega, torso = _cases(rng)
    a = pelvis_wrench_batch(target, 0.01, position, quat, velocity, omega, torso, AssistGains())
    b = pelvis_wrench_batch(target, np.full(len(target), 0.01), position, quat, velocity, omega, torso, AssistGains())
    np.testing.assert_array_equal(a.force, b.force)
    np.testing.assert_array_equal(a.torque, b.torque)


def test_xfrc_rows_equal_the_wrench_applied_at_the_body_origins():
    """MuJoCo's generalized force of the xfrc rows equals mj_applyFT of the assist's body wrenches at the origins."""
    scene = build_mujoco_model(default_scene())
    m = scene.model
    rng = np.random.default_rng(2)
    target, elapsed, position, quat, velocity, omega, torso = (a[200:204] for a in _cases(rng))
    wrench = pelvis_wrench_batch(target, elapsed, position, quat, velocity, omega, torso, AssistGains())
    scale = np.array([1.0, 0.5, 0.0, 2.0])
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in ("pelvis", "torso_link")]
    d = scene.make_data()
    for i in range(4):
        d.qpos[7:36] += rng.uniform(-0.2, 0.2, 29)
        d.qpos[3:7] = _unit_quaternions(rng, 1)[0]
        mujoco.mj_forward(m, d)
        R = d.xmat[ids].reshape(2, 3, 3)
        rows = assist_xfrc(wrench, scale, R[None, 0].repeat(4, 0), R[None, 1].repeat(4, 0), m.body_ipos[ids][None].repeat(4, 0))[
            i
        ]
        # MuJoCo's own mapping of xfrc_applied (at the centre of mass) into the smooth generalized force
        d.xfrc_applied[:] = 0.0
        d.xfrc_applied[ids] = rows
        d.qfrc_applied[:] = 0.0
        mujoco.mj_forward(m, d)
        with_xfrc = d.qfrc_smooth.copy()
        # the same wrench at the body origins, through mj_applyFT into qfrc_applied
        out = AssistOutput(
            wrench.force[i] * scale[i],
            wrench.torque[i] * scale[i],
            0.0,
            0.0,
            wrench.couple_force[i] * scale[i],
            wrench.yaw_torque[i] * scale[i],
        )
        expected = np.zeros(m.nv)
        for body, row in zip(ids, out.body_wrenches(), strict=True):
            mujoco.mj_applyFT(m, d, row[3:].copy(), row[:3].copy(), d.xpos[body].copy(), body, expected)
        d.xfrc_applied[:] = 0.0
        d.qfrc_applied[:] = expected
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(with_xfrc, d.qfrc_smooth, atol=1e-9 * (1 + np.abs(expected).max()))
        if scale[i] > 0:
            assert np.abs(expected).max() > 1e-3
