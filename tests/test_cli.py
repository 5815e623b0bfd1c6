"""The `oc-drake` command line: help, version, the demo, and errors as one line with exit code 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from oc_drake.models.scene import SCENES_DIR

CLI = [sys.executable, "-m", "oc_drake.cli"]


def _run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*CLI, *args], capture_output=True, text=True, cwd=cwd, timeout=300)


def test_version():
    from oc_drake import __version__

    r = _run("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"oc-drake {__version__}"


def test_carry_demo_refuses_standing_flags(tmp_path):
    r = _run("demo", "--scene", "x.yaml", "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and r.stderr.startswith("error: --scene: goes with --standing"), r.stderr


@pytest.mark.slow
def test_demo_default_runs_the_assisted_carry_and_writes_the_run(tmp_path):
    r = _run("demo", "--no-progress", cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.startswith(("succeeded: carry-box", "FAILED: carry-box")), r.stdout
    (run_dir,) = list((tmp_path / "runs").iterdir())
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["executor"] == "assisted" and summary["assist_impulse_Ns"] > 0
    assert ("succeeded" in r.stdout) == summary["success"]
    for name in ("log.mcap", "replay.html", "diagram.svg", "scene.yaml"):
        assert (run_dir / name).exists()


def test_demo_help():
    r = _run("demo", "--help")
    assert r.returncode == 0
    assert "--scene" in r.stdout and "--standing" in r.stdout and "replay.html" in r.stdout


def test_standing_demo_writes_replay_and_summary(tmp_path):
    r = _run("demo", "--standing", "--no-progress", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    (run_dir,) = list((tmp_path / "runs").iterdir())
    assert run_dir.name.endswith("-demo")
    html = (run_dir / "replay.html").read_text()
    assert html.startswith("<!DOCTYPE html>") or "<html" in html[:200]
    assert "g1" in html  # the robot's geometry is in the recording
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["success"] is True
    assert summary["sim_time_s"] == pytest.approx(2.0)
    assert summary["pelvis_height_max_deviation_m"] < 0.03
    assert summary["object_max_drift_m"]["box"] < 1e-3


@pytest.mark.parametrize("scene", sorted(p.name for p in SCENES_DIR.glob("*.yaml")))
def test_demo_runs_every_shipped_scene(scene, tmp_path):
    r = _run(
        "demo",
        "--standing",
        "--scene",
        str(SCENES_DIR / scene),
        "--duration",
        "0.2",
        "--out",
        str(tmp_path / "out"),
        "--no-progress",
    )
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "out" / "replay.html").stat().st_size > 10_000
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["scene"] == scene.removesuffix(".yaml")


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (
            "objects:\n  - {name: b, kind: crate, size: [1, 1, 1], pose: {position: [1, 0, 0.5]}}\n",
            "error: objects[0].kind: unknown object kind 'crate'",
        ),
        (
            "objects:\n  - {name: b, kind: box, size: [1, 1, 1], mass: -2, pose: {position: [1, 0, 0.5]}}\n",
            "error: objects[0].mass: must be positive, got -2",
        ),
        (
            "robot: {joint_positions: {elbow_left: 0.1}}\n",
            "error: robot.joint_positions.elbow_left: unknown joint name 'elbow_left'",
        ),
        (
            "objects:\n  - {name: b, kind: box, size: [1, 1, 1], pose: {position: [1, 0, 0.5], quaternion: [.nan, 0, 0, 1]}}\n",
            "error: objects[0].pose.quaternion[0]: must be finite, got nan",
        ),
    ],
)
def test_demo_bad_scene_is_one_line_exit_2(tmp_path, text, expected):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    r = _run("demo", "--standing", "--scene", str(path), "--out", str(tmp_path / "out"))
    assert r.returncode == 2
    assert r.stderr.startswith(expected) and r.stderr.count("\n") == 1, r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "out").exists()


def test_demo_missing_scene_file(tmp_path):
    r = _run("demo", "--standing", "--scene", str(tmp_path / "absent.yaml"))
    assert r.returncode == 2 and r.stderr.startswith("error: scene: cannot read") and "Traceback" not in r.stderr


def test_bad_flags_exit_2():
    r = _run("demo", "--duration", "-1")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and r.stderr.startswith("error:")
    r = _run("fly")
    assert r.returncode == 2 and r.stderr.startswith("error:")


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["plan", "--task", "carry-box", "--out", "OUT"], "--task"),
        (["plan", "--plan-file", "p.json", "--seed", "1", "--out", "OUT"], "--plan-file"),
        (["layout", "word", "--out", "OUT/plan.json"], "--word"),
        (["demo", "--duration", "3"], "--duration"),
        (["diagram", "--out", "OUT/d.png"], "--out"),
    ],
)
def test_flag_mistakes_are_usage_errors_not_scene_errors(tmp_path, capsys, argv, flag):
    from oc_drake import cli
    from oc_drake.errors import InvalidSceneError, UsageError

    argv = [a.replace("OUT", str(tmp_path)) for a in argv]
    args = cli.build_parser().parse_args(argv)
    handler = {"plan": cli._plan, "layout": cli._layout, "demo": cli._demo, "diagram": cli._diagram}[args.command]
    with pytest.raises(UsageError) as e:
        handler(args)
    assert e.value.flag == flag and not isinstance(e.value, InvalidSceneError)
    assert cli.main(argv) == 2
    assert capsys.readouterr().err == f"error: {flag}: {e.value.reason}\n"


def test_bench_sampler_prints_one_json_object():
    r = _run("bench", "sampler", "--json", "--repeat", "1")
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout)
    for key in ("per_tick_us", "per_env_batched_us", "baseline_us", "ratio", "baseline"):
        assert key in result
    assert result["per_tick_us"] > 0 and result["ratio"] == pytest.approx(result["per_tick_us"] / result["baseline_us"], rel=0.01)


def test_plan_from_a_seed_writes_npz_and_replay(tmp_path):
    import numpy as np

    out = tmp_path / "plan"
    r = _run("plan", "--task", "carry-box", "--seed", "3", "--out", str(out))
    assert r.returncode == 0, r.stderr
    data = np.load(out / "plan.npz")
    T = len(data["time"])
    assert data["contact_flow"].shape == (T, 539)
    assert data["joint_positions"].shape == (T, 29) and data["contacts"].shape == (T, 4)
    phases = [str(p) for p in data["phase_names"]]
    assert "crouch_grasp" in phases and "transport" in phases
    html = (out / "replay.html").read_text()
    assert "box" in html and len(html) > 100_000
    summary = json.loads((out / "plan.json").read_text())
    assert summary["task"] == "carry-box" and summary["frames"] == T


def test_plan_from_a_scene_file(tmp_path):
    r = _run(
        "plan",
        "--task",
        "carry-box",
        "--scene",
        str(SCENES_DIR / "default.yaml"),
        "--goal",
        "0.5",
        "1.2",
        "--out",
        str(tmp_path),
        "--no-replay",
    )
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "plan.npz").exists() and not (tmp_path / "replay.html").exists()


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (
            ["--task", "kick-ball", "--scene", str(SCENES_DIR / "default.yaml")],
            "error: --object: the scene has no ball for kick-ball",
        ),
        (
            ["--task", "carry-box", "--scene", str(SCENES_DIR / "default.yaml"), "--object", "crate"],
            "error: --object: no object 'crate'",
        ),
        (["--task", "carry-box", "--seed", "1", "--goal", "1", "2"], "error: --seed: samples its own object and goal"),
        (
            ["--task", "carry-box", "--scene", str(SCENES_DIR / "default.yaml"), "--goal", "1", "0.0", "--support", "nope"],
            "error: carry-box: no support 'nope'",
        ),
        (["--task", "fly", "--seed", "1"], "error: oc-drake plan: argument --task: invalid choice"),
    ],
)
def test_plan_bad_input_is_one_line_exit_2(tmp_path, args, expected):
    r = _run("plan", *args, "--out", str(tmp_path / "o"))
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith(expected) and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr


def test_plan_stack_boxes_ends_with_the_three_boxes_stacked(tmp_path):
    import numpy as np

    r = _run("plan", "--task", "stack-boxes", "--seed", "3", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    data = np.load(tmp_path / "plan.npz")
    names = [str(n) for n in data["object_names"]]
    final = data["object_poses"][-1]
    xy = final[:, :2]
    assert np.abs(xy - xy[0]).max() < 0.1  # one stack
    z = [final[names.index(f"box{i}"), 2] for i in range(3)]
    np.testing.assert_allclose(np.diff(z), 0.25, atol=0.01)  # 0.25 m boxes on top of each other, in order
    assert json.loads((tmp_path / "plan.json").read_text())["predicted_success"] is True
    assert (tmp_path / "replay.html").stat().st_size > 100_000


def test_layout_heart_then_plan_the_file(tmp_path):
    r = _run("layout", "heart", "--objects", "4", "--out", str(tmp_path / "heart.json"))
    assert r.returncode == 0, r.stderr
    plan = json.loads((tmp_path / "heart.json").read_text())
    assert plan["task_type"] == "spatial_rearrangement" and len(plan["subgoals"]) == 4
    assert {g["skill"] for g in plan["subgoals"]} == {"pick_place"}
    r = _run(
        "plan",
        "--plan-file",
        str(tmp_path / "heart.json"),
        "--scene",
        str(tmp_path / "scene.yaml"),
        "--out",
        str(tmp_path / "out"),
        "--no-replay",
    )
    assert r.returncode == 0, r.stderr
    result = json.loads((tmp_path / "out" / "plan.json").read_text())
    assert result["predicted_success"] is True and len(result["stages"]) == 4


def test_layout_word_writes_a_valid_plan(tmp_path):
    from oc_drake.models.scene import load_scene
    from oc_drake.tasks.plan_json import load_plan_file

    r = _run("layout", "word", "--word", "OC", "--out", str(tmp_path / "word.json"))
    assert r.returncode == 0, r.stderr
    task = load_plan_file(tmp_path / "word.json", load_scene(tmp_path / "scene.yaml"))
    assert len(task.stages) >= 2 and {s.target.semantic_label for s in task.stages} >= {"letter O", "letter C"}


@pytest.mark.parametrize(
    ("plan", "expected"),
    [
        ({"task_type": "object_transfer", "subgoals": []}, "error: subgoals: "),
        (
            {
                "task_type": "object_transfer",
                "subgoals": [{"object_id": "crate", "skill": "pick_place", "target": {"type": "pose", "position_xy": [1, 1]}}],
            },
            "error: subgoals[0].object_id: ",
        ),
        (
            {
                "task_type": "object_transfer",
                "subgoals": [{"object_id": "box", "skill": "pick_place", "target": {"type": "pose", "position_xy": [1, "a"]}}],
            },
            "error: subgoals[0].target.position_xy[1]: ",
        ),
        (
            {
                "task_type": "object_transfer",
                "subgoals": [{"object_id": "box", "skill": "juggle", "target": {"type": "pose", "position_xy": [1, 1]}}],
            },
            "error: subgoals[0].skill: ",
        ),
    ],
)
def test_plan_file_errors_are_one_line_exit_2(tmp_path, plan, expected):
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(plan))
    r = _run("plan", "--plan-file", str(path), "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and r.stderr.startswith(expected) and r.stderr.count("\n") == 1, r.stderr
    assert not (tmp_path / "out").exists()


def test_plan_file_that_is_not_json(tmp_path):
    path = tmp_path / "plan.json"
    path.write_text("{not json")
    r = _run("plan", "--plan-file", str(path), "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and r.stderr.startswith("error: plan: not valid JSON at line 1"), r.stderr


def test_run_kinematic_writes_summary_log_and_replay(tmp_path):
    r = _run("run", "--task", "carry-box", "--executor", "kinematic", "--seed", "0", "--out", str(tmp_path), "--no-progress")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    for key in (
        "task",
        "executor",
        "seed",
        "success",
        "final_object_error_m",
        "replans",
        "assist_impulse_Ns",
        "sim_time_s",
        "wall_time_s",
        "realtime_factor",
    ):
        assert key in summary
    assert summary["success"] is True and (tmp_path / "log.mcap").exists() and (tmp_path / "replay.html").exists()
    r = _run("run", "--task", "carry-box", "--executor", "kinematic", "--seed", "0", "--meshcat", "--out", str(tmp_path / "a"))
    assert r.returncode == 2 and r.stderr.startswith("error: --meshcat: draws the plant"), r.stderr


def test_run_the_locomotion_tasks_kinematically(tmp_path):
    r = _run("run", "--task", "walk-to", "--executor", "kinematic", "--seed", "2", "--out", str(tmp_path / "w"), "--no-progress")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("succeeded: walk-to with the kinematic executor") and "goal error 0.0 cm, 0.0 deg" in r.stdout
    summary = json.loads((tmp_path / "w" / "summary.json").read_text())
    # It ends 0.5 s into the hold after the walk (73.5 s, the quasi-static walk), far before the 900 s limit.
    assert summary["success"] is True and len(summary["goal"]) == 3 and summary["sim_time_s"] < 120.0
    # A stand shorter than 20 s: upright throughout, but no success (exit 1).
    r = _run("run", "--task", "stand", "--executor", "kinematic", "--seed", "0", "--duration", "2", "--out", str(tmp_path / "s"))
    assert r.returncode == 1, r.stderr
    assert (
        r.stdout.startswith("FAILED: stand with the kinematic executor, 2.0 s simulated")
        and "upright throughout: yes" in r.stdout
    )


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--executor", "policy", "--assist-scale", "1.5"], "--assist-scale: must lie in [0, 1], got 1.5"),
        (["--executor", "policy", "--assist-scale", "-0.1"], "--assist-scale: must lie in [0, 1], got -0.1"),
        (
            ["--executor", "assisted", "--assist-scale", "0.5"],
            "--assist-scale: goes with --executor policy; the assisted executor takes no scaled assist",
        ),
        (["--executor", "kinematic", "--disturb", "push"], "--disturb: push kicks the plant's pelvis; the kinematic executor"),
        (["--executor", "assisted", "--disturb", "offset"], "--disturb: offset moves the task's object; stand has none"),
    ],
)
def test_run_option_mistakes_are_one_line_before_anything_is_written(tmp_path, capsys, argv, message):
    from oc_drake import cli

    out = tmp_path / "out"
    code = cli.main(["run", "--task", "stand", "--seed", "0", "--out", str(out), *argv])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith(f"error: {message}") and err.count("\n") == 1, err
    assert not out.exists()


def test_run_assist_scale_must_be_a_number():
    r = _run("run", "--task", "stand", "--executor", "policy", "--seed", "0", "--assist-scale", "nan", "--out", "x")
    assert r.returncode == 2 and "argument --assist-scale: must be finite" in r.stderr and r.stderr.count("\n") == 1


def test_run_policy_with_a_scaled_assist_reports_its_impulse(tmp_path):
    from oc_drake.policy.model import random_checkpoint

    checkpoint = random_checkpoint(tmp_path / "random.onnx")
    args = ["run", "--task", "stand", "--executor", "policy", "--checkpoint", str(checkpoint), "--seed", "1"]
    r = _run(*args, "--duration", "1", "--assist-scale", "0.5", "--out", str(tmp_path / "half"), "--no-progress")
    assert r.returncode == 1, r.stderr  # 1 s: a stand shorter than 20 s does not succeed
    half = json.loads((tmp_path / "half" / "summary.json").read_text())
    assert half["assist_scale"] == 0.5 and half["assist_impulse_Ns"] > 0.0 and half["mean_assist_force_N"] > 0.0
    assert half["assist_impulse_Ns"] <= 0.5 * 200.0 * 1.0 + 1e-9  # half the 200 N bound, for 1 s
    assert (tmp_path / "half" / "diagram.svg").read_text().count("pelvis_assist") >= 1
