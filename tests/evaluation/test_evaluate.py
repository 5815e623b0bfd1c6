"""`oc-drake eval` end to end: serial, worker processes and a local Ray instance give the same results; resume; errors."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from oc_drake.cli import main
from oc_drake.errors import UsageError
from oc_drake.evaluation.evaluate import EPISODES_FILE, EvalInterrupted, evaluate
from oc_drake.evaluation.protocol import episodes
from oc_drake.evaluation.report import PLOTS
from oc_drake.evaluation.runner import EvalConfig

ROOT = Path(__file__).resolve().parents[2]

CARRY = EvalConfig(task="carry-box", executor="kinematic")
KEYS = (
    "seed",
    "index",
    "digest",
    "success",
    "final_object_error_m",
    "replans",
    "stage_success",
    "torso_tracking_error_m",
    "cause",
)


def _essentials(records):
    return [{k: r[k] for k in KEYS} for r in sorted(records, key=lambda r: (r["seed"], r["index"]))]


MEASURED = (
    "wall_time_s",
    "episode_wall_time_s",
    "command",
    "rss_growth_mean",
    "rss_growth_std",
    "rss_max_mb_mean",
    "rss_max_mb_std",
)
"""Figures of the process, not of the episodes: they differ between two runs of the same episodes."""


def _figures(results):
    out = {k: v for k, v in results.items() if k not in MEASURED}
    out["per_seed"] = [{k: v for k, v in row.items() if not k.startswith("rss_")} for row in results["per_seed"]]
    return out


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    return evaluate(CARRY, seeds=[917, 3], episodes_per_seed=2, out_dir=out, workers=1, progress=False)


def test_a_four_episode_eval_writes_every_output(serial):
    out = serial.out_dir
    results = json.loads((out / "results.json").read_text())
    for key in (
        "task",
        "executor",
        "episodes",
        "seeds",
        "success_rate_mean",
        "success_rate_std",
        "final_object_error_mean",
        "replans_mean",
    ):
        assert key in results
    assert results["task"] == "carry-box" and results["executor"] == "kinematic"
    assert results["episodes"] == 2 and results["seeds"] == [917, 3] and results["episodes_total"] == 4
    lines = (out / EPISODES_FILE).read_text().splitlines()
    assert len(lines) == 4
    assert [json.loads(line)["digest"] for line in lines] == [ep.digest for ep in episodes("carry-box", [917, 3], 2)]
    for name in PLOTS:
        assert (out / name).read_bytes().startswith(b"\x89PNG")
    md = (out / "results.md").read_text()
    assert "98.7" in md or "99.7" in md  # the paper's carry-box figures beside ours
    assert all(r["finite"] for r in serial.records) and results["nonfinite_episodes"] == 0
    assert all(r["tipped_objects"] == 0 for r in serial.records) and results["successes_with_tipped_objects"] == 0
    # The kinematic executor carries the box in its hands exactly as planned.
    assert results["success_rate_mean"] == 1.0
    assert results["final_object_error_mean"] < 0.05
    # Each episode keeps its summary only.
    for seed in (917, 3):
        for i in range(2):
            run = out / "runs" / f"seed{seed}" / f"{i:05d}"
            assert (run / "summary.json").exists() and not (run / "log.mcap").exists()


def test_worker_processes_give_the_same_records_and_figures(serial, tmp_path):
    pooled = evaluate(CARRY, seeds=[917, 3], episodes_per_seed=2, out_dir=tmp_path / "pool", workers=2, progress=False)
    assert _essentials(pooled.records) == _essentials(serial.records)
    assert _figures(pooled.results) == _figures(serial.results)


def test_a_local_ray_instance_gives_the_same_records_and_figures(serial, tmp_path):
    pytest.importorskip("ray")
    rayed = evaluate(
        CARRY, seeds=[917, 3], episodes_per_seed=2, out_dir=tmp_path / "ray", workers=2, backend="ray", progress=False
    )
    assert _essentials(rayed.records) == _essentials(serial.records)
    assert _figures(rayed.results) == _figures(serial.results)


STAND = EvalConfig(task="stand", executor="kinematic", max_time_s=0.5)


def test_an_interrupted_eval_resumes_where_it_stopped(tmp_path):
    full = evaluate(STAND, seeds=[0], episodes_per_seed=4, out_dir=tmp_path / "full", progress=False)
    out = tmp_path / "cut"
    seen = []

    def stop_after_two(record):
        seen.append(record)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(EvalInterrupted) as info:
        evaluate(STAND, seeds=[0], episodes_per_seed=4, out_dir=out, progress=False, on_record=stop_after_two)
    assert info.value.code == 130 and info.value.done == 2
    assert not (out / "results.json").exists()
    # A record cut off mid-line by the interruption is dropped.
    with (out / EPISODES_FILE).open("a") as f:
        f.write('{"task": "stand", "seed": 0, "ind')
    again = evaluate(STAND, seeds=[0], episodes_per_seed=4, out_dir=out, progress=False)
    assert again.ran == 2
    assert _essentials(again.records) == _essentials(full.records)
    assert len((out / EPISODES_FILE).read_text().splitlines()) == 4
    # Everything done: a third call runs nothing.
    assert evaluate(STAND, seeds=[0], episodes_per_seed=4, out_dir=out, progress=False).ran == 0


def test_resuming_with_other_settings_is_refused(tmp_path):
    evaluate(STAND, seeds=[0], episodes_per_seed=1, out_dir=tmp_path, progress=False)
    with pytest.raises(UsageError, match="--out.*other settings"):
        evaluate(
            EvalConfig(task="stand", executor="assisted", max_time_s=0.5),
            seeds=[0],
            episodes_per_seed=1,
            out_dir=tmp_path,
            progress=False,
        )


def test_a_folder_that_holds_something_else_is_refused(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(UsageError, match="--out.*not empty"):
        evaluate(STAND, seeds=[0], episodes_per_seed=1, out_dir=tmp_path, progress=False)


def test_the_cli_runs_an_eval_and_prints_its_figures(tmp_path, capsys):
    assert main(["eval", "--task", "stand", "--executor", "kinematic", "--episodes", "2", "--seeds", "4", "--max-time", "0.5",
                 "--out", str(tmp_path / "e"), "--no-progress"]) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert "stand (kinematic): success 0.0 %" in out  # a stand shorter than 20 s is no success
    assert json.loads((tmp_path / "e" / "results.json").read_text())["episodes_total"] == 2


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["--task", "stand", "--executor", "kinematic", "--seeds", "1,x"], "--seeds"),
        (["--task", "stand", "--executor", "kinematic", "--seeds", "1,1"], "--seeds"),
        (["--task", "stand", "--executor", "kinematic", "--episodes", "0"], "--episodes"),
        (["--task", "stand", "--executor", "kinematic", "--workers", "-2"], "--workers"),
        (["--task", "stand", "--executor", "kinematic", "--backend", "slurm"], "--backend"),
        (["--task", "nope", "--executor", "kinematic"], "--task"),
    ],
)
def test_bad_flags_exit_2(tmp_path, capsys, argv, expected):
    with pytest.raises(SystemExit) as info:
        main(["eval", *argv, "--out", str(tmp_path / "e")])
    assert info.value.code == 2
    assert expected in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["--task", "stand", "--executor", "kinematic", "--disturb", "drop"], "error: --disturb: drop moves the task's object"),
        (
            ["--task", "carry-box", "--executor", "kinematic", "--disturb", "push"],
            "error: --disturb: push kicks the plant's pelvis",
        ),
        (
            ["--task", "stand", "--executor", "assisted", "--checkpoint", "p.onnx"],
            "error: --checkpoint: goes with --executor policy",
        ),
        (["--task", "stand", "--executor", "policy"], "error: --checkpoint: the policy executor needs a policy file"),
        (
            ["--task", "stand", "--executor", "assisted", "--assist-scale", "0.5"],
            "error: --assist-scale: goes with --executor policy",
        ),
        (["--task", "stand", "--executor", "kinematic", "--ray-address", "x:1"], "error: --ray-address: goes with --backend ray"),
    ],
)
def test_option_mistakes_are_one_line_exit_2(tmp_path, capsys, argv, expected):
    assert main(["eval", *argv, "--out", str(tmp_path / "e")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(expected) and err.count("\n") == 1
    assert not (tmp_path / "e").exists()  # refused before anything is written


def test_a_policy_file_that_is_not_a_policy_is_refused(tmp_path, capsys):
    bad = tmp_path / "p.onnx"
    bad.write_bytes(b"\x80\x04not a policy")
    assert main(["eval", "--task", "stand", "--executor", "policy", "--checkpoint", str(bad), "--out", str(tmp_path / "e")]) == 2
    assert capsys.readouterr().err.startswith("error: --checkpoint:")


def test_a_folder_from_before_a_new_setting_resumes_with_its_default(tmp_path):
    evaluate(STAND, seeds=[0], episodes_per_seed=1, out_dir=tmp_path, progress=False)
    meta = json.loads((tmp_path / "eval.json").read_text())
    del meta["config"]["replanning"]  # as an eval written before the switch existed
    (tmp_path / "eval.json").write_text(json.dumps(meta))
    assert evaluate(STAND, seeds=[0], episodes_per_seed=1, out_dir=tmp_path, progress=False).ran == 0


def test_the_code_an_eval_ran_is_recorded_and_a_resume_with_other_code_says_so(tmp_path, monkeypatch):
    from oc_drake.evaluation import evaluate as module

    code = module.code_version()
    assert code["oc_drake"]
    git = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True)
    if git.returncode == 0:  # a checkout: the commit it runs
        assert code["commit"] == git.stdout.strip() and isinstance(code["dirty"], bool)
    first = {"oc_drake": "0.1.0", "commit": "a" * 40, "dirty": False}
    later = {"oc_drake": "0.1.0", "commit": "b" * 40, "dirty": True}
    monkeypatch.setattr(module, "code_version", lambda: first)
    with pytest.raises(EvalInterrupted):
        evaluate(STAND, seeds=[0], episodes_per_seed=2, out_dir=tmp_path, progress=False, on_record=_interrupt)
    assert json.loads((tmp_path / "eval.json").read_text())["code"] == first
    monkeypatch.setattr(module, "code_version", lambda: later)
    done = evaluate(STAND, seeds=[0], episodes_per_seed=2, out_dir=tmp_path, progress=False)
    meta = json.loads((tmp_path / "eval.json").read_text())
    assert meta["code"] == first and meta["resumed_with"] == [later]
    assert done.results["code"] == first and done.results["resumed_with"] == [later]
    from oc_drake.evaluation.summary import results_page

    assert "commit aaaaaaaaaa; resumed with commit bbbbbbbbbb (uncommitted changes)" in results_page([tmp_path])


def _interrupt(record):
    raise KeyboardInterrupt


def test_keep_failed_keeps_the_files_of_failed_episodes_only(tmp_path):
    # A stand shorter than 20 s fails; the kinematic carry of a box succeeds.
    evaluate(EvalConfig(task="stand", executor="kinematic", max_time_s=0.5, keep_failed=True), seeds=[0], episodes_per_seed=1,
             out_dir=tmp_path / "stand", progress=False)  # fmt: skip
    assert (tmp_path / "stand" / "runs" / "seed0" / "00000" / "replay.html").exists()
    evaluate(EvalConfig(task="carry-box", executor="kinematic", keep_failed=True), seeds=[917], episodes_per_seed=1,
             out_dir=tmp_path / "carry", progress=False)  # fmt: skip
    run = tmp_path / "carry" / "runs" / "seed917" / "00000"
    assert (run / "summary.json").exists() and not (run / "log.mcap").exists()


@pytest.mark.parametrize(("signame", "code"), [("SIGINT", 130), ("SIGTERM", 143)])
def test_a_signal_stops_an_eval_with_workers_and_leaves_no_worker_behind(tmp_path, signame, code):
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "e"
    # A shell starts background jobs with SIGINT ignored, and Python keeps an ignored SIGINT ignored: the eval gets
    # Python's own handler back first, as a terminal's foreground command has it (the CI may run in the background).
    boot = "import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); from oc_drake.cli import main; sys.exit(main())"
    argv = [sys.executable, "-c", boot, "eval", "--task", "carry-box", "--executor", "kinematic",
            "--episodes", "20", "--seeds", "1", "--workers", "2", "--out", str(out), "--no-progress"]  # fmt: skip
    proc = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 240
    while not (out / EPISODES_FILE).exists() or not (out / EPISODES_FILE).read_text():
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.5)
    proc.send_signal(getattr(signal, signame))
    err = proc.communicate(timeout=60)[1]
    assert proc.returncode == code
    assert "eval interrupted" in err and "rerun the command to resume" in err
    done = len((out / EPISODES_FILE).read_text().splitlines())
    assert 1 <= done < 20
    time.sleep(3)  # a worker left behind would go on writing records or run files
    assert len((out / EPISODES_FILE).read_text().splitlines()) == done
    ps = subprocess.run(["pgrep", "-s", str(proc.pid)], capture_output=True, text=True)
    assert ps.stdout.strip() == "", f"workers left behind: {ps.stdout}"
