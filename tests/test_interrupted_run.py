"""A run stopped early: SIGINT, SIGTERM and an exception close its log and write summary.json; SIGKILL leaves a log that reads as truncated."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from oc_drake.logs import TruncatedLogWarning, read_run_log
from oc_drake.planning.scenarios import random_scenario
from oc_drake.run import run_task
from oc_drake.runs import RunInterrupted
from oc_drake.systems.kinematic_executor import KinematicExecutor
from oc_drake.tasks.stages import single_skill_task
from oc_drake.timing import CONTROL_PERIOD_S

ROOT = Path(__file__).resolve().parents[1]
START_TIMEOUT_S = 180.0
"""Longest wait for the subprocess's log to appear and grow (imports and planning on a busy machine)."""
EXIT_TIMEOUT_S = 120.0
"""Longest wait for the subprocess to exit once signalled."""


def _default_sigint() -> None:
    """In the child: SIGINT back to its default action.

    A test session started in the background (``make test &``, ``nohup``) ignores SIGINT, and a child
    inherits that; a run started so is meant to ignore Ctrl-C, which is not what the test asks about.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start_run(out: Path) -> tuple[subprocess.Popen[bytes], Path]:
    """`oc-drake run` of the assisted carry in a subprocess (this worktree's code), its output to a file.

    Assisted, not kinematic: the kinematic carry simulates its 55 s in about 1.6 s, so with the log's
    256 KiB chunks (about 1.3 s simulated each) it can end before a signal reaches it.
    """
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    output = out.parent / f"{out.name}.output.txt"
    command = [sys.executable, "-m", "oc_drake.cli", "run", "--task", "carry-box", "--executor", "assisted"]
    command += ["--seed", "0", "--out", str(out), "--no-progress"]
    with open(output, "wb") as sink:
        process = subprocess.Popen(command, cwd=ROOT, env=env, stdout=sink, stderr=subprocess.STDOUT, preexec_fn=_default_sigint)
    return process, output


def _holds_a_robot_message(log: Path) -> bool:
    """Whether ``log``, read as it is now, gives at least one ``/robot/state`` message (a chunk reached the file)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            return len(read_run_log(log).robot.time) > 0
        except Exception:  # noqa: BLE001 - a file caught in the middle of its first write
            return False


def _wait_until_the_log_grows(process: subprocess.Popen[bytes], log: Path, output: Path) -> None:
    """Return once ``log`` holds a chunk of messages (the run is simulating and writing).

    A file that has merely grown past its first size is not enough: the header and the schemas
    land before the first chunk, and on a loaded machine a kill that came then left a log with no
    message in it (the killed-run test failed so once, in a fresh-clone ``make test`` beside four
    simulations).
    """
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        if process.poll() is not None:
            pytest.fail(f"the run ended (exit status {process.returncode}) before it was signalled:\n{output.read_text()}")
        if log.exists() and log.stat().st_size > 0 and _holds_a_robot_message(log):
            return
        time.sleep(0.05)
    process.kill()
    pytest.fail(f"{log} did not grow within {START_TIMEOUT_S} s")


def _wait(process: subprocess.Popen[bytes]) -> int:
    try:
        return process.wait(timeout=EXIT_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        process.kill()
        raise


def _read_complete(path: Path):
    """The log at ``path``, read with truncation warnings as errors: it must be complete."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", TruncatedLogWarning)
        log = read_run_log(path)
    assert not log.truncated
    return log


def _assert_every_tick_up_to(log, sim_time_s: float) -> None:
    """The logger publishes at every 20 ms tick: the robot's times are 0, 0.02, ..., up to the time reached.

    The tick at the time reached itself may be the next step's (``k * 0.02`` in floating point can be
    just after it), so the last time is within a tick of it.
    """
    n = len(log.robot.time)
    np.testing.assert_allclose(log.robot.time, np.arange(n) * CONTROL_PERIOD_S, rtol=0, atol=1e-9)
    assert sim_time_s - CONTROL_PERIOD_S - 1e-9 <= log.robot.time[-1] <= sim_time_s + 1e-9
    np.testing.assert_array_equal(log.objects.time, log.robot.time)


@pytest.mark.parametrize(("sig", "name", "code"), [(signal.SIGINT, "SIGINT", 130), (signal.SIGTERM, "SIGTERM", 143)])
def test_a_signalled_run_closes_its_log_writes_its_summary_and_exits_128_plus_the_signal(tmp_path, sig, name, code):
    out = tmp_path / "run"
    process, output = _start_run(out)
    _wait_until_the_log_grows(process, out / "log.mcap", output)
    process.send_signal(sig)
    assert _wait(process) == code, output.read_text()
    text = output.read_text()
    assert "Traceback" not in text
    assert f"interrupted by {name}" in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True
    assert summary["interrupted_by"] == name
    assert summary["success"] is False
    log = _read_complete(out / "log.mcap")
    assert summary["sim_time_s"] > 0
    _assert_every_tick_up_to(log, summary["sim_time_s"])
    for file in ("replay.html", "scene.yaml", "diagram.svg"):
        assert (out / file).stat().st_size > 0


def test_a_killed_run_leaves_a_log_that_reads_as_truncated(tmp_path):
    out = tmp_path / "run"
    process, output = _start_run(out)
    _wait_until_the_log_grows(process, out / "log.mcap", output)
    process.kill()
    assert _wait(process) == -signal.SIGKILL
    assert not (out / "summary.json").exists()
    with pytest.warns(TruncatedLogWarning, match="truncated run log"):
        log = read_run_log(out / "log.mcap")
    assert log.truncated
    assert len(log.robot.time) > 0  # the log grew: at least one chunk reached the file
    n = len(log.robot.time)
    np.testing.assert_allclose(log.robot.time, np.arange(n) * CONTROL_PERIOD_S, rtol=0, atol=1e-9)


def _carry():
    scene, goal = random_scenario("carry-box", 0)
    return scene, single_skill_task(goal)


def _fail_at(monkeypatch, t_fail: float, action) -> None:
    """Make the kinematic executor's update call ``action()`` at the first tick at or after ``t_fail``."""
    update = KinematicExecutor._Update
    done = []

    def patched(self, context, state):
        if context.get_time() >= t_fail - 1e-9 and not done:
            done.append(context.get_time())
            action()
        return update(self, context, state)

    monkeypatch.setattr(KinematicExecutor, "_Update", patched)


def test_an_exception_inside_the_simulation_is_raised_again_after_the_files_are_written(tmp_path, monkeypatch):
    def fail():
        raise RuntimeError("injected failure\nin the executor")

    _fail_at(monkeypatch, 1.0, fail)
    scene, task = _carry()
    before = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    with pytest.raises(RuntimeError, match="injected failure") as caught:
        run_task(scene, task, executor="kinematic", out_dir=tmp_path, seed=0, progress=False)
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before
    assert any(str(tmp_path) in note for note in caught.value.__notes__)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["interrupted"] is True
    assert summary["interrupted_by"] == "RuntimeError: injected failure in the executor"
    assert summary["sim_time_s"] == pytest.approx(1.0, abs=CONTROL_PERIOD_S)
    log = _read_complete(tmp_path / "log.mcap")
    assert log.robot.time[-1] <= summary["sim_time_s"] + 1e-9
    n = len(log.robot.time)
    np.testing.assert_allclose(log.robot.time, np.arange(n) * CONTROL_PERIOD_S, rtol=0, atol=1e-9)
    assert (tmp_path / "replay.html").stat().st_size > 0


def test_sigterm_in_process_ends_the_run_with_run_interrupted_and_restores_the_handler(tmp_path, monkeypatch):
    _fail_at(monkeypatch, 0.5, lambda: os.kill(os.getpid(), signal.SIGTERM))
    scene, task = _carry()
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(RunInterrupted) as caught:
        run_task(scene, task, executor="kinematic", out_dir=tmp_path, seed=0, progress=False)
    assert signal.getsignal(signal.SIGTERM) == before
    assert caught.value.code == 143
    assert caught.value.interrupted_by == "SIGTERM"
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary == json.loads(json.dumps(caught.value.summary))
    assert summary["interrupted"] is True and summary["interrupted_by"] == "SIGTERM"
    # The run stops at the end of the 0.1 s chunk the signal came in.
    assert 0.5 <= summary["sim_time_s"] <= 0.6 + 1e-9
    _assert_every_tick_up_to(_read_complete(tmp_path / "log.mcap"), summary["sim_time_s"])


def test_a_completed_run_says_it_was_not_interrupted(tmp_path):
    scene, task = _carry()
    summary = run_task(scene, task, executor="kinematic", out_dir=tmp_path, seed=0, progress=False, max_time_s=0.3)
    assert summary["interrupted"] is False and summary["interrupted_by"] is None
    _assert_every_tick_up_to(_read_complete(tmp_path / "log.mcap"), 0.3)


@pytest.fixture(scope="module")
def real_log(tmp_path_factory) -> Path:
    """The log of 6 s of the kinematic carry: several MCAP chunks."""
    out = tmp_path_factory.mktemp("real")
    scene, task = _carry()
    run_task(scene, task, executor="kinematic", out_dir=out, seed=0, progress=False, max_time_s=6.0)
    return out / "log.mcap"


def test_a_real_log_cut_anywhere_reads_up_to_the_cut(real_log, tmp_path):
    full = _read_complete(real_log)
    data = real_log.read_bytes()
    size = len(data)
    offsets = [8, 9, 100, size // 7, size // 3, size // 2, 2 * size // 3, 6 * size // 7, size - 200, size - 9, size - 1]
    counts = []
    for offset in offsets:
        cut = tmp_path / f"cut-{offset}.mcap"
        cut.write_bytes(data[:offset])
        with pytest.warns(TruncatedLogWarning, match=f"ends at byte {offset}"):
            log = read_run_log(cut)
        assert log.truncated
        n = len(log.robot.time)
        # What was read is the start of the full log, bit for bit.
        np.testing.assert_array_equal(log.robot.time, full.robot.time[:n])
        np.testing.assert_array_equal(log.robot.joint_positions, full.robot.joint_positions[:n])
        m = len(log.contact_flow.time)
        np.testing.assert_array_equal(log.contact_flow.values, full.contact_flow.values[:m])
        assert log.events == full.events[: len(log.events)]
        counts.append((n, len(log.objects.time), m, len(log.action.time), len(log.deviation.time), len(log.events)))
    for before, after in zip(counts, counts[1:], strict=False):
        assert all(a >= b for a, b in zip(after, before, strict=True)), (before, after)
    assert counts[0] == (0,) * 6  # the magic alone
    assert 0 < counts[4][0] < len(full.robot.time)  # half the file: part of the messages
    assert counts[-1][0] == len(full.robot.time)  # the closing magic cut: every message


@pytest.mark.parametrize("how", ["SIGTERM", "exception"])
def test_the_standing_demo_stopped_early_writes_its_summary(tmp_path, monkeypatch, how):
    import oc_drake.demo as demo
    from oc_drake.models.scene import default_scene

    class StoppingSimulator(demo.Simulator):
        def AdvanceTo(self, t):
            if abs(t - 0.2) < 1e-9:
                if how == "SIGTERM":
                    os.kill(os.getpid(), signal.SIGTERM)
                else:
                    raise ValueError("injected")
            return super().AdvanceTo(t)

    monkeypatch.setattr(demo, "Simulator", StoppingSimulator)
    before = signal.getsignal(signal.SIGTERM)
    expected = RunInterrupted if how == "SIGTERM" else ValueError
    with pytest.raises(expected):
        demo.run_demo(default_scene(), tmp_path, duration_s=1.0, progress=False)
    assert signal.getsignal(signal.SIGTERM) == before
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["interrupted"] is True
    assert summary["interrupted_by"] == ("SIGTERM" if how == "SIGTERM" else "ValueError: injected")
    # SIGTERM arrives before the tick at 0.2 s and stops the loop after it; the exception stops it at it.
    assert summary["sim_time_s"] == pytest.approx(0.2 if how == "SIGTERM" else 0.18, abs=1e-9)
    assert (tmp_path / "replay.html").stat().st_size > 0
