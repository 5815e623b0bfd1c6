"""The ``balanced`` action mode's prior (`oc_drake.standing.balance_torques`): hand-computed values, and what it does.

A zero action in ``balanced`` mode stands where the same zero action in ``residual`` mode falls (the G1's ankle gains
are too soft for PD alone), in the MuJoCo training env and in the Drake diagram.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from oc_drake.actions import ACTION_MODES, joint_targets, residual_targets, uses_reference
from oc_drake.models import g1
from oc_drake.spatial import yaw_quaternion
from oc_drake.standing import PRIOR_GAINS, balance_torques

AP = [g1.JOINT_INDEX["left_ankle_pitch_joint"], g1.JOINT_INDEX["right_ankle_pitch_joint"]]
AR = [g1.JOINT_INDEX["left_ankle_roll_joint"], g1.JOINT_INDEX["right_ankle_roll_joint"]]
WP, WR = g1.JOINT_INDEX["waist_pitch_joint"], g1.JOINT_INDEX["waist_roll_joint"]
Q = g1.NOMINAL_POSES["knees_bent"]
FEET = np.array([[0.0, 0.12, 0.035], [0.0, -0.12, 0.035]])


def _reference(yaw: float = 0.0, position=(0.0, 0.0, 0.75), velocity=(0.0, 0.0, 0.0)) -> np.ndarray:
    return np.concatenate([position, yaw_quaternion(yaw), velocity, np.zeros(3)])


def _torques(*, p=(0.0, 0.0, 0.75), v=(0.0, 0.0, 0.0), yaw=0.0, ref=None, feet=(1.0, 1.0), foot_positions=FEET, ref_feet=FEET):
    return balance_torques(
        np.array(p), yaw_quaternion(yaw), np.array(v), np.zeros(3), Q, np.zeros(29),
        _reference(yaw) if ref is None else ref, Q, np.array(feet), foot_positions, ref_feet,
    )[0]  # fmt: skip


def test_on_the_reference_at_rest_there_is_no_feedback():
    np.testing.assert_array_equal(_torques(), np.zeros(29))


def test_a_pelvis_ahead_of_the_reference_loads_both_ankles_pitch_by_kp_per_metre_and_kd_per_metre_per_second():
    g = PRIOR_GAINS
    tau = _torques(p=(0.01, 0.0, 0.75), v=(0.1, 0.0, 0.0))
    np.testing.assert_allclose(tau[AP], [g.kp_pitch * 0.01 + g.kd_pitch * 0.1] * 2, rtol=1e-12)  # 4 + 6 N m each
    assert np.count_nonzero(tau) == 2


def test_sideways_goes_to_the_ankle_rolls_with_the_opposite_sign_and_in_the_references_heading_frame():
    g = PRIOR_GAINS
    # The reference faces +y (yaw 90 degrees): a pelvis 1 cm toward -x lies 1 cm to the reference's left (+y in its frame).
    tau = _torques(p=(-0.01, 0.0, 0.75), yaw=np.pi / 2, ref=_reference(np.pi / 2))
    np.testing.assert_allclose(tau[AR], [-g.kp_roll * 0.01] * 2, rtol=1e-9)
    np.testing.assert_allclose(tau[AP], [0.0, 0.0], atol=1e-12)


def test_sideways_in_double_support_the_hip_rolls_carry_the_balance_and_in_single_support_they_do_not():
    g = PRIOR_GAINS
    hips = [g1.JOINT_INDEX["left_hip_roll_joint"], g1.JOINT_INDEX["right_hip_roll_joint"]]
    tau = _torques(p=(0.0, 0.02, 0.75), v=(0.0, 0.1, 0.0))
    np.testing.assert_allclose(tau[hips], [g.kp_hip_roll * 0.02 + g.kd_hip_roll * 0.1] * 2, rtol=1e-12)
    # The pelvis 0.02 m toward the left foot of feet 0.24 m apart: the left carries 0.14 / 0.24 of the weight.
    load = 2 * np.array([0.14, 0.10]) / 0.24
    np.testing.assert_allclose(tau[AR], -load * (g.kp_roll * 0.02 + g.kd_roll * 0.1), rtol=1e-12)
    assert g.kp_hip_roll > g.kp_roll  # the hips, not the 7.6 cm wide soles, take most of it
    np.testing.assert_array_equal(_torques(p=(0.0, 0.02, 0.75), feet=(0.0, 1.0))[hips], [0.0, 0.0])


def test_a_zero_balanced_action_rides_out_sideways_pushes_that_the_ankle_rolls_alone_do_not():
    import torch

    import train.env.env as env_module
    from oc_drake.standing import BalanceGains, state_balance_torques
    from train.env.factory import make_tracking_env

    pushes = np.array([[0.0, v] for v in (-0.5, -0.4, -0.3, 0.3, 0.4, 0.5)])
    fell = {}
    for name, gains in (("prior", PRIOR_GAINS), ("ankles only", BalanceGains())):
        env = make_tracking_env(
            task="stand", num_envs=len(pushes), seed=3, action_mode="balanced", episode_length=200, assist=False,
            randomization=False, threads=1,
        )  # fmt: skip
        env_module.state_balance_torques = lambda *a, gains=gains: state_balance_torques(*a, gains=gains)
        try:
            env.reset()
            fallen = np.zeros(len(pushes), dtype=bool)
            for tick in range(150):  # pushed at 1 s, 2 s after
                if tick == 50:
                    qvel = np.array(env.backend.qvel())
                    qvel[:, :2] += pushes
                    env.backend.set_qvel(np.arange(len(pushes)), qvel)
                _, _, dones, extras = env.step(torch.zeros(len(pushes), 29))
                fallen |= dones.numpy().astype(bool) & ~extras["time_outs"].numpy().astype(bool)
        finally:
            env_module.state_balance_torques = state_balance_torques
        fell[name] = int(fallen.sum())
    assert fell == {"prior": 0, "ankles only": len(pushes)}


def test_in_double_support_each_ankle_pushes_with_its_static_load():
    g = PRIOR_GAINS
    # Pelvis ahead of the reference by 1 cm and over the left foot (y = +0.12): the right foot carries nothing.
    tau = _torques(p=(0.01, 0.12, 0.75), ref=_reference(position=(0.0, 0.12, 0.75)))
    np.testing.assert_allclose(tau[AP], [2 * g.kp_pitch * 0.01, 0.0], rtol=1e-12, atol=1e-12)
    # Beyond a foot the shares stay within [0, 2].
    tau = _torques(p=(0.01, -0.3, 0.75), ref=_reference(position=(0.0, -0.3, 0.75)))
    np.testing.assert_allclose(tau[AP], [0.0, 2 * g.kp_pitch * 0.01], rtol=1e-12, atol=1e-12)


def test_one_foot_in_contact_carries_both_shares_and_the_other_ankle_none():
    g = PRIOR_GAINS
    tau = _torques(p=(0.0, 0.02, 0.75), feet=(0.0, 1.0))
    np.testing.assert_allclose(tau[AR], [0.0, -2 * g.kp_roll * 0.02], rtol=1e-12)


def test_the_error_is_relative_to_the_feet_not_the_world():
    # Robot and feet 5 cm ahead of the plan together: the pelvis stands over its own feet as planned.
    shifted = FEET + np.array([0.05, 0.0, 0.0])
    np.testing.assert_allclose(_torques(p=(0.05, 0.0, 0.75), foot_positions=shifted), np.zeros(29), atol=1e-12)
    # With one foot in contact only that foot counts as the support.
    left_moved = FEET + np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0]])
    np.testing.assert_allclose(_torques(feet=(1.0, 0.0), foot_positions=left_moved), np.zeros(29), atol=1e-12)


def test_the_waist_holds_the_torso_against_a_pelvis_pitch():
    g = PRIOR_GAINS
    pitch = 0.05
    quat = np.array([np.cos(pitch / 2), 0.0, np.sin(pitch / 2), 0.0])
    tau = balance_torques(
        np.array([0, 0, 0.75]), quat, np.zeros(3), np.zeros(3), Q, np.zeros(29), _reference(), Q, np.ones(2), FEET, FEET
    )[0]
    assert tau[WP] == pytest.approx(-g.kp_torso * np.sin(pitch), rel=1e-12)
    assert tau[WR] == pytest.approx(0.0, abs=1e-12)


def test_batched_rows_equal_single_calls():
    rng = np.random.default_rng(0)
    n = 5
    args = (
        rng.normal(0, 0.05, (n, 3)), np.tile([1.0, 0, 0, 0], (n, 1)), rng.normal(0, 0.1, (n, 3)), rng.normal(0, 0.1, (n, 3)),
        np.tile(Q, (n, 1)), rng.normal(0, 0.1, (n, 29)), np.tile(_reference(), (n, 1)), np.tile(Q, (n, 1)),
        rng.integers(0, 2, (n, 2)).astype(float), np.tile(FEET, (n, 1, 1)), np.tile(FEET, (n, 1, 1)),
    )  # fmt: skip
    batched = balance_torques(*args)
    for i in range(n):
        np.testing.assert_allclose(batched[i], balance_torques(*(a[i] for a in args))[0], rtol=0, atol=1e-12)


def test_balanced_mode_maps_like_residual_and_carries_the_residual_observation():
    from oc_drake.policy.metadata import RESIDUAL_OBSERVATION_BLOCK, executor_metadata

    assert (
        "balanced" in ACTION_MODES
        and uses_reference("balanced")
        and uses_reference("residual")
        and not uses_reference("absolute")
    )
    a = np.linspace(-1, 1, 29)
    tau = np.linspace(0, 5, 29)
    np.testing.assert_array_equal(
        joint_targets(a, "balanced", reference_positions=Q, feedforward=tau), residual_targets(a, Q, tau)
    )
    md = executor_metadata("balanced")
    assert md.action_mode == "balanced" and md.observation_blocks[-1] == RESIDUAL_OBSERVATION_BLOCK
    assert md.input_size == executor_metadata("residual").input_size == 1548


def _zero_policy(mode: str, path):
    import torch

    from oc_drake.policy.metadata import executor_metadata
    from oc_drake.policy.model import export_onnx

    md = executor_metadata(mode)
    linear = torch.nn.Linear(md.input_size, md.output_size)
    torch.nn.init.zeros_(linear.weight)
    torch.nn.init.zeros_(linear.bias)
    return export_onnx(linear, path, md)


def test_a_zero_balanced_policy_stands_in_the_drake_diagram_where_a_zero_residual_one_falls(tmp_path):
    from oc_drake.run import run_task
    from oc_drake.tasks.locomotion import locomotion_scenario

    scene, task = locomotion_scenario("stand", 2000, duration_s=4.0)
    upright = {}
    for mode in ("balanced", "residual"):
        policy = _zero_policy(mode, tmp_path / f"{mode}.onnx")
        summary = run_task(
            scene, task, executor="policy", checkpoint=policy, out_dir=tmp_path / mode, seed=2000, max_time_s=4.0, progress=False
        )
        assert summary["assist_impulse_Ns"] == 0.0
        upright[mode] = summary["upright_throughout"]
        assert json.loads((tmp_path / mode / "summary.json").read_text())["upright_throughout"] == upright[mode]
    assert upright == {"balanced": True, "residual": False}


def test_a_zero_balanced_action_stands_in_the_training_env_where_a_zero_residual_one_falls():
    import torch

    from train.env.factory import make_tracking_env

    falls = {}
    for mode in ("balanced", "residual"):
        env = make_tracking_env(
            task="stand", num_envs=8, seed=3, action_mode=mode, episode_length=250, assist=False, randomization=False, threads=1
        )
        env.reset()
        count = 0
        for _ in range(250):  # 5 s
            _, _, dones, extras = env.step(torch.zeros(8, 29))
            count += int((dones.numpy().astype(bool) & ~extras["time_outs"].numpy().astype(bool)).sum())
        falls[mode] = count
    assert falls["balanced"] == 0
    assert falls["residual"] >= 8  # every world falls at least once


def test_a_physics_run_whose_robot_fell_gives_up_instead_of_running_to_its_limit(tmp_path):
    from oc_drake.run import GIVE_UP_FALLEN_S, run_task
    from oc_drake.tasks.locomotion import locomotion_scenario

    scene, task = locomotion_scenario("stand", 2000, duration_s=60.0)
    policy = _zero_policy("residual", tmp_path / "residual.onnx")  # falls within about 2 s (the test above)
    summary = run_task(
        scene, task, executor="policy", checkpoint=policy, out_dir=tmp_path / "run", seed=2000, max_time_s=60.0, progress=False
    )
    assert summary["gave_up"] is not None and summary["gave_up"].startswith("the robot fell: on the floor from ")
    fell_at = float(summary["gave_up"].split("from ")[1].split(" s")[0])
    assert 0.0 < fell_at < 5.0
    assert summary["sim_time_s"] == pytest.approx(fell_at + GIVE_UP_FALLEN_S, abs=0.11)
    assert summary["success"] is False and summary["upright_throughout"] is False and summary["interrupted"] is False
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["gave_up"] == summary["gave_up"]
    # The same robot standing (a zero balanced policy) never gives up.
    balanced = _zero_policy("balanced", tmp_path / "balanced.onnx")
    summary = run_task(
        scene, task, executor="policy", checkpoint=balanced, out_dir=tmp_path / "b", seed=2000, max_time_s=6.0, progress=False
    )
    assert summary["gave_up"] is None and summary["sim_time_s"] == pytest.approx(6.0)


def test_fallen_is_stricter_than_not_upright():
    from oc_drake.state import RobotState
    from oc_drake.tasks.stages import robot_fallen, robot_upright

    def robot(height: float, tilt_deg: float) -> RobotState:
        t = np.radians(tilt_deg)
        return RobotState.standing(None, np.array([0.0, 0.0, height]), np.array([np.cos(t / 2), 0.0, np.sin(t / 2), 0.0]))

    assert not robot_fallen(robot(0.75, 0.0)) and robot_upright(robot(0.75, 0.0))
    crouch = robot(0.42, 35.0)  # lower and more pitched than upright allows: not upright, not fallen
    assert not robot_upright(crouch) and not robot_fallen(crouch)
    assert robot_fallen(robot(0.25, 0.0)) and robot_fallen(robot(0.7, 70.0))


def test_the_committed_balanced_policy_is_a_balanced_file_with_its_resumable_checkpoint():
    from pathlib import Path

    import torch

    from oc_drake.run import load_checkpoint

    root = Path(__file__).resolve().parents[1] / "checkpoints"
    policy = load_checkpoint(root / "cf_track_cpu_balanced.onnx")
    assert policy.metadata.action_mode == "balanced"
    checkpoint = torch.load(root / "cf_track_cpu_balanced" / "latest.pt", weights_only=True)
    assert checkpoint["iteration"] == 2300 and json.loads(checkpoint["config"])["env"]["action_mode"] == "balanced"
    rows = (root / "cf_track_cpu_balanced" / "metrics.jsonl").read_text().splitlines()
    assert json.loads(rows[-1])["iteration"] == 2300  # the metrics end where the checkpoint does (docs/training.md)
