"""The committed CPU policy (`checkpoints/cf_track_cpu.onnx`) in the Drake diagram, without assist.

The claims of docs/training.md, on scenario seeds that neither training (its walks are at seeds
from 1,000,000) nor the checkpoint's selection (seeds 2000 to 2009, docs/training.md) used.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from oc_drake.run import load_checkpoint, run_task
from oc_drake.tasks.locomotion import STAND_MIN_DURATION_S, locomotion_scenario

ROOT = Path(__file__).resolve().parents[2]
POLICY = ROOT / "checkpoints" / "cf_track_cpu.onnx"
SEEDS = [3000, 3001, 3002]


@pytest.fixture(scope="module")
def policy():  # type: ignore[no-untyped-def]
    return load_checkpoint(POLICY)


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_the_committed_policy_stands_through_the_papers_pushes_without_assist(policy, seed, tmp_path):
    scene, task = locomotion_scenario("stand", seed, duration_s=STAND_MIN_DURATION_S)
    summary = run_task(
        scene, task, executor="policy", checkpoint=policy, out_dir=tmp_path, seed=seed,
        max_time_s=STAND_MIN_DURATION_S, progress=False, disturb="push",
    )  # fmt: skip
    assert summary["assist_scale"] == 0.0 and summary["assist_impulse_Ns"] == 0.0
    assert len(summary["pushes"]) >= 5
    assert summary["upright_throughout"], f"fell (seed {seed})"
    assert summary["success"]


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_the_committed_policy_walks_to_its_goal_without_assist(policy, seed, tmp_path):
    scene, task = locomotion_scenario("walk-to", seed)
    summary = run_task(
        scene, task, executor="policy", checkpoint=policy, out_dir=tmp_path, seed=seed, max_time_s=240.0, progress=False
    )
    assert summary["assist_impulse_Ns"] == 0.0
    assert summary["upright_throughout"], f"fell (seed {seed})"
    assert summary["goal_distance_m"] <= 0.20
    assert summary["success"]
