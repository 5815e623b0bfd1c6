"""`train.bench` and `train.device.gpu_bench`: the figures are there and consistent; the exported GPU model is current."""

from __future__ import annotations

import json
import statistics
import subprocess
import sys

import mujoco
import numpy as np

from train import bench
from train.device import gpu_bench
from train.env.backend import structure_key


def test_bench_json_figures(capsys):
    assert bench.main(["--json", "--worlds", "4", "--steps", "2", "--rounds", "3", "--compare-threads"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("env_steps_per_s", "raw_physics_steps_per_s", "ratio", "profile_ms", "threads_physics_steps_per_s"):
        assert key in out
    assert out["env_steps_per_s"] == statistics.median(out["env_steps_per_s_rounds"])
    ratios = [e / r for e, r in zip(out["env_steps_per_s_rounds"], out["raw_physics_steps_per_s_rounds"], strict=True)]
    assert abs(out["ratio"] - statistics.median(ratios)) < 2e-3
    assert out["profile_ms"]["physics"] > 0 and out["worlds"] == 4


def test_python_dash_m_train_bench_runs():
    result = subprocess.run(
        [sys.executable, "-m", "train.bench", "--json", "--worlds", "2", "--steps", "1", "--rounds", "1", "--assist"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout.strip().splitlines()[-1])["assist"] is True


def test_python_dash_m_train_bench_delegates_with_the_paper_reward_and_randomization():
    result = subprocess.run(
        [sys.executable, "-m", "train", "bench", "--json", "--worlds", "3", "--steps", "2", "--rounds", "1", "--randomization"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    out = json.loads(result.stdout.strip().splitlines()[-1])
    assert out["reward"] == "paper" and out["randomization"] is True and out["worlds"] == 3
    assert out["profile_ms"]["reward"] > 0 and "randomization" in out["profile_ms"]
    usage = subprocess.run([sys.executable, "-m", "train", "bench", "--help"], capture_output=True, text=True, timeout=120)
    assert usage.returncode == 0 and usage.stdout.startswith("usage: python -m train bench")


def test_host_only_times_the_env_without_physics(capsys):
    assert bench.main(["--host-only", "--json", "--worlds", "4", "--steps", "2", "--rounds", "1"]) == 0
    out = json.loads(capsys.readouterr().out)
    profile = out["profile_ms"]
    assert out["worlds"] == 4 and out["host_ms_per_step"] > 0
    assert profile["physics"] < 0.05 * sum(profile.values())  # the backend did not step
    assert profile["reward"] > 0 and profile["observation"] > 0


def test_the_exported_gpu_model_is_the_built_one(tmp_path):
    built = gpu_bench.build_scene()
    loaded = gpu_bench.load_exported()
    assert structure_key(loaded.model) == structure_key(built.model)
    for name in (
        "body_mass",
        "body_ipos",
        "body_inertia",
        "geom_size",
        "geom_friction",
        "geom_pos",
        "jnt_range",
        "actuator_gainprm",
        "actuator_biasprm",
        "dof_armature",
    ):
        np.testing.assert_allclose(
            getattr(loaded.model, name), getattr(built.model, name), rtol=1e-5, atol=1e-7, err_msg=name
        )  # MJCF keeps 6 to 7 digits
    np.testing.assert_allclose(loaded.make_data().qpos, built.make_data().qpos, atol=1e-9)
    # regenerated now, the files equal the committed ones (else: python -m train.device.gpu_bench --export)
    gpu_bench.export(tmp_path / "m.xml", tmp_path / "s.json")
    assert (tmp_path / "m.xml").read_text() == gpu_bench.MODEL_XML.read_text()
    assert (tmp_path / "s.json").read_text() == gpu_bench.SCENE_JSON.read_text()
    assert mujoco.mj_name2id(loaded.model, mujoco.mjtObj.mjOBJ_SENSOR, "env_contact_left_rubber_hand") >= 0
