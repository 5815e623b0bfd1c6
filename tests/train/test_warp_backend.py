"""`train.env.warp_backend`: the mujoco_warp backend against the CPU backend at small N; the CPU path never imports warp."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch

from oc_drake.actions import absolute_targets
from oc_drake.models.mujoco_builder import build_mujoco_model
from oc_drake.models.scene import default_scene


def test_the_cpu_path_does_not_import_warp():
    code = (
        "import sys, train.env.backend, train.env.env, train.env.episodes, train.bench; "
        "bad = [m for m in ('warp', 'mujoco_warp') if m in sys.modules]; print(bad); sys.exit(1 if bad else 0)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr


@pytest.mark.slow  # the first use compiles mujoco_warp's kernels for the CPU device: minutes on these machines
def test_warp_matches_the_cpu_backend_at_small_n():
    pytest.importorskip("mujoco_warp", reason="mujoco-warp is not installed (the optional 'gpu' extra)")
    from train.env.backend import CpuBackend
    from train.env.env import EnvConfig, TrackingEnv
    from train.env.episodes import StandSource
    from train.env.warp_backend import WarpBackend

    spec = default_scene()
    scene = build_mujoco_model(spec)
    n = 3
    warp_backend = WarpBackend([scene] * n)
    cpu = CpuBackend([scene] * n, threads=0)
    rng = np.random.default_rng(0)
    ctrl = np.stack([absolute_targets(rng.normal(0.0, 0.2, 29)) for _ in range(n)])
    qpos = cpu.qpos().copy()
    qpos[:, 7:36] += rng.uniform(-0.03, 0.03, (n, 29))
    for b in (warp_backend, cpu):
        b.reset(np.arange(n), qpos, np.zeros((n, scene.model.nv)))
    np.testing.assert_allclose(warp_backend.body_poses()[0], cpu.body_poses()[0], atol=1e-5)
    for _ in range(5):
        warp_backend.step(ctrl, 4)
        cpu.step(ctrl, 4)
    np.testing.assert_allclose(warp_backend.qpos(), cpu.qpos(), atol=1e-4)
    np.testing.assert_allclose(warp_backend.qvel(), cpu.qvel(), atol=5e-3)
    for a, b in zip(warp_backend.body_poses(), cpu.body_poses(), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-4)
    np.testing.assert_array_equal(warp_backend.contacts(), cpu.contacts())
    np.testing.assert_allclose(warp_backend.actuator_force(), cpu.actuator_force(), atol=1e-2)
    # per-world fields on the device
    friction = warp_backend.model_field("geom_friction")
    friction[2, :, 0] = 0.3
    warp_backend.set_model_field("geom_friction", friction[2:], np.array([2]))
    np.testing.assert_allclose(
        warp_backend.model_field("geom_friction")[:, 0, 0], [spec.floor.friction, spec.floor.friction, 0.3], atol=1e-6
    )
    with pytest.raises(KeyError, match="per world"):
        warp_backend.set_model_field("dof_damping", np.zeros((1, scene.model.nv)), np.array([0]))
    # the env on either backend: the same observations to float32 rounding
    envs = [
        TrackingEnv(b, StandSource(spec), EnvConfig()) for b in (WarpBackend([scene] * 2), CpuBackend([scene] * 2, threads=0))
    ]
    observations = [env.reset() for env in envs]
    torch.testing.assert_close(observations[0]["policy"], observations[1]["policy"], atol=1e-4, rtol=0)
    gen = torch.Generator().manual_seed(0)
    for _ in range(5):
        action = torch.randn(2, 29, generator=gen) * 0.3
        observations = [env.step(action)[0] for env in envs]
    torch.testing.assert_close(observations[0]["policy"], observations[1]["policy"], atol=1e-2, rtol=0)


@pytest.mark.slow  # compiles mujoco_warp's kernels on a machine without them cached
def test_warp_takes_scenes_first_controls_and_the_randomization_like_the_cpu_backend():
    pytest.importorskip("mujoco_warp", reason="mujoco-warp is not installed (the optional 'gpu' extra)")
    from oc_drake.models.scene import scene_from_dict
    from oc_drake.planning.scenarios import random_scenario
    from train.env.backend import CpuBackend
    from train.env.domain import WRITTEN_FIELDS, PaperRandomization
    from train.env.env import EnvConfig, TrackingEnv
    from train.env.episodes import StandSource
    from train.env.warp_backend import WarpBackend

    spec = random_scenario("carry-box", 0)[0]
    a = build_mujoco_model(spec)
    other = {"name": "box", "kind": "box", "size": [0.2, 0.3, 0.25], "mass": 3.0, "pose": {"position": [0.9, 0.1, 0.125]}}
    b = build_mujoco_model(scene_from_dict({"objects": [other]}))
    warp_backend = WarpBackend([a, a], device="cpu")
    warp_backend.set_world_scenes(np.array([1]), [b])
    cpu = CpuBackend([a, b], threads=0)
    rng = np.random.default_rng(0)
    first, ctrl = (np.stack([absolute_targets(rng.normal(0, 0.2, 29)) for _ in range(2)]) for _ in range(2))
    q, v = cpu.qpos().copy(), cpu.qvel().copy()
    for backend in (warp_backend, cpu):
        backend.reset(np.arange(2), q, v)
        for _ in range(3):
            backend.step(ctrl, 4, first_ctrl=first)
    np.testing.assert_allclose(warp_backend.qpos(), cpu.qpos(), atol=5e-4)  # measured 1.2e-4 (float32, warm starts)
    envs = [
        TrackingEnv(backend, StandSource(spec), EnvConfig(), randomization=PaperRandomization(3))
        for backend in (WarpBackend([a] * 3, device="cpu"), CpuBackend([a] * 3, threads=0))
    ]
    for env in envs:
        env.reset()
    for name in WRITTEN_FIELDS:
        np.testing.assert_allclose(
            envs[0].backend.model_field(name).astype(float), envs[1].backend.model_field(name).astype(float), rtol=1e-5, atol=1e-5
        )
    for _ in range(5):
        observations = [env.step(torch.zeros(3, 29))[0] for env in envs]
    torch.testing.assert_close(observations[0]["policy"], observations[1]["policy"], atol=2e-3, rtol=0)  # measured 4e-4
