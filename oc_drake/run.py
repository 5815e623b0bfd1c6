"""`oc-drake run`: a task in the closed-loop diagram, with its log, replay and summary.

Built: the ``kinematic`` executor (the plan played back, no physics) and the ``policy``
executor (the physical plant driven by an exported CF-Track actor; until training exists only
random weights, so the robot falls). The ``assisted`` executor is the open part of issue 6.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.systems.analysis import Simulator
from tqdm import tqdm

from oc_drake.errors import InvalidSceneError
from oc_drake.logs import read_run_log
from oc_drake.models.scene import SceneSpec
from oc_drake.planning.output import replay_from_arrays
from oc_drake.runs import write_json, write_scene
from oc_drake.systems.closed_loop import build_kinematic_loop, build_policy_loop
from oc_drake.systems.profiling import timing
from oc_drake.tasks.task import Task
from oc_drake.timing import CONTROL_PERIOD_S

EXECUTORS = ("kinematic", "assisted", "policy")
BUILT_EXECUTORS = ("kinematic", "policy")
SETTLE_S = 0.5
"""Simulated time after the task completes, s."""


def final_object_error(task: Task, objects_names: tuple[str, ...], poses: np.ndarray) -> float:
    """Largest x, y distance of an object from the target of the last stage that moves it, m."""
    last: dict[str, Any] = {}
    for stage in task.stages:
        last[stage.object] = stage.target.position_xy
    return max(float(np.linalg.norm(poses[objects_names.index(name), :2] - np.asarray(xy))) for name, xy in last.items())


def run_task(
    scene: SceneSpec,
    task: Task,
    *,
    executor: str,
    out_dir: Path,
    seed: int | None = None,
    checkpoint: Path | None = None,
    max_time_s: float = 900.0,
    progress: bool = True,
) -> dict[str, Any]:
    """Run ``task`` until it completes (or ``max_time_s``), write ``log.mcap``, ``replay.html``, ``summary.json``."""
    if executor not in EXECUTORS:
        raise InvalidSceneError("--executor", f"unknown executor {executor!r} (known: {', '.join(EXECUTORS)})")
    if executor not in BUILT_EXECUTORS:
        raise InvalidSceneError(
            "--executor", f"the {executor!r} executor is not built yet; {', '.join(BUILT_EXECUTORS)} run today"
        )
    if executor == "policy" and (checkpoint is None or not Path(checkpoint).is_file()):
        raise InvalidSceneError("--checkpoint", f"the policy executor needs an exported actor (.pt2), got {str(checkpoint)!r}")
    out_dir.mkdir(parents=True, exist_ok=True)
    log_path = out_dir / "log.mcap"
    loop: Any
    if executor == "kinematic":
        loop = build_kinematic_loop(scene, task, log_path=log_path)
    else:
        assert checkpoint is not None
        loop = build_policy_loop(scene, task, checkpoint=checkpoint, log_path=log_path)
    simulator = Simulator(loop.diagram)
    if executor == "policy":
        loop.scene.set_initial_state(loop.scene.plant.GetMyContextFromRoot(simulator.get_mutable_context()))
    with timing() as timer:  # the timer is deactivated however the run ends
        start = time.perf_counter()
        simulator.Initialize()
        context = simulator.get_context()
        cf_context = loop.cf_gen.GetMyContextFromRoot(context)
        done_at = None
        bar = tqdm(total=None, desc="simulating", unit="s sim", disable=not progress, leave=False)
        t = 0.0
        while t < max_time_s - 1e-9:
            step = min(CONTROL_PERIOD_S * 25, max_time_s - t)  # half a second of simulated time per step of the loop
            t = round(t + step, 10)
            simulator.AdvanceTo(t)
            bar.update(step)
            if loop.cf_gen.status(cf_context).done:
                done_at = done_at if done_at is not None else t
                if t - done_at >= SETTLE_S:
                    break
        bar.close()
        wall = time.perf_counter() - start
    assert loop.logger is not None
    loop.logger.close()
    status = loop.cf_gen.status(cf_context)
    objects = loop.cf_gen.objects_input.Eval(cf_context)
    log = read_run_log(log_path)
    replay_from_arrays(
        scene,
        log.robot.time,
        log.robot.base_position,
        log.robot.base_quaternion,
        log.robot.joint_positions,
        log.objects.names,
        log.objects.poses,
        out_dir / "replay.html",
    )
    sim_time = float(context.get_time())
    summary = {
        "task": task.name,
        "executor": executor,
        "seed": seed,
        "success": bool(loop.planner.success(objects)),
        "final_object_error_m": final_object_error(task, objects.names, objects.poses),
        "replans": status.replans,
        "assist_impulse_Ns": 0.0,
        "sim_time_s": sim_time,
        "wall_time_s": wall,
        "realtime_factor": sim_time / wall if wall > 0 else None,
        "systems_ms": timer.summary(),
        "timing_table": timer.table(wall),
        "events": [list(e) for e in status.events],
    }
    write_json(out_dir / "summary.json", summary)
    write_scene(out_dir / "scene.yaml", scene)
    return summary
