"""python -m train export: a trainer checkpoint becomes a policy file that matches torch and runs in oc-drake run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from train import configs
from train.export import main
from train.networks import G1_LAYOUT, Actor, BodySpec
from train.runner import Runner

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(autouse=True)
def _keep_torch_threads():
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    """``model_1.pt`` of a 1-iteration smoke run on the fake env (small networks)."""
    base = configs.smoke()
    cfg = replace(
        base,
        max_iterations=1,
        rollout=4,
        save_interval=1,
        progress=False,
        env=replace(base.env, num_envs=8),
        network=replace(base.network, hidden=(16, 16)),
        amp=replace(base.amp, hidden=(16,), replay_size=500, expert_count=64),
    )
    out = tmp_path_factory.mktemp("run")
    threads = torch.get_num_threads()
    try:
        last = Runner(cfg, out_dir=out).train()
    finally:
        torch.set_num_threads(threads)
    assert last == out / "model_1.pt"
    return last


@pytest.fixture(scope="module")
def tracking_checkpoint(tmp_path_factory) -> Path:
    """``model_2.pt`` of 2 iterations of the cpu recipe on the MuJoCo tracking env (stand, 4 worlds, small networks).

    Its observation normalizer saw real observations, so its actions stay bounded in the Drake diagram (a fake-env
    checkpoint's normalizer divides most inputs by its epsilon there).
    """
    base = configs.cpu()
    cfg = replace(
        base,
        max_iterations=2,
        rollout=8,
        save_interval=1,
        progress=False,
        env=replace(base.env, task="stand", num_envs=4, episode_length=50),
        network=replace(base.network, hidden=(16, 16)),
    )
    out = tmp_path_factory.mktemp("tracking-run")
    threads = torch.get_num_threads()
    try:
        last = Runner(cfg, out_dir=out).train()
    finally:
        torch.set_num_threads(threads)
    assert last == out / "model_2.pt"
    return last


def _torch_actor(path: Path) -> torch.nn.Module:
    """The checkpoint's mean-action module, rebuilt here from its config and weights."""
    state = torch.load(path, map_location="cpu", weights_only=True)
    net = configs.from_json(state["config"]).network
    spec = BodySpec(net.kind, net.width, net.layers, net.heads, net.feedforward, tuple(net.hidden))
    actor = Actor(G1_LAYOUT, spec, init_std=net.init_std, normalize=net.obs_normalization)
    actor.load_state_dict(state["actor"])
    return actor.export_module()


def test_the_export_matches_torch_and_carries_the_configs_metadata(checkpoint, tmp_path, capsys):
    from oc_drake.policy.metadata import executor_metadata
    from oc_drake.systems.policy_executor import load_executor_policy

    out = tmp_path / "policy.onnx"
    assert main(["--checkpoint", str(checkpoint), "--out", str(out)]) == 0
    assert capsys.readouterr().out.startswith(f"wrote {out}: the smoke actor of iteration 1, absolute actions, 1229")
    policy = load_executor_policy(out)
    assert policy.metadata.to_json() == executor_metadata("absolute").to_json()
    module = _torch_actor(checkpoint)
    # Observations like those the normalizer learned from: the fake env's (the run's seed), 100 of them.
    from train.fake_env import FakeTrackingEnv

    obs = FakeTrackingEnv(100, seed=0).reset()[0].numpy()
    with torch.inference_mode():
        expected = module(torch.from_numpy(obs)).numpy()
    got = policy(obs)
    assert got.shape == (100, 29) and np.abs(expected).max() > 1e-3
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-5)
    np.testing.assert_allclose(policy(obs[7]), expected[7], rtol=0, atol=1e-5)  # one observation, no batch axis


def test_the_exported_policy_runs_a_stand_with_the_policy_executor(tracking_checkpoint, tmp_path):
    out = tmp_path / "policy.onnx"
    assert main(["--checkpoint", str(tracking_checkpoint), "--out", str(out)]) == 0
    run = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    command = [sys.executable, "-m", "oc_drake.cli", "run", "--task", "stand", "--executor", "policy"]
    command += ["--checkpoint", str(out), "--seed", "0", "--duration", "2", "--out", str(run), "--no-progress"]
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode in (0, 1), done.stderr  # success or not: a 2-iteration actor ran, nothing failed
    summary = json.loads((run / "summary.json").read_text())
    assert summary["executor"] == "policy" and summary["sim_time_s"] == pytest.approx(2.0)
    assert done.stdout.startswith(("succeeded: stand", "FAILED: stand"))


def _rewrite(checkpoint: Path, path: Path, change) -> Path:  # type: ignore[no-untyped-def]
    state = torch.load(checkpoint, map_location="cpu", weights_only=True)
    change(state)
    torch.save(state, path)
    return path


class _Payload:
    """A pickle that creates a file when it is unpickled (what weights_only must refuse)."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):  # type: ignore[no-untyped-def]
        return (os.makedirs, (str(self.marker),))


def _config_with(checkpoint: Path, **changes) -> str:  # type: ignore[no-untyped-def]
    data = json.loads(torch.load(checkpoint, map_location="cpu", weights_only=True)["config"])
    for dotted, value in changes.items():
        node = data
        *parents, leaf = dotted.split("__")
        for name in parents:
            node = node[name]
        node[leaf] = value
    return json.dumps(data)


def test_bad_checkpoints_are_one_line_exit_2_and_run_nothing(checkpoint, tmp_path, capsys):
    marker = tmp_path / "pwned"
    evil = tmp_path / "evil.pt"
    torch.save({"format": "oc_drake.train.checkpoint/1", "payload": _Payload(marker)}, evil)
    text = tmp_path / "notes.pt"
    text.write_text("not a checkpoint\n")
    cases = [
        (tmp_path / "absent.pt", "no such file"),
        (tmp_path, "not a regular file"),
        (text, "not a weights-only training checkpoint ("),
        (evil, "not a weights-only training checkpoint ("),
        (_rewrite(checkpoint, tmp_path / "format.pt", lambda s: s.update(format="other")), "not a oc_drake.train.checkpoint/1"),
        (_rewrite(checkpoint, tmp_path / "noactor.pt", lambda s: s.pop("actor")), "its 'actor' entry is missing"),
        (
            _rewrite(checkpoint, tmp_path / "config.pt", lambda s: s.update(config='{"ppo": {"epochs": 0}}')),
            "its config is not a training config (ppo.epochs: must be positive, got 0)",
        ),
        (
            _rewrite(
                checkpoint, tmp_path / "wider.pt", lambda s: s.update(config=_config_with(checkpoint, network__hidden=[32, 16]))
            ),
            "its actor weights do not fit its config's network (",
        ),
        (
            _rewrite(
                checkpoint,
                tmp_path / "residual.pt",
                lambda s: s.update(config=_config_with(checkpoint, env__action_mode="residual")),
            ),
            "the actor takes 1229 observations; a policy with residual actions reads 1548",
        ),
    ]
    for path, reason in cases:
        out = tmp_path / "policy.onnx"
        assert main(["--checkpoint", str(path), "--out", str(out)]) == 2, path
        err = capsys.readouterr().err
        assert err.startswith(f"error: --checkpoint: {str(path)!r}: {reason}"), err
        assert err.count("\n") == 1 and not out.exists()
    assert not marker.exists()  # the pickle's call never ran
    assert main(["--checkpoint", str(checkpoint), "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err == f"error: --out: {str(tmp_path)!r} is a folder\n"
    assert main(["--checkpoint", str(checkpoint), "--out", str(tmp_path / "no" / "p.onnx")]) == 2
    assert "is not a folder" in capsys.readouterr().err


def test_the_module_runs_as_a_command(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    command = [sys.executable, "-m", "train.export", "--checkpoint", str(tmp_path / "x.pt"), "--out", str(tmp_path / "p.onnx")]
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and done.stderr == f"error: --checkpoint: {str(tmp_path / 'x.pt')!r}: no such file\n"
    done = subprocess.run([sys.executable, "-m", "train.export"], env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and done.stderr.startswith("error: python -m train export: ") and done.stderr.count("\n") == 1
