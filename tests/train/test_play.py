"""python -m train play: a trained policy in the MuJoCo training env, its replay and its per-world counts."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from train import play
from train.play import main

ROOT = Path(__file__).resolve().parents[2]
CHECKPOINT = ROOT / "checkpoints" / "cf_track_cpu" / "latest.pt"
ONNX = ROOT / "checkpoints" / "cf_track_cpu.onnx"
CONSTANT_ACTION = 4.0
"""The action of the `falling` checkpoint: every joint 4 action units (about 1 rad) off its reference."""


@pytest.fixture(autouse=True)
def _keep_torch_threads():
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def falling(tmp_path_factory) -> Path:
    """The committed checkpoint with its last layer's weights zeroed and bias `CONSTANT_ACTION`: a constant action."""
    state = torch.load(CHECKPOINT, map_location="cpu", weights_only=True)
    head = sorted(k for k in state["actor"] if k.startswith("policy.body.") and k.endswith(".weight"))[-1]
    state["actor"][head].zero_()
    state["actor"][head.replace(".weight", ".bias")].fill_(CONSTANT_ACTION)
    path = tmp_path_factory.mktemp("falling") / "falling.pt"
    torch.save(state, path)
    return path


class _Touch:
    """Pickled, it calls ``Path.touch(path)`` when unpickled: what ``weights_only=True`` must refuse."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self):
        return (Path.touch, (self.path,))


def _play(capsys, *args: str) -> tuple[int, str, str]:
    """``main(args)``'s exit code (argparse's exits included), stdout and stderr."""
    try:
        code = main(["--no-progress", *args])
    except SystemExit as e:
        code = int(e.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def _env_reference(task: str, worlds: int, seed: int, steps: int, episode_length: int, randomization: bool, act):
    """The env driven here, step by step: (T, K) rewards, terminations and time-outs as its extras say."""
    from train.env.factory import make_tracking_env

    env = make_tracking_env(
        task=task,
        num_envs=worlds,
        seed=seed,
        action_mode="residual",
        episode_length=episode_length,
        assist=False,
        randomization=randomization,
        threads=1,
    )
    obs = env.reset()
    rewards, terminations, time_outs = [], [], []
    for _ in range(steps):
        obs, reward, _, extras = env.step(act(obs["policy"]))
        rewards.append(reward.double().numpy())
        terminations.append(extras["terminations"].numpy())
        time_outs.append(extras["time_outs"].numpy())
    return np.array(rewards), np.array(terminations), np.array(time_outs)


def test_the_tasks_are_the_factorys():
    from train.env.factory import TASKS

    assert play.TASKS == TASKS


def test_summarize_splits_hand_built_episodes():
    rewards = np.array([[1.0, 0.5], [2.0, 0.5], [3.0, 0.5], [4.0, 0.5], [5.0, 0.5]])
    terminations = np.zeros((5, 2), dtype=bool)
    time_outs = np.zeros((5, 2), dtype=bool)
    terminations[1, 0] = True  # world 0 falls at step 2
    time_outs[4, 0] = True  # and times out at step 5: nothing runs after
    time_outs[2, 1] = True  # world 1 times out at step 3, then runs steps 4 and 5
    w0, w1 = play.summarize(rewards, terminations, time_outs)
    assert (w0["falls"], w0["time_outs"], w1["falls"], w1["time_outs"]) == (1, 1, 0, 1)
    assert w0["mean_reward"] == pytest.approx(3.0) and w0["return"] == pytest.approx(15.0)
    assert [(e["first_step"], e["last_step"], e["length"], e["outcome"], e["return"]) for e in w0["episodes"]] == [
        (1, 2, 2, "fall", 3.0),
        (3, 5, 3, "time_out", 12.0),
    ]
    assert [(e["first_step"], e["last_step"], e["outcome"], e["return"]) for e in w1["episodes"]] == [
        (1, 3, "time_out", 1.5),
        (4, 5, "running", 1.0),
    ]
    with pytest.raises(ValueError, match="step 3 of world 1 is both"):
        play.summarize(rewards, time_outs, time_outs)


def test_the_checkpoint_stands_through_two_time_outs_and_the_onnx_export_plays_the_same(tmp_path, capsys):
    runs = {}
    for name, path in (("pt", CHECKPOINT), ("onnx", ONNX)):
        out = tmp_path / name
        code, stdout, err = _play(
            capsys, "--checkpoint", str(path), "--out", str(out), "--steps", "20", "--worlds", "2", "--episode-length", "8"
        )
        assert code == 0, err
        assert stdout.startswith(f"wrote {out / 'replay.html'} and {out / 'play.json'}: stand, 2 worlds x 20 steps")
        html = (out / "replay.html").read_text()
        assert "<html" in html[:200] and "g1" in html and len(html) > 100_000
        runs[name] = json.loads((out / "play.json").read_text())
    pt, onnx = runs["pt"], runs["onnx"]
    assert (pt["checkpoint"]["kind"], pt["checkpoint"]["iteration"], onnx["checkpoint"]["kind"]) == ("checkpoint", 300, "onnx")
    assert pt["task"] == onnx["task"] == "stand" and pt["action_mode"] == onnx["action_mode"] == "residual"
    for summary in (pt, onnx):
        assert (summary["steps"], summary["worlds"], summary["falls"], summary["time_outs"]) == (20, 2, 0, 4)
        for world in summary["per_world"]:
            # 20 steps of 8-step episodes: time-outs at steps 8 and 16, steps 17 to 20 still running.
            assert [(e["first_step"], e["last_step"], e["outcome"]) for e in world["episodes"]] == [
                (1, 8, "time_out"),
                (9, 16, "time_out"),
                (17, 20, "running"),
            ]
            assert world["mean_reward"] > 0
    # torch and ONNX Runtime compute the same actor: the same rewards to float32 rounding.
    for a, b in zip(pt["per_world"], onnx["per_world"], strict=True):
        assert a["mean_reward"] == pytest.approx(b["mean_reward"], rel=1e-4)


def test_the_falls_are_the_envs_terminations(falling, tmp_path, capsys):
    out = tmp_path / "play"
    out.mkdir()  # an empty folder is fine
    args = ["--checkpoint", str(falling), "--out", str(out), "--steps", "20", "--worlds", "2", "--seed", "3", "--randomization"]
    code, _, err = _play(capsys, *args)
    assert code == 0, err
    summary = json.loads((out / "play.json").read_text())
    assert summary["randomization"] is True and summary["episode_length"] == 500
    rewards, terminations, time_outs = _env_reference(
        "stand", 2, 3, 20, 500, True, lambda obs: torch.full((obs.shape[0], 29), CONSTANT_ACTION)
    )
    assert terminations.sum() >= 4  # a constant 1 rad off the reference: the robot falls within a few steps
    assert not time_outs.any()
    assert summary["falls"] == int(terminations.sum()) and summary["time_outs"] == 0
    for w, world in enumerate(summary["per_world"]):
        assert world["falls"] == int(terminations[:, w].sum())
        ends = [e["last_step"] for e in world["episodes"] if e["outcome"] == "fall"]
        assert ends == (np.flatnonzero(terminations[:, w]) + 1).tolist()
        assert world["mean_reward"] == pytest.approx(rewards[:, w].mean(), rel=1e-12)
        assert sum(e["length"] for e in world["episodes"]) == 20


def test_the_replayed_trajectory_restarts_where_the_episodes_end(falling):
    policy = play.load_play_policy(falling)
    record = play.run_play(policy, task="stand", steps=20, worlds=2, seed=0, episode_length=500, replay_world=1)
    assert record.pelvis_position.shape == (21, 3) and record.joint_positions.shape == (21, 29)
    assert record.time[-1] == pytest.approx(0.4)
    start = record.pelvis_position[0]
    ends = np.flatnonzero(record.terminations[:, 1]) + 1  # recorded frames after a fall: the new episode's start
    assert len(ends) >= 2
    np.testing.assert_allclose(record.pelvis_position[ends], np.broadcast_to(start, (len(ends), 3)), atol=1e-9)
    falling_frames = ends - 1  # the frame before a fall: already well away from the start
    assert np.all(np.linalg.norm(record.pelvis_position[falling_frames] - start, axis=1) > 0.02)


@pytest.mark.parametrize(
    ("args", "flag", "value"),
    [
        (["--checkpoint", "{tmp}/none.pt"], "--checkpoint", "none.pt"),
        (["--checkpoint", "{tmp}"], "--checkpoint", "{tmp}"),
        (["--checkpoint", "{tmp}/notes.pt"], "--checkpoint", "notes.pt"),
        (["--checkpoint", "{tmp}/notes.onnx"], "--checkpoint", "notes.onnx"),
        (["--checkpoint", "{tmp}/other.pt"], "--checkpoint", "other.pt"),
        (["--checkpoint", "{tmp}/code.pt"], "--checkpoint", "code.pt"),
        (["--out", "{tmp}/full"], "--out", "full"),
        (["--out", "{tmp}/notes.pt"], "--out", "notes.pt"),
        (["--out", "{tmp}/notes.pt/sub"], "--out", "notes.pt"),
        (["--out", "{tmp}/link"], "--out", "symbolic link"),
        (["--out", "{tmp}/dangling"], "--out", "symbolic link"),
        (["--steps", "0"], "--steps", "'0'"),
        (["--steps", "ten"], "--steps", "'ten'"),
        (["--worlds", "-2"], "--worlds", "'-2'"),
        (["--task", "carry-box"], "--task", "'carry-box'"),
        (["--assist-scale", "1.5"], "--assist-scale", "'1.5'"),
        (["--replay-world", "2"], "--replay-world", "2"),
    ],
)
def test_a_mistake_is_one_line_naming_the_flag_and_the_value(args, flag, value, tmp_path, capsys):
    (tmp_path / "notes.pt").write_text("not a checkpoint\n")
    (tmp_path / "notes.onnx").write_text("not a policy\n")
    torch.save({"format": "something else"}, tmp_path / "other.pt")
    torch.save({"format": "oc_drake.train.checkpoint/1", "config": _Touch(tmp_path / "ran")}, tmp_path / "code.pt")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "replay.html").write_text("")
    (tmp_path / "empty").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "empty")
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    given = {"--checkpoint": str(CHECKPOINT), "--out": str(tmp_path / "new"), "--steps": "2", "--worlds": "2"}
    for i in range(0, len(args), 2):
        given[args[i]] = args[i + 1].format(tmp=tmp_path)
    code, out, err = _play(capsys, *[x for pair in given.items() for x in pair])
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    assert flag in lines[0] and value.format(tmp=tmp_path) in lines[0], lines[0]
    assert not (tmp_path / "new").exists()
    assert not any((tmp_path / "empty").iterdir()) and not (tmp_path / "nowhere").exists()  # no link was followed
    assert not (tmp_path / "ran").exists()  # the pickle that would call a function was refused, not run


def test_the_dispatcher_runs_play_and_a_bad_steps_is_one_line():
    r = subprocess.run(
        [sys.executable, "-m", "train", "play", "--checkpoint", str(CHECKPOINT), "--out", "unused", "--steps", "-1"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.strip().splitlines() == ["error: python -m train play: argument --steps: must be at least 1, got '-1'"]
    r = subprocess.run([sys.executable, "-m", "train", "--help"], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0 and "play" in r.stdout
