"""The runner and its CLI on the fake env: metrics, checkpoints (weights_only), resume, torchrun's path, learning."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from train import configs
from train.configs import AssistConfig, TrainConfig, TrainingConfigError
from train.fake_env import FakeTrackingEnv
from train.networks import G1_LAYOUT
from train.runner import AssistSchedule, EnvAdapter, EnvInterfaceError, Runner
from train.train_cli import main

REQUIRED = {
    "iteration",
    "mean_reward",
    "mean_episode_length",
    "assist_scale",
    "env_steps_per_s",
    "value_loss",
    "surrogate_loss",
    "entropy",
    "amp_loss",
    "grad_penalty",
    "disc_expert_score",
    "disc_policy_score",
    "mean_style_reward",
}
SMALL_FLAGS = [
    "--no-progress",
    "--env.num-envs", "8",
    "--rollout", "4",
    "--network.hidden", "16", "16",
    "--amp.hidden", "16",
    "--amp.replay-size", "500",
    "--amp.expert-count", "64",
]  # fmt: skip


@pytest.fixture(autouse=True)
def _keep_torch_threads():
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


def tiny(**fields) -> TrainConfig:
    base = configs.smoke()
    cfg = replace(
        base,
        max_iterations=2,
        rollout=4,
        save_interval=1,
        progress=False,
        env=replace(base.env, num_envs=8),
        network=replace(base.network, hidden=(16, 16)),
        amp=replace(base.amp, hidden=(16,), replay_size=500, expert_count=64, save_buffer=True),
    )
    return replace(cfg, **fields)


def rows(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]


def test_two_iterations_then_resume_continues_at_iteration_three(tmp_path):
    cfg = tiny()
    last = Runner(cfg, out_dir=tmp_path).train()
    assert last == tmp_path / "model_2.pt"
    assert (tmp_path / "model_1.pt").is_file() and (tmp_path / "latest.pt").is_file()
    first = rows(tmp_path)
    assert [row["iteration"] for row in first] == [1, 2]
    assert all(REQUIRED <= row.keys() for row in first)
    assert all(row["env_steps_per_s"] > 0 for row in first)

    state = torch.load(last, weights_only=True)
    assert state["iteration"] == 2
    assert state["env_steps"] == 2 * 8 * 4
    assert configs.from_json(state["config"]) == cfg
    steps = {int(s["step"]) for s in state["optimizer"]["state"].values()}
    assert steps == {2 * cfg.ppo.epochs * cfg.ppo.mini_batches}

    resumed = Runner(replace(cfg, max_iterations=3), out_dir=tmp_path, resume=last)
    assert resumed.iteration == 2
    for name, tensor in resumed.actor.state_dict().items():
        torch.testing.assert_close(tensor, state["actor"][name])  # normalizer statistics included
    assert len(resumed.amp.buffer) == state["amp"]["buffer"]["count"] == min(500, 2 * 8 * 4)
    resumed.train()
    after = rows(tmp_path)
    assert [row["iteration"] for row in after] == [1, 2, 3]
    final = torch.load(tmp_path / "latest.pt", weights_only=True)
    assert final["iteration"] == 3 and final["env_steps"] == 3 * 8 * 4
    steps = {int(s["step"]) for s in final["optimizer"]["state"].values()}
    assert steps == {3 * cfg.ppo.epochs * cfg.ppo.mini_batches}  # the optimizer went on, not restarted


def test_resuming_from_an_earlier_checkpoint_rewrites_the_rows_after_it(tmp_path):
    cfg = replace(tiny(), max_iterations=3)
    Runner(cfg, out_dir=tmp_path).train()
    with (tmp_path / "metrics.jsonl").open("a") as f:
        f.write('{"iteration": 4, "mean_rew')  # a row cut short by a kill
    Runner(cfg, out_dir=tmp_path, resume=tmp_path / "model_1.pt").train()
    assert [row["iteration"] for row in rows(tmp_path)] == [1, 2, 3]


def test_ctrl_c_saves_the_last_completed_iteration_and_the_cli_exits_130(tmp_path, monkeypatch, capsys):
    from train.runner import TrainingInterrupted

    runner = Runner(replace(tiny(), max_iterations=10, save_interval=100), out_dir=tmp_path)
    update, calls = runner._update, []

    def interrupted_on_the_third():
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return update()

    monkeypatch.setattr(runner, "_update", interrupted_on_the_third)
    with pytest.raises(TrainingInterrupted) as stop:
        runner.train()
    assert stop.value.iteration == 2 and stop.value.checkpoint == tmp_path / "latest.pt"
    assert torch.load(tmp_path / "latest.pt", weights_only=True)["iteration"] == 2  # saved although no save was due
    assert [row["iteration"] for row in rows(tmp_path)] == [1, 2]
    # The command line says so and where to go on from, and exits 130 (no traceback).
    monkeypatch.setattr(Runner, "train", lambda self: (_ for _ in ()).throw(TrainingInterrupted(7, tmp_path / "latest.pt")))
    assert main(["--config", "smoke", "--out", str(tmp_path / "cli"), "--max-iterations", "1", *SMALL_FLAGS]) == 130
    err = capsys.readouterr().err
    assert "interrupted after iteration 7" in err and f"--resume {tmp_path / 'latest.pt'}" in err


def test_cli_trains_resumes_from_the_checkpoint_config_and_reports_errors(tmp_path, capsys):
    assert main(["--config", "smoke", "--out", str(tmp_path), "--max-iterations", "1", *SMALL_FLAGS]) == 0
    assert main(["--resume", str(tmp_path / "latest.pt"), "--max-iterations", "2"]) == 0
    assert [row["iteration"] for row in rows(tmp_path)] == [1, 2]
    saved = json.loads((tmp_path / "config.json").read_text())
    assert saved["env"]["num_envs"] == 8 and saved["max_iterations"] == 2
    capsys.readouterr()
    assert main(["--config", "smoke", "--ppo.mini-batches", "0"]) == 2
    assert "error: ppo.mini_batches: must be positive, got 0" in capsys.readouterr().err
    assert main([]) == 2
    assert "error: --config: required" in capsys.readouterr().err
    mismatch = ["--config", "smoke", "--resume", str(tmp_path / "latest.pt"), *SMALL_FLAGS, "--network.hidden", "8"]
    assert main(mismatch) == 2
    assert "error: resume: " in capsys.readouterr().err


def test_module_entry_point_runs(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]))
    out = tmp_path / "run"
    command = [sys.executable, "-m", "train.train_cli", "--config", "smoke", "--out", str(out), "--max-iterations", "1"]
    done = subprocess.run([*command, *SMALL_FLAGS], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "trained to iteration 1" in done.stdout
    assert torch.load(out / "model_1.pt", weights_only=True)["iteration"] == 1


def test_distributed_path_initialises_with_world_size_one_on_gloo(tmp_path, monkeypatch):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    for name, value in {
        "WORLD_SIZE": "1",
        "RANK": "0",
        "LOCAL_RANK": "0",
        "MASTER_ADDR": "127.0.0.1",
        "MASTER_PORT": str(port),
    }.items():
        monkeypatch.setenv(name, value)
    try:
        runner = Runner(tiny(max_iterations=1, device="cpu"), out_dir=tmp_path)
        assert torch.distributed.is_initialized()
        assert torch.distributed.get_backend() == "gloo"
        assert torch.distributed.get_world_size() == 1
        assert runner.dist.enabled and runner.ppo.is_multi_gpu and runner.amp.world_size == 1
        runner.train()  # gradients go through all_reduce, the assist scale through broadcast
        assert [row["iteration"] for row in rows(tmp_path)] == [1]
    finally:
        if torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()


def test_assist_schedule_steps_down_when_the_metric_passes_after_patience():
    schedule = AssistSchedule(AssistConfig(enabled=True, initial=1.0, step=0.3, threshold=10.0, patience=2))
    scales = []
    for length in [20, 5, 20, 20, 20, 20, 20, 20, 20, 20]:
        schedule.update(length, 0.0)
        scales.append(schedule.scale)
    assert scales == pytest.approx([1.0, 1.0, 0.7, 0.7, 0.4, 0.4, 0.1, 0.1, 0.0, 0.0])


def test_the_survival_metric_counts_time_outs_among_finished_episodes():
    schedule = AssistSchedule(AssistConfig(enabled=True, initial=1.0, step=0.5, metric="survival", threshold=0.9, patience=1))
    assert not schedule.update(500.0, 1.0, 0.85)  # long episodes and a high reward do not count, survival does
    assert not schedule.update(500.0, 1.0, None)  # no finished episode yet
    assert schedule.update(10.0, 0.0, 0.9)
    assert schedule.scale == 0.5


def test_survival_reaches_the_metrics_and_drives_the_schedule(tmp_path):
    # The fake env's episodes all end in time-outs (32 steps, errors stay below its failure bound at the start).
    # A window of 8: the 8 worlds' first episodes fill it within the first 40-step rollout.
    assist = AssistConfig(enabled=True, initial=1.0, step=0.5, metric="survival", threshold=0.5, patience=1, window=8)
    cfg = tiny(assist=assist, rollout=40)
    Runner(cfg, out_dir=tmp_path, env_factory=lambda c, d, s: FakeTrackingEnv(c.env.num_envs, device=d, seed=s)).train()
    got = rows(tmp_path)
    assert got[0]["survival"] is not None and 0.0 <= got[0]["survival"] <= 1.0
    assert [row["assist_dropped"] for row in got] == [row["survival"] >= 0.5 for row in got]


def test_the_curriculum_waits_for_a_full_window_of_finished_episodes(tmp_path):
    # cpu-loco-bal-spread: resumed with an empty window, one time-out read as 100 % survival and the
    # scale dropped in the first iteration. 16 finished episodes in two iterations never fill 200.
    assist = AssistConfig(enabled=True, initial=1.0, step=0.5, metric="survival", threshold=0.5, patience=1, window=200)
    cfg = tiny(assist=assist, rollout=40)
    Runner(cfg, out_dir=tmp_path, env_factory=lambda c, d, s: FakeTrackingEnv(c.env.num_envs, device=d, seed=s)).train()
    got = rows(tmp_path)
    assert all(row["survival"] is not None and row["survival"] >= 0.5 for row in got)  # it would have dropped
    assert [row["assist_dropped"] for row in got] == [False, False]
    assert [row["assist_scale"] for row in got] == [1.0, 1.0]


def test_assist_scale_reaches_the_env_and_the_metrics(tmp_path):
    envs: list[FakeTrackingEnv] = []

    def factory(cfg, device, seed):
        envs.append(FakeTrackingEnv(cfg.env.num_envs, device=device, seed=seed))
        return envs[-1]

    assist = AssistConfig(enabled=True, initial=1.0, step=0.5, metric="step_reward", threshold=0.0, patience=1)
    Runner(tiny(assist=assist), out_dir=tmp_path, env_factory=factory).train()
    assert [row["assist_scale"] for row in rows(tmp_path)] == [0.5, 0.0]
    assert envs[0].assist_scale == 0.0


def test_a_spread_assist_gives_each_world_its_own_fixed_share(tmp_path):
    envs: list[FakeTrackingEnv] = []

    def factory(cfg, device, seed):
        envs.append(FakeTrackingEnv(cfg.env.num_envs, device=device, seed=seed))
        return envs[-1]

    assist = AssistConfig(enabled=True, initial=0.8, step=0.4, metric="step_reward", threshold=0.0, patience=1, spread=True)
    cfg = tiny(assist=assist)
    runner = Runner(cfg, out_dir=tmp_path, env_factory=factory)
    n = cfg.env.num_envs
    shares = torch.as_tensor(envs[0].assist_scale)
    torch.testing.assert_close(shares, 0.8 * torch.arange(n, dtype=torch.float64) / (n - 1))
    assert shares[0] == 0.0 and shares[-1] == pytest.approx(0.8)  # one world never helped, one at the full scale
    runner.train()
    assert [row["assist_scale"] for row in rows(tmp_path)] == [0.4, 0.0]
    assert torch.all(torch.as_tensor(envs[0].assist_scale) == 0.0)


def test_env_adapter_finds_the_critic_observation_and_checks_shapes():
    n = 3
    policy, critic = torch.zeros(n, G1_LAYOUT.policy_size), torch.arange(float(n * G1_LAYOUT.critic_size))
    critic = critic.reshape(n, G1_LAYOUT.critic_size)

    class Env:
        num_envs = n

    adapter = EnvAdapter(Env(), G1_LAYOUT, torch.device("cpu"))
    for obs, extras in [
        ({"policy": policy, "critic": critic}, {}),
        (policy, {"observations": {"critic": critic}}),
        (policy, {"critic_obs": critic}),
    ]:
        groups = adapter.observations(obs, extras)
        torch.testing.assert_close(groups["privileged"], critic[:, G1_LAYOUT.policy_size :])
    with pytest.raises(EnvInterfaceError, match="critic observation: none"):
        adapter.observations(policy, {})
    with pytest.raises(EnvInterfaceError, match=r"policy observation: expected shape \(3, 1229\), got \(3, 1228\)"):
        adapter.observations(policy[:, 1:], {"critic_obs": critic})


def test_paper_recipe_is_the_papers_table():
    cfg = configs.paper()
    p, a, n = cfg.ppo, cfg.amp, cfg.network
    assert (p.gamma, p.lam, p.clip, p.value_loss_coef, p.clipped_value_loss) == (0.99, 0.95, 0.2, 1.0, True)
    assert (p.entropy_coef, p.max_grad_norm, p.epochs, p.mini_batches) == (0.005, 1.0, 5, 4)
    assert (p.learning_rate, p.schedule, p.desired_kl) == (1e-3, "adaptive", 0.01)
    assert (cfg.rollout, cfg.env.num_envs, cfg.max_iterations) == (24, 4096, 50_000)
    assert cfg.rollout * cfg.env.num_envs == 98_304 and 98_304 // p.mini_batches == 24_576
    assert (n.kind, n.layers, n.heads, n.hidden, n.init_std, n.obs_normalization) == (
        "transformer", 3, 8, (512, 256, 128), 1.0, True
    )  # fmt: skip
    assert (a.hidden, a.learning_rate, a.replay_size, a.reward_coef, a.task_reward_lerp) == (
        (256, 256), 1e-3, 100_000, 0.5, 0.85
    )  # fmt: skip
    assert (a.loss_coef, a.grad_penalty_coef, a.grad_penalty_lambda, a.obs_normalization) == (1.0, 1.0, 1.0, True)
    assert cfg.env.action_mode == "absolute"
    cpu = configs.cpu()
    assert cpu.env.action_mode == "residual" and cpu.assist.enabled and cpu.assist.initial == 1.0


@pytest.mark.parametrize("name", sorted(configs.CONFIGS))
def test_configs_survive_json(name):
    cfg = configs.make(name)
    assert configs.from_json(configs.to_json(cfg)) == cfg
    assert configs.validate(cfg) is cfg


def test_config_errors_name_the_field():
    with pytest.raises(TrainingConfigError, match=r"^ppo\.nope: no such field$"):
        configs.from_dict({"ppo": {"nope": 1}})
    bad = replace(configs.paper(), network=replace(configs.paper().network, heads=7))
    with pytest.raises(TrainingConfigError, match=r"^network\.heads: must divide network\.width \(128\), got 7$"):
        configs.validate(bad)
    with pytest.raises(TrainingConfigError, match="unknown recipe 'laptop'"):
        configs.make("laptop")


def test_smoke_recipe_learns_on_the_fake_env(tmp_path):
    base = configs.smoke()
    cfg = replace(
        base,
        max_iterations=40,
        save_interval=1000,
        assist=replace(base.assist, enabled=False, initial=0.0),
        progress=False,
    )
    start = time.perf_counter()
    Runner(cfg, out_dir=tmp_path).train()
    rewards = [row["mean_reward"] for row in rows(tmp_path)]
    assert len(rewards) == 40
    first, last = sum(rewards[:10]) / 10, sum(rewards[-10:]) / 10
    assert last >= 2.0 * first, (first, last, time.perf_counter() - start)


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--config", "nope"], "error: python -m train train: argument --config: invalid choice"),
        (["--config", "smoke", "--ppo.gama", "2"], "error: overrides: Unrecognized options: --ppo.gama"),
        (["--config", "smoke", "--ppo.gamma", "abc"], "error: overrides: Error parsing --ppo.gamma"),
        (["--config", "smoke", "--ppo.gamma", "2"], "error: ppo.gamma: must lie in (0, 1], got 2.0"),
        (["--config", "smoke", "--ppo.learning-rate", "0"], "error: ppo.learning_rate: must be positive"),
    ],
)
def test_a_bad_command_line_is_one_line_and_exit_two(tmp_path, flags, message):
    import subprocess
    import sys

    r = subprocess.run(
        [sys.executable, "-m", "train", "train", *flags, "--out", str(tmp_path / "run")], capture_output=True, text=True
    )
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and r.stderr.startswith(message), r.stderr
    assert not (tmp_path / "run").exists()
